# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 2. Learning: MLE from population codes, EM, BIC and SOM

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import fgkin

# %% [markdown]
# ## Learn a factor from noisy samples of y = sin(x)
# x is an angle in radians; y = sin(x) has no unit. The table is the soft co-activation count of the two
# population codes over the samples.

# %%
rng = np.random.default_rng(0)
xs = rng.uniform(0, np.pi, 20000)
ys = np.clip(np.sin(xs) + rng.normal(0, 0.03, xs.size), -0.2, 1.2)
df = pd.DataFrame({"x": xs, "y": ys})
x = fgkin.PopulationCode("x", 0, np.pi, 30)
y = fgkin.PopulationCode("y", -0.2, 1.2, 30)
f = fgkin.learn_factor([x, y], df, pseudo_count=1e-6)
fig, ax = plt.subplots(figsize=(5, 3.5))
im = ax.imshow(f.values.T, origin="lower", aspect="auto", extent=[0, np.pi, -0.2, 1.2])
fig.colorbar(im, ax=ax, label="soft count")
ax.set_xlabel("x (rad)")
ax.set_ylabel("y = sin x (unitless)")
ax.set_title("learned table")
plt.show()

# %% [markdown]
# ## Query it both ways

# %%
g = fgkin.FactorGraph([x, y])
g.add_factor(f)
q = np.linspace(0.1, 3.0, 60)
fwd = y.decode(fgkin.infer(g, {"x": x.encode(q)}).marginals["y"])
inv = fgkin.infer(g, {"y": y.encode([0.5])[0]}).marginals["x"]
fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
ax[0].plot(q, fwd, ".", label="BP")
ax[0].plot(q, np.sin(q), label="sin x")
ax[0].set_xlabel("x (rad)")
ax[0].set_ylabel("decoded y (unitless)")
ax[0].legend()
ax[1].plot(x.centres, inv)
ax[1].axvline(np.arcsin(0.5), color="k", ls=":")
ax[1].axvline(np.pi - np.arcsin(0.5), color="k", ls=":")
ax[1].set_xlabel("x (rad)")
ax[1].set_ylabel("P(x | y = 0.5)")
ax[1].set_title("both solutions")
plt.show()

# %% [markdown]
# ## EM with hidden values
# A two-variable Bayesian network, 40% of one column hidden. `progress=True` shows a progress bar (library
# calls show none unless asked).

# %%
a, b = fgkin.Variable("a", 3), fgkin.Variable("b", 2)
true_pa = np.array([0.5, 0.3, 0.2])
true_pb = np.array([[0.9, 0.1], [0.4, 0.6], [0.1, 0.9]])
sa = rng.choice(3, 3000, p=true_pa)
sb = (rng.random(3000) < true_pb[sa, 1]).astype(int)
data = pd.DataFrame({"a": sa.astype(float), "b": sb.astype(float)})
data.loc[rng.random(3000) < 0.4, "a"] = np.nan
model = fgkin.FactorGraph([a, b])
model.add_factor(["a"], np.ones(3))
model.add_factor(["a", "b"], rng.random((3, 2)) + 0.5)
groups = [fgkin.SharedGroup([(0, ["a"])], n_target=1), fgkin.SharedGroup([(1, ["b", "a"])], n_target=1)]
em = fgkin.EM(model, groups, max_iter=200, tol=1e-10, progress=True).fit(data)
print("iterations", em.n_iter_, "converged", em.converged_)
print(np.round(em.graph_.factors[1].values, 3))
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.plot(np.arange(1, em.n_iter_ + 1), em.log_likelihoods_, "o-")
ax.set_xlabel("EM iteration")
ax.set_ylabel("log-likelihood of the data (nats)")
plt.show()

# %% [markdown]
# ## How many neurons? BIC

# %%
best, table = fgkin.bic_n_neurons(ys[:300], [4, 6, 8, 12, 16, 24, 32, 48], -0.2, 1.2)
print("BIC picks", best, "neurons")
fgkin.plot_bic(table)
plt.show()

# %% [markdown]
# ## Tuning curves fitted by a SOM on skewed data

# %%
zv = np.clip(rng.lognormal(0, 0.6, 20000), 0, 8)
u = fgkin.PopulationCode("z", 0, 8, 15)
s = fgkin.fit_som(u, zv)


def rmse(c):
    return np.sqrt(np.mean((c.decode(c.encode(zv), "argmax") - zv) ** 2))


print(f"quantisation RMSE  uniform {rmse(u):.3f}  SOM {rmse(s):.3f}")
grid = np.linspace(0, 8, 400)
fig, ax = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
ax[0].plot(grid, u.responses(grid))
ax[0].set_title("uniform")
ax[0].set_ylabel("response")
ax[1].plot(grid, s.responses(grid))
ax[1].set_title("SOM-fitted")
ax[1].hist(zv, 80, density=True, alpha=0.3)
ax[1].set_ylabel("response / density")
ax[1].set_xlabel("z (unitless)")
plt.show()
