"""Exact inference on the BN repository (the BIF files pgmpy ships): fgkin vs pyAgrum vs pgmpy, side by side.

Run:  OMP_NUM_THREADS=1 python benchmarks/bench_bn.py [--sets 20] [--observe 0.1] [--nets asia,alarm] [--no-pgmpy]

Per network: ``--sets`` evidence sets, each observing its own random ``--observe`` fraction of the
variables (at least one) at states drawn by forward sampling (so every set has positive probability).
A query is all posterior marginals under one evidence set, read in full (every variable's posterior).

Protocol (paired and alternating, so that load on a shared machine hits both engines alike): for each set,
fgkin and pyAgrum answer it one after the other (who goes first alternates). Every set observes variables no
set before it observed, so fgkin pays for its pruned plan (relevance, absorption, triangulation) in each
``fgkin 1`` time, as pyAgrum does in its own. ``fgkin 1 seen`` answers a set with the same observed variables
at other states (a pattern seen before: its plan is cached), paired with pyAgrum on the same set.

Batched vs single (fgkin only), on the same sets: ``--batch-repeats`` rounds, each of ``--batch-sets``
further evidence sets with new patterns, answered in one call and one set per call, each twice in the order
B 1 1 B or 1 B B 1 (alternating by round, so that a drift of the machine's load within a round hits both alike).
A batch gives (``--batch-vars observed``) the variables some set of the batch observes, as ``fgkin.States`` with
-1 where a set leaves one unobserved, or (``all``) every variable as likelihood rows, rows of ones where
unobserved. fgkin's per-pattern plans are dropped before each pass (``JunctionEngine.forget``: the elimination
order and the evidence-free program stay), so every pass meets every pattern for the first time, and starts after
a garbage collection (so that no pass inherits the garbage of another). Single calls build each new pattern's plan;
a batch answers its sets with new patterns of their own together by the evidence-free program where that is the
cheaper way (networks whose evidence-free program holds at most 3,500 cells per variable; see
``fgkin.exact.exact_sum``), else as single calls would. In the first round, the same patterns at new states too
(plans cached: each set answered once before these passes), batched and single.

Times are CPU seconds of this process (``time.process_time``; ``--clock wall`` for wall-clock), with pyAgrum
limited to one thread like fgkin (numpy, OMP_NUM_THREADS=1): on a shared machine CPU time is the stable figure.

Columns (milliseconds per query). Left part: single queries, fgkin and pyAgrum paired on the same sets,
MEDIANS over the sets (a few sets with big cliques cost much more than the rest, so the mean is higher):
  fgkin 1    ``fgkin.infer(bn, evidence, method="exact")`` + reading every marginal, one set per call, fresh pattern
  pyAgrum    LazyPropagation: eraseAllEvidence, setEvidence, makeInference, posterior of every variable
  1 / pA     the ratio of the medians
  seen       the same for a set whose observed variables were seen before (fgkin's plan cached)
Right part: batched vs single on the batch's own sets, MEANS per query (total time / number of sets):
  1 (batch's sets)  the rounds' fresh sets answered one per call, total / sets
  B          the same sets, one call per round, total / sets
  B / 1      the median over the rounds of B over 1 in the round (in brackets the lowest and highest round; a
             round's four passes run back to back, so its ratio is paired)
  B / 1 seen the same for the first round's patterns at new states (plans cached)
  B / pA     B over pyAgrum's mean on the left part's sets
Others:
  pgmpy VE   VariableElimination.query([v]) for every unobserved v (pgmpy 1.1's joint=False query of all of
             them builds their joint table), median over the sets it finished
             in a subprocess capped by ``--pgmpy-timeout`` seconds and ``--pgmpy-mem`` GiB of address space
             (``-`` and the reason otherwise)
  setup      fgkin's first query and first batch (triangulation, the shared program where a batch takes it;
             numba kernels come from the cache) and pyAgrum's first
             makeInference without evidence, seconds
  err        largest |fgkin - pyAgrum| over all marginals and sets; |fgkin batched - fgkin single| (the batch's
             sets answered one at a time too); |pgmpy - fgkin|

pyAgrum's BIF reader parses numbers in single precision, so both peers get the tables fgkin read
(CPD columns normalised, see fgkin.BayesianNetwork) through their Python APIs, in float64.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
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


def evidence_sets(bn, n_sets, frac, rng, x=None):
    """``n_sets`` evidence sets, each observing its own random ``frac`` of the variables at forward-sampled
    states (or at the rows of ``x``)."""
    names = list(bn.variables)
    if x is None:
        x = bn.sample(n_sets, rng=rng)
    k = max(1, int(round(frac * len(names))))
    return [{names[i]: int(x[b, i]) for i in sorted(rng.choice(len(names), size=k, replace=False))}
            for b in range(n_sets)]


def same_pattern(bn, sets, rng):
    """Sets observing the same variables as ``sets`` at the states of new forward samples."""
    names = list(bn.variables)
    col = {n: i for i, n in enumerate(names)}
    x = bn.sample(len(sets), rng=rng)
    return [{n: int(x[b, col[n]]) for n in s} for b, s in enumerate(sets)]


def batch_rows(bn, sets, layout="observed"):
    """One batch of the sets: ``observed``, the variables some set observes, as hard states with the unobserved
    marker (``fgkin.States``, -1 where a set leaves the variable unobserved); ``all``, every variable as
    likelihood rows (rows of ones where unobserved)."""
    ev = {}
    for n, v in bn.variables.items():
        if layout == "observed":
            if any(n in s for s in sets):
                ev[n] = fgkin.States(np.array([s.get(n, fgkin.evidence.UNOBSERVED) for s in sets]))
            continue
        rows = np.ones((len(sets), v.cardinality))
        for b, s in enumerate(sets):
            if n in s:
                rows[b] = 0.0
                rows[b, s[n]] = 1.0
        ev[n] = rows
    return ev


def fgkin_query(bn, names, s):
    r = fgkin.infer(bn, s, method="exact")
    m = r.marginals
    return {n: m[n] for n in names}


def pyagrum_query(ie, names, s):
    ie.eraseAllEvidence()
    ie.setEvidence(s)
    ie.makeInference()
    return {n: ie.posterior(n).toarray() for n in names}


def max_err(a, b, names):
    return max(float(np.abs(a[n] - b[n]).max()) for n in names)


def pgmpy_worker(path, sets_file, out_file, budget):
    """Run in a subprocess: pgmpy VE on the sets, times and marginals into ``out_file`` (npz)."""
    from pgmpy.inference import VariableElimination

    bn = fgkin.read_bif(path)
    names = list(bn.variables)
    sets = json.loads(Path(sets_file).read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ve = VariableElimination(to_pgmpy(bn))
        times, margs, start = [], {}, time.process_time()
        for b, s in enumerate(sets):
            lab = {n: bn.variables[n].labels[v] for n, v in s.items()}
            t = time.process_time()
            q = {n: ve.query([n], evidence=lab, show_progress=False) for n in names if n not in s}
            times.append(time.process_time() - t)
            for n in q:
                margs[f"m{b}_{names.index(n)}"] = q[n].values
            np.savez(out_file, times=np.array(times), **margs)   # what finished, should the next one not
            if time.process_time() - start > budget:
                break


def run_pgmpy(path, sets, singles, names, args):
    """pgmpy VE in a subprocess under a time and memory cap: (median ms or reason, sets done, max err)."""
    with tempfile.TemporaryDirectory() as d:
        sf, of = Path(d) / "sets.json", Path(d) / "out.npz"
        sf.write_text(json.dumps(sets))
        cap = int(args.pgmpy_mem * 2**30)

        def limit():
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

        cmd = [sys.executable, __file__, "--pgmpy-worker", str(path), str(sf), str(of), str(args.pgmpy_budget)]
        reason = None
        try:
            p = subprocess.run(cmd, preexec_fn=limit, capture_output=True, text=True, timeout=args.pgmpy_timeout,
                               env={**os.environ, "OMP_NUM_THREADS": "1"})
            if p.returncode != 0:
                reason = "out of memory" if "MemoryError" in p.stderr or "memory" in p.stderr.lower() else \
                    f"failed ({p.stderr.strip().splitlines()[-1][:40] if p.stderr.strip() else p.returncode})"
        except subprocess.TimeoutExpired:
            reason = f"over {args.pgmpy_timeout:g} s"
        if not of.exists():
            return reason or "no result", 0, float("nan")
        z = np.load(of)
        times = z["times"]
        err = 0.0
        for key in z.files:
            if key != "times":
                b, vi = key[1:].split("_")
                err = max(err, float(np.abs(z[key] - singles[int(b)][names[int(vi)]]).max()))
    if len(times) == 0:
        return reason or "no result", 0, float("nan")
    return statistics.median(times), len(times), err


def bench_network(path, args):
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    bn = fgkin.read_bif(path)
    names = list(bn.variables)
    rng = np.random.default_rng(args.seed)
    sets = evidence_sets(bn, args.sets, args.observe, rng)
    seen = same_pattern(bn, sets, rng)
    row = {"net": path.name.split(".")[0], "V": len(names)}
    t = clock()
    try:
        fgkin.infer(bn, evidence_sets(bn, 1, args.observe, rng)[0], method="exact")
        # and a batch of new patterns: the shared program of the evidence-free cliques, where a batch takes it, is
        # built once per network like the elimination order (its kernels loaded from numba's cache)
        fgkin.infer(bn, batch_rows(bn, evidence_sets(bn, 3, args.observe, rng), args.batch_vars), method="exact")
    except fgkin.TableSizeError as exc:
        row["fgkin"] = f"refused ({str(exc)[:60]}...)"
        return row
    row["setup"] = clock() - t
    use_pa = not args.no_pyagrum and row["net"] not in args.skip_pyagrum.split(",")
    if use_pa:
        import pyagrum as gum

        gum.setNumberOfThreads(1)
        ie = gum.LazyPropagation(to_pyagrum(bn))
        t = clock()
        ie.makeInference()
        row["pa setup"] = clock() - t
    f1, p1, fs, ps, singles = [], [], [], [], []
    err = 0.0
    for b in range(len(sets)):
        for kind, s, ft, pt in (("new", sets[b], f1, p1), ("seen", seen[b], fs, ps)):
            order = ("f", "p") if b % 2 == 0 else ("p", "f")
            for who in order:
                if who == "f":
                    t = clock()
                    rf = fgkin_query(bn, names, s)
                    ft.append(clock() - t)
                elif use_pa:
                    t = clock()
                    rp = pyagrum_query(ie, names, s)
                    pt.append(clock() - t)
            if kind == "new":
                singles.append(rf)
            if use_pa:
                err = max(err, max_err(rf, rp, names))
    row["fgkin 1"], row["fgkin 1 mean"] = statistics.median(f1), statistics.fmean(f1)
    row["fgkin seen"] = statistics.median(fs)
    if use_pa:
        row["pyAgrum"], row["pyAgrum mean"] = statistics.median(p1), statistics.fmean(p1)
        row["pyAgrum seen"] = statistics.median(ps)
        row["err"] = err
    # batched vs single on the same sets: --batch-repeats rounds of fresh sets, each side twice in the order
    # B 1 1 B (or 1 B B 1: a drift of the machine's load within the round hits both alike), fgkin's per-pattern
    # plans dropped before each pass so every pass meets every pattern for the first time; in the first round,
    # then the same patterns at new states (plans cached)
    eng = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
    tot = {k: [] for k in ("B", "1", "B seen", "1 seen")}
    errb = 0.0
    for rnd in range(args.batch_repeats):
        fresh = evidence_sets(bn, args.batch_sets, args.observe, rng)
        rounds = (("", fresh), (" seen", same_pattern(bn, fresh, rng))) if rnd == 0 else (("", fresh),)
        for kind, sets_ in rounds:
            ev = batch_rows(bn, sets_, args.batch_vars)
            if kind:   # "plans cached": every pattern planned before the timed passes (a batch answers a pattern
                for s in sets_:   # it meets for the first time by the shared program, and plans it the next time)
                    fgkin_query(bn, names, s)
            spent = {"B": 0.0, "1": 0.0}
            for who in ("B", "1", "1", "B") if rnd % 2 == 0 else ("1", "B", "B", "1"):
                if not kind:
                    eng.forget()
                gc.collect()   # each pass starts with no garbage pending (a full collection here costs 0.1-0.3 s)
                t = clock()
                if who == "B":
                    m = fgkin.infer(bn, ev, method="exact").marginals
                    got = {n: m[n] for n in names}
                else:
                    ones = [fgkin_query(bn, names, s) for s in sets_]
                spent[who] += clock() - t
            for who, v in spent.items():
                tot[who + kind].append(v / 2)
            errb = max(errb, max(float(np.abs(got[n][b] - ones[b][n]).max()) for b in range(len(sets_))
                                 for n in names))
    for k, v in tot.items():
        row["batch " + k] = sum(v) / (len(v) * args.batch_sets)
    row["B / 1"] = statistics.median(b / o for b, o in zip(tot["B"], tot["1"]))
    row["B / 1 rounds"] = [b / o for b, o in zip(tot["B"], tot["1"])]
    row["B / 1 seen"] = sum(tot["B seen"]) / sum(tot["1 seen"])
    row["err B"] = errb
    if not args.no_pgmpy:
        row["pgmpy VE"], row["pgmpy n"], row["err pgmpy"] = run_pgmpy(path, sets, singles, names, args)
    return row


def fmt_ms(x):
    if isinstance(x, str):
        return x
    return "-" if x is None else f"{1e3 * x:,.2f}" if x < 0.1 else f"{1e3 * x:,.0f}"


def ratio(a, b):
    return f"{a / b:.2f}" if isinstance(a, float) and isinstance(b, float) and b > 0 else "-"


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--pgmpy-worker"]:
        pgmpy_worker(argv[1], argv[2], argv[3], float(argv[4]))
        return 0
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", type=int, default=20)
    ap.add_argument("--observe", type=float, default=0.1, help="fraction of the variables each set observes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nets", default="", help="comma-separated network names (default: all)")
    ap.add_argument("--batch-sets", type=int, default=10, help="evidence sets per batch")
    ap.add_argument("--batch-vars", choices=["observed", "all"], default="observed",
                    help="a batch gives the variables some set observes (hard states, -1 unobserved), or every "
                         "variable (likelihood rows, ones where unobserved)")
    ap.add_argument("--batch-repeats", type=int, default=3, help="rounds of --batch-sets fresh sets, batched vs single")
    ap.add_argument("--no-pyagrum", action="store_true")
    ap.add_argument("--skip-pyagrum", default="link", help="networks where pyAgrum runs out of memory")
    ap.add_argument("--clock", choices=["cpu", "wall"], default="cpu")
    ap.add_argument("--no-pgmpy", action="store_true")
    ap.add_argument("--pgmpy-budget", type=float, default=5.0, help="CPU seconds of pgmpy queries per network")
    ap.add_argument("--pgmpy-timeout", type=float, default=30.0, help="wall seconds before pgmpy's process is killed")
    ap.add_argument("--pgmpy-mem", type=float, default=3.0, help="GiB of address space for pgmpy's process")
    args = ap.parse_args(argv)
    files = repository()
    if args.nets:
        want = set(args.nets.split(","))
        files = [f for f in files if f.name.split(".")[0] in want]
    print(f"{args.sets} evidence sets per network, each observing {args.observe:.0%} of the variables; "
          f"batched: {args.batch_repeats} rounds of {args.batch_sets} sets; ms per query; setup in s")
    print("| network | vars | fgkin 1 | pyAgrum | 1 / pA | fgkin 1 seen | pyAgrum seen | seen / pA "
          "| 1 (batch's sets) | B | B / 1 (rounds) | B / 1 seen | B / pA | pgmpy VE | setup fgkin / pyAgrum (s) "
          "| err vs pyAgrum | err B vs 1 | err pgmpy |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in files:
        r = bench_network(f, args)
        if "fgkin 1" not in r:
            print(f"| {r['net']} | {r['V']} | {r.get('fgkin')} |", flush=True)
            continue
        pa = r.get("pyAgrum")
        pg = r.get("pgmpy VE", "not run")
        pg = fmt_ms(pg) + (f" ({r['pgmpy n']} sets)" if isinstance(pg, float) and r["pgmpy n"] < args.sets else "")
        pa_setup = f"{r['pa setup']:.2f}" if "pa setup" in r else "-"
        pa_none = "out of memory" if r["net"] in args.skip_pyagrum.split(",") and not args.no_pyagrum else "not run"
        rounds = r["B / 1 rounds"]
        spread = f" ({min(rounds):.2f}-{max(rounds):.2f})" if len(rounds) > 1 else ""
        print(f"| {r['net']} | {r['V']} | {fmt_ms(r['fgkin 1'])} | {fmt_ms(pa) if pa else pa_none} | "
              f"{ratio(r['fgkin 1'], pa)} | {fmt_ms(r['fgkin seen'])} | {fmt_ms(r.get('pyAgrum seen'))} | "
              f"{ratio(r['fgkin seen'], r.get('pyAgrum seen'))} | {fmt_ms(r['batch 1'])} | {fmt_ms(r['batch B'])} | "
              f"{r['B / 1']:.2f}{spread} | {r['B / 1 seen']:.2f} | {ratio(r['batch B'], r.get('pyAgrum mean'))} | "
              f"{pg} | {r['setup']:.2f} / {pa_setup} | {r.get('err', float('nan')):.1e} | {r['err B']:.1e} | "
              f"{r.get('err pgmpy', float('nan')):.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
