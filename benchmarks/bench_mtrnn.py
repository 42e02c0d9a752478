"""One training epoch of the paper's MTRNN over the 9 Dimitri sequences: the numba BPTT against the
same network in PyTorch (CPU, autograd), side by side in one run.

Epoch = loss and gradient of the open-loop l = 5 step-ahead training loss (Fig. 11A) over all 9
sequences (40 fast / 20 slow units, 110 coded inputs and outputs, neck angles environment-given),
plus one Adam update, in float64 and in float32 (each implementation against the others in the same
float type). Every implementation is first checked to give the same loss and gradient as the float64
numba kernel (relative difference printed). Three PyTorch versions, all batched
over the 9 sequences (padded to the longest, masked):

- ``torch step loop``: the straightforward port, time steps and the l - 1 branch steps in Python
  loops;
- ``torch vectorised``: the teacher-forced chain in a Python loop, then every branch of all
  sequences advanced together (l - 1 batched steps);
- ``torch hoisted``: as ``vectorised``, with the input and output layers of the teacher-forced chain
  taken out of the time loop (one matrix product each over all time steps; the loop keeps only the
  recurrence) -- the fastest eager formulation we found;
- ``torch compiled``: ``torch.compile`` (default mode, inductor, CPU) of ``hoisted``'s whole loss: Dynamo
  unrolls the time loop into one graph, inductor fuses the element-wise work into generated C++ loops,
  and the backward pass is compiled with it. It needs a C++ compiler (gcc here) and compiles for
  minutes on this 2-core machine (printed; inductor caches the result on disk, so later runs are
  quicker); ``--no-compile`` leaves it out. It is the fastest PyTorch formulation, the strongest peer:
  its ratio is printed beside eager PyTorch's. The issue's 5x bar ("the same network in PyTorch on
  CPU", with a public eager PyTorch MTRNN as its reference) is read against eager PyTorch.

The implementations are timed in turn, round after round (paired under the same machine load);
the table gives medians of the wall-clock time and, with one thread, of the process CPU time (less
distorted by other processes on a shared machine). The speed-up is against each, and the last two lines
against the fastest eager formulation and the fastest of all.

    python benchmarks/bench_mtrnn.py [--repeat 7] [--threads 1 2] [--no-loop] [--no-compile]

Each thread count runs in its own process, with BLAS (numpy/numba and PyTorch's) and PyTorch's
intra-op pool pinned to it; PyTorch's default is one thread per core (printed in the header), so the
run at that count is PyTorch as it comes. The numba epoch runs as ``MTRNN(n_jobs=threads)`` trains
(:class:`fgkin_robots.mtrnn.shards.ShardedBatch`): with more than one thread the sequences split into that
many shards of about equal work, one thread each, BLAS at one thread. Needs the ``[bench]`` extra
(torch). The first numba call (compilation, or loading numba's cache) is reported apart.
"""

import argparse
import os
import subprocess
import sys
import time

if __name__ == "__main__" and "--worker" in sys.argv:  # pin BLAS before numpy loads it
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = sys.argv[sys.argv.index("--worker") + 1]

import numpy as np  # noqa: E402

T0 = time.perf_counter()
from fgkin_robots.dimitri import dimitri_gestures  # noqa: E402
from fgkin_robots.mtrnn import coding  # noqa: E402
from fgkin_robots.mtrnn.network import Layout, init_params, loss_and_grad, make_batch, open_loop_nodes  # noqa: E402
from fgkin_robots.mtrnn.shards import ShardedBatch  # noqa: E402

IMPORT_S = time.perf_counter() - T0


def setup(horizon=5):
    demos = dimitri_gestures(seed=0)
    x = np.concatenate(demos.trajectories)
    lo, hi = coding.coding_range(x)
    logX = coding.log_encode(coding.to_coded(x, lo, hi), 11, coding.SIGMA)
    lay = Layout(10, 11, 40, 20, 9)
    theta = init_params(lay, np.random.default_rng(0))
    theta += np.random.default_rng(1).normal(0, 0.2, theta.size)  # a network that is not near zero
    tau = np.concatenate([np.full(40, 5.0), np.full(20, 100.0)])
    closed = np.array([1] * 8 + [0] * 2, np.uint8)
    nodes = open_loop_nodes(demos.lengths, horizon)
    return demos, lay, theta, tau, closed, logX, nodes


