"""Build the engine of a run from its configuration: our :class:`bedsorting.dem.Simulation`, or
LAMMPS (:class:`bedsorting.experiments.lammps_engine.LammpsSimulation`) for the feeding phase
when ``engine.backend = "lammps"``.

The only module of :mod:`bedsorting.experiments` that knows the engines' constructors; the
engines (numba, LAMMPS) are imported inside the functions so that loading or validating a
config never compiles or loads anything.
"""
from __future__ import annotations

import math

from bedsorting.experiments.config import RunConfig
from bedsorting.experiments.sizes import size_bounds

__all__ = ["box_of", "walls_of", "time_step", "make_simulation", "load_checkpoint", "smallest_diameter"]

GRAVITY = (0.0, 0.0, -9.81)


def box_of(cfg: RunConfig) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Domain bounds ``((0, 0, 0), (length, width, height))``, m."""
    return (0.0, 0.0, 0.0), (cfg["domain.length"], cfg["domain.width"], cfg["domain.height"])


def walls_of(cfg: RunConfig, phase: str) -> tuple[str, ...]:
    """Walls present: side walls unless periodic, floor while pouring and if ``domain.floor`` is 'wall'."""
    walls = []
    if not cfg["domain.periodic_x"]:
        walls += ["xlo", "xhi"]
    if not cfg["domain.periodic_y"]:
        walls += ["ylo", "yhi"]
    if phase == "bed" or cfg["domain.floor"] == "wall":
        walls.append("zlo")
    return tuple(walls)


def smallest_diameter(cfg: RunConfig, phase: str) -> float:
    """Smallest grain diameter (m) that can appear in ``phase`` ('bed' or 'feed')."""
    d = size_bounds(*cfg.size_distribution("gravel"))[0]
    if phase == "feed":
        d = min(d, size_bounds(*cfg.size_distribution("fines"))[0])
    return d


def rayleigh_time(diameter: float, density: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time ``T_R = pi r sqrt(rho/G) / (0.1631 nu + 0.8766)``, ``G = Y/(2(1+nu))`` (docs/design.md section 3), s."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return math.pi * 0.5 * diameter * math.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def dt_fraction(cfg: RunConfig, phase: str) -> float:
    """The Rayleigh-time fraction of ``phase``: ``bed.dt_fraction`` for the bed when set, else
    ``engine.dt_fraction``."""
    if phase == "bed" and cfg["bed.dt_fraction"] > 0:
        return cfg["bed.dt_fraction"]
    return cfg["engine.dt_fraction"]


def time_step(cfg: RunConfig, phase: str) -> float:
    """Time step (s): ``engine.dt``, or :func:`dt_fraction` of the smallest grain's Rayleigh time."""
    if cfg["engine.dt"] > 0:
        return cfg["engine.dt"]
    d = smallest_diameter(cfg, phase)
    try:  # the engine's own formula (one place for each formula)
        from bedsorting.dem.material import Material, rayleigh_time as engine_rayleigh
    except ImportError:  # engine not importable: the same formula, written out above
        engine_rayleigh = None
    if engine_rayleigh is not None:
        material = Material(density=cfg["material.density"], youngs_modulus=cfg["material.youngs_modulus"],
                            poisson_ratio=cfg["material.poisson_ratio"], friction=cfg["material.friction"],
                            restitution=cfg["material.restitution"])
        return dt_fraction(cfg, phase) * float(engine_rayleigh(0.5 * d, material))
    args = (d, cfg["material.density"], cfg["material.youngs_modulus"], cfg["material.poisson_ratio"])
    return dt_fraction(cfg, phase) * rayleigh_time(*args)


def make_simulation(cfg: RunConfig, phase: str):
    """A new, empty Simulation for ``phase`` = 'bed' (pouring) or 'feed' (fine feeding).

    The feeding phase runs on LAMMPS when ``engine.backend`` is 'lammps'; the bed is always
    poured and settled by our engine, without sleeping (``engine.sleep`` acts on feeding).
    """
    if phase == "feed" and cfg["engine.backend"] == "lammps":
        from bedsorting.experiments.lammps_engine import LammpsSimulation

        if cfg["engine.sleep"]:
            raise ValueError("engine.sleep = true needs engine.backend = 'native' (LAMMPS has no sleeping); "
                             "set engine.sleep = false to feed on LAMMPS")

        return LammpsSimulation(cfg)
    from bedsorting.dem import Fluid, Material, Simulation, Sleep

    material = Material(density=cfg["material.density"], youngs_modulus=cfg["material.youngs_modulus"],
                        poisson_ratio=cfg["material.poisson_ratio"], friction=cfg["material.friction"],
                        restitution=cfg["material.restitution"])
    use_fluid = cfg["fluid.enabled"] and (phase == "feed" or cfg["bed.in_fluid"])
    fluid = Fluid(density=cfg["fluid.density"], viscosity=cfg["fluid.viscosity"],
                  drag_torque=cfg["fluid.drag_torque"]) if use_fluid else None
    return Simulation(
        material={"gravel": material, "fine": material}, box=box_of(cfg),
        periodic=(cfg["domain.periodic_x"], cfg["domain.periodic_y"]), walls=walls_of(cfg, phase),
        gravity=GRAVITY, fluid=fluid, dt=time_step(cfg, phase),
        skin=cfg["engine.skin"] or None, threads=cfg["run.threads"] or None,
        sleep=Sleep(speed=cfg["engine.sleep_speed"], time=cfg["engine.sleep_time"], wake=cfg["engine.sleep_wake"])
        if (phase == "feed" and cfg["engine.sleep"]) else None,
    )


def load_checkpoint(cfg: RunConfig, path):
    """The engine saved in the checkpoint ``path`` (``save_checkpoint`` of either engine)."""
    if cfg["engine.backend"] == "lammps":
        from bedsorting.experiments.lammps_engine import LammpsSimulation

        if LammpsSimulation.is_checkpoint(path):
            return LammpsSimulation.load_checkpoint(path, cfg)
    from bedsorting.dem import Simulation

    return Simulation.load_checkpoint(path)
