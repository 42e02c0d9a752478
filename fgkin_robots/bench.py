"""``fgkin-bench``: learn the kinematic models from babbling and measure IK NRMSE
against the analytic kinematics, side by side with a kNN regressor and the
closed-form solution, next to the paper's figures.

NRMSE (per target variable) = RMSE / (max - min of the true values), in percent.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .cluster import CellExecutor, Sweep, write_atomic, write_csv_atomic, write_failures  # noqa: E402
from .kinematics import Omnibot, PlanarArm  # noqa: E402
from .metrics import nrmse  # noqa: E402
from .models import ArmFK, ArmIK, KNNRegressor, OmnibotIK, OutOfRangeWarning  # noqa: E402
from .preprocess import average_holds  # noqa: E402
from .trajectory import follow_path, plot_path, rectangle, tracking_error  # noqa: E402

# the paper's NRMSE figures (percent) for IK, where it gives one
PAPER = {("arm", "fg-full", 50): 2.9, ("arm", "fg-full", 30): 5.7, ("arm", "fg-decoupled", 50): 2.9,
         ("arm", "fg-decoupled", 30): 5.7, ("arm", "fg-decoupled+fk", 50): 2.9, ("arm", "fg-decoupled+fk", 30): 5.7,
         ("arm", "fg-markov", 25): 3.3}
REFINE = {"arm": 3, "omnibot": 2}   # Gauss-Newton steps on the learned forward model for the "+fk" rows
LOCAL = 3   # Gauss-Newton steps on the local affine fits of the babbling for the "+ll" rows
HOLD = 100       # samples per held command in the hold-averaged noise sweep
N_HELD = 40_000  # held commands in that sweep
COLUMNS = ["robot", "model", "n_states", "noise", "target", "nrmse", "paper_nrmse", "n_train", "n_test",
           "fit_s", "predict_s", "pos_rmse_cm", "pos_max_cm", "orient_rmse_rad", "n_flagged"]
UNITS = {"theta1": "rad", "theta2": "rad", "theta3": "rad", "m1": "rpm", "m2": "rpm", "m3": "rpm", "x": "cm",
         "y": "cm", "alpha": "rad", "vx": "cm/s", "vy": "cm/s", "w": "rad/s"}
ARM = PlanarArm()


def pose_errors(query, joints, arm=ARM):
    """End-effector errors of arm IK answers through the analytic forward kinematics.

    Parameters
    ----------
    query : ndarray of shape (N, 3)
        Queried poses (x, y in cm, alpha in rad).
    joints : ndarray of shape (N, 3)
        The answers (rad; NaN rows are skipped).
    arm : PlanarArm
        The arm.

    Returns
    -------
    pos_rmse : float
        Position RMSE (cm) over the answered (finite) rows.
    pos_max : float
        Largest position error (cm).
    orient_rmse : float
        Orientation RMSE (rad, wrapped).
    """
    ok = np.all(np.isfinite(joints), axis=1)
    if not ok.any():
        return np.nan, np.nan, np.nan
    reached = arm.forward(joints[ok])
    d = np.hypot(reached[:, 0] - query[ok, 0], reached[:, 1] - query[ok, 1])
    da = (reached[:, 2] - query[ok, 2] + np.pi) % (2 * np.pi) - np.pi
    return float(np.sqrt(np.mean(d**2))), float(d.max()), float(np.sqrt(np.mean(da**2)))


class _Cells:
    """Progress over the benchmark's cells (a tqdm bar on the full run)."""

    def __init__(self, total, enabled, log):
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc="fgkin-bench cells", unit="cell", file=log)

    def done(self, label):
        if self.bar is not None:
            self.bar.set_postfix_str(label, refresh=False)
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


CELLS = _Cells(0, False, None)
SWEEP = Sweep(CellExecutor(None))   # where the cells of a run go: this process, or Dask tasks (--scheduler)
SEED = 0                            # the run's seed, in the cells' names


