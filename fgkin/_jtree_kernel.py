"""One numba call per batch of evidence sets that share a junction-tree plan (:mod:`fgkin.jtree`).

A plan (cliques, operands, messages) is flattened once into integer arrays, a
*program*: every operand of a clique is a base offset into one of two float
buffers (``C``, the engine's scaled factor tables, flat in C order; ``W``, the
workspace holding the evidence row, the messages and the clique tables), a stride per clique axis
(0 on axes it does not span) and the hard-evidence offsets (``state x stride``
per observed variable of the factor). The kernel walks each clique's cells in C
order with an odometer, so no index arrays are stored and no temporaries are
made; the numbers are those of :meth:`fgkin.jtree.JunctionEngine.run` (scaled
messages, each divided by its maximum), which is the plain-numpy twin this
kernel is tested against.
"""

from __future__ import annotations

from collections import namedtuple
from math import prod

import numpy as np
from numba import njit

__all__ = ["Program", "build_program", "run_program", "classify_rows"]

_SRC_C, _SRC_W = 0, 1
#: a clique table whose maximum falls below this (its entries near or in float64's subnormal range, where they
#: lose digits) sends its evidence set to the log-space engine
_MIN_MAX = 1e-290


@njit(cache=True)
def classify_rows(ev, var_off):
    """Per evidence set and variable: status 0 unobserved (all ones), 1 hard (one non-zero entry), 2 soft;
    the observed state and the log of its likelihood (0 for the others)."""
    B = ev.shape[0]
    V = var_off.shape[0] - 1
    status = np.zeros((B, V), np.int8)
    states = np.zeros((B, V), np.int64)
    lw = np.zeros((B, V))
    for b in range(B):
        for v in range(V):
            lo, hi = var_off[v], var_off[v + 1]
            ones, nz, first = 0, 0, -1
            for s in range(lo, hi):
                x = ev[b, s]
                if x == 1.0:
                    ones += 1
                if x != 0.0:
                    nz += 1
                    if first < 0:
                        first = s - lo
            if ones == hi - lo:
                continue
            if nz == 1:
                status[b, v] = 1
                states[b, v] = first
                lw[b, v] = np.log(ev[b, lo + first])
            else:
                status[b, v] = 2
    return status, states, lw


@njit(cache=True, inline="always")
def _op_base(o, b, op_base, op_ev_ptr, ev_var, ev_stride, states):
    off = op_base[o]
    for k in range(op_ev_ptr[o], op_ev_ptr[o + 1]):
        off += states[b, ev_var[k]] * ev_stride[k]
    return off


@njit(cache=True)
def _product(C, W, dst, nd, dims, stride, src, base, n_ops, idx, offs):
    """W[dst + c] = product over the operands of their entry at clique cell c (C order); the last axis is the
    inner loop."""
    L = dims[nd - 1]
    outer = 1
    for a in range(nd - 1):
        outer *= dims[a]
        idx[a] = 0
    for k in range(n_ops):
        offs[k] = base[k]
    for oc in range(outer):
        d0 = dst + oc * L
        if n_ops == 0:
            for t in range(L):
                W[d0 + t] = 1.0
        for k in range(n_ops):
            s, o = stride[k * nd + nd - 1], offs[k]
            if src[k] == _SRC_C:
                if k == 0:
                    for t in range(L):
                        W[d0 + t] = C[o + t * s]
                else:
                    for t in range(L):
                        W[d0 + t] *= C[o + t * s]
            else:
                if k == 0:
                    for t in range(L):
                        W[d0 + t] = W[o + t * s]
                else:
                    for t in range(L):
                        W[d0 + t] *= W[o + t * s]
        a = nd - 2
        while a >= 0:
            idx[a] += 1
            for k in range(n_ops):
                offs[k] += stride[k * nd + a]
            if idx[a] < dims[a]:
                break
            for k in range(n_ops):
                offs[k] -= stride[k * nd + a] * dims[a]
            idx[a] = 0
            a -= 1


