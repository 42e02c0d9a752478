"""Generated demonstrations: pick and place for the 3-joint arm, and noisy rectangles.

Pick and place (the paper's Figs. 16-17): the gripper goes from a home pose
down to an object, lifts it, carries it and puts it down, as minimum-jerk
segments between task-space via-points, converted to joint angles by the
arm's closed-form inverse kinematics. Demonstrations differ as a person's
would: segment durations and the overall duration vary by up to +-20% (each
demonstration is a time-warped version of the nominal timing), the inner
via-points are jittered by 1-2 cm, and the recorded joints carry sensor
noise. Both ends are constrained (the same home and place poses), as in
Fig. 16.
"""

from __future__ import annotations

import numpy as np

from fgkin import DataError

from ..kinematics import PlanarArm
from ..trajectory import rectangle
from .demos import Demonstrations

__all__ = ["PICK_PLACE_VIA", "minimum_jerk", "pick_place_demos", "noisy_rectangle_demos"]

#: Nominal task-space via-points (x cm, y cm, gripper angle rad): home, above
#: the object, at the object, lifted, above the place, placed.
PICK_PLACE_VIA = np.array([
    [14.0, 28.0, 0.0],
    [30.0, 22.0, -0.6],
    [30.0, 14.0, -0.6],
    [30.0, 22.0, -0.6],
    [16.0, 20.0, -0.3],
    [16.0, 12.0, -0.3],
])


def minimum_jerk(a, b, tau):
    """Rest-to-rest minimum-jerk interpolation.

    Parameters
    ----------
    a, b : array_like of shape (D,)
        Start and end points.
    tau : array_like of shape (T,)
        Normalised times, clipped to [0, 1].

    Returns
    -------
    ndarray of shape (T, D)
        ``a + (b - a) (10 tau^3 - 15 tau^4 + 6 tau^5)``.

    Examples
    --------
    >>> from fgkin_robots.sequences.pick_place import minimum_jerk
    >>> minimum_jerk([0.0], [2.0], [0.0, 0.5, 1.0]).ravel()
    array([0., 1., 2.])
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    h = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a[None, :] + (b - a)[None, :] * h[:, None]


def _task_path(via, seg_durations, rate):
    """Minimum-jerk path through ``via`` with the given segment durations, sampled at ``rate`` Hz."""
    edges = np.concatenate([[0.0], np.cumsum(seg_durations)])
    n = int(round(edges[-1] * rate)) + 1
    t = np.linspace(0.0, edges[-1], n)
    seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(seg_durations) - 1)
    out = np.empty((n, via.shape[1]))
    for k in range(len(seg_durations)):
        m = seg == k
        out[m] = minimum_jerk(via[k], via[k + 1], (t[m] - edges[k]) / seg_durations[k])
    return t, out


def pick_place_demos(n_demos: int = 7, *, seed: int = 0, duration: float = 4.0, rate: float = 100.0,
                     jitter_cm: tuple = (1.0, 2.0), duration_spread: float = 0.2, noise_rad: float = 0.003,
                     space: str = "joint", arm: PlanarArm | None = None):
    """Pick-and-place demonstrations for the 3-joint arm.

    Parameters
    ----------
    n_demos : int, default 7
    seed : int
        Seed of the variability (one ``numpy.random.default_rng(seed)``).
    duration : float, default 4.0
        Nominal duration of the movement, s.
    rate : float, default 100.0
        Sampling rate, Hz.
    jitter_cm : (low, high), default (1, 2)
        Each inner via-point moves by a distance drawn uniformly from this
        range (cm) in a random direction; home and place poses stay fixed.
    duration_spread : float, default 0.2
        Overall duration and each segment's share vary by up to this fraction.
    noise_rad : float, default 0.003
        Standard deviation of the joint sensor noise, rad (joint space) or the
        equivalent cm noise ``noise_rad * 20`` (task space).
    space : {"joint", "task"}
        ``"joint"``: dimensions theta1..3 (rad); ``"task"``: the gripper pose
        x, y (cm) and alpha (rad), ready for an IK.
    arm : PlanarArm, optional
        Default geometry (links 20, 20, 10 cm) if None.

    Returns
    -------
    demos : Demonstrations
    info : dict
        ``via`` (the nominal via-points), ``via_demos`` (each demonstration's, (N, 6, 3)).
    """
    if n_demos < 2:
        raise DataError(f"n_demos must be at least 2, got {n_demos}")
    if space not in ("joint", "task"):
        raise DataError(f"space must be 'joint' or 'task', got {space!r}")
    arm = arm or PlanarArm()
    rng = np.random.default_rng(seed)
    n_seg = len(PICK_PLACE_VIA) - 1
    base_share = np.array([1.2, 0.8, 0.8, 1.4, 0.8])
    base_share = base_share / base_share.sum()
    trajs, times, vias = [], [], []
    for _ in range(n_demos):
        via = PICK_PLACE_VIA.copy()
        for k in range(1, n_seg):
            r = rng.uniform(*jitter_cm)
            a = rng.uniform(0, 2 * np.pi)
            via[k, :2] += r * np.array([np.cos(a), np.sin(a)])
        total = duration * rng.uniform(1 - duration_spread, 1 + duration_spread)
        share = base_share * rng.uniform(1 - duration_spread, 1 + duration_spread, n_seg)
        seg = total * share / share.sum()
        t, path = _task_path(via, seg, rate)
        if space == "joint":
            x = np.asarray(arm.inverse(path)) + rng.normal(0.0, noise_rad, (len(t), 3))
        else:
            x = path + rng.normal(0.0, 1.0, (len(t), 3)) * np.array([noise_rad * 20.0, noise_rad * 20.0, noise_rad])
        trajs.append(x)
        times.append(t)
        vias.append(via)
    dims = list(PlanarArm.joints) if space == "joint" else list(PlanarArm.pose)
    return Demonstrations(trajs, times, dims), {"via": PICK_PLACE_VIA.copy(), "via_demos": np.array(vias)}


def noisy_rectangle_demos(n_demos: int = 5, sigma: float = 0.5, *, seed: int = 0, lo: float = 10.0,
                          hi: float = 30.0, step: float = 0.5, rate: float = 20.0):
    """Demonstrations of the benchmark's rectangle with N(0, sigma^2) noise (cm) on x and y.

    Parameters
    ----------
    n_demos : int
        Number of demonstrations.
    sigma : float
        Noise standard deviation (cm), >= 0.
    seed : int
        Seed of the noise.
    lo, hi, step : float
        The rectangle (:func:`fgkin_robots.trajectory.rectangle`), cm.
    rate : float
        Sampling rate (Hz) of the time stamps.

    Raises
    ------
    DataError
        A negative ``sigma``.

    Returns
    -------
    demos : Demonstrations
        Dimensions ``x, y`` (cm); every demonstration has the rectangle's
        samples (``rectangle(lo, hi, step)``, 160 with the defaults).
    truth : ndarray of shape (T, 2)
        The noise-free rectangle on the same samples (phase ``linspace(0, 1, T)``).
    """
    if sigma < 0:
        raise DataError(f"sigma must be non-negative, got {sigma}")
    rng = np.random.default_rng(seed)
    truth = rectangle(lo, hi, step)[:, :2]
    trajs = [truth + rng.normal(0.0, sigma, truth.shape) for _ in range(n_demos)]
    return Demonstrations(trajs, dims=["x", "y"], rate=rate), truth
