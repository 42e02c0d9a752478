"""What every fgkin_robots estimator shares: the scikit-learn contract, training
data checks, per-row handling of queries outside the learned range, and the
posterior summaries (standard deviation, reachability score)."""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import NotFittedError as _SkNotFitted
from sklearn.utils import check_array

import fgkin
from fgkin import DataError, TableSizeError
from fgkin.persist import SaveLoadMixin
from fgkin.variables import DECODERS

from ._data import as_array

__all__ = ["KinematicsEstimator", "OutOfRangeWarning", "NotFittedError", "posterior_std", "MAX_TABLE_CELLS"]

MAX_TABLE_CELLS = 1 << 26   # a learned table above this many cells is refused (TableSizeError)


class NotFittedError(fgkin.NotFittedError, _SkNotFitted):
    """predict before fit: both fgkin's and scikit-learn's NotFittedError."""


class OutOfRangeWarning(UserWarning):
    """Some queries lie beyond the learned range by more than a code width: their rows are NaN.

    Examples
    --------
    >>> import warnings, numpy as np
    >>> from fgkin_robots import OutOfRangeWarning, StarModel
    >>> X = np.random.default_rng(0).uniform(0.0, 1.0, (2000, 1))
    >>> model = StarModel(n_states=15).fit(X, np.sin(3 * X[:, 0]))
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     y = model.predict([[0.5], [5.0]])                    # 5.0 is far beyond the data's [0, 1]
    >>> np.isnan(y).tolist(), caught[0].category is OutOfRangeWarning
    ([False, True], True)
    """


def posterior_std(code, beliefs):
    """Standard deviation (in the code's units) of the distribution ``beliefs`` (N, K) over the centres."""
    p = np.asarray(beliefs, dtype=float)
    p = p / p.sum(axis=1, keepdims=True)
    mean = p @ code.centres
    var = p @ code.centres**2 - mean**2
    return np.sqrt(np.maximum(var, 0.0))


def reach_score(log_z, std, codes):
    """``log Z - mean_j log(std_j / range_j)`` per query: the evidence mass, and a bonus for a narrow posterior."""
    span = np.array([c.high - c.low for c in codes])
    rel = np.maximum(np.asarray(std, dtype=float) / span, 1e-12)
    return np.asarray(log_z, dtype=float) - np.mean(np.log(rel), axis=1)


def query_mask(codes, a):
    """Per row of the queries ``a`` (N, D) for the input ``codes`` (D,): the values
    clipped into each code's range, and a mask of the rows within one tuning
    width (at that end of the range, at least one spacing of the centres) of
    every range: the rows a model answers."""
    a = np.array(a, dtype=float)
    ok = np.all(np.isfinite(a), axis=1)
    for d, c in enumerate(codes):
        v = a[:, d]
        gap = np.diff(c.centres)
        lo_tol, hi_tol = max(c.widths[0], gap[0]), max(c.widths[-1], gap[-1])   # a code width, at least a spacing
        with np.errstate(invalid="ignore"):
            near = (v >= c.low - lo_tol) & (v <= c.high + hi_tol)
        ok &= near
        a[:, d] = np.clip(np.where(np.isfinite(v), v, c.low), c.low, c.high)
    return a, ok


