"""The UAI 2014 figures quoted in the README, per problem, in one table.

Run:  python benchmarks/uai_report.py [--dir ../shared/data/uai2014]

Columns: exact marginals' largest error against .MAR; log10 Z (exact) against
.PR and against log10 P(e) by the chain rule over exact marginals; exact MAP
log-score minus the reference MAP's; loopy BP's largest marginal error,
whether it converged and after how many sweeps; exact and BP seconds.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import fgkin

HERE = Path(__file__).resolve().parent


def log_score(g, state):
    return sum(np.log(f.values[tuple(int(state[v]) for v in f.variables)]) for f in g.factors)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default=str(HERE.parent.parent / "shared" / "data" / "uai2014"))
    args = ap.parse_args(argv)
    d = Path(args.dir)
    print("| problem | vars | MAR err (exact) | log10 Z | .PR | chain rule | MAP score - ref | BP MAR err "
          "| BP conv (it) | exact s | BP s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for path in sorted(d.glob("*.uai")):
        g = fgkin.read_uai(path)
        ev = fgkin.read_uai_evidence(path.with_suffix(".uai.evid"), g)
        ref = fgkin.read_uai_marginals(path.with_suffix(".uai.MAR"))
        t = time.perf_counter()
        ex = fgkin.infer(g, ev, method="exact")
        t_ex = time.perf_counter() - t
        err = max(np.abs(ex.marginals[str(i)] - r).max() for i, r in enumerate(ref))
        pr = float(path.with_suffix(".uai.PR").read_text().split()[1])
        lz0 = fgkin.infer(g, method="exact").log_z
        lp, cur = 0.0, {}
        for k, s in list(ev.items())[:10]:
            lp += np.log(fgkin.infer(g, cur, method="exact").marginals[k][s])
            cur[k] = s
        chain = (lp + lz0) / np.log(10) if len(ev) <= 10 else float("nan")
        mp = fgkin.infer(g, ev, method="exact", mode="max").map_state
        refmap = [int(x) for x in path.with_suffix(".uai.MAP").read_text().split()[2:]]
        dmap = log_score(g, mp) - log_score(g, {str(i): s for i, s in enumerate(refmap)})
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", fgkin.ConvergenceWarning)
            bp = fgkin.infer(g, ev, method="bp", max_iter=3000)
        t_bp = time.perf_counter() - t
        berr = max(np.abs(bp.marginals[str(i)] - r).max() for i, r in enumerate(ref))
        print(f"| {path.stem} | {len(g.variables)} | {err:.1e} | {ex.log_z / np.log(10):.4f} | {pr:.4f} | "
              f"{chain:.4f} | {dmap:+.3f} | {berr:.4f} | {bp.converged} ({bp.iterations}) | {t_ex:.1f} | {t_bp:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
