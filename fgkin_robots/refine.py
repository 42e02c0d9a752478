"""Inverse kinematics refined on a learned forward model (damped Gauss-Newton).

A population-coded IK model answers with a resolution of about one spacing of
its codes: its posterior is a mixture of the training samples near the query,
and where the inverse mapping bends sharply (the arm near its stretched pose)
that mixture is biased. The forward model, learned from the same babbling, is
much better conditioned (the babbling is uniform over its inputs and the
mapping is smooth there), so a few Gauss-Newton steps that make the learned
forward model reproduce the target remove most of that bias. Nothing here
uses the analytic kinematics: the Jacobian is a finite difference of the
learned model.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fgkin import DataError

__all__ = ["refine_inverse", "refine_on"]


def refine_inverse(forward: Callable[[np.ndarray], np.ndarray], start, target, low, high, *,
                   n_iter: int = 2, damping: float = 1e-3, max_step: float = 0.04, fd_step: float = 0.003,
                   target_scale=None, monotone: bool = True):
    """Refine inverse solutions so that ``forward(x)`` matches ``target``.

    Each iteration linearises the forward model by one-sided finite
    differences (``n_in + 1`` batched calls of ``forward``) and
    takes one damped (Levenberg-Marquardt) Gauss-Newton step for every query
    at once, in coordinates where each input spans [0, 1] of ``[low, high]``
    and each output is divided by ``target_scale``. A step longer than
    ``max_step`` in any input is shortened to it, and the solution stays
    inside the bounds. With ``monotone`` (default) a query keeps a step only
    if it lowers that query's residual (a rejected step is halved and tried
    again, twice at most), so the answer is never worse, on the forward
    model, than ``start``.

    Parameters
    ----------
    forward : callable
        Batched forward model, (N, n_in) array -> (N, n_out) array.
    start : array_like, shape (N, n_in)
        Initial inverse solutions (e.g. the BP answer), in input units.
    target : array_like, shape (N, n_out)
        The outputs to reach, in output units.
    low, high : array_like, shape (n_in,)
        Bounds of each input (the range the forward model was learned on).
    n_iter : int
        Gauss-Newton steps.
    damping : float
        Levenberg-Marquardt term added to the diagonal of J^T J (scaled units).
    max_step : float
        Largest change of any input per step, as a fraction of its range.
    fd_step : float
        Step of the finite differences, as a fraction of each input's range.
    target_scale : array_like, shape (n_out,), optional
        Scale of each output, e.g. its learned range (default 1: the outputs'
        own units). Fixed per model, so that an answer does not depend on
        which other queries share the batch.
    monotone : bool
        Accept a query's step only if its residual falls (default True).

    Returns
    -------
    x : ndarray, shape (N, n_in)
        Refined solutions, in input units.
    residual : ndarray, shape (N,)
        Euclidean norm of ``(forward(x) - target) / target_scale`` at the
        returned solutions.
    """
    x = np.array(start, dtype=float, ndmin=2)
    t = np.array(target, dtype=float, ndmin=2)
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    n, d = x.shape
    if t.shape[0] != n:
        raise DataError(f"refine_inverse: {n} start rows but {t.shape[0]} target rows")
    if lo.shape != (d,) or hi.shape != (d,) or np.any(hi <= lo):
        raise DataError(f"refine_inverse: low and high must be {d} values with low < high")
    for name, a in (("start", x), ("target", t)):
        if not np.all(np.isfinite(a)):
            i, j = np.argwhere(~np.isfinite(a))[0]
            raise DataError(f"refine_inverse: {name} row {i} column {j} is not finite ({a[i, j]})")
    if n_iter < 0 or damping < 0 or max_step <= 0 or fd_step <= 0:
        raise ValueError("refine_inverse: n_iter and damping must be >= 0, max_step and fd_step > 0")
    scale = np.ones(t.shape[1]) if target_scale is None else np.asarray(target_scale, dtype=float)
    if scale.shape != (t.shape[1],) or np.any(scale <= 0):
        raise DataError(f"refine_inverse: target_scale must be {t.shape[1]} positive values")
    span = hi - lo
    u = np.clip((x - lo) / span, 0.0, 1.0)
    to_x = lambda v: np.clip(lo + v * span, lo, hi)
    f = lambda v: np.asarray(forward(to_x(v)), dtype=float) / scale
    goal = t / scale
    eye = np.eye(d)
    f0 = f(u)
    res = np.linalg.norm(goal - f0, axis=1)
    for _ in range(n_iter):
        r = goal - f0
        J = np.empty((n, r.shape[1], d))
        for j in range(d):
            # one-sided differences (d + 1 evaluations per step), backwards at the upper bound
            h = np.where(u[:, j] + fd_step <= 1.0, fd_step, -fd_step)
            up = u.copy()
            up[:, j] += h
            J[:, :, j] = (f(up) - f0) / h[:, None]
        A = np.einsum("nki,nkj->nij", J, J) + damping * eye
        g = np.einsum("nki,nk->ni", J, r)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        longest = np.abs(step).max(axis=1, keepdims=True)
        step *= np.minimum(1.0, max_step / np.maximum(longest, 1e-300))
        todo = np.arange(n)
        for _half in range(3 if monotone else 1):
            # a rejected step is halved and tried again (twice at most) on the rows that rejected it
            u_new = np.clip(u[todo] + step[todo], 0.0, 1.0)
            f_new = f(u_new)
            res_new = np.linalg.norm(goal[todo] - f_new, axis=1)
            keep = res_new < res[todo] if monotone else np.ones(todo.size, bool)
            rows = todo[keep]
            u[rows], f0[rows], res[rows] = u_new[keep], f_new[keep], res_new[keep]
            todo = todo[~keep]
            if todo.size == 0:
                break
            step[todo] *= 0.5
    return to_x(u), res


def refine_on(forward_model, start, target, n_iter: int, *, low=None, monotone: bool = True):
    """:func:`refine_inverse` on a fitted star forward model (:class:`~fgkin_robots.models.StarModel`).

    The bounds are the ranges of the model's input codes (raised to ``low``
    where given, e.g. the elbow-down limit), the output scales the ranges of
    its output codes; damping 1e-3, steps of at most two spacings of the codes.

    Parameters
    ----------
    forward_model : StarModel
        A fitted forward model (inputs: the inverse problem's answers).
    start : array_like of shape (N, n_in)
        Initial inverse solutions, in input units.
    target : array_like of shape (N, n_out)
        The outputs to reach, in output units.
    n_iter : int
        Gauss-Newton steps.
    low : array_like of shape (n_in,), optional
        Lower bounds raised above the codes' ranges (NaN: keep the range).
    monotone : bool
        Accept a query's step only if its residual falls.

    Returns
    -------
    x : ndarray of shape (N, n_in)
        Refined solutions, in input units.
    residual : ndarray of shape (N,)
        Scaled residual norms at ``x`` (see :func:`refine_inverse`).

    Raises
    ------
    DataError
        Row counts that differ, or NaN in ``start`` or ``target``.
    """
    codes = forward_model.codes_
    lo = np.array([codes[c].low for c in forward_model.inputs_])
    hi = np.array([codes[c].high for c in forward_model.inputs_])
    if low is not None:
        lo = np.maximum(lo, np.asarray(low, dtype=float))
    scale = np.array([codes[c].high - codes[c].low for c in forward_model.outputs_])
    return refine_inverse(forward_model.predict, start, target, lo, hi, n_iter=int(n_iter), damping=1e-3,
                          max_step=2.0 / (forward_model.n_states - 1), target_scale=scale, monotone=monotone)
