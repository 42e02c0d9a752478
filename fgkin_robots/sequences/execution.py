"""Executing a task-space trajectory on the planar arm through a learned inverse kinematics.

A generated gripper path (x, y in cm, alpha in rad) is turned into joint
angles by a learned :class:`~fgkin_robots.models.ArmIK` and the reached
positions are computed with the arm's analytic forward kinematics, which only
scores (or, in the closed-loop variant, stands in for a hand-position sensor);
it never enters the learned model.

Three pieces:

- :func:`babble_near`: motor babbling concentrated on a task, as a robot that
  babbles near the demonstrated movement would do: joint angles drawn
  uniformly from the set within ``margin`` rad (max over joints) of some
  demonstrated configuration. The population codes of an IK learned from it
  span a small range and resolve it finer than those of an IK learned over the
  whole workspace.
- :func:`execute_path`: open loop (the IK's answer is sent as it is) or closed
  loop (the hand is measured after each move and the IK target corrected by
  ``gain`` times the remaining error, ``feedback_steps`` times).
- :func:`spread_scores`: how the executed path lies relative to the
  demonstrations' spread around their mean path.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fgkin import DataError

__all__ = ["babble_near", "execute_path", "spread_scores"]


def babble_near(arm, joints, n: int, *, margin: float = 0.2, seed: int = 0) -> pd.DataFrame:
    """Motor babbling within ``margin`` of given joint configurations.

    Joint angles are drawn uniformly from the union of the boxes
    ``[q - margin, q + margin]`` around every row ``q`` of ``joints``
    (rejection sampling from their bounding box, so the density is uniform
    over the union, also where boxes overlap), clipped to the arm's joint
    limits, and the poses are those the arm reaches there (``arm.forward``: the
    simulated measurement of the hand, as in :meth:`PlanarArm.babble`).

    Parameters
    ----------
    arm : PlanarArm
        The arm (its ``joint_limits`` and ``forward``).
    joints : array_like of shape (M, 3)
        Configurations the babbling stays near (rad), e.g. a learned IK's
        answers for the demonstrations' poses; rows with NaN are ignored.
    n : int
        Number of samples (>= 1).
    margin : float
        Half-width of each box, rad (> 0).
    seed : int
        Seed of the random joint angles.

    Returns
    -------
    pandas.DataFrame
        ``n`` rows: ``theta1, theta2, theta3`` (rad) and ``x, y`` (cm),
        ``alpha`` (rad).

    Raises
    ------
    DataError
        ``n < 1``, ``margin <= 0``, ``joints`` not of 3 columns, no finite row,
        or no row within the joint limits' reach.
    """
    q = np.asarray(joints, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3:
        raise DataError(f"babble_near: joints must be an (M, 3) array, got shape {q.shape}")
    if int(n) < 1:
        raise DataError(f"babble_near: n must be at least 1, got {n}")
    if not margin > 0:
        raise DataError(f"babble_near: margin must be positive, got {margin}")
    q = q[np.all(np.isfinite(q), axis=1)]
    if len(q) == 0:
        raise DataError("babble_near: joints has no finite row")
    from scipy.spatial import cKDTree

    lim_lo = np.array([a for a, _ in arm.joint_limits])
    lim_hi = np.array([b for _, b in arm.joint_limits])
    lo = np.maximum(q.min(axis=0) - margin, lim_lo)
    hi = np.minimum(q.max(axis=0) + margin, lim_hi)
    if np.any(hi <= lo):
        raise DataError("babble_near: the joints are farther than margin outside the arm's joint limits")
    tree = cKDTree(q)
    rng = np.random.default_rng(seed)
    kept, total = [], 0
    batch = max(4 * int(n), 10000)
    for _ in range(1000):
        c = lo + (hi - lo) * rng.random((batch, 3))
        d, _ = tree.query(c, p=np.inf, distance_upper_bound=margin)
        c = c[np.isfinite(d)]
        kept.append(c)
        total += len(c)
        if total >= n:
            break
    else:   # the union fills less than 1/(4000 n) of its bounding box: nothing sensible to babble
        raise DataError(f"babble_near: only {total} samples fell within margin {margin} of the joints")
    t = np.vstack(kept)[: int(n)]
    return pd.DataFrame(np.hstack([t, np.asarray(arm.forward(t))]), columns=list(arm.joints + arm.pose))


def execute_path(arm, ik, path, *, feedback_steps: int = 0, gain: float = 0.7):
    """Execute a gripper path through a learned IK, open or closed loop.

    Open loop (``feedback_steps=0``): the joints are ``ik.predict(path)``.
    Closed loop: after each move the hand is measured (``arm.forward`` stands
    in for the sensor) and the IK target moved by ``gain`` times the remaining
    pose error, ``feedback_steps`` times. A target the IK cannot answer (NaN
    row, e.g. beyond its learned range) leaves that step's joints as they were.

    Parameters
    ----------
    arm : PlanarArm
        The arm (``forward``: reached poses).
    ik : fitted estimator
        ``predict(poses) -> joints``, e.g. :class:`~fgkin_robots.models.ArmIK`.
    path : array_like of shape (T, 3)
        Desired poses: x, y (cm), alpha (rad).
    feedback_steps : int
        Corrections from the measured hand (0: open loop).
    gain : float
        Fraction of the measured error added to the target per correction,
        in (0, 1]: below 1 damps the overshoot of an IK whose error changes
        between neighbouring targets.

    Returns
    -------
    joints : ndarray of shape (T, 3)
        The executed joint angles (rad); NaN where the IK never answered.
    reached : ndarray of shape (T, 3)
        The poses reached (analytic FK).

    Raises
    ------
    DataError
        A path that is not (T, 3) or has NaN, ``feedback_steps < 0`` or
        ``gain`` outside (0, 1].
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"execute_path: path must be a (T, 3) array of x, y, alpha, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        row = int(np.argwhere(~np.isfinite(p))[0, 0])
        raise DataError(f"execute_path: path row {row} is not finite")
    if int(feedback_steps) < 0:
        raise DataError(f"execute_path: feedback_steps must be >= 0, got {feedback_steps}")
    if not 0 < gain <= 1:
        raise DataError(f"execute_path: gain must be in (0, 1], got {gain}")
    q = np.asarray(ik.predict(p), dtype=float)
    reached = np.asarray(arm.forward(np.nan_to_num(q)), dtype=float)
    reached[~np.all(np.isfinite(q), axis=1)] = np.nan
    target = p.copy()
    for _ in range(int(feedback_steps)):
        ok = np.all(np.isfinite(reached), axis=1)
        target[ok] += gain * (p[ok] - reached[ok])
        q_new = np.asarray(ik.predict(target), dtype=float)
        moved = np.all(np.isfinite(q_new), axis=1)
        q[moved] = q_new[moved]
        reached[moved] = np.asarray(arm.forward(q_new[moved]), dtype=float)
    return q, reached


