"""The Markov-chain inverse kinematics of the arm (Fig. 8, Algorithm 1)."""

from __future__ import annotations

import numpy as np

import fgkin
from fgkin import NotFittedError

from .kinematics import PlanarArm
from .models import _frame, check_query, make_codes

__all__ = ["MarkovChainIK", "encode_grid"]


def encode_grid(codes, values):
    """Soft evidence on a grid of population codes (one per column of ``values``).

    The grid cell (i_1, ..., i_D) has activation prod_d a_d[i_d]; returns the
    flat indices (row-major over the codes) and weights of the active cells,
    shape (N, W), with their counts (N,).
    """
    values = np.atleast_2d(values)
    parts = []
    for d, code in enumerate(codes):
        parts.append(code.encode_sparse(check_query(code, values[:, d])))
    idx, w = np.zeros((len(values), 1), np.int64), np.ones((len(values), 1))
    for code, (i, a, _) in zip(codes, parts):
        idx = (idx[:, :, None] * code.cardinality + i[:, None, :]).reshape(len(values), -1)
        w = (w[:, :, None] * a[:, None, :]).reshape(len(values), -1)
    order = np.argsort(w == 0, axis=1, kind="stable")
    nnz = np.count_nonzero(w, axis=1)
    W = int(nnz.max())
    return (np.take_along_axis(idx, order, axis=1)[:, :W].copy(),
            np.take_along_axis(w, order, axis=1)[:, :W].copy(), nnz.astype(np.int64))


class MarkovChainIK:
    """Inverse kinematics by the Markov chain theta1 -> theta2 -> theta3 with the
    desired pose Z = (x, y, alpha) as evidence (Fig. 8), solved by Algorithm 1.

    The pose Z is a grid of three population codes (``pose_states`` neurons
    each); the factors f(Z, theta1), f(Z, theta1, theta2) and f(Z, theta2,
    theta3) are joint soft counts from the babbling. A query reduces them by
    the pose evidence to a chain over the joints and iterates the forward
    phase, the backward phase and the belief update (eqs. 16-17), re-entering
    each decoded joint as a population-coded factor f_theta_n, until the KL
    divergence between consecutive beliefs (summed over the joints) is below
    ``threshold`` or ``max_iter`` is reached.

    Attributes
    ----------
    n_iter_ : ndarray of shape (N,)
        Iterations of Algorithm 1 per query of the last :meth:`predict`.
    divergence_ : ndarray of shape (N,)
        The final KL divergence per query.
    """

    def __init__(self, n_states: int = 25, *, pose_states: int = 40, width_factor: float = 0.6,
                 pose_width_factor: float = 0.5, threshold: float = 1e-4, max_iter: int = 30,
                 pseudo_count: float = 1e-6, decode: str = "peak"):
        self.n_states = n_states
        self.pose_states = pose_states
        self.width_factor = width_factor
        self.pose_width_factor = pose_width_factor
        self.threshold = threshold
        self.max_iter = max_iter
        self.pseudo_count = pseudo_count
        self.decode = decode

    def fit(self, df):
        """Learn the chain's factors from a babbling DataFrame; returns self."""
        pose = make_codes(df, PlanarArm.pose, self.pose_states, 0.0, self.pose_width_factor)
        joints = make_codes(df, PlanarArm.joints, self.n_states, 0.0, self.width_factor)
        self.pose_codes_, self.joint_codes_ = pose, joints
        K, Z = self.n_states, self.pose_states**3
        t1, t2, t3 = joints
        c1, c12, c23, c2 = fgkin.count_tables([pose + [t1], pose + [t1, t2], pose + [t2, t3], pose + [t2]], df)
        self.T1_ = c1.reshape(Z, K)
        self.T2_ = c12.reshape(Z, K * K)
        self.T3_ = c23.reshape(Z, K * K)
        self.N2_ = c2.reshape(Z, K)
        return self

    def predict(self, x):
        """Joint angles for desired poses (N, 3) or a DataFrame (x, y, alpha); same type back."""
        import pandas as pd

        from ._kernels import markov_chain_ik

        if not hasattr(self, "T1_"):
            raise NotFittedError("MarkovChainIK: call fit before predict")
        a, frame = _frame(x, PlanarArm.pose, "MarkovChainIK.predict")
        zi, zw, znz = encode_grid(self.pose_codes_, a)
        B, K = len(a), self.n_states
        centres = np.stack([c.centres for c in self.joint_codes_])
        widths = np.stack([c.widths for c in self.joint_codes_])
        beliefs = np.empty((B, 3, K))
        est = np.empty((B, 3))
        iters = np.empty(B, np.int64)
        div = np.empty(B)
        markov_chain_ik(self.T1_, self.T2_, self.T1_, self.T3_, self.N2_, zi, zw, znz, centres, widths,
                        self.joint_codes_[0].tail, self.max_iter, self.threshold, self.pseudo_count,
                        beliefs, est, iters, div)
        self.n_iter_, self.divergence_, self.beliefs_ = iters, div, beliefs
        if self.decode != "peak":
            est = np.column_stack([c.decode(beliefs[:, n], self.decode) for n, c in enumerate(self.joint_codes_)])
        return pd.DataFrame(est, columns=list(PlanarArm.joints)) if frame else est
