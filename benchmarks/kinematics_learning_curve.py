"""IK NRMSE against the amount of babbling: the factor graphs beside the kNN baseline.

Run:  python benchmarks/kinematics_learning_curve.py [--sizes 5000 20000 200000]

Same robots, models and metric as ``fgkin-bench`` (NRMSE in % of each
target's range, mean over the three targets), one fixed set of 2,000 held-out
queries per robot, restricted to poses inside the range of the smallest
training set so every model can answer all of them.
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
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000, 50000, 200000])
    args = ap.parse_args(argv)
    robots = {  # name -> robot, {column: model factory}, inputs, outputs
        "omnibot": (Omnibot(), {"fg K=30": lambda: OmnibotIK(30), "fg K=50": lambda: OmnibotIK(50)},
                    Omnibot.body, Omnibot.wheels),
        "arm": (PlanarArm(), {"fg K=30": lambda: ArmIK(30, "decoupled"), "fg K=50": lambda: ArmIK(50, "decoupled"),
                              "fg K=50 +fk": lambda: ArmIK(50, "decoupled", refine=3)},
                PlanarArm.pose, PlanarArm.joints),
    }
    print("| robot | n_train | fg K=30 | fg K=50 | fg K=50 +fk | kNN |")
    print("|---|---|---|---|---|---|")
    for name, (robot, models, ins, outs) in robots.items():
        smallest = robot.babble(min(args.sizes), seed=0)
        test = _inside(robot.babble(3000, seed=1000), smallest, ins, 2000)
        truth, query = test[list(outs)].to_numpy(), test[list(ins)].to_numpy()
        for n in args.sizes:
            train = robot.babble(n, seed=0)
            errs = {c: nrmse(truth, make().fit(train).predict(query)).mean() * 100 for c, make in models.items()}
            errs["kNN"] = nrmse(truth, KNNRegressor(ins, outs).fit(train).predict(query)).mean() * 100
            cells = [f"{errs[c]:.2f}" if c in errs else "-" for c in ("fg K=30", "fg K=50", "fg K=50 +fk", "kNN")]
            print(f"| {name} | {n} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
