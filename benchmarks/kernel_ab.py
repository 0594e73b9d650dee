"""The step kernel of this checkout against the one of another git revision, side by side in one process.

On a shared machine whose speed drifts by 2x within minutes, two processes run one after the
other do not compare two versions of the kernel: the host changed between them.  Here both
kernels run in the same process on fresh copies of the same saved state, in alternating
calls (old, new, new, old, ...), so that whatever the host does hits both alike; printed are
each version's time per step (min / median) and the ratio ``old / new`` of each pair of
neighbouring calls (min / median / max), and whether both ended bit for bit in the same
state.

``--against REV`` names the revision whose ``src/bedsorting/dem/integrate.py`` is the old
kernel (read with ``git show``; our own repository's file, compiled by numba into its own
cache folder).  The kernel's other modules (contact law, fluid, walls) are this checkout's.
Each call runs up to ``--steps`` steps and stops early when the Verlet list needs a rebuild
(both versions stop at the same step: the same physics), so a state far from a rebuild gives
the longest calls.  States: a checkpoint of a run (``run_folder/checkpoints/ckpt_*.npz``) or of
``benchmarks/dem_vs_lammps.py`` (``ours_settled.npz``).

    python benchmarks/kernel_ab.py STATE.npz [--against c72cb2f] [--steps 200] [--calls 12] [--threads 1]
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def other_kernel(rev: str, folder: Path):
    """``bedsorting.dem.integrate`` as it was at ``rev`` (a module of the same package)."""
    try:
        text = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:src/bedsorting/dem/integrate.py"],
                              check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(f"--against {rev}: cannot read src/bedsorting/dem/integrate.py of that revision: {exc}")
    path = folder / f"integrate_{rev.replace('/', '_')}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("bedsorting.dem._integrate_other", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def arguments(sim, module, steps: int, nchunk: int) -> tuple:
    """The kernel arguments of ``sim`` for ``module``: this checkout's keep each entry's pair
    values in one record (``PAIR_COLUMNS``), older kernels in three arrays."""
    args = list(sim._step_arguments(steps, False, np.zeros(nchunk), np.zeros(nchunk)))
    if not hasattr(module, "PAIR_COLUMNS"):
        k = next(i for i, a in enumerate(args) if a is sim._pair)
        e = sim._nbr.shape[0]
        args[k:k + 1] = [np.zeros((e, 3)), np.zeros((e, 3)), np.full(e, -1.0)]
    return tuple(args)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("state", type=Path, help="a Simulation checkpoint (.npz)")
    ap.add_argument("--against", default="HEAD", help="git revision of the old kernel (default HEAD)")
    ap.add_argument("--steps", type=int, default=200, help="steps per call at most (default 200)")
    ap.add_argument("--calls", type=int, default=12, help="calls of each version (default 12)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    if args.steps < 1 or args.calls < 2 or args.threads < 1:
        raise SystemExit("--steps >= 1, --calls >= 2 and --threads >= 1 are required")
    if not args.state.is_file():
        raise SystemExit(f"{args.state}: no such checkpoint")
    os.environ.setdefault("NUMBA_NUM_THREADS", str(max(2, args.threads)))
    import numba

    from bedsorting.dem import Simulation, integrate

    numba.set_num_threads(args.threads)
    sim = Simulation.load_checkpoint(args.state)
    sim._threads = args.threads
    sim.choose_kernels = False
    sim.run(steps=1)                       # the list and forces of the state
    names = ("_pos", "_vel", "_omega", "_force", "_torque", "_hist", "_asleep", "_calm", "_wall_hist")
    saved = {k: getattr(sim, k).copy() for k in names}

    def restore():
        for k in names:
            getattr(sim, k)[...] = saved[k]

    nchunk = max(1, min(sim.n_particles, 8 * args.threads))
    with tempfile.TemporaryDirectory() as tmp:
        old = other_kernel(args.against, Path(tmp))
        kernels = {v: (m.run_steps if args.threads > 1 else m.run_steps_serial, m)
                   for v, m in (("old", old), ("new", integrate))}
        for v, (kernel, module) in kernels.items():          # compile or load the cache: untimed
            restore()
            kernel(*arguments(sim, module, 2, nchunk))
        times = {"old": [], "new": []}
        ends = {}
        for c in range(args.calls):
            for v in (("old", "new") if c % 2 == 0 else ("new", "old")):
                kernel, module = kernels[v]
                restore()
                a = arguments(sim, module, args.steps, nchunk)
                t0 = time.perf_counter()
                done, _, _ = kernel(*a)
                times[v].append((time.perf_counter() - t0) / max(done, 1))
                ends[v] = (done, sim._pos.copy(), sim._vel.copy())
    restore()
    same = (ends["old"][0] == ends["new"][0] and np.array_equal(ends["old"][1], ends["new"][1])
            and np.array_equal(ends["old"][2], ends["new"][2]))
    o, n = np.array(times["old"]), np.array(times["new"])
    ratio = o / n
    print(f"{args.state.name}: {sim.n_particles} particles, {sim.n_awake} awake, {args.threads} thread(s), "
          f"{ends['new'][0]} steps per call, {args.calls} calls each; load {os.getloadavg()[0]:.2f}")
    print(f"  {args.against}: {1e6 * o.min():.0f} / {1e6 * np.median(o):.0f} us per step (min / median)")
    print(f"  this checkout: {1e6 * n.min():.0f} / {1e6 * np.median(n):.0f} us per step")
    print(f"  {args.against} / this checkout, per pair of calls: {ratio.min():.2f} / {np.median(ratio):.2f} / "
          f"{ratio.max():.2f} (min / median / max)")
    print(f"  same end state bit for bit: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
