"""numba kernels of the MTRNN: the forward pass and hand-written back-propagation through time.

The computation is laid out as a forest of *nodes*, one per network state. A
root holds a sequence's initial state (fast units 0, slow units learned); every
other node is one step of Eq. 2 from its parent. Node ``n`` receives the input
``XIN[n]``: the coded demonstration row ``in_row[n]`` (open loop) or, where
``fb[n]`` is set, for the dimensions marked ``closed`` the re-encoded
prediction of its parent (Fig. 11B: inverse softmax transform, then softmax
transform) and for the others the demonstration row (the environment-given
inputs of the semi-closed loop). Every non-root node emits a softmax per
dimension over the fast units (Eqs. 6-7); where ``tgt[n] >= 0`` it is scored
against coded row ``tgt[n]`` by the KL divergence of Eq. 8, computed in log
space as ``sum x (log x - log_softmax(a))``.

Open-loop training with ``l``-step-ahead prediction (Fig. 11A) is a teacher-forced
main chain with a branch of ``l - 1`` fed-back steps hanging off every state;
closed-loop generation is a single chain from the root; both are just node
tables (see :mod:`fgkin_robots.mtrnn.network`).

**Schedule.** The rows are sorted into *waves* and *groups*
(:func:`fgkin_robots.mtrnn.network.schedule`): a wave is every node with the same
number of fed-back steps behind it (open-loop training: the teacher-forced chains,
then the first, second, ... branch step of every state), a group the nodes of a wave
at the same step. All nodes of a group advance together by one matrix product
``C_parent @ W.T`` (the 9 sequences' states at one time step; a whole branch step
in one product); the input products ``XIN @ Win.T`` and the output products
``C_fast @ Wout.T`` of a whole wave are one matrix product each (by BLAS), since
the inputs of a wave read only the outputs of earlier waves. The backward pass walks
waves and groups in reverse with the transposed products, each node gathering its
gradient from its children (no accumulator zeroed first); the weight gradients are
sums of outer products over all nodes, one matrix product each at the end. Every
product runs in blocks of 128 rows against C-contiguous weights (:func:`_mm`,
:func:`_mm_tn`), the sizes for which OpenBLAS takes its small-matrix kernels. The
exponentials (softmax, tanh, re-encoding) run over whole blocks through
:func:`exp_block`, a branch-free exponential the compiler vectorises.

**Work not done twice.** Two children of one parent need the same recurrent drive
``W c_parent`` (open-loop training: the next chain state and the first step of the
branch that starts there): a group whose nodes all have an earlier sibling reuses its
drive (``own``, :func:`fgkin_robots.mtrnn.network.sharing`) instead of a product, and
the backward pass adds the sibling's ``A`` to its owner's before the owner's products
(``A @ W`` and the ``W`` gradient are linear in ``A``). The output biases are a last
column of the output product (the fast activations carry a constant 1 there), which
also gives their gradient from the ``Wout`` gradient's product. The output softmax is
shifted per dimension by a bound on its logits taken from the weights
(:func:`_out_weights`): no exponential can overflow, without a maximum per row; the rare
group whose logits lie so far below the bound that its sum would lose precision is
redone minus its own maximum (:func:`_output_rows`).

Shapes: ``N = nf + ns`` context units (fast first), ``I = D * K`` coded units.
``W`` (N, N) context -> context, ``Win`` (nf, I) input -> fast, ``b`` (N,),
``Wout`` (I, nf) fast -> output, ``bout`` (I,), ``u0`` (S, ns) learned slow
initial states, ``tau`` (N,) time constants. Per node (rows in schedule order):
``U``, ``C`` (n, N) potentials and activations, ``CP`` (n, N) the parent's
activations, ``RD`` (n, N) the recurrent drive ``W @ c_parent``, ``CF`` (n, nf + 1)
the fast activations and a 1, ``XIN``, ``Y`` (n, I). Per row of one wave (scratch
reused wave after wave, so that it stays in the cache: the backward pass does not read
it): ``DX`` (w, nf) the input drive ``Win @ x``, ``LOGY`` (w, I) the shifted output
logits, ``w`` the most rows of a wave.

**Passes over whole waves.** Element-wise work over rows of ``I`` = 110 entries pays
for every vector loop's start and scalar tail once per row, and the arrays of all
nodes (tens of MB in float64) do not stay in the cache. So the exponentials of the
output softmax and of the re-encoded inputs run over a whole wave's rows at once (one
long vector loop, the rows being contiguous), and only the per-group sums and
normalisation row by row.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import overload

from fgkin._numba import JIT

__all__ = ["forward", "backward", "A_OUT", "A_IN", "exp_block", "lists_by_key"]

A_OUT = 1.7159  # activation 1.7159 tanh(0.667 u)
A_IN = 0.667

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # ln 2 split in two (fdlibm): k * _LN2_HI is exact for |k| < 2**11
_LN2_LO = 1.90821492927058770002e-10
_EXP_MIN = -708.0  # exp(-708) = 3.3e-308, the smallest power we build from exponent bits
# float32: ln 2 = _LN2_HI32 + _LN2_LO32 with _LN2_HI32 = 355 / 512 (k * _LN2_HI32 exact for |k| < 2**15)
_LOG2E32 = np.float32(_LOG2E)
_LN2_HI32 = np.float32(0.693359375)
_LN2_LO32 = np.float32(-2.12194440e-4)
_EXP_MIN32 = np.float32(-87.0)  # exp(-87) = 1.6e-38, above float32's smallest normal number
#: numba's numpy error model: a float division is a plain division (no zero check, which kept the compiler from
#: vectorising loops that divide: tanh); every divisor here is positive by construction
_JIT = dict(JIT, error_model="numpy")
_K_PAPER = 11  # the paper's reference points per dimension: the row loops get it as a compile-time constant
_CHUNK = 256  # exp_block works in chunks that stay in the L1 cache with their powers of two


def _as(like, v):
    """``v`` as the float type of the array (or scalar) ``like`` (compiled by the overload below)."""
    return v


@overload(_as, inline="always")
def _as_ol(like, v):
    dt = like.dtype if isinstance(like, types.Array) else like
    if dt == types.float32:
        return lambda like, v: np.float32(v)
    return lambda like, v: np.float64(v)


def _span(like):
    """How far below a maximum exponentials stay safely normal in ``like``'s float type (700 or 80)."""
    return 700.0


