"""Turning user evidence (hard, soft, batched) into the engine's likelihood matrix."""

from __future__ import annotations

import numpy as np

from .errors import EvidenceError
from .variables import PopulationCode

__all__ = ["evidence_matrix"]


def _as_columns(graph, evidence):
    """Yield (name, array) pairs; DataFrame columns of population codes are encoded."""
    try:
        import pandas as pd
    except ImportError:  # pragma: no cover
        pd = None
    if pd is not None and isinstance(evidence, pd.DataFrame):
        for col in evidence.columns:
            var = graph.variables.get(col)
            if var is None:
                raise EvidenceError(f"evidence column {col!r} is not a variable of the graph")
            vals = evidence[col].to_numpy()
            if isinstance(var, PopulationCode):
                yield col, var.encode(vals.astype(float))
            else:
                yield col, np.asarray(vals)
        return
    if not hasattr(evidence, "items"):
        raise EvidenceError(f"evidence must be a dict or a DataFrame, got {type(evidence).__name__}")
    yield from evidence.items()


def evidence_matrix(graph, compiled, evidence):
    """Likelihood matrix of shape (B, n_states) and whether the query is batched.

    Each value of the ``evidence`` mapping (variable name -> value) may be:
    an int or state label (hard evidence); a float vector of length K (soft
    evidence, a likelihood); an int vector of length B (hard, batched); a
    float array (B, K) (soft, batched). A DataFrame is read column by column,
    population-coded columns being encoded into soft evidence.
    """
    items = []
    B = None
    if evidence is None:
        evidence = {}
    for name, val in _as_columns(graph, evidence):
        if name not in graph.variables:
            raise EvidenceError(f"evidence for unknown variable {name!r}")
        var = graph.variables[name]
        K = var.cardinality
        if isinstance(val, str) or np.isscalar(val) and not isinstance(val, (float, np.floating)):
            arr = np.array([var.state_index(val) if isinstance(val, str) else _state(var, val)])
            rows = _one_hot(var, arr)
            batched = False
        else:
            a = np.asarray(val)
            if a.dtype.kind in "iub" and a.ndim == 1:
                rows = _one_hot(var, a)
                batched = True
            elif a.dtype.kind == "f" and a.ndim in (1, 2):
                batched = a.ndim == 2
                rows = np.atleast_2d(a).astype(np.float64)
                if rows.shape[1] != K:
                    raise EvidenceError(
                        f"soft evidence for variable {name!r} has length {rows.shape[1]}, expected {K}")
                if not np.all(np.isfinite(rows)) or np.any(rows < 0):
                    raise EvidenceError(f"soft evidence for variable {name!r} must be finite and non-negative")
                zero = rows.sum(axis=1) <= 0
                if zero.any():
                    raise EvidenceError(
                        f"soft evidence for variable {name!r} is all zero (row {int(np.flatnonzero(zero)[0])})")
            else:
                hint = (f" (for a value of population code {name!r}, pass {name}.encode([value])[0])"
                        if isinstance(var, PopulationCode) else "")
                raise EvidenceError(
                    f"evidence for variable {name!r}: expected a state, a likelihood vector of length {K}, "
                    f"or a batch of either; got an array of dtype {a.dtype} and shape {a.shape}{hint}")
        if batched:
            if B is not None and rows.shape[0] != B:
                raise EvidenceError(
                    f"evidence for variable {name!r} has batch size {rows.shape[0]}, others have {B}")
            B = rows.shape[0]
        items.append((compiled.var_names.index(name), rows, batched))
    nb = 1 if B is None else B
    ev = np.ones((nb, compiled.n_states))
    for vi, rows, _ in items:
        lo, hi = compiled.var_off[vi], compiled.var_off[vi + 1]
        ev[:, lo:hi] = rows
    return ev, B is not None


def _state(var, val):
    try:
        return var.state_index(val)
    except Exception as exc:
        raise EvidenceError(f"evidence for {exc}") from None


def _one_hot(var, states):
    states = np.asarray(states)
    K = var.cardinality
    bad = (states < 0) | (states >= K)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise EvidenceError(f"evidence for variable {var.name!r}: state {states[i]} (row {i}) outside 0..{K - 1}")
    rows = np.zeros((states.shape[0], K))
    rows[np.arange(states.shape[0]), states.astype(np.int64)] = 1.0
    return rows
