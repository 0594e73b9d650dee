"""The ``Simulation``: a thin object that wires material, contact, neighbour, integrate,
walls, fluid and output (docs/design.md section 3).  SI units throughout.

Examples
--------
Drop one 1 cm grain of the paper's material onto the floor of a closed box:

>>> from bedsorting.dem import Simulation, Material
>>> sim = Simulation(material=Material.paper(), box=((0, 0, 0), (0.1, 0.1, 0.1)))
>>> ids = sim.add_particles([[0.05, 0.05, 0.02]], 0.01)
>>> sim.run(duration=0.2)
>>> bool(abs(sim.positions[0, 2] - 0.005) < 1e-4)
True
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from bedsorting.io.snapshot import FINE, GRAVEL, Snapshot

from . import output
from .contact import report_contacts
from .fluid import Fluid
from .integrate import (PAIR_COLUMNS, STATUS_REBUILD, compute_forces, compute_forces_serial, run_steps,
                        run_steps_serial)
from .material import Material, mix_materials, rayleigh_time
from .neighbour import (assign_levels, build_neighbour_list, build_neighbour_list_serial, update_neighbour_list,
                        update_neighbour_list_serial)
from .sleeping import Sleep
from .walls import WALL_NAMES, near_walls, wall_arrays

__all__ = ["Simulation", "Contacts"]

_CLASS_OF_NAME = {"gravel": GRAVEL, "fine": FINE}

#: Default Verlet skin, as a fraction of the smallest diameter; larger with sleeping, where
#: the list's resting entries cost nothing and the rebuilds, paid by every grain, are what
#: the skin buys down (measured on the state of a d/D 0.15 closure-saturation run at t = 24 s,
#: 5,923 grains, ~250 awake: 0.4 d took 0.6-0.8x the step time of 0.2 d, 0.6 d no less)
SKIN, SKIN_SLEEPING = 0.2, 0.4

#: Below this many particles the step loop runs on one thread (starting threads every
#: pass would cost more than it saves); results are bit-identical either way.
SERIAL_BELOW = 1000


class _KernelChooser:
    """Runs the faster of the threaded and the one-thread build of the step kernels.

    The two builds give bit-identical results, so the choice changes only the speed.  What
    decides it is the machine's load, which a run cannot know in advance: beside another
    busy process the threaded build can be 2x slower than one thread, on an idle machine 2x
    faster.  Each build's time per step is a decaying mean over its calls (``decay`` per call;
    its first call, which may load the numba cache, is not counted); the build not in use is
    timed again every ``probe_every`` calls.
    """

    def __init__(self, probe_every: int = 25, decay: float = 0.7):
        self.probe_every, self.decay = probe_every, decay
        self.calls = 0
        self.seen = {True: 0, False: 0}
        self.seconds = {True: 0.0, False: 0.0}
        self.steps = {True: 0.0, False: 0.0}

    def per_step(self, threaded: bool) -> float:
        return self.seconds[threaded] / self.steps[threaded] if self.steps[threaded] > 0 else math.nan

    def pick(self) -> bool:
        """``True``: the threaded build for the next call."""
        self.calls += 1
        best = self.prefers_threaded()
        if best is None:                      # time the threaded build first, then the other
            return self.steps[True] == 0
        return (not best) if self.calls % self.probe_every == 0 else best

    def prefers_threaded(self) -> bool | None:
        """Whether the threaded build timed faster; ``None`` until both builds were timed."""
        if self.steps[True] == 0 or self.steps[False] == 0:
            return None
        return self.per_step(True) <= self.per_step(False)

    def record(self, threaded: bool, seconds: float, steps: int) -> None:
        self.seen[threaded] += 1
        if self.seen[threaded] == 1 or steps <= 0:
            return
        self.seconds[threaded] = self.decay * self.seconds[threaded] + seconds
        self.steps[threaded] = self.decay * self.steps[threaded] + steps


@dataclass
class Contacts:
    """Contacts of the current state (:meth:`Simulation.contacts`).

    Attributes
    ----------
    id_i : (M,) int64
        Particle id.
    id_j : (M,) int64
        Partner id, ``-1`` for a wall contact.
    wall : (M,) object
        Wall name (``"zlo"`` ...) for wall contacts, ``""`` for pairs.
    overlap : (M,) float64, m
    normal : (M, 3) float64
        Unit normal from ``j`` (or the wall) to ``i``.
    normal_force : (M,) float64, N
        Normal force on ``i`` along ``normal`` (positive = repulsive).
    tangential_force : (M, 3) float64, N
        Tangential force on ``i`` (on ``j`` it is the opposite).
    """

    id_i: np.ndarray
    id_j: np.ndarray
    wall: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray

    def __len__(self) -> int:
        return int(self.id_i.shape[0])


class Simulation:
    """Spheres with the LIGGGHTS ``hertz tangential history`` contact law.

    Parameters
    ----------
    material : Material or dict of str to Material, optional
        One material for every particle (default: :meth:`Material.paper`), or materials by
        class name: ``"gravel"`` -> class ``GRAVEL`` (0), ``"fine"`` -> ``FINE`` (1), other
        names -> classes 2, 3, ... in the order given.  With a single material the class of
        a particle is still the ``material=`` name given to :meth:`add_particles`.
    box : ((x0, y0, z0), (x1, y1, z1)), m
        The domain (required).
    periodic : (bool, bool), optional
        Periodic x and y (z is never periodic).  Default: neither.
    walls : sequence of str, optional
        Planar walls present, from ``xlo, xhi, ylo, yhi, zlo, zhi`` (not on periodic
        axes).  Default: every non-periodic side except ``zhi`` (an open top).  A particle
        leaving through a side without a wall is kept and keeps moving (it is not removed
        automatically: see :meth:`ids_outside_box` and :meth:`remove_particles`).
    gravity : (3,) float, m/s2
        Default ``(0, 0, -9.81)``.
    fluid : Fluid, optional
        Quiescent fluid (buoyancy + Schiller–Naumann drag, :mod:`.fluid`); default ``None``
        (dry).
    dt : float, s, optional
        Time step.  Default: ``dt_fraction`` times the Rayleigh time of the smallest grain
        present (recomputed, only ever decreasing, when smaller grains are added).
    dt_fraction : float
        Fraction of the Rayleigh time for the automatic step (default 0.1).
    skin : float, m, optional
        Verlet skin.  Default: 0.2 times the smallest diameter present (the LAMMPS peer
        uses 2 mm for 1 cm grains), 0.4 times with ``sleep``.  The list is rebuilt when any particle moved more than
        ``skin/2``; a warning is issued when a particle moves more than ``skin/2`` in one
        step.
    threads : int, optional
        Numba threads (default: numba's default, the number of cores).  Results do not
        depend on it: each pair force is computed once, then every particle sums its own
        pair forces in a fixed order (:mod:`.integrate`).
    wall_material : Material, optional
        Material of the walls (default: the ``"gravel"`` material, else the first).
    pair_restitution, pair_friction : dict, optional
        ``{("gravel", "fine"): e}`` etc.: restitution/friction of pairs of different
        classes (``"wall"`` names the walls).  Default: mean of the two materials' values.
    sort_every : int
        Spatially sort the particles (cache locality) every this many list rebuilds
        (default 20).  Ids stay stable.
    sleep : Sleep, optional
        Put settled particles to sleep (:mod:`.sleeping`): not integrated, their pairs with
        other resting particles not evaluated, woken when a neighbour moves.  Default
        ``None`` (off).  The quiet speed is that of the smallest grain present.

    Notes
    -----
    Particles are stored in an internal, spatially sorted order; every public array
    (:attr:`positions`, :attr:`velocities`, ...) is returned as a copy in ascending-id
    order, so ``sim.positions[k]`` belongs to ``sim.ids[k]``.  Positions along periodic axes
    are wrapped into the box.
    """

    def __init__(self, material=None, box=None, periodic=(False, False), walls=None,
                 gravity=(0.0, 0.0, -9.81), fluid: Fluid | None = None, dt: float | None = None,
                 dt_fraction: float = 0.1, skin: float | None = None, threads: int | None = None,
                 wall_material: Material | None = None, pair_restitution: dict | None = None,
                 pair_friction: dict | None = None, sort_every: int = 20, sleep: Sleep | None = None):
        # materials -> classes
        if material is None:
            material = Material.paper()
        if isinstance(material, Material):
            self._class_names = ["gravel", "fine"]
            self._materials = [material, material]
            self._available = [True, True]
        elif isinstance(material, dict) and material:
            names = ["gravel", "fine"] + [k for k in material if k not in _CLASS_OF_NAME]
            first = next(iter(material.values()))
            mats, avail = [], []
            for nm in names:
                m = material.get(nm)
                if m is not None and not isinstance(m, Material):
                    raise ValueError(f"material[{nm!r}] must be a Material, got {type(m).__name__}")
                mats.append(m if m is not None else first)
                avail.append(m is not None)
            self._class_names, self._materials, self._available = names, mats, avail
        else:
            raise ValueError(f"material must be a Material or a non-empty dict of them, got {material!r}")
        if wall_material is None:
            wall_material = self._materials[0] if self._available[0] else next(
                m for m, a in zip(self._materials, self._available) if a)
        if not isinstance(wall_material, Material):
            raise ValueError(f"wall_material must be a Material, got {wall_material!r}")
        self._wall_material = wall_material
        self._pair_restitution = dict(pair_restitution or {})
        self._pair_friction = dict(pair_friction or {})
        self._tables = mix_materials(self._materials, self._class_names, wall_material,
                                     self._pair_restitution, self._pair_friction)
        # box
        if box is None:
            raise ValueError("box is required: ((x0, y0, z0), (x1, y1, z1)) in m")
        try:
            lo = np.asarray(box[0], dtype=np.float64).reshape(3)
            hi = np.asarray(box[1], dtype=np.float64).reshape(3)
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"box must be ((x0, y0, z0), (x1, y1, z1)), got {box!r}") from None
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ValueError(f"box must have finite bounds with x1 > x0 on every axis, got {box!r}")
        self._box_lo, self._box_hi = lo, hi
        self._box_len = hi - lo
        per = tuple(bool(p) for p in periodic)
        if len(per) == 3:
            if per[2]:
                raise ValueError("periodic: z cannot be periodic")
            per = per[:2]
        if len(per) != 2:
            raise ValueError(f"periodic must be (bool, bool) for x and y, got {periodic!r}")
        self._periodic = np.array(per + (False,), dtype=np.bool_)
        if walls is None:
            walls = [w for w in WALL_NAMES if w != "zhi" and not self._periodic[WALL_NAMES.index(w) // 2]]
        walls = list(walls)
        for w in walls:
            if w not in WALL_NAMES:
                raise ValueError(f"walls: unknown wall {w!r}; valid: {WALL_NAMES}")
            if self._periodic[WALL_NAMES.index(w) // 2]:
                raise ValueError(f"walls: {w!r} lies on a periodic axis")
        if len(set(walls)) != len(walls):
            raise ValueError(f"walls: duplicate names in {walls!r}")
        self._walls = [w for w in WALL_NAMES if w in walls]
        self._wall_axis, self._wall_sign, self._wall_pos = wall_arrays(self._walls, lo, hi)
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be 3 finite numbers (m/s2), got {gravity!r}")
        self._gravity = g
        if fluid is not None and not isinstance(fluid, Fluid):
            raise ValueError(f"fluid must be a Fluid or None, got {fluid!r}")
        self._fluid = fluid
        if dt is not None and not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} is invalid: must be > 0 s (or None for automatic)")
        if not (0 < dt_fraction <= 1):
            raise ValueError(f"dt_fraction = {dt_fraction!r} is invalid: must be in (0, 1]")
        if skin is not None and not (math.isfinite(skin) and skin > 0):
            raise ValueError(f"skin = {skin!r} is invalid: must be > 0 m (or None for automatic)")
        max_threads = numba.config.NUMBA_NUM_THREADS
        if threads is not None and not (isinstance(threads, (int, np.integer)) and 1 <= threads <= max_threads):
            raise ValueError(f"threads = {threads!r} is invalid: must be in 1..{max_threads}")
        if not (isinstance(sort_every, (int, np.integer)) and sort_every >= 1):
            raise ValueError(f"sort_every = {sort_every!r} is invalid: must be an integer >= 1")
        self._dt_user, self._dt_fraction, self._skin_user = dt, float(dt_fraction), skin
        self._threads, self._sort_every = threads, int(sort_every)
        if sleep is not None and not isinstance(sleep, Sleep):
            raise ValueError(f"sleep must be a Sleep or None, got {sleep!r}")
        self._sleep = sleep
        self._dt = dt
        self._skin = skin
        self._step = 0
        self._time_origin = 0.0
        self._step_origin = 0
        self._next_id = 0
        self._n_rebuilds = 0          # full builds (every sort_every-th sorts the particles)
        self._n_updates = 0           # updates of the list around the particles that moved
        self._chooser = _KernelChooser()
        self._full_rebuild = True     # the next build must be a full one: particles, their order,
                                      # frozen flags or the skin changed since the last
        self._levels = None           # size classes of the last full build (assign_levels)
        self.removed_ids: list[int] = []
        self._alloc(0)

    # ------------------------------------------------------------------ state
    def _alloc(self, n: int) -> None:
        nw = len(self._walls)
        z3 = lambda: np.zeros((n, 3))  # noqa: E731
        self._pos, self._vel, self._omega = z3(), z3(), z3()
        self._force, self._torque, self._xref = z3(), z3(), z3()
        self._radius = np.zeros(n); self._mass = np.zeros(n); self._inv_mass = np.zeros(n)
        self._inv_inertia = np.zeros(n); self._body_mass = np.zeros(n)
        self._mtype = np.zeros(n, np.int32); self._frozen = np.zeros(n, np.bool_)
        self._asleep = np.zeros(n, np.uint8); self._calm = np.zeros(n, np.int64)
        self._ids = np.zeros(n, np.int64)
        self._wall_hist = np.zeros((n, nw, 3))
        self._wall_near = np.full(n, 255, np.uint8)
        self._offsets = np.zeros(n + 1, np.int64); self._nbr = np.zeros(0, np.int32)
        self._hist = np.zeros((0, 3)); self._list_ids = np.zeros(n, np.int64)
        self._t_offsets = np.zeros(n + 1, np.int64); self._t_entries = np.zeros(0, np.int64)
        self._t_rows = np.zeros(0, np.int32)
        self._alloc_pair_scratch()
        self._old_index = np.arange(n, dtype=np.int64)
        self._list_valid = False
        self._forces_valid = False
        self._order = None

    def _alloc_pair_scratch(self) -> None:
        """The per-entry scratch of the force passes (:data:`.integrate.PAIR_COLUMNS` per entry),
        a view of a buffer kept across list builds (a fresh one per build cost a tenth of an
        update on a saturated closure state: page faults and the fill).  It holds no state: the
        pair pass writes an entry in every step before the gather or the wake test reads it
        (the wake test's branch-free read of an entry without a moving member is masked)."""
        e = self._nbr.shape[0]
        buf = getattr(self, "_pair_buf", None)
        if buf is None or buf.shape[0] < e or buf.shape[0] > 4 * e + 1024:
            buf = self._pair_buf = np.empty((e + e // 4 + 16, PAIR_COLUMNS))
        self._pair = buf[:e]

    #: below this many particles the kernels run on one thread (bit-identical results)
    serial_below = SERIAL_BELOW
    #: with more than one thread, time the threaded and the one-thread build of the step loop
    #: and run the faster (:class:`_KernelChooser`; bit-identical results); ``False``: always
    #: the threaded build
    choose_kernels = True

    _PER_PARTICLE = ("_pos", "_vel", "_omega", "_force", "_torque", "_xref", "_radius", "_mass",
                     "_inv_mass", "_inv_inertia", "_body_mass", "_mtype", "_frozen", "_ids",
                     "_wall_hist", "_wall_near", "_asleep", "_calm")

    def _permute(self, index: np.ndarray) -> None:
        """Keep/reorder particle rows: new row ``p`` is old row ``index[p]``."""
        for name in self._PER_PARTICLE:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[index]))
        self._old_index = self._old_index[index]
        self._order = None
        self._full_rebuild = True

    def _derived(self, radius, mtype):
        rho = np.array([m.density for m in self._materials])[mtype]
        vol = 4.0 / 3.0 * np.pi * radius ** 3
        mass = rho * vol
        inertia = 0.4 * mass * radius ** 2
        rho_w = self._fluid.density if self._fluid is not None else 0.0
        return mass, 1.0 / mass, 1.0 / inertia, mass - rho_w * vol

    @property
    def n_particles(self) -> int:
        return int(self._ids.shape[0])

    def _id_order(self) -> np.ndarray:
        if self._order is None:
            self._order = np.argsort(self._ids, kind="stable")
        return self._order

    def _wrapped(self, pos: np.ndarray) -> np.ndarray:
        out = pos.copy()
        for a in range(2):
            if self._periodic[a]:
                out[:, a] = self._box_lo[a] + np.mod(out[:, a] - self._box_lo[a], self._box_len[a])
        return out

    # ------------------------------------------------------------ read access
    @property
    def positions(self) -> np.ndarray:
        """(N, 3) sphere centres, m (ascending-id order, wrapped on periodic axes)."""
        return self._wrapped(self._pos[self._id_order()])

    @property
    def velocities(self) -> np.ndarray:
        """(N, 3) velocities, m/s."""
        return self._vel[self._id_order()]

    @property
    def angular_velocities(self) -> np.ndarray:
        """(N, 3) angular velocities, rad/s."""
        return self._omega[self._id_order()]

    @property
    def diameters(self) -> np.ndarray:
        """(N,) diameters, m."""
        return 2.0 * self._radius[self._id_order()]

    @property
    def material(self) -> np.ndarray:
        """(N,) int32 material class (``GRAVEL = 0``, ``FINE = 1``, ...)."""
        return self._mtype[self._id_order()]

    @property
    def ids(self) -> np.ndarray:
        """(N,) int64 stable particle ids (ascending)."""
        return self._ids[self._id_order()]

    @property
    def frozen(self) -> np.ndarray:
        """(N,) bool: particles excluded from integration (still in contacts)."""
        return self._frozen[self._id_order()]

    @property
    def asleep(self) -> np.ndarray:
        """(N,) bool: particles asleep (:mod:`.sleeping`)."""
        return self._asleep[self._id_order()].astype(np.bool_)

    @property
    def n_awake(self) -> int:
        """Particles integrated in the next step: neither frozen nor asleep."""
        return int(np.count_nonzero(~self._frozen & (self._asleep == 0)))

    @property
    def sleep(self) -> Sleep | None:
        """The sleeping criteria, or ``None`` (off)."""
        return self._sleep

    def wake_all(self) -> None:
        """Wake every sleeping particle (from rest); quiet spells start again."""
        self._asleep[:] = 0
        self._calm[:] = 0
        self._forces_valid = False

    @property
    def forces(self) -> np.ndarray:
        """(N, 3) total force of the last step (contacts, walls, gravity, fluid), N."""
        return self._force[self._id_order()]

    @property
    def time(self) -> float:
        """Simulated time, s."""
        if self._dt is None:
            return self._time_origin
        return self._time_origin + (self._step - self._step_origin) * self._dt

    @property
    def dt(self) -> float | None:
        """Time step, s (``None`` until particles exist when automatic)."""
        return self._dt

    @property
    def step(self) -> int:
        """Number of steps taken."""
        return self._step

    @property
    def skin(self) -> float | None:
        """Verlet skin, m."""
        return self._skin

    @property
    def walls(self) -> list[str]:
        return list(self._walls)

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        return self._box_lo.copy(), self._box_hi.copy()

    @property
    def periodic(self) -> np.ndarray:
        """(3,) bool periodic axes."""
        return self._periodic.copy()

    @property
    def class_names(self) -> list[str]:
        return list(self._class_names)

    @property
    def n_rebuilds(self) -> int:
        """Neighbour-list builds so far, full ones and updates (:attr:`n_list_updates`)."""
        return self._n_rebuilds + self._n_updates

    @property
    def kernel_timings(self) -> dict | None:
        """Recent time per step (s) of the threaded and of the one-thread build of the step
        loop, as timed to choose between them (:attr:`choose_kernels`), and which one runs;
        ``None`` until both were timed (one thread, or the choice switched off)."""
        c = self._chooser
        best = c.prefers_threaded()
        if best is None:
            return None
        return {"threaded": c.per_step(True), "one_thread": c.per_step(False),
                "running": "threaded" if best else "one_thread"}

    @property
    def n_list_updates(self) -> int:
        """Neighbour-list builds that searched only around the particles that moved since the
        last build (:func:`.neighbour.update_neighbour_list`)."""
        return self._n_updates

    # ------------------------------------------------------------- particles
    def _class_of(self, name) -> int:
        if isinstance(name, (int, np.integer)):
            c = int(name)
            if not (0 <= c < len(self._class_names)):
                raise ValueError(f"material class {c} is invalid: valid 0..{len(self._class_names) - 1}")
        else:
            if name not in self._class_names:
                raise ValueError(f"material {name!r} is unknown; valid: {self._class_names}")
            c = self._class_names.index(name)
        if not self._available[c]:
            raise ValueError(f"material {self._class_names[c]!r} was not given to Simulation(material=...)")
        return c

    def add_particles(self, positions, diameters, velocities=None, angular_velocities=None,
                      material="gravel", frozen=False, overlap_tolerance: float = 0.01) -> np.ndarray:
        """Insert spheres; return their new ids (int64).

        Parameters
        ----------
        positions : (n, 3) array, m
            Centres; inside the box on non-periodic axes (wrapped on periodic ones).
        diameters : float or (n,) array, m
            Diameters (> 0).
        velocities, angular_velocities : (n, 3) array, optional
            m/s and rad/s (default 0).
        material : str or int
            Class name (``"gravel"``, ``"fine"``, ...) or class number, for all n.
        frozen : bool or (n,) bool
            Frozen particles are not integrated but exert contact forces.
        overlap_tolerance : float
            Largest accepted overlap with any other particle, as a fraction of the smaller
            diameter of the pair (default 0.01).

        Raises
        ------
        ValueError
            Naming the index and value of a bad position, diameter, or overlapping pair.
        """
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim == 1 and pos.shape[0] == 3:
            pos = pos.reshape(1, 3)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must have shape (n, 3), got {np.shape(positions)}")
        n = pos.shape[0]
        d = np.broadcast_to(np.asarray(diameters, dtype=np.float64), (n,)).copy() if np.ndim(diameters) == 0 \
            else np.asarray(diameters, dtype=np.float64).reshape(-1)
        if d.shape[0] != n:
            raise ValueError(f"diameters has {d.shape[0]} entries, positions has {n}")
        bad = np.flatnonzero(~(np.isfinite(d) & (d > 0)))
        if bad.size:
            raise ValueError(f"diameters must be > 0 m: index {bad[0]} has {d[bad[0]]!r}")
        bad = np.flatnonzero(~np.all(np.isfinite(pos), axis=1))
        if bad.size:
            raise ValueError(f"positions must be finite: index {bad[0]} has {pos[bad[0]].tolist()}")
        pos = self._wrapped(pos)
        for a in range(3):
            if self._periodic[a]:
                continue
            out = np.flatnonzero((pos[:, a] < self._box_lo[a]) | (pos[:, a] > self._box_hi[a]))
            if out.size:
                k = out[0]
                raise ValueError(f"positions: particle {k} at {pos[k].tolist()} is outside the box "
                                 f"along {'xyz'[a]} [{self._box_lo[a]}, {self._box_hi[a]}]")

        def vec(arr, name):
            if arr is None:
                return np.zeros((n, 3))
            arr = np.asarray(arr, dtype=np.float64)
            if arr.shape != (n, 3) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be a finite ({n}, 3) array, got shape {arr.shape}")
            return arr

        vel, omg = vec(velocities, "velocities"), vec(angular_velocities, "angular_velocities")
        cls = self._class_of(material)
        fr = np.broadcast_to(np.asarray(frozen, dtype=np.bool_), (n,)).copy()
        if not 0 <= overlap_tolerance < 1:
            raise ValueError(f"overlap_tolerance = {overlap_tolerance!r} is invalid: must be in [0, 1)")
        if n == 0:
            return np.zeros(0, np.int64)
        self._check_overlaps(pos, 0.5 * d, overlap_tolerance)
        radius = 0.5 * d
        mtype = np.full(n, cls, np.int32)
        mass, inv_mass, inv_inertia, body_mass = self._derived(radius, mtype)
        vel[fr] = 0.0
        omg[fr] = 0.0
        new_ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        nw = len(self._walls)
        extra = dict(_pos=pos, _vel=vel, _omega=omg, _force=np.zeros((n, 3)), _torque=np.zeros((n, 3)),
                     _xref=pos.copy(), _radius=radius, _mass=mass, _inv_mass=inv_mass,
                     _inv_inertia=inv_inertia, _body_mass=body_mass, _mtype=mtype, _frozen=fr,
                     _ids=new_ids, _wall_hist=np.zeros((n, nw, 3)),
                     _wall_near=np.full(n, 255, np.uint8), _asleep=np.zeros(n, np.uint8),
                     _calm=np.zeros(n, np.int64))
        for name in self._PER_PARTICLE:
            setattr(self, name, np.ascontiguousarray(np.concatenate([getattr(self, name), extra[name]])))
        self._old_index = np.concatenate([self._old_index, np.full(n, -1, np.int64)])
        self._full_rebuild = True
        self._order = None
        self._list_valid = False
        self._forces_valid = False
        self._update_dt_and_skin()
        return new_ids

    def _check_overlaps(self, pos, radius, tol):
        from scipy.spatial import cKDTree

        allpos = np.concatenate([self._wrapped(self._pos), pos])
        allr = np.concatenate([self._radius, radius])
        n_old = self._pos.shape[0]
        shift = allpos.min(axis=0)
        span = allpos.max(axis=0) - shift
        boxsize = np.where(self._periodic, self._box_len, 2.0 * span + 8.0 * allr.max() + 1.0)
        pts = allpos - np.where(self._periodic, self._box_lo, shift)
        pts = np.where(self._periodic, np.mod(pts, boxsize), pts)
        # search by size class, so a fine looks for fines within fine distances only
        level, rmax = assign_levels(allr)
        new_index = np.arange(n_old, allr.size)
        parts_a, parts_b, parts_v = [], [], []
        for lb in range(rmax.size):
            all_b = np.flatnonzero(level == lb)
            if all_b.size == 0:
                continue
            tree = cKDTree(pts[all_b], boxsize=boxsize)
            for la in range(rmax.size):
                new_a = new_index[level[n_old:] == la]
                if new_a.size == 0:
                    continue
                hits = cKDTree(pts[new_a], boxsize=boxsize).sparse_distance_matrix(
                    tree, rmax[la] + rmax[lb], output_type="ndarray")
                parts_a.append(new_a[hits["i"]] - n_old)
                parts_b.append(all_b[hits["j"]])
                parts_v.append(hits["v"])
        a = np.concatenate(parts_a).astype(np.int64)
        b = np.concatenate(parts_b).astype(np.int64)
        dist_all = np.concatenate(parts_v)
        ia = n_old + a
        keep = (b != ia) & ~((b >= n_old) & (b < ia))
        a, b, ia, dist = a[keep], b[keep], ia[keep], dist_all[keep]
        overlap = allr[ia] + allr[b] - dist
        bad = np.flatnonzero(overlap > tol * 2.0 * np.minimum(allr[ia], allr[b]))
        if bad.size:
            k = bad[np.lexsort((b[bad], a[bad]))[0]]
            other = (f"new particle {b[k] - n_old}" if b[k] >= n_old
                     else f"existing particle id {int(self._ids[b[k]])}")
            raise ValueError(
                f"positions: new particle {a[k]} at {pos[a[k]].tolist()} overlaps {other} by "
                f"{overlap[k]:.3g} m (> {tol:g} x the smaller diameter)")

    def _update_dt_and_skin(self) -> None:
        if self.n_particles == 0:
            return
        if self._dt_user is None:
            tr = min(float(rayleigh_time(self._radius[self._mtype == c].min(), self._materials[c]))
                     for c in np.unique(self._mtype))
            dt = self._dt_fraction * tr
            if self._dt is None or dt < self._dt:
                self._time_origin, self._step_origin = self.time, self._step
                self._dt = dt
        if self._skin_user is None:
            skin = (SKIN_SLEEPING if self._sleep is not None else SKIN) * 2.0 * float(self._radius.min())
            if self._skin is None or skin < self._skin:
                self._skin = skin
                self._full_rebuild = True

    def _rows_of(self, ids_or_mask) -> np.ndarray:
        arr = np.asarray(ids_or_mask)
        if arr.dtype == np.bool_:
            if arr.shape != (self.n_particles,):
                raise ValueError(f"mask must have {self.n_particles} entries (ascending-id order), got {arr.shape}")
            return np.sort(self._id_order()[arr])
        ids = arr.astype(np.int64).reshape(-1)
        order = self._id_order()
        sorted_ids = self._ids[order]
        k = np.searchsorted(sorted_ids, ids)
        k = np.minimum(k, max(sorted_ids.size - 1, 0))
        missing = np.flatnonzero((sorted_ids.size == 0) | (sorted_ids[k] != ids)) if ids.size else np.zeros(0, int)
        if missing.size:
            raise ValueError(f"ids: particle id {int(ids[missing[0]])} does not exist")
        return np.sort(order[k])

    def remove_particles(self, ids_or_mask) -> None:
        """Remove particles by id (or ascending-id boolean mask); ids are recorded in
        :attr:`removed_ids`."""
        rows = self._rows_of(ids_or_mask)
        if rows.size == 0:
            return
        keep = np.ones(self.n_particles, np.bool_)
        keep[rows] = False
        self.removed_ids.extend(int(i) for i in self._ids[rows])
        self._permute(np.flatnonzero(keep))
        self.wake_all()  # a removed grain may have carried sleeping ones
        self._list_valid = False
        self._forces_valid = False

    def ids_outside_box(self) -> np.ndarray:
        """Ids of particles whose centre lies outside the box along a non-periodic axis."""
        out = np.zeros(self.n_particles, np.bool_)
        for a in range(3):
            if not self._periodic[a]:
                out |= (self._pos[:, a] < self._box_lo[a]) | (self._pos[:, a] > self._box_hi[a])
        return np.sort(self._ids[out])

    def set_frozen(self, ids_or_mask, frozen: bool = True) -> None:
        """Freeze (velocities set to zero, no integration) or unfreeze particles."""
        rows = self._rows_of(ids_or_mask)
        self._asleep[rows] = 0
        self._calm[rows] = 0
        self._full_rebuild = True     # the list leaves out frozen-frozen pairs: rebuild it in full
        if frozen:
            self._frozen[rows] = True
            self._vel[rows] = 0.0
            self._omega[rows] = 0.0
            self._force[rows] = 0.0
            self._torque[rows] = 0.0
        else:
            self._frozen[rows] = False
            self._forces_valid = False
            self._list_valid = False  # the list leaves out pairs of two frozen particles

    # --------------------------------------------------------- neighbour list
    def _rebuild(self) -> None:
        n = self.n_particles
        for a in range(2):
            if self._periodic[a]:
                self._pos[:, a] = self._box_lo[a] + np.mod(self._pos[:, a] - self._box_lo[a], self._box_len[a])
        rmax_all = float(self._radius.max())
        for a in range(2):
            if self._periodic[a] and self._box_len[a] <= 2.0 * (2.0 * rmax_all + self._skin):
                raise ValueError(f"box: the periodic length along {'xy'[a]} ({self._box_len[a]} m) must exceed "
                                 f"2 x (largest diameter + skin) = {2.0 * (2.0 * rmax_all + self._skin)} m")
        # a full build when the particles, their frozen flags or the skin changed, on the
        # spatial sort's schedule (every sort_every-th build), or when most particles moved;
        # else an update around the particles that moved (asleep and frozen ones do not)
        sort_due = (self._n_rebuilds + self._n_updates) % self._sort_every == 0 and n > 1
        new_levels = self._full_rebuild or sort_due or self._levels is None   # radii or their order changed
        moved = None
        if not (self._full_rebuild or sort_due):
            moved = np.any(self._pos != self._xref, axis=1)
            if int(moved.sum()) > n // 3:      # past ~0.4 n an update costs more than a build
                moved = None
        if sort_due:
            cell = 2.0 * float(self._radius.min()) + self._skin
            lo = self._pos.min(axis=0)
            k = np.floor((self._pos - lo) / cell).astype(np.int64)
            nk = k.max(axis=0) + 1
            key = (k[:, 2] * nk[1] + k[:, 1]) * nk[0] + k[:, 0]
            self._permute(np.argsort(key, kind="stable"))
        if new_levels:                         # size classes of the (sorted) particles
            self._levels = assign_levels(self._radius)
        level, rmax = self._levels
        if moved is not None:
            # only some particles moved (the others sleep or are frozen): update the list
            update = update_neighbour_list if self._threaded() else update_neighbour_list_serial
            self._offsets, self._nbr, self._hist, self._t_offsets, self._t_entries, self._t_rows = update(
                self._pos, self._radius, self._frozen, level, rmax, float(self._skin), self._box_lo,
                self._box_len, self._periodic, self._ids, moved, self._offsets, self._nbr, self._hist)
            self._n_updates += 1
        else:
            build = build_neighbour_list if self._threaded() else build_neighbour_list_serial
            self._offsets, self._nbr, self._hist, self._t_offsets, self._t_entries, self._t_rows = build(
                self._pos, self._radius, self._frozen, level, rmax, float(self._skin), self._box_lo, self._box_len,
                self._periodic, self._ids, self._old_index, self._offsets, self._nbr, self._list_ids,
                self._hist)
            self._n_rebuilds += 1
            self._full_rebuild = False
        self._alloc_pair_scratch()
        self._wall_near = near_walls(self._pos, self._radius, float(self._skin), self._wall_axis,
                                     self._wall_sign, self._wall_pos)
        self._list_ids = self._ids.copy()
        self._old_index = np.arange(n, dtype=np.int64)
        self._xref = self._pos.copy()
        self._list_valid = True

    def _threaded(self) -> bool:
        """Whether the list builds and force passes outside the step loop use threads: as
        :meth:`_parallel`, unless the step loop's timing (:class:`_KernelChooser`) found one
        thread faster."""
        if not self._parallel():
            return False
        best = self._chooser.prefers_threaded() if self.choose_kernels else None
        return best is None or best

    def _parallel(self) -> bool:
        if self._threads is not None:
            numba.set_num_threads(int(self._threads))
        return numba.get_num_threads() > 1 and self.n_particles >= self.serial_below

    def _kernel_args(self):
        """Pair tables, fluid density, viscosity, and the viscosity of the fluid's torque on
        spinning grains (0 without fluid or with ``Fluid(drag_torque=False)``)."""
        t = self._tables
        rho_w = self._fluid.density if self._fluid is not None else 0.0
        mu_w = self._fluid.viscosity if self._fluid is not None else 0.0
        mu_spin = mu_w if (self._fluid is not None and self._fluid.drag_torque) else 0.0
        return (t, rho_w, mu_w, mu_spin)

    def _sleep_arguments(self) -> tuple[float, float, int]:
        """Squared quiet and wake speeds (m2/s2) and quiet steps of the kernels (0: sleeping off)."""
        if self._sleep is None:
            return 0.0, 0.0, 0
        u = self._sleep.speed_threshold(2.0 * float(self._radius.min()), float(np.linalg.norm(self._gravity)))
        return u * u, (self._sleep.wake * u) ** 2, self._sleep.steps(self._dt)

    def _step_arguments(self, steps: int, start_at_force: bool, chunk_disp: np.ndarray,
                        chunk_step: np.ndarray) -> tuple:
        """The arguments of :func:`.integrate.run_steps` for ``steps`` steps of the current state
        (``chunk_disp``, ``chunk_step``: its per-chunk scratch, one entry per chunk of work)."""
        t, rho_w, mu_w, mu_spin = self._kernel_args()
        sleep_v2, wake_v2, sleep_steps = self._sleep_arguments()
        return (steps, start_at_force, self._dt, self._pos, self._vel, self._omega, self._force,
                self._torque, self._xref, self._radius, self._mass, self._inv_mass,
                self._inv_inertia, self._body_mass, self._mtype, self._frozen,
                self._asleep, self._calm, sleep_v2, wake_v2, sleep_steps,
                self._offsets, self._nbr, self._hist, self._t_offsets, self._t_entries,
                self._t_rows, self._pair,
                t.ystar, t.gstar, t.damp, t.tratio, t.friction, self._wall_axis,
                self._wall_sign, self._wall_pos, self._wall_hist, self._wall_near,
                t.wall_ystar, t.wall_gstar, t.wall_damp, t.wall_tratio, t.wall_friction,
                self._gravity, rho_w, mu_w, mu_spin, self._box_len, self._periodic, 0.5 * self._skin,
                chunk_disp, chunk_step)

    def _compute_forces(self) -> None:
        t, rho_w, mu_w, mu_spin = self._kernel_args()
        kernel = compute_forces if self._threaded() else compute_forces_serial
        kernel(self._pos, self._vel, self._omega, self._force, self._torque, self._radius,
               self._mass, self._inv_mass, self._body_mass, self._mtype, self._frozen, self._asleep,
               self._offsets, self._nbr, self._hist, self._t_offsets, self._t_entries,
               self._pair, t.ystar, t.gstar, t.damp,
               t.tratio, t.friction, self._wall_axis, self._wall_sign, self._wall_pos,
               self._wall_hist, self._wall_near, t.wall_ystar, t.wall_gstar, t.wall_damp, t.wall_tratio, t.wall_friction,
               self._gravity, rho_w, mu_w, mu_spin, self._box_len, self._periodic, self._dt)
        self._forces_valid = True

    # -------------------------------------------------------------------- run
    def run(self, steps: int | None = None, duration: float | None = None, progress: bool = False,
            callback=None, callback_interval: float | None = None) -> None:
        """Advance the simulation.

        Parameters
        ----------
        steps : int, optional
            Number of time steps; or
        duration : float, s, optional
            Simulated time (rounded to whole steps).  Give exactly one of the two.
        progress : bool
            Show a tqdm bar (quiet anyway when the ``CI`` environment variable is set).
        callback : callable, optional
            ``callback(sim)`` every ``callback_interval`` s of simulated time (rounded to
            whole steps, at least one); returning ``True`` stops the run.
        callback_interval : float, s, optional
            Required with ``callback``.
        """
        if self.n_particles == 0:
            raise ValueError("run: the simulation has no particles (add_particles first)")
        if (steps is None) == (duration is None):
            raise ValueError("run: give exactly one of steps= or duration=")
        if steps is None:
            if not (math.isfinite(duration) and duration >= 0):
                raise ValueError(f"run: duration = {duration!r} is invalid: must be >= 0 s")
            steps = int(round(duration / self._dt))
        if not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise ValueError(f"run: steps = {steps!r} is invalid: must be an integer >= 0")
        steps = int(steps)
        cb_steps = None
        if callback is not None:
            if callback_interval is None or not callback_interval > 0:
                raise ValueError(f"run: callback_interval = {callback_interval!r} must be > 0 s with a callback")
            cb_steps = max(1, int(round(callback_interval / self._dt)))
        if self._threads is not None:
            numba.set_num_threads(int(self._threads))
        if not self._list_valid:
            self._rebuild()
        if not self._forces_valid:
            self._compute_forces()
        nchunk = max(1, min(self.n_particles, 8 * numba.get_num_threads()))
        chunk_disp = np.zeros(nchunk)
        chunk_step = np.zeros(nchunk)
        parallel = self._parallel()
        chooser = self._chooser if (parallel and self.choose_kernels) else None
        bar = output.Progress(steps, progress)
        pchunk = max(1, int(3e6 // max(self.n_particles, 1)))
        done = 0
        warned = False
        start_at_force = False
        try:
            while done < steps:
                todo = steps - done
                if cb_steps is not None:
                    todo = min(todo, cb_steps - done % cb_steps)
                if bar.enabled:
                    todo = min(todo, pchunk)
                threaded = chooser.pick() if chooser is not None else parallel
                kernel = run_steps if threaded else run_steps_serial
                t_call = time.perf_counter()
                n_done, status, max_step = kernel(*self._step_arguments(todo, start_at_force, chunk_disp,
                                                                         chunk_step))
                if chooser is not None:
                    chooser.record(threaded, time.perf_counter() - t_call, n_done)
                if max_step > 0.5 * self._skin and not warned:
                    warned = True
                    warnings.warn(f"a particle moved {max_step:.3g} m in one step, more than half the "
                                  f"skin ({0.5 * self._skin:.3g} m): reduce dt or increase skin",
                                  RuntimeWarning, stacklevel=2)
                if status == STATUS_REBUILD:
                    # step n_done has drifted; finish it after the rebuild
                    self._rebuild()
                    self._order = None
                    start_at_force = True
                    self._step += n_done
                    done += n_done
                    bar.update(n_done, self.n_particles, self.time)
                    continue
                start_at_force = False
                self._step += n_done
                done += n_done
                bar.update(n_done, self.n_particles, self.time)
                if cb_steps is not None and done % cb_steps == 0:
                    if callback(self):
                        break
        finally:
            bar.close()
        self._order = None

    # -------------------------------------------------------------- analysis
    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the non-frozen particles, J."""
        m = ~self._frozen
        trans = 0.5 * np.sum(self._mass[m] * np.sum(self._vel[m] ** 2, axis=1))
        rot = 0.5 * np.sum(np.sum(self._omega[m] ** 2, axis=1) / self._inv_inertia[m])
        return float(trans + rot)

    def contacts(self) -> Contacts:
        """Touching pairs (each once) and wall contacts of the current state, by id.

        Forces are evaluated from the stored tangential histories and the current
        velocities (not advanced).
        """
        if not self._list_valid:
            self._rebuild()
        t = self._tables
        oi, oj, ow, od, on, ofn, oft = report_contacts(
            self._pos, self._vel, self._omega, self._radius, self._mass, self._mtype, self._frozen,
            self._offsets, self._nbr, self._hist, t.ystar, t.gstar, t.damp, t.tratio, t.friction,
            self._box_len, self._periodic, float(self._dt or 0.0), self._wall_axis, self._wall_sign,
            self._wall_pos, self._wall_hist, t.wall_ystar, t.wall_gstar, t.wall_damp, t.wall_tratio, t.wall_friction)
        names = np.array([""] + self._walls, dtype=object)
        return Contacts(id_i=self._ids[oi], id_j=np.where(oj >= 0, self._ids[np.maximum(oj, 0)], -1),
                        wall=names[ow + 1], overlap=od, normal=on, normal_force=ofn,
                        tangential_force=oft)

    def snapshot(self) -> Snapshot:
        """The particles now, as a :class:`~bedsorting.io.snapshot.Snapshot`."""
        return Snapshot(positions=self.positions, diameters=self.diameters, material=self.material,
                        time=self.time, ids=self.ids, velocities=self.velocities,
                        angular_velocities=self.angular_velocities, frozen=self.frozen,
                        box_lo=self._box_lo, box_hi=self._box_hi, periodic=self._periodic,
                        step=self._step, metadata={"producer": "bedsorting.dem",
                                                   "dt": self._dt, "walls": self._walls})

    def write_dump(self, path) -> Path:
        """LAMMPS text dump (``id type x y z radius vx vy vz``; ids and types 1-based)."""
        return output.write_lammps_dump(path, self._step, self._box_lo, self._box_hi, self._periodic,
                                        self.ids, self.material, self.positions, 0.5 * self.diameters,
                                        self.velocities)

    # ------------------------------------------------------------ checkpoint
    def _config(self) -> dict:
        pairs = lambda tb: [[a, b, float(v)] for (a, b), v in tb.items()]  # noqa: E731
        return {
            "materials": {nm: m.to_dict() for nm, m, av in zip(self._class_names, self._materials, self._available) if av},
            "wall_material": self._wall_material.to_dict(),
            "box": [self._box_lo.tolist(), self._box_hi.tolist()],
            "periodic": [bool(p) for p in self._periodic[:2]], "walls": self._walls,
            "gravity": self._gravity.tolist(),
            "fluid": None if self._fluid is None else self._fluid.to_dict(),
            "dt": self._dt_user, "dt_fraction": self._dt_fraction, "skin": self._skin_user,
            "threads": self._threads, "sort_every": self._sort_every,
            "pair_restitution": pairs(self._pair_restitution), "pair_friction": pairs(self._pair_friction),
            "sleep": None if self._sleep is None else self._sleep.to_dict(),
        }

    _STATE_ARRAYS = _PER_PARTICLE + ("_offsets", "_nbr", "_hist", "_list_ids", "_old_index",
                                     "_t_offsets", "_t_entries", "_t_rows")

    #: state arrays newer than the checkpoint format, rebuilt from the others
    _ADDED_LATER = {
        "asleep": lambda a: np.zeros(a["ids"].shape[0], np.uint8),
        "calm": lambda a: np.zeros(a["ids"].shape[0], np.int64),
        "t_rows": lambda a: (np.searchsorted(a["offsets"], a["t_entries"], side="right") - 1).astype(np.int32),
    }

    def save_checkpoint(self, path) -> Path:
        """Write the full state (particles, lists, contact histories, counters) atomically.

        A run continued from :meth:`load_checkpoint` is bit-identical to an uninterrupted
        one.
        """
        arrays = {name.lstrip("_"): getattr(self, name) for name in self._STATE_ARRAYS}
        meta = {"config": self._config(), "class_names": self._class_names,
                "state": {"dt": self._dt, "skin": self._skin, "step": self._step,
                          "time_origin": self._time_origin, "step_origin": self._step_origin,
                          "next_id": self._next_id, "n_rebuilds": self._n_rebuilds,
                          "n_updates": self._n_updates, "full_rebuild": self._full_rebuild,
                          "list_valid": self._list_valid, "forces_valid": self._forces_valid,
                          "removed_ids": self.removed_ids}}
        return output.save_npz_atomic(path, arrays, meta)

    @classmethod
    def load_checkpoint(cls, path) -> "Simulation":
        """Rebuild a :class:`Simulation` from :meth:`save_checkpoint`."""
        arrays, meta = output.load_npz(path)
        cfg = meta["config"]
        names = meta["class_names"]
        material = {nm: Material.from_dict(cfg["materials"][nm]) for nm in names if nm in cfg["materials"]}
        unpair = lambda rows: {(a, b): v for a, b, v in rows}  # noqa: E731
        sim = cls(material=material, box=cfg["box"], periodic=cfg["periodic"], walls=cfg["walls"],
                  gravity=cfg["gravity"], fluid=None if cfg["fluid"] is None else Fluid(**cfg["fluid"]),
                  dt=cfg["dt"], dt_fraction=cfg["dt_fraction"], skin=cfg["skin"], threads=cfg["threads"],
                  wall_material=Material.from_dict(cfg["wall_material"]),
                  pair_restitution=unpair(cfg["pair_restitution"]), pair_friction=unpair(cfg["pair_friction"]),
                  sort_every=cfg["sort_every"],
                  sleep=Sleep(**cfg["sleep"]) if cfg.get("sleep") else None)
        if sim._class_names != names:
            raise ValueError(f"{path}: class names {names} do not match the rebuilt {sim._class_names}")
        for name in cls._STATE_ARRAYS:
            key = name.lstrip("_")
            if key in arrays:
                setattr(sim, name, np.ascontiguousarray(arrays[key]))
            elif key in cls._ADDED_LATER:  # a checkpoint of an older version
                setattr(sim, name, cls._ADDED_LATER[key](arrays))
            else:
                raise ValueError(f"{path}: checkpoint has no array {key!r}")
        st = meta["state"]
        sim._dt, sim._skin, sim._step = st["dt"], st["skin"], st["step"]
        sim._time_origin, sim._step_origin = st["time_origin"], st["step_origin"]
        sim._next_id, sim._n_rebuilds = st["next_id"], st["n_rebuilds"]
        sim._n_updates = st.get("n_updates", 0)
        # older checkpoints: a full build first; any: a full one if particles changed since the
        # list was built (a checkpoint of this format before the flag followed additions)
        sim._full_rebuild = bool(st.get("full_rebuild", True)) or not np.array_equal(
            sim._old_index, np.arange(sim.n_particles))
        sim._list_valid, sim._forces_valid = st["list_valid"], st["forces_valid"]
        sim.removed_ids = list(st["removed_ids"])
        sim._alloc_pair_scratch()
        sim._order = None
        return sim

    def __repr__(self) -> str:
        return (f"Simulation(n_particles={self.n_particles}, time={self.time:.6g} s, step={self._step}, "
                f"dt={self._dt}, walls={self._walls}, periodic={self._periodic[:2].tolist()})")
