"""Exact inference: triangulation heuristics, fast refusals, memory bounds, pruning, batches."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import fgkin
from fgkin import jtree
from fgkin import triangulation as tri

PATHS = {"static": {}, "shared": {"_STATIC_CELLS": 0, "_SHARED_CELLS_PER_VAR": 10**9},
         "programs": {"_STATIC_CELLS": 0, "_SHARED_CELLS_PER_VAR": 0},
         "numpy": {"_STATIC_CELLS": 0, "_SHARED_CELLS_PER_VAR": 0, "_KERNEL_LARGEST": 0}}


@pytest.fixture(params=list(PATHS))
def engine_path(request, monkeypatch):
    """Each of the exact engine's four paths: one numba program for every evidence pattern (small networks), the
    same evidence-free program for a batch's sets with patterns of their own (chunks of sets side by side), a
    numba program per pattern, the numpy engine per pattern (its plain twin)."""
    for name, value in PATHS[request.param].items():
        monkeypatch.setattr(jtree, name, value)
    return request.param


def grid(n, seed=0, card=2):
    rng = np.random.default_rng(seed)
    g = fgkin.FactorGraph()
    for i in range(n * n):
        g.add_variable(f"x{i}", card)
    for i in range(n):
        for j in range(n):
            if i + 1 < n:
                g.add_factor([f"x{i * n + j}", f"x{(i + 1) * n + j}"], rng.random((card, card)) + 0.1)
            if j + 1 < n:
                g.add_factor([f"x{i * n + j}", f"x{i * n + j + 1}"], rng.random((card, card)) + 0.1)
    return g


def random_scopes(rng, n):
    return [tuple(rng.choice(n, size=min(n, int(rng.integers(1, 5))), replace=False).tolist())
            for _ in range(int(rng.integers(0, 50)))]


@pytest.mark.parametrize("seed", range(12))
def test_numba_triangulation_equals_python_twin(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 40))
    scopes = random_scopes(rng, n)
    cards = rng.integers(1, 5, size=n).tolist()
    for crit in tri.CRITERIA:
        for ties in (None, seed + 100):
            r1 = None if ties is None else np.random.default_rng(ties)
            r2 = None if ties is None else np.random.default_rng(ties)
            assert tri.greedy_order(n, scopes, cards, crit, r1) == tri.greedy_order_python(n, scopes, cards, crit, r2)


@pytest.mark.parametrize("seed", range(6))
def test_triangulation_is_an_elimination_and_total_counts_maximal_cliques(seed):
    rng = np.random.default_rng(50 + seed)
    n = int(rng.integers(5, 30))
    scopes = random_scopes(rng, n)
    cards = rng.integers(2, 4, size=n).tolist()
    order, cliques, total, _, held = tri.best_order(n, scopes, cards)
    assert sorted(order) == list(range(n))
    # replay the elimination independently: each clique is the variable and its current neighbours
    adj = {v: set() for v in range(n)}
    for sc in scopes:
        for a, b in itertools.permutations(sc, 2):
            adj[a].add(b)
    for v, c in zip(order, cliques):
        assert c == (v,) + tuple(sorted(adj[v]))
        for a in adj[v]:
            adj[a] |= adj[v] - {a}
            adj[a].discard(v)
        del adj[v]
    sets = [set(c) for c in cliques]
    maximal = [c for i, c in enumerate(sets) if not any(c < d for j, d in enumerate(sets) if j != i)]
    assert total == sum(int(np.prod([cards[v] for v in c])) for c in maximal)
    sizes = [int(np.prod([cards[x] for x in c])) for c in cliques]
    assert held == max(sizes) + 2 * sum(sz // cards[v] for v, sz in zip(order, sizes))


@pytest.mark.parametrize("seed", [7, 12, 31, 45])   # pair graphs where random tie-breaks beat every heuristic
def test_random_ties_only_above_threshold(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(10, 30))
    scopes = [tuple(rng.choice(n, size=2, replace=False).tolist()) for _ in range(int(1.5 * n))]
    cards = rng.integers(2, 4, size=n).tolist()
    det = min((tri.greedy_order(n, scopes, cards, c) for c in tri.CRITERIA), key=lambda r: r[2])
    # above the threshold: the random-tie runs refine the deterministic best (here strictly)
    full = tri.best_order(n, scopes, cards, n_random=3, random_above=0)
    assert full[2] < det[2] and "random ties" in full[3]
    # at or below it: only the deterministic runs, their best exactly
    skip = tri.best_order(n, scopes, cards, n_random=3, random_above=det[2])
    assert skip[2] == det[2] and "random" not in skip[3]
    assert tri.best_order(n, scopes, cards, n_random=3, random_above=det[2] - 1)[2] == full[2]


def test_refusal_stops_during_ordering():
    g = grid(40)
    n = len(g.variables)
    with pytest.raises(fgkin.TableSizeError, match="for each clique and for all tables held at once") as err:
        fgkin.infer(g, method="exact", max_cells=2**14)
    # the heuristics stopped at their first oversized clique, long before completing an order
    assert err.value.eliminated < n // 2
    assert err.value.cells > 2**14 or err.value.held > 2**14


def test_limit_bounds_the_tables_held_at_once():
    rng = np.random.default_rng(3)
    g = fgkin.FactorGraph()
    for i in range(16):
        g.add_variable(f"v{i}", 100)
    for i in range(15):   # a chain: cliques of 10,000 cells, separators of 100
        g.add_factor([f"v{i}", f"v{i + 1}"], rng.random((100, 100)) + 0.01)
    # held at once: the largest clique and the messages both ways, 10,000 + 2 x (15 x 100 + 1) = 13,002 in all;
    # the ordering stops when the running count passes the limit (10,000 + 2 x 11 x 100 = 12,200)
    with pytest.raises(fgkin.TableSizeError, match="12,200 cells at once"):
        fgkin.infer(g, method="exact", max_cells=12_000)
    res = fgkin.infer(g, {"v3": 7}, method="exact", max_cells=14_000)
    bp = fgkin.infer(g, {"v3": 7})
    assert abs(res.log_z - bp.log_z) < 1e-9
    for n in g.variables:
        np.testing.assert_allclose(res.marginals[n], bp.marginals[n], atol=1e-12)
    # max mode keeps every clique table (150,100 cells here): refused under the same limit, with the reason
    with pytest.raises(fgkin.TableSizeError, match="keeps every clique table"):
        fgkin.infer(g, method="exact", mode="max", max_cells=14_000)


def test_limit_past_the_machines_memory_is_a_named_memory_error():
    g = grid(40)   # treewidth 40: cliques of 2**41 cells once nothing stops the ordering
    with pytest.raises(MemoryError, match="GiB of memory available") as err:
        fgkin.infer(g, method="exact", max_cells=2**62)
    assert isinstance(err.value, fgkin.FgkinError)
    assert err.value.held > 2**40


# -- the evidence-absorbing engine against brute force ---------------------------------------------------------

def random_bn(rng, n=7, max_parents=3):
    bn = fgkin.BayesianNetwork()
    for i in range(n):
        bn.add_variable(f"v{i}", int(rng.integers(2, 4)))
    for i in range(n):
        parents = [f"v{j}" for j in rng.choice(i, size=min(i, int(rng.integers(0, max_parents + 1))), replace=False)]
        k = bn.variables[f"v{i}"].cardinality
        n_conf = int(np.prod([bn.variables[p].cardinality for p in parents]))
        t = rng.dirichlet(np.ones(k) * 0.7, size=n_conf).T
        bn.add_cpd(f"v{i}", parents, t)
    return bn


def brute_force(graph, ev_rows):
    """Joint table times the likelihood rows: marginals and log Z, per evidence set."""
    names = list(graph.variables)
    joint = np.ones([graph.variables[n].cardinality for n in names])
    for f in graph.factors:
        joint = joint * _expand(f, names)
    out = []
    for lik in ev_rows:
        p = joint.copy()
        for i, n in enumerate(names):
            shape = [1] * len(names)
            shape[i] = -1
            p = p * lik[n].reshape(shape)
        z = p.sum()
        out.append((np.log(z), {n: p.sum(axis=tuple(a for a in range(len(names)) if a != i)) / z
                                for i, n in enumerate(names)}))
    return out


def _expand(f, names):
    perm = sorted(range(len(f.variables)), key=lambda a: names.index(f.variables[a]))
    t = f.values.transpose(perm)
    shape = [f.values.shape[f.variables.index(n)] if n in f.variables else 1 for n in names]
    return t.reshape(shape)


def random_evidence(rng, graph, B):
    """B evidence sets observing different variables: hard (as batches of states with -1 where unobserved
    turned into likelihood rows), soft, or nothing."""
    rows = []
    for _ in range(B):
        lik = {}
        for n, v in graph.variables.items():
            u = rng.random()
            if u < 0.3:
                e = np.zeros(v.cardinality)
                e[rng.integers(v.cardinality)] = 1.0
            elif u < 0.4:
                e = rng.random(v.cardinality) + 0.05
            else:
                e = np.ones(v.cardinality)
            lik[n] = e
        rows.append(lik)
    return rows


@pytest.mark.parametrize("retriangulate", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_junction_engine_equals_brute_force_on_random_networks(seed, retriangulate, monkeypatch, engine_path):
    if retriangulate:   # a new elimination order for every evidence pattern, however small the plan
        monkeypatch.setattr(jtree, "_RETRIANGULATE_CELLS", 0)
    rng = np.random.default_rng(seed)
    bn = random_bn(rng)
    rows = random_evidence(rng, bn, 12)
    ref = brute_force(bn, rows)
    ev = {n: np.array([r[n] for r in rows]) for n in bn.variables}
    res = fgkin.infer(bn, ev, method="exact")
    for b, (lz, marg) in enumerate(ref):
        assert abs(res.log_z[b] - lz) < 1e-11
        for n in bn.variables:
            np.testing.assert_allclose(res.marginals[n][b], marg[n], atol=1e-13)
    # single queries give the batch's answers
    for b in (0, 5):
        one = fgkin.infer(bn, {n: rows[b][n] for n in bn.variables}, method="exact")
        assert abs(one.log_z - ref[b][0]) < 1e-11
    # a query on a few variables: barren ones pruned; without log Z, separated parts too
    q = ["v2", "v5"]
    for lzflag in (True, False):
        part = fgkin.infer(bn, ev, method="exact", query=q, compute_log_z=lzflag)
        for b, (lz, marg) in enumerate(ref):
            for n in q:
                np.testing.assert_allclose(part.marginals[n][b], marg[n], atol=1e-13)
            if lzflag:
                assert abs(part.log_z[b] - lz) < 1e-11


@pytest.mark.parametrize("seed", range(4))
def test_junction_engine_equals_brute_force_on_loopy_factor_graphs(seed, monkeypatch, engine_path):
    monkeypatch.setattr(jtree, "_RETRIANGULATE_CELLS", 0 if seed % 2 else 2**40)
    rng = np.random.default_rng(100 + seed)
    g = grid(3, seed=seed, card=3)
    rows = random_evidence(rng, g, 10)
    ref = brute_force(g, rows)
    ev = {n: np.array([r[n] for r in rows]) for n in g.variables}
    res = fgkin.infer(g, ev, method="exact", query=["x4", "x8"], compute_log_z=False)
    full = fgkin.infer(g, ev, method="exact")
    for b, (lz, marg) in enumerate(ref):
        assert abs(full.log_z[b] - lz) < 1e-11
        for n in g.variables:
            np.testing.assert_allclose(full.marginals[n][b], marg[n], atol=1e-13)
        for n in ("x4", "x8"):
            np.testing.assert_allclose(res.marginals[n][b], marg[n], atol=1e-13)


def test_compute_log_z_false_skips_what_the_evidence_separates_and_reports_nan(engine_path):
    # chain a - b - c - d: hard evidence on b separates a from c and d
    rng = np.random.default_rng(7)
    g = fgkin.FactorGraph()
    for n in "abcd":
        g.add_variable(n, 3)
    for u, v in ("ab", "bc", "cd"):
        g.add_factor([u, v], rng.uniform(0.1, 1.0, (3, 3)))
    ev = {"b": fgkin.States([0, 2]), "d": fgkin.States([1, 1])}
    rows = [{"b": 0, "d": 1}, {"b": 2, "d": 1}]
    ref = brute_force(g, [{n: np.eye(3)[r[n]] if n in r else np.ones(3) for n in "abcd"} for r in rows])
    for method in ("exact", "bp"):
        res = fgkin.infer(g, ev, method=method, query=["a"], compute_log_z=False)
        assert np.all(np.isnan(res.log_z))
        for b, (_, marg) in enumerate(ref):
            np.testing.assert_allclose(res.marginals["a"][b], marg["a"], atol=1e-13)
    full = fgkin.infer(g, ev, method="exact", query=["a"])
    np.testing.assert_allclose(full.log_z, [lz for lz, _ in ref], atol=1e-12)
    # evidence of probability zero beyond b: checked with log Z; without it, a path that skips the part
    # beyond b does not look at it (documented), one that runs the whole graph still raises
    g2 = fgkin.FactorGraph()
    for n in "abcd":
        g2.add_variable(n, 2)
    g2.add_factor(["a", "b"], [[1.0, 2.0], [3.0, 1.0]])
    g2.add_factor(["b", "c"], [[1.0, 1.0], [1.0, 1.0]])
    g2.add_factor(["c", "d"], [[1.0, 0.0], [1.0, 0.0]])   # d = 1 is impossible
    impossible = {"b": 0, "d": 1}
    with pytest.raises(fgkin.EvidenceError, match="zero probability"):
        fgkin.infer(g2, impossible, method="exact", query=["a"])
    try:
        res = fgkin.infer(g2, impossible, method="exact", query=["a"], compute_log_z=False)
    except fgkin.EvidenceError:
        assert engine_path == "static"   # small networks run one program over the whole graph
    else:
        assert engine_path != "static"
        np.testing.assert_allclose(res.marginals["a"], [0.25, 0.75], atol=1e-15)   # P(a | b = 0)
        assert np.isnan(res.log_z)


def test_zero_probability_and_underflow_fall_back_to_log_space(engine_path):
    g = fgkin.FactorGraph()
    for n in "abc":
        g.add_variable(n, 2)
    g.add_factor(["a", "b"], [[1e300, 1e-300], [1e-300, 1e-300]])
    g.add_factor(["b", "c"], [[1e-300, 1e-300], [1e-300, 1e300]])
    res = fgkin.infer(g, method="exact")       # entries spanning 1e600: the log-space engine
    # Z = sum_b (sum_a f1) (sum_c f2) = (1e300 + 1e-300) 2e-300 + 2e-300 (1e-300 + 1e300) = 4
    assert abs(res.log_z - np.log(4.0)) < 1e-12
    np.testing.assert_allclose(res.marginals["b"], [0.5, 0.5], atol=1e-12)
    bn = random_bn(np.random.default_rng(3), n=4)
    bn.set_factor_values(0, np.eye(bn.variables["v0"].cardinality)[0])   # v0 is surely in state 0
    with pytest.raises(fgkin.EvidenceError, match="set 1 has zero probability"):
        fgkin.infer(bn, {"v0": fgkin.States([0, 1])}, method="exact")


def test_unobserved_marker_in_a_batch_of_hard_states(engine_path):
    bn = random_bn(np.random.default_rng(11), n=6)
    names = list(bn.variables)
    states = np.array([[0, -1, 1, -1, -1, 0], [-1, -1, -1, -1, -1, -1], [1, 0, -1, 1, -1, -1]])
    ev = {n: jtree.hard_rows(states[:, i], bn.variables[n].cardinality) for i, n in enumerate(names)}
    res = fgkin.infer(bn, ev, method="exact")
    for b in range(len(states)):
        single = {n: int(states[b, i]) for i, n in enumerate(names) if states[b, i] >= 0}
        one = fgkin.infer(bn, single, method="exact")
        assert abs(res.log_z[b] - one.log_z) < 1e-12
        for n in names:
            np.testing.assert_allclose(res.marginals[n][b], one.marginals[n], atol=1e-14)
    with pytest.raises(fgkin.EvidenceError, match="outside"):
        jtree.hard_rows([0, -2], 2)


def test_batch_of_repeated_and_distinct_patterns_through_both_engines_equals_single_queries(monkeypatch):
    """One batch whose evidence patterns (unobserved markers, hard and soft evidence) repeat in some rows and not
    in others, with plans split between the numba programs (which share one workspace and write their rows of
    the answer in place) and the numpy engine by their largest clique: every row equals brute force and its own
    single query."""
    monkeypatch.setattr(jtree, "_STATIC_CELLS", 0)
    rng = np.random.default_rng(31)
    bn = random_bn(rng, n=9, max_parents=4)
    names = list(bn.variables)
    cards = [bn.variables[n].cardinality for n in names]
    observed = [rng.random(len(names)) < 0.35 for _ in range(6)]
    pick = rng.integers(0, len(observed), size=16)
    x = bn.sample(len(pick), rng=rng)
    states = np.where(np.array([observed[p] for p in pick]), x, jtree.UNOBSERVED)
    states[3] = jtree.UNOBSERVED   # a row observing nothing
    ev = {n: jtree.hard_rows(states[:, i], cards[i]) for i, n in enumerate(names)}
    soft = rng.random((len(pick), cards[2])) + 0.1
    ev[names[2]] = np.where((pick % 2 == 0)[:, None] & (states[:, 2:3] < 0), soft, ev[names[2]])   # some soft rows
    rows = [{n: ev[n][b] for n in names} for b in range(len(pick))]
    probe = bn.copy()
    fgkin.infer(probe, ev, method="exact")
    eng = probe.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
    largest = sorted(p["largest"] for p in eng.plans.values() if isinstance(p, dict))
    monkeypatch.setattr(jtree, "_KERNEL_LARGEST", max(c for c in largest if c < largest[-1]))   # some each way
    res = fgkin.infer(bn, ev, method="exact")
    eng = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
    plans = [p for p in eng.plans.values() if isinstance(p, dict)]
    assert any("program" in p for p in plans) and any("numpy" in p for p in plans)
    assert len(plans) < len(pick)   # some patterns answered several rows at once
    for b, (lz, marg) in enumerate(brute_force(bn, rows)):
        one = fgkin.infer(bn, rows[b], method="exact")
        assert abs(res.log_z[b] - lz) < 1e-11 and abs(one.log_z - res.log_z[b]) < 1e-12
        for n in names:
            np.testing.assert_allclose(res.marginals[n][b], marg[n], atol=1e-13)
            np.testing.assert_allclose(one.marginals[n], res.marginals[n][b], atol=1e-14)


def test_batch_without_evidence_reuses_evidence_free_tables(engine_path):
    bn = random_bn(np.random.default_rng(12), n=8)
    k0 = bn.variables["v0"].cardinality
    ref = fgkin.infer(bn, method="exact")
    for _ in range(2):   # the second time from the tables cached across queries
        res = fgkin.infer(bn, {"v0": np.ones((3, k0))}, method="exact")
        for n in bn.variables:
            np.testing.assert_allclose(res.marginals[n], np.tile(ref.marginals[n], (3, 1)), atol=1e-14)
        np.testing.assert_allclose(res.log_z, ref.log_z, atol=1e-12)


def _classify_twin(ev, var_off):
    """Plain-numpy twin of ``fgkin._jtree_kernel.classify_rows``: per set and variable, status 0 unobserved (all
    ones), 1 hard (one non-zero entry), 2 soft; the hard state and the log of its likelihood (0 elsewhere)."""
    off = var_off[:-1]
    ones = np.add.reduceat(ev == 1.0, off, axis=1) == np.diff(var_off)
    nz = np.add.reduceat(ev != 0.0, off, axis=1)
    status = np.where(ones, 0, np.where(nz == 1, 1, 2)).astype(np.int8)
    first = np.minimum.reduceat(np.where(ev != 0.0, np.arange(ev.shape[1]), ev.shape[1]), off, axis=1)
    states = np.where(status == 1, first - off, 0)
    with np.errstate(divide="ignore"):
        lw = np.log(np.take_along_axis(ev, np.minimum(first, ev.shape[1] - 1), axis=1))
    return status, states, np.where(status == 1, lw, 0.0)


def test_numba_evidence_classification_equals_numpy_twin():
    from fgkin._jtree_kernel import classify_rows

    rng = np.random.default_rng(21)
    bn = random_bn(rng, n=7)
    rows = random_evidence(rng, bn, 30)
    ev, _ = fgkin.evidence.evidence_matrix(bn, bn.compile(), {n: np.array([r[n] for r in rows]) for n in bn.variables})
    ev[3, :2] = [0.0, 0.25]   # a hard observation whose likelihood is not 1
    var_off = bn.compile().var_off
    got, want = classify_rows(ev, var_off), _classify_twin(ev, var_off)
    assert {1, 2} <= set(np.unique(want[0])) and want[2][3, 0] == np.log(0.25)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


def test_big_clique_with_many_small_operands(engine_path):
    """A child of six parents (a 3^7-cell clique) whose parents also carry small CPDs, soft evidence and
    children: the programs multiply the small operands together first and sum the children's messages and the
    marginals through small tables; every path equals brute force."""
    rng = np.random.default_rng(5)
    bn = fgkin.BayesianNetwork()
    ps = [f"p{i}" for i in range(6)]
    for n in ps + ["c", "k0", "k1", "k2"]:
        bn.add_variable(n, 3)
    for p in ps:
        bn.add_cpd(p, [], rng.dirichlet(np.ones(3)))
    bn.add_cpd("c", ps, rng.dirichlet(np.ones(3), size=3**6).T)
    for i, n in enumerate(["k0", "k1", "k2"]):
        bn.add_cpd(n, [ps[i], ps[i + 1]], rng.dirichlet(np.ones(3), size=9).T)
    rows = random_evidence(rng, bn, 8)
    ref = brute_force(bn, rows)
    res = fgkin.infer(bn, {n: np.array([r[n] for r in rows]) for n in bn.variables}, method="exact")
    for b, (lz, marg) in enumerate(ref):
        assert abs(res.log_z[b] - lz) < 1e-11
        for n in bn.variables:
            np.testing.assert_allclose(res.marginals[n][b], marg[n], atol=1e-13)
    if engine_path != "numpy":   # the grouping was exercised: more products than cliques
        eng = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
        progs = [p.get("program") if isinstance(p, dict) else p for p in eng.plans.values()]
        progs = [p for p in progs if p is not None and not isinstance(p, dict)]
        assert progs and any(p.n_products > p.n_nodes for p in progs)


@pytest.mark.parametrize("chunk", [1, 3, 8])
def test_program_rows_equal_the_one_set_program(chunk):
    """The evidence-free program run on chunks of sets side by side (the last chunk short) gives each set the
    numbers of the same program run on it alone, and flags the same sets whose evidence has probability 0."""
    rng = np.random.default_rng(41)
    bn = random_bn(rng, n=9, max_parents=3)
    bn.set_factor_values(0, np.eye(bn.variables["v0"].cardinality)[0])   # v0 is surely in state 0
    rows = random_evidence(rng, bn, 7)
    ev, _ = fgkin.evidence.evidence_matrix(bn, bn.compile(), {n: np.array([r[n] for r in rows]) for n in bn.variables})
    k0 = bn.variables["v0"].cardinality
    ev[4, :k0] = np.eye(k0)[1]   # set 4 observes the impossible state of v0
    fgkin.infer(bn, method="exact")
    eng = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
    for query in (None, (1, 4)):
        prog = eng.static_program(query, True)
        B, S = ev.shape
        want, wz, wok = np.zeros((B, S)), np.zeros(B), np.ones(B, bool)
        prog.run(ev, np.zeros((B, 0), np.int64), np.zeros((B, 0)), want, wz, wok)
        got, gz, gok = np.zeros((B, S)), np.zeros(B), np.ones(B, bool)
        order = rng.permutation(B)   # any subset of rows, in any order
        prog.run_rows(ev, got, gz, gok, order, chunk)
        assert not wok[4] and wok.sum() == B - 1
        np.testing.assert_array_equal(gok, wok)
        np.testing.assert_allclose(got[wok], want[wok], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(gz[wok], wz[wok], rtol=1e-14)


def test_batch_answers_its_new_patterns_by_the_shared_program(monkeypatch):
    """A batch's sets with new patterns of their own go through the evidence-free program (no plan built for
    them), a pattern with several sets through its own plan; every set equals brute force."""
    monkeypatch.setattr(jtree, "_STATIC_CELLS", 0)
    rng = np.random.default_rng(43)
    bn = random_bn(rng, n=9, max_parents=3)
    names = list(bn.variables)
    rows = random_evidence(rng, bn, 6)
    rows += [rows[0]] * 2   # one pattern three times
    ev = {n: np.array([r[n] for r in rows]) for n in names}
    fgkin.infer(bn, method="exact")
    eng = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)]
    eng.plans.clear()
    assert eng.shares_rows(None, True, fgkin.exact.DEFAULT_MAX_CELLS)
    res = fgkin.infer(bn, ev, method="exact")
    keys = list(eng.plans)
    assert ("static", None, True) in keys and len(keys) == 2   # the shared program and the repeated pattern's plan
    for b, (lz, marg) in enumerate(brute_force(bn, rows)):
        assert abs(res.log_z[b] - lz) < 1e-11
        for n in names:
            np.testing.assert_allclose(res.marginals[n][b], marg[n], atol=1e-13)
    # the same patterns again (at other states): now each gets its plan, as a repeated single query would
    x = bn.sample(len(rows), rng=rng)
    ev2 = {n: np.where(np.isin(ev[n], [0.0, 1.0]).all(axis=1, keepdims=True) & (ev[n].sum(axis=1, keepdims=True) == 1),
                       np.eye(ev[n].shape[1])[x[:, i]], ev[n]) for i, n in enumerate(names)}
    again = fgkin.infer(bn, ev2, method="exact")
    assert len(eng.plans) == 7
    for b, (lz, marg) in enumerate(brute_force(bn, [{n: ev2[n][b] for n in names} for b in range(len(rows))])):
        assert abs(again.log_z[b] - lz) < 1e-11
        np.testing.assert_allclose(again.marginals[names[-1]][b], marg[names[-1]], atol=1e-13)
    # a clique past the numba programs' size (summed by numpy), or past the threshold: every pattern its plan
    monkeypatch.setattr(jtree, "_KERNEL_LARGEST", eng.largest_clique - 1)
    assert not eng.shares_rows(None, True, fgkin.exact.DEFAULT_MAX_CELLS)
    monkeypatch.setattr(jtree, "_KERNEL_LARGEST", 2**20)
    monkeypatch.setattr(jtree, "_SHARED_CELLS_PER_VAR", 0)
    eng.forget()
    eng.plans.clear()
    third = fgkin.infer(bn, ev, method="exact")
    assert ("static", None, True) not in eng.plans and len(eng.plans) == 6
    np.testing.assert_allclose(third.log_z, res.log_z, rtol=1e-13)


def test_program_jobs_merge_axes_only_where_every_operand_allows():
    from fgkin._jtree_kernel import _merge_axes

    # a (2, 3, 4) table: operand 0 in C order merges everything; operand 1 (over the last axis only) lets the
    # first two merge (0 == 0 * 3) but not the last two (0 != 1 * 4)
    dims = np.array([2, 3, 4], np.int64)
    stride = np.array([12, 4, 1, 0, 0, 1], np.int64)
    nd = _merge_axes(dims, 0, 3, stride, np.array([0, 3], np.int64), 2)
    assert nd == 2 and dims[:2].tolist() == [6, 4] and stride[[0, 1, 3, 4]].tolist() == [4, 1, 0, 1]
    # a transposed operand merges nothing
    dims = np.array([2, 3], np.int64)
    stride = np.array([1, 2], np.int64)
    assert _merge_axes(dims, 0, 2, stride, np.array([0], np.int64), 1) == 2 and dims.tolist() == [2, 3]
    # and the programs of a network of binary variables do merge (fewer axes than their cliques' variables)
    bn = random_bn(np.random.default_rng(7), n=9, max_parents=3)
    fgkin.infer(bn, method="exact")
    prog = bn.compile().cache[("junction", fgkin.exact.DEFAULT_MAX_CELLS)].static_program(None, True)
    dims, pj_nd, rj_nd = prog.args.dims, prog.args.pj_nd, prog.args.rj_nd   # len(dims): all jobs' axes before merging
    assert pj_nd.sum() + rj_nd.sum() < 0.8 * dims.size


def test_extreme_likelihood_weights_on_every_path(engine_path):
    """Hard evidence of weight 1e200 or 1e-160 and soft rows scaled by 1e250 or 1e-200, in a batch of different
    patterns: the answers are those of the rows scaled to a maximum of 1, log Z shifted by the scales' logs
    (the weights once overflowed a clique or lost digits below the normal range on some paths)."""
    rng = np.random.default_rng(47)
    bn = random_bn(rng, n=8, max_parents=3)
    names = list(bn.variables)
    rows = random_evidence(rng, bn, 6)
    scales = [1e200, 1e-160, 1e250, 1e-200]
    big = [dict(r) for r in rows]
    shift = np.zeros(len(rows))
    for b, r in enumerate(big):
        for i, n in enumerate(names):
            if not np.all(r[n] == 1.0) and (b + i) % 2 == 0:
                c = scales[(b + i) % len(scales)]
                r[n] = r[n] / r[n].max() * c
                rows[b][n] = r[n] / c
                shift[b] += np.log(c)
    ref = brute_force(bn, [{n: r[n] / r[n].max() if not np.all(r[n] == 1.0) else r[n] for n in names}
                           for r in rows])
    for b in range(len(rows)):   # the unscaled rows' log Z, from the rows at maximum 1
        shift[b] += sum(np.log(rows[b][n].max()) for n in names)
    res = fgkin.infer(bn, {n: np.array([r[n] for r in big]) for n in names}, method="exact")
    for b, (lz, marg) in enumerate(ref):
        assert abs(res.log_z[b] - (lz + shift[b])) < 1e-9 * max(1.0, abs(lz + shift[b]))
        for n in names:
            np.testing.assert_allclose(res.marginals[n][b], marg[n], atol=1e-13)
        one = fgkin.infer(bn, big[b], method="exact")
        assert abs(one.log_z - res.log_z[b]) < 1e-9 * max(1.0, abs(one.log_z))


def test_zero_probability_set_in_a_batch_of_new_patterns(engine_path):
    bn = random_bn(np.random.default_rng(3), n=6)
    bn.set_factor_values(0, np.eye(bn.variables["v0"].cardinality)[0])   # v0 is surely in state 0
    x = bn.sample(4, rng=np.random.default_rng(4))
    states = {n: x[:, i].copy() for i, n in enumerate(bn.variables)}
    for b, n in enumerate(["v1", "v2", "v3", "v4"]):
        states[n][b] = jtree.UNOBSERVED   # four different patterns
    states["v0"][2] = 1   # set 2 is impossible
    with pytest.raises(fgkin.EvidenceError, match="set 2 has zero probability"):
        fgkin.infer(bn, {n: fgkin.States(s) for n, s in states.items()}, method="exact")
    states["v0"][2] = 0
    res = fgkin.infer(bn, {n: fgkin.States(s) for n, s in states.items()}, method="exact")
    assert np.isfinite(res.log_z).all()
