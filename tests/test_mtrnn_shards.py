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


def test_take_nodes_renumbers_parents_and_refuses_an_orphan():
    from fgkin_robots.mtrnn.network import take_nodes

    nodes = closed_loop_nodes([3, 2])   # rows 0-2: sequence 0 (root 0); rows 3-4: sequence 1 (root 3)
    (parent, in_row, fb, tgt, seq), rows = take_nodes(nodes, [3, 4, 0, 1, 2])
    assert parent.tolist() == [-1, 0, -1, 2, 3]
    assert rows.tolist() == [2, 3, 4, 0, 1]
    assert seq.tolist() == [1, 1, 0, 0, 0] and in_row.tolist() == nodes[1][[3, 4, 0, 1, 2]].tolist()
    (parent, *_), rows = take_nodes(nodes, [3, 4])
    assert parent.tolist() == [-1, 0] and rows.tolist() == [-1, -1, -1, 0, 1]
    with pytest.raises(DataError, match="node 2 is taken without its parent 1"):
        take_nodes(nodes, [0, 2])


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


def test_learner_trains_on_shards_when_asked(monkeypatch):
    from fgkin_robots.mtrnn import learner

    built = []

    class Spy(ShardedBatch):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self.n_shards)

    monkeypatch.setattr(learner, "ShardedBatch", Spy)
    demos = [np.column_stack([np.linspace(0, 1, 12) * (k + 1), np.cos(np.linspace(0, 3, 12))]) for k in range(3)]
    p = dict(n_fast=5, n_slow=2, horizon=2, n_epochs=2)
    MTRNN(**p).fit(demos)
    assert built == [1]   # one shard: the caller's thread only
    MTRNN(**p, n_jobs=2).fit(demos)
    assert built == [1, 2]
    MTRNN(**p, n_jobs=5).fit(demos)   # at most one shard per sequence
    assert built == [1, 2, 3]


def test_overlapping_blas_limits_restore_the_counts_found_first(monkeypatch):
    # two trainings in two threads, the first to start leaving first: one limit for both, set at the first
    # entry and restored at the last exit (a controller standing in for threadpoolctl's records the calls)
    import threading

    from fgkin_robots.mtrnn import shards

    state = {"threads": 4}
    log = []

    class Limiter:
        def __init__(self, limits):
            self.saved = state["threads"]
            state["threads"] = limits
            log.append(("set", limits))

        def restore_original_limits(self):
            state["threads"] = self.saved
            log.append(("restore", self.saved))

    class Controller:
        def limit(self, limits, user_api):
            assert user_api == "blas"
            return Limiter(limits)

    monkeypatch.setattr(shards, "_CONTROLLER", Controller())
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def a():
        with shards._blas_one_thread():
            a_in.set()
            b_in.wait(5)
            seen["a"] = state["threads"]
        a_out.set()

    def b():
        a_in.wait(5)
        with shards._blas_one_thread():
            b_in.set()
            a_out.wait(5)
            seen["b after a left"] = state["threads"]   # A left first: the limit must still hold for B

    ts = [threading.Thread(target=f) for f in (a, b)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(10)
    assert seen == {"a": 1, "b after a left": 1}
    assert log == [("set", 1), ("restore", 4)] and state["threads"] == 4
    with shards._blas_one_thread():   # and again from the start
        assert state["threads"] == 1
    assert state["threads"] == 4 and shards._LIMIT["depth"] == 0


def test_shard_errors_are_raised_and_the_batch_stays_usable():
    lengths = (6, 5, 7)
    lay, theta, tau, logX, closed = _problem(5, lengths)
    nodes = open_loop_nodes(lengths, 3)
    with pytest.raises(DataError, match="no nodes"):
        split_nodes(tuple(a[:0] for a in nodes), 2)
    sb = ShardedBatch(lay, logX, nodes, closed, 3)
    bad_tau = np.full(lay.n_context + 1, 2.0)   # one time constant too many: every shard refuses it
    with pytest.raises(DataError, match="one time constant per context unit"):
        sb.loss_and_grad(theta, bad_tau, 0.3)
    v, g = sb.loss_and_grad(theta, tau, 0.3)
    v0, g0 = loss_and_grad(lay, theta, tau, 0.3, make_batch(lay, logX, nodes, closed))
    assert v == pytest.approx(v0, rel=1e-14)
    sb.close()
    sb.close()
    with pytest.raises(RuntimeError, match="closed"):
        sb.loss_and_grad(theta, tau, 0.3)


def test_a_model_saved_before_n_jobs_existed_loads_with_its_default(tmp_path):
    import json
    import zipfile

    import fgkin

    demos = [np.column_stack([np.linspace(0, 1, 10) * (k + 1), np.sin(np.linspace(0, 3, 10))]) for k in range(2)]
    m = MTRNN(n_fast=5, n_slow=2, horizon=2, n_epochs=2).fit(demos)
    fgkin.save(m, tmp_path / "new.fgkin")
    with zipfile.ZipFile(tmp_path / "new.fgkin") as zin, zipfile.ZipFile(tmp_path / "old.fgkin", "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "manifest.json":
                text = data.decode()
                assert '"n_jobs"' in text
                man = json.loads(text)

                def drop(node):   # n_jobs out of every estimator's params, wherever it is stored
                    if isinstance(node, dict):
                        if isinstance(node.get("params"), dict):
                            node["params"].pop("n_jobs", None)
                        for v in node.values():
                            drop(v)
                    elif isinstance(node, list):
                        for v in node:
                            drop(v)

                drop(man)
                data = json.dumps(man).encode()
                assert b'"n_jobs"' not in data
            zout.writestr(item, data)
    old = fgkin.load(tmp_path / "old.fgkin")
    assert old.get_params()["n_jobs"] is None
    assert np.array_equal(old.theta_, m.theta_)
    old.set_params(n_epochs=1, warm_start=True).fit(demos)   # and it trains on
