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


def test_explicit_bp_on_extreme_tables_warns_and_never_claims_nan_converged():
    g = extreme_chain()
    with pytest.warns(fgkin.ApproximationWarning, match="below 1e-308"):
        with pytest.raises(fgkin.EvidenceError, match="use method='exact'"):
            fgkin.infer(g, method="bp")
    g = extreme_grid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fgkin.infer(g, method="bp")
    assert not res.exact
    bad = np.isnan(res.log_z) or any(np.isnan(m).any() for m in res.marginals.values())
    assert not (bad and res.converged)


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
