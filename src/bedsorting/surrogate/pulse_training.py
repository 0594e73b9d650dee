"""Training the structured closure on settled pulses (docs/closure-data.md).

The closure is judged by what the two-layer model does with it (docs/design.md section 7), so
the main term of the loss *is* the two-layer model: for every pulse, the closure evaluated on
the DEM's state before the pulse gives ``zeta*`` and ``beta_sat`` of both layers; the settled
split over the impermeable base (:func:`bedsorting.surrogate.torch_physics.two_layer_split`,
the component's split with the surface acceptance ``1 - x_a^kappa``) turns them into the
fractions of the pulse kept by the surface, by the subsurface and left on top; these are
compared with the DEM's (teacher forcing: every pulse starts from the DEM's state).  Terms,
each a mean over runs (every run weighs the same, whatever its number of pulses):

* ``split``: ``sum_parts (f_pred - f_dem)^2 / (f_dem (1 - f_dem) / N + floor^2)``: a chi-square
  with the binomial counting noise of a pulse of ``N`` fines and a floor (``split_floor``);
* ``zeta``: Huber of ``ln zeta*_pred - ln zeta*_dem`` on the measured trapping coefficients of
  both layers (:mod:`.pulse_data`; a bound is one-sided), weight ``zeta_weight``;
* ``beta_sat``: Huber of ``(beta_sat_pred - beta_sat_dem) / beta_sat_scale`` on the saturated
  end states (a lower bound is one-sided), weight ``beta_sat_weight``.

Above the training runs' entry edge the surface's passage is scaled down to none at their
no-entry edge (:func:`entry_edges`, ``no_entry_gate``; docs/design.md section 2), in training as
at runtime, so that what the percolating runs teach the coefficient functions cannot leak fines
into the subsurface where no DEM run put any.

Metrics (:func:`pulse_metrics`): R^2 and RMSE of ``log10 zeta*`` per layer on measured values,
RMSE of ``beta_sat`` on saturated end states, the mean and largest split error.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from bedsorting.closure.contract import INPUT_NAMES
from bedsorting.surrogate import torch_physics
from bedsorting.surrogate.datasets import TabularDataset
from bedsorting.surrogate.metrics import regression_metrics
from bedsorting.closure.physics import throat_ratio
from bedsorting.surrogate.networks import ClosureNet, _softplus_inverse, closure_features_numpy, standardisation
from bedsorting.surrogate.training import TrainingSettings, deterministic, train

__all__ = ["PulseFitSettings", "fit_pulse_closure", "fit_pulse_cui", "default_pulse_training", "make_loss", "predict_split", "pulse_metrics", "validation_runs", "entry_edges",
           "entry_edge_keys", "set_entry_edges", "fix_acceptance_exponent"]

PULSE_FEATURES = ("throat_ratio", "gravel_gsd_sigma", "fine_gsd_sigma")


@dataclass
class PulseFitSettings:
    """Network and loss settings (the optimiser's are :class:`TrainingSettings`)."""

    hidden: tuple = (16, 16)
    features: tuple = PULSE_FEATURES
    split_floor: float = 0.03
    zeta_weight: float = 0.1
    beta_sat_weight: float = 1.0
    beta_sat_scale: float = 0.02
    x_cap: float = 0.995
    validation_every: int = 5
    no_entry_gate: bool = True
    acceptance_exponent: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def _column(dataset: TabularDataset, name: str) -> np.ndarray:
    names = dataset.input_names + dataset.target_names
    data = np.hstack([dataset.inputs, dataset.targets])
    return data[:, names.index(name)]


def _batch(dataset: TabularDataset, rows: np.ndarray) -> dict:
    dtype = torch.get_default_dtype()
    names = dataset.input_names + dataset.target_names
    batch = {n: torch.as_tensor(_column(dataset, n)[rows], dtype=dtype) for n in names}
    groups = dataset.groups[rows]
    _, inverse, counts = np.unique(groups, return_inverse=True, return_counts=True)
    batch["weight"] = torch.as_tensor(1.0 / (counts[inverse] * len(counts)), dtype=dtype)
    return batch


def _closure(model, batch: dict, x_cap: float):
    f_n, zeta0, phi = model.stacked_coefficients(*(batch[n] for n in INPUT_NAMES[:5]))
    p_g, p_f = batch["gravel_porosity"].unsqueeze(-1), batch["fine_porosity"].unsqueeze(-1)
    beta_sat = torch_physics.saturation_fine_fraction(p_g, p_f, f_n)
    beta = torch.stack([batch["beta_surface"], batch["beta_subsurface"]], dim=-1)
    log_zeta = torch_physics.log_trapping_coefficient(beta, beta_sat, zeta0, phi, x_cap=x_cap)
    entry, no_entry = getattr(model, "entry_edges", (0.0, 0.0))
    if no_entry > 0.0:   # the surface's passage falls to none at the no-entry edge: zeta*_a -> zeta*_a / g
        throat = torch_physics.throat_ratio(batch["size_ratio"], batch["fine_gsd_sigma"], batch["gravel_gsd_sigma"])
        g = torch_physics.surface_passage_weight(throat, entry, no_entry)
        log_zeta = torch.stack([log_zeta[..., 0] - torch.log(torch.clamp(g, min=1e-6)), log_zeta[..., 1]], dim=-1)
    return beta, beta_sat, log_zeta


def predict_split(model, batch: dict, x_cap: float = 0.995):
    """Teacher-forced split of every pulse: ``(kept_surface, kept_subsurface, top)`` as
    fractions of the pulse, plus ``beta_sat`` (b, 2) and ``ln zeta*`` (b, 2)."""
    beta, beta_sat, log_zeta = _closure(model, batch, x_cap)
    p_g = batch["gravel_porosity"].unsqueeze(-1)
    n = torch.stack([batch["n_surface"], batch["n_subsurface"]], dim=-1)
    room = torch_physics.layer_volume(beta_sat, n, p_g) - torch_physics.layer_volume(beta, n, p_g)
    supply = batch["supply"]
    tau_a = torch.exp(torch.clamp(log_zeta[..., 0], max=8.0)) * batch["n_surface"]   # e^8 n: nothing passes
    fill = beta[..., 0] / torch.clamp(beta_sat[..., 0], min=1e-12)
    kept_a, kept_s, top = torch_physics.two_layer_split(supply, tau_a, room[..., 0], room[..., 1], fill,
                                                        model.acceptance_exponent)
    return torch.stack([kept_a, kept_s, top], dim=-1) / supply.unsqueeze(-1), beta_sat, log_zeta


def _huber(r: torch.Tensor) -> torch.Tensor:
    a = torch.abs(r)
    return torch.where(a < 1.0, 0.5 * r * r, a - 0.5)


def _bounded_residual(pred: torch.Tensor, target: torch.Tensor, bound: torch.Tensor) -> torch.Tensor:
    """``pred - target``, one-sided where ``bound`` is +1 (at least) or -1 (at most)."""
    r = pred - target
    r = torch.where(bound > 0, torch.clamp(r, max=0.0), r)
    return torch.where(bound < 0, torch.clamp(r, min=0.0), r)


def _masked_mean(values: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    w = weight * mask
    total = w.sum()
    return (torch.where(mask, values, 0.0) * w).sum() / torch.clamp(total, min=1e-30)


def make_loss(settings: PulseFitSettings):
    """The loss of the module doc as ``loss(model, batch)``."""
    def loss_fn(model: ClosureNet, batch: dict) -> torch.Tensor:
        split, beta_sat, log_zeta = predict_split(model, batch, settings.x_cap)
        dem = torch.stack([batch["split_surface"], batch["split_subsurface"], batch["split_top"]], dim=-1)
        var = dem.clamp(0, 1) * (1 - dem.clamp(0, 1)) / batch["fed_count"].unsqueeze(-1) + settings.split_floor ** 2
        w = batch["weight"]
        loss = (((split - dem) ** 2 / var).sum(-1) * w).sum()
        for k, (name, bound) in enumerate((("zeta_surface", "zeta_surface_bound"), ("zeta_subsurface", None))):
            target = batch[name]
            mask = torch.isfinite(target)
            b = batch[bound] if bound else torch.zeros_like(target)
            r = _bounded_residual(log_zeta[..., k], torch.log(torch.where(mask, target, 1.0)), b)
            loss = loss + settings.zeta_weight * _masked_mean(_huber(r), mask, w)
        for k, (name, bound) in enumerate((("beta_sat_surface", None), ("beta_sat_subsurface", "beta_sat_subsurface_bound"))):
            target = batch[name]
            mask = torch.isfinite(target)
            b = batch[bound] if bound else torch.zeros_like(target)
            r = _bounded_residual(beta_sat[..., k], torch.where(mask, target, 0.0), b) / settings.beta_sat_scale
            loss = loss + settings.beta_sat_weight * _masked_mean(_huber(r), mask, torch.ones_like(w))
        return loss
    return loss_fn


def entry_edges(dataset: TabularDataset) -> tuple[float, float]:
    """``(entry_edge, no_entry_edge)`` of the training runs (docs/design.md section 2): the
    largest throat ratio d85/D15 of a run in which any pulse put fines below the surface, and the
    smallest throat ratio of the runs above it (none of which did); ``(0, 0)`` (off) when no
    training run lies above the last that took fines in, or none took any."""
    train = ~dataset.is_test
    throat = throat_ratio(*(_column(dataset, n)[train] for n in ("size_ratio", "fine_gsd_sigma", "gravel_gsd_sigma")))
    below = _column(dataset, "split_subsurface")[train] > 0.0
    groups = dataset.groups[train]
    entered = {g for g in set(groups) if below[groups == g].any()}
    t_in = [float(throat[groups == g].max()) for g in entered]
    if not t_in:
        return 0.0, 0.0
    above = throat[(throat > max(t_in)) & ~np.isin(groups, list(entered))]
    return (max(t_in), float(above.min())) if above.size else (0.0, 0.0)


def entry_edge_keys(model) -> dict:
    """``entry_edge`` and ``no_entry_edge`` of a fitted model, for its info, metadata and Cui
    JSON; nothing when the gate is off."""
    entry, no_entry = getattr(model, "entry_edges", (0.0, 0.0))
    return {"entry_edge": float(entry), "no_entry_edge": float(no_entry)} if no_entry > 0.0 else {}


def set_entry_edges(model, keys) -> None:
    """The inverse of :func:`entry_edge_keys`: the gate of a model read back from ``keys``."""
    if keys.get("no_entry_edge"):
        model.entry_edges = (float(keys["entry_edge"]), float(keys["no_entry_edge"]))


def validation_runs(dataset: TabularDataset, every: int) -> np.ndarray:
    """Rows of every ``every``-th training run (sorted by name): the early-stopping split;
    ``every = 0``: none (the fit then watches its own loss)."""
    if every == 1 or every < 0:
        raise ValueError(f"closure_fit.validation_every {every} is invalid: 1 leaves no run to fit; "
                         f"valid: 0 (no early-stopping split) or >= 2")
    runs = sorted(set(dataset.groups[~dataset.is_test]))
    if every == 0:
        return np.zeros(dataset.n_rows, dtype=bool)
    chosen = set(runs[every - 1::every]) if len(runs) >= every else set()
    return np.isin(dataset.groups, list(chosen)) & ~dataset.is_test


def default_pulse_training() -> TrainingSettings:
    """Adam, full batch (the split's min/max kinks suit it better than L-BFGS' line search)."""
    return TrainingSettings(optimizer="adam", learning_rate=0.01, max_steps=3000, patience=300, weight_decay=1e-4)


def fix_acceptance_exponent(model, kappa: float) -> None:
    """Hold the model's surface acceptance exponent at ``kappa`` (>= 1) through the fit
    (``closure_fit.acceptance_exponent``); 0: leave it to the fit."""
    if kappa == 0.0:
        return
    if not (math.isfinite(kappa) and kappa >= 1.0):
        raise ValueError(f"closure_fit.acceptance_exponent {kappa!r} is invalid; valid: >= 1, or 0 (fitted)")
    with torch.no_grad():
        model.acceptance_raw.copy_(torch.tensor(_softplus_inverse(kappa - 1.0)))
    model.acceptance_raw.requires_grad_(False)


def _split_rows(dataset: TabularDataset, settings: PulseFitSettings):
    val = validation_runs(dataset, settings.validation_every)
    fit_rows = np.flatnonzero(~dataset.is_test & ~val)
    return fit_rows, (np.flatnonzero(val) if val.any() else fit_rows)


def fit_pulse_closure(dataset: TabularDataset, settings: PulseFitSettings | None = None,
                      training: TrainingSettings | None = None):
    """Fit a :class:`ClosureNet` to a pulse data set (:mod:`.pulse_data`).

    The features are standardised and bounded by their range in the training rows (outside
    it the coefficient functions keep their values at the edge: docs/closure-data.md).
    Returns ``(model, TrainingResult)``.
    """
    settings = settings or PulseFitSettings()
    training = training or default_pulse_training()
    fit_rows, val_rows = _split_rows(dataset, settings)
    material = {n: _column(dataset, n)[fit_rows] for n in INPUT_NAMES[:5]}
    feats = closure_features_numpy(material, settings.features)
    mean, std = standardisation(feats)
    with deterministic(training.seed, training.threads):
        model = ClosureNet(hidden=settings.hidden, feature_mean=mean, feature_std=std, zeta_scale=0.1,
                           features=settings.features)
    model.set_feature_bounds(feats.min(axis=0), feats.max(axis=0))
    model.entry_edges = entry_edges(dataset) if settings.no_entry_gate else (0.0, 0.0)
    fix_acceptance_exponent(model, settings.acceptance_exponent)
    result = train(model, make_loss(settings), _batch(dataset, fit_rows), _batch(dataset, val_rows), training)
    return model, result


def fit_pulse_cui(dataset: TabularDataset, settings: PulseFitSettings | None = None,
                  training: TrainingSettings | None = None):
    """Fit the ``CuiClosure`` form (:class:`~.cui_net.CuiNet`) with the same loss; its
    effective size ratio is clamped to the training range.  Returns ``(model, TrainingResult)``."""
    from bedsorting.surrogate.cui_net import CuiNet

    settings = settings or PulseFitSettings()
    training = training or default_pulse_training()
    fit_rows, val_rows = _split_rows(dataset, settings)
    bounds = CuiNet.bounds_from(*(_column(dataset, n)[fit_rows]
                                  for n in ("size_ratio", "gravel_gsd_sigma", "fine_gsd_sigma")))
    with deterministic(training.seed, training.threads):
        model = CuiNet(reference_size_ratio=0.2, bounds=bounds)
    model.entry_edges = entry_edges(dataset) if settings.no_entry_gate else (0.0, 0.0)
    fix_acceptance_exponent(model, settings.acceptance_exponent)
    result = train(model, make_loss(settings), _batch(dataset, fit_rows), _batch(dataset, val_rows),
                   TrainingSettings(**{**training.to_dict(), "weight_decay": 0.0}))
    return model, result


def pulse_metrics(model, dataset: TabularDataset, rows: np.ndarray, x_cap: float = 0.995) -> dict:
    """Metrics of the module doc on ``rows``."""
    batch = _batch(dataset, rows)
    with torch.no_grad():
        split, beta_sat, log_zeta = predict_split(model, batch, x_cap)
    split, beta_sat, log_zeta = split.numpy(), beta_sat.numpy(), log_zeta.numpy()
    dem = np.column_stack([_column(dataset, n)[rows] for n in ("split_surface", "split_subsurface", "split_top")])
    err = np.abs(split - dem)
    out = {"split": {"n": int(len(rows)), "runs": int(len(set(dataset.groups[rows]))),
                     "mae": float(err.mean()) if len(rows) else float("nan"),
                     "max": float(err.max()) if len(rows) else float("nan"),
                     "rmse": float(np.sqrt((err ** 2).mean())) if len(rows) else float("nan"), "r2": float("nan")}}
    # a prediction beyond the largest zeta* a pulse of N fines can measure, ln(2N)/n, counts as
    # that value (as the measured ones are clipped there): near saturation Eqs. 1-2 grow without bound
    count = _column(dataset, "fed_count")[rows]
    for k, (name, bound, n) in enumerate((("zeta_surface", "zeta_surface_bound", "n_surface"),
                                          ("zeta_subsurface", None, "n_subsurface"))):
        target = _column(dataset, name)[rows]
        ok = np.isfinite(target) & ((_column(dataset, bound)[rows] == 0) if bound else True)
        cap = np.log(np.log(2.0 * np.maximum(count, 1.0)) / _column(dataset, n)[rows])
        pred = np.minimum(log_zeta[:, k], cap) / np.log(10.0)
        out[f"log10_{name}"] = (regression_metrics(np.log10(target[ok]), pred[ok])
                                if ok.sum() >= 2 else {"n": int(ok.sum()), "r2": float("nan"),
                                                       "rmse": float("nan"), "mae": float("nan")})
    for k, (name, bound) in enumerate((("beta_sat_surface", None), ("beta_sat_subsurface", "beta_sat_subsurface_bound"))):
        target = _column(dataset, name)[rows]
        ok = np.isfinite(target) & ((_column(dataset, bound)[rows] == 0) if bound else True)
        out[name] = regression_metrics(target[ok], beta_sat[ok, k])
    out["split"]["acceptance_exponent"] = float(model.acceptance_exponent.detach())
    out["split"]["note"] = "teacher-forced (every pulse from the DEM's state); bedsorting replay runs free"
    return out
