"""method="auto": the right engine by default, and tables beyond float64's range.

References are brute-force enumerations written here (probability space for
the sprinkler network, log space for the extreme tables), sharing no code
with fgkin.
"""

import itertools
import warnings

import numpy as np
import pytest

import fgkin
from fgkin import FactorGraph

P_RAIN = 0.2
P_SPRINKLER_ON = {0: 0.4, 1: 0.01}                    # given Rain = no, yes
P_WET = {(0, 0): 0.0, (0, 1): 0.9, (1, 0): 0.8, (1, 1): 0.99}   # given (Rain, Sprinkler)


def sprinkler():
    g = FactorGraph()
    g.add_variable("Rain", 2, ["no", "yes"])
    g.add_variable("Sprinkler", 2, ["off", "on"])
    g.add_variable("Wet", 2, ["dry", "wet"])
    g.add_factor(["Rain"], [1 - P_RAIN, P_RAIN])
    g.add_factor(["Rain", "Sprinkler"], [[1 - P_SPRINKLER_ON[r], P_SPRINKLER_ON[r]] for r in (0, 1)])
    g.add_factor(["Rain", "Sprinkler", "Wet"],
                 [[[1 - P_WET[r, s], P_WET[r, s]] for s in (0, 1)] for r in (0, 1)])
    return g


def sprinkler_reference():
    """P(Rain = yes | Wet = wet) by enumerating the joint of the Bayesian network."""
    num = den = 0.0
    for r, s in itertools.product((0, 1), repeat=2):
        p = (P_RAIN if r else 1 - P_RAIN) * (P_SPRINKLER_ON[r] if s else 1 - P_SPRINKLER_ON[r]) * P_WET[r, s]
        den += p
        num += p * r
    return num / den


def test_sprinkler_default_is_exact():
    ref = sprinkler_reference()
    assert abs(ref - 0.358) < 5e-4          # the textbook figure
    g = sprinkler()
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # exact: no approximation warning
        res = fgkin.infer(g, {"Wet": "wet"})
    assert res.method == "exact" and res.exact and res.converged
    assert abs(res.marginals["Rain"][1] - ref) < 1e-12
    # log Z under the evidence is log P(Wet = wet)
    den = sum((P_RAIN if r else 1 - P_RAIN) * (P_SPRINKLER_ON[r] if s else 1 - P_SPRINKLER_ON[r]) * P_WET[r, s]
              for r, s in itertools.product((0, 1), repeat=2))
    assert abs(res.log_z - np.log(den)) < 1e-12


def test_sprinkler_explicit_bp_keeps_loopy_answer_and_warns():
    g = sprinkler()
    with pytest.warns(fgkin.ApproximationWarning, match="approximate"):
        res = fgkin.infer(g, {"Wet": "wet"}, method="bp")
    assert res.method == "bp" and not res.exact and res.converged
    assert abs(res.marginals["Rain"][1] - 0.063) < 5e-4   # loopy BP's fixed point, as before


