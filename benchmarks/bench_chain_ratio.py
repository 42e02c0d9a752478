"""fgkin.infer against the hand-written forward-backward floor on single chains.

Run:  OMP_NUM_THREADS=1 python benchmarks/bench_chain_ratio.py [--repeats R] [--cases 1000x15 1000x50]

The chain rows of bench_bp.py alone (same models, same pairing: fgkin and the
floor alternate, the ratio is the median of the per-pair ratios), for
measuring the per-message overhead of ``infer`` before and after a change.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bp import chain_model, paired_times  # noqa: E402
from floor_kernels import forward_backward  # noqa: E402

import fgkin  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--cases", nargs="*", default=["1000x15", "1000x50"], help="NxK chain sizes")
    args = ap.parse_args(argv)
    print("| case | fgkin ms | floor ms | fgkin/floor |\n|---|---|---|---|")
    for case in args.cases:
        n, K = (int(s) for s in case.split("x"))
        g, prior, T = chain_model(n, K)
        ev_last = np.zeros(K)
        ev_last[3] = 1.0
        ev = {str(n - 1): 3}
        res = fgkin.infer(g, ev)
        ref = forward_backward(prior, T, ev_last)
        assert np.allclose(res.marginals[str(n // 2)], ref[n // 2], atol=1e-10)
        ta, tb, r = paired_times(lambda: fgkin.infer(g, ev), lambda: forward_backward(prior, T, ev_last),
                                 args.repeats)
        print(f"| chain N={n} K={K} | {1e3 * ta:.3f} | {1e3 * tb:.3f} | {r:.2f} |")


if __name__ == "__main__":
    main()
