"""Training on several cores: the node forest split by sequence into shards that run in threads.

The training loss of Eq. 8 is a sum over sequences, and so is its gradient: every node belongs to one
sequence, whose root holds that sequence's learned initial state. A :class:`ShardedBatch` splits a node
table into ``n`` tables of whole sequences (balanced by node count) and runs the numba kernels
(compiled with ``nogil``) on each in its own thread, BLAS held to one thread meanwhile (the shards
are the parallelism: two levels of threads on the same cores would oversubscribe them). The loss and
gradient are the shards' sums, added in shard order (deterministic; they differ from the unsharded
batch's by the order of floating-point summation only).
"""

from __future__ import annotations

import os
import threading
import weakref
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager

import numpy as np

from fgkin import DataError

from .network import Layout, loss_and_grad, make_batch, take_nodes

__all__ = ["ShardedBatch", "split_nodes", "resolve_n_jobs"]

_CONTROLLER = None
_LIMIT_LOCK = threading.Lock()
_LIMIT = {"depth": 0, "limiter": None}


@contextmanager
def _blas_one_thread():
    """A context in which the BLAS libraries loaded (numpy's and scipy's, which numba calls) use one thread.

    The limit is the whole process's (BLAS has one thread count per library). Nested or overlapping uses
    from several threads (two trainings at once) share one limit: the first to enter sets it, the last to
    leave restores the counts found before the first."""
    global _CONTROLLER
    from threadpoolctl import ThreadpoolController

    with _LIMIT_LOCK:
        if _LIMIT["depth"] == 0:
            if _CONTROLLER is None:  # finding the libraries takes milliseconds; limiting them, microseconds
                _CONTROLLER = ThreadpoolController()
            _LIMIT["limiter"] = _CONTROLLER.limit(limits=1, user_api="blas")
        _LIMIT["depth"] += 1
    try:
        yield
    finally:
        with _LIMIT_LOCK:
            _LIMIT["depth"] -= 1
            if _LIMIT["depth"] == 0:
                _LIMIT["limiter"].restore_original_limits()
                _LIMIT["limiter"] = None


def resolve_n_jobs(n_jobs) -> int:
    """scikit-learn's convention: ``None`` is 1, ``-1`` every core, ``-2`` all but one, and so on.

    Parameters
    ----------
    n_jobs : int or None
        The requested number of threads.

    Returns
    -------
    int
        The number of threads (at least 1).

    Raises
    ------
    DataError
        ``n_jobs`` is 0, not an integer, or asks for fewer than one thread.
    """
    if n_jobs is None:
        return 1
    if isinstance(n_jobs, (bool, np.bool_)) or not isinstance(n_jobs, (int, np.integer)) or n_jobs == 0:
        raise DataError(f"n_jobs must be a non-zero integer or None, got {n_jobs!r}")
    n = int(n_jobs) if n_jobs > 0 else (os.cpu_count() or 1) + 1 + int(n_jobs)
    if n < 1:
        raise DataError(f"n_jobs={n_jobs!r} leaves no core on this machine ({os.cpu_count()} cores)")
    return n


def split_nodes(nodes, n_shards: int):
    """Split a node table into tables of whole sequences, balanced by node count.

    Sequences are dealt largest first to the shard with the fewest nodes so far; every shard keeps
    its sequences' nodes in their original order, with parents renumbered. Data rows (``in_row``,
    ``tgt``) and sequence indices are unchanged, so every shard reads the same coded data and writes
    the initial-state gradient of its own sequences.

    Parameters
    ----------
    nodes : tuple of ndarray
        ``parent, in_row, fb, tgt, seq`` (:func:`~fgkin_robots.mtrnn.network.open_loop_nodes`,
        :func:`~fgkin_robots.mtrnn.network.closed_loop_nodes`).
    n_shards : int
        Shards wanted (at most the number of sequences are made).

    Returns
    -------
    list of tuple of ndarray
        The shards' node tables (none empty).

    Raises
    ------
    DataError
        ``n_shards`` below 1, an empty node table, or a node whose parent belongs to another sequence.
    """
    if isinstance(n_shards, (bool, np.bool_)) or int(n_shards) != n_shards or n_shards < 1:
        raise DataError(f"n_shards must be an integer >= 1, got {n_shards!r}")
    parent, seq = np.asarray(nodes[0]), np.asarray(nodes[4])
    if parent.shape[0] == 0:
        raise DataError("node table has no nodes: nothing to split")
    cross = np.flatnonzero((parent >= 0) & (seq[np.maximum(parent, 0)] != seq))
    if cross.size:
        bad = int(cross[0])
        raise DataError(f"node table: node {bad} (sequence {seq[bad]}) has its parent {parent[bad]} in sequence "
                        f"{seq[parent[bad]]}; a sequence's nodes must form their own tree")
    ids, counts = np.unique(seq, return_counts=True)
    members = _balance([int(c) for c in counts], min(int(n_shards), len(ids)))
    return [take_nodes(nodes, np.flatnonzero(np.isin(seq, ids[mem])))[0] for mem in members]


