"""Pre-processing of the observed joint trajectories (Billard & Schaal 2001, section 2.1).

1. Filtering of small motions (Eq. 1): a DOF whose range over the trial is below ``p / 16`` is dropped
   from segmentation. *Interpretation:* the extracted Eq. 1 compares the range of DOF j with
   ``p_i / 16`` without saying what ``p_i`` is; we read ``p`` as the reference displacement of the
   trial, the largest range of any DOF, so a DOF moving less than 1/16 of the main motion is
   treated as noise from interaction torques.
2. Segmentation (Eqs. 2-4): per DOF, a motion starts when the speed exceeds ``theta_M`` and stops
   when it stays below ``theta_m`` for the quiet window ``T_0``; a change of direction is marked at
   the extremum of the position between two movements of opposite sign, provided the displacement
   since the last point exceeds the minimum displacement ``p_j``. *Interpretation:* Eq. 2
   ``theta_m = 8 p_j / (D^M - D^m)`` normalises the threshold by the DOF's range; we take the
   thresholds relative to the DOF's own peak speed, ``theta_m = theta_frac * max|dD/dt|`` (default
   1/16) and ``theta_M = 2 theta_m`` (Eq. 3). The garbled Eq. 4 ``T_0 = 2 T with dD(T) = mean`` is
   read as: T is the time the DOF needs from its motion onset until its speed first reaches its
   mean speed over the moving part, and ``T_0 = 2 T``. ``p_j`` defaults to 1/8 of the DOF's range.
   Starts and stops are refined to the nearest minimum of the speed, so the point sits where the
   joint actually leaves or reaches rest rather than where the threshold is crossed.
   A start needs the speed to stay above ``theta_m`` for twice the smoothing window (a noise spike does
   not start a motion). The points of all kept DOFs are merged into one series (points closer than
   ``merge`` s are one, at the earliest time, except the final stop, at the time the last DOF stops).
3. Parameterisation (Eq. 5): two TC neurons per DOF (positive and negative direction) whose output
   at segmentation point ``t_k`` is the displacement ``D(t_k) - D(t_{k-1})`` in their direction.

Signals are smoothed with a centred moving average (``smooth`` s) before differentiation, to keep
sensor noise from producing spurious points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgkin import DataError

__all__ = ["Segmentation", "segment", "small_motion_mask", "tc_outputs"]


@dataclass
class Segmentation:
    """The result of :func:`segment` for one trial.

    Attributes
    ----------
    points : ndarray of int, shape (K,)
        Sample indices of the merged segmentation points, increasing (first: the start, last: the stop).
    times : ndarray of shape (K,)
        Their times, s.
    active : ndarray of bool, shape (D,)
        DOFs kept by the filter of Eq. 1.
    dof_points : list of ndarray
        Per DOF, its own segmentation points (empty for dropped DOFs).
    smoothed : ndarray of shape (T, D)
        The smoothed trajectories the points were found on.
    tc : ndarray of shape (K, 2 D)
        TC outputs (Eq. 5) at each point: columns ``2 d`` (positive direction) and ``2 d + 1``
        (negative direction) of DOF d; row 0 (the start) is zero.
    theta_m, theta_M, p, T0 : ndarray of shape (D,)
        The per-DOF thresholds (rad/s, rad/s, rad, s).
    """

    points: np.ndarray
    times: np.ndarray
    active: np.ndarray
    dof_points: list
    smoothed: np.ndarray
    tc: np.ndarray
    theta_m: np.ndarray = field(repr=False)
    theta_M: np.ndarray = field(repr=False)
    p: np.ndarray = field(repr=False)
    T0: np.ndarray = field(repr=False)


def _smooth(x, n):
    if n <= 1:
        return x.copy()
    k = np.ones(n) / n
    pad = n // 2
    xp = np.pad(x, ((pad, n - 1 - pad), (0, 0)), mode="edge")
    return np.column_stack([np.convolve(xp[:, j], k, mode="valid") for j in range(x.shape[1])])


def small_motion_mask(x, ratio: float = 1.0 / 16.0) -> np.ndarray:
    """Eq. 1: the DOFs that move enough to be segmented.

    Parameters
    ----------
    x : array_like of shape (T, D)
        One trial's joint angles (rad).
    ratio : float
        Fraction of the largest range a DOF's range must reach.

    Returns
    -------
    ndarray of bool, shape (D,)
        True for the DOFs whose range is at least ``ratio`` times the
        largest range of the trial (all False for a still trial).
    """
    x = np.asarray(x, dtype=float)
    rng = np.ptp(x, axis=0)
    p = rng.max()
    return rng >= ratio * p if p > 0 else np.zeros(x.shape[1], bool)


def _dof_points(x, v, rate, theta_m, theta_M, p, T0, confirm=1):
    """Segmentation points of one DOF (indices), by the hysteresis state machine described in the module."""
    n = len(x)
    speed = np.abs(v)
    quiet_len = max(1, int(round(T0 * rate)))
    pts = []
    moving = False
    direction = 0
    last_val = x[0]
    below_since = None
    n_reversals = 0
    i = 0
    while i < n:
        if not moving:
            # a motion starts when the speed exceeds theta_M and stays above theta_m for `confirm` samples
            if speed[i] > theta_M and (speed[i:i + confirm] > theta_m).all():
                # onset: walk back to the speed minimum before the crossing
                j = i
                while j > 0 and speed[j - 1] < speed[j] and (not pts or j - 1 > pts[-1]):
                    j -= 1
                pts.append(j)
                last_val = x[j]
                moving, direction, below_since, n_reversals = True, np.sign(v[i]), None, 0
        else:
            if speed[i] < theta_m:
                if below_since is None:
                    below_since = i
                elif i - below_since >= quiet_len:
                    # stop: the speed minimum after the drop below theta_m
                    j = below_since
                    while j + 1 < n and speed[j + 1] < speed[j]:
                        j += 1
                    if abs(x[j] - last_val) < p and n_reversals == 0:
                        pts.pop()  # a blip smaller than the minimum displacement p_j: no motion
                    else:
                        pts.append(j)
                    last_val = x[j]
                    moving, below_since = False, None
                    i = j
            elif speed[i] > theta_M:
                below_since = None
                if np.sign(v[i]) != direction:
                    lo = pts[-1]
                    seg = x[lo:i + 1]
                    k = lo + int(np.argmax(seg) if direction > 0 else np.argmin(seg))
                    if abs(x[k] - last_val) >= p:
                        pts.append(k)
                        last_val = x[k]
                        n_reversals += 1
                    direction = np.sign(v[i])
        i += 1
    if moving:  # the data end during the motion or inside a quiet window shorter than T_0
        j = n - 1
        if below_since is not None:
            j = below_since
            while j + 1 < n and speed[j + 1] < speed[j]:
                j += 1
        pts.append(j)
    return np.array(sorted(set(pts)), dtype=int)


def segment(x, rate: float = 100.0, *, ratio: float = 1.0 / 16.0, theta_frac: float = 1.0 / 16.0,
            p_frac: float = 1.0 / 8.0, smooth: float | None = None, merge: float | None = None) -> Segmentation:
    """Segment one trial (Eqs. 1-5).

    Parameters
    ----------
    x : array_like of shape (T, D)
        Joint angles (rad) sampled at ``rate``.
    rate : float
        Hz.
    ratio : float
        Eq. 1 threshold on a DOF's range relative to the largest range (1/16).
    theta_frac : float
        ``theta_m`` as a fraction of the DOF's peak speed (Eq. 2; ``theta_M = 2 theta_m``, Eq. 3).
    p_frac : float
        Minimum displacement ``p_j`` between two points, as a fraction of the DOF's range.
    smooth : float, optional
        Moving-average window, s (default: 2.5% of the movement's duration, at least 0.05 s).
    merge : float, optional
        Points of different DOFs closer than this (s) are merged into the earliest (default: 6% of the
        movement's duration, at least 0.12 s).

    Returns
    -------
    Segmentation

    Raises
    ------
    DataError
        Fewer than 3 samples, NaN/infinite values, or no DOF that moves (every DOF filtered out).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 3:
        raise DataError(f"segment: need a (T, D) trajectory with T >= 3 samples, got shape {x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"segment: row {r} column {c} is not finite")
    T, D = x.shape
    if smooth is None or merge is None:
        # time scale of the movement: the span over which some DOF moves faster than 1/8 of its peak speed
        v0 = np.abs(np.gradient(_smooth(x, max(1, int(round(0.05 * rate)))), axis=0)) * rate
        fast = (v0 > v0.max(axis=0) / 8).any(axis=1)
        span = (np.flatnonzero(fast)[-1] - np.flatnonzero(fast)[0]) / rate if fast.any() else T / rate
        smooth = max(0.05, 0.025 * span) if smooth is None else smooth
        merge = max(0.12, 0.06 * span) if merge is None else merge
    xs = _smooth(x, int(round(smooth * rate)))
    v = np.gradient(xs, axis=0) * rate
    active = small_motion_mask(x, ratio)
    if not active.any():
        raise DataError("segment: no DOF moves (every DOF has zero range)")
    rng = np.ptp(xs, axis=0)
    theta_m = theta_frac * np.abs(v).max(axis=0)
    theta_M = 2.0 * theta_m
    p = p_frac * rng
    T0 = np.zeros(D)
    dof_pts = []
    for d in range(D):
        if not active[d]:
            dof_pts.append(np.zeros(0, int))
            continue
        sp = np.abs(v[:, d])
        moving = np.flatnonzero(sp > theta_M[d])
        # onset for Eq. 4: the first sample of a run above theta_M lasting at least the smoothing window
        run = max(2, int(round(smooth * rate)))
        above = np.convolve((sp > theta_M[d]).astype(float), np.ones(run), mode="valid") >= run
        onset = int(np.flatnonzero(above)[0]) if above.any() else moving[0]
        mean_speed = sp[moving[0]:moving[-1] + 1].mean()
        reach = np.flatnonzero(sp[onset:] >= mean_speed)
        T0[d] = 2.0 * (reach[0] if len(reach) else 1) / rate
        dof_pts.append(_dof_points(xs[:, d], v[:, d], rate, theta_m[d], theta_M[d], p[d], T0[d], 2 * run))
    allp = np.sort(np.concatenate(dof_pts))
    merged = []
    for k in allp:
        if not merged or (k - merged[-1]) / rate > merge:
            merged.append(int(k))
    if len(merged) > 1:
        merged[-1] = int(allp[-1])  # the trial ends when the last DOF stops
    points = np.array(merged, dtype=int)
    return Segmentation(points, points / rate, active, dof_pts, xs, tc_outputs(xs, points, active),
                        theta_m, theta_M, p, T0)


def tc_outputs(x, points, active) -> np.ndarray:
    """Eq. 5: outputs of the 2 D TC neurons at each point, the displacement since the previous point split by sign.

    Parameters
    ----------
    x : array_like of shape (T, D)
        Joint angles (rad).
    points : sequence of int
        Sample indices of the K segmentation points.
    active : array_like of bool, shape (D,)
        DOFs kept (:func:`small_motion_mask`).

    Returns
    -------
    ndarray of shape (K, 2 D)
        Positive and negative parts of each DOF's displacement; dropped DOFs
        output zero (``y_TC = 0``), row 0 is zero.
    """
    x = np.asarray(x, dtype=float)
    D = x.shape[1]
    out = np.zeros((len(points), 2 * D))
    if len(points) > 1:
        dx = np.diff(x[points], axis=0) * np.asarray(active, float)
        out[1:, 0::2] = np.maximum(dx, 0)
        out[1:, 1::2] = np.maximum(-dx, 0)
    return out