@njit(cache=True)
def _scatter(W, srcoff, nd, dims, stride, out, dst, idx, mul):
    """out[dst + sum idx * stride] += W[srcoff + c] over the clique cells c (C order); with ``mul`` instead
    W[srcoff + c] *= out[dst + sum idx * stride]. The last axis is the inner loop."""
    L = dims[nd - 1]
    s = stride[nd - 1]
    outer = 1
    for a in range(nd - 1):
        outer *= dims[a]
        idx[a] = 0
    off = dst
    for oc in range(outer):
        c0 = srcoff + oc * L
        if mul:
            for t in range(L):
                W[c0 + t] *= out[off + t * s]
        elif s == 0:
            acc = 0.0
            for t in range(L):
                acc += W[c0 + t]
            out[off] += acc
        else:
            for t in range(L):
                out[off + t * s] += W[c0 + t]
        a = nd - 2
        while a >= 0:
            idx[a] += 1
            off += stride[a]
            if idx[a] < dims[a]:
                break
            off -= stride[a] * dims[a]
            idx[a] = 0
            a -= 1


@njit(cache=True)
def run_program(C, ev, states, lw, log_scale, var_off, hard_vars, marg_var, marg_w,
                const_base, const_ev_ptr, ev_var, ev_stride,
                dims, pj_dim0, pj_nd, pj_dst, pj_op_ptr, op_src, op_base, op_ev_ptr, op_stride_ptr, op_stride,
                rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul,
                node_pj_ptr, node_up_rj, node_up, node_down, node_sep_cells, node_need,
                node_rj_lo, node_rj_hi, child_ptr, child_node,
                w_size, max_nd, max_ops,
                rows, W, out, log_z, ok):
    """Answer the evidence sets ``rows`` (indices into the rows of ``ev``) of one program: beliefs into
    ``out[rows]`` (of shape (B, n_states)) for the wanted variables, ``log_z[rows]``, ``ok[rows]`` False where a
    message vanished (zero or underflow). ``W`` is the workspace, at least ``w_size`` cells (its contents are
    overwritten; one buffer serves every program of a batch)."""
    S = ev.shape[1]
    n_nodes = node_up.shape[0]
    idx = np.zeros(max(max_nd, 1), np.int64)
    offs = np.zeros(max(max_ops, 1), np.int64)
    src = np.zeros(max(max_ops, 1), np.int8)
    base = np.zeros(max(max_ops, 1), np.int64)
    strides = np.zeros(max(max_ops * max_nd, 1), np.int64)
    for b in rows:
        for s in range(S):
            W[s] = ev[b, s]
        lz = log_scale
        for v in range(lw.shape[1]):
            lz += lw[b, v]
        good = True
        for k in range(const_base.shape[0]):
            off = const_base[k]
            for e in range(const_ev_ptr[k], const_ev_ptr[k + 1]):
                off += states[b, ev_var[e]] * ev_stride[e]
            x = C[off]
            if x > 0.0:
                lz += np.log(x)
            else:
                good = False
        # upward: clique tables (after the products of their small operands) and scaled messages
        for i in range(n_nodes):
            if not good:
                break
            for j in range(node_pj_ptr[i], node_pj_ptr[i + 1]):
                d0, nd = pj_dim0[j], pj_nd[j]
                n_ops = pj_op_ptr[j + 1] - pj_op_ptr[j]
                for k in range(n_ops):
                    o = pj_op_ptr[j] + k
                    src[k] = op_src[o]
                    base[k] = _op_base(o, b, op_base, op_ev_ptr, ev_var, ev_stride, states)
                    s0 = op_stride_ptr[o]
                    for a in range(nd):
                        strides[k * nd + a] = op_stride[s0 + a]
                _product(C, W, pj_dst[j], nd, dims[d0:], strides, src, base, n_ops, idx, offs)
            r = node_up_rj[i]
            _reduce_job(W, r, rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul, dims, idx)
            up, m = node_up[i], node_sep_cells[i]
            mx = 0.0
            for q in range(m):
                if W[up + q] > mx:
                    mx = W[up + q]
            if not (mx > _MIN_MAX and mx < np.inf):   # vanished, left the normal range, or not finite
                good = False
                break
            lz += np.log(mx)
            for q in range(m):
                W[up + q] /= mx
        ok[b] = good
        log_z[b] = lz
        if not good:
            continue
        # downward: beliefs, then the messages to the children and the marginals' sums
        for i in range(n_nodes - 1, -1, -1):
            if not node_need[i]:
                continue
            for r in range(node_rj_lo[i], node_rj_hi[i]):
                _reduce_job(W, r, rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul, dims,
                            idx)
            for c in range(child_ptr[i], child_ptr[i + 1]):
                j = child_node[c]
                dn, up, m = node_down[j], node_up[j], node_sep_cells[j]
                mx = 0.0
                for q in range(m):
                    u = W[up + q]
                    x = W[dn + q] / u if u > 0.0 else 0.0
                    W[dn + q] = x
                    if x > mx:
                        mx = x
                if mx > 0.0:
                    for q in range(m):
                        W[dn + q] /= mx
        for e in range(marg_var.shape[0]):
            v = marg_var[e]
            lo, hi = var_off[v], var_off[v + 1]
            tot = 0.0
            for q in range(hi - lo):
                tot += W[marg_w[e] + q]
            for q in range(hi - lo):
                out[b, lo + q] = W[marg_w[e] + q] / tot
        for v in hard_vars:
            lo, hi = var_off[v], var_off[v + 1]
            for q in range(lo, hi):
                out[b, q] = 0.0
            out[b, lo + states[b, v]] = 1.0


