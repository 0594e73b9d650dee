"""The closure data set from settled pulses (docs/closure-data.md).

One row per settled pulse of a pulse-and-settle run (:mod:`bedsorting.experiments.pulses`):
the state before the pulse -> what the pulse did.  The DEM column is mapped onto the
two-layer model as the replay maps it (:mod:`bedsorting.analysis.replay`): the model's
surface layer is the DEM's surface layer and its rough top, the model's subsurface the DEM's
subsurface and the bed below it (the closed floor is the impermeable base), fines resting
above the crests are excess; each layer's ``beta`` is its fine volume over fine + gravel
volume with one framework porosity ``p_g``.

Inputs of a row (the contract's seven, docs/design.md section 2):

* the material: ``size_ratio = d / D`` and the two sigmas **by mass** (the volume-weighted
  geometric means and standard deviations of the run's truncated distributions,
  :func:`bedsorting.closure.porosity.size_statistics`: what a sieve analysis of the DEM's
  grains would give, the convention of the closure's inputs), ``p_g`` as above, ``p_f`` of
  the fines' packing;
* ``beta_surface``, ``beta_subsurface`` before the pulse.

Targets:

* ``split_surface``, ``split_subsurface``, ``split_top``: where the pulse's fine volume went,
  as fractions of it -- what the two-layer split predicts (the training's main term);
* ``zeta_surface`` (``zeta* = zeta D``): from the fraction that passed the surface layer,
  ``E_pass = exp(-zeta*_a n_a)`` (Eqs. 1-2; the surface's own trapping and the fines rejected
  on top both failed to pass), while the subsurface still had room (beyond that, whatever
  passes fills the surface from below and ``E_pass`` no longer measures trapping: ``nan``).
  ``E_pass`` is clipped to ``[1/(2N), 1 - 1/(2N)]`` for ``N`` fines in the pulse; a row at
  a clip carries a bound, not a value (``zeta_surface_bound`` = +1: at least, -1: at most);
* ``zeta_subsurface``: from the fraction of what passed the surface that went on below the
  DEM's subsurface layer, ``exp(-zeta*_s n_s)`` with the DEM's ``n_s`` (the open-base
  reading of the subsurface), while the bed below still had room (less than
  ``below_fill_limit`` of its pores filled at a deposit porosity ``p_f``) and at least
  ``min_passed_fines`` fines passed; else ``nan``;
* ``beta_sat_surface``, ``beta_sat_subsurface`` on the last row of a run that stopped on
  saturation: the layers' ``beta`` at the end.  The surface has then sealed.  The
  subsurface is full only when it holds at least ``subsurface_full_fill`` of the Eq. 3
  value with ``f_n = 1`` (voids filled by a deposit of porosity ``p_f``); otherwise the
  surface sealed above it (bridging) and its end ``beta`` is a lower bound
  (``beta_sat_subsurface_bound = +1``).

Auxiliary columns for the split: ``supply`` (the pulse's volume per bed area over ``D``),
``n_surface``, ``n_subsurface`` (the model layers' thicknesses in ``D``) and ``fed_count``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bedsorting.closure.contract import INPUTS
from bedsorting.surrogate.datasets import Column, TabularDataset

__all__ = ["PulseDataSettings", "pulse_rows", "build_pulse_dataset", "extend_pulse_dataset", "TARGET_COLUMNS",
           "INPUT_COLUMNS"]

INPUT_COLUMNS = tuple(Column(q.name, q.units, q.meaning) for q in INPUTS)
TARGET_COLUMNS = (
    Column("split_surface", "-", "fraction of the pulse that ended in the surface layer (and its rough top)"),
    Column("split_subsurface", "-", "fraction of the pulse that ended in the subsurface (and the bed below)"),
    Column("split_top", "-", "fraction of the pulse resting on top, above the crests (the model's excess)"),
    Column("zeta_surface", "-", "zeta*_a = -ln(E_pass) / n_a while the subsurface had room (nan: not measured)"),
    Column("zeta_surface_bound", "-", "+1: zeta_surface is a lower bound, -1: an upper bound, 0: a value"),
    Column("zeta_subsurface", "-", "zeta*_s = -ln(E_below / E_pass) / n_s (open-base reading; nan: not measured)"),
    Column("beta_sat_surface", "-", "surface beta at the saturated end of the run (last row only; nan elsewhere)"),
    Column("beta_sat_subsurface", "-", "subsurface beta at the saturated end (last row only)"),
    Column("beta_sat_subsurface_bound", "-", "+1: beta_sat_subsurface is a lower bound (the surface sealed first)"),
    Column("supply", "-", "the pulse's fine volume per bed area over D"),
    Column("n_surface", "-", "thickness of the model's surface layer in D"),
    Column("n_subsurface", "-", "thickness of the model's subsurface layer in D"),
    Column("fed_count", "-", "fines in the pulse"),
)


@dataclass
class PulseDataSettings:
    """Thresholds of the data set (module doc)."""

    subsurface_full_fill: float = 0.6
    subsurface_room: float = 0.9
    below_fill_limit: float = 0.8
    min_passed_fines: int = 20
    fine_porosity: float | None = None      # None: the packing model's value for the run's fines

    def to_dict(self) -> dict:
        return asdict(self)


def _full_beta(p_g: float, p_f: float) -> float:
    """Eq. 3 with ``f_n = 1``: voids filled by a deposit of porosity ``p_f``."""
    return (1.0 - p_f) * p_g / (1.0 - p_f * p_g)


def pulse_rows(run, settings: PulseDataSettings | None = None) -> dict[str, np.ndarray]:
    """The rows of one pulse run: ``{column name: (n,) array}`` (module doc)."""
    s = settings or PulseDataSettings()
    mat = run.material(s.fine_porosity)
    n = len(run.fed)
    D, A, p_g = run.gravel_diameter, run.area, run.gravel_porosity
    n_a, n_s = run.surface_thickness / D, run.subsurface_thickness / D
    beta = run.beta()                                        # after each pulse
    before = np.vstack([np.zeros((1, 2)), beta[:-1]])
    frac = run.fractions
    out = {name: np.full(n, float(v)) for name, v in mat.items()}
    out.update(beta_surface=before[:, 0], beta_subsurface=before[:, 1],
               split_surface=frac[:, 0], split_subsurface=frac[:, 1], split_top=frac[:, 2],
               supply=run.fed / (A * D), n_surface=np.full(n, n_a), n_subsurface=np.full(n, n_s),
               fed_count=run.fed_count.astype(float))
    # zeta*_a from E_pass while the subsurface has room
    e_min = 0.5 / np.maximum(run.fed_count, 1)
    e_pass = frac[:, 1]
    clipped = np.clip(e_pass, e_min, 1.0 - e_min)
    held_s = np.cumsum(run.parts[:, 1])
    held_s_before = np.concatenate([[0.0], held_s[:-1]])
    subsurface_full = beta[-1, 1] >= s.subsurface_full_fill * _full_beta(p_g, mat["fine_porosity"])
    room = held_s_before < s.subsurface_room * held_s[-1] if subsurface_full else np.ones(n, bool)
    out["zeta_surface"] = np.where(room, -np.log(clipped) / n_a, np.nan)
    out["zeta_surface_bound"] = np.where(e_pass <= e_min, 1.0, np.where(e_pass >= 1.0 - e_min, -1.0, 0.0))
    # zeta*_s (open-base reading) while the bed below has room
    below_pores = A * run.below_thickness * p_g
    below_held = np.concatenate([[0.0], np.cumsum(run.below)[:-1]])
    passed = frac[:, 1] * run.fed
    n_passed = frac[:, 1] * run.fed_count
    ok = (below_held < s.below_fill_limit * below_pores * (1.0 - mat["fine_porosity"])) & \
         (n_passed >= s.min_passed_fines) & (run.below_thickness > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        go_on = np.clip(run.below / np.where(passed > 0, passed, 1.0), 0.5 / np.maximum(n_passed, 1), 1.0)
        n_sub_dem = (run.subsurface_thickness - run.below_thickness) / D
        out["zeta_subsurface"] = np.where(ok, -np.log(go_on) / n_sub_dem, np.nan)
    # beta_sat on the last row of a saturated run
    for name in ("beta_sat_surface", "beta_sat_subsurface", "beta_sat_subsurface_bound"):
        out[name] = np.full(n, np.nan)
    if run.stop_reason == "saturation":
        out["beta_sat_surface"][-1] = beta[-1, 0]
        out["beta_sat_subsurface"][-1] = beta[-1, 1]
        out["beta_sat_subsurface_bound"][-1] = 0.0 if subsurface_full else 1.0
    return out


def build_pulse_dataset(folders, settings: PulseDataSettings | None = None, test_runs=(),
                        name: str = "closure-pulses") -> TabularDataset:
    """Rows of every pulse run in ``folders``; runs named in ``test_runs`` (folder names) are
    the test split (held out whole: a run's rows are never split)."""
    from bedsorting.analysis.replay import load_pulse_run

    settings = settings or PulseDataSettings()
    inputs, targets, groups, runs = [], [], [], {}
    for folder in folders:
        if Path(folder).name in runs:       # one run in two sweeps (its folder name holds its config hash)
            continue
        run = load_pulse_run(folder)
        rows = pulse_rows(run, settings)
        inputs.append(np.column_stack([rows[c.name] for c in INPUT_COLUMNS]))
        targets.append(np.column_stack([rows[c.name] for c in TARGET_COLUMNS]))
        groups += [Path(folder).name] * len(run.fed)
        runs[Path(folder).name] = {"config_hash": run.config.hash, "pulses": int(len(run.fed)),
                                   "stop_reason": run.stop_reason,
                                   "surface_layers": float(rows["n_surface"][0]),
                                   "subsurface_layers": float(rows["n_subsurface"][0]), "bed": run.bed}
    if not inputs:
        raise ValueError("build_pulse_dataset: no run folders given")
    groups = np.asarray(groups)
    unknown = set(test_runs) - set(groups)
    if unknown:
        raise ValueError(f"build_pulse_dataset: test runs {sorted(unknown)} are not among the folders")
    return TabularDataset(name=name, inputs=np.vstack(inputs), targets=np.vstack(targets),
                          input_columns=INPUT_COLUMNS, target_columns=TARGET_COLUMNS, groups=groups,
                          is_test=np.isin(groups, list(test_runs)),
                          metadata={"builder": "bedsorting.surrogate.pulse_data", "settings": settings.to_dict(),
                                    "runs": runs, "test_runs": sorted(test_runs),
                                    "notes": "one row per settled pulse"})


def extend_pulse_dataset(dataset, sources, test_runs=(), names=None) -> TabularDataset:
    """``dataset`` (a closure data set of :func:`build_pulse_dataset`) with the pulses of more runs
    appended: ``sources`` are pulse-run folders (read with the data set's own settings) or closure
    data sets of pulse runs (``.csv``, built with the same settings: their runs, rows as they are).
    The result is what ``build_pulse_dataset`` gives for the old runs' folders followed by these, so
    a data set whose run folders are gone grows by new runs as if it had been built from all of
    them (its ``run_folders`` get ``names``, default the sources as given). ``test_runs``: names of
    the new runs that are held out (the others are training runs, also those held out in a data
    set given as a source). Refused: a data set of another builder or other settings, or a run
    the data set already holds."""
    if dataset.metadata.get("builder") != "bedsorting.surrogate.pulse_data":
        raise ValueError(f"extend_pulse_dataset: data set {dataset.name!r} was not built from pulse runs "
                         f"(builder {dataset.metadata.get('builder')!r})")
    settings = PulseDataSettings(**dataset.metadata["settings"])
    parts, runs = [], dict(dataset.metadata["runs"])
    for source in (Path(s) for s in sources):
        if source.is_file() and source.suffix == ".csv":
            part = TabularDataset.load(source)
            if (part.metadata.get("builder") != "bedsorting.surrogate.pulse_data"
                    or (part.input_names, part.target_names) != (dataset.input_names, dataset.target_names)):
                raise ValueError(f"extend_pulse_dataset: {source} is not a closure data set of pulse runs with "
                                 f"the columns of {dataset.name!r}")
            theirs = PulseDataSettings(**part.metadata["settings"])
            if theirs != settings:
                raise ValueError(f"extend_pulse_dataset: {source} was built with settings {theirs.to_dict()}, "
                                 f"{dataset.name!r} with {settings.to_dict()}")
        else:
            part = build_pulse_dataset([source], settings, name=dataset.name)
        held = sorted(set(part.metadata["runs"]) & set(runs))
        if held:
            raise ValueError(f"extend_pulse_dataset: data set {dataset.name!r} already holds runs {held}")
        runs.update(part.metadata["runs"])
        parts.append(part)
    groups = np.concatenate([dataset.groups, *(p.groups for p in parts)])
    unknown = set(test_runs) - {str(g) for p in parts for g in p.groups}
    if unknown:
        raise ValueError(f"extend_pulse_dataset: test runs {sorted(unknown)} are not among the new runs")
    new_groups = groups[dataset.n_rows:]
    metadata = dict(dataset.metadata)
    metadata["runs"] = runs
    metadata["test_runs"] = sorted([*dataset.metadata.get("test_runs", []), *test_runs])
    if "run_folders" in dataset.metadata:
        metadata["run_folders"] = [*dataset.metadata["run_folders"], *(names or [str(s) for s in sources])]
    return TabularDataset(name=dataset.name, inputs=np.vstack([dataset.inputs, *(p.inputs for p in parts)]),
                          targets=np.vstack([dataset.targets, *(p.targets for p in parts)]),
                          input_columns=dataset.input_columns, target_columns=dataset.target_columns, groups=groups,
                          is_test=np.concatenate([dataset.is_test, np.isin(new_groups, list(test_runs))]),
                          metadata=metadata)
