"""Batched inference and EM over a Dask cluster, with the same answers as one process.

:func:`infer_dask` answers a DataFrame of evidence (one query per row, as
:func:`fgkin.infer`) in row blocks, each block by the batched kernels on a
worker; the compiled graph is sent to every worker once
(``client.scatter(..., broadcast=True)``), not once per block, and the
results are gathered in row order into one :class:`~fgkin.InferenceResult`.

:func:`fit_em_dask` runs :class:`fgkin.EM` with its E-step over partitions:
each worker turns its partition into evidence once, then every iteration
computes the expected soft counts and log-likelihood of that partition
under the current tables (EM's own E-step); the client sums them and runs
EM's own M-step. The log-likelihood history equals the single-process one to
rounding (sums taken in another order).

Numba kernels live in importable modules with ``cache=True``: a worker
loads them from its own on-disk cache on first use instead of compiling.

Needs the optional extra ``fgkin[dask]`` (``dask[distributed]``).
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import DataError, EvidenceError, ParameterError
from .inference import InferenceResult, Marginals, infer

__all__ = ["infer_dask", "fit_em_dask"]

DEFAULT_BLOCK_ROWS = 20_000


def _frames(data, client, block_rows, who):
    """Futures of pandas row blocks of ``data`` (pandas or Dask DataFrame) and a label for each."""
    import pandas as pd

    if isinstance(block_rows, bool) or not isinstance(block_rows, (int, np.integer)) or block_rows < 1:
        raise ParameterError(f"block_rows must be an integer >= 1, got {block_rows!r}")
    if isinstance(data, pd.DataFrame):
        starts = range(0, len(data), int(block_rows))
        blocks = [data.iloc[lo:lo + block_rows] for lo in starts]
        labels = [f"rows {lo}..{lo + len(b) - 1}" for lo, b in zip(starts, blocks)]
        return client.scatter(blocks, hash=False), labels
    try:
        import dask.dataframe as dd
    except ImportError:   # pragma: no cover
        dd = None
    if dd is not None and isinstance(data, dd.DataFrame):
        parts = data.to_delayed()
        return client.compute(parts), [f"partition {i}" for i in range(len(parts))]
    raise DataError(f"{who} needs a pandas or Dask DataFrame (one query per row), got {type(data).__name__}")


def _infer_block(graph, frame, label, kw):
    """On a worker: infer one block of rows; the result without the graph's variables, and its warnings."""
    import pandas as pd

    strings = [c for c in frame.columns if isinstance(frame[c].dtype, pd.StringDtype)]
    if strings:   # Dask turns object columns into strings with <NA>; NA is "unobserved", as None in pandas
        frame = frame.assign(**{c: frame[c].astype(object).where(frame[c].notna(), None) for c in strings})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = infer(graph, frame, **kw)
        except (EvidenceError, DataError) as e:
            raise type(e)(f"evidence {label}: {e}") from e
    m = res.marginals
    if m._beliefs.shape[-1] > sum(hi - lo for lo, hi in m._index.values()):
        # with query=: send back only the queried variables' columns, not every belief
        index, at = {}, 0
        for n, (lo, hi) in m._index.items():
            index[n] = (at, at + hi - lo)
            at += hi - lo
        res.marginals = Marginals(np.concatenate([m._beliefs[..., lo:hi] for lo, hi in m._index.values()], axis=-1),
                                  index)
    res.variables = {}
    return res, [(w.category, str(w.message)) for w in caught]


def _concat(parts, variables) -> InferenceResult:
    first = parts[0]
    beliefs = np.concatenate([p.marginals._beliefs for p in parts])
    cat = lambda attr: np.concatenate([np.atleast_1d(getattr(p, attr)) for p in parts])
    map_state = None
    if first.map_state is not None:
        map_state = {n: np.concatenate([np.atleast_1d(p.map_state[n]) for p in parts]) for n in first.map_state}
    fb = None
    if first.factor_beliefs is not None:
        fb = [np.concatenate([p.factor_beliefs[i] for p in parts]) for i in range(len(first.factor_beliefs))]
    return InferenceResult(Marginals(beliefs, first.marginals._index), cat("log_z"), map_state, cat("converged"),
                           cat("iterations"), cat("max_change"), first.method, all(p.exact for p in parts),
                           first.mode, True, fb, variables)


