import warnings

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fgkin
from fgkin import EvidenceError, FactorGraph

from .naive import map_state, marginals

# loopy BP is asked for on purpose here; its approximation warning is tested in test_auto_method.py
pytestmark = pytest.mark.filterwarnings("ignore::fgkin.ApproximationWarning")


def random_tree(rng, n_vars, max_card=4, max_arity=3, zeros=False):
    """A random factor tree: each new factor joins one old variable to 0-2 new ones."""
    g = FactorGraph()
    cards = rng.integers(2, max_card + 1, n_vars)
    g.add_variable("v0", int(cards[0]))
    made = 1
    while made < n_vars:
        k = int(rng.integers(1, max_arity))
        k = min(k, n_vars - made)
        old = f"v{rng.integers(0, made)}"
        new = [f"v{made + i}" for i in range(k)]
        for i, n in enumerate(new):
            g.add_variable(n, int(cards[made + i]))
        made += k
        scope = [old] + new
        rng.shuffle(scope)
        t = rng.random([g.variables[v].cardinality for v in scope]) + (0.0 if zeros else 0.05)
        if zeros:
            t[t < 0.2] = 0.0
        g.add_factor(scope, t)
    for v in list(g.variables)[: max(1, n_vars // 3)]:
        g.add_factor([v], rng.random(g.variables[v].cardinality) + 0.1)
    return g


def random_evidence(rng, g, n):
    ev = {}
    names = list(g.variables)
    for v in rng.choice(names, size=min(n, len(names)), replace=False):
        K = g.variables[v].cardinality
        ev[str(v)] = int(rng.integers(K)) if rng.random() < 0.5 else rng.random(K) + 0.01
    return ev


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 9))
def test_tree_bp_equals_brute_force(seed, n):
    rng = np.random.default_rng(seed)
    g = random_tree(rng, n)
    ev = random_evidence(rng, g, int(rng.integers(0, 3)))
    ref, logz = marginals(g, ev)
    res = fgkin.infer(g, ev)
    assert res.converged and res.iterations == 1
    for v in g.variables:
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)
    assert abs(res.log_z - logz) < 1e-10
    ex = fgkin.infer(g, ev, method="exact")
    for v in g.variables:
        np.testing.assert_allclose(ex.marginals[v], ref[v], atol=1e-12)
    assert abs(ex.log_z - logz) < 1e-10


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(2, 8))
def test_max_product_on_trees_equals_brute_force_argmax(seed, n):
    rng = np.random.default_rng(seed)
    g = random_tree(rng, n)
    ev = random_evidence(rng, g, 1)
    best, logmax, p = map_state(g, ev)
    for method in ("bp", "exact"):
        res = fgkin.infer(g, ev, method=method, mode="max")
        # random real tables: the maximiser is unique almost surely
        assert res.map_state == best, method
    assert abs(fgkin.infer(g, ev, method="exact", mode="max").log_z - logmax) < 1e-10


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_batched_equals_one_at_a_time(seed):
    rng = np.random.default_rng(seed)
    g = random_tree(rng, 6, max_card=3)
    names = list(g.variables)
    B = 7
    hard = rng.integers(0, g.variables[names[0]].cardinality, B)
    soft = rng.random((B, g.variables[names[1]].cardinality)) + 0.01
    for method in ("bp", "exact"):
        batch = fgkin.infer(g, {names[0]: fgkin.States(hard), names[1]: soft}, method=method)
        assert batch.marginals[names[2]].shape == (B, g.variables[names[2]].cardinality)
        for b in range(B):
            one = fgkin.infer(g, {names[0]: int(hard[b]), names[1]: soft[b]}, method=method)
            for v in names:
                np.testing.assert_allclose(batch.marginals[v][b], one.marginals[v], atol=1e-13)
            assert abs(batch.log_z[b] - one.log_z) < 1e-10