class TorchMTRNN:
    """The same network and loss in PyTorch (float64 or float32)."""

    def __init__(self, torch, lay, theta, tau, closed, logX, lengths, horizon, dtype="float64"):
        self.t = torch
        self.dt = dt = getattr(torch, dtype)
        self.lay, self.horizon = lay, horizon
        p = lay.unpack(theta)
        self.params = {k: torch.tensor(v.copy(), dtype=dt, requires_grad=True) for k, v in p.items()}
        self.tau = torch.tensor(tau, dtype=dt)
        self.refs = torch.tensor(coding.reference_points(lay.n_reference), dtype=dt)
        self.closed = torch.tensor(closed.astype(bool))
        S, Tm, n_io = len(lengths), max(lengths), lay.n_io
        lx = np.zeros((S, Tm, n_io))
        mask = np.zeros((S, Tm))
        o = 0
        for s, T in enumerate(lengths):
            lx[s, :T] = logX[o:o + T]
            lx[s, T:] = logX[o + T - 1]
            mask[s, :T] = 1
            o += T
        self.logX = torch.tensor(lx, dtype=dt)
        self.X = self.logX.exp()
        self.mask = torch.tensor(mask, dtype=dt)
        self.opt = torch.optim.Adam(list(self.params.values()), lr=1e-3)
        self._compiled = None

    def loss_compiled(self):
        if self._compiled is None:
            self._compiled = self.t.compile(self.loss_hoisted)
        return self._compiled()

    def _step(self, u, c, x):
        p, nf = self.params, self.lay.n_fast
        drive = c @ p["W"].T + p["b"]
        drive = drive + self.t.nn.functional.pad(x @ p["Win"].T, (0, self.lay.n_slow))
        u = (1 - 1 / self.tau) * u + drive / self.tau
        c = 1.7159 * self.t.tanh(0.667 * u)
        logy = (c[..., :nf] @ p["Wout"].T + p["bout"]).unflatten(-1, (self.lay.n_dims, self.lay.n_reference))
        return u, c, self.t.log_softmax(logy, dim=-1)

    def _feedback(self, logy, x_true):
        K = self.lay.n_reference
        v = (logy.exp() * self.refs).sum(-1, keepdim=True)
        code = self.t.softmax(-((self.refs - v) ** 2) / coding.SIGMA, dim=-1)
        xt = x_true.unflatten(-1, (self.lay.n_dims, K))
        return self.t.where(self.closed[:, None], code, xt).flatten(-2)

    def _kl(self, logy, t_idx, mask):
        X, lX = self.X[:, t_idx], self.logX[:, t_idx]
        return ((X * (lX - logy.flatten(-2))).sum(-1) * mask).sum()

    def _init_state(self):
        S = self.X.shape[0]
        u = self.t.cat([self.t.zeros(S, self.lay.n_fast, dtype=self.dt), self.params["u0"]], dim=1)
        return u, 1.7159 * self.t.tanh(0.667 * u)

    def loss_loop(self):
        t = self.t
        u, c = self._init_state()
        Tm, total = self.X.shape[1], t.zeros((), dtype=self.dt)
        for s in range(Tm - 1):
            u, c, logy = self._step(u, c, self.X[:, s])
            total = total + self._kl(logy, s + 1, self.mask[:, s + 1])
            ub, cb, lb = u, c, logy
            for k in range(2, min(self.horizon, Tm - 1 - s) + 1):
                ub, cb, lb = self._step(ub, cb, self._feedback(lb, self.X[:, s + k - 1]))
                total = total + self._kl(lb, s + k, self.mask[:, s + k])
        return total

    def loss_vectorised(self):
        t = self.t
        u, c = self._init_state()
        Tm = self.X.shape[1]
        us, cs, ls = [], [], []
        for s in range(Tm - 1):
            u, c, logy = self._step(u, c, self.X[:, s])
            us.append(u), cs.append(c), ls.append(logy)
        U, C, L = t.stack(us, 1), t.stack(cs, 1), t.stack(ls, 1)  # (S, Tm - 1, ...): states at t = 1..Tm-1
        return self._kl_ahead(U, C, L)

    def _kl_ahead(self, U, C, L):
        """The loss from the one-step-ahead states U, C and log outputs L (S, Tm - 1, ...): their KL term, then
        the 2..horizon-step predictions fed back from them, each step over all start rows at once."""
        t, Tm = self.t, self.X.shape[1]
        total = ((self.X[:, 1:] * (self.logX[:, 1:] - L.flatten(-2))).sum(-1) * self.mask[:, 1:]).sum()
        idx = t.arange(Tm - 1)
        for k in range(2, self.horizon + 1):
            rows_in = (idx + k - 1).clamp(max=Tm - 1)
            rows_out = (idx + k).clamp(max=Tm - 1)
            valid = (idx + k <= Tm - 1).to(self.dt)[None] * self.mask[:, rows_out]
            U, C, L = self._step(U, C, self._feedback(L, self.X[:, rows_in]))
            total = total + ((self.X[:, rows_out] * (self.logX[:, rows_out] - L.flatten(-2))).sum(-1) * valid).sum()
        return total

    def loss_hoisted(self):
        t = self.t
        p, nf, ns = self.params, self.lay.n_fast, self.lay.n_slow
        u, c = self._init_state()
        Tm = self.X.shape[1]
        # the chain's input drive (Win x + b) / tau for every step at once; the loop keeps the recurrence
        xin = (t.nn.functional.pad(self.X[:, :-1] @ p["Win"].T, (0, ns)) + p["b"]) / self.tau
        decay, Wt = 1 - 1 / self.tau, p["W"].T / self.tau
        us, cs = [], []
        for s in range(Tm - 1):
            u = decay * u + c @ Wt + xin[:, s]
            c = 1.7159 * t.tanh(0.667 * u)
            us.append(u), cs.append(c)
        U, C = t.stack(us, 1), t.stack(cs, 1)
        L = t.log_softmax((C[..., :nf] @ p["Wout"].T + p["bout"]).unflatten(-1, (self.lay.n_dims,
                                                                                self.lay.n_reference)), -1)
        return self._kl_ahead(U, C, L)

    def _loss(self, which):
        return {"loop": self.loss_loop, "vec": self.loss_vectorised, "hoist": self.loss_hoisted,
                "compiled": self.loss_compiled}[which]()

    def epoch(self, which):
        self.opt.zero_grad()
        value = self._loss(which)
        value.backward()
        self.opt.step()
        return float(value.detach())

    def loss_and_grad(self, which):
        for v in self.params.values():
            v.grad = None
        value = self._loss(which)
        value.backward()
        g = np.concatenate([self.params[k].grad.numpy().ravel() for k in self.lay.shapes])
        return float(value.detach()), g


