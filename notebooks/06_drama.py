# %% [markdown]
# # 6. DRAMA: learning a figure eight from demonstration, on a simulated arm with muscles
#
# Billard & Schaal (2001) learn arm trajectories with a hierarchy of neural modules: the demonstrated
# joint angles are segmented at starts, stops and changes of direction (TC), the premotor cortex (PM)
# relays the displacement of each segment, and the cerebellum, a DRAMA network of time-delayed
# associative connections, learns the sequence in one on-line pass with Hebbian rules. Reproduction runs
# the other way: the cerebellum rehearses the sequence, M1 and the spinal cord drive flexor/extensor
# muscle pairs, and a dynamic simulation of the arm moves. Here the arm is a 3-DOF human-like arm
# (shoulder flexion/extension SFE, abduction/adduction SAA, elbow EB) simulated with the project's
# rigid-body dynamics, and the data are synthetic figure-eight recordings at 100 Hz.

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

from fgkin_robots.drama import figure_eight
from fgkin_robots.drama.learner import DRAMA, paper_perturbations
from fgkin_robots.dynamics import HumanArm
from fgkin_robots.sequences import trajectory_nrmse

f = figure_eight(n_reps=6, seed=0)
demos = f.demos
print(demos)
print("amplitude factors:", np.round(f.amplitude, 2), " durations of the eights (s):", np.round(f.period, 2))

# %% [markdown]
# ## Segmentation (Fig. 2)
# The humeral rotation SHR only carries the small movements of the interaction torques and noise; the
# filter of Eq. 1 drops it. The vertical bars are the segmentation points found, the dots the known
# boundaries; below, the outputs of the TC neurons (the displacement of each segment, Eq. 5).

# %%
t0 = time.perf_counter()
model = DRAMA().fit(demos)
print(f"one pass over {sum(demos.lengths)} samples: {time.perf_counter() - t0:.3f} s")
s, x, t = model.segments_[0], demos[0], demos.times[0]
print("DOFs kept by Eq. 1:", [d for d, a in zip(demos.dims, model.active_) if a])
err = np.abs(s.times - f.boundaries[0]) / f.period[0]
print(f"largest boundary error: {100 * err.max():.1f}% of the movement")
fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
ax[0].plot(t, x[:, 0], label="SFE")
ax[0].plot(t, x[:, 1], label="SAA")
ax[0].plot(t, x[:, 3], label="EB")
ax[0].plot(t, x[:, 2], label="SHR (filtered out)", color="grey")
for tk in s.times:
    ax[0].axvline(tk, color="k", lw=0.8)
ax[0].plot(f.boundaries[0], np.interp(f.boundaries[0], t, x[:, 0]), "ko", ms=4, label="known boundaries")
ax[0].set_ylabel("joint angle (rad)")
ax[0].legend(fontsize=7, ncol=3)
names = ["SFE+", "SFE-", "SAA+", "SAA-", "SHR+", "SHR-", "EB+", "EB-"]
for c in (0, 1, 2, 3, 6, 7):
    ax[1].stem(s.times, s.tc[:, c], linefmt=f"C{c % 10}-", markerfmt=f"C{c % 10}o", basefmt=" ", label=names[c])
ax[1].set_ylabel("TC output (rad)")
ax[1].set_xlabel("time (s)")
ax[1].legend(fontsize=7, ncol=6)
fig.tight_layout()

# %% [markdown]
# ## The cerebellum's firing (Fig. 6)
# The first presentation recruits the feature nodes; from the second on, the same pattern fires in
# every repetition. The four nodes stand for the combined directions of (SFE, SAA): A(+,+), B(+,-),
# C(-,-), D(-,+), visited A B C D C B A (the paper's eight gave node1-node2-node3-node2). The firing
# rates grow with every recognition (Eq. 13).

# %%
for i, (fired, took) in enumerate(zip(model.firing_, model.recognised_)):
    print(f"presentation {i + 1}: nodes taking the points {took}, firing (recognised) {fired}")
r = model.firing_rates_
fig, ax = plt.subplots(figsize=(9, 3.5))
for c in r.columns[1:]:
    ax.plot(r["t"], r[c], label=c)
ax.set_xlabel("time over the six presentations (s)")
ax.set_ylabel("firing rate (a.u.)")
ax2 = ax.twinx()
off = 0.0
for s_, x_ in zip(model.segments_, demos):
    tt = np.arange(len(x_)) / 100.0
    sel = (tt >= s_.times[0]) & (tt <= s_.times[-1])
    ax2.plot(off + tt[sel] - s_.times[0], x_[sel, 0], color="k", lw=0.8)
    off += s_.times[-1] - s_.times[0] + 0.5
ax2.set_ylabel("SFE (rad)")
ax.legend(fontsize=7, loc="upper left")
fig.tight_layout()