@overload(_span, inline="always")
def _span_ol(like):
    if like.dtype == types.float32:
        return lambda like: np.float32(80.0)
    return lambda like: 700.0


def _powers(z, bits):
    """The scratch ``bits`` as integers of ``z``'s float width (int64 for float64, int32 for float32)."""
    return bits


@overload(_powers, inline="always")
def _powers_ol(z, bits):
    if z.dtype == types.float32:
        return lambda z, bits: bits.view(np.int32)
    return lambda z, bits: bits


def _exp_reduced(x):
    """``(p, e)``: ``exp(x) = p * 2**k`` with ``e`` the bits of the float ``2**k`` (x <= 0)."""
    return x, 0


@overload(_exp_reduced, inline="always")
def _exp_reduced_ol(x):
    if x == types.float32:
        def impl32(x):
            # degree-7 Taylor polynomial on |r| <= ln 2 / 2: truncation error below 6e-9 relative
            x = x if x > _EXP_MIN32 else _EXP_MIN32
            k = np.floor(x * _LOG2E32 + np.float32(0.5))
            r = (x - k * _LN2_HI32) - k * _LN2_LO32
            p = np.float32(1.0 / 5040.0)
            p = p * r + np.float32(1.0 / 720.0)
            p = p * r + np.float32(1.0 / 120.0)
            p = p * r + np.float32(1.0 / 24.0)
            p = p * r + np.float32(1.0 / 6.0)
            p = p * r + np.float32(0.5)
            p = p * r + np.float32(1.0)
            p = p * r + np.float32(1.0)
            return p, (np.int32(k) + np.int32(127)) << np.int32(23)
        return impl32

    def impl64(x):
        # degree-13 Taylor polynomial on |r| <= ln 2 / 2: truncation error below 5e-18 relative
        x = x if x > _EXP_MIN else _EXP_MIN
        k = np.floor(x * _LOG2E + 0.5)
        r = (x - k * _LN2_HI) - k * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        return p, (np.int64(k) + 1023) << 52
    return impl64


def _scale_view(e):
    """The integer scratch ``e`` read as floats of its width."""
    return e


@overload(_scale_view, inline="always")
def _scale_view_ol(e):
    if e.dtype == types.int32:
        return lambda e: e.view(np.float32)
    return lambda e: e.view(np.float64)


@njit(**_JIT)
def exp_block(z, bits):
    """``z[:] = exp(z[:])`` for a 1-d contiguous ``z`` with every entry <= 0 (``bits``: int64 scratch,
    at least ``min(len(z), 256)`` long).

    Range reduction ``x = k ln 2 + r`` (``|r| <= ln 2 / 2``), a Taylor polynomial for ``exp(r)``
    (float64: degree 13, truncation error below 5e-18 relative; float32: degree 7, below 6e-9) and
    ``2**k`` assembled in the exponent bits: relative error a few units in the last place, like the C
    library's ``exp``, but written without branches or calls, so that the loop runs in SIMD registers,
    in float32 lanes for float32 data. Chunks of 256 entries keep the powers of two in the L1 cache.
    Arguments below -708 (float32: -87) give exp(-708) = 3.3e-308 (exp(-87) = 1.6e-38) instead of a
    smaller number (all callers normalise by a sum that includes exp(0) = 1, or compute tanh from it).

    Parameters
    ----------
    z : ndarray of float64 or float32, shape (n,)
        Contiguous arguments, all <= 0; overwritten in place with their exponentials.
    bits : ndarray of int64, shape (m,), m >= min(n, 256)
        Scratch for the powers of two.
    """
    n = z.shape[0]
    pw = _powers(z, bits)
    scale = _scale_view(pw)
    for o in range(0, n, _CHUNK):
        m = min(_CHUNK, n - o)
        zc = z[o:o + m]
        for i in range(m):
            p, e = _exp_reduced(zc[i])
            zc[i] = p
            pw[i] = e
        for i in range(m):
            zc[i] *= scale[i]


