"""Writes the tutorial notebooks from plain cell lists (run: python notebooks/_build.py)."""

from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).parent


def build(name, cells):
    nb = nbf.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbf.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else nbf.v4.new_code_cell(c)
                for c in cells]
    for i, cell in enumerate(nb.cells):   # stable ids: rebuilding leaves unchanged notebooks unchanged
        cell["id"] = f"cell-{i:02d}"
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

NB02 = [
    "md:# 2. Learning: MLE from population codes, EM, BIC and SOM",
    "import numpy as np, pandas as pd\nimport matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
    "import fgkin",
    "md:## Learn a factor from noisy samples of y = sin(x)\nThe table is the soft co-activation count of the "
    "two population codes over the samples.",
    "rng = np.random.default_rng(0)\n"
    "xs = rng.uniform(0, np.pi, 20000)\n"
    "ys = np.clip(np.sin(xs) + rng.normal(0, 0.03, xs.size), -0.2, 1.2)\n"
    "df = pd.DataFrame({'x': xs, 'y': ys})\n"
    "x = fgkin.PopulationCode('x', 0, np.pi, 30)\ny = fgkin.PopulationCode('y', -0.2, 1.2, 30)\n"
    "f = fgkin.learn_factor([x, y], df, pseudo_count=1e-6)\n"
    "plt.imshow(f.values.T, origin='lower', aspect='auto', extent=[0, np.pi, -0.2, 1.2]); "
    "plt.xlabel('x'); plt.ylabel('y'); plt.title('learned table');",
    "md:## Query it both ways",
    "g = fgkin.FactorGraph([x, y]); g.add_factor(f)\n"
    "q = np.linspace(0.1, 3.0, 60)\n"
    "fwd = y.decode(fgkin.infer(g, {'x': x.encode(q)}).marginals['y'])\n"
    "inv = fgkin.infer(g, {'y': y.encode([0.5])[0]}).marginals['x']\n"
    "fig, ax = plt.subplots(1, 2, figsize=(9, 3))\n"
    "ax[0].plot(q, fwd, '.', label='BP'); ax[0].plot(q, np.sin(q), label='sin x'); ax[0].legend()\n"
    "ax[1].plot(x.centres, inv); ax[1].axvline(np.arcsin(0.5)); ax[1].axvline(np.pi - np.arcsin(0.5))\n"
    "ax[1].set_title('P(x | y = 0.5): both solutions');",
    "md:## EM with hidden values\nA two-variable Bayesian network, 40% of one column hidden.",
    "a, b = fgkin.Variable('a', 3), fgkin.Variable('b', 2)\n"
    "true_pa = np.array([0.5, 0.3, 0.2]); true_pb = np.array([[0.9, 0.1], [0.4, 0.6], [0.1, 0.9]])\n"
    "sa = rng.choice(3, 3000, p=true_pa); sb = (rng.random(3000) < true_pb[sa, 1]).astype(int)\n"
    "data = pd.DataFrame({'a': sa.astype(float), 'b': sb.astype(float)})\n"
    "data.loc[rng.random(3000) < 0.4, 'a'] = np.nan\n"
    "model = fgkin.FactorGraph([a, b]); model.add_factor(['a'], np.ones(3)); model.add_factor(['a', 'b'], "
    "rng.random((3, 2)) + 0.5)\n"
    "groups = [fgkin.SharedGroup([(0, ['a'])], n_target=1), fgkin.SharedGroup([(1, ['b', 'a'])], n_target=1)]\n"
    "em = fgkin.EM(model, groups, max_iter=200, tol=1e-10, progress=False).fit(data)\n"
    "print('iterations', em.n_iter_, 'converged', em.converged_)\n"
    "print(np.round(em.graph_.factors[1].values, 3))\n"
    "plt.plot(em.log_likelihoods_, 'o-'); plt.xlabel('iteration'); plt.ylabel('log-likelihood');",
    "md:## How many neurons? BIC",
    "best, table = fgkin.bic_n_neurons(ys[:300], [4, 6, 8, 12, 16, 24, 32, 48], -0.2, 1.2)\n"
    "print('BIC picks', best, 'neurons'); fgkin.plot_bic(table);",
    "md:## Tuning curves fitted by a SOM on skewed data",
    "z = np.clip(rng.lognormal(0, 0.6, 20000), 0, 8)\n"
    "u = fgkin.PopulationCode('z', 0, 8, 15); s = fgkin.fit_som(u, z)\n"
    "rmse = lambda c: np.sqrt(np.mean((c.decode(c.encode(z), 'argmax') - z) ** 2))\n"
    "print('quantisation RMSE  uniform %.3f  SOM %.3f' % (rmse(u), rmse(s)))\n"
    "grid = np.linspace(0, 8, 400)\n"
    "fig, ax = plt.subplots(2, 1, figsize=(7, 4), sharex=True)\n"
    "ax[0].plot(grid, u.responses(grid)); ax[0].set_title('uniform')\n"
    "ax[1].plot(grid, s.responses(grid)); ax[1].set_title('SOM-fitted'); ax[1].hist(z, 80, density=True, alpha=0.3);",
]