@njit(cache=True)
def _product_rows(C, W, dst, nd, dims, stride, src, base, n_ops, idx, offs):
    """:func:`_product` for a workspace of row vectors: W[dst + c, :] = product of the operands' entries at
    cell c (a C operand is one number for every row, a W operand a row vector).

    The odometer is written out here as in :func:`_product` (and in the reductions): as a shared njit helper,
    inlined or called, it made every program 3 times slower (andes: 1.35 -> 4.2 ms per query)."""
    R = W.shape[1]
    L = dims[nd - 1]
    outer = 1
    for a in range(nd - 1):
        outer *= dims[a]
        idx[a] = 0
    for k in range(n_ops):
        offs[k] = base[k]
    for oc in range(outer):
        d0 = dst + oc * L
        if n_ops == 0:
            for t in range(L):
                for r in range(R):
                    W[d0 + t, r] = 1.0
        for k in range(n_ops):
            s, o = stride[k * nd + nd - 1], offs[k]
            if src[k] == _SRC_C:
                if k == 0:
                    for t in range(L):
                        x = C[o + t * s]
                        for r in range(R):
                            W[d0 + t, r] = x
                else:
                    for t in range(L):
                        x = C[o + t * s]
                        for r in range(R):
                            W[d0 + t, r] *= x
            else:
                if k == 0:
                    for t in range(L):
                        for r in range(R):
                            W[d0 + t, r] = W[o + t * s, r]
                else:
                    for t in range(L):
                        for r in range(R):
                            W[d0 + t, r] *= W[o + t * s, r]
        a = nd - 2
        while a >= 0:
            idx[a] += 1
            for k in range(n_ops):
                offs[k] += stride[k * nd + a]
            if idx[a] < dims[a]:
                break
            for k in range(n_ops):
                offs[k] -= stride[k * nd + a] * dims[a]
            idx[a] = 0
            a -= 1


@njit(cache=True)
def _reduce_rows(W, r, rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul, dims, idx):
    """:func:`_reduce_job` for a workspace of row vectors."""
    R = W.shape[1]
    d0, nd, dst, mul = rj_dim0[r], rj_nd[r], rj_dst[r], rj_mul[r]
    stride = rj_stride[rj_stride_ptr[r]:]
    dims = dims[d0:]
    if not mul:
        for q in range(rj_size[r]):
            for k in range(R):
                W[dst + q, k] = 0.0
    L = dims[nd - 1]
    s = stride[nd - 1]
    outer = 1
    for a in range(nd - 1):
        outer *= dims[a]
        idx[a] = 0
    off = dst
    for oc in range(outer):
        c0 = rj_src[r] + oc * L
        if mul:
            for t in range(L):
                for k in range(R):
                    W[c0 + t, k] *= W[off + t * s, k]
        else:
            for t in range(L):
                for k in range(R):
                    W[off + t * s, k] += W[c0 + t, k]
        a = nd - 2
        while a >= 0:
            idx[a] += 1
            off += stride[a]
            if idx[a] < dims[a]:
                break
            off -= stride[a] * dims[a]
            idx[a] = 0
            a -= 1


