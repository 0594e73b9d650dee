"""A run configuration as LAMMPS commands: the one place where our physics is mapped onto LAMMPS.

Used by the LAMMPS engine adapter (:mod:`bedsorting.experiments.lammps_engine`, which sends
these commands to a LAMMPS instance through its Python module) and by the deck writer
(:mod:`bedsorting.experiments.lammps_export`, which writes them into an input deck for a
cluster).  Nothing here needs LAMMPS: the commands are strings.

The mapping (docs/design.md section 3; LAMMPS 2025.7.22, GRANULAR package):

* **Contact law.** ``pair_style granular`` with ``hertz/material Y e nu tangential mindlin NULL
  x_t mu damping coeff_restitution`` and ``x_t = sqrt(2 (1 - nu) / (2 - nu))``: Hertz normal
  force, Mindlin tangential spring with history and the Coulomb cap, restitution-based damping,
  so that LAMMPS' tangential damping equals LIGGGHTS' ``gamma_t`` (the LAMMPS peer,
  ``shared/peers/lammps``).  Two small differences remain (LAMMPS rescales the tangential
  history to keep its magnitude where we project it, and uses the full radii for the relative
  rotational velocity where we use the contact radii ``R - delta/2``).  Walls: ``fix wall/gran``
  with the same law (``R* = R_i``, ``m* = m_i``).
* **Gravity with buoyancy.** ``fix gravity`` of ``(1 - rho_w/rho_s) g``: equal to our
  ``m g - rho_w V g`` for one grain density (every preset).
* **Drag** of quiescent water, our Schiller-Naumann law exactly (:mod:`bedsorting.dem.fluid`):
  atom-style variables (which may use ``radius`` and the velocity components) give
  ``F = -3 pi mu d v (1 + 0.15 Re^0.687)`` below ``Re = rho_w |v| d / mu = 1000`` and
  ``-1/2 rho_w 0.44 (pi d^2/4) |v| v`` above, applied with ``fix addforce`` to the integrated
  grains.  LAMMPS applies it at ``post_force`` with the half-step velocities, as our engine does.
* **Fluid torque on spin.** LAMMPS has no per-atom torque from a variable in this release, so the
  closest fix is ``fix viscous/sphere``: ``T = -gamma_t omega`` with one coefficient per atom
  type.  We set ``gamma_t = pi mu d_t^3``, our Stokes torque (``Re_w <= 32``), for the diameter
  ``d_t`` of each type: exact for uniform fines at low spin; for graded fines each of
  :data:`SIZE_BINS` geometric size classes is its own type (``d_t`` the geometric centre of the
  class: the torque of a grain is off by at most the ratio of its class's edges to its centre,
  cubed).  What differs: above ``Re_w = rho_w |omega| d^2 / mu = 32`` our engine uses the
  Dennis et al. / Sawatzki torque, larger than Stokes; LAMMPS keeps the Stokes torque there.
* **Frozen grains** are in group ``frozen``: not integrated, in every contact with a mobile
  grain; pairs of two frozen grains are excluded from the neighbour lists (as in our engine).
* **Types.** Type 1 is gravel (``GRAVEL``), types 2.. fines (``FINE``).
* **Neighbours.** ``neighbor SKIN multi`` with one collection for the gravel and one for the
  fines (``neigh_modify multi``: the hierarchical grid of our engine), rebuilt when a grain
  moved half the skin (``every 1 delay 0 check yes``); the skin is ``engine.skin`` or our
  engine's default, 0.2 x the smallest diameter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bedsorting.experiments.config import RunConfig
from bedsorting.experiments.engine import box_of, time_step, walls_of
from bedsorting.experiments.sizes import size_bounds

__all__ = ["AtomTypes", "SIZE_BINS", "GRAVEL_TYPE", "lmp_number", "boundary_of", "granular_model", "tangential_damping_ratio",
           "effective_gravity", "box_commands", "physics_commands", "skin_of", "WALL_FIXES"]

GRAVEL_TYPE = 1
#: size classes (atom types) of graded fines: each carries its own fluid-torque coefficient
SIZE_BINS = 32
#: our default Verlet skin as a fraction of the smallest diameter (bedsorting.dem.Simulation)
SKIN_FRACTION = 0.2
#: fix ids of the walls (fixed: a restart file holds their contact histories under these ids)
WALL_FIXES = {"x": "bs_wall_x", "y": "bs_wall_y", "z": "bs_wall_z"}


def lmp_number(value: float) -> str:
    """A number as LAMMPS reads it back exactly (17 significant digits)."""
    return f"{float(value):.17g}"


@dataclass(frozen=True)
class AtomTypes:
    """Atom types of a run: type 1 gravel, types 2.. fines (one, or :data:`SIZE_BINS` size classes).

    ``fine_edges`` are the class boundaries of graded fines (m, geometric), empty for uniform
    fines; ``fine_diameters`` the diameter each fine type stands for in the fluid torque.

    Examples
    --------
    >>> t = AtomTypes(gravel_diameter=0.01, fine_diameters=(0.002,), fine_edges=())
    >>> t.count, t.fine_type([0.002, 0.002]).tolist()
    (2, [2, 2])
    """

    gravel_diameter: float
    fine_diameters: tuple[float, ...]
    fine_edges: tuple[float, ...]

    @classmethod
    def of_config(cls, cfg: RunConfig) -> "AtomTypes":
        lo, hi = size_bounds(*cfg.size_distribution("fines"))
        if hi <= lo * (1.0 + 1e-12):
            return cls(cfg.gravel_diameter, (float(lo),), ())
        edges = np.geomspace(lo, hi, SIZE_BINS + 1)
        return cls(cfg.gravel_diameter, tuple(float(x) for x in np.sqrt(edges[1:] * edges[:-1])),
                   tuple(float(x) for x in edges))

    @property
    def count(self) -> int:
        """Number of atom types."""
        return 1 + len(self.fine_diameters)

    def fine_type(self, diameters) -> np.ndarray:
        """Atom type of fines of these diameters (m)."""
        d = np.asarray(diameters, float).reshape(-1)
        if not self.fine_edges:
            return np.full(d.shape, GRAVEL_TYPE + 1, np.int32)
        k = np.searchsorted(np.asarray(self.fine_edges[1:-1]), d, side="right")
        return (GRAVEL_TYPE + 1 + k).astype(np.int32)

    def torque_diameters(self) -> list[float]:
        """The diameter (m) of every type, 1 to :attr:`count`, in the fluid torque."""
        return [self.gravel_diameter, *self.fine_diameters]


def tangential_damping_ratio(poisson_ratio: float) -> float:
    """``x_t = sqrt(2 (1 - nu) / (2 - nu))``: LAMMPS' tangential damping over its normal one that
    equals LIGGGHTS' (and our) ``gamma_t / gamma_n = sqrt(S_t / S_n)`` (docs/design.md section 3)."""
    return math.sqrt(2.0 * (1.0 - poisson_ratio) / (2.0 - poisson_ratio))


