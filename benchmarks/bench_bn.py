"""Exact inference on the BN repository (the BIF files pgmpy ships): fgkin vs pyAgrum vs pgmpy, side by side.

Run:  OMP_NUM_THREADS=1 python benchmarks/bench_bn.py [--sets 20] [--observe 0.1] [--nets asia,alarm] [--no-pgmpy]

Per network: ``--sets`` evidence sets, each observing its own random ``--observe`` fraction of the
variables (at least one) at states drawn by forward sampling (so every set has positive probability).
A query is all posterior marginals under one evidence set.

Times are CPU seconds of this process (``time.process_time``; ``--clock wall`` for wall-clock), with pyAgrum
limited to one thread like fgkin (numpy, OMP_NUM_THREADS=1): on a shared machine CPU time is the stable figure.

Columns (milliseconds per query, medians over the sets):
  fgkin 1    ``fgkin.infer(bn, evidence, method="exact")``, one evidence set per call
  fgkin 1 (mean)  the same, mean (comparable with fgkin B, a total divided by the number of sets)
  fgkin B    one call for all sets (a batch of likelihood rows; unobserved variables are rows of ones), mean
  pyAgrum    LazyPropagation: setEvidence, makeInference, posterior of every variable
  pgmpy VE   VariableElimination.query(all unobserved variables, joint=False) (a time budget per network)
  setup      fgkin's first query (triangulation, plan, compilation of nothing: numpy only) and
             pyAgrum's first makeInference without evidence, seconds
  err        largest |fgkin - pyAgrum| over all marginals and sets (and |fgkin batched - fgkin single|)

pyAgrum's BIF reader parses numbers in single precision, so both peers get the tables fgkin read
(CPD columns normalised, see fgkin.BayesianNetwork) through their Python APIs, in float64.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import fgkin


def repository():
    spec = importlib.util.find_spec("pgmpy")
    if spec is None:
        sys.exit("pgmpy (which ships the BN repository's BIF files) is not installed")
    return sorted((Path(spec.submodule_search_locations[0]) / "utils" / "example_models").glob("*.bif.gz"))


def to_pyagrum(bn):
    import pyagrum as gum

    g = gum.BayesNet()
    for v in bn.variables.values():
        g.add(gum.LabelizedVariable(v.name, v.name, list(v.labels)))
    for child, parents in bn.parents.items():
        for p in parents:
            g.addArc(p, child)
    for child in bn.variables:
        f = bn.cpd(child)
        pot = g.cpt(child)
        names = list(pot.names)                      # first name varies fastest in fillWith
        t = f.values.transpose([f.variables.index(n) for n in reversed(names)])
        pot.fillWith(t.ravel().tolist())
    return g


def to_pgmpy(bn):
    from pgmpy.factors.discrete import TabularCPD
    from pgmpy.models import DiscreteBayesianNetwork

    m = DiscreteBayesianNetwork([(p, c) for c, ps in bn.parents.items() for p in ps])
    m.add_nodes_from(bn.variables)
    for child in bn.variables:
        f = bn.cpd(child)
        ps = list(f.variables[1:])
        m.add_cpds(TabularCPD(child, f.values.shape[0], f.values.reshape(f.values.shape[0], -1),
                              evidence=ps or None, evidence_card=[bn.variables[p].cardinality for p in ps] or None,
                              state_names={n: list(bn.variables[n].labels) for n in f.variables}))
    return m


def evidence_sets(bn, n_sets, frac, seed):
    rng = np.random.default_rng(seed)
    names = list(bn.variables)
    x = bn.sample(n_sets, rng=rng)
    k = max(1, int(round(frac * len(names))))
    return [{names[i]: int(x[b, i]) for i in sorted(rng.choice(len(names), size=k, replace=False))}
            for b in range(n_sets)]


def batch_rows(bn, sets):
    ev = {}
    for n, v in bn.variables.items():
        rows = np.ones((len(sets), v.cardinality))
        for b, s in enumerate(sets):
            if n in s:
                rows[b] = 0.0
                rows[b, s[n]] = 1.0
        ev[n] = rows
    return ev


def bench_network(path, args):
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    bn = fgkin.read_bif(path)
    names = list(bn.variables)
    sets = evidence_sets(bn, args.sets, args.observe, args.seed)
    row = {"net": path.name.split(".")[0], "V": len(names)}
    # fgkin single
    t = clock()
    try:
        fgkin.infer(bn, sets[0], method="exact")
    except fgkin.TableSizeError as exc:
        row["fgkin"] = f"refused ({str(exc)[:60]}...)"
        return row
    row["setup"] = clock() - t
    times, singles = [], []
    for s in sets:
        t = clock()
        r = fgkin.infer(bn, s, method="exact")
        times.append(clock() - t)
        singles.append(r.marginals)
    row["fgkin 1"] = statistics.median(times)
    row["fgkin 1 mean"] = statistics.fmean(times)
    ev = batch_rows(bn, sets)
    bt = []
    for _ in range(args.batch_repeats):
        t = clock()
        rb = fgkin.infer(bn, ev, method="exact")
        bt.append((clock() - t) / len(sets))
    row["fgkin B"] = statistics.median(bt)
    row["err B"] = max(float(np.abs(rb.marginals[n][b] - singles[b][n]).max()) for b in range(len(sets)) for n in names)
    if not args.no_pyagrum and row["net"] not in args.skip_pyagrum.split(","):
        import pyagrum as gum

        gum.setNumberOfThreads(1)
        g = to_pyagrum(bn)
        ie = gum.LazyPropagation(g)
        t = clock()
        ie.makeInference()
        row["pa setup"] = clock() - t
        times, err = [], 0.0
        for b, s in enumerate(sets):
            t = clock()
            ie.eraseAllEvidence()
            ie.setEvidence({n: int(v) for n, v in s.items()})
            ie.makeInference()
            post = {n: ie.posterior(n).toarray() for n in names}
            times.append(clock() - t)
            err = max(err, max(float(np.abs(post[n] - singles[b][n]).max()) for n in names))
        row["pyAgrum"] = statistics.median(times)
        row["err"] = err
    if not args.no_pgmpy and len(names) <= args.pgmpy_max_vars:
        from pgmpy.inference import VariableElimination

        m = to_pgmpy(bn)
        ve = VariableElimination(m)
        times, err, start = [], 0.0, clock()
        for b, s in enumerate(sets):
            lab = {n: bn.variables[n].labels[v] for n, v in s.items()}
            t = clock()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    q = ve.query([n for n in names if n not in s], evidence=lab, joint=False, show_progress=False)
            except MemoryError:
                row["pgmpy fail"] = "out of memory"
                break
            times.append(clock() - t)
            err = max(err, max(float(np.abs(q[n].values - singles[b][n]).max()) for n in q))
            if clock() - start > args.pgmpy_budget:
                break
        row["pgmpy VE"] = statistics.median(times) if times else row.get("pgmpy fail")
        row["pgmpy n"] = len(times)
        row["err pgmpy"] = err
    return row


def fmt_ms(x):
    if isinstance(x, str):
        return x
    return "-" if x is None else f"{1e3 * x:,.2f}" if x < 0.1 else f"{1e3 * x:,.0f}"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=20)
    ap.add_argument("--observe", type=float, default=0.1, help="fraction of the variables each set observes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nets", default="", help="comma-separated network names (default: all)")
    ap.add_argument("--batch-repeats", type=int, default=3)
    ap.add_argument("--no-pyagrum", action="store_true")
    ap.add_argument("--skip-pyagrum", default="link", help="networks where pyAgrum runs out of memory")
    ap.add_argument("--clock", choices=["cpu", "wall"], default="cpu")
    ap.add_argument("--no-pgmpy", action="store_true")
    ap.add_argument("--pgmpy-max-vars", type=int, default=250)
    ap.add_argument("--pgmpy-budget", type=float, default=20.0, help="seconds of pgmpy queries per network")
    args = ap.parse_args(argv)
    files = repository()
    if args.nets:
        want = set(args.nets.split(","))
        files = [f for f in files if f.name.split(".")[0] in want]
    print(f"{args.sets} evidence sets per network, each observing {args.observe:.0%} of the variables; "
          "ms per query (medians); setup in s")
    print("| network | vars | fgkin 1 | fgkin 1 (mean) | fgkin B (mean) | pyAgrum | pgmpy VE | fgkin 1 / pyAgrum "
          "| fgkin B / pyAgrum | setup fgkin / pyAgrum (s) | max err vs pyAgrum | batched vs single |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in files:
        r = bench_network(f, args)
        if "fgkin 1" not in r:
            print(f"| {r['net']} | {r['V']} | {r.get('fgkin')} |")
            continue
        pa = r.get("pyAgrum")
        ratio1 = f"{r['fgkin 1'] / pa:.2f}" if pa else "-"
        ratiob = f"{r['fgkin B'] / pa:.2f}" if pa else "-"
        pg = fmt_ms(r.get("pgmpy VE")) + (f" ({r['pgmpy n']} sets)" if 0 < r.get("pgmpy n", args.sets) < args.sets
                                          else "")
        print(f"| {r['net']} | {r['V']} | {fmt_ms(r['fgkin 1'])} | {fmt_ms(r['fgkin 1 mean'])} | "
              f"{fmt_ms(r['fgkin B'])} | {fmt_ms(pa)} | {pg} | "
              f"{ratio1} | {ratiob} | {r['setup']:.2f} / {r.get('pa setup', float('nan')):.2f} | "
              f"{r.get('err', float('nan')):.1e} | {r['err B']:.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
