"""Distances between a reference trajectory and a generated one.

All functions take two trajectories as arrays of shape (T, D) (or (T,) for
one dimension) in the same units, and return floats in those units (NRMSE is
a fraction). NRMSE and RMSE compare the trajectories sample by sample (same
length required); DTW and the discrete Frechet distance align them first and
accept different lengths; the swept error area is the area between the two
curves swept sample by sample (same length).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fgkin import DataError

__all__ = ["nrmse_per_dim", "nrmse", "rmse", "dtw_distance", "frechet_distance", "swept_error_area",
           "trajectory_metrics"]

_JIT = dict(cache=True, nogil=True)


def _pair(reference, generated, same_length=True):
    r = np.asarray(reference, dtype=float)
    g = np.asarray(generated, dtype=float)
    if r.ndim == 1:
        r = r[:, None]
    if g.ndim == 1:
        g = g[:, None]
    if r.ndim != 2 or g.ndim != 2:
        raise DataError(f"trajectories must be (T, D) arrays, got shapes {np.shape(reference)} and "
                        f"{np.shape(generated)}")
    if r.shape[1] != g.shape[1]:
        raise DataError(f"reference has {r.shape[1]} dimensions, generated {g.shape[1]}")
    if same_length and r.shape[0] != g.shape[0]:
        raise DataError(f"reference has {r.shape[0]} samples, generated {g.shape[0]}; resample onto one grid first")
    if r.shape[0] < 1 or g.shape[0] < 1:
        raise DataError("empty trajectory")
    for name, a in (("reference", r), ("generated", g)):
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            raise DataError(f"{name} trajectory row {int(np.flatnonzero(bad)[0])} is NaN or infinite")
    return np.ascontiguousarray(r), np.ascontiguousarray(g)


def nrmse_per_dim(reference, generated) -> np.ndarray:
    """RMSE of each dimension over the range (max - min) of the reference, shape (D,).

    A dimension where the reference is constant is divided by 1 instead of 0.

    Parameters
    ----------
    reference : array_like of shape (T, D)
        The reference trajectory (data units).
    generated : array_like of shape (T, D)
        The trajectory compared with it, sample for sample.

    Returns
    -------
    ndarray of shape (D,)
        Fractions of each dimension's range.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.
    """
    r, g = _pair(reference, generated)
    rng = np.ptp(r, axis=0)
    rng = np.where(rng > 0, rng, 1.0)
    return np.sqrt(np.mean((g - r) ** 2, axis=0)) / rng


def nrmse(reference, generated) -> float:
    """Mean over dimensions of :func:`nrmse_per_dim`.

    Parameters
    ----------
    reference : array_like of shape (T, D)
        The reference trajectory (data units).
    generated : array_like of shape (T, D)
        The trajectory compared with it, sample for sample.

    Returns
    -------
    float
        A fraction of the reference's ranges.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots.sequences.metrics import nrmse
    >>> ref = np.column_stack([np.linspace(0, 10, 11), np.zeros(11)])
    >>> round(nrmse(ref, ref + [1.0, 0.0]), 6)   # 1 / 10 on x, 0 on y
    0.05
    """
    return float(np.mean(nrmse_per_dim(reference, generated)))


def rmse(reference, generated) -> float:
    """Root mean square of the Euclidean distance between matching samples.

    Parameters
    ----------
    reference : array_like of shape (T, D)
        The reference trajectory (data units).
    generated : array_like of shape (T, D)
        The trajectory compared with it, sample for sample.

    Returns
    -------
    float
        In data units.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.
    """
    r, g = _pair(reference, generated)
    return float(np.sqrt(np.mean(np.sum((g - r) ** 2, axis=1))))


@njit(**_JIT)
def _dtw_kernel(a, b):
    n, m = a.shape[0], b.shape[0]
    prev = np.full(m + 1, np.inf)
    cur = np.full(m + 1, np.inf)
    prev[0] = 0.0
    for i in range(1, n + 1):
        cur[0] = np.inf
        for j in range(1, m + 1):
            d = 0.0
            for k in range(a.shape[1]):
                e = a[i - 1, k] - b[j - 1, k]
                d += e * e
            d = np.sqrt(d)
            best = prev[j]
            if cur[j - 1] < best:
                best = cur[j - 1]
            if prev[j - 1] < best:
                best = prev[j - 1]
            cur[j] = d + best
        prev, cur = cur, prev
    return prev[m]


def dtw_distance(reference, generated) -> float:
    """Dynamic-time-warping distance: the smallest sum of Euclidean distances
    between aligned samples over monotone alignments that match both first and
    both last samples (steps (1,0), (0,1), (1,1)). O(T1 T2) time,
    O(T2) memory.

    Parameters
    ----------
    reference : array_like of shape (T1, D)
        The reference trajectory (data units).
    generated : array_like of shape (T2, D)
        The trajectory compared with it (its own number of samples allowed).

    Returns
    -------
    float
        In data units.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.
    """
    r, g = _pair(reference, generated, same_length=False)
    return float(_dtw_kernel(r, g))


@njit(**_JIT)
def _frechet_kernel(a, b):
    n, m = a.shape[0], b.shape[0]
    prev = np.empty(m)
    cur = np.empty(m)
    for i in range(n):
        for j in range(m):
            d = 0.0
            for k in range(a.shape[1]):
                e = a[i, k] - b[j, k]
                d += e * e
            d = np.sqrt(d)
            if i == 0 and j == 0:
                c = d
            elif i == 0:
                c = max(cur[j - 1], d)
            elif j == 0:
                c = max(prev[0], d)
            else:
                c = max(min(prev[j], prev[j - 1], cur[j - 1]), d)
            cur[j] = c
        prev, cur = cur, prev
    return prev[m - 1]


def frechet_distance(reference, generated) -> float:
    """Discrete Frechet distance (Eiter and Mannila's coupling distance): the
    smallest, over monotone couplings of the two sample sequences, of the
    largest Euclidean distance between coupled samples.

    Parameters
    ----------
    reference : array_like of shape (T1, D)
        The reference trajectory (data units).
    generated : array_like of shape (T2, D)
        The trajectory compared with it (its own number of samples allowed).

    Returns
    -------
    float
        In data units.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.
    """
    r, g = _pair(reference, generated, same_length=False)
    return float(_frechet_kernel(r, g))


def _triangle_areas(p, q, r):
    """Areas of the triangles (p_i, q_i, r_i) in any dimension (Gram determinant), shape (N,)."""
    u, v = q - p, r - p
    uu = np.sum(u * u, axis=1)
    vv = np.sum(v * v, axis=1)
    uv = np.sum(u * v, axis=1)
    return 0.5 * np.sqrt(np.maximum(uu * vv - uv * uv, 0.0))


def swept_error_area(reference, generated) -> float:
    """Area swept by the segment joining matching samples as both move on
    (data units squared): the sum over steps of the area of the quadrilateral
    (r_t, r_t+1, g_t+1, g_t), each split into the triangles
    (r_t, r_t+1, g_t) and (r_t+1, g_t+1, g_t). In 2-D this is the shoelace
    area of each quadrilateral that does not cross itself.

    Parameters
    ----------
    reference : array_like of shape (T, D)
        The reference trajectory (data units).
    generated : array_like of shape (T, D)
        The trajectory compared with it, sample for sample.

    Returns
    -------
    float
        In data units squared.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.
    """
    r, g = _pair(reference, generated)
    if r.shape[0] < 2:
        return 0.0
    a = _triangle_areas(r[:-1], r[1:], g[:-1]) + _triangle_areas(r[1:], g[1:], g[:-1])
    return float(np.sum(a))


def trajectory_metrics(reference, generated) -> dict:
    """Every metric of this module in one dict.

    Parameters
    ----------
    reference : array_like of shape (T, D)
        The reference trajectory (data units).
    generated : array_like of shape (T, D)
        The trajectory compared with it, sample for sample.

    Returns
    -------
    dict of str to float
        ``nrmse``, ``rmse``, ``dtw``, ``frechet``, ``swept_area``.

    Raises
    ------
    DataError
        Arrays that are not 2-D, of different shapes, or with NaN.
    """
    return {"nrmse": nrmse(reference, generated), "rmse": rmse(reference, generated),
            "dtw": dtw_distance(reference, generated), "frechet": frechet_distance(reference, generated),
            "swept_area": swept_error_area(reference, generated)}
