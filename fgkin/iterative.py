"""Iterated inference with re-entered estimates (the loop of Algorithm 1 in Dearden et al.'s arm IK).

Some queries are answered by running inference, decoding each population-coded
variable's belief into a value, and putting that value back into the graph as
a population-coded factor (its activation pattern, a likelihood) before the
next run, until the beliefs stop changing: the summed Kullback-Leibler
divergence between consecutive beliefs falls below a threshold.
:func:`iterate_reentry` is that loop for any batched inference step;
:func:`chain_marginals` is the step for chains whose tables differ per query
(e.g. tables reduced by per-query evidence), exact forward-backward in
probability space with every message normalised.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from ._numba import JIT
from ._typing import ArrayLike
from .chain import _chain_one, _check_tables, chain_inference
from .errors import EvidenceError, ModelError

__all__ = ["ReentryResult", "iterate_reentry", "chain_marginals", "chain_step"]


@dataclass
class ReentryResult:
    """What :func:`iterate_reentry` returns (B queries, T variables of K states).

    Attributes
    ----------
    beliefs : ndarray (B, T, K)
        Final beliefs.
    estimates : ndarray (B, T)
        Values decoded from the final beliefs.
    n_iter : ndarray (B,) of int
        Inference runs per query.
    divergence : ndarray (B,)
        Summed KL divergence between the last two beliefs of each query.
    converged : ndarray (B,) of bool
        Whether the divergence fell below the threshold (False: stopped at ``max_iter``).
    log_likelihood : ndarray (B,)
        What the step reported with the final beliefs (e.g. log Z of the query), NaN if nothing.

    Examples
    --------
    >>> import numpy as np, fgkin
    >>> code = fgkin.PopulationCode("x", 0.0, 1.0, 5)
    >>> res = fgkin.iterate_reentry(lambda rows, f: f / f.sum(-1, keepdims=True), [code], n_rows=1)
    >>> type(res).__name__, res.beliefs.shape, res.estimates.shape, res.converged.tolist()
    ('ReentryResult', (1, 1, 5), (1, 1), [True])
    """

    beliefs: np.ndarray
    estimates: np.ndarray
    n_iter: np.ndarray
    divergence: np.ndarray
    converged: np.ndarray
    log_likelihood: np.ndarray


def _kl(p, q):
    """Summed KL(p || q) over the variables of each row: p, q (b, T, K)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(p > 0, p * np.log(p / np.maximum(q, 1e-300)), 0.0)
    return t.sum(axis=(1, 2))


