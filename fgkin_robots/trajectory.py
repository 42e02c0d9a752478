"""Trajectory following: a path of gripper targets solved by IK, checked through forward models."""

from __future__ import annotations

import numpy as np

from ._data import as_array
from .kinematics import PlanarArm

__all__ = ["rectangle", "follow_path", "tracking_error", "plot_path"]


def rectangle(lo: float = 10.0, hi: float = 30.0, step: float = 0.5, alpha: float = 0.0) -> np.ndarray:
    """The rectangle task of Fig. 15a.

    Parameters
    ----------
    lo, hi : float
        The square ``[lo, hi]^2`` (cm) whose border is followed.
    step : float
        Spacing of the points along the border (cm).
    alpha : float
        Gripper angle of every point (rad).

    Returns
    -------
    ndarray of shape (N, 3)
        Targets (x, y in cm, alpha in rad), corners included once.
    """
    n = int(round((hi - lo) / step))
    s = lo + step * np.arange(n)
    xs = np.concatenate([s, np.full(n, hi), hi - (s - lo), np.full(n, lo)])
    ys = np.concatenate([np.full(n, lo), s, np.full(n, hi), hi - (s - lo)])
    return np.column_stack([xs, ys, np.full(xs.size, alpha)])


def _path_array(path, alpha):
    """(N, 3) targets from an (N, 2) / (N, 3) array or a DataFrame with x, y (and optionally alpha)."""
    return as_array(path, ("x", "y", "alpha"), "path", defaults={"alpha": alpha})[0]


def follow_path(ik, path, *, alpha: float = 0.0, learned_fk=None, arm: PlanarArm | None = None):
    """Solve every point of a path with ``ik`` and pass the joints through the
    learned forward model (optional) and the analytic forward kinematics.

    Parameters
    ----------
    ik : estimator
        A fitted inverse model with ``predict`` (poses (N, 3) -> joints (N, 3)).
    path : array_like of shape (N, 2) or (N, 3), or DataFrame
        Targets: columns x, y (cm) and optionally alpha (rad).
    alpha : float
        Gripper angle for 2-column paths (rad).
    learned_fk : estimator, optional
        A fitted forward model (joints -> poses), e.g. :class:`~fgkin_robots.ArmFK`.
    arm : PlanarArm, optional
        For the analytic forward kinematics (default geometry if None).

    Returns
    -------
    pandas.DataFrame
        Columns ``x_target``, ``y_target``, ``alpha_target``, ``theta1`` to
        ``theta3``, ``x_analytic_fk``, ``y_analytic_fk`` and, with
        ``learned_fk``, ``x_learned_fk``, ``y_learned_fk``.

    Raises
    ------
    DataError
        A path without x and y, or with NaN.
    """
    import pandas as pd

    arm = arm or PlanarArm()
    p = _path_array(path, alpha)
    joints = np.asarray(ik.predict(p))
    reached = arm.forward(joints)
    out = pd.DataFrame({"x_target": p[:, 0], "y_target": p[:, 1], "alpha_target": p[:, 2],
                        "theta1": joints[:, 0], "theta2": joints[:, 1], "theta3": joints[:, 2]})
    if learned_fk is not None:
        lo = np.array([learned_fk.codes_[j].low for j in PlanarArm.joints])
        hi = np.array([learned_fk.codes_[j].high for j in PlanarArm.joints])
        lf = np.asarray(learned_fk.predict(np.clip(joints, lo, hi)))
        out["x_learned_fk"], out["y_learned_fk"] = lf[:, 0], lf[:, 1]
    out["x_analytic_fk"], out["y_analytic_fk"] = reached[:, 0], reached[:, 1]
    return out


def tracking_error(df) -> dict:
    """Distance between targets and reached points.

    Parameters
    ----------
    df : pandas.DataFrame
        What :func:`follow_path` returns.

    Returns
    -------
    dict of str to float
        ``analytic_rmse_cm``, ``analytic_max_cm`` and, if the learned forward
        model's columns are present, ``learned_rmse_cm``, ``learned_max_cm``:
        RMSE and maximum of the distance (cm).
    """
    out = {}
    for kind in ("analytic", "learned"):
        if f"x_{kind}_fk" not in df:
            continue
        d = np.hypot(df[f"x_{kind}_fk"] - df.x_target, df[f"y_{kind}_fk"] - df.y_target)
        out[f"{kind}_rmse_cm"] = float(np.sqrt(np.mean(d**2)))
        out[f"{kind}_max_cm"] = float(np.max(d))
    return out


def plot_path(df, ax=None, title=None):
    """Plot the target path against the paths reached through the forward models.

    Parameters
    ----------
    df : pandas.DataFrame
        What :func:`follow_path` returns.
    ax : matplotlib.axes.Axes, optional
        Where to draw (default: the current axes).
    title : str, optional
        Title of the axes.

    Returns
    -------
    matplotlib.axes.Axes
        The axes (x, y in cm, equal aspect, legend).
    """
    import matplotlib.pyplot as plt

    ax = ax or plt.gca()
    closed = len(df) > 2 and np.hypot(df.x_target.iloc[0] - df.x_target.iloc[-1],
                                      df.y_target.iloc[0] - df.y_target.iloc[-1]) < 1.5 * np.median(
        np.hypot(np.diff(df.x_target), np.diff(df.y_target)))
    xt, yt = df.x_target.to_numpy(), df.y_target.to_numpy()
    if closed:
        xt, yt = np.append(xt, xt[0]), np.append(yt, yt[0])
    ax.plot(xt, yt, "b-", lw=1.5, label="target")
    if "x_learned_fk" in df:
        ax.plot(df.x_learned_fk, df.y_learned_fk, "g.-", ms=3, lw=0.5, label="learned FK")
    ax.plot(df.x_analytic_fk, df.y_analytic_fk, "r.", ms=3, label="analytic FK")
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return ax
