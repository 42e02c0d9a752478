"""Synthetic recordings of a person drawing a figure eight with the left arm, at 100 Hz.

Each repetition starts and ends at rest in the same posture. In between, the hand draws a vertical
figure eight: the shoulder's flexion/extension (SFE) and the elbow (EB) follow ``sin(phi)`` (up
and down), the shoulder's abduction/adduction (SAA) ``sin(2 phi)`` (side to side), while the phase
``phi`` runs from 0 to 2 pi with a speed that rises and falls along half cosines over the first and
last 15% of the movement (so it starts and stops smoothly). The humeral rotation (SHR) is not
moved voluntarily: it only shows small movements driven by the interaction torques
(proportional to the SFE acceleration) and sensor noise; this is the DOF the filter of Eq. 1
must drop. Amplitude and speed of each repetition vary by up to ``variation`` (uniformly,
+-15% by default); every channel carries Gaussian sensor noise.

Known segment boundaries (by construction): the start, the stop and every change of direction of
a voluntarily moved DOF, i.e. ``phi`` in {0, pi/4, pi/2, 3pi/4, 5pi/4, 3pi/2, 7pi/4, 2pi}. Between
them the signs of (dSFE, dSAA) run through the four features A(+,+) B(+,-) C(-,-) D(-,+) as
A B C D C B A.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgkin import DataError

from ..sequences.demos import Demonstrations

__all__ = ["FigureEight", "figure_eight", "figure_eight_demos", "figure_eight_boundaries", "figure_eight_cases", "DIMS",
           "BOUNDARY_PHASES"]

DIMS = ("SFE", "SAA", "SHR", "EB")
BOUNDARY_PHASES = np.array([0.0, 0.25, 0.5, 0.75, 1.25, 1.5, 1.75, 2.0]) * np.pi
#: posture (rad) about which the eight is drawn, and the amplitude of each voluntary DOF (rad)
POSTURE = {"SFE": 0.7, "SAA": 0.35, "SHR": 0.0, "EB": 1.0}
AMPLITUDE = {"SFE": 0.35, "SAA": 0.22, "EB": 0.30}


@dataclass
class FigureEight:
    """The recordings and their ground truth.

    Attributes
    ----------
    demos : Demonstrations
        One demonstration per repetition, dims ``SFE, SAA, SHR, EB`` (rad), time stamps in s.
    boundaries : list of ndarray
        Per repetition, the times (s) of the known segmentation points (start, direction changes, stop).
    amplitude, period : ndarray of shape (n_reps,)
        Each repetition's amplitude factor and duration of the movement (s).
    """

    demos: Demonstrations
    boundaries: list
    amplitude: np.ndarray
    period: np.ndarray


RAMP = 0.15


def _phase_profile(u, ramp=RAMP):
    """Fraction of the eight drawn at normalised time u in [0, 1]: the speed rises along a half cosine over
    the first ``ramp`` of the movement, stays constant, and falls symmetrically over the last ``ramp``."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    # integral of the speed profile, normalised so that the whole movement is 1
    def up(w):  # integral of (1 - cos(pi w / ramp)) / 2 from 0 to w, w in [0, ramp]
        return 0.5 * (w - ramp / np.pi * np.sin(np.pi * w / ramp))
    total = 1.0 - ramp
    out = np.where(u < ramp, up(u), up(ramp) + (u - ramp))
    out = np.where(u > 1 - ramp, total - up(1 - u), out)
    return out / total


