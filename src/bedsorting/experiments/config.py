"""Run configuration: one schema, validated on load, shared by the CLI and the Python API.

A DEM run is described by a TOML file (docs/design.md section 5) with the sections below.  Every key
is declared once in :data:`SCHEMA` with its type, unit, default, valid range and meaning;
``bedsorting dem presets --keys`` prints the table.  Unknown keys and bad values raise a
``ValueError`` naming the dotted key, the bad value and what would be valid.

Sections
--------
``[run]``      name, seed of the fine-insertion random stream, threads, progress bar.
``[domain]``   box size (m), periodic sides, floor during feeding (wall or open).
``[material]`` Hertz-Mindlin grain properties (docs/design.md section 3; the paper's values).
``[fluid]``    quiescent water: buoyancy and drag on every grain.
``[gravel]``   gravel size distribution (uniform or truncated lognormal).
``[bed]``      how the bed is poured and settled, or the file of a settled bed to reuse.
``[fines]``    fine size distribution, feed rate, insertion region, supply limit.
``[stop]``     duration, saturation criterion, stop on supply.
``[output]``   snapshot and checkpoint intervals (simulated s).
``[engine]``   time step, Verlet skin.
``[layers]``   surface / subsurface layer thickness (in gravel diameters) for the summaries.
``[pulses]``   the pulse-and-settle protocol (``fines.protocol = "pulses"``): pulse size, settling
               and saturation criteria (:mod:`bedsorting.experiments.pulses`).

Sizes: a fine size may be given directly (``fines.d_m``) or as the size ratio
``fines.size_ratio`` = d/D to the gravel's characteristic diameter ``gravel.d_m``.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

__all__ = [
    "SCHEMA", "Key", "RunConfig", "load_config", "list_presets", "preset_path",
    "parse_override", "schema_table",
]


@dataclass(frozen=True)
class Key:
    """One configuration key.

    ``lo``/``hi`` bound numbers (``lo_open``/``hi_open``: strict), ``choices`` bound strings.
    ``hashed=False`` marks keys that do not change the trajectory (documentation, progress
    bar, thread count) and are left out of the config hash.  ``hash_default=False`` leaves a
    key out of the hash while it has its default value, so that adding the key does not change
    the hash of existing run folders (it enters the hash once set to anything else).
    """

    name: str
    type: type
    default: Any
    units: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    hashed: bool = True
    hash_default: bool = True

    def valid_range(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type is bool:
            return "true or false"
        if self.type is str:
            return "a string"
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        kind = "an integer" if self.type is int else "a number"
        return kind + (" " + " and ".join(parts) if parts else "") + (f" ({self.units})" if self.units else "")

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to the key's type, or raise ``ValueError``."""
        bad = ValueError(f"config key '{self.name}': invalid value {value!r}; valid: {self.valid_range()}"
                         f" -- {self.doc}")
        if self.type is bool:
            if not isinstance(value, bool):
                raise bad
            return value
        if self.type is str:
            if not isinstance(value, str):
                raise bad
            if self.choices is not None and value not in self.choices:
                raise bad
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.type is int:
            if isinstance(value, float):
                if not value.is_integer():
                    raise bad
                value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            raise bad
        if self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi)):
            raise bad
        return value


def _k(name, typ, default, units, doc, **kw) -> Key:
    return Key(name, typ, default, units, doc, **kw)


