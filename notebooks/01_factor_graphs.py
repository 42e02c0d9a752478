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
# # 1. Factor graphs, population codes and belief propagation
#
# We build a small graph over two continuous quantities coded by populations of neurons, run belief
# propagation, and check it against exact inference. The quantities here are abstract numbers without
# units.

# %%
import tempfile
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import fgkin

# %% [markdown]
# ## A population code
# A value in `[low, high]` becomes a sparse activation pattern over K Gaussian tuning curves; `decode`
# turns beliefs back into a value.

# %%
x = fgkin.PopulationCode("x", 0.0, 1.0, 21)
pattern = x.encode([0.37])[0]
print("active neurons:", np.count_nonzero(pattern), " decoded:", x.decode(pattern))
fig, ax = plt.subplots(figsize=(6, 2.5))
ax.bar(x.centres, pattern, width=0.03)
ax.set_xlabel("preferred value of the neuron, x (unitless)")
ax.set_ylabel("activation (sums to 1)")
ax.set_title("code of x = 0.37")
plt.show()

# %% [markdown]
# ## A graph: y = x², z = y + noise
# Factor tables are the soft co-activation counts of samples.

# %%
rng = np.random.default_rng(0)
y = fgkin.PopulationCode("y", 0.0, 1.0, 21)
z = fgkin.PopulationCode("z", -0.2, 1.2, 29)
xs = rng.uniform(0, 1, 5000)
ys = xs**2
zs = np.clip(ys + rng.normal(0, 0.03, xs.size), -0.2, 1.2)
g = fgkin.FactorGraph([x, y, z])
g.add_factor(["x", "y"], x.encode(xs).T @ y.encode(ys) + 1e-6, name="square")
g.add_factor(["y", "z"], y.encode(ys).T @ z.encode(zs) + 1e-6, name="noise")
print(g, "tree:", g.is_tree())

# %% [markdown]
# ## Query: given z = 0.5, what is x?

# %%
bp = fgkin.infer(g, {"z": z.encode([0.5])[0]})
ex = fgkin.infer(g, {"z": z.encode([0.5])[0]}, method="exact")
print("x estimate:", x.decode(bp.marginals["x"]), " (sqrt(0.5) =", np.sqrt(0.5), ")")
print("max |BP - exact|:", max(np.abs(bp.marginals[v] - ex.marginals[v]).max() for v in "xyz"))
print("log Z  BP:", bp.log_z, " exact:", ex.log_z)

# %%
fig, axes = plt.subplots(1, 3, figsize=(10, 2.8), sharey=True)
for ax, v in zip(axes, [x, y, z]):
    ax.plot(v.centres, bp.marginals[v.name], "o-", label="BP")
    ax.plot(v.centres, ex.marginals[v.name], "x", label="exact")
    ax.set_xlabel(f"neuron's preferred {v.name} (unitless)")
axes[0].set_ylabel("posterior probability")
axes[0].legend()
fig.suptitle("marginals given z = 0.5")
plt.show()

# %% [markdown]
# ## Batched queries
# B evidence sets in one call, answered in parallel.

# %%
zq = np.linspace(0.05, 0.95, 200)
res = fgkin.infer(g, {"z": z.encode(zq)}, query=["x"])
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.plot(zq, x.decode(res.marginals["x"]), label="BP")
ax.plot(zq, np.sqrt(zq), "--", label="sqrt(z)")
ax.set_xlabel("evidence z (unitless)")
ax.set_ylabel("decoded x (unitless)")
ax.legend()
plt.show()

# %% [markdown]
# ## MAP and loopy graphs
# Max-product gives the most probable joint state; on a loopy graph BP iterates and reports whether it
# converged.

# %%
m = fgkin.infer(g, {"z": 10}, mode="max")
print(m.map_state)
cyc = fgkin.FactorGraph()
for n in "abc":
    cyc.add_variable(n, 3)
for u, v in ["ab", "bc", "ca"]:
    cyc.add_factor([u, v], rng.random((3, 3)) + 0.2)
with warnings.catch_warnings(record=True) as caught:   # explicit loopy BP warns that it is approximate
    warnings.simplefilter("always")
    r = fgkin.infer(cyc, method="bp", damping=0.2)
print("tree:", cyc.is_tree(), " converged:", r.converged, " iterations:", r.iterations, " exact:", r.exact)
print("warned:", [str(w.message)[:70] for w in caught])
print("BP  ", r.marginals["a"])
auto = fgkin.infer(cyc)   # the default, method="auto", runs exact inference where it fits
print("auto", auto.marginals["a"], "ran", auto.method)

# %% [markdown]
# ## Saving the graph
# `fgkin.save` writes the graph (variables with their codes and labels, factors) to one file; `fgkin.load`
# reads it back exactly. `fgkin.write_fg(g, path, name_map=True)` exports it to libDAI's format.

# %%
path = fgkin.save(g, Path(tempfile.mkdtemp()) / "square.fgz")
h = fgkin.load(path)
print(h, "same tables:", all(np.array_equal(a.values, b.values) for a, b in zip(g.factors, h.factors)))
