"""DRAMA: segmentation, the cerebellum's firing pattern, reproduction on the simulated arm, perturbations."""

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.drama import figure_eight, segment
from fgkin_robots.drama.segmentation import small_motion_mask, tc_outputs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segmentation_finds_known_boundaries_within_10_percent(seed):
    f = figure_eight(seed=seed)
    worst = 0.0
    for x, b, P in zip(f.demos, f.boundaries, f.period):
        s = segment(x)
        assert list(s.active) == [True, True, False, True]  # SHR (interaction torques only) is filtered out
        assert len(s.times) == len(b), (s.times, b)
        worst = max(worst, np.abs(s.times - b).max() / P)
    assert worst < 0.10
    assert worst < 0.05  # in fact far better than the paper's 10%


def test_eq1_filter_and_tc_outputs():
    x = np.column_stack([np.linspace(0, 1.6, 50), np.linspace(0, 0.09, 50), np.linspace(0, 0.11, 50)])
    assert list(small_motion_mask(x)) == [True, False, True]  # 0.09 < 1.6 / 16 = 0.1 <= 0.11
    tc = tc_outputs(x, np.array([0, 20, 49]), [True, False, True])
    np.testing.assert_allclose(tc[0], 0)
    np.testing.assert_allclose(tc[1], [x[20, 0], 0, 0, 0, x[20, 2], 0])
    y = x.copy()
    y[30:, 0] = 2 * y[30, 0] - y[30:, 0]  # reverses: negative neuron of DOF 0
    tc = tc_outputs(y, np.array([0, 30, 49]), [True, True, True])
    assert tc[2, 1] == pytest.approx(y[30, 0] - y[49, 0]) and tc[2, 0] == 0


def test_segmentation_errors():
    with pytest.raises(DataError, match="no DOF moves"):
        segment(np.ones((20, 2)))
    with pytest.raises(DataError, match="row 3 column 1"):
        x = np.zeros((10, 2))
        x[3, 1] = np.nan
        segment(x)
    with pytest.raises(DataError, match="T >= 3"):
        segment(np.zeros((1, 2)))
