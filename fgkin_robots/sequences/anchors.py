"""The libraries people use for this today, behind the same interface (the ``[pbd-bench]`` extra).

- :class:`GMRTrajectory`: time-indexed Gaussian mixture regression with ``gmr``
  (a GMM over (phase, x) fitted by EM, x predicted given the phase);
- :class:`ProMPTrajectory`: ``movement_primitives`` ProMP (Gaussian basis
  weights per dimension, their distribution over the demonstrations),
  conditioned on start / goal / via-points by its own Gaussian conditioning;
- :class:`DMPTrajectory`: ``movement_primitives`` DMP imitating the mean of the
  phase-aligned demonstrations, run open loop from a new start and/or to a
  new goal.

None of these packages is a dependency of fgkin: ``pip install 'fgkin[pbd-bench]'``
(gmr, movement_primitives and the numpy, scipy and pytransform3d that
movement_primitives needs but does not declare). :func:`register_anchors`
registers the learners whose package imports; the benchmark calls it.
"""

from __future__ import annotations

import numpy as np

from fgkin import DataError

from ._interp import interp_columns
from .base import Generated, SequenceLearner, register_learner
from .demos import Demonstrations

__all__ = ["GMRTrajectory", "ProMPTrajectory", "DMPTrajectory", "anchors_available", "register_anchors"]


def _import(name):
    try:
        if name == "gmr":
            import gmr
            return gmr
        if name == "promp":
            from movement_primitives.promp import ProMP
            return ProMP
        from movement_primitives.dmp import DMP
        return DMP
    except ImportError as e:
        raise DataError(f"this anchor needs the [pbd-bench] extra (pip install 'fgkin[pbd-bench]'): {e}") from None


def anchors_available() -> dict:
    """Which anchors' packages import.

    Returns
    -------
    dict of str to bool
        ``{"gmr": ..., "promp": ..., "dmp": ...}``.
    """
    out = {}
    for k in ("gmr", "promp", "dmp"):
        try:
            _import(k)
            out[k] = True
        except DataError:
            out[k] = False
    return out


class GMRTrajectory(SequenceLearner):
    """Time-indexed Gaussian mixture regression (``gmr``).

    Parameters
    ----------
    n_components : int, default 10
    random_state : int, default 0
        Seed of the EM initialisation.
    """

    has_std = True

    def __init__(self, n_components: int = 10, random_state: int = 0):
        self.n_components = n_components
        self.random_state = random_state

    def _fit(self, demos: Demonstrations) -> None:
        gmr = _import("gmr")
        X = np.vstack([np.column_stack([demos.phase(i), a]) for i, a in enumerate(demos)])
        self.gmm_ = gmr.GMM(n_components=self.n_components, random_state=self.random_state).from_samples(X)

    def _generate(self, phase, start, goal, via, context) -> Generated:
        # the mixture conditioned on the phase, vectorised over steps (gmr's predict gives the same mean)
        g = self.gmm_
        mu_s, mu_x = g.means[:, 0], g.means[:, 1:]
        c_ss, c_xs, c_xx = g.covariances[:, 0, 0], g.covariances[:, 1:, 0], g.covariances[:, 1:, 1:]
        log_r = np.log(g.priors)[None] - 0.5 * (phase[:, None] - mu_s[None]) ** 2 / c_ss[None] \
            - 0.5 * np.log(2 * np.pi * c_ss)[None]
        r = np.exp(log_r - log_r.max(axis=1, keepdims=True))
        r /= r.sum(axis=1, keepdims=True)                                           # (n, k)
        m = mu_x[None] + (c_xs / c_ss[:, None])[None] * (phase[:, None, None] - mu_s[None, :, None])  # (n, k, D)
        var_k = np.diagonal(c_xx, axis1=1, axis2=2) - c_xs ** 2 / c_ss[:, None]     # (k, D)
        mean = np.einsum("nk,nkd->nd", r, m)
        var = np.einsum("nk,nkd->nd", r, var_k[None] + m ** 2) - mean ** 2
        return Generated(mean, np.sqrt(np.maximum(var, 0.0)))


