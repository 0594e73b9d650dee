"""Replay a pulse-and-settle DEM run in the landlab component: does a closure end where the DEM ended?

``bedsorting replay RUN_DIR`` (docs/closure-data.md).  The run's settled pulses
(``pulses.json``, :mod:`bedsorting.experiments.pulses`) are fed, one step each, into a
one-node :class:`~bedsorting.components.FineSedimentInfiltrator` with the DEM's geometry and
materials, and the component's split of each pulse is compared with the DEM's.

The mapping of the DEM column onto the two-layer model (documented in docs/closure-data.md):

* **layers**: the model's surface layer is the DEM's ``[z_s - a D, z_c]``: the surface layer
  *and the rough top among the gravel crests* (``z_s < z < z_c``), so its thickness is
  ``(z_c - z_s + a D) / D`` diameters (``rough_top="top"`` counts the rough top as on top
  instead and keeps ``a``); the model's subsurface is the DEM's subsurface *and the bed below
  it down to the closed floor* (the floor is the model's impermeable base), so its thickness
  is ``(z_s - a D - z_floor) / D`` diameters;
* **on top** (fines resting above the crests) is the model's excess;
* **volumes, not fractions**: the state is the fine volume per bed area in each layer; a
  layer's ``beta = V_f / (V_f + L (1 - p_g))`` with one framework porosity ``p_g`` (the
  porosity of the DEM's clean subsurface layer), for the DEM and for the model alike, so the
  two are compared on the same definition;
* **materials**: :meth:`PulseRun.material`: ``d/D`` and the sigmas by mass of the run's
  grains, ``p_g`` as above, ``p_f`` of the fines (an argument; by default the packing model
  of :mod:`bedsorting.closure.porosity`).

Figures of merit (:class:`ReplayResult`): per pulse, the largest difference of the three parts
(surface, subsurface, top) as fractions of the pulse; at the end, the same for the cumulative
split of everything that arrived, and each layer's ``beta``.

The floor of these figures (:func:`bed_spread`): a closure sees the grains (sizes, sortings,
porosities), not the bed they were poured into, so it cannot tell apart two runs of the same
grains on different beds.  The same figures between such runs (one taken as the model of the
other, pulses paired by their index: every pulse is the same share of the column's room) say how
close any closure can come to a single run.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PARTS", "PulseRun", "load_pulse_run", "dataset_pulse_runs", "ReplayResult", "replay", "replay_figure", "replay_table",
           "BedSpread", "bed_spread", "bed_spread_table", "run_difference", "ACCEPTANCE_EXPONENTS", "select_acceptance_exponent"]

#: the parts of the split compared, in this order
PARTS = ("surface", "subsurface", "top")


@dataclass
class PulseRun:
    """What the replay needs of a pulse-and-settle run (SI units)."""

    path: Path
    name: str
    gravel_diameter: float
    fine_diameter: float
    gravel_gsd_sigma: float
    fine_gsd_sigma: float
    area: float
    surface_thickness: float        # m
    subsurface_thickness: float     # m: the DEM's subsurface + the bed below it
    gravel_porosity: float          # framework porosity p_g
    fed: np.ndarray                 # (n,) fine volume fed per pulse, m^3
    parts: np.ndarray               # (n, 3) volume change of surface, subsurface (+ below), top, m^3
    stop_reason: str | None
    settled: np.ndarray             # (n,) bool
    fed_count: np.ndarray           # (n,) fines per pulse
    below: np.ndarray               # (n,) the part of parts[:, 1] that went below the DEM's subsurface
    below_thickness: float          # m: the bed below the DEM's subsurface layer
    config: object = None           # the run's RunConfig
    bed: str | None = None          # sha256 of the run's bed file (runs on one bed share it)
    fine_porosity: float | None = None  # p_f the run's closure rows used (runs read from a data set)

    @property
    def fractions(self) -> np.ndarray:
        """(n, 3) each pulse's split as fractions of its fed volume."""
        return self.parts / self.fed[:, None]

    @property
    def split(self) -> np.ndarray:
        """(3,) the cumulative split of everything that arrived, fractions of the fed volume."""
        return self.parts.sum(axis=0) / self.fed.sum()

    def material(self, fine_porosity: float | None = None) -> dict:
        """The closure's material inputs for this run's grains (docs/closure-data.md):
        ``size_ratio`` and the sigmas **by mass** (volume-weighted geometric mean and standard
        deviation of the truncated distributions actually sampled, what a sieve analysis of the
        DEM's grains gives), the framework porosity ``p_g``, and ``p_f`` (default: the packing
        model :func:`bedsorting.closure.porosity.packing_porosity` of the fines' sorting)."""
        if fine_porosity is None:
            fine_porosity = self.fine_porosity
        if fine_porosity is None:
            from bedsorting.closure.porosity import packing_porosity

            # a deposit of the fines settled in water; fine_gsd_sigma is already by mass
            fine_porosity = packing_porosity(self.fine_gsd_sigma, "fines", basis="mass", truncation=math.inf)
        p_f = float(fine_porosity)
        return {"size_ratio": self.fine_diameter / self.gravel_diameter, "gravel_porosity": self.gravel_porosity,
                "fine_porosity": p_f, "gravel_gsd_sigma": self.gravel_gsd_sigma, "fine_gsd_sigma": self.fine_gsd_sigma}

    def beta(self) -> np.ndarray:
        """(n, 2) surface and subsurface ``beta`` after each pulse (module doc's definition)."""
        v = np.cumsum(self.parts[:, :2], axis=0) / self.area
        return _beta(v, np.array([self.surface_thickness, self.subsurface_thickness]), self.gravel_porosity)


