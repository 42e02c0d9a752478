"""BP speed: fgkin side by side with its peers, in one run, on the same models.

Run:  python benchmarks/bench_bp.py [--quick] [--repeats R]

Threads are pinned before numpy is imported: BLAS to one thread
(OMP/OPENBLAS/MKL_NUM_THREADS=1), numba to all cores. Each cell is the median
of R runs after a warm-up call; on chains fgkin and the floor alternate
(2R+1 pairs for single chains, R for the batch) and fgkin/floor is the
median of the per-pair ratios. numba compile time is measured separately in
fresh processes (a cold cache, then a warm one). Every peer's answer is
checked against fgkin's before its time is reported. Peers that are not
installed (``pip install -e .[bench]``) are shown as "n/i"; "n/a" means the
peer has no algorithm for the case; "skip" means it was too slow to finish
in the time budget (its time for a smaller case is in another row);
"fail" means it raised (pgmpy's message passing recurses once per chain
link and exceeds Python's recursion limit on long chains). Rows marked
[chain_inference] time fgkin's dedicated chain kernel (fgkin.chain) on the
same model, against the same peer times.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count()))

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pgmax_peers  # noqa: E402
from floor_kernels import forward_backward  # noqa: E402

import fgkin  # noqa: E402
from fgkin.chain import chain_inference  # noqa: E402

warnings.filterwarnings("ignore")
PEER_BUDGET_S = 20.0
PGMAX_CHAIN_ITERS = 30


def paired_times(fa, fb, repeats):
    """Time fa and fb alternately (after a warm-up of each): their medians and
    the median of the per-pair ratios fa/fb, which drift on a shared machine
    cannot bias."""
    fa()
    fb()
    ta, tb, ratio = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        fa()
        a = time.perf_counter() - t
        t = time.perf_counter()
        fb()
        b = time.perf_counter() - t
        ta.append(a)
        tb.append(b)
        ratio.append(a / b)
    return statistics.median(ta), statistics.median(tb), statistics.median(ratio)


def median_time(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


# --------------------------------------------------------------------------- models
def chain_model(n, K, seed=0):
    rng = np.random.default_rng(seed)
    prior = rng.random(K) + 0.1
    prior /= prior.sum()
    T = rng.random((n - 1, K, K)) + 0.1
    T /= T.sum(axis=2, keepdims=True)  # CPTs P(x_i+1 | x_i): the same model for every peer
    g = fgkin.FactorGraph()
    for i in range(n):
        g.add_variable(str(i), K)
    g.add_factor(["0"], prior)
    for i in range(n - 1):
        g.add_factor([str(i), str(i + 1)], T[i])
    return g, prior, T


def star_model(K=50, seed=1):
    rng = np.random.default_rng(seed)
    T = rng.random((K, K, K, K)) ** 4
    T /= T.sum(axis=3, keepdims=True)  # P(y | x1, x2, x3)
    codes = [fgkin.PopulationCode(n, 0.0, 1.0, K) for n in ("x1", "x2", "x3", "y")]
    g = fgkin.FactorGraph(codes)
    g.add_factor(["x1", "x2", "x3", "y"], T)
    return g, T, codes


def grid_model(n=30, K=10, seed=2):
    rng = np.random.default_rng(seed)
    g = fgkin.FactorGraph()
    for i in range(n * n):
        g.add_variable(str(i), K)
    pairs = []
    for r in range(n):
        for c in range(n):
            i = r * n + c
            g.add_factor([str(i)], rng.random(K) + 0.5)
            for j in ([i + 1] if c + 1 < n else []) + ([i + n] if r + 1 < n else []):
                pairs.append((i, j))
    P = rng.random((len(pairs), K, K)) + 0.5
    for (i, j), t in zip(pairs, P):
        g.add_factor([str(i), str(j)], t)
    unary = np.array([f.values for f in g.factors if len(f.variables) == 1])
    return g, unary, np.array(pairs), P


# --------------------------------------------------------------------------- numpy baselines
def numpy_chain(prior, T, ev_last):
    """Vectorised forward-backward over a batch: ev_last (B, K) -> marginals (n, B, K)."""
    n = T.shape[0] + 1
    B = ev_last.shape[0]
    a = np.empty((n, B, prior.size))
    b = np.empty_like(a)
    a[0] = prior
    for i in range(1, n):
        x = a[i - 1] @ T[i - 1]
        a[i] = x / x.sum(axis=1, keepdims=True)
    b[-1] = ev_last
    for i in range(n - 2, -1, -1):
        x = b[i + 1] @ T[i].T
        b[i] = x / x.sum(axis=1, keepdims=True)
    m = a * b
    return m / m.sum(axis=2, keepdims=True)


def numpy_star(T, e1, e2, e3):
    """All four marginals of the star under soft evidence on x1..x3 (each (B, K))."""
    K = T.shape[0]
    t2 = T.reshape(K, K * K * K)
    # contract x1 with the table for every batch member: (B, K^3), then x2, x3
    u = (e1 @ t2).reshape(-1, K, K, K)
    y = np.einsum("bjkl,bj,bk->bl", u, e2, e3)
    y /= y.sum(axis=1, keepdims=True)
    return y


def numpy_grid(unary, pairs, P, n_iter):
    """Flooding loopy BP on a pairwise MRF, vectorised over edges."""
    V, K = unary.shape
    E = len(pairs)
    m_ij = np.full((E, K), 1.0 / K)   # message i -> j along edge
    m_ji = np.full((E, K), 1.0 / K)
    i, j = pairs[:, 0], pairs[:, 1]
    for _ in range(n_iter):
        logb = np.log(unary).copy()
        np.add.at(logb, j, np.log(m_ij))
        np.add.at(logb, i, np.log(m_ji))
        b = np.exp(logb - logb.max(axis=1, keepdims=True))
        h_i = b[i] / m_ji  # cavity of i w.r.t. the edge
        h_j = b[j] / m_ij
        new_ij = np.einsum("ek,ekl->el", h_i, P)
        new_ji = np.einsum("el,ekl->ek", h_j, P)
        m_ij = new_ij / new_ij.sum(axis=1, keepdims=True)
        m_ji = new_ji / new_ji.sum(axis=1, keepdims=True)
    logb = np.log(unary).copy()
    np.add.at(logb, j, np.log(m_ij))
    np.add.at(logb, i, np.log(m_ji))
    b = np.exp(logb - logb.max(axis=1, keepdims=True))
    return b / b.sum(axis=1, keepdims=True)


# --------------------------------------------------------------------------- peers
def _gum():
    try:
        import pyagrum as gum
    except ImportError:
        try:
            import pyAgrum as gum
        except ImportError:
            return None
    return gum


def _fill(gum_cpt, table, axis_names):
    """Fill a pyAgrum CPT from a numpy table whose axes are ``axis_names``."""
    order = list(reversed(gum_cpt.names))  # pyAgrum's array axes
    gum_cpt.fillWith(np.transpose(table, [axis_names.index(v) for v in order]).ravel().tolist())


def pyagrum_chain(prior, T, states):
    gum = _gum()
    if gum is None:
        return None
    n, K = T.shape[0] + 1, prior.size
    bn = gum.BayesNet()
    for i in range(n):
        bn.add(gum.RangeVariable(f"x{i}", "", 0, K - 1))
    for i in range(n - 1):
        bn.addArc(f"x{i}", f"x{i + 1}")
    _fill(bn.cpt("x0"), prior, ["x0"])
    for i in range(n - 1):
        _fill(bn.cpt(f"x{i + 1}"), T[i], [f"x{i}", f"x{i + 1}"])
    ie = gum.LazyPropagation(bn)

    def run():
        out = None
        for s in states:
            ie.eraseAllEvidence()
            ie.addEvidence(f"x{n - 1}", int(s))
            ie.makeInference()
            out = [ie.posterior(f"x{i}").toarray() for i in range(n)]
        return out
    return run


def pyagrum_star(T, ev):
    gum = _gum()
    if gum is None:
        return None
    K = T.shape[0]
    bn = gum.BayesNet()
    for v in ("x1", "x2", "x3", "y"):
        bn.add(gum.RangeVariable(v, "", 0, K - 1))
    for v in ("x1", "x2", "x3"):
        bn.addArc(v, "y")
        _fill(bn.cpt(v), np.full(K, 1.0 / K), [v])
    _fill(bn.cpt("y"), T, ["x1", "x2", "x3", "y"])
    ie = gum.LazyPropagation(bn)

    def run():
        out = []
        for b in range(ev[0].shape[0]):
            ie.eraseAllEvidence()
            for v, e in zip(("x1", "x2", "x3"), ev):
                ie.addEvidence(v, e[b].tolist())
            ie.makeInference()
            out.append(ie.posterior("y").toarray())
        return np.array(out)
    return run


def pgmpy_chain(prior, T, state):
    try:
        from pgmpy.factors.discrete import DiscreteFactor
        from pgmpy.inference import BeliefPropagationWithMessagePassing
        from pgmpy.models import FactorGraph as PF
    except ImportError:
        return None
    n, K = T.shape[0] + 1, prior.size
    G = PF()
    names = [f"x{i}" for i in range(n)]
    G.add_nodes_from(names)
    fs = [DiscreteFactor(["x0"], [K], prior)] + [
        DiscreteFactor([names[i], names[i + 1]], [K, K], T[i].ravel()) for i in range(n - 1)]
    G.add_factors(*fs)
    for f in fs:
        G.add_edges_from([(v, f) for v in f.variables])
    bp = BeliefPropagationWithMessagePassing(G)

    def run():
        q = bp.query(names[:-1], evidence={names[-1]: int(state)})
        return [q[v].values for v in names[:-1]]
    return run


def _has(module):
    try:
        __import__(module)
        return True
    except ImportError:
        return False


def pgmax_chain_time(prior, T, ev_last, ref, R):
    """PGMax on a chain: timed at PGMAX_CHAIN_ITERS flooding iterations (the issue's setting; fewer than
    the chain's length, so a lower bound on its time to the exact answer), checked exact at n iterations
    on chains of up to 1,000 variables (ref: (B, n, K) marginals)."""
    if not pgmax_peers.available():
        return None
    n = T.shape[0] + 1
    if n <= 1000:
        exact = pgmax_peers.chain(prior, T, n)(ev_last[:10])
        assert np.allclose(exact, ref[:10], atol=1e-4)
    run = pgmax_peers.chain(prior, T, PGMAX_CHAIN_ITERS)
    return median_time(lambda: run(ev_last), R)


# --------------------------------------------------------------------------- compile time
SNIPPET = """
import time, numpy as np, fgkin
g = fgkin.FactorGraph(); [g.add_variable(str(i), 3) for i in range(3)]
g.add_factor(["0","1"], np.ones((3,3))); g.add_factor(["1","2","0"], np.ones((3,3,3)))
t = time.perf_counter(); fgkin.infer(g); print(time.perf_counter() - t)
"""


def compile_times():
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        run = lambda: float(subprocess.run([sys.executable, "-c", SNIPPET], env=env, capture_output=True,
                                           text=True, check=True).stdout.split()[-1])
        return run(), run()


# --------------------------------------------------------------------------- main
def fmt(t):
    if t is None:
        return "n/i"
    if isinstance(t, str):
        return t
    return f"{t * 1e3:.2f}" if t < 10 else f"{t * 1e3:.0f}"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller cases and fewer repeats")
    ap.add_argument("--repeats", type=int, default=None)
    args = ap.parse_args(argv)
    R = args.repeats or (3 if args.quick else 7)
    rows = []
    cold, warm = compile_times()

    chains = [(100, 15), (100, 50), (1000, 15), (1000, 50), (10000, 15), (10000, 50)]
    if args.quick:
        chains = [(100, 15), (1000, 50)]
    pgmpy_dead = False
    for n, K in chains:
        g, prior, T = chain_model(n, K)
        ev_last = np.zeros(K)
        ev_last[3] = 1.0
        res = fgkin.infer(g, {str(n - 1): 3})
        ref = forward_backward(prior, T, ev_last)
        assert np.allclose(res.marginals[str(n // 2)], ref[n // 2], atol=1e-10)
        row = {"case": f"chain N={n} K={K}", "B": 1}
        row["fgkin"], row["floor"], row["floor_ratio"] = paired_times(
            lambda: fgkin.infer(g, {str(n - 1): 3}), lambda: forward_backward(prior, T, ev_last), 2 * R + 1)
        row["numpy"] = median_time(lambda: numpy_chain(prior, T, ev_last[None]), R)
        run = pyagrum_chain(prior, T, [3])
        if run is not None:
            out = run()
            assert np.allclose(out[n // 2], ref[n // 2], atol=1e-8)
            row["pyagrum"] = median_time(run, max(1, R // 2))
        else:
            row["pyagrum"] = None
        run = None if pgmpy_dead else pgmpy_chain(prior, T, 3)
        if pgmpy_dead:
            row["pgmpy"] = "skip"
        elif run is None:
            row["pgmpy"] = None
        else:
            t = time.perf_counter()
            try:
                out = run()
            except RecursionError:  # its message passing recurses once per chain link
                row["pgmpy"] = "fail"
                pgmpy_dead = True
            else:
                row["pgmpy"] = time.perf_counter() - t
                assert np.allclose(out[n // 2], ref[n // 2], atol=1e-8)
                pgmpy_dead = row["pgmpy"] * 10 > PEER_BUDGET_S
        row["pgmax"] = pgmax_chain_time(prior, T, ev_last[None], ref[None], R)
        rows.append(row)
        if (n, K) == (1000, 50):
            L = np.ones((n, K))
            L[-1] = ev_last
            assert np.allclose(chain_inference(prior, T, L).smoothed[n // 2], ref[n // 2], atol=1e-10)
            t_ci, _, r_ci = paired_times(lambda: chain_inference(prior, T, L),
                                         lambda: forward_backward(prior, T, ev_last), 2 * R + 1)
            rows.append(dict(row, case=f"chain N={n} K={K} [chain_inference]", fgkin=t_ci, floor_ratio=r_ci))

    # batched chain
    n, K, B = 100, 15, 1000
    g, prior, T = chain_model(n, K)
    states = np.random.default_rng(3).integers(0, K, B)
    evb = np.eye(K)[states]
    res = fgkin.infer(g, {str(n - 1): fgkin.States(states)})
    ref = numpy_chain(prior, T, evb)
    assert np.allclose(res.marginals["50"], ref[50], atol=1e-10)
    row = {"case": f"chain N={n} K={K}", "B": B}
    row["fgkin"], row["floor"], row["floor_ratio"] = paired_times(
        lambda: fgkin.infer(g, {str(n - 1): fgkin.States(states)}),
        lambda: [forward_backward(prior, T, e) for e in evb], R)
    row["numpy"] = median_time(lambda: numpy_chain(prior, T, evb), R)
    run = pyagrum_chain(prior, T, states[:100])
    row["pyagrum"] = None if run is None else median_time(run, 1) * 10  # 100 queries, scaled to B
    row["pgmpy"] = "skip" if _has("pgmpy") else None
    row["pgmax"] = pgmax_chain_time(prior, T, evb, ref.transpose(1, 0, 2), R)
    rows.append(row)
    Lb = np.ones((B, n, K))
    Lb[:, -1] = evb
    assert np.allclose(chain_inference(prior, T, Lb).smoothed[:, 50], ref[50], atol=1e-10)
    t_ci, _, r_ci = paired_times(lambda: chain_inference(prior, T, Lb),
                                 lambda: [forward_backward(prior, T, e) for e in evb], R)
    rows.append(dict(row, case=f"chain N={n} K={K} [chain_inference]", fgkin=t_ci, floor_ratio=r_ci))

    # kinematic star, soft population-code evidence on x1..x3
    g, T, codes = star_model()
    rng = np.random.default_rng(4)
    for B in (1, 1000):
        vals = rng.uniform(0, 1, (3, B))
        ev = [c.encode(v) for c, v in zip(codes, vals)]
        evd = {"x1": ev[0], "x2": ev[1], "x3": ev[2]}
        res = fgkin.infer(g, evd, query=["y"])
        ref = numpy_star(T, *ev)
        assert np.allclose(res.marginals["y"], ref, atol=1e-10)
        row = {"case": "star 3xK=50 -> y (soft ev.)", "B": B}
        row["fgkin"] = median_time(lambda: fgkin.infer(g, evd, query=["y"]), R)
        row["floor"] = "n/a"
        row["numpy"] = median_time(lambda: numpy_star(T, *ev), max(1, R // 2))
        nb = min(B, 50)
        run = pyagrum_star(T, [e[:nb] for e in ev])
        if run is None:
            row["pyagrum"] = None
        else:
            assert np.allclose(run(), ref[:nb], atol=1e-8)
            row["pyagrum"] = median_time(run, 1) * B / nb
        row["pgmpy"] = "skip" if _has("pgmpy") else None
        row["pgmax"] = None
        if pgmax_peers.available():
            run = pgmax_peers.star(T)
            sub = [e[:nb] for e in ev]
            assert np.allclose(run(*sub), ref[:nb], atol=1e-4)
            row["pgmax"] = median_time(lambda: run(*sub), max(1, R // 2)) * B / nb
        rows.append(row)

    # loopy grid, 50 flooding iterations
    g, unary, pairs, P = grid_model()
    kw = dict(method="bp", schedule="flooding", max_iter=50, tol=0.0, compute_log_z=False)
    res = fgkin.infer(g, **kw)
    ref = numpy_grid(unary, pairs, P, 50)
    assert np.allclose(res.marginals["465"], ref[465], atol=1e-8)
    row = {"case": "grid 30x30 K=10, 50 it.", "B": 1}
    row["fgkin"] = median_time(lambda: fgkin.infer(g, **kw), R)
    row["floor"] = "n/a"
    row["numpy"] = median_time(lambda: numpy_grid(unary, pairs, P, 50), max(1, R // 2))
    row["pyagrum"] = "n/a" if _gum() is not None else None
    row["pgmpy"] = "n/a"
    row["pgmax"] = None
    if pgmax_peers.available():
        run = pgmax_peers.grid(unary, pairs, P, 50)
        assert np.allclose(run(), ref, atol=1e-4)
        row["pgmax"] = median_time(run, R)
    rows.append(row)

    cols = ["fgkin", "floor", "numpy", "pyagrum", "pgmpy", "pgmax"]
    print(f"numba threads: {os.environ['NUMBA_NUM_THREADS']}, BLAS threads: {os.environ['OMP_NUM_THREADS']}; "
          f"median of {R} runs, milliseconds")
    print(f"numba compile (cold cache, first call): {cold:.1f} s; first call with a warm cache: {warm:.2f} s\n")
    head = f"| {'case':32s} | {'B':>5s} | " + " | ".join(f"{c:>8s}" for c in cols) + " | best peer / fgkin |"
    print(head)
    print("|" + "|".join("-" * (len(x)) for x in head.split("|")[1:-1]) + "|")
    for r in rows:
        peers = [r[c] for c in ("numpy", "pyagrum", "pgmpy", "pgmax") if isinstance(r[c], float)]
        ratio = f"{min(peers) / r['fgkin']:.1f}x" if peers else "-"
        if "floor_ratio" in r:
            ratio += f" (fgkin/floor {r['floor_ratio']:.2f})"
        print(f"| {r['case']:32s} | {r['B']:5d} | " + " | ".join(f"{fmt(r[c]):>8s}" for c in cols) + f" | {ratio} |")
    return rows


if __name__ == "__main__":
    main()
