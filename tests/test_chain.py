import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fgkin
from fgkin import EvidenceError, FactorGraph
from fgkin.chain import chain_inference

from .naive import marginals


def unrolled(prior, A, T):
    g = FactorGraph()
    for t in range(T):
        g.add_variable(f"x{t}", len(prior))
    g.add_factor(["x0"], prior)
    for t in range(T - 1):
        g.add_factor([f"x{t}", f"x{t + 1}"], A if A.ndim == 2 else A[t])
    return g


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), T=st.integers(1, 6), K=st.integers(2, 4), shared=st.booleans())
def test_chain_equals_brute_force_and_unrolled_bp(seed, T, K, shared):
    rng = np.random.default_rng(seed)
    prior = rng.random(K) + 0.1
    A = rng.random((K, K) if shared else (max(T - 1, 1), K, K)) + 0.05
    if not shared and T == 1:
        A = A[:0]
    B = 3
    L = rng.random((B, T, K)) + 0.01
    L[:, rng.random(T) < 0.3] = 1.0  # some steps unobserved
    res = chain_inference(prior, A, L)
    g = unrolled(prior, A, T)
    bp = fgkin.infer(g, {f"x{t}": L[:, t] for t in range(T)})
    for b in range(B):
        ref, logz = marginals(g, {f"x{t}": L[b, t] for t in range(T)})
        assert res.log_likelihood[b] == pytest.approx(logz, abs=1e-10)
        assert bp.log_z[b] == pytest.approx(logz, abs=1e-10)
        for t in range(T):
            np.testing.assert_allclose(res.smoothed[b, t], ref[f"x{t}"], atol=1e-12)
            np.testing.assert_allclose(bp.marginals[f"x{t}"][b], ref[f"x{t}"], atol=1e-12)
        # filtering at t equals the last marginal of the chain cut after step t
        for t in range(T):
            cut = unrolled(prior, A if shared else A[:t], t + 1)
            sub, _ = marginals(cut, {f"x{s}": L[b, s] for s in range(t + 1)})
            np.testing.assert_allclose(res.filtered[b, t], sub[f"x{t}"], atol=1e-12)


def test_long_chain_log_likelihood_stays_finite():
    rng = np.random.default_rng(1)
    K, T = 6, 200_000
    A = np.exp(30 * rng.random((K, K)))
    L = np.exp(-30 * rng.random((T, K)))
    res = chain_inference(np.ones(K), A, L)
    assert np.isfinite(res.log_likelihood) and np.all(np.isfinite(res.smoothed))
    np.testing.assert_allclose(res.smoothed.sum(axis=1), 1.0)


def test_chain_errors():
    with pytest.raises(fgkin.ModelError, match="transitions must have shape"):
        chain_inference(np.ones(3), np.ones((2, 2)), np.ones((4, 3)))
    A = np.eye(2)
    L = np.array([[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(EvidenceError, match="sequence 0: .* time step 1 have zero probability"):
        chain_inference(np.ones(2), A, L)


def test_prepared_chain_equals_chain_inference_and_checks_once():
    from fgkin.chain import Chain

    rng = np.random.default_rng(7)
    K, T = 4, 6
    prior, A, L = rng.random(K) + 0.1, rng.random((T - 1, K, K)) + 0.05, rng.random((2, T, K)) + 0.01
    chain = Chain(prior, A)
    ref = chain_inference(prior, A, L)
    for a, b in zip((chain.infer(L).smoothed, chain.infer(L[1]).filtered), (ref.smoothed, ref.filtered[1])):
        np.testing.assert_array_equal(a, b)
    # chain_inference is built on Chain, so also an independent reference: brute force on the unrolled graph
    g = unrolled(prior, A, T)
    res = chain.infer(L)
    for b in range(L.shape[0]):
        m, logz = marginals(g, {f"x{t}": L[b, t] for t in range(T)})
        assert res.log_likelihood[b] == pytest.approx(logz, abs=1e-10)
        for t in range(T):
            np.testing.assert_allclose(res.smoothed[b, t], m[f"x{t}"], atol=1e-12)
    shared = Chain(prior, A[0])
    assert shared.infer(L[:, :3]).smoothed.shape == (2, 3, K)   # a shared table serves any length
    bad = A.copy()
    bad[2, 1, 1] = np.nan
    with pytest.raises(fgkin.ModelError, match="transitions must be finite"):
        Chain(prior, bad)
    with pytest.raises(fgkin.ModelError, match="prior has shape"):
        Chain(prior[:2], A)
    with pytest.raises(fgkin.ModelError, match=r"for 4 steps"):
        chain.infer(L[:, :4])
    with pytest.raises(EvidenceError, match="finite and non-negative"):
        chain.infer(-L)