def _distribution_statistics(cfg, part: str):
    """Mass-based statistics of the run's ``part`` ('gravel' or 'fines') size distribution."""
    from bedsorting.closure.porosity import size_statistics

    dist = cfg[f"{part}.distribution"]
    if dist == "uniform" or cfg[f"{part}.sigma"] == 1.0:
        return size_statistics(1.0)
    d_m = cfg.gravel_diameter if part == "gravel" else cfg.fine_diameter
    return size_statistics(cfg[f"{part}.sigma"], cfg[f"{part}.truncation"], cfg[f"{part}.d_min"] / d_m,
                           basis="mass" if dist == "lognormal-mass" else "number")


def _beta(volume_per_area, thickness, gravel_porosity):
    v_g = thickness * (1.0 - gravel_porosity)
    return volume_per_area / (volume_per_area + v_g)


def _geometry(folder: Path, summary: dict, cfg):
    from bedsorting.experiments.pulses import ColumnGeometry

    if summary.get("geometry"):
        return ColumnGeometry.from_dict(summary["geometry"])
    # runs written before the geometry was recorded: rebuild it from the bed
    from bedsorting.io.snapshot import Snapshot

    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    bed_file = cfg.bed_file or folder / "bed.npz"
    return ColumnGeometry.of_bed(Snapshot.load(bed_file), cfg, manifest["bed_surface_z"])


def load_pulse_run(folder: str | os.PathLike, rough_top: str = "surface") -> PulseRun:
    """Read ``pulses.json`` and ``config.toml`` of a pulse-and-settle run folder.

    ``rough_top``: where the fines among the gravel crests count, ``"surface"`` (default) or
    ``"top"`` (module doc).
    """
    if rough_top not in ("surface", "top"):
        raise ValueError(f"rough_top must be 'surface' or 'top', got {rough_top!r}")
    from bedsorting.experiments.config import load_config

    folder = Path(folder)
    path = folder / "pulses.json"
    if not path.is_file():
        raise FileNotFoundError(f"{folder}: no pulses.json: not a pulse-and-settle run (fines.protocol = "
                                f"'pulses'), or no pulse has settled yet")
    data = json.loads(path.read_text(encoding="utf-8"))
    records = data["pulses"]
    if not records:
        raise ValueError(f"{path}: holds no pulse yet")
    cfg = load_config(folder / "config.toml")
    g = _geometry(folder, data.get("summary", {}), cfg)
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    change = np.array([[r["change"].get(k, 0.0) for k in ("surface", "crest", "subsurface", "below", "top")]
                       for r in records])
    into_surface = rough_top == "surface"
    parts = np.column_stack([change[:, 0] + into_surface * change[:, 1], change[:, 2] + change[:, 3],
                             change[:, 4] + (not into_surface) * change[:, 1]])
    s_lo = g.edges[1]
    z_top = g.edges[3] if (into_surface and len(g.edges) > 3) else g.edges[2]
    sub_thickness = s_lo - g.floor_z
    p_g = 1.0 - g.gravel_volume[1] / (g.area * g.thickness[1])
    gravel, fines = _distribution_statistics(cfg, "gravel"), _distribution_statistics(cfg, "fines")
    return PulseRun(path=folder, name=cfg["run.name"], gravel_diameter=cfg.gravel_diameter * gravel.mass_geometric_mean,
                    fine_diameter=cfg.fine_diameter * fines.mass_geometric_mean, gravel_gsd_sigma=gravel.mass_sigma,
                    fine_gsd_sigma=fines.mass_sigma,
                    area=g.area, surface_thickness=z_top - s_lo, subsurface_thickness=sub_thickness,
                    gravel_porosity=p_g, fed=np.array([r["fed_volume"] for r in records]), parts=parts,
                    stop_reason=manifest.get("stop_reason"), settled=np.array([r["settled"] for r in records]),
                    fed_count=np.array([r["fed_count"] for r in records]), below=change[:, 3],
                    below_thickness=g.edges[0] - g.floor_z, config=cfg,
                    bed=(manifest.get("bed") or {}).get("sha256"))