#: Every configuration key, in file order.
SCHEMA: tuple[Key, ...] = (
    # -- run
    _k("run.name", str, "run", "", "Short name of the run (used in logs and sweep tables).", hashed=False),
    _k("run.description", str, "", "", "One-line description (presets: what it reproduces).", hashed=False),
    _k("run.notes", str, "", "", "Free text: how a preset was scaled, what the paper reports, cost here.",
       hashed=False),
    _k("run.seed", int, 1, "", "Seed of the fine-insertion random stream (numpy PCG64).", lo=0),
    _k("run.threads", int, 0, "", "Numba threads of the DEM (0: numba's default). Our engine gives the "
       "same bits on any thread count (its sums run in a fixed order); LAMMPS only on the same ranks.",
       lo=0, hashed=False),
    _k("run.progress", bool, True, "", "Show a tqdm progress bar (always off when the CI environment "
       "variable is set).", hashed=False),
    # -- domain
    _k("domain.length", float, 0.2, "m", "Box extent along x (flume length).", lo=0.0, lo_open=True),
    _k("domain.width", float, 0.2, "m", "Box extent along y.", lo=0.0, lo_open=True),
    _k("domain.height", float, 0.3, "m", "Box extent along z (floor at z = 0).", lo=0.0, lo_open=True),
    _k("domain.periodic_x", bool, False, "", "Periodic along x (otherwise walls at x = 0 and x = length)."),
    _k("domain.periodic_y", bool, False, "", "Periodic along y (otherwise walls at y = 0 and y = width)."),
    _k("domain.floor", str, "wall", "", "Floor during fine feeding: 'wall' keeps fines in the box; 'open' "
       "removes fines that fall below z = 0 and counts them as lost (the bed is always poured on a wall).",
       choices=("wall", "open")),
    # -- material
    _k("material.density", float, 2350.0, "kg/m^3", "Grain density (paper: 2350).", lo=0.0, lo_open=True),
    _k("material.youngs_modulus", float, 5.0e6, "Pa", "Young's modulus Y (paper: 5e6).", lo=0.0, lo_open=True),
    _k("material.poisson_ratio", float, 0.45, "", "Poisson ratio nu (paper: 0.45).", lo=0.0, hi=0.5, hi_open=True),
    _k("material.friction", float, 0.35, "", "Coulomb friction coefficient mu (paper: 0.35).", lo=0.0),
    _k("material.restitution", float, 0.4, "", "Normal coefficient of restitution e (paper: 0.4).",
       lo=0.0, hi=1.0, lo_open=True),
    # -- fluid
    _k("fluid.enabled", bool, True, "", "Grains move in quiescent water (buoyancy and drag) during feeding."),
    _k("fluid.density", float, 1000.0, "kg/m^3", "Fluid density rho_w.", lo=0.0, lo_open=True),
    _k("fluid.viscosity", float, 1.0e-3, "Pa s", "Dynamic viscosity of the fluid.", lo=0.0, lo_open=True),
    _k("fluid.drag_torque", bool, True, "", "The fluid's torque on spinning grains (Stokes, Dennis et al. 1980 / "
       "Sawatzki 1970 above a rotational Reynolds number of 32; bedsorting.dem.fluid): water damps the spin of "
       "fines in pores. Off only to compare with codes that lack it."),
    # -- gravel
    _k("gravel.distribution", str, "uniform", "", "Gravel sizes: 'uniform' (all gravel.d_m), 'lognormal' "
       "(d_m, sigma and the truncation by grain count) or 'lognormal-mass' (by mass, as a sieve curve; "
       "experiments.sizes).", choices=("uniform", "lognormal", "lognormal-mass")),
    _k("gravel.d_m", float, 0.01, "m", "Gravel diameter (uniform) or geometric mean diameter D_m "
       "(lognormal); the characteristic D of size ratios and layers.", lo=0.0, lo_open=True),
    _k("gravel.sigma", float, 1.0, "", "Geometric standard deviation of the lognormal (>= 1).", lo=1.0),
    _k("gravel.truncation", float, 2.5, "", "Lognormal truncated at D_m sigma^(+-truncation).",
       lo=0.0, lo_open=True),
    _k("gravel.d_min", float, 0.0, "m", "Size floor of the lognormal (0: none; see sizes module).", lo=0.0),
    # -- bed
    _k("bed.file", str, "", "", "Settled bed snapshot (.npz) to reuse; empty: pour and settle a new "
       "bed (saved as bed.npz in the run folder). Relative paths: to the config file."),
    _k("bed.seed", int, 1, "", "Seed of the packing (positions and sizes of the poured gravel): "
       "different seeds give different packings and porosities.", lo=0),
    _k("bed.thickness", float, 0.08, "m", "Target settled bed thickness; sets the gravel count.",
       lo=0.0, lo_open=True),
    _k("bed.count", int, 0, "", "Number of gravel grains (0: from bed.thickness and bed.porosity_guess). "
       "At most 1e7: the pour places the grains one by one in Python (~150 us each).",
       lo=0, hi=10_000_000),
    _k("bed.porosity_guess", float, 0.42, "", "Porosity assumed to turn bed.thickness into a grain count.",
       lo=0.2, hi=0.8),
    _k("bed.pour_solid_fraction", float, 0.25, "", "Solid fraction of the loose random column the grains "
       "are poured from.", lo=0.01, hi=0.45),
    _k("bed.settle_energy", float, 1.0e-6, "", "Settled when the mean kinetic energy per grain falls below "
       "settle_energy * m g D_m (m: mean gravel mass).", lo=0.0, lo_open=True),
    _k("bed.settle_max_time", float, 3.0, "s", "Give up settling after this simulated time (error).",
       lo=0.0, lo_open=True),
    _k("bed.settle_check_interval", float, 0.02, "s", "Simulated time between kinetic-energy checks.",
       lo=0.0, lo_open=True),
    _k("bed.in_fluid", bool, False, "", "Pour and settle the bed in the fluid (default: in air)."),
    _k("bed.freeze", bool, True, "", "Freeze the settled gravel during feeding (immobile bed)."),
    _k("bed.dt_fraction", float, 0.0, "", "Fraction of the gravel's Rayleigh time used as the time step of "
       "the bed's pour and settling (0: engine.dt_fraction), so that the feeding can take a larger step "
       "on the same bed (docs/design.md section 3). Out of the hash while 0.", lo=0.0, hi=0.5,
       hash_default=False),
    _k("bed.profile_slab", float, 0.0, "m", "Slab thickness of the porosity profile (0: D_m / 4).", lo=0.0),
    # -- fines
    _k("fines.distribution", str, "uniform", "", "Fine sizes: 'uniform', 'lognormal' (by grain count) or "
       "'lognormal-mass' (by mass, as a sieve curve; experiments.sizes).",
       choices=("uniform", "lognormal", "lognormal-mass")),
    _k("fines.size_ratio", float, 0.0, "", "Size ratio d/D to gravel.d_m; 0: use fines.d_m.", lo=0.0, hi=1.0),
    _k("fines.d_m", float, 0.001, "m", "Fine diameter (uniform) or geometric mean d_m (lognormal); "
       "ignored when fines.size_ratio > 0.", lo=0.0, lo_open=True),
    _k("fines.sigma", float, 1.0, "", "Geometric standard deviation of the fines' lognormal.", lo=1.0),
    _k("fines.truncation", float, 2.5, "", "Lognormal truncated at d_m sigma^(+-truncation).",
       lo=0.0, lo_open=True),
    _k("fines.d_min", float, 0.0, "m", "Size floor of the fines' lognormal (0: none): removes the finest "
       "grains (many by number, little by mass) and sets the time step.", lo=0.0),
    _k("fines.feed_rate", float, 0.0, "1/s", "Feed rate in grains per second (exactly one of feed_rate, "
       "feed_mass_rate > 0).", lo=0.0),
    _k("fines.feed_mass_rate", float, 0.0, "kg/s", "Feed rate as solid mass per second.", lo=0.0),
    _k("fines.start_time", float, 0.0, "s", "Feeding starts at this time of the feeding run.", lo=0.0),
    _k("fines.total_count", int, 0, "", "Stop feeding after this many fines (0: no limit).", lo=0),
    _k("fines.total_mass", float, 0.0, "kg", "Stop feeding after this solid mass (0: no limit).", lo=0.0),
    _k("fines.region_gap", float, 0.0, "m", "Gap between the top of the bed and the insertion region "
       "(0: 0.5 gravel.d_m).", lo=0.0),
    _k("fines.region_height", float, 0.0, "m", "Height of the insertion region (0: 2 gravel.d_m).", lo=0.0),
    _k("fines.feed_interval", float, 0.005, "s", "Fines are inserted in batches this often (the batch "
       "size follows the rate; positions uniform in the region).", lo=0.0, lo_open=True),
    _k("fines.protocol", str, "continuous", "", "How fines arrive: 'continuous' (at the feed rate from "
       "fines.start_time until the supply limit) or 'pulses' (pulse and settle: each pulse of "
       "pulses.fraction of the layers' pore volume is fed at the feed rate, then the run goes on until "
       "it has settled and records where it came to rest; experiments.pulses).",
       choices=("continuous", "pulses")),
    _k("fines.max_attempts", int, 60, "", "Random positions tried per fine before it is deferred to the "
       "next batch (insertion never overlaps).", lo=1),
    # -- stop
    _k("stop.duration", float, 1.0, "s", "Simulated duration of the feeding run.", lo=0.0, lo_open=True),
    _k("stop.saturation_rate", float, 0.0, "m/s", "Stop when the infiltration rate (fine solid volume "
       "entering the bed below its surface, per unit bed area and time) stays below this (0: off).", lo=0.0),
    _k("stop.saturation_time", float, 0.2, "s", "... for this long (simulated).", lo=0.0, lo_open=True),
    _k("stop.on_supply", bool, False, "", "Stop stop.after_supply seconds after the fine supply "
       "(total_count / total_mass) is exhausted."),
    _k("stop.after_supply", float, 0.2, "s", "Settling time after the last fine when stop.on_supply.", lo=0.0),
    # -- output
    _k("output.snapshot_interval", float, 0.1, "s", "Simulated time between snapshots.", lo=0.0, lo_open=True),
    _k("output.checkpoint_interval", float, 0.25, "s", "Simulated time between checkpoints.",
       lo=0.0, lo_open=True),
    # -- engine
    _k("engine.dt", float, 0.0, "s", "Time step (0: engine.dt_fraction of the Rayleigh time of the "
       "smallest grain, docs/design.md section 3).", lo=0.0),
    _k("engine.dt_fraction", float, 0.1, "", "Fraction of the Rayleigh time used as time step.",
       lo=0.0, hi=0.5, lo_open=True),
    _k("engine.skin", float, 0.0, "m", "Verlet skin (0: the engine's default).", lo=0.0),
    _k("engine.sleep", bool, False, "", "Put settled fines to sleep during feeding (bedsorting.dem.sleeping: "
       "not integrated, their pairs with other resting grains not evaluated, woken when a neighbour "
       "moves); native engine only. Out of the hash while off.", hash_default=False),
    _k("engine.sleep_speed", float, 1.0e-3, "", "Froude number of the quiet speed of sleeping, "
       "u_s = engine.sleep_speed sqrt(g d) of the smallest grain (hashed only with engine.sleep on).",
       lo=0.0, lo_open=True),
    _k("engine.sleep_time", float, 0.05, "s", "How long a grain stays quiet before it falls asleep "
       "(hashed only with engine.sleep on).", lo=0.0, lo_open=True),
    _k("engine.sleep_wake", float, 10.0, "", "A sleeper wakes when it touches a grain faster than this "
       "many quiet speeds (hashed only with engine.sleep on).", lo=1.0),
    _k("engine.backend", str, "native", "", "Engine of the feeding phase: 'native' (bedsorting.dem) or 'lammps' "
       "(LAMMPS through its Python module, extra [lammps]; experiments.lammps_engine, same runner and run "
       "folder). The bed is always built by the native engine. Out of the hash while 'native'.",
       choices=("native", "lammps"), hash_default=False),
    # -- layers
    _k("layers.surface", float, 2.0, "D", "Surface layer thickness in gravel diameters (paper: 2D).",
       lo=0.0, lo_open=True),
    _k("layers.subsurface", float, 5.0, "D", "Subsurface layer thickness in gravel diameters (paper: ~5D).",
       lo=0.0, lo_open=True),
    # -- pulses (the pulse-and-settle protocol, fines.protocol = 'pulses'; experiments.pulses)
    _k("pulses.fraction", float, 0.025, "", "Fine solid volume of each pulse as a fraction of the pore "
       "volume of the surface + subsurface layers of the clean bed (0.025: about 4 % of what the "
       "layers hold at a fine-deposit porosity of 0.4).", lo=0.0, hi=0.5, lo_open=True),
    _k("pulses.settle_speed", float, 0.0, "m/s", "A fine counts as moving above this speed (0: 5 % of "
       "the terminal velocity of a lone fine of diameter d in the fluid, or 0.01 m/s dry).", lo=0.0),
    _k("pulses.settle_moving_fraction", float, 0.01, "", "A pulse has settled when at most this fraction of "
       "the fines in the box moves faster than pulses.settle_speed ...", lo=0.0, hi=1.0),
    _k("pulses.settle_volume_change", float, 0.005, "", "... and the fine volume in every region (top, "
       "surface, subsurface, below) changed by at most this fraction of the pulse's volume over "
       "pulses.settle_window.", lo=0.0, lo_open=True),
    _k("pulses.settle_window", float, 0.2, "s", "Window of the volume-change test (simulated).",
       lo=0.0, lo_open=True),
    _k("pulses.check_interval", float, 0.05, "s", "Simulated time between settling checks.",
       lo=0.0, lo_open=True),
    _k("pulses.max_settle_time", float, 5.0, "s", "A pulse not settled this long after its last fine was "
       "inserted is recorded as not settled (settled = false) and the next pulse starts.",
       lo=0.0, lo_open=True),
    _k("pulses.saturation_take", float, 0.02, "", "The bed counts as saturated when it took (all but the "
       "fines resting above the gravel crests) less than this fraction of each of pulses.saturation_count "
       "pulses in a row.",
       lo=0.0, hi=1.0),
    _k("pulses.saturation_count", int, 3, "", "... pulses in a row (see pulses.saturation_take).", lo=1),
    _k("pulses.max_pulses", int, 200, "", "Stop after this many pulses (stop reason 'max_pulses').", lo=1),
)

