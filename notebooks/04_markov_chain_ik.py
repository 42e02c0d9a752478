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
# # 4. The Markov-chain inverse kinematics (Algorithm 1) and trajectory following
# The chain theta1 -> theta2 -> theta3 with the desired pose Z = (x, y, alpha) as evidence (Fig. 8).
# Angles in rad, lengths in cm.

# %%
import matplotlib.pyplot as plt
import numpy as np

from fgkin_robots import ArmFK, ArmIK, PlanarArm, nrmse
from fgkin_robots.trajectory import follow_path, plot_path, rectangle, tracking_error

# %%
arm = PlanarArm()
train = arm.babble(100000, seed=0)
test = arm.babble(500, seed=1)
ik = ArmIK(n_states=25, structure="markov").fit(train)
pred, info = ik.predict(test[["x", "y", "alpha"]], return_info=True)
print("NRMSE % per joint:", np.round(100 * nrmse(test[list(arm.joints)].to_numpy(), pred.to_numpy()), 2))
print("Algorithm 1 iterations: median", np.median(info["n_iter"]), " max", info["n_iter"].max())

# %% [markdown]
# ## The iterations converging
# KL divergence between consecutive beliefs after 1, 2, ... iterations.

# %%
chain = ik.model_
kl = []
for n in range(1, 8):
    chain.set_params(max_iter=n, tol=0.0)
    kl.append(np.median(chain.predict(test[["x", "y", "alpha"]][:100], return_info=True)[1]["divergence"]))
chain.set_params(max_iter=20, tol=1e-6)
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.semilogy(range(1, 8), kl, "o-")
ax.set_xlabel("iteration of Algorithm 1")
ax.set_ylabel("median KL divergence (nats)")
plt.show()

# %% [markdown]
# ## The rectangle (Fig. 15a)

# %%
fk = ArmFK(n_states=50, width_factor=0.4, output_width_factor=1.0).fit(train)
path = follow_path(ik, rectangle(), learned_fk=fk, arm=arm)
print(tracking_error(path))
fig, ax = plt.subplots(figsize=(5, 5))
plot_path(path, ax=ax, title="rectangle")
plt.show()