@njit(**_JIT)
def _exp_to(z, y, bits):
    """``y[:] = exp(z[:])`` for 1-d contiguous, non-overlapping ``z`` and ``y`` of one length: :func:`exp_block`
    with a separate output (no copy first; in place, ``exp_block`` itself). The loop is written twice on
    purpose: ``exp_block`` as ``_exp_to(z, z, bits)`` ran 3-6x slower (the two views of one array kept the
    compiler from vectorising)."""
    n = z.shape[0]
    pw = _powers(z, bits)
    scale = _scale_view(pw)
    for o in range(0, n, _CHUNK):
        m = min(_CHUNK, n - o)
        zc = z[o:o + m]
        yc = y[o:o + m]
        for i in range(m):
            p, e = _exp_reduced(zc[i])
            yc[i] = p
            pw[i] = e
        for i in range(m):
            yc[i] *= scale[i]


#: Rows per matrix product: the products run in blocks of this many rows, each small enough for OpenBLAS's
#: small-matrix kernels (no packing of the operands, no zeroing of the output first). With the weights as
#: C-contiguous copies rather than transposed views, each of the nine products of an epoch of the paper's
#: network measured 1.2-1.5x faster in float64 and 1.1-1.4x in float32 than as one product over all rows
#: (``benchmarks/bench_mtrnn_products.py``; OpenBLAS's SkylakeX kernels, this machine's)
_ROWS = 128


@njit(**_JIT)
def _mm(a, b, out):
    """``out = a @ b`` (2-d, ``a`` and ``out`` C-contiguous rows, ``b`` C- or F-contiguous), in blocks of
    :data:`_ROWS` rows."""
    n = a.shape[0]
    for o in range(0, n, _ROWS):
        e = min(n, o + _ROWS)
        np.dot(a[o:e], b, out[o:e])


@njit(**_JIT)
def _mm_tn(a, b, out, tmp, add):
    """``out = a.T @ b`` (or ``out += a.T @ b`` if ``add``), the sum over rows taken in blocks of
    :data:`_ROWS` rows (``tmp``: scratch of ``out``'s shape)."""
    n = a.shape[0]
    for o in range(0, n, _ROWS):
        e = min(n, o + _ROWS)
        if not add:
            np.dot(a[o:e].T, b[o:e], out)
            add = True
        else:
            np.dot(a[o:e].T, b[o:e], tmp)
            out += tmp
    if not add:
        out[:, :] = 0.0


@njit(**_JIT)
def _activate(U, C, bits):
    """C = 1.7159 tanh(0.667 U) over 1-d contiguous blocks, ``tanh(|x|) = (1 - e) / (1 + e)``, ``e = exp(-2 |x|)``:
    the exponential of :func:`exp_block` written out, so that each chunk takes two passes (the reduced
    exponential and its power of two; then the scale and the quotient)."""
    n = U.shape[0]
    m2a = _as(U, -2.0 * A_IN)
    aout = _as(U, A_OUT)
    one = _as(U, 1.0)
    zero = _as(U, 0.0)
    pw = _powers(U, bits)
    scale = _scale_view(pw)
    for o in range(0, n, _CHUNK):
        m = min(_CHUNK, n - o)
        uc = U[o:o + m]
        cc = C[o:o + m]
        for i in range(m):
            p, e = _exp_reduced(m2a * abs(uc[i]))
            cc[i] = p
            pw[i] = e
        for i in range(m):
            e = cc[i] * scale[i]
            th = aout * (one - e) / (one + e)
            cc[i] = th if uc[i] >= zero else -th


def _tiny_safe(like):
    """Below this sum of exponentials (exp(-525), float32 exp(-60)) a group of the output softmax is redone
    minus its own maximum: above it, arguments clamped by :func:`exp_block` (below -708, resp. -87) weigh
    less than 1e-11 of the sum."""
    return 1e-228


@overload(_tiny_safe, inline="always")
def _tiny_safe_ol(like):
    if like.dtype == types.float32:
        return lambda like: np.float32(8.7e-27)
    return lambda like: 1e-228