#: The length unit of runs read from a closure data set, which hold lengths in gravel diameters
#: (the replay is scale-free: every length of the component enters as a multiple of ``D``)
DATASET_LENGTH_UNIT = 0.01


def dataset_pulse_runs(dataset=None, which: str = "all") -> list[PulseRun]:
    """The pulse runs of a closure data set (:mod:`bedsorting.surrogate.pulse_data`), rebuilt
    from its rows: every row is one settled pulse and holds what a replay needs (the materials,
    the layers' thicknesses in ``D``, the pulse's volume per bed area and its split), so a closure
    can be replayed against the DEM runs of a data set, the shipped one included, without the run
    folders.

    ``dataset``: a :class:`~bedsorting.surrogate.datasets.TabularDataset`, the path of its CSV
    (with its JSON sidecar beside it), or None for the shipped closure's data set.  ``which``:
    ``"all"``, ``"train"``, ``"test"`` (the held-out runs), or one run's name (its folder name).

    Lengths come back in units of :data:`DATASET_LENGTH_UNIT` gravel diameters (the data set holds
    ratios); ``fine_porosity`` is the data set's ``p_f`` (what its rows were computed with), the
    bed is unknown unless the data set records it (``metadata["runs"][name]["bed"]``), and
    ``below`` (the part that reached the bed under the DEM's subsurface layer, which only the
    ``zeta*_s`` rows use) is not kept in a data set: zeros, with ``below_thickness`` 0.
    """
    from bedsorting.surrogate.datasets import TabularDataset

    if dataset is None:
        from bedsorting.closure import default_dataset_path

        dataset = default_dataset_path()
    if not isinstance(dataset, TabularDataset):
        dataset = TabularDataset.load(dataset)
    needed = ("size_ratio", "gravel_porosity", "fine_porosity", "gravel_gsd_sigma", "fine_gsd_sigma",
              "split_surface", "split_subsurface", "split_top", "supply", "n_surface", "n_subsurface", "fed_count")
    missing = [c for c in needed if c not in dataset.input_names + dataset.target_names]
    if missing:
        raise ValueError(f"data set {dataset.name}: no column(s) {', '.join(missing)}: not a closure data set of "
                         f"settled pulses (bedsorting.surrogate.pulse_data)")
    names = list(dict.fromkeys(dataset.groups.tolist()))           # in the data set's order
    if which == "test":
        names = [g for g in names if dataset.is_test[dataset.groups == g].all()]
    elif which == "train":
        names = [g for g in names if not dataset.is_test[dataset.groups == g].any()]
    elif which != "all":
        if which not in names:
            raise ValueError(f"data set {dataset.name}: no run {which!r}; valid: 'all', 'train', 'test' or one of "
                             f"{', '.join(names)}")
        names = [which]
    info = dataset.metadata.get("runs", {})
    D = DATASET_LENGTH_UNIT
    area = D * D
    runs = []
    for name in names:
        rows = dataset.groups == name

        def col(c):
            return dataset.column(c)[rows]

        def one(c):
            v = col(c)
            if not np.allclose(v, v[0], rtol=1e-12, atol=0.0):
                raise ValueError(f"data set {dataset.name}, run {name}: column {c} is not constant over the run's "
                                 f"rows ({v.min()!r} .. {v.max()!r})")
            return float(v[0])

        fed = col("supply") * D * area
        parts = np.column_stack([col("split_surface"), col("split_subsurface"), col("split_top")]) * fed[:, None]
        n = int(rows.sum())
        meta = info.get(name, {})
        runs.append(PulseRun(path=Path(name), name=name, gravel_diameter=D, fine_diameter=D * one("size_ratio"),
                             gravel_gsd_sigma=one("gravel_gsd_sigma"), fine_gsd_sigma=one("fine_gsd_sigma"),
                             area=area, surface_thickness=one("n_surface") * D,
                             subsurface_thickness=one("n_subsurface") * D, gravel_porosity=one("gravel_porosity"),
                             fed=fed, parts=parts, stop_reason=meta.get("stop_reason"), settled=np.ones(n, bool),
                             fed_count=col("fed_count"), below=np.zeros(n), below_thickness=0.0,
                             bed=meta.get("bed"), fine_porosity=one("fine_porosity")))
    return runs


