"""fgkin.grid: parents' marginals on a joint grid, against brute force and fgkin.infer."""

import numpy as np
import pytest

import fgkin
from fgkin.grid import grid_marginals


def _problem(seed, card=(3, 4, 2), kp=(5, 3)):
    rng = np.random.default_rng(seed)
    M = int(np.prod(card))
    prior = rng.random(M)
    prior[::5] = 0.0
    tables = [rng.random((k, M)) for k in kp]
    ev = [rng.random((6, k)) * (rng.random((6, k)) > 0.3) for k in kp]
    for e in ev:
        e[:, 0] += 0.1      # no all-zero evidence row
    return card, prior, tables, ev


def test_grid_marginals_equal_brute_force_and_log_z():
    card, prior, tables, ev = _problem(0)
    marg, log_z = grid_marginals(prior, tables, ev, card)
    for b in range(6):
        post = prior.copy()
        for t, e in zip(tables, ev):
            post = post * (e[b] @ t)
        z = post.sum()
        grid = (post / z).reshape(card)
        for i in range(3):
            np.testing.assert_allclose(marg[i][b], grid.sum(axis=tuple(a for a in range(3) if a != i)), rtol=1e-12)
        assert log_z[b] == pytest.approx(np.log(z), rel=1e-12)


def test_grid_marginals_equal_bp_on_the_star_graph():
    card, prior, tables, ev = _problem(1)
    M = int(np.prod(card))
    g = fgkin.FactorGraph([fgkin.Variable("grid", M), fgkin.Variable("c0", 5), fgkin.Variable("c1", 3)])
    g.add_factor(["grid"], prior)
    for p, t in enumerate(tables):
        g.add_factor([f"c{p}", "grid"], t)
    res = fgkin.infer(g, {"c0": ev[0], "c1": ev[1]})
    marg, log_z = grid_marginals(np.asarray(prior), np.stack([np.pad(t, ((0, 5 - t.shape[0]), (0, 0)))
                                                              for t in tables]), ev, card)
    grid = np.asarray(res.marginals["grid"]).reshape((6,) + card)
    np.testing.assert_allclose(marg[1], grid.sum(axis=(1, 3)), rtol=1e-10)
    np.testing.assert_allclose(log_z, res.log_z, rtol=1e-10)


def test_zero_probability_rows_and_errors():
    card, prior, tables, ev = _problem(2)
    ev[0][3] = 0.0
    marg, log_z = grid_marginals(prior, tables, ev, card)
    assert log_z[3] == -np.inf and np.isfinite(np.delete(log_z, 3)).all() and not marg[0][3].any()
    with pytest.raises(fgkin.ModelError, match="prior has 5 cells"):
        grid_marginals(np.ones(5), tables, ev, card)
    with pytest.raises(fgkin.ModelError, match="non-negative"):
        grid_marginals(-prior, tables, ev, card)
    with pytest.raises(fgkin.EvidenceError, match="child 1 has 2 rows"):
        grid_marginals(prior, tables, [ev[0], ev[1][:2]], card)
    with pytest.raises(fgkin.ModelError, match="one per child"):
        grid_marginals(prior, np.stack([tables[0]]), ev, card)


def test_evidence_message_equals_brute_force_and_bp():
    from fgkin.grid import evidence_message

    rng = np.random.default_rng(7)
    card, M, B = (4, 3, 5), 6, 8
    table = rng.random(card + (M,))
    ev = [rng.random((B, k)) * (rng.random((B, k)) > 0.4) for k in card]
    ev[0][2] = 0.0                                   # a row with no active state: an all-zero message
    out = evidence_message(table, ev)
    brute = np.einsum("bi,bj,bk,ijkm->bm", *ev, table)
    np.testing.assert_allclose(out, brute, rtol=1e-12)
    assert not out[2].any()
    np.testing.assert_allclose(evidence_message(table.reshape(-1, M), ev, check=False), brute, rtol=1e-12)
    from scipy import sparse

    thin = table * (rng.random(table.shape) > 0.7)          # mostly zeros, in CSR form
    np.testing.assert_allclose(evidence_message(sparse.csr_matrix(thin.reshape(-1, M)), ev),
                               np.einsum("bi,bj,bk,ijkm->bm", *ev, thin), rtol=1e-12)
    # the factor-to-variable message of BP on the star, times the evidence mass
    g = fgkin.FactorGraph([fgkin.Variable("m", M)] + [fgkin.Variable(f"v{p}", k) for p, k in enumerate(card)])
    g.add_factor(["v0", "v1", "v2", "m"], table)
    keep = np.arange(B) != 2
    res = fgkin.infer(g, {f"v{p}": e[keep] for p, e in enumerate(ev)}, query=["m"])
    np.testing.assert_allclose(out[keep], res.marginals["m"] * np.exp(res.log_z)[:, None], rtol=1e-10)
    with pytest.raises(fgkin.ModelError, match="does not match"):
        evidence_message(table[:3], ev)
    with pytest.raises(fgkin.ModelError, match="non-negative"):
        evidence_message(-table, ev)
    with pytest.raises(fgkin.EvidenceError, match="variable 1 has 2 rows"):
        evidence_message(table, [ev[0], ev[1][:2], ev[2]])
