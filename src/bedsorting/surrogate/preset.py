"""Pipeline presets: TOML files validated on load against one schema (:data:`SCHEMA`).

A preset says which DEM sweeps to run and how their runs become data sets and networks.
The shipped ones are ``bedsorting/surrogate/presets/NAME.toml`` (:func:`list_presets`); any
TOML file of the same form can be given by path.  Tables::

    [pipeline]              description
    [[sweep]]               one table per DEM sweep: name, base, [sweep.grid], [sweep.set]
    [closure_data]          builder (bedsorting.surrogate.builders), sweeps, the builder's keys
    [closure_fit]           the closure network of the builder's fit: widths, features, loss
    [closure_training]      its optimiser (TrainingSettings)
    [sections]              the paper's 12 section data sets and their FNNs
    [section_training]      their optimiser (TrainingSettings)

Every key is declared once with its type, default, units, valid range and meaning
(``bedsorting pipeline --keys`` prints them); unknown tables and keys, and bad values, raise a
``ValueError`` naming the file, the key, the value and what would be valid.  A resolved
:class:`PipelinePreset` has a value for every key.
"""
from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from bedsorting.surrogate.builders import BUILDERS, get_builder
from bedsorting.surrogate.schema import Key, flatten, format_keys

__all__ = ["SCHEMA", "PipelinePreset", "SweepSpec", "load_preset", "list_presets", "preset_path", "schema_table"]

def _training_keys(table: str, weight_decay: float, whose: str) -> tuple[Key, ...]:
    """The keys of :class:`~.training.TrainingSettings` (defaults checked against it by the tests)."""
    k = lambda name, typ, default, doc, **kw: Key(f"{table}.{name}", typ, default, "", doc, **kw)  # noqa: E731
    return (
        k("optimizer", str, "lbfgs", f"Optimiser of the {whose}: full-batch L-BFGS or Adam.", choices=("lbfgs", "adam")),
        k("max_steps", int, 200, "Outer steps at most (one L-BFGS step of up to lbfgs_max_iter iterations, or one "
          "Adam update).", lo=1),
        k("lbfgs_max_iter", int, 20, "L-BFGS iterations per outer step.", lo=1),
        k("learning_rate", float, 1.0, "L-BFGS initial step (1 is standard) or Adam's learning rate.", lo=0.0,
          lo_open=True),
        k("patience", int, 15, "Outer steps without validation improvement before early stopping.", lo=1),
        k("min_improvement", float, 1e-4, "Relative improvement of the validation loss that counts.", lo=0.0),
        k("weight_decay", float, weight_decay, "L2 penalty on the weight matrices, added to the loss.", lo=0.0),
        k("seed", int, 0, "torch.manual_seed before the network is built.", lo=0),
        k("threads", int, 1, "torch threads during training (results are bit-identical for one thread count).",
          lo=1),
    )


def _key(name, typ, default, doc, units="", **kw) -> Key:
    return Key(name, typ, default, units, doc, **kw)


