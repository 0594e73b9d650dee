"""Two threads against one on the state of a ``closure-saturation`` run (issue 11 item 2).

Loads the last checkpoint of a pulse-and-settle run folder (``RUN_FOLDER``; e.g. a d/D 0.15 run
with sleeping, mid-pulse) and times the same stretch of steps from that state on 1 and on 2
threads, alternating, ``--repeats`` times, in one process (so the load is shared alike).  Every
timed run starts from a fresh copy of the checkpoint; compilation happens before the first timed
run (the numba cache is loaded, or filled, by an untimed warm-up of both builds).  Printed: the
awake and total particle counts, the step time on each thread count and the ratio
``t(1 thread) / t(2 threads)`` as min / median / max, and the machine's load.

With ``--all-awake`` the checkpoint's sleepers are woken first and sleeping is switched off (what
the run would cost without sleeping).  Without ``--auto`` the 2-thread runs always use the
threaded build (what the threads give); with it they run as a run does by default, timing the
threaded and the one-thread build and running the faster (``Simulation.choose_kernels``).  The
numba OpenMP wait settings are the package's (``dem/_numba.py``) unless ``OMP_WAIT_POLICY`` or
``GOMP_SPINCOUNT`` are set.

    python benchmarks/threads_closure.py RUN_FOLDER [--steps 2000] [--repeats 5] [--all-awake] [--auto]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def last_checkpoint(folder: Path) -> Path:
    """The engine checkpoint the run folder's manifest names (checked to lie in the folder)."""
    from bedsorting.experiments.runner import RunFolder

    run = RunFolder(folder)
    entry = (run.read_manifest() or {}).get("checkpoint")
    if entry is None:
        raise SystemExit(f"{folder}: its manifest names no checkpoint (a run folder of bedsorting dem run)")
    return run.inside(entry["engine"], "checkpoint.engine", "checkpoints")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_folder", type=Path)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--all-awake", action="store_true", help="wake every sleeper and switch sleeping off")
    ap.add_argument("--auto", action="store_true",
                    help="the 2-thread runs choose between their threaded and one-thread builds by timing "
                         "(Simulation.choose_kernels, the default of a run); without it they always run threaded")
    args = ap.parse_args(argv)
    os.environ.setdefault("NUMBA_NUM_THREADS", "2")
    import numba

    from bedsorting.dem.simulation import Simulation

    path = last_checkpoint(args.run_folder)

    def fresh(threads: int) -> Simulation:
        sim = Simulation.load_checkpoint(path)
        sim._threads = threads
        sim.serial_below = 0 if threads > 1 else sim.serial_below
        sim.choose_kernels = args.auto
        if args.all_awake:
            sim.wake_all()
            sim._sleep = None
        return sim

    for threads in (1, 2):                      # untimed: cache load or compilation of both builds
        fresh(threads).run(steps=20)
    sim = fresh(1)
    print(f"{path}: {sim.n_particles} particles, {sim.n_awake} awake, t = {sim.time:.3f} s, "
          f"numba threading layer {numba.threading_layer()} (OMP_WAIT_POLICY {os.environ.get('OMP_WAIT_POLICY')}, "
          f"GOMP_SPINCOUNT {os.environ.get('GOMP_SPINCOUNT')}), load {os.getloadavg()[0]:.2f}", flush=True)
    times = {1: [], 2: []}
    for rep in range(args.repeats):
        for threads in (1, 2):
            sim = fresh(threads)
            t0 = time.perf_counter()
            sim.run(steps=args.steps)
            times[threads].append((time.perf_counter() - t0) / args.steps)
        print(f"repeat {rep + 1}: 1 thread {1e6 * times[1][-1]:.0f} us/step, 2 threads {1e6 * times[2][-1]:.0f} "
              f"us/step, ratio {times[1][-1] / times[2][-1]:.2f}, load {os.getloadavg()[0]:.2f}", flush=True)
    ratio = np.array(times[1]) / np.array(times[2])
    q = lambda a: f"{np.min(a):.3g} / {np.median(a):.3g} / {np.max(a):.3g}"  # noqa: E731
    print(f"\nus/step, 1 thread (min/median/max): {q(1e6 * np.array(times[1]))}")
    print(f"us/step, 2 threads: {q(1e6 * np.array(times[2]))}")
    print(f"2 threads / 1 thread speed-up: {q(ratio)} (target >= 1.6)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
