"""The Markov-chain inverse kinematics of the arm (Fig. 8, Algorithm 1), on fgkin's engine."""

from __future__ import annotations

import numpy as np

import fgkin
from fgkin import NotFittedError
from fgkin.iterative import chain_marginals, iterate_reentry

from ._data import as_array, make_codes, to_output
from .kinematics import PlanarArm

__all__ = ["MarkovChainIK", "encode_grid"]


def encode_grid(codes, values):
    """Soft evidence on a grid of population codes (one per column of ``values``).

    The grid cell (i_1, ..., i_D) has activation prod_d a_d[i_d]; returns the
    flat indices (row-major over the codes) and weights of the active cells,
    shape (N, W), with their counts (N,).
    """
    values = np.atleast_2d(values)
    parts = [code.encode_sparse(values[:, d]) for d, code in enumerate(codes)]
    idx, w = np.zeros((len(values), 1), np.int64), np.ones((len(values), 1))
    for code, (i, a, _) in zip(codes, parts):
        idx = (idx[:, :, None] * code.cardinality + i[:, None, :]).reshape(len(values), -1)
        w = (w[:, :, None] * a[:, None, :]).reshape(len(values), -1)
    order = np.argsort(w == 0, axis=1, kind="stable")
    nnz = np.count_nonzero(w, axis=1)
    W = int(nnz.max())
    return (np.take_along_axis(idx, order, axis=1)[:, :W].copy(),
            np.take_along_axis(w, order, axis=1)[:, :W].copy(), nnz.astype(np.int64))


def _pair_graph(pose, name, counts):
    """Star factor graph f(x, y, alpha, (theta_a, theta_b)) holding joint soft counts.

    The joint pair is one variable of K*K states, listed first so that it is
    the root of the two-pass tree schedule: a query with the pose as evidence
    then costs one factor-to-variable message over the active pose cells."""
    K2 = counts.shape[-1] * counts.shape[-2]
    pair = fgkin.Variable(name, K2)
    g = fgkin.FactorGraph([pair] + list(pose))
    g.add_factor([c.name for c in pose] + [name], counts.reshape(counts.shape[:-2] + (K2,)), name=f"f{name}")
    return g


class MarkovChainIK:
    """Inverse kinematics by the Markov chain theta1 -> theta2 -> theta3 with the
    desired pose Z = (x, y, alpha) as evidence (Fig. 8), solved by Algorithm 1.

    The pose Z is a grid of three population codes (``pose_states`` neurons
    each); the factors f(Z, theta1, theta2) and f(Z, theta2, theta3) are joint
    soft counts from the babbling (f(Z, theta1) is the first one's sum over
    theta2). A query is BP on each factor with the pose codes as soft
    evidence (:func:`fgkin.infer`), which reduces them to a chain over the
    joints with the conditionals P(theta2 | theta1) and P(theta3 | theta2);
    then Algorithm 1 (:func:`fgkin.iterative.iterate_reentry` over
    :func:`fgkin.iterative.chain_marginals`) iterates the forward phase, the
    backward phase and the belief update (eqs. 16-17), re-entering each
    decoded joint as a population-coded factor f_theta_n, until the KL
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
        t1, t2, t3 = joints
        c12, c23 = fgkin.count_tables([pose + [t1, t2], pose + [t2, t3]], df)
        self.graphs_ = (_pair_graph(pose, "(theta1,theta2)", c12), _pair_graph(pose, "(theta2,theta3)", c23))
        return self

    def _reduce(self, a):
        """The chain of one query per row of ``a``: prior (B, K) of theta1 and the
        conditionals (B, 2, K, K), from the pose evidence."""
        K, p = self.n_states, self.pseudo_count
        ev = {c.name: c.encode(a[:, d]) for d, c in enumerate(self.pose_codes_)}
        raw = []
        for g in self.graphs_:
            name = g.compile().var_names[0]
            res = fgkin.infer(g, ev, query=[name])
            # the joint pair's soft counts near the pose: normalised belief times the evidence mass (log Z)
            raw.append(np.asarray(res.marginals[name]).reshape(-1, K, K) * np.exp(res.log_z)[:, None, None])
        n1 = raw[0].sum(axis=2)
        trans = np.stack([(r + p) / (r.sum(axis=2, keepdims=True) + K * p) for r in raw], axis=1)
        return n1 + p, trans

    def predict(self, x):
        """Joint angles for desired poses (N, 3) or a DataFrame (x, y, alpha); same type back."""
        if not hasattr(self, "graphs_"):
            raise NotFittedError("MarkovChainIK: call fit before predict")
        a, frame = as_array(x, PlanarArm.pose, "MarkovChainIK.predict")
        for d, c in enumerate(self.pose_codes_):
            c.check_values(a[:, d], f"MarkovChainIK.predict: query column {c.name!r}")
        prior, trans = self._reduce(a)
        res = iterate_reentry(lambda rows, f: chain_marginals(prior[rows], trans[rows], f)[0], self.joint_codes_,
                              len(a), threshold=self.threshold, max_iter=self.max_iter, decode=self.decode)
        self.n_iter_, self.divergence_, self.beliefs_ = res.n_iter, res.divergence, res.beliefs
        return to_output(res.estimates, PlanarArm.joints, frame)
