"""Writes the tutorial notebooks from plain cell lists (run: python notebooks/_build.py)."""

from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).parent


def build(name, cells):
    nb = nbf.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbf.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else nbf.v4.new_code_cell(c)
                for c in cells]
    nbf.write(nb, HERE / name)


NB01 = [
    "md:# 1. Factor graphs, population codes and belief propagation\n\n"
    "We build a small graph over two continuous quantities coded by populations of neurons, "
    "run belief propagation, and check it against exact inference.",
    "import numpy as np\nimport matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\nimport fgkin",
    "md:## A population code\nA value in `[low, high]` becomes a sparse activation pattern over K "
    "Gaussian tuning curves; `decode` turns beliefs back into a value.",
    "x = fgkin.PopulationCode('x', 0.0, 1.0, 21)\n"
    "pattern = x.encode([0.37])[0]\n"
    "print('active neurons:', np.count_nonzero(pattern), ' decoded:', x.decode(pattern))\n"
    "plt.bar(x.centres, pattern, width=0.03); plt.xlabel('x'); plt.ylabel('activation');",
    "md:## A graph: y = x^2, z = y + noise\nFactor tables are the soft co-activation counts of samples.",
    "rng = np.random.default_rng(0)\n"
    "y = fgkin.PopulationCode('y', 0.0, 1.0, 21)\n"
    "z = fgkin.PopulationCode('z', -0.2, 1.2, 29)\n"
    "xs = rng.uniform(0, 1, 5000)\n"
    "ys = xs**2\n"
    "zs = np.clip(ys + rng.normal(0, 0.03, xs.size), -0.2, 1.2)\n"
    "g = fgkin.FactorGraph([x, y, z])\n"
    "g.add_factor(['x', 'y'], x.encode(xs).T @ y.encode(ys) + 1e-6, name='square')\n"
    "g.add_factor(['y', 'z'], y.encode(ys).T @ z.encode(zs) + 1e-6, name='noise')\n"
    "print(g, 'tree:', g.is_tree())",
    "md:## Query: given z = 0.5, what is x?",
    "bp = fgkin.infer(g, {'z': z.encode([0.5])[0]})\n"
    "ex = fgkin.infer(g, {'z': z.encode([0.5])[0]}, method='exact')\n"
    "print('x estimate:', x.decode(bp.marginals['x']), ' (sqrt(0.5) =', np.sqrt(0.5), ')')\n"
    "print('max |BP - exact|:', max(np.abs(bp.marginals[v] - ex.marginals[v]).max() for v in 'xyz'))\n"
    "print('log Z  BP:', bp.log_z, ' exact:', ex.log_z)",
    "fig, axes = plt.subplots(1, 3, figsize=(10, 2.5))\n"
    "for ax, v in zip(axes, [x, y, z]):\n"
    "    ax.plot(v.centres, bp.marginals[v.name], 'o-', label='BP')\n"
    "    ax.plot(v.centres, ex.marginals[v.name], 'x', label='exact')\n"
    "    ax.set_title(v.name)\n"
    "axes[0].legend();",
    "md:## Batched queries\nB evidence sets in one call, answered in parallel.",
    "zq = np.linspace(0.05, 0.95, 200)\n"
    "res = fgkin.infer(g, {'z': z.encode(zq)}, query=['x'])\n"
    "plt.plot(zq, x.decode(res.marginals['x']), label='BP'); plt.plot(zq, np.sqrt(zq), '--', label='sqrt(z)')\n"
    "plt.xlabel('z'); plt.ylabel('x'); plt.legend();",
    "md:## MAP and loopy graphs\nMax-product gives the most probable joint state; on a loopy graph BP "
    "iterates and reports whether it converged.",
    "m = fgkin.infer(g, {'z': 10}, mode='max')\nprint(m.map_state)\n"
    "cyc = fgkin.FactorGraph()\n"
    "for n in 'abc':\n    cyc.add_variable(n, 3)\n"
    "for u, v in ['ab', 'bc', 'ca']:\n    cyc.add_factor([u, v], rng.random((3, 3)) + 0.2)\n"
    "r = fgkin.infer(cyc, damping=0.2)\n"
    "print('tree:', cyc.is_tree(), ' converged:', r.converged, ' iterations:', r.iterations)\n"
    "print('BP  ', r.marginals['a'])\nprint('exact', fgkin.infer(cyc, method='exact').marginals['a'])",
]

if __name__ == "__main__":
    build("01_factor_graphs.ipynb", NB01)
