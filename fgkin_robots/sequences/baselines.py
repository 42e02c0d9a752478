"""Built-in baseline: the pointwise mean of the phase-aligned demonstrations."""

from __future__ import annotations

import numpy as np

from ._interp import interp_columns
from .base import Generated, SequenceLearner
from .demos import Demonstrations

__all__ = ["MeanTrajectory"]


class MeanTrajectory(SequenceLearner):
    """The mean of the demonstrations resampled onto a common phase grid, with
    their pointwise standard deviation as the band.

    Parameters
    ----------
    n_grid : int, default 1000
        Phase samples the demonstrations are resampled onto before averaging.
    shift_to_start : bool, default True
        With ``start`` given to :meth:`generate`, shift the whole mean so that it
        begins there (the "start-shifted mean" anchor); without it ``start`` is
        refused.
    fade : bool, default False
        With ``shift_to_start``, let the shift fade linearly from the start to
        zero at the end of the movement (the mean's own goal is kept), the
        anchor for movements that converge to one goal, such as LASA's.

    Attributes
    ----------
    mean_ : ndarray of shape (n_grid, D)
    std_ : ndarray of shape (n_grid, D)

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots.sequences import MeanTrajectory
    >>> s = np.linspace(0.0, 1.0, 50)
    >>> demos = [np.column_stack([s + 0.1 * k, s ** 2]) for k in range(3)]
    >>> out = MeanTrajectory(n_grid=50).fit(demos).generate(3)
    >>> out.round(3)
       phase      t   x0    x1  x0_std  x1_std
    0    0.0  0.000  0.1  0.00   0.082     0.0
    1    0.5  0.245  0.6  0.25   0.082     0.0
    2    1.0  0.490  1.1  1.00   0.082     0.0
    """

    has_std = True

    def __init__(self, n_grid: int = 1000, shift_to_start: bool = True, fade: bool = False):
        self.n_grid = n_grid
        self.shift_to_start = shift_to_start
        self.fade = fade

    @property
    def supports(self):
        return frozenset({"start"}) if self.shift_to_start else frozenset()

    def _fit(self, demos: Demonstrations) -> None:
        r = demos.resample(self.n_grid)
        self.mean_ = r.mean(axis=0)
        self.std_ = r.std(axis=0)

    def _generate(self, phase, start, goal, via, context) -> Generated:
        grid = np.linspace(0.0, 1.0, self.mean_.shape[0])
        mean = interp_columns(phase, grid, self.mean_)
        std = interp_columns(phase, grid, self.std_)
        if start is not None:
            weight = (1.0 - phase)[:, None] if self.fade else 1.0
            mean = mean + weight * (start - mean[0])
        return Generated(mean, std)