#: Every key of a preset, by table, except the closure data builder's own (:mod:`.builders`):
#: ``[closure_data]`` adds ``builder.keys``, ``[closure_fit]`` is ``builder.fit_keys``.
SCHEMA: dict[str, tuple[Key, ...]] = {
    "pipeline": (
        _key("pipeline.description", str, "", "One line: what the preset is for (listed by `bedsorting pipeline "
             "--presets`, written into the model card)."),
    ),
    "sweep": (
        _key("sweep.name", str, None, "Name of the sweep and of its folder OUT/dem/<name> (letters, digits, "
             "'.', '_', '-'); closure_data.sweeps and sections.* refer to it."),
        _key("sweep.base", str, None, "Run preset (`bedsorting dem presets`) or run-config TOML file (relative "
             "to the preset file) every run starts from."),
        _key("sweep.grid", dict, None, "Dotted run-config keys -> lists of values; the sweep's runs are their "
             "product."),
        _key("sweep.set", dict, {}, "Dotted run-config keys -> values applied to every run of the sweep."),
    ),
    "closure_data": (
        _key("closure_data.builder", str, "dem-intervals", "How runs become the closure data set: a builder of "
             "bedsorting.surrogate.builders (its keys follow)."),
        _key("closure_data.sweeps", list, (), "Sweeps whose runs feed the closure data set, in this order "
             "([]: every sweep of the preset).", item=str),
    ),
    "closure_fit": (),  # the builder's fit keys (ClosureDataBuilder.fit_keys)
    "closure_training": _training_keys("closure_training", 3e-3, "closure net"),
    "sections": (
        _key("sections.enabled", bool, True, "Build the paper's 12 section data sets and train their FNNs."),
        _key("sections.bridging", str, "", "Sweep whose first run is the bridging case (data sets 1-2, 5-8); "
             "'' (with sections.percolation ''): the closure run of largest size ratio."),
        _key("sections.percolation", str, "", "Sweep whose first run is the percolation case (data sets 3-4, "
             "9-12); '': the closure run of smallest size ratio."),
        _key("sections.n_z", int, 500, "Section planes of each z-direction data set.", lo=1),
        _key("sections.n_x", int, 1500, "Section planes of each x-direction data set.", lo=1),
        _key("sections.hidden", list, (32, 32), "Hidden layer widths of each section FNN (tanh).", item=int,
             lo=1, min_items=1),
    ),
    "section_training": _training_keys("section_training", 1e-5, "section FNNs"),
}

_SWEEP_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class SweepSpec:
    """One DEM sweep of a preset (see :class:`bedsorting.experiments.Sweep`).

    ``base`` is as the preset wrote it (part of the DEM stage's settings); ``base_source`` is
    what :class:`~bedsorting.experiments.Sweep` loads (a preset name, or the resolved file).
    """

    name: str
    base: str
    grid: dict
    overrides: dict
    base_source: str

    def sweep(self, out: str | os.PathLike | None = None):
        """The :class:`~bedsorting.experiments.Sweep` of this spec, in ``out`` (default: no folder)."""
        from bedsorting.experiments.sweep import Sweep

        return Sweep(self.base_source, self.grid, self.overrides, out=out, name=self.name)

    def to_dict(self) -> dict:
        return {"name": self.name, "base": self.base, "grid": dict(self.grid), "set": dict(self.overrides)}


class PipelinePreset:
    """A validated, fully resolved preset: ``preset["sections.n_z"]``, ``preset.table("closure_fit")``."""

    def __init__(self, name: str, values: Mapping[str, Any], sweeps: tuple, source: str = ""):
        self.name = name
        self._values = dict(values)
        self.sweeps = tuple(sweeps)
        self.source = source

    def __getitem__(self, dotted: str) -> Any:
        if dotted not in self._values:
            raise KeyError(f"preset {self.name}: no key {dotted!r}")
        return self._values[dotted]

    def __repr__(self) -> str:
        return f"PipelinePreset({self.name!r}, sweeps={[s.name for s in self.sweeps]})"

    def replace(self, values: Mapping[str, Any]) -> "PipelinePreset":
        """A copy with some values (dotted keys it already has) replaced; the same name and sweeps."""
        unknown = [k for k in values if k not in self._values]
        if unknown:
            raise KeyError(f"preset {self.name}: no key(s) {', '.join(unknown)}")
        return PipelinePreset(self.name, {**self._values, **values}, self.sweeps, self.source)

    @property
    def description(self) -> str:
        return self["pipeline.description"]

    def table(self, table: str) -> dict:
        """``{key: value}`` of one table (lists as lists), e.g. keyword arguments of a settings class."""
        prefix = table + "."
        return {k[len(prefix):]: list(v) if isinstance(v, tuple) else v
                for k, v in self._values.items() if k.startswith(prefix)}

    @property
    def builder(self):
        return get_builder(self["closure_data.builder"])

    def builder_settings(self) -> dict:
        """The builder's own keys of ``[closure_data]`` (``builder`` and ``sweeps`` left out)."""
        return {k: v for k, v in self.table("closure_data").items() if k not in ("builder", "sweeps")}

    def closure_sweeps(self) -> tuple[str, ...]:
        """The sweeps that feed the closure data set (``closure_data.sweeps``, or every sweep)."""
        return tuple(self["closure_data.sweeps"]) or tuple(s.name for s in self.sweeps)

    def sweep(self, name: str) -> SweepSpec:
        for spec in self.sweeps:
            if spec.name == name:
                return spec
        raise KeyError(f"preset {self.name}: no sweep {name!r}")

    def to_dict(self) -> dict:
        """Nested tables of every key (``sweep``: a list of tables), as a TOML file would hold them."""
        out: dict = {}
        for dotted, value in self._values.items():
            table, key = dotted.split(".", 1)
            out.setdefault(table, {})[key] = list(value) if isinstance(value, tuple) else value
        out["sweep"] = [s.to_dict() for s in self.sweeps]
        return out

    def to_toml(self) -> str:
        import tomli_w

        return f"# bedsorting pipeline preset {self.name} (resolved: every key)\n" + tomli_w.dumps(self.to_dict())


