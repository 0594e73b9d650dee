"""The model card of an exported closure: JSON (machine-readable) and a short Markdown page.

Contents: provenance (pipeline preset, DEM runs with their config hashes, data-set SHA-256s,
package/torch/onnx/onnxruntime versions, training thread count), metrics (closure net and
fitted CuiClosure on held-out DEM runs; the section data sets beside the paper's Tables 3-4),
valid ranges, wall times (DEM runs as their manifests recorded them, pipeline stages, the
closure net's training), the ONNX file's SHA-256 and opset, and how infinity is handled.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

from bedsorting import __version__
from bedsorting.closure.contract import CONSTANT_KEYS
from bedsorting.io.files import atomic_write_json, atomic_write_text, sha256_file
from bedsorting.surrogate.report import metrics_text

__all__ = ["write_model_card"]

INF_NOTE = ("zeta_surface / zeta_subsurface are +inf (IEEE float32) wherever beta >= beta_sat (the layer is "
            "saturated); exp(-zeta L) is then 0 and the two-layer model passes the layer's supply on or "
            "returns it as excess.")


def _versions() -> dict:
    import numpy
    import onnx
    import onnxruntime
    import torch

    return {"bedsorting": __version__, "python": platform.python_version(), "numpy": numpy.__version__,
            "torch": torch.__version__, "onnx": onnx.__version__, "onnxruntime": onnxruntime.__version__}


WHY_OPTIMIZER = {
    "lbfgs": "full batch on a tiny data set: quasi-Newton converges in seconds, no learning rate to tune, "
             "bit-identical for a given seed and thread count",
    "adam": "full batch: the pulse loss has the kinks of the two-layer split's min/max (capacities), which "
            "L-BFGS's line search handles badly; bit-identical for a given seed and thread count",
}


def write_model_card(folder, onnx_path, preset, data: dict, training: dict, ort_check: dict,
                     pipeline_wall: dict, dataset_sidecar) -> list[Path]:
    """Write ``model_card.json`` and ``model_card.md`` into ``folder``; return both paths.

    ``preset`` is the :class:`~.preset.PipelinePreset`, ``data`` the datasets stage's info,
    ``training`` the train stage's ``training.json``, ``dataset_sidecar`` the closure data
    set's ``closure.json``.
    """
    from bedsorting.surrogate.export import OPSET

    folder = Path(folder)
    closure_side = json.loads(Path(dataset_sidecar).read_text(encoding="utf-8"))
    runs = closure_side["metadata"].get("runs", {})
    net = training["closure_net"]
    card = {
        "model": "bedsorting structured closure network (docs/design.md section 2)",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "onnx": {"file": Path(onnx_path).name, "sha256": sha256_file(onnx_path), "opset": OPSET,
                 "inputs": "seven float32 [batch] tensors named as bedsorting.closure.INPUT_NAMES",
                 "outputs": "four float32 [batch] tensors named as bedsorting.closure.OUTPUT_NAMES",
                 "infinity": INF_NOTE, "onnxruntime_vs_torch": ort_check},
        "provenance": {
            "pipeline_preset": preset.name, "preset_description": preset.description,
            "training_data_sha256": data["sha256"]["closure.csv"],
            "dataset_file": "closure.csv (shipped as bedsorting/closure/data/default_closure_dataset.csv)",
            "dataset_sha256": data["sha256"], "dem_config_hash": data["dem_config_hash"],
            "dem_config_hash_rule": "sha256 of the JSON list of the sorted config hashes of the runs",
            "dem_runs": runs, "held_out_runs": training["closure_metrics"]["test_runs"],
            "section_runs": data.get("section_runs", {}), "versions": _versions(),
            "closure_data_settings": closure_side["metadata"].get("settings", {}),
            "closure_data_reports": closure_side["metadata"].get("reports", []),
        },
        "training": {"optimizer": net["training"]["optimizer"], "threads": net["training"]["threads"],
                     "steps": net["training"]["steps"], "iterations": net["training"]["iterations"],
                     "best_step": net["training"]["best_step"], "wall_time_s": net["training"]["wall_time_s"],
                     "settings": net["settings"], "fit_settings": net["fit_settings"],
                     "rows": {k: net["info"][k] for k in ("training_rows", "validation_rows")},
                     "validation_runs": net["info"]["validation_runs"],
                     "why_optimizer": WHY_OPTIMIZER.get(net["training"]["optimizer"], ""),
                     **{k: net["info"].get(k) for k in CONSTANT_KEYS},
                     "acceptance_exponent_selection": net.get("acceptance_exponent_selection"),
                     "acceptance_rounds": net.get("acceptance_rounds") or [],
                     "feature_bounds": net["info"].get("feature_bounds")},
        "valid_ranges": training["valid_ranges"],
        "valid_ranges_rule": training.get("valid_ranges_rule", ""),
        "measured_ranges": training.get("measured_ranges", {}),
        "metrics": {"closure_held_out_runs": training["closure_metrics"],
                    "sections": {k: {"test": v["test"], "paper_r2": v["paper_r2"]}
                                 for k, v in training["sections"].items()}},
        "wall_time_s": {"dem_runs": pipeline_wall.get("dem_runs"),
                        "pipeline_stages": {k: v for k, v in pipeline_wall.items() if k != "dem_runs"},
                        "closure_net_training": net["training"]["wall_time_s"],
                        "cui_fit": training["cui_fit"].get("wall_time_s")},
    }
    json_path = folder / "model_card.json"
    atomic_write_json(json_path, card)
    dem = pipeline_wall.get("dem_runs") or {}
    md = [f"# Model card: bedsorting default closure ({preset.name})", "",
          f"*Structured closure network* (docs/design.md section 2): an MLP (hidden {tuple(net['fit_settings']['hidden'])}) "
          f"on {', '.join(net['fit_settings']['features'])} gives per layer "
          f"`f_n` (sigmoid), `zeta_0 D` and `phi` (softplus); Eqs. 1-4 inside the ONNX graph turn them into "
          f"`zeta*` and `beta_sat`. ONNX opset {OPSET}, float32, dynamic batch, sha256 `{card['onnx']['sha256']}`.",
          "", "## Provenance", "",
          f"- pipeline preset `{preset.name}`: {preset.description}",
          f"- {len(runs)} DEM runs of this package's engine (config hashes in the JSON card); held out: "
          f"{', '.join(card['provenance']['held_out_runs']) or 'none'}",
          f"- closure data set sha256 `{data['sha256']['closure.csv']}` (shipped as "
          f"`default_closure_dataset.csv`), DEM config hash `{data['dem_config_hash']}`",
          f"- trained with torch {card['provenance']['versions']['torch']}, {net['training']['optimizer']}, "
          f"{net['training']['threads']} thread(s), {net['training']['wall_time_s']:.1f} s",
          f"- wall time: DEM runs {dem.get('feed_wall_s', float('nan')):.0f} s of feeding as recorded by their "
          f"manifests ({dem.get('runs', 0)} runs, summed over the parallel workers); stages of the last pipeline "
          f"invocation (0 s: up to date, skipped) "
          + ", ".join(f"{k} {v:.0f} s" for k, v in card["wall_time_s"]["pipeline_stages"].items() if v is not None),
          "", "## Valid ranges", "", "| input | lo | hi |", "|---|---|---|"]
    md += [f"| {k} | {v[0]:.4g} | {v[1]:.4g} |" for k, v in training["valid_ranges"].items()]
    md += ["", f"Rule: {training.get('valid_ranges_rule', '')}. Measured in the training runs: "
           + ", ".join(f"{k} [{v[0]:.4g}, {v[1]:.4g}]" for k, v in training.get("measured_ranges", {}).items()) + ".",
           "", "Outside these ranges `OnnxClosure` raises unless `out_of_range=\"clip\"`.", ""]
    sel = net.get("acceptance_exponent_selection")
    if sel:
        md += ["## Surface acceptance exponent", "",
               f"`kappa` = {sel['selected']:g} (the pulse fit's {sel['fitted']:.3g}): {sel['rule']}; "
               f"{sel['runs']} training runs.", "", "| kappa | mean worst pulse | mean pulse | final split | beta |",
               "|---|---|---|---|---|"]
        md += [f"| {e['kappa']:.3g} | {e['worst_pulse']:.3f} | {e['mean_pulse']:.3f} | {e['final_split']:.3f} | "
               f"{e['beta']:.3f} |" for e in sel["scan"]]
        md += [""]
        rounds = net.get("acceptance_rounds") or []
        if rounds:
            md += ["Fitted in rounds (`closure_fit.acceptance_rounds`): "
                   + "; ".join(f"held {r['held']:.3g}, the replay chose {r['selected']:g}" for r in rounds)
                   + (" (a fixed point)." if rounds[-1]["held"] == rounds[-1]["selected"] else
                      " (the rounds ran out before a fixed point)."), ""]
    md += ["## Infinity", "", INF_NOTE, "", metrics_text(training)]
    md_path = folder / "model_card.md"
    atomic_write_text(md_path, "\n".join(md) + "\n")
    return [json_path, md_path]
