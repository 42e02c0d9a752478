"""fgkin.iterative: chains with per-query tables, and the re-entry loop of Algorithm 1."""

import itertools

import numpy as np
import pytest

import fgkin
from fgkin.iterative import chain_marginals, chain_step, iterate_reentry


def _brute_chain(prior, trans, lik):
    """Marginals and log Z of one chain by enumerating every joint state."""
    T, K = lik.shape
    joint = np.zeros((K,) * T)
    for s in itertools.product(range(K), repeat=T):
        p = prior[s[0]] * lik[0, s[0]]
        for t in range(1, T):
            p *= trans[t - 1, s[t - 1], s[t]] * lik[t, s[t]]
        joint[s] = p
    z = joint.sum()
    marg = np.stack([joint.sum(axis=tuple(a for a in range(T) if a != t)) / z for t in range(T)])
    return marg, np.log(z)


def test_chain_marginals_with_per_chain_tables_equal_brute_force():
    rng = np.random.default_rng(0)
    B, T, K = 5, 4, 3
    prior = rng.random((B, K))
    trans = rng.random((B, T - 1, K, K))
    trans[1, 0, 2, :] = 0.0          # impossible transitions are fine
    lik = rng.random((B, T, K))
    marg, ll = chain_marginals(prior, trans, lik)
    for b in range(B):
        m, z = _brute_chain(prior[b], trans[b], lik[b])
        np.testing.assert_allclose(marg[b], m, rtol=1e-12, atol=1e-15)
        assert ll[b] == pytest.approx(z, rel=1e-12)


def test_chain_marginals_with_shared_tables_is_chain_inference():
    rng = np.random.default_rng(1)
    prior, trans, lik = rng.random(4), rng.random((2, 4, 4)), rng.random((6, 3, 4))
    marg, ll = chain_marginals(prior, trans, lik)
    ref = fgkin.chain_inference(prior, trans, lik)
    np.testing.assert_allclose(marg, ref.smoothed, rtol=1e-13)
    np.testing.assert_allclose(ll, ref.log_likelihood, rtol=1e-13)
    # (the shared path is chain_inference itself: brute force as the independent reference)
    for b in range(lik.shape[0]):
        m, z = _brute_chain(prior, trans, lik[b])
        np.testing.assert_allclose(marg[b], m, rtol=1e-12, atol=1e-15)
        assert ll[b] == pytest.approx(z, rel=1e-12)
    # the per-chain path gives the same answer for tables that happen to be shared
    marg2, ll2 = chain_marginals(np.tile(prior, (6, 1)), np.tile(trans, (6, 1, 1, 1)), lik)
    np.testing.assert_allclose(marg2, marg, rtol=1e-12)
    np.testing.assert_allclose(ll2, ll, rtol=1e-12)


def test_chain_marginals_errors_name_the_problem():
    rng = np.random.default_rng(2)
    lik = rng.random((2, 3, 4))
    with pytest.raises(fgkin.ModelError, match="transitions must have shape"):
        chain_marginals(np.ones(4), np.ones((3, 4, 4)), lik)
    with pytest.raises(fgkin.ModelError, match="prior must have shape"):
        chain_marginals(np.ones(5), np.ones((2, 4, 4)), lik)
    with pytest.raises(fgkin.ModelError, match="non-negative"):
        chain_marginals(-np.ones(4), np.ones((2, 2, 4, 4)), lik)
    lik[1, 2] = 0.0
    with pytest.raises(fgkin.EvidenceError, match="chain 1: .* step 2"):
        chain_marginals(np.ones((2, 4)), np.ones((2, 2, 4, 4)), lik)


def _reference_loop(prior, trans, codes, threshold, max_iter):
    """Algorithm 1's loop for one query, written plainly: brute-force marginals,
    decode, encode, KL against the previous beliefs (uniform at first)."""
    T, K = len(codes), codes[0].cardinality
    f = np.ones((T, K))
    old = np.full((T, K), 1.0 / K)
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        bel, z = _brute_chain(prior, trans, f)
        kl = sum(float(np.sum(b[b > 0] * np.log(b[b > 0] / o[b > 0]))) for b, o in zip(bel, old))
        est = np.array([c.decode(bel[t]) for t, c in enumerate(codes)])
        f = np.stack([c.encode([est[t]])[0] for t, c in enumerate(codes)])
        old = bel
        if kl < threshold:
            break
    return bel, est, it, kl, z


