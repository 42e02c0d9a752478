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

from fgkin import DataError, NotFittedError

__all__ = ["refine_inverse", "refine_on", "LocalLinearModel", "refine_local"]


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
    x, t = _start_and_target("refine_inverse", start, target)
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    n, d = x.shape
    if lo.shape != (d,) or hi.shape != (d,) or np.any(hi <= lo):
        raise DataError(f"refine_inverse: low and high must be {d} values with low < high")
    if n_iter < 0 or damping < 0 or max_step <= 0 or fd_step <= 0:
        raise ValueError("refine_inverse: n_iter and damping must be >= 0, max_step and fd_step > 0")
    scale = np.ones(t.shape[1]) if target_scale is None else np.asarray(target_scale, dtype=float)
    if scale.shape != (t.shape[1],) or np.any(scale <= 0):
        raise DataError(f"refine_inverse: target_scale must be {t.shape[1]} positive values")
    span = hi - lo
    to_x = lambda v: np.clip(lo + v * span, lo, hi)
    f = lambda v: np.asarray(forward(to_x(v)), dtype=float) / scale

    def jacobian(u, f0):
        J = np.empty((n, f0.shape[1], d))
        for j in range(d):
            # one-sided differences (d + 1 evaluations per step), backwards at the upper bound
            h = np.where(u[:, j] + fd_step <= 1.0, fd_step, -fd_step)
            up = u.copy()
            up[:, j] += h
            J[:, :, j] = (f(up) - f0) / h[:, None]
        return J

    u, res = _gauss_newton(f, jacobian, np.clip((x - lo) / span, 0.0, 1.0), t / scale, n_iter, damping, max_step,
                           monotone)
    return to_x(u), res


def _start_and_target(what, start, target):
    """``start`` and ``target`` as float arrays (N, ...), the same number of rows, finite (else a DataError)."""
    x = np.array(start, dtype=float, ndmin=2)
    t = np.array(target, dtype=float, ndmin=2)
    if t.shape[0] != x.shape[0]:
        raise DataError(f"{what}: {x.shape[0]} start rows but {t.shape[0]} target rows")
    for name, a in (("start", x), ("target", t)):
        if not np.all(np.isfinite(a)):
            i, j = np.argwhere(~np.isfinite(a))[0]
            raise DataError(f"{what}: {name} row {i} column {j} is not finite ({a[i, j]})")
    return x, t


def _gauss_newton(f, jacobian, u, goal, n_iter, damping, max_step, monotone, u_lo=0.0, u_hi=1.0):
    """Damped Gauss-Newton steps in scaled coordinates: inputs ``u`` (N, d) in [0, 1], ``f(u)`` (N, m) the
    scaled outputs, ``jacobian(u, f(u))`` (N, m, d), ``u`` kept in [u_lo, u_hi]; returns (u, residual norms)
    (see :func:`refine_inverse`)."""
    d = u.shape[1]
    eye = np.eye(d)
    f0 = f(u)
    res = np.linalg.norm(goal - f0, axis=1)
    for _ in range(n_iter):
        r = goal - f0
        J = jacobian(u, f0)
        A = np.einsum("nki,nkj->nij", J, J) + damping * eye
        g = np.einsum("nki,nk->ni", J, r)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        longest = np.abs(step).max(axis=1, keepdims=True)
        step *= np.minimum(1.0, max_step / np.maximum(longest, 1e-300))
        todo = np.arange(len(u))
        for _half in range(3 if monotone else 1):
            # a rejected step is halved and tried again (twice at most) on the rows that rejected it
            u_new = np.clip(u[todo] + step[todo], u_lo, u_hi)
            f_new = f(u_new)
            res_new = np.linalg.norm(goal[todo] - f_new, axis=1)
            keep = res_new < res[todo] if monotone else np.ones(todo.size, bool)
            rows = todo[keep]
            u[rows], f0[rows], res[rows] = u_new[keep], f_new[keep], res_new[keep]
            todo = todo[~keep]
            if todo.size == 0:
                break
            step[todo] *= 0.5
    return u, res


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


