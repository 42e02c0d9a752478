"""Trajectory regression on a dynamic factor graph (the paper's section 4.3, Figs. 16-18).

Each dimension ``x`` of the movement is a chain of population-coded
variables ``x_1 .. x_T`` over T knots of the phase s = 0..1, with

- a time-indexed factor ``f(s, x)`` over a population-coded phase ``s``,
  learned by soft counts from every sample of every demonstration; with the
  knot's phase as evidence it sends each ``x_t`` a message (what the
  demonstrations did at that phase);
- transition factors ``f(x_t, x_t+1)`` learned by soft counts from the
  demonstrations' consecutive knots: either one table shared by every step
  (``transition="shared"``), or a table that also depends on the phase,
  ``f(s, x_t, x_t+1)`` (``transition="phase"``, the default), so that a chain
  started away from the mean follows the demonstrations that started near it.

Generation is inference on the unrolled chain (:class:`fgkin.chain.Chain`:
forward filtering, backward pass, smoothing, in one batched call over the
generations asked): the decoded posterior mean of every knot and its standard
deviation, interpolated onto the requested phases. A new start, goal or
via-point is soft evidence (a Gaussian likelihood over the neurons) on the
knot it belongs to, and smoothing carries it along the whole trajectory. A
value beyond the dimension's code (the range of the demonstrations'
deviations from their mean, widened by ``margin``) by more than a code width is
clipped to it with an :class:`~fgkin_robots.OutOfRangeWarning` naming the
dimension, the value and the range (the generation does not reach it); closer
ones are clipped quietly.
"""

from __future__ import annotations

import numpy as np

from fgkin import DataError, PopulationCode, bic_n_neurons, count_table, table_from_counts
from fgkin.chain import Chain

from ._interp import interp_columns
from .base import Generated, SequenceLearner, _clip_to_range
from .demos import Demonstrations

__all__ = ["FGTrajectory", "FG_SMOOTH"]

#: Settings of the ``fg-smooth`` learner: no centring, the time-indexed factor on
#: every knot of a long chain (more smoothing along the phase, for noisy
#: demonstrations of one path such as the rectangle).
FG_SMOOTH = {"center": False, "time_factor": "all", "n_knots": 160, "n_phase": 160, "n_states": 80}

_TRANSITIONS = ("increment", "phase", "shared", "none")