def test_reentry_loop_equals_the_plain_per_query_loop():
    rng = np.random.default_rng(3)
    B, T, K = 6, 3, 7
    codes = [fgkin.PopulationCode(f"v{t}", -1.0, 1.0, K, width_factor=0.8) for t in range(T)]
    # smooth, peaked tables so that the loop settles at different speeds per query
    c = np.linspace(-1, 1, K)
    prior = np.exp(-0.5 * ((c[None] - rng.uniform(-0.8, 0.8, (B, 1))) / 0.4) ** 2)
    trans = np.exp(-0.5 * ((c[None, None, None, :] - c[None, None, :, None] * rng.uniform(0.5, 1.0, (B, T - 1, 1, 1)))
                           / 0.3) ** 2)
    calls = []

    def step(rows, factors):
        calls.append(len(rows))
        return chain_marginals(prior[rows], trans[rows], factors)

    res = iterate_reentry(step, codes, B, threshold=1e-6, max_iter=40)
    for b in range(B):
        bel, est, it, kl, z = _reference_loop(prior[b], trans[b], codes, 1e-6, 40)
        assert res.n_iter[b] == it
        np.testing.assert_allclose(res.beliefs[b], bel, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(res.estimates[b], est, rtol=1e-9, atol=1e-12)
        assert res.divergence[b] == pytest.approx(kl, rel=1e-6, abs=1e-15)
        assert res.converged[b] == (kl < 1e-6)
        assert res.log_likelihood[b] == pytest.approx(z, rel=1e-10)   # log Z of the final run
    # stopped queries leave the batch: the step saw fewer rows as the loop went on
    assert calls[0] == B and calls == sorted(calls, reverse=True) and len(calls) == res.n_iter.max()


def test_reentry_reports_the_iteration_cap_and_checks_its_inputs():
    code = fgkin.PopulationCode("v", 0.0, 1.0, 5)
    flip = [np.array([0.9, 0.1, 0, 0, 0.0]), np.array([0, 0, 0, 0.1, 0.9])]
    state = {"i": 0}

    def step(rows, factors):   # beliefs that never settle
        state["i"] += 1
        return np.tile(flip[state["i"] % 2], (len(rows), 1, 1)), np.full(len(rows), -1.5)

    res = iterate_reentry(step, [code], 2, threshold=1e-4, max_iter=4)
    assert np.isnan(iterate_reentry(lambda rows, f: np.ones((len(rows), 1, 5)) / 5, [code], 2).log_likelihood).all()
    assert list(res.n_iter) == [4, 4] and not res.converged.any() and np.all(res.divergence > 1)
    np.testing.assert_array_equal(res.log_likelihood, -1.5)
    with pytest.raises(fgkin.ModelError, match="max_iter"):
        iterate_reentry(step, [code], 2, max_iter=0)
    with pytest.raises(fgkin.ModelError, match="different sizes"):
        iterate_reentry(step, [code, fgkin.PopulationCode("w", 0, 1, 6)], 2)
    with pytest.raises(fgkin.EvidenceError, match="shape"):
        iterate_reentry(lambda rows, f: np.ones((1, 1, 5)) / 5, [code], 2)


def test_chain_step_equals_chain_marginals_on_the_rows_asked():
    rng = np.random.default_rng(11)
    B, T, K = 7, 3, 4
    prior, trans, lik = rng.random((B, K)), rng.random((B, T - 1, K, K)), rng.random((B, T, K))
    step = chain_step(prior, trans)
    for rows in (np.arange(B), np.array([5, 1, 2])):
        np.testing.assert_allclose(step(rows, lik[rows]), chain_marginals(prior[rows], trans[rows], lik[rows])[0],
                                   rtol=1e-12)
    with pytest.raises(fgkin.ModelError, match="non-negative"):
        chain_step(-prior, trans)
    lik[4, 1] = 0.0
    with pytest.raises(fgkin.EvidenceError, match="chain 4"):
        step(np.array([3, 4]), lik[[3, 4]])
