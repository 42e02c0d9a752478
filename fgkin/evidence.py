"""Turning user evidence into the engine's likelihood matrix.

What a value means never depends on its dtype:

- an ``int`` (or numpy integer) or a ``str`` label is one hard state;
- :class:`States` is a batch of hard states, one per query;
- :class:`Likelihood` is soft evidence, one vector of length K for every
  query or a (B, K) array, one row per query; a plain *float* array is
  shorthand for it;
- a pandas DataFrame is always one query per row (see :func:`evidence_matrix`).

Forms that could mean either (a plain list or array of integers or labels, a
float scalar) are refused with an :class:`EvidenceError` that says what to
write instead.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ._typing import ArrayLike
from .errors import EvidenceError, ModelError
from .variables import PopulationCode

__all__ = ["evidence_matrix", "States", "Likelihood", "resolve_name"]


UNOBSERVED = -1
"""The state marking "not observed in this query" in a :class:`States` batch."""


class States:
    """A batch of hard evidence: one state per query.

    Parameters
    ----------
    states : sequence of int, str or None, length B
        State indices (0..K-1) or state labels, one per query; ``-1``
        (:data:`UNOBSERVED`) or None where that query does not observe the
        variable, so one batch can observe different variables. The answer is
        batched: every result array gets a leading axis of length B.

    Examples
    --------
    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2, ["no", "yes"]), g.add_variable("b", 2)
    >>> _ = g.add_factor(["a", "b"], [[1.0, 3.0], [1.0, 1.0]])
    >>> res = fgkin.infer(g, {"a": fgkin.States([0, "yes", 0])})   # three queries
    >>> res.marginals["b"].shape
    (3, 2)
    >>> res.marginals["b"][0].round(2)
    array([0.25, 0.75])
    """

    __slots__ = ("states",)

    def __init__(self, states: Sequence[int | str | None] | ArrayLike):
        if isinstance(states, (str, bytes)) or np.ndim(states) != 1:
            raise EvidenceError(f"States needs a one-dimensional sequence of states, got {states!r}")
        self.states = list(states) if not isinstance(states, np.ndarray) else states

    def __len__(self):
        return len(self.states)

    def __repr__(self):
        return f"States({list(self.states)!r})"


class Likelihood:
    """Soft evidence on one variable: a likelihood over its K states.

    Parameters
    ----------
    values : array_like of shape (K,) or (B, K)
        Non-negative, finite, not all zero (per row). A vector applies to
        every query; a (B, K) array is a batch, row b for query b.

    Examples
    --------
    Soft evidence that the grass looks wet (four times likelier if it is):

    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("rain", 2); _ = g.add_variable("wet", 2)
    >>> _ = g.add_factor(["rain", "wet"], [[0.4, 0.1], [0.1, 0.4]])
    >>> res = fgkin.infer(g, evidence={"wet": fgkin.Likelihood([1.0, 4.0])})
    >>> res.marginals["rain"].round(3).tolist()
    [0.32, 0.68]
    >>> fgkin.Likelihood([[1.0, 4.0], [1.0, 1.0]])          # a batch of two queries
    Likelihood(shape=(2, 2))
    """

    __slots__ = ("values",)

    def __init__(self, values: ArrayLike):
        a = np.asarray(values)
        if a.dtype.kind not in "iuf" or a.ndim not in (1, 2):
            raise EvidenceError(
                f"Likelihood needs a numeric array of shape (K,) or (B, K), got dtype {a.dtype}, shape {a.shape}")
        self.values = a.astype(np.float64)

    def __repr__(self):
        return f"Likelihood(shape={self.values.shape})"


def resolve_name(graph, key):
    """The graph's name of a variable given by name or by integer label.

    Parameters
    ----------
    graph : FactorGraph
        The model.
    key : str or int
        An exact name, or an integer whose decimal string names a variable
        (graphs read from .fg/.uai files, whose variables are named "0",
        "1", ...).

    Returns
    -------
    str or None
        The variable's name, or None if there is no such variable.
    """
    if isinstance(key, str):
        return key if key in graph.variables else None
    if isinstance(key, (numbers.Integral, np.integer)) and not isinstance(key, (bool, np.bool_)):
        name = str(int(key))
        return name if name in graph.variables else None
    return None


def _lookup(graph, key, what="evidence"):
    name = resolve_name(graph, key)
    if name is None:
        raise EvidenceError(f"{what} for unknown variable {key!r}")
    return name


def _show(val):
    """repr of a value, numpy scalars shown as the Python number they hold."""
    return repr(val.item() if isinstance(val, np.generic) else val)


def _state_index(var, val, where=""):
    """Index of one hard state given as an integer or a label: :meth:`Variable.state_index`, after refusing
    what evidence never reads as a state (bools, floats: see the module docstring), its ModelError
    turned into an EvidenceError that says where the value came from."""
    K = var.cardinality
    if isinstance(val, (bool, np.bool_)):
        raise EvidenceError(f"evidence for variable {var.name!r}{where}: {_show(val)} is a bool, not a state; "
                            f"give an index 0..{K - 1}")
    if not isinstance(val, (str, numbers.Integral, np.integer)):
        raise EvidenceError(f"evidence for variable {var.name!r}{where}: {_show(val)} is not a state "
                            f"(an int 0..{K - 1} or a label)")
    try:
        return var.state_index(str(val) if isinstance(val, str) else val)
    except ModelError as exc:
        raise EvidenceError(f"evidence{where} for {exc}") from None   # "evidence for variable 'a': ..."


def _is_unobserved(s):
    if s is None:
        return True
    integral = isinstance(s, (numbers.Integral, np.integer)) and not isinstance(s, (bool, np.bool_))
    return integral and int(s) == UNOBSERVED


def _one_hot(K, states):
    rows = np.zeros((len(states), K))
    rows[np.arange(len(states)), np.asarray(states, dtype=np.int64)] = 1.0
    return rows


def _check_likelihood(var, rows):
    name, K = var.name, var.cardinality
    if rows.shape[0] == 0:
        raise EvidenceError(f"soft evidence for variable {name!r} is an empty batch (0 rows)")
    if rows.shape[1] != K:
        raise EvidenceError(f"soft evidence for variable {name!r} has length {rows.shape[1]}, expected {K}")
    if not np.all(np.isfinite(rows)) or np.any(rows < 0):
        raise EvidenceError(f"soft evidence for variable {name!r} must be finite and non-negative")
    zero = rows.sum(axis=1) <= 0
    if zero.any():
        raise EvidenceError(f"soft evidence for variable {name!r} is all zero (row {int(np.flatnonzero(zero)[0])})")
    return rows


def _value_rows(var, val):
    """(rows (B or 1, K), batched) for one value of a dict of evidence."""
    name, K = var.name, var.cardinality
    if isinstance(val, Likelihood):
        a = val.values
        return _check_likelihood(var, np.atleast_2d(a)), a.ndim == 2
    if isinstance(val, States):
        if len(val) == 0:
            raise EvidenceError(f"evidence for variable {name!r} is an empty batch (States([]))")
        unobserved = [_is_unobserved(s) for s in val.states]
        idx = [0 if u else _state_index(var, s, f" (query {b})")
               for b, (s, u) in enumerate(zip(val.states, unobserved))]
        rows = _one_hot(K, idx)
        rows[np.asarray(unobserved, dtype=bool)] = 1.0   # a row of ones: this query does not observe the variable
        return rows, True
    if type(val) is int and 0 <= val < K:   # the commonest value, one hard state: no numpy fancy indexing
        row = np.zeros((1, K))
        row[0, val] = 1.0
        return row, False
    if isinstance(val, (str, np.str_, numbers.Integral, np.integer)) or isinstance(val, (bool, np.bool_)):
        return _one_hot(K, [_state_index(var, val)]), False
    if isinstance(val, (numbers.Real, np.floating)):
        hint = (f"; for a value of population code {name!r} write fgkin.Likelihood({name}.encode([value])[0]) "
                f"or pass a DataFrame, whose population-code columns are encoded"
                if isinstance(var, PopulationCode) else f"; write int(...) for a state 0..{K - 1}")
        raise EvidenceError(f"evidence for variable {name!r}: a float ({_show(val)}) is not a state{hint}")
    if val is None:
        raise EvidenceError(f"evidence for variable {name!r} is None; leave the variable out for no evidence")
    try:
        a = np.asarray(val)
    except Exception:  # noqa: BLE001 - ragged input: report it as evidence
        a = np.asarray(val, dtype=object)
    if a.dtype.kind == "f" and a.ndim in (1, 2):
        rows = np.atleast_2d(a).astype(np.float64)
        return _check_likelihood(var, rows), a.ndim == 2
    if a.dtype.kind in "iub" and a.ndim in (1, 2) or a.dtype.kind in "OUS" and a.ndim == 1:
        raise EvidenceError(
            f"evidence for variable {name!r}: a plain list or array of integers or labels is ambiguous; "
            f"write fgkin.States([...]) for a batch of hard states (one per query) or "
            f"fgkin.Likelihood([...]) for a likelihood vector of length {K}")
    raise EvidenceError(
        f"evidence for variable {name!r}: expected a state (int or label), fgkin.States([...]), "
        f"fgkin.Likelihood of shape ({K},) or (B, {K}), or a float array of those shapes; "
        f"got {type(val).__name__} of dtype {a.dtype} and shape {a.shape}")


def _frame_rows(var, col, values):
    """(B, K) likelihood rows of one DataFrame column: one query per row, NaN/None = no evidence."""
    K = var.cardinality
    B = values.shape[0]
    rows = np.ones((B, K))
    if isinstance(var, PopulationCode):
        try:
            x = values.astype(float)
        except (TypeError, ValueError):
            raise EvidenceError(f"evidence column {col!r}: population code {var.name!r} needs numbers") from None
        obs = ~np.isnan(x)
        if obs.any():
            rows[obs] = var.encode(x[obs])
        return rows
    for b in range(B):
        v = values[b]
        if v is None or isinstance(v, (float, np.floating)) and np.isnan(v):
            continue
        if isinstance(v, (float, np.floating)):
            if v != np.round(v):
                raise EvidenceError(f"evidence column {col!r}, row {b}: {_show(v)} is not a state 0..{K - 1}")
            v = int(v)
        rows[b] = 0.0
        rows[b, _state_index(var, v, f" (row {b})")] = 1.0
    return rows


def _is_frame(evidence):
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover
        return False
    return isinstance(evidence, pd.DataFrame)


def _evidence_items(graph, evidence):
    """The evidence, checked, as [(variable name, likelihood rows (B or 1, K))] and the batch size
    (None when no value is a batch); see :func:`evidence_matrix`."""
    items = []
    seen = set()
    B = None
    if evidence is None:
        evidence = {}
    if type(evidence) is not dict and _is_frame(evidence):   # (a dict, the common case, needs no pandas check)
        if len(evidence) == 0:
            raise EvidenceError("evidence DataFrame has no rows (an empty batch of queries)")
        B = len(evidence)
        for col in evidence.columns:
            name = resolve_name(graph, col)
            if name is None:
                raise EvidenceError(f"evidence column {col!r} is not a variable of the graph")
            if name in seen:
                raise EvidenceError(f"evidence column {col!r}: variable {name!r} has two columns")
            seen.add(name)
            var = graph.variables[name]
            items.append((name, _frame_rows(var, col, evidence[col].to_numpy())))
    elif hasattr(evidence, "items"):
        ints = []   # (item slot, integer states, the States) of States batches of integers: one-hot rows built together
        for key, val in evidence.items():
            name = _lookup(graph, key)
            if name in seen:
                raise EvidenceError(f"evidence for variable {name!r} is given twice (as {key!r} and another key)")
            seen.add(name)
            var = graph.variables[name]
            a = _int_states(val) if isinstance(val, States) else None
            if a is not None:
                B = _batch_size(name, a.shape[0], B)
                ints.append((len(items), a, val))
                items.append((name, None))
                continue
            rows, batched = _value_rows(var, val)
            if batched:
                B = _batch_size(name, rows.shape[0], B)
            items.append((name, rows))
        if ints:
            _fill_int_states(graph, items, ints)
    else:
        raise EvidenceError(f"evidence must be a dict or a DataFrame, got {type(evidence).__name__}")
    return items, B


def _batch_size(name, n, B):
    """The batch size after a batched value of ``n`` queries for variable ``name`` (B: so far, or None)."""
    if B is not None and n != B:
        raise EvidenceError(f"evidence for variable {name!r} has batch size {n}, others have {B}")
    return n


def _int_states(val):
    """The states of a :class:`States` batch as an integer array when they are all integers (an integer
    array or a list of ints; the common batch); None for anything else (labels, None, bools, empty
    batches), which :func:`_value_rows` reads one by one. Ranges are checked by :func:`_fill_int_states`."""
    a = val.states
    if isinstance(a, np.ndarray):
        return a if a.dtype.kind in "iu" and a.shape[0] else None
    if not a or not all(type(s) is int for s in a):
        return None
    try:
        return np.array(a, dtype=np.int64)
    except OverflowError:
        return None


def _fill_int_states(graph, items, ints):
    """One-hot rows (ones where unobserved) of every integer States batch at once, into their item slots.

    A batch with a state out of range is read again by :func:`_value_rows`, which names the variable and
    the query."""
    Ks = np.array([graph.variables[items[slot][0]].cardinality for slot, _, _ in ints], dtype=np.int64)
    try:
        S = np.stack([a for _, a, _ in ints]).astype(np.int64, casting="safe")       # (n, B)
    except TypeError:   # uint64 states: compare as they are
        S = None
    if S is None or ((S >= Ks[:, None]) | ((S < 0) & (S != UNOBSERVED))).any():
        for slot, _, val in ints:   # raises for the first bad batch
            items[slot] = (items[slot][0], _value_rows(graph.variables[items[slot][0]], val)[0])
        return
    start = np.concatenate(([0], np.cumsum(Ks)))
    unobs = S == UNOBSERVED
    block = np.repeat(unobs, Ks, axis=0).T.astype(np.float64)    # (B, sum K): ones in unobserved blocks
    v, b = np.nonzero(~unobs)
    block[b, start[v] + S[v, b]] = 1.0
    for j, (slot, _, _) in enumerate(ints):
        items[slot] = (items[slot][0], block[:, start[j]:start[j + 1]])


def evidence_matrix(graph, compiled, evidence):
    """Likelihood matrix of shape (B, n_states) and whether the query is batched.

    Parameters
    ----------
    graph : FactorGraph
    compiled : CompiledGraph
        ``graph.compile()``.
    evidence : dict, pandas.DataFrame or None
        A dict maps variable names (or, for graphs whose variables are named
        by integers, those integers) to: an int or a state label (hard
        evidence); :class:`States` (a batch of B hard states); :class:`Likelihood`
        or a float array of shape (K,) (soft evidence for every query) or
        (B, K) (a batch). A DataFrame is always one query per row (B rows):
        a discrete column holds states (integers, integral floats or labels),
        a population-code column holds values, which are encoded into soft
        evidence; NaN or None means no evidence in that row.

    Returns
    -------
    ev : ndarray of shape (B, n_states)
        Per query, each variable's likelihood in its columns (ones where unobserved).
    batched : bool
        True when some value is a batch (or the evidence is a DataFrame).

    Raises
    ------
    EvidenceError
        Unknown variables, states out of range, unknown labels, ambiguous
        forms, empty batches, batches of different sizes, invalid likelihoods.
    """
    items, B = _evidence_items(graph, evidence)
    return _dense(compiled, items, B), B is not None


def _dense(compiled, items, B):
    ev = np.ones((1 if B is None else B, compiled.n_states))
    index = compiled.var_index
    for name, rows in items:
        vi = index[name]
        ev[:, compiled.var_off[vi]:compiled.var_off[vi + 1]] = rows
    return ev


class SparseEvidence(NamedTuple):
    """One query's evidence without a dense likelihood row over all states.

    The kernels read each variable's likelihood at an offset: the observed
    variables' rows follow a block of ones that every unobserved variable
    shares, so a query that observes a few variables of a long chain costs
    those variables, not a row of ``n_states`` ones. Built by :meth:`build`.

    Attributes
    ----------
    values : ndarray of float64
        A block of ones at offset 0 (as long as the largest cardinality),
        then each observed variable's likelihood.
    at : ndarray of int64, shape (V,)
        Offset of each variable's likelihood in ``values`` (0, the ones,
        when unobserved; the kernels skip products with them).
    observed : tuple of int
        Indices of the observed variables.
    """

    values: np.ndarray
    at: np.ndarray
    observed: tuple

    @classmethod
    def build(cls, compiled, items):
        """From :func:`_evidence_items`' rows of one query (no batch).

        Parameters
        ----------
        compiled : CompiledGraph
            The compiled graph.
        items : list of (str, ndarray of shape (1, K))
            Each observed variable's name and likelihood.

        Returns
        -------
        SparseEvidence
        """
        if "max_card" not in compiled.cache:
            compiled.cache["max_card"] = int(compiled.var_card.max()) if compiled.n_vars else 1
        off = compiled.cache["max_card"]
        at = np.zeros(len(compiled.var_names), np.int64)
        if not items:
            return cls(np.ones(off), at, ())
        if len(items) == 1:   # the commonest query: one observed variable
            name, rows = items[0]
            vi = compiled.var_index[name]
            at[vi] = off
            values = np.empty(off + rows.shape[1])   # (np.ones is a Python function: slower than this)
            values[:off] = 1.0
            values[off:] = rows[0]
            return cls(values, at, (vi,))
        parts = [np.ones(off)]
        observed = []
        index = compiled.var_index
        for name, rows in items:
            vi = index[name]
            at[vi] = off
            observed.append(vi)
            parts.append(rows[0])
            off += rows.shape[1]
        return cls(np.concatenate(parts), at, tuple(observed))

    def dense(self, compiled):
        """The likelihood matrix of shape (1, n_states) (:func:`evidence_matrix`'s form).

        Parameters
        ----------
        compiled : CompiledGraph
            The compiled graph it was built for.

        Returns
        -------
        ndarray of shape (1, n_states)
        """
        ev = np.ones((1, compiled.n_states))
        for vi in self.observed:
            lo, hi = compiled.var_off[vi], compiled.var_off[vi + 1]
            ev[0, lo:hi] = self.values[self.at[vi]:self.at[vi] + hi - lo]
        return ev
