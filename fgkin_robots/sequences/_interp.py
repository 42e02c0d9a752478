"""Linear interpolation of every column at once (one ``searchsorted`` instead of one ``np.interp`` per column)."""

from __future__ import annotations

import numpy as np


def interp_columns(x_new, x, y) -> np.ndarray:
    """``np.interp(x_new, x, y[:, ...])`` for every trailing index of ``y`` at once.

    ``x`` is strictly increasing; ``x_new`` outside ``[x[0], x[-1]]`` gets the
    end values, and a sample on an abscissa its value exactly.

    Parameters
    ----------
    x_new : array_like of shape (M,)
        Where to evaluate.
    x : array_like of shape (N,)
        Increasing abscissae.
    y : array_like of shape (N, ...)
        Values at ``x`` (interpolated along the first axis).

    Returns
    -------
    ndarray of shape (M, ...)
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    xn = np.asarray(x_new, dtype=float)
    if x.size == 1:
        return np.broadcast_to(y[:1], (xn.size,) + y.shape[1:]).copy()
    i = np.clip(np.searchsorted(x, xn, side="right") - 1, 0, x.size - 2)
    dx = x[i + 1] - x[i]
    w = np.clip(np.divide(xn - x[i], dx, out=np.ones_like(xn), where=dx > 0), 0.0, 1.0)
    w = w.reshape(w.shape + (1,) * (y.ndim - 1))
    return y[i] * (1.0 - w) + y[i + 1] * w   # exact at w = 0 and 1 (the constrained ends)