@njit(**_JIT)
def _out_weights(Wout, bout, D, K, WS):
    """``WS = [Wout | bout - h]``: the output weights with the biases as a last column (the fast
    activations carry a constant 1 there), the biases shifted per dimension by ``h_d``, the largest
    logit group ``d`` can reach: ``max_i (bout_i + R_i)`` with ``R_i = 1.7159 sum_j |Wout_ij|``
    (``|c| <= 1.7159``). Every shifted logit is then <= 0 (up to rounding): no exponential overflows,
    whatever the activations, without a maximum per row."""
    n_in, nf = Wout.shape
    h = np.empty(D)
    for d in range(D):
        hi = -np.inf
        for j in range(K):
            i = d * K + j
            r = 0.0
            for q in range(nf):
                r += abs(float(Wout[i, q]))
            hi = max(hi, float(bout[i]) + A_OUT * r)
        h[d] = hi
    for i in range(n_in):
        for q in range(nf):
            WS[i, q] = Wout[i, q]
        WS[i, nf] = bout[i] - h[i // K]


@njit(inline="always", **_JIT)
def _output_rows(r0, r1, LOGY, Y, X, logX, tgt, D, K, bits, dZ):
    """The rows r0:r1 of :func:`_outputs_shifted`, whose exponentials ``Y[r] = exp(LOGY[r - r0])`` of the
    shifted logits are already taken: each row becomes the softmax per group and is scored. A group whose
    exponentials sum to less than :func:`_tiny_safe` (its logits far below the bound) is redone minus its own
    maximum. The rows are read by index, not as views, and the row loop lives here rather than around a
    call: a view per row, or an inlined call per row, cost a few atomic reference-count updates each (about
    30,000 an epoch), which added up to several per cent of it."""
    n_in = D * K
    one = _as(LOGY, 1.0)
    tiny = _tiny_safe(LOGY)
    grad = dZ.shape[0] > 0
    loss = 0.0
    for r in range(r0, r1):
        q = r - r0
        # sum_d log s_d as the log of their product (one logarithm per row; the product in float64,
        # logged and restarted below 1e-60: s_d >= 1e-228, so it never leaves the normal range)
        c = 0.0
        prod = 1.0
        for d in range(D):
            d0 = d * K
            sd = Y[r, d0]
            for j in range(1, K):
                sd += Y[r, d0 + j]
            if sd < tiny:
                m = LOGY[q, d0]
                for j in range(1, K):
                    m = max(m, LOGY[q, d0 + j])
                for j in range(K):
                    Y[r, d0 + j] = LOGY[q, d0 + j] - m
                exp_block(Y[r, d0:d0 + K], bits)
                sd = Y[r, d0]
                for j in range(1, K):
                    sd += Y[r, d0 + j]
                c += float(m)
            prod *= float(sd)
            if prod < 1e-60:
                c += np.log(prod)
                prod = 1.0
            inv = one / sd
            for j in range(K):
                Y[r, d0 + j] *= inv
        c += np.log(prod)
        t = tgt[r]
        if t >= 0:
            acc = 0.0
            if grad:
                for i in range(n_in):
                    xi = X[t, i]
                    acc += float(xi) * (float(logX[t, i]) - float(LOGY[q, i]))
                    dZ[r, i] = Y[r, i] - xi
            else:
                for i in range(n_in):
                    acc += float(X[t, i]) * (float(logX[t, i]) - float(LOGY[q, i]))
            loss += acc + c
        elif grad:
            for i in range(n_in):
                dZ[r, i] = 0.0
    return loss


@njit(**_JIT)
def _outputs_shifted(r0, r1, LOGY, Y, X, logX, tgt, D, K, bits, dZ):
    """Rows 0:r1 - r0 of the logits LOGY (the wave's scratch), shifted by :func:`_out_weights` (all <= 0),
    give Y[r0:r1], their softmax per K-group (Eqs. 6-7), without a maximum per row; LOGY keeps the shifted
    logits. Returns the rows' KL loss against their targets (Eq. 8), ``sum x (log x - z) + sum_d log s_d``
    (each target group sums to 1), accumulated in float64. If ``dZ`` has rows, its rows r0:r1 become the
    loss gradient with respect to the logits, ``y - x`` (0 for rows not scored), while the row is in the
    cache. The exponentials of all rows are taken at once (one long vector loop, the rows being contiguous),
    the group sums and the normalisation row by row (:func:`_output_rows`; with the paper's K = 11 a
    compile-time constant)."""
    _exp_to(LOGY[:r1 - r0].reshape(-1), Y[r0:r1].reshape(-1), bits)
    if K == _K_PAPER:
        return _output_rows(r0, r1, LOGY, Y, X, logX, tgt, D, _K_PAPER, bits, dZ)
    return _output_rows(r0, r1, LOGY, Y, X, logX, tgt, D, K, bits, dZ)


@njit(**_JIT)
def lists_by_key(key, n_keys):
    """Linked lists of the positions of each key: ``first[k]`` is the first ``i`` with ``key[i] == k`` and
    ``nxt[i]`` the next position with the same key (-1 ends a list; negative keys are in no list).

    Parameters
    ----------
    key : ndarray of int64, shape (n,)
        A key per position (e.g. each node's parent), below ``n_keys``.
    n_keys : int
        Number of keys.

    Returns
    -------
    first : ndarray of int64, shape (n_keys,)
    nxt : ndarray of int64, shape (n,)
    """
    first = np.full(n_keys, -1, np.int64)
    nxt = np.full(key.shape[0], -1, np.int64)
    for i in range(key.shape[0] - 1, -1, -1):
        k = key[i]
        if k >= 0:
            nxt[i] = first[k]
            first[k] = i
    return first, nxt


@njit(**_JIT)
def _closed_dims(closed):
    nc = 0
    for d in range(closed.shape[0]):
        nc += closed[d] != 0
    cl = np.empty(nc, np.int64)
    k = 0
    for d in range(closed.shape[0]):
        if closed[d]:
            cl[k] = d
            k += 1
    return cl


@njit(inline="always", **_JIT)
def _encode_args(XIN, n, Y, p, logX, r, closed, rf, isig, shift, D, K):
    """One fed-back row ``XIN[n]`` of :func:`_encode_inputs` in log space: for the closed dimensions the
    softmax arguments of the expectation of the parent's output ``Y[p]``, for the others the log code
    ``logX[r]`` of the data (exponentiated afterwards, with the rest of the wave). Rows by index, not as
    views (see :func:`_output_rows`)."""
    for d in range(D):
        d0 = d * K
        if closed[d]:
            v = Y[p, d0] * rf[0]
            for j in range(1, K):
                v += Y[p, d0 + j] * rf[j]
            # -(k_j - v)^2 / sigma >= -4 / sigma (|k_j - v| <= 2); shifted by the maximum only
            # if that bound could underflow
            for j in range(K):
                XIN[n, d0 + j] = -(rf[j] - v) * (rf[j] - v) * isig
            if shift:
                m = XIN[n, d0]
                for j in range(1, K):
                    m = max(m, XIN[n, d0 + j])
                for j in range(K):
                    XIN[n, d0 + j] -= m
        else:
            for j in range(K):
                XIN[n, d0 + j] = logX[r, d0 + j]


@njit(inline="always", **_JIT)
def _encode_norm(XIN, n, closed, D, K):
    """One fed-back row ``XIN[n]`` of :func:`_encode_inputs` after its exponentials: each closed dimension
    divided by its sum (the softmax transform)."""
    for d in range(D):
        if closed[d]:
            d0 = d * K
            s = XIN[n, d0]
            for j in range(1, K):
                s += XIN[n, d0 + j]
            inv = _as(s, 1.0) / s
            for j in range(K):
                XIN[n, d0 + j] *= inv


@njit(**_JIT)
def _encode_inputs(r0, r1, parent, in_row, X, logX, Y, XIN, fb, closed, refs, sigma, D, K, bits):
    """Fill XIN[r0:r1] (the rows of one wave): the demonstration row ``in_row[n]``, or for fed-back
    closed dimensions the softmax code of the expectation of the parent's output Y[p] (inverse softmax
    transform, then softmax transform). The fed-back rows are written in log space (log codes of the data,
    softmax arguments of the re-encoded values, :func:`_encode_args`), exponentiated a run of consecutive
    fed-back rows at a time (one long vector loop) and normalised (:func:`_encode_norm`). With the paper's
    K = 11 reference points the rows run with K a compile-time constant (their loops unrolled)."""
    n_in = D * K
    isig = _as(XIN, 1.0 / sigma)
    rf = refs.astype(XIN.dtype)
    shift = 4.0 * isig > _span(XIN)
    for n in range(r0, r1):
        r = in_row[n]
        if parent[n] < 0:
            for j in range(n_in):
                XIN[n, j] = 0.0
        elif not fb[n]:
            for j in range(n_in):
                XIN[n, j] = X[r, j]
        elif K == _K_PAPER:
            _encode_args(XIN, n, Y, parent[n], logX, r, closed, rf, isig, shift, D, _K_PAPER)
        else:
            _encode_args(XIN, n, Y, parent[n], logX, r, closed, rf, isig, shift, D, K)
    n = r0
    while n < r1:
        if not fb[n]:
            n += 1
            continue
        e = n + 1
        while e < r1 and fb[e]:
            e += 1
        exp_block(XIN[n:e].reshape(-1), bits)
        for q in range(n, e):
            if K == _K_PAPER:
                _encode_norm(XIN, q, closed, D, _K_PAPER)
            else:
                _encode_norm(XIN, q, closed, D, K)
        n = e


@njit(inline="always", **_JIT)
def _reencode_grad(yp, xn, dxq, dzp, cl, rf, two_isig, K):
    """Backward of one fed-back row's re-encoding: the gradient ``dxq`` of its closed inputs ``xn``
    (``cl``: their dimensions, ``dxq`` packed per closed dimension) onto the parent's logits ``dzp``."""
    nc = cl.shape[0]
    for c in range(nc):
        d0 = cl[c] * K
        e0 = c * K
        # v = sum_j y_j k_j (two partial sums: shorter dependency chains)
        va = yp[d0] * rf[0]
        vb = _as(va, 0.0)
        for j in range(1, K - 1, 2):
            va += yp[d0 + j] * rf[j]
            vb += yp[d0 + j + 1] * rf[j + 1]
        if K % 2 == 0:
            va += yp[d0 + K - 1] * rf[K - 1]
        v = va + vb
        # x'_j = softmax_j(-(k_j - v)^2 / sigma): dx'_j/dv = x'_j (g_j - sum_m x'_m g_m) with
        # g_j = 2 (k_j - v) / sigma: dL/dv = (2 / sigma) (sum_j dx_j x_j k_j - sum_j x_j k_j sum_j dx_j x_j)
        # (the terms in v cancel, the x'_j summing to 1): three independent sums, none waiting for v
        a1 = _as(va, 0.0)
        b1 = _as(va, 0.0)
        s3 = _as(va, 0.0)
        for j in range(K):
            xk = xn[d0 + j]
            gx = dxq[e0 + j] * xk
            a1 += xk * rf[j]
            b1 += gx * rf[j]
            s3 += gx
        dv = (b1 - a1 * s3) * two_isig
        # v = sum_j y_j k_j, y = softmax(z): dv/dz_j = y_j (k_j - v)
        for j in range(K):
            dzp[d0 + j] += dv * yp[d0 + j] * (rf[j] - v)


@njit(**_JIT)
def forward(W, Win, b, Wout, bout, u0, tau, refs, sigma, D, K, nf, X, logX,
            parent, in_row, fb, tgt, seq, closed, waves, groups, own, share_first, share_next,
            U, C, CP, CF, DX, RD, XIN, LOGY, Y, dZ):
    """Run every node, wave by wave; fill U, C, CP, CF, RD (the recurrent drive), XIN, Y; return the
    summed KL loss.

    Parameters
    ----------
    W : ndarray of float, shape (N, N)
        Context -> context weights (fast units first, then slow); ``float`` is the batch's float type
        (float64 or float32) throughout.
    Win : ndarray of float, shape (nf, I)
        Input -> fast-unit weights.
    b : ndarray of float, shape (N,)
        Context-unit biases.
    Wout : ndarray of float, shape (I, nf)
        Fast-unit -> output weights.
    bout : ndarray of float, shape (I,)
        Output biases.
    u0 : ndarray of float, shape (S, ns)
        Learned initial potentials of the slow units, one row per sequence (``ns = N - nf``).
    tau : ndarray of float, shape (N,)
        Time constant of every context unit (steps).
    refs : ndarray of float64, shape (K,)
        Reference points of the softmax code, ``linspace(-1, 1, K)``.
    sigma : float
        Width of the softmax code.
    D, K, nf : int
        Data dimensions, reference points per dimension (``I = D * K``) and fast context units.
    X, logX : ndarray of float, shape (rows, I)
        The softmax-coded demonstration rows and their logs.
    parent, in_row, tgt, seq : ndarray of int64, shape (n,)
        The node table in schedule order: parent row (-1 for a root), input data row, target data row
        (-1: not scored) and sequence index of every node.
    fb : ndarray of uint8, shape (n,)
        Whether a node's closed dimensions take the re-encoded prediction of its parent (0 for a root,
        which has none: :func:`~fgkin_robots.mtrnn.network.make_batch` clears it).
    closed : ndarray of uint8, shape (D,)
        Dimensions fed back where ``fb`` is set.
    waves, groups : ndarray of int64
        Boundaries of the schedule (:func:`fgkin_robots.mtrnn.network.schedule`): groups
        ``waves[w]:waves[w + 1]`` form wave ``w``, rows ``groups[g]:groups[g + 1]`` group ``g``.
    own, share_first, share_next : ndarray of int64, shape (n,)
        Shared recurrent drives (:func:`fgkin_robots.mtrnn.network.sharing`): ``own[n] >= 0`` is an
        earlier row with the same parent whose drive ``W c_parent`` node ``n`` reuses (every node of
        its group has one); ``share_first`` / ``share_next`` list, per row, the rows that reuse its
        drive (-1 ends a list; read by :func:`backward`).
    U, C, CP : ndarray of float, shape (n, N)
        Output, written in place: potentials, activations and the parent's activations of each node
        (CP not written for the rows that reuse a drive).
    CF : ndarray of float, shape (n, nf + 1)
        Output, written in place: fast activations, and a last column of ones (left as it is).
    DX : ndarray of float, shape (w, nf)
        Scratch, overwritten: the input drive ``Win @ x`` of the rows of one wave (``w``: the most
        rows of a wave, ``max(groups[waves[1:]] - groups[waves[:-1]])``).
    RD : ndarray of float, shape (n, N)
        Output, written in place: the recurrent drive ``W @ c_parent`` (not for roots and the rows
        that reuse one).
    XIN, Y : ndarray of float, shape (n, I)
        Output, written in place: coded input and softmax output of each node.
    LOGY : ndarray of float, shape (w, I)
        Scratch, overwritten: the (shifted) output logits of the rows of one wave.
    dZ : ndarray of float, shape (n, I) or (0, I)
        Output, written in place if it has rows: the loss gradient with respect to the output logits
        (``Y - X[tgt]``, 0 where not scored), where :func:`backward` starts from.

    Returns
    -------
    float
        The KL loss of Eq. 8 summed over the scored nodes (``tgt >= 0``).
    """
    N = W.shape[0]
    n_waves = waves.shape[0] - 1
    bits = np.empty(_CHUNK, np.int64)
    decay = (1.0 - 1.0 / tau).astype(W.dtype)
    itau = (1.0 / tau).astype(W.dtype)
    WS = np.empty((D * K, nf + 1), W.dtype)
    _out_weights(Wout, bout, D, K, WS)
    # the transposed weights as C-contiguous copies: a product with a transposed view runs through
    # OpenBLAS's packing kernels, one with a C-contiguous matrix through its small-matrix kernels
    WT, WinT, WST = np.ascontiguousarray(W.T), np.ascontiguousarray(Win.T), np.ascontiguousarray(WS.T)
    loss = 0.0
    for w in range(n_waves):
        g0, g1 = waves[w], waves[w + 1]
        r0, r1 = groups[g0], groups[g1]
        # the inputs of the whole wave (a fed-back input reads the output of a parent in an earlier wave)
        _encode_inputs(r0, r1, parent, in_row, X, logX, Y, XIN, fb, closed, refs, sigma, D, K, bits)
        _mm(XIN[r0:r1], WinT, DX[:r1 - r0])
        for g in range(g0, g1):
            a, e = groups[g], groups[g + 1]
            if parent[a] < 0:
                # the roots: fast units 0, slow units the sequence's learned initial state
                for n in range(a, e):
                    for i in range(nf):
                        U[n, i] = 0.0
                    for i in range(nf, N):
                        U[n, i] = u0[seq[n], i - nf]
                    for i in range(N):
                        CP[n, i] = 0.0
                _activate(U[a:e].reshape(-1), C[a:e].reshape(-1), bits)
                continue
            if own[a] < 0:
                for n in range(a, e):
                    p = parent[n]
                    for i in range(N):
                        CP[n, i] = C[p, i]
                _mm(CP[a:e], WT, RD[a:e])
            # Eq. 2: u' = (1 - 1/tau) u + (W c + Win x + b) / tau (W c: the node's own drive, or that of
            # an earlier child of the same parent)
            for n in range(a, e):
                p = parent[n]
                o = own[n] if own[n] >= 0 else n
                for i in range(nf):
                    U[n, i] = decay[i] * U[p, i] + itau[i] * (RD[o, i] + DX[n - r0, i] + b[i])
                for i in range(nf, N):
                    U[n, i] = decay[i] * U[p, i] + itau[i] * (RD[o, i] + b[i])
            _activate(U[a:e].reshape(-1), C[a:e].reshape(-1), bits)
        # Eqs. 6-7: a softmax per dimension over the fast units (biases as the column of ones)
        for n in range(r0, r1):
            for i in range(nf):
                CF[n, i] = C[n, i]
        _mm(CF[r0:r1], WST, LOGY[:r1 - r0])
        loss += _outputs_shifted(r0, r1, LOGY, Y, X, logX, tgt, D, K, bits, dZ)
    return loss


@njit(**_JIT)
def backward(W, Win, b, Wout, bout, u0, tau, refs, sigma, D, K, nf, X, logX,
             parent, in_row, fb, tgt, seq, closed, waves, groups, own, share_first, share_next,
             U, C, CP, CF, DX, RD, XIN, LOGY, Y, dZ, gW, gWin, gb, gWout, gbout, gu0, dU, dC, A, AF):
    """Back-propagate the loss of :func:`forward` (run first, same arguments) wave by wave, from the
    last to the first, and write the gradient into gW, gWin, gb, gWout, gbout, gu0 (overwritten).

    Scratch, (n, N): ``dU`` (loss gradient with respect to the potentials), ``A = dU / tau`` (the drives
    of Eq. 2; ``AF`` its fast part) and ``dC``, what a node passes to its parent's activations
    (``A @ W``); ``dZ`` (the output logits) starts from what :func:`forward` wrote into it. Each node
    gathers its gradient from its children (they lie in later groups), so no array is zeroed first.
    Children that reuse a drive (``own``) add their ``A`` to its owner's before the owner's product with
    ``W`` (the products are linear in ``A``, and both have the same parent).

    Parameters
    ----------
    W, Win, b, Wout, bout, u0, tau, refs, sigma, D, K, nf, X, logX : ndarray, float or int
        The network's parameters, constants and coded data, as for :func:`forward`.
    parent, in_row, fb, tgt, seq, closed, waves, groups, own, share_first, share_next : ndarray of int64 or uint8
        The node table, schedule and shared drives, as for :func:`forward`.
    U, C, CP, CF, RD, XIN, Y : ndarray of float
        The node states as :func:`forward` left them (read only).
    DX, LOGY : ndarray of float
        :func:`forward`'s per-wave scratch (not read: passed so that both kernels take the same arguments).
    dZ : ndarray of float, shape (n, I)
        As :func:`forward` left it (``Y - X[tgt]``); overwritten with the gradients with respect to the
        output logits.
    gW, gWin, gb, gWout, gbout, gu0 : ndarray of float
        Output, overwritten: the loss gradient with respect to ``W``, ``Win``, ``b``, ``Wout``, ``bout``
        and ``u0``, each of its parameter's shape.
    dU, dC, A : ndarray of float, shape (n, N)
        Scratch, overwritten: gradients with respect to the potentials, to the parent's activations
        (for the rows with their own drive product) and to the drives.
    AF : ndarray of float, shape (n, nf)
        Scratch, overwritten: the fast part of ``A``.
    """
    N = W.shape[0]
    n_in = D * K
    n_waves = waves.shape[0] - 1
    n_nodes = parent.shape[0]
    max_w = 1
    for w in range(n_waves):
        max_w = max(max_w, groups[waves[w + 1]] - groups[waves[w]])
    dcf = np.empty((max_w, nf), W.dtype)
    decay = (1.0 - 1.0 / tau).astype(W.dtype)
    itau = (1.0 / tau).astype(W.dtype)
    rf = refs.astype(W.dtype)
    cl = _closed_dims(closed)
    nc = cl.shape[0]
    # the input weights of the closed dimensions (the others' input gradient is not needed)
    WinC = np.empty((nf, nc * K), W.dtype)
    for q in range(nf):
        for c in range(nc):
            for j in range(K):
                WinC[q, c * K + j] = Win[q, cl[c] * K + j]
    dx = np.empty((max_w, nc * K), W.dtype)
    fp_a = _as(W, A_IN * A_OUT)
    fp_b = _as(W, A_IN / A_OUT)
    two_isig = _as(W, 2.0 / sigma)
    gu0[:, :] = 0.0
    gb[:] = 0.0
    # the children of every node (a list per node, in schedule order): each node gathers its
    # gradient from them once they are done (they lie in later groups)
    child_first, child_next = lists_by_key(parent, n_nodes)
    sc = np.empty(N, W.dtype)  # a node's gradient with respect to its activations
    su = np.empty(N, W.dtype)  # the sum of its children's dU
    for w in range(n_waves - 1, -1, -1):
        g0, g1 = waves[w], waves[w + 1]
        r0, r1 = groups[g0], groups[g1]
        # the output logits of this wave are complete (its children, in later waves, have added theirs);
        # d loss / d logits starts as softmax - target (each dimension's target sums to 1), written by the
        # forward pass
        _mm(dZ[r0:r1], Wout, dcf[:r1 - r0])
        for g in range(g1 - 1, g0 - 1, -1):
            a, e = groups[g], groups[g + 1]
            root = parent[a] < 0
            for n in range(a, e):
                # d loss / d c_n: the output's (fast units) and the children's own products (dC[c] =
                # A[c] @ W); d loss / d u_n: that through f'(u) = 0.667 * 1.7159 (1 - tanh^2) =
                # 0.667 (1.7159 - c^2 / 1.7159), plus (1 - 1/tau) times the children's dU
                q = n - r0
                for i in range(nf):
                    sc[i] = dcf[q, i]
                    su[i] = 0.0
                for i in range(nf, N):
                    sc[i] = 0.0
                    su[i] = 0.0
                ch = child_first[n]
                while ch >= 0:
                    if own[ch] < 0:
                        for i in range(N):
                            sc[i] += dC[ch, i]
                    for i in range(N):
                        su[i] += dU[ch, i]
                    ch = child_next[ch]
                for i in range(N):
                    dU[n, i] = decay[i] * su[i] + sc[i] * (fp_a - fp_b * C[n, i] * C[n, i])
                if root:
                    # the initial-state gradient (the fast initial states are fixed at 0); roots have no
                    # drive (A = 0)
                    for i in range(N):
                        A[n, i] = 0.0
                    for i in range(nf):
                        AF[n, i] = 0.0
                    for i in range(nf, N):
                        gu0[seq[n], i - nf] += dU[n, i]
                    continue
                # A = dU / tau: the gradient with respect to the drive of Eq. 2
                for i in range(N):
                    A[n, i] = dU[n, i] * itau[i]
                    gb[i] += A[n, i]
                for i in range(nf):
                    AF[n, i] = A[n, i]
            if root or own[a] >= 0:
                # roots have no drive; a drive reused from an earlier child of the same parent: its
                # owner's product carries this A
                continue
            for n in range(a, e):
                s = share_first[n]
                while s >= 0:
                    for i in range(N):
                        A[n, i] += A[s, i]
                    s = share_next[s]
            # what the group's nodes pass to their parents' activations
            _mm(A[a:e], W, dC[a:e])
        has_fb = False
        for n in range(r0, r1):
            if fb[n]:
                has_fb = True
                break
        if not has_fb or nc == 0:
            continue
        _mm(AF[r0:r1], WinC, dx[:r1 - r0])
        for n in range(r0, r1):
            if not fb[n]:
                continue
            q = n - r0
            p = parent[n]
            yp, xn, dxq, dzp = Y[p], XIN[n], dx[q], dZ[p]
            if K == _K_PAPER:
                _reencode_grad(yp, xn, dxq, dzp, cl, rf, two_isig, _K_PAPER)
            else:
                _reencode_grad(yp, xn, dxq, dzp, cl, rf, two_isig, K)
    # weight gradients: sums over nodes of outer products (over the rows with their own drive; the
    # rows that reuse one added their A to it; roots have A = 0)
    gW[:, :] = 0.0
    tmp = np.empty((N, N), W.dtype)
    n_groups = groups.shape[0] - 1
    g = 0
    while g < n_groups:
        if parent[groups[g]] < 0 or own[groups[g]] >= 0:
            g += 1
            continue
        h = g
        while h < n_groups and parent[groups[h]] >= 0 and own[groups[h]] < 0:
            h += 1
        a, e = groups[g], groups[h]
        _mm_tn(A[a:e], CP[a:e], gW, tmp, True)
        g = h
    _mm_tn(AF, XIN, gWin, np.empty((nf, n_in), W.dtype), False)
    gwo = np.empty((n_in, nf + 1), W.dtype)
    _mm_tn(dZ, CF, gwo, np.empty((n_in, nf + 1), W.dtype), False)
    for i in range(n_in):
        for q in range(nf):
            gWout[i, q] = gwo[i, q]
        gbout[i] = gwo[i, nf]
