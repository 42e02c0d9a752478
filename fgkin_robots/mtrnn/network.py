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
        out, o = {}, 0
        for k, s in self.shapes.items():
            m = int(np.prod(s))
            out[k] = slice(o, o + m)
            o += m
        return out

    def unpack(self, theta: np.ndarray) -> dict:
        """Views (no copies) of the parameters in ``theta``."""
        if theta.shape != (self.size,):
            raise DataError(f"parameter vector has shape {theta.shape}, the network needs ({self.size},)")
        sl = self.slices()
        return {k: theta[sl[k]].reshape(s) for k, s in self.shapes.items()}

    def initial_state_mask(self) -> np.ndarray:
        """True on the entries of ``theta`` that are initial states (their own step size)."""
        m = np.zeros(self.size, bool)
        m[self.slices()["u0"]] = True
        return m


def init_params(layout: Layout, rng: np.random.Generator) -> np.ndarray:
    """Weights, biases and initial states drawn from U(-1/M, 1/M), M the number of context units."""
    M = layout.n_context
    return rng.uniform(-1.0 / M, 1.0 / M, layout.size)


def open_loop_nodes(lengths, horizon: int):
    """Node table of open-loop training predicting ``horizon`` steps ahead (Fig. 11A).

    Each sequence is a teacher-forced chain (input: the demonstration at t, target:
    the demonstration at t + 1); from every state of it a branch of ``horizon - 1``
    further steps feeds the prediction back (closed dimensions) and is scored
    against the demonstration up to ``horizon`` steps ahead.
    Returns ``parent, in_row, fb, tgt, seq`` (rows index the concatenated sequences).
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
    the demonstration when ``score``."""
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
    """Coded data, a node table and the kernels' scratch, allocated once and reused every epoch."""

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
    """A :class:`Batch` for log-coded rows ``logX`` (rows, I) and a node table."""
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
    """Summed KL loss (Eq. 8) of the batch; fills the batch's state arrays."""
    return float(kernels.forward(*_args(layout, theta, tau, sigma, batch)))


def loss_and_grad(layout: Layout, theta, tau, sigma, batch: Batch, grad: np.ndarray | None = None):
    """Loss and its gradient with respect to ``theta`` (BPTT); ``grad`` is overwritten if given."""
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
