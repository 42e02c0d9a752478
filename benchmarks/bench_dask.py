"""Dask overheads for fgkin: per-task cost, first-use cost per worker, batched-inference throughput
with 1 and 2 worker processes next to the same call in one process.

    python benchmarks/bench_dask.py [--rows 400000] [--repeat 5] [--results bench_out/results.csv]

Every worker is a LocalCluster process with one thread, numba on one thread (as this process);
figures are medians over ``--repeat`` alternating runs (the order reversed every other round, as the
machine may be shared), seconds of wall-clock time. With ``--results`` (a full ``fgkin-bench`` run's
results.csv) it also projects that sweep's wall time on 1, 2, 8 and 64 workers from the cells' durations.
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


def project(results_csv, overhead_s, first_use_s, workers=(1, 2, 8, 64)):
    """Wall time of a sweep from its cells' measured durations (fit_s + predict_s of each cell in a
    ``results.csv``): longest-first greedy schedule on W workers, plus the per-task overhead of each cell
    and one first use per worker. A paper estimate: data generation, transfers and the client's writes
    are not modelled."""
    df = pd.read_csv(results_csv)
    df = df[df.model != "closed-form"]
    cells = df.groupby(["robot", "model", "n_states", "noise"], sort=False).agg(
        fit=("fit_s", "first"), pred=("predict_s", "first"))
    t = np.sort((cells.fit + cells.pred).to_numpy())[::-1] + overhead_s
    out = []
    for w in workers:
        load = np.zeros(w)
        for x in t:   # longest first, each to the least loaded worker
            load[np.argmin(load)] += x
        out.append((w, load.max() + first_use_s))
    return len(t), float(t.sum()), float(t.max()), out


def main(argv=None):
    import distributed

    import fgkin
    from fgkin.distributed import infer_dask
    from fgkin_robots.cluster import run_cells

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=400_000)
    ap.add_argument("--block-rows", type=int, default=50_000)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--results", default=None, metavar="CSV",
                    help="a full fgkin-bench results.csv: project the sweep's wall time on 1..64 workers")
    args = ap.parse_args(argv)

    g = model()
    q = queries(args.rows)
    fgkin.infer(g, q.iloc[:100], query="q")   # compile / load outside the timings
    ref = fgkin.infer(g, q, query="q")
    print(f"numba threads in this process: {__import__('numba').get_num_threads()}, cores: {os.cpu_count()}, "
          f"load average before: {os.getloadavg()[0]:.1f}")
    clusters, clients, first, robot = {}, {}, {}, {}
    try:
        for n in (1, 2):
            clusters[n] = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   dashboard_address=":0")
            clients[n] = c = distributed.Client(clusters[n], set_as_default=False)
            workers = list(c.scheduler_info()["workers"])
            first[n] = [c.submit(_first_use, 0, workers=[w], pure=False).result() for w in workers]
            robot[n] = [c.submit(_robot_first_use, workers=[w], pure=False).result() for w in workers]
            infer_dask(g, q.iloc[:10_000], c, block_rows=5_000, query="q")   # graph and kernels warm
        times = {k: [] for k in ("local", 1, 2)}
        per_task = {1: [], 2: []}
        cells = {1: [], 2: []}
        for r in range(args.repeat):   # alternating, the order reversed every other round (shared machine)
            order = ("local", 1, 2) if r % 2 == 0 else (2, 1, "local")
            for k in order:
                t = time.perf_counter()
                if k == "local":
                    fgkin.infer(g, q, query="q")
                else:
                    res = infer_dask(g, q, clients[k], block_rows=args.block_rows, query="q")
                times[k].append(time.perf_counter() - t)
                if k != "local":
                    assert np.array_equal(res.marginals["q"], ref.marginals["q"])
                    t = time.perf_counter()
                    clients[k].gather(clients[k].map(_noop, range(args.tasks), pure=False))
                    per_task[k].append((time.perf_counter() - t) / args.tasks)
                    t = time.perf_counter()
                    run_cells(range(args.tasks), _noop, clients[k])
                    cells[k].append((time.perf_counter() - t) / args.tasks)
    finally:
        for n in clients:
            clients[n].close()
            clusters[n].close()
    load_after = os.getloadavg()[0]
    show = lambda fs: [tuple(round(x, 3) for x in f) for f in fs]
    for n in (1, 2):
        print(f"{n} workers: first use per worker (import s, first call s, second call s): fgkin {show(first[n])}, "
              f"OmnibotIK fit {show(robot[n])}")
    print(f"\nbatched inference of {args.rows:,} rows (3 population codes K=25, hub of 8 states, query q), "
          f"blocks of {args.block_rows:,}; median of {args.repeat} alternating runs "
          f"(all: {', '.join(f'{k}: ' + ' '.join(f'{x:.2f}' for x in v) for k, v in times.items())}); "
          f"load average after: {load_after:.1f}")
    rows = [("client process (no Dask)", np.median(times["local"]), "-", "-", "-")]
    for n in (1, 2):
        rows.append((f"{n} worker process{'es' if n > 1 else ''}", np.median(times[n]),
                     f"{np.median(per_task[n]) * 1e3:.2f} / {np.median(cells[n]) * 1e3:.2f}",
                     " ".join(f"{a:.2f}+{b:.2f}" for a, b, _ in first[n]),
                     " ".join(f"{a:.2f}+{b:.2f}" for a, b, _ in robot[n])))
    w = max(len(r[0]) for r in rows)
    print(f"{'where':<{w}}  {'s':>7}  {'rows/s':>10}  {'vs 1 worker':>11}  {'per task ms (map / run_cells)':>30}  "
          f"{'first use: import+1st infer s':>30}  {'OmnibotIK: import+1st fit s':>28}")
    for name, s, pt, fu, ro in rows:
        print(f"{name:<{w}}  {s:7.3f}  {args.rows / s:10,.0f}  {np.median(times[1]) / s:11.2f}  {pt:>30}  "
              f"{fu:>30}  {ro:>28}")
    if args.results:
        overhead = float(np.median(cells[2]))
        first_s = float(max(a + b for a, b, _ in robot[2]))
        n, total, longest, proj = project(args.results, overhead, first_s)
        print(f"\nprojection from {args.results}: {n} cells, {total:.1f} s of cell time, longest cell {longest:.1f} s, "
              f"per-task overhead {overhead * 1e3:.1f} ms, first use per worker {first_s:.2f} s "
              f"(longest-first schedule; data generation, transfers and writes not modelled)")
        for w_, s in proj:
            print(f"  {w_:3d} workers: {s:7.1f} s")


if __name__ == "__main__":
    main()
