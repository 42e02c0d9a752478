"""One MTRNN epoch (loss and BPTT gradient of the paper's network over the 9 Dimitri sequences, l = 5) with
the current kernels against the kernels of an earlier git revision, paired in one process.

    python benchmarks/compare_mtrnn_kernels.py REV [--repeat 40] [--threads 1] [--dtypes float64 float32]

``REV``'s ``fgkin_robots/mtrnn/kernels.py`` is loaded as a module of its own (its ``forward`` and
``backward`` must take the current arguments: true back to a6aefa1). Both run on the same batch, as
``MTRNN(n_jobs=threads)`` trains (:class:`fgkin_robots.mtrnn.shards.ShardedBatch`), in alternating order
round after round (each timed epoch after an untimed one of its own); the table gives medians and the
median of the paired ratios, the figure that survives the machine's drifting speed. The loss and gradient
of both are compared first.
"""

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __name__ == "__main__":  # pin BLAS before numpy loads it
    _t = sys.argv[sys.argv.index("--threads") + 1] if "--threads" in sys.argv else "1"
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = _t

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def load_kernels(rev: str, folder: str):
    """The kernels module of git revision ``rev``, written into ``folder`` and imported from there."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:fgkin_robots/mtrnn/kernels.py"],
                         capture_output=True, text=True, check=True).stdout
    path = Path(folder) / "kernels_at_rev.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("kernels_at_rev", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="git revision whose kernels to compare with (e.g. a6aefa1)")
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1, help="shards, one thread each (MTRNN's n_jobs)")
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_mtrnn import setup

    from fgkin_robots.mtrnn import coding, network
    from fgkin_robots.mtrnn.shards import ShardedBatch

    current = network.kernels
    _, lay, theta, tau, closed, logX, nodes = setup()
    with tempfile.TemporaryDirectory() as folder:
        old = load_kernels(args.rev, folder)
        print(f"MTRNN epoch (loss and gradient), the current kernels against {args.rev}'s; "
              f"{args.threads} thread(s); median of {args.repeat} paired rounds")
        print(f"{'float':<8} {args.rev + ' (ms)':>14} {'now (ms)':>10} {'paired speed-up':>16} "
              f"{'loss rel. diff':>15} {'grad rel. diff':>15}")
        for dtype in args.dtypes:
            batch = ShardedBatch(lay, logX, nodes, closed, args.threads, dtype=dtype)
            grad = np.empty_like(theta)

            def epoch(mod, batch=batch, grad=grad):
                network.kernels = mod
                try:
                    return batch.loss_and_grad(theta, tau, coding.SIGMA, grad)[0], grad.copy()
                finally:
                    network.kernels = current

            (v_old, g_old), (v_new, g_new) = epoch(old), epoch(current)
            times = {"old": [], "new": []}
            for r in range(args.repeat):
                for name in ("old", "new") if r % 2 == 0 else ("new", "old"):
                    mod = old if name == "old" else current
                    epoch(mod)
                    t0 = time.perf_counter()
                    epoch(mod)
                    times[name].append(time.perf_counter() - t0)
            t_old, t_new = np.array(times["old"]), np.array(times["new"])
            print(f"{dtype:<8} {1e3 * np.median(t_old):>14.2f} {1e3 * np.median(t_new):>10.2f} "
                  f"{np.median(t_old / t_new):>15.2f}x {abs(v_new - v_old) / abs(v_old):>15.1e} "
                  f"{np.linalg.norm(g_new - g_old) / np.linalg.norm(g_old):>15.1e}")
            batch.close()


if __name__ == "__main__":
    main()
