"""Which gripper targets the planar arm can reach, and a held-out mix of reachable and unreachable ones.

A target (x, y, alpha) is reachable when the elbow-down inverse exists within
the joint limits: the wrist (the target minus the last link) within reach of
the first two links, theta2 = arccos(...) within its limits, and theta1 and
theta3 = alpha - theta1 - theta2 (not wrapped: alpha is the sum of the joints,
as the babbling measures it) within theirs. :func:`reachability_mix` draws
targets of four kinds for testing a model's reachability score: reachable
ones (joints drawn uniformly within the limits, like the babbling), wrists
beyond reach, wrists inside the inner hole the elbow limit leaves, and
reachable positions with orientations the wrist cannot take.
"""

from __future__ import annotations

import numpy as np

from .kinematics import PlanarArm

__all__ = ["reachable", "reachability_mix"]


def _violation(arm: PlanarArm, poses):
    """Per pose: how far (rad, or cm for the wrist distance) it is from reachable; 0 if reachable."""
    p = np.atleast_2d(np.asarray(poses, dtype=float))
    l1, l2, _ = arm.link_lengths
    r, _, (t1, t2, t3) = arm._elbow_down(p)   # theta3 = alpha - theta1 - theta2, not wrapped
    (lo1, hi1), (lo2, hi2), (lo3, hi3) = arm.joint_limits
    r_min = np.sqrt(max(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(min(hi2, np.pi)), 0.0))
    r_max = np.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(max(lo2, 0.0)))
    dist = np.maximum(r - r_max, 0.0) + np.maximum(r_min - r, 0.0)
    ang = sum(np.maximum(lo - t, 0.0) + np.maximum(t - hi, 0.0) for t, (lo, hi) in zip((t1, t2, t3), arm.joint_limits))
    return dist, ang


def reachable(arm: PlanarArm, poses) -> np.ndarray:
    """Which poses the arm reaches elbow-down within its joint limits.

    Parameters
    ----------
    arm : PlanarArm
        The arm.
    poses : array_like of shape (N, 3) or DataFrame
        Gripper poses (x, y in cm, alpha in rad).

    Returns
    -------
    ndarray of bool, shape (N,)
        True where the pose is reachable.
    """
    dist, ang = _violation(arm, poses)
    return (dist <= 1e-9) & (ang <= 1e-9)


def reachability_mix(arm: PlanarArm | None = None, n: int = 2000, *, seed: int = 0, margin_cm: float = 1.0,
                     margin_rad: float = 0.1):
    """A shuffled mix of reachable and unreachable targets, about half of each.

    Parameters
    ----------
    arm : PlanarArm, optional
        Geometry and limits (default: the paper's arm).
    n : int
        Number of targets; half reachable, the rest split evenly over the
        three unreachable kinds.
    seed : int
        Seed of the draw.
    margin_cm, margin_rad : float
        Unreachable targets miss by at least this much: the wrist beyond
        reach or inside the hole by ``margin_cm``, a joint outside its limits
        by ``margin_rad``.

    Returns
    -------
    pandas.DataFrame with columns ``x, y, alpha, reachable, kind`` (kind one of
    ``"reachable", "beyond reach", "inner hole", "orientation"``).
    """
    import pandas as pd

    arm = arm or PlanarArm()
    rng = np.random.default_rng(seed)
    l1, l2, l3 = arm.link_lengths
    lo = np.array([a for a, _ in arm.joint_limits])
    hi = np.array([b for _, b in arm.joint_limits])
    n_ok = n // 2
    n_bad = [(n - n_ok) // 3 + (1 if i < (n - n_ok) % 3 else 0) for i in range(3)]
    parts = [(arm.forward(lo + (hi - lo) * rng.random((n_ok, 3))), "reachable")]
    alpha_lo, alpha_hi = lo.sum(), hi.sum()
    dist_min = np.sqrt(max(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(min(hi[1], np.pi)), 0.0))

    def around(wrist_r, count):
        phi = rng.uniform(-np.pi, np.pi, count)
        a = rng.uniform(alpha_lo, alpha_hi, count)
        return np.column_stack([wrist_r * np.cos(phi) + l3 * np.cos(a), wrist_r * np.sin(phi) + l3 * np.sin(a), a])

    for kind, count in zip(("beyond reach", "inner hole", "orientation"), n_bad):
        got = np.zeros((0, 3))
        while len(got) < count:
            m = 4 * count
            if kind == "beyond reach":
                cand = around(rng.uniform(l1 + l2 + margin_cm, l1 + l2 + 15.0, m), m)
            elif kind == "inner hole":
                cand = around(rng.uniform(0.0, max(dist_min - margin_cm, 0.0), m), m)
            else:   # a reachable position with another gripper angle
                pos = arm.forward(lo + (hi - lo) * rng.random((m, 3)))
                cand = np.column_stack([pos[:, :2], rng.uniform(alpha_lo, alpha_hi, m)])
            dist, ang = _violation(arm, cand)
            bad = (dist >= margin_cm) if kind != "orientation" else ((dist <= 1e-9) & (ang >= margin_rad))
            got = np.vstack([got, cand[bad]])
        parts.append((got[:count], kind))
    pose = np.vstack([p for p, _ in parts])
    kinds = np.concatenate([[k] * len(p) for p, k in parts])
    order = rng.permutation(len(pose))
    df = pd.DataFrame(pose[order], columns=list(arm.pose))
    df["reachable"] = reachable(arm, df[list(arm.pose)].to_numpy())
    df["kind"] = kinds[order]
    return df
