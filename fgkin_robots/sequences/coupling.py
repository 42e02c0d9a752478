"""Coupling between dimensions: the per-dimension chains of a fitted
:class:`~fgkin_robots.sequences.FGTrajectory` joined by a factor f(x_t, y_t) at
every knot (a ladder graph, loopy), solved with the engine's loopy BP.

This measures whether coupling helps (``python -m fgkin_robots.sequences.coupling``
on LASA). The coupling factor is the pointwise dependence of the two
dimensions' deviations at that phase, P(x, y) / (P(x) P(y)), from soft counts
over the demonstrations' knots near it, so that it adds what the chains do
not already carry (their own marginals).
"""

from __future__ import annotations

import numpy as np

from fgkin import FactorGraph, PopulationCode, Variable, infer

from .fg import FGTrajectory

__all__ = ["CoupledFG"]


class CoupledFG:
    """Coupled generation from a fitted :class:`FGTrajectory` (``center=True``).

    Parameters
    ----------
    fg : FGTrajectory
        Fitted; its chains, codes and knots are used as they are.
    demos : Demonstrations
        The demonstrations it was fitted on (for the coupling counts).
    width : float, default 12.0
        Tuning width (neuron spacings) of the codes in the coupling counts.
    damping : float, default 0.3
    max_iter : int, default 300
    """

    def __init__(self, fg: FGTrajectory, demos, width: float = 12.0, damping: float = 0.3, max_iter: int = 300):
        self.fg = fg
        self.damping = damping
        self.max_iter = max_iter
        T, D = fg.n_knots, fg.n_dims_
        res = demos.resample(T) - fg._mean_at(fg.knots_)[None]            # (N, T, D) deviations at the knots
        wide = [PopulationCode(c.name, c.low, c.high, c.cardinality, width_factor=width) for c in fg.codes_]
        acts = [wide[j].encode(np.clip(res[:, :, j].ravel(), wide[j].low, wide[j].high)).reshape(
            res.shape[0], T, -1) for j in range(D)]
        w = fg.phase_code_.encode(fg.knots_)                                  # (T, Ks)
        pool = w @ w.T                                                        # knot-to-knot pooling weights
        self.couplings_ = {}
        for a in range(D):
            for b in range(a + 1, D):
                tabs = []
                for t in range(T):
                    c = np.einsum("u,nui,nuj->ij", pool[t], acts[a], acts[b]) + 1e-9
                    p = c / c.sum()
                    tabs.append(p / np.outer(p.sum(axis=1), p.sum(axis=0)))
                self.couplings_[(a, b)] = tabs

    def graph(self) -> FactorGraph:
        """The ladder: each dimension's chain and a coupling factor between every pair at every knot.

        Returns
        -------
        FactorGraph
            Variables ``<dim>_<knot>``; a graph with cycles (solved by loopy BP).
        """
        fg = self.fg
        g = FactorGraph()
        for code in fg.codes_:
            for t in range(fg.n_knots):
                g.add_variable(Variable(f"{code.name}_{t}", code.cardinality))
        for j, code in enumerate(fg.codes_):
            tr = fg.transitions_[j]
            for t in range(fg.n_knots - 1):
                g.add_factor([f"{code.name}_{t}", f"{code.name}_{t + 1}"], tr[t] if tr.ndim == 3 else tr)
        for (a, b), tabs in self.couplings_.items():
            na, nb = fg.codes_[a].name, fg.codes_[b].name
            for t, tab in enumerate(tabs):
                g.add_factor([f"{na}_{t}", f"{nb}_{t}"], tab)
        return g

    def generate(self, n_steps: int, start=None):
        """Mean trajectory by loopy BP on the ladder.

        Parameters
        ----------
        n_steps : int
            Number of samples over the phase [0, 1].
        start : array_like of shape (D,), optional
            Start point, as evidence on the first knot.

        Returns
        -------
        ndarray of shape (n_steps, D)
            The mean trajectory (data units); ``converged_`` records whether
            BP converged.
        """
        from scipy.interpolate import CubicSpline

        fg = self.fg
        ev = fg._chain_evidence(None if start is None else np.asarray(start, float), None, None)
        evidence = {f"{c.name}_{t}": ev[j][t] for j, c in enumerate(fg.codes_) for t in range(fg.n_knots)
                    if not np.all(ev[j][t] == ev[j][t][0])}
        res = infer(self.graph(), evidence, method="bp", damping=self.damping, max_iter=self.max_iter,
                    compute_log_z=False)
        self.converged_ = bool(res.converged)
        phase = np.linspace(0, 1, n_steps)
        out = np.empty((n_steps, fg.n_dims_))
        centre = fg._mean_at(phase)
        for j, c in enumerate(fg.codes_):
            m = np.array([res.marginals[f"{c.name}_{t}"] @ c.centres for t in range(fg.n_knots)])
            out[:, j] = CubicSpline(fg.knots_, m)(phase) + centre[:, j]
        return out


def _measure(step: int = 3):  # pragma: no cover - a measurement, run by hand
    from .lasa import lasa_shapes, load_lasa_shape
    from .metrics import nrmse

    rows = []
    for sh in lasa_shapes()[::step]:
        d = load_lasa_shape(sh)
        a, b = [], []
        for i in range(7):
            tr = d.subset([k for k in range(7) if k != i])
            fg = FGTrajectory().fit(tr)
            a.append(nrmse(d[i], fg.generate(1000, start=d[i][0])[["x", "y"]].to_numpy()))
            b.append(nrmse(d[i], CoupledFG(fg, tr).generate(1000, start=d[i][0])))
        rows.append((sh, np.mean(a), np.mean(b)))
        print(f"{sh:18s} chains {rows[-1][1]:.4f}  coupled {rows[-1][2]:.4f}", flush=True)
    r = np.array([x[1:] for x in rows])
    print(f"median over {len(rows)} shapes: chains {np.median(r[:, 0]):.4f}, coupled {np.median(r[:, 1]):.4f}")


if __name__ == "__main__":  # pragma: no cover
    _measure()
