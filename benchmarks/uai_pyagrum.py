"""fgkin exact inference next to pyAgrum's Shafer-Shenoy on the UAI 2014 problems, side by side.

Run:  OMP_NUM_THREADS=1 python benchmarks/uai_pyagrum.py [--dir ../shared/data/uai2014] [--clock cpu|wall]

Per problem, with its .evid evidence, all posterior marginals:
  cold   the first answer (fgkin's compiled kernels loaded before): fgkin's triangulation, plan and numbers;
         pyAgrum's engine construction (its
         triangulation and junction tree), setEvidence, makeInference and every posterior
  warm   the same query again: fgkin reuses its cached elimination structure, evidence plan and evidence-free
         tables; pyAgrum erases and sets the same evidence and runs makeInference again, which reuses its
         messages (hence about 1 ms): the cold column is the comparable one
  err    largest |marginal - .MAR reference| for each
Times are CPU seconds (time.process_time) with pyAgrum on one thread, unless --clock wall.
pyAgrum gets fgkin's tables through its Python API (float64).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import fgkin

HERE = Path(__file__).resolve().parent


def to_pyagrum(g):
    import pyagrum.markov_random_field as mrf

    m = mrf.MarkovRandomField()
    for v in g.variables.values():
        m.add(mrf.LabelizedVariable(v.name, v.name, v.cardinality))
    merged = {}
    for f in g.factors:   # pyAgrum keeps one factor per scope: multiply duplicates together
        key = frozenset(f.variables)
        if key in merged:
            old = merged[key]
            merged[key] = (old[0], old[1] * f.values.transpose([f.variables.index(n) for n in old[0]]))
        else:
            merged[key] = (f.variables, f.values.copy())
    for names, values in merged.values():
        t = m.addFactor(list(names))
        order = list(t.names)                       # first name varies fastest in fillWith
        t.fillWith(values.transpose([names.index(n) for n in reversed(order)]).ravel().tolist())
    return m


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default=str(HERE.parent.parent / "shared" / "data" / "uai2014"))
    ap.add_argument("--clock", choices=["cpu", "wall"], default="cpu")
    args = ap.parse_args(argv)
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    import pyagrum as gum
    import pyagrum.markov_random_field as mrf

    gum.setNumberOfThreads(1)
    warm = fgkin.FactorGraph()   # load fgkin's compiled kernels once, outside the timings
    warm.add_variable("a", 2)
    warm.add_variable("b", 2)
    warm.add_factor(["a", "b"], [[1.0, 2.0], [3.0, 4.0]])
    fgkin.infer(warm, method="exact")
    d = Path(args.dir)
    print(f"seconds ({args.clock} time); err = largest |marginal - .MAR|")
    print("| problem | vars | fgkin cold | pyAgrum SS cold | cold ratio fgkin/pyAgrum | fgkin warm | pyAgrum SS warm "
          "| fgkin err | pyAgrum err |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in sorted(d.glob("*.uai")):
        g = fgkin.read_uai(path)
        ev = fgkin.read_uai_evidence(path.with_suffix(".uai.evid"), g)
        ref = fgkin.read_uai_marginals(path.with_suffix(".uai.MAR"))
        names = list(g.variables)
        g.compile()   # the model's flat arrays, like pyAgrum's model built outside its timing
        t = clock()
        r = fgkin.infer(g, ev, method="exact")
        f_cold = clock() - t
        t = clock()
        r = fgkin.infer(g, ev, method="exact")
        f_warm = clock() - t
        f_err = max(float(np.abs(r.marginals[str(i)] - x).max()) for i, x in enumerate(ref))
        m = to_pyagrum(g)
        t = clock()
        ie = mrf.ShaferShenoyMRFInference(m)
        ie.setEvidence({k: int(s) for k, s in ev.items()})
        ie.makeInference()
        post = {n: ie.posterior(n).toarray() for n in names}
        p_cold = clock() - t
        t = clock()
        ie.eraseAllEvidence()
        ie.setEvidence({k: int(s) for k, s in ev.items()})
        ie.makeInference()
        post = {n: ie.posterior(n).toarray() for n in names}
        p_warm = clock() - t
        p_err = max(float(np.abs(post[str(i)] - x).max()) for i, x in enumerate(ref))
        print(f"| {path.stem} | {len(names)} | {f_cold:.3f} | {p_cold:.3f} | {f_cold / p_cold:.2f} | {f_warm:.3f} | "
              f"{p_warm:.3f} | {f_err:.1e} | {p_err:.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
