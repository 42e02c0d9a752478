"""The Markov-chain inverse kinematics of the arm (Fig. 8, Algorithm 1), on fgkin's engine."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse

import fgkin
from fgkin._typing import ArrayLike
from fgkin.grid import evidence_message
from fgkin.iterative import chain_step, iterate_reentry

from ._data import make_codes
from ._estimator import KinematicsEstimator, answer_info, posterior_std
from .kinematics import PlanarArm

if TYPE_CHECKING:
    import pandas as pd

    from fgkin import PopulationCode

__all__ = ["MarkovChainIK", "encode_grid"]

EPS = 1e-9   # the mass every cell of a pair factor carries in log Z (so that no pose has zero mass)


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


def _csr_arrays(dense):
    """(indptr, indices, data) of a dense 2-D table's non-zero cells (CSR, int64 indices)."""
    flat = np.flatnonzero(dense)
    indptr = np.searchsorted(flat, np.arange(dense.shape[0] + 1) * dense.shape[1])
    return indptr.astype(np.int64), flat % dense.shape[1], dense.reshape(-1)[flat]


class MarkovChainIK(KinematicsEstimator):
    """Inverse kinematics by the Markov chain theta1 -> theta2 -> theta3 with the
    desired pose Z = (x, y, alpha) as evidence (Fig. 8), solved by Algorithm 1.

    The pose Z is a grid of three population codes (``pose_states`` neurons
    each); the factors f(Z, theta1, theta2) and f(Z, theta2, theta3) are joint
    soft counts from the babbling (f(Z, theta1) is the first one's sum over
    theta2), each stored as a table over (pose cell, joint pair). A query is
    BP on each factor with the pose codes as soft evidence: the factor's
    message to the joint pair (:func:`fgkin.grid.evidence_message`, the same
    message :func:`fgkin.infer` sends on the star graph), which reduces them to a chain over the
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
        Neurons per pose code (default 46: the finest pose grid whose tables,
        46^3 x K^2 cells at K = 25, stay under the table-size limit).
    width_factor, pose_width_factor : float
        Tuning widths of the joint and pose codes, in spacings (defaults 1.0 and 0.5).
        The pose grid's resolution is what limits theta2 most: on a validation
        split of independent babbling (seed 5, 200,000 samples, 2,000 held out,
        ``benchmarks/kinematics_markov.py choices``) theta2's NRMSE is 3.22%,
        2.82% and 2.53% with 30, 40 and 46 pose neurons (joint width 0.6); wider
        joint codes smooth the per-pose conditionals, which the babbling fills
        sparsely (2.82% -> 2.51% at 40 pose neurons with width 1.0), and
        Algorithm 1 then needs fewer iterations; together 1.18 / 2.27 / 1.02%
        (width 1.5: 1.20 / 2.27 / 1.01%). Narrower or wider pose codes (0.35,
        0.75 spacings) and the ``"local"`` decoder were worse.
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

    Examples
    --------
    A small model (10 neurons per joint, 12 per pose code) on 5,000 babbling samples:

    >>> from fgkin_robots import MarkovChainIK, PlanarArm, nrmse
    >>> arm = PlanarArm()
    >>> ik = MarkovChainIK(n_states=10, pose_states=12).fit(arm.babble(5000, seed=0))
    >>> test = arm.babble(50, seed=1)
    >>> joints, info = ik.predict(test[list(arm.pose)], return_info=True)
    >>> list(joints.columns)
    ['theta1', 'theta2', 'theta3']
    >>> bool((nrmse(test[list(arm.joints)].to_numpy(), joints.to_numpy()) < 0.15).all())
    True
    >>> float(info["converged"].mean())                      # queries that met tol within max_iter
    0.98
    """

    def __init__(self, n_states: int = 25, *, pose_states: int = 46, width_factor: float = 1.0,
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
        # soft counts over (pose cell, joint pair), finite and non-negative by construction (a query does
        # not scan them again), stored as CSR arrays (indptr, indices, data): given a pose cell only the
        # few joint pairs that reach it have counts (about 5% of the cells at K = 25, 40 pose neurons)
        self.tables_ = tuple(_csr_arrays(c.reshape(Z**3, K * K)) for c in (c12, c23))
        return self

    _FITTED = "tables_"

    def _input_codes(self):
        return self.pose_codes_

    def _output_codes(self):
        return self.joint_codes_

    def _pairs(self, a, out):
        """Write the joint pairs' soft counts near each pose of ``a`` into ``out`` (B, 2, K*K)."""
        K = int(self.n_states)
        ev = [c.encode(a[:, d]) for d, c in enumerate(self.pose_codes_)]
        shape = (int(self.pose_states) ** 3, K * K)
        for i, (indptr, indices, data) in enumerate(self.tables_):
            evidence_message(sparse.csr_matrix((data, indices, indptr), shape=shape), ev, check=False,
                             out=out[:, i])

    def _reduce(self, a):
        """The chain of one query per row of ``a``: prior (B, K) of theta1, the conditionals (B, 2, K, K)
        from the pose evidence, and log Z (B,): per pair factor the log of the counts' sum with every cell
        carrying ``EPS`` (the evidence rows sum to 1), the mean over the two."""
        K, p = int(self.n_states), self.pseudo_count
        trans = np.empty((len(a), 2, K, K))
        self._pairs(a, out=trans.reshape(len(a), 2, K * K))
        tot = trans.sum(axis=3)                          # (B, 2, K): counts of the conditioning joint
        log_z = np.log(tot.sum(axis=2) + EPS * K * K).mean(axis=1)
        trans += p
        trans /= (tot + K * p)[..., None]                # (r + p) / (sum_j r + K p)
        return tot[:, 0] + p, trans, log_z

    def _bp(self, q):
        """(joints, std, log Z, info) for clipped poses q."""
        if len(q) == 0:
            return self._none_answered()
        prior, trans, log_z = self._reduce(q)
        res = iterate_reentry(chain_step(prior, trans), self.joint_codes_, len(q), threshold=self.tol,
                              max_iter=int(self.max_iter), decode=self.decode)
        std = np.column_stack([posterior_std(c, res.beliefs[:, n]) for n, c in enumerate(self.joint_codes_)])
        info = {"n_iter": res.n_iter, "divergence": res.divergence, "converged": res.converged}
        return res.estimates, std, log_z, info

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
        self._fitted("tables_")
        q, ok, frame = self._queries(X, self.pose_codes_, "MarkovChainIK.predict")
        out, std, _, extra = self._bp(q[ok])
        info = answer_info(ok, extra) if return_info else None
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
        return self._score(X)