@njit(cache=True)
def run_program_rows(C, ev, log_scale, var_off, marg_var, marg_w,
                     dims, pj_dim0, pj_nd, pj_dst, pj_op_ptr, op_src, op_base, op_stride_ptr, op_stride,
                     rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul,
                     node_pj_ptr, node_up_rj, node_up, node_down, node_sep_cells, node_need,
                     node_rj_lo, node_rj_hi, child_ptr, child_node, max_nd, max_ops,
                     rows, W, out, log_z, ok):
    """:func:`run_program` for a program without hard evidence (every observation a likelihood row), the
    evidence sets ``rows`` answered together: ``W`` has shape (w_size, R), one column per set of a chunk of R,
    so each clique cell's operands are found once for the chunk and the arithmetic runs along the rows (the
    numbers are those of :func:`run_program`, row by row: the same products, sums and scalings)."""
    S = ev.shape[1]
    R = W.shape[1]
    n_nodes = node_up.shape[0]
    idx = np.zeros(max(max_nd, 1), np.int64)
    offs = np.zeros(max(max_ops, 1), np.int64)
    src = np.zeros(max(max_ops, 1), np.int8)
    base = np.zeros(max(max_ops, 1), np.int64)
    strides = np.zeros(max(max_ops * max_nd, 1), np.int64)
    mx = np.empty(R)
    lz = np.empty(R)
    good = np.empty(R, np.bool_)
    n_rows = rows.shape[0]
    for c0 in range(0, n_rows, R):
        nr = min(R, n_rows - c0)
        for k in range(R):   # a short last chunk repeats its first set in the spare columns
            b = rows[c0 + (k if k < nr else 0)]
            for s in range(S):
                W[s, k] = ev[b, s]
            lz[k] = log_scale
            good[k] = True
        for i in range(n_nodes):
            for j in range(node_pj_ptr[i], node_pj_ptr[i + 1]):
                d0, nd = pj_dim0[j], pj_nd[j]
                n_ops = pj_op_ptr[j + 1] - pj_op_ptr[j]
                for k in range(n_ops):
                    o = pj_op_ptr[j] + k
                    src[k] = op_src[o]
                    base[k] = op_base[o]
                    s0 = op_stride_ptr[o]
                    for a in range(nd):
                        strides[k * nd + a] = op_stride[s0 + a]
                _product_rows(C, W, pj_dst[j], nd, dims[d0:], strides, src, base, n_ops, idx, offs)
            _reduce_rows(W, node_up_rj[i], rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride,
                         rj_mul, dims, idx)
            up, m = node_up[i], node_sep_cells[i]
            for k in range(R):
                mx[k] = 0.0
            for q in range(m):
                for k in range(R):
                    if W[up + q, k] > mx[k]:
                        mx[k] = W[up + q, k]
            for k in range(R):
                if mx[k] > _MIN_MAX and mx[k] < np.inf:
                    lz[k] += np.log(mx[k])
                else:
                    good[k] = False
                    mx[k] = 1.0   # its numbers are not used (the log-space engine answers the set)
            for q in range(m):
                for k in range(R):
                    W[up + q, k] /= mx[k]
        for i in range(n_nodes - 1, -1, -1):
            if not node_need[i]:
                continue
            for r in range(node_rj_lo[i], node_rj_hi[i]):
                _reduce_rows(W, r, rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul, dims,
                             idx)
            for c in range(child_ptr[i], child_ptr[i + 1]):
                j = child_node[c]
                dn, up, m = node_down[j], node_up[j], node_sep_cells[j]
                for k in range(R):
                    mx[k] = 0.0
                for q in range(m):
                    for k in range(R):
                        u = W[up + q, k]
                        x = W[dn + q, k] / u if u > 0.0 else 0.0
                        W[dn + q, k] = x
                        if x > mx[k]:
                            mx[k] = x
                for k in range(R):
                    if not mx[k] > 0.0:
                        mx[k] = 1.0
                for q in range(m):
                    for k in range(R):
                        W[dn + q, k] /= mx[k]
        for k in range(nr):
            b = rows[c0 + k]
            ok[b] = good[k]
            log_z[b] = lz[k]
            if not good[k]:
                continue
            for e in range(marg_var.shape[0]):
                v = marg_var[e]
                lo, hi = var_off[v], var_off[v + 1]
                tot = 0.0
                for q in range(hi - lo):
                    tot += W[marg_w[e] + q, k]
                for q in range(hi - lo):
                    out[b, lo + q] = W[marg_w[e] + q, k] / tot


@njit(cache=True, inline="always")
def _reduce_job(W, r, rj_src, rj_dim0, rj_nd, rj_dst, rj_size, rj_stride_ptr, rj_stride, rj_mul, dims, idx):
    d0, nd = rj_dim0[r], rj_nd[r]
    if not rj_mul[r]:
        dst = rj_dst[r]
        for q in range(rj_size[r]):
            W[dst + q] = 0.0
    _scatter(W, rj_src[r], nd, dims[d0:], rj_stride[rj_stride_ptr[r]:], W, rj_dst[r], idx, rj_mul[r])


