"""Gravel bed builder: pour grains into the box, settle them, report the porosity profile.

Procedure (docs/design.md section 3, "Scenarios"):

1. The grain count is ``bed.count`` or ``round(A h (1 - p) / V_mean)`` for the box's
   horizontal area ``A``, the target thickness ``h = bed.thickness``, the assumed porosity
   ``p = bed.porosity_guess`` and the exact mean volume of the (truncated) size distribution.
2. Sizes are drawn from the gravel distribution; the grains are placed at random,
   without overlap, in a loose column of solid fraction ``c = bed.pour_solid_fraction``
   (random sequential addition, :func:`pour_positions`).  The random stream is numpy's PCG64
   seeded with ``bed.seed``: another seed gives another packing (and porosity).
3. The column falls under gravity (in air unless ``bed.in_fluid``) on the floor, between
   walls or periodic sides, until the mean kinetic energy per grain is below
   ``bed.settle_energy * m g D_m`` (checked every ``bed.settle_check_interval`` s, not
   before the free-fall time of the column top), or fails after ``bed.settle_max_time``.
4. The settled bed is returned as a :class:`~bedsorting.io.snapshot.Snapshot`
   (all grains ``GRAVEL``; ``frozen`` set when ``bed.freeze``) whose ``metadata`` holds the
   porosity profile (slabs of ``bed.profile_slab``), the bulk porosity, the bed surface
   (:func:`~bedsorting.experiments.layers.bed_surface`) and ``bed_hash``, the hash of
   the keys that define the bed (so many infiltration runs can share one bed file).
"""
from __future__ import annotations

import hashlib
import json
import math
import time as _time
from dataclasses import dataclass

import numpy as np

from bedsorting.experiments.config import KEYS, RunConfig, load_config
from bedsorting.experiments.engine import dt_fraction
from bedsorting.experiments.layers import bed_surface, solid_fraction_profile
from bedsorting.experiments.sizes import mean_volume, sample_diameters, size_bounds
from bedsorting.io.snapshot import GRAVEL, Snapshot

__all__ = ["BedResult", "build_bed", "bed_hash", "gravel_count", "pour_positions", "BED_KEYS"]

#: keys that define a settled bed (its hash names a reusable bed file)
BED_KEYS = tuple(
    k for k in KEYS
    if k.split(".")[0] in ("material", "gravel")
    or k in ("domain.length", "domain.width", "domain.height", "domain.periodic_x", "domain.periodic_y",
             "bed.seed", "bed.thickness", "bed.count", "bed.porosity_guess", "bed.pour_solid_fraction",
             "bed.settle_energy", "bed.settle_max_time", "bed.settle_check_interval", "bed.in_fluid",
             "engine.dt", "engine.dt_fraction", "engine.skin")
)


