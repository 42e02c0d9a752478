"""A second-order dynamic factor graph: noisy demonstrations of one path, smoothed over (position, velocity).

Each dimension is one chain over knots of the phase whose variable is the
pair (position x, velocity v), both population-coded: x on ``n_states``
neurons over the demonstrations' range, v on ``n_velocity`` neurons over the
range of their steps between knots. The transition factor moves x by v (the
mass split between the two neurons either side of x + v) and keeps v with
probability ``stay``, else draws it anew, so that a path is piecewise
straight: on a straight stretch the chain pools every knot of it, and at a
corner the velocity switches instead of being averaged across it (the
rounding that limits any fixed-bandwidth smoother, including
:class:`~fgkin_robots.sequences.FGTrajectory`'s first-order chain). The
time-indexed factor at each knot is the likelihood of the demonstrations
there: a Gaussian at their pointwise mean with the variance of that mean
(their pooled spread over N). ``stay`` is chosen among ``stay_candidates``
by the marginal likelihood of the demonstrations (the chain's log partition
function under that evidence), never against a truth.

Generation is inference on the chain (:class:`fgkin.chain.Chain`): the
posterior mean of x at each knot and its standard deviation from the
marginals, linearly interpolated onto the requested phases. Start, goal and
via-points are soft evidence on their knots, in place of the demonstrations'
time-indexed factor there. A value beyond the position code's range (the
demonstrations' range widened by ``margin``) by more than a neuron spacing is
clipped to it with an :class:`~fgkin_robots.OutOfRangeWarning` (the
generation does not reach it); closer ones are clipped quietly.
"""

from __future__ import annotations

import numpy as np

from fgkin import DataError
from fgkin.chain import Chain

from ._interp import interp_columns
from .base import Generated, SequenceLearner, _clip_to_range
from .demos import Demonstrations
from .fg import _moments

__all__ = ["FGVelocityTrajectory"]