def test_zero_entries_and_deterministic_factors_on_trees():
    rng = np.random.default_rng(5)
    for _ in range(20):
        g = random_tree(rng, 7, zeros=True)
        try:
            ref, logz = marginals(g)
        except FloatingPointError:  # pragma: no cover
            continue
        if not np.isfinite(logz):
            continue
        res = fgkin.infer(g)
        for v in g.variables:
            np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)
        assert abs(res.log_z - logz) < 1e-9


def chain(n, K, rng, peaked=False):
    g = FactorGraph()
    for i in range(n):
        g.add_variable(f"x{i}", K)
    g.add_factor(["x0"], rng.random(K) + 0.1)
    T = rng.random((K, K)) + (0.0 if peaked else 0.1)
    if peaked:
        T = np.exp(20 * T)
    for i in range(n - 1):
        g.add_factor([f"x{i}", f"x{i + 1}"], T)
    return g, T


def forward_backward(prior, T, n, ev_last):
    """Independent scaled forward-backward for a homogeneous chain."""
    K = len(prior)
    a = np.empty((n, K))
    a[0] = prior / prior.sum()
    for i in range(1, n):
        x = a[i - 1] @ T
        a[i] = x / x.sum()
    b = np.ones((n, K))
    b[-1] = ev_last
    for i in range(n - 2, -1, -1):
        x = T @ b[i + 1]
        b[i] = x / x.sum()
    m = a * b
    return m / m.sum(axis=1, keepdims=True)