@dataclass
class ReplayResult:
    """Model against DEM, per pulse and at the end (fractions of fed volumes; ``beta`` -)."""

    run: PulseRun
    closure_name: str
    model_fractions: np.ndarray     # (n, 3)
    model_beta: np.ndarray          # (n, 2)

    @property
    def dem_fractions(self) -> np.ndarray:
        return self.run.fractions

    @property
    def dem_beta(self) -> np.ndarray:
        return self.run.beta()

    def pulse_errors(self) -> np.ndarray:
        """(n,) the largest |model - DEM| of the three parts of each pulse."""
        return np.abs(self.model_fractions - self.dem_fractions).max(axis=1)

    def final_split(self) -> tuple[np.ndarray, np.ndarray]:
        """Cumulative (DEM, model) split of everything that arrived, fractions (3,) each."""
        fed = self.run.fed
        return self.run.split, (self.model_fractions * fed[:, None]).sum(axis=0) / fed.sum()

    def summary(self) -> dict:
        dem, model = self.final_split()
        return {"run": str(self.run.path), "closure": self.closure_name, "pulses": int(len(self.run.fed)),
                "stop_reason": self.run.stop_reason,
                "final_split_dem": dict(zip(PARTS, dem.tolist())), "final_split_model": dict(zip(PARTS, model.tolist())),
                "final_split_error": float(np.abs(dem - model).max()),
                "beta_dem": dict(zip(("surface", "subsurface"), self.dem_beta[-1].tolist())),
                "beta_model": dict(zip(("surface", "subsurface"), self.model_beta[-1].tolist())),
                "beta_error": float(np.abs(self.dem_beta[-1] - self.model_beta[-1]).max()),
                "worst_pulse_error": float(self.pulse_errors().max()),
                "worst_pulse": int(np.argmax(self.pulse_errors()))}


