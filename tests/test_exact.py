"""Exact inference: triangulation heuristics, fast refusals, memory bounds, pruning, batches."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import fgkin
from fgkin import triangulation as tri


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
    order, cliques, total, _ = tri.best_order(n, scopes, cards)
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


def test_refusal_stops_during_ordering():
    g = grid(40)
    n = len(g.variables)
    with pytest.raises(fgkin.TableSizeError, match="for each clique and for all cliques together") as err:
        fgkin.infer(g, method="exact", max_cells=2**14)
    # the heuristics stopped at their first oversized clique, long before completing an order
    assert err.value.eliminated < n // 2
    assert err.value.cells > 2**14 or err.value.total > 2**14


def test_limit_bounds_the_total_of_all_cliques():
    rng = np.random.default_rng(3)
    g = fgkin.FactorGraph()
    for i in range(16):
        g.add_variable(f"v{i}", 100)
    for i in range(0, 16, 2):   # 8 independent pairs: 8 maximal cliques of 10,000 cells
        g.add_factor([f"v{i}", f"v{i + 1}"], rng.random((100, 100)) + 0.01)
    with pytest.raises(fgkin.TableSizeError, match="in all its cliques"):
        fgkin.infer(g, method="exact", max_cells=50_000)
    res = fgkin.infer(g, method="exact", max_cells=80_000)
    bp = fgkin.infer(g)
    assert abs(res.log_z - bp.log_z) < 1e-9


def test_limit_past_the_machines_memory_is_a_named_memory_error():
    g = grid(40)   # treewidth 40: cliques of 2**41 cells once nothing stops the ordering
    with pytest.raises(MemoryError, match="GiB of memory available") as err:
        fgkin.infer(g, method="exact", max_cells=2**62)
    assert isinstance(err.value, fgkin.FgkinError)
    assert err.value.total > 2**40