def _balance(sizes, n):
    """Indices of ``sizes`` dealt into ``n`` non-empty parts of near-equal sums: largest first to the
    lightest part, then single moves and swaps from the heaviest part while they lower the larger of the
    two sums (the largest part sum is what the threads wait for)."""
    load = [0] * n
    parts = [[] for _ in range(n)]
    for k in sorted(range(len(sizes)), key=lambda k: -sizes[k]):
        j = min(range(n), key=lambda j: load[j])
        load[j] += sizes[k]
        parts[j].append(k)
    for _ in range(4 * len(sizes)):
        h = max(range(n), key=lambda j: load[j])
        best = None  # (new larger sum of the pair, j, a, b): move a from h to j and b (or None) back
        for j in range(n):
            if j == h:
                continue
            for a in parts[h]:
                if len(parts[h]) > 1:
                    cand = (max(load[h] - sizes[a], load[j] + sizes[a]), j, a, None)
                    best = cand if cand[0] < (best[0] if best else load[h]) else best
                for b in parts[j]:
                    d = sizes[a] - sizes[b]
                    cand = (max(load[h] - d, load[j] + d), j, a, b)
                    best = cand if cand[0] < (best[0] if best else load[h]) else best
        if best is None:
            break
        _, j, a, b = best
        parts[h].remove(a)
        parts[j].append(a)
        load[h] -= sizes[a]
        load[j] += sizes[a]
        if b is not None:
            parts[j].remove(b)
            parts[h].append(b)
            load[j] -= sizes[b]
            load[h] += sizes[b]
    return [sorted(p) for p in parts]


class ShardedBatch:
    """Batches of whole sequences run in parallel threads (one per shard, the caller's thread among them).

    Parameters
    ----------
    layout : Layout
        The parameter layout.
    logX : array_like of shape (rows, I)
        Log-coded rows.
    nodes : tuple of ndarray
        The whole node table.
    closed : array_like of shape (D,)
        Dimensions fed back in closed loop (0 / 1).
    n_shards : int
        Threads (at most one per sequence).
    dtype : {numpy.float64, numpy.float32}
        Float type of the kernels (as :func:`~fgkin_robots.mtrnn.network.make_batch`).

    Attributes
    ----------
    batches : list of Batch
        One per shard (:func:`~fgkin_robots.mtrnn.network.make_batch` of its node table). Each holds its
        own copy of the coded data (all rows; small next to the per-node arrays).

    Raises
    ------
    DataError
        As :func:`split_nodes` and :func:`~fgkin_robots.mtrnn.network.make_batch`.
    """

    def __init__(self, layout: Layout, logX, nodes, closed, n_shards: int, dtype=np.float64):
        self.layout = layout
        self.batches = [make_batch(layout, logX, sub, closed, dtype=dtype) for sub in split_nodes(nodes, n_shards)]
        self._grads = [np.zeros(layout.size, self.batches[0].U.dtype) for _ in self.batches]
        self._pool = ThreadPoolExecutor(len(self.batches) - 1) if len(self.batches) > 1 else None
        if self._pool is not None:
            self._finalizer = weakref.finalize(self, self._pool.shutdown, wait=False)

    @property
    def n_shards(self) -> int:
        """Number of shards (threads)."""
        return len(self.batches)

    @property
    def n_nodes(self) -> int:
        """Network states over all shards."""
        return sum(b.n_nodes for b in self.batches)

    @property
    def n_scored(self) -> int:
        """Scored network states over all shards."""
        return sum(b.n_scored for b in self.batches)

    def close(self) -> None:
        """Stop the worker threads (also done when the batch is garbage-collected)."""
        if self._pool is not None:
            self._finalizer()
            self._pool = None

    def __enter__(self) -> ShardedBatch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def loss_and_grad(self, theta, tau, sigma, grad: np.ndarray | None = None):
        """Loss and gradient summed over the shards, as
        :func:`~fgkin_robots.mtrnn.network.loss_and_grad` gives them for the whole node table.

        Parameters
        ----------
        theta : ndarray
            The flat parameter vector.
        tau : ndarray of shape (N,)
            Time constant of every context unit (fast, then slow).
        sigma : float
            Width of the softmax code.
        grad : ndarray, optional
            Overwritten with the gradient if given (else a new array).

        Returns
        -------
        loss : float
            The loss.
        grad : ndarray
            Its gradient, of ``theta``'s shape.

        Raises
        ------
        RuntimeError
            The batch was closed.
        """
        if len(self.batches) > 1 and self._pool is None:
            raise RuntimeError("this ShardedBatch was closed")
        lay = self.layout
        if len(self.batches) == 1:
            values = [loss_and_grad(lay, theta, tau, sigma, self.batches[0], self._grads[0])[0]]
        else:
            with _blas_one_thread():
                futures = [self._pool.submit(loss_and_grad, lay, theta, tau, sigma, b, g)
                           for b, g in zip(self.batches[1:], self._grads[1:], strict=True)]
                try:
                    values = [loss_and_grad(lay, theta, tau, sigma, self.batches[0], self._grads[0])[0]]
                finally:  # every shard done (or failed) before the BLAS threads come back and anything is read
                    wait(futures)
                values += [f.result()[0] for f in futures]
        if grad is None:
            grad = np.empty_like(theta)
        total = self._grads[0].astype(np.float64) if len(self._grads) > 1 else self._grads[0]
        for g in self._grads[1:]:
            total += g
        grad[:] = total
        return float(sum(values)), grad
