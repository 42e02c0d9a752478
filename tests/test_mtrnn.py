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


def _batch(lay, z, closed, mode, sigma, horizon=5, grad=True):
    lengths = [len(a) for a in z]
    nodes = open_loop_nodes(lengths, horizon) if mode == "open" else closed_loop_nodes(lengths)
    logX = coding.log_encode(np.concatenate(z), lay.n_reference, sigma)
    return make_batch(lay, logX, nodes, closed, grad=grad)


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
        np.testing.assert_allclose(np.exp(b.LOGY[1:len(z[0])]), np.array(outs), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_bptt_gradient_matches_central_differences(mode):
    sigma = 0.3
    lay, theta, tau, z, closed = _small(2)
    b = _batch(lay, z, closed, mode, sigma, horizon=3)
    _, g = loss_and_grad(lay, theta, tau, sigma, b)
    h = 1e-5
    fd = np.empty_like(theta)
    for i in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fd[i] = (loss(lay, tp, tau, sigma, b) - loss(lay, tm, tau, sigma, b)) / (2 * h)
    rel = np.linalg.norm(g - fd) / np.linalg.norm(fd)
    assert rel < 1e-6
    # every parameter group, including the learned initial states, carries a gradient and matches
    for name, sl in lay.slices().items():
        assert np.abs(fd[sl]).max() > 1e-6, name
        assert np.linalg.norm(g[sl] - fd[sl]) / np.linalg.norm(fd[sl]) < 1e-6, name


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
