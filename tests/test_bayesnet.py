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


DIAMOND = """network diamond { }
variable a { type discrete [ 2 ] { lo, hi }; }
variable b { type discrete [ 3 ] { x, y, z }; }
variable c { type discrete [ 2 ] { no, yes }; }
variable d { type discrete [ 2 ] { off, on }; }
variable e { type discrete [ 3 ] { <5, 5-9, 9+ }; }
probability ( a ) { table 0.3, 0.7; }
probability ( b | a ) { (lo) 0.2, 0.5, 0.3; (hi) 0.6, 0.1, 0.3; }
probability ( c | a ) { (lo) 0.9, 0.1; (hi) 0.25, 0.75; }
probability ( d | b, c ) {
  (x, no) 0.1, 0.9; (x, yes) 0.5, 0.5; (y, no) 0.7, 0.3; (y, yes) 0.2, 0.8; (z, no) 0.4, 0.6; (z, yes) 0.95, 0.05;
}
probability ( e | d ) { (off) 0.1, 0.3, 0.6; (on) 0.5, 0.4, 0.1; }
"""


def _joint(bn):
    """The joint table by multiplying every CPD out (axes in the order of bn.variables)."""
    names = list(bn.variables)
    joint = np.ones([bn.variables[n].cardinality for n in names])
    for n in names:
        f = bn.cpd(n)
        perm = sorted(range(len(f.variables)), key=lambda a: names.index(f.variables[a]))
        shape = [bn.variables[m].cardinality if m in f.variables else 1 for m in names]
        joint = joint * f.values.transpose(perm).reshape(shape)
    return joint


@pytest.mark.parametrize("path", [{}, {"_STATIC_CELLS": 0}, {"_STATIC_CELLS": 0, "_KERNEL_LARGEST": 0}],
                         ids=["static", "programs", "numpy"])
def test_bif_network_exact_single_and_batched_equal_brute_force(tmp_path, monkeypatch, path):
    from fgkin import jtree

    for name, value in path.items():
        monkeypatch.setattr(jtree, name, value)
    p = tmp_path / "diamond.bif"
    p.write_text(DIAMOND)
    bn = fgkin.read_bif(p)
    names = list(bn.variables)
    joint = _joint(bn)
    rng = np.random.default_rng(17)
    states = np.where(rng.random((12, 5)) < 0.4, bn.sample(12, rng=rng), -1)   # each row observes its own
    states[0] = -1
    batch = {n: jtree.hard_rows(states[:, i], bn.variables[n].cardinality) for i, n in enumerate(names)}
    res = fgkin.infer(bn, batch, method="exact")
    for b in range(len(states)):
        sl = tuple(int(s) if s >= 0 else slice(None) for s in states[b])
        cond = np.zeros_like(joint)
        cond[sl] = joint[sl]
        z = cond.sum()
        single = fgkin.infer(bn, {n: bn.variables[n].labels[s] for n, s in zip(names, states[b]) if s >= 0},
                             method="exact")
        assert abs(res.log_z[b] - np.log(z)) < 1e-13 and abs(single.log_z - np.log(z)) < 1e-13
        for i, n in enumerate(names):
            ref = cond.sum(axis=tuple(a for a in range(len(names)) if a != i)) / z
            np.testing.assert_allclose(res.marginals[n][b], ref, atol=1e-15)
            np.testing.assert_allclose(single.marginals[n], ref, atol=1e-15)
    q = fgkin.infer(bn, {"c": "yes"}, method="exact", query=["a"])   # b, d and e are barren: pruned
    ref = joint[:, :, 1].sum(axis=(1, 2, 3))
    np.testing.assert_allclose(q.marginals["a"], ref / ref.sum(), atol=1e-15)


@pytest.mark.slow
def test_repository_exact_single_and_batched_equal_pyagrum():
    """Every network of the BN repository (the files pgmpy ships; munin1 within the default max_cells):
    single and batched exact marginals within 1e-12 of pyAgrum's LazyPropagation."""
    gum = pytest.importorskip("pyagrum")
    import importlib.util
    from pathlib import Path

    from fgkin.jtree import hard_rows

    spec = importlib.util.find_spec("pgmpy")
    if spec is None:
        pytest.skip("pgmpy (which ships the BN repository's BIF files) is not installed")
    files = sorted((Path(spec.submodule_search_locations[0]) / "utils" / "example_models").glob("*.bif.gz"))
    assert len(files) == 24
    gum.setNumberOfThreads(1)
    for f in files:
        bn = fgkin.read_bif(f)
        names = list(bn.variables)
        rng = np.random.default_rng(3)
        x = bn.sample(3, rng=rng)
        k = max(1, len(names) // 10)
        states = np.full_like(x, -1)
        for b in range(3):
            obs = rng.choice(len(names), size=k, replace=False)
            states[b, obs] = x[b, obs]
        batch = {n: hard_rows(states[:, i], bn.variables[n].cardinality) for i, n in enumerate(names)}
        res = fgkin.infer(bn, batch, method="exact")
        ie = None
        if f.name != "link.bif.gz":   # pyAgrum runs out of memory on link
            g = gum.BayesNet()
            for v in bn.variables.values():
                g.add(gum.LabelizedVariable(v.name, v.name, list(v.labels)))
            for child, parents in bn.parents.items():
                for p in parents:
                    g.addArc(p, child)
            for child in names:
                cpd, pot = bn.cpd(child), g.cpt(child)
                perm = [cpd.variables.index(n) for n in reversed(pot.names)]   # pyAgrum: first name fastest
                pot.fillWith(cpd.values.transpose(perm).ravel().tolist())
            ie = gum.LazyPropagation(g)
        for b in range(3):
            ev = {n: int(states[b, i]) for i, n in enumerate(names) if states[b, i] >= 0}
            one = fgkin.infer(bn, ev, method="exact")
            if ie is not None:
                ie.eraseAllEvidence()
                ie.setEvidence(ev)
                ie.makeInference()
            for n in names:
                np.testing.assert_allclose(res.marginals[n][b], one.marginals[n], atol=1e-13, err_msg=f.name)
                if ie is not None:
                    np.testing.assert_allclose(one.marginals[n], ie.posterior(n).toarray(), atol=1e-12,
                                               err_msg=f"{f.name}: {n}")