def bed_hash(cfg: RunConfig) -> str:
    """SHA-256 of the keys in :data:`BED_KEYS` (plus the fluid keys when the bed settles in fluid)."""
    keys = list(BED_KEYS)
    if cfg["bed.in_fluid"]:
        keys += ["fluid.enabled", "fluid.density", "fluid.viscosity"]
    values = {k: cfg[k] for k in keys}
    # the bed's own time step (bed.dt_fraction, else engine.dt_fraction): one bed whatever the feeding's
    values["engine.dt_fraction"] = dt_fraction(cfg, "bed")
    text = json.dumps(values, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class BedResult:
    """A settled bed and its report.

    Attributes
    ----------
    snapshot : Snapshot
        The settled gravel (metadata: see :func:`build_bed`).
    porosity : float
        Bulk porosity between ``z = D`` and the base of the surface layer ``z_s - 2D``.
    profile_z, profile_porosity : ndarray
        Slab centres (m) and porosity of every slab from the floor to the top grain.
    surface_z : float, m
        Bed surface elevation.
    settle_time : float, s
        Simulated time the bed took to settle.
    wall_time : float, s
    """

    snapshot: Snapshot
    porosity: float
    profile_z: np.ndarray
    profile_porosity: np.ndarray
    surface_z: float
    settle_time: float
    wall_time: float

    def report(self) -> str:
        lines = [f"gravel bed: {self.snapshot.n_particles} grains, settled in {self.settle_time:.3f} s "
                 f"simulated ({self.wall_time:.1f} s wall); surface z_s = {self.surface_z:.4f} m; "
                 f"bulk porosity {self.porosity:.3f}", "  z [m]    porosity"]
        lines += [f"  {z:.4f}   {p:.3f}" for z, p in zip(self.profile_z, self.profile_porosity)]
        return "\n".join(lines)


def gravel_count(cfg: RunConfig) -> int:
    """Number of gravel grains of the bed (step 1 of the module doc)."""
    if cfg["bed.count"] > 0:
        return cfg["bed.count"]
    area = cfg["domain.length"] * cfg["domain.width"]
    v_mean = mean_volume(*cfg.size_distribution("gravel"))
    return max(1, int(round(area * cfg["bed.thickness"] * (1.0 - cfg["bed.porosity_guess"]) / v_mean)))


def pour_positions(cfg: RunConfig, diameters: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Non-overlapping random start positions in a loose column (step 2 of the module doc), m.

    Random sequential addition, largest grain first, into the column
    ``z in [0, H]`` with ``H = sum(V_i) / (A c) + D_max`` (``c = bed.pour_solid_fraction``),
    walls or periodic sides as configured; a uniform cell grid of the largest diameter finds
    the neighbours of each trial position.
    """
    n = len(diameters)
    d_max = float(diameters.max())
    L, W, H = cfg["domain.length"], cfg["domain.width"], cfg["domain.height"]
    px, py = cfg["domain.periodic_x"], cfg["domain.periodic_y"]
    column = float(np.sum(np.pi / 6.0 * diameters ** 3)) / (L * W * cfg["bed.pour_solid_fraction"]) + d_max
    if column > H:
        raise ValueError(f"config key 'domain.height': the pour column of {n} grains needs {column:.4g} m "
                         f"(bed.pour_solid_fraction = {cfg['bed.pour_solid_fraction']}); valid: >= "
                         f"{column:.4g} m, or raise bed.pour_solid_fraction (<= 0.45)")
    nx, ny = max(1, int(L // d_max)), max(1, int(W // d_max))
    cx, cy = L / nx, W / ny
    grid: dict[tuple[int, int, int], list[int]] = {}
    out = np.empty((n, 3))
    order = np.argsort(-diameters, kind="stable")
    for count, i in enumerate(order):
        r = 0.5 * diameters[i]
        lo = np.array([0.0 if px else r, 0.0 if py else r, r])
        hi = np.array([L if px else L - r, W if py else W - r, column - r])
        for _attempt in range(10_000):
            x = lo + rng.random(3) * (hi - lo)
            ix, iy, iz = int(x[0] // cx) % nx, int(x[1] // cy) % ny, int(x[2] // d_max)
            free = True
            for jx in (ix - 1, ix, ix + 1):
                if not px and not 0 <= jx < nx:
                    continue
                for jy in (iy - 1, iy, iy + 1):
                    if not py and not 0 <= jy < ny:
                        continue
                    for jz in (iz - 1, iz, iz + 1):
                        for j in grid.get((jx % nx, jy % ny, jz), ()):
                            delta = out[j] - x
                            if px:
                                delta[0] -= L * round(delta[0] / L)
                            if py:
                                delta[1] -= W * round(delta[1] / W)
                            if delta @ delta < (r + 0.5 * diameters[j]) ** 2:
                                free = False
                                break
                        if not free:
                            break
                    if not free:
                        break
                if not free:
                    break
            if free:
                break
        else:
            raise ValueError(f"config key 'bed.pour_solid_fraction': no free place for grain {count} of {n} "
                             f"at {cfg['bed.pour_solid_fraction']}; valid: a smaller value")
        out[i] = x
        grid.setdefault((ix, iy, iz), []).append(int(i))
    return out


def _kinetic_energy(sim) -> float:
    return float(sim.kinetic_energy())


def build_bed(config: "RunConfig | str", progress: bool = False, log=print) -> BedResult:
    """Pour and settle a gravel bed (module doc); return it with its porosity report.

    Parameters
    ----------
    config : RunConfig, preset name or TOML path
    progress : bool
        Engine progress bar while settling.
    log : callable(str)
        Receives one-line progress messages.

    Returns
    -------
    BedResult

    Raises
    ------
    ValueError
        If the bed has not settled after ``bed.settle_max_time``.
    """
    from bedsorting.experiments.engine import make_simulation

    cfg = load_config(config)
    t0 = _time.perf_counter()
    rng = np.random.default_rng(cfg["bed.seed"])
    n = gravel_count(cfg)
    dist, d_m, sigma, trunc, d_min = cfg.size_distribution("gravel")
    diameters = sample_diameters(dist, d_m, sigma, trunc, n, rng, d_min)
    positions = pour_positions(cfg, diameters, rng)
    sim = make_simulation(cfg, "bed")
    sim.add_particles(positions, diameters, material="gravel")
    D = cfg["gravel.d_m"]
    mass = cfg["material.density"] * mean_volume(*cfg.size_distribution("gravel"))
    g = 9.81
    threshold = cfg["bed.settle_energy"] * mass * g * D
    drop = float(positions[:, 2].max()) - min(cfg["bed.thickness"], float(positions[:, 2].max()))
    t_min = math.sqrt(2.0 * max(drop, 0.0) / g)
    log(f"pouring {n} gravel grains (D_m = {D:g} m), dt = {sim.dt:.3g} s, settled when mean KE < "
        f"{threshold:.3g} J per grain, not before t = {t_min:.3f} s")
    state = {"settled": False, "ke": math.inf}

    def check(s) -> bool:
        state["ke"] = _kinetic_energy(s) / max(n, 1)
        if s.time >= t_min and state["ke"] < threshold:
            state["settled"] = True
            return True
        return False

    sim.run(duration=cfg["bed.settle_max_time"], progress=progress, callback=check,
            callback_interval=cfg["bed.settle_check_interval"])
    if not state["settled"]:
        raise ValueError(f"config key 'bed.settle_max_time': the bed did not settle within "
                         f"{cfg['bed.settle_max_time']} s (mean KE {state['ke']:.3g} J per grain > "
                         f"{threshold:.3g} J); valid: a longer time, or a larger bed.settle_energy")
    snap = sim.snapshot()
    keep = snap.material == GRAVEL
    snap = snap.select(keep)
    snap.frozen = np.full(snap.n_particles, bool(cfg["bed.freeze"]))
    snap.velocities = np.zeros_like(snap.positions) if cfg["bed.freeze"] else snap.velocities
    if snap.angular_velocities is not None and cfg["bed.freeze"]:
        snap.angular_velocities = np.zeros_like(snap.positions)
    z_s, _ = bed_surface(snap, D)
    slab = cfg["bed.profile_slab"] or D / 4.0
    zc, solid = solid_fraction_profile(snap, slab)
    porosity_profile = 1.0 - solid
    inner = (zc >= D) & (zc <= z_s - cfg["layers.surface"] * D)
    if inner.sum() == 0:
        inner = zc <= z_s
    bulk = float(porosity_profile[inner].mean())
    top = float((snap.positions[:, 2] + 0.5 * snap.diameters).max())
    d_lo, d_hi = size_bounds(*cfg.size_distribution("gravel"))
    snap.metadata = {
        "producer": "bedsorting.experiments.build_bed", "kind": "settled_bed",
        "bed_hash": bed_hash(cfg), "gravel_diameter": D, "gravel_diameter_range": [d_lo, d_hi],
        "bed_surface_z": z_s, "bed_top_z": top, "bed_porosity": bulk,
        "porosity_profile": {"z": zc.tolist(), "porosity": porosity_profile.tolist(), "slab": slab},
        "settle_time": float(sim.time), "gravel_count": int(snap.n_particles),
    }
    snap.time = 0.0
    snap.step = 0
    wall = _time.perf_counter() - t0
    log(f"bed settled at t = {sim.time:.3f} s ({wall:.1f} s wall): z_s = {z_s:.4f} m, porosity {bulk:.3f}")
    return BedResult(snapshot=snap, porosity=bulk, profile_z=zc, profile_porosity=porosity_profile,
                     surface_z=z_s, settle_time=float(sim.time), wall_time=wall)
