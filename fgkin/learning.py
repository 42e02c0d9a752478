"""Maximum-likelihood factor tables from data (hard counts and population-code soft counts)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Union

import numba
import numpy as np

from ._numba import use_parallel
from ._typing import ArrayLike
from .counting import _gather_codes_serial, _soft_counts_serial, gather_codes, soft_counts
from .errors import DataError, ModelError
from .factors import Factor
from .variables import PopulationCode, Variable

if TYPE_CHECKING:
    import pandas as pd

    from .graph import FactorGraph

Data = Union["pd.DataFrame", Mapping[str, ArrayLike]]
"""Training data: a DataFrame, or a mapping of column names to arrays."""

__all__ = ["sparse_code", "count_table", "count_tables", "learn_factor", "fit_tables", "table_from_counts"]


def _column(data, name):
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover
        pd = None
    if pd is not None and isinstance(data, pd.DataFrame):
        if name not in data.columns:
            raise DataError(f"data has no column {name!r} (columns: {list(data.columns)[:10]})")
        return data[name].to_numpy()
    if isinstance(data, dict):
        if name not in data:
            raise DataError(f"data has no column {name!r}")
        return np.asarray(data[name])
    raise DataError(f"data must be a pandas DataFrame or a dict of columns, got {type(data).__name__}")


def sparse_code(var: Variable, values, column: str | None = None):
    """Active states of each sample, in sparse form.

    Population codes are encoded (soft activations); discrete variables take
    integer states (hard, one state each).

    Parameters
    ----------
    var : Variable or PopulationCode
        The variable of the column.
    values : array_like of shape (N,)
        The column: values in the code's units, or states / labels.
    column : str, optional
        Column name for error messages (default: the variable's name).

    Returns
    -------
    idx : ndarray of int64, shape (N, W)
        Active states of each row, first ``nnz[n]`` of them.
    val : ndarray of float64, shape (N, W)
        Their activations (each row sums to 1).
    nnz : ndarray of int64, shape (N,)
        Number of active states per row.

    Raises
    ------
    DataError
        Not one value per sample, a NaN, infinite or out-of-range value, or
        a state that is not an integer or label of the variable (the message
        names the column and row).
    """
    col = column or var.name
    if isinstance(var, PopulationCode):
        x = var.check_values(values, what=f"column {col!r}")
        if x.ndim != 1:
            raise DataError(f"column {col!r}: expected one value per sample, got shape {x.shape}")
        return var.encode_sparse(x)
    v = np.asarray(values)
    if v.ndim != 1:
        raise DataError(f"column {col!r}: expected one value per sample, got shape {v.shape}")
    if v.dtype.kind == "f":
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise DataError(f"column {col!r}: value at row {i} is {v[i]} (NaN or infinite)")
        if np.any(v != np.round(v)):
            i = int(np.flatnonzero(v != np.round(v))[0])
            raise DataError(f"column {col!r}: discrete variable needs integer states, row {i} is {v[i]}")
    if v.dtype.kind not in "iufb":
        try:
            v = np.array([var.state_index(s) for s in v])
        except ModelError as exc:
            raise DataError(f"column {col!r}: {exc}") from None
    v = v.astype(np.int64)
    bad = (v < 0) | (v >= var.cardinality)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"column {col!r}: state {v[i]} at row {i} is outside 0..{var.cardinality - 1}")
    return v[:, None], np.ones((v.size, 1)), np.ones(v.size, np.int64)


def _variable_list(variables, who):
    """``variables`` as a non-empty list of Variable objects, or a ModelError."""
    if isinstance(variables, Variable) or isinstance(variables, (str, bytes)) or not hasattr(variables, "__iter__"):
        raise ModelError(f"{who} needs a sequence of Variable objects, got {type(variables).__name__}")
    variables = list(variables)
    if not variables:
        raise ModelError(f"{who} needs at least one variable")
    for v in variables:
        if not isinstance(v, Variable):
            raise ModelError(f"{who} needs Variable objects, got {type(v).__name__}")
    return variables


def _drop_incomplete(data, names):
    import pandas as pd

    if isinstance(data, pd.DataFrame):
        missing = [n for n in names if n not in data.columns]
        if missing:
            raise DataError(f"data has no column {missing[0]!r} (columns: {list(data.columns)[:10]})")
        return data.dropna(subset=list(names))
    if not isinstance(data, dict):
        raise DataError(f"data must be a pandas DataFrame or a dict of columns, got {type(data).__name__}")
    cols = {n: np.asarray(_column(data, n)) for n in names}
    lengths = {len(c) if c.ndim else 1 for c in cols.values()}
    if len(lengths) > 1:
        raise DataError(f"columns {list(names)} have different lengths {sorted(lengths)}")
    keep = np.ones(lengths.pop() if lengths else 0, bool)
    for col in cols.values():
        if col.dtype.kind == "f":
            keep &= np.isfinite(col)
        elif col.dtype.kind == "O":
            keep &= np.array([not (x is None or (isinstance(x, float) and np.isnan(x))) for x in col], bool)
    return {k: (np.asarray(v)[keep] if k in cols else v) for k, v in data.items()}


def count_table(variables: Sequence[Variable], data: Data, weights: ArrayLike | None = None, *,
                columns: Sequence[str] | None = None, dropna: bool = False) -> np.ndarray:
    """Soft co-activation count table of shape (K_1, ..., K_n).

    Cell (i_1, ..., i_n) is the weighted sum over samples of the product of
    the activations of state i_k of variable k: hard counts for discrete
    columns, expected co-activations for population-coded ones. Linear in the
    number of samples, exploiting the sparsity of the codes; the samples are
    split across numba threads.

    Parameters
    ----------
    variables : sequence of Variable or PopulationCode
        The table's variables, one axis each.
    data : pandas.DataFrame or dict of array_like
        One row per sample; a column per variable, named by the variable
        (values in the code's units for population codes, states or labels
        for discrete variables).
    weights : array_like of shape (N,), optional
        Non-negative sample weights (default 1 each).
    columns : sequence of str, optional
        Column of each variable (default: the variables' names).
    dropna : bool
        Drop rows with a missing value in these columns (otherwise a missing
        value is an error).

    Returns
    -------
    ndarray of float64, shape (K_1, ..., K_n)
        The (weighted, soft) counts.

    Raises
    ------
    ModelError
        ``columns`` of another length than ``variables``, or variables that
        are not :class:`Variable` objects.
    DataError
        A missing column, a NaN, infinite or out-of-range value, a state
        that is not an integer or label of the variable (the message names
        the column and row), or bad weights.

    Examples
    --------
    >>> import fgkin
    >>> a, b = fgkin.Variable("a", 2), fgkin.Variable("b", 3)
    >>> fgkin.count_table([a, b], {"a": [0, 1, 1], "b": [2, 0, 2]})
    array([[0., 0., 1.],
           [1., 0., 1.]])
    """
    variables = _variable_list(variables, "count_table")
    columns = list(columns or [v.name for v in variables])
    if len(columns) != len(variables):
        raise ModelError(f"{len(columns)} columns given for {len(variables)} variables")
    if dropna:
        data = _drop_incomplete(data, columns)
    codes = [sparse_code(v, _column(data, c), c) for v, c in zip(variables, columns)]
    return _counts(variables, codes, weights)


def count_tables(scopes: Sequence[Sequence[Variable]], data: Data,
                 weights: ArrayLike | None = None) -> list[np.ndarray]:
    """:func:`count_table` for several scopes over the same data.

    Each variable's column is encoded once (a model whose factors share
    variables, e.g. one star factor per output over the same inputs).

    Parameters
    ----------
    scopes : sequence of sequence of Variable
        The variables of each table.
    data : pandas.DataFrame or dict of array_like
        One row per sample; a column per variable, named by the variable
        (values in the code's units for population codes, states or labels
        for discrete variables).
    weights : array_like of shape (N,), optional
        Non-negative sample weights (default 1 each).

    Returns
    -------
    list of ndarray
        One count table per scope, as :func:`count_table` gives.

    Raises
    ------
    ModelError
        ``scopes`` is not a sequence of sequences of variables.
    DataError
        A missing column, a NaN, infinite or out-of-range value, a state
        that is not an integer or label of the variable (the message names
        the column and row), or bad weights.

    Examples
    --------
    >>> import fgkin
    >>> a, b = fgkin.Variable("a", 2), fgkin.Variable("b", 3)
    >>> joint, single = fgkin.count_tables([[a, b], [b]], {"a": [0, 1, 1], "b": [2, 0, 2]})
    >>> joint.tolist(), single.tolist()
    ([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], [1.0, 0.0, 2.0])
    """
    codes = {}
    if isinstance(scopes, (str, bytes)) or not isinstance(scopes, Sequence):
        raise ModelError(f"count_tables needs a sequence of scopes, got {type(scopes).__name__}")
    scopes = [_variable_list(sc, "count_tables") for sc in scopes]
    for scope in scopes:
        for v in scope:
            if id(v) not in codes:
                codes[id(v)] = sparse_code(v, _column(data, v.name), v.name)
    return [_counts(scope, [codes[id(v)] for v in scope], weights) for scope in scopes]


def _counts(variables, codes, weights):
    """Count table of the variables from their sparse codes (see :func:`count_table`)."""
    N = codes[0][0].shape[0] if codes else 0
    for var, c in zip(variables, codes):
        if c[0].shape[0] != N:
            raise DataError(f"column {var.name!r} has {c[0].shape[0]} values, column {variables[0].name!r} {N}")
    if weights is None:
        w = np.ones(N)
    else:
        try:
            w = np.asarray(weights, dtype=float)
        except (TypeError, ValueError):
            raise DataError(f"sample weights must be {N} finite non-negative numbers") from None
        if w.shape != (N,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise DataError(f"sample weights must be {N} finite non-negative numbers")
    # visit samples sorted by their first active states, so that consecutive
    # samples update nearby cells of the table (a large table is memory-bound)
    order = np.lexsort(tuple(c[0][:, 0] for c in codes[::-1])) if N > 1 else np.arange(N)
    w = w[order]
    W = max(c[0].shape[1] for c in codes)
    V = len(codes)
    idx = np.empty((V, N, W), np.int64)
    val = np.empty((V, N, W))
    nnz = np.empty((V, N), np.int64)
    parallel = use_parallel(V * N * W)      # small problems on one thread: no thread pool to wait for
    for k, (i, a, n) in enumerate(codes):
        (gather_codes if parallel else _gather_codes_serial)(order, np.ascontiguousarray(i), np.ascontiguousarray(a),
                                                            n, idx[k], val[k], nnz[k])
    shape = tuple(v.cardinality for v in variables)
    strides = np.cumprod((shape + (1,))[::-1])[::-1][1:].astype(np.int64)
    size = int(np.prod(shape))
    if not parallel:
        return _soft_counts_serial(idx, val, nnz, strides, w, size).reshape(shape)
    chunks = max(1, min(numba.get_num_threads(), N // 1000 + 1))
    return soft_counts(idx, val, nnz, strides, w, size, chunks).reshape(shape)


def table_from_counts(counts: ArrayLike, *, child_axes: Sequence[int] | None = None,
                      pseudo_count: float = 0.0) -> np.ndarray:
    """Turn counts into a table.

    A joint distribution, or P(child | parents) normalised over
    ``child_axes`` for every parent configuration. Empty parent
    configurations become uniform.

    Parameters
    ----------
    counts : array_like
        Non-negative counts of any shape, e.g. from :func:`count_table`.
    child_axes : sequence of int, optional
        Axes of the child variable(s); None for a joint distribution.
    pseudo_count : float
        Dirichlet pseudo-count added to every cell (>= 0).

    Returns
    -------
    ndarray of float64
        Of the counts' shape: summing to 1 overall (joint), or over the
        child axes for every configuration of the others.

    Examples
    --------
    >>> import fgkin
    >>> fgkin.table_from_counts([[3.0, 1.0], [0.0, 0.0]], child_axes=[1])
    array([[0.75, 0.25],
           [0.5 , 0.5 ]])

    Raises
    ------
    DataError
        Counts that are negative or not finite, a negative or NaN
        ``pseudo_count``, child axes out of range, or all-zero counts for a joint table.
    """
    try:
        pc = float(pseudo_count)
        c = np.asarray(counts, dtype=float)
    except (TypeError, ValueError):
        raise DataError("counts and pseudo_count must be numbers") from None
    if (isinstance(pseudo_count, (bool, str, bytes)) or not np.isfinite(pc) or pc < 0):
        raise DataError(f"pseudo_count must be a finite non-negative number, got {pseudo_count!r}")
    if not np.all(np.isfinite(c)) or np.any(c < 0):
        raise DataError("counts must be finite and non-negative")
    c = c + pc
    if child_axes is None:
        s = c.sum()
        if s <= 0:
            raise DataError("no data: every count is zero (add a pseudo-count)")
        return c / s
    if not isinstance(child_axes, (list, tuple, np.ndarray, range)):
        raise DataError(f"child_axes must be a sequence of axes, got {child_axes!r:.60}")
    axes = tuple(child_axes)
    if not axes or any(isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < c.ndim
                       for a in axes) or len(set(axes)) != len(axes):
        raise DataError(f"child_axes must be distinct axes in 0..{c.ndim - 1}, got {list(axes)}")
    s = c.sum(axis=axes, keepdims=True)
    n_child = int(np.prod([c.shape[a] for a in axes]))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(s > 0, c / np.where(s > 0, s, 1.0), 1.0 / n_child)


def learn_factor(variables: Sequence[Variable], data: Data, *, child: str | Sequence[str] | None = None,
                 pseudo_count: float = 0.0, weights: ArrayLike | None = None, dropna: bool = False,
                 name: str | None = None) -> Factor:
    """Maximum-likelihood factor from data.

    Parameters
    ----------
    variables : sequence of Variable / PopulationCode
        The factor's variables; their names are the data's column names.
    data : pandas.DataFrame or dict of arrays
        One row per sample.
    child : str or sequence of str, optional
        Learn P(child | other variables) instead of a joint potential.
    pseudo_count : float
        Dirichlet pseudo-count added to every cell.
    weights : array_like of shape (N,), optional
        Sample weights.
    dropna : bool
        Drop rows with a missing value in the factor's columns (otherwise a
        missing value is an error naming the column and row).
    name : str, optional
        Name of the factor.

    Returns
    -------
    Factor
        Over ``variables``: a joint table summing to 1, or with ``child``
        a conditional table summing to 1 over the child's axes.

    Raises
    ------
    ModelError
        A ``child`` that is not one of the variables.
    DataError
        A missing column, a NaN, infinite or out-of-range value, a state
        that is not an integer or label of the variable (the message names
        the column and row), or bad weights.

    Examples
    --------
    >>> import fgkin
    >>> a, b = fgkin.Variable("a", 2), fgkin.Variable("b", 2)
    >>> fgkin.learn_factor([a, b], {"a": [0, 0, 1, 1], "b": [0, 1, 1, 1]}, child="b").values   # P(b | a)
    array([[0.5, 0.5],
           [0. , 1. ]])
    """
    variables = _variable_list(variables, "learn_factor")
    counts = count_table(variables, data, weights, dropna=dropna)
    names = [v.name for v in variables]
    axes = None
    if child is not None:
        if isinstance(child, str):
            kids = [child]
        elif isinstance(child, (list, tuple)) and all(isinstance(k, str) for k in child):
            kids = list(child)
        else:
            raise ModelError(f"child must be a variable name or a list of names, got {child!r:.60}")
        if not kids:
            raise ModelError("child: give at least one variable name (or None for a joint potential)")
        for k in kids:
            if k not in names:
                raise ModelError(f"child {k!r} is not one of the factor's variables {names}")
        axes = [names.index(k) for k in kids]
    return Factor(names, table_from_counts(counts, child_axes=axes, pseudo_count=pseudo_count), name=name)


def fit_tables(graph: FactorGraph, data: Data, *, children: dict | None = None, pseudo_count: float = 0.0,
               weights: ArrayLike | None = None, dropna: bool = False) -> FactorGraph:
    """A copy of a graph with every factor table learned from data by MLE.

    Parameters
    ----------
    graph : FactorGraph
        The structure; its tables are not used.
    data : pandas.DataFrame or dict of array_like
        One row per sample; a column per variable, named by the variable
        (values in the code's units for population codes, states or labels
        for discrete variables).
    children : dict, optional
        Factor (by index or name) -> its child variable(s), making it a
        conditional table; other factors become joint potentials.
    pseudo_count : float
        Dirichlet pseudo-count added to every cell.
    weights : array_like of shape (N,), optional
        Non-negative sample weights (default 1 each).
    dropna : bool
        Drop, per factor, rows with a missing value in its columns.

    Returns
    -------
    FactorGraph
        The learned copy; ``graph`` is unchanged.

    Raises
    ------
    ModelError
        A child that is not a variable of its factor.
    DataError
        A missing column, a NaN, infinite or out-of-range value, a state
        that is not an integer or label of the variable (the message names
        the column and row), or bad weights.

    Examples
    --------
    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("rain", 2); _ = g.add_variable("wet", 2)
    >>> _ = g.add_factor(["rain"], [1.0, 1.0]); _ = g.add_factor(["rain", "wet"], [[1.0, 1.0], [1.0, 1.0]])
    >>> data = {"rain": [0, 0, 0, 1], "wet": [0, 0, 1, 1]}
    >>> learned = fgkin.fit_tables(g, data, children={0: "rain", 1: "wet"})
    >>> learned.factors[0].values.tolist()
    [0.75, 0.25]
    >>> learned.factors[1].values.round(3).tolist()
    [[0.667, 0.333], [0.0, 1.0]]
    """
    children = children or {}
    out = graph.copy()
    for i, f in enumerate(graph.factors):
        child = children.get(i, children.get(f.name))
        fac = learn_factor([graph.variables[v] for v in f.variables], data, child=child,
                           pseudo_count=pseudo_count, weights=weights, dropna=dropna, name=f.name)
        out.set_factor_values(i, fac.values)
    return out
