"""The figures behind two modelling choices of fgkin_robots, as the README and
the docstrings quote them.

Run:  python benchmarks/kinematics_choices.py

1. Output tuning widths of the star IK models, on a validation split of
   independent babbling (seed 5, 200,000 samples, 2,000 held out): mean NRMSE
   in % for each candidate width (in spacings of the output code).
2. Fig. 7c's full arm model at K = 50 learned from 200,000 vs 600,000
   samples, on fgkin-bench's 2,000 held-out queries (seed 1000).
3. The IK refined on the learned forward model (``ArmIK(refine=...)``,
   ``OmnibotIK(refine=...)``), on the same validation split as 1: mean NRMSE
   in % for the forward model's input tuning width (spacings; its output
   codes 2.5 spacings at K = 50) and the number of Gauss-Newton steps.
4. The refined arm model (K = 50) on fgkin-bench's hold-averaged babbling
   (40,000 commands held 100 samples, the middle half averaged) at 0% and
   15% noise, every width chosen on a validation split of that data: whether
   it keeps the noise bar (15% within 2x of 0%) that the unrefined model keeps.
5. (``python benchmarks/kinematics_choices.py forward``, alone) the learned
   arm forward model's own end-effector error on the validation split of 1:
   the floor of the refined IK's position error (refinement solves the
   learned forward model, not the arm), for K, joint width and pose width.
6. (``python benchmarks/kinematics_choices.py local``, alone) the refinement on the babbling itself
   (``ArmIK(refine_model="local")``, :class:`fgkin_robots.refine.LocalLinearModel`) on the
   validation split of 1: the local fit's own end-effector error at the true joints (its floor) for
   the number of neighbours, and the position RMSE of the decoupled K = 50 BP answer and of the kNN
   answer after 1-4 steps of at most 4% / 8% of each joint's range.
7. (``python benchmarks/kinematics_choices.py decoding``, alone) where the BP answers' position error
   comes from, on the validation split of 1: the decoupled model (K = 15, 30, 50) and the Markov chain
   (K = 25) with each readout of the joints' beliefs (peak, local mean, posterior mean), position RMSE / max (cm).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fgkin_robots import ArmIK, Omnibot, OmnibotIK, PlanarArm  # noqa: E402
from fgkin_robots.metrics import nrmse  # noqa: E402
from fgkin_robots.models import StarModel, rows_in_range  # noqa: E402

CANDIDATES = {  # robot -> input width, {K: output widths}
    "omnibot": (0.5, {15: (1.0, 2.5), 50: (1.0, 2.5)}),
    "arm": (0.4, {15: (1.0, 3.0), 30: (1.0, 1.8, 3.0), 50: (1.0, 3.0)}),
}


def validation_split(robot):
    """Independent babbling (seed 5, 200,000 samples): 2,000 held out, the rest to learn from."""
    df = robot.babble(200_000, seed=5)
    perm = np.random.default_rng(0).permutation(len(df))
    return df.iloc[perm[:2000]], df.iloc[perm[2000:]]


def output_widths():
    print("| robot | K | output width (spacings) | validation NRMSE % |")
    print("|---|---|---|---|")
    robots = {"omnibot": (Omnibot(), Omnibot.body, Omnibot.wheels), "arm": (PlanarArm(), PlanarArm.pose,
                                                                             PlanarArm.joints)}
    for name, (robot, ins, outs) in robots.items():
        val, train = validation_split(robot)
        width, per_k = CANDIDATES[name]
        for K, widths in per_k.items():
            for ow in widths:
                m = StarModel(ins, outs, K, width_factor=width, output_width_factor=ow).fit(train)
                inside = rows_in_range(m.codes_, val, ins)
                err = nrmse(val.loc[inside, list(outs)].to_numpy(), m.predict(val.loc[inside, list(ins)].to_numpy()))
                print(f"| {name} | {K} | {ow} | {100 * err.mean():.3f} |", flush=True)


def full_model_data():
    arm = PlanarArm()
    test = arm.babble(2000, seed=1000)
    print("\n| full model, K=50 | theta1 | theta2 | theta3 |")
    print("|---|---|---|---|")
    for n in (200_000, 600_000):
        pred = ArmIK(50, "full").fit(arm.babble(n, seed=0)).predict(test[list(arm.pose)].to_numpy())
        err = 100 * nrmse(test[list(arm.joints)].to_numpy(), pred)
        print(f"| {n} samples | " + " | ".join(f"{e:.2f}" for e in err) + " |", flush=True)


def refinement(robots=("arm", "omnibot")):
    cases = {  # robot -> (robot, IK factory, inputs, outputs, {K: forward joint widths})
        "arm": (PlanarArm(), lambda K, **kw: ArmIK(K, "decoupled", **kw), PlanarArm.pose, PlanarArm.joints,
                {15: (0.5, 0.6, 0.8), 30: (0.5, 0.6, 0.8), 50: (0.5, 0.6, 0.8)}),
        "omnibot": (Omnibot(), lambda K, **kw: OmnibotIK(K, **kw), Omnibot.body, Omnibot.wheels,
                    {15: (0.5, 1.0), 50: (0.5, 1.0)}),
    }
    print("\n| robot | K | forward input width | steps 0 | 1 | 2 | 3 |")
    print("|---|---|---|---|---|---|---|")
    for name in robots:
        robot, make, ins, outs, per_k = cases[name]
        val, train = validation_split(robot)
        for K, widths in per_k.items():
            for jw in widths:
                ik = make(K, refine=1, forward_widths=(jw, 2.5)).fit(train)
                codes = ik.model_.codes_ if name == "arm" else ik.codes_
                inside = rows_in_range(codes, val, ins)
                query, truth = val.loc[inside, list(ins)].to_numpy(), val.loc[inside, list(outs)].to_numpy()
                errs = []
                for steps in range(4):
                    ik.refine = steps
                    errs.append(100 * nrmse(truth, ik.predict(query)).mean())
                print(f"| {name} | {K} | {jw} | " + " | ".join(f"{e:.3f}" for e in errs) + " |", flush=True)


def refined_with_noise():
    from fgkin_robots import average_holds

    arm = PlanarArm()
    test = arm.babble(2000, seed=1000)
    print("\n| hold-averaged, K=50 | noise | theta1 | theta2 | theta3 | pose width | forward joint width |")
    print("|---|---|---|---|---|---|---|")
    for noise in (0.0, 0.15):
        train = average_holds(arm.babble(40_000 * 100, hold=100, noise=noise, seed=7), 100, arm.joints)
        for refine in (0, 3):
            ik = ArmIK(50, "decoupled", pose_width_factor=(0.4, 0.6, 0.8), refine=refine,
                       forward_widths=((0.5, 1.0, 1.5), 2.5)).fit(train)
            q = test[rows_in_range(ik.model_.codes_, test, arm.pose)]
            err = 100 * nrmse(q[list(arm.joints)].to_numpy(), ik.predict(q[list(arm.pose)].to_numpy()))
            fw = ik.forward_.width_factor_ if refine else "-"
            print(f"| {'refined' if refine else 'BP'} | {noise:.0%} | " + " | ".join(f"{e:.2f}" for e in err)
                  + f" | {ik.model_.width_factor_} | {fw} |", flush=True)


def forward_accuracy():
    from fgkin_robots import ArmFK
    from fgkin_robots.models import output_width

    arm = PlanarArm()
    val, train = validation_split(arm)
    joints, pose = val[list(arm.joints)].to_numpy(), val[list(arm.pose)].to_numpy()
    print("\n| learned arm FK | joint width | pose width (at K = 50) | position RMSE cm | alpha RMSE rad |")
    print("|---|---|---|---|---|")
    for K, jw, pw in [(50, 0.5, 2.5), (50, 0.5, 1.0), (50, 0.8, 2.5), (60, 0.5, 2.5)]:
        pred = np.asarray(ArmFK(K, width_factor=jw, output_width_factor=output_width(K, pw)).fit(train).predict(joints))
        d = np.hypot(pred[:, 0] - pose[:, 0], pred[:, 1] - pose[:, 1])
        print(f"| K = {K} | {jw} | {pw} | {np.sqrt(np.nanmean(d**2)):.3f} | "
              f"{np.sqrt(np.nanmean((pred[:, 2] - pose[:, 2]) ** 2)):.4f} |", flush=True)


def _position_rmse(pose, pred):
    d = np.hypot(pred[:, 0] - pose[:, 0], pred[:, 1] - pose[:, 1])
    return np.sqrt(np.nanmean(d**2))


def local_refinement():
    from fgkin_robots import KNNRegressor
    from fgkin_robots.models import LOCAL_MAX_STEP
    from fgkin_robots.refine import LocalLinearModel, refine_local

    arm = PlanarArm()
    val, train = validation_split(arm)
    joints, pose = val[list(arm.joints)].to_numpy(), val[list(arm.pose)].to_numpy()
    J, P = train[list(arm.joints)].to_numpy(), train[list(arm.pose)].to_numpy()
    bp = ArmIK(50, "decoupled").fit(train)
    inside = rows_in_range(bp.model_.codes_, val, arm.pose)
    starts = {"decoupled K=50": np.asarray(bp.predict(pose[inside])),
              "knn": np.asarray(KNNRegressor(arm.pose, arm.joints).fit(train).predict(pose[inside]))}
    target = pose[inside]
    reached = lambda q: arm.forward(q)   # the analytic FK scores the answers (no model uses it)
    print("\nstarts: " + ", ".join(f"{k} {_position_rmse(target, reached(v)):.3f} cm" for k, v in starts.items()))
    print("\n| neighbours | local fit's own position RMSE cm | start | max step | steps 1 | 2 | 3 | 4 |")
    print("|---|---|---|---|---|---|---|---|")
    for k in (6, 8, 10, 12, 20):
        ll = LocalLinearModel(k).fit(J, P)
        floor = _position_rmse(pose, ll.predict(joints))
        for name, start in starts.items():
            for ms in (0.04, LOCAL_MAX_STEP):
                errs = [_position_rmse(target, reached(refine_local(ll, start, target, n, max_step=ms)[0]))
                        for n in (1, 2, 3, 4)]
                print(f"| {k} | {floor:.4f} | {name} | {ms} | " + " | ".join(f"{e:.4f}" for e in errs) + " |",
                      flush=True)


def decoding():
    arm = PlanarArm()
    val, train = validation_split(arm)
    pose = val[list(arm.pose)].to_numpy()
    print("\n| model | K | readout | position RMSE cm | max cm |")
    print("|---|---|---|---|---|")
    for structure, ks in (("decoupled", (15, 30, 50)), ("markov", (25,))):
        for K in ks:
            ik = ArmIK(K, structure).fit(train)
            inside = ~ik.outside_range(pose)
            for readout in ("peak", "local", "mean"):
                ik.model_.decode = readout        # the same learned tables, another readout (for the Markov
                                                  # chain also of the joints Algorithm 1 re-enters)
                reached = arm.forward(np.asarray(ik.predict(pose[inside])))   # the analytic FK only scores
                d = np.hypot(*(reached[:, :2] - pose[inside, :2]).T)
                print(f"| {structure} | {K} | {readout} | {np.sqrt(np.mean(d**2)):.3f} | {d.max():.2f} |", flush=True)


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["decoding"]:
        decoding()
        sys.exit()
    if sys.argv[1:] == ["forward"]:
        forward_accuracy()
        sys.exit()
    if sys.argv[1:] == ["local"]:
        local_refinement()
        sys.exit()
    output_widths()
    full_model_data()
    refinement()
    refined_with_noise()