def replay(run: "PulseRun | str | os.PathLike", closure=None, fine_porosity: float | None = None,
           out_of_range: str = "raise", rough_top: str = "surface") -> ReplayResult:
    """Feed each settled pulse of ``run`` into a one-node component (module doc) and record its split.

    Parameters
    ----------
    run : PulseRun or path of a run folder
    closure : None, "cui", a path, or a Closure
        As :func:`bedsorting.closure.load_closure` (None: the shipped default).
    fine_porosity : float, optional
        ``p_f`` (-); default: the packing model's value for the run's fines.
    out_of_range : {"raise", "clip"}
    rough_top : {"surface", "top"}
        Where the fines among the crests count (:func:`load_pulse_run`).
    """
    from landlab import RasterModelGrid

    from bedsorting.closure import load_closure
    from bedsorting.components import FineSedimentInfiltrator

    run = run if isinstance(run, PulseRun) else load_pulse_run(run, rough_top)
    closure = closure if hasattr(closure, "evaluate") else load_closure(closure)
    mat = run.material(fine_porosity)
    D = run.gravel_diameter
    grid = RasterModelGrid((3, 3), xy_spacing=1.0)           # one core node of 1 m^2
    supply = grid.add_zeros("fine_sediment__supply_flux", at="node")
    model = FineSedimentInfiltrator(
        grid, gravel_diameter=D, fine_diameter=D * mat["size_ratio"], gravel_porosity=mat["gravel_porosity"],
        fine_porosity=mat["fine_porosity"], gravel_gsd_sigma=mat["gravel_gsd_sigma"],
        fine_gsd_sigma=mat["fine_gsd_sigma"],
        surface_layer_thickness_in_D=run.surface_thickness / D,
        subsurface_layer_thickness_in_D=run.subsurface_thickness / D,
        base="impermeable", excess="return", closure=closure, out_of_range=out_of_range)
    node = grid.core_nodes[0]
    at = grid.at_node
    n = len(run.fed)
    fractions, beta = np.zeros((n, 3)), np.zeros((n, 2))
    for k, volume in enumerate(run.fed):
        supply[node] = volume / run.area                     # m of fine solids over a 1 s step
        model.run_one_step(1.0)
        got = np.array([at["fine_sediment__surface_trapping_flux"][node],
                        at["fine_sediment__subsurface_trapping_flux"][node],
                        at["fine_sediment__excess_flux"][node]])
        fractions[k] = got / supply[node]
        beta[k] = at["bed_surface__fine_fraction"][node], at["bed_subsurface__fine_fraction"][node]
    name = getattr(closure, "name", None) or type(closure).__name__
    return ReplayResult(run=run, closure_name=str(name), model_fractions=fractions, model_beta=beta)


def replay_table(result: ReplayResult) -> str:
    """Per pulse: DEM and model split, beta; then the end state (text)."""
    dem_f, mod_f = result.dem_fractions, result.model_fractions
    dem_b, mod_b = result.dem_beta, result.model_beta
    lines = [f"replay of {result.run.path} with {result.closure_name}: d/D = "
             f"{result.run.fine_diameter / result.run.gravel_diameter:.4g}, sigma_g = {result.run.gravel_gsd_sigma:g}, "
             f"sigma_f = {result.run.fine_gsd_sigma:g}, p_g = {result.run.gravel_porosity:.3f}",
             "pulse   DEM sur/sub/top         model sur/sub/top       err    beta_a DEM/model   beta_s DEM/model"]
    for k in range(len(result.run.fed)):
        lines.append(f"{k:5d}   {dem_f[k, 0]:5.2f} {dem_f[k, 1]:5.2f} {dem_f[k, 2]:5.2f}       "
                     f"{mod_f[k, 0]:5.2f} {mod_f[k, 1]:5.2f} {mod_f[k, 2]:5.2f}       {result.pulse_errors()[k]:5.2f}  "
                     f"{dem_b[k, 0]:6.3f} / {mod_b[k, 0]:6.3f}    {dem_b[k, 1]:6.3f} / {mod_b[k, 1]:6.3f}")
    s = result.summary()
    d, m = s["final_split_dem"], s["final_split_model"]
    lines.append(f"end ({s['stop_reason']}): DEM {d['surface']:.3f}/{d['subsurface']:.3f}/{d['top']:.3f}, model "
                 f"{m['surface']:.3f}/{m['subsurface']:.3f}/{m['top']:.3f} (surface/subsurface/top), error "
                 f"{s['final_split_error']:.3f}; beta DEM {s['beta_dem']['surface']:.3f}/"
                 f"{s['beta_dem']['subsurface']:.3f}, model {s['beta_model']['surface']:.3f}/"
                 f"{s['beta_model']['subsurface']:.3f}, error {s['beta_error']:.3f}; worst pulse "
                 f"{s['worst_pulse']} ({s['worst_pulse_error']:.3f})")
    return "\n".join(lines)