def infer_dask(graph, evidence, client, *, block_rows: int = DEFAULT_BLOCK_ROWS, **infer_kw) -> InferenceResult:
    """:func:`fgkin.infer` on a DataFrame of evidence, one query per row, over a Dask cluster.

    Parameters
    ----------
    graph : FactorGraph
    evidence : pandas.DataFrame or dask.dataframe.DataFrame
        One query per row, columns as for :func:`fgkin.infer` (values of
        population-coded variables, states or labels of the others, NaN =
        unobserved). A pandas frame is cut into blocks of ``block_rows``
        rows; a Dask frame is answered partition by partition.
    client : distributed.Client
    block_rows : int
        Rows per task for pandas evidence.
    **infer_kw
        Keywords of :func:`fgkin.infer` (``method``, ``mode``, ``query``, ...).

    Returns
    -------
    InferenceResult
        Batched (leading axis = rows, in the evidence's row order); the
        same numbers as ``infer(graph, evidence.compute(), **infer_kw)``.
        Warnings raised on the workers are re-issued here once each.

    Raises
    ------
    DataError
        ``evidence`` is not a DataFrame, or a column is unusable (message
        names the block's rows or partition).
    EvidenceError, ParameterError, ModelError
        As :func:`fgkin.infer`.
    """
    from .errors import ModelError

    if not graph.variables:
        raise ModelError("infer_dask: the graph has no variables")
    graph.compile()   # compiled once here; the compiled arrays travel with the graph
    g = client.scatter(graph, broadcast=True, hash=False)
    blocks, labels = _frames(evidence, client, block_rows, "infer_dask")
    if not labels:
        return infer(graph, evidence.head(0) if hasattr(evidence, "head") else evidence, **infer_kw)
    futs = [client.submit(_infer_block, g, b, lab, infer_kw, pure=False) for b, lab in zip(blocks, labels)]
    out = client.gather(futs)
    seen = set()
    for _, ws in out:
        for cat, msg in ws:
            if (cat, msg) not in seen:
                seen.add((cat, msg))
                warnings.warn(msg, cat, stacklevel=2)
    return _concat([r for r, _ in out], graph.variables)


# ----------------------------------------------------------------------------- EM
def _part_evidence(graph, frame, label, weights_col, weights):
    """On a worker: a partition's evidence matrix and weights (computed once, kept in worker memory)."""
    from .em import _check_weights, evidence_from_data

    if weights_col is not None:
        if weights_col not in frame.columns:
            raise DataError(f"weights column {weights_col!r} is not in the data")
        weights = frame[weights_col].to_numpy()
        frame = frame.drop(columns=[weights_col])
    try:
        return evidence_from_data(graph, frame), _check_weights(weights, len(frame)), len(frame)
    except DataError as e:
        raise DataError(f"data {label}: {e}") from e


def _n_rows(part):
    return part[2]


def _part_estep(graph, part, method, inference_kw):
    """On a worker: EM's E-step on one partition under the current tables: (log-likelihood, soft counts)."""
    from .em import EM

    ev, w, n = part
    if n == 0:
        return 0.0, None
    return EM(graph, method=method, progress=False, inference_kw=inference_kw)._estep(graph, ev, w)


