"""The [pbd-bench] anchors against their own libraries (skipped when the extra is not installed)."""

import numpy as np
import pytest

from fgkin_robots.sequences.anchors import DMPTrajectory, GMRTrajectory, ProMPTrajectory


def _demos(seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, 120)
    return [np.column_stack([np.sin(3 * s) + 0.1 * rng.normal(), np.cos(2 * s) + 0.1 * rng.normal()])
            for _ in range(5)]


def test_gmr_mean_and_std_equal_the_library_conditional():
    pytest.importorskip("gmr")
    m = GMRTrajectory(n_components=4).fit(_demos())
    s = np.linspace(0, 1, 7)
    g = m.generate(7)
    np.testing.assert_allclose(g[["x0", "x1"]].to_numpy(), m.gmm_.predict(np.array([0]), s[:, None]), atol=1e-10)
    for k in (1, 4):
        cov = m.gmm_.condition(np.array([0]), np.array([s[k]])).to_mvn().covariance
        np.testing.assert_allclose(g[["x0_std", "x1_std"]].to_numpy()[k] ** 2, np.diag(cov), rtol=2e-2)


def test_promp_conditioning_passes_through_the_start():
    pytest.importorskip("movement_primitives")
    m = ProMPTrajectory(n_weights=10).fit(_demos())
    start = np.array([0.3, 1.2])
    g = m.generate(50, start=start)
    np.testing.assert_allclose(g[["x0", "x1"]].to_numpy()[0], start, atol=0.02)


def test_dmp_reaches_start_and_goal():
    pytest.importorskip("movement_primitives")
    m = DMPTrajectory(n_weights=15, n_grid=200).fit(_demos())
    g = m.generate(50, start=[0.2, 1.1], goal=[0.5, 0.0])[["x0", "x1"]].to_numpy()
    np.testing.assert_allclose(g[0], [0.2, 1.1], atol=1e-9)
    np.testing.assert_allclose(g[-1], [0.5, 0.0], atol=0.05)