def granular_model(cfg: RunConfig) -> str:
    """The ``pair_coeff`` / ``fix wall/gran`` model words of our contact law (module doc)."""
    nu = cfg["material.poisson_ratio"]
    return (f"hertz/material {lmp_number(cfg['material.youngs_modulus'])} {lmp_number(cfg['material.restitution'])} {lmp_number(nu)} "
            f"tangential mindlin NULL {lmp_number(tangential_damping_ratio(nu))} {lmp_number(cfg['material.friction'])} "
            f"damping coeff_restitution")


def effective_gravity(cfg: RunConfig) -> float:
    """``(1 - rho_w / rho_s) g`` in water, ``g`` dry (m/s^2): gravity with buoyancy."""
    g = 9.81
    if cfg["fluid.enabled"]:
        return g * (1.0 - cfg["fluid.density"] / cfg["material.density"])
    return g


def skin_of(cfg: RunConfig) -> float:
    """Verlet skin (m): ``engine.skin`` or 0.2 x the smallest diameter of the feeding phase."""
    from bedsorting.experiments.engine import smallest_diameter

    return cfg["engine.skin"] or SKIN_FRACTION * smallest_diameter(cfg, "feed")


def boundary_of(cfg: RunConfig) -> str:
    # 'm' (shrink-wrapped, at least the box) where there is no periodicity: a grain that leaves
    # the box (an open floor) is kept, as in our engine, until the feeder removes it
    sides = ["p" if cfg["domain.periodic_x"] else "m", "p" if cfg["domain.periodic_y"] else "m", "m"]
    return " ".join(sides)


def box_commands(cfg: RunConfig, types: AtomTypes) -> list[str]:
    """Units, atom style, boundaries and the empty box (``create_box``), groups ``frozen`` and
    ``mobile`` (a new run; a restart file holds all of these)."""
    lo, hi = box_of(cfg)
    return [
        "units si", "atom_style sphere", "atom_modify map array", "dimension 3",
        f"boundary {boundary_of(cfg)}", "newton off", "comm_modify vel yes",
        f"region bs_box block {lmp_number(lo[0])} {lmp_number(hi[0])} {lmp_number(lo[1])} {lmp_number(hi[1])} {lmp_number(lo[2])} {lmp_number(hi[2])} units box",
        f"create_box {types.count} bs_box",
        "group frozen empty", "group mobile empty",
    ] + pair_commands(cfg)


