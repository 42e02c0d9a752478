"""MTRNN: softmax coding, the numba forward pass against a plain-numpy twin, BPTT against finite differences."""

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.mtrnn import coding
from fgkin_robots.mtrnn.network import (
    Layout,
    closed_loop_nodes,
    init_params,
    loss,
    loss_and_grad,
    make_batch,
    open_loop_nodes,
)


# ----------------------------------------------------------- numpy reference
def _f(u):
    return 1.7159 * np.tanh(0.667 * u)


def _log_softmax_groups(a, K):
    a = a.reshape(-1, K)
    a = a - a.max(axis=1, keepdims=True)
    return (a - np.log(np.exp(a).sum(axis=1, keepdims=True))).ravel()


def numpy_run(p, tau, sigma, K, nf, z, closed, u0, mode, horizon=5):
    """Plain-numpy MTRNN on one sequence of coded values z (T, D), written from the
    equations without the node tables: returns (loss, list of output codes).

    mode "open": teacher-forced, and from every state ``horizon - 1`` extra steps
    feeding back the prediction of the closed dimensions; "closed": one run from
    the initial state fed back from t = 1."""
    refs = np.linspace(-1, 1, K)
    T, D = z.shape
    logX = coding.log_encode(z, K, sigma)
    X = np.exp(logX)

    def step(u, c, x):
        inp = p["W"] @ c + p["b"]
        inp[:nf] += p["Win"] @ x
        u = (1 - 1 / tau) * u + inp / tau
        c = _f(u)
        logy = _log_softmax_groups(p["Wout"] @ c[:nf] + p["bout"], K)
        return u, c, logy

    def feedback(logy, t):
        x = X[t].copy()
        zz = np.exp(logy).reshape(D, K) @ refs
        for d in range(D):
            if closed[d]:
                x[d * K:(d + 1) * K] = coding.encode(zz[None, d:d + 1], K, sigma)[0]
        return x

    def kl(t, logy):
        return float(np.sum(X[t] * (logX[t] - logy)))

    u = np.concatenate([np.zeros(nf), u0])
    c = _f(u)
    total, outs = 0.0, []
    if mode == "closed":
        x = X[0]
        for t in range(1, T):
            u, c, logy = step(u, c, x)
            total += kl(t, logy)
            outs.append(np.exp(logy))
            x = feedback(logy, t)
        return total, outs
    for t in range(T - 1):
        u, c, logy = step(u, c, X[t])
        total += kl(t + 1, logy)
        ub, cb, lb = u, c, logy
        for k in range(2, min(horizon, T - 1 - t) + 1):
            ub, cb, lb = step(ub, cb, feedback(lb, t + k - 1))
            total += kl(t + k, lb)
    return total, outs


def _small(seed, D=3, K=5, nf=4, ns=3, lengths=(7, 5)):
    rng = np.random.default_rng(seed)
    lay = Layout(D, K, nf, ns, len(lengths))
    theta = rng.uniform(-0.6, 0.6, lay.size)
    tau = np.concatenate([np.full(nf, 2.0), np.full(ns, 7.0)])
    z = [np.clip(np.cumsum(rng.normal(0, 0.3, (T, D)), axis=0), -1, 1) for T in lengths]
    closed = np.array([1, 0, 1][:D], np.uint8)
    return lay, theta, tau, z, closed


def _batch(lay, z, closed, mode, sigma, horizon=5, grad=True, dtype=np.float64):
    lengths = [len(a) for a in z]
    nodes = open_loop_nodes(lengths, horizon) if mode == "open" else closed_loop_nodes(lengths)
    logX = coding.log_encode(np.concatenate(z), lay.n_reference, sigma)
    return make_batch(lay, logX, nodes, closed, grad=grad, dtype=dtype)


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_numba_forward_matches_numpy_twin(mode):
    sigma = 0.3
    lay, theta, tau, z, closed = _small(1)
    b = _batch(lay, z, closed, mode, sigma, horizon=3)
    value = loss(lay, theta, tau, sigma, b)
    p = lay.unpack(theta)
    ref = sum(numpy_run(p, tau, sigma, lay.n_reference, lay.n_fast, zi, closed, p["u0"][s], mode, horizon=3)[0]
              for s, zi in enumerate(z))
    assert value == pytest.approx(ref, rel=1e-12)
    if mode == "closed":
        # the generated codes, node by node
        outs = numpy_run(p, tau, sigma, lay.n_reference, lay.n_fast, z[0], closed, p["u0"][0], mode)[1]
        np.testing.assert_allclose(b.Y[b.rows[1:len(z[0])]], np.array(outs), rtol=1e-12, atol=1e-15)


def _central_differences(lay, theta, tau, sigma, b, h=1e-5):
    """The loss gradient by central differences, one parameter at a time (the reference for the BPTT)."""
    fd = np.empty_like(theta)
    for i in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fd[i] = (loss(lay, tp, tau, sigma, b) - loss(lay, tm, tau, sigma, b)) / (2 * h)
    return fd


