"""The MTRNN's multi-threaded training (fgkin_robots/mtrnn/shards.py): whole sequences per thread."""

import itertools
import os

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.mtrnn import MTRNN, coding
from fgkin_robots.mtrnn.network import Layout, closed_loop_nodes, loss_and_grad, make_batch, open_loop_nodes
from fgkin_robots.mtrnn.shards import ShardedBatch, _balance, resolve_n_jobs, split_nodes


def _problem(seed, lengths, D=3, K=5, nf=4, ns=3):
    rng = np.random.default_rng(seed)
    lay = Layout(D, K, nf, ns, len(lengths))
    theta = rng.uniform(-0.6, 0.6, lay.size)
    tau = np.concatenate([np.full(nf, 2.0), np.full(ns, 7.0)])
    z = np.concatenate([np.clip(np.cumsum(rng.normal(0, 0.3, (T, D)), axis=0), -1, 1) for T in lengths])
    logX = coding.log_encode(z, K, 0.3)
    return lay, theta, tau, logX, np.array([1, 0, 1], np.uint8)


@pytest.mark.parametrize("mode", ["open", "closed"])
@pytest.mark.parametrize("n_shards", [2, 3, 5])
def test_sharded_loss_and_gradient_equal_the_whole_batch(mode, n_shards):
    lengths = (9, 6, 4, 11, 7)
    lay, theta, tau, logX, closed = _problem(3, lengths)
    nodes = open_loop_nodes(lengths, 4) if mode == "open" else closed_loop_nodes(lengths)
    v0, g0 = loss_and_grad(lay, theta, tau, 0.3, make_batch(lay, logX, nodes, closed))
    with ShardedBatch(lay, logX, nodes, closed, n_shards) as sb:
        assert sb.n_shards == n_shards and sb.n_nodes == len(nodes[0])
        assert sb.n_scored == int((nodes[3] >= 0).sum())
        out = np.full_like(theta, np.nan)
        v1, g1 = sb.loss_and_grad(theta, tau, 0.3, out)
        v2, g2 = sb.loss_and_grad(theta, tau, 0.3)  # again: the scratch of the last call is overwritten
    assert g1 is out
    assert v1 == pytest.approx(v0, rel=1e-14) and v2 == v1
    assert np.linalg.norm(g1 - g0) / np.linalg.norm(g0) < 1e-14
    assert np.array_equal(g2, g1)
    # every slow initial state gets its gradient (each from the one shard holding its sequence)
    sl = lay.slices()["u0"]
    assert np.allclose(g1[sl], g0[sl], rtol=1e-13, atol=1e-15) and np.all(g0[sl] != 0)


def test_float32_shards_equal_the_float32_batch():
    lengths = (8, 8, 5)
    lay, theta, tau, logX, closed = _problem(4, lengths)
    nodes = open_loop_nodes(lengths, 3)
    v0, g0 = loss_and_grad(lay, theta, tau, 0.3, make_batch(lay, logX, nodes, closed, dtype=np.float32))
    with ShardedBatch(lay, logX, nodes, closed, 2, dtype=np.float32) as sb:
        v1, g1 = sb.loss_and_grad(theta, tau, 0.3)
    assert g1.dtype == np.float64
    assert v1 == pytest.approx(v0, rel=1e-6)
    assert np.linalg.norm(g1 - g0) / np.linalg.norm(g0) < 1e-6


def test_split_keeps_whole_sequences_with_their_trees():
    lengths = (9, 6, 4, 11, 7, 3)
    nodes = open_loop_nodes(lengths, 3)
    parent, in_row, fb, tgt, seq = nodes
    shards = split_nodes(nodes, 3)
    seen = []
    for p, r, f, t, s in shards:
        ids = sorted(set(s.tolist()))
        seen += ids
        orig = np.flatnonzero(np.isin(seq, ids))  # the shard keeps its nodes in their original order
        assert np.array_equal(r, in_row[orig]) and np.array_equal(t, tgt[orig]) and np.array_equal(f, fb[orig])
        # parents renumbered: the parent of shard node k is the shard node of the original parent
        mapped = np.where(parent[orig] >= 0, np.searchsorted(orig, np.maximum(parent[orig], 0)), -1)
        assert np.array_equal(p, mapped)
        assert np.all(p < np.arange(len(p)))
    assert sorted(seen) == list(range(len(lengths)))
    assert len(split_nodes(nodes, 50)) == len(lengths)  # at most one shard per sequence
    with pytest.raises(DataError, match="n_shards"):
        split_nodes(nodes, 0)
    bad = (parent.copy(), in_row, fb, tgt, seq)
    k = int(np.flatnonzero(seq == 1)[3])
    bad[0][k] = 0  # a node of sequence 1 hanging off the root of sequence 0
    with pytest.raises(DataError, match=f"node {k} .sequence 1. has its parent 0 in sequence 0"):
        split_nodes(bad, 2)


@pytest.mark.parametrize("seed", range(6))
def test_balance_finds_the_best_split_into_two(seed):
    rng = np.random.default_rng(seed)
    sizes = [int(v) for v in rng.integers(1, 100, rng.integers(3, 10))]
    parts = _balance(sizes, 2)
    assert sorted(parts[0] + parts[1]) == list(range(len(sizes))) and all(parts)
    best = min(max(sum(sizes[i] for i in c), sum(sizes) - sum(sizes[i] for i in c))
               for r in range(1, len(sizes)) for c in itertools.combinations(range(len(sizes)), r))
    got = max(sum(sizes[i] for i in p) for p in parts)
    # a greedy deal with moves and swaps: optimal on these small instances or within the smallest size
    assert got - best <= min(sizes)


def test_n_jobs_follows_scikit_learn():
    assert resolve_n_jobs(None) == 1 and resolve_n_jobs(3) == 3
    assert resolve_n_jobs(-1) == (os.cpu_count() or 1)
    for bad in (0, 1.5, "2", True):
        with pytest.raises(DataError, match="n_jobs"):
            resolve_n_jobs(bad)
    with pytest.raises(DataError, match="leaves no core"):
        resolve_n_jobs(-(os.cpu_count() or 1) - 1)


def test_learner_with_two_threads_learns_what_one_thread_learns():
    rng = np.random.default_rng(0)
    s = np.linspace(0, 1, 25)
    demos = [np.column_stack([np.sin(np.pi * s * (k + 1)), np.cos(3 * s + k)]) + rng.normal(0, 0.01, (25, 2))
             for k in range(3)]
    p = dict(n_fast=8, n_slow=3, tau_fast=2.0, tau_slow=8.0, horizon=3, learning_rate=0.02, n_epochs=40)
    one = MTRNN(**p).fit(demos)
    two = MTRNN(**p, n_jobs=2).fit(demos)
    assert np.allclose(two.loss_curve_, one.loss_curve_, rtol=1e-10)
    assert np.allclose(two.theta_, one.theta_, rtol=1e-8, atol=1e-10)
    assert two.loss_curve_[-1] < 0.5 * two.loss_curve_[0]
    with pytest.raises(DataError, match="n_jobs"):
        MTRNN(**p, n_jobs=0).fit(demos)
