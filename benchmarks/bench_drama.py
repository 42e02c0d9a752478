"""DRAMA on the figure-eight recordings: learning time of one on-line pass, reproduction error, perturbations.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_drama.py [--repeats 5]``

Prints three tables:

1. time of ``fit`` (one pass over 6 repetitions at 100 Hz), for repetitions of about 3 s and of about
   10 s, median of ``--repeats`` runs after one warm-up, beside the mean-trajectory baseline on the same
   data; ``generate`` (rehearsal and 3-10 s of simulated arm at 1 kHz), first call (numba compile or
   cache load) and median;
2. NRMSE of DRAMA's reproduction against the mean demonstration, and (the learners' ``score``) the
   mean NRMSE against each demonstration of DRAMA and of the mean baseline, beside the spread of the
   demonstrations around their mean, and the share of DRAMA's samples inside the demonstrations'
   pointwise envelope (min..max);
3. the paper's two perturbations scaled to the arm: largest deviation and recovery time to within 5%.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fgkin_robots.drama.data import figure_eight  # noqa: E402
from fgkin_robots.drama.learner import DRAMA, paper_perturbations  # noqa: E402
from fgkin_robots.dynamics import HumanArm  # noqa: E402
from fgkin_robots.sequences import MeanTrajectory, trajectory_nrmse  # noqa: E402


def _median_time(f, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    print("1. learning time (one pass, 6 repetitions, 100 Hz)")
    print(f"{'data':<28}{'samples':>9}{'DRAMA fit (s)':>15}{'mean fit (s)':>14}{'gen first (s)':>15}{'gen (s)':>9}")
    fitted = {}
    for label, period in (("6 x ~3 s eights", 2.0), ("6 x ~10 s eights", 9.0)):
        f = figure_eight(period=period)
        n = sum(f.demos.lengths)
        DRAMA().fit(f.demos)  # warm-up (imports)
        t_fit = _median_time(lambda f=f: DRAMA().fit(f.demos), args.repeats)
        t_mean = _median_time(lambda f=f: MeanTrajectory().fit(f.demos), args.repeats)
        m = DRAMA().fit(f.demos)
        t0 = time.perf_counter()
        m.generate()
        t_first = time.perf_counter() - t0
        t_gen = _median_time(m.generate, max(1, args.repeats // 2))
        print(f"{label:<28}{n:>9}{t_fit:>15.4f}{t_mean:>14.4f}{t_first:>15.3f}{t_gen:>9.3f}")
        fitted[label] = (f, m)
    print("\n2. reproduction (SFE, SAA, EB): NRMSE, fraction of each range")
    print(f"{'data':<28}{'DRAMA vs mean demo':>20}{'DRAMA score':>13}{'mean-baseline score':>21}"
          f"{'demos vs mean demo: mean':>26}{'min':>7}{'max':>7}{'DRAMA in envelope':>19}")
    for label, (f, m) in fitted.items():
        act = [i for i in range(m.n_dims_) if m.active_[i]]
        g = m.generate()
        n = len(g)
        ref = f.demos.mean(n)[:, act]
        gen = g[list(m.dims_)].to_numpy()[:, act]
        s = g["phase"].to_numpy()

        def score(traj, f=f, s=s, act=act):
            errs = []
            for i, a in enumerate(f.demos):
                pred = np.column_stack([np.interp(f.demos.phase(i), s, traj[:, j]) for j in range(len(act))])
                errs.append(trajectory_nrmse(a[:, act], pred))
            return float(np.mean(errs))

        base = MeanTrajectory().fit(f.demos).generate(n)[list(m.dims_)].to_numpy()[:, act]
        r = f.demos.resample(n)[:, :, act]
        spread = [trajectory_nrmse(ref, d) for d in r]
        inside = np.mean((gen >= r.min(axis=0)) & (gen <= r.max(axis=0)))
        print(f"{label:<28}{trajectory_nrmse(ref, gen):>20.3f}{score(gen):>13.3f}{score(base):>21.3f}"
              f"{np.mean(spread):>26.3f}{np.min(spread):>7.3f}{np.max(spread):>7.3f}{100 * inside:>18.0f}%")
    print("\n3. perturbation during rehearsal (6 x ~3 s data), vertical force at the hand, onset 1.0 s")
    print(f"{'force (N)':>10}{'duration (s)':>14}{'max dev SFE/SAA/EB (rad)':>28}{'max dev (% range)':>19}"
          f"{'recovery (s)':>14}")
    f, m = fitted["6 x ~3 s eights"]
    act = [i for i in range(m.n_dims_) if m.active_[i]]
    base = m.rehearse()
    span = np.ptp(base["q"][:, act], axis=0)
    for p in paper_perturbations(HumanArm(), onset=1.0):
        r = m.rehearse(p)
        dev = np.abs(r["q"][:, act] - base["q"][:, act])
        rel = dev / span
        end = p.onset + p.duration
        bad = np.flatnonzero((rel.max(axis=1) > 0.05) & (r["t"] >= end))
        rec = r["t"][bad[-1] + 1] - end if len(bad) else 0.0
        print(f"{p.force:>10.1f}{p.duration:>14.1f}{'/'.join(f'{d:.3f}' for d in dev.max(axis=0)):>28}"
              f"{100 * rel.max():>19.0f}{rec:>14.3f}")


if __name__ == "__main__":
    main()
