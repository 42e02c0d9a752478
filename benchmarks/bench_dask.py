"""Dask overheads for fgkin: per-task cost, first-use cost per worker, batched-inference throughput
with 1 and 2 worker processes next to the same call in one process.

    python benchmarks/bench_dask.py [--rows 400000] [--repeat 3]

Every worker is a LocalCluster process with one thread, numba on one thread (as this process);
figures are medians over ``--repeat`` runs, seconds of wall-clock time.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")   # one core per process (workers inherit it): scaling by processes

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


def model(seed=14, K=25):
    """A small IK-like graph: two population-coded inputs, one discrete hub, a population-coded output."""
    import fgkin

    rng = np.random.default_rng(seed)
    xs = [fgkin.PopulationCode(n, 0.0, 1.0, K) for n in ("x", "y", "q")]
    g = fgkin.FactorGraph(xs)
    g.add_variable("h", 8)
    for n in ("x", "y", "q"):
        g.add_factor([n, "h"], rng.uniform(0.05, 1, (K, 8)))
    return g


def queries(n, seed=1):
    rng = np.random.default_rng(seed)
    return pd.DataFrame({"x": rng.uniform(0, 1, n), "y": rng.uniform(0, 1, n)})


def _noop(i):
    return i


def _first_use(seed):
    """In a fresh worker process: import, first inference (numba kernels loaded from the on-disk cache), second."""
    t0 = time.perf_counter()
    import fgkin

    g = model(seed)
    t1 = time.perf_counter()
    q = queries(1000)
    fgkin.infer(g, q, query="q")
    t2 = time.perf_counter()
    fgkin.infer(g, q, query="q")
    t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2


def _robot_first_use():
    """In a fresh worker process: import fgkin_robots and fit + predict a small OmnibotIK (first, then again)."""
    t0 = time.perf_counter()
    from fgkin_robots.kinematics import Omnibot
    from fgkin_robots.models import OmnibotIK

    omni = Omnibot()
    tr = omni.babble(5000, seed=0)
    t1 = time.perf_counter()
    OmnibotIK(n_states=15).fit(tr).predict(tr[list(omni.body)].to_numpy()[:500])
    t2 = time.perf_counter()
    OmnibotIK(n_states=15).fit(tr).predict(tr[list(omni.body)].to_numpy()[:500])
    t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2


def main(argv=None):
    import distributed

    import fgkin
    from fgkin.distributed import infer_dask
    from fgkin_robots.cluster import run_cells

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=400_000)
    ap.add_argument("--block-rows", type=int, default=50_000)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    g = model()
    q = queries(args.rows)
    fgkin.infer(g, q.iloc[:100], query="q")   # compile / load outside the timings
    local = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        ref = fgkin.infer(g, q, query="q")
        local.append(time.perf_counter() - t)
    rows = [("client process (no Dask)", np.median(local), "-", "-", "-")]
    print(f"numba threads in this process: {__import__('numba').get_num_threads()}, cores: {os.cpu_count()}")
    for n in (1, 2):
        with distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                      dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
            workers = list(client.scheduler_info()["workers"])
            first = [client.submit(_first_use, 0, workers=[w], pure=False).result() for w in workers]
            robot = [client.submit(_robot_first_use, workers=[w], pure=False).result() for w in workers]
            per_task = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                client.gather(client.map(_noop, range(args.tasks), pure=False))
                per_task.append((time.perf_counter() - t) / args.tasks)
            cells = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                run_cells(range(args.tasks), _noop, client)
                cells.append((time.perf_counter() - t) / args.tasks)
            infer_dask(g, q.iloc[:10_000], client, block_rows=5_000, query="q")   # graph and kernels warm
            times = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                res = infer_dask(g, q, client, block_rows=args.block_rows, query="q")
                times.append(time.perf_counter() - t)
            assert np.array_equal(res.marginals["q"], ref.marginals["q"])
            rows.append((f"{n} worker process{'es' if n > 1 else ''}", np.median(times),
                         f"{np.median(per_task) * 1e3:.2f} / {np.median(cells) * 1e3:.2f}",
                         " ".join(f"{a:.2f}+{b:.2f}" for a, b, _ in first),
                         " ".join(f"{a:.2f}+{b:.2f}" for a, b, _ in robot)))
            show = lambda fs: [tuple(round(x, 3) for x in f) for f in fs]
            print(f"{n} workers: first use per worker (import s, first call s, second call s): fgkin {show(first)}, "
                  f"OmnibotIK fit {show(robot)}")
    print(f"\nbatched inference of {args.rows:,} rows (3 population codes K=25, hub of 8 states, query q), "
          f"blocks of {args.block_rows:,}; median of {args.repeat}")
    w = max(len(r[0]) for r in rows)
    print(f"{'where':<{w}}  {'s':>7}  {'rows/s':>10}  {'per task ms (map / run_cells)':>30}  "
          f"{'first use: import+1st infer s':>30}  {'OmnibotIK: import+1st fit s':>28}")
    for name, s, pt, fu, ro in rows:
        print(f"{name:<{w}}  {s:7.3f}  {args.rows / s:10,.0f}  {pt:>30}  {fu:>30}  {ro:>28}")


if __name__ == "__main__":
    main()