def timed_rounds(fns, repeat):
    """Wall and CPU seconds of every function, called in turn ``repeat`` times: medians. In each round a
    function runs twice and its second call is timed: an epoch as it runs in a training loop, after an
    epoch of its own (the first call absorbs what the previous implementation left behind: its data in
    the caches, and PyTorch's OpenMP threads spinning on the cores for a while after its last parallel
    region, which slowed the numba shards that came next by up to 1.6x)."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            fn()
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            cpu[k].append(time.process_time() - c0)
            wall[k].append(time.perf_counter() - w0)
    return {k: float(np.median(v)) for k, v in wall.items()}, {k: float(np.median(v)) for k, v in cpu.items()}


def run(threads, repeat, horizon, loop, dtypes, compiled=True):
    import torch

    torch.set_num_threads(threads)
    demos, lay, theta, tau, closed, logX, nodes = setup(horizon)
    ref = make_batch(lay, logX, nodes, closed)
    t0 = time.perf_counter()
    value, g = loss_and_grad(lay, theta, tau, coding.SIGMA, ref)
    first = time.perf_counter() - t0
    labels = {"loop": "torch step loop", "vec": "torch vectorised", "hoist": "torch hoisted",
              "compiled": "torch compiled"}
    kinds = (["loop"] if loop else []) + ["vec", "hoist"] + (["compiled"] if compiled else [])
    print(f"MTRNN epoch: 9 sequences ({sum(demos.lengths)} steps), l = {horizon}, {ref.n_nodes} network "
          f"states, {theta.size} parameters; torch {torch.__version__}, {threads} thread(s) (BLAS and torch; "
          f"torch's default: {os.cpu_count()}, the cores); "
          f"median of {repeat} paired rounds")
    print(f"numba first call (compile or cache load) {first:.2f} s; import {IMPORT_S:.2f} s")
    print("loss and gradient differences are relative to the float64 numba BPTT (checked against finite "
          "differences in tests/test_mtrnn.py)")
    for dtype in dtypes:
        batch = ShardedBatch(lay, logX, nodes, closed, threads, dtype=dtype)   # as MTRNN(n_jobs=threads) trains
        th = theta.copy()
        m, v = np.zeros_like(th), np.zeros_like(th)
        state = {"step": 0}
        grad = np.zeros_like(th)
        v32, g32 = batch.loss_and_grad(th, tau, coding.SIGMA)

        def numba_epoch(batch=batch, th=th, m=m, v=v, state=state, grad=grad):
            _, gr = batch.loss_and_grad(th, tau, coding.SIGMA, grad)
            state["step"] += 1
            m[:] = 0.9 * m + 0.1 * gr
            v[:] = 0.999 * v + 0.001 * gr * gr
            th[:] -= 1e-3 * (m / (1 - 0.9 ** state["step"])) / (np.sqrt(v / (1 - 0.999 ** state["step"])) + 1e-8)

        fns = {"numba": numba_epoch}
        diffs = {"numba": (abs(v32 - value) / abs(value), float(np.linalg.norm(g32 - g) / np.linalg.norm(g)))}
        for which in kinds:
            tm = TorchMTRNN(torch, lay, theta, tau, closed, logX, demos.lengths, horizon, dtype)
            t0 = time.perf_counter()
            tv, tg = tm.loss_and_grad(which)
            if which == "compiled":
                print(f"torch.compile, {dtype}: compilation and first call {time.perf_counter() - t0:.0f} s")
            diffs[which] = (abs(tv - value) / abs(value), float(np.linalg.norm(tg - g) / np.linalg.norm(g)))
            fns[which] = (lambda tm=tm, which=which: tm.epoch(which))
        wall, cpu = timed_rounds(fns, repeat)
        cpu_head = f" {'CPU (ms)':>9} {'CPU speed-up':>13}" if threads == 1 else ""
        print(f"\n{dtype}:\n{'implementation':<18} {'wall (ms)':>10} {'speed-up':>9}{cpu_head} {'loss rel. diff':>15} "
              f"{'grad rel. diff':>15}")
        numba_label = "numba BPTT" if threads == 1 else f"numba, {threads} shards"
        for k in fns:
            rv, rg = diffs[k]
            cpu_col = f" {1e3 * cpu[k]:>9.1f} {cpu[k] / cpu['numba']:>12.1f}x" if threads == 1 else ""
            print(f"{labels.get(k, numba_label):<18} {1e3 * wall[k]:>10.1f} {wall[k] / wall['numba']:>8.1f}x"
                  f"{cpu_col} {rv:>15.1e} {rg:>15.1e}")
        eager = [k for k in kinds if k != "compiled"]
        for which, pool in (("eager", eager), ("compiled or not", kinds)) if compiled else (("eager", eager),):
            best = min(pool, key=lambda k: wall[k])
            extra = f", CPU time {min(cpu[k] for k in pool) / cpu['numba']:.1f}x" if threads == 1 else ""
            print(f"numba against the fastest PyTorch formulation, {which} ({labels[best]}), {dtype}, "
                  f"{threads} thread(s): {wall[best] / wall['numba']:.1f}x wall{extra} (bar 5x)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--horizon", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-loop", action="store_true", help="skip the slow step-by-step PyTorch port")
    ap.add_argument("--no-compile", action="store_true", help="skip the torch.compile formulation (minutes to compile)")
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    ap.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        run(args.worker, args.repeat, args.horizon, not args.no_loop, args.dtypes, not args.no_compile)
        return
    for n in args.threads:
        cmd = [sys.executable, __file__, "--worker", str(n), "--repeat", str(args.repeat), "--horizon",
               str(args.horizon), "--dtypes", *args.dtypes] + (["--no-loop"] if args.no_loop else []) + (
            ["--no-compile"] if args.no_compile else [])
        subprocess.run(cmd, check=True)
        print()


if __name__ == "__main__":
    main()
