"""Batched against single exact queries on one BN-repository network, pass by pass: CPU time (user and
system), minor page faults and where the time goes (plans, programs, the numba kernels, the shared program).

Run:  OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python benchmarks/bn_batch_passes.py munin [--passes 5] [--seen]

``--sets`` evidence sets (each observing its own random 10% of the variables, forward-sampled states) are
answered in one call (B) and one set per call (1), alternately B 1 1 B / 1 B B 1, each pass after a garbage
collection. Fresh (default): the per-pattern plans are dropped before every pass (``JunctionEngine.forget``),
so every pass meets every pattern for the first time; ``--seen``: the plans are built once before the passes
and kept. Prints each pass and the medians; the medians' ratio B / 1 is the batch's cost per query relative
to single calls. Needs pgmpy (which ships the BIF files).
"""

from __future__ import annotations

import argparse
import gc
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bn import batch_rows, evidence_sets, fgkin_query, repository  # noqa: E402

import fgkin  # noqa: E402
from fgkin import _jtree_kernel, jtree  # noqa: E402

PARTS = {"plan": (jtree.JunctionEngine, "_build_plan"), "program": (_jtree_kernel, "build_program"),
         "kernel": (_jtree_kernel.Program, "run"), "shared": (_jtree_kernel.Program, "run_rows"),
         "numpy": (jtree.JunctionEngine, "run")}


def timed_parts(spent):
    """Wrap the parts of an exact query so that their CPU time adds up in ``spent`` (name -> seconds)."""
    for name, (owner, attr) in PARTS.items():
        f = getattr(owner, attr)

        def wrapper(*a, _f=f, _name=name, **k):
            t = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                spent[_name] = spent.get(_name, 0.0) + time.process_time() - t
        setattr(owner, attr, wrapper)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("net")
    ap.add_argument("--sets", type=int, default=10)
    ap.add_argument("--passes", type=int, default=5, help="rounds of B 1 1 B (or 1 B B 1)")
    ap.add_argument("--seen", action="store_true", help="plans cached before the passes")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    path = next((p for p in repository() if p.name.split(".")[0] == args.net), None)
    if path is None:
        sys.exit(f"no network {args.net!r} in the BN repository")
    bn = fgkin.read_bif(path)
    names = list(bn.variables)
    rng = np.random.default_rng(args.seed)
    warm = evidence_sets(bn, 3, 0.1, rng)
    fgkin.infer(bn, warm[0], method="exact")
    fgkin.infer(bn, batch_rows(bn, warm), method="exact")   # kernels loaded, the shared program built
    eng = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
    static = eng.plans.get(("static", None, True))
    print(f"{args.net}: {eng.n_vars} variables; evidence-free cliques {eng.tree.total_cells:,} cells"
          + (f", the shared program's workspace {static.w_size:,} ({static.w_size / eng.n_vars:,.0f} per variable)"
             if static is not None else ", no shared program (a batch plans every pattern)"))
    sets = evidence_sets(bn, args.sets, 0.1, rng)
    ev = batch_rows(bn, sets)
    eng.forget()
    if args.seen:
        for s in sets:
            fgkin_query(bn, names, s)
    spent = {}
    timed_parts(spent)
    rows = {"B": [], "1": []}
    n = args.sets
    for rnd in range(args.passes):
        for who in ("B", "1", "1", "B") if rnd % 2 == 0 else ("1", "B", "B", "1"):
            if not args.seen:
                eng.forget()
            gc.collect()
            spent.clear()
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            if who == "B":
                m = fgkin.infer(bn, ev, method="exact").marginals
                [m[v] for v in names]
            else:
                [fgkin_query(bn, names, s) for s in sets]
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            row = dict(user=(r1.ru_utime - r0.ru_utime) / n, sys=(r1.ru_stime - r0.ru_stime) / n,
                       faults=(r1.ru_minflt - r0.ru_minflt), **{k: v / n for k, v in spent.items()})
            rows[who].append(row)
            parts = " ".join(f"{k} {1e3 * row.get(k, 0.0):.2f}" for k in PARTS if k in row)
            print(f"{who}  user {1e3 * row['user']:7.2f}  sys {1e3 * row['sys']:6.2f} ms/query  "
                  f"faults {row['faults']:6d}  ({parts})", flush=True)
    med = {w: statistics.median(r["user"] + r["sys"] for r in rs) for w, rs in rows.items()}
    flt = {w: statistics.median(r["faults"] for r in rs) for w, rs in rows.items()}
    print(f"{args.net}, {'seen' if args.seen else 'fresh'} patterns, {n} sets, {args.passes} rounds: "
          f"CPU ms per query, median: B {1e3 * med['B']:.2f}, 1 {1e3 * med['1']:.2f}, B / 1 {med['B'] / med['1']:.2f}; "
          f"page faults per pass, median: B {flt['B']:.0f}, 1 {flt['1']:.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
