"""The matrix products of one MTRNN epoch, as the kernels run them and as they ran before: one product
over all rows against blocks of 128 rows, and a transposed weight view against a C-contiguous copy.

Shapes are those of the paper's network on the 9 Dimitri sequences (5,044 network states; 40 fast and
20 slow units, 110 coded inputs and outputs): every product runs over all 5,044 rows, in the layouts of
:mod:`fgkin_robots.mtrnn.kernels`. OpenBLAS (scipy's, which numba calls) takes its small-matrix kernels
for products of up to 100 x 100 x 100 multiply-adds without a transposed operand (and a few transposed
ones), and otherwise packs both operands into buffers first (and zeroes the output), which on these thin
shapes costs about as much as the arithmetic.

    python benchmarks/bench_mtrnn_products.py [--repeat 25] [--dtypes float64 float32]

One thread (BLAS pinned before numpy loads it); medians of paired rounds; each function is compiled
before timing.
"""

import argparse
import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import time  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from fgkin_robots.mtrnn.kernels import _ROWS, _mm, _mm_tn  # noqa: E402

N_NODES, NF, NS, N_IO = 5044, 40, 20, 110


@njit(cache=True)
def _whole(a, b, out):
    np.dot(a, b, out)


@njit(cache=True)
def _whole_tn(a, b, out):
    np.dot(a.T, b, out)


def cases(dtype, rng):
    """(name, previous, current) per product: callables running it over all rows."""
    n, N = N_NODES, NF + NS

    def m(*shape):
        return rng.normal(size=shape).astype(dtype)

    XIN, CF, CP, dZ, A, AF = m(n, N_IO), m(n, NF + 1), m(n, N), m(n, N_IO), m(n, N), m(n, NF)
    Win, WS, W, WinC = m(NF, N_IO), m(N_IO, NF + 1), m(N, N), m(NF, 88)
    Wout = np.ascontiguousarray(WS[:, :NF])
    DX, LOGY, RD, DCF, DCP, DXC = m(n, NF), m(n, N_IO), m(n, N), m(n, NF), m(n, N), m(n, 88)
    gWin, gWout, gW = m(NF, N_IO), m(N_IO, NF + 1), m(N, N)
    WinT, WST, WT = (np.ascontiguousarray(x.T) for x in (Win, WS, W))
    return [
        ("forward  input   XIN @ Win.T", lambda: _whole(XIN, Win.T, DX), lambda: _mm(XIN, WinT, DX)),
        ("forward  output  CF @ WS.T", lambda: _whole(CF, WS.T, LOGY), lambda: _mm(CF, WST, LOGY)),
        ("forward  drive   CP @ W.T", lambda: _whole(CP, W.T, RD), lambda: _mm(CP, WT, RD)),
        ("backward output  dZ @ Wout", lambda: _whole(dZ, Wout, DCF), lambda: _mm(dZ, Wout, DCF)),
        ("backward drive   A @ W", lambda: _whole(A, W, DCP), lambda: _mm(A, W, DCP)),
        ("backward input   AF @ WinC", lambda: _whole(AF, WinC, DXC), lambda: _mm(AF, WinC, DXC)),
        ("gradient Win     AF.T @ XIN", lambda: _whole_tn(AF, XIN, gWin),
         lambda: _mm_tn(AF, XIN, gWin, np.empty_like(gWin), False)),
        ("gradient Wout    dZ.T @ CF", lambda: _whole_tn(dZ, CF, gWout),
         lambda: _mm_tn(dZ, CF, gWout, np.empty_like(gWout), False)),
        ("gradient W       A.T @ CP", lambda: _whole_tn(A, CP, gW),
         lambda: _mm_tn(A, CP, gW, np.empty_like(gW), False)),
    ]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=25)
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    args = ap.parse_args(argv)
    print(f"products over {N_NODES} rows; previous: one product over all rows, transposed weights as views; "
          f"current: blocks of {_ROWS} rows, C-contiguous weights; one thread, median of {args.repeat} paired rounds")
    for dtype in args.dtypes:
        rows = cases(np.dtype(dtype), np.random.default_rng(0))
        for _, old, new in rows:  # compile (or load numba's cache)
            old(), new()
        print(f"\n{dtype}:\n{'product':<30} {'previous (ms)':>14} {'current (ms)':>13} {'speed-up':>9}")
        tot_old = tot_new = 0.0
        for name, old, new in rows:
            t_old, t_new, ratio = [], [], []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                old()
                t1 = time.perf_counter()
                new()
                t2 = time.perf_counter()
                t_old.append(t1 - t0)
                t_new.append(t2 - t1)
                ratio.append((t1 - t0) / (t2 - t1))
            mo, mn = 1e3 * np.median(t_old), 1e3 * np.median(t_new)
            tot_old, tot_new = tot_old + mo, tot_new + mn
            print(f"{name:<30} {mo:>14.3f} {mn:>13.3f} {np.median(ratio):>8.2f}x")
        print(f"{'all nine':<30} {tot_old:>14.3f} {tot_new:>13.3f} {tot_old / tot_new:>8.2f}x")


if __name__ == "__main__":
    main()
