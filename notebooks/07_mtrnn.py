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
# # 7. A multiple-timescale recurrent network (MTRNN) learns Dimitri's combined gestures
#
# Section 3 of Tatsch et al.: Dimitri is shown three combined gestures, A = HP/PUSH/HP/HIT/HP,
# B = HP/TOUCH/HP/HIT/HP and C = HP/TOUCH/HP/PUSH/HP, with a cube at three places on the table;
# an MTRNN with fast (tau = 5) and slow (tau = 100) context units learns all nine, one learned
# slow initial state per sequence, and replays each from its initial state with the arm joints
# fed back and the neck angles (which track the cube) given by the environment.
#
# Here the demonstrations are simulated (`fgkin_robots.dimitri`) and, to stay within a minute,
# a small network learns the three centre sequences at 5 Hz. The paper-sized network on all nine
# is trained by `benchmarks/train_mtrnn.py` (about 2 minutes on one core; `--n-jobs 2`, about one
# minute on two).

# %%
import matplotlib.pyplot as plt
import numpy as np

from fgkin_robots.dimitri import ARM_JOINTS, dimitri_gesture_labels, dimitri_gestures
from fgkin_robots.mtrnn import MTRNN
from fgkin_robots.sequences import trajectory_nrmse

demos = dimitri_gestures(seed=0)
print(demos)

# %% [markdown]
# ## The nine demonstrations
# Arm joints (right arm: RR, RP, RY, RE; left arm: LR, LP, LY, LE) and the neck's pan and tilt.
# PUSH moves the cube, so the neck angles change during it; HIT alternates the hands.

# %%
labels = dimitri_gesture_labels()
fig, axes = plt.subplots(2, 3, figsize=(12, 5.5), sharex=True)
for col, s in enumerate((0, 3, 6)):
    t = demos.times[s]
    for j, name in enumerate(ARM_JOINTS):
        axes[0, col].plot(t, demos[s][:, j], label=name, color=plt.cm.tab10(j))
    for s2, style in ((s, "-"), (s + 1, "--"), (s + 2, ":")):
        axes[1, col].plot(demos.times[s2], demos[s2][:, 8], style, color="C0", label=f"pan, {labels[s2]}")
        axes[1, col].plot(demos.times[s2], demos[s2][:, 9], style, color="C3", label=f"tilt, {labels[s2]}")
    axes[0, col].set_title(f"sequence {labels[s][0]}")
    axes[1, col].set_xlabel("time (s)")
axes[0, 0].set_ylabel("arm joint angle (rad)")
axes[1, 0].set_ylabel("neck angle (rad)")
axes[0, 2].legend(fontsize=7, ncol=2)
axes[1, 2].legend(fontsize=6, ncol=2)
fig.tight_layout()

# %% [markdown]
# ## Training
# Every dimension is coded by 11 softmax units (110 inputs and outputs). Training is open loop,
# predicting 5 steps ahead from every demonstrated input; the gradient is back-propagation through
# time, written by hand in numba. Adam instead of the paper's momentum descent (85,000 epochs).
# `MTRNN(n_jobs=2)` would train on two cores, the sequences split between two threads (the same
# result up to the order of floating-point sums); this small network trains in seconds on one.

# %%
small = dimitri_gestures(seed=0, rate=5.0).subset([0, 3, 6], min_demos=2)
net = MTRNN(n_fast=16, n_slow=6, tau_fast=3.0, tau_slow=30.0, horizon=5, env_dims=("pan", "tilt"),
            learning_rate=4e-3, n_epochs=500, progress=True)
net.fit(small)

fig, ax = plt.subplots(figsize=(5, 3))
ax.semilogy(net.loss_curve_)
ax.set_xlabel("epoch")
ax.set_ylabel("KL loss, Eq. 8 (nats)")
ax.set_title("training curve")

# %% [markdown]
# ## Semi-closed-loop generation from the learned initial states
# The arm joints are fed back (the network's prediction becomes its next input, decoded and
# re-coded), the neck angles come from the demonstration.

# %%
fig, axes = plt.subplots(1, 3, figsize=(12, 3.2), sharey=True)
for s, ax in enumerate(axes):
    run = net.run({"sequence": s, "environment": "demo"})
    ref = small[s]
    t = small.times[s]
    for j in (0, 1, 3, 5):
        ax.plot(t, ref[:, j], color=plt.cm.tab10(j), lw=1, alpha=0.6)
        ax.plot(t, run["values"][:, j], "--", color=plt.cm.tab10(j), label=ARM_JOINTS[j])
    err = trajectory_nrmse(ref[:, :8], run["values"][:, :8])
    ax.set_title(f"{labels[3 * s]}: arm NRMSE {100 * err:.1f}%")
    ax.set_xlabel("time (s)")
axes[0].set_ylabel("joint angle (rad)")
axes[2].legend(fontsize=7, title="dashed: generated")
fig.tight_layout()

# %% [markdown]
# ## The functional hierarchy (Fig. 12)
# Slow units change slowly over the whole sequence and set which gesture comes next; fast units
# follow each primitive. The ratio in the titles is the mean absolute rate of change of the fast
# units' activations over that of the slow units', in the generation shown. The paper-sized network
# of the benchmark (trained with weight decay 0.5 on the connection weights, which keeps the slow
# units' drive small) reaches 6.0-7.7 on all nine sequences:
# `OMP_NUM_THREADS=1 python benchmarks/train_mtrnn.py --figure fig12.png`.

# %%
fig, axes = plt.subplots(2, 3, figsize=(12, 4.5), sharex="col")
for s in range(3):
    run = net.run(s)
    t = np.arange(run["fast"].shape[0]) / 5.0
    axes[0, s].plot(t, run["slow"])
    axes[1, s].plot(t, run["fast"][:, :10])
    axes[0, s].set_title(f"{labels[3 * s]}: fast/slow rate of change {net.rate_ratio(s):.1f}")
    axes[1, s].set_xlabel("time (s)")
axes[0, 0].set_ylabel("slow unit activation")
axes[1, 0].set_ylabel("fast unit activation")
fig.tight_layout()