NB03 = [
    "md:# 3. Kinematics learned from motor babbling\nThe omnidirectional robot and the 3-joint arm: babble, "
    "learn, and answer inverse-kinematics queries, compared with the analytic solution.",
    "import numpy as np\nimport matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
    "from fgkin_robots import Omnibot, PlanarArm, OmnibotIK, ArmIK, nrmse",
    "bot = Omnibot()\ntrain = bot.babble(60000, seed=0)\ntest = bot.babble(500, seed=1)\ntrain.head()",
    "fig, ax = plt.subplots(1, 2, figsize=(9, 4))\n"
    "for a, K in zip(ax, (15, 50)):\n"
    "    ik = OmnibotIK(n_states=K).fit(train)\n"
    "    pred = ik.predict(test[['vx', 'vy', 'w']])\n"
    "    a.plot(test.m1, pred.m1, '.', ms=3); a.plot([-500, 500], [-500, 500], 'k-')\n"
    "    a.set_title(f'K={K}: NRMSE m1 = {100 * nrmse(test.m1, pred.m1):.2f}%'); a.set_xlabel('true m1 (rpm)')",
    "arm = PlanarArm()\ntrain = arm.babble(100000, seed=0)\ntest = arm.babble(500, seed=1)\n"
    "ik = ArmIK(n_states=50, structure='decoupled').fit(train)\npred = ik.predict(test[['x', 'y', 'alpha']])\n"
    "print('NRMSE % per joint:', np.round(100 * nrmse(test[list(arm.joints)].to_numpy(), pred.to_numpy()), 2))\n"
    "plt.plot(test.theta1, pred.theta1, '.', ms=3); plt.plot([-1.6, 1.6], [-1.6, 1.6], 'k-'); "
    "plt.xlabel('true theta1'); plt.ylabel('estimated');",
    "md:## Refining on the learned forward model\n"
    "The BP answer has the resolution of the codes and is biased where the inverse bends sharply (near the "
    "stretched arm, theta2 -> 0). `refine=3` also learns the forward model of Fig. 7c from the same babbling and "
    "takes three Gauss-Newton steps that make it reproduce the queried pose (Jacobians by finite differences of "
    "the learned model; the analytic kinematics are not used).",
    "fine = ArmIK(n_states=50, structure='decoupled', refine=3).fit(train)\n"
    "pred_fine = fine.predict(test[['x', 'y', 'alpha']])\n"
    "print('NRMSE % per joint:', np.round(100 * nrmse(test[list(arm.joints)].to_numpy(), pred_fine.to_numpy()), 2))\n"
    "print('median residual of the learned forward model:', np.median(fine.residual_))\n"
    "plt.plot(test.theta2, pred.theta2, '.', ms=3, label='BP'); "
    "plt.plot(test.theta2, pred_fine.theta2, '.', ms=3, label='BP + learned FK')\n"
    "plt.plot([0, 2.9], [0, 2.9], 'k-'); plt.xlabel('true theta2'); plt.ylabel('estimated'); plt.legend();",
    "md:## Noise in the babbling\nGaussian noise on the measured poses, as a fraction of each range.",
    "errs = []\nlevels = [0.0, 0.05, 0.10, 0.15]\n"
    "for s in levels:\n"
    "    m = ArmIK(n_states=30, structure='decoupled').fit(arm.babble(60000, seed=0, noise=s))\n"
    "    errs.append(100 * nrmse(test[list(arm.joints)].to_numpy(), m.predict(test[['x', 'y', 'alpha']]).to_numpy()))\n"
    "plt.plot([100 * s for s in levels], errs, 'o-'); plt.xlabel('noise (% of range)'); "
    "plt.ylabel('NRMSE (%)'); plt.legend(arm.joints);",
    "md:## Averaging held commands (the paper's filtering)\n"
    "Noise on the measured pose is noise on the inverse model's inputs, so the model learns a shrunk inverse. "
    "The paper holds each command and averages the middle of its measured motion: with 100 samples per command "
    "the noise on the averages is 7x smaller. The input width is chosen on a validation split.",
    "from fgkin_robots import average_holds\nfrom fgkin_robots.models import rows_in_range\n"
    "for s in (0.0, 0.15):\n"
    "    held = average_holds(arm.babble(8000 * 100, hold=100, noise=s, seed=2), 100, arm.joints)\n"
    "    m = ArmIK(n_states=30, structure='decoupled', pose_width_factor=(0.4, 0.6, 0.8)).fit(held)\n"
    "    inside = rows_in_range(m.model_.codes_, test, arm.pose)   # queries inside the babbled range\n"
    "    q = test[inside]\n"
    "    e = 100 * nrmse(q[list(arm.joints)].to_numpy(), m.predict(q[['x', 'y', 'alpha']]).to_numpy())\n"
    "    print(f'noise {s:.0%}: {len(held)} averaged commands, width {m.model_.width_factor_}, '\n"
    "          f'NRMSE % {np.round(e, 2)}')",
]