class ProMPTrajectory(SequenceLearner):
    """Probabilistic movement primitive (``movement_primitives.promp.ProMP``).

    Parameters
    ----------
    n_weights : int, default 20
        Basis functions per dimension.
    n_grid : int, default 200
        Phase samples the demonstrations are resampled onto for the fit.
    condition_std : float, default 1e-3
        Standard deviation of a start / goal / via condition (data units).
    """

    supports = frozenset({"start", "goal", "via"})
    has_std = True

    def __init__(self, n_weights: int = 20, n_grid: int = 200, condition_std: float = 1e-3):
        self.n_weights = n_weights
        self.n_grid = n_grid
        self.condition_std = condition_std

    def _fit(self, demos: Demonstrations) -> None:
        ProMP = _import("promp")
        Y = demos.resample(self.n_grid)
        T = np.tile(np.linspace(0.0, 1.0, self.n_grid), (demos.n_demos, 1))
        self.promp_ = ProMP(n_dims=demos.n_dims, n_weights_per_dim=self.n_weights)
        self.promp_.imitate(T, Y)

    def _generate(self, phase, start, goal, via, context) -> Generated:
        p = self.promp_
        cov = (self.condition_std ** 2) * np.eye(self.n_dims_)
        for s, v in ([(0.0, start)] if start is not None else []) + ([(1.0, goal)] if goal is not None else []) \
                + list(via or []):
            p = p.condition_position(v, y_cov=cov, t=s, t_max=1.0)
        return Generated(p.mean_trajectory(phase), np.sqrt(np.maximum(p.var_trajectory(phase), 0.0)))


class DMPTrajectory(SequenceLearner):
    """Dynamic movement primitive (``movement_primitives.dmp.DMP``) imitating the demonstrations' mean.

    Parameters
    ----------
    n_weights : int, default 25
        Forcing-term weights per dimension.
    n_grid : int, default 1000
        Phase samples of the imitated mean (the DMP's time step is 1 / (n_grid - 1)).
    """

    supports = frozenset({"start", "goal"})

    def __init__(self, n_weights: int = 25, n_grid: int = 1000):
        self.n_weights = n_weights
        self.n_grid = n_grid

    def _fit(self, demos: Demonstrations) -> None:
        DMP = _import("dmp")
        self.grid_ = np.linspace(0.0, 1.0, self.n_grid)
        mean = demos.mean(self.n_grid)
        self.dmp_ = DMP(n_dims=demos.n_dims, execution_time=1.0, dt=1.0 / (self.n_grid - 1),
                        n_weights_per_dim=self.n_weights)
        self.dmp_.imitate(self.grid_, mean)
        self.start_, self.goal_ = mean[0].copy(), mean[-1].copy()

    def _generate(self, phase, start, goal, via, context) -> Generated:
        import copy

        d = copy.deepcopy(self.dmp_)
        d.configure(start_y=self.start_ if start is None else start, goal_y=self.goal_ if goal is None else goal)
        try:
            t, y = d.open_loop()
        except Exception:  # the compiled integrator is optional in movement_primitives
            t, y = d.open_loop(step_function="rk4")
        t = t / t[-1]
        return Generated(interp_columns(phase, t, y))


def register_anchors() -> list[str]:
    """Register the anchors whose packages import (``gmr-10``, ``promp-20``, ``dmp-25``).

    Returns
    -------
    list of str
        The names registered.
    """
    ok = anchors_available()
    names = []
    if ok["gmr"]:
        register_learner("gmr-10", lambda **kw: GMRTrajectory(**{"n_components": 10, **kw}),
                         test_params={"n_components": 3})
        names.append("gmr-10")
    if ok["promp"]:
        register_learner("promp-20", lambda **kw: ProMPTrajectory(**{"n_weights": 20, **kw}),
                         test_params={"n_weights": 8, "n_grid": 50})
        names.append("promp-20")
    if ok["dmp"]:
        register_learner("dmp-25", lambda **kw: DMPTrajectory(**{"n_weights": 25, **kw}),
                         test_params={"n_weights": 8, "n_grid": 100})
        names.append("dmp-25")
    return names