# ----------------------------------------------------------------------------- loading
def _preset_dir():
    return resources.files("bedsorting.surrogate").joinpath("presets")


def _read_toml(path) -> dict:
    try:
        return tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None


def list_presets() -> dict[str, str]:
    """Shipped preset names -> descriptions, sorted by name."""
    out = {}
    for entry in sorted((e for e in _preset_dir().iterdir() if e.suffix == ".toml" and e.is_file()),
                        key=lambda p: p.stem):
        out[entry.stem] = _read_toml(entry).get("pipeline", {}).get("description", "")
    return out


def preset_path(name: str) -> Path:
    """The file of the shipped preset ``name``."""
    entry = _preset_dir().joinpath(f"{name}.toml")
    if not entry.is_file():
        raise ValueError(f"unknown pipeline preset {name!r}; valid: {', '.join(list_presets())} (or a TOML file)")
    return Path(str(entry))


def load_preset(source: "str | os.PathLike | Mapping | PipelinePreset") -> PipelinePreset:
    """Load and validate a preset: a shipped name, a TOML file, a mapping of tables, or a preset."""
    if isinstance(source, PipelinePreset):
        return source
    if isinstance(source, Mapping):
        return resolve_preset(source, name="custom", where="preset", base_dir=Path.cwd())
    path = Path(source)
    if not path.is_file():
        if path.suffix == ".toml" or os.sep in str(source):
            raise FileNotFoundError(f"pipeline preset file {str(source)!r} does not exist")
        path = preset_path(str(source))
    return resolve_preset(_read_toml(path), name=path.stem, where=str(path), base_dir=path.resolve().parent)


def _unknown(where: str, table: str, dotted: str, valid) -> ValueError:
    return ValueError(f"{where}: unknown key '{dotted}' in [{table}]; valid: {', '.join(k.name for k in valid)}")


def _table_keys(table: str, builder) -> tuple[Key, ...]:
    if table == "closure_data":
        return SCHEMA[table] + builder.keys
    if table == "closure_fit":
        return builder.fit_keys
    return SCHEMA[table]


def _builder_of(data, where: str):
    """The builder a preset's ``[closure_data]`` table names (or the default one)."""
    key = SCHEMA["closure_data"][0]
    name = data.get("builder", key.default) if isinstance(data, Mapping) else key.default
    return get_builder(key.check(name, where))


def _resolve_table(table: str, data, where: str, builder) -> dict:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: [{table}] must be a table, got {data!r}")
    keys = {k.name: k for k in _table_keys(table, builder)}
    values = {name: key.default for name, key in keys.items()}
    for short, value in flatten(data).items():
        dotted = f"{table}.{short}"
        if dotted not in keys:
            raise _unknown(where, table, dotted, keys.values())
        values[dotted] = keys[dotted].check(value, where)
    return values