KEYS: dict[str, Key] = {k.name: k for k in SCHEMA}
#: most gravel grains a bed may have (schema bound of bed.count): the pour is random sequential
#: addition in Python, 150 us per grain for the case1 bed (3545 grains in 0.54 s, load 2.4 on 2
#: cores), so 1e7 grains already take about 25 min before the DEM starts
MAX_GRAVEL_COUNT = KEYS["bed.count"].hi
#: solid fraction of the densest packing of equal spheres, pi / (3 sqrt 2) (Kepler; Hales 2005)
DENSEST_PACKING = math.pi / (3.0 * math.sqrt(2.0))
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(k.name.split(".")[0] for k in SCHEMA))


def schema_table() -> str:
    """The schema as a text table: key, type, default, units, valid range, meaning."""
    lines = []
    for key in SCHEMA:
        lines.append(f"{key.name:28s} {key.type.__name__:5s} default={key.default!r:<10} "
                     f"{key.valid_range()}\n{'':28s} {key.doc}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- presets
def _preset_dir():
    return resources.files("bedsorting.experiments").joinpath("presets")


def list_presets() -> dict[str, str]:
    """Preset names -> one-line descriptions, sorted by name."""
    out = {}
    for entry in sorted(_preset_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[:-5]] = data.get("run", {}).get("description", "")
    return out


def preset_path(name: str) -> Path:
    """Path of the preset file ``name`` (without ``.toml``)."""
    entry = _preset_dir().joinpath(f"{name}.toml")
    if not entry.is_file():
        raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(list_presets())}")
    return Path(str(entry))


