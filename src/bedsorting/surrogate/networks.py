"""The feed-forward networks (torch): a plain regression MLP and the structured closure net.

* :class:`RegressionMLP` -- the paper's FNN for the section datasets (z- and x-direction):
  standardised inputs -> tanh MLP -> de-standardised outputs.  The normalisation constants
  are buffers, so they travel with the state dict and with an ONNX export.
* :class:`ClosureNet` -- the closure of docs/design.md section 2.  Its network sees only *material*
  inputs (by default ``size_ratio`` and the two GSD sigmas, in log form; the porosities can
  be added, :data:`DEFAULT_FEATURES`) and outputs, per layer, the three
  coefficient functions of Eqs. 1-4: the bridging factor ``f_n`` in (0, 1) (sigmoid), the
  clean-layer trapping ``zeta_0 D`` >= 0 and the clogging exponent ``phi`` >= 0 (softplus).
  The fine fractions enter only through Eqs. 1-2 (:mod:`.torch_physics`), so
  ``beta_sat`` depends on the material alone and ``zeta`` grows monotonically to ``+inf``
  at saturation whatever the weights: the outputs are physically admissible by
  construction.

Output scaling of the closure net (its "output normalisation"): ``zeta_0 D = s_zeta *
softplus(a)`` with ``s_zeta`` a buffer set from the training targets (the median measured
``zeta D`` of nearly clean layers), and the last layer's biases start at the values that
give ``f_n = 0.8``, ``zeta_0 D = s_zeta`` and ``phi = 1`` for every input.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from bedsorting.closure.contract import INPUT_NAMES
from bedsorting.closure.physics import THROAT_Z85, throat_ratio
from bedsorting.surrogate import torch_physics

LAYERS = ("surface", "subsurface")
MATERIAL_INPUTS = ("size_ratio", "gravel_porosity", "fine_porosity", "gravel_gsd_sigma", "fine_gsd_sigma")
#: derived features: ``throat_ratio`` = d85/D15 of lognormals by mass with geometric means
#: ``d`` and ``D`` (``size_ratio``) and sigmas ``sigma_f``, ``sigma_g``:
#: ``d85 / D15 = size_ratio * (sigma_f sigma_g)^z85``, ``z85 = Phi^-1(0.85)`` -- the coarse
#: tail of the fines against the fine tail of the gravel, the ratio of filter criteria
#: (Sherard et al. 1984) and of the bridging literature (Gibson et al. 2009); for uniform
#: sizes it is the size ratio.
DERIVED_FEATURES = ("throat_ratio",)
Z85 = THROAT_Z85
LOG_FEATURES = ("size_ratio", "gravel_gsd_sigma", "fine_gsd_sigma", "throat_ratio")
#: Default features of the coefficient network: the size ratio and the two size spreads.  The
#: porosities enter through Eqs. 3-4 (``beta_sat`` is proportional to ``(1 - p_f) p_g / (1 - p_f
#: p_g)``), as in the CuiClosure form; with a few dozen DEM runs, letting the coefficient
#: functions depend on them as well mostly adds ways to overfit.
DEFAULT_FEATURES = ("size_ratio", "gravel_gsd_sigma", "fine_gsd_sigma")


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.Tanh()]
        width = h
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


def standardisation(values: np.ndarray, min_std: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Column means and standard deviations; a constant column gets std 1 (passes unscaled)."""
    values = np.asarray(values, dtype=np.float64)
    mean = values.mean(axis=0)
    std = values.std(axis=0)
    std = np.where(std > min_std * np.maximum(1.0, np.abs(mean)), std, 1.0)
    return mean, std


class RegressionMLP(nn.Module):
    """Standardised MLP ``y = mu_y + s_y * net((x - mu_x) / s_x)``.

    Parameters
    ----------
    n_inputs, n_outputs : int
    hidden : tuple of int
        Hidden layer widths (tanh).
    input_mean, input_std, output_mean, output_std : array_like
        Normalisation constants (from the training split).
    """

    def __init__(self, n_inputs: int, n_outputs: int, hidden=(32, 32), input_mean=None, input_std=None,
                 output_mean=None, output_std=None):
        super().__init__()
        self.net = _mlp(n_inputs, tuple(hidden), n_outputs)
        self.hidden = tuple(int(h) for h in hidden)
        for name, value, n in (("input_mean", input_mean, n_inputs), ("input_std", input_std, n_inputs),
                               ("output_mean", output_mean, n_outputs), ("output_std", output_std, n_outputs)):
            default = np.zeros(n) if name.endswith("mean") else np.ones(n)
            arr = np.asarray(default if value is None else value, dtype=np.float64).reshape(n)
            self.register_buffer(name, torch.as_tensor(arr, dtype=torch.get_default_dtype()))

    def normalised(self, x: torch.Tensor) -> torch.Tensor:
        """Network output in standardised units (what the training loss compares)."""
        return self.net((x - self.input_mean) / self.input_std)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.output_mean + self.output_std * self.normalised(x)