def _resolve_sweep(data, where: str, base_dir: Path) -> SweepSpec:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: each [[sweep]] must be a table, got {data!r}")
    keys = {k.name: k for k in SCHEMA["sweep"]}
    for short in data:
        if f"sweep.{short}" not in keys:
            raise _unknown(where, "sweep", f"sweep.{short}", keys.values())
    values = {}
    for dotted, key in keys.items():
        short = dotted.split(".", 1)[1]
        if short not in data and key.default is None:
            raise ValueError(f"{where}: [[sweep]] lacks '{dotted}' ({key.doc})")
        values[short] = key.check(data[short], where) if short in data else dict(key.default)
    name = values["name"]
    if not _SWEEP_NAME.match(name) or name in (".", ".."):
        raise ValueError(f"{where}: key 'sweep.name': {name!r} is not a plain folder name; valid: letters, "
                         "digits, '.', '_', '-' (not starting with '.' or '-')")
    candidate = base_dir / values["base"]
    base_source = str(candidate) if values["base"].endswith(".toml") or candidate.is_file() else values["base"]
    spec = SweepSpec(name, values["base"], values["grid"], values["set"], base_source)
    try:
        spec.sweep().expand()  # every run configuration validated now, before anything runs
    except (ValueError, FileNotFoundError) as exc:
        raise ValueError(f"{where}: [[sweep]] {name!r}: {exc}") from None
    return spec


def resolve_preset(data: Mapping, name: str, where: str, base_dir: Path) -> PipelinePreset:
    """Validate the tables of a preset (module docstring) and resolve every key."""
    unknown = sorted(set(data) - set(SCHEMA))
    if unknown:
        raise ValueError(f"{where}: unknown table(s) {', '.join(unknown)}; valid: {', '.join(SCHEMA)}")
    builder = _builder_of(data.get("closure_data", {}), where)
    values = {}
    for table in SCHEMA:
        if table != "sweep":
            values.update(_resolve_table(table, data.get(table, {}), where, builder))
    raw = data.get("sweep", [])
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"{where}: needs at least one [[sweep]] table (a DEM sweep to run)")
    sweeps = tuple(_resolve_sweep(s, where, base_dir) for s in raw)
    names = [s.name for s in sweeps]
    if len(set(names)) != len(names):
        raise ValueError(f"{where}: sweep names must differ, got {names}")
    listed = list(values["closure_data.sweeps"])
    for dotted, refs in (("closure_data.sweeps", listed),
                         ("sections.bridging", [values["sections.bridging"]] if values["sections.bridging"] else []),
                         ("sections.percolation",
                          [values["sections.percolation"]] if values["sections.percolation"] else [])):
        bad = [r for r in refs if r not in names]
        if bad:
            raise ValueError(f"{where}: key '{dotted}': no sweep named {', '.join(map(repr, bad))}; "
                             f"valid: {', '.join(names)}")
    if len(set(listed)) != len(listed):
        raise ValueError(f"{where}: key 'closure_data.sweeps': {listed} names a sweep twice")
    if bool(values["sections.bridging"]) != bool(values["sections.percolation"]):
        raise ValueError(f"{where}: keys 'sections.bridging' and 'sections.percolation': give both or neither "
                         f"(got {values['sections.bridging']!r} and {values['sections.percolation']!r})")
    return PipelinePreset(name, values, sweeps, source=Path(where).name)


def schema_table() -> str:
    """Every preset key as a text table, by table; each builder's keys under its name."""
    parts = []
    for table, keys in SCHEMA.items():
        head = "[[sweep]]  (one table per DEM sweep, at least one)" if table == "sweep" else f"[{table}]"
        parts += [head, format_keys(keys) if keys else "(the keys of the builder, below)", ""]
        if table in ("closure_data", "closure_fit"):
            for builder in BUILDERS.values():
                keys = builder.keys if table == "closure_data" else builder.fit_keys
                parts += [f"[{table}] with closure_data.builder = {builder.name!r}"
                          + (f": {builder.doc}" if table == "closure_data" else ""), format_keys(keys), ""]
    return "\n".join(parts).rstrip() + "\n"
