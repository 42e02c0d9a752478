"""The Markov-chain inverse kinematics of the arm (Fig. 8, Algorithm 1), on fgkin's engine."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

import fgkin
from fgkin._typing import ArrayLike
from fgkin.iterative import chain_marginals, iterate_reentry

from ._data import make_codes
from ._estimator import KinematicsEstimator, posterior_std, reach_score
from .kinematics import PlanarArm

if TYPE_CHECKING:
    import pandas as pd

    from fgkin import PopulationCode

__all__ = ["MarkovChainIK", "encode_grid"]

EPS = 1e-9   # added to every cell of the pair factors (so no pose has zero mass), subtracted from the answers


def encode_grid(codes: Sequence[PopulationCode], values: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Soft evidence on a grid of population codes (one per column of ``values``).

    The grid cell (i_1, ..., i_D) has activation prod_d a_d[i_d].

    Parameters
    ----------
    codes : sequence of PopulationCode
        One code per column (D of them).
    values : array_like of shape (N, D)
        Values in the codes' units.

    Returns
    -------
    idx : ndarray of int64, shape (N, W)
        Flat indices (row-major over the codes) of the active cells, first
        ``nnz[n]`` of them.
    w : ndarray of float64, shape (N, W)
        Their weights.
    nnz : ndarray of int64, shape (N,)
        Number of active cells per row.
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
    """Star factor graph f(x, y, alpha, (theta_a, theta_b)) holding joint soft counts (plus EPS).

    The joint pair is one variable of K*K states, named so that it sorts first
    (the two-pass tree schedule's root is the first variable by name): a query
    with the pose as evidence then costs one factor-to-variable message over
    the active pose cells."""
    K2 = counts.shape[-1] * counts.shape[-2]
    pair = fgkin.Variable(name, K2)
    g = fgkin.FactorGraph([pair] + list(pose))
    g.add_factor([c.name for c in pose] + [name], counts.reshape(counts.shape[:-2] + (K2,)) + EPS, name=f"f{name}")
    return g


class MarkovChainIK(KinematicsEstimator):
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
    ``tol`` or ``max_iter`` is reached.

    Parameters
    ----------
    n_states : int
        Neurons per joint code (K).
    pose_states : int
        Neurons per pose code.
    width_factor, pose_width_factor : float
        Tuning widths of the joint and pose codes, in spacings.
    tol : float
        KL stopping threshold of Algorithm 1 (nats, summed over the joints).
    max_iter : int
        Iteration cap of Algorithm 1.
    pseudo_count : float
        Added to the reduced counts before conditioning.
    decode : str
        Readout of the joints' beliefs.
    strict : bool
        Raise on a query beyond the learned range instead of a NaN row.

    Notes
    -----
    ``predict(X, return_info=True)`` returns, per query, Algorithm 1's
    iterations (``n_iter``), final divergence (``divergence``) and whether it
    met ``tol`` (``converged``).
    """

    def __init__(self, n_states: int = 25, *, pose_states: int = 40, width_factor: float = 0.6,
                 pose_width_factor: float = 0.5, tol: float = 1e-4, max_iter: int = 30,
                 pseudo_count: float = 1e-6, decode: str = "peak", strict: bool = False):
        self.n_states = n_states
        self.pose_states = pose_states
        self.width_factor = width_factor
        self.pose_width_factor = pose_width_factor
        self.tol = tol
        self.max_iter = max_iter
        self.pseudo_count = pseudo_count
        self.decode = decode
        self.strict = strict

    def _io(self):
        return PlanarArm.pose, PlanarArm.joints

    def fit(self, X: ArrayLike | pd.DataFrame, y: ArrayLike | None = None) -> MarkovChainIK:
        """Learn the chain's factors from a babbling DataFrame (or poses X and joints y).

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, 3)
            A babbling DataFrame (theta1..3, x, y, alpha; then ``y`` is
            None), or the poses.
        y : array_like of shape (N, 3), optional
            The joints (rad), when ``X`` is an array.

        Returns
        -------
        self
            The fitted estimator.

        Raises
        ------
        DataError
            Missing columns, NaN or infinite values, or a bad parameter value.
        TableSizeError
            A pair factor above the table size limit.
        """
        self._check_params(n_states=self.n_states, decode=self.decode,
                           widths=(self.width_factor, self.pose_width_factor))
        self._check_params(n_states=self.pose_states)
        if int(self.max_iter) != self.max_iter or self.max_iter < 1 or not self.tol >= 0:
            raise ValueError(f"MarkovChainIK: max_iter must be >= 1 and tol >= 0, got {self.max_iter!r}, "
                             f"{self.tol!r}")
        df = self._training_frame(X, y)
        K, Z = int(self.n_states), int(self.pose_states)
        self._check_cells("MarkovChainIK", [(Z, Z, Z, K, K)])
        pose = make_codes(df, PlanarArm.pose, Z, 0.0, self.pose_width_factor)
        joints = make_codes(df, PlanarArm.joints, K, 0.0, self.width_factor)
        self.pose_codes_, self.joint_codes_ = pose, joints
        t1, t2, t3 = joints
        c12, c23 = fgkin.count_tables([pose + [t1, t2], pose + [t2, t3]], df)
        self.graphs_ = (_pair_graph(pose, "(theta1,theta2)", c12), _pair_graph(pose, "(theta2,theta3)", c23))
        return self

    def _input_codes(self):
        return self.pose_codes_

    def _pairs(self, a):
        """Per pair factor: the joint pair's soft counts near each pose (B, K, K) and log Z (B,)."""
        K = int(self.n_states)
        ev = {c.name: c.encode(a[:, d]) for d, c in enumerate(self.pose_codes_)}
        out = []
        for g in self.graphs_:
            name = g.compile().var_names[0]
            res = fgkin.infer(g, ev, query=[name])
            # soft counts = normalised belief times the evidence mass, minus the EPS every cell carries
            raw = np.asarray(res.marginals[name]).reshape(-1, K, K) * np.exp(res.log_z)[:, None, None] - EPS
            out.append((np.maximum(raw, 0.0), np.asarray(res.log_z)))
        return out

    def _reduce(self, a):
        """The chain of one query per row of ``a``: prior (B, K) of theta1 and the
        conditionals (B, 2, K, K), from the pose evidence."""
        K, p = int(self.n_states), self.pseudo_count
        raw = [r for r, _ in self._pairs(a)]
        n1 = raw[0].sum(axis=2)
        trans = np.stack([(r + p) / (r.sum(axis=2, keepdims=True) + K * p) for r in raw], axis=1)
        return n1 + p, trans

    def _log_z(self, q):
        return np.mean([lz for _, lz in self._pairs(q)], axis=0)

    def _answer_rows(self, q):
        """(joints, std, log Z, info) for clipped poses q."""
        if len(q) == 0:
            return self._none_answered()
        prior, trans = self._reduce(q)
        res = iterate_reentry(lambda rows, f: chain_marginals(prior[rows], trans[rows], f)[0], self.joint_codes_,
                              len(q), threshold=self.tol, max_iter=int(self.max_iter), decode=self.decode)
        std = np.column_stack([posterior_std(c, res.beliefs[:, n]) for n, c in enumerate(self.joint_codes_)])
        info = {"n_iter": res.n_iter, "divergence": res.divergence, "converged": res.converged}
        return res.estimates, std, None, info

    def predict(self, X: ArrayLike | pd.DataFrame, return_std: bool = False,
                return_info: bool = False) -> np.ndarray | pd.DataFrame | tuple:
        """Joint angles (rad) for desired poses (N, 3) or a DataFrame (x, y, alpha); the same type back.

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, 3)
            Desired poses (x, y in cm, alpha in rad).
        return_std : bool
            Also return the final beliefs' standard deviation per joint (rad).
        return_info : bool
            Also return a dict with ``n_iter``, ``divergence``, ``converged``
            and ``outside`` per query.

        Returns
        -------
        joints : ndarray of shape (N, 3) or DataFrame
            theta1..3 (rad), the same type as ``X``; NaN rows for flagged queries.
        std : same shape
            Only with ``return_std``.
        info : dict of str to ndarray of shape (N,)
            Only with ``return_info``.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("graphs_")
        q, ok, frame = self._queries(X, self.pose_codes_, "MarkovChainIK.predict")
        out, std, _, extra = self._answer_rows(q[ok])
        info = None
        if return_info:
            info = {"outside": ~ok}
            for k, v in extra.items():
                v = np.asarray(v)
                full = np.zeros(len(ok), dtype=v.dtype) if v.dtype.kind != "f" else np.full(len(ok), np.nan)
                full[ok] = v
                info[k] = full
        return self._answer(out, ok, frame, std, info, return_std)

    def score_samples(self, X: ArrayLike | pd.DataFrame) -> np.ndarray:
        """Reachability score per query (N,): the mean log Z of the pose under the two pair
        factors minus the mean log of the joints' relative posterior spread (see
        :meth:`fgkin_robots.StarModel.score_samples`).

        Parameters
        ----------
        X : pandas.DataFrame or array_like of shape (N, 3)
            Desired poses (x, y in cm, alpha in rad).

        Returns
        -------
        ndarray of shape (N,)
            The scores; -inf for flagged rows.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Queries of the wrong width or with NaN; with ``strict``, a query
            beyond the learned range.
        """
        self._fitted("graphs_")
        q, ok, _ = self._queries(X, self.pose_codes_, "MarkovChainIK.score_samples")
        s = np.full(len(ok), -np.inf)
        if not ok.any():
            return s
        _, std, _, _ = self._answer_rows(q[ok])
        s[ok] = reach_score(self._log_z(q[ok]), std, self.joint_codes_)
        return s