@pytest.mark.parametrize("mode, horizon", [("open", 3), ("open", 4), ("closed", 3)])
def test_bptt_gradient_matches_central_differences(mode, horizon):
    sigma = 0.3
    lay, theta, tau, z, closed = _small(2)
    b = _batch(lay, z, closed, mode, sigma, horizon=horizon)
    if mode == "open":  # the first branch steps reuse the recurrent drive of the next chain state
        assert (b.share[0] >= 0).any()
    _, g = loss_and_grad(lay, theta, tau, sigma, b)
    fd = _central_differences(lay, theta, tau, sigma, b)
    rel = np.linalg.norm(g - fd) / np.linalg.norm(fd)
    assert rel < 1e-6
    # every parameter group, including the learned initial states, carries a gradient and matches
    for name, sl in lay.slices().items():
        assert np.abs(fd[sl]).max() > 1e-6, name
        assert np.linalg.norm(g[sl] - fd[sl]) / np.linalg.norm(fd[sl]) < 1e-6, name


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_paper_reference_points_path_matches_numpy_twin_and_finite_differences(mode):
    # K = 11 (the paper's coding) runs the row loops with K as a compile-time constant: checked on its own
    sigma = 0.2
    lay, theta, tau, z, closed = _small(6, D=2, K=11, nf=3, ns=2, lengths=(6, 5))
    b = _batch(lay, z, closed, mode, sigma, horizon=3)
    p = lay.unpack(theta)
    ref = sum(numpy_run(p, tau, sigma, lay.n_reference, lay.n_fast, zi, closed, p["u0"][s], mode, horizon=3)[0]
              for s, zi in enumerate(z))
    assert loss(lay, theta, tau, sigma, b) == pytest.approx(ref, rel=1e-12)
    _, g = loss_and_grad(lay, theta, tau, sigma, b)
    fd = _central_differences(lay, theta, tau, sigma, b)
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) < 1e-6


def test_numba_forward_matches_numpy_twin_with_large_output_weights():
    # output weights so large that the logits' bound lies hundreds below some groups' logits: those
    # groups are redone minus their own maximum
    sigma = 0.3
    lay, theta, tau, z, closed = _small(4)
    p = lay.unpack(theta)
    p["Wout"] *= 400.0
    b = _batch(lay, z, closed, "open", sigma, horizon=3)
    value = loss(lay, theta, tau, sigma, b)
    # some groups' logits did lie more than 525 below the bound (their sums would have underflowed)
    K, nf = lay.n_reference, lay.n_fast
    h = np.max((p["bout"] + 1.7159 * np.abs(p["Wout"]).sum(axis=1)).reshape(-1, K), axis=1)
    shifted = b.C[:, :nf] @ p["Wout"].T + p["bout"] - np.repeat(h, K)
    assert (shifted.reshape(len(shifted), -1, K).max(axis=2) < -525).any()
    ref = sum(numpy_run(p, tau, sigma, lay.n_reference, lay.n_fast, zi, closed, p["u0"][s], "open", horizon=3)[0]
              for s, zi in enumerate(z))
    assert value == pytest.approx(ref, rel=1e-12)


def numpy_nodes(p, tau, sigma, K, nf, logX, nodes, closed):
    """Plain-numpy loss of any node table, node by node in table order (parents first), written from the
    equations: the reference for tables the open- and closed-loop twin above does not cover."""
    parent, in_row, fb, tgt, seq = nodes
    X, refs, D = np.exp(logX), np.linspace(-1, 1, K), len(closed)
    u, c, logy, total = {}, {}, {}, 0.0
    for n in range(len(parent)):
        q = parent[n]
        if q < 0:
            u[n] = np.concatenate([np.zeros(nf), p["u0"][seq[n]]])
            c[n] = _f(u[n])
            logy[n] = _log_softmax_groups(p["Wout"] @ c[n][:nf] + p["bout"], K)  # a fed-back child reads it
            continue
        x = X[in_row[n]].copy()
        if fb[n]:
            zz = np.exp(logy[q]).reshape(D, K) @ refs
            for d in range(D):
                if closed[d]:
                    x[d * K:(d + 1) * K] = coding.encode(zz[None, d:d + 1], K, sigma)[0]
        inp = p["W"] @ c[q] + p["b"]
        inp[:nf] += p["Win"] @ x
        u[n] = (1 - 1 / tau) * u[q] + inp / tau
        c[n] = _f(u[n])
        logy[n] = _log_softmax_groups(p["Wout"] @ c[n][:nf] + p["bout"], K)
        if tgt[n] >= 0:
            total += float(np.sum(X[tgt[n]] * (logX[tgt[n]] - logy[n])))
    return total


@pytest.mark.parametrize("K", [5, 11])
def test_waves_mixing_fed_back_and_teacher_forced_rows_match_numpy_and_finite_differences(K):
    # a chain whose fed-back steps are followed by teacher-forced ones: those share their parent's wave,
    # so a wave holds a run of fed-back rows (re-encoded, exponentiated together) and then rows copied
    # from the data
    sigma = 0.3
    lay, theta, tau, z, closed = _small(21, K=K, lengths=(8, 7))
    pattern = [0, 1, 0, 0, 1, 1, 0, 1]  # fb of the steps t = 1, 2, ... of each chain
    parent, in_row, fb, tgt, seq = [], [], [], [], []
    o = 0
    for s, T in enumerate(len(a) for a in z):
        parent.append(-1), in_row.append(-1), fb.append(0), tgt.append(-1), seq.append(s)
        for t in range(1, T):
            parent.append(len(parent) - 1), in_row.append(o + t - 1), fb.append(pattern[t - 1])
            tgt.append(o + t), seq.append(s)
        o += T
    nodes = tuple(np.asarray(a, np.uint8 if i == 2 else np.int64)
                  for i, a in enumerate((parent, in_row, fb, tgt, seq)))
    logX = coding.log_encode(np.concatenate(z), K, sigma)
    b = make_batch(lay, logX, nodes, closed)
    fbs = b.nodes[2]
    mixed = [w for w in range(len(b.waves) - 1)
             if len(set(fbs[b.groups[b.waves[w]]:b.groups[b.waves[w + 1]]])) == 2]
    assert mixed  # the case this test is for
    p = lay.unpack(theta)
    ref = numpy_nodes(p, tau, sigma, K, lay.n_fast, logX, nodes, closed)
    value, g = loss_and_grad(lay, theta, tau, sigma, b)
    assert value == pytest.approx(ref, rel=1e-12)
    fd = _central_differences(lay, theta, tau, sigma, b)
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) < 1e-6


