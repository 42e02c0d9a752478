"""Dynamic factor graphs unrolled as chains: filtering, backward pass, smoothing.

A chain over T time steps of one K-state variable, x_1 -> x_2 -> ... -> x_T,
with a prior on x_1, a transition table per step (or one shared table) and a
likelihood of each step's observation. The kernels run scaled recursions in
probability space (each message normalised, the scales summed in log space),
so chains of any length neither underflow nor overflow; the batch of B
observation sequences is split across numba threads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ._numba import JIT, PJIT, use_parallel
from ._typing import ArrayLike
from .errors import EvidenceError, ModelError

__all__ = ["Chain", "ChainResult", "chain_inference"]


@njit(**PJIT)
def _chain_kernel(prior, trans, shared, lik, filt, back, smooth, loglik, bad):
    for b in prange(lik.shape[0]):
        _chain_one(b, prior, trans, shared, lik, filt, back, smooth, loglik, bad)


@njit(**JIT)
def _chain_kernel_serial(prior, trans, shared, lik, filt, back, smooth, loglik, bad):
    """:func:`_chain_kernel` on one thread (one sequence, or little work)."""
    for b in range(lik.shape[0]):
        _chain_one(b, prior, trans, shared, lik, filt, back, smooth, loglik, bad)


@njit(**JIT)
def _chain_one(b, prior, trans, shared, lik, filt, back, smooth, loglik, bad):
    """Forward, backward and smoothing passes for sequence b."""
    B, T, K = lik.shape
    ll = 0.0
    bad[b] = -1
    tmp = np.empty(K)
    # forward (filtering): filt[t] = P(x_t | y_1..t)
    cur = filt[b, 0]
    obs = lik[b, 0]
    s = 0.0
    for k in range(K):
        cur[k] = prior[k] * obs[k]
        s += cur[k]
    if s <= 0.0:
        bad[b] = 0
        return
    cur /= s
    ll += np.log(s)
    for t in range(1, T):
        A = trans[0] if shared else trans[t - 1]
        prev = filt[b, t - 1]
        cur = filt[b, t]
        obs = lik[b, t]
        cur[:] = 0.0
        for i in range(K):
            a = prev[i]
            if a == 0.0:
                continue
            row = A[i]
            for j in range(K):
                cur[j] += a * row[j]
        s = 0.0
        for j in range(K):
            cur[j] *= obs[j]
            s += cur[j]
        if s <= 0.0:
            bad[b] = t
            break
        cur /= s
        ll += np.log(s)
    if bad[b] >= 0:
        return
    loglik[b] = ll
    # backward: back[t] proportional to P(y_t+1..T | x_t)
    back[b, T - 1] = 1.0
    for t in range(T - 2, -1, -1):
        A = trans[0] if shared else trans[t]
        nxt = back[b, t + 1]
        obs = lik[b, t + 1]
        for j in range(K):
            tmp[j] = obs[j] * nxt[j]
        cur = back[b, t]
        s = 0.0
        for i in range(K):
            row = A[i]
            acc = 0.0
            for j in range(K):
                acc += row[j] * tmp[j]
            cur[i] = acc
            s += acc
        cur /= s
    # smoothing: P(x_t | y_1..T)
    for t in range(T):
        f = filt[b, t]
        bk = back[b, t]
        sm = smooth[b, t]
        s = 0.0
        for k in range(K):
            sm[k] = f[k] * bk[k]
            s += sm[k]
        sm /= s


def _check_tables(*named, error=ModelError):
    """Raise ``error`` naming the first of the (name, array) pairs with a negative or non-finite entry."""
    for name, arr in named:
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise error(f"{name} must be finite and non-negative")


@dataclass
class ChainResult:
    """What :func:`chain_inference` returns (B queries, T steps, K states).

    Attributes
    ----------
    filtered : ndarray of shape (B, T, K)
        P(x_t | observations up to t), each row normalised.
    backward : ndarray of shape (B, T, K)
        The backward messages, each row normalised.
    smoothed : ndarray of shape (B, T, K)
        P(x_t | all observations), each row normalised.
    log_likelihood : ndarray of shape (B,)
        Log of the total evidence of each query.

    Examples
    --------
    >>> import fgkin
    >>> res = fgkin.chain_inference([0.5, 0.5], [[0.9, 0.1], [0.1, 0.9]], [[1.0, 0.0], [1.0, 1.0]])
    >>> type(res).__name__, res.filtered.shape, res.smoothed.round(2).tolist()
    ('ChainResult', (2, 2), [[1.0, 0.0], [0.9, 0.1]])
    """

    filtered: np.ndarray
    backward: np.ndarray
    smoothed: np.ndarray
    log_likelihood: np.ndarray


class Chain:
    """A chain's prior and transition tables, checked once, for repeated inference.

    Building it validates the tables (shapes, finite, non-negative) and keeps
    contiguous float64 copies; :meth:`infer` then checks only the
    likelihoods, so a model that runs many inferences on the same chain (a
    trajectory generator, EM) does not re-read its whole transition tensor on
    every call. :func:`chain_inference` is ``Chain(prior, transitions).infer(likelihoods)``.

    Parameters
    ----------
    prior : array_like of shape (K,)
        Distribution (or potential) of the first state.
    transitions : array_like of shape (K, K) or (T-1, K, K)
        ``transitions[t][i, j]`` is the table between x_t = i and x_t+1 = j,
        shared by every step when 2-D.

    Attributes
    ----------
    prior : ndarray of shape (K,)
    transitions : ndarray of shape (1, K, K) or (T-1, K, K)
    shared : bool
        Whether one table serves every step (then any chain length T >= 1 is accepted).
    n_states : int

    Raises
    ------
    ModelError
        For a transition tensor that is not (K, K) or (T-1, K, K), a prior of
        another length, or tables with negative or non-finite entries.
    """

    def __init__(self, prior, transitions):
        prior = np.ascontiguousarray(prior, dtype=np.float64)
        A = np.ascontiguousarray(transitions, dtype=np.float64)
        shared = A.ndim == 2
        if shared:
            A = A[None]
        if A.ndim != 3 or A.shape[1] != A.shape[2]:
            raise ModelError(f"transitions must have shape (K, K) or (T-1, K, K), got {np.shape(transitions)}")
        K = A.shape[1]
        if prior.shape != (K,):
            raise ModelError(f"prior has shape {prior.shape}, the transitions have {K} states")
        _check_tables(("prior", prior), ("transitions", A))
        self.prior = prior
        self.transitions = A
        self.shared = bool(shared)
        self.n_states = K

    def infer(self, likelihoods) -> ChainResult:
        """Forward filtering, backward pass and smoothing for a batch of observation sequences.

        Parameters
        ----------
        likelihoods : array_like of shape (T, K) or (B, T, K)
            Likelihood of each step's observation given the state (ones where
            nothing is observed); T must be one more than the number of
            per-step tables unless the table is shared.

        Returns
        -------
        ChainResult
            As :func:`chain_inference`.

        Raises
        ------
        EvidenceError
            Likelihoods of the wrong shape, negative or not finite, or
            observations with zero probability under the chain (the sequence
            and time step are named).
        """
        L = np.asarray(likelihoods, dtype=np.float64)
        single = L.ndim == 2
        L = np.ascontiguousarray(L[None] if single else L)
        K = self.n_states
        if L.ndim != 3:
            raise EvidenceError(f"likelihoods must have shape (T, K) or (B, T, K), got {np.shape(likelihoods)}")
        B, T, KL = L.shape
        if KL != K:
            raise ModelError(f"the likelihoods have {KL} states, the chain {K}")
        if not self.shared and self.transitions.shape[0] != T - 1:
            raise ModelError(f"transitions must have shape ({K}, {K}) or ({T - 1}, {K}, {K}) for {T} steps, "
                             f"got {self.transitions.shape}")
        _check_tables(("likelihoods", L), error=EvidenceError)
        filt, back, smooth = np.empty((B, T, K)), np.empty((B, T, K)), np.empty((B, T, K))
        ll = np.full(B, -np.inf)
        bad = np.empty(B, np.int64)
        kernel = _chain_kernel if B > 1 and use_parallel(3.0 * B * T * K * K) else _chain_kernel_serial
        kernel(self.prior, self.transitions, self.shared, L, filt, back, smooth, ll, bad)
        if np.any(bad >= 0):
            b = int(np.flatnonzero(bad >= 0)[0])
            raise EvidenceError(f"sequence {b}: the observations up to time step {bad[b]} have zero probability")
        if single:
            return ChainResult(filt[0], back[0], smooth[0], ll[0])
        return ChainResult(filt, back, smooth, ll)


def chain_inference(prior: ArrayLike, transitions: ArrayLike, likelihoods: ArrayLike) -> ChainResult:
    """Forward filtering, backward pass and smoothing on a chain, batched.

    Parameters
    ----------
    prior : array_like of shape (K,)
        Distribution (or potential) of the first state.
    transitions : array_like of shape (K, K) or (T-1, K, K)
        ``transitions[t][i, j]`` is the table between x_t = i and x_t+1 = j,
        shared by every step when 2-D.
    likelihoods : array_like of shape (T, K) or (B, T, K)
        Likelihood of each step's observation given the state (ones where
        nothing is observed).

    Returns
    -------
    ChainResult
        ``filtered`` P(x_t | y_1..t), ``backward`` (normalised) P(y_t+1..T | x_t),
        ``smoothed`` P(x_t | y_1..T) and ``log_likelihood`` log P(y_1..T)
        (the log of the chain's partition function under the evidence).

    Raises
    ------
    ModelError
        Tables of inconsistent shapes, negative or not finite.
    EvidenceError
        Likelihoods of the wrong shape, negative or not finite, or with zero
        probability under the chain.

    See Also
    --------
    Chain : the same with the tables checked once, for many inferences on one chain.

    Examples
    --------
    >>> import fgkin
    >>> res = fgkin.chain_inference([0.5, 0.5], [[0.9, 0.1], [0.1, 0.9]],
    ...                             [[1.0, 1.0], [0.2, 0.8], [1.0, 1.0]])   # step 1 observed, soft
    >>> res.smoothed.shape, float(res.smoothed[0, 1].round(3))
    ((3, 2), 0.74)
    """
    L = np.asarray(likelihoods, dtype=np.float64)
    if L.ndim not in (2, 3):
        raise EvidenceError(f"likelihoods must have shape (T, K) or (B, T, K), got {np.shape(likelihoods)}")
    A = np.asarray(transitions)
    K = L.shape[-1]
    T = L.shape[-2]
    if A.ndim not in (2, 3) or A.shape[-2:] != (K, K) or (A.ndim == 3 and A.shape[0] != T - 1):
        raise ModelError(f"transitions must have shape ({K}, {K}) or ({T - 1}, {K}, {K}), got {A.shape}")
    if np.shape(prior) != (K,):
        raise ModelError(f"prior has shape {np.shape(prior)}, the likelihoods have {K} states")
    return Chain(prior, transitions).infer(L)
