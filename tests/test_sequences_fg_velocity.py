"""The (position, velocity) factor-graph smoother: exact inference against brute force, the rectangle bar."""

import itertools

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.sequences import FGTrajectory, FGVelocityTrajectory, MeanTrajectory
from fgkin_robots.sequences.fg import FG_SMOOTH
from fgkin_robots.sequences.metrics import nrmse
from fgkin_robots.sequences.pick_place import noisy_rectangle_demos


def _line_demos(seed=0, n=4, T=4):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, T)
    return [np.column_stack([s + rng.normal(0, 0.05, T)]) for _ in range(n)]


def test_marginals_and_evidence_equal_brute_force_enumeration():
    m = FGVelocityTrajectory(n_states=4, n_velocity=3, stay_candidates=(0.6, 0.9)).fit(_line_demos())
    c, v = m.centres_[0], m.velocities_[0]
    K, M, T = c.size, v.size, m.knots_.size
    spacing = c[1] - c[0]
    for stay in (0.6, 0.9):
        A = FGVelocityTrajectory._transition(c, v, stay).reshape(K, M, K, M)
        np.testing.assert_allclose(A.sum(axis=(2, 3)), 1.0, atol=1e-12)
        # away from the code's ends a state moves its position by its velocity, on average exactly
        for k in range(1, K - 1):
            for j in range(M):
                if 0 <= k + v[j] / spacing <= K - 1:
                    assert A[k, j].sum(axis=1) @ c == pytest.approx(c[k] + v[j])
        # enumerate every joint path (K*M)^T of the chain: log Z and the position marginals
        start = c[1]
        lik = m.likelihoods_[0].copy()
        Z, marg = 0.0, np.zeros((T, K))
        for path in itertools.product(range(K * M), repeat=T):
            ks, js = [p // M for p in path], [p % M for p in path]
            w = np.prod([lik[t, ks[t]] for t in range(T)])
            w *= np.prod([A[ks[t], js[t], ks[t + 1], js[t + 1]] for t in range(T - 1)])
            Z += w
            for t in range(T):
                marg[t, ks[t]] += w
        assert m.log_evidence_[0][stay] == pytest.approx(np.log(Z), abs=1e-9)
    assert m.stay_[0] == max(m.log_evidence_[0], key=m.log_evidence_[0].get)
    # generation: posterior mean and std of the position at the knots, under the chosen stay
    m.stay_candidates = (m.stay_[0],)
    m.fit(_line_demos())
    A = FGVelocityTrajectory._transition(c, v, m.stay_[0]).reshape(K, M, K, M)
    lik = m.likelihoods_[0].copy()
    lik[0] = np.maximum(np.exp(-0.5 * ((c - start) / (0.5 * spacing)) ** 2), 1e-12)   # in place of the mean's
    marg = np.zeros((T, K))
    for path in itertools.product(range(K * M), repeat=T):
        ks, js = [p // M for p in path], [p % M for p in path]
        w = np.prod([lik[t, ks[t]] for t in range(T)])
        w *= np.prod([A[ks[t], js[t], ks[t + 1], js[t + 1]] for t in range(T - 1)])
        for t in range(T):
            marg[t, ks[t]] += w
    marg /= marg.sum(axis=1, keepdims=True)
    g = m.generate(T, start=[start])
    mu = marg @ c
    np.testing.assert_allclose(g["x0"], mu, atol=1e-9)
    np.testing.assert_allclose(g["x0_std"], np.sqrt(marg @ c ** 2 - mu ** 2), atol=1e-9)


def test_rectangle_below_the_bar_and_ahead_of_the_first_order_chain():
    d, truth = noisy_rectangle_demos(5, 0.5, seed=0)
    err = nrmse(truth, FGVelocityTrajectory().fit(d).generate(160)[["x", "y"]].to_numpy())
    mean_err = nrmse(truth, MeanTrajectory().fit(d).generate(160)[["x", "y"]].to_numpy())
    smooth_err = nrmse(truth, FGTrajectory(**FG_SMOOTH).fit(d).generate(160)[["x", "y"]].to_numpy())
    assert err < 0.005                      # the bar: 0.5%
    assert err < 0.8 * smooth_err and err < 0.45 * mean_err


@pytest.mark.parametrize("kw, match", [({"n_states": 1}, "n_states"), ({"n_velocity": 1}, "n_velocity"),
                                       ({"stay_candidates": (0.5, 1.5)}, "stay_candidates"),
                                       ({"n_knots": 1}, "n_knots"), ({"evidence_std": -1.0}, "evidence_std")])
def test_bad_parameters_are_named(kw, match):
    with pytest.raises(DataError, match=match):
        FGVelocityTrajectory(**kw).fit(_line_demos())