def test_shared_drives_give_the_same_loss_and_gradient_as_computing_every_drive():
    from fgkin_robots.mtrnn.network import sharing

    sigma = 0.3
    lay, theta, tau, z, closed = _small(5, lengths=(9, 6, 4))
    for horizon in (2, 3, 5):
        shared = _batch(lay, z, closed, "open", sigma, horizon=horizon)
        lengths = [len(a) for a in z]
        plain = make_batch(lay, coding.log_encode(np.concatenate(z), lay.n_reference, sigma),
                           open_loop_nodes(lengths, horizon), closed, share=False)
        own, first, nxt = shared.share
        parent = shared.nodes[0]
        # every branch's first step (and nothing else) reuses the drive of its parent's chain child
        is_first_step = (shared.nodes[2] == 1) & (shared.nodes[2][np.maximum(parent, 0)] == 0)
        assert np.array_equal(own >= 0, is_first_step)
        assert np.array_equal(parent[own[own >= 0]], parent[own >= 0])
        assert np.all(shared.nodes[2][own[own >= 0]] == 0)
        listed = [s for o in range(len(own)) for s in _chain(first[o], nxt)]
        assert sorted(listed) == np.flatnonzero(own >= 0).tolist()
        assert not (plain.share[0] >= 0).any()
        v1, g1 = loss_and_grad(lay, theta, tau, sigma, shared)
        v0, g0 = loss_and_grad(lay, theta, tau, sigma, plain)
        assert v1 == pytest.approx(v0, rel=1e-14)
        assert np.linalg.norm(g1 - g0) / np.linalg.norm(g0) < 1e-13
    # closed loop: one child per state, nothing to share
    b = _batch(lay, z, closed, "closed", sigma)
    assert not (sharing(b.nodes[0], b.groups)[0] >= 0).any()


def _random_forest(rng, lengths, sizes, p_fb=0.5):
    """A node table of random trees, one per sequence (``sizes[s]`` nodes over ``lengths[s]`` data rows):
    each new node hangs off a uniformly drawn earlier node of its tree (roots and other nodes with several
    children, fed-back children of roots, teacher-forced children of fed-back nodes), with random input and
    target rows (some unscored)."""
    parent, in_row, fb, tgt, seq = [], [], [], [], []
    o = 0
    for s, (T, m) in enumerate(zip(lengths, sizes, strict=True)):
        members = [len(parent)]
        parent.append(-1), in_row.append(-1), fb.append(0), tgt.append(-1), seq.append(s)
        for _ in range(m - 1):
            parent.append(members[rng.integers(len(members))])
            in_row.append(o + int(rng.integers(T))), fb.append(int(rng.random() < p_fb))
            tgt.append(o + int(rng.integers(T)) if rng.random() < 0.8 else -1), seq.append(s)
            members.append(len(parent) - 1)
        o += T
    return (np.asarray(parent, np.int64), np.asarray(in_row, np.int64), np.asarray(fb, np.uint8),
            np.asarray(tgt, np.int64), np.asarray(seq, np.int64))


@pytest.mark.parametrize("seed", [5, 7])
def test_random_forests_match_numpy_finite_differences_and_ignore_stale_scratch(seed):
    # any node table make_batch accepts, not only the open- and closed-loop ones: the backward pass gathers
    # each node's gradient from its children, so every kind of child (several per node, shared drives with
    # several sharers, fed-back children of roots, sequences of one and two nodes) must be read when final
    from fgkin_robots.mtrnn.shards import ShardedBatch

    sigma = 0.3
    lengths, sizes = (1, 2, 6, 6), (1, 2, 12, 16)
    lay, theta, tau, z, closed = _small(seed, D=2, K=5, nf=3, ns=2, lengths=lengths)
    nodes = _random_forest(np.random.default_rng(seed), lengths, sizes)
    logX = coding.log_encode(np.concatenate(z), lay.n_reference, sigma)
    b = make_batch(lay, logX, nodes, closed)
    own = b.share[0]
    assert np.bincount(own[own >= 0]).max() >= 3  # an owner whose drive three later children reuse
    parent = b.nodes[0]
    assert ((b.nodes[2] == 1) & (parent >= 0) & (parent[np.maximum(parent, 0)] < 0)).any()
    ref = numpy_nodes(lay.unpack(theta), tau, sigma, lay.n_reference, lay.n_fast, logX, nodes, closed)
    value, g = loss_and_grad(lay, theta, tau, sigma, b)
    assert value == pytest.approx(ref, rel=1e-12)
    fd = _central_differences(lay, theta, tau, sigma, b)
    assert np.linalg.norm(g - fd) / np.linalg.norm(fd) < 1e-6
    for name, sl in lay.slices().items():
        assert np.linalg.norm(g[sl] - fd[sl]) / np.linalg.norm(fd[sl]) < 1e-6, name
    # every drive computed: the same gradient
    plain = make_batch(lay, logX, nodes, closed, share=False)
    g0 = loss_and_grad(lay, theta, tau, sigma, plain)[1]
    assert np.linalg.norm(g - g0) / np.linalg.norm(g0) < 1e-13
    # the scratch and state arrays as another call (or garbage) left them: the same result, bit for bit
    loss_and_grad(lay, theta[::-1].copy(), tau, sigma, b)
    for arr in (*b.scratch[:4], b.U, b.C, b.CP, b.RD, b.DX, b.LOGY, b.XIN, b.Y):
        arr[...] = np.nan
    value2, g2 = loss_and_grad(lay, theta, tau, sigma, b)
    assert value2 == value and np.array_equal(g2, g)
    # float32, and shards of whole sequences
    g32 = loss_and_grad(lay, theta, tau, sigma, make_batch(lay, logX, nodes, closed, dtype=np.float32))[1]
    assert np.linalg.norm(g32 - g) / np.linalg.norm(g) < 1e-4
    with ShardedBatch(lay, logX, nodes, closed, n_shards=3) as sb:
        vs, gs = sb.loss_and_grad(theta, tau, sigma)
    assert vs == pytest.approx(value, rel=1e-12)
    assert np.linalg.norm(gs - g) / np.linalg.norm(g) < 1e-12