def type_max_diameters(cfg: RunConfig) -> list[float]:
    """The largest diameter (m) of every atom type of ``cfg`` (:class:`AtomTypes`), 1 to its count:
    the gravel's upper size bound, each fine class's upper edge (or the uniform fines' diameter)."""
    types = AtomTypes.of_config(cfg)
    gravel_hi = size_bounds(*cfg.size_distribution("gravel"))[1]
    fines = list(types.fine_edges[1:]) if types.fine_edges else list(types.fine_diameters)
    return [float(gravel_hi), *(float(d) for d in fines)]


def pair_commands(cfg: RunConfig) -> list[str]:
    """The contact law between grains (held by a restart file), with every type pair's cutoff
    given (the sum of the two types' largest radii, what pair granular derives from the atoms it
    finds): LAMMPS then never derives a cutoff from the atoms present when a run starts, where a
    type without atoms yet (fines not fed, or all removed) has no radius to derive it from."""
    model = granular_model(cfg)
    d = type_max_diameters(cfg)
    return (["pair_style granular", f"pair_coeff * * {model}"]
            + [f"pair_coeff {i + 1} {j + 1} {model} cutoff {lmp_number(0.5 * (d[i] + d[j]))}"
               for i in range(len(d)) for j in range(i, len(d))])


def wall_commands(cfg: RunConfig) -> list[str]:
    """``fix wall/gran`` for every wall of the feeding phase (engine.walls_of)."""
    lo, hi = box_of(cfg)
    walls = set(walls_of(cfg, "feed"))
    out = []
    for axis, k in (("x", 0), ("y", 1), ("z", 2)):
        low, high = f"{axis}lo" in walls, f"{axis}hi" in walls
        if low or high:
            bounds = f"{lmp_number(lo[k]) if low else 'NULL'} {lmp_number(hi[k]) if high else 'NULL'}"
            out.append(f"fix {WALL_FIXES[axis]} mobile wall/gran granular {granular_model(cfg)} {axis}plane {bounds}")
    return out


def fluid_commands(cfg: RunConfig, types: AtomTypes) -> list[str]:
    """Drag (exact Schiller-Naumann, atom-style variables) and the Stokes torque on spin
    (``fix viscous/sphere`` per type) of the module doc; none without fluid."""
    if not cfg["fluid.enabled"]:
        return []
    rho, mu = cfg["fluid.density"], cfg["fluid.viscosity"]
    out = [
        "variable bs_speed atom sqrt(vx*vx+vy*vy+vz*vz)",
        f"variable bs_re atom {lmp_number(2.0 * rho / mu)}*radius*v_bs_speed",
        # c = 3 pi mu d (1 + 0.15 Re^0.687) below Re = 1000, 1/2 rho 0.44 pi d^2/4 |v| above
        f"variable bs_drag atom ternary(v_bs_re<1000,{lmp_number(6.0 * math.pi * mu)}*radius*(1+0.15*v_bs_re^0.687),"
        f"{lmp_number(0.5 * rho * 0.44 * math.pi)}*radius*radius*v_bs_speed)",
        "variable bs_fx atom -v_bs_drag*vx", "variable bs_fy atom -v_bs_drag*vy", "variable bs_fz atom -v_bs_drag*vz",
        "fix bs_drag mobile addforce v_bs_fx v_bs_fy v_bs_fz",
    ]
    if cfg["fluid.drag_torque"]:
        scale = " ".join(f"scale {t} {lmp_number(d ** 3)}" for t, d in enumerate(types.torque_diameters(), start=1))
        out.append(f"fix bs_spin mobile viscous/sphere {lmp_number(math.pi * mu)} {scale}")
    return out


def neighbour_commands(cfg: RunConfig, types: AtomTypes) -> list[str]:
    """Verlet lists with a skin, one collection for gravel and one for fines (module doc)."""
    fines = "2" if types.count == 2 else f"2*{types.count}"
    return [f"neighbor {lmp_number(skin_of(cfg))} multi", "neigh_modify delay 0 every 1 check yes",
            f"neigh_modify collection/type 2 1 {fines}", "neigh_modify exclude group frozen frozen"]


def physics_commands(cfg: RunConfig, types: AtomTypes, dt: float | None = None) -> list[str]:
    """Everything after the box (and after ``read_restart``, which holds the box, the atoms,
    their groups and the pair style with its contact histories): neighbours, walls, gravity with
    buoyancy, the fluid, integration of the mobile grains, the time step."""
    dt = time_step(cfg, "feed") if dt is None else dt
    return (neighbour_commands(cfg, types) + wall_commands(cfg)
            + [f"fix bs_gravity mobile gravity {lmp_number(effective_gravity(cfg))} vector 0 0 -1"]
            + fluid_commands(cfg, types)
            + ["fix bs_integrate mobile nve/sphere", f"timestep {lmp_number(dt)}", "thermo 0"])
