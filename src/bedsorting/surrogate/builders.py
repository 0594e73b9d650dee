"""Closure data-set builders: how DEM run folders become the closure data set, and its fit.

A preset picks one with ``closure_data.builder``; the rest of its ``[closure_data]`` table
are that builder's settings (:attr:`ClosureDataBuilder.keys`), and its ``[closure_fit]`` table
the settings of the builder's fit (:attr:`ClosureDataBuilder.fit_keys`), both validated on load.

Adding a builder (for instance one that reads settled pulses run to saturation)::

    from bedsorting.surrogate.builders import ClosureDataBuilder, register_builder
    from bedsorting.surrogate.schema import Key

    def build_from_pulses(runs, settings):          # runs: sweep name -> run folders
        ...                                         # -> TabularDataset named "closure"
        return dataset

    def fit_on_pulses(dataset, fit, training):      # fit: [closure_fit] values; TrainingSettings
        ...
        return model, result, info                  # ClosureNet, TrainingResult, its normalisation

    register_builder(ClosureDataBuilder(
        name="dem-pulses", version="1", doc="one row per settled pulse ...",
        keys=(Key("closure_data.min_passed_fines", int, 20, "", "...", lo=0),),
        build=build_from_pulses,
        fit_keys=(Key("closure_fit.hidden", list, (16, 16), "", "...", item=int, lo=1), ...),
        fit=fit_on_pulses))

and a preset TOML (``presets/NAME.toml``) with ``[closure_data] builder = "dem-pulses"`` and
sweeps of the matching run preset.  Built-in builders are registered below, at import, so
that ``load_preset`` knows their keys; a new one should be registered in this module (or in
a module this one imports) for the same reason.

What the later stages use of the data set a builder returns: the input columns
:data:`~bedsorting.closure.contract.INPUT_NAMES` (the valid ranges of the export), target
columns ``zeta_surface``, ``zeta_subsurface``, ``beta_sat_surface``, ``beta_sat_subsurface``
(the fitted ``CuiClosure`` and the held-out metrics), ``groups`` the run ids, ``is_test``
the held-out runs, ``metadata["test_runs"]``, ``metadata["settings"]["eps"]`` and
``metadata["runs"]`` (per run: ``config_hash``, ``surface_layers``, ``subsurface_layers``), as
:mod:`.closure_data` writes them.  Bump ``version`` whenever the same runs and settings would
give other rows or another fit: it is part of the datasets and train stages' keys.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from bedsorting.surrogate.schema import Key

__all__ = ["ClosureDataBuilder", "BUILDERS", "register_builder", "get_builder", "DEM_INTERVALS", "INTERVAL_KEYS",
           "INTERVAL_FIT_KEYS", "fit_on_intervals"]


def _k(table, name, typ, default, doc, **kw) -> Key:
    return Key(f"{table}.{name}", typ, default, "", doc, **kw)


#: Features a closure net may see (:data:`bedsorting.surrogate.networks.MATERIAL_INPUTS` and
#: ``DERIVED_FEATURES``; the tests check they agree).
FEATURE_NAMES = ("size_ratio", "gravel_porosity", "fine_porosity", "gravel_gsd_sigma", "fine_gsd_sigma",
                 "throat_ratio")

#: The ``[closure_fit]`` keys of the interval fit (:class:`~.closure_training.ClosureFitSettings`).
INTERVAL_FIT_KEYS = (
    _k("closure_fit", "hidden", list, (32, 32), "Hidden layer widths of the closure net's coefficient MLP (tanh).",
       item=int, lo=1, min_items=1),
    _k("closure_fit", "features", list, ("size_ratio", "gravel_gsd_sigma", "fine_gsd_sigma"),
       "Features the coefficient MLP sees (the porosities enter through Eqs. 3-4 anyway).", item=str,
       choices=FEATURE_NAMES, min_items=1),
    _k("closure_fit", "x_cap", float, 0.95, "x = beta / beta_sat is capped here in the zeta loss (a row beyond "
       "the predicted saturation costs a large finite amount).", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    _k("closure_fit", "beta_sat_scale", float, 0.02, "Scale of the beta_sat residuals (about the scatter of "
       "measured end states between packings).", lo=0.0, lo_open=True),
    _k("closure_fit", "beta_sat_weight", float, 1.0, "Weight of the beta_sat terms in the loss.", lo=0.0),
    _k("closure_fit", "validation_fraction", float, 0.2, "Part of the training runs used for early stopping.",
       lo=0.0, hi=1.0, lo_open=True, hi_open=True),
)


def fit_on_intervals(dataset, fit: Mapping[str, Any], training):
    """The interval fit (:func:`~.closure_training.fit_closure_net`): ``(ClosureNet, TrainingResult, info)``."""
    from bedsorting.surrogate.closure_training import ClosureFitSettings, fit_closure_net

    settings = ClosureFitSettings(**{**fit, "hidden": tuple(fit["hidden"]), "features": tuple(fit["features"])})
    return fit_closure_net(dataset, training, settings)


@dataclass(frozen=True)
class ClosureDataBuilder:
    """A closure data-set builder and the fit that goes with its data.

    Attributes
    ----------
    name : str
        The value of ``closure_data.builder`` that selects it.
    version : str
        Part of the datasets and train stages' keys (module docstring).
    doc : str
        One line for the schema table.
    keys : tuple of Key
        Its settings, named ``closure_data.<name>``; passed to ``build`` as ``{name: value}``.
    build : callable(runs, settings) -> TabularDataset
        ``runs`` maps each sweep of ``closure_data.sweeps`` (in that order) to its run folders.
    fit_keys : tuple of Key
        The ``[closure_fit]`` keys of ``fit`` (``closure_fit.<name>``; ``hidden`` and
        ``features`` are expected by the model card).
    fit : callable(dataset, fit_settings, training_settings) -> (ClosureNet, TrainingResult, info)
        Trains the closure net; ``info`` holds ``features``, ``feature_mean``, ``feature_std``
        and ``zeta_scale`` (what :func:`~.fits.load_closure_net` rebuilds the net from), and
        may hold ``surface_acceptance_exponent`` (exported as the closure's metadata).
    valid_ranges : callable(measured, info) -> dict, optional
        The exported closure's valid ranges from the training data's (default
        :func:`~.fits.closure_valid_ranges`).
    fit_cui : callable(dataset, preset, valid_ranges, data_sha256, dem_config_hash) -> (params, report), optional
        The ``CuiClosure`` fit (default :func:`~.fits.fit_cui`).
    held_out : callable(dataset, model, cui_params, valid_ranges) -> dict, optional
        Both closures' metrics on the held-out runs (default :func:`~.fits.held_out_metrics`).
    """

    name: str
    version: str
    doc: str
    keys: tuple
    build: Callable[[Mapping[str, Sequence[Path]], Mapping[str, Any]], Any]
    fit_keys: tuple = INTERVAL_FIT_KEYS
    fit: Callable = fit_on_intervals
    valid_ranges: Callable | None = None
    valid_ranges_rule: str = ""
    fit_cui: Callable | None = None
    held_out: Callable | None = None


BUILDERS: dict[str, ClosureDataBuilder] = {}


def register_builder(builder: ClosureDataBuilder) -> ClosureDataBuilder:
    """Make ``builder`` selectable by ``closure_data.builder``; a name can be registered once."""
    if builder.name in BUILDERS:
        raise ValueError(f"closure data builder {builder.name!r} is already registered")
    bad = [k.name for k in builder.keys if not k.name.startswith("closure_data.")]
    bad += [k.name for k in builder.fit_keys if not k.name.startswith("closure_fit.")]
    if bad:
        raise ValueError(f"closure data builder {builder.name!r}: keys {bad} must be named closure_data.<name> "
                         f"(keys) or closure_fit.<name> (fit_keys)")
    BUILDERS[builder.name] = builder
    return builder


def get_builder(name: str) -> ClosureDataBuilder:
    if name not in BUILDERS:
        raise ValueError(f"unknown closure data builder {name!r}; valid: {', '.join(BUILDERS)}")
    return BUILDERS[name]


# ----------------------------------------------------------------------------- dem-intervals
#: The settings of :class:`~.closure_data.ClosureDataSettings` (steps of :mod:`.closure_data`).
INTERVAL_KEYS = (
    _k("closure_data", "min_fines", int, 40, "Consecutive snapshot intervals are merged until at least this many fines were "
       "fed in the span (step 1: binomial noise of the exchange rates).", lo=1),
    _k("closure_data", "eps", float, 1e-3, "Exchange rates are clipped below 1 - eps; the largest measurable zeta* is "
       "-ln(eps) / n (step 2).", lo=0.0, hi=0.5, lo_open=True, hi_open=True),
    _k("closure_data", "tail_fraction", float, 0.25, "Saturation is judged over the tail of the run that carried this fraction "
       "of the fed volume (step 5).", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    _k("closure_data", "saturation_rate", float, 0.05, "A layer whose exchange rate over the tail stays below this takes no "
       "more fines (step 5b).", lo=0.0),
    _k("closure_data", "plateau_tolerance", float, 0.05, "The fine fraction has stopped growing when its growth over the tail "
       "is below plateau_tolerance * beta_end + 1e-3 (step 5c).", lo=0.0),
    _k("closure_data", "reach_ratio", float, 0.5, "The subsurface counts as reached when it holds at least this times the "
       "surface's fine volume per unit thickness (step 5).", lo=0.0),
    _k("closure_data", "rejected_fraction", float, 0.5, "A saturated layer kept at least this fraction of the tail's fines "
       "above it (step 5d).", lo=0.0, hi=1.0),
    _k("closure_data", "min_entered_fraction", float, 0.1, "Spans where less than this fraction of the supply entered the bed "
       "carry no zeta* target (step 3).", lo=0.0, hi=1.0),
    _k("closure_data", "saturated_ratio", float, 0.95, "zeta* targets are dropped once a layer holds this fraction of its "
       "measured beta_sat (step 6).", lo=0.0, hi=1.0, lo_open=True),
    _k("closure_data", "min_passed_fines", int, 20, "A subsurface zeta* target needs at least this many fines to have reached "
       "the subsurface (step 6).", lo=0),
    _k("closure_data", "test_fraction", float, 0.2, "Fraction of the runs held out as the test split (stratified by size "
       "ratio, extremes kept for training).", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    _k("closure_data", "seed", int, 0, "Seed of the choice of held-out runs.", lo=0),
)


def build_from_intervals(runs: Mapping[str, Sequence[Path]], settings: Mapping[str, Any]):
    """The closure data set of :mod:`.closure_data`: one row per merged snapshot interval of every run."""
    from bedsorting.surrogate.closure_data import ClosureDataSettings, build_closure_dataset
    from bedsorting.surrogate.from_runs import run_series

    series = [run_series(folder) for folders in runs.values() for folder in folders]
    return build_closure_dataset(series, ClosureDataSettings(**settings), name="closure")


DEM_INTERVALS = register_builder(ClosureDataBuilder(
    name="dem-intervals", version="1",
    doc="exchange rates of (merged) snapshot intervals of fed DEM runs, beta_sat from saturated run ends "
        "(bedsorting.surrogate.closure_data)",
    keys=INTERVAL_KEYS, build=build_from_intervals))


# ----------------------------------------------------------------------------- dem-pulses
#: The settings of :class:`~.pulse_data.PulseDataSettings` and the held-out sweeps.
PULSE_KEYS = (
    _k("closure_data", "test_sweeps", list, (), "Sweeps whose runs are held out whole (the test split: runs at "
       "size ratios the training sweeps do not have).", item=str),
    _k("closure_data", "subsurface_full_fill", float, 0.6, "The subsurface counts as full at a saturated end when it "
       "holds this fraction of Eq. 3 with f_n = 1 (else its end beta is a lower bound of beta_sat).",
       lo=0.0, hi=1.0, lo_open=True),
    _k("closure_data", "subsurface_room", float, 0.9, "zeta*_a is read from pulses before the subsurface held this "
       "fraction of its end content (of a run whose subsurface filled).", lo=0.0, hi=1.0, lo_open=True),
    _k("closure_data", "below_fill_limit", float, 0.8, "zeta*_s (open-base reading) is read while the bed below holds "
       "less than this fraction of what its pores take at p_f.", lo=0.0, hi=1.0, lo_open=True),
    _k("closure_data", "min_passed_fines", int, 20, "A zeta*_s row needs at least this many fines to have passed the "
       "surface.", lo=0),
)

#: The ``[closure_fit]`` keys of the pulse fit (:class:`~.pulse_training.PulseFitSettings`).
PULSE_FIT_KEYS = (
    _k("closure_fit", "hidden", list, (16, 16), "Hidden layer widths of the closure net's coefficient MLP (tanh).",
       item=int, lo=1, min_items=1),
    _k("closure_fit", "features", list, ("throat_ratio", "gravel_gsd_sigma", "fine_gsd_sigma"),
       "Features the coefficient MLP sees; throat_ratio = d85/D15 of the mass distributions.", item=str,
       choices=FEATURE_NAMES, min_items=1),
    _k("closure_fit", "split_floor", float, 0.03, "Floor of the standard deviation of a pulse's split fractions "
       "in the chi-square (beside the counting noise).", lo=0.0, lo_open=True),
    _k("closure_fit", "zeta_weight", float, 0.1, "Weight of the measured zeta* terms.", lo=0.0),
    _k("closure_fit", "beta_sat_weight", float, 1.0, "Weight of the saturated end states (beta_sat).", lo=0.0),
    _k("closure_fit", "beta_sat_scale", float, 0.02, "Scale of the beta_sat residuals.", lo=0.0, lo_open=True),
    _k("closure_fit", "x_cap", float, 0.995, "x = beta / beta_sat is capped here in ln zeta (finite loss).",
       lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    _k("closure_fit", "validation_every", int, 5, "Every n-th training run (by name) is the early-stopping split; "
       "0: none (every training run is fitted for closure_training.max_steps; 1 is refused).", lo=0),
    _k("closure_fit", "no_entry_gate", bool, True, "Scale the surface's passage to none between the largest throat "
       "ratio at which a training run put fines below the surface and the smallest above it (entry_edge, "
       "no_entry_edge; docs/design.md section 2)."),
    _k("closure_fit", "acceptance_exponent", float, 0.0, "kappa of the surface acceptance 1 - x_a^kappa held fixed "
       "in the fit (>= 1); 0: fitted with the coefficient functions. Either way the export stage chooses it again "
       "by replaying the training runs (docs/closure-data.md).", lo=0.0),
    _k("closure_fit", "acceptance_rounds", int, 0, "Refits at the exponent the free-running replay of the training "
       "runs chooses (analysis.replay.select_acceptance_exponent), until it chooses the one the fit held: at most "
       "this many refits (0: none; the export stage still chooses, and its choice then may differ from what "
       "the coefficient functions were fitted with).", lo=0),
    _k("closure_fit", "free_sifting_ratio", float, 0.0, "Throat ratio d85/D15 at which the closure reaches free "
       "sifting below its data's edge (the file's free_sifting_ratio; docs/design.md section 2); 0: not written, "
       "the contract's 0.1 (physics.FREE_SIFTING_THROAT_RATIO). Needed below 0.1 when the data reach d/D 0.1.",
       lo=0.0, hi=1.0),
)


#: ``[closure_fit]`` keys that are not :class:`~.pulse_training.PulseFitSettings` fields: the
#: pipeline's acceptance rounds and the exported file's free-sifting ratio
_NOT_FIT_KEYS = ("acceptance_rounds", "free_sifting_ratio")


def _free_sifting_keys(fit: Mapping[str, Any], dataset) -> dict:
    """``free_sifting_edge`` of the data and, where the preset sets one, ``free_sifting_ratio``;
    refused where the data's edge does not lie above the ratio (no blend would remain)."""
    keys = {"free_sifting_edge": free_sifting_edge(dataset)}
    ratio = fit.get("free_sifting_ratio") or 0.0
    if ratio > 0.0:
        if not ratio < keys["free_sifting_edge"]:
            raise ValueError(f"closure_fit.free_sifting_ratio {ratio!r} is invalid for this data set: valid: below "
                             f"its smallest training throat ratio {keys['free_sifting_edge']:.6g}")
        keys["free_sifting_ratio"] = float(ratio)
    return keys


def _pulse_fit_settings(fit: Mapping[str, Any]):
    from bedsorting.surrogate.pulse_training import PulseFitSettings

    fit = {k: v for k, v in fit.items() if k not in _NOT_FIT_KEYS}
    return PulseFitSettings(**{**fit, "hidden": tuple(fit["hidden"]), "features": tuple(fit["features"])})


def build_from_pulses(runs: Mapping[str, Sequence[Path]], settings: Mapping[str, Any]):
    """The closure data set of :mod:`.pulse_data`: one row per settled pulse of every run;
    the runs of ``test_sweeps`` are the held-out split."""
    from bedsorting.surrogate.pulse_data import PulseDataSettings, build_pulse_dataset

    settings = dict(settings)
    test_sweeps = tuple(settings.pop("test_sweeps"))
    unknown = set(test_sweeps) - set(runs)
    if unknown:
        raise ValueError(f"closure_data.test_sweeps {sorted(unknown)} are not among closure_data.sweeps "
                         f"{sorted(runs)}")
    folders = [f for fs in runs.values() for f in fs]
    test = [Path(f).name for name in test_sweeps for f in runs[name]]
    return build_pulse_dataset(folders, PulseDataSettings(**settings), test_runs=test, name="closure")


def free_sifting_edge(dataset) -> float:
    """The smallest throat ratio d85/D15 (:func:`bedsorting.closure.physics.throat_ratio`) of the
    data set's training rows: below it a closure's outputs go toward free sifting at runtime."""
    from bedsorting.closure.physics import throat_ratio

    train = ~dataset.is_test
    t = throat_ratio(dataset.column("size_ratio")[train], dataset.column("fine_gsd_sigma")[train],
                     dataset.column("gravel_gsd_sigma")[train])
    return float(t.min())


def fit_on_pulses(dataset, fit: Mapping[str, Any], training):
    """The pulse fit (:func:`~.pulse_training.fit_pulse_closure`): ``(ClosureNet, TrainingResult, info)``."""
    from bedsorting.surrogate.pulse_training import entry_edge_keys, fit_pulse_closure, validation_runs

    settings = _pulse_fit_settings(fit)
    model, result = fit_pulse_closure(dataset, settings, training)
    val = validation_runs(dataset, settings.validation_every)
    info = {"features": list(model.feature_names), "feature_mean": model.feature_mean.tolist(),
            "feature_std": model.feature_std.tolist(), "zeta_scale": float(model.zeta_scale),
            "feature_bounds": [model.feature_lo.tolist(), model.feature_hi.tolist()],
            "surface_acceptance_exponent": float(model.acceptance_exponent.detach()),
            **_free_sifting_keys(fit, dataset),
            **entry_edge_keys(model),
            "training_rows": int((~dataset.is_test & ~val).sum()), "validation_rows": int(val.sum()),
            "validation_runs": sorted({str(g) for g in dataset.groups[val]})}
    return model, result, info


#: Valid ranges of a closure fitted to pulses (:func:`pulse_valid_ranges`).
PULSE_RANGES = {"size_ratio": (1e-3, 1.0), "gravel_gsd_sigma": (1.0, 4.0), "fine_gsd_sigma": (1.0, 4.0),
                "gravel_porosity": (0.2, 0.55), "fine_porosity": (0.2, 0.6)}


#: The rule of :func:`pulse_valid_ranges`, as the model card states it.
PULSE_RANGES_RULE = (
    "the training data's ranges widened to "
    + ", ".join(f"{k} [{lo:g}, {hi:g}]" for k, (lo, hi) in PULSE_RANGES.items()) + ", fine fractions [0, 0.99]: outside the data the coefficient functions keep their edge values (above the "
    "largest throat ratio d85/D15 at which a training run put fines below the surface the surface's passage "
    "falls to none at the smallest where none did, entry_edge and no_entry_edge; below the smallest, a blend toward free sifting, reached at "
    "d85/D15 = 0.1; wider sortings through the throat ratio; porosities through Eqs. 3-4)")


def pulse_valid_ranges(measured: Mapping[str, Any], info: Mapping[str, Any]) -> dict:
    """The valid ranges of a closure fitted to pulses: :data:`PULSE_RANGES`, widened to the data.

    Beyond the training data the coefficient functions keep their values at its edge
    (features clamped, docs/closure-data.md); below the smallest throat ratio d85/D15 of the
    DEM runs the runtime blends them toward free sifting, reached at d85/D15 = 0.1 (the paper:
    the size ratio's effect "not significant when it was smaller than 0.1"; docs/design.md
    section 2), down to d/D = 1e-3 (silt in gravel; finer
    fines are carried by the flow, not sieved by the bed); above the largest no fine enters;
    wider gravel sortings than the DEM's enter through the throat ratio (the gravel's D15) and
    the porosities through Eqs. 3-4, which is what the paper's structure assumes.
    """
    out = {}
    for name, (lo, hi) in measured.items():
        p_lo, p_hi = PULSE_RANGES.get(name, (lo, hi))
        out[name] = [float(min(lo, p_lo)), float(max(hi, p_hi))]
    out.update(beta_surface=[0.0, 0.99], beta_subsurface=[0.0, 0.99])
    return out


def fit_cui_on_pulses(dataset, preset, valid_ranges, data_sha256: str, dem_config_hash: str):
    """The ``CuiClosure`` form fitted with the pulse loss (:func:`~.pulse_training.fit_pulse_cui`)."""
    import time

    from bedsorting.surrogate.fits import closure_settings
    from bedsorting.surrogate.pulse_training import entry_edge_keys, fit_pulse_cui

    training, fit = closure_settings(preset)
    t0 = time.perf_counter()
    model, result = fit_pulse_cui(dataset, _pulse_fit_settings(fit), training)
    train_rows = ~dataset.is_test
    provenance = (f"the pulse loss (bedsorting.surrogate.pulse_training) on the closure data set of pipeline "
                  f"preset {preset.name!r}: {len(set(dataset.groups[train_rows]))} DEM runs (training split; held "
                  f"out: {', '.join(dataset.metadata.get('test_runs', []))}); data set sha256 {data_sha256}")
    params = model.parameters_json(valid_ranges, provenance, {"training_data_sha256": data_sha256,
                                                              "dem_config_hash": dem_config_hash,
                                                              "best_step": result.best_step})
    params.update(_free_sifting_keys(fit, dataset))
    params.update(entry_edge_keys(model))
    return params, {"wall_time_s": time.perf_counter() - t0, "best_validation_loss": result.best_validation_loss,
                    "steps": result.steps}


def held_out_on_pulses(dataset, model, cui_params, valid_ranges) -> dict:
    """Closure net and the fitted Cui form on the held-out runs (teacher-forced pulse metrics)."""
    import numpy as np

    from bedsorting.surrogate.cui_net import CuiNet
    from bedsorting.surrogate.pulse_training import pulse_metrics

    cui = CuiNet.from_parameters(cui_params)
    rows = np.flatnonzero(dataset.is_test)
    return {"closure_net": pulse_metrics(model, dataset, rows), "cui_fitted": pulse_metrics(cui, dataset, rows),
            "test_runs": dataset.metadata.get("test_runs", [])}


DEM_PULSES = register_builder(ClosureDataBuilder(
    name="dem-pulses", version="1",
    doc="settled pulses run to saturation (fines.protocol = 'pulses'): the two-layer split of every pulse "
        "is the loss (bedsorting.surrogate.pulse_data, pulse_training)",
    keys=PULSE_KEYS, build=build_from_pulses, fit_keys=PULSE_FIT_KEYS, fit=fit_on_pulses,
    valid_ranges=pulse_valid_ranges, fit_cui=fit_cui_on_pulses, held_out=held_out_on_pulses,
    valid_ranges_rule=PULSE_RANGES_RULE))