def figure_eight(n_reps: int = 6, seed: int = 0, rate: float = 100.0, period: float = 2.0, variation: float = 0.15,
                 noise: float = 0.002, rest: float = 0.5, interaction: float = 0.008) -> FigureEight:
    """Generate the figure-eight recordings with their known segment boundaries.

    Parameters
    ----------
    n_reps : int
        Repetitions (demonstrations), at least 1.
    seed : int
        Seed of the generator (amplitudes, periods, noise).
    rate : float
        Sampling rate, Hz.
    period : float
        Mean duration of one figure eight, s.
    variation : float
        Largest relative change of amplitude and of speed between repetitions (0.15 = +-15%).
    noise : float
        Standard deviation of the sensor noise, rad.
    rest : float
        Time at rest before and after each movement, s.
    interaction : float
        Peak SHR deflection driven by the interaction torques, rad.

    Returns
    -------
    FigureEight

    Raises
    ------
    DataError
        For a non-positive count, rate or period, or a variation outside [0, 0.5).
    """
    if int(n_reps) != n_reps or n_reps < 1:
        raise DataError(f"n_reps must be a positive integer, got {n_reps!r}")
    for name, v in (("rate", rate), ("period", period)):
        if not (np.isfinite(v) and v > 0):
            raise DataError(f"{name} must be positive, got {v!r}")
    if not 0 <= variation < 0.5:
        raise DataError(f"variation must be in [0, 0.5), got {variation!r}")
    if rest < 0 or noise < 0:
        raise DataError("rest and noise must be non-negative")
    rng = np.random.default_rng(seed)
    amps = 1 + variation * rng.uniform(-1, 1, int(n_reps))
    periods = period * (1 + variation * rng.uniform(-1, 1, int(n_reps)))
    grid = np.linspace(0, 1, 4001)
    phase_of_u = 2 * np.pi * _phase_profile(grid)
    trajs, bounds = [], []
    for A, P in zip(amps, periods):
        n = int(round((2 * rest + P) * rate)) + 1
        t = np.arange(n) / rate
        phi = 2 * np.pi * _phase_profile((t - rest) / P)
        # interaction torque ~ SFE acceleration (second derivative of sin(phi(t)))
        sfe = np.sin(phi)
        acc = np.gradient(np.gradient(sfe, t), t)
        x = np.empty((n, 4))
        x[:, 0] = POSTURE["SFE"] + A * AMPLITUDE["SFE"] * sfe
        x[:, 1] = POSTURE["SAA"] + A * AMPLITUDE["SAA"] * np.sin(2 * phi)
        x[:, 2] = POSTURE["SHR"] + interaction * acc / max(np.abs(acc).max(), 1e-12)
        x[:, 3] = POSTURE["EB"] + A * AMPLITUDE["EB"] * sfe
        x += rng.normal(0, noise, x.shape)
        trajs.append(x)
        bounds.append(rest + P * np.interp(BOUNDARY_PHASES, phase_of_u, grid))
    demos = Demonstrations(trajs, dims=DIMS, rate=rate, min_demos=1)
    return FigureEight(demos, bounds, amps, periods)


def figure_eight_demos(n_reps: int = 6, seed: int = 0, with_shr: bool = True, **kw) -> Demonstrations:
    """The figure-eight recordings as :class:`~fgkin_robots.sequences.Demonstrations` (see :func:`figure_eight`
    for the keywords).

    Parameters
    ----------
    n_reps : int
        Repetitions (demonstrations).
    seed : int
        Seed of the generator.
    with_shr : bool
        Keep the humeral rotation; False leaves it out (the DOF that only
        carries interaction-torque movements and noise), for scores over the
        voluntary DOFs SFE, SAA, EB only.
    **kw
        Further keywords of :func:`figure_eight`.

    Returns
    -------
    Demonstrations
        Joint angles (rad) at 100 Hz by default.

    Raises
    ------
    DataError
        Bad generator settings.
    """
    d = figure_eight(n_reps, seed, **kw).demos
    if with_shr:
        return d
    keep = [0, 1, 3]
    return Demonstrations([x[:, keep] for x in d.trajectories], d.times, [d.dims[j] for j in keep], min_demos=1)


def figure_eight_boundaries(n_reps: int = 6, seed: int = 0, **kw) -> list:
    """Known segmentation times per repetition.

    Parameters
    ----------
    n_reps : int
        Repetitions.
    seed : int
        Seed of the generator.
    **kw
        Further keywords of :func:`figure_eight`.

    Returns
    -------
    list of ndarray
        The boundary times (s) of each repetition.
    """
    return figure_eight(n_reps, seed, **kw).boundaries


def figure_eight_cases(quick: bool = False, with_shr: bool = False) -> list:
    """Loader for the sequence benchmark's data-set registry: one ``SequenceCase`` with the 6 repetitions
    (seed 0), the voluntary DOFs only by default (the still humeral rotation would otherwise dominate a
    range-normalised score).

    Parameters
    ----------
    quick : bool
        Accepted and changes nothing (the data are small).
    with_shr : bool
        Keep the humeral rotation.

    Returns
    -------
    list of SequenceCase
        One case.
    """
    from ..sequences.datasets import SequenceCase

    f = figure_eight(6, 0)
    demos = figure_eight_demos(6, 0, with_shr=with_shr)
    return [SequenceCase("figure eight", demos, units="rad",
                         info={"boundaries": f.boundaries, "amplitude": f.amplitude, "period": f.period})]