class KinematicsEstimator(SaveLoadMixin, RegressorMixin, BaseEstimator):
    """Base of the fgkin_robots estimators (scikit-learn regressors).

    Subclasses list their parameters as keywords of ``__init__`` (stored
    unchanged), learn in :meth:`fit` (attributes ending in ``_``) and answer
    in ``predict`` without storing anything. ``fit(X, y)`` takes arrays (or
    DataFrames) of inputs and outputs; ``fit(df)`` a babbling DataFrame with
    the model's named columns.
    """

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags

    # -- names of the inputs and outputs ----------------------------------------------------------
    def _io(self):
        """(inputs, outputs) column names, or None where they come from the data."""
        return getattr(self, "inputs", None), getattr(self, "outputs", None)

    def _training_frame(self, X, y):
        """The training data as a DataFrame with the input and output columns; sets
        ``inputs_``, ``outputs_``, ``n_features_in_`` and ``single_output_``."""
        import pandas as pd

        name = type(self).__name__
        ins, outs = self._io()
        ins = None if ins is None else tuple(ins)
        outs = None if outs is None else tuple(outs)
        single = False
        if not isinstance(X, pd.DataFrame):
            X = check_array(X, dtype=np.float64, ensure_min_samples=2)
        if y is None:
            if not isinstance(X, pd.DataFrame):
                raise ValueError(f"{name} requires y to be passed, but the target y is None "
                                 f"(or pass a babbling DataFrame with the columns {ins} and {outs})")
            if ins is None or outs is None:
                raise DataError(f"{name}.fit(df) needs inputs and outputs set; or call fit(X, y)")
            Xa, _ = as_array(X, ins, f"{name}.fit")
            Ya, _ = as_array(X, outs, f"{name}.fit")
        else:
            if ins is None:
                ins = (tuple(str(c) for c in X.columns) if isinstance(X, pd.DataFrame)
                       else tuple(f"x{j}" for j in range(np.atleast_2d(np.asarray(X)).shape[1])))
            Xa, _ = as_array(X, ins, f"{name}.fit")
            ya = (y.to_numpy(dtype=float) if isinstance(y, (pd.DataFrame, pd.Series))
                  else check_array(y, dtype=np.float64, ensure_2d=False, ensure_min_samples=2))
            single = ya.ndim == 1
            ya = ya.reshape(len(ya), -1) if ya.ndim else ya
            if outs is None:
                outs = (tuple(str(c) for c in y.columns) if isinstance(y, pd.DataFrame)
                        else ("y",) if single else tuple(f"y{j}" for j in range(ya.shape[1])))
            Ya, _ = as_array(ya, outs, f"{name}.fit (outputs)")
            if len(Ya) != len(Xa):
                raise DataError(f"{name}.fit: {len(Xa)} input rows but {len(Ya)} output rows")
        if len(Xa) < 2:
            raise DataError(f"{name}.fit: need at least 2 samples, got {len(Xa)}")
        if set(ins) & set(outs):
            raise DataError(f"{name}.fit: columns {sorted(set(ins) & set(outs))} are both inputs and outputs")
        self.inputs_, self.outputs_, self.single_output_ = ins, outs, single
        self.n_features_in_ = len(ins)
        return pd.DataFrame(np.hstack([Xa, Ya]), columns=list(ins + outs))

    def _check_params(self, *, n_states=None, decode=None, widths=(), fraction=None):
        name = type(self).__name__
        if n_states is not None and (int(n_states) != n_states or n_states < 2):
            raise ValueError(f"{name}: n_states must be an integer >= 2, got {n_states!r}")
        if decode is not None and decode not in DECODERS:
            raise ValueError(f"{name}: decode must be one of {DECODERS}, got {decode!r}")
        for w in widths:
            if w is not None and not np.all(np.asarray(w, dtype=float) > 0):
                raise ValueError(f"{name}: tuning widths must be positive, got {w!r}")
        if fraction is not None and not 0 < fraction < 1:
            raise ValueError(f"{name}: validation_fraction must be in (0, 1), got {fraction!r}")

    @staticmethod
    def _check_cells(name, shapes):
        for s in shapes:
            if int(np.prod(s, dtype=np.float64)) > MAX_TABLE_CELLS:
                raise TableSizeError(f"{name}: a table of shape {tuple(s)} has more than {MAX_TABLE_CELLS} cells; "
                                     f"use fewer n_states or fewer inputs")

    def _fitted(self, attr):
        if not hasattr(self, attr) or not hasattr(self, "n_features_in_"):
            raise NotFittedError(f"{type(self).__name__}: call fit before predict")

    # -- queries ------------------------------------------------------------------------------------
    def _queries(self, X, codes, what, *, raw=False):
        """(clipped queries, answerable-row mask, whether X was a DataFrame) for input ``codes``, with
        ``raw`` also the queries as given (not clipped).

        Rows within a code width of the learned range are answered (clipped into
        it); rows beyond, or with NaN, are flagged: a warning (or, with
        ``strict=True``, a DataError naming the first such row)."""
        import pandas as pd

        if not isinstance(X, pd.DataFrame):
            X = check_array(X, dtype=np.float64)
            if X.shape[1] != self.n_features_in_:
                raise DataError(f"X has {X.shape[1]} features, but {type(self).__name__} is expecting "
                                f"{self.n_features_in_} features as input")
        a, frame = as_array(X, [c.name for c in codes], what)
        q, ok = query_mask(codes, a)
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            msg = (f"{what}: {int((~ok).sum())} of {len(a)} queries lie outside the learned range by more than "
                   f"a code width, first row {i}: {tuple(np.round(a[i], 6))}; ranges "
                   + ", ".join(f"{c.name} [{c.low:.6g}, {c.high:.6g}]" for c in codes))
            if getattr(self, "strict", False):
                raise DataError(msg)
            warnings.warn(msg + "; their answers are NaN (see outside_range)", OutOfRangeWarning, stacklevel=3)
        return (q, ok, frame, a) if raw else (q, ok, frame)

    def _answer(self, out, ok, frame, std=None, info=None, return_std=False):
        """Assemble predict's return value: NaN in flagged rows, the same type as the query."""
        from ._data import to_output

        n_out = len(self.outputs_)
        full = np.full((len(ok), n_out), np.nan)
        full[ok] = np.reshape(out, (int(ok.sum()), n_out))
        outs = self.outputs_
        res = full[:, 0] if self.single_output_ else to_output(full, outs, frame)   # 1-D y: 1-D answers
        parts = [res]
        if return_std:
            s = np.full(full.shape, np.nan)
            if std is not None:
                s[ok] = np.reshape(std, (int(ok.sum()), n_out))
            parts.append(s[:, 0] if self.single_output_ else to_output(s, outs, frame))
        if info is not None:
            parts.append(info)
        return parts[0] if len(parts) == 1 else tuple(parts)

    def _none_answered(self):
        """What :meth:`_bp` returns for an empty batch: (out, std, log Z, info)."""
        n = len(self.outputs_)
        return np.zeros((0, n)), np.zeros((0, n)), np.zeros(0), {}

    # -- the factor-graph models' answers ------------------------------------------------------------
    # A factor-graph estimator names its fitted attribute (``_FITTED``) and implements ``_bp(q)``: for
    # clipped queries q (M, n_in), (decoded outputs (M, n_out), posterior std (M, n_out), log Z (M,), a dict
    # of per-row arrays (M,) for predict's info), and ``_output_codes()``, the codes reach_score scales by.
    _FITTED = None

    def _score(self, X):
        """score_samples: ``reach_score`` of the BP answer per query, -inf for the flagged rows."""
        self._fitted(self._FITTED)
        q, ok, _ = self._queries(X, self._input_codes(), f"{type(self).__name__}.score_samples")
        s = np.full(len(ok), -np.inf)
        if not ok.any():
            return s
        _, std, log_z, _ = self._bp(q[ok])
        s[ok] = reach_score(log_z, std, self._output_codes())
        return s


    def outside_range(self, X):
        """Boolean mask of the queries a model flags (NaN answers): beyond the learned range
        by more than a code width."""
        self._fitted("n_features_in_")
        codes = self._input_codes()
        a, _ = as_array(X, [c.name for c in codes], f"{type(self).__name__}.outside_range", finite=False)
        return ~query_mask(codes, a)[1]


def spread_rows(v, ok):
    """Per-row values ``v`` of the answered rows spread to all ``len(ok)`` rows (NaN, or 0 for
    non-float arrays, in the flagged ones); None stays None."""
    if v is None:
        return None
    v = np.asarray(v)
    full = np.full(len(ok), np.nan) if v.dtype.kind == "f" else np.zeros(len(ok), dtype=v.dtype)
    full[ok] = v
    return full


def answer_info(ok, extra):
    """predict's ``info`` dict: ``outside`` (the flagged rows) and every per-row array (or None) of ``extra``
    spread to all rows."""
    return {"outside": ~ok, **{k: spread_rows(v, ok) for k, v in extra.items()}}