class FGTrajectory(SequenceLearner):
    """Factor-graph trajectory regressor (dynamic factor graph, forward-backward smoothing).

    Each dimension is one chain of population-coded variables over ``n_knots``
    knots of the phase. With ``center`` (default) the chain codes the
    deviation of the movement from the demonstrations' pointwise mean, so
    that the codes resolve how demonstrations differ rather than where the
    movement goes; the mean is added back after decoding.

    Parameters
    ----------
    n_states : int or "bic", default 100
        Neurons K of each dimension's population code; ``"bic"`` chooses K per
        dimension with :func:`fgkin.bic_n_neurons` among ``bic_candidates``.
    n_phase : int, default 10
        Neurons of the phase code (its tuning width sets how far along the
        movement the learned tables pool the demonstrations).
    n_knots : int, default 20
        Chain length T: knots evenly spaced in phase; generations are
        interpolated (cubic) from the knots onto the requested phases. Each
        step of a discrete chain blurs a little, so a short chain carries
        start and goal evidence further than a long one.
    transition : {"increment", "phase", "shared", "none"}, default "increment"
        Transition factors: phase-dependent ``f(s, x_t, x_t+1)`` counted from
        the demonstrations' steps moved to every neuron near them
        (``"increment"``, see :meth:`_increment_counts`), the same counted
        plainly (``"phase"``), one shared ``f(x_t, x_t+1)``, or none (each knot
        from the time-indexed factor alone).
    time_factor : {"ends", "first", "all"}, default "ends"
        Where the time-indexed factor ``f(s, x)`` enters the chain: on the
        first and last knots (``"ends"``: the demonstrations' values at s = 0
        and s = 1, so that a movement whose demonstrations share a start or a
        goal keeps their spread there and the chain is a bridge between them),
        on the first knot only (``"first"``; in both cases the chain is a
        Markov model whose phase-dependent transitions reproduce the
        demonstrations' spread in between), or on every knot (``"all"``, from
        soft counts with the phase code: a product with the transitions, more
        smoothing along the phase for noisy demonstrations of one path, but
        start evidence fades sooner).
    width_factor : float, default 0.7
        Tuning widths of the value codes in units of their neuron spacing.
    margin : float, default 0.1
        The value codes span the coded range widened by this fraction on each
        side (room for starts and goals outside the demonstrations).
    evidence_std : float, default 0.5
        Standard deviation of start / goal / via evidence, in neuron spacings
        of the dimension's code.
    pseudo_count : float, default 1e-6
        Dirichlet pseudo-count (relative to the largest count) added to the
        time-indexed and shared tables, so that evidence away from every
        demonstration is unlikely, not impossible. It is a floor under the
        whole range: a large one (1e-3 holds several percent of the mass with
        K = 100) widens the reported std far beyond the demonstrations' spread.
    prior_count : float, default 0.05
        Weight (in soft counts) of the Dirichlet prior of each phase-dependent
        transition row: rows the demonstrations barely visited at that phase
        follow the prior.
    transition_prior : {"shared", "stay"}, default "shared"
        That prior: the shared transition of every phase, or the value stays
        where it is (blurred as a learned step is: a deviation from the mean
        persists, which carries a start beyond the demonstrations' further,
        but on LASA loses to "shared").
    parent_width : float, default 12.0
        With ``transition="increment"``: tuning width of the current value's
        code in the transition counts, in neuron spacings (how far a
        demonstrated step is carried to neighbouring values).
    center : bool, default True
        Code deviations from the demonstrations' pointwise mean.
    n_mean : int, default 1000
        Phase samples of that mean.
    kde : bool, default True
        Count the time-indexed factor with the value code's tuning widened to
        a kernel density bandwidth for the number of demonstrations
        (Silverman's rule on their spread about the pointwise mean), so that
        P(x | s) from a few demonstrations is a smooth density rather than
        one spike per demonstration (spikes pull the posterior onto single
        demonstrations instead of averaging them).
    denoise : bool, default True
        Estimate white measurement noise on the demonstrations
        (:meth:`_sensor_noise`, ``noise_std_``) and count the transitions from
        steps with its share of the spread removed, so that the chain does not
        take sensor noise for movement variability (a random walk that widens
        the band along the movement).
    bic_candidates : sequence of int, default (10, 15, 20, 30, 40, 60, 80, 100)

    Attributes
    ----------
    codes_ : list of PopulationCode
        The value code of each dimension (of the deviations with ``center``).
    phase_code_ : PopulationCode
    knots_ : ndarray of shape (T,)
        Phase of each chain step.
    mean_ : ndarray of shape (n_mean, D)
        The demonstrations' pointwise mean (zeros without ``center``).
    likelihoods_ : list of ndarray of shape (T, K_d)
        Message of the time-indexed factor to each knot, per dimension (ones
        on the knots it does not enter).
    noise_std_ : ndarray of shape (D,)
        Estimated measurement noise per dimension (zeros without ``denoise``).
    transitions_ : list of ndarray of shape (T-1, K_d, K_d) or (K_d, K_d) or None
        The chain's transition tables per dimension (rows: x_t, columns: x_t+1).
    n_states_ : list of int
        K per dimension (after BIC).
    chains_ : list of fgkin.chain.Chain or None
        Each dimension's chain (uniform prior, ``transitions_``), checked once at fit.

    Examples
    --------
    >>> import numpy as np
    >>> s = np.linspace(0, 1, 200)
    >>> demos = [np.column_stack([np.sin(3 * s) + 0.05 * k, s]) for k in range(4)]
    >>> fg = FGTrajectory(n_states=30).fit(demos)
    >>> out = fg.generate(50, start=[0.12, 0.0])
    >>> round(float(out["x0"].iloc[0]), 2)
    0.12
    """

    supports = frozenset({"start", "goal", "via"})
    has_std = True

    def __init__(self, n_states: int | str = 100, n_phase: int = 10, n_knots: int = 20,
                 transition: str = "increment", time_factor: str = "ends", width_factor: float = 0.7,
                 margin: float = 0.1, evidence_std: float = 0.5, pseudo_count: float = 1e-6,
                 prior_count: float = 0.05,
                 transition_prior: str = "shared", parent_width: float = 12.0, center: bool = True,
                 n_mean: int = 1000, denoise: bool = True, kde: bool = True,
                 bic_candidates=(10, 15, 20, 30, 40, 60, 80, 100)):
        self.n_states = n_states
        self.n_phase = n_phase
        self.n_knots = n_knots
        self.transition = transition
        self.time_factor = time_factor
        self.width_factor = width_factor
        self.margin = margin
        self.evidence_std = evidence_std
        self.pseudo_count = pseudo_count
        self.prior_count = prior_count
        self.transition_prior = transition_prior
        self.parent_width = parent_width
        self.center = center
        self.n_mean = n_mean
        self.denoise = denoise
        self.kde = kde
        self.bic_candidates = bic_candidates

    # ------------------------------------------------------------------ fit
    def _check_params(self):
        if self.transition not in _TRANSITIONS:
            raise DataError(f"transition must be one of {_TRANSITIONS}, got {self.transition!r}")
        if self.transition_prior not in ("stay", "shared"):
            raise DataError(f"transition_prior must be 'stay' or 'shared', got {self.transition_prior!r}")
        if self.time_factor not in ("first", "ends", "all"):
            raise DataError(f"time_factor must be 'first', 'ends' or 'all', got {self.time_factor!r}")
        if self.transition == "none" and self.time_factor != "all":
            raise DataError("transition='none' needs time_factor='all' (without transitions only the "
                            "time-indexed factor informs the knots after the first)")
        if not (self.n_states == "bic" or (isinstance(self.n_states, (int, np.integer)) and self.n_states >= 2)):
            raise DataError(f"n_states must be an integer >= 2 or 'bic', got {self.n_states!r}")
        for name in ("n_phase", "n_knots", "n_mean"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 2:
                raise DataError(f"{name} must be an integer >= 2, got {v!r}")
        for name in ("width_factor", "evidence_std", "prior_count", "parent_width"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise DataError(f"{name} must be a positive number, got {v!r}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise DataError(f"margin must be a non-negative number, got {self.margin!r}")
        if not (np.isfinite(self.pseudo_count) and self.pseudo_count >= 0):
            raise DataError(f"pseudo_count must be a non-negative number, got {self.pseudo_count!r}")

    def _fit(self, demos: Demonstrations) -> None:
        self._check_params()
        phase = np.concatenate([demos.phase(i) for i in range(demos.n_demos)])
        values = np.concatenate(demos.trajectories)
        self.knots_ = np.linspace(0.0, 1.0, self.n_knots)
        self.mean_grid_ = np.linspace(0.0, 1.0, self.n_mean)
        grid = demos.resample(self.n_mean)
        self.mean_ = grid.mean(axis=0) if self.center else np.zeros((self.n_mean, demos.n_dims))
        values = values - self._mean_at(phase)
        self.noise_std_ = self._sensor_noise(demos) if self.denoise else np.zeros(demos.n_dims)
        self.phase_code_ = PopulationCode("s", 0.0, 1.0, self.n_phase)
        s_knots = self.phase_code_.encode(self.knots_)          # (T, Ks) evidence on the phase at each knot
        at_knots = demos.resample(self.n_knots) - self._mean_at(self.knots_)[None]   # (N, T, D)
        self.codes_, self.likelihoods_, self.transitions_, self.n_states_, self.chains_ = [], [], [], [], []
        for j, name in enumerate(self.dims_):
            v = values[:, j]
            lo, hi = float(v.min()), float(v.max())
            span = hi - lo if hi > lo else max(1.0, abs(lo))
            lo, hi = lo - self.margin * span, hi + self.margin * span
            if self.n_states == "bic":
                k, _ = bic_n_neurons(v, self.bic_candidates, lo, hi, name=name, width_factor=self.width_factor)
            else:
                k = int(self.n_states)
            code = PopulationCode(name, lo, hi, k, width_factor=self.width_factor)
            if self.time_factor == "all":
                # time-indexed factor f(s, x): P(x | s) from soft counts over every sample, its message
                # to each knot with the knot's phase observed
                kde = self._kde_code(code, at_knots[:, :, j], demos.n_demos) if self.kde else code
                c_sx = count_table([self.phase_code_, kde], {"s": phase, name: v})
                p_x_s = table_from_counts(c_sx, child_axes=[1], pseudo_count=self.pseudo_count * c_sx.max())
                lik = s_knots @ p_x_s
            else:
                # the same factor where it enters the chain (the first knot, and the last with "ends"), at
                # exactly the knot's phase: P(x | s_t) from the demonstrations' values at s_t (a phase
                # neuron's window would mix in the spread of the neighbouring phases)
                lik = np.ones((self.n_knots, k))
                for t in (0, self.n_knots - 1) if self.time_factor == "ends" else (0,):
                    lik[t] = self._knot_density(code, at_knots[:, t, j])
            self.likelihoods_.append(lik)
            trans = self._learn_transition(code, at_knots[:, :, j], s_knots, self.noise_std_[j] ** 2)
            self.transitions_.append(trans)
            # the chain's tables checked once here, not on every generation
            self.chains_.append(None if trans is None else Chain(np.full(k, 1.0 / k), trans))
            self.codes_.append(code)
            self.n_states_.append(k)

    def _kde_code(self, code, x, n):
        """The value code with its tuning widened to a kernel density bandwidth for n samples of spread
        sd(x) about their mean (Silverman's rule, 1.06 sd n^-1/5), x of shape (n, ...)."""
        spacing = (code.high - code.low) / (code.cardinality - 1)
        h = 1.06 * float(np.sqrt(np.mean(np.var(x, axis=0)))) * n ** -0.2
        width = np.sqrt((self.width_factor * spacing) ** 2 + h * h) / spacing
        return PopulationCode(code.name, code.low, code.high, code.cardinality, width_factor=width)

    def _knot_density(self, code, x):
        """P(x) over the neurons from the N demonstrations' values x at one knot (soft counts with the
        kernel density code of :meth:`_kde_code` when ``kde``: a few demonstrations give a smooth density
        rather than N spikes one neuron wide)."""
        wide = self._kde_code(code, x[:, None], len(x)) if self.kde else code
        c = wide.encode(np.clip(x, code.low, code.high)).sum(axis=0)
        return table_from_counts(c, pseudo_count=self.pseudo_count * c.max())

    @staticmethod
    def _sensor_noise(demos):
        """Standard deviation (D,) of white measurement noise on the demonstrations, from their own samples.

        The second differences d_k = y_k+2 - 2 y_k+1 + y_k of a movement sampled finely are
        nearly zero, while white noise of variance sigma^2 makes consecutive ones
        anti-correlated, cov(d_k, d_k+1) = -4 sigma^2; so sigma^2 = max(0, -mean(d_k d_k+1)) / 4,
        pooled over every demonstration (zero for noise-free demonstrations).
        """
        num, cnt = np.zeros(demos.n_dims), 0
        for a in demos:
            if a.shape[0] >= 4:
                d2 = np.diff(a, n=2, axis=0)
                num += np.sum(d2[:-1] * d2[1:], axis=0)
                cnt += d2.shape[0] - 1
        return np.sqrt(np.maximum(-num / max(cnt, 1), 0.0) / 4.0)

    def _learn_transition(self, code, knots_values, s_knots, noise_var=0.0):
        """Transition tables of one dimension from the demonstrations' consecutive knots (N, T).

        With measurement noise of variance ``noise_var``, each demonstrated step holds
        ``2 noise_var`` of it (the noise of both knots): the steps are shrunk towards the
        demonstrations' mean step so that their spread is the movement's own, not the noise's.
        """
        if self.transition == "none":
            return None
        prev = knots_values[:, :-1]
        step = np.diff(knots_values, axis=1)
        if noise_var > 0 and knots_values.shape[0] > 1:
            n = knots_values.shape[0]
            mean_step = step.mean(axis=0, keepdims=True)
            spread = np.mean((step - mean_step) ** 2)
            keep = np.sqrt(max(0.0, 1.0 - 2.0 * noise_var * (n - 1) / n / max(spread, 1e-300)))
            step = mean_step + keep * (step - mean_step)
        prev, nxt = prev.ravel(), (prev + step).ravel()
        nxt_code = PopulationCode("next", code.low, code.high, code.cardinality, width_factor=self.width_factor)
        if self.transition == "shared":
            c = count_table([code, nxt_code], {code.name: prev, "next": nxt})
            return table_from_counts(c, child_axes=[1], pseudo_count=self.pseudo_count * c.max())
        # phase-dependent: f(s, x_t, x_t+1) at the step's mid phase, then each step's table given its phase
        mid_phase = 0.5 * (self.knots_[:-1] + self.knots_[1:])
        mid = np.broadcast_to(mid_phase, knots_values[:, :-1].shape).ravel()
        if self.transition == "increment":
            c = self._increment_counts(code, nxt_code, mid, prev, nxt)
        else:
            c = count_table([self.phase_code_, code, nxt_code], {"s": mid, code.name: prev, "next": nxt})
        s_mid = self.phase_code_.encode(mid_phase)
        steps = np.einsum("ts,sij->tij", s_mid, c)                              # (T-1, K, K) soft counts
        # Dirichlet prior of each row: rows the demonstrations barely visited at
        # this phase follow the prior instead of nothing
        if self.transition_prior == "stay":
            # the value stays where it is (blurred as a learned step is): a deviation persists
            cc = code.centres
            sd = np.sqrt(2.0) * code.widths[:, None]
            shared = np.exp(-0.5 * ((cc[None, :] - cc[:, None]) / sd) ** 2) + 1e-12
            shared /= shared.sum(axis=1, keepdims=True)
        else:
            shared = table_from_counts(c.sum(axis=0), child_axes=[1], pseudo_count=self.pseudo_count * c.max())
        a = self.prior_count
        return (steps + a * shared[None]) / (steps.sum(axis=2, keepdims=True) + a)

    def _increment_counts(self, code, nxt_code, mid, prev, nxt):
        """Soft counts of f(s, x_t, x_t+1) that move each demonstrated step to every neuron near it.

        A sample (s, x, x') counts for each parent neuron a that x activates
        (a wide code, ``parent_width`` spacings) with the child value
        ``c_a + (x' - x)``: what the demonstrations near this value did next,
        applied from here. The table is then equivariant to small shifts, so a
        start between two demonstrations follows their steps, not a mixture of
        their two paths. Counted by :func:`fgkin.count_table` with the parent
        as a discrete variable and the activations as sample weights.
        """
        from fgkin import Variable

        parent = PopulationCode(code.name, code.low, code.high, code.cardinality,
                                width_factor=self.parent_width, tail=1e-2)
        act = parent.encode(prev)                                   # (M, K) activations, rows sum to 1
        rows, states = np.nonzero(act)
        child = np.clip(code.centres[states] + (nxt - prev)[rows], code.low, code.high)
        data = {"s": mid[rows], "a": states, "next": child}
        return count_table([self.phase_code_, Variable("a", code.cardinality), nxt_code], data,
                           weights=act[rows, states])

    # ------------------------------------------------------------- generate
    def _mean_at(self, phase):
        """The demonstrations' mean (zero without ``center``) at the given phases, shape (n, D)."""
        return interp_columns(phase, self.mean_grid_, self.mean_)

    def _evidence(self, code, value, what="start", offset=0.0):
        """Gaussian likelihood over the neurons of one value, width evidence_std neuron spacings.

        A value outside the code's range is clipped to it (quietly within a code
        width, else with an OutOfRangeWarning: see :func:`.base._clip_to_range`)."""
        spacing = (code.high - code.low) / (code.cardinality - 1)
        sd = self.evidence_std * spacing
        tol = max(float(code.widths.max()), spacing)
        x = _clip_to_range(float(value), code.low, code.high, tol, what, code.name, offset, stacklevel=7)
        e = np.exp(-0.5 * ((code.centres - x) / sd) ** 2)
        return np.maximum(e, 1e-12)

    def _knot(self, s):
        return int(np.argmin(np.abs(self.knots_ - s)))

    def _chain_evidence(self, start, goal, via):
        """List over dimensions of (T, K) likelihoods: time-indexed messages times the conditioning."""
        out = []
        for j, code in enumerate(self.codes_):
            lik = self.likelihoods_[j].copy()
            points = []
            if start is not None:
                points.append(("start", 0.0, start[j]))
            if goal is not None:
                points.append(("goal", 1.0, goal[j]))
            for i, (s, v) in enumerate(via or ()):
                points.append((f"via-point {i} (phase {s:.3g})", s, v[j]))
            for what, s, v in points:
                k = self._knot(s)
                m = self._mean_at([s])[0, j]
                lik[k] = lik[k] * self._evidence(code, v - m, what, m)
            out.append(lik)
        return out

    def _smooth(self, j, lik):
        """Smoothed marginals (B, T, K) of dimension j for a batch of likelihoods (B, T, K)."""
        chain = self.chains_[j]
        if chain is None:
            return lik / lik.sum(axis=2, keepdims=True)
        return chain.infer(lik).smoothed

    def _decode(self, j, marg):
        return _moments(marg, self.codes_[j].centres)

    def _generate(self, phase, start, goal, via, context) -> Generated:
        means, stds = self._generate_batch(phase, [self._chain_evidence(start, goal, via)])
        return Generated(means[0], stds[0])

    def _generate_batch(self, phase, evidences):
        """Mean and std (B, n, D) for B evidence sets (each a list over dimensions of (T, K) likelihoods)."""
        from scipy.interpolate import CubicSpline

        B = len(evidences)
        mean = np.empty((B, phase.size, self.n_dims_))
        std = np.empty_like(mean)
        centre = self._mean_at(phase)                           # (T, D), once for every dimension
        for j in range(self.n_dims_):
            lik = np.stack([e[j] for e in evidences])
            m, s = self._decode(j, self._smooth(j, lik))       # (B, T)
            mean[:, :, j] = CubicSpline(self.knots_, m, axis=1)(phase) + centre[None, :, j]
            std[:, :, j] = interp_columns(phase, self.knots_, s.T).T
        return mean, std

    def generate_batch(self, n_steps: int | None = None, *, starts=None, goals=None):
        """Several generations in one batched inference per dimension.

        Parameters
        ----------
        n_steps : int, optional
            Samples per generation (default ``n_steps_``).
        starts, goals : array_like of shape (B, D), optional
            One start (goal) per generation; at least one of them.

        Returns
        -------
        mean, std : ndarray of shape (B, n_steps, D)
        """
        self._check_fitted()
        rows = [None if a is None else np.atleast_2d(np.asarray(a, dtype=float)) for a in (starts, goals)]
        sizes = {r.shape[0] for r in rows if r is not None}
        if not sizes:
            raise DataError("generate_batch needs starts or goals")
        if len(sizes) > 1:
            raise DataError(f"starts and goals have different numbers of rows {sorted(sizes)}")
        B = sizes.pop()
        n = self.n_steps_ if n_steps is None else int(n_steps)
        phase = np.linspace(0.0, 1.0, n)
        ev = [self._chain_evidence(None if rows[0] is None else self._point(rows[0][b], f"starts row {b}"),
                                   None if rows[1] is None else self._point(rows[1][b], f"goals row {b}"), None)
              for b in range(B)]
        return self._generate_batch(phase, ev)


def _moments(marg, centres):
    """Mean and standard deviation of the values ``centres`` (K,) under normalised marginals ``marg`` (..., K)."""
    mean = marg @ centres
    return mean, np.sqrt(np.maximum(marg @ (centres * centres) - mean * mean, 0.0))
