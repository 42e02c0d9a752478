"""Fit and predict time of the kinematic models, this checkout against another one (e.g. before a change).

Run:  git worktree add /tmp/fgkin_before <commit>   # or any copy of the older code
      python benchmarks/kinematics_engine_timing.py --before /tmp/fgkin_before [--rounds 3] [--fits 1]
             [--cases markov:25,...]

Each round runs every case once per checkout, alternating (which checkout goes
first alternates too), each in a fresh process with ``OMP_NUM_THREADS=1`` and
numba's cache warm (a small fit and predict first, so compile and cache load
are excluded). ``fit`` is the fit on 60,000 babbling samples (the median of ``--fits`` fits in the
process, default 1); ``first`` the
first predict of 5 poses after it (what a fitted model still builds lazily,
e.g. a compiled graph); ``predict`` the median of 3 predicts of 1,000 held-out
poses inside the learned range. The Markov-chain IK runs with the same
settings in both checkouts: ``markov`` the old defaults (40 pose neurons, joint
width 0.6), ``markov46`` the new ones (46, 1.0). The table gives the medians over rounds and the
median of the per-round ratios (after / before); the NRMSE of both checkouts
must agree. The machine may be shared: compare ratios within a round.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CASES = [("full", 15), ("full", 30), ("full", 50), ("markov", 25), ("markov46", 25), ("decoupled", 50),
         ("decoupled+fk", 50), ("omnibot", 50), ("omnibot+fk", 50)]

CHILD = r"""
import json, sys, time, warnings
sys.path.insert(0, sys.argv[1])
import numpy as np
from fgkin_robots import ArmIK, Omnibot, OmnibotIK, PlanarArm, nrmse
from fgkin_robots.markov import MarkovChainIK
warnings.simplefilter("ignore")
structure, K, n_fits = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
if structure.startswith("markov"):   # the same settings in both checkouts: the old defaults, or 46 pose neurons
    robot = PlanarArm()
    ins, outs = robot.pose, robot.joints
    kw = dict(pose_states=40, width_factor=0.6) if structure == "markov" else dict(pose_states=46, width_factor=1.0)
    make = lambda: MarkovChainIK(K, **kw)
elif structure.startswith("omnibot"):
    robot = Omnibot()
    ins, outs = robot.body, robot.wheels
    make = lambda: OmnibotIK(K, refine=2 if structure.endswith("+fk") else 0)
else:
    robot = PlanarArm()
    ins, outs = robot.pose, robot.joints
    make = lambda: ArmIK(K, structure.split("+")[0], refine=3 if structure.endswith("+fk") else 0)
train, test = robot.babble(60000, seed=0), robot.babble(1200, seed=1000)
q, truth = test[list(ins)].to_numpy(), test[list(outs)].to_numpy()
small = make().fit(train.iloc[:3000])      # compile / load numba's cache outside the timings
small.predict(q[:5])
fits = []
for _ in range(n_fits):
    t = time.perf_counter()
    m = make().fit(train)
    fits.append(time.perf_counter() - t)
fit = sorted(fits)[len(fits) // 2]
t = time.perf_counter()
m.predict(q[:5])
first = time.perf_counter() - t
p = np.asarray(m.predict(q))
ok = np.all(np.isfinite(p), axis=1)      # rows outside the learned range are NaN in both checkouts' answers
q, truth = q[ok][:1000], truth[ok][:1000]
ts = []
for _ in range(3):
    t = time.perf_counter()
    p = np.asarray(m.predict(q))
    ts.append(time.perf_counter() - t)
print(json.dumps({"fit": fit, "first": first, "predict": sorted(ts)[1], "nrmse": list(100 * nrmse(truth, p))}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", required=True, help="path of the other checkout (its repository root)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--fits", type=int, default=1, help="fits per process (their median is the fit time)")
    ap.add_argument("--cases", default=None, help="comma-separated structure:K (default: all), e.g. markov:25")
    args = ap.parse_args(argv)
    cases = CASES if args.cases is None else [(c.split(":")[0], int(c.split(":")[1])) for c in args.cases.split(",")]
    here = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)     # each child puts its own checkout first on sys.path
    res = {}
    for r in range(args.rounds):
        for structure, K in cases:
            order = (("before", args.before), ("after", here))
            for label, root in (order if r % 2 == 0 else order[::-1]):
                run = subprocess.run([sys.executable, "-c", CHILD, root, structure, str(K), str(args.fits)],
                                     capture_output=True, text=True, env=env, check=True)
                out = run.stdout.strip().splitlines()[-1]
                res.setdefault((structure, K, label), []).append(json.loads(out))
    med = lambda xs: sorted(xs)[len(xs) // 2]
    print("| model | K | fit s before | after | ratio | first predict ms before | after | predict ms before | after "
          "| ratio | NRMSE % before | NRMSE % after |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for structure, K in cases:
        b, a = res[(structure, K, "before")], res[(structure, K, "after")]
        ratio = lambda key: med([y[key] / x[key] for x, y in zip(b, a)])
        fmt = lambda r: " / ".join(f"{e:.3f}" for e in r[0]["nrmse"])
        print(f"| {structure} | {K} | {med([x['fit'] for x in b]):.2f} | {med([x['fit'] for x in a]):.2f} | "
              f"{ratio('fit'):.2f} | {1e3 * med([x['first'] for x in b]):.0f} | "
              f"{1e3 * med([x['first'] for x in a]):.0f} | {1e3 * med([x['predict'] for x in b]):.0f} | "
              f"{1e3 * med([x['predict'] for x in a]):.0f} | {ratio('predict'):.2f} | {fmt(b)} | {fmt(a)} |",
              flush=True)


if __name__ == "__main__":
    main()
