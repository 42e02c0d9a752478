"""Exact posteriors over the joint grid of a few parent variables, given soft evidence on their children.

The fully constrained arm model (Fig. 7c of Dearden et al.) conditions every
observed variable p on all the parents theta = (theta_1, ..., theta_d):
``P(theta | e) ~ prior(theta) prod_p sum_k e_p[k] P(p = k | theta)``. As a
factor graph this is a star with the joint grid (prod K_i states) at its
centre, which BP answers exactly with one message per child; this module is
that computation specialised to the shape: each child's table is stored
child-state-major so a message is a few contiguous row sums over the grid
(only the evidence's active states are visited), and the parents' marginals
are summed from the grid posterior without materialising it per query.
:func:`evidence_message` is the other direction of such a star: one factor's
message to its last variable when all the others carry soft evidence (a sum
of the table's rows over the evidence's active states).
:func:`fgkin.infer` on the same graph gives the same answer (the tests check
it) at several times the cost on grids of 10^4-10^5 cells.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit, prange

from ._numba import JIT, PJIT, advance
from ._typing import ArrayLike
from .errors import EvidenceError, ModelError

__all__ = ["grid_marginals", "evidence_message"]


@njit(**JIT)
def _add_rows(table, idx, val, nnz, acc):
    """acc = sum over the active states c of val[c] * table[idx[c]] (table (Kp, M))."""
    acc[:] = 0.0
    for c in range(nnz):
        w = val[c]
        row = table[idx[c]]
        for m in range(acc.shape[0]):
            acc[m] += w * row[m]


@njit(**PJIT)
def _grid_kernel(prior, tables, ev_idx, ev_val, ev_nnz, card, out, log_z):
    P = tables.shape[0]
    B = ev_idx.shape[1]
    M = prior.shape[0]
    D = card.shape[0]
    offs = np.zeros(D + 1, np.int64)
    for i in range(D):
        offs[i + 1] = offs[i] + card[i]
    for b in prange(B):
        post = prior.copy()
        acc = np.empty(M)
        for p in range(P):
            _add_rows(tables[p], ev_idx[p, b], ev_val[p, b], ev_nnz[p, b], acc)
            for m in range(M):
                post[m] *= acc[m]
        s = 0.0
        for m in range(M):
            s += post[m]
        if not s > 0.0:
            log_z[b] = -np.inf
            continue
        log_z[b] = np.log(s)
        inv = 1.0 / s
        # the parents' marginals, summed in a buffer of this thread's own (rows of ``out`` side by side
        # would share cache lines between threads); the last parent varies fastest (C order)
        marg = np.zeros(offs[D])
        last = card[D - 1]
        o_last = offs[D - 1]
        digit = np.zeros(D, np.int64)
        for m0 in range(0, M, last):
            row = 0.0
            for k in range(last):
                v = post[m0 + k]
                marg[o_last + k] += v
                row += v
            for i in range(D - 1):
                marg[offs[i] + digit[i]] += row
            j = D - 2
            while j >= 0:
                digit[j] += 1
                if digit[j] < card[j]:
                    break
                digit[j] = 0
                j -= 1
        for i in range(offs[D]):
            out[b, i] = marg[i] * inv


def _sparse(ev):
    """Active states of each evidence row: idx, val (B, W) and counts (B,)."""
    nz = ev > 0
    nnz = nz.sum(axis=1)
    W = max(1, int(nnz.max()))
    order = np.argsort(~nz, axis=1, kind="stable")[:, :W]
    return order, np.take_along_axis(ev, order, axis=1) * (np.arange(W)[None, :] < nnz[:, None]), nnz


def grid_marginals(prior: ArrayLike, tables: Sequence, evidence: Sequence,
                   cardinalities: Sequence[int]) -> list[np.ndarray]:
    """Marginals of the parents of a star model given soft evidence on its children.

    Parameters
    ----------
    prior : array_like, shape ``cardinalities`` or (M,)
        Non-negative potential over the parents' joint grid, M = prod K_i
        cells in C order (the last parent varies fastest).
    tables : ndarray (P, K, M) or sequence of P arrays (K_p, M)
        ``tables[p][k, m]`` = P(child p = k | grid cell m) (any non-negative
        table). A stacked float64 array is used without a copy.
    evidence : sequence of P arrays, each (B, K_p)
        Likelihoods of the children's states per query (e.g. population codes).
    cardinalities : sequence of int
        K_1, ..., K_d of the parents.

    Returns
    -------
    marginals : list of d ndarrays (B, K_i)
        P(theta_i | e) per query.
    log_z : ndarray (B,)
        log sum_theta prior(theta) prod_p e_p . P(p | theta); -inf where the
        evidence has zero probability (those rows' marginals are all zero).

    Raises
    ------
    ModelError
        Shapes that do not agree, negative or non-finite tables.
    EvidenceError
        Evidence of the wrong shape or negative, naming the child.

    Examples
    --------
    One parent (2 states), one child (2 states) observed in state 1:

    >>> import numpy as np, fgkin
    >>> tables = np.array([[[0.9, 0.2], [0.1, 0.8]]])          # (P=1, K=2, M=2): P(child | parent)
    >>> marginals, log_z = fgkin.grid_marginals([0.5, 0.5], tables, [np.array([[0.0, 1.0]])], [2])
    >>> marginals[0].round(3).tolist(), float(np.exp(log_z[0]).round(3))
    ([[0.111, 0.889]], 0.45)
    """
    card = np.asarray(cardinalities, dtype=np.int64)
    M = int(np.prod(card))
    prior = np.ascontiguousarray(np.asarray(prior, dtype=np.float64).reshape(-1))
    if prior.shape != (M,):
        raise ModelError(f"prior has {prior.size} cells, the grid {M}")
    if isinstance(tables, np.ndarray) and tables.ndim == 3:
        T = np.ascontiguousarray(tables, dtype=np.float64)     # no copy for a stacked float64 table
    else:
        tabs = [np.asarray(t, dtype=np.float64) for t in tables]
        for p, t in enumerate(tabs):
            if t.ndim != 2:
                raise ModelError(f"table of child {p} has shape {t.shape}, expected (K, {M})")
        T = np.zeros((len(tabs), max(t.shape[0] for t in tabs), M))
        for p, t in enumerate(tabs):
            T[p, :t.shape[0], :t.shape[1]] = t[:, :M]
            if t.shape[1] != M:
                raise ModelError(f"table of child {p} has shape {t.shape}, expected (K, {M})")
    if T.shape[2] != M:
        raise ModelError(f"tables have {T.shape[2]} grid cells, the grid {M}")
    if len(evidence) != T.shape[0]:
        raise ModelError(f"{T.shape[0]} tables but {len(evidence)} evidence arrays (one per child)")
    if not (T.min() >= 0 and np.isfinite(T.sum())) or not (prior.min() >= 0 and np.isfinite(prior.sum())):
        raise ModelError("prior and tables must be finite and non-negative")
    idx, val, nnz = [], [], []
    B = None
    for p, e in enumerate(evidence):
        e = np.asarray(e, dtype=np.float64)
        if e.ndim != 2 or e.shape[1] > T.shape[1]:
            raise EvidenceError(f"evidence of child {p} has shape {e.shape}, expected (B, K) with K <= {T.shape[1]}")
        if B is not None and e.shape[0] != B:
            raise EvidenceError(f"evidence of child {p} has {e.shape[0]} rows, child 0 has {B}")
        if not np.all(np.isfinite(e)) or np.any(e < 0):
            raise EvidenceError(f"evidence of child {p} must be finite and non-negative")
        B = e.shape[0]
        i, v, n = _sparse(e)
        idx.append(i)
        val.append(v)
        nnz.append(n)
    W = max(i.shape[1] for i in idx)
    pad = lambda arrs, dt: np.stack([np.pad(a, ((0, 0), (0, W - a.shape[1]))) for a in arrs]).astype(dt)
    out = np.zeros((B, int(card.sum())))
    log_z = np.empty(B)
    _grid_kernel(prior, T, pad(idx, np.int64), pad(val, np.float64), np.stack(nnz).astype(np.int64), card, out,
                 log_z)
    offs = np.concatenate([[0], np.cumsum(card)])
    return [out[:, offs[i]:offs[i + 1]] for i in range(len(card))], log_z


@njit(**PJIT)
def _message_kernel(table, stride, ev_idx, ev_val, ev_nnz, out):
    """out[b] = sum over the active states (k_1..k_P) of prod_p ev_val * table[sum_p k_p stride_p]."""
    P, B = ev_idx.shape[0], ev_idx.shape[1]
    M = table.shape[1]
    for b in prange(B):
        acc = np.zeros(M)
        c = np.zeros(P, np.int64)          # position in each variable's list of active states
        empty = False
        for p in range(P):
            if ev_nnz[p, b] == 0:
                empty = True
        while not empty:
            row, w = 0, 1.0
            for p in range(P):
                row += ev_idx[p, b, c[p]] * stride[p]
                w *= ev_val[p, b, c[p]]
            src = table[row]
            for m in range(M):
                acc[m] += w * src[m]
            if not advance(c, ev_nnz[:, b], P):   # next combination, the last variable fastest
                break
        for m in range(M):
            out[b, m] = acc[m]


@njit(**PJIT)
def _message_kernel_csr(indptr, indices, data, stride, ev_idx, ev_val, ev_nnz, out):
    """:func:`_message_kernel` on a table in CSR form (rows = cells of the observed variables)."""
    P, B = ev_idx.shape[0], ev_idx.shape[1]
    M = out.shape[1]
    for b in prange(B):
        acc = np.zeros(M)
        c = np.zeros(P, np.int64)
        empty = False
        for p in range(P):
            if ev_nnz[p, b] == 0:
                empty = True
        while not empty:
            row, w = 0, 1.0
            for p in range(P):
                row += ev_idx[p, b, c[p]] * stride[p]
                w *= ev_val[p, b, c[p]]
            for e in range(indptr[row], indptr[row + 1]):
                acc[indices[e]] += w * data[e]
            if not advance(c, ev_nnz[:, b], P):   # next combination, the last variable fastest
                break
        for m in range(M):
            out[b, m] = acc[m]


def evidence_message(table, evidence: Sequence, *, check: bool = True, out: np.ndarray | None = None) -> np.ndarray:
    """The message of a factor to its last variable, given soft evidence on all the others.

    ``out[b, m] = sum_{k_1..k_P} e_1[b, k_1] ... e_P[b, k_P] table[k_1, ..., k_P, m]``:
    what BP sends from the factor to variable m of a star whose other
    variables are observed through likelihoods (e.g. population codes), for
    B queries at once. Only the active (non-zero) states of each evidence
    row are visited, each as a contiguous row of the table.

    Parameters
    ----------
    table : ndarray, shape (K_1, ..., K_P, M) or (K_1 * ... * K_P, M), or a scipy.sparse CSR matrix of the latter
        Non-negative factor table, C order (a contiguous float64 table is used without a copy). A table
        that is mostly zeros (e.g. soft counts, where the observed cells determine the last variable up
        to a few states) is cheaper in CSR form: only its stored entries are read.
    evidence : sequence of P arrays, each (B, K_p)
        Likelihoods of the observed variables' states per query.
    check : bool
        Check that the table is finite and non-negative (a scan of the whole
        table; pass False for a table checked once when it was built).
    out : ndarray (B, M) of float64, optional
        Where to write the messages (any rows-by-M view whose rows are contiguous, e.g. a slice of a larger array).

    Returns
    -------
    ndarray (B, M)
        ``out`` when given.

    Raises
    ------
    ModelError
        A table whose shape does not match the evidence, or negative or non-finite entries.
    EvidenceError
        Evidence of the wrong shape, negative or not finite, naming the variable (by position).
    """
    from scipy import sparse

    csr = sparse.issparse(table)
    if csr:
        table = table.tocsr()
    T = table if csr else np.asarray(table, dtype=np.float64)
    ev = [np.asarray(e, dtype=np.float64) for e in evidence]
    if not ev:
        raise ModelError("evidence_message needs evidence on at least one variable")
    cards = []
    B = None
    for p, e in enumerate(ev):
        if e.ndim != 2:
            raise EvidenceError(f"evidence of variable {p} has shape {e.shape}, expected (B, K)")
        if B is not None and e.shape[0] != B:
            raise EvidenceError(f"evidence of variable {p} has {e.shape[0]} rows, variable 0 has {B}")
        if not np.all(np.isfinite(e)) or np.any(e < 0):
            raise EvidenceError(f"evidence of variable {p} must be finite and non-negative")
        B = e.shape[0]
        cards.append(e.shape[1])
    lead = int(np.prod(cards))
    expected = f"{tuple(cards)} + (M,) or ({lead}, M)"
    if T.ndim == len(ev) + 1 and not csr:
        if T.shape[:-1] != tuple(cards):
            raise ModelError(f"table of shape {T.shape} does not match the evidence (expected {expected})")
    elif T.ndim != 2 or T.shape[0] != lead:
        raise ModelError(f"table of shape {T.shape} does not match the evidence (expected {expected})")
    if not csr:
        T = np.ascontiguousarray(T.reshape(lead, -1))
    vals = T.data if csr else T
    if check and not (vals.size == 0 or vals.min() >= 0 and np.isfinite(vals.sum())):
        raise ModelError("table must be finite and non-negative")
    stride = np.ones(len(cards), np.int64)
    for p in range(len(cards) - 2, -1, -1):
        stride[p] = stride[p + 1] * cards[p + 1]
    sp = [_sparse(e) for e in ev]
    W = max(i.shape[1] for i, _, _ in sp)
    pad = lambda a: np.pad(a, ((0, 0), (0, W - a.shape[1])))
    if out is None:
        out = np.empty((B, T.shape[1]))
    elif out.shape != (B, T.shape[1]) or out.dtype != np.float64 or out.strides[1] != 8:
        raise ModelError(f"out must be a float64 array of shape {(B, T.shape[1])} with contiguous rows")
    ev_args = (stride, np.stack([pad(i) for i, _, _ in sp]).astype(np.int64),
               np.stack([pad(v) for _, v, _ in sp]).astype(np.float64),
               np.stack([n for _, _, n in sp]).astype(np.int64), out)
    if csr:
        _message_kernel_csr(T.indptr, T.indices, T.data.astype(np.float64, copy=False), *ev_args)
    else:
        _message_kernel(T, *ev_args)
    return out
