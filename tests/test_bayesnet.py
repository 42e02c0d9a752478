"""The Bayesian-network builder: CPD layout and checks, directed structure, sampling."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import fgkin


def sprinkler():
    bn = fgkin.BayesianNetwork()
    bn.add_variable("rain", 2, ["no", "yes"])
    bn.add_variable("sprinkler", 2, ["off", "on"])
    bn.add_variable("wet", 2, ["dry", "wet"])
    bn.add_cpd("rain", [], [0.8, 0.2])
    bn.add_cpd("sprinkler", ["rain"], [[0.6, 0.99], [0.4, 0.01]])
    # columns: (rain, sprinkler) = (no, off), (no, on), (yes, off), (yes, on): last parent fastest
    bn.add_cpd("wet", ["rain", "sprinkler"], [[1.0, 0.1, 0.2, 0.01], [0.0, 0.9, 0.8, 0.99]])
    return bn


def test_sprinkler_posterior_by_hand():
    bn = sprinkler()
    # P(rain=yes, wet) = 0.2 * (0.99 * 0.8 + 0.01 * 0.99); P(rain=no, wet) = 0.8 * (0.6 * 0 + 0.4 * 0.9)
    yes, no = 0.2 * (0.99 * 0.8 + 0.01 * 0.99), 0.8 * 0.4 * 0.9
    res = fgkin.infer(bn, {"wet": "wet"}, method="exact")
    assert abs(res.marginals["rain"][1] - yes / (yes + no)) < 1e-15
    assert abs(res.log_z - np.log(yes + no)) < 1e-14
    assert bn.cpd("wet").values[1, 1, 0] == 0.8   # rain = yes, sprinkler = off


def test_cpd_layouts_agree_and_axes_are_checked():
    rng = np.random.default_rng(1)
    cards = {"c": 3, "p": 2, "q": 4}
    t = rng.dirichlet(np.ones(3), size=8).T          # (3, 2 * 4): columns (p, q), q fastest
    full = fgkin.cpd_table("c", ["p", "q"], t, cards)
    for p, q in itertools.product(range(2), range(4)):
        np.testing.assert_array_equal(full[:, p, q], t[:, p * 4 + q])
    np.testing.assert_array_equal(fgkin.cpd_table("c", ["p", "q"], full, cards), full)
    with pytest.raises(fgkin.ModelError, match="axis 1 has length 4, but it belongs to 'p'"):
        fgkin.cpd_table("c", ["p", "q"], full.transpose(0, 2, 1), cards)
    with pytest.raises(fgkin.ModelError, match="expected \\(3, 8\\)"):
        fgkin.cpd_table("c", ["p", "q"], t[:, :7], cards)


def test_cpd_columns_must_sum_to_one_within_the_tolerance():
    cards = {"c": 2, "p": 2}
    near = np.array([[0.3 + 4e-7, 0.5], [0.7, 0.5]])
    t = fgkin.cpd_table("c", ["p"], near, cards)
    assert np.all(np.abs(t.sum(axis=0) - 1) < 1e-15)      # divided by its sum
    assert t[0, 0] == (0.3 + 4e-7) / (1 + 4e-7)
    with pytest.raises(fgkin.ModelError, match="column for \\(p=1\\) sums to 0.9"):
        fgkin.cpd_table("c", ["p"], [[0.3, 0.4], [0.7, 0.5]], cards)
    with pytest.raises(fgkin.ModelError, match="sums to"):
        fgkin.cpd_table("c", ["p"], near, cards, tol=1e-7)


def test_network_structure_errors():
    bn = sprinkler()
    with pytest.raises(fgkin.ModelError, match="already has a CPD"):
        bn.add_cpd("rain", [], [0.5, 0.5])
    bn2 = fgkin.BayesianNetwork()
    for v in "abc":
        bn2.add_variable(v, 2)
    bn2.add_cpd("a", ["b"], [[0.5, 0.5], [0.5, 0.5]])
    bn2.add_cpd("b", ["c"], [[0.5, 0.5], [0.5, 0.5]])
    with pytest.raises(fgkin.ModelError, match="cycle"):
        bn2.add_cpd("c", ["a"], [[0.5, 0.5], [0.5, 0.5]])
    with pytest.raises(fgkin.ModelError, match="without a CPD"):
        bn2.check()
    with pytest.raises(fgkin.ModelError, match="add_cpd"):
        bn2.add_factor(["a"], [1.0, 2.0])
    with pytest.raises(fgkin.ModelError, match="sums to"):
        bn.set_factor_values(0, [0.5, 0.6])


def test_forward_samples_follow_the_joint():
    bn = sprinkler()
    x = bn.sample(40_000, rng=np.random.default_rng(7))
    joint = np.einsum("r,sr,wrs->rsw", *(f.values for f in bn.factors))
    counts = np.zeros((2, 2, 2))
    np.add.at(counts, tuple(x.T), 1)
    freq = counts / len(x)
    assert np.all(np.abs(freq - joint) < 4 * np.sqrt(joint * (1 - joint) / len(x)) + 1e-12)
