"""Factor-graph kinematic models learned from motor babbling (scikit-learn estimators).

Every estimator here is a scikit-learn regressor: keyword parameters stored by
``__init__``, ``fit(X, y)`` (arrays or DataFrames) or ``fit(df)`` (a babbling
DataFrame with the model's named columns) returning ``self``, learned state in
attributes ending in ``_``, and ``predict`` storing nothing. ``predict(X,
return_std=True)`` adds the posterior standard deviation of each output;
``score_samples(X)`` is the reachability score of each query (log Z, the log
evidence mass of the query under the learned model: the babbling near it);
queries within a code width of the learned range are answered (clipped into
it), rows beyond are NaN with an :class:`OutOfRangeWarning` (``strict=True``
raises instead), and no other row of the batch is lost.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

import fgkin
from fgkin import DataError
from fgkin._typing import ArrayLike
from fgkin.grid import evidence_message, grid_marginals

from ._data import make_codes, output_width, rows_in_range
from ._estimator import KinematicsEstimator, NotFittedError, OutOfRangeWarning, answer_info, posterior_std
from .kinematics import Omnibot, PlanarArm
from .markov import MarkovChainIK

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["StarModel", "OmnibotIK", "OmnibotFK", "ArmIK", "ArmFK", "KNNRegressor", "make_codes", "rows_in_range",
           "OutOfRangeWarning", "MarkovChainIK"]

LOCAL_MAX_STEP = 0.08   # refine_model="local": largest step per joint, as a fraction of its range


def _fit_forward(model, forward_cls, df):
    """With ``model.refine`` steps, learn the forward model the answers are refined on (``model.forward_``):
    the star factors ``forward_cls`` (widths from ``model.forward_widths``) for ``refine_model="fk"``,
    a :class:`~fgkin_robots.refine.LocalLinearModel` of the babbling for ``"local"``."""
    if int(model.refine) != model.refine or model.refine < 0:
        raise ValueError(f"refine must be a number of steps >= 0, got {model.refine!r}")
    if model.refine_model not in ("fk", "local"):
        raise ValueError(f"refine_model must be 'fk' or 'local', got {model.refine_model!r}")
    model.__dict__.pop("forward_", None)   # none left from an earlier fit on other data
    if not model.refine:
        return
    if model.refine_model == "local":
        from .refine import LocalLinearModel

        ins, outs = model._io()   # the forward model maps the IK's outputs to its inputs
        model.forward_ = LocalLinearModel(model.local_neighbors).fit(df[list(outs)].to_numpy(float),
                                                                     df[list(ins)].to_numpy(float))
    else:
        jw, pw = model.forward_widths
        model.forward_ = forward_cls(model.n_states, width_factor=jw,
                                     output_width_factor=output_width(model.n_states, pw)).fit(df)


def _refined(model, start, target, low=None):
    """(``start`` after ``model.refine`` monotone Gauss-Newton steps on ``model.forward_``,
    the residuals) or (``start``, None) without refinement."""
    if not model.refine:
        return start, None
    if not hasattr(model, "forward_"):
        raise NotFittedError(f"{type(model).__name__}: refine > 0 needs the forward model; "
                                   f"fit with refine > 0")
    from .refine import LocalLinearModel, refine_local, refine_on

    if isinstance(model.forward_, LocalLinearModel):
        return refine_local(model.forward_, start, target, model.refine, low=low, max_step=LOCAL_MAX_STEP)
    return refine_on(model.forward_, start, target, model.refine, low=low)


class StarModel(KinematicsEstimator):
    """One star-shaped factor graph per output: f(inputs..., output) learned as
    joint soft counts (Fig. 6's decoupling); a query is exact BP with the
    inputs' population codes as soft evidence, batched over queries.

    With joint counts the answer is the data-weighted average of the outputs
    of training samples near the query (in the code's resolution), so cells
    the babbling never visited carry no weight.

    Parameters
    ----------
    inputs, outputs : sequence of str, optional
        Column names (for ``fit(df)`` on a babbling DataFrame). Without them
        ``fit(X, y)`` names the columns ``x0, x1, ...`` and ``y0, ...``.
    n_states : int
        Neurons per population code (K); a table has K^(n_inputs + 1) cells.
    pseudo_count : float
        Added to every table cell.
    decode : {"peak", "local", "mean", "argmax"}
        Readout of the output beliefs (:meth:`fgkin.PopulationCode.decode`).
    margin : float
        Codes span each column's range plus this fraction of it.
    width_factor : float or sequence of float
        Tuning width of the input codes relative to the spacing of their
        centres. A sequence is a set of candidates: ``fit`` then picks the one
        with the lowest NRMSE on a validation split (like choosing k for a
        kNN), useful when the training data are noisy and wider curves
        average the noise out.
    output_width_factor : float, optional
        The same for the output codes (default: ``width_factor``).
    validation_fraction : float
        Fraction of the rows held out as a validation split when choosing a width.
    max_validation : int
        At most this many validation rows.
    random_state : int
        Seed of the validation split.
    strict : bool
        Raise :class:`fgkin.DataError` on a query beyond the learned range
        instead of answering NaN for its row.

    Attributes
    ----------
    codes_, graphs_ : the learned codes (name -> code) and one factor graph per output.
    inputs_, outputs_ : the column names used.
    width_factor_ : float, the input width used.
    validation_nrmse_ : dict width -> mean validation NRMSE in % (only when choosing).

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots import StarModel
    >>> X = np.random.default_rng(0).uniform(0, 1, (2000, 1))
    >>> m = StarModel(n_states=15).fit(X, np.sin(3 * X[:, 0]))
    >>> bool(abs(m.predict([[0.5]])[0] - np.sin(1.5)) < 0.05)
    True
    """

    def __init__(self, inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                 n_states: int = 50, *, pseudo_count: float = 1e-9, decode: str = "peak", margin: float = 0.0,
                 width_factor: float | Sequence[float] = 1.0, output_width_factor: float | None = None,
                 validation_fraction: float = 0.2, max_validation: int = 2000, random_state: int = 0,
                 strict: bool = False):
        self.inputs = inputs
        self.outputs = outputs
        self.n_states = n_states
        self.pseudo_count = pseudo_count
        self.decode = decode
        self.margin = margin
        self.width_factor = width_factor
        self.output_width_factor = output_width_factor
        self.validation_fraction = validation_fraction
        self.max_validation = max_validation
        self.random_state = random_state
        self.strict = strict

    def fit(self, X: ArrayLike | pd.DataFrame, y: ArrayLike | None = None) -> StarModel:
        """Learn the tables from a babbling DataFrame (or inputs X and outputs y).

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            A babbling DataFrame with the model's named columns (then ``y``
            is None), or the inputs.
        y : array_like of shape (N, n_outputs) or (N,), optional
            The outputs, when ``X`` is an array.

        Returns
        -------
        self
            The fitted estimator.

        Raises
        ------
        DataError
            Missing columns, NaN or infinite values, too few rows, or a
            bad parameter value.
        TableSizeError
            A learned table above :data:`fgkin_robots._estimator.MAX_TABLE_CELLS` cells.
        """
        self._check_params(n_states=self.n_states, decode=self.decode,
                           widths=(self.width_factor, self.output_width_factor),
                           fraction=self.validation_fraction)
        self._fit_frame(self._training_frame(X, y))
        return self

    def _fit_frame(self, df):
        """fit on the checked training frame."""
        K = int(self.n_states)
        self._check_cells(type(self).__name__, [(K,) * (len(self.inputs_) + 1)])
        widths = [float(w) for w in np.atleast_1d(self.width_factor)]
        self.__dict__.pop("validation_nrmse_", None)
        if len(widths) > 1:
            self.validation_nrmse_ = self._validate(df, widths)
            self.width_factor_ = min(self.validation_nrmse_, key=self.validation_nrmse_.get)
        else:
            self.width_factor_ = widths[0]
        self._fit_tables(df, self.width_factor_)

    def _validate(self, df, widths):
        from .metrics import nrmse

        perm = np.random.default_rng(self.random_state).permutation(len(df))
        nv = max(1, min(self.max_validation, int(len(df) * self.validation_fraction)))
        val, train = df.iloc[perm[:nv]], df.iloc[perm[nv:]]
        scores = {}
        for w in widths:
            probe = copy.copy(self)
            probe._fit_tables(train, w)
            inside = rows_in_range(probe.codes_, val, self.inputs_)
            b, _ = StarModel._posterior(probe, val.loc[inside, list(self.inputs_)].to_numpy())   # the BP answer
            pred = np.column_stack([probe.codes_[o].decode(b[o], self.decode) for o in self.outputs_])
            scores[w] = float(np.mean(nrmse(val.loc[inside, list(self.outputs_)].to_numpy(), pred)) * 100)
        return scores

    def _output_width(self, width):
        """Tuning width of the output codes (in spacings) for input width ``width``."""
        return width if self.output_width_factor is None else self.output_width_factor

    def _fit_tables(self, df, width):
        ow = self._output_width(width)
        K = int(self.n_states)
        codes = (make_codes(df, self.inputs_, K, self.margin, width)
                 + make_codes(df, self.outputs_, K, self.margin, ow))
        self.codes_ = {c.name: c for c in codes}
        self.graphs_ = {}
        scopes = [[self.codes_[c] for c in self.inputs_ + (o,)] for o in self.outputs_]
        for o, scope, counts in zip(self.outputs_, scopes, fgkin.count_tables(scopes, df)):
            g = fgkin.FactorGraph(scope)
            g.add_factor([c.name for c in scope], counts + self.pseudo_count, name=f"f_{o}")
            self.graphs_[o] = g

    _FITTED = "graphs_"

    def _input_codes(self):
        return [self.codes_[c] for c in self.inputs_]

    def _output_codes(self):
        return [self.codes_[o] for o in self.outputs_]

    def _posterior(self, q):
        """Beliefs {output: (N, K)} and log Z (N,), the mean over the outputs' graphs, for clipped queries q.

        Each graph is a star f(inputs..., output) with soft evidence on every input: exact BP is the
        factor's one message to the output (:func:`fgkin.grid.evidence_message`, over the evidence's
        active cells), its sum the query's evidence mass Z (the evidence rows sum to 1)."""
        if len(q) == 0:
            return {o: np.zeros((0, self.n_states)) for o in self.outputs_}, np.zeros(0)
        ev = [self.codes_[c].encode(q[:, j]) for j, c in enumerate(self.inputs_)]
        beliefs, log_z = {}, np.zeros(len(q))
        for o, g in self.graphs_.items():
            (f,) = g.factors      # checked when the graph was built: finite, non-negative, the output last
            msg = evidence_message(f.values, ev, check=False)
            z = msg.sum(axis=1)
            if not np.all(z > 0):
                raise fgkin.EvidenceError(f"{type(self).__name__}: query row {int(np.argmin(z > 0))} has zero "
                                          f"probability under the table of {o!r} (no babbling near it and "
                                          f"pseudo_count={self.pseudo_count})")
            beliefs[o] = msg / z[:, None]
            log_z += np.log(z) / len(self.graphs_)
        return beliefs, log_z

    def beliefs(self, X: ArrayLike | pd.DataFrame) -> dict[str, np.ndarray]:
        """Posterior beliefs over each output's neurons.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            Queries: a DataFrame with the input columns, or an array.

        Returns
        -------
        dict of str to ndarray of shape (N, K)
            Output name -> normalised beliefs (NaN rows for queries flagged
            by :meth:`outside_range`).

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("graphs_")
        q, ok, _ = self._queries(X, self._input_codes(), f"{type(self).__name__}.beliefs")
        b, _ = self._posterior(q[ok])
        out = {}
        for o, m in b.items():
            full = np.full((len(ok), m.shape[1]), np.nan)
            full[ok] = m
            out[o] = full
        return out

    def _bp(self, q):
        """Decoded outputs (N, n_out), their posterior std, log Z and no extra info for clipped queries."""
        if len(q) == 0:
            return self._none_answered()
        b, log_z = self._posterior(q)
        out = np.column_stack([self.codes_[o].decode(b[o], self.decode) for o in self.outputs_])
        std = np.column_stack([posterior_std(self.codes_[o], b[o]) for o in self.outputs_])
        return out, std, log_z, {}

    def predict(self, X: ArrayLike | pd.DataFrame, return_std: bool = False) -> np.ndarray | pd.DataFrame | tuple:
        """Decoded outputs for queries X (N, n_inputs) or a DataFrame; the same type back.

        Parameters
        ----------
        X : array_like (N, n_inputs) or DataFrame with the input columns
        return_std : bool
            Also return the posterior standard deviation of each output (output units).

        Returns
        -------
        y : ndarray (N, n_outputs) (or (N,) for a model fitted on a 1-D y) or DataFrame
            NaN in the rows flagged by :meth:`outside_range`.
        std : same shape, only with ``return_std``.
        """
        self._fitted("graphs_")
        q, ok, frame = self._queries(X, self._input_codes(), f"{type(self).__name__}.predict")
        out, std, _, _ = self._bp(q[ok])
        return self._answer(out, ok, frame, std, return_std=return_std)

    def score_samples(self, X: ArrayLike | pd.DataFrame) -> np.ndarray:
        """Reachability score per query (N,): ``log Z - mean_o log(std_o / range_o)``.

        log Z is the log of the query's evidence mass under the learned model
        (the mean over the outputs' graphs): high where the babbling was dense,
        very low where the model never saw data. The second term rewards a
        narrow posterior (std_o the posterior standard deviation of output o,
        range_o its learned range).

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            Queries: a DataFrame with the input columns, or an array.

        Returns
        -------
        ndarray of shape (N,)
            The scores; -inf for the rows flagged by :meth:`outside_range`.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        return self._score(X)

    def __repr__(self, N_CHAR_MAX=700):
        return super().__repr__(N_CHAR_MAX)


class OmnibotIK(StarModel):
    """Inverse kinematics of the omnidirectional robot: body velocity (vx, vy, w)
    to wheel commands (m1, m2, m3), one factor f(vx, vy, w, m_i) per wheel (Fig. 6).
    ``width_factor`` may be a sequence of candidates chosen on a validation split
    (see :class:`StarModel`). The output curves are wide: by default
    ``max(1, 2.5 (K - 1) / 49)`` spacings, about 5% of the wheel's range (2.5
    spacings at K = 50). They smooth the posterior over the wheel's neurons, a
    mixture of the nearby samples' codes, so that its peak follows their
    average. Chosen on a validation split of independent babbling
    (``benchmarks/kinematics_choices.py``): mean NRMSE
    0.354% at 1.0 and 0.306% at 2.5 spacings for K = 50; at K = 15 1.0 is best
    (1.361%; 2.5 gives 1.513%).

    ``refine``, ``forward_widths``, ``refine_model`` and ``local_neighbors`` work
    as in :class:`ArmIK`: ``fit`` also learns the forward model
    (:class:`OmnibotFK`, or local fits of the babbling, ``forward_``) and ``predict``
    takes that many Gauss-Newton steps on it from the BP answer (a step is kept
    only if it lowers the forward model's residual); ``predict(...,
    return_info=True)`` returns those residuals. A width validation split
    scores the BP answer.

    Parameters
    ----------
    n_states : int
        Neurons per population code (K).
    width_factor : float or sequence of float
        Tuning width of the input codes relative to their spacing; a
        sequence is a set of candidates chosen on a validation split.
    output_width_factor : float, optional
        The same for the output codes (default: ``width_factor``).
    refine : int
        Gauss-Newton steps on the learned forward model (0: none).
    forward_widths : (float or sequence of float, float)
        Input and output tuning widths of that forward model.
    refine_model : {"fk", "local"}
        The forward model refined on, as in :class:`ArmIK`.
    local_neighbors : int
        Babbling samples per local fit with ``refine_model="local"``.
    pseudo_count : float
        Added to every table cell.
    decode : {"peak", "local", "mean", "argmax"}
        Readout of the output beliefs.
    margin : float
        Codes span each column's range plus this fraction of it.
    validation_fraction : float
        Fraction of the rows held out when choosing a width.
    max_validation : int
        At most this many validation rows.
    random_state : int
        Seed of the validation split.
    strict : bool
        Raise :class:`fgkin.DataError` on a query beyond the learned range
        instead of answering NaN for its row.

    Examples
    --------
    >>> from fgkin_robots import Omnibot, OmnibotIK
    >>> bot = Omnibot()
    >>> ik = OmnibotIK(n_states=9).fit(bot.babble(2000, seed=0))
    >>> ik.predict(bot.babble(3, seed=1)[list(bot.body)]).shape
    (3, 3)
    """

    def __init__(self, n_states: int = 50, *, width_factor: float | Sequence[float] = 0.5,
                 output_width_factor: float | None = None, refine: int = 0,
                 forward_widths: tuple = (0.5, 2.5), refine_model: str = "fk", local_neighbors: int = 8,
                 pseudo_count: float = 1e-9, decode: str = "peak",
                 margin: float = 0.0, validation_fraction: float = 0.2, max_validation: int = 2000,
                 random_state: int = 0, strict: bool = False):
        self.n_states = n_states
        self.width_factor = width_factor
        self.output_width_factor = output_width_factor
        self.refine = refine
        self.forward_widths = forward_widths
        self.refine_model = refine_model
        self.local_neighbors = local_neighbors
        self.pseudo_count = pseudo_count
        self.decode = decode
        self.margin = margin
        self.validation_fraction = validation_fraction
        self.max_validation = max_validation
        self.random_state = random_state
        self.strict = strict

    def _io(self):
        return Omnibot.body, Omnibot.wheels

    def _output_width(self, width):
        if self.output_width_factor is None:
            return output_width(self.n_states, 2.5)
        return self.output_width_factor

    def _fit_frame(self, df):
        super()._fit_frame(df)
        _fit_forward(self, OmnibotFK, df)

    def predict(self, X: ArrayLike | pd.DataFrame, return_std: bool = False,
                return_info: bool = False) -> np.ndarray | pd.DataFrame | tuple:
        """Wheel commands (rpm) for body velocities X (N, 3: cm/s, cm/s, rad/s) or a DataFrame.

        With ``refine``, the BP answer refined on the learned forward model.
        ``return_std``: the BP posterior's standard deviation per wheel (rpm).
        ``return_info``: also a dict with ``residual`` (N,), the refined answers'
        forward-model residual (fractions of the velocity ranges; None unrefined)
        and ``outside`` (N,), the flagged rows.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, 3)
            Body velocities (vx, vy in cm/s, w in rad/s).
        return_std : bool
            Also return the BP posterior's standard deviation per wheel (rpm).
        return_info : bool
            Also return the dict described above.

        Returns
        -------
        y : ndarray of shape (N, 3) or DataFrame
            Wheel commands (rpm), the same type as ``X``; NaN rows for
            flagged queries.
        std : same shape
            Only with ``return_std``.
        info : dict
            Only with ``return_info``.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("graphs_")
        q, ok, frame, asked = self._queries(X, self._input_codes(), "OmnibotIK.predict", raw=True)
        out, std, _, _ = self._bp(q[ok])
        # refined towards the velocity asked, not the clipped one
        out, residual = _refined(self, out, asked[ok]) if ok.any() else (out, None if not self.refine else np.zeros(0))
        info = answer_info(ok, {"residual": residual}) if return_info else None
        return self._answer(out, ok, frame, std, info, return_std)


class _ForwardStar(StarModel):
    """A :class:`StarModel` with a robot's fixed columns (``_io``): the forward models' constructor."""

    def __init__(self, n_states: int = 50, *, width_factor: float | Sequence[float] = 1.0,
                 output_width_factor: float | None = None, pseudo_count: float = 1e-9, decode: str = "peak",
                 margin: float = 0.0, validation_fraction: float = 0.2, max_validation: int = 2000,
                 random_state: int = 0, strict: bool = False):
        self.n_states = n_states
        self.width_factor = width_factor
        self.output_width_factor = output_width_factor
        self.pseudo_count = pseudo_count
        self.decode = decode
        self.margin = margin
        self.validation_fraction = validation_fraction
        self.max_validation = max_validation
        self.random_state = random_state
        self.strict = strict


class OmnibotFK(_ForwardStar):
    """Forward kinematics of the omnidirectional robot: wheels (rpm) to body velocity (cm/s, cm/s, rad/s).

    A :class:`StarModel` with the omnibot's columns.

    Parameters
    ----------
    n_states : int
        Neurons per population code (K).
    width_factor : float or sequence of float
        Tuning width of the input codes relative to their spacing; a
        sequence is a set of candidates chosen on a validation split.
    output_width_factor : float, optional
        The same for the output codes (default: ``width_factor``).
    pseudo_count : float
        Added to every table cell.
    decode : {"peak", "local", "mean", "argmax"}
        Readout of the output beliefs.
    margin : float
        Codes span each column's range plus this fraction of it.
    validation_fraction : float
        Fraction of the rows held out when choosing a width.
    max_validation : int
        At most this many validation rows.
    random_state : int
        Seed of the validation split.
    strict : bool
        Raise :class:`fgkin.DataError` on a query beyond the learned range
        instead of answering NaN for its row.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots import Omnibot, OmnibotFK
    >>> bot = Omnibot()
    >>> fk = OmnibotFK(n_states=9).fit(bot.babble(2000, seed=0))
    >>> test = bot.babble(200, seed=1)
    >>> v = fk.predict(test[list(bot.wheels)])                # DataFrame in, DataFrame out
    >>> list(v.columns)
    ['vx', 'vy', 'w']
    >>> err = np.abs(v.to_numpy() - test[list(bot.body)].to_numpy()).mean(0)
    >>> bool((err < 0.1 * np.ptp(test[list(bot.body)].to_numpy(), axis=0)).all())   # within 10% of each range
    True
    """

    def _io(self):
        return Omnibot.wheels, Omnibot.body


class ArmFK(_ForwardStar):
    """Forward model of the arm, Fig. 7c: joints (rad) to the gripper pose (x, y in cm, alpha in rad).

    Each pose variable p has a factor of the three joints,
    f(theta1, theta2, theta3, p): a :class:`StarModel` with the arm's columns.

    Parameters
    ----------
    n_states : int
        Neurons per population code (K).
    width_factor : float or sequence of float
        Tuning width of the input codes relative to their spacing; a
        sequence is a set of candidates chosen on a validation split.
    output_width_factor : float, optional
        The same for the output codes (default: ``width_factor``).
    pseudo_count : float
        Added to every table cell.
    decode : {"peak", "local", "mean", "argmax"}
        Readout of the output beliefs.
    margin : float
        Codes span each column's range plus this fraction of it.
    validation_fraction : float
        Fraction of the rows held out when choosing a width.
    max_validation : int
        At most this many validation rows.
    random_state : int
        Seed of the validation split.
    strict : bool
        Raise :class:`fgkin.DataError` on a query beyond the learned range
        instead of answering NaN for its row.

    Examples
    --------
    >>> from fgkin_robots import ArmFK, PlanarArm, nrmse
    >>> arm = PlanarArm()
    >>> fk = ArmFK(n_states=15).fit(arm.babble(3000, seed=0))
    >>> test = arm.babble(200, seed=1)
    >>> pose = fk.predict(test[list(arm.joints)])
    >>> list(pose.columns)
    ['x', 'y', 'alpha']
    >>> bool((nrmse(test[list(arm.pose)].to_numpy(), pose.to_numpy()) < 0.1).all())
    True
    """

    def _io(self):
        return PlanarArm.joints, PlanarArm.pose


class ArmIK(KinematicsEstimator):
    """Inverse kinematics of the planar arm: gripper pose (x, y in cm, alpha in rad) to joints (rad).

    Parameters
    ----------
    n_states : int
        Neurons per population code.
    structure : {"full", "decoupled", "markov"}
        ``"full"`` (default): the fully constrained model of Fig. 7c. Each pose
        variable p has a factor P(p | theta1, theta2, theta3) learned from the
        babbling (the forward model, smooth everywhere), the joints a prior
        P(theta) from the babbling times the elbow-down constraint
        (theta2 >= 0). A query puts the pose's population codes on x, y and
        alpha and computes the exact sum-product posterior over the K^3 joint
        grid (:func:`fgkin.grid.grid_marginals`), then decodes each joint's marginal.
        ``"decoupled"``: one star factor f(x, y, alpha, theta_i) per joint
        (:class:`StarModel`, narrow pose codes), exact BP on each tree.
        ``"markov"``: the Markov chain theta1 -> theta2 -> theta3 of Fig. 8
        with the pose as evidence, solved by Algorithm 1
        (:class:`fgkin_robots.markov.MarkovChainIK`, ``tol`` and ``max_iter``);
        ``predict(..., return_info=True)`` gives iterations and final KL
        divergence per query.
    width_factor : float, optional
        Tuning width of the joint codes relative to their spacing; default 0.6
        for ``"full"`` (the joints are its parents) and, for ``"decoupled"``
        (the joints are its outputs, where wide curves smooth the posterior
        mixture), ``max(1, 3.0 (K - 1) / 49)``: 3.0 at K = 50, about 6% of each
        joint's range (validation NRMSE at K = 50: 1.73% at 1.0, 1.47% at 3.0;
        at K = 30: 2.30% at 1.0, 2.17% at 1.8; ``benchmarks/kinematics_choices.py``).
        ``"markov"`` uses 1.0 by default (see :class:`~fgkin_robots.markov.MarkovChainIK`).
    pose_width_factor : float or sequence of float
        Tuning width of the pose codes relative to their spacing. With
        ``"decoupled"`` a sequence is a set of candidates chosen on a
        validation split (:class:`StarModel`); the choice is then in
        ``model_.width_factor_``. Default (None): 0.4, and 0.5 for ``"markov"``.
    decode : str
        Readout of the joints' marginals (see :meth:`fgkin.PopulationCode.decode`).
    elbow_down : bool
        Zero prior mass on theta2 < 0 (and, when refining, theta2 kept >= 0).
    pseudo_count : float
        Added to the full model's count tables.
    refine : int
        Gauss-Newton steps on the learned forward model after the BP answer
        (default 0: the paper's models as they are). With ``refine > 0`` (and
        ``refine_model="fk"``, the default), ``fit`` also learns the forward model of Fig. 7c as star factors
        f(theta1, theta2, theta3, p) (:class:`ArmFK`), and ``predict`` moves
        each BP answer so that the decoded forward model reproduces the queried
        pose (:func:`fgkin_robots.refine.refine_inverse`: finite-difference
        Jacobians of the learned model, damping 1e-3, steps of at most two
        spacings of the joint codes, a step kept only if it lowers the
        forward model's residual, so the refined answer is never worse on the
        learned forward model than the BP answer it starts from).
    forward_widths : (float or sequence of float, float)
        Tuning widths of that forward model: its joint codes (in spacings; a
        sequence is a set of candidates chosen on a validation split of the
        forward model's own predictions, see :class:`StarModel`) and its pose
        codes (spacings at K = 50, the same fraction of the range at other K,
        see :func:`output_width`).
    refine_model : {"fk", "local"}
        What ``refine`` steps on: ``"fk"`` (default) the learned star forward
        model above; ``"local"`` the babbling itself, an affine least-squares
        fit of the pose on the joints over the ``local_neighbors`` babbling
        samples nearest (in joint space) to the current answer
        (:class:`~fgkin_robots.refine.LocalLinearModel`,
        :func:`~fgkin_robots.refine.refine_local`): the factor graph's answer
        picks the neighbourhood, the data refine it. Its error is second order
        in the neighbourhood's radius, far below a code's resolution, so the
        refined answer is much closer than on ``"fk"`` (whose own error bounds
        that refinement). Steps of at most 8% of a joint's range, kept only if
        the local fit's residual falls.
    local_neighbors : int
        Babbling samples per local fit (``refine_model="local"``; default 8,
        chosen on a validation split: ``benchmarks/kinematics_choices.py local``).
    pose_states : int
        Neurons per pose code of the ``"markov"`` structure (default 46, see
        :class:`~fgkin_robots.markov.MarkovChainIK`).
    tol, max_iter : float, int
        Algorithm 1's KL stopping threshold and iteration cap (``"markov"``).
    validation_fraction : float
        Fraction of the rows held out when choosing widths (``"decoupled"``).
    random_state : int
        Seed of that split.
    strict : bool
        Raise on a query beyond the learned range instead of a NaN row.

    Attributes
    ----------
    model_ : the fitted decoupled or Markov model (None for ``"full"``).
    forward_ : the forward model refined on (only with ``refine``): :class:`ArmFK`, or for
        ``refine_model="local"`` a :class:`~fgkin_robots.refine.LocalLinearModel`.
    codes_ : dict name -> code (``"full"``); ``prior_``, ``tables_`` its grid prior and tables.

    Examples
    --------
    >>> from fgkin_robots import ArmIK, PlanarArm, nrmse
    >>> arm = PlanarArm()
    >>> ik = ArmIK(n_states=10, structure="decoupled").fit(arm.babble(5000, seed=0))
    >>> q = arm.babble(3, seed=1)
    >>> joints = ik.predict(q[list(arm.pose)])            # DataFrame in, DataFrame out
    >>> list(joints.columns)
    ['theta1', 'theta2', 'theta3']
    >>> bool((nrmse(q[list(arm.joints)].to_numpy(), joints.to_numpy()) < 0.2).all())
    True
    """

    def __init__(self, n_states: int = 50, structure: str = "full", *, width_factor: float | None = None,
                 pose_width_factor: float | Sequence[float] | None = None, decode: str = "peak",
                 elbow_down: bool = True, pseudo_count: float = 1e-3, refine: int = 0,
                 forward_widths: tuple = (0.5, 2.5), refine_model: str = "fk", local_neighbors: int = 8,
                 pose_states: int = 46, tol: float = 1e-4, max_iter: int = 30, validation_fraction: float = 0.2,
                 random_state: int = 0, strict: bool = False):
        self.n_states = n_states
        self.structure = structure
        self.width_factor = width_factor
        self.pose_width_factor = pose_width_factor
        self.decode = decode
        self.elbow_down = elbow_down
        self.pseudo_count = pseudo_count
        self.refine = refine
        self.forward_widths = forward_widths
        self.refine_model = refine_model
        self.local_neighbors = local_neighbors
        self.pose_states = pose_states
        self.tol = tol
        self.max_iter = max_iter
        self.validation_fraction = validation_fraction
        self.random_state = random_state
        self.strict = strict

    def _io(self):
        return PlanarArm.pose, PlanarArm.joints

    def fit(self, X: ArrayLike | pd.DataFrame, y: ArrayLike | None = None) -> ArmIK:
        """Learn from a babbling DataFrame (theta1..3, x, y, alpha) or poses X and joints y.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            A babbling DataFrame with the model's named columns (then ``y``
            is None), or the inputs.
        y : array_like of shape (N, n_outputs) or (N,), optional
            The outputs, when ``X`` is an array.

        Returns
        -------
        self
            The fitted estimator.

        Raises
        ------
        DataError
            Missing columns, NaN or infinite values, too few rows, or a
            bad parameter value.
        TableSizeError
            A learned table above :data:`fgkin_robots._estimator.MAX_TABLE_CELLS` cells.
        """
        if self.structure not in ("full", "decoupled", "markov"):
            raise ValueError(f"structure must be 'full', 'decoupled' or 'markov', got {self.structure!r}")
        if self.structure != "decoupled" and np.ndim(self.pose_width_factor):
            raise ValueError("a sequence of pose_width_factor candidates needs structure='decoupled'")
        self._check_params(n_states=self.n_states, decode=self.decode,
                           widths=(self.width_factor, self.pose_width_factor), fraction=self.validation_fraction)
        df = self._training_frame(X, y)
        _fit_forward(self, ArmFK, df)
        K = int(self.n_states)
        if self.structure == "markov":
            pw = 0.5 if self.pose_width_factor is None else self.pose_width_factor
            self.model_ = MarkovChainIK(K, pose_states=self.pose_states, decode=self.decode, tol=self.tol,
                                        max_iter=self.max_iter, pose_width_factor=pw,
                                        width_factor=1.0 if self.width_factor is None else self.width_factor,
                                        strict=self.strict).fit(df)
        elif self.structure == "decoupled":
            self.model_ = StarModel(PlanarArm.pose, PlanarArm.joints, K, decode=self.decode,
                                    width_factor=0.4 if self.pose_width_factor is None else self.pose_width_factor,
                                    output_width_factor=(output_width(K, 3.0) if self.width_factor is None
                                                         else self.width_factor),
                                    validation_fraction=self.validation_fraction,
                                    random_state=self.random_state, strict=self.strict).fit(df)
        else:
            self._fit_full(df)
        return self

    def _fit_full(self, df):
        K = int(self.n_states)
        self._check_cells("ArmIK", [(K, K, K, K)])
        joints = make_codes(df, PlanarArm.joints, K, 0.0, 0.6 if self.width_factor is None else self.width_factor)
        pw = 0.4 if self.pose_width_factor is None else self.pose_width_factor
        pose = make_codes(df, PlanarArm.pose, K, 0.0, pw)
        self.codes_ = {c.name: c for c in joints + pose}
        prior, *counts = fgkin.count_tables([joints] + [joints + [p] for p in pose], df)
        prior += self.pseudo_count
        if self.elbow_down:
            prior[:, joints[1].centres < 0, :] = 0.0
        self.prior_ = (prior / prior.sum()).ravel()
        tabs = []
        for c in counts:
            c += self.pseudo_count
            c /= c.sum(axis=3, keepdims=True)          # P(p | theta), stored p-major: (K, K^3)
            tabs.append(np.ascontiguousarray(c.reshape(-1, K).T))
        self.tables_ = np.stack(tabs)
        self.model_ = None

    _FITTED = "model_"

    def _input_codes(self):
        if self.model_ is None:
            return [self.codes_[p] for p in PlanarArm.pose]
        return self.model_._input_codes()

    def _output_codes(self):
        if self.model_ is None:
            return [self.codes_[j] for j in PlanarArm.joints]
        return self.model_._output_codes()

    def _posterior_full(self, q):
        """Joint marginals {joint: (N, K)} and log Z (N,) of the full model for clipped poses q."""
        if len(q) == 0:
            return {j: np.zeros((0, self.n_states)) for j in PlanarArm.joints}, np.zeros(0)
        ev = [self.codes_[n].encode(q[:, j]) for j, n in enumerate(PlanarArm.pose)]
        K = int(self.n_states)
        marg, log_z = grid_marginals(self.prior_, self.tables_, ev, (K, K, K))
        return dict(zip(PlanarArm.joints, marg)), log_z

    def beliefs(self, X: ArrayLike | pd.DataFrame, *, return_log_z: bool = False) -> dict | tuple:
        """Marginal beliefs over each joint's neurons (structure ``"full"``).

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, 3)
            Poses (x, y in cm, alpha in rad).
        return_log_z : bool
            Also return each query's log Z.

        Returns
        -------
        beliefs : dict of str to ndarray of shape (N, K)
            Joint name -> normalised marginal (NaN rows for flagged queries).
        log_z : ndarray of shape (N,)
            Only with ``return_log_z``.

        Raises
        ------
        ValueError
            The model's structure is not ``"full"`` (use ``model_.beliefs``).
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("model_")
        if self.model_ is not None:
            raise ValueError("ArmIK.beliefs is for structure='full'; use model_.beliefs")
        q, ok, _ = self._queries(X, self._input_codes(), "ArmIK.beliefs")
        b, lz = self._posterior_full(q[ok])
        out = {}
        for j, m in b.items():
            out[j] = np.full((len(ok), m.shape[1]), np.nan)
            out[j][ok] = m
        log_z = np.full(len(ok), -np.inf)
        log_z[ok] = lz
        return (out, log_z) if return_log_z else out

    def _bp(self, q):
        """(joints (N, 3), std (N, 3), log Z (N,), extra info) of the BP answer for clipped poses q."""
        if len(q) == 0:
            return self._none_answered()
        if self.model_ is not None:   # decoupled or markov
            return self.model_._bp(q)
        b, lz = self._posterior_full(q)
        zero = ~np.isfinite(lz)
        for j in PlanarArm.joints:
            b[j][zero] = 1.0      # zero-probability poses: flat beliefs, answers replaced by NaN below
        out = np.column_stack([self.codes_[j].decode(b[j], self.decode) for j in PlanarArm.joints])
        std = np.column_stack([posterior_std(self.codes_[j], b[j]) for j in PlanarArm.joints])
        out[zero] = np.nan
        std[zero] = np.nan
        return out, std, lz, {}

    def predict(self, X: ArrayLike | pd.DataFrame, return_std: bool = False,
                return_info: bool = False) -> np.ndarray | pd.DataFrame | tuple:
        """Joint angles (rad) for poses X (N, 3) or a DataFrame (x, y, alpha); the same type back.

        Parameters
        ----------
        X : array_like (N, 3) or DataFrame with columns x, y (cm), alpha (rad)
        return_std : bool
            Also the BP posterior's standard deviation of each joint (rad).
        return_info : bool
            Also a dict of per-query arrays: ``outside`` (flagged rows),
            ``residual`` (refined answers' learned-forward residual, fractions of
            the pose ranges; None unrefined), and for ``"markov"`` ``n_iter``,
            ``divergence`` and ``converged`` of Algorithm 1.

        Returns
        -------
        joints [, std] [, info]; flagged rows (see :meth:`outside_range`) are NaN.
        """
        self._fitted("model_")
        q, ok, frame, asked = self._queries(X, self._input_codes(), "ArmIK.predict", raw=True)
        out, std, _, extra = self._bp(q[ok])
        finite = np.all(np.isfinite(out), axis=1)
        residual = None
        if self.refine and finite.any():   # refined towards the pose asked, not the clipped one
            ref, res = _refined(self, out[finite], asked[ok][finite], low=self._refine_low())
            out[finite] = ref
            residual = np.full(len(out), np.nan)
            residual[finite] = res
        info = answer_info(ok, {"residual": residual, **extra}) if return_info else None
        return self._answer(out, ok, frame, std, info, return_std)

    def score_samples(self, X: ArrayLike | pd.DataFrame) -> np.ndarray:
        """Reachability score per query (N,): ``log Z - mean_j log(std_j / range_j)``, log Z the
        log evidence mass of the pose under the learned model (the mean over the joints' graphs
        for ``"decoupled"``, over the two pair factors for ``"markov"``) and std_j the BP
        posterior's standard deviation of joint j.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, 3)
            Poses (x, y in cm, alpha in rad).

        Returns
        -------
        ndarray of shape (N,)
            The scores; -inf for flagged rows and zero-probability poses.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        return self._score(X)

    def _refine_low(self):
        """Lower joint bounds of the refinement beyond the learned range: theta2 >= 0 with ``elbow_down``."""
        fk = getattr(self, "forward_", None)
        if not (self.refine and self.elbow_down) or fk is None:
            return None
        if hasattr(fk, "codes_"):
            low, high = fk.codes_["theta2"].low, fk.codes_["theta2"].high
        else:
            low, high = fk.low_[1], fk.high_[1]
        if high <= 0.0:
            raise DataError(f"ArmIK: elbow_down=True, but the babbling's theta2 never reaches 0 or above "
                            f"(learned range [{low:.4g}, {high:.4g}] rad)")
        return [-np.inf, 0.0, -np.inf]


class KNNRegressor(KinematicsEstimator):
    """k-nearest-neighbour regression on range-scaled inputs (scipy KD-tree),
    k chosen on a validation split: the simple learned baseline.

    Parameters
    ----------
    inputs, outputs : sequence of str, optional
        Column names for ``fit(df)``; without them ``fit(X, y)``.
    ks : sequence of int
        Candidate numbers of neighbours.
    validation_fraction : float
        Fraction of the rows held out to choose k.
    random_state : int
        Seed of that split.
    strict : bool
        Raise on a query beyond the training range instead of a NaN row.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots import KNNRegressor
    >>> X = np.random.default_rng(0).uniform(0, 1, (2000, 1))
    >>> knn = KNNRegressor().fit(X, np.sin(3 * X[:, 0]))
    >>> bool(abs(knn.predict([[0.5]])[0] - np.sin(1.5)) < 0.01)
    True
    """

    def __init__(self, inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                 ks: Sequence[int] = (1, 2, 3, 5, 8, 13, 21), *, validation_fraction: float = 0.2,
                 random_state: int = 0, strict: bool = False):
        self.inputs = inputs
        self.outputs = outputs
        self.ks = ks
        self.validation_fraction = validation_fraction
        self.random_state = random_state
        self.strict = strict

    def fit(self, X: ArrayLike | pd.DataFrame, y: ArrayLike | None = None) -> KNNRegressor:
        """Build the tree and choose k on a validation split.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            A babbling DataFrame with the model's named columns (then ``y``
            is None), or the inputs.
        y : array_like of shape (N, n_outputs) or (N,), optional
            The outputs, when ``X`` is an array.

        Returns
        -------
        self
            The fitted estimator.

        Raises
        ------
        DataError
            Missing columns, NaN or infinite values, too few rows, or a
            bad parameter value.
        ValueError
            ``ks`` not positive integers.
        """
        self._check_params(fraction=self.validation_fraction)
        ks = [int(k) for k in self.ks]
        if not ks or min(ks) < 1:
            raise ValueError(f"KNNRegressor: ks must be positive integers, got {self.ks!r}")
        df = self._training_frame(X, y)
        Xa = df[list(self.inputs_)].to_numpy(float)
        Y = df[list(self.outputs_)].to_numpy(float)
        self.lo_, self.span_ = Xa.min(0), np.ptp(Xa, 0) + 1e-12
        perm = np.random.default_rng(self.random_state).permutation(len(Xa))
        nv = min(len(Xa) - 1, max(1, int(len(Xa) * self.validation_fraction)))
        va, tr = perm[:nv], perm[nv:]
        tree = cKDTree((Xa[tr] - self.lo_) / self.span_)
        err = {}
        for k in ks:
            k_ = min(k, len(tr))
            _, i = tree.query((Xa[va] - self.lo_) / self.span_, k=k_)
            pred = Y[tr][i.reshape(len(va), -1)].mean(axis=1)
            err[k] = np.mean(((pred - Y[va]) / (np.ptp(Y, 0) + 1e-12)) ** 2)
        self.k_ = min(min(err, key=err.get), len(Xa))
        self.tree_ = cKDTree((Xa - self.lo_) / self.span_)
        self.Y_ = Y
        self.codes_ = {c: fgkin.PopulationCode(c, lo, lo + max(sp, 1e-9), 50)
                       for c, lo, sp in zip(self.inputs_, self.lo_, self.span_)}
        return self

    def _input_codes(self):
        # K = 50 codes spanning the training range (never used to encode): they mark the range and
        # "a code width" beyond it, as for the factor graphs
        return [self.codes_[c] for c in self.inputs_]

    def _neighbours(self, q):
        d, i = self.tree_.query((q - self.lo_) / self.span_, k=self.k_)
        return d.reshape(len(q), -1), i.reshape(len(q), -1)

    def predict(self, X: ArrayLike | pd.DataFrame, return_std: bool = False) -> np.ndarray | pd.DataFrame | tuple:
        """Mean output of the k nearest training samples.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            Queries: a DataFrame with the input columns, or an array.
        return_std : bool
            Also return the neighbours' standard deviation per output.

        Returns
        -------
        y : ndarray of shape (N, n_outputs) or DataFrame
            The same type as ``X``; NaN rows beyond the training range.
        std : same shape
            Only with ``return_std``.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("tree_")
        q, ok, frame = self._queries(X, self._input_codes(), "KNNRegressor.predict")
        _, i = self._neighbours(q[ok])
        nb = self.Y_[i].reshape(len(i), -1, len(self.outputs_))
        return self._answer(nb.mean(axis=1), ok, frame, nb.std(axis=1), return_std=return_std)

    def score_samples(self, X: ArrayLike | pd.DataFrame) -> np.ndarray:
        """Minus the log of the mean scaled distance to the k nearest training samples.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, n_inputs)
            Queries: a DataFrame with the input columns, or an array.

        Returns
        -------
        ndarray of shape (N,)
            The scores (higher: nearer to the training data).

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("tree_")
        q, ok, _ = self._queries(X, self._input_codes(), "KNNRegressor.score_samples")
        s = np.full(len(ok), -np.inf)
        if not ok.any():
            return s
        d, _ = self._neighbours(q[ok])
        s[ok] = -np.log(d.mean(axis=1) + 1e-12)
        return s