def test_long_chain_does_not_underflow():
    rng = np.random.default_rng(2)
    n, K = 100_000, 8
    g, T = chain(n, K, rng, peaked=True)
    ev_last = np.zeros(K)
    ev_last[3] = 1.0
    res = fgkin.infer(g, {f"x{n - 1}": 3})
    ref = forward_backward(g.factors[0].values, T, n, ev_last)
    for i in (0, 1, n // 2, n - 2, n - 1):
        np.testing.assert_allclose(res.marginals[f"x{i}"], ref[i], atol=1e-10)
    assert np.isfinite(res.log_z)
    # log Z of a chain whose tables are exp(20 u) is of order n * 20: far beyond float range
    assert res.log_z > 1e5


def test_large_cardinality():
    rng = np.random.default_rng(3)
    g, T = chain(30, 200, rng)
    ref = forward_backward(g.factors[0].values, T, 30, np.ones(200))
    res = fgkin.infer(g)
    for i in range(30):
        np.testing.assert_allclose(res.marginals[f"x{i}"], ref[i], atol=1e-12)


def loopy_graph(rng, n=6, K=3):
    g = FactorGraph()
    for i in range(n):
        g.add_variable(f"x{i}", K)
    for i in range(n):
        g.add_factor([f"x{i}", f"x{(i + 1) % n}"], rng.random((K, K)) + 0.5)
    g.add_factor(["x0", "x2", "x4"], rng.random((K, K, K)) + 0.5)
    return g


@pytest.mark.parametrize("schedule", ["sequential", "flooding"])
@pytest.mark.parametrize("damping", [0.0, 0.5])
def test_loopy_bp_converges_close_to_exact(schedule, damping):
    rng = np.random.default_rng(4)
    g = loopy_graph(rng)
    ref, logz = marginals(g)
    res = fgkin.infer(g, method="bp", schedule=schedule, damping=damping, tol=1e-12)
    assert res.converged and 1 < res.iterations < 1000
    err = max(np.abs(res.marginals[v] - ref[v]).max() for v in g.variables)
    assert err < 0.02
    assert abs(res.log_z - logz) < 0.05


def test_loopy_bp_reports_non_convergence():
    rng = np.random.default_rng(4)
    g = loopy_graph(rng)
    with pytest.warns(fgkin.ConvergenceWarning, match="did not converge in 2 iterations"):
        res = fgkin.infer(g, method="bp", max_iter=2)
    assert not res.converged and res.iterations == 2


def test_schedules_reach_the_same_fixed_point():
    rng = np.random.default_rng(6)
    g = loopy_graph(rng, n=5, K=4)
    a = fgkin.infer(g, method="bp", schedule="sequential", tol=1e-13)
    b = fgkin.infer(g, method="bp", schedule="flooding", tol=1e-13, damping=0.3)
    for v in g.variables:
        np.testing.assert_allclose(a.marginals[v], b.marginals[v], atol=1e-10)
    assert abs(a.log_z - b.log_z) < 1e-9


def test_evidence_errors_name_the_variable():
    rng = np.random.default_rng(7)
    g = random_tree(rng, 4)
    with pytest.raises(EvidenceError, match="unknown variable 'nope'"):
        fgkin.infer(g, {"nope": 0})
    K = g.variables["v1"].cardinality
    with pytest.raises(EvidenceError, match=f"'v1': state {K} is not in 0..{K - 1}"):
        fgkin.infer(g, {"v1": K})
    with pytest.raises(EvidenceError, match="'v1' has length 99"):
        fgkin.infer(g, {"v1": np.ones(99)})
    with pytest.raises(EvidenceError, match="'v1' must be finite"):
        fgkin.infer(g, {"v1": np.full(K, np.nan)})
    with pytest.raises(EvidenceError, match="batch size 2, others have 3"):
        fgkin.infer(g, {"v0": fgkin.States([0, 1, 0]), "v1": fgkin.States([0, 1])})


def test_zero_probability_evidence_is_an_error():
    g = FactorGraph()
    g.add_variable("a", 2)
    g.add_variable("b", 2)
    g.add_factor(["a", "b"], np.eye(2))
    for method in ("bp", "exact"):
        with pytest.raises(EvidenceError, match="zero probability"):
            fgkin.infer(g, {"a": 0, "b": 1}, method=method)
    with pytest.raises(EvidenceError, match="set 1 has zero probability"):
        fgkin.infer(g, {"a": fgkin.States([0, 0]), "b": fgkin.States([0, 1])})


def test_exact_refuses_oversized_tables():
    rng = np.random.default_rng(8)
    g = FactorGraph()
    n = 8
    for i in range(n):
        g.add_variable(f"x{i}", 10)
    for i in range(n):
        for j in range(i + 1, n):
            g.add_factor([f"x{i}", f"x{j}"], rng.random((10, 10)))
    with pytest.raises(fgkin.TableSizeError, match="limit is 1,000,000"):
        fgkin.infer(g, method="exact", max_cells=10**6)


def test_population_code_soft_evidence_from_dataframe():
    import pandas as pd

    x = fgkin.PopulationCode("x", 0, 1, 11)
    y = fgkin.PopulationCode("y", 0, 2, 21)
    g = FactorGraph([x, y])
    # y = 2x, as a soft-count table
    xs = np.linspace(0, 1, 200)
    g.add_factor(["x", "y"], x.encode(xs).T @ y.encode(2 * xs) + 1e-9)
    res = fgkin.infer(g, pd.DataFrame({"x": [0.25, 0.6]}))
    yhat = y.decode(res.marginals["y"])
    np.testing.assert_allclose(yhat, [0.5, 1.2], atol=0.03)


def test_result_frame_and_no_warning_on_trees():
    g = random_tree(np.random.default_rng(9), 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = fgkin.infer(g)
    df = res.marginal_frame()
    assert list(df.columns) == ["variable", "state", "label", "probability"]
    np.testing.assert_allclose(df.groupby("variable").probability.sum(), 1.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_query_restricted_tree_bp_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    g = random_tree(rng, 8)
    ev = random_evidence(rng, g, 2)
    ref, logz = marginals(g, ev)
    q = [str(v) for v in rng.choice(list(g.variables), size=2, replace=False)]
    res = fgkin.infer(g, ev, query=q)
    assert sorted(res.marginals) == sorted(q)
    for v in q:
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)
    assert abs(res.log_z - logz) < 1e-10


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_factor_beliefs_equal_brute_force(seed):
    from .naive import joint

    rng = np.random.default_rng(seed)
    g = random_tree(rng, 6)
    ev = random_evidence(rng, g, 2)
    names, p = joint(g, ev)
    p = p / p.sum()
    for method in ("bp", "exact"):
        res = fgkin.infer(g, ev, method=method, factor_beliefs=True)
        for f, fb in zip(g.factors, res.factor_beliefs):
            axes = tuple(i for i, n in enumerate(names) if n not in f.variables)
            ref = p.sum(axis=axes)
            kept = [n for n in names if n in f.variables]
            ref = np.transpose(ref, [kept.index(v) for v in f.variables])
            np.testing.assert_allclose(fb, ref, atol=1e-12)


def test_threaded_single_query_flooding_equals_batched_flooding():
    """B = 1 flooding splits each sweep across threads; B = 3 runs the batch kernel:
    the same fixed point, iteration count and log Z either way."""
    rng = np.random.default_rng(12)
    g = loopy_graph(rng, n=7, K=4)
    soft = rng.random((3, 4)) + 0.1
    kw = dict(method="bp", schedule="flooding", tol=1e-11, damping=0.2)
    batch = fgkin.infer(g, {"x3": soft}, **kw)
    for b in range(3):
        one = fgkin.infer(g, {"x3": soft[b]}, **kw)
        assert one.converged and one.iterations == batch.iterations[b]
        for v in g.variables:
            np.testing.assert_allclose(one.marginals[v], batch.marginals[v][b], atol=1e-12)
        assert abs(one.log_z - batch.log_z[b]) < 1e-10


def test_log_z_with_extreme_evidence_scales():
    """Soft evidence scaled by 1e-250 on every variable (and 1e+250 on some): the
    per-message normalisers leave the range a running product can hold, and
    the tree log Z must still equal the exact engine's (log-space) answer."""
    rng = np.random.default_rng(21)
    n, K = 40, 3
    g, _ = chain(n, K, rng)
    lik = rng.random((n, K)) + 0.1
    scale = np.where(np.arange(n) % 7 == 0, 1e250, 1e-250)
    ev = {f"x{i}": lik[i] * scale[i] for i in range(n)}
    bp = fgkin.infer(g, ev)
    ex = fgkin.infer(g, ev, method="exact")
    assert np.isfinite(bp.log_z)
    assert abs(bp.log_z - ex.log_z) < 1e-8 * abs(ex.log_z)
    for i in (0, n // 2, n - 1):
        np.testing.assert_allclose(bp.marginals[f"x{i}"], ex.marginals[f"x{i}"], atol=1e-12)


def test_marginals_mapping():
    rng = np.random.default_rng(22)
    g = random_tree(rng, 6)
    res = fgkin.infer(g)
    ref, _ = marginals(g, {})
    assert isinstance(res.marginals, fgkin.inference.Marginals)
    assert list(res.marginals) == list(g.variables) and len(res.marginals) == len(g.variables)
    plain = dict(res.marginals)
    for v in g.variables:
        np.testing.assert_allclose(plain[v], ref[v], atol=1e-12)
    assert "missing" not in res.marginals
    with pytest.raises(KeyError):
        res.marginals["missing"]
    assert list(fgkin.infer(g, query=[list(g.variables)[2]]).marginals) == [list(g.variables)[2]]


@pytest.mark.parametrize("mode", ["sum", "max"])
def test_batch_major_blocks_equal_one_at_a_time_and_brute_force(mode):
    """B = 18 T + 1 evidence sets (T threads) on a tree of small factors take
    the batch-major block kernel (blocks of 19, the last one partial):
    every marginal, log Z and MAP state equal the one-query kernel's, and
    brute force; a pruned query plan gives the same queried marginals."""
    from fgkin import batch_major

    rng = np.random.default_rng(23)
    g = random_tree(rng, 9, max_card=4, max_arity=3)
    names = list(g.variables)
    B = 18 * numba.get_num_threads() + 1
    hard = rng.integers(0, g.variables[names[0]].cardinality, B)
    soft = rng.random((B, g.variables[names[3]].cardinality)) + 0.01
    cg = g.compile()
    assert batch_major.eligible(cg) and batch_major.block_width(cg, B, numba.get_num_threads()) >= 8
    batch = fgkin.infer(g, {names[0]: fgkin.States(hard), names[3]: soft}, mode=mode)
    query = fgkin.infer(g, {names[0]: fgkin.States(hard), names[3]: soft}, mode=mode, query=[names[5]])
    for b in (0, 18, 19, B - 1):
        ev = {names[0]: int(hard[b]), names[3]: soft[b]}
        one = fgkin.infer(g, ev, mode=mode)
        for v in names:
            np.testing.assert_allclose(batch.marginals[v][b], one.marginals[v], atol=1e-13)
        np.testing.assert_allclose(query.marginals[names[5]][b], one.marginals[names[5]], atol=1e-13)
        if mode == "sum":
            ref, logz = marginals(g, ev)
            for v in names:
                np.testing.assert_allclose(batch.marginals[v][b], ref[v], atol=1e-12)
            assert abs(batch.log_z[b] - logz) < 1e-10
        else:
            assert {v: int(s[b]) for v, s in batch.map_state.items()} == one.map_state


def test_batch_major_zero_probability_set_is_named():
    g = FactorGraph()
    g.add_variable("a", 2)
    g.add_variable("b", 2)
    g.add_factor(["a", "b"], [[1.0, 0.0], [0.0, 1.0]])
    a = np.zeros(40, np.int64)
    b = np.zeros(40, np.int64)
    b[27] = 1
    with pytest.raises(EvidenceError, match="set 27"):
        fgkin.infer(g, {"a": fgkin.States(a), "b": fgkin.States(b)})


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_batch_major_equals_one_at_a_time_on_random_trees(seed):
    """Hypothesis twin of the batched-equals-one-at-a-time property for the
    batch-major kernel (B = 10 T + 1 on T threads: blocks of 11, the last partial)."""
    from fgkin import batch_major

    rng = np.random.default_rng(seed)
    g = random_tree(rng, 7, max_card=3)
    names = list(g.variables)
    B = 10 * numba.get_num_threads() + 1   # blocks of 11 and a partial one
    assert batch_major.eligible(g.compile()) and batch_major.block_width(g.compile(), B, numba.get_num_threads()) >= 8
    soft = rng.random((B, g.variables[names[1]].cardinality)) + 0.01
    hard = rng.integers(0, g.variables[names[0]].cardinality, B)
    batch = fgkin.infer(g, {names[0]: fgkin.States(hard), names[1]: soft})
    for b in rng.choice(B, 4, replace=False):
        one = fgkin.infer(g, {names[0]: int(hard[b]), names[1]: soft[b]})
        for v in names:
            np.testing.assert_allclose(batch.marginals[v][b], one.marginals[v], atol=1e-13)
        assert abs(batch.log_z[b] - one.log_z) < 1e-10


def test_batched_tree_with_a_variable_in_no_factor():
    """A variable outside every factor (its marginal is its evidence) next to a
    chain, with a batch large enough for the block kernel; also the
    one-query kernel."""
    g = FactorGraph()
    g.add_variable("lonely", 5)
    for v in ("a", "b"):
        g.add_variable(v, 2)
    g.add_factor(["a", "b"], [[1.0, 2.0], [3.0, 4.0]])
    B = 16 * numba.get_num_threads()
    soft = np.random.default_rng(3).random((B, 5)) + 0.1
    res = fgkin.infer(g, {"lonely": soft})
    np.testing.assert_allclose(res.marginals["lonely"], soft / soft.sum(axis=1, keepdims=True), atol=1e-14)
    np.testing.assert_allclose(res.marginals["b"], np.tile([0.4, 0.6], (B, 1)), atol=1e-14)
    np.testing.assert_allclose(res.log_z, np.log(10.0 * soft.sum(axis=1)), atol=1e-12)
    one = fgkin.infer(g, {"lonely": soft[3]})
    np.testing.assert_allclose(one.marginals["lonely"], res.marginals["lonely"][3], atol=1e-14)
    assert abs(one.log_z - res.log_z[3]) < 1e-12


def test_set_factor_values_updates_the_compiled_graph_in_place():
    """EM changes every table in every M-step: the compiled arrays are rewritten in place
    (the same CompiledGraph object) and both engines then answer for the new tables."""
    rng = np.random.default_rng(24)
    g = loopy_graph(rng, n=5, K=3)
    cg = g.compile()
    fgkin.infer(g, method="exact")            # caches an elimination tree built on the old tables
    fgkin.infer(g, method="bp")
    for i, f in enumerate(g.factors):
        g.set_factor_values(i, rng.random(f.values.shape) * 10.0 ** rng.uniform(-5, 5))
    assert g.compile() is cg
    ref, logz = marginals(g, {"x1": 2})
    ex = fgkin.infer(g, {"x1": 2}, method="exact")
    bp = fgkin.infer(g, {"x1": 2}, method="bp", tol=1e-12)
    fresh = fgkin.infer(g.copy(), {"x1": 2}, method="bp", tol=1e-12)
    assert abs(ex.log_z - logz) < 1e-10 and abs(bp.log_z - fresh.log_z) < 1e-12
    for v in g.variables:
        np.testing.assert_allclose(ex.marginals[v], ref[v], atol=1e-12)
        np.testing.assert_allclose(bp.marginals[v], fresh.marginals[v], atol=1e-14)
    with pytest.raises(fgkin.ModelError, match="shape"):
        g.set_factor_values(0, np.ones((2, 2)))
    with pytest.raises(fgkin.ModelError, match="all zero"):
        g.set_factor_values(0, np.zeros((3, 3)))
    with pytest.raises(fgkin.ModelError, match="no factor 99"):
        g.set_factor_values(99, np.ones((3, 3)))
    # a table beyond float64's range relative to its maximum flags the factor as lossy, a normal one clears it
    g.set_factor_values(0, np.array([[1e300, 1e-300, 1.0]] * 3))

    assert cg.lossy == (0,)
    g.set_factor_values(0, np.ones((3, 3)))
    assert cg.lossy == ()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 12), zeros=st.booleans())
def test_pairwise_tree_fast_path_equals_brute_force(seed, n, zeros):
    """One query on a forest of unary and pairwise factors takes fgkin.pair_tree (variable-to-variable
    messages): marginals, log Z, max-marginals and MAP equal brute force."""
    from fgkin import pair_tree

    rng = np.random.default_rng(seed)
    g = random_tree(rng, n, max_card=4, max_arity=2, zeros=zeros)
    if rng.random() < 0.5 and n > 2:   # a second component
        g.add_variable("lone", 3)
        g.add_factor(["lone"], rng.random(3) + 0.1)
    assert pair_tree.plan(g.compile()) is not None
    ev = random_evidence(rng, g, int(rng.integers(0, 3)))
    from .naive import joint

    if joint(g, ev)[1].sum() == 0:
        with pytest.raises(EvidenceError, match="zero probability"):
            fgkin.infer(g, ev)
        return
    ref, logz = marginals(g, ev)
    res = fgkin.infer(g, ev)
    assert res.exact and res.method == "bp"
    for v in g.variables:
        np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)
    assert abs(res.log_z - logz) < 1e-10
    best, logmax, _ = map_state(g, ev)
    mx = fgkin.infer(g, ev, mode="max")
    generic = fgkin.infer(g, ev, mode="max", query=list(g.variables))   # the pruned-plan generic kernel
    if not zeros:   # with exact zeros the maximiser can tie
        assert mx.map_state == best
    for v in g.variables:
        np.testing.assert_allclose(mx.marginals[v], generic.marginals[v], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 10), n_ev=st.integers(0, 4))
