"""``fgkin-bench``: learn the kinematic models from babbling and measure IK NRMSE
against the analytic kinematics, side by side with a kNN regressor and the
closed-form solution, next to the paper's figures.

NRMSE (per target variable) = RMSE / (max - min of the true values), in percent.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .cluster import CellExecutor, CellHandle, write_csv_atomic  # noqa: E402
from .kinematics import Omnibot, PlanarArm  # noqa: E402
from .metrics import nrmse  # noqa: E402
from .models import ArmFK, ArmIK, KNNRegressor, OmnibotIK  # noqa: E402
from .preprocess import average_holds  # noqa: E402
from .trajectory import follow_path, plot_path, rectangle, tracking_error  # noqa: E402

# the paper's NRMSE figures (percent) for IK, where it gives one
PAPER = {("arm", "fg-full", 50): 2.9, ("arm", "fg-full", 30): 5.7, ("arm", "fg-decoupled", 50): 2.9,
         ("arm", "fg-decoupled", 30): 5.7, ("arm", "fg-decoupled+fk", 50): 2.9, ("arm", "fg-decoupled+fk", 30): 5.7,
         ("arm", "fg-markov", 25): 3.3}
REFINE = {"arm": 3, "omnibot": 2}   # Gauss-Newton steps on the learned forward model for the "+fk" rows
HOLD = 100       # samples per held command in the hold-averaged noise sweep
N_HELD = 40_000  # held commands in that sweep
COLUMNS = ["robot", "model", "n_states", "noise", "target", "nrmse", "paper_nrmse", "n_train", "n_test",
           "fit_s", "predict_s"]
_CELLS = None    # the CellExecutor of a run with --scheduler


def _run(rows, preds, robot, model_name, K, noise, make, train, test, ins, outs):
    if _CELLS is not None:   # --scheduler: one task per cell; its rows and predictions filled in by _collect
        h = _CELLS.submit(f"{robot}/{model_name}/K={K}/noise={noise}", _cell, robot, model_name, K, noise, make,
                          train, test, ins, outs)
        rows.append(h)
        preds[_pred_key(robot, model_name, K, noise)] = h
        return _LazyModel(h)
    cell_rows, key, frame, model = _cell(robot, model_name, K, noise, make, train, test, ins, outs)
    rows.extend(cell_rows)
    preds[key] = frame
    return model


def _pred_key(robot, model_name, K, noise):
    return f"{robot}_{model_name}_K{K}_noise{int(round(noise * 100))}"


def _cell(robot, model_name, K, noise, make, train, test, ins, outs):
    """One (robot, model, K, noise) cell: its result rows, predictions key and frame, the fitted model."""
    rows = []
    t = time.perf_counter()
    model = make().fit(train)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    pred = np.asarray(model.predict(test[list(ins)].to_numpy()))
    predict_s = time.perf_counter() - t
    truth = test[list(outs)].to_numpy()
    err = nrmse(truth, pred) * 100
    for j, o in enumerate(outs):
        rows.append(dict(robot=robot, model=model_name, n_states=K, noise=noise, target=o, nrmse=err[j],
                         paper_nrmse=PAPER.get((robot, model_name, K), np.nan), n_train=len(train),
                         n_test=len(test), fit_s=fit_s, predict_s=predict_s))
    key = _pred_key(robot, model_name, K, noise)
    frame = pd.DataFrame(np.hstack([truth, pred]), columns=[f"{o}_true" for o in outs] + [f"{o}_pred" for o in outs])
    return rows, key, frame, model


class _LazyModel:
    """The fitted model of a submitted cell, fetched from the cluster on first use."""

    def __init__(self, handle):
        self._handle = handle

    def __getattr__(self, name):
        return getattr(self._handle.result()[3], name)


def _collect(rows, preds):
    """Rows and predictions with every submitted cell's results in place, in order (no-op for a local run).

    Raises CellsFailedError naming each failed cell once all have finished."""
    handles = [r for r in rows if isinstance(r, CellHandle)]
    if not handles:
        return rows, preds
    _CELLS.gather(handles, progress=True, desc="kinematics")
    flat = [x for r in rows for x in (r.result()[0] if isinstance(r, CellHandle) else [r])]
    return flat, {k: (v.result()[2] if isinstance(v, CellHandle) else v) for k, v in preds.items()}


def closed_form_rows(rows, robot, solve, test, ins, outs):
    t = time.perf_counter()
    pred = np.asarray(solve(test[list(ins)].to_numpy()))
    s = time.perf_counter() - t
    err = nrmse(test[list(outs)].to_numpy(), pred) * 100
    for j, o in enumerate(outs):
        rows.append(dict(robot=robot, model="closed-form", n_states=0, noise=0.0, target=o, nrmse=err[j],
                         paper_nrmse=np.nan, n_train=0, n_test=len(test), fit_s=0.0, predict_s=s))


def correlation_plot(path, frames, target, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    for label, f in frames:
        ax.plot(f[f"{target}_true"], f[f"{target}_pred"], ".", ms=2, alpha=0.5, label=label)
    lo = min(f[f"{target}_true"].min() for _, f in frames)
    hi = max(f[f"{target}_true"].max() for _, f in frames)
    ax.plot([lo, hi], [lo, hi], "k-", lw=1, label="analytic (ideal)")
    ax.set_xlabel(f"true {target}")
    ax.set_ylabel(f"estimated {target}")
    ax.set_title(title)
    ax.legend(markerscale=6, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(quick=False, out="bench_out", seed=0, log=sys.stdout, scheduler=None):
    """Run the whole benchmark; returns the results DataFrame (also written to ``out``).

    With ``scheduler`` (``local[:N]`` or a Dask scheduler address) each (robot, model, K, noise) cell is a
    Dask task; the rows are the same, the files are written here, atomically."""
    global _CELLS
    with CellExecutor(scheduler) as ex:
        _CELLS = ex if ex.distributed else None
        try:
            return _run_suite(quick, out, seed, log)
        finally:
            _CELLS = None


def _run_suite(quick, out, seed, log):
    out = Path(out)
    (out / "predictions").mkdir(parents=True, exist_ok=True)
    rows, preds = [], {}
    n_omni, n_arm, n_full, n_test = (40_000, 60_000, 60_000, 1000) if quick else (200_000, 200_000, 600_000, 2000)
    noises = (0.0, 0.15) if quick else (0.0, 0.05, 0.10, 0.15, 0.20)
    avg_noises = () if quick else noises   # the hold-averaged sweep: full run only
    refined_k = {"omnibot": (50,) if quick else (15, 50), "arm": (50,) if quick else (15, 30, 50)}   # noise-free

    omni = Omnibot()
    test = omni.babble(n_test, seed=seed + 1000)
    closed_form_rows(rows, "omnibot", lambda v: omni.inverse(v), test, omni.body, omni.wheels)
    for noise in noises:
        train = omni.babble(n_omni, noise=noise, seed=seed)
        for K in ((15, 50) if noise == 0 else (50,)):
            _run(rows, preds, "omnibot", "fg", K, noise, lambda K=K: OmnibotIK(n_states=K), train, test,
                 omni.body, omni.wheels)
        for K in (refined_k["omnibot"] if noise == 0 else ()):
            _run(rows, preds, "omnibot", "fg+fk", K, noise, lambda K=K: OmnibotIK(K, refine=REFINE["omnibot"]),
                 train, test, omni.body, omni.wheels)
        _run(rows, preds, "omnibot", "knn", 0, noise, lambda: KNNRegressor(omni.body, omni.wheels), train, test,
             omni.body, omni.wheels)
    for noise in avg_noises:   # the paper's pre-processing: each command held, the middle half of its motion averaged
        train = average_holds(omni.babble(N_HELD * HOLD, hold=HOLD, noise=noise, seed=seed + 7), HOLD,
                              omni.wheels)
        _run(rows, preds, "omnibot", f"fg+avg{HOLD}", 50, noise,
             lambda: OmnibotIK(n_states=50, width_factor=(0.5, 0.75, 1.0)), train, test, omni.body, omni.wheels)
        _run(rows, preds, "omnibot", f"knn+avg{HOLD}", 0, noise, lambda: KNNRegressor(omni.body, omni.wheels),
             train, test, omni.body, omni.wheels)
    log.write(f"omnibot done ({len(rows)} rows)\n")

    arm = PlanarArm()
    test = arm.babble(n_test, seed=seed + 1000)
    closed_form_rows(rows, "arm", lambda p: arm.inverse(p, check_limits=False), test, arm.pose, arm.joints)
    for noise in noises:
        train = arm.babble(n_arm, noise=noise, seed=seed)
        if noise == 0:
            # Fig. 7c's K^3 joint grid needs more babbling than the star models (n_full samples; the first
            # n_arm of them are the other models' training set)
            big = arm.babble(n_full, seed=seed) if n_full > n_arm else train
            for K in (15, 30, 50):
                _run(rows, preds, "arm", "fg-full", K, noise, lambda K=K: ArmIK(K, "full"), big, test,
                     arm.pose, arm.joints)
            del big
            for K in ((25,) if quick else (15, 25)):
                m = _run(rows, preds, "arm", "fg-markov", K, noise, lambda K=K: ArmIK(K, "markov"), train, test,
                         arm.pose, arm.joints)
                log.write(f"markov K={K}: Algorithm 1 iterations median {np.median(m.n_iter_):.0f}, "
                          f"max {m.n_iter_.max()}; final KL median {np.median(m.divergence_):.2e}\n")
                if K == 25:
                    markov25 = m
            fk = ArmFK(n_states=50, width_factor=0.4, output_width_factor=1.0).fit(train)
            path = follow_path(markov25, rectangle(), learned_fk=fk, arm=arm)
            cols = ["x_target", "y_target", "x_learned_fk", "y_learned_fk", "x_analytic_fk", "y_analytic_fk"]
            write_csv_atomic(path[cols], out / "rectangle.csv")
            rect_err = tracking_error(path)
        for K in ((15, 30, 50) if noise == 0 else (50,)):
            _run(rows, preds, "arm", "fg-decoupled", K, noise, lambda K=K: ArmIK(K, "decoupled"), train, test,
                 arm.pose, arm.joints)
        # the decoupled BP answer refined on the learned forward model (Fig. 7c's factors, ArmIK(refine=...))
        for K in (refined_k["arm"] if noise == 0 else ()):
            _run(rows, preds, "arm", "fg-decoupled+fk", K, noise,
                 lambda K=K: ArmIK(K, "decoupled", refine=REFINE["arm"]), train, test, arm.pose, arm.joints)
        _run(rows, preds, "arm", "knn", 0, noise, lambda: KNNRegressor(arm.pose, arm.joints), train, test,
             arm.pose, arm.joints)
    for noise in avg_noises:
        train = average_holds(arm.babble(N_HELD * HOLD, hold=HOLD, noise=noise, seed=seed + 7), HOLD, arm.joints)
        _run(rows, preds, "arm", f"fg-decoupled+avg{HOLD}", 50, noise,
             lambda: ArmIK(50, "decoupled", pose_width_factor=(0.4, 0.6, 0.8)), train, test, arm.pose, arm.joints)
        _run(rows, preds, "arm", f"knn+avg{HOLD}", 0, noise, lambda: KNNRegressor(arm.pose, arm.joints), train,
             test, arm.pose, arm.joints)
    log.write(f"arm done ({len(rows)} rows)\n")

    rows, preds = _collect(rows, preds)
    df = pd.DataFrame(rows, columns=COLUMNS)
    write_csv_atomic(df, out / "results.csv")
    write_csv_atomic(pd.DataFrame([rect_err]), out / "rectangle_error.csv")
    df.attrs["rectangle"] = rect_err
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    plot_path(path, ax, "Rectangle by Markov-chain IK, K=25 (Fig. 15a)")
    fig.tight_layout()
    fig.savefig(out / "rectangle.png", dpi=110)
    plt.close(fig)
    for k, f in preds.items():
        write_csv_atomic(f, out / "predictions" / f"{k}.csv")
    omni_frames = [(f"K={K}", preds[f"omnibot_fg_K{K}_noise0"]) for K in (15, 50)]
    correlation_plot(out / "omnibot_ik_m1.png", omni_frames, "m1", "Omnibot IK, wheel 1 (Figs. 9b, 9c)")
    arm_frames = [(f"K={K}", preds[f"arm_fg-decoupled_K{K}_noise0"]) for K in (50, 30, 15)]
    correlation_plot(out / "arm_ik_theta1.png", arm_frames, "theta1", "Arm IK, theta1 (Fig. 14a)")
    refined = [("BP, K=50", preds["arm_fg-decoupled_K50_noise0"]),
               ("BP + learned FK, K=50", preds["arm_fg-decoupled+fk_K50_noise0"])]
    correlation_plot(out / "arm_ik_refined_theta2.png", refined, "theta2", "Arm IK refined on the learned FK")
    correlation_plot(out / "arm_markov_theta1.png", [("K=25", preds["arm_fg-markov_K25_noise0"])], "theta1",
                     "Arm IK, Markov chain (Fig. 14b)")
    return df


def summary(df):
    """One row per (robot, model, K, noise): NRMSE (%) per target, the paper's figure, timings."""
    t = df.pivot_table(index=["robot", "model", "n_states", "noise"], columns="target", values="nrmse")
    meta = df.groupby(["robot", "model", "n_states", "noise"]).agg(
        paper=("paper_nrmse", "first"), fit_s=("fit_s", "first"), predict_s=("predict_s", "first"),
        n_train=("n_train", "first"))
    t = t.join(meta).reset_index()
    t["ms_per_query"] = t.predict_s / df.n_test.iloc[0] * 1e3
    return t


