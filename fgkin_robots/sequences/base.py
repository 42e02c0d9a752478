"""The contract every sequence learner follows, and the registry the contract tests and benchmark read.

A sequence learner learns a movement from several demonstrations
(:class:`~fgkin_robots.sequences.Demonstrations`) and generates a generalised
version of it, optionally conditioned on a new start, goal, via-points or an
external context. It is a scikit-learn estimator: the constructor stores its
keyword arguments, ``fit`` validates, learns trailing-underscore attributes
and returns ``self``, and nothing is stored by ``generate`` or ``score``.

Subclasses implement ``_fit(demos)`` and ``_generate(phase, start, goal, via,
context)``; the public methods do the validation and build the frame.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from sklearn.base import BaseEstimator

from fgkin import DataError, FgkinError, NotFittedError
from fgkin.persist import SaveLoadMixin

from .._estimator import OutOfRangeWarning
from ._interp import interp_columns
from .demos import Demonstrations, _check_steps, as_demonstrations

__all__ = ["SequenceLearner", "UnsupportedConditioningError", "LearnerSpec", "register_learner",
           "registered_learners", "get_learner", "trajectory_nrmse"]


class UnsupportedConditioningError(FgkinError, NotImplementedError):
    """A learner was asked for a conditioning (start, goal, via, context) it cannot honour.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots.sequences import MeanTrajectory
    >>> mean = MeanTrajectory(shift_to_start=False).fit([np.zeros((5, 1)), np.ones((5, 1))])
    >>> mean.generate(goal=[1.0])
    Traceback (most recent call last):
    ...
    fgkin_robots.sequences.base.UnsupportedConditioningError: MeanTrajectory cannot condition on goal ...nothing)
    """


@dataclass
class Generated:
    """What a learner's ``_generate`` returns.

    Attributes
    ----------
    mean : ndarray of shape (n_steps, D)
        The mean trajectory.
    std : ndarray of shape (n_steps, D) or None
        Its standard deviation, where the learner has uncertainty.
    """

    mean: np.ndarray
    std: np.ndarray | None = None


class SequenceLearner(SaveLoadMixin, BaseEstimator):
    """Base class of the sequence learners (factor-graph regressor, DRAMA, MTRNN, baselines).

    Class attributes a subclass sets:

    - ``supports``: the conditioning arguments of :meth:`generate` it honours,
      a subset of ``{"start", "goal", "via", "context"}``. Any other argument
      given to :meth:`generate` raises :class:`UnsupportedConditioningError`.
    - ``has_std``: whether :meth:`generate` returns ``<dim>_std`` columns.
    - ``context_selects_sequence``: whether one fit stores several different
      sequences and ``generate(context=i)`` regenerates the i-th (the MTRNN;
      DRAMA's context is a perturbation of its one movement).

    Fitted attributes set by :meth:`fit` for every learner: ``dims_`` (tuple of
    dimension names), ``n_dims_``, ``n_steps_`` (default generation length: the
    mean demonstration length), ``duration_`` (mean demonstration duration, s),
    ``demo_range_`` (array of shape (2, D): the demonstrations' minimum and
    maximum per dimension).

    Conditioning is never dropped silently: a start, goal or via value that the
    generation misses by more than ``REACH_TOLERANCE`` of the demonstrations'
    range (for example one beyond what a learner's codes span, which it clips)
    gives an :class:`~fgkin_robots.OutOfRangeWarning` naming the conditioning,
    the dimension, the value and what was generated there (learners that clip
    say so in their own warning instead).

    Examples
    --------
    Every learner is used the same way (here the simplest, :class:`MeanTrajectory`):

    >>> import numpy as np
    >>> from fgkin_robots.sequences import MeanTrajectory, SequenceLearner
    >>> s = np.linspace(0.0, 1.0, 50)
    >>> demos = [np.column_stack([s + 0.1 * k, s ** 2]) for k in range(3)]
    >>> learner = MeanTrajectory(n_grid=50).fit(demos)
    >>> isinstance(learner, SequenceLearner), learner.dims_, learner.n_steps_
    (True, ('x0', 'x1'), 50)
    >>> out = learner.generate(3, start=[1.0, 0.0])
    >>> out[["phase", "x0", "x1"]].round(3).to_numpy().tolist()
    [[0.0, 1.0, 0.0], [0.5, 1.5, 0.25], [1.0, 2.0, 1.0]]
    """

    supports: frozenset = frozenset()
    has_std: bool = False
    context_selects_sequence: bool = False
    #: A conditioning value is reached when the generation passes within this fraction of the
    #: demonstrations' range of it (per dimension); farther gives an OutOfRangeWarning.
    REACH_TOLERANCE = 0.05

    # ----------------------------------------------------------- to override
    def _fit(self, demos: Demonstrations) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _generate(self, phase: np.ndarray, start, goal, via, context) -> Generated:  # pragma: no cover
        raise NotImplementedError

    # ---------------------------------------------------------------- public
    def fit(self, demos, y=None) -> SequenceLearner:
        """Learn from demonstrations.

        Parameters
        ----------
        demos : Demonstrations, list of (T_i, D) arrays, or a long DataFrame
            (``demo``, ``t``, one column per dimension).
        y : ignored
            Present for scikit-learn compatibility.

        Returns
        -------
        self
        """
        d = as_demonstrations(demos, min_demos=getattr(self, "min_demos_required", 2))
        self.dims_ = d.dims
        self.n_dims_ = d.n_dims
        self.n_steps_ = int(round(np.mean(d.lengths)))
        self.duration_ = float(np.mean(d.durations()))
        values = np.concatenate(d.trajectories)
        self.demo_range_ = np.stack([values.min(axis=0), values.max(axis=0)])
        self._fit(d)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "dims_"):
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet; call fit(demos) first")

    def _point(self, value, what):
        """A start/goal value as a (D,) float array (a dict or Series by dimension name is accepted)."""
        if value is None:
            return None
        import pandas as pd

        if isinstance(value, (dict, pd.Series)):
            missing = [d for d in self.dims_ if d not in value]
            if missing:
                raise DataError(f"{what}: no value for dimension(s) {missing}")
            value = [value[d] for d in self.dims_]
        a = np.asarray(value, dtype=float).ravel()
        if a.shape != (self.n_dims_,):
            raise DataError(f"{what}: expected {self.n_dims_} values ({', '.join(self.dims_)}), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise DataError(f"{what}: value for {self.dims_[int(np.flatnonzero(~np.isfinite(a))[0])]!r} is not finite")
        return a

    def _via(self, via):
        """Via-points as a list of (phase, (D,) values) pairs; phase in [0, 1]."""
        if via is None:
            return None
        out = []
        for k, item in enumerate(via):
            try:
                s, v = item
            except (TypeError, ValueError):
                raise DataError(f"via-point {k}: expected a (phase, values) pair, got {item!r}") from None
            s = float(s)
            if not 0.0 <= s <= 1.0:
                raise DataError(f"via-point {k}: phase {s!r} is outside [0, 1]")
            out.append((s, self._point(v, f"via-point {k}")))
        return out

    def generate(self, n_steps: int | None = None, *, start=None, goal=None, via=None, context=None):
        """Generate the learned movement.

        Parameters
        ----------
        n_steps : int, optional
            Number of samples, evenly spaced in phase s = 0..1 (default
            ``n_steps_``, the mean demonstration length).
        start, goal : array_like of shape (D,) or dict name -> value, optional
            Where the movement should begin / end (units of the demonstrations).
        via : sequence of (phase, values) pairs, optional
            Points the movement should pass through, phase in [0, 1].
        context : object, optional
            Learner-specific context (for example which learned sequence to
            replay, or externally given input dimensions).

        Returns
        -------
        pandas.DataFrame
            Columns ``phase`` (0..1), ``t`` (s, phase times the mean demonstration
            duration), one column per dimension and, for learners with
            uncertainty, ``<dim>_std`` columns.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        UnsupportedConditioningError
            For a conditioning argument this learner cannot honour.

        Warns
        -----
        OutOfRangeWarning
            A start, goal or via value the generation does not reach (beyond
            the learner's learned range, clipped; or missed by more than
            ``REACH_TOLERANCE`` of the demonstrations' range).
        """
        import pandas as pd

        self._check_fitted()
        asked = {k for k, v in (("start", start), ("goal", goal), ("via", via), ("context", context))
                 if v is not None}
        unsupported = sorted(asked - set(self.supports))
        if unsupported:
            raise UnsupportedConditioningError(
                f"{type(self).__name__} cannot condition on {', '.join(unsupported)} "
                f"(it supports: {', '.join(sorted(self.supports)) or 'nothing'})")
        n = self.n_steps_ if n_steps is None else _check_steps(n_steps)
        phase = np.linspace(0.0, 1.0, n)
        start, goal, via = self._point(start, "start"), self._point(goal, "goal"), self._via(via)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            g = self._generate(phase, start, goal, via, context)
        for w in caught:           # re-emitted under the caller's filters, pointing at the caller
            warnings.warn(w.message, w.category, stacklevel=2)
        mean = np.asarray(g.mean, dtype=float)
        if mean.shape != (n, self.n_dims_):
            raise RuntimeError(f"{type(self).__name__}._generate returned shape {mean.shape}, "
                               f"expected {(n, self.n_dims_)}")
        if not any(issubclass(w.category, OutOfRangeWarning) for w in caught):
            self._check_reached(phase, mean, start, goal, via)
        blocks, names = [phase[:, None], phase[:, None] * self.duration_, mean], ["phase", "t", *self.dims_]
        if g.std is not None:
            blocks.append(np.asarray(g.std, dtype=float).reshape(n, self.n_dims_))
            names += [f"{d}_std" for d in self.dims_]
        # one float block: a frame built column by column costs more than the inference
        df = pd.DataFrame(np.hstack(blocks), columns=names)
        return df

    def _check_reached(self, phase, mean, start, goal, via):
        """An OutOfRangeWarning for the first conditioning value the generation misses (see the class notes)."""
        points = [("start", 0.0, start), ("goal", 1.0, goal)] + [
            (f"via-point {k} (phase {s:.3g})", s, v) for k, (s, v) in enumerate(via or ())]
        lo, hi = self.demo_range_ if hasattr(self, "demo_range_") else (mean.min(axis=0), mean.max(axis=0))
        span = np.where(hi > lo, hi - lo, 1.0)
        for what, s, v in points:
            if v is None:
                continue
            got = interp_columns(np.array([s]), phase, mean)[0]
            miss = np.abs(got - v) > self.REACH_TOLERANCE * span
            if miss.any():
                j = int(np.flatnonzero(miss)[0])
                warnings.warn(f"{type(self).__name__}: {what}: {self.dims_[j]} = {v[j]:.6g} is not reached (the "
                              f"generation gives {got[j]:.6g} there; the demonstrations span [{lo[j]:.6g}, "
                              f"{hi[j]:.6g}])", OutOfRangeWarning, stacklevel=3)
                return

    def score(self, demos, y=None) -> float:
        """Mean NRMSE (fraction; lower is better) of the unconditioned generation
        against each demonstration, compared on the demonstration's own phase
        samples; per demonstration the mean over dimensions of RMSE / range.

        Note: scikit-learn's model selection maximises ``score``; use
        ``scoring=`` with a negated NRMSE there.

        Parameters
        ----------
        demos : Demonstrations, DataFrame or list of ndarray
            Demonstrations with the learner's dimensions (see
            :func:`~fgkin_robots.sequences.demos.as_demonstrations`).
        y : None
            Ignored (scikit-learn's signature).

        Returns
        -------
        float
            The mean NRMSE, a fraction.

        Raises
        ------
        NotFittedError
            Before ``fit``.
        DataError
            Demonstrations with other dimensions, or malformed.
        """
        self._check_fitted()
        d = as_demonstrations(demos, min_demos=1)
        if d.dims != self.dims_:
            raise DataError(f"score: demonstrations have dimensions {list(d.dims)}, the learner {list(self.dims_)}")
        gen = self.generate(max(d.lengths))
        mean = gen[list(self.dims_)].to_numpy()
        s = gen["phase"].to_numpy()
        errs = []
        for i, a in enumerate(d):
            pred = interp_columns(d.phase(i), s, mean)
            errs.append(trajectory_nrmse(a, pred))
        return float(np.mean(errs))


def trajectory_nrmse(reference, generated) -> float:
    """Mean over dimensions of RMSE / (max - min of the reference), a fraction.

    Dimensions where the reference is constant are scored by RMSE / 1 (their
    range is zero), so a flat dimension cannot divide by zero. The same
    function as :func:`fgkin_robots.sequences.metrics.nrmse` (which validates
    the arrays).

    Parameters
    ----------
    reference : array_like of shape (T, D)
        The reference trajectory (data units).
    generated : array_like of shape (T, D)
        The trajectory compared with it, sample for sample.

    Returns
    -------
    float
        The NRMSE, a fraction.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots.sequences import trajectory_nrmse
    >>> ref = np.column_stack([np.linspace(0.0, 10.0, 5), np.zeros(5)])   # y is flat: scored by RMSE / 1
    >>> trajectory_nrmse(ref, ref + [1.0, 0.5])                       # (1 / 10 + 0.5 / 1) / 2
    0.3
    """
    from .metrics import nrmse

    return nrmse(reference, generated)


def _clip_to_range(value, lo, hi, tol, what, dim, offset=0.0, stacklevel=5):
    """A conditioning value clipped into a learned range [lo, hi] (a learner's code of dimension ``dim``).

    Values within ``tol`` (a code width) of the range are clipped quietly (the
    code answers them as its edge neuron would); values further outside are
    clipped with an :class:`~fgkin_robots.OutOfRangeWarning` naming the
    conditioning, the dimension, the value and the range, so that a start the
    generation does not reach is never clipped silently. ``offset`` is added to
    the reported value and range (a learner coding deviations from a mean
    reports them in data units).
    """
    if value < lo - tol or value > hi + tol:
        edge = hi if value > hi else lo
        warnings.warn(f"{what}: {dim} = {value + offset:.6g} lies outside the learned range "
                      f"[{lo + offset:.6g}, {hi + offset:.6g}] by more than a code width ({tol:.3g}); clipped to "
                      f"{edge + offset:.6g}: the generation does not reach it", OutOfRangeWarning,
                      stacklevel=stacklevel)
    return float(min(max(value, lo), hi))


# ------------------------------------------------------------------ registry
@dataclass
class LearnerSpec:
    """A registered learner.

    Attributes
    ----------
    name : str
        Row label in benchmark tables (``fg``, ``drama``, ``mtrnn``, ``mean`` ...).
    factory : callable
        ``factory(**params) -> SequenceLearner`` with the benchmark's settings.
    test_params : dict
        Small, fast settings the contract tests use (seconds, not minutes).
    datasets : tuple of str or None
        Data sets the benchmark runs it on (None: every data set).

    Examples
    --------
    >>> from fgkin_robots.sequences import registered_learners
    >>> spec = registered_learners()["fg-velocity"]
    >>> spec.name, spec.datasets, type(spec.factory()).__name__
    ('fg-velocity', ('rectangle', 'dimitri'), 'FGVelocityTrajectory')
    """

    name: str
    factory: Callable[..., SequenceLearner]
    test_params: dict = field(default_factory=dict)
    datasets: tuple | None = None


_REGISTRY: dict[str, LearnerSpec] = {}


def register_learner(name: str, factory: Callable[..., SequenceLearner], *, test_params: dict | None = None,
                     datasets: Sequence[str] | None = None) -> LearnerSpec:
    """Register a sequence learner for the contract tests and ``fgkin-bench --suite sequences``.

    Parameters
    ----------
    name : str
        Row label in benchmark tables (a new name, or one to replace).
    factory : callable
        ``factory(**params) -> SequenceLearner`` with the benchmark's settings.
    test_params : dict, optional
        Small, fast settings for the contract tests.
    datasets : sequence of str, optional
        Data sets the benchmark runs it on (default: every data set).

    Returns
    -------
    LearnerSpec
        The registered entry.

    Examples
    --------
    >>> import fgkin_robots.sequences.base as base
    >>> from fgkin_robots.sequences import MeanTrajectory, get_learner, register_learner
    >>> spec = register_learner("mean-coarse", lambda **kw: MeanTrajectory(**{"n_grid": 50, **kw}),
    ...                         datasets=["rectangle"])
    >>> spec.datasets, get_learner("mean-coarse").n_grid
    (('rectangle',), 50)
    >>> del base._REGISTRY["mean-coarse"]            # (only this example: undo the registration)
    """
    spec = LearnerSpec(name, factory, dict(test_params or {}), None if datasets is None else tuple(datasets))
    _REGISTRY[name] = spec
    return spec


def registered_learners() -> dict[str, LearnerSpec]:
    """Every registered learner.

    Returns
    -------
    dict of str to LearnerSpec
        Name -> entry, in registration order (a copy).

    Examples
    --------
    >>> from fgkin_robots.sequences import registered_learners
    >>> learners = registered_learners()
    >>> {"mean", "fg", "fg-velocity"} <= set(learners), type(learners["mean"]).__name__
    (True, 'LearnerSpec')
    """
    return dict(_REGISTRY)


def get_learner(name: str, **params) -> SequenceLearner:
    """A new learner of a registered name.

    Parameters
    ----------
    name : str
        A registered learner (``fg``, ``drama``, ``mtrnn``, ``mean`` ...).
    **params
        Constructor parameters on top of its benchmark settings.

    Returns
    -------
    SequenceLearner
        Unfitted.

    Raises
    ------
    KeyError
        No such learner (the message lists the registered ones).

    Examples
    --------
    >>> from fgkin_robots.sequences import get_learner
    >>> type(get_learner("mean")).__name__
    'MeanTrajectory'
    """
    if name not in _REGISTRY:
        raise KeyError(f"no sequence learner {name!r}; registered: {sorted(_REGISTRY)}")
    return _REGISTRY[name].factory(**params)
