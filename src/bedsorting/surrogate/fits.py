"""The fits of the pipeline's train stage, one function each, and the files they leave.

* :func:`fit_closure_network` -- the structured closure net on the training runs of the
  closure data set, by the preset's builder's fit (:mod:`.builders`; the interval loss of
  :mod:`.closure_training` by default); :func:`save_closure_net` / :func:`load_closure_net`.
* :func:`fit_cui` -- ``CuiClosure``'s parameters by least squares (:mod:`.cui_fit`).
* :func:`held_out_metrics` -- both closures on the held-out runs.
* :func:`fit_section_networks` -- one FNN per section data set (:mod:`.section_training`);
  :func:`load_section_model`.
* :func:`closure_valid_ranges` -- the exported closure's valid ranges (:data:`VALID_RANGES_RULE`).

Weights files are written and read by :func:`~.training.save_weights` /
:func:`~.training.load_weights` (plain tensors and metadata, ``weights_only=True``).
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

__all__ = ["STRUCTURAL_RANGES", "VALID_RANGES_RULE", "closure_valid_ranges", "closure_settings", "section_settings",
           "fit_closure_network", "save_closure_net", "load_closure_net", "fit_cui", "held_out_metrics",
           "fit_section_networks", "load_section_model"]

#: Porosity ranges for inputs the coefficient network does not see (DEFAULT_FEATURES): their
#: effect is Eqs. 3-4 exactly, as in CuiClosure's form, so the closure is declared valid over
#: the range of natural gravel and sand packings (the provisional CuiClosure's), or wider
#: where the DEM data reach further.
STRUCTURAL_RANGES = {"gravel_porosity": (0.25, 0.55), "fine_porosity": (0.2, 0.6)}
VALID_RANGES_RULE = ("inputs the coefficient network sees (size ratio, GSD sigmas): min/max over the training "
                     "runs; porosities it does not see (they enter through Eqs. 3-4 only): the union of the "
                     "measured range and [0.25, 0.55] (p_g), [0.2, 0.6] (p_f); fine fractions [0, 0.99] "
                     "(Eqs. 1-2 structural, +inf at saturation)")


def closure_valid_ranges(measured: dict, features) -> dict:
    """Valid ranges of an exported closure from the measured training ranges (:data:`VALID_RANGES_RULE`)."""
    out = {}
    for name, (lo, hi) in measured.items():
        if name in STRUCTURAL_RANGES and name not in tuple(features):
            s_lo, s_hi = STRUCTURAL_RANGES[name]
            lo, hi = min(lo, s_lo), max(hi, s_hi)
        out[name] = [float(lo), float(hi)]
    out.update(beta_surface=[0.0, 0.99], beta_subsurface=[0.0, 0.99])
    return out


def closure_settings(preset) -> tuple:
    """``(TrainingSettings, fit settings)`` of a preset: ``[closure_training]`` and the builder's ``[closure_fit]``."""
    from bedsorting.surrogate.training import TrainingSettings

    return TrainingSettings(**preset.table("closure_training")), preset.table("closure_fit")


def section_settings(preset):
    """The ``TrainingSettings`` of a preset's ``[section_training]``."""
    from bedsorting.surrogate.training import TrainingSettings

    return TrainingSettings(**preset.table("section_training"))


@contextlib.contextmanager
def _float64_default():
    """torch's default dtype float64 inside (the networks are built and trained in float64)."""
    import torch

    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        yield
    finally:
        torch.set_default_dtype(old)


# ----------------------------------------------------------------------------- closure net
def fit_closure_network(closure, preset):
    """Train the closure net with the preset's builder's fit: ``(model, TrainingResult, info)``."""
    training, fit = closure_settings(preset)
    return preset.builder.fit(closure, fit, training)


def save_closure_net(path, model, info: dict) -> Path:
    """The closure net's weights, widths and normalisation (``info``) as a weights file."""
    from bedsorting.surrogate.training import save_weights

    save_weights(path, model.state_dict(), {"hidden": list(model.hidden), "info": info})
    return Path(path)


def load_closure_net(path):
    """The :class:`~.networks.ClosureNet` saved by :func:`save_closure_net` (float64, eval mode)."""
    from bedsorting.surrogate.networks import ClosureNet
    from bedsorting.surrogate.pulse_training import set_entry_edges
    from bedsorting.surrogate.training import load_weights

    state, meta = load_weights(path)
    try:
        info = meta["info"]
        with _float64_default():
            net = ClosureNet(tuple(meta["hidden"]), info["feature_mean"], info["feature_std"], info["zeta_scale"],
                             features=tuple(info["features"]))
        net.load_state_dict(state)
        set_entry_edges(net, info)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{path}: not the weights of a closure net ({type(exc).__name__}: {exc})") from None
    return net.eval()


