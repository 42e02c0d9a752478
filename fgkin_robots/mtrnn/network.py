"""The MTRNN's parameters as one flat vector, the node tables of its training and
generation modes, and the Python side of the kernels (allocation, shape checks).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from fgkin import DataError

from . import kernels
from .coding import reference_points

__all__ = ["Layout", "Batch", "open_loop_nodes", "closed_loop_nodes", "take_nodes", "make_batch", "loss",
           "loss_and_grad", "init_params", "schedule", "sharing"]


@dataclass(frozen=True)
class Layout:
    """Where each parameter lives in the flat vector ``theta``.

    Order: ``W`` (N, N), ``Win`` (nf, I), ``b`` (N,), ``Wout`` (I, nf), ``bout`` (I,),
    ``u0`` (S, ns) -- the learned slow initial states, one row per training sequence.

    Parameters
    ----------
    n_dims : int
        Dimensions of the data (D).
    n_reference : int
        Softmax units per dimension (I = D * n_reference inputs and outputs).
    n_fast : int
        Fast context units (nf).
    n_slow : int
        Slow context units (ns; N = nf + ns).
    n_seq : int
        Training sequences (S), one learned initial state each.
    """

    n_dims: int
    n_reference: int
    n_fast: int
    n_slow: int
    n_seq: int

    @property
    def n_context(self) -> int:
        return self.n_fast + self.n_slow

    @property
    def n_io(self) -> int:
        return self.n_dims * self.n_reference

    @cached_property
    def shapes(self) -> dict:
        N, nf, n_io = self.n_context, self.n_fast, self.n_io
        return {"W": (N, N), "Win": (nf, n_io), "b": (N,), "Wout": (n_io, nf), "bout": (n_io,),
                "u0": (self.n_seq, self.n_slow)}

    @cached_property
    def size(self) -> int:
        return int(sum(np.prod(s) for s in self.shapes.values()))

    @cached_property
    def _slices(self) -> dict:
        out, o = {}, 0
        for k, s in self.shapes.items():
            m = int(np.prod(s))
            out[k] = slice(o, o + m)
            o += m
        return out

    def slices(self) -> dict:
        """Where each parameter lives in ``theta``.

        Returns
        -------
        dict of str to slice
            ``W``, ``Win``, ``b``, ``Wout``, ``bout``, ``u0``.
        """
        return dict(self._slices)

    def unpack(self, theta: np.ndarray) -> dict:
        """Views (no copies) of the parameters in ``theta``.

        Parameters
        ----------
        theta : ndarray
            The flat parameter vector.

        Returns
        -------
        dict of str to ndarray
            Each parameter in its shape.
        """
        if theta.shape != (self.size,):
            raise DataError(f"parameter vector has shape {theta.shape}, the network needs ({self.size},)")
        sl = self._slices
        return {k: theta[sl[k]].reshape(s) for k, s in self.shapes.items()}

    def initial_state_mask(self) -> np.ndarray:
        """Which entries of ``theta`` are initial states (their own step size).

        Returns
        -------
        ndarray of bool
            Of ``theta``'s length.
        """
        m = np.zeros(self.size, bool)
        m[self.slices()["u0"]] = True
        return m


def init_params(layout: Layout, rng: np.random.Generator) -> np.ndarray:
    """Weights, biases and initial states drawn from U(-1/M, 1/M), M the number of context units.

    Parameters
    ----------
    layout : Layout
        The parameter layout.
    rng : numpy.random.Generator
        The random generator.

    Returns
    -------
    ndarray
        A flat parameter vector.
    """
    M = layout.n_context
    return rng.uniform(-1.0 / M, 1.0 / M, layout.size)


def open_loop_nodes(lengths, horizon: int):
    """Node table of open-loop training predicting ``horizon`` steps ahead (Fig. 11A).

    Each sequence is a teacher-forced chain (input: the demonstration at t, target:
    the demonstration at t + 1); from every state of it a branch of ``horizon - 1``
    further steps feeds the prediction back (closed dimensions) and is scored
    against the demonstration up to ``horizon`` steps ahead.

    Parameters
    ----------
    lengths : sequence of int
        Length of each sequence (rows of the concatenated data).
    horizon : int
        Steps predicted ahead (>= 1).

    Returns
    -------
    parent, in_row, fb, tgt, seq : ndarray of shape (n_nodes,)
        Per node: parent node (-1 for an initial state), input row (-1:
        none), whether the closed dimensions feed back the prediction (uint8),
        target row (-1: not scored) and sequence index.
    """
    horizon = int(horizon)
    parent, in_row, fb, tgt, seq = [], [], [], [], []
    o = 0
    for s, T in enumerate(lengths):
        root = len(parent)
        parent.append(-1), in_row.append(-1), fb.append(0), tgt.append(-1), seq.append(s)
        main = [root]
        for t in range(1, T):
            parent.append(main[-1]), in_row.append(o + t - 1), fb.append(0), tgt.append(o + t), seq.append(s)
            main.append(len(parent) - 1)
        for t in range(T - 1):
            prev = main[t + 1]
            for k in range(2, min(horizon, T - 1 - t) + 1):
                parent.append(prev), in_row.append(o + t + k - 1), fb.append(1), tgt.append(o + t + k)
                seq.append(s)
                prev = len(parent) - 1
        o += T
    return _as_arrays(parent, in_row, fb, tgt, seq)


def closed_loop_nodes(lengths, score: bool = True):
    """Node table of closed-loop generation (Fig. 11B): one chain per sequence from its
    initial state, the demonstration's first row as the first input and then the
    network's own (re-encoded) prediction for the closed dimensions; scored against
    the demonstration when ``score``.

    Parameters
    ----------
    lengths : sequence of int
        Length of each sequence (rows of the concatenated data).
    score : bool
        Score every step against the demonstration.

    Returns
    -------
    parent, in_row, fb, tgt, seq : ndarray of shape (n_nodes,)
        Per node: parent node (-1 for an initial state), input row (-1:
        none), whether the closed dimensions feed back the prediction (uint8),
        target row (-1: not scored) and sequence index.
    """
    parent, in_row, fb, tgt, seq = [], [], [], [], []
    o = 0
    for s, T in enumerate(lengths):
        parent.append(-1), in_row.append(-1), fb.append(0), tgt.append(-1), seq.append(s)
        for t in range(1, T):
            parent.append(len(parent) - 1), in_row.append(o + t - 1), fb.append(int(t >= 2))
            tgt.append(o + t if score else -1), seq.append(s)
        o += T
    return _as_arrays(parent, in_row, fb, tgt, seq)


def take_nodes(nodes, order):
    """The nodes ``order`` of a node table, in that order, their parents renumbered to the new rows.

    Parameters
    ----------
    nodes : tuple of ndarray
        ``parent, in_row, fb, tgt, seq`` (:func:`open_loop_nodes`, :func:`closed_loop_nodes`).
    order : array_like of int
        The nodes to take (a permutation of all of them, or a selection), each once.

    Returns
    -------
    nodes : tuple of ndarray
        The new table (contiguous arrays; ``parent`` int64, -1 for a root).
    rows : ndarray of int64, shape (n_nodes,)
        ``rows[i]`` is the new row of node ``i`` of ``nodes`` (-1 if not taken).

    Raises
    ------
    DataError
        A node taken without its parent.
    """
    order = np.asarray(order, np.int64)
    parent = np.asarray(nodes[0], np.int64)
    rows = np.full(parent.shape[0], -1, np.int64)
    rows[order] = np.arange(order.shape[0])
    p = parent[order]
    new_parent = np.where(p >= 0, rows[np.maximum(p, 0)], -1)
    lost = np.flatnonzero((p >= 0) & (new_parent < 0))
    if lost.size:
        k = int(order[lost[0]])
        raise DataError(f"node table: node {k} is taken without its parent {int(parent[k])}")
    return (new_parent,) + tuple(np.ascontiguousarray(np.asarray(a)[order]) for a in nodes[1:]), rows


def _as_arrays(parent, in_row, fb, tgt, seq):
    return (np.asarray(parent, np.int64), np.asarray(in_row, np.int64), np.asarray(fb, np.uint8),
            np.asarray(tgt, np.int64), np.asarray(seq, np.int64))


def schedule(parent, fb):
    """The order in which the kernels run the nodes of a node table.

    A node's *wave* is the number of fed-back steps on its path from the root (its parent's wave,
    plus one if it feeds back); within a wave, its *step* is 0 if its parent lies in an earlier wave
    (or it is a root) and its parent's step plus one otherwise. The nodes of one (wave, step) group
    depend only on earlier groups, so they advance together; the inputs (which read the outputs of
    an earlier wave) and the outputs of a whole wave are computed at once.

    Parameters
    ----------
    parent : array_like of int, shape (n_nodes,)
        Parent node of each node (-1 for an initial state); parents precede their children.
    fb : array_like of int or bool, shape (n_nodes,)
        Whether each node feeds back the prediction of its parent (1) or not (0).

    Returns
    -------
    order : ndarray of int
        ``order[k]`` is the node placed at row ``k`` (sorted by wave, then step, stably).
    waves : ndarray of int
        Groups ``waves[w]:waves[w + 1]`` make up wave ``w``.
    groups : ndarray of int
        Rows ``groups[g]:groups[g + 1]`` make up group ``g``.

    Raises
    ------
    DataError
        A node whose parent does not precede it.
    """
    parent = np.asarray(parent, np.int64)
    fb = np.asarray(fb).astype(np.int64)
    n = parent.shape[0]
    wave = np.zeros(n, np.int64)
    step = np.zeros(n, np.int64)
    for k in range(n):
        p = parent[k]
        if p >= k:
            raise DataError(f"node table: node {k} has parent {p}; parents must precede their children")
        if p >= 0:
            wave[k] = wave[p] + fb[k]
            step[k] = step[p] + 1 if wave[k] == wave[p] else 0
    order = np.lexsort((step, wave))
    key_w, key_s = wave[order], step[order]
    new_group = np.ones(n, bool)
    new_group[1:] = (key_w[1:] != key_w[:-1]) | (key_s[1:] != key_s[:-1])
    starts = np.flatnonzero(new_group)
    groups = np.append(starts, n).astype(np.int64)
    gw = key_w[starts]
    waves = np.searchsorted(gw, np.arange(gw[-1] + 2) if n else [0]).astype(np.int64)
    return order, waves, groups


def sharing(parent, groups):
    """Which nodes reuse the recurrent drive ``W c_parent`` of an earlier child of the same parent.

    Open-loop training (Fig. 11A) gives every state of the teacher-forced chain two children, the next
    chain state and the first step of its branch: both need ``W c_parent``. A node shares the drive of
    the first child of its parent (its *owner*) when the owner lies in an earlier group and every node
    of its own group has such an owner (a group either runs its product or reuses drives throughout).

    Parameters
    ----------
    parent : array_like of int, shape (n_nodes,)
        Parent row of each node in schedule order (-1 for a root).
    groups : array_like of int
        Group boundaries from :func:`schedule`.

    Returns
    -------
    own : ndarray of int64, shape (n_nodes,)
        The owner row whose drive node ``n`` reuses, or -1.
    share_first, share_next : ndarray of int64, shape (n_nodes,)
        For each owner, its first sharer, and for each sharer the next sharer of the same owner (-1
        ends a list).
    """
    parent = np.asarray(parent, np.int64)
    groups = np.asarray(groups, np.int64)
    n = parent.shape[0]
    group_of = np.repeat(np.arange(len(groups) - 1), np.diff(groups))
    first_child = np.full(n, -1, np.int64)
    own = np.full(n, -1, np.int64)
    for k in range(n):
        p = parent[k]
        if p < 0:
            continue
        if first_child[p] < 0:
            first_child[p] = k
        elif group_of[first_child[p]] < group_of[k]:
            own[k] = first_child[p]
    for g in range(len(groups) - 1):
        a, e = groups[g], groups[g + 1]
        if (own[a:e] < 0).any():
            own[a:e] = -1
    share_first, share_next = kernels.lists_by_key(own, n)
    return own, share_first, share_next


@dataclass
class Batch:
    """Coded data, a node table in the kernels' order (:func:`schedule`) and their scratch, allocated
    once and reused every epoch.

    Attributes
    ----------
    X, logX : ndarray of shape (rows, I)
        The coded data and its log.
    nodes : tuple of ndarray
        The node table (``parent, in_row, fb, tgt, seq``), reordered by :func:`schedule` (``fb`` 0 for
        the roots).
    waves, groups : ndarray of int
        The schedule's wave and group boundaries.
    rows : ndarray of int
        ``rows[i]`` is the row of node ``i`` of the table passed to :func:`make_batch`.
    closed : ndarray of uint8, shape (D,)
        Dimensions fed back in closed loop.
    share : tuple of ndarray
        ``own, share_first, share_next`` (:func:`sharing`): the shared recurrent drives.
    U, C : ndarray of shape (n_nodes, N)
        Internal states and activations of the context units.
    CP, CF, RD : ndarray
        Per-node scratch of the batched kernels (CF with a last column of ones).
    DX, LOGY : ndarray of shape (w, nf) and (w, I)
        Scratch of the forward pass for the rows of one wave (``w`` the most rows of a wave): input drives
        and shifted output logits.
    XIN, Y : ndarray of shape (n_nodes, I)
        Inputs and outputs (softmax per dimension) per node.
    scratch : tuple or None
        Gradient scratch (None without gradients).
    """

    X: np.ndarray
    logX: np.ndarray
    nodes: tuple
    waves: np.ndarray
    groups: np.ndarray
    rows: np.ndarray
    closed: np.ndarray
    share: tuple
    U: np.ndarray
    C: np.ndarray
    CP: np.ndarray
    CF: np.ndarray
    DX: np.ndarray
    RD: np.ndarray
    XIN: np.ndarray
    LOGY: np.ndarray
    Y: np.ndarray
    scratch: tuple | None = None

    @property
    def n_nodes(self) -> int:
        return self.nodes[0].shape[0]

    @property
    def n_scored(self) -> int:
        return int((self.nodes[3] >= 0).sum())


def make_batch(layout: Layout, logX: np.ndarray, nodes, closed, grad: bool = True, dtype=np.float64,
               share: bool = True) -> Batch:
    """Allocate a :class:`Batch` (the node table reordered, see :func:`schedule`).

    Parameters
    ----------
    layout : Layout
        The parameter layout.
    logX : array_like of shape (rows, I)
        Log-coded rows.
    nodes : tuple of ndarray
        A node table (:func:`open_loop_nodes`, :func:`closed_loop_nodes`).
    closed : array_like of shape (D,)
        Dimensions fed back in closed loop (0 / 1).
    grad : bool
        Allocate the gradient scratch too.
    dtype : {numpy.float64, numpy.float32}
        Float type of the network's arithmetic (weights are rounded to it
        every call; the loss is summed and the optimiser runs in float64
        either way). The float32 gradient agrees with the float64 one to
        about 1e-5 relative (``tests/test_mtrnn.py``).
    share : bool
        Let nodes reuse the recurrent drive of an earlier child of their
        parent (:func:`sharing`); False computes every drive (the same
        result, more work: for tests).

    Returns
    -------
    Batch
        The batch.

    Raises
    ------
    DataError
        ``logX`` or ``closed`` of the wrong shape, or another ``dtype``.
    """
    dtype = np.dtype(dtype)
    if dtype not in (np.float64, np.float32):
        raise DataError(f"dtype must be float64 or float32, got {dtype}")
    logX = np.ascontiguousarray(logX, dtype=np.float64)
    if logX.ndim != 2 or logX.shape[1] != layout.n_io:
        raise DataError(f"coded data must have shape (rows, {layout.n_io}), got {logX.shape}")
    closed = np.ascontiguousarray(closed, dtype=np.uint8)
    if closed.shape != (layout.n_dims,):
        raise DataError(f"closed mask must have {layout.n_dims} entries, got {closed.shape}")
    order, waves, groups = schedule(nodes[0], nodes[2])
    nodes, rows = take_nodes(nodes, order)
    nodes[2][nodes[0] < 0] = 0  # a root takes no input: nothing fed back (the kernels rely on it)
    n, N, nf, n_io = order.shape[0], layout.n_context, layout.n_fast, layout.n_io

    def z(m):
        return np.zeros((n, m), dtype)

    if share:
        shared = sharing(nodes[0], groups)
    else:
        shared = tuple(np.full(n, -1, np.int64) for _ in range(3))
    CF = z(nf + 1)
    CF[:, nf] = 1.0  # the output biases' input
    rows_w = groups[waves[1:]] - groups[waves[:-1]]
    mw = int(rows_w.max()) if rows_w.size else 0
    b = Batch(np.exp(logX).astype(dtype), logX.astype(dtype), nodes, waves, groups, rows, closed, shared, z(N), z(N),
              z(N), CF, np.zeros((mw, nf), dtype), z(N), z(n_io), np.zeros((mw, n_io), dtype), z(n_io))
    if grad:  # dU, dC, A, AF, dZ
        b.scratch = (z(N), z(N), z(N), z(nf), z(n_io))
    return b


@lru_cache(maxsize=8)
def _refs(n_reference: int) -> np.ndarray:
    return reference_points(n_reference)  # the kernels only read it


def _args(layout: Layout, theta, tau, sigma, batch: Batch):
    if np.shape(tau) != (layout.n_context,):  # the kernels index tau by unit and would read past its end
        raise DataError(f"tau must have one time constant per context unit, shape ({layout.n_context},); "
                        f"got shape {np.shape(tau)}")
    if theta.dtype != batch.U.dtype:
        theta = theta.astype(batch.U.dtype)
    p = layout.unpack(theta)
    parent, in_row, fb, tgt, seq = batch.nodes
    return (p["W"], p["Win"], p["b"], p["Wout"], p["bout"], p["u0"], tau, _refs(layout.n_reference),
            float(sigma), layout.n_dims, layout.n_reference, layout.n_fast, batch.X, batch.logX,
            parent, in_row, fb, tgt, seq, batch.closed, batch.waves, batch.groups, *batch.share, batch.U, batch.C,
            batch.CP, batch.CF, batch.DX, batch.RD, batch.XIN, batch.LOGY, batch.Y,
            batch.scratch[4] if batch.scratch is not None else np.empty((0, layout.n_io), batch.U.dtype))


def loss(layout: Layout, theta, tau, sigma, batch: Batch) -> float:
    """Summed KL loss (Eq. 8) of the batch; fills the batch's state arrays.

    Parameters
    ----------
    layout : Layout
        The network's parameter layout.
    theta : ndarray
        The flat parameter vector.
    tau : ndarray of shape (N,)
        Time constant of every context unit (fast, then slow).
    sigma : float
        Width of the softmax code.
    batch : Batch
        From :func:`make_batch`.

    Returns
    -------
    float
        The loss.

    Raises
    ------
    DataError
        ``theta`` or ``tau`` of the wrong shape.
    """
    return float(kernels.forward(*_args(layout, theta, tau, sigma, batch)))


def loss_and_grad(layout: Layout, theta, tau, sigma, batch: Batch, grad: np.ndarray | None = None):
    """Loss and its gradient with respect to ``theta`` (BPTT).

    Parameters
    ----------
    layout : Layout
        The network's parameter layout.
    theta : ndarray
        The flat parameter vector.
    tau : ndarray of shape (N,)
        Time constant of every context unit (fast, then slow).
    sigma : float
        Width of the softmax code.
    batch : Batch
        From :func:`make_batch`.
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
    DataError
        A batch made with ``grad=False``, or ``theta`` or ``tau`` of the wrong shape.
    """
    if batch.scratch is None:
        raise DataError("this batch was made with grad=False")
    args = _args(layout, theta, tau, sigma, batch)
    value = float(kernels.forward(*args))
    if grad is None:
        grad = np.empty_like(theta)
    out = grad if grad.dtype == batch.U.dtype else np.empty(grad.shape, batch.U.dtype)
    g = layout.unpack(out)
    kernels.backward(*args, g["W"], g["Win"], g["b"], g["Wout"], g["bout"], g["u0"], *batch.scratch[:4])
    if out is not grad:
        grad[:] = out
    return value, grad
