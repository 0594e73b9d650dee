"""Numba settings shared by the DEM kernels."""
import os
import types

# numba's OpenMP threading layer (libgomp) waits between parallel regions.  Its default spins
# for ~3 ms, which on a machine shared with other work burns the cores the other thread needs
# (measured: a 2-thread run 4x slower than 1 thread under load 8); passive waiting (no spin)
# puts a thread to sleep at every region, and a step has four: on a d/D 0.15 closure run's
# state (11,665 particles, 5,183 awake) 2 threads then gain 0.8-1.3x over one.  A short spin
# (GOMP_SPINCOUNT 30000, about 0.3 ms by libgomp's own estimate) gains 1.9-2.1x on an idle
# machine; beside another busy process it loses (0.4-0.6x), which Simulation.run guards
# against by timing both builds and running the faster (bit-identical results).  Set before
# the OpenMP runtime starts; an explicit OMP_WAIT_POLICY or GOMP_SPINCOUNT is kept.
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    os.environ["GOMP_SPINCOUNT"] = "30000"

import functools  # noqa: E402

import numba  # noqa: E402

#: ``numba.njit`` with numpy's error model: no Python-style checks (and branches) on every
#: division and square root.  The kernels never divide by zero (contacts have r > 0).
njit = functools.partial(numba.njit, error_model="numpy")

# No fast-math: with IEEE semantics (no reassociation, no FMA contraction) the threaded and
# the serial builds of a kernel give bit-identical results, whatever LLVM vectorises.
FASTMATH = False


def compiled_twice(py_func, serial_name):
    """The threaded and the one-thread build of the same ``prange`` kernel.

    Small systems run the serial build: starting threads for every pass costs more than it
    saves (much more on a loaded machine).  The serial build is a copy of the function
    under another name, so numba caches the two builds separately; the arithmetic is the
    same, so both give bit-identical results.
    """
    copy = types.FunctionType(py_func.__code__, py_func.__globals__, serial_name,
                              py_func.__defaults__, py_func.__closure__)
    copy.__qualname__ = serial_name
    copy.__doc__ = py_func.__doc__
    return (njit(cache=True, parallel=True, fastmath=FASTMATH)(py_func),
            njit(cache=True, fastmath=FASTMATH)(copy))