def test_re_encoding_shifted_by_its_maximum_matches_numpy_and_finite_differences():
    # sigma so small that -(k - v)^2 / sigma could underflow: the re-encoded arguments are shifted by their
    # maximum before the exponentials (float64 below sigma = 4 / 700, float32 below 4 / 80); the re-encoding's
    # gradient takes the code's sum to be 1 per closed dimension, which the shift must keep
    lay, theta, tau, z, closed = _small(31, D=2, K=5, nf=3, ns=2, lengths=(7, 6))
    for mode in ("open", "closed"):
        sigma = 0.005  # 4 / sigma = 800 > 700
        b = _batch(lay, z, closed, mode, sigma, horizon=3)
        p = lay.unpack(theta)
        ref = sum(numpy_run(p, tau, sigma, lay.n_reference, lay.n_fast, zi, closed, p["u0"][s], mode, horizon=3)[0]
                  for s, zi in enumerate(z))
        value, g = loss_and_grad(lay, theta, tau, sigma, b)
        assert value == pytest.approx(ref, rel=1e-10)
        fd = _central_differences(lay, theta, tau, sigma, b, h=1e-6)
        assert np.linalg.norm(g - fd) / np.linalg.norm(fd) < 1e-6
        # float32 shifts below sigma = 0.05: against the float64 gradient (which does not shift there)
        sigma = 0.03
        g64 = loss_and_grad(lay, theta, tau, sigma, _batch(lay, z, closed, mode, sigma, horizon=3))[1]
        g32 = loss_and_grad(lay, theta, tau, sigma, _batch(lay, z, closed, mode, sigma, horizon=3,
                                                          dtype=np.float32))[1]
        assert np.linalg.norm(g32 - g64) / np.linalg.norm(g64) < 1e-5


def _chain(s, nxt):
    out = []
    while s >= 0:
        out.append(int(s))
        s = nxt[s]
    return out


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_float32_bptt_matches_the_float64_gradient(mode):
    # float32 cannot be checked by finite differences; the float64 gradient (checked above) is the reference
    sigma = 0.3
    lay, theta, tau, z, closed = _small(3)
    v64, g64 = loss_and_grad(lay, theta, tau, sigma, _batch(lay, z, closed, mode, sigma, horizon=3))
    b32 = _batch(lay, z, closed, mode, sigma, horizon=3, dtype=np.float32)
    v32, g32 = loss_and_grad(lay, theta, tau, sigma, b32)
    assert b32.U.dtype == np.float32 and g32.dtype == np.float64
    assert v32 == pytest.approx(v64, rel=1e-5)
    assert np.linalg.norm(g32 - g64) / np.linalg.norm(g64) < 1e-4
    assert np.linalg.norm(g32 - g64) / np.linalg.norm(g64) > 1e-12  # it did run in float32


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-13), (np.float32, 2e-5)])
@pytest.mark.parametrize("n", [0, 1, 127, 128, 129, 300])
def test_block_products_match_numpy(n, dtype, tol):
    # the kernels' matrix products run in blocks of 128 rows: sizes on both sides of the block edges
    from fgkin_robots.mtrnn.kernels import _mm, _mm_tn

    rng = np.random.default_rng(n)
    a, b = rng.normal(size=(n, 7)).astype(dtype), rng.normal(size=(7, 5)).astype(dtype)
    bT = np.ascontiguousarray(b.T).T  # an F-contiguous operand, as a transposed view
    for rhs in (b, bT):
        out = np.full((n, 5), np.nan, dtype)
        _mm(a, rhs, out)
        np.testing.assert_allclose(out, a.astype(np.float64) @ b, rtol=tol, atol=tol)
    c = rng.normal(size=(n, 5)).astype(dtype)
    out = np.full((7, 5), np.nan, dtype)
    _mm_tn(a, c, out, np.empty_like(out), False)
    ref = a.T.astype(np.float64) @ c
    np.testing.assert_allclose(out, ref, rtol=tol, atol=tol * max(1, n))
    before = rng.normal(size=(7, 5)).astype(dtype)
    out = before.copy()
    _mm_tn(a, c, out, np.empty_like(out), True)
    np.testing.assert_allclose(out, before + ref, rtol=tol, atol=tol * max(1, n))


def test_waves_of_several_hundred_rows_match_numpy_twin_and_finite_differences():
    # 40 sequences: each wave holds hundreds of rows, so every product runs over several 128-row blocks
    sigma = 0.3
    lay, theta, tau, z, closed = _small(8, D=2, K=5, nf=3, ns=2, lengths=(9,) * 40)
    b = _batch(lay, z, closed, "open", sigma, horizon=3)
    rows_per_wave = np.diff(b.groups[b.waves])
    assert rows_per_wave.max() > 2 * 128 and (b.share[0] >= 0).any()
    p = lay.unpack(theta)
    ref = sum(numpy_run(p, tau, sigma, lay.n_reference, lay.n_fast, zi, closed, p["u0"][s], "open", horizon=3)[0]
              for s, zi in enumerate(z))
    assert loss(lay, theta, tau, sigma, b) == pytest.approx(ref, rel=1e-12)
    _, g = loss_and_grad(lay, theta, tau, sigma, b)
    # central differences on every weight and bias and on a few initial states (each a loss over all nodes)
    sl = lay.slices()
    idx = np.r_[np.arange(sl["u0"].start), sl["u0"].start + np.arange(0, 80, 13)]
    h = 1e-5
    fd = np.empty(idx.size)
    for k, i in enumerate(idx):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fd[k] = (loss(lay, tp, tau, sigma, b) - loss(lay, tm, tau, sigma, b)) / (2 * h)
    assert np.linalg.norm(g[idx] - fd) / np.linalg.norm(fd) < 1e-6