def main(argv=None):
    ap = argparse.ArgumentParser(prog="fgkin-bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples and sweeps (under 30 s)")
    ap.add_argument("--out", default="bench_out", help="output folder (default bench_out)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--suite", choices=("kinematics", "sequences", "all"), default="kinematics",
                    help="kinematics (default), sequences (sequence learners, fgkin_robots.bench_sequences) or all")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run each cell as a Dask task: a scheduler address (tcp://host:8786) or local[:N] "
                         "(a LocalCluster of N worker processes); needs fgkin[dask]")
    args = ap.parse_args(argv)
    if args.scheduler is not None:
        from fgkin.errors import FgkinError

        from .cluster import check_scheduler
        try:
            check_scheduler(args.scheduler)
        except FgkinError as e:
            ap.error(str(e))
    if args.suite == "sequences":
        from .bench_sequences import main_suite
        return main_suite(args.quick, args.out, args.seed, args.scheduler)
    t0 = time.perf_counter()
    df = run(args.quick, args.out, args.seed, log=sys.stderr, scheduler=args.scheduler)
    s = summary(df)
    cols = ["robot", "model", "n_states", "noise"] + [c for c in ("m1", "m2", "m3", "theta1", "theta2", "theta3")
                                                      if c in s.columns] + ["paper", "fit_s", "ms_per_query"]
    with pd.option_context("display.width", 200, "display.max_rows", 200, "display.float_format", "{:.3f}".format):
        print("IK NRMSE in % of each target's range (paper: the paper's figure where it gives one)")
        print(s[cols].to_string(index=False, na_rep="-"))
    r = df.attrs["rectangle"]
    print(f"\nRectangle [10, 30]^2 cm every 0.5 cm, alpha = 0, Markov-chain IK (K=25): tracking error through the "
          f"analytic FK RMSE {r['analytic_rmse_cm']:.3f} cm, max {r['analytic_max_cm']:.3f} cm; through the learned "
          f"FK RMSE {r['learned_rmse_cm']:.3f} cm, max {r['learned_max_cm']:.3f} cm")
    print(f"\nwrote {args.out}/results.csv, {args.out}/predictions/, plots; total {time.perf_counter() - t0:.1f} s")
    if args.suite == "all":
        from .bench_sequences import main_suite
        return main_suite(args.quick, args.out, args.seed, args.scheduler)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
