"""The Markov-chain arm IK (Fig. 8, Algorithm 1) at K = 25: what limits theta2, and the bar on three seeds.

Run:  python benchmarks/kinematics_markov.py choices [FIRST]   # candidates (from number FIRST) on the validation split
      python benchmarks/kinematics_markov.py seeds      # the chosen model as fgkin-bench runs it, seeds 0, 1, 2
      python benchmarks/kinematics_markov.py resolution # joint neurons K against pose neurons, same split
      python benchmarks/kinematics_markov.py fine       # K = 6, 120 pose neurons against kNN, seeds 0, 1, 2

``choices``: pose-grid resolution (``pose_states``), pose and joint code
widths (spacings) and the decoder, each changed alone from the default, fitted
on independent babbling (seed 5, 200,000 samples, 2,000 held out, the same
split as ``benchmarks/kinematics_choices.py``): NRMSE % per joint, the
end-effector position RMSE (cm) and Algorithm 1's median iterations.
``seeds``: ``ArmIK(25, "markov")`` learned from fgkin-bench's babbling
(200,000 samples, seed s) on its 2,000 held-out poses (seed s + 1000).
``resolution``: on the validation split of ``choices``, fewer joint neurons K for more pose neurons Z
(each pair factor has Z^3 K^2 cells, at most 2^26): the pose grid limits the answer, not the joint codes.
``fine``: ``ArmIK(6, "markov", pose_states=120)`` (fgkin-bench's ``fg-markov-z120``) and the kNN as in ``seeds``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from fgkin_robots import ArmIK, PlanarArm  # noqa: E402
from fgkin_robots.bench import pose_errors  # noqa: E402
from fgkin_robots.metrics import nrmse  # noqa: E402
from fgkin_robots.models import rows_in_range  # noqa: E402

ARM = PlanarArm()
CANDIDATES = [  # each changed alone from the old default (40 pose neurons, widths 0.5 and 0.6), then together
    dict(pose_states=40, width_factor=0.6), dict(pose_states=46, width_factor=0.6),
    dict(pose_states=30, width_factor=0.6), dict(pose_states=40, width_factor=0.6, pose_width_factor=0.35),
    dict(pose_states=40, width_factor=0.6, pose_width_factor=0.75), dict(pose_states=40, width_factor=1.0),
    dict(pose_states=40, width_factor=0.6, decode="local"), dict(pose_states=40, width_factor=1.5),
    dict(pose_states=46, width_factor=1.0), dict(pose_states=46, width_factor=1.5)]


def _score(m, frame):
    inside = rows_in_range({c.name: c for c in m.model_.pose_codes_}, frame, ARM.pose)
    q, truth = frame.loc[inside, list(ARM.pose)].to_numpy(), frame.loc[inside, list(ARM.joints)].to_numpy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pred, info = m.predict(q, return_info=True)
    return 100 * nrmse(truth, pred), pose_errors(q, pred)[0], np.median(info["n_iter"])


def choices(first=0):
    df = ARM.babble(200_000, seed=5)
    perm = np.random.default_rng(0).permutation(len(df))
    val, train = df.iloc[perm[:2000]], df.iloc[perm[2000:]]
    print("| change from the default | theta1 | theta2 | theta3 | position RMSE cm | median iterations |")
    print("|---|---|---|---|---|---|")
    for kw in CANDIDATES[first:]:
        err, pos, it = _score(ArmIK(25, "markov", **kw).fit(train), val)
        label = ", ".join(f"{k}={v}" for k, v in kw.items()) or "default"
        print(f"| {label} | " + " | ".join(f"{e:.2f}" for e in err) + f" | {pos:.2f} | {it:.0f} |", flush=True)


def seeds(kw=None):
    print("| seed | theta1 | theta2 | theta3 | position RMSE cm |")
    print("|---|---|---|---|---|")
    for s in (0, 1, 2):
        m = ArmIK(25, "markov", **(kw or {})).fit(ARM.babble(200_000, seed=s))
        err, pos, _ = _score(m, ARM.babble(2000, seed=s + 1000))
        print(f"| {s} | " + " | ".join(f"{e:.2f}" for e in err) + f" | {pos:.2f} |", flush=True)


def fine():
    from fgkin_robots import KNNRegressor

    print("| seed | model | theta1 | theta2 | theta3 | position RMSE cm |")
    print("|---|---|---|---|---|---|")
    for s in (0, 1, 2):
        train, test = ARM.babble(200_000, seed=s), ARM.babble(2000, seed=s + 1000)
        q, truth = test[list(ARM.pose)].to_numpy(), test[list(ARM.joints)].to_numpy()
        for name, m in (("K=6, 120 pose neurons", ArmIK(6, "markov", pose_states=120)),
                        ("knn", KNNRegressor(ARM.pose, ARM.joints))):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pred = np.asarray(m.fit(train).predict(q))
            ok = np.all(np.isfinite(pred), axis=1)
            err = 100 * nrmse(truth[ok], pred[ok])
            print(f"| {s} | {name} | " + " | ".join(f"{e:.2f}" for e in err) + f" | {pose_errors(q, pred)[0]:.3f} |",
                  flush=True)


def resolution():
    df = ARM.babble(200_000, seed=5)
    perm = np.random.default_rng(0).permutation(len(df))
    val, train = df.iloc[perm[:2000]], df.iloc[perm[2000:]]
    print("| joint neurons K | pose neurons | theta1 | theta2 | theta3 | position RMSE cm | median iterations |")
    print("|---|---|---|---|---|---|---|")
    for K, Z in ((25, 46), (20, 55), (15, 64), (12, 74), (10, 86), (8, 100), (6, 120), (5, 135), (4, 150)):
        err, pos, it = _score(ArmIK(K, "markov", pose_states=Z).fit(train), val)
        print(f"| {K} | {Z} | " + " | ".join(f"{e:.2f}" for e in err) + f" | {pos:.3f} | {it:.0f} |", flush=True)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "choices"
    if what == "resolution":
        resolution()
    elif what == "fine":
        fine()
    else:
        choices(int(sys.argv[2]) if len(sys.argv) > 2 else 0) if what == "choices" else seeds()