# ----------------------------------------------------------------------------- Cui fit and metrics
def fit_cui(closure, preset, valid_ranges: dict, data_sha256: str, dem_config_hash: str) -> tuple[dict, dict]:
    """``CuiClosure`` parameters fitted to the training runs, and the fit's report (``wall_time_s`` added)."""
    import time

    from bedsorting.surrogate.cui_fit import fit_cui_parameters

    fit = preset.table("closure_fit")  # the net's loss settings where the builder's fit has them
    train_rows = ~closure.is_test
    t0 = time.perf_counter()
    params, report = fit_cui_parameters(
        closure, x_cap=fit.get("x_cap", 0.95), beta_sat_scale=fit.get("beta_sat_scale", 0.02),
        valid_ranges=valid_ranges,
        provenance=(f"least-squares fit (bedsorting.surrogate.cui_fit) to the closure data set of "
                    f"pipeline preset {preset.name!r}: {len(set(closure.groups[train_rows]))} DEM runs "
                    f"(training split; held out: {', '.join(closure.metadata.get('test_runs', []))}); "
                    f"data set sha256 {data_sha256}"))
    report = {**report, "wall_time_s": time.perf_counter() - t0}
    params["fit"]["training_data_sha256"] = data_sha256
    params["fit"]["dem_config_hash"] = dem_config_hash
    return params, report


def held_out_metrics(closure, model, cui_params: dict, valid_ranges: dict) -> dict:
    """Closure net and fitted ``CuiClosure`` on the held-out runs' rows.

    Held-out runs may lie outside the training ranges: both models are evaluated as the
    shipped closure with ``out_of_range="clip"`` would be, and those rows are counted.
    """
    from bedsorting.closure import CuiClosure
    from bedsorting.closure.contract import INPUT_NAMES
    from bedsorting.surrogate.closure_training import closure_metrics, predict_closure

    test = closure.is_test
    raw = {n: closure.column(n) for n in INPUT_NAMES}
    inputs = {n: np.clip(v, *valid_ranges[n]) for n, v in raw.items()}
    clipped_rows = int(np.count_nonzero(np.any([(inputs[n] != raw[n])[test] for n in INPUT_NAMES], axis=0)))
    eps = closure.metadata["settings"]["eps"]
    cui = CuiClosure(cui_params).evaluate(**inputs, out_of_range="clip")
    return {"closure_net": closure_metrics(closure, predict_closure(model, inputs), test, eps),
            "cui_fitted": closure_metrics(closure, cui, test, eps),
            "test_runs": closure.metadata.get("test_runs", []),
            "test_rows_clipped_to_valid_ranges": clipped_rows}


# ----------------------------------------------------------------------------- section FNNs
def fit_section_networks(datasets, preset, folder) -> tuple[dict, list[Path]]:
    """One FNN per section data set, saved as ``folder/NAME.pt``: ``(records by name, files)``."""
    from bedsorting.surrogate.section_training import fit_section_model
    from bedsorting.surrogate.training import save_weights

    settings, hidden = section_settings(preset), tuple(preset["sections.hidden"])
    folder = Path(folder)
    records, files = {}, []
    for ds in datasets:
        fit = fit_section_model(ds, settings, hidden=hidden)
        path = folder / f"{ds.name}.pt"
        save_weights(path, fit.model.state_dict(), {"hidden": list(hidden), "n_inputs": int(ds.inputs.shape[1]),
                                                    "n_outputs": int(ds.targets.shape[1])})
        files.append(path)
        records[ds.name] = {"number": ds.metadata["number"], "test": fit.test_metrics, "paper_r2": fit.paper_r2,
                            "training": {k: v for k, v in fit.result.to_dict().items() if k != "history"}}
    return records, files


def load_section_model(path):
    """The :class:`~.networks.RegressionMLP` saved by :func:`fit_section_networks` (float64)."""
    from bedsorting.surrogate.networks import RegressionMLP
    from bedsorting.surrogate.training import load_weights

    state, meta = load_weights(path)
    try:
        with _float64_default():
            model = RegressionMLP(int(meta["n_inputs"]), int(meta["n_outputs"]), tuple(meta["hidden"]))
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{path}: not the weights of a section FNN ({type(exc).__name__}: {exc})") from None
    return model.eval()