def _name(robot, model_name, K, noise):
    """A cell's name in progress and failure reports."""
    return f"{robot}/{model_name}/K={K}/noise={noise:g}/seed={SEED}"


def _record(rows, preds, robot, model_name, K, noise, train_n, test, ins, outs, pred, fit_s, predict_s):
    """Rows of results.csv and the prediction frame (queried inputs, truth, answers) of one cell."""
    query, truth = test[list(ins)].to_numpy(), test[list(outs)].to_numpy()
    ok = np.all(np.isfinite(pred), axis=1)
    err = nrmse(truth[ok], pred[ok]) * 100
    pos = pose_errors(query, pred) if robot == "arm" else (np.nan, np.nan, np.nan)
    for j, o in enumerate(outs):
        rows.append(dict(robot=robot, model=model_name, n_states=K, noise=noise, target=o, nrmse=err[j],
                         paper_nrmse=PAPER.get((robot, model_name, K), np.nan), n_train=train_n,
                         n_test=len(test), fit_s=fit_s, predict_s=predict_s, pos_rmse_cm=pos[0], pos_max_cm=pos[1],
                         orient_rmse_rad=pos[2], n_flagged=int((~ok).sum())))
    key = f"{robot}_{model_name}_K{K}_noise{int(round(noise * 100))}"
    preds[key] = pd.DataFrame(np.hstack([query, truth, pred]), columns=list(ins) + [f"{o}_true" for o in outs]
                              + [f"{o}_pred" for o in outs])
    CELLS.done(f"{robot} {model_name} K={K} noise={noise:.2f}")


def _run(rows, preds, robot, model_name, K, noise, make, train, test, ins, outs):
    """The cell (robot, model, K, noise): run here or submitted (:data:`SWEEP`); its fitted model or a stand-in."""
    return SWEEP.cell(rows, preds, _name(robot, model_name, K, noise), _fit_cell, robot, model_name, K, noise, make,
                      train, test, ins, outs)


def _fit_cell(rows, preds, robot, model_name, K, noise, make, train, test, ins, outs):
    t = time.perf_counter()
    model = make().fit(train)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)   # flagged rows are counted in n_flagged
        pred = np.asarray(model.predict(test[list(ins)].to_numpy()))
    predict_s = time.perf_counter() - t
    _record(rows, preds, robot, model_name, K, noise, len(train), test, ins, outs, pred, fit_s, predict_s)
    return model


def _knn_refined(rows, preds, model_name, knn, refined_ik, train, test):
    """The kNN answer refined by the same monotone Gauss-Newton steps on the same forward model as the fitted,
    refined ArmIK ``refined_ik`` (its learned star forward model for ``knn+fk``, its local fits of the babbling
    for ``knn+ll``)."""
    from .models import _refined

    query = test[list(ARM.pose)].to_numpy()
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        pred = np.asarray(knn.predict(query))
    ok = np.all(np.isfinite(pred), axis=1)
    pred[ok] = _refined(refined_ik, pred[ok], query[ok], low=refined_ik._refine_low())[0]
    predict_s = time.perf_counter() - t
    _record(rows, preds, "arm", model_name, 0, 0.0, len(train), test, ARM.pose, ARM.joints, pred, 0.0, predict_s)


def _local_refined(rows, preds, model, model_name, K, train, test):
    """``model`` (a fitted ArmIK) with ``LOCAL`` steps on local affine fits of its own training babbling
    (``refine_model="local"``): the same estimator as ``ArmIK(..., refine=LOCAL, refine_model="local")`` fitted
    on ``train`` (its BP part is the fitted one; only the forward model is learned here). Returns it."""
    from .models import _fit_forward

    t = time.perf_counter()
    refined = copy.copy(model).set_params(refine=LOCAL, refine_model="local")
    _fit_forward(refined, ArmFK, train)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        pred = np.asarray(refined.predict(test[list(ARM.pose)].to_numpy()))
    predict_s = time.perf_counter() - t
    _record(rows, preds, "arm", model_name, K, 0.0, len(train), test, ARM.pose, ARM.joints, pred, fit_s, predict_s)
    return refined