def test_pair_tree_sparse_and_dense_evidence_equal_brute_force(seed, n, n_ev):
    """fgkin.pair_tree reads one query's likelihoods at offsets: infer passes only the observed variables'
    (after a shared block of ones, whose products it skips on variables with one child and nothing local);
    a batch of one passes a dense row. Both equal brute force (marginals, log Z, max-marginals' argmax),
    with chains, branching, unary tables and zeros in the soft evidence."""
    from fgkin.evidence import SparseEvidence, _evidence_items, evidence_matrix
    from fgkin.inference import run_bp

    rng = np.random.default_rng(seed)
    g = FactorGraph()
    for i in range(n):
        g.add_variable(f"x{i}", int(rng.integers(2, 5)))
    for i in range(1, n):   # a path, with a branch now and then
        parent = i - 1 if rng.random() < 0.7 else int(rng.integers(0, i))
        scope = [f"x{parent}", f"x{i}"] if rng.random() < 0.5 else [f"x{i}", f"x{parent}"]
        g.add_factor(scope, rng.random([g.variables[v].cardinality for v in scope]) + 0.05)
    for i in rng.choice(n, size=int(rng.integers(0, n // 2 + 1)), replace=False):
        g.add_factor([f"x{i}"], rng.random(g.variables[f"x{i}"].cardinality) + 0.1)
    ev = {}
    for v in rng.choice(list(g.variables), size=min(n_ev, n), replace=False):
        K = g.variables[v].cardinality
        if rng.random() < 0.5:
            ev[str(v)] = int(rng.integers(K))
        else:
            lik = rng.random(K) + 0.01
            lik[int(rng.integers(K))] = 0.0
            ev[str(v)] = lik   # a float array: soft evidence
    cg = g.compile()
    dense, _ = evidence_matrix(g, cg, ev)
    sparse = SparseEvidence.build(cg, _evidence_items(g, ev)[0])
    np.testing.assert_array_equal(sparse.dense(cg), dense)
    from .naive import joint

    if joint(g, ev)[1].sum() == 0:
        return
    ref, logz = marginals(g, ev)
    best, _, _ = map_state(g, ev)
    for out in (run_bp(g, sparse), run_bp(g, dense)):
        for v in g.variables:
            i = cg.var_index[v]
            np.testing.assert_allclose(out.beliefs[0, cg.var_off[i]:cg.var_off[i + 1]], ref[v], atol=1e-12)
        assert abs(out.log_z[0] - logz) < 1e-10
    for out in (run_bp(g, sparse, mode="max"), run_bp(g, dense, mode="max")):
        for v in g.variables:
            i = cg.var_index[v]
            assert int(np.argmax(out.beliefs[0, cg.var_off[i]:cg.var_off[i + 1]])) == best[v]


@pytest.mark.parametrize("K", [15, 50])
def test_pairwise_fast_path_equals_generic_kernel_on_long_chains_and_trees(K):
    """Where brute force cannot go (hundreds of variables, K = 15 and 50: the vectorised loops' remainders,
    zero entries skipped in the axpys, unnormalised upward products), fgkin.pair_tree equals the generic
    edge-by-edge kernel: marginals, max-marginals and log Z, also with likelihoods of 1e-200 and 1e200 on
    many variables (products that leave the safe range are renormalised and resent)."""
    from fgkin import pair_tree

    rng = np.random.default_rng(K)
    g = FactorGraph()
    n = 300
    for i in range(n):
        g.add_variable(str(i), K)
    g.add_factor(["0"], rng.random(K) + 0.1)
    for i in range(1, n):
        parent = i - 1 if i % 7 else int(rng.integers(0, i))   # a chain with branches
        t = rng.random((K, K)) * (rng.random((K, K)) > 0.2) + np.eye(K)
        g.add_factor([str(parent), str(i)] if i % 2 else [str(i), str(parent)], t if i % 2 else t.T)
        if i % 11 == 0:
            g.add_factor([str(i)], rng.random(K) + 0.01)
    assert pair_tree.plan(g.compile()) is not None
    scale = {str(i): fgkin.Likelihood((rng.random(K) + 0.01) * (1e-200 if i % 3 else 1e200))
             for i in range(0, n, 2)}
    hard = {str(i): int(rng.integers(0, K)) for i in range(5, n, 37)}
    everyone = list(g.variables)
    for ev in ({}, hard, scale, {**scale, **hard}):
        for mode in ("sum", "max"):
            fast = fgkin.infer(g, ev, mode=mode)
            generic = fgkin.infer(g, ev, mode=mode, query=everyone)   # the generic kernel (pruned plan)
            for v in everyone:
                np.testing.assert_allclose(fast.marginals[v], generic.marginals[v], rtol=1e-9, atol=1e-13)
            if mode == "sum":
                assert abs(fast.log_z - generic.log_z) < 1e-9 * max(1.0, abs(generic.log_z))


def test_tree_roots_follow_the_variable_order_not_the_names():
    """Each tree component's root is its first variable in the graph's order, whatever the names: names
    that sort against that order, and names that do not compare at all (an int next to strings; Variable
    refuses a non-string name, but a renamed one gets into a graph), give brute force's answers."""
    rng = np.random.default_rng(13)
    names = ["z", "b", "10", "9", "y", "a"]
    vs = [fgkin.Variable(n, k) for n, k in zip(names, [2, 3, 2, 4, 3, 2])]
    vs[3].name = 9   # an int among strings: min() over names would raise TypeError
    g = FactorGraph(vs)
    card = {v.name: v.cardinality for v in vs}
    for scope in (["z", "b"], ["10", "b"], [9, "10"], ["y", "a"]):   # two components: z-b-10-9 and y-a
        g.add_factor(scope, rng.random([card[v] for v in scope]) + 0.1)
    g.add_factor([9], rng.random(4) + 0.1)
    cg = g.compile()
    assert cg.is_forest
    assert cg.tree_roots.tolist() == [0, 4]   # "z" and "y": first in the graph's order
    ev = {"10": 1}
    ref, logz = marginals(g, ev)
    for kw in ({}, {"query": ["b"]}, {"mode": "max"}):
        res = fgkin.infer(g, ev, method="bp", **kw)
        if kw.get("mode") == "max":
            assert res.map_state == map_state(g, ev)[0]
            continue
        assert abs(res.log_z - logz) < 1e-10
        for v in res.marginals:
            np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)


def test_argmax_states_equals_numpy_argmax_per_variable():
    """The max-mode MAP states come from one kernel pass (fgkin.kernels.argmax_states): it equals
    np.argmax over each variable's columns, ties (first maximum) and NaN (the first NaN) included."""
    from fgkin.kernels import argmax_states

    rng = np.random.default_rng(21)
    card = rng.integers(1, 6, 40)
    off = np.concatenate([[0], np.cumsum(card)]).astype(np.int64)
    bel = rng.integers(0, 3, (7, off[-1])).astype(float)   # small integers: many ties
    bel[2, off[5]:off[6]] = np.nan
    bel[3, off[7] + card[7] - 1] = np.nan
    for idx in (np.arange(len(card)), np.array([39, 3, 7, 5], np.int64)):
        got = argmax_states(bel, off, idx)
        want = np.array([[np.argmax(row[off[i]:off[i + 1]]) for i in idx] for row in bel])
        np.testing.assert_array_equal(got, want)
    g = FactorGraph()   # and through infer: batched and single MAP states of a chain equal brute force
    for i in range(5):
        g.add_variable(f"x{i}", int(card[i]) + 1)
    for i in range(4):
        g.add_factor([f"x{i}", f"x{i + 1}"], rng.random((int(card[i]) + 1, int(card[i + 1]) + 1)) + 0.05)
    best = [map_state(g, {"x0": s})[0] for s in (0, 1)]
    res = fgkin.infer(g, {"x0": fgkin.States([0, 1])}, mode="max")
    for v in g.variables:
        assert res.map_state[v].tolist() == [best[0][v], best[1][v]]
    assert fgkin.infer(g, {"x0": 1}, mode="max", query=["x3", "x1"]).map_state == {"x3": best[1]["x3"],
                                                                                    "x1": best[1]["x1"]}
