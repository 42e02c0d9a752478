"""IK NRMSE (and, for the arm, end-effector position error) against the amount of babbling:
the factor graphs beside the kNN baseline and the kNN refined on the learned forward model.

Run:  python benchmarks/kinematics_learning_curve.py [--sizes 5000 20000 200000]

Same robots, models and metric as ``fgkin-bench`` (NRMSE in % of each
target's range, mean over the three targets), one fixed set of 2,000 held-out
queries per robot, restricted to poses inside the range of the smallest
training set so every model can answer all of them. For the arm a second
table gives the end-effector position RMSE (cm) of the answers through the
analytic forward kinematics.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from fgkin_robots import Omnibot, PlanarArm  # noqa: E402
from fgkin_robots.metrics import nrmse  # noqa: E402
from fgkin_robots.models import ArmIK, KNNRegressor, OmnibotIK  # noqa: E402


def _inside(test, train, columns, n):
    keep = np.all([(test[c] >= train[c].min()) & (test[c] <= train[c].max()) for c in columns], axis=0)
    return test[keep].iloc[:n]


def main(argv=None):
    import warnings

    from fgkin_robots.bench import pose_errors
    from fgkin_robots.models import OutOfRangeWarning
    from fgkin_robots.refine import refine_on

    warnings.simplefilter("ignore", OutOfRangeWarning)
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000, 50000, 200000])
    ap.add_argument("--robots", nargs="+", default=["omnibot", "arm"])
    args = ap.parse_args(argv)
    robots = {  # name -> robot, {column: model factory}, inputs, outputs
        "omnibot": (Omnibot(), {"fg K=30": lambda: OmnibotIK(30), "fg K=50": lambda: OmnibotIK(50)},
                    Omnibot.body, Omnibot.wheels),
        "arm": (PlanarArm(), {"fg K=30": lambda: ArmIK(30, "decoupled"), "fg K=50": lambda: ArmIK(50, "decoupled"),
                              "fg K=50 +fk": lambda: ArmIK(50, "decoupled", refine=3)},
                PlanarArm.pose, PlanarArm.joints),
    }
    cols = ("fg K=30", "fg K=50", "fg K=50 +fk", "kNN", "kNN+fk")
    print("| robot | n_train | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    pos_rows = []
    for name in args.robots:
        robot, models, ins, outs = robots[name]
        smallest = robot.babble(min(args.sizes), seed=0)
        test = _inside(robot.babble(3000, seed=1000), smallest, ins, 2000)
        truth, query = test[list(outs)].to_numpy(), test[list(ins)].to_numpy()
        for n in args.sizes:
            train = robot.babble(n, seed=0)
            preds = {c: np.asarray(make().fit(train).predict(query)) if c != "fg K=50 +fk" else None
                     for c, make in models.items()}
            if name == "arm":
                ref = models["fg K=50 +fk"]().fit(train)
                preds["fg K=50 +fk"] = np.asarray(ref.predict(query))
            knn = np.asarray(KNNRegressor(ins, outs).fit(train).predict(query))
            preds["kNN"] = knn
            if name == "arm":
                preds["kNN+fk"] = refine_on(ref.forward_, knn, query, 3, low=ref._refine_low())[0]
            errs = {c: nrmse(truth, p).mean() * 100 for c, p in preds.items() if p is not None}
            print(f"| {name} | {n} | " + " | ".join(f"{errs[c]:.2f}" if c in errs else "-" for c in cols) + " |",
                  flush=True)
            if name == "arm":
                pos_rows.append((n, {c: pose_errors(query, p)[0] for c, p in preds.items()}))
    if pos_rows:
        print("\n| arm: position RMSE cm | n_train | " + " | ".join(cols) + " |")
        print("|---" * (len(cols) + 2) + "|")
        for n, pe in pos_rows:
            print(f"| arm | {n} | " + " | ".join(f"{pe[c]:.3f}" if c in pe else "-" for c in cols) + " |")


if __name__ == "__main__":
    main()