def replay_figure(results: "ReplayResult | list[ReplayResult]"):
    """Cumulative volumes by part and the layers' ``beta`` against pulses, DEM (points) and
    model (lines), one column per result; a :class:`matplotlib.figure.Figure`."""
    from matplotlib.figure import Figure

    results = results if isinstance(results, list) else [results]
    fig = Figure(figsize=(4.2 * len(results), 6.4), layout="constrained")
    axes = fig.subplots(2, len(results), squeeze=False)
    colours = {"surface": "tab:orange", "subsurface": "tab:blue", "top": "tab:grey"}
    for col, res in enumerate(results):
        fed = np.cumsum(res.run.fed)
        k = np.arange(1, len(fed) + 1)
        ax = axes[0, col]
        dem = np.cumsum(res.run.parts, axis=0) / fed[-1]
        model = np.cumsum(res.model_fractions * res.run.fed[:, None], axis=0) / fed[-1]
        for j, part in enumerate(PARTS):
            ax.plot(k, dem[:, j], "o", ms=3, color=colours[part], label=f"DEM {part}")
            ax.plot(k, model[:, j], "-", color=colours[part], label=f"model {part}")
        ax.set(xlabel="pulse", ylabel="cumulative volume / total fed",
               title=f"d/D = {res.run.fine_diameter / res.run.gravel_diameter:.3g}")
        ax = axes[1, col]
        for j, layer in enumerate(("surface", "subsurface")):
            ax.plot(k, res.dem_beta[:, j], "o", ms=3, color=colours[layer], label=f"DEM beta {layer}")
            ax.plot(k, res.model_beta[:, j], "-", color=colours[layer], label=f"model beta {layer}")
        ax.set(xlabel="pulse", ylabel="fine fraction beta")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    return fig


@dataclass
class BedSpread:
    """The replay's figures between DEM runs of the same grains on different beds (module doc):
    one value per pair of runs."""

    material: dict                  # size_ratio, gravel_gsd_sigma, fine_gsd_sigma
    runs: list                      # the runs' folders
    pulse: np.ndarray               # (pairs,) largest per-pulse difference of the three parts
    final_split: np.ndarray         # (pairs,) largest difference of the cumulative split
    beta: np.ndarray                # (pairs,) largest difference of the layers' final beta

    def summary(self) -> dict:
        def stats(v):
            return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}
        return {**self.material, "runs": [str(r) for r in self.runs], "pairs": int(len(self.pulse)),
                "worst_pulse": stats(self.pulse), "final_split": stats(self.final_split), "beta": stats(self.beta)}


def _grains(run: PulseRun) -> tuple:
    """What a closure knows of a run's grains, rounded so that runs of one configuration on
    different beds group together."""
    return (round(run.fine_diameter / run.gravel_diameter, 6), round(run.gravel_gsd_sigma, 4),
            round(run.fine_gsd_sigma, 4))


def run_difference(a: PulseRun, b: PulseRun) -> tuple[float, float, float]:
    """The replay's three figures between two runs, one taken as the model of the other: the
    largest difference of the three parts of a pulse over the pulses both have (paired by index),
    of the cumulative split (each run's own pulses), and of the layers' ``beta`` at the end."""
    n = min(len(a.fed), len(b.fed))
    return (float(np.abs(a.fractions[:n] - b.fractions[:n]).max()), float(np.abs(a.split - b.split).max()),
            float(np.abs(a.beta()[-1] - b.beta()[-1]).max()))


def bed_spread(runs) -> list[BedSpread]:
    """For every group of runs of the same grains (``d/D`` and both sigmas by mass) on two or
    more beds, the replay's figures between each pair of runs on different beds (module doc;
    two runs on one bed are not a pair, and the same run in two folders, e.g. of two sweeps, counts
    once): the largest per-pulse
    difference of the three parts over the pulses both runs have, the largest difference of
    the cumulative split (each run's own pulses), and of the layers' ``beta`` at the end.
    ``runs``: :class:`PulseRun` objects or run folders; those that have not stopped (no
    ``stop_reason``: still running or interrupted) are left out, their last state is no end
    state.  Groups in order of ``d/D``."""
    runs = [r if isinstance(r, PulseRun) else load_pulse_run(r) for r in runs]
    runs = [r for r in runs if r.stop_reason is not None]
    groups: dict[tuple, list[PulseRun]] = {}
    seen = set()
    for r in runs:
        same = (r.bed, getattr(r.config, "hash", None))
        if r.bed is not None and same in seen:
            continue                                # one run in two folders (two sweeps) counts once
        seen.add(same)
        groups.setdefault(_grains(r), []).append(r)
    out = []
    for key in sorted(groups):
        members = groups[key]
        pulse, final, beta = [], [], []
        for i in range(len(members)):
            for j in range(i + 1, len(members)):
                if members[i].bed is not None and members[i].bed == members[j].bed:
                    continue
                p, f, b = run_difference(members[i], members[j])
                pulse.append(p)
                final.append(f)
                beta.append(b)
        if not pulse:
            continue
        out.append(BedSpread(material={"size_ratio": key[0], "gravel_gsd_sigma": key[1], "fine_gsd_sigma": key[2]},
                             runs=[m.path for m in members], pulse=np.array(pulse), final_split=np.array(final),
                             beta=np.array(beta)))
    return out