def test_auto_runs_bp_on_trees_and_falls_back_to_loopy_bp_with_a_warning():
    g = FactorGraph()
    for n in "abc":
        g.add_variable(n, 3)
    rng = np.random.default_rng(31)
    g.add_factor(["a", "b"], rng.random((3, 3)) + 0.1)
    g.add_factor(["b", "c"], rng.random((3, 3)) + 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = fgkin.infer(g)
    assert res.method == "bp" and res.exact
    g.add_factor(["a", "c"], rng.random((3, 3)) + 0.1)   # a loop whose one clique has 27 cells
    assert fgkin.infer(g).method == "exact"
    with pytest.warns(fgkin.ApproximationWarning, match="loopy BP, which is approximate"):
        res = fgkin.infer(g, max_cells=10)
    assert res.method == "bp" and not res.exact and res.converged
    assert fgkin.inference.choose_method(g, 10)[0] == "bp"
    with pytest.raises(fgkin.TableSizeError):
        fgkin.infer(g, method="exact", max_cells=10)


def log_brute_force(g):
    """log Z and marginals by enumeration with log tables (no float64 range problem)."""
    names = list(g.variables)
    cards = [g.variables[n].cardinality for n in names]
    states = list(itertools.product(*[range(k) for k in cards]))
    logp = np.zeros(len(states))
    with np.errstate(divide="ignore"):
        logs = [(f.variables, np.log(f.values)) for f in g.factors]
    for i, x in enumerate(states):
        for scope, lt in logs:
            logp[i] += lt[tuple(x[names.index(v)] for v in scope)]
    m = logp.max()
    log_z = m + np.log(np.exp(logp - m).sum())
    p = np.exp(logp - log_z)
    marg = {n: np.array([p[[x[j] == k for x in states]].sum() for k in range(cards[j])])
            for j, n in enumerate(names)}
    return log_z, marg


def extreme_chain():
    g = FactorGraph()
    for n in "abc":
        g.add_variable(n, 2)
    g.add_factor(["a", "b"], [[1e300, 1e-300], [1e-300, 1e-300]])
    g.add_factor(["b", "c"], [[1e-300, 1e-300], [1e-300, 1e300]])
    return g


def extreme_grid(seed=0):
    rng = np.random.default_rng(seed)
    g = FactorGraph()
    for i, j in itertools.product(range(3), repeat=2):
        g.add_variable(f"{i}{j}", 2)
    for i, j in itertools.product(range(3), repeat=2):
        if i < 2:
            g.add_factor([f"{i}{j}", f"{i + 1}{j}"], 10.0 ** rng.uniform(-300, 300, (2, 2)))
        if j < 2:
            g.add_factor([f"{i}{j}", f"{i}{j + 1}"], 10.0 ** rng.uniform(-300, 300, (2, 2)))
    return g


@pytest.mark.parametrize("make", [extreme_chain, extreme_grid])
def test_tables_spanning_more_than_float_range_give_exact_answers(make):
    g = make()
    assert g.compile().lossy                      # some entries cannot be held by BP's scaled tables
    log_z, ref = log_brute_force(g)
    res = fgkin.infer(g)
    assert res.exact and res.method == "exact"
    assert abs(res.log_z - log_z) < 1e-9 * max(1.0, abs(log_z))
    for v in g.variables:
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)
    if make is extreme_chain:
        assert abs(res.log_z - 1.386) < 1e-3        # the figure, log 4


def test_explicit_bp_on_extreme_tables_is_exact_on_forests():
    """method="bp" keeps such tables in log space (fgkin.logbp): the issue's chain gives log 4 and the
    brute-force marginals and MAP, with no approximation warning."""
    g = extreme_chain()
    log_z, ref = log_brute_force(g)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = fgkin.infer(g, method="bp")
        mx = fgkin.infer(g, method="bp", mode="max")
    assert res.exact and res.method == "bp" and res.converged
    assert abs(res.log_z - log_z) < 1e-12 and abs(res.log_z - np.log(4.0)) < 1e-12
    for v in g.variables:
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-14)
    assert mx.map_state == {"a": 0, "b": 0, "c": 0} or mx.map_state == {"a": 0, "b": 1, "c": 1}
    # evidence: c = 0 leaves a = 0, b = 0 (weight 1e300 * 1e-300 = 1) against three terms of ~1e-600
    res = fgkin.infer(g, {"c": 0}, method="bp")
    log_zc, refc = log_brute_force_evidence(g, {"c": 0})
    assert abs(res.log_z - log_zc) < 1e-12
    for v in g.variables:
        np.testing.assert_allclose(res.marginals[v], refc[v], atol=1e-14)


def log_brute_force_evidence(g, evidence):
    h = g.copy()
    for v, s in evidence.items():
        h.add_factor([v], np.eye(g.variables[v].cardinality)[s])
    return log_brute_force(h)


def test_loopy_bp_on_extreme_tables_is_finite_and_honest():
    """Loopy BP on the issue's 3x3 grid (entries 1e-300..1e300) runs in log space: finite marginals and
    log Z, an approximation warning, never NaN with converged=True; here it converges to the brute-force
    answer (one configuration dominates)."""
    g = extreme_grid()
    log_z, ref = log_brute_force(g)
    with pytest.warns(fgkin.ApproximationWarning, match="approximate"):
        res = fgkin.infer(g, method="bp")
    assert not res.exact and res.converged and np.isfinite(res.log_z)
    assert abs(res.log_z - log_z) < 1e-9 * abs(log_z)
    for v in g.variables:
        assert np.all(np.isfinite(res.marginals[v]))
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-9)


