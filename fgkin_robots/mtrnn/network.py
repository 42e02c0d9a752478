"""The MTRNN's parameters as one flat vector, the node tables of its training and
generation modes, and the Python side of the kernels (allocation, shape checks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgkin import DataError

from . import kernels
from .coding import reference_points

__all__ = ["Layout", "Batch", "open_loop_nodes", "closed_loop_nodes", "make_batch", "loss", "loss_and_grad",
           "init_params"]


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

    @property
    def shapes(self) -> dict:
        N, nf, n_io = self.n_context, self.n_fast, self.n_io
        return {"W": (N, N), "Win": (nf, n_io), "b": (N,), "Wout": (n_io, nf), "bout": (n_io,),
                "u0": (self.n_seq, self.n_slow)}

    @property
    def size(self) -> int:
        return int(sum(np.prod(s) for s in self.shapes.values()))

    def slices(self) -> dict:
        """Where each parameter lives in ``theta``.

        Returns
        -------
        dict of str to slice
            ``W``, ``Win``, ``b``, ``Wout``, ``bout``, ``u0``.
        """
        out, o = {}, 0
        for k, s in self.shapes.items():
            m = int(np.prod(s))
            out[k] = slice(o, o + m)
            o += m
        return out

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
        sl = self.slices()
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


def _as_arrays(parent, in_row, fb, tgt, seq):
    return (np.asarray(parent, np.int64), np.asarray(in_row, np.int64), np.asarray(fb, np.uint8),
            np.asarray(tgt, np.int64), np.asarray(seq, np.int64))


@dataclass
class Batch:
    """Coded data, a node table and the kernels' scratch, allocated once and reused every epoch.

    Attributes
    ----------
    X, logX : ndarray of shape (rows, I)
        The coded data and its log.
    nodes : tuple of ndarray
        The node table (``parent, in_row, fb, tgt, seq``).
    closed : ndarray of uint8, shape (D,)
        Dimensions fed back in closed loop.
    U, C : ndarray of shape (n_nodes, N)
        Internal states and activations of the context units.
    XIN, LOGY, Y : ndarray of shape (n_nodes, I)
        Inputs, log outputs and outputs per node.
    dU, dC, dZ : ndarray or None
        Gradient scratch (None without gradients).
    """

    X: np.ndarray
    logX: np.ndarray
    nodes: tuple
    closed: np.ndarray
    U: np.ndarray
    C: np.ndarray
    XIN: np.ndarray
    LOGY: np.ndarray
    Y: np.ndarray
    dU: np.ndarray | None = None
    dC: np.ndarray | None = None
    dZ: np.ndarray | None = None

    @property
    def n_nodes(self) -> int:
        return self.nodes[0].shape[0]

    @property
    def n_scored(self) -> int:
        return int((self.nodes[3] >= 0).sum())


def make_batch(layout: Layout, logX: np.ndarray, nodes, closed, grad: bool = True) -> Batch:
    """Allocate a :class:`Batch`.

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

    Returns
    -------
    Batch
        The batch.

    Raises
    ------
    DataError
        ``logX`` or ``closed`` of the wrong shape.
    """
    logX = np.ascontiguousarray(logX, dtype=np.float64)
    if logX.ndim != 2 or logX.shape[1] != layout.n_io:
        raise DataError(f"coded data must have shape (rows, {layout.n_io}), got {logX.shape}")
    closed = np.ascontiguousarray(closed, dtype=np.uint8)
    if closed.shape != (layout.n_dims,):
        raise DataError(f"closed mask must have {layout.n_dims} entries, got {closed.shape}")
    n, N, n_io = nodes[0].shape[0], layout.n_context, layout.n_io
    b = Batch(np.exp(logX), logX, nodes, closed, np.empty((n, N)), np.empty((n, N)), np.zeros((n, n_io)),
              np.zeros((n, n_io)), np.zeros((n, n_io)))
    if grad:
        b.dU, b.dC, b.dZ = np.empty((n, N)), np.empty((n, N)), np.empty((n, n_io))
    return b


def _args(layout: Layout, theta, tau, sigma, batch: Batch):
    p = layout.unpack(theta)
    parent, in_row, fb, tgt, seq = batch.nodes
    return (p["W"], p["Win"], p["b"], p["Wout"], p["bout"], p["u0"], tau, reference_points(layout.n_reference),
            float(sigma), layout.n_dims, layout.n_reference, layout.n_fast, batch.X, batch.logX,
            parent, in_row, fb, tgt, seq, batch.closed, batch.U, batch.C, batch.XIN, batch.LOGY, batch.Y)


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
    """
    args = _args(layout, theta, tau, sigma, batch)
    value = float(kernels.forward(*args))
    if grad is None:
        grad = np.zeros_like(theta)
    else:
        grad[:] = 0.0
    g = layout.unpack(grad)
    kernels.backward(*args, g["u0"], batch.dU, batch.dC, batch.dZ)
    # weight and bias gradients: sums over nodes of outer products, as matrix products
    parent = batch.nodes[0]
    nf = layout.n_fast
    A = batch.dU / tau  # roots have dU = 0
    Cp = batch.C[np.maximum(parent, 0)]
    g["W"][:] = A.T @ Cp
    g["b"][:] = A.sum(axis=0)
    g["Win"][:] = A[:, :nf].T @ batch.XIN
    g["Wout"][:] = batch.dZ.T @ batch.C[:, :nf]
    g["bout"][:] = batch.dZ.sum(axis=0)
    return value, grad
