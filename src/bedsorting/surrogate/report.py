"""The validation report of a pipeline run: the metrics table beside the paper's, and the figures.

* :func:`metrics_text` -- Markdown: the section data sets' test metrics beside the paper's
  Tables 3-4, and the closure net against the fitted ``CuiClosure`` on held-out DEM runs
  (also the last part of the model card, :mod:`.card`).
* :func:`write_report` -- ``metrics.md``, ``metrics.json`` and the figures (:mod:`.figures`:
  paper Figs. 10-11 and the closure against d/D) into one folder.
"""
from __future__ import annotations

from pathlib import Path

from bedsorting.io.files import atomic_write_json, atomic_write_text

__all__ = ["metrics_text", "write_report"]


def metrics_text(training: dict) -> str:
    """The validation report (``training``: the train stage's ``training.json``)."""
    from bedsorting.surrogate.metrics import format_table

    rows = []
    for name, s in sorted(training["sections"].items(), key=lambda kv: kv[1]["number"]):
        p = s["paper_r2"]
        rows.append({"dataset": name, "n": s["test"]["n"], "r2": s["test"]["r2"], "rmse": s["test"]["rmse"],
                     "mae": s["test"]["mae"], "paper_r2": tuple(p) if isinstance(p, list) else p})
    lines = ["# Surrogate validation", ""]
    if rows:
        lines += ["## Section data sets (test split, fine fraction); paper: Tables 3-4", "", "```",
                  format_table(rows), "```", ""]
    lines += ["## Closure on held-out DEM runs: " + ", ".join(training["closure_metrics"]["test_runs"]), "",
              "log10 zeta* capped at the largest measurable value; beta_sat of saturated layers.", "", "```"]
    crow = []
    for model in ("closure_net", "cui_fitted"):
        for target, m in training["closure_metrics"][model].items():
            crow.append({"model": model, "target": target, "n": m["n"], "r2": m["r2"], "rmse": m["rmse"],
                         "mae": m["mae"]})
    lines += [format_table(crow, ("model", "target", "n", "r2", "rmse", "mae")), "```", ""]
    replay = training.get("replay")
    if replay:
        lines += ["## Replay of the held-out runs in the component (free-running, docs/closure-data.md)", "",
                  "| run | closure | final split error | beta error | worst pulse |", "|---|---|---|---|---|"]
        lines += [f"| {r['name']} | {r['closure']} | {r['final_split_error']:.3f} | {r['beta_error']:.3f} | "
                  f"{r['worst_pulse_error']:.3f} |" for r in replay]
        lines.append("")
    spread = training.get("bed_spread")
    if spread:
        lines += ["## The floor of these figures: DEM against DEM, the same grains on other beds", "",
                  "Training runs of one d/D on different beds, one taken as the model of the other (pulses paired "
                  "by index; analysis.replay.bed_spread): min / median / max over the pairs.", "",
                  "| d/D | sigma_g | sigma_f | pairs | worst pulse | final split | beta |", "|---|---|---|---|---|---|---|"]
        fmt = lambda e: f"{e['min']:.3f} / {e['median']:.3f} / {e['max']:.3f}"  # noqa: E731
        lines += [f"| {e['size_ratio']:g} | {e['gravel_gsd_sigma']:g} | {e['fine_gsd_sigma']:g} | {e['pairs']} | "
                  f"{fmt(e['worst_pulse'])} | {fmt(e['final_split'])} | {fmt(e['beta'])} |" for e in spread]
        lines.append("")
    return "\n".join(lines)


def _section_figures(folder: Path, training: dict, datasets_folder: Path, sections_folder: Path) -> list[Path]:
    from bedsorting.surrogate import figures
    from bedsorting.surrogate.datasets import TabularDataset
    from bedsorting.surrogate.fits import load_section_model
    from bedsorting.surrogate.section_training import predict_section

    z_sets, x_sets, preds = [], [], {}
    for name in sorted(training["sections"]):
        ds = TabularDataset.load(datasets_folder / f"{name}.csv")
        preds[name] = predict_section(load_section_model(sections_folder / f"{name}.pt"), ds.inputs)[:, 0]
        (z_sets if ds.metadata["direction"] == "z" else x_sets).append(ds)
    out = []
    if z_sets:
        out.append(figures.plot_depth_profiles(z_sets, preds, folder / "fig10_depth_profiles.png"))
    if x_sets:
        out.append(figures.plot_flume_profiles(x_sets, preds, folder / "fig11_flume_profiles.png"))
    return out


def write_report(folder, training: dict, datasets_folder, sections_folder, onnx_path, cui_path) -> list[Path]:
    """Write the report into ``folder``; return the files written.

    Parameters
    ----------
    folder : path-like
        Report folder (created).
    training : dict
        The train stage's ``training.json``.
    datasets_folder, sections_folder : path-like
        Where the data sets (``NAME.csv``) and the section FNNs (``NAME.pt``) are.
    onnx_path, cui_path : path-like
        The exported closure and the fitted ``CuiClosure`` parameters.
    """
    from bedsorting.closure import CuiClosure, OnnxClosure
    from bedsorting.surrogate import figures
    from bedsorting.surrogate.datasets import TabularDataset

    folder, datasets_folder = Path(folder), Path(datasets_folder)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / "metrics.md", metrics_text(training))
    atomic_write_json(folder / "metrics.json", {"closure": training["closure_metrics"],
                                                "sections": training["sections"]})
    outputs = [folder / "metrics.md", folder / "metrics.json"]
    outputs += _section_figures(folder, training, datasets_folder, Path(sections_folder))
    closure = TabularDataset.load(datasets_folder / "closure.csv")
    closures = {"closure net (ONNX)": OnnxClosure(onnx_path), "CuiClosure (fitted)": CuiClosure(cui_path)}
    outputs.append(figures.plot_closure(closure, closures, folder / "closure_vs_size_ratio.png"))
    return outputs