def _markov_iterations(model, test, pose, K):
    info = model.predict(test[list(pose)].to_numpy(), return_info=True)[1]
    return (f"markov K={K}: Algorithm 1 iterations median {np.median(info['n_iter']):.0f}, "
            f"max {info['n_iter'].max()}; final KL median {np.median(info['divergence']):.2e}\n")


def _rectangle(markov, train, arm):
    """Fig. 15a's rectangle followed by the Markov-chain IK, through a learned and the analytic FK."""
    fk = ArmFK(n_states=50, width_factor=0.4, output_width_factor=1.0).fit(train)
    return follow_path(markov, rectangle(), learned_fk=fk, arm=arm)


def _held(robot, outs, noise, seed):
    """Training set of the hold-averaged sweep: each command held, the middle half of its motion averaged."""
    return average_holds(robot.babble(N_HELD * HOLD, hold=HOLD, noise=noise, seed=seed), HOLD, outs)


def closed_form_rows(rows, robot, solve, test, ins, outs):
    """Append the closed-form solver's rows (the reference every learned model is compared with).

    Parameters
    ----------
    rows : list of dict
        The results table so far; one row per output is appended.
    robot : {"omnibot", "arm"}
        Which robot (the arm's rows also get end-effector errors).
    solve : callable
        Closed-form inverse, (N, n_in) array -> (N, n_out) array.
    test : pandas.DataFrame
        Test queries with the input and output columns.
    ins, outs : sequence of str
        Input and output columns.
    """
    t = time.perf_counter()
    pred = np.asarray(solve(test[list(ins)].to_numpy()))
    s = time.perf_counter() - t
    err = nrmse(test[list(outs)].to_numpy(), pred) * 100
    pos = pose_errors(test[list(ins)].to_numpy(), pred) if robot == "arm" else (np.nan, np.nan, np.nan)
    for j, o in enumerate(outs):
        rows.append(dict(robot=robot, model="closed-form", n_states=0, noise=0.0, target=o, nrmse=err[j],
                         paper_nrmse=np.nan, n_train=0, n_test=len(test), fit_s=0.0, predict_s=s,
                         pos_rmse_cm=pos[0], pos_max_cm=pos[1], orient_rmse_rad=pos[2], n_flagged=0))


