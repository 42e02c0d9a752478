"""File size and time of fgkin.save / fgkin.load next to pickle for the arm's IK models.

Run: OMP_NUM_THREADS=1 python benchmarks/persist_size.py [--n-train 200000] [--ks 30 50]
Prints one row per model: pickle's size (protocol 5, after a predict, as a user would pickle it), the
fgkin file's size, and the median save / load times of 3 runs; every loaded model's predictions are
checked to equal the original's.
"""

from __future__ import annotations

import argparse
import os
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np

import fgkin
from fgkin_robots import ArmIK, PlanarArm


def median_time(fn, repeats=3):
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-train", type=int, default=200_000)
    ap.add_argument("--ks", type=int, nargs="+", default=[30, 50])
    args = ap.parse_args(argv)
    arm = PlanarArm()
    train = arm.babble(args.n_train, seed=0)
    q = arm.babble(500, seed=1)[list(arm.pose)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for K in args.ks:
            for label, kw in (("decoupled", dict(structure="decoupled")), ("full", dict(structure="full")),
                              ("decoupled refine=3", dict(structure="decoupled", refine=3))):
                m = ArmIK(n_states=K, **kw).fit(train)
                before = m.predict(q).to_numpy()
                pk = Path(tmp) / "m.pkl"
                pk.write_bytes(pickle.dumps(m, protocol=5))
                path = Path(tmp) / "m.fgz"
                t_save, _ = median_time(lambda: fgkin.save(m, path))
                t_load, m2 = median_time(lambda: fgkin.load(path))
                assert np.array_equal(before, m2.predict(q).to_numpy()), "loaded model predicts differently"
                rows.append((label, K, os.path.getsize(pk) / 1e6, os.path.getsize(path) / 1e6, t_save, t_load))
    print(f"ArmIK from {args.n_train:,} babbling samples (sizes in MB, times in s)")
    print("| model | K | pickle MB | fgkin MB | fgkin / pickle | save s | load s |")
    print("|---|---|---|---|---|---|---|")
    for label, K, p, f, ts, tl in rows:
        print(f"| {label} | {K} | {p:.1f} | {f:.1f} | {f / p:.2f} | {ts:.2f} | {tl:.2f} |")


if __name__ == "__main__":
    main()
