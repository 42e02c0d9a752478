"""Sequence metrics against brute-force and recursive definitions on small cases."""

from functools import cache

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.sequences import metrics as M


def _dtw_recursive(a, b):
    @cache
    def c(i, j):
        d = float(np.linalg.norm(a[i] - b[j]))
        if i == 0 and j == 0:
            return d
        opts = []
        if i > 0:
            opts.append(c(i - 1, j))
        if j > 0:
            opts.append(c(i, j - 1))
        if i > 0 and j > 0:
            opts.append(c(i - 1, j - 1))
        return d + min(opts)
    return c(len(a) - 1, len(b) - 1)


def _frechet_recursive(a, b):
    @cache
    def c(i, j):
        d = float(np.linalg.norm(a[i] - b[j]))
        if i == 0 and j == 0:
            return d
        if i == 0:
            return max(c(0, j - 1), d)
        if j == 0:
            return max(c(i - 1, 0), d)
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d)
    return c(len(a) - 1, len(b) - 1)


def _couplings(n, m):
    """Every monotone coupling path from (0, 0) to (n-1, m-1) with unit steps (brute force)."""
    def walk(path):
        i, j = path[-1]
        if (i, j) == (n - 1, m - 1):
            yield list(path)
            return
        for di, dj in ((1, 0), (0, 1), (1, 1)):
            if i + di < n and j + dj < m:
                yield from walk(path + [(i + di, j + dj)])
    yield from walk([(0, 0)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dtw_and_frechet_match_definitions(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(5, 2)), rng.normal(size=(4, 2))
    paths = list(_couplings(5, 4))
    dist = np.linalg.norm(a[:, None] - b[None], axis=2)
    brute_dtw = min(sum(dist[i, j] for i, j in p) for p in paths)
    brute_fr = min(max(dist[i, j] for i, j in p) for p in paths)
    assert M.dtw_distance(a, b) == pytest.approx(brute_dtw, rel=1e-12)
    assert M.frechet_distance(a, b) == pytest.approx(brute_fr, rel=1e-12)
    c, d = rng.normal(size=(30, 3)), rng.normal(size=(23, 3))
    assert M.dtw_distance(c, d) == pytest.approx(_dtw_recursive(c, d), rel=1e-12)
    assert M.frechet_distance(c, d) == pytest.approx(_frechet_recursive(c, d), rel=1e-12)


def test_dtw_of_a_time_warp_is_zero_and_frechet_of_a_shift_is_the_shift():
    s = np.linspace(0, 1, 40)
    a = np.column_stack([np.sin(3 * s), s])
    b = np.repeat(a, 2, axis=0)  # every sample held twice: same path, other timing
    assert M.dtw_distance(a, b) == pytest.approx(0.0, abs=1e-12)
    assert M.frechet_distance(a, a + [0.3, 0.4]) == pytest.approx(0.5, rel=1e-12)


def test_nrmse_and_rmse_closed_form():
    r = np.column_stack([np.linspace(0, 4, 9), np.linspace(0, 2, 9)])
    g = r + np.array([0.4, -0.1])
    np.testing.assert_allclose(M.nrmse_per_dim(r, g), [0.1, 0.05])
    assert M.nrmse(r, g) == pytest.approx(0.075)
    assert M.rmse(r, g) == pytest.approx(np.hypot(0.4, 0.1))
    flat = np.zeros((5, 1))
    assert M.nrmse(flat, flat + 0.2) == pytest.approx(0.2)  # constant reference divides by 1


def test_swept_area_matches_shoelace_and_closed_form():
    # two parallel segments 3 apart, 10 long: a 30 rectangle, however it is sampled
    x = np.linspace(0, 10, 11)
    r = np.column_stack([x, np.zeros_like(x)])
    assert M.swept_error_area(r, r + [0, 3]) == pytest.approx(30.0)
    # random convex quadrilaterals against the shoelace formula
    rng = np.random.default_rng(5)
    for _ in range(20):
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        rad = rng.uniform(0.5, 2, 1)
        q = np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])  # on a circle: convex, in order
        ref = q[[0, 1]]
        gen = q[[3, 2]]  # quad (r0, r1, g1, g0) = q0, q1, q2, q3
        x, y = q[:, 0], q[:, 1]
        shoelace = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        assert M.swept_error_area(ref, gen) == pytest.approx(shoelace, rel=1e-10)
    # in 3-D a planar case rotated out of the plane keeps its area
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    r3 = np.column_stack([r, np.zeros(len(r))]) @ rot.T
    g3 = np.column_stack([r + [0, 3], np.zeros(len(r))]) @ rot.T
    assert M.swept_error_area(r3, g3) == pytest.approx(30.0)


@pytest.mark.parametrize("fn", [M.nrmse, M.rmse, M.swept_error_area])
def test_same_length_metrics_refuse_mismatched_lengths(fn):
    with pytest.raises(DataError, match="resample"):
        fn(np.zeros((5, 2)), np.zeros((4, 2)))


def test_bad_input_is_named():
    a = np.zeros((4, 2))
    b = a.copy()
    b[2, 1] = np.nan
    with pytest.raises(DataError, match="generated trajectory row 2"):
        M.dtw_distance(a, b)
    with pytest.raises(DataError, match="dimensions"):
        M.frechet_distance(a, np.zeros((4, 3)))


def test_metrics_dict_has_every_metric():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(12, 2))
    out = M.trajectory_metrics(a, a)
    assert set(out) == {"nrmse", "rmse", "dtw", "frechet", "swept_area"}
    assert all(v == pytest.approx(0.0, abs=1e-12) for v in out.values())
