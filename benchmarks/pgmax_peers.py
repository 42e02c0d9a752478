"""PGMax (JAX) versions of the bench_bp.py cases, used when pgmax is installed.

PGMax runs flooding loopy BP in log space (float32 by default, as here) with a
fixed number of iterations. Each function builds the model once and returns
a jitted callable; bench_bp.py's warm-up call pays the jit compile, so the
timed runs exclude it. Soft evidence is passed as log-likelihoods, zeros
floored at 1e-30.
"""

from __future__ import annotations

import numpy as np

try:
    import jax
    from pgmax import fgraph, fgroup, infer, vgroup
except ImportError:  # the [bench] extra is not installed
    jax = None


def available():
    return jax is not None


def _log(p):
    return np.log(np.maximum(p, 1e-30))


def chain(prior, T, n_iter):
    """Chain x0 - x1 - ... with pairwise CPTs T (n-1, K, K); returns run(ev_last (B, K)) -> (B, n, K)."""
    n, K = T.shape[0] + 1, prior.size
    v = vgroup.NDVarArray(num_states=K, shape=(n,))
    fg = fgraph.FactorGraph(variable_groups=v)
    fg.add_factors(fgroup.PairwiseFactorGroup(variables_for_factors=[[v[i], v[i + 1]] for i in range(n - 1)],
                                              log_potential_matrix=np.log(T)))
    bp = infer.build_inferer(fg.bp_state, backend="bp")

    def one(ev):
        arrays = bp.run(bp.init(evidence_updates={v: ev}), num_iters=n_iter, damping=0.0, temperature=1.0)
        return infer.get_marginals(bp.get_beliefs(arrays))[v]

    f = jax.jit(jax.vmap(one))
    base = np.zeros((n, K))
    base[0] = np.log(prior)

    def run(ev_last):
        ev = np.repeat(base[None], len(ev_last), axis=0)
        ev[:, -1] = _log(ev_last)
        return np.asarray(jax.block_until_ready(f(ev)))
    return run


def star(T, chunk=50):
    """Star factor f(x1, x2, x3, y) with soft evidence on x1..x3; returns run(e1, e2, e3) -> (B, K) for y.

    Batches are answered ``chunk`` queries at a time (PGMax enumerates all K^4
    configurations per query, so a vmap over 1,000 queries would need 25 GB).
    """
    K = T.shape[0]
    v = vgroup.NDVarArray(num_states=K, shape=(4,))
    fg = fgraph.FactorGraph(variable_groups=v)
    configs = np.stack(np.unravel_index(np.arange(K ** 4), (K,) * 4), axis=1).astype(np.int32)
    fg.add_factors(fgroup.EnumFactorGroup(variables_for_factors=[[v[0], v[1], v[2], v[3]]],
                                          factor_configs=configs, log_potentials=np.log(T).ravel()))
    bp = infer.build_inferer(fg.bp_state, backend="bp")

    def one(ev):
        arrays = bp.run(bp.init(evidence_updates={v: ev}), num_iters=1, damping=0.0, temperature=1.0)
        return infer.get_marginals(bp.get_beliefs(arrays))[v][3]

    f = jax.jit(jax.vmap(one))

    def run(e1, e2, e3):
        ev = np.stack([_log(e1), _log(e2), _log(e3), np.zeros_like(e1)], axis=1)   # (B, 4, K)
        out = [np.asarray(jax.block_until_ready(f(ev[i:i + chunk]))) for i in range(0, len(ev), chunk)]
        return np.concatenate(out)
    return run


def grid(unary, pairs, P, n_iter):
    """Pairwise MRF (unary (V, K), pairs (E, 2), P (E, K, K)); returns run() -> beliefs (V, K)."""
    V, K = unary.shape
    v = vgroup.NDVarArray(num_states=K, shape=(V,))
    fg = fgraph.FactorGraph(variable_groups=v)
    fg.add_factors(fgroup.PairwiseFactorGroup(variables_for_factors=[[v[int(i)], v[int(j)]] for i, j in pairs],
                                              log_potential_matrix=np.log(P)))
    bp = infer.build_inferer(fg.bp_state, backend="bp")
    ev = np.log(unary)

    @jax.jit
    def f(ev):
        arrays = bp.run(bp.init(evidence_updates={v: ev}), num_iters=n_iter, damping=0.0, temperature=1.0)
        return infer.get_marginals(bp.get_beliefs(arrays))[v]

    return lambda: np.asarray(jax.block_until_ready(f(ev)))