def test_log_space_bp_equals_probability_space_bp_on_normal_tables():
    """The log-space kernel (forced) against the probability-space kernels on a loopy graph with a
    ternary factor and on a forest: beliefs, log Z (Bethe / exact), factor beliefs, iterations, for
    sum and max, damped or not, sequential and flooding, batched evidence."""
    from fgkin.inference import run_bp

    rng = np.random.default_rng(11)
    loopy = FactorGraph()
    for i in range(6):
        loopy.add_variable(str(i), 3)
    for a, b in [(0, 1), (1, 2), (2, 0), (2, 3), (3, 4)]:
        loopy.add_factor([str(a), str(b)], rng.random((3, 3)))
    loopy.add_factor(["3", "4", "5"], rng.random((3, 3, 3)))
    tree = FactorGraph()
    for i in range(5):
        tree.add_variable(str(i), 2 + i % 3)
    for a, b in [(0, 1), (1, 2), (1, 3)]:
        tree.add_factor([str(a), str(b)], rng.random((2 + a % 3, 2 + b % 3)))
    tree.add_factor(["3", "4"], rng.random((2, 3)) * (rng.random((2, 3)) > 0.3) + np.eye(2, 3))
    cases = [(loopy, s, m, d) for s in ("sequential", "flooding") for m in ("sum", "max") for d in (0.0, 0.3)]
    cases += [(tree, "tree", m, 0.0) for m in ("sum", "max")]
    for g, schedule, mode, damping in cases:
        ev = rng.random((2, g.compile().n_states))
        kw = dict(mode=mode, schedule=schedule, damping=damping, factor_beliefs=mode == "sum")
        a = run_bp(g, ev, **kw)
        b = run_bp(g, ev, log_space=True, **kw)
        np.testing.assert_allclose(b.beliefs, a.beliefs, atol=1e-13)
        np.testing.assert_array_equal(b.iterations, a.iterations)
        assert b.converged.all() and a.converged.all()
        if mode == "sum":
            np.testing.assert_allclose(b.log_z, a.log_z, rtol=1e-13)
            np.testing.assert_allclose(b.factor_beliefs, a.factor_beliefs, atol=1e-13)


def test_log_space_bp_refuses_zero_probability_evidence():
    g = extreme_chain()
    g.add_factor(["c"], [1.0, 0.0])
    with pytest.raises(fgkin.EvidenceError, match="zero probability"):
        fgkin.infer(g, {"c": 1}, method="bp")


def test_nan_beliefs_are_reported_as_not_converged(monkeypatch):
    """Whatever makes BP produce NaN, the result says it did not converge and warns."""
    from fgkin import inference

    g = FactorGraph()
    for n in "ab":
        g.add_variable(n, 2)
    g.add_factor(["a", "b"], [[1.0, 2.0], [3.0, 4.0]])
    real = inference.run_bp

    def poisoned(*args, **kw):
        out = real(*args, **kw)
        out.beliefs[:, 0] = np.nan
        return out

    monkeypatch.setattr(inference, "run_bp", poisoned)
    with pytest.warns(fgkin.ConvergenceWarning, match="NaN"):
        res = fgkin.infer(g)
    assert not res.converged and not res.exact


def test_log_space_bp_follows_in_place_table_updates():
    """The log-space tables are cached per compiled graph: replacing a factor's values must drop them."""
    g = extreme_chain()
    first = fgkin.infer(g, method="bp")
    g.set_factor_values(1, [[1e300, 1e-300], [1e-300, 1e-300]])    # now c = 0 goes with b = 0
    assert g.compile().lossy
    log_z, ref = log_brute_force(g)
    res = fgkin.infer(g, method="bp")
    assert abs(res.log_z - log_z) < 1e-12 and abs(res.log_z - first.log_z) > 1.0
    for v in g.variables:
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-14)
