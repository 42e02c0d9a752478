"""Train the paper's MTRNN (40 fast / 20 slow units, tau 5 / 100, 11 softmax units per dimension, l = 5)
on the 9 simulated Dimitri gesture sequences and print, per sequence, the arm-joint NRMSE of the
semi-closed-loop generation (arms fed back, neck angles from the demonstration) from its learned
initial state, the fully closed loop's, and the fast/slow rate-of-change ratio.

    OMP_NUM_THREADS=1 python benchmarks/train_mtrnn.py [--save weights.npz] [--n-jobs 2]

Schedule: the benchmark's (``fgkin_robots.mtrnn.learner.BENCHMARK_PARAMS``): Adam, 12,000 epochs at
learning rate 2e-3 from scratch, weight decay 0.5 on the connection weights, float32 (about 2 minutes
on a quiet 2-core machine, an epoch about 10 ms; far longer under load). ``--n-jobs 2`` trains on two
threads (the learner's ``n_jobs``: the sequences split in two shards).
``--weight-decay W`` and ``--dtype`` override them (the weight decay was chosen among 0.3, 0.5, 0.7 and
1.0 with this script); ``--warmup-epochs N --warmup-lr LR`` adds a first phase at another learning rate;
``--resume W.npz`` continues saved weights (``--epochs 0`` only evaluates them); ``--figure F.png``
draws Fig. 12 for the three centre sequences.
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from fgkin_robots.dimitri import ARM_JOINTS, dimitri_gesture_labels, dimitri_gestures  # noqa: E402
from fgkin_robots.mtrnn import MTRNN  # noqa: E402
from fgkin_robots.mtrnn.learner import BENCHMARK_PARAMS  # noqa: E402
from fgkin_robots.sequences import trajectory_nrmse  # noqa: E402

PAPER = dict(n_fast=40, n_slow=20, tau_fast=5.0, tau_slow=100.0, horizon=5, env_dims=("pan", "tilt"))


def train(demos, warmup_epochs=0, warmup_lr=1e-3, epochs=12000, lr=2e-3, seed=0, init=None, progress=False,
          **params):
    """The paper's network trained on ``demos``: a warm-up at ``warmup_lr``, then ``epochs`` at ``lr``
    (the optimiser state carries over); weight decay and float type as the benchmark's unless ``params``
    say otherwise."""
    t0 = time.perf_counter()
    bench = {k: BENCHMARK_PARAMS[k] for k in ("weight_decay", "dtype") if k in BENCHMARK_PARAMS}
    model = MTRNN(**{**PAPER, **bench, **params}, optimizer="adam", random_state=seed, progress=progress,
                  warm_start=True)
    if warmup_epochs:
        model.set_params(learning_rate=warmup_lr, n_epochs=warmup_epochs).fit(demos, init=init)
        init = None
    model.set_params(learning_rate=lr, n_epochs=epochs).fit(demos, init=init)
    model.train_seconds_ = time.perf_counter() - t0
    return model


def per_sequence_table(model, demos):
    """Rows (label, semi-closed arm NRMSE, closed arm NRMSE, rate ratio) for every training sequence."""
    arm = [demos.dims.index(j) for j in ARM_JOINTS]
    rows = []
    for s, label in enumerate(dimitri_gesture_labels()):
        ref = demos[s][:, arm]
        semi = model.run({"sequence": s, "environment": "demo"})["values"][:, arm]
        closed = model.run({"sequence": s, "environment": None})["values"][:, arm]
        rows.append((label, trajectory_nrmse(ref, semi), trajectory_nrmse(ref, closed), model.rate_ratio(s)))
    return rows


def figure(model, demos, path):
    """Fig. 12 of the paper for the three centre sequences: generated (dashed) and demonstrated arm
    joints, the slow units and 10 fast units."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = dimitri_gesture_labels()
    fig, axes = plt.subplots(3, 3, figsize=(13, 8), sharex="col")
    for col, s in enumerate((0, 3, 6)):
        run = model.run(s)
        t = demos.times[s]
        for j, name in enumerate(ARM_JOINTS):
            axes[0, col].plot(t, demos[s][:, j], color=plt.cm.tab10(j), lw=1, alpha=0.5)
            axes[0, col].plot(t, run["values"][:, j], "--", color=plt.cm.tab10(j), label=name)
        axes[1, col].plot(t, run["slow"][:, :10])
        axes[2, col].plot(t, run["fast"][:, :10])
        axes[0, col].set_title(f"{labels[s]} (fast/slow rate of change {model.rate_ratio(s):.1f})")
        axes[2, col].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("arm joint angle (rad)")
    axes[1, 0].set_ylabel("slow unit activation")
    axes[2, 0].set_ylabel("fast unit activation")
    axes[0, 2].legend(fontsize=7, ncol=2, title="dashed: generated")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warmup-epochs", type=int, default=0)
    ap.add_argument("--warmup-lr", type=float, default=1e-3)
    ap.add_argument("--epochs", type=int, default=12000, help="epochs (after the warm-up, if any)")
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0, help="data set seed")
    ap.add_argument("--init-seed", type=int, default=0)
    ap.add_argument("--save", default=None, help="write the trained weights (.npz)")
    ap.add_argument("--resume", default=None, help="continue from saved weights (.npz); --epochs 0 only evaluates")
    ap.add_argument("--weight-decay", type=float, default=BENCHMARK_PARAMS.get("weight_decay", 0.0))
    ap.add_argument("--dtype", default=BENCHMARK_PARAMS.get("dtype", "float64"), choices=["float64", "float32"])
    ap.add_argument("--figure", default=None, help="write a Fig. 12-style plot (.png) of the centre sequences")
    ap.add_argument("--n-jobs", type=int, default=None, help="training threads (the learner's n_jobs; default 1)")
    args = ap.parse_args(argv)
    demos = dimitri_gestures(seed=args.seed)
    model = train(demos, args.warmup_epochs if args.resume is None else 0, args.warmup_lr, args.epochs, args.lr,
                  args.init_seed, init=args.resume, progress=True, weight_decay=args.weight_decay, dtype=args.dtype,
                  n_jobs=args.n_jobs)
    print(f"trained {model.epochs_} epochs in {model.train_seconds_:.0f} s; final loss {model.loss_curve_[-1]:.1f} "
          f"nats (first {model.loss_curve_[0]:.1f})")
    if args.save:
        model.save_weights(args.save)
    if args.figure:
        figure(model, demos, args.figure)
    rows = per_sequence_table(model, demos)
    print(f"\n{'sequence':<10} {'arm NRMSE semi-closed':>22} {'arm NRMSE closed':>17} {'fast/slow rate':>15}")
    for label, semi, closed, ratio in rows:
        print(f"{label:<10} {100 * semi:>21.2f}% {100 * closed:>16.2f}% {ratio:>15.1f}")
    worst = max(r[1] for r in rows)
    print(f"\nworst semi-closed arm NRMSE {100 * worst:.2f}% (bar 5%); "
          f"smallest rate ratio {min(r[3] for r in rows):.1f} (bar 5)")


if __name__ == "__main__":
    main()
