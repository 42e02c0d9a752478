"""Learning speed: soft-count MLE against the obvious numpy version, and EM on ALARM
against pgmpy's EM, side by side in one run.

Run:  python benchmarks/bench_learning.py [--samples N] [--em-samples N] [--em-iter N]

Threads: BLAS 1 (OMP/OPENBLAS/MKL_NUM_THREADS=1), numba = cores. The numpy
outer-product version is timed on a subset and scaled linearly (it is linear
in the samples). EM needs ``../shared/data/libdai/alarm.fg`` (the reference
network), or ``--alarm PATH``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", str(os.cpu_count()))

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import fgkin  # noqa: E402

warnings.filterwarnings("ignore")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def bench_counts(n, subset=200):
    rng = np.random.default_rng(0)
    codes = [fgkin.PopulationCode(v, 0, 1, 50) for v in "abcd"]
    df = pd.DataFrame({v: rng.uniform(0, 1, n) for v in "abcd"})
    fgkin.count_table(codes, df.iloc[:100])  # compile / load the cached kernel
    ts = []
    for _ in range(3):
        t = time.perf_counter()
        c = fgkin.count_table(codes, df)
        ts.append(time.perf_counter() - t)
    A = [cd.encode(df[cd.name].to_numpy()[:subset]) for cd in codes]
    t = time.perf_counter()
    ref = np.zeros((50,) * 4)
    for s in range(subset):
        ref += np.einsum("i,j,k,l->ijkl", A[0][s], A[1][s], A[2][s], A[3][s])
    t_np = (time.perf_counter() - t) * n / subset
    sub = fgkin.count_table(codes, df.iloc[:subset])
    assert np.allclose(sub, ref, atol=1e-12) and abs(c.sum() - n) < 1e-6 * n
    return float(np.median(ts)), t_np


def alarm_setup(path, n, hidden, seed=0, latent=()):
    from tests.test_learning import cpt_children, forward_sample

    true = fgkin.read_fg(path)
    kids = cpt_children(true)
    rng = np.random.default_rng(seed)
    names = list(true.variables)
    df = pd.DataFrame(forward_sample(true, kids, n, rng), columns=names).astype(float)
    df = df.mask(rng.random(df.shape) < hidden)
    for v in latent:
        df[v] = np.nan
    return true, kids, df


def fgkin_em(true, kids, df, n_iter):
    start = true.copy()
    groups = []
    for i, (f, child) in enumerate(zip(true.factors, kids)):
        start.set_factor_values(i, np.ones_like(f.values))
        groups.append(fgkin.SharedGroup([(i, [child] + [v for v in f.variables if v != child])], 1, 0.0))
    t = time.perf_counter()
    em = fgkin.EM(start, groups, max_iter=n_iter, tol=0.0, progress=False).fit(df)
    return time.perf_counter() - t, em.graph_


def pgmpy_em(true, kids, df, n_iter, latent=()):
    try:
        from pgmpy.estimators import ExpectationMaximization
        from pgmpy.factors.discrete import TabularCPD
        from pgmpy.models import DiscreteBayesianNetwork
    except ImportError:
        return None, None
    edges = [(p, k) for f, k in zip(true.factors, kids) for p in f.variables if p != k]
    bn = DiscreteBayesianNetwork(edges)
    bn.add_nodes_from(true.variables)
    states = {v: list(range(true.variables[v].cardinality)) for v in true.variables}
    init = {}
    for f, k in zip(true.factors, kids):
        parents = [v for v in f.variables if v != k]
        card = true.variables[k].cardinality
        vals = np.full((card, int(np.prod([true.variables[p].cardinality for p in parents]))), 1.0 / card)
        init[k] = TabularCPD(k, card, vals, evidence=parents or None,
                             evidence_card=[true.variables[p].cardinality for p in parents] or None,
                             state_names={v: states[v] for v in [k] + parents})
    data = df.drop(columns=list(latent))  # pgmpy: latent variables are absent columns
    if not data.isna().any().any():
        data = data.astype(int)
    bn.latents = set(latent)
    t = time.perf_counter()
    try:
        cpds = ExpectationMaximization(bn, data, state_names=states).get_parameters(
            latent_card={v: true.variables[v].cardinality for v in latent}, max_iter=n_iter, init_cpds=init,
            show_progress=False, atol=0.0)
    except Exception as exc:  # noqa: BLE001 - report the peer's failure in the table
        return f"failed: {type(exc).__name__}", None
    elapsed = time.perf_counter() - t
    g = true.copy()
    by_child = {c.variable: c for c in cpds}
    for i, (f, k) in enumerate(zip(true.factors, kids)):
        cpd = by_child[k]
        order = [cpd.variable] + list(cpd.get_evidence()[::-1])
        arr = cpd.get_values().reshape([true.variables[v].cardinality for v in order])
        g.set_factor_values(i, np.transpose(arr, [order.index(v) for v in f.variables]))
    return elapsed, g


def score(true, g, df):
    from fgkin.em import data_log_likelihood

    ll = data_log_likelihood(g, df)
    err = np.mean([np.abs(a.values - b.values).mean() for a, b in zip(g.factors, true.factors)])
    return ll, err


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--em-samples", type=int, default=1000)
    ap.add_argument("--em-iter", type=int, default=10)
    ap.add_argument("--alarm", default=str(HERE.parent.parent / "shared" / "data" / "libdai" / "alarm.fg"))
    args = ap.parse_args(argv)
    t_fg, t_np = bench_counts(args.samples)
    print(f"numba threads {os.environ['NUMBA_NUM_THREADS']}, BLAS threads {os.environ['OMP_NUM_THREADS']}\n")
    print("| task | fgkin s | peer s | peer / fgkin |")
    print("|---|---|---|---|")
    print(f"| soft counts, 4-ary K=50 factor (6.25 M cells), {args.samples:,} samples (median of 3) | "
          f"{t_fg:.2f} | numpy outer products {t_np:.0f} (scaled from 200) | {t_np / t_fg:.0f}x |")
    if not Path(args.alarm).exists():
        print(f"\n(EM skipped: {args.alarm} not found)")
        return 0
    notes = []
    for label, hidden, latent in (("30% of values hidden at random", 0.3, ()),
                                  ("variables 15 and 30 latent", 0.0, ("15", "30"))):
        true, kids, df = alarm_setup(args.alarm, args.em_samples, hidden, latent=latent)
        t1, g1 = fgkin_em(true, kids, df, args.em_iter)
        ll1, e1 = score(true, g1, df)
        t2, g2 = pgmpy_em(true, kids, df, args.em_iter, latent)
        case = f"EM on ALARM, {args.em_samples} samples, {label}, {args.em_iter} iterations"
        if t2 is None:
            peer, ratio = "pgmpy not installed", "-"
        elif isinstance(t2, str):
            peer, ratio = f"pgmpy {t2}", "-"
        else:
            ll2, e2 = score(true, g2, df)
            peer, ratio = f"pgmpy {t2:.1f}", f"{t2 / t1:.0f}x"
            notes.append(f"{label}: log-likelihood after EM fgkin {ll1:.2f}, pgmpy {ll2:.2f}; "
                         f"mean |CPT - true| fgkin {e1:.4f}, pgmpy {e2:.4f}")
        print(f"| {case} | {t1:.2f} | {peer} | {ratio} |")
    for n in notes:
        print("\n" + n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