# ----------------------------------------------------------------------------- config
def _flatten(data: Mapping, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for name, value in data.items():
        dotted = f"{prefix}{name}"
        if isinstance(value, Mapping):
            if dotted in KEYS:
                raise ValueError(f"config key '{dotted}': expected a value, got a table")
            flat.update(_flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def _unknown(dotted: str) -> ValueError:
    section = dotted.split(".")[0]
    if section not in SECTIONS:
        return ValueError(f"unknown config key '{dotted}': no section [{section}]; valid sections: "
                          f"{', '.join(SECTIONS)}")
    valid = [k.name for k in SCHEMA if k.name.startswith(section + ".")]
    return ValueError(f"unknown config key '{dotted}'; valid keys in [{section}]: {', '.join(valid)}")


def _digest_values(hashed: Mapping[str, Any]) -> str:
    text = json.dumps(hashed, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


_FILE_SHA256: dict[tuple, str] = {}


def file_sha256(path: str | os.PathLike, key: str = "file") -> str:
    """Hex SHA-256 of a file's bytes, cached by (path, size, mtime, inode) so that a config
    hash is cheap to ask for again; ``key`` names the config key in the error."""
    from bedsorting.io.files import sha256_file

    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"config key '{key}': {path} does not exist (the config hash is that "
                                f"of the file's content)") from None
    state = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino, st.st_dev)
    if state not in _FILE_SHA256:
        _FILE_SHA256[state] = sha256_file(path)
    return _FILE_SHA256[state]


class RunConfig:
    """A validated, fully resolved run configuration (every key has a value).

    Index with dotted keys: ``cfg["bed.thickness"]``.  ``cfg.hash`` is the SHA-256 of the
    canonical JSON of the hashed keys; ``cfg.to_toml()`` writes every key.  ``base_dir`` is
    where relative paths (``bed.file``) are resolved.

    Examples
    --------
    >>> cfg = RunConfig({"fines.size_ratio": 0.25, "fines.feed_rate": 100.0})
    >>> cfg["fines.size_ratio"], cfg.fine_diameter
    (0.25, 0.0025)
    >>> RunConfig({"bed.thickness": -1.0})
    Traceback (most recent call last):
    ...
    ValueError: config key 'bed.thickness': invalid value -1.0; valid: a number > 0 (m) -- Target settled bed thickness; sets the gravel count.
    """

    def __init__(self, values: Mapping[str, Any] | None = None, base_dir: str | os.PathLike | None = None):
        resolved = {k.name: k.default for k in SCHEMA}
        for dotted, value in _flatten(values or {}).items():
            if dotted not in KEYS:
                raise _unknown(dotted)
            resolved[dotted] = KEYS[dotted].check(value)
        self._values = resolved
        self.base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
        self._check_consistency()

    # -- access
    def __getitem__(self, dotted: str) -> Any:
        if dotted not in self._values:
            raise _unknown(dotted)
        return self._values[dotted]

    def __eq__(self, other) -> bool:
        return isinstance(other, RunConfig) and self._values == other._values

    def __repr__(self) -> str:
        return f"RunConfig(name={self['run.name']!r}, hash={self._hash_or_note()[:12]})"

    def _hash_or_note(self) -> str:
        try:
            return self.hash
        except FileNotFoundError:
            return "(unknown: bed.file does not exist)"

    def to_dict(self) -> dict[str, Any]:
        """Flat ``{dotted key: value}`` copy."""
        return dict(self._values)

    def nested(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for dotted, value in self._values.items():
            section, name = dotted.split(".", 1)
            out.setdefault(section, {})[name] = value
        return out

    def replace(self, overrides: Mapping[str, Any]) -> "RunConfig":
        """A new config with ``overrides`` (dotted keys) applied and validated."""
        values = self.to_dict()
        for dotted, value in overrides.items():
            if dotted not in KEYS:
                raise _unknown(dotted)
            values[dotted] = value
        return RunConfig(values, base_dir=self.base_dir)

    # -- identity
    @property
    def hash(self) -> str:
        """SHA-256 of the canonical JSON of the hashed keys; ``bed.file`` by its content.

        The bed file enters as ``"sha256:<hex digest of its bytes>"``, not as its path, so a
        run folder (or a sweep) that is moved or copied with its bed keeps its hash, and a
        bed file rewritten with other grains changes it.  Configs without ``bed.file`` hash
        exactly as before content hashing (``bed.file`` is then the empty string).

        Raises
        ------
        FileNotFoundError
            If ``bed.file`` is set and the file does not exist.
        """
        hashed = self.hashed_values()
        if hashed["bed.file"]:
            hashed["bed.file"] = "sha256:" + self.bed_file_sha256()
        return _digest_values(hashed)

    @property
    def legacy_hash(self) -> str:
        """The hash of run folders made before bed files were hashed by content: ``bed.file``
        by its absolute path.  Equal to :attr:`hash` when ``bed.file`` is empty."""
        hashed = self.hashed_values()
        if hashed["bed.file"]:
            hashed["bed.file"] = str(self.bed_file)
        return _digest_values(hashed)

    def hashed_values(self) -> dict[str, Any]:
        """``{dotted key: value}`` of the keys that enter the hash (``bed.file`` as written)."""
        return {k: v for k, v in self._values.items() if KEYS[k].hashed and self._in_use(k)
                and (KEYS[k].hash_default or v != KEYS[k].default)}

    def bed_file_sha256(self) -> str | None:
        """Hex SHA-256 of the bytes of ``bed.file`` (None without one); cached per file state."""
        path = self.bed_file
        if path is None:
            return None
        return file_sha256(path, key="bed.file")

    def _in_use(self, dotted: str) -> bool:
        """False for keys that cannot change the run: the pulse protocol's keys (and
        ``fines.protocol`` itself) when fines arrive continuously, so configurations written
        before the protocol existed keep their hash; the sleeping settings while
        ``engine.sleep`` is off."""
        if dotted.startswith("engine.sleep_") and not self._values["engine.sleep"]:
            return False
        if self._values["fines.protocol"] == "continuous":
            return not (dotted == "fines.protocol" or dotted.startswith("pulses."))
        return True

    def to_toml(self) -> str:
        import tomli_w

        header = (f"# bedsorting DEM run configuration (resolved: every key, defaults included)\n"
                  f"# config hash: {self._hash_or_note()}\n")
        nested = self.nested()
        if self.bed_file is not None:  # absolute, so the file means the same wherever it is read
            nested["bed"]["file"] = str(self.bed_file)
        return header + tomli_w.dumps(nested, multiline_strings=True)

    # -- derived quantities
    @property
    def gravel_diameter(self) -> float:
        """Characteristic gravel diameter D (m): ``gravel.d_m``."""
        return self["gravel.d_m"]

    @property
    def fine_diameter(self) -> float:
        """Characteristic fine diameter d (m): ``size_ratio * D`` or ``fines.d_m``."""
        ratio = self["fines.size_ratio"]
        return ratio * self.gravel_diameter if ratio > 0 else self["fines.d_m"]

    def size_distribution(self, kind: str) -> tuple:
        """``(distribution, d_m, sigma, truncation, d_min)`` of 'gravel' or 'fines' (sizes module)."""
        if kind == "gravel":
            return (self["gravel.distribution"], self["gravel.d_m"], self["gravel.sigma"],
                    self["gravel.truncation"], self["gravel.d_min"])
        if kind == "fines":
            return (self["fines.distribution"], self.fine_diameter, self["fines.sigma"],
                    self["fines.truncation"], self["fines.d_min"])
        raise ValueError(f"size_distribution: kind {kind!r}; valid: 'gravel' or 'fines'")

    @property
    def bed_file(self) -> Path | None:
        if not self["bed.file"]:
            return None
        path = Path(self["bed.file"]).expanduser()
        return path if path.is_absolute() else (self.base_dir / path).resolve()

    def _check_consistency(self) -> None:
        v = self._values
        if v["fines.feed_rate"] > 0 and v["fines.feed_mass_rate"] > 0:
            raise ValueError("config keys 'fines.feed_rate' and 'fines.feed_mass_rate': give only one "
                             f"(got {v['fines.feed_rate']!r} 1/s and {v['fines.feed_mass_rate']!r} kg/s)")
        from bedsorting.experiments.sizes import size_bounds

        for kind in ("gravel", "fines"):
            try:
                size_bounds(*self.size_distribution(kind))
            except ValueError as exc:
                raise ValueError(f"config key '{kind}.d_min': {exc}") from None
        d_hi = size_bounds(*self.size_distribution("gravel"))[1]
        for axis, length in (("length", v["domain.length"]), ("width", v["domain.width"])):
            if length < 2.0 * d_hi:
                raise ValueError(f"config key 'domain.{axis}': {length!r} m is smaller than two of the "
                                 f"largest gravel grains ({2 * d_hi:.4g} m); valid: >= {2 * d_hi:.4g} m")
        if v["bed.thickness"] + 4.0 * v["gravel.d_m"] > v["domain.height"] and not v["bed.file"]:
            raise ValueError(f"config key 'domain.height': {v['domain.height']!r} m leaves no room above a "
                             f"{v['bed.thickness']!r} m bed; valid: >= bed.thickness + 4 gravel.d_m = "
                             f"{v['bed.thickness'] + 4 * v['gravel.d_m']:.4g} m")
        if not v["bed.file"]:
            self._check_gravel_count()
        if self.fine_diameter >= v["gravel.d_m"] * (1.0 + 1e-12) and v["fines.size_ratio"] == 0:
            raise ValueError(f"config key 'fines.d_m': {v['fines.d_m']!r} m is not smaller than gravel.d_m "
                             f"= {v['gravel.d_m']!r} m; valid: < {v['gravel.d_m']!r} m")


    def _check_gravel_count(self) -> None:
        """The bed to pour must fit the box and the pour: checked before any array is allocated."""
        from bedsorting.experiments.bed import gravel_count
        from bedsorting.experiments.sizes import mean_volume

        v = self._values
        n = gravel_count(self)
        if v["bed.count"] == 0 and n > MAX_GRAVEL_COUNT:
            raise ValueError(f"config key 'bed.thickness': {v['bed.thickness']!r} m over the "
                             f"{v['domain.length']!r} x {v['domain.width']!r} m box means {n} gravel grains, "
                             f"more than {MAX_GRAVEL_COUNT}; valid: a thinner bed or a smaller box, or a bed "
                             f"built elsewhere given as bed.file")
        box = v["domain.length"] * v["domain.width"] * v["domain.height"]
        grain = mean_volume(*self.size_distribution("gravel"))
        solid = n * grain
        if solid > DENSEST_PACKING * box:
            n_max = int(DENSEST_PACKING * box / grain)
            raise ValueError(f"config key 'bed.count': {n} grains hold {solid:.4g} m^3 of solid, more than the "
                             f"{box:.4g} m^3 box holds at the densest packing of spheres ({DENSEST_PACKING:.4f}); "
                             f"valid: <= {n_max}, or a larger domain")


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ValueError(f"--set {text!r}: expected key=value, e.g. fines.size_ratio=0.25")
    key, raw = (s.strip() for s in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    if key not in KEYS:
        raise _unknown(key)
    return key, value


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def load_config(source: "str | os.PathLike | Mapping | RunConfig",
                overrides: Mapping[str, Any] | Iterable[str] | None = None) -> RunConfig:
    """Load and validate a run configuration.

    Parameters
    ----------
    source : preset name, path of a TOML file, mapping (nested or dotted keys) or RunConfig
        A string that is not an existing file is looked up among the presets.
    overrides : mapping of dotted keys to values, or ``"key=value"`` strings (``--set``)
        Applied after loading.

    Returns
    -------
    RunConfig
    """
    if isinstance(source, RunConfig):
        cfg = source
    elif isinstance(source, Mapping):
        cfg = RunConfig(copy.deepcopy(dict(source)))
    else:
        path = Path(source)
        if not path.is_file():
            if path.suffix == ".toml" or os.sep in str(source):
                raise FileNotFoundError(f"config file {str(source)!r} does not exist")
            path = preset_path(str(source))
            cfg = RunConfig(_read_toml(path), base_dir=Path.cwd())
        else:
            cfg = RunConfig(_read_toml(path), base_dir=path.resolve().parent)
    if overrides:
        if isinstance(overrides, Mapping):
            pairs = dict(overrides)
        else:
            pairs = dict(parse_override(o) for o in overrides)
        cfg = cfg.replace(pairs)
    return cfg
