"""Compile the engine's kernels before anything is timed (docs/design.md section 3).

numba compiles a kernel on its first call and keeps it in its on-disk cache (``cache=True``),
which every later process reuses until the package's files change: after a fresh install the
first run pays the compilation (a minute or more on a small machine), inside whatever it was
doing.  :func:`warm_up` pays it up front, on a 64-sphere box that goes through every kernel a
run uses, in both builds (threaded and one-thread: :func:`~._numba.compiled_twice`): the force
setup, the step loop with walls, fluid and sleeping, a full list build and a list update.
Benchmarks call it before their timed regions; a user may call it once after installing.
"""
from __future__ import annotations

import time

import numba
import numpy as np

__all__ = ["warm_up"]


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel of a DEM run, in both builds.

    Returns the seconds it took (about a second when the cache is warm).
    """
    from .fluid import Fluid
    from .material import Material
    from .simulation import Simulation
    from .sleeping import Sleep

    t0 = time.perf_counter()
    g = (np.arange(4) + 0.5) * 0.0125
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    pos = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    builds = [1] + ([numba.config.NUMBA_NUM_THREADS] if numba.config.NUMBA_NUM_THREADS > 1 else [])
    for threads in builds:
        sim = Simulation(material=Material.paper(), box=((0.0, 0.0, 0.0), (0.05, 0.05, 0.1)),
                         walls=("xlo", "xhi", "ylo", "yhi", "zlo", "zhi"), dt=5e-5, skin=0.002,
                         fluid=Fluid(), threads=threads, sleep=Sleep())
        sim.serial_below = 0            # the threaded build even for 64 spheres
        sim.choose_kernels = False
        sim.add_particles(pos, 0.005)
        sim.set_frozen(np.arange(sim.n_particles) >= 16)     # 48 of 64 at rest: the next build is an update
        sim.run(steps=600)
    return time.perf_counter() - t0