def iterate_reentry(step: Callable, codes: Sequence, n_rows: int, *, threshold: float = 1e-4,
                    max_iter: int = 30, decode: str = "peak") -> ReentryResult:
    """Run ``step`` again and again, re-entering the decoded estimates, until the beliefs settle.

    Each query (row) iterates on its own: run the inference step with the
    current re-entered factors (all ones at first), decode every variable's
    belief (``codes[t].decode(..., decode)``), encode the values again
    (``codes[t].encode``) as the factors of the next run, and stop once the
    KL divergence between this run's beliefs and the previous run's (uniform
    before the first), summed over the variables, is below ``threshold`` or
    after ``max_iter`` runs. Rows that have stopped leave the batch.

    Parameters
    ----------
    step : callable ``step(rows, factors) -> beliefs`` or ``-> (beliefs, log_likelihood)``
        Batched inference: ``rows`` (b,) indices of the queries still running,
        ``factors`` (b, T, K) the re-entered likelihoods of their variables;
        returns normalised beliefs (b, T, K) (and optionally a (b,) figure
        such as log Z, kept for the final run).
    codes : sequence of T :class:`~fgkin.PopulationCode`
        The variables' codes, each with K neurons.
    n_rows : int
        Number of queries B.
    threshold : float
        KL stopping threshold (nats, summed over the T variables).
    max_iter : int
        Cap on the runs per query (at least 1).
    decode : str
        Decoder for :meth:`~fgkin.PopulationCode.decode`.

    Returns
    -------
    ReentryResult

    Raises
    ------
    ModelError
        Codes of different sizes, ``max_iter < 1`` or a negative threshold.
    EvidenceError
        ``step`` returned beliefs of the wrong shape or not finite.

    Examples
    --------
    A step whose beliefs favour the value 0.3 whatever is re-entered settles after two runs:

    >>> import numpy as np, fgkin
    >>> code = fgkin.PopulationCode("x", 0.0, 1.0, 5)
    >>> target = code.encode([0.3])[0]
    >>> def step(rows, factors):
    ...     bel = np.broadcast_to(target, factors.shape).copy()
    ...     return bel / bel.sum(-1, keepdims=True)
    >>> res = fgkin.iterate_reentry(step, [code], n_rows=2)
    >>> res.n_iter.tolist(), res.converged.tolist(), res.estimates.round(3).tolist()
    ([2, 2], [True, True], [[0.3], [0.3]])
    """
    codes = list(codes)
    if not codes:
        raise ModelError("iterate_reentry needs at least one population code")
    K = codes[0].cardinality
    if any(c.cardinality != K for c in codes):
        raise ModelError(f"iterate_reentry: codes of different sizes {[c.cardinality for c in codes]}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ModelError(f"max_iter must be a positive integer, got {max_iter!r}")
    if not threshold >= 0:
        raise ModelError(f"threshold must be >= 0, got {threshold!r}")
    T, B = len(codes), int(n_rows)
    beliefs = np.full((B, T, K), 1.0 / K)
    estimates = np.zeros((B, T))
    factors = np.ones((B, T, K))
    n_iter = np.zeros(B, np.int64)
    div = np.full(B, np.inf)
    loglik = np.full(B, np.nan)
    active = np.arange(B)
    for _ in range(int(max_iter)):
        if active.size == 0:
            break
        out = step(active, factors[active])
        bel, ll = out if isinstance(out, tuple) else (out, None)
        bel = np.asarray(bel, dtype=float)
        if bel.shape != (active.size, T, K) or not np.all(np.isfinite(bel)):
            raise EvidenceError(f"iterate_reentry: step returned beliefs of shape {bel.shape} (expected "
                                f"{(active.size, T, K)}, finite)")
        div[active] = _kl(bel, beliefs[active])
        beliefs[active] = bel
        if ll is not None:
            loglik[active] = ll
        n_iter[active] += 1
        for t, code in enumerate(codes):
            est = code.decode(bel[:, t], decode)
            estimates[active, t] = est
            factors[active, t] = code.encode(est)
        active = active[div[active] >= threshold]
    return ReentryResult(beliefs, estimates, n_iter, div, div < threshold, loglik)


def chain_marginals(prior: ArrayLike, transitions: ArrayLike, likelihoods: ArrayLike) -> np.ndarray:
    """Exact marginals of B chains x_1 -> ... -> x_T, each with its own tables.

    Parameters
    ----------
    prior : array_like (K,) or (B, K)
        Potential of x_1 (shared or per chain).
    transitions : array_like (T-1, K, K) or (B, T-1, K, K)
        ``transitions[..., t, i, j]``: the table between x_t = i and x_t+1 = j.
    likelihoods : array_like (B, T, K)
        Likelihood of each step (ones where nothing is observed).

    Returns
    -------
    marginals : ndarray (B, T, K)
        P(x_t | everything), each row normalised.
    log_likelihood : ndarray (B,)
        Log of each chain's partition function under its likelihoods.

    Raises
    ------
    ModelError
        Shapes that do not agree, or negative or non-finite tables.
    EvidenceError
        A chain whose evidence has zero probability (names the chain).

    Notes
    -----
    With one prior and one set of transitions for all chains this is
    :func:`fgkin.chain_inference`; with per-chain tables a numba kernel runs
    the same scaled recursions (each message normalised, the scales summed in
    log space).

    Examples
    --------
    Two chains of three binary steps, one sticky and one that flips, both observed at step 0:

    >>> import numpy as np, fgkin
    >>> stay, flip = np.eye(2) * 0.8 + 0.1, np.array([[0.1, 0.9], [0.9, 0.1]])
    >>> transitions = np.stack([[stay, stay], [flip, flip]])   # (B=2, T-1=2, K=2, K=2)
    >>> lik = np.ones((2, 3, 2)); lik[:, 0] = [1.0, 0.0]        # x_1 = 0 in both chains
    >>> marginals, log_lik = fgkin.chain_marginals([0.5, 0.5], transitions, lik)
    >>> marginals[:, :, 0].round(2).tolist()                     # P(x_t = 0)
    [[1.0, 0.9, 0.82], [1.0, 0.1, 0.82]]
    >>> np.exp(log_lik).round(3).tolist()
    [0.5, 0.5]
    """
    L = np.asarray(likelihoods, dtype=np.float64)
    if L.ndim != 3:
        raise ModelError(f"likelihoods must have shape (B, T, K), got {L.shape}")
    B, T, K = L.shape
    P = np.asarray(prior, dtype=np.float64)
    A = np.asarray(transitions, dtype=np.float64)
    if P.shape not in ((K,), (B, K)):
        raise ModelError(f"prior must have shape ({K},) or ({B}, {K}), got {P.shape}")
    if A.shape not in ((T - 1, K, K), (B, T - 1, K, K)):
        raise ModelError(f"transitions must have shape ({T - 1}, {K}, {K}) or ({B}, {T - 1}, {K}, {K}), "
                         f"got {A.shape}")
    _check_tables(("prior", P), ("transitions", A), ("likelihoods", L))
    if P.ndim == 1 and A.ndim == 3:
        res = chain_inference(P, A, L)
        return res.smoothed, res.log_likelihood
    P = np.ascontiguousarray(np.broadcast_to(P, (B, K)))
    A = np.ascontiguousarray(np.broadcast_to(A, (B, T - 1, K, K)))
    out = np.empty((B, T, K))
    ll = np.empty(B)
    bad = np.empty(B, np.int64)
    _chain_rows(P, A, np.ascontiguousarray(L), out, ll, bad)
    if np.any(bad >= 0):
        b = int(np.flatnonzero(bad >= 0)[0])
        raise EvidenceError(f"chain {b}: the likelihoods up to step {bad[b]} have zero probability")
    return out, ll


@njit(**JIT)
def _chain_rows(prior, trans, lik, out, loglik, bad):
    """Forward-backward (:func:`fgkin.chain._chain_one`) for each row b with its own prior[b] and
    trans[b]; out = marginals.

    One thread: the loop of :func:`iterate_reentry` calls it once per
    iteration on short chains, where starting a parallel region costs more
    than the arithmetic."""
    B, T, K = lik.shape
    filt = np.empty((1, T, K))   # one row's scratch, reused
    back = np.empty((1, T, K))
    for b in range(B):
        _chain_one(0, prior[b], trans[b], False, lik[b:b + 1], filt, back, out[b:b + 1], loglik[b:b + 1],
                   bad[b:b + 1])


def chain_step(prior, transitions) -> Callable:
    """The inference step of :func:`iterate_reentry` for B chains with tables of their own.

    Checks the tables once (as :func:`chain_marginals` does on every call) and
    returns ``step(rows, likelihoods) -> marginals``: exact forward-backward on
    the chains ``rows`` under their likelihoods (b, T, K), the same numbers as
    ``chain_marginals(prior[rows], transitions[rows], likelihoods)[0]``, for a
    loop that calls it many times on the same tables (the first call, with
    every row, copies nothing).

    Parameters
    ----------
    prior : array_like (B, K)
    transitions : array_like (B, T-1, K, K)

    Returns
    -------
    callable

    Raises
    ------
    ModelError
        Shapes that do not agree, or negative or non-finite tables.
    EvidenceError
        (from the step) a chain whose evidence has zero probability, naming it.
    """
    P = np.ascontiguousarray(prior, dtype=np.float64)
    A = np.ascontiguousarray(transitions, dtype=np.float64)
    if P.ndim != 2 or A.ndim != 4 or A.shape[0] != P.shape[0] or A.shape[2:] != (P.shape[1],) * 2:
        raise ModelError(f"chain_step: prior (B, K) and transitions (B, T-1, K, K), got {P.shape} and {A.shape}")
    _check_tables(("prior", P), ("transitions", A))
    B, T, K = P.shape[0], A.shape[1] + 1, P.shape[1]

    def step(rows, likelihoods):
        rows = np.asarray(rows, dtype=np.int64)
        L = np.ascontiguousarray(likelihoods, dtype=np.float64)
        if L.shape != (rows.size, T, K):
            raise EvidenceError(f"chain_step: likelihoods of shape {L.shape}, expected {(rows.size, T, K)}")
        full = rows.size == B and np.array_equal(rows, np.arange(B))
        p, a = (P, A) if full else (P[rows], A[rows])
        out, ll, bad = np.empty((rows.size, T, K)), np.empty(rows.size), np.empty(rows.size, np.int64)
        _chain_rows(p, a, L, out, ll, bad)
        if np.any(bad >= 0):
            b = int(np.flatnonzero(bad >= 0)[0])
            raise EvidenceError(f"chain {int(rows[b])}: the likelihoods up to step {bad[b]} have zero probability")
        return out

    return step