def _softplus_inverse(y: float) -> float:
    return y + math.log(-math.expm1(-y))


class ClosureNet(nn.Module):
    """The structured closure network (docs/design.md section 2).

    ``forward`` takes the seven contract inputs (each a ``[batch]`` tensor, in the order of
    :data:`~bedsorting.closure.contract.INPUT_NAMES`) and returns the four outputs
    ``(zeta_surface, zeta_subsurface, beta_sat_surface, beta_sat_subsurface)``: ``zeta`` as
    ``zeta* = zeta D`` (-), ``+inf`` at saturation.

    Parameters
    ----------
    hidden : tuple of int
        Hidden widths of the coefficient network (tanh).
    feature_mean, feature_std : array_like, shape (k,)
        Standardisation of the features.
    features : tuple of str
        Material inputs the coefficient network sees (:data:`DEFAULT_FEATURES`).
    zeta_scale : float
        ``s_zeta`` (-), the scale of ``zeta_0 D`` (see the module docstring).
    """

    def __init__(self, hidden=(16, 16), feature_mean=None, feature_std=None, zeta_scale: float = 0.1,
                 features: tuple = DEFAULT_FEATURES):
        super().__init__()
        self.hidden = tuple(int(h) for h in hidden)
        unknown = [f for f in features if f not in MATERIAL_INPUTS + DERIVED_FEATURES]
        if unknown or not features:
            raise ValueError(f"features must be a non-empty subset of {MATERIAL_INPUTS + DERIVED_FEATURES}, "
                             f"got {features!r}")
        self.feature_names = tuple(features)
        k = len(self.feature_names)
        self.net = _mlp(k, self.hidden, 3 * len(LAYERS))
        mean = np.zeros(k) if feature_mean is None else np.asarray(feature_mean, dtype=np.float64)
        std = np.ones(k) if feature_std is None else np.asarray(feature_std, dtype=np.float64)
        self.register_buffer("feature_mean", torch.as_tensor(mean, dtype=torch.get_default_dtype()))
        self.register_buffer("feature_std", torch.as_tensor(std, dtype=torch.get_default_dtype()))
        # the features are clamped to these bounds before the network (set from the training data
        # with set_feature_bounds: outside the data each coefficient keeps its value at the edge)
        self.register_buffer("feature_lo", torch.full((k,), -1e30, dtype=torch.get_default_dtype()))
        self.register_buffer("feature_hi", torch.full((k,), 1e30, dtype=torch.get_default_dtype()))
        # exponent kappa of the surface acceptance A = 1 - x_a^kappa (docs/design.md section 1);
        # a closure constant, exported as metadata, kappa = 1 + softplus(raw)
        self.acceptance_raw = nn.Parameter(torch.tensor(_softplus_inverse(3.0)))
        if not zeta_scale > 0:
            raise ValueError(f"zeta_scale must be > 0, got {zeta_scale!r}")
        self.register_buffer("zeta_scale", torch.tensor(float(zeta_scale), dtype=torch.get_default_dtype()))
        last = self.net[-1]
        with torch.no_grad():
            last.weight.mul_(0.1)
            last.bias.copy_(torch.tensor([math.log(0.8 / 0.2)] * 2 + [_softplus_inverse(1.0)] * 4))

    @property
    def acceptance_exponent(self) -> torch.Tensor:
        """``kappa`` >= 1 of the surface acceptance ``1 - x_a^kappa``."""
        return 1.0 + nn.functional.softplus(self.acceptance_raw)

    def set_feature_bounds(self, lo, hi) -> None:
        """Clamp the raw features (:meth:`features`, log form) to ``[lo, hi]`` per feature."""
        with torch.no_grad():
            self.feature_lo.copy_(torch.as_tensor(np.asarray(lo, dtype=np.float64)))
            self.feature_hi.copy_(torch.as_tensor(np.asarray(hi, dtype=np.float64)))

    def features(self, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma) -> torch.Tensor:
        """The network's raw features (``ln`` of the ratios and sigmas, porosities as they are),
        in the order of :attr:`feature_names`, shape (batch, k), before clamping."""
        values = {"size_ratio": size_ratio, "gravel_porosity": gravel_porosity, "fine_porosity": fine_porosity,
                  "gravel_gsd_sigma": gravel_gsd_sigma, "fine_gsd_sigma": fine_gsd_sigma}
        if "throat_ratio" in self.feature_names:
            values["throat_ratio"] = torch_physics.throat_ratio(size_ratio, fine_gsd_sigma, gravel_gsd_sigma)
        return torch.stack([torch.log(values[n]) if n in LOG_FEATURES else values[n] for n in self.feature_names],
                           dim=-1)

    def stacked_coefficients(self, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma):
        """``(f_n, zeta_0 D, phi)``, each of shape (batch, 2): column 0 surface, 1 subsurface.

        Both layers go through every operation together, which halves the number of nodes
        of the exported graph (onnxruntime's time on large batches is mostly per-node passes
        over the data).
        """
        feats = self.features(size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma)
        feats = torch.minimum(torch.maximum(feats, self.feature_lo), self.feature_hi)
        raw = self.net((feats - self.feature_mean) / self.feature_std)
        f_n = torch.sigmoid(raw[..., 0:2])
        zeta0 = self.zeta_scale * nn.functional.softplus(raw[..., 2:4])
        phi = nn.functional.softplus(raw[..., 4:6])
        return f_n, zeta0, phi

    def coefficients(self, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma):
        """Per-layer ``f_n``, ``zeta_0 D`` and ``phi``: a dict ``{layer: (f_n, zeta0, phi)}``."""
        f_n, zeta0, phi = self.stacked_coefficients(size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma,
                                                    fine_gsd_sigma)
        return {layer: (f_n[..., i], zeta0[..., i], phi[..., i]) for i, layer in enumerate(LAYERS)}

    def forward(self, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma,
                beta_surface, beta_subsurface):
        f_n, zeta0, phi = self.stacked_coefficients(size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma,
                                                    fine_gsd_sigma)
        beta = torch.stack([beta_surface, beta_subsurface], dim=-1)
        beta_sat = torch_physics.saturation_fine_fraction(gravel_porosity.unsqueeze(-1), fine_porosity.unsqueeze(-1),
                                                          f_n)
        zeta = torch_physics.trapping_coefficient(beta, beta_sat, zeta0, phi)
        return zeta[..., 0], zeta[..., 1], beta_sat[..., 0], beta_sat[..., 1]

    def training_outputs(self, inputs: dict[str, torch.Tensor], x_cap: float = 0.95):
        """``(ln zeta_a, ln zeta_s, beta_sat_a, beta_sat_s)`` with ``x`` capped (finite, for the loss)."""
        f_n, zeta0, phi = self.stacked_coefficients(*(inputs[n] for n in MATERIAL_INPUTS))
        beta = torch.stack([inputs["beta_surface"], inputs["beta_subsurface"]], dim=-1)
        beta_sat = torch_physics.saturation_fine_fraction(inputs["gravel_porosity"].unsqueeze(-1),
                                                          inputs["fine_porosity"].unsqueeze(-1), f_n)
        log_zeta = torch_physics.log_trapping_coefficient(beta, beta_sat, zeta0, phi, x_cap=x_cap)
        return log_zeta[..., 0], log_zeta[..., 1], beta_sat[..., 0], beta_sat[..., 1]


def closure_features_numpy(inputs: dict[str, np.ndarray], features: tuple = None) -> np.ndarray:
    """numpy twin of :meth:`ClosureNet.features` (for the normalisation constants and bounds)."""
    features = DEFAULT_FEATURES if features is None else features
    values = dict(inputs)
    if "throat_ratio" in features:
        values["throat_ratio"] = throat_ratio(inputs["size_ratio"], inputs["fine_gsd_sigma"], inputs["gravel_gsd_sigma"])
    return np.stack([np.log(values[n]) if n in LOG_FEATURES else np.asarray(values[n]) for n in features], axis=-1)


assert tuple(INPUT_NAMES[:5]) == MATERIAL_INPUTS  # the contract's order: material first, then betas