#: The arguments of :func:`run_program` after ``C`` that a plan fixes, in its order (``ev, states, lw`` and the
#: per-call ``rows, W, out, log_z, ok`` are passed apart): :attr:`Program.args`, readable by name.
ProgramArgs = namedtuple("ProgramArgs", [
    "C", "log_scale", "var_off", "hard_vars", "marg_var", "marg_w", "const_base", "const_ev_ptr", "ev_var",
    "ev_stride", "dims", "pj_dim0", "pj_nd", "pj_dst", "pj_op_ptr", "op_src", "op_base", "op_ev_ptr",
    "op_stride_ptr", "op_stride", "rj_src", "rj_dim0", "rj_nd", "rj_dst", "rj_size", "rj_stride_ptr", "rj_stride",
    "rj_mul", "node_pj_ptr", "node_up_rj", "node_up", "node_down", "node_sep_cells", "node_need", "node_rj_lo",
    "node_rj_hi", "child_ptr", "child_node", "w_size", "max_nd", "max_ops"])


class Program:
    """The flat arrays of one plan (see the module docstring); built by :func:`build_program`. ``args`` is a
    :data:`ProgramArgs` (a tuple: ``run_program(args[0], ev, states, lw, *args[1:], ...)``)."""

    __slots__ = ("args", "cells", "n_nodes", "n_products", "n_reductions")

    def __init__(self, args, cells, n_nodes, n_products, n_reductions):
        self.args, self.cells = args, cells
        self.n_nodes, self.n_products, self.n_reductions = n_nodes, n_products, n_reductions

    @property
    def w_size(self) -> int:
        """Cells of the workspace the program needs."""
        return self.args.w_size

    def run(self, ev, states, lw, out, log_z, ok, rows=None, work=None):
        """Fill ``out`` (B, n_states), ``log_z`` (B,) and ``ok`` (B,) for the rows of ``ev`` (B, n_states);
        ``states`` and ``lw`` (B, V) are :func:`classify_rows`' (unused columns may be absent).

        ``rows`` (int64 indices) restricts the work to those rows (default all); ``work`` is a float64
        workspace of at least :attr:`w_size` cells (default a new one)."""
        if rows is None:
            rows = np.arange(ev.shape[0])
        if work is None:
            work = np.empty(self.w_size)
        run_program(self.args[0], ev, states, lw, *self.args[1:], rows, work, out, log_z, ok)


    def run_rows(self, ev, out, log_z, ok, rows, chunk):
        """As :meth:`run` for a program without hard evidence, ``chunk`` sets at a time in one
        (w_size, chunk) workspace (:func:`run_program_rows`)."""
        a = self.args
        if a.ev_var.size or a.hard_vars.size or a.const_base.size:   # none in an evidence-free program
            raise ValueError("run_rows serves programs without hard evidence (every observation a likelihood row)")
        n = rows.shape[0]
        chunk = max(1, min(chunk, n))
        chunk = -(-n // -(-n // chunk))   # chunks of equal size (10 sets by 8: two of 5, not 8 and 2)
        W = np.empty((self.w_size, chunk))
        run_program_rows(a.C, ev, a.log_scale, a.var_off, a.marg_var, a.marg_w,
                         a.dims, a.pj_dim0, a.pj_nd, a.pj_dst, a.pj_op_ptr, a.op_src, a.op_base, a.op_stride_ptr,
                         a.op_stride, a.rj_src, a.rj_dim0, a.rj_nd, a.rj_dst, a.rj_size, a.rj_stride_ptr,
                         a.rj_stride, a.rj_mul, a.node_pj_ptr, a.node_up_rj, a.node_up, a.node_down,
                         a.node_sep_cells, a.node_need, a.node_rj_lo, a.node_rj_hi, a.child_ptr, a.child_node,
                         a.max_nd, a.max_ops, rows, W, out, log_z, ok)


def _c_strides(shape):
    st, acc = [0] * len(shape), 1
    for a in range(len(shape) - 1, -1, -1):
        st[a] = acc
        acc *= shape[a]
    return st


def _first_fit(items, dims, limit):
    """Group items (axis sets, smallest first) while each group's table (the union of their axes) stays
    within ``limit`` cells; returns [(sorted axes, [item indices])]."""
    groups = []
    if limit < 2 or len(items) < 2:
        return [(sorted(items[k]), [k]) for k in range(len(items))]
    order = sorted(range(len(items)), key=lambda k: prod([dims[a] for a in items[k]]))
    for k in order:
        for g in groups:
            u = g[0] | items[k]
            if prod([dims[a] for a in u]) <= limit:
                g[0] = u
                g[1].append(k)
                break
        else:
            groups.append([set(items[k]), [k]])
    return [(sorted(u), ks) for u, ks in groups]


@njit(cache=True)
def _merge_axes(dims, d0, nd, stride, ptrs, n):
    """Merge neighbouring axes of one job in place (its ``nd`` dims at ``dims[d0:]``; the ``n`` stride lists at
    ``stride[ptrs[i]:]``) wherever every list allows it: axes a and a + 1 merge when
    ``stride[a] == stride[a + 1] * dims[a + 1]`` for each (0 and 0 included). Returns the new ``nd``."""
    a = nd - 2
    while a >= 0:
        k = dims[d0 + a + 1]
        ok = True
        for i in range(n):
            p = ptrs[i]
            if stride[p + a] != stride[p + a + 1] * k:
                ok = False
                break
        if ok:
            dims[d0 + a] *= k
            for b in range(a + 1, nd - 1):
                dims[d0 + b] = dims[d0 + b + 1]
            for i in range(n):
                p = ptrs[i]
                stride[p + a] = stride[p + a + 1]
                for b in range(a + 1, nd - 1):
                    stride[p + b] = stride[p + b + 1]
            nd -= 1
        a -= 1
    return nd


@njit(cache=True)
def _collapse_jobs(dims, pj_dim0, pj_nd, pj_op_ptr, op_stride_ptr, op_stride, rj_dim0, rj_nd, rj_stride_ptr,
                   rj_stride):
    """Merge the axes of every product and reduce job where all their operands' strides allow (the tables are in
    C order, so a job's destination or source always does): the kernels' inner loop runs along the last axis,
    and binary variables would otherwise give inner loops of 2 and an odometer step every other cell."""
    for j in range(pj_nd.shape[0]):
        lo, hi = pj_op_ptr[j], pj_op_ptr[j + 1]
        pj_nd[j] = _merge_axes(dims, pj_dim0[j], pj_nd[j], op_stride, op_stride_ptr[lo:hi], hi - lo)
    for r in range(rj_nd.shape[0]):
        rj_nd[r] = _merge_axes(dims, rj_dim0[r], rj_nd[r], rj_stride, rj_stride_ptr[r:r + 1], 1)


class _Builder:
    """Collects the flat arrays of a program: one tuple per job, columns made at the end (:meth:`arrays`)."""

    def __init__(self, S):
        self.w = S                      # the evidence row sits at W[0:S]
        self.ev_var, self.ev_stride = [], []
        self.dims = []
        self.pj = []                    # product jobs: (dim0, nd, dst, first operand)
        self.ops = []                   # operands: (src, base, stride_ptr, ev_ptr after the operand)
        self.op_stride = []
        self.rj = []                    # reduce jobs: (src, dim0, nd, dst, size, stride_ptr, mul)
        self.rj_stride = []
        self.max_nd = self.max_ops = 0

    def alloc(self, n):
        off = self.w
        self.w += int(n)
        return off

    def ev_offsets(self, pairs):
        for v, st in pairs:
            self.ev_var.append(v)
            self.ev_stride.append(st)

    def product(self, shape, dst, ops):
        """A product job: ops = [(src, base, {axis: stride}, [(var, stride)] evidence offsets)]."""
        nd = len(shape)
        self.pj.append((len(self.dims), nd, dst, len(self.ops)))
        self.dims.extend(shape)
        self.max_nd = max(self.max_nd, nd)
        strides, ops_ = self.op_stride, self.ops
        for src, base, st, evo in ops:
            ptr = len(strides)
            strides.extend([st.get(a, 0) for a in range(nd)])
            for v, s in evo:
                self.ev_var.append(v)
                self.ev_stride.append(s)
            ops_.append((src, base, ptr, len(self.ev_var)))
        self.max_ops = max(self.max_ops, len(ops))
        return len(self.pj) - 1

    def reduce(self, src, shape, dst, size, st, mul=False):
        """A reduce job: W[dst + sum idx * st] += W[src + cell] over the table of ``shape`` (or ``*=`` reading)."""
        nd = len(shape)
        strides = self.rj_stride
        self.rj.append((src, len(self.dims), nd, dst, int(size), len(strides), mul))
        self.dims.extend(shape)
        if nd > self.max_nd:
            self.max_nd = nd
        strides.extend([st.get(a, 0) for a in range(nd)])
        return len(self.rj) - 1

    def arrays(self, n_const_ev):
        """(product-job, operand, reduce-job) columns as int64 arrays (src int8, mul bool)."""
        i64 = np.int64
        pj = np.array(self.pj, i64).reshape(-1, 4)
        ops = np.array(self.ops, i64).reshape(-1, 4)
        rj = np.array(self.rj, i64).reshape(-1, 7)
        op_ptr = np.append(pj[:, 3], len(self.ops))
        ev_ptr = np.concatenate([[n_const_ev], ops[:, 3]]).astype(i64)
        dims = np.asarray(self.dims, i64)
        out = dict(pj_dim0=pj[:, 0].copy(), pj_nd=pj[:, 1].copy(), pj_dst=pj[:, 2].copy(), op_ptr=op_ptr,
                    op_src=ops[:, 0].astype(np.int8), op_base=ops[:, 1].copy(), op_ev_ptr=ev_ptr,
                    op_stride_ptr=ops[:, 2].copy(), op_stride=np.asarray(self.op_stride, i64),
                    rj_src=rj[:, 0].copy(), rj_dim0=rj[:, 1].copy(), rj_nd=rj[:, 2].copy(), rj_dst=rj[:, 3].copy(),
                    rj_size=rj[:, 4].copy(), rj_stride_ptr=rj[:, 5].copy(), rj_stride=np.asarray(self.rj_stride, i64),
                    rj_mul=rj[:, 6].astype(np.bool_), dims=dims)
        _collapse_jobs(dims, out["pj_dim0"], out["pj_nd"], out["op_ptr"], out["op_stride_ptr"], out["op_stride"],
                       out["rj_dim0"], out["rj_nd"], out["rj_stride_ptr"], out["rj_stride"])
        return out


def build_program(engine, plan, status) -> Program:
    """Flatten a plan of :class:`~fgkin.jtree.JunctionEngine` (built for the evidence pattern ``status``).

    Operands much smaller than their clique (children's messages, evidence rows, tables over few of its
    variables) are multiplied together first, as long as their product stays under an eighth of the clique;
    on the way down, the messages to the children and the marginals are summed from a table over the union of
    their variables when that table is that small.
    """
    cards, var_off, nodes = engine.cards, engine.var_off, plan["nodes"]
    st = status.tolist()
    bld = _Builder(int(var_off[-1]))
    table = engine.table_off.__getitem__   # the tables are engine.flat, in C order

    const_base, const_ev_ptr, const_ev = [], [0], []
    for fi in plan["const_ids"]:
        sc = engine.scopes[fi]
        const_base.append(table(fi))
        const_ev.extend((v, s) for v, s in zip(sc, _c_strides(engine.tables[fi].shape)))
        const_ev_ptr.append(len(const_ev))
    bld.ev_offsets(const_ev)
    n_const_ev = len(bld.ev_var)
    wanted, need = plan["wanted"], plan["need"]
    sep_cells = [prod([cards[x] for x in nd.sep]) for nd in nodes]
    node_up = [bld.alloc(m) for m in sep_cells]
    node_down = [bld.alloc(m) for m in sep_cells]
    node_psi = [bld.alloc(prod(nd.shape)) for nd in nodes]
    marg_var, marg_w = [], []
    node_pj_ptr, node_up_rj, node_rj_lo, node_rj_hi, child_ptr, child_node = [0], [], [], [], [0], []

    sep_cs = [dict(zip(nd.sep, _c_strides([cards[x] for x in nd.sep]))) for nd in nodes]
    fstrides = engine.factor_strides

    def sep_strides(i, j):
        """Strides on node i's axes of node j's separator table (C order)."""
        cs = sep_cs[j]
        return {a: cs[x] for a, x in enumerate(nodes[i].scope) if x in cs}

    for i, nd in enumerate(nodes):
        scope, shape = nd.scope, nd.shape
        ax = {x: a for a, x in enumerate(scope)}
        limit = max(prod(shape) // 8, 1)
        ops = []   # (src, base, {axis: stride}, evidence offsets)
        for fi in nd.fixed_ids + nd.batched_ids:
            sc = engine.scopes[fi]
            cs = fstrides[fi]
            ops.append((_SRC_C, table(fi), {ax[v]: cs[v] for v in sc if st[v] != 1},
                        [(v, cs[v]) for v in sc if st[v] == 1]))
        for v in nd.soft:
            ops.append((_SRC_W, int(var_off[v]), {ax[v]: 1}, []))
        child_st = {j: sep_strides(i, j) for j in nd.children}
        for j in nd.children:
            ops.append((_SRC_W, node_up[j], child_st[j], []))
        # small operands multiplied together first
        final = []
        for axes, ks in _first_fit([set(ops[k][2]) for k in range(len(ops))], shape, limit):
            if len(ks) == 1 or not axes:
                final.extend(ops[k] for k in ks)
                continue
            sub = [shape[a] for a in axes]
            dst = bld.alloc(prod(sub))
            pos = {a: q for q, a in enumerate(axes)}
            bld.product(sub, dst, [(o[0], o[1], {pos[a]: s for a, s in o[2].items()}, o[3])
                                   for o in (ops[k] for k in ks)])
            cs = _c_strides(sub)
            final.append((_SRC_W, dst, {a: cs[q] for q, a in enumerate(axes)}, []))
        bld.product(shape, node_psi[i], final)
        node_pj_ptr.append(len(bld.pj))
        own_st = sep_strides(i, i)
        node_up_rj.append(bld.reduce(node_psi[i], shape, node_up[i], sep_cells[i], own_st))
        # downward jobs of the node (only when it is needed)
        node_rj_lo.append(len(bld.rj))
        if i in need:
            if nd.parent >= 0:
                bld.reduce(node_psi[i], shape, node_down[i], sep_cells[i], own_st, mul=True)
            targets = []   # (dst, axes -> strides)
            for j in nd.children:
                if j in need:
                    targets.append((node_down[j], child_st[j]))
                    child_node.append(j)
            for v in nd.elim:
                if v in wanted:
                    k = cards[v]
                    marg_var.append(v)
                    marg_w.append(bld.alloc(k))
                    targets.append((marg_w[-1], {ax[v]: 1}))
            for axes, ks in _first_fit([set(targets[k][1]) for k in range(len(targets))], shape, limit):
                if len(ks) == 1 or not axes:
                    for k in ks:
                        dst, stv = targets[k]
                        size = prod([shape[a] for a in stv])
                        bld.reduce(node_psi[i], shape, dst, size, stv)
                    continue
                sub = [shape[a] for a in axes]
                size = prod(sub)
                mid = bld.alloc(size)
                cs = _c_strides(sub)
                bld.reduce(node_psi[i], shape, mid, size, {a: cs[q] for q, a in enumerate(axes)})
                pos = {a: q for q, a in enumerate(axes)}
                for k in ks:
                    dst, stv = targets[k]
                    tsize = prod([shape[a] for a in stv])
                    bld.reduce(mid, sub, dst, tsize, {pos[a]: s for a, s in stv.items()})
        node_rj_hi.append(len(bld.rj))
        child_ptr.append(len(child_node))
    hard_vars = [v for v in range(len(st)) if st[v] == 1 and v in wanted]
    i64 = np.int64

    def arr(x, dt=i64):
        return np.asarray(x, dtype=dt)

    C = engine.flat
    a = bld.arrays(n_const_ev)
    args = ProgramArgs(C, float(plan["log_scale"]), arr(var_off), arr(hard_vars), arr(marg_var), arr(marg_w),
            arr(const_base), arr(const_ev_ptr), arr(bld.ev_var), arr(bld.ev_stride),
            a["dims"], a["pj_dim0"], a["pj_nd"], a["pj_dst"], a["op_ptr"],
            a["op_src"], a["op_base"], a["op_ev_ptr"], a["op_stride_ptr"], a["op_stride"],
            a["rj_src"], a["rj_dim0"], a["rj_nd"], a["rj_dst"], a["rj_size"], a["rj_stride_ptr"],
            a["rj_stride"], a["rj_mul"],
            arr(node_pj_ptr), arr(node_up_rj), arr(node_up), arr(node_down), arr(sep_cells),
            np.array([i in need for i in range(len(nodes))], dtype=np.bool_),
            arr(node_rj_lo), arr(node_rj_hi), arr(child_ptr), arr(child_node),
            int(bld.w), int(bld.max_nd), int(bld.max_ops))
    return Program(args, plan["cells"], len(nodes), len(bld.pj), len(bld.rj))