def correlation_plot(path, frames, target, title):
    """Plot estimated against true values of a target, one panel per model (so no K hides another).

    Parameters
    ----------
    path : str or path-like
        The PNG file.
    frames : sequence of (str, pandas.DataFrame)
        Model label and its predictions (columns ``<target>_true``, ``<target>_pred``).
    target : str
        The output column (its unit labels the axes).
    title : str
        Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = UNITS.get(target, "")
    lo = min(f[f"{target}_true"].min() for _, f in frames)
    hi = max(f[f"{target}_true"].max() for _, f in frames)
    fig, axes = plt.subplots(1, len(frames), figsize=(3.6 * len(frames) + 0.6, 3.9), sharex=True, sharey=True,
                             squeeze=False)
    for ax, (label, f) in zip(axes[0], frames):
        ax.plot(f[f"{target}_true"], f[f"{target}_pred"], ".", ms=2, alpha=0.5, label=label)
        ax.plot([lo, hi], [lo, hi], "k-", lw=1, label="analytic (ideal)")
        ax.set_xlabel(f"true {target} ({unit})")
        ax.set_title(label, fontsize=9)
        ax.legend(markerscale=6, fontsize=7, loc="upper left")
    axes[0, 0].set_ylabel(f"estimated {target} ({unit})")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    write_atomic(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)


def n_cells(quick):
    """Number of model cells :func:`run` measures (for the progress bar).

    Parameters
    ----------
    quick : bool
        The ``--quick`` sweep.

    Returns
    -------
    int
        The number of cells.
    """
    noises = 5 if not quick else 2
    omni = 2 + (1 if quick else 2) + 1 + (noises - 1) * 2 + (0 if quick else 2 * noises)
    local = 1 + (1 if quick else 3) + 1   # the "+ll" cells: fg-markov K=25, fg-decoupled at the refined K's, knn
    local += 0 if quick else 1            # fg-markov-z120
    arm = (3 + (1 if quick else 2) + 3 + (1 if quick else 3) + 1 + 1 + local + (noises - 1) * 2
           + (0 if quick else 2 * noises))
    return omni + arm


def run(quick=False, out="bench_out", seed=0, log=sys.stdout, scheduler=None, cells=None):
    """Run the whole benchmark; returns the results DataFrame (also written to ``out``).

    Parameters
    ----------
    quick : bool
        Fewer samples and sweeps.
    out : path
        Output folder: results.csv, predictions/, plots (each file written atomically).
    seed : int
        Seed of the babbling (training sets ``seed``, test set ``seed + 1000``).
    log : file
        Progress and notes.
    scheduler : str or distributed.Client, optional
        Run each (robot, model, K, noise) cell as a Dask task: ``local[:N]``, a
        scheduler address or a client (:class:`fgkin_robots.cluster.CellExecutor`).
        The training sets are made on the workers; the rows and files are the
        same as a local run's.
    cells : str, optional
        Run only the cells whose name (``robot/model/K=../noise=../seed=..``) matches this regular expression.

    Returns
    -------
    pandas.DataFrame
        The rows of results.csv; ``attrs["rectangle"]`` the rectangle's tracking errors (None if not run),
        ``attrs["failures"]`` the cells that raised (:class:`fgkin_robots.cluster.CellFailure`, also written
        to failures.csv; the other cells' rows and files are written as usual).
    """
    global CELLS, SWEEP, SEED
    select = None if cells is None else re.compile(cells).search
    with CellExecutor(scheduler) as ex:
        CELLS = _Cells(n_cells(quick), not quick and not ex.distributed, log)
        SWEEP, SEED = Sweep(ex, log, select=select), seed
        try:
            return _run_all(quick, out, seed, log)
        finally:
            CELLS.close()
            CELLS, SWEEP, SEED = _Cells(0, False, None), Sweep(CellExecutor(None)), 0


def _run_all(quick, out, seed, log):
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
        train = SWEEP.data(f"data/omnibot/noise={noise:g}/seed={seed}", omni.babble, n_omni, noise=noise, seed=seed)
        for K in ((15, 50) if noise == 0 else (50,)):
            _run(rows, preds, "omnibot", "fg", K, noise, lambda K=K: OmnibotIK(n_states=K), train, test,
                 omni.body, omni.wheels)
        for K in (refined_k["omnibot"] if noise == 0 else ()):
            _run(rows, preds, "omnibot", "fg+fk", K, noise, lambda K=K: OmnibotIK(K, refine=REFINE["omnibot"]),
                 train, test, omni.body, omni.wheels)
        _run(rows, preds, "omnibot", "knn", 0, noise, lambda: KNNRegressor(omni.body, omni.wheels), train, test,
             omni.body, omni.wheels)
    for noise in avg_noises:   # the paper's pre-processing: each command held, the middle half of its motion averaged
        train = SWEEP.data(f"data/omnibot/avg{HOLD}/noise={noise:g}/seed={seed + 7}", _held, omni, omni.wheels,
                           noise, seed + 7)
        _run(rows, preds, "omnibot", f"fg+avg{HOLD}", 50, noise,
             lambda: OmnibotIK(n_states=50, width_factor=(0.5, 0.75, 1.0)), train, test, omni.body, omni.wheels)
        _run(rows, preds, "omnibot", f"knn+avg{HOLD}", 0, noise, lambda: KNNRegressor(omni.body, omni.wheels),
             train, test, omni.body, omni.wheels)
    log.write(f"omnibot done ({len(rows)} rows)\n")

    arm = PlanarArm()
    test = arm.babble(n_test, seed=seed + 1000)
    closed_form_rows(rows, "arm", lambda p: arm.inverse(p, check_limits=False), test, arm.pose, arm.joints)
    for noise in noises:
        train = SWEEP.data(f"data/arm/noise={noise:g}/seed={seed}", arm.babble, n_arm, noise=noise, seed=seed)
        if noise == 0:
            # Fig. 7c's K^3 joint grid needs more babbling than the star models (n_full samples; the first
            # n_arm of them are the other models' training set)
            big = SWEEP.data(f"data/arm/n={n_full}/seed={seed}", arm.babble, n_full, seed=seed) \
                if n_full > n_arm else train
            for K in (15, 30, 50):
                _run(rows, preds, "arm", "fg-full", K, noise, lambda K=K: ArmIK(K, "full"), big, test,
                     arm.pose, arm.joints)
            del big
            for K in ((25,) if quick else (15, 25)):
                m = _run(rows, preds, "arm", "fg-markov", K, noise, lambda K=K: ArmIK(K, "markov"), train, test,
                         arm.pose, arm.joints)
                SWEEP.log(_name("arm", "fg-markov", K, noise) + "/iterations", _markov_iterations, m, test,
                          arm.pose, K)
                if K == 25:   # its BP answer refined on local affine fits of the babbling
                    SWEEP.cell(rows, preds, _name("arm", "fg-markov+ll", K, noise), _local_refined, m,
                               "fg-markov+ll", K, train, test)
                if K == 25:
                    markov25 = m
            path = SWEEP.value(f"arm/rectangle/fg-markov/K=25/seed={seed}", _rectangle, markov25, train, arm)
            if not quick:   # the same chain, coarse joint codes and a fine pose grid (kinematics_markov.py resolution)
                _run(rows, preds, "arm", "fg-markov-z120", 6, noise, lambda: ArmIK(6, "markov", pose_states=120),
                     train, test, arm.pose, arm.joints)
        local = {}
        for K in ((15, 30, 50) if noise == 0 else (50,)):
            m = _run(rows, preds, "arm", "fg-decoupled", K, noise, lambda K=K: ArmIK(K, "decoupled"), train, test,
                     arm.pose, arm.joints)
            if noise == 0 and K in refined_k["arm"]:   # its BP answer refined on local affine fits of the babbling
                local[K] = SWEEP.cell(rows, preds, _name("arm", "fg-decoupled+ll", K, noise), _local_refined, m,
                                      "fg-decoupled+ll", K, train, test)
        # the decoupled BP answer refined on the learned forward model (Fig. 7c's factors, ArmIK(refine=...))
        refined = {}
        for K in (refined_k["arm"] if noise == 0 else ()):
            refined[K] = _run(rows, preds, "arm", "fg-decoupled+fk", K, noise,
                              lambda K=K: ArmIK(K, "decoupled", refine=REFINE["arm"]), train, test, arm.pose,
                              arm.joints)
        knn = _run(rows, preds, "arm", "knn", 0, noise, lambda: KNNRegressor(arm.pose, arm.joints), train, test,
                   arm.pose, arm.joints)
        if noise == 0:   # the kNN answer refined on the K = 50 refined models' forward models
            SWEEP.cell(rows, preds, _name("arm", "knn+fk", 0, 0.0), _knn_refined, "knn+fk", knn, refined[50], train,
                       test)
            SWEEP.cell(rows, preds, _name("arm", "knn+ll", 0, 0.0), _knn_refined, "knn+ll", knn, local[50], train,
                       test)
    for noise in avg_noises:
        train = SWEEP.data(f"data/arm/avg{HOLD}/noise={noise:g}/seed={seed + 7}", _held, arm, arm.joints, noise,
                           seed + 7)
        _run(rows, preds, "arm", f"fg-decoupled+avg{HOLD}", 50, noise,
             lambda: ArmIK(50, "decoupled", pose_width_factor=(0.4, 0.6, 0.8)), train, test, arm.pose, arm.joints)
        _run(rows, preds, "arm", f"knn+avg{HOLD}", 0, noise, lambda: KNNRegressor(arm.pose, arm.joints), train,
             test, arm.pose, arm.joints)
    log.write(f"arm done ({len(rows)} rows)\n")
    CELLS.close()
    rows, preds = SWEEP.collect(rows, preds, progress=not quick, desc="fgkin-bench cells", file=log)
    path = SWEEP.result(path)

    df = pd.DataFrame(rows, columns=COLUMNS)
    write_csv_atomic(df, out / "results.csv")
    df.attrs["failures"] = list(SWEEP.failures)
    _write_failures(out, SWEEP.failures, log)
    df.attrs["rectangle"] = None
    if path is not None:
        cols = ["x_target", "y_target", "x_learned_fk", "y_learned_fk", "x_analytic_fk", "y_analytic_fk"]
        write_csv_atomic(path[cols], out / "rectangle.csv")
        rect_err = tracking_error(path)
        write_csv_atomic(pd.DataFrame([rect_err]), out / "rectangle_error.csv")
        df.attrs["rectangle"] = rect_err
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if path is not None:
        fig, ax = plt.subplots(figsize=(5, 5))
        plot_path(path, ax, "Rectangle by Markov-chain IK, K=25 (Fig. 15a)")
        fig.tight_layout()
        write_atomic(out / "rectangle.png", lambda p: fig.savefig(p, dpi=110))
        plt.close(fig)
    for k, f in preds.items():
        write_csv_atomic(f, out / "predictions" / f"{k}.csv")

    def plot(path, frames, *a):   # drawn when every panel's cell ran
        if all(k in preds for _, k in frames):
            correlation_plot(path, [(label, preds[k]) for label, k in frames], *a)

    plot(out / "omnibot_ik_m1.png", [(f"K={K}", f"omnibot_fg_K{K}_noise0") for K in (15, 50)], "m1",
         "Omnibot IK, wheel 1 (Figs. 9b, 9c)")
    plot(out / "arm_ik_theta1.png", [(f"K={K}", f"arm_fg-decoupled_K{K}_noise0") for K in (50, 30, 15)], "theta1",
         "Arm IK, theta1 (Fig. 14a)")
    refined = [("BP, K=50", "arm_fg-decoupled_K50_noise0"), ("BP + learned FK, K=50", "arm_fg-decoupled+fk_K50_noise0"),
               ("BP + local fits of the babbling, K=50", "arm_fg-decoupled+ll_K50_noise0")]
    plot(out / "arm_ik_refined_theta2.png", refined, "theta2", "Arm IK refined on the learned FK")
    plot(out / "arm_markov_theta1.png", [("K=25", "arm_fg-markov_K25_noise0")], "theta1",
         "Arm IK, Markov chain (Fig. 14b)")
    return df


def _write_failures(out, failures, log):
    """failures.csv naming each failed cell (removed after a run without failures) and a line each on the log."""
    path = write_failures(out / "failures.csv", failures)
    if path is not None:
        log.write(f"{len(failures)} cells failed (the others finished and are written; list in {path}):\n")
        for f in failures:
            log.write(f"  {f}\n")


def summary(df):
    """Summarise the results table.

    Parameters
    ----------
    df : pandas.DataFrame
        What :func:`run` returns.

    Returns
    -------
    pandas.DataFrame
        One row per (robot, model, K, noise): NRMSE (%) per target, the
        paper's figure, end-effector errors and timings.
    """
    t = df.pivot_table(index=["robot", "model", "n_states", "noise"], columns="target", values="nrmse")
    meta = df.groupby(["robot", "model", "n_states", "noise"]).agg(
        paper=("paper_nrmse", "first"), fit_s=("fit_s", "first"), predict_s=("predict_s", "first"),
        n_train=("n_train", "first"), pos_rmse_cm=("pos_rmse_cm", "first"), pos_max_cm=("pos_max_cm", "first"),
        orient_rmse_rad=("orient_rmse_rad", "first"), n_flagged=("n_flagged", "first"))
    t = t.join(meta).reset_index()
    t["ms_per_query"] = t.predict_s / df.n_test.iloc[0] * 1e3
    return t


def main(argv=None):
    """The ``fgkin-bench`` command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    ap = argparse.ArgumentParser(prog="fgkin-bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer samples and sweeps (under 30 s)")
    ap.add_argument("--out", default="bench_out", help="output folder (default bench_out)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--suite", choices=("kinematics", "sequences", "all"), default="kinematics",
                    help="kinematics (default), sequences (sequence learners, fgkin_robots.bench_sequences) or all")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run each cell (robot, model, K, noise / data set, shape, learner) as a Dask task: a "
                         "scheduler address (tcp://host:8786) or local[:N] (a LocalCluster of N worker processes); "
                         "needs fgkin[dask]. The files are the same as a local run's.")
    ap.add_argument("--cells", default=None, metavar="REGEX",
                    help="run only the cells whose name matches REGEX: robot/model/K=../noise=../seed=.. "
                         "(kinematics), dataset/shape/learner (sequences)")
    args = ap.parse_args(argv)
    if args.cells is not None:
        try:
            re.compile(args.cells)
        except re.error as e:
            ap.error(f"--cells {args.cells!r} is not a regular expression: {e}")
    if args.scheduler is not None:
        from fgkin.errors import FgkinError

        from .cluster import check_scheduler
        try:
            check_scheduler(args.scheduler)
        except FgkinError as e:
            ap.error(str(e))
    if args.suite == "sequences":
        from .bench_sequences import main_suite
        return main_suite(args.quick, args.out, args.seed, args.scheduler, cells=args.cells)
    t0 = time.perf_counter()
    df = run(args.quick, args.out, args.seed, log=sys.stderr, scheduler=args.scheduler, cells=args.cells)
    s = summary(df)
    cols = ["robot", "model", "n_states", "noise"] + [c for c in ("m1", "m2", "m3", "theta1", "theta2", "theta3")
                                                      if c in s.columns] + ["paper", "pos_rmse_cm", "pos_max_cm",
                                                                            "orient_rmse_rad", "fit_s", "ms_per_query"]
    with pd.option_context("display.width", 200, "display.max_rows", 200, "display.float_format", "{:.3f}".format):
        print("IK NRMSE in % of each target's range (paper: the paper's figure where it gives one); arm rows: "
              "end-effector position RMSE / max (cm) and orientation RMSE (rad) through the analytic FK")
        print(s[cols].to_string(index=False, na_rep="-"))
    r = df.attrs["rectangle"]
    if r is not None:
        print(f"\nRectangle [10, 30]^2 cm every 0.5 cm, alpha = 0, Markov-chain IK (K=25): tracking error through "
              f"the analytic FK RMSE {r['analytic_rmse_cm']:.3f} cm, max {r['analytic_max_cm']:.3f} cm; through the "
              f"learned FK RMSE {r['learned_rmse_cm']:.3f} cm, max {r['learned_max_cm']:.3f} cm")
    print(f"\nwrote {args.out}/results.csv, {args.out}/predictions/, plots; total {time.perf_counter() - t0:.1f} s")
    failures = df.attrs["failures"]
    if failures:
        print(f"{len(failures)} cells FAILED (listed in {args.out}/failures.csv):")
        for f in failures:
            print(f"  {f}")
    code = 1 if failures else 0
    if args.suite == "all":
        from .bench_sequences import main_suite
        return max(code, main_suite(args.quick, args.out, args.seed, args.scheduler, cells=args.cells))
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
