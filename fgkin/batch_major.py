"""Batch-major two-pass BP on trees: many evidence sets advanced together.

:func:`fgkin.kernels.bp_batch` answers each evidence set on its own, so every
message update pays its bookkeeping (index loads, loop set-up, normalisation)
once per query; at small cardinalities that bookkeeping costs more than the
arithmetic. Here a block of ``W`` evidence sets shares each update: messages
are stored state-major with the batch innermost, ``msg[state, b]``, so every
inner loop runs over the block, contiguous and vectorisable, the way a numpy
implementation vectorises over the batch. Blocks run in parallel.

Factors are enumerated densely (every table cell), so this path is used only
when each factor's table is small or pairwise (see :func:`eligible`);
:func:`fgkin.kernels.bp_batch` keeps the sparse, evidence-driven path for
large factors. The schedule, normalisation and log Z are those of
:func:`fgkin.kernels.bp_single` on the exact tree plan.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._numba import JIT, PJIT, accumulate_log, advance

#: Largest table (cells) enumerated densely per message, beyond pairwise factors.
DENSE_CELLS = 4096
#: Budget for one block's two message arrays (float64 entries).
BLOCK_ENTRIES = 1 << 19
#: Widest block of evidence sets.
MAX_WIDTH = 64


def block_width(cg, B, n_threads):
    """Evidence sets per block for a batch.

    Wide enough to amortise each update, narrow enough for one block's
    messages to stay in cache and for every thread to get a block.

    Parameters
    ----------
    cg : CompiledGraph
        The compiled graph.
    B : int
        Evidence sets in the batch.
    n_threads : int
        Threads available.

    Returns
    -------
    int
        The block width, or 0 when blocks would be too narrow (< 8).
    """
    w = min(MAX_WIDTH, BLOCK_ENTRIES // (2 * max(1, cg.n_msg)), -(-B // max(1, n_threads)))
    return w if w >= 8 else 0


def eligible(cg):
    """Whether the batch-major kernels apply to a graph.

    Parameters
    ----------
    cg : CompiledGraph
        The compiled graph.

    Returns
    -------
    bool
        True when every factor is pairwise (or unary) or has at most
        :data:`DENSE_CELLS` cells.
    """
    arity = np.diff(cg.fac_edge_ptr)
    cells = np.diff(cg.fac_tab_off)
    return bool(np.all((arity <= 2) | (cells <= DENSE_CELLS)))


@njit(inline="always", **JIT)
def _normalise_block(m, lo, hi, s, inv, W):
    """Scale rows m[lo:hi, :W] so that each column sums to 1; the column sums
    before scaling go to s (0 where a column is all zero)."""
    for b in range(W):
        s[b] = 0.0
    for k in range(lo, hi):
        row = m[k]
        for b in range(W):
            s[b] += row[b]
    for b in range(W):
        inv[b] = 1.0 / s[b] if s[b] > 0.0 else 0.0
    for k in range(lo, hi):
        row = m[k]
        for b in range(W):
            row[b] *= inv[b]


@njit(**JIT)
def _block(evidence, b0, W, plan, n_up, maxprod, want_logz, tree_roots, G, max_arity, beliefs, log_z, bad):
    var_off = G.var_off
    var_edge_ptr = G.var_edge_ptr
    var_edges = G.var_edges
    fac_edge_ptr = G.fac_edge_ptr
    fac_tab_off = G.fac_tab_off
    edge_var = G.edge_var
    edge_fac = G.edge_fac
    edge_off = G.edge_off
    edge_stride = G.edge_stride
    tables = G.tables
    log_scale = G.log_scale
    S = var_off[var_off.shape[0] - 1]
    M = edge_off[edge_off.shape[0] - 1]
    ev = np.empty((S, W))
    for b in range(W):
        for k in range(S):
            ev[k, b] = evidence[b0 + b, k]
    f2v = np.empty((M, W))
    for e in range(edge_var.shape[0]):   # uniform: a pruned plan leaves some messages unset
        for k in range(edge_off[e], edge_off[e + 1]):
            f2v[k, :] = 1.0 / (edge_off[e + 1] - edge_off[e])
    v2f = np.empty((M, W))
    s = np.empty(W)
    inv = np.empty(W)
    w = np.empty(W)
    prod = np.ones(W)
    logs = np.zeros(W)
    pos = np.empty(max_arity, np.int64)
    cnt = np.empty(max_arity, np.int64)
    sstride = np.empty(max_arity, np.int64)
    soff = np.empty(max_arity, np.int64)
    for u in range(plan.shape[1]):
        e = plan[1, u]
        o = edge_off[e]
        K = edge_off[e + 1] - o
        if plan[0, u] == 0:                      # variable -> factor
            v = edge_var[e]
            base = var_off[v]
            first = True
            for i in range(var_edge_ptr[v], var_edge_ptr[v + 1]):
                e2 = var_edges[i]
                if e2 == e:
                    continue
                o2 = edge_off[e2]
                for k in range(K):
                    out = v2f[o + k]
                    inc = f2v[o2 + k]
                    if first:
                        src = ev[base + k]
                        for b in range(W):
                            out[b] = src[b] * inc[b]
                    else:
                        for b in range(W):
                            out[b] *= inc[b]
                first = False
            if first:
                for k in range(K):
                    v2f[o + k, :W] = ev[base + k, :W]
            _normalise_block(v2f, o, o + K, s, inv, W)
        else:                                    # factor -> variable
            f = edge_fac[e]
            toff = fac_tab_off[f]
            st = edge_stride[e]
            for k in range(K):
                f2v[o + k, :W] = 0.0
            m = 0
            for e2 in range(fac_edge_ptr[f], fac_edge_ptr[f + 1]):
                if e2 != e:
                    cnt[m] = edge_off[e2 + 1] - edge_off[e2]
                    sstride[m] = edge_stride[e2]
                    soff[m] = edge_off[e2]
                    pos[m] = 0
                    m += 1
            while True:
                cell = toff
                for b in range(W):
                    w[b] = 1.0
                for j in range(m):
                    cell += pos[j] * sstride[j]
                    inc = v2f[soff[j] + pos[j]]
                    for b in range(W):
                        w[b] *= inc[b]
                active = False   # skip configurations no set in the block supports (hard evidence)
                for b in range(W):
                    if w[b] != 0.0:
                        active = True
                        break
                if not active:
                    if not advance(pos, cnt, m):
                        break
                    continue
                for x in range(K):
                    t = tables[cell + x * st]
                    if t == 0.0:
                        continue
                    out = f2v[o + x]
                    if maxprod:
                        for b in range(W):
                            val = t * w[b]
                            if val > out[b]:
                                out[b] = val
                    else:
                        for b in range(W):
                            out[b] += t * w[b]
                if not advance(pos, cnt, m):
                    break
            _normalise_block(f2v, o, o + K, s, inv, W)
        if want_logz and u < n_up:
            for b in range(W):
                if s[b] > 0.0:
                    prod[b], logs[b] = accumulate_log(prod[b], logs[b], s[b])
    # beliefs
    V = var_off.shape[0] - 1
    max_card = 1
    for v in range(V):
        max_card = max(max_card, var_off[v + 1] - var_off[v])
    scratch = np.empty((max_card, W))
    is_root = np.zeros(V, np.bool_)
    for r in range(tree_roots.shape[0]):
        is_root[tree_roots[r]] = True
    for b in range(W):
        bad[b0 + b] = -1
        logs[b] += np.log(prod[b])
    for v in range(V):
        lo = var_off[v]
        hi = var_off[v + 1]
        bel = scratch[:hi - lo]
        for k in range(hi - lo):
            bel[k, :W] = ev[lo + k, :W]
        for i in range(var_edge_ptr[v], var_edge_ptr[v + 1]):
            o2 = edge_off[var_edges[i]]
            for k in range(hi - lo):
                row = bel[k]
                inc = f2v[o2 + k]
                for b in range(W):
                    row[b] *= inc[b]
        _normalise_block(bel, 0, hi - lo, s, inv, W)
        for b in range(W):
            for k in range(hi - lo):
                beliefs[b0 + b, lo + k] = bel[k, b]
            if s[b] <= 0.0 and bad[b0 + b] < 0:
                bad[b0 + b] = v
        if want_logz and is_root[v]:
            for b in range(W):
                logs[b] += np.log(s[b]) if s[b] > 0.0 else -np.inf
    total = 0.0
    for f in range(log_scale.shape[0]):
        total += log_scale[f]
    for b in range(W):
        log_z[b0 + b] = logs[b] + total if (want_logz and bad[b0 + b] < 0) else np.nan


@njit(**PJIT)
def bp_tree_blocks(evidence, width, plan, n_up, maxprod, want_logz, tree_roots, G, max_arity, beliefs, log_z, bad):
    """Two-pass tree BP for B evidence sets, ``width`` at a time, blocks in parallel.

    Parameters
    ----------
    evidence : ndarray of float64, shape (B, n_states)
        One likelihood row per evidence set.
    width : int
        Sets per block (:func:`block_width`).
    plan : ndarray of int64, shape (2, U)
        The tree schedule (kind, edge), upward half first.
    n_up : int
        Length of the upward half.
    maxprod : bool
        Max-product instead of sum-product.
    want_logz : bool
        Compute log Z.
    tree_roots : ndarray of int64
        One root variable per component.
    G : GraphArrays
        The compiled graph's arrays.
    max_arity : int
        Largest factor arity.
    beliefs : ndarray of float64, shape (B, n_states)
        Output: normalised beliefs.
    log_z : ndarray of float64, shape (B,)
        Output: log Z (NaN unless ``want_logz``).
    bad : ndarray of int64, shape (B,)
        Output: per set, the first variable whose belief is all zero (-1 if none).
    """
    B = evidence.shape[0]
    n_blocks = (B + width - 1) // width
    for c in prange(n_blocks):
        b0 = c * width
        W = min(width, B - b0)
        _block(evidence, b0, W, plan, n_up, maxprod, want_logz, tree_roots, G, max_arity, beliefs, log_z, bad)