@pytest.mark.parametrize("dtype, lo, tol", [(np.float64, -700.0, 1e-13), (np.float32, -87.0, 5e-7)])
def test_exp_block_matches_numpy_exp_in_chunks(dtype, lo, tol):
    from fgkin_robots.mtrnn.kernels import exp_block

    rng = np.random.default_rng(11)
    # a length that is not a multiple of the 256-entry chunks, dense near 0 and spread to the bottom of the range
    x = np.concatenate([-rng.random(700) * 3, rng.uniform(lo, 0, 303), [0.0, lo]]).astype(dtype)
    z = x.copy()
    exp_block(z, np.empty(256, np.int64))
    ref = np.exp(x.astype(np.float64))
    assert z.dtype == dtype
    assert np.max(np.abs(z - ref) / ref) < tol
    near = np.abs(x) < 3  # the softmax arguments that matter: float64 to a few ulp
    assert np.max(np.abs(z[near] - ref[near]) / ref[near]) < (1e-15 if dtype == np.float64 else 3e-7)


@pytest.mark.parametrize("dtype, gap", [(np.float64, 750.0), (np.float32, 90.0)])
def test_output_softmax_survives_groups_far_below_the_bound(dtype, gap):
    # a group whose exponentials would underflow (sum below exp(-525), float32 exp(-60)) is redone minus
    # its own maximum
    from fgkin_robots.mtrnn.kernels import _outputs_shifted

    rng = np.random.default_rng(12)
    D, K, rows = 4, 5, 3
    logits = rng.normal(0, 2, (rows, D * K))
    logits[:, K:2 * K] -= gap  # the second group lies far below the others: alone it would underflow
    logits[1, 3 * K:] += gap   # and in row 1 the last group far above
    logits -= logits.max() + 1.0  # shifted below 0, as _out_weights leaves them
    X = np.exp(np.vstack([_log_softmax_groups(r, K) for r in rng.normal(0, 1, (rows, D * K))]))
    tgt = np.arange(rows)
    LOGY = logits.astype(dtype)
    Y = np.zeros_like(LOGY)
    dZ = np.zeros_like(LOGY)
    value = _outputs_shifted(0, rows, LOGY, Y, X.astype(dtype), np.log(X).astype(dtype), tgt, D, K,
                             np.empty(256, np.int64), dZ)
    ref = np.vstack([_log_softmax_groups(r, K) for r in logits.astype(dtype).astype(np.float64)])
    tol = 1e-12 if dtype == np.float64 else 1e-4
    np.testing.assert_allclose(Y, np.exp(ref), rtol=tol, atol=1e-30)
    assert value == pytest.approx(float(np.sum(X * (np.log(X) - ref))), rel=tol)
    np.testing.assert_array_equal(dZ, Y - X.astype(dtype))  # the logits' gradient, for the backward pass


@pytest.mark.parametrize("dtype, far", [(np.float64, 520.0), (np.float32, 58.0)])
def test_shifted_output_path_keeps_groups_far_below_zero(dtype, far):
    # the fast path takes logits shifted below 0 by up to the bound of _out_weights: groups whose sums of
    # exponentials are as small as exp(-far) keep their softmax and their log normaliser
    from fgkin_robots.mtrnn.kernels import _outputs_shifted

    rng = np.random.default_rng(13)
    D, K, rows = 6, 5, 4
    logits = -rng.uniform(0, 3, (rows, D * K))
    logits[:, :K * 3] -= far  # three groups far down: their product of sums is below 1e-60 (restart)
    X = np.exp(np.vstack([_log_softmax_groups(r, K) for r in rng.normal(0, 1, (rows, D * K))]))
    LOGY = logits.astype(dtype)
    Y = np.zeros_like(LOGY)
    value = _outputs_shifted(0, rows, LOGY, Y, X.astype(dtype), np.log(X).astype(dtype), np.arange(rows), D, K,
                             np.empty(256, np.int64), np.empty((0, D * K), dtype))
    ref = np.vstack([_log_softmax_groups(r, K) for r in logits.astype(dtype).astype(np.float64)])
    tol = 1e-12 if dtype == np.float64 else 1e-5
    np.testing.assert_allclose(Y, np.exp(ref), rtol=tol, atol=1e-30)
    assert value == pytest.approx(float(np.sum(X * (np.log(X) - ref))), rel=tol)


def test_open_loop_horizon_one_is_teacher_forcing():
    # with horizon 1 the open-loop table is the teacher-forced chain only: rows in, next rows out
    parent, in_row, fb, tgt, seq = open_loop_nodes([4, 3], 1)
    assert parent.tolist() == [-1, 0, 1, 2, -1, 4, 5]
    assert in_row.tolist() == [-1, 0, 1, 2, -1, 4, 5]
    assert tgt.tolist() == [-1, 1, 2, 3, -1, 5, 6]
    assert not fb.any()
    # horizon 3 adds, from each state, branches scored 2 and 3 steps ahead
    parent, in_row, fb, tgt, seq = open_loop_nodes([4], 3)
    assert len(parent) == 4 + 2 + 1  # root + 3 chain nodes, branches of 2 (from t=0) and 1 (from t=1)
    assert tgt[fb == 1].tolist() == [2, 3, 3]


