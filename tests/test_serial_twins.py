"""The serial twins of the prange kernels (used below fgkin._numba.PARALLEL_MIN_WORK) give the parallel kernels'
answers, and the public calls take each path on its side of the threshold."""

import numba
import numpy as np
import pytest

import fgkin._numba as nb
from fgkin import PopulationCode, Variable, count_table
from fgkin.chain import Chain, _chain_kernel, _chain_kernel_serial
from fgkin.counting import _gather_codes_serial, _soft_counts_serial, gather_codes, soft_counts
from fgkin.encoding import _sparse_window_code_serial, sparse_window_code


def test_window_code_twins_agree():
    rng = np.random.default_rng(0)
    code = PopulationCode("x", -1.0, 1.0, 30)
    x = rng.uniform(-1, 1, 500)
    for a, b in zip(sparse_window_code(x, code.centres, code.widths, code.tail, 6),
                    _sparse_window_code_serial(x, code.centres, code.widths, code.tail, 6)):
        np.testing.assert_array_equal(a, b)
    # the public encoding: dense rows sum to one, each value's peak at its nearest neuron, on either path
    dense = code.encode(x)
    np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(dense.argmax(axis=1), np.abs(x[:, None] - code.centres).argmin(axis=1))


def test_count_twins_agree_and_both_paths_match_a_dense_count(monkeypatch):
    rng = np.random.default_rng(1)
    a, b = PopulationCode("a", 0.0, 1.0, 8), Variable("b", 3)
    data = {"a": rng.uniform(0, 1, 300), "b": rng.integers(0, 3, 300)}
    want = np.einsum("na,nb->ab", a.encode(data["a"]), np.eye(3)[data["b"]])   # plain dense soft counts
    got = {}
    for threshold in (0, 1 << 40):           # every call parallel / every call serial
        monkeypatch.setattr(nb, "PARALLEL_MIN_WORK", threshold)
        got[threshold] = count_table([a, b], data)
        np.testing.assert_allclose(got[threshold], want, atol=1e-10)
    i, v, n = a.encode_sparse(data["a"])
    order = np.arange(len(n))[::-1].copy()
    outs = []
    for fn in (gather_codes, _gather_codes_serial):
        out = (np.empty((len(n), i.shape[1] + 1), np.int64), np.empty((len(n), i.shape[1] + 1)),
               np.empty(len(n), np.int64))
        fn(order, i, v, n, *out)
        outs.append(out)
    for x, y in zip(*outs):
        np.testing.assert_array_equal(x, y)
    idx, val, nnz = outs[0][0][None], outs[0][1][None], outs[0][2][None]
    strides = np.array([1], np.int64)
    np.testing.assert_allclose(soft_counts(idx, val, nnz, strides, np.ones(len(n)), 8, 3),
                               _soft_counts_serial(idx, val, nnz, strides, np.ones(len(n)), 8), atol=1e-12)
    np.testing.assert_allclose(_soft_counts_serial(idx, val, nnz, strides, np.ones(len(n)), 8),
                               a.encode(data["a"]).sum(axis=0), atol=1e-10)


@pytest.mark.parametrize("shared", [True, False])
def test_chain_twins_agree(shared):
    rng = np.random.default_rng(2)
    K, T, B = 6, 7, 3
    trans = rng.uniform(0.1, 1, (K, K) if shared else (T - 1, K, K))
    trans /= trans.sum(axis=-1, keepdims=True)
    lik = rng.uniform(0.1, 1, (B, T, K))
    chain = Chain(np.full(K, 1 / K), trans)
    outs = []
    for kernel in (_chain_kernel, _chain_kernel_serial):
        o = [np.empty((B, T, K)) for _ in range(3)] + [np.full(B, -np.inf), np.empty(B, np.int64)]
        kernel(chain.prior, chain.transitions, chain.shared, lik, *o)
        outs.append(o)
    for x, y in zip(*outs):
        np.testing.assert_allclose(x, y, atol=1e-12)
    # the public call (serial: little work) equals the parallel kernel's answer
    np.testing.assert_allclose(chain.infer(lik).smoothed, outs[0][2], atol=1e-12)


def test_use_parallel_threshold():
    assert not nb.use_parallel(nb.PARALLEL_MIN_WORK - 1)
    assert nb.use_parallel(nb.PARALLEL_MIN_WORK) == (numba.get_num_threads() > 1)