def bed_spread_table(spreads: list[BedSpread]) -> str:
    """One line per group of :func:`bed_spread`: min / median / max over its pairs (text)."""
    lines = ["DEM against DEM, the same grains on other beds (pulses paired by index): the floor of a closure's "
             "figures", "  d/D      sigma_g sigma_f runs pairs   worst pulse min/median/max   final split     beta"]
    for s in spreads:
        m = s.material
        pulse, final, beta = (f"{v.min():.3f}/{np.median(v):.3f}/{v.max():.3f}"
                              for v in (s.pulse, s.final_split, s.beta))
        lines.append(f"  {m['size_ratio']:<8.4g} {m['gravel_gsd_sigma']:<7.3g} {m['fine_gsd_sigma']:<7.3g} "
                     f"{len(s.runs):4d} {len(s.pulse):5d}   {pulse}   {final}  {beta}")
    return "\n".join(lines)


#: The candidates of :func:`select_acceptance_exponent` (besides the closure's own value)
ACCEPTANCE_EXPONENTS = (2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0, 11.0, 16.0)

#: The rule of :func:`select_acceptance_exponent`, as the model card states it
ACCEPTANCE_RULE = ("kappa of the surface acceptance 1 - x_a^kappa chosen by the free-running replay "
                   "(bedsorting replay) of the training runs: the candidate with the smallest mean over the runs "
                   "of each run's largest per-pulse error; ties go to the value nearest the fitted one")


def select_acceptance_exponent(closure, runs, candidates=ACCEPTANCE_EXPONENTS, out_of_range: str = "clip",
                               fine_porosity: float | None = None) -> dict:
    """The surface acceptance exponent ``kappa`` (:func:`bedsorting.closure.physics.surface_acceptance`)
    under which ``closure`` replays ``runs`` best (:data:`ACCEPTANCE_RULE`).

    A pulse fit sets ``kappa`` teacher-forced: every pulse starts from the DEM's state, and where a
    bed holds more than the closure's ``beta_sat`` the state lies past saturation and the fit sees
    only a full surface; the replay runs on the model's own state, as the component does.  The
    closure itself is not changed (each candidate is tried on a copy).  ``out_of_range`` and
    ``fine_porosity`` as :func:`replay`.

    Returns ``{"fitted", "selected", "rule", "runs", "scan"}``, ``scan`` one entry per candidate:
    the mean over the runs of the largest and of the mean per-pulse error, of the final split error
    and of the ``beta`` error.
    """
    import copy

    runs = [r if isinstance(r, PulseRun) else load_pulse_run(r) for r in runs]
    if not runs:
        raise ValueError("select_acceptance_exponent: no runs to replay")
    fitted = float(closure.surface_acceptance_exponent)
    trial = copy.copy(closure)
    scan = []
    for kappa in sorted({float(c) for c in candidates} | {fitted}):
        trial.surface_acceptance_exponent = kappa
        results = [replay(r, closure=trial, fine_porosity=fine_porosity, out_of_range=out_of_range) for r in runs]
        errors = [res.pulse_errors() for res in results]
        summaries = [res.summary() for res in results]
        scan.append({"kappa": kappa, "worst_pulse": float(np.mean([e.max() for e in errors])),
                     "mean_pulse": float(np.mean([e.mean() for e in errors])),
                     "final_split": float(np.mean([s["final_split_error"] for s in summaries])),
                     "beta": float(np.mean([s["beta_error"] for s in summaries]))})
    near = (lambda k: abs(math.log(k / fitted))) if math.isfinite(fitted) else (lambda k: -k)
    best = min(scan, key=lambda e: (round(e["worst_pulse"], 12), near(e["kappa"])))
    return {"fitted": fitted, "selected": best["kappa"], "rule": ACCEPTANCE_RULE, "runs": len(runs), "scan": scan}