def test_schedule_runs_parents_before_children_and_batches_branches():
    from fgkin_robots.mtrnn.network import schedule

    parent, in_row, fb, tgt, seq = open_loop_nodes([6, 4], 3)
    order, waves, groups = schedule(parent, fb)
    assert sorted(order.tolist()) == list(range(len(parent)))
    group_of = np.empty(len(parent), int)
    for g in range(len(groups) - 1):
        group_of[order[groups[g]:groups[g + 1]]] = g
    wave_of_group = np.repeat(np.arange(len(waves) - 1), np.diff(waves))
    for n, p in enumerate(parent):
        if p >= 0:
            assert group_of[p] < group_of[n]
            # a fed-back step starts the next wave; a teacher-forced one stays in its parent's
            assert wave_of_group[group_of[n]] == wave_of_group[group_of[p]] + fb[n]
    # wave 0: the roots, then one group per time step of both chains; each branch step one group
    assert len(waves) - 1 == 3 and np.diff(waves).tolist() == [6, 1, 1]
    # (chains of 6 and 4 states; 4 + 2 branches of 2 steps, 3 + 1 of them reach a second step)
    assert np.diff(groups).tolist() == [2, 2, 2, 2, 1, 1, 4 + 2, 3 + 1]


def test_coding_round_trip_and_log_space():
    z = np.linspace(-1, 1, 201)[:, None]
    code = coding.encode(z)
    assert code.shape == (201, 11)
    np.testing.assert_allclose(code.sum(axis=1), 1.0, atol=1e-14)
    # interior values decode to 1e-4 of the coded width 2 (sigma divides the squared distance)
    inner = np.abs(z[:, 0]) < 0.6
    assert np.abs(coding.decode(code)[inner, 0] - z[inner, 0]).max() < 2e-4
    # with the default 10% margin each side, every data value round-trips to < 1% of its range
    rng = np.random.default_rng(3)
    x = rng.uniform(-2.0, 5.0, (500, 2))
    lo, hi = coding.coding_range(x)
    back = coding.from_coded(coding.decode(coding.encode(coding.to_coded(x, lo, hi))), lo, hi)
    assert (np.abs(back - x).max(axis=0) / np.ptp(x, axis=0)).max() < 0.01
    # log codes far from a value stay finite where the code underflows to 0
    lz = coding.log_encode(np.array([[-1.0]]), 11, 1e-4)
    assert np.isfinite(lz).all() and np.exp(lz[0, -1]) == 0.0
    np.testing.assert_allclose(lz[0, -1], -4.0 / 1e-4, rtol=1e-12)


def test_coding_rejects_bad_values():
    lo, hi = np.array([0.0, -1.0]), np.array([1.0, 1.0])
    with pytest.raises(coding.CodingRangeError, match="'b' row 1 is 1.5"):
        coding.to_coded([[0.5, 0.0], [0.5, 1.5]], lo, hi, dims=("a", "b"))
    with pytest.raises(DataError, match="'a' row 0 is nan"):
        coding.to_coded([[np.nan, 0.0]], lo, hi, dims=("a", "b"))
    with pytest.raises(DataError, match="expected a"):
        coding.to_coded(np.zeros((3, 3)), lo, hi)


def test_init_is_uniform_in_one_over_m():
    lay = Layout(10, 11, 40, 20, 9)
    theta = init_params(lay, np.random.default_rng(0))
    assert np.abs(theta).max() <= 1 / 60
    assert np.abs(theta).max() > 0.99 / 60


# ---------------------------------------------------------------- the learner
from fgkin import FileFormatError, NotFittedError  # noqa: E402
from fgkin_robots.mtrnn import MTRNN, CodingRangeError, NonFiniteLossError  # noqa: E402
from fgkin_robots.sequences import trajectory_nrmse  # noqa: E402

SMALL = dict(n_fast=16, n_slow=4, tau_fast=2.0, tau_slow=12.0, horizon=3, learning_rate=0.02, n_epochs=600)