class FGVelocityTrajectory(SequenceLearner):
    """Smoothing of noisy demonstrations of one path on a (position, velocity) chain per dimension.

    For demonstrations that repeat one path with measurement noise (the
    noisy rectangle); movements whose demonstrations differ in more than noise
    are better served by :class:`~fgkin_robots.sequences.FGTrajectory`.

    Parameters
    ----------
    n_states : int or "auto", default "auto"
        Position neurons per dimension; ``"auto"``: a spacing of one
        observation standard deviation (the pointwise mean's standard error),
        between 10 and ``max_states`` neurons.
    max_states : int, default 120
        Upper bound of the ``"auto"`` choice (the chain has n_states *
        n_velocity joint states and a dense transition table over them).
    n_velocity : int, default 17
        Velocity neurons per dimension, symmetric about zero (odd: rest is one
        of them) up to the largest step of the demonstrations' mean between
        knots, widened by ``margin``.
    n_knots : int or None, default None
        Chain length (None: the demonstrations' mean length, one knot per sample).
    stay_candidates : sequence of float, default (0.8, 0.95, 0.99)
        Probabilities of keeping the velocity from one knot to the next;
        the one with the largest marginal likelihood of the demonstrations is used.
    margin : float, default 0.1
        The position and velocity codes span their ranges widened by this fraction on each side.
    evidence_std : float, default 0.5
        Standard deviation of start / goal / via evidence, in position neuron spacings.

    Attributes
    ----------
    knots_ : ndarray of shape (T,)
    centres_ : list of ndarray of shape (K_d,)
        Position neuron centres per dimension.
    velocities_ : list of ndarray of shape (n_velocity,)
        Velocity neuron centres per dimension (data units per knot).
    observation_std_ : ndarray of shape (D,)
        Standard deviation of the time-indexed factor (the pointwise mean's standard error).
    stay_ : list of float
        Chosen velocity persistence per dimension.
    log_evidence_ : list of dict
        Log marginal likelihood of the demonstrations for each candidate, per dimension.
    likelihoods_ : list of ndarray of shape (T, n_states)
        Time-indexed factor's message to the position at each knot.
    chains_ : list of fgkin.chain.Chain
        Each dimension's chain over the n_states * n_velocity joint states (position-major).

    Examples
    --------
    Smooth the five noisy demonstrations of the rectangle and compare with the true path:

    >>> from fgkin_robots.sequences import FGVelocityTrajectory, load_dataset, trajectory_nrmse
    >>> case = load_dataset("rectangle")[0]
    >>> model = FGVelocityTrajectory(n_states=30, n_velocity=9, n_knots=40).fit(case.demos)
    >>> out = model.generate()
    >>> out.columns.tolist()
    ['phase', 't', 'x', 'y', 'x_std', 'y_std']
    >>> round(trajectory_nrmse(case.truth, out[["x", "y"]]), 3)
    0.011
    """

    supports = frozenset({"start", "goal", "via"})
    has_std = True

    def __init__(self, n_states: int | str = "auto", max_states: int = 120, n_velocity: int = 17,
                 n_knots: int | None = None, stay_candidates=(0.8, 0.95, 0.99), margin: float = 0.1,
                 evidence_std: float = 0.5):
        self.n_states = n_states
        self.max_states = max_states
        self.n_velocity = n_velocity
        self.n_knots = n_knots
        self.stay_candidates = stay_candidates
        self.margin = margin
        self.evidence_std = evidence_std

    def _check_params(self):
        if not (self.n_states == "auto" or (isinstance(self.n_states, (int, np.integer)) and self.n_states >= 2)):
            raise DataError(f"n_states must be an integer >= 2 or 'auto', got {self.n_states!r}")
        for name, low in (("max_states", 10), ("n_velocity", 2)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < low:
                raise DataError(f"{name} must be an integer >= {low}, got {v!r}")
        if self.n_knots is not None and (not isinstance(self.n_knots, (int, np.integer)) or self.n_knots < 2):
            raise DataError(f"n_knots must be None or an integer >= 2, got {self.n_knots!r}")
        stays = np.asarray(self.stay_candidates, dtype=float).ravel()
        if stays.size == 0 or not np.all((stays > 0) & (stays <= 1)):
            raise DataError(f"stay_candidates must be probabilities in (0, 1], got {self.stay_candidates!r}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise DataError(f"margin must be a non-negative number, got {self.margin!r}")
        if not (np.isfinite(self.evidence_std) and self.evidence_std > 0):
            raise DataError(f"evidence_std must be a positive number, got {self.evidence_std!r}")
        return stays

    # ------------------------------------------------------------------ fit
    def _fit(self, demos: Demonstrations) -> None:
        stays = self._check_params()
        T = int(self.n_knots or round(np.mean(demos.lengths)))
        self.knots_ = np.linspace(0.0, 1.0, T)
        R = demos.resample(T)                                   # (N, T, D)
        N = R.shape[0]
        mean = R.mean(axis=0)
        # the pointwise mean's standard error: the demonstrations' pooled spread over N
        self.observation_std_ = np.sqrt(np.mean(R.var(axis=0, ddof=1), axis=0) / N)
        self.centres_, self.velocities_, self.likelihoods_ = [], [], []
        self.stay_, self.log_evidence_, self.chains_ = [], [], []
        for j in range(demos.n_dims):
            lo, hi = float(R[:, :, j].min()), float(R[:, :, j].max())
            span = hi - lo if hi > lo else 1.0
            lo, hi = lo - self.margin * span, hi + self.margin * span
            if self.n_states == "auto":
                obs = self.observation_std_[j]
                k = self.max_states if obs <= 0 else int(np.clip(np.ceil((hi - lo) / obs) + 1, 10, self.max_states))
            else:
                k = int(self.n_states)
            c = np.linspace(lo, hi, k)
            # velocities symmetric about rest (an odd n_velocity represents standing still exactly)
            vmax = (1.0 + self.margin) * float(np.abs(np.diff(mean[:, j])).max())
            v = np.linspace(-vmax, vmax, self.n_velocity) if vmax > 0 else np.zeros(self.n_velocity)
            sd = np.hypot(self.observation_std_[j], 0.5 * (c[1] - c[0]))   # no narrower than the code resolves
            lik = np.exp(-0.5 * ((mean[:, j, None] - c[None]) / sd) ** 2) + 1e-300
            tried = {}
            for stay in stays:
                chain = Chain(np.ones(c.size * v.size), self._transition(c, v, float(stay)))
                tried[float(stay)] = (float(chain.infer(self._joint(lik, v.size)).log_likelihood), chain)
            best = max(tried, key=lambda s: tried[s][0])
            self.centres_.append(c)
            self.velocities_.append(v)
            self.likelihoods_.append(lik)
            self.stay_.append(best)
            self.log_evidence_.append({s: ll for s, (ll, _) in tried.items()})
            self.chains_.append(tried[best][1])

    @staticmethod
    def _transition(c, v, stay):
        """Shared transition over (position, velocity) states, position-major: x -> x + v split between the two
        neurons either side (clipped to the code), v kept with probability ``stay``, else drawn uniformly."""
        K, M = c.size, v.size
        spacing = c[1] - c[0]
        pv = np.full((M, M), (1.0 - stay) / max(M - 1, 1))
        np.fill_diagonal(pv, stay if M > 1 else 1.0)
        pos = np.clip(np.arange(K)[:, None] + v[None, :] / spacing, 0, K - 1)     # (K, M) target position
        k0 = np.minimum(np.floor(pos).astype(int), K - 2)
        f = pos - k0
        A = np.zeros((K, M, K, M))
        rows_k, rows_m = np.meshgrid(np.arange(K), np.arange(M), indexing="ij")
        for kk, w in ((k0, 1.0 - f), (k0 + 1, f)):
            A[rows_k, rows_m, kk] += w[:, :, None] * pv[rows_m]
        return A.reshape(K * M, K * M)

    @staticmethod
    def _joint(lik, M):
        """(..., T, K) position likelihoods as (..., T, K*M) joint-state likelihoods (position-major)."""
        return np.repeat(lik, M, axis=-1)

    # ------------------------------------------------------------- generate
    def _generate(self, phase, start, goal, via, context) -> Generated:
        points = []
        if start is not None:
            points.append(("start", 0.0, start))
        if goal is not None:
            points.append(("goal", 1.0, goal))
        points += [(f"via-point {i} (phase {s:.3g})", s, v) for i, (s, v) in enumerate(via or [])]
        mean = np.empty((phase.size, self.n_dims_))
        std = np.empty_like(mean)
        for j in range(self.n_dims_):
            c, M = self.centres_[j], self.velocities_[j].size
            lik = self.likelihoods_[j].copy()
            sd = self.evidence_std * (c[1] - c[0])
            for what, s, value in points:
                k = int(np.argmin(np.abs(self.knots_ - s)))
                x = _clip_to_range(float(value[j]), c[0], c[-1], c[1] - c[0], what, self.dims_[j], stacklevel=6)
                # the conditioning replaces the demonstrations' pointwise mean at that knot (a product with its
                # likelihood, as sharp as the mean's standard error, would meet the two halfway)
                lik[k] = np.maximum(np.exp(-0.5 * ((c - x) / sd) ** 2), 1e-12)
            marg = self.chains_[j].infer(self._joint(lik, M)).smoothed.reshape(len(self.knots_), c.size, M).sum(2)
            m, s = _moments(marg, c)
            mean[:, j], std[:, j] = interp_columns(phase, self.knots_, np.column_stack([m, s])).T
        return Generated(mean, std)