NB04 = [
    "md:# 4. The Markov-chain inverse kinematics (Algorithm 1) and trajectory following\n"
    "The chain theta1 -> theta2 -> theta3 with the desired pose Z = (x, y, alpha) as evidence (Fig. 8).",
    "import numpy as np\nimport matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\n"
    "from fgkin_robots import PlanarArm, ArmIK, ArmFK, nrmse\n"
    "from fgkin_robots.markov import MarkovChainIK\n"
    "from fgkin_robots.trajectory import rectangle, follow_path, tracking_error, plot_path",
    "arm = PlanarArm()\ntrain = arm.babble(100000, seed=0)\ntest = arm.babble(500, seed=1)\n"
    "ik = ArmIK(n_states=25, structure='markov').fit(train)\npred = ik.predict(test[['x', 'y', 'alpha']])\n"
    "print('NRMSE % per joint:', np.round(100 * nrmse(test[list(arm.joints)].to_numpy(), pred.to_numpy()), 2))\n"
    "print('Algorithm 1 iterations: median', np.median(ik.n_iter_), ' max', ik.n_iter_.max())",
    "md:## The iterations converging\nKL divergence between consecutive beliefs after 1, 2, ... iterations.",
    "chain = ik.model_\nkl = []\nfor n in range(1, 8):\n"
    "    chain.max_iter, chain.threshold = n, 0.0\n    chain.predict(test[['x', 'y', 'alpha']][:100])\n"
    "    kl.append(np.median(chain.divergence_))\n"
    "chain.max_iter, chain.threshold = 20, 1e-6\n"
    "plt.semilogy(range(1, 8), kl, 'o-'); plt.xlabel('iteration'); plt.ylabel('median KL divergence');",
    "md:## The rectangle (Fig. 15a)",
    "fk = ArmFK(n_states=50, width_factor=0.4, output_width_factor=1.0).fit(train)\n"
    "path = follow_path(ik, rectangle(), learned_fk=fk, arm=arm)\nprint(tracking_error(path))\n"
    "plot_path(path, title='rectangle');",
]

if __name__ == "__main__":
    build("01_factor_graphs.ipynb", NB01)
    build("02_learning.ipynb", NB02)
    build("03_kinematics.ipynb", NB03)
    build("04_markov_chain_ik.ipynb", NB04)