def _toy(seed=0):
    """Three 2-d sequences going different ways (none flat: the NRMSE of a flat dimension would score its
    noise), and an 'environment' dimension."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, 30)
    out = []
    for k in range(3):
        a = np.sin(np.pi * s * (k + 1)) * (1 - s)
        e = 0.3 * k + 0.1 * s
        out.append(np.column_stack([a, np.cos(2 * np.pi * s) * 0.5 * (k - 1.5), e]) + rng.normal(0, 0.003, (30, 3)))
    return out


def test_learner_reproduces_each_sequence_from_its_initial_state():
    demos = _toy()
    m = MTRNN(**SMALL).fit(demos)
    assert m.loss_curve_[-1] < 0.2 * m.loss_curve_[0]
    errs = [trajectory_nrmse(a, m.run(i)["values"]) for i, a in enumerate(demos)]
    untrained = MTRNN(**{**SMALL, "n_epochs": 0}).fit(demos)
    before = [trajectory_nrmse(a, untrained.run(i)["values"]) for i, a in enumerate(demos)]
    assert max(errs) < 0.1 and min(before) > 2 * max(errs)
    # the initial state selects the sequence: each generation is closest to its own demonstration
    for i in range(3):
        g = m.run(i)["values"]
        assert np.argmin([trajectory_nrmse(a, g) for a in demos]) == i
    # generate() follows the SequenceLearner contract; context selects the sequence
    df = m.generate(30, context=2)
    assert list(df.columns) == ["phase", "t", "x0", "x1", "x2"]
    np.testing.assert_allclose(df[["x0", "x1", "x2"]].to_numpy(), m.run(2)["values"], atol=1e-12)
    assert m.score(demos) == pytest.approx(np.mean(errs))


def test_semi_closed_loop_takes_environment_inputs():
    demos = _toy()
    m = MTRNN(**dict(SMALL, n_epochs=100), env_dims=["x2"]).fit(demos)
    env = demos[1][:, 2:]
    a = m.run({"sequence": 1, "environment": env})
    b = m.run({"sequence": 1})  # default: the sequence's own demonstrated environment
    np.testing.assert_allclose(a["values"], b["values"], atol=1e-12)
    # changing the environment changes the generation; the closed loop ignores it
    c = m.run({"sequence": 1, "environment": env[::-1].copy()})
    assert np.abs(c["values"] - a["values"]).max() > 1e-6
    assert m.run({"sequence": 1, "environment": None})["values"].shape == (30, 3)
    with pytest.raises(CodingRangeError, match="'x2' row 3"):
        bad = env.copy()
        bad[3] = 10.0
        m.run({"sequence": 1, "environment": bad})
    with pytest.raises(DataError, match="out of range"):
        m.run(5)
    with pytest.raises(DataError, match="environment inputs must be"):
        m.run({"sequence": 0, "environment": np.zeros((5, 2))})


def test_resume_from_saved_weights_equals_one_long_run(tmp_path):
    demos = _toy()
    p = dict(SMALL, n_epochs=15)
    long = MTRNN(**dict(p, n_epochs=30)).fit(demos)
    first = MTRNN(**p).fit(demos)
    first.save_weights(tmp_path / "w.npz")
    resumed = MTRNN(**p).fit(demos, init=tmp_path / "w.npz")
    np.testing.assert_allclose(resumed.theta_, long.theta_, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(resumed.loss_curve_, long.loss_curve_, rtol=1e-12)
    assert resumed.epochs_ == 30
    warm = MTRNN(**p, warm_start=True).fit(demos).fit(demos)
    np.testing.assert_allclose(warm.theta_, long.theta_, rtol=1e-12, atol=1e-14)
    with pytest.raises(DataError, match="init has shape"):
        MTRNN(**dict(p, n_slow=5)).fit(demos, init=tmp_path / "w.npz")
    with pytest.raises(DataError, match="time constants"):
        MTRNN(**dict(p, tau_slow=20.0)).fit(demos, init=tmp_path / "w.npz")
    (tmp_path / "bad.npz").write_text("not a weight file")
    with pytest.raises(FileFormatError, match="bad.npz"):
        MTRNN(**p).fit(demos, init=tmp_path / "bad.npz")


def test_non_finite_loss_stops_with_a_clear_error():
    m = MTRNN(**dict(SMALL, optimizer="momentum", learning_rate=1e308, clip_norm=None, n_epochs=50))
    with pytest.raises(NonFiniteLossError, match="epoch"):
        m.fit(_toy())
    with pytest.raises(NotFittedError):
        m.run(0)


def test_progress_bar_shows_the_loss(capsys):
    MTRNN(**dict(SMALL, n_epochs=3), progress=True).fit(_toy())
    assert "loss=" in capsys.readouterr().err
    MTRNN(**dict(SMALL, n_epochs=3)).fit(_toy())
    assert "loss=" not in capsys.readouterr().err


@pytest.mark.parametrize("demos, error, match", [
    (lambda: [np.zeros((10, 2)), np.zeros((10, 3))], DataError, "demo 1: 3 dimensions"),
    (lambda: [np.zeros((10, 2)), np.full((10, 2), np.nan)], DataError, "demo 1 row 0"),
])
def test_bad_training_data_is_named(demos, error, match):
    with pytest.raises(error, match=match):
        MTRNN(**SMALL).fit(demos())


def test_bad_parameters_are_named():
    with pytest.raises(DataError, match="env_dims"):
        MTRNN(**SMALL, env_dims=["neck"]).fit(_toy())
    with pytest.raises(DataError, match="horizon"):
        MTRNN(**dict(SMALL, horizon=0)).fit(_toy())
    with pytest.raises(DataError, match="tau_slow"):
        MTRNN(**dict(SMALL, tau_slow=0.5)).fit(_toy())


# ------------------------------------------------------------ the Dimitri data
from fgkin_robots import dimitri  # noqa: E402
from fgkin_robots.kinematics import dimitri_right_arm  # noqa: E402


def test_dimitri_gestures_shape_labels_and_seed():
    d = dimitri.dimitri_gestures(seed=0)
    assert d.n_demos == 9 and d.dims == dimitri.DIMS and len(dimitri.dimitri_gesture_labels()) == 9
    assert dimitri.dimitri_gesture_labels()[:3] == ["A-centre", "A-up", "A-down"]
    assert all(90 <= T <= 180 for T in d.lengths)
    assert np.abs(np.concatenate(d.trajectories)[:, :8]).max() < np.pi / 2 + 0.05  # joint limits (+ noise)
    e = dimitri.dimitri_gestures(seed=1)
    assert d.lengths != e.lengths or not np.allclose(d[0], e[0])
    # the neck points at the cube: pan follows the cube's y (9 cm up: to the right arm's side)
    pan0 = [d[i][0, 8] for i in range(3)]  # centre, up, down
    expected = [np.arctan2(y, dimitri.CUBE_X - dimitri.HEAD[0]) for y in (0.0, 9.0, -9.0)]
    np.testing.assert_allclose(pan0, expected, atol=0.02)
    # in sequence A the PUSH moves the cube forward, the tracking neck tilts up; in B the cube stays
    tilt = [d[i][:, 9] for i in (0, 3)]
    assert np.ptp(tilt[0]) > 0.05 and np.ptp(tilt[1]) < 0.03


def test_left_arm_is_the_mirror_image_and_ik_hits_targets():
    right, left = dimitri.dimitri_arms()
    rng = np.random.default_rng(4)
    q = rng.uniform(-1, 1, (5, 8))
    pr, pl = right.forward(q), left.forward(q)
    np.testing.assert_allclose(pl, pr * [1, -1, 1], atol=1e-12)
    assert np.allclose(right.forward(np.zeros((1, 8))), dimitri_right_arm().forward(np.zeros((1, 8))))
    target = np.array([28.0, 5.0, dimitri.TABLE_Z + 4.0])
    for arm, t in ((right, target), (left, target * [1, -1, 1])):
        q4 = dimitri.solve_ik(arm, t, np.zeros(4))
        full = np.zeros((1, 8))
        full[0, list(dimitri.ACTIVE)] = q4
        assert np.linalg.norm(arm.forward(full)[0] - t) < 0.5
    with pytest.raises(dimitri.UnreachableError, match="out of reach"):
        dimitri.solve_ik(right, [200.0, 0.0, 0.0], np.zeros(4))


@pytest.fixture(scope="module")
def paper_network():
    """The paper's network (40/20 units, tau 5/100, l = 5) trained on the 9 sequences with the
    schedule of benchmarks/train_mtrnn.py (the benchmark's: 12,000 Adam epochs at 2e-3, weight decay
    0.5, float32). About 8-20 minutes on 2 cores."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    from train_mtrnn import train

    d = dimitri.dimitri_gestures(seed=0)
    return d, train(d)


