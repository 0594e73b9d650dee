"""The surrogate pipeline: DEM sweeps -> data sets -> training -> ONNX export -> report.

``bedsorting pipeline --preset NAME`` (and :func:`run_pipeline`) runs the stages of
:data:`STAGES` into one output folder::

    OUT/dem/<sweep>/runs/...        DEM run folders (bedsorting.experiments.Sweep, on Dask)
    OUT/datasets/                   closure.csv/.json and the 12 section data sets ds01..ds12
    OUT/models/                     closure_net.pt, cui_parameters.json, sections/*.pt, training.json
    OUT/export/                     closure.onnx, model_card.json, model_card.md
    OUT/report/                     metrics.md, metrics.json, figures (*.png)
    OUT/stages/<stage>.json         key, output hashes, info and wall time of each completed stage
    OUT/preset.json                 the resolved preset

The parts, each in its module:

* the stage engine (:mod:`.stages`): a stage is skipped when its record holds the same key
  (SHA-256 of its settings and of its inputs' content) and every output it recorded still
  has the recorded SHA-256; otherwise it runs again and says why.  Keys hash content, never
  location, so a moved or copied folder, or ``--out`` given relative then absolute, reruns
  nothing; every path read from a record must lie inside the folder.  DEM runs are
  moreover skipped by the sweep itself, and an interrupted run resumes from its checkpoint.
* the presets (:mod:`.preset`, TOML files in ``presets/``, validated on load);
* the closure data-set builders (:mod:`.builders`), chosen by ``closure_data.builder``;
* the fits (:mod:`.fits`), the report (:mod:`.report`), the model card (:mod:`.card`), the
  ONNX export (:mod:`.export`).

Installing (:func:`stage_install`) copies the exported closure, its card, the closure data
set and the fitted Cui parameters into a folder the caller names -- the package's own
(:func:`package_data_folder`: then ``load_closure()`` returns the new model) or any other.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from bedsorting.io.files import atomic_write_json, sha256_file
from bedsorting.surrogate.preset import PipelinePreset, load_preset
from bedsorting.surrogate.stages import Stage, StageResult, StageStore, digest, inside, run_stages

__all__ = ["STAGES", "PIPELINE", "PipelineContext", "run_pipeline", "stage_install", "package_data_folder",
           "INSTALLED_FILES"]


@dataclass
class PipelineContext:
    """What every stage of one pipeline invocation sees."""

    preset: PipelinePreset
    store: StageStore
    scheduler: str | None = None
    workers: int | None = None
    dataset: Path | None = None     # a closure data set to start from instead of the DEM sweeps

    @property
    def out(self) -> Path:
        return self.store.folder

    @property
    def echo(self) -> Callable[[str], None]:
        return self.store.echo

    def path(self, relative: str, what: str) -> Path:
        """A path read from a record, checked to lie inside the pipeline folder."""
        return self.store.resolve(relative, what)


# ----------------------------------------------------------------------------- dem
def _config_content_hash(cfg) -> str:
    """SHA-256 of a run configuration by content: the hashed keys, a bed file by its bytes, not its path."""
    from bedsorting.experiments.config import KEYS

    values = {k: v for k, v in cfg.to_dict().items() if getattr(KEYS.get(k), "hashed", True)}
    if cfg.bed_file is not None:
        values["bed.file"] = sha256_file(cfg.bed_file) if cfg.bed_file.is_file() else f"missing {cfg['bed.file']}"
    return digest(values)


def _dem_settings(ctx: PipelineContext) -> dict:
    if ctx.dataset is not None:
        return {"from_dataset": sha256_file(ctx.dataset)}
    return {"sweeps": [{**spec.to_dict(), "runs": [_config_content_hash(r.config) for r in spec.sweep().expand()]}
                       for spec in ctx.preset.sweeps]}


def _run_sweeps(sweeps: dict, ctx: PipelineContext) -> dict:
    """Run every sweep (one local Dask cluster for all of them unless a scheduler is given)."""
    scheduler, cluster = ctx.scheduler, None
    if scheduler is None and len(sweeps) > 1:
        # one local cluster for all sweeps (started once); the sweeps run one after the other
        # (several dask clients driven from threads of one process proved fragile)
        import logging

        from dask.distributed import LocalCluster

        cluster = LocalCluster(n_workers=ctx.workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None, silence_logs=logging.ERROR)
        scheduler = cluster.scheduler_address
    try:
        return {name: sw.run(scheduler=scheduler, workers=ctx.workers, echo=ctx.echo) for name, sw in sweeps.items()}
    finally:
        if cluster is not None:
            cluster.close()


def run_files(folder: Path) -> list[Path]:
    """The files of a completed run folder later stages read: manifest, config and snapshots."""
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    snaps = [inside(folder, s["file"], f"{folder / 'manifest.json'} snapshot") for s in manifest.get("snapshots", [])]
    return [folder / "manifest.json", folder / "config.toml", *snaps]


def _dem_wall_time(folders) -> dict:
    """Wall time the DEM runs themselves recorded (manifest timings), summed; s."""
    feed = bed = 0.0
    for folder in folders:
        t = json.loads((folder / "manifest.json").read_text(encoding="utf-8")).get("timings", {})
        feed += float(t.get("feed_wall_s", 0.0) or 0.0)
        bed += float(t.get("bed_wall_s", 0.0) or 0.0)
    return {"feed_wall_s": feed, "bed_wall_s": bed, "runs": len(folders)}


def run_dem(ctx: PipelineContext, inputs: dict) -> StageResult:
    """Run (or resume, or skip) every sweep of the preset; info: the run folders by sweep.  Started
    from a closure data set (``ctx.dataset``), no DEM runs: the data set stands for them."""
    if ctx.dataset is not None:
        ctx.echo(f"stage dem: none, the pipeline starts from the closure data set {ctx.dataset}")
        return StageResult([], {"runs": {}, "dem_wall_s": None, "from_dataset": str(ctx.dataset)})
    sweeps = {s.name: s.sweep(ctx.out / "dem" / s.name) for s in ctx.preset.sweeps}
    rows = _run_sweeps(sweeps, ctx)
    failed = [r for rs in rows.values() for r in rs if not r["status"].startswith(("completed", "skipped"))]
    if failed:
        raise ValueError(f"stage dem: {len(failed)} run(s) did not complete: "
                         + "; ".join(f"{r['folder']}: {r['status']} {r.get('error', '')}" for r in failed))
    runs = {name: [ctx.store.relative(r["folder"]) for r in rs] for name, rs in rows.items()}
    folders = [ctx.out / f for rs in runs.values() for f in rs]
    return StageResult([p for f in folders for p in run_files(f)],
                       {"runs": runs, "dem_wall_s": _dem_wall_time(folders)})


# ----------------------------------------------------------------------------- datasets
def _datasets_settings(ctx: PipelineContext) -> dict:
    p = ctx.preset
    return {"builder": p.builder.name, "builder_version": p.builder.version, "settings": p.builder_settings(),
            "sweeps": list(p.closure_sweeps()), "sections": p.table("sections")}


def _section_runs(ctx: PipelineContext, runs: dict) -> tuple[str, str]:
    """The bridging and percolation run folders (relative) of the section data sets."""
    p = ctx.preset
    if p["sections.bridging"]:
        return runs[p["sections.bridging"]][0], runs[p["sections.percolation"]][0]
    from bedsorting.experiments.config import load_config

    closure = [f for name in p.closure_sweeps() for f in runs[name]]
    ratio = {f: load_config(ctx.path(f, "stage record dem") / "config.toml")["fines.size_ratio"] for f in closure}
    ordered = sorted(closure, key=lambda f: ratio[f])
    return ordered[-1], ordered[0]


def _check_closure_dataset(ds, builder: str) -> None:
    from bedsorting.closure.contract import INPUT_NAMES
    from bedsorting.surrogate.closure_data import TARGET_COLUMNS

    TARGETS = tuple(c.name for c in TARGET_COLUMNS)
    if ds.name != "closure" or ds.input_names != tuple(INPUT_NAMES) or not set(TARGETS) <= set(ds.target_names):
        raise ValueError(f"closure data builder {builder!r} returned data set {ds.name!r} with inputs "
                         f"{ds.input_names} and targets {ds.target_names}; the pipeline needs 'closure' with "
                         f"inputs {tuple(INPUT_NAMES)} and targets {TARGETS}")


def _dem_config_hash(closure) -> str:
    hashes = sorted(r["config_hash"] for r in closure.metadata.get("runs", {}).values())
    return hashlib.sha256(json.dumps(hashes).encode("utf-8")).hexdigest()


def build_datasets(ctx: PipelineContext, inputs: dict) -> StageResult:
    """The closure data set (the preset's builder) and the 12 section data sets."""
    from bedsorting.surrogate.from_runs import section_datasets

    p, dem_runs, folder = ctx.preset, inputs["dem"]["info"]["runs"], ctx.out / "datasets"
    if ctx.dataset is not None:
        return _copy_dataset(ctx, folder)
    where = "stage record dem"
    runs = {name: [ctx.path(f, where) for f in dem_runs[name]] for name in p.closure_sweeps()}
    closure = p.builder.build(runs, p.builder_settings())
    _check_closure_dataset(closure, p.builder.name)
    closure.metadata["run_folders"] = [f for name in p.closure_sweeps() for f in dem_runs[name]]
    csvs = [closure.save(folder)]
    info = {"dem_config_hash": _dem_config_hash(closure), "section_runs": {}}
    if p["sections.enabled"]:
        bridging, percolation = _section_runs(ctx, dem_runs)
        info["section_runs"] = {"bridging": bridging, "percolation": percolation}
        for ds in section_datasets(ctx.path(bridging, where), ctx.path(percolation, where), p["sections.n_z"],
                                   p["sections.n_x"], seed=0):
            csvs.append(ds.save(folder))
    ctx.echo(f"stage datasets: closure data set {closure.n_rows} rows from {len(closure.metadata['run_folders'])} "
             f"runs ({int(closure.is_test.sum())} rows of held-out runs {closure.metadata.get('test_runs')}); "
             f"{len(csvs) - 1} section data sets")
    info["sha256"] = {c.name: sha256_file(c) for c in csvs}
    return StageResult(csvs + [c.with_suffix(".json") for c in csvs], info)


def _copy_dataset(ctx: PipelineContext, folder: Path) -> StageResult:
    """The datasets stage of a pipeline started from a closure data set: that set, checked and
    written as ``datasets/closure.csv`` (no section data sets: they need the DEM run folders)."""
    from bedsorting.surrogate.datasets import TabularDataset

    if ctx.preset["sections.enabled"]:
        raise ValueError(f"preset {ctx.preset.name}: sections.enabled needs the DEM run folders; a pipeline started "
                         f"from a closure data set needs a preset with sections.enabled = false (e.g. "
                         f"closure-saturation)")
    closure = TabularDataset.load(ctx.dataset)
    _check_closure_dataset(closure, f"data set {ctx.dataset}")
    closure.metadata = {**closure.metadata, "source_dataset": {"file": ctx.dataset.name,
                                                               "sha256": sha256_file(ctx.dataset)}}
    csv = closure.save(folder)
    ctx.echo(f"stage datasets: closure data set {closure.n_rows} rows of {len(set(closure.groups))} runs from "
             f"{ctx.dataset} ({int(closure.is_test.sum())} rows of held-out runs {closure.metadata.get('test_runs')})")
    return StageResult([csv, csv.with_suffix(".json")],
                       {"dem_config_hash": _dem_config_hash(closure), "section_runs": {},
                        "sha256": {csv.name: sha256_file(csv)}})


# ----------------------------------------------------------------------------- train
def _train_settings(ctx: PipelineContext) -> dict:
    from importlib.metadata import version

    from bedsorting.surrogate.cui_fit import START
    from bedsorting.surrogate.fits import VALID_RANGES_RULE

    p = ctx.preset
    return {"preset": p.name, "builder": p.builder.name, "builder_version": p.builder.version,
            "closure_training": p.table("closure_training"), "closure_fit": p.table("closure_fit"),
            "section_training": p.table("section_training"), "sections": p.table("sections"),
            "valid_ranges_rule": VALID_RANGES_RULE, "cui_start": START, "torch": version("torch")}


def train_models(ctx: PipelineContext, inputs: dict) -> StageResult:
    """Closure net, fitted CuiClosure, section FNNs; ``models/training.json`` records them."""
    from bedsorting.closure.contract import INPUT_NAMES
    from bedsorting.surrogate import fits
    from bedsorting.surrogate.datasets import TabularDataset

    data, models = inputs["datasets"], ctx.out / "models"
    closure = TabularDataset.load(ctx.out / "datasets" / "closure.csv")
    model, result, info = fits.fit_closure_network(closure, ctx.preset)
    train_rows = ~closure.is_test
    measured = {n: [float(closure.column(n)[train_rows].min()), float(closure.column(n)[train_rows].max())]
                for n in INPUT_NAMES[:5]}
    builder = ctx.preset.builder

    def ranges(info):
        return (builder.valid_ranges or fits.closure_valid_ranges)(measured, info["features"] if
                                                                   builder.valid_ranges is None else info)

    digest_csv = data["info"]["sha256"]["closure.csv"]
    rounds, selection, (model, result, info) = _acceptance_rounds(ctx, closure, (model, result, info), ranges,
                                                                  digest_csv, data["info"]["dem_config_hash"])
    preset = ctx.preset
    if rounds:      # the Cui form is fitted with the exponent the rounds held last
        preset = preset.replace({"closure_fit.acceptance_exponent": rounds[-1]["held"]})
    outputs = [fits.save_closure_net(models / "closure_net.pt", model, info)]
    valid_ranges = ranges(info)
    cui_params, cui_report = (builder.fit_cui or fits.fit_cui)(closure, preset, valid_ranges, digest_csv,
                                                               data["info"]["dem_config_hash"])
    atomic_write_json(models / "cui_parameters.json", cui_params)
    metrics = (builder.held_out or fits.held_out_metrics)(closure, model, cui_params, valid_ranges)
    section_sets = [TabularDataset.load(ctx.path(rel, "stage record datasets")) for rel in sorted(data["outputs"])
                    if rel.startswith("datasets/ds") and rel.endswith(".csv")]
    (models / "sections").mkdir(parents=True, exist_ok=True)
    sections, section_files = fits.fit_section_networks(section_sets, ctx.preset, models / "sections")
    t_settings, fit_settings = fits.closure_settings(preset)
    record = {"closure_net": {"training": result.to_dict(), "info": info, "settings": t_settings.to_dict(),
                              "fit_settings": fit_settings, "acceptance_rounds": rounds,
                              "acceptance_exponent_selection": selection}, "measured_ranges": measured,
              "valid_ranges_rule": builder.valid_ranges_rule or fits.VALID_RANGES_RULE, "cui_fit": cui_report,
              "closure_metrics": metrics,
              "valid_ranges": valid_ranges, "sections": sections}
    atomic_write_json(models / "training.json", record)
    ctx.echo(f"stage train: closure net {result.wall_time_s:.1f} s ({result.iterations} {result.optimizer} "
             f"iterations), Cui fit {cui_report['wall_time_s']:.1f} s, {len(sections)} section models")
    return StageResult(outputs + [models / "cui_parameters.json", models / "training.json"] + section_files)


def _acceptance_rounds(ctx, closure, fit_result, ranges, digest_csv, dem_hash) -> tuple:
    """``closure_fit.acceptance_rounds``: while the free-running replay of the training runs
    (:func:`~bedsorting.analysis.replay.select_acceptance_exponent`) chooses another surface
    acceptance exponent than the fit held, refit with that one held; at most that many refits.
    Returns ``(rounds, selection, (model, result, info))``: one entry per replay, the last replay's
    selection (the export stage's, of the same net) and the fit to keep; ``([], None, fit_result)``
    when the key is 0, or the fit has no exponent, or no training run is a pulse run."""
    import tempfile

    from bedsorting.analysis.replay import select_acceptance_exponent
    from bedsorting.closure import OnnxClosure
    from bedsorting.surrogate import fits
    from bedsorting.surrogate.export import closure_metadata, export_closure_onnx

    model, result, info = fit_result
    limit = ctx.preset.table("closure_fit").get("acceptance_rounds", 0)
    runs = _pulse_runs(closure, "train")
    if not limit or not runs or not math.isfinite(info.get("surface_acceptance_exponent") or math.inf):
        return [], None, fit_result
    training, fit = fits.closure_settings(ctx.preset)
    history = []
    with tempfile.TemporaryDirectory() as tmp:
        while True:
            path = export_closure_onnx(model, Path(tmp) / f"round{len(history)}.onnx",
                                       closure_metadata(ranges(info), digest_csv, dem_hash, {}, None, info))
            sel = select_acceptance_exponent(OnnxClosure(path), runs)
            history.append({"held": sel["fitted"], "selected": sel["selected"],
                            "worst_pulse": next(e["worst_pulse"] for e in sel["scan"] if e["kappa"] == sel["selected"])})
            ctx.echo(f"stage train: acceptance round {len(history)}: fitted with kappa {sel['fitted']:.3g}, the replay "
                     f"of {len(runs)} training runs chooses {sel['selected']:g} (mean worst pulse "
                     f"{history[-1]['worst_pulse']:.3f})")
            if sel["selected"] == sel["fitted"] or len(history) > limit:
                return history, sel, (model, result, info)
            model, result, info = ctx.preset.builder.fit(closure, {**fit, "acceptance_exponent": sel["selected"]},
                                                         training)


# ----------------------------------------------------------------------------- export
def _export_settings(ctx: PipelineContext) -> dict:
    from bedsorting.analysis.replay import ACCEPTANCE_EXPONENTS, ACCEPTANCE_RULE
    from bedsorting.surrogate.export import OPSET

    return {"opset": OPSET, "preset": ctx.preset.name, "description": ctx.preset.description,
            "acceptance_exponents": list(ACCEPTANCE_EXPONENTS), "acceptance_rule": ACCEPTANCE_RULE}


def _pulse_runs(closure, which: str) -> list:
    """The ``which`` ('train' or 'test') runs of a closure data set of settled pulses that have
    stopped, as :class:`~bedsorting.analysis.replay.PulseRun`, rebuilt from its rows (the same
    figures as from their folders: :func:`~bedsorting.analysis.replay.dataset_pulse_runs`); none
    for data sets of other builders."""
    from bedsorting.analysis.replay import dataset_pulse_runs

    if closure.metadata.get("builder") != "bedsorting.surrogate.pulse_data":
        return []
    return sorted((r for r in dataset_pulse_runs(closure, which) if r.stop_reason is not None), key=lambda r: r.name)


def export_closure(ctx: PipelineContext, inputs: dict) -> StageResult:
    """``export/closure.onnx`` (checked against torch and loaded by ``OnnxClosure``) and its model card."""
    from bedsorting.closure import OnnxClosure
    from bedsorting.closure.contract import INPUT_NAMES
    from bedsorting.surrogate.card import write_model_card
    from bedsorting.surrogate.datasets import TabularDataset
    from bedsorting.surrogate.export import closure_metadata, compare_with_torch, export_closure_onnx
    from bedsorting.surrogate.fits import load_closure_net

    data, folder = inputs["datasets"]["info"], ctx.out / "export"
    training = json.loads((ctx.out / "models" / "training.json").read_text(encoding="utf-8"))
    net = load_closure_net(ctx.out / "models" / "closure_net.pt")
    closure = TabularDataset.load(ctx.out / "datasets" / "closure.csv")
    metrics = training["closure_metrics"]
    test_metrics = {"closure_net_held_out_runs": metrics["closure_net"],
                    "cui_fitted_held_out_runs": metrics["cui_fitted"], "held_out_runs": metrics["test_runs"]}
    run = training["closure_net"]["training"]
    # no wall time in the model file (it is in the card): the same training gives the same bytes
    def metadata(info):
        return closure_metadata(training["valid_ranges"], data["sha256"]["closure.csv"], data["dem_config_hash"],
                                test_metrics, {"optimizer": run["optimizer"], "threads": run["threads"],
                                               "pipeline_preset": ctx.preset.name}, info)

    onnx_path = export_closure_onnx(net, folder / "closure.onnx", metadata(training["closure_net"]["info"]))
    # kappa by the free-running replay of the training runs (analysis.replay.select_acceptance_exponent):
    # the pulse fit sets it teacher-forced, on the DEM's state, which lies past the closure's
    # beta_sat wherever a bed holds more than the mean
    # (the train stage's acceptance rounds already replayed this net: their last selection is it)
    selection = training["closure_net"].get("acceptance_exponent_selection")
    pulse_runs = [] if selection else _pulse_runs(closure, "train")
    if pulse_runs and math.isfinite(training["closure_net"]["info"].get("surface_acceptance_exponent") or math.inf):
        from bedsorting.analysis.replay import select_acceptance_exponent

        selection = select_acceptance_exponent(OnnxClosure(onnx_path), pulse_runs)
    if selection:
        ctx.echo(f"stage export: surface acceptance exponent {selection['selected']:g} (fitted "
                 f"{selection['fitted']:.3g}) by the replay of {selection['runs']} training runs: mean worst pulse "
                 + ", ".join(f"{e['kappa']:.3g}: {e['worst_pulse']:.3f}" for e in selection["scan"]))
        info = {**training["closure_net"]["info"], "surface_acceptance_exponent": selection["selected"]}
        training = {**training, "closure_net": {**training["closure_net"], "info": info,
                                                "acceptance_exponent_selection": selection}}
        if selection["selected"] != selection["fitted"]:      # else the file already carries it
            onnx_path = export_closure_onnx(net, folder / "closure.onnx", metadata(info))
    columns = {n: closure.column(n) for n in INPUT_NAMES}
    test_inputs = {n: v[closure.is_test] if closure.is_test.any() else v for n, v in columns.items()}
    check = compare_with_torch(net, onnx_path, test_inputs)
    if not check["ok"]:
        raise ValueError(f"stage export: onnxruntime and torch disagree beyond 1e-5: {check}")
    OnnxClosure(onnx_path).evaluate(**{n: v[:4] for n, v in columns.items()}, out_of_range="clip")
    wall = {name: rec.get("wall_s") for name, rec in inputs.items()}
    wall["dem_runs"] = inputs["dem"]["info"].get("dem_wall_s")
    card = write_model_card(folder, onnx_path=onnx_path, preset=ctx.preset, data=data, training=training,
                            ort_check=check, pipeline_wall=wall, dataset_sidecar=ctx.out / "datasets" / "closure.json")
    ctx.echo(f"stage export: {onnx_path} (onnxruntime vs torch max rel. deviation {check['max_rel']:.2e} "
             f"on {check['rows']} rows)")
    return StageResult([onnx_path] + card, {"ort_check": check, "acceptance_exponent_selection": selection})


# ----------------------------------------------------------------------------- report
def write_report(ctx: PipelineContext, inputs: dict) -> StageResult:
    """``report/``: metrics beside the paper's, figures (:mod:`.report`)."""
    from bedsorting.surrogate import report

    out = ctx.out
    from bedsorting.analysis.replay import bed_spread
    from bedsorting.surrogate.datasets import TabularDataset

    training = json.loads((out / "models" / "training.json").read_text(encoding="utf-8"))
    closure = TabularDataset.load(out / "datasets" / "closure.csv")
    replays, files = _replay_held_out(ctx, _pulse_runs(closure, "test"), out / "report")
    if replays:
        training = {**training, "replay": replays}
    spreads = bed_spread(_pulse_runs(closure, "train"))
    if spreads:   # the floor of the replay figures: the training runs' grains on other beds
        training = {**training, "bed_spread": [{k: v for k, v in s.summary().items() if k != "runs"}
                                               for s in spreads]}
    return StageResult(files + report.write_report(out / "report", training, out / "datasets",
                                                   out / "models" / "sections", out / "export" / "closure.onnx",
                                                   out / "models" / "cui_parameters.json"))


def _replay_held_out(ctx: PipelineContext, held: list, folder: Path) -> tuple[list, list]:
    """The held-out pulse runs ``held`` replayed in the component with the exported closure and
    the fitted Cui form (``bedsorting replay``); their summaries and the figure (none without
    such runs: data sets of other builders)."""
    from bedsorting.analysis.replay import replay, replay_figure
    from bedsorting.closure import CuiClosure, OnnxClosure
    from bedsorting.io.files import atomic_path

    if not held:
        return [], []
    net, cui = OnnxClosure(ctx.out / "export" / "closure.onnx"), CuiClosure(ctx.out / "models" / "cui_parameters.json")
    summaries, net_results = [], []
    for run in held:
        for name, closure in (("closure net (ONNX)", net), ("CuiClosure (fitted)", cui)):
            res = replay(run, closure=closure, out_of_range="clip")
            summaries.append({"name": run.name, **res.summary(), "closure": name})
            if closure is net:
                net_results.append(res)
    folder.mkdir(parents=True, exist_ok=True)
    png = folder / "replay_held_out.png"
    with atomic_path(png) as tmp:
        replay_figure(net_results).savefig(tmp, dpi=110, format="png")
    atomic_write_json(folder / "replay_held_out.json", summaries)
    ctx.echo("stage report: held-out replays " + "; ".join(
        f"{s['name']} {s['closure']}: split {s['final_split_error']:.3f}, beta {s['beta_error']:.3f}, "
        f"pulse {s['worst_pulse_error']:.3f}" for s in summaries))
    return summaries, [png, folder / "replay_held_out.json"]


#: The stages, in order: name, upstream stages (their outputs and info enter the key), settings, work.
PIPELINE = (
    Stage("dem", (), _dem_settings, run_dem),
    Stage("datasets", ("dem",), _datasets_settings, build_datasets),
    Stage("train", ("datasets",), _train_settings, train_models),
    Stage("export", ("dem", "datasets", "train"), _export_settings, export_closure),
    Stage("report", ("dem", "datasets", "train", "export"), lambda ctx: {}, write_report),
)
STAGES = tuple(s.name for s in PIPELINE)


# ----------------------------------------------------------------------------- install
#: What :func:`stage_install` copies: (file of the pipeline folder, stage that recorded it, installed name).
INSTALLED_FILES = (
    ("export/closure.onnx", "export", "default_closure.onnx"),
    ("export/model_card.json", "export", "default_closure_card.json"),
    ("export/model_card.md", "export", "default_closure_card.md"),
    ("datasets/closure.csv", "datasets", "default_closure_dataset.csv"),
    ("datasets/closure.json", "datasets", "default_closure_dataset.json"),
    ("models/cui_parameters.json", "train", "cui_parameters.json"),
)


def package_data_folder() -> Path:
    """The package's closure data folder (``bedsorting/closure/data``): what ``load_closure()`` reads."""
    from bedsorting.closure import default_model_path

    return default_model_path().parent


def stage_install(out, *, target, echo=print) -> list[Path]:
    """Copy the exported model, its card, the closure data set and the fitted Cui parameters into ``target``.

    Every file must be the one its stage recorded (same SHA-256), so only a finished, intact
    pipeline is installed.  ``target=package_data_folder()`` makes ``load_closure()`` return
    the new model.
    """
    store = StageStore(out, echo=lambda msg: None)
    target = Path(target)
    for relative, stage, _ in INSTALLED_FILES:
        rec, reason = store.read(stage)
        path = store.resolve(relative, "install")
        if rec is None or relative not in rec["outputs"]:
            raise ValueError(f"install: {path} is not recorded by a finished {stage} stage ({reason or 'not listed'}); "
                             f"run the whole pipeline first")
        if not path.is_file() or sha256_file(path) != rec["outputs"][relative]:
            raise ValueError(f"install: {path} is missing or differs from what the {stage} stage recorded; "
                             f"rerun the pipeline")
    from bedsorting.io.files import atomic_write_bytes

    installed = []
    for relative, _, name in INSTALLED_FILES:
        atomic_write_bytes(target / name, store.resolve(relative, "install").read_bytes())
        installed.append(target / name)
        echo(f"installed {target / name}")
    return installed


# ----------------------------------------------------------------------------- entry point
def run_pipeline(preset: str | os.PathLike | PipelinePreset = "quick", out=None, scheduler: str | None = None,
                 workers: int | None = None, install=None, until: str = "report", echo=print,
                 dataset: str | os.PathLike | None = None) -> dict:
    """Run the pipeline (module docstring); return the stage records by name.

    Parameters
    ----------
    preset : str, path or PipelinePreset
        A shipped preset name (:func:`~.preset.list_presets`), a preset TOML file, or a preset.
    out : path-like, optional
        Output folder (default ``pipeline-<preset>``); an existing one is resumed.
    scheduler : str, optional
        Dask scheduler address for the DEM sweeps (default: a local cluster).
    workers : int, optional
        Local cluster worker processes.
    install : path-like, optional
        After the report, copy the result into this folder (:func:`stage_install`;
        :func:`package_data_folder` for the package's default closure).  ``None``: no install.
    until : str
        Last stage to run (one of :data:`STAGES`).
    dataset : path-like, optional
        Start from this closure data set (a CSV written by a pipeline, its JSON sidecar beside it;
        e.g. the shipped ``default_closure_dataset.csv``) instead of the preset's DEM sweeps: the
        training, export (with the replay's choice of the acceptance exponent) and report of the
        preset on those rows, in a minute.  The preset's sweeps are not run; section data sets need
        ``sections.enabled = false``.
    """
    import time

    preset = load_preset(preset)
    if until not in STAGES:
        raise ValueError(f"until must be one of {', '.join(STAGES)}, got {until!r}")
    if isinstance(install, bool):
        raise ValueError("install: give the target folder (package_data_folder() for the package's default "
                         f"closure), not {install!r}")
    if install is not None and until != STAGES[-1]:
        raise ValueError(f"install needs the whole pipeline (until={STAGES[-1]!r}), got until={until!r}")
    out = Path(out) if out is not None else Path(f"pipeline-{preset.name}")
    if dataset is not None:
        dataset = Path(dataset).resolve()
        if not dataset.is_file() or not dataset.with_suffix(".json").is_file():
            raise ValueError(f"dataset: {dataset} is not a closure data set (a CSV with its JSON sidecar "
                             f"{dataset.with_suffix('.json').name} beside it)")
    store = StageStore(out, echo)
    atomic_write_json(store.folder / "preset.json", preset.to_dict())
    t0 = time.perf_counter()
    records = run_stages(PIPELINE, PipelineContext(preset, store, scheduler, workers, dataset), store, until)
    if "report" in records:
        echo((store.folder / "report" / "metrics.md").read_text(encoding="utf-8"))
    if install is not None:
        records["install"] = stage_install(store.folder, target=install, echo=echo)
    echo(f"pipeline {preset.name}: done in {time.perf_counter() - t0:.1f} s; results in {out}")
    return records
