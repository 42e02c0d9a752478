"""EM per iteration on ALARM: this checkout against another one (e.g. an older commit), side by side.

Run:  git worktree add /tmp/em_old 462d7d2
      python benchmarks/bench_em_trees.py --other /tmp/em_old [--rounds 6] [--iters 5]

The data (ALARM forward samples, 30% of values hidden, or two latent
variables with ``--latent``) are drawn once here and handed to both trees.
Each round runs one subprocess per tree (PYTHONPATH set to that tree; the
order alternates round by round), which warms up (numba compile / cache load,
one EM iteration) and then times ``EM(max_iter=iters, tol=0).fit`` twice; a
tree's time for the round is the faster of the two divided by ``iters``. The
table gives the median over rounds of each tree's seconds per iteration and
the median of the per-round ratios. BLAS pinned to one thread.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

CHILD = r"""
import json, sys, time, warnings
import numpy as np, pandas as pd
import fgkin
warnings.filterwarnings("ignore")
alarm, data, iters = sys.argv[1], sys.argv[2], int(sys.argv[3])
d = np.load(data, allow_pickle=False)
df = pd.DataFrame(d["values"], columns=[str(c) for c in d["columns"]])
kids = [str(k) for k in d["kids"]]
true = fgkin.read_fg(alarm)

def fit(n):
    start = true.copy()
    groups = []
    for i, (f, child) in enumerate(zip(true.factors, kids)):
        start.set_factor_values(i, np.ones_like(f.values))
        groups.append(fgkin.SharedGroup([(i, [child] + [v for v in f.variables if v != child])], 1, 0.0))
    em = fgkin.EM(start, groups, max_iter=n, tol=0.0, progress=False)
    t = time.perf_counter()
    em.fit(df)
    return time.perf_counter() - t, float(em.log_likelihoods_[-1])

fit(1)
times, ll = [], None
for _ in range(2):
    t, ll = fit(iters)
    times.append(t)
print(json.dumps({"per_iter": min(times) / iters, "ll": ll, "file": fgkin.__file__}))
"""


def run_tree(tree, alarm, data, iters):
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", CHILD, alarm, data, str(iters)], env=env, capture_output=True,
                         text=True, check=True, cwd=tempfile.gettempdir())
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert Path(res["file"]).resolve().is_relative_to(Path(tree).resolve()), res["file"]
    return res


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--other", required=True, help="the other checkout (a git worktree of an older commit)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--latent", action="store_true", help="variables 15 and 30 latent instead of 30%% hidden")
    ap.add_argument("--alarm", default=str(ROOT.parent / "shared" / "data" / "libdai" / "alarm.fg"))
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from bench_learning import alarm_setup

    hidden, latent = (0.0, ("15", "30")) if args.latent else (0.3, ())
    true, kids, df = alarm_setup(args.alarm, args.samples, hidden, latent=latent)
    trees = {"this": ROOT, "other": Path(args.other)}
    per = {k: [] for k in trees}
    ratio = []
    with tempfile.TemporaryDirectory() as tmp:
        data = str(Path(tmp) / "alarm.npz")
        np.savez(data, values=df.to_numpy(float), columns=np.array(df.columns, dtype=str),
                 kids=np.array(kids, dtype=str))
        lls = {k: run_tree(t, args.alarm, data, 1)["ll"] for k, t in trees.items()}   # warm both numba caches
        for r in range(args.rounds):
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            got = {k: run_tree(trees[k], args.alarm, data, args.iters) for k in order}
            for k in trees:
                per[k].append(got[k]["per_iter"])
            ratio.append(got["this"]["per_iter"] / got["other"]["per_iter"])
            lls = {k: got[k]["ll"] for k in trees}
    case = f"ALARM, {args.samples} samples, " + ("variables 15, 30 latent" if args.latent else "30% hidden")
    print(f"EM per iteration, {case}; {args.rounds} rounds x best of 2 fits of {args.iters} iterations; "
          f"log-likelihood after them: this {lls['this']:.6f}, other {lls['other']:.6f}")
    print("| tree | s / iteration (median) |\n|---|---|")
    for k, t in trees.items():
        print(f"| {k} ({t}) | {statistics.median(per[k]):.4f} |")
    print(f"\nthis / other: median of per-round ratios {statistics.median(ratio):.3f} "
          f"(range {min(ratio):.3f}-{max(ratio):.3f})")


if __name__ == "__main__":
    main()