@pytest.mark.slow
def test_paper_network_reproduces_the_nine_gestures(paper_network):
    """Semi-closed generation (neck angles from the demonstration) from each learned initial state
    reproduces each sequence's arm joints to 5% NRMSE."""
    d, m = paper_network
    arm = list(range(8))
    for s in range(9):
        err = trajectory_nrmse(d[s][:, arm], m.run(s)["values"][:, arm])
        assert err < 0.05, (dimitri.dimitri_gesture_labels()[s], err)


@pytest.mark.slow
def test_slow_units_change_five_times_slower_than_fast_units(paper_network):
    """Fig. 12's functional hierarchy, as the ratio of the mean absolute rates of change of the
    activations (fast over slow, every unit of each kind) in the semi-closed generation of each sequence."""
    _, m = paper_network
    ratios = [m.rate_ratio(s) for s in range(9)]
    assert min(ratios) >= 5, ratios


def test_benchmark_learner_runs_on_figure_eight_without_its_neck_angles():
    from fgkin_robots.mtrnn.learner import mtrnn_benchmark
    from fgkin_robots.sequences import load_dataset

    demos = load_dataset("figure-eight")[0].demos  # the benchmark's case: SFE, SAA, EB
    # the default refuses env_dims the data lack; the benchmark's settings leave them out
    with pytest.raises(DataError, match=r"\['pan', 'tilt'\] are not dimensions"):
        MTRNN(env_dims=("pan", "tilt"), n_fast=6, n_slow=3, horizon=2, n_epochs=1).fit(demos)
    m = mtrnn_benchmark(n_fast=6, n_slow=3, horizon=2, n_epochs=3).fit(demos)
    assert m.closed_.all() and m.lengths_ == tuple(demos.lengths)
    out = m.generate(50)
    assert np.isfinite(out[list(demos.dims)].to_numpy()).all() and len(out) == 50
    with pytest.raises(DataError, match="missing_env_dims"):
        MTRNN(missing_env_dims="skip").fit(demos)


def test_weight_decay_shrinks_the_weights_only():
    demos = _toy()
    base = MTRNN(**dict(SMALL, n_epochs=20)).fit(demos)
    wd = MTRNN(**dict(SMALL, n_epochs=20, weight_decay=5.0)).fit(demos)
    pb, pw = base.layout_.unpack(base.theta_), wd.layout_.unpack(wd.theta_)
    for k in ("W", "Win", "Wout"):
        assert np.abs(pw[k]).sum() < np.abs(pb[k]).sum(), k
    # with momentum it is the gradient of weight_decay / 2 |w|^2: one step from the same start differs from
    # the step without it by -learning_rate * weight_decay * w on the weights, and by nothing elsewhere
    p = dict(SMALL, optimizer="momentum", learning_rate=1e-3, n_epochs=1, clip_norm=None)
    m0 = MTRNN(**p).fit(demos)
    m1 = MTRNN(**dict(p, weight_decay=2.0)).fit(demos)
    lay = m0.layout_
    init = init_params(lay, np.random.default_rng(p.get("random_state", 0)))
    mask = np.zeros(lay.size, bool)
    for k in ("W", "Win", "Wout"):
        mask[lay.slices()[k]] = True
    np.testing.assert_allclose(m1.theta_ - m0.theta_, np.where(mask, -1e-3 * 2.0 * init, 0.0), atol=1e-15)
    with pytest.raises(DataError, match="weight_decay"):
        MTRNN(weight_decay=-1.0).fit(demos)


def test_products_benchmark_runs(capsys, monkeypatch):
    # the script behind the figures quoted at kernels._ROWS: every product timed, both layouts
    import sys
    from pathlib import Path

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")  # as the script sets them on import; monkeypatch restores (or unsets) them
    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    try:
        import bench_mtrnn_products
    finally:
        sys.path.pop(0)
    bench_mtrnn_products.main(["--repeat", "1", "--dtypes", "float32"])
    out = capsys.readouterr().out
    assert out.count("x\n") == 10 and "gradient W " in out and "all nine" in out


def test_a_root_marked_fed_back_is_cleared_and_changes_nothing():
    # a root takes no input; make_batch clears its fb, which the kernels rely on
    sigma = 0.3
    lay, theta, tau, z, closed = _small(4)
    lengths = [len(a) for a in z]
    nodes = open_loop_nodes(lengths, 3)
    marked = (nodes[0],) + (nodes[1], np.where(nodes[0] < 0, 1, nodes[2]).astype(np.uint8)) + nodes[3:]
    logX = coding.log_encode(np.concatenate(z), lay.n_reference, sigma)
    b0, b1 = make_batch(lay, logX, nodes, closed), make_batch(lay, logX, marked, closed)
    assert not b1.nodes[2][b1.nodes[0] < 0].any()
    v0, g0 = loss_and_grad(lay, theta, tau, sigma, b0)
    v1, g1 = loss_and_grad(lay, theta, tau, sigma, b1)
    assert v1 == v0 and np.array_equal(g1, g0)