def fit_em_dask(em, data, client, *, weights=None, block_rows: int = DEFAULT_BLOCK_ROWS, out=None):
    """``em.fit(data, weights)`` with the E-step over the partitions of ``data`` on a Dask cluster.

    Parameters
    ----------
    em : fgkin.EM
        Its settings (groups, method, max_iter, tol, inference_kw) are used
        and its fitted attributes set, as :meth:`fgkin.EM.fit` does.
    data : pandas.DataFrame or dask.dataframe.DataFrame
        Columns = variables, NaN = missing. A Dask frame never comes to the
        client: each worker reads its partitions and keeps their evidence.
    client : distributed.Client
    weights : array of shape (n,), str or None
        Sample weights: an array (pandas data only), or the name of a column
        of ``data`` holding them.
    block_rows : int
        Rows per partition for pandas data.
    out : text stream, optional
        Gets ``Iteration N likelihood: L`` per iteration.

    Returns
    -------
    em : fgkin.EM
        With ``graph_``, ``log_likelihoods_``, ``n_iter_``, ``converged_``.

    Raises
    ------
    DataError
        Bad data or weights (the message names the partition), no rows.
    ModelError
        Bad EM settings or groups.
    """
    import pandas as pd

    from .em import _check_weights
    from .inference import ConvergenceWarning

    em._check_settings()
    groups = em._groups()
    weights_col = weights if isinstance(weights, str) else None
    w_blocks = None
    if isinstance(data, pd.DataFrame):
        if len(data) == 0:
            raise DataError("fit_em_dask: the data have no rows (nothing to learn from)")
        if weights_col is None:
            w = _check_weights(weights, len(data))
            w_blocks = [w[lo:lo + block_rows] for lo in range(0, len(data), int(block_rows))]
    elif weights is not None and weights_col is None:
        raise DataError("fit_em_dask: with a Dask DataFrame, give the weights as the name of a column")
    graph = em.graph.copy()
    frames, labels = _frames(data, client, block_rows, "fit_em_dask")
    g = client.scatter(graph, broadcast=True, hash=False)
    parts = [client.submit(_part_evidence, g, f, lab, weights_col, None if w_blocks is None else w_blocks[i],
                           pure=False) for i, (f, lab) in enumerate(zip(frames, labels))]
    del frames
    if sum(client.gather([client.submit(_n_rows, p, pure=False) for p in parts])) == 0:
        raise DataError("fit_em_dask: the data have no rows (nothing to learn from)")
    em.log_likelihoods_ = []
    objective = []
    em.converged_ = False
    for it in range(em.max_iter):
        g = client.scatter(graph, broadcast=True, hash=False)   # the current tables
        stats = client.gather([client.submit(_part_estep, g, p, em.method, em.inference_kw, pure=False)
                               for p in parts])
        ll = float(sum(s[0] for s in stats))
        used = [s[1] for s in stats if s[1] is not None]
        counts = [np.array(c, dtype=float) for c in used[0]]
        for more in used[1:]:
            for i, c in enumerate(more):
                counts[i] += c
        em.log_likelihoods_.append(ll)
        if out is not None:
            out.write(f"Iteration {it + 1} likelihood: {ll:.6g}\n")
        if it >= 1:   # EM.fit's check: the objective must not fall under an exact E-step
            objective.append(ll + em._log_prior(graph, groups))
            if len(objective) >= 2 and objective[-1] < objective[-2] - 1e-9 * max(1.0, abs(objective[-2])):
                warnings.warn(f"EM: the objective fell from {objective[-2]:.10g} to {objective[-1]:.10g} at "
                              f"iteration {it + 1} (E-step method={em.method!r})", ConvergenceWarning, stacklevel=2)
        em._mstep(graph, groups, counts)
        L = em.log_likelihoods_
        if len(L) >= 3 and L[-2] != 0 and (L[-1] - L[-2]) / abs(L[-2]) <= em.tol:
            em.converged_ = True
            break
    del parts
    em.n_iter_ = len(em.log_likelihoods_)
    em.graph_ = graph
    if not em.converged_ and em.max_iter > 3:
        warnings.warn(f"EM stopped at max_iter={em.max_iter} before reaching tol={em.tol}", ConvergenceWarning,
                      stacklevel=2)
    return em
