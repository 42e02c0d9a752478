"""Error measures."""

from __future__ import annotations

import numpy as np

from fgkin._typing import ArrayLike

__all__ = ["nrmse"]


def nrmse(true: ArrayLike, pred: ArrayLike) -> np.ndarray | float:
    """Normalised RMSE per column: RMSE / (max - min of the true values), as a fraction.

    Parameters
    ----------
    true, pred : array_like of shape (N, D) (or (N,))

    Returns
    -------
    ndarray of shape (D,) (or a float)

    Examples
    --------
    >>> from fgkin_robots import nrmse
    >>> nrmse([[0.0], [1.0], [2.0]], [[0.0], [1.0], [2.2]]).round(4)   # RMSE 0.115 over a range of 2
    array([0.0577])
    """
    t = np.asarray(true, dtype=float)
    p = np.asarray(pred, dtype=float)
    rmse = np.sqrt(np.mean((p - t) ** 2, axis=0))
    return rmse / (np.max(t, axis=0) - np.min(t, axis=0))
