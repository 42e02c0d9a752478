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
# # 3. Kinematics learned from motor babbling
# The omnidirectional robot and the 3-joint arm: babble, learn, and answer inverse-kinematics queries,
# compared with the analytic solution. Units: cm and cm/s, rad and rad/s, wheel commands in rpm.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import fgkin
from fgkin_robots import ArmIK, Omnibot, OmnibotIK, PlanarArm, average_holds, nrmse
from fgkin_robots.models import rows_in_range

# %%
bot = Omnibot()
train = bot.babble(60000, seed=0)
test = bot.babble(500, seed=1)
train.head()

# %%
fig, ax = plt.subplots(1, 2, figsize=(10, 4.5), sharey=True)
for a, K in zip(ax, (15, 50)):
    ik = OmnibotIK(n_states=K).fit(train)
    pred = ik.predict(test[["vx", "vy", "w"]])
    a.plot(test.m1, pred.m1, ".", ms=3)
    a.plot([-500, 500], [-500, 500], "k-", lw=0.8)
    a.set_title(f"K={K}: NRMSE m1 = {100 * nrmse(test.m1, pred.m1):.2f}%")
    a.set_xlabel("true m1 (rpm)")
ax[0].set_ylabel("estimated m1 (rpm)")
plt.show()

# %%
arm = PlanarArm()
train = arm.babble(100000, seed=0)
test = arm.babble(500, seed=1)
joints = list(arm.joints)
ik = ArmIK(n_states=50, structure="decoupled").fit(train)
pred = ik.predict(test[["x", "y", "alpha"]])
print("NRMSE % per joint:", np.round(100 * nrmse(test[joints].to_numpy(), pred.to_numpy()), 2))
fig, ax = plt.subplots(figsize=(4.5, 4.5))
ax.plot(test.theta1, pred.theta1, ".", ms=3)
ax.plot([-1.6, 1.6], [-1.6, 1.6], "k-", lw=0.8)
ax.set_xlabel("true theta1 (rad)")
ax.set_ylabel("estimated theta1 (rad)")
plt.show()

# %% [markdown]
# ## Refining on the learned forward model
# The BP answer has the resolution of the codes and is biased where the inverse bends sharply (near the
# stretched arm, theta2 -> 0). `refine=3` also learns the forward model of Fig. 7c from the same babbling
# and takes three Gauss-Newton steps that make it reproduce the queried pose (Jacobians by finite
# differences of the learned model; the analytic kinematics are not used).

# %%
fine = ArmIK(n_states=50, structure="decoupled", refine=3).fit(train)
pred_fine, info = fine.predict(test[["x", "y", "alpha"]], return_info=True)
print("NRMSE % per joint:", np.round(100 * nrmse(test[joints].to_numpy(), pred_fine.to_numpy()), 2))
print("median residual of the learned forward model:", np.median(info["residual"]))
fig, ax = plt.subplots(figsize=(4.5, 4.5))
ax.plot(test.theta2, pred.theta2, ".", ms=3, label="BP")
ax.plot(test.theta2, pred_fine.theta2, ".", ms=3, label="BP + learned FK")
ax.plot([0, 2.9], [0, 2.9], "k-", lw=0.8)
ax.set_xlabel("true theta2 (rad)")
ax.set_ylabel("estimated theta2 (rad)")
ax.legend()
plt.show()

# %% [markdown]
# ## Saving the learned model
# A fitted model is saved to one file (a zip of arrays and a JSON manifest, no pickle) and loads back
# predicting exactly the same.

# %%
path = fgkin.save(fine, Path(tempfile.mkdtemp()) / "arm_ik.fgz")
again = fgkin.load(path)
same = np.array_equal(again.predict(test[["x", "y", "alpha"]]).to_numpy(), pred_fine.to_numpy())
print(f"{path.stat().st_size / 1e6:.1f} MB, same predictions: {same}")

# %% [markdown]
# ## Noise in the babbling
# Gaussian noise on the measured poses, as a fraction of each range.

# %%
errs = []
levels = [0.0, 0.05, 0.10, 0.15]
for s in levels:
    m = ArmIK(n_states=30, structure="decoupled").fit(arm.babble(60000, seed=0, noise=s))
    errs.append(100 * nrmse(test[joints].to_numpy(), m.predict(test[["x", "y", "alpha"]]).to_numpy()))
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.plot([100 * s for s in levels], errs, "o-")
ax.set_xlabel("noise on the measured pose (% of range)")
ax.set_ylabel("NRMSE (% of the joint's range)")
ax.legend(arm.joints)
plt.show()

# %% [markdown]
# ## Averaging held commands (the paper's filtering)
# Noise on the measured pose is noise on the inverse model's inputs, so the model learns a shrunk inverse.
# The paper holds each command and averages the middle of its measured motion: with 100 samples per
# command the noise on the averages is 7x smaller. The input width is chosen on a validation split.

# %%
for s in (0.0, 0.15):
    held = average_holds(arm.babble(8000 * 100, hold=100, noise=s, seed=2), 100, arm.joints)
    m = ArmIK(n_states=30, structure="decoupled", pose_width_factor=(0.4, 0.6, 0.8)).fit(held)
    inside = rows_in_range(m.model_.codes_, test, arm.pose)  # queries inside the babbled range
    q = test[inside]
    e = 100 * nrmse(q[joints].to_numpy(), m.predict(q[["x", "y", "alpha"]]).to_numpy())
    print(f"noise {s:.0%}: {len(held)} averaged commands, width {m.model_.width_factor_}, NRMSE % {np.round(e, 2)}")