class LocalLinearModel:
    """A forward model read off the babbling itself: an affine least-squares fit of the outputs on
    the inputs over the ``n_neighbors`` training samples nearest to each query (inputs scaled by
    their ranges), evaluated at the query.

    Where the mapping is smooth and the babbling dense, the fit's error is second order in the
    neighbourhood's radius, far below the resolution of a population code, and the fit gives the
    Jacobian as well (no finite differences).

    Parameters
    ----------
    n_neighbors : int
        Training samples per local fit (at least ``n_in + 1``; more average the noise, fewer
        follow the curvature).

    Attributes
    ----------
    low_, high_ : ndarray of shape (n_in,)
        The training inputs' range.
    scale_ : ndarray of shape (n_out,)
        The training outputs' range (the units of the residuals).
    """

    def __init__(self, n_neighbors: int = 20):
        self.n_neighbors = n_neighbors

    def fit(self, X, Y) -> LocalLinearModel:
        """Store the training samples and their KD-tree.

        Parameters
        ----------
        X : array_like of shape (N, n_in)
            Training inputs (e.g. the babbled joints, rad).
        Y : array_like of shape (N, n_out)
            Training outputs (e.g. the measured poses).

        Returns
        -------
        self
            The fitted model.

        Raises
        ------
        DataError
            Shapes that do not match, NaN, fewer than ``n_neighbors`` rows, a constant column, or
            ``n_neighbors`` below ``n_in + 1``.
        """
        from scipy.spatial import cKDTree

        X, Y = np.array(X, dtype=float, ndmin=2), np.array(Y, dtype=float, ndmin=2)
        k = self.n_neighbors
        if X.shape[0] != Y.shape[0]:
            raise DataError(f"LocalLinearModel.fit: {X.shape[0]} input rows but {Y.shape[0]} output rows")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            raise DataError("LocalLinearModel.fit: the training data have NaN or infinite values")
        if int(k) != k or k < X.shape[1] + 1 or k > X.shape[0]:
            raise DataError(f"LocalLinearModel: n_neighbors must be an integer in [{X.shape[1] + 1}, "
                            f"{X.shape[0]}] (n_in + 1 to the number of rows), got {k!r}")
        self.low_, self.high_ = X.min(axis=0), X.max(axis=0)
        self.scale_ = np.ptp(Y, axis=0)
        if np.any(self.high_ <= self.low_) or np.any(self.scale_ <= 0):
            raise DataError("LocalLinearModel.fit: a training column is constant")
        self.tree_ = cKDTree((X - self.low_) / (self.high_ - self.low_))
        self.X_, self.Y_ = X, Y
        return self

    def linearise(self, x):
        """The local affine fit at each query: outputs and Jacobian.

        Parameters
        ----------
        x : array_like of shape (N, n_in)
            Inputs, in input units.

        Returns
        -------
        y : ndarray of shape (N, n_out)
            The fitted outputs at ``x`` (output units).
        jacobian : ndarray of shape (N, n_out, n_in)
            d output / d input (output units per input unit).

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        if not hasattr(self, "tree_"):
            raise NotFittedError("LocalLinearModel: call fit first")
        x = np.array(x, dtype=float, ndmin=2)
        span = self.high_ - self.low_
        u = (x - self.low_) / span
        _, idx = self.tree_.query(u, k=int(self.n_neighbors))
        idx = idx.reshape(len(x), -1)
        # centred, scaled inputs with a column of ones: the intercept is the fit at x itself
        D = (self.X_[idx] - x[:, None, :]) / span
        A = np.concatenate([np.ones(D.shape[:2] + (1,)), D], axis=2)
        AtA = np.einsum("nki,nkj->nij", A, A)
        AtA += 1e-13 * np.trace(AtA, axis1=1, axis2=2)[:, None, None] * np.eye(A.shape[2])   # never singular
        C = np.linalg.solve(AtA, np.einsum("nki,nkj->nij", A, self.Y_[idx]))
        return C[:, 0, :], np.transpose(C[:, 1:, :], (0, 2, 1)) / span

    def predict(self, x) -> np.ndarray:
        """The local affine fit's outputs at each query.

        Parameters
        ----------
        x : array_like of shape (N, n_in)
            Inputs, in input units.

        Returns
        -------
        ndarray of shape (N, n_out)
            Outputs, in output units.
        """
        return self.linearise(x)[0]


def refine_local(model: LocalLinearModel, start, target, n_iter: int, *, low=None, damping: float = 1e-3,
                 max_step: float = 0.04, monotone: bool = True):
    """Gauss-Newton steps from ``start`` on a :class:`LocalLinearModel` of the babbling.

    As :func:`refine_inverse`, in inputs scaled to [0, 1] of the training range and outputs
    divided by their range, but each step uses the local fit's own Jacobian, and a step is kept
    (``monotone``) only if the fit at the new point reproduces ``target`` better.

    Parameters
    ----------
    model : LocalLinearModel
        The fitted forward model (inputs: the inverse problem's answers).
    start : array_like of shape (N, n_in)
        Initial inverse solutions (e.g. a factor graph's BP answer), in input units.
    target : array_like of shape (N, n_out)
        The outputs to reach.
    n_iter : int
        Gauss-Newton steps.
    low : array_like of shape (n_in,), optional
        Lower bounds raised above the training range (NaN or -inf: keep the range).
    damping : float
        Levenberg-Marquardt term (scaled units).
    max_step : float
        Largest change of any input per step, as a fraction of its range.
    monotone : bool
        Accept a query's step only if its residual falls.

    Returns
    -------
    x : ndarray of shape (N, n_in)
        Refined solutions.
    residual : ndarray of shape (N,)
        Scaled residual norms of the local fit at ``x``.

    Raises
    ------
    DataError
        Row counts that differ or NaN in ``start`` or ``target``.
    ValueError
        Negative ``n_iter`` or ``damping``, non-positive ``max_step``.
    """
    x, t = _start_and_target("refine_local", start, target)
    if n_iter < 0 or damping < 0 or max_step <= 0:
        raise ValueError("refine_local: n_iter and damping must be >= 0, max_step > 0")
    lo, hi = model.low_, model.high_
    if low is not None:
        lo = np.fmax(lo, np.asarray(low, dtype=float))
    span = model.high_ - model.low_
    to_x = lambda u: np.clip(model.low_ + u * span, lo, hi)
    f = lambda u: model.linearise(to_x(u))[0] / model.scale_
    jac = lambda u, f0: model.linearise(to_x(u))[1] * span / model.scale_[:, None]
    u_lo, u_hi = (lo - model.low_) / span, (hi - model.low_) / span
    u, res = _gauss_newton(f, jac, (np.clip(x, lo, hi) - model.low_) / span, t / model.scale_, int(n_iter), damping,
                           max_step, monotone, u_lo, u_hi)
    return to_x(u), res
