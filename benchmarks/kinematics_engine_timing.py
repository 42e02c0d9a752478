"""Predict time of the arm models, this checkout against another one (e.g. before a change), side by side.

Run:  git worktree add /tmp/fgkin_before <commit>   # or any copy of the older code
      python benchmarks/kinematics_engine_timing.py --before /tmp/fgkin_before [--rounds 3]

Each round runs every case once per checkout, alternating, in a fresh process
(numba's cache warm, the first call excluded); the table gives the median
predict time over rounds (ms for the whole batch of queries, 60,000 babbling
samples, 1,000 held-out poses inside the learned range) and the NRMSE, which
must agree. The machine is shared: compare the ratio within a round.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CASES = [("full", 15), ("full", 30), ("full", 50), ("markov", 25), ("decoupled", 50)]

CHILD = r"""
import json, sys, time, warnings
sys.path.insert(0, sys.argv[1])
import numpy as np
from fgkin_robots import ArmIK, PlanarArm, nrmse
warnings.simplefilter("ignore")
structure, K = sys.argv[2], int(sys.argv[3])
arm = PlanarArm()
train, test = arm.babble(60000, seed=0), arm.babble(1200, seed=1000)
m = ArmIK(K, structure).fit(train)
codes = (m.codes_ if structure == "full" else m.model_.codes_ if structure == "decoupled"
         else {c.name: c for c in m.model_.pose_codes_})
q = test[list(arm.pose)].to_numpy()
ok = np.all([(q[:, j] >= codes[c].low) & (q[:, j] <= codes[c].high) for j, c in enumerate(arm.pose)], axis=0)
q, truth = q[ok][:1000], test[list(arm.joints)].to_numpy()[ok][:1000]
m.predict(q[:5])
t = time.perf_counter()
p = np.asarray(m.predict(q))
print(json.dumps({"ms": 1e3 * (time.perf_counter() - t), "nrmse": list(100 * nrmse(truth, p))}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", required=True, help="path of the other checkout (its repository root)")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    here = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = {}
    for _ in range(args.rounds):
        for structure, K in CASES:
            for label, root in (("before", args.before), ("after", here)):
                out = subprocess.run([sys.executable, "-c", CHILD, root, structure, str(K)], capture_output=True,
                                     text=True, env=env, check=True).stdout.strip().splitlines()[-1]
                res.setdefault((structure, K, label), []).append(json.loads(out))
    print("| model | K | before ms | after ms | after / before | NRMSE % before | NRMSE % after |")
    print("|---|---|---|---|---|---|---|")
    for structure, K in CASES:
        b, a = res[(structure, K, "before")], res[(structure, K, "after")]
        med = lambda r: sorted(x["ms"] for x in r)[len(r) // 2]
        ratio = sorted(y["ms"] / x["ms"] for x, y in zip(b, a))[len(a) // 2]
        fmt = lambda r: " / ".join(f"{e:.3f}" for e in r[0]["nrmse"])
        print(f"| {structure} | {K} | {med(b):.0f} | {med(a):.0f} | {ratio:.2f} | {fmt(b)} | {fmt(a)} |", flush=True)


if __name__ == "__main__":
    main()