def spread_scores(reached_xy, path_xy, demos_xy) -> dict:
    """Where an executed path lies relative to the demonstrations' spread around their mean path.

    Parameters
    ----------
    reached_xy : array_like of shape (T, 2)
        Executed positions (cm), one per step of the common phase grid.
    path_xy : array_like of shape (T, 2)
        The commanded path (cm) on the same grid.
    demos_xy : array_like of shape (N, T, 2)
        The demonstrations resampled onto that grid (cm).

    Returns
    -------
    dict of str to float
        ``within_spread``: fraction of steps whose executed position is no
        farther from the demonstrations' mean than the farthest demonstration
        is at that step; ``max_dev_cm``: the largest distance from the mean;
        ``max_excess_cm``: the largest of (distance from the mean minus the
        spread) over steps (<= 0: inside everywhere, by that margin);
        ``path_margin_cm``: the same for the commanded path, negated (how much
        room the IK had); ``ik_rmse_cm`` and ``ik_max_cm``: the distance
        between executed and commanded positions; ``min_spread_cm``,
        ``max_spread_cm``. A NaN row (the IK never answered) counts as outside.

    Raises
    ------
    DataError
        Shapes that do not match.
    """
    r = np.asarray(reached_xy, dtype=float)
    p = np.asarray(path_xy, dtype=float)
    R = np.asarray(demos_xy, dtype=float)
    if r.ndim != 2 or r.shape[1] != 2 or p.shape != r.shape or R.ndim != 3 or R.shape[1:] != r.shape:
        raise DataError(f"spread_scores: reached {r.shape}, path {p.shape} and demos {R.shape} must be "
                        "(T, 2), (T, 2) and (N, T, 2)")
    mean = R.mean(axis=0)
    spread = np.linalg.norm(R - mean[None], axis=2).max(axis=0)
    dev = np.linalg.norm(r - mean, axis=1)
    dev = np.where(np.isfinite(dev), dev, np.inf)
    ik = np.linalg.norm(r - p, axis=1)
    return {"within_spread": float(np.mean(dev <= spread)), "max_dev_cm": float(dev.max()),
            "max_excess_cm": float(np.max(dev - spread)),
            "path_margin_cm": float(np.min(spread - np.linalg.norm(p - mean, axis=1))),
            "ik_rmse_cm": float(np.sqrt(np.mean(ik ** 2))), "ik_max_cm": float(ik.max()),
            "min_spread_cm": float(spread.min()), "max_spread_cm": float(spread.max())}