# %% [markdown]
# ## Reproduction after one pass, and the torques (Figs. 4-5)
# The rehearsed sequence drives M1, the spinal motoneurons (Eq. 6) and the muscles (Eq. 7); the arm's
# trajectory is compared with the demonstrations and their mean.

# %%
rep = model.rehearse()
act = [0, 1, 3]
g = model.generate()
mean = demos.mean(len(g))
spread = [trajectory_nrmse(mean[:, act], d[:, act]) for d in demos.resample(len(g))]
drama_err = trajectory_nrmse(mean[:, act], g.iloc[:, 2:].to_numpy()[:, act])
print(f"NRMSE against the mean demonstration: DRAMA {drama_err:.3f}"
      f", demonstrations {np.mean(spread):.3f} (min {np.min(spread):.3f}, max {np.max(spread):.3f})")
fig, ax = plt.subplots(2, 3, figsize=(11, 5), sharex=True)
for k, j in enumerate(act):
    for d in demos.resample(len(g)):
        ax[0, k].plot(g["t"], d[:, j], color="0.75", lw=0.8)
    ax[0, k].plot(g["t"], mean[:, j], "k--", lw=1, label="mean demo")
    ax[0, k].plot(g["t"], g[demos.dims[j]], "C3", label="DRAMA (arm)")
    ax[0, k].set_title(demos.dims[j])
    ax[0, k].set_ylabel("angle (rad)")
    ax[1, k].plot(rep["t"][:-1], rep["torque"][:, k], "C0")
    ax[1, k].set_ylabel("muscle torque (N m)")
    ax[1, k].set_xlabel("time (s)")
ax[0, 0].legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ## Perturbations during rehearsal (Figs. 7-8)
# The paper pushes the hand with a vertical force of 200 N for 0.2 s and 1200 N for 0.7 s. Scaled to
# the simulated arm (the smaller force equals the arm's weight, the paper's 1:6 ratio and durations
# kept): 34 N and 206 N, downwards. The PID term of the PM feedback brings the arm back.

# %%
fig, ax = plt.subplots(2, 2, figsize=(10, 5), sharex=True)
for c, p in enumerate(paper_perturbations(HumanArm(), onset=1.0)):
    rp = model.rehearse(p)
    dev = np.abs(rp["q"][:, act] - rep["q"][:, act]) / np.ptp(rep["q"][:, act], axis=0)
    end = p.onset + p.duration
    bad = np.flatnonzero((dev.max(axis=1) > 0.05) & (rp["t"] >= end))
    rec = rp["t"][bad[-1] + 1] - end if len(bad) else 0.0
    print(f"{p}: largest deviation {np.abs(rp['q'][:, act] - rep['q'][:, act]).max():.2f} rad, "
          f"back within 5% {rec:.2f} s after the force ends")
    for k, (j, name) in enumerate(((0, "SFE"), (3, "EB"))):
        ax[k, c].plot(rep["t"], rep["q"][:, j], "k", label="unperturbed")
        ax[k, c].plot(rp["t"], rp["q"][:, j], "C3--", label="perturbed")
        ax[k, c].axvspan(p.onset, end, color="C1", alpha=0.2, label="force on")
        ax[k, c].set_ylabel(f"{name} (rad)")
    ax[0, c].set_title(f"{abs(p.force):.0f} N for {p.duration} s")
    ax[1, c].set_xlabel("time (s)")
ax[0, 0].legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ## The same arm in MuJoCo
# The arm's MJCF model is generated from the same parameters; under the same torques the two
# simulations agree to rounding. An image strip of the rehearsal is rendered offscreen where an
# OpenGL context is available (EGL on a headless machine).

# %%
try:
    from fgkin_robots.mujoco_backend import MujocoArm, can_render

    arm = HumanArm()
    mj = MujocoArm(arm, dt=model.dt)
    q_mj, _ = mj.simulate(rep["q"][0, act], np.zeros(3), rep["torque"])
    q_own, _ = arm.simulate(rep["q"][0, act], np.zeros(3), rep["torque"], model.dt)
    print(f"largest difference, MuJoCo vs built-in, same torques (open loop): {np.abs(q_mj - q_own).max():.2e} rad")
    ok, why = can_render()
    if ok:
        strip = mj.render_strip(rep["q"][:, act], n_frames=6, width=200, height=200)
        fig, ax = plt.subplots(figsize=(12, 2.3))
        ax.imshow(strip)
        ax.set_axis_off()
        ax.set_title("rehearsal of the figure eight (MuJoCo, 6 frames over 3 s)")
    else:
        print("offscreen rendering unavailable:", why)
except ImportError as e:
    print("MuJoCo not installed (pip install 'fgkin[sim]'):", e)
