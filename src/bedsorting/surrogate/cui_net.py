"""The ``CuiClosure`` form as a torch module, so the pulse loss fits it like the network.

:class:`CuiNet` has the coefficient functions of :mod:`bedsorting.closure.cui` (per layer a
logistic bridging factor ``f_n(s)``, a log-linear clean-bed trapping ``zeta_0*(s)``, a constant
clogging exponent ``phi``) of the effective size ratio ``s = (d/D) sigma_f^a sigma_g^b``, with
``a = b = z85`` (the throat ratio d85/D15, :data:`~.networks.Z85`) by default, ``s`` clamped to
the training range like the network's features, and the surface acceptance exponent
``kappa``.  It offers :meth:`stacked_coefficients` and :attr:`acceptance_exponent` as
:class:`~.networks.ClosureNet` does, so :func:`~.pulse_training.predict_split` and the loss
take either; :meth:`parameters_json` writes the ``CuiClosure`` parameter file.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from bedsorting.closure.contract import CONTRACT_VERSION
from bedsorting.surrogate.networks import Z85

__all__ = ["CuiNet"]

LAYERS = ("surface", "subsurface")


def _softplus_inverse(y: float) -> float:
    return y + math.log(-math.expm1(-y))


class CuiNet(nn.Module):
    """Trainable ``CuiClosure`` (module doc).

    Parameters
    ----------
    reference_size_ratio : float
        ``s_ref`` of ``zeta_0*(s) = zeta0_ref exp(k (s - s_ref))`` (fixed).
    sigma_exponents : (float, float)
        ``(a, b)`` of ``s`` (fixed).
    bounds : (float, float)
        ``s`` is clamped to ``[lo, hi]`` (the training range).
    """

    def __init__(self, reference_size_ratio: float = 0.2, sigma_exponents=(Z85, Z85), bounds=(1e-9, 1e9)):
        super().__init__()
        self.reference_size_ratio = float(reference_size_ratio)
        self.sigma_exponents = tuple(float(e) for e in sigma_exponents)
        self.bounds = tuple(float(b) for b in bounds)
        # per layer (surface, subsurface): midpoint, log width, log zeta0_ref, slope, raw phi
        self.midpoint = nn.Parameter(torch.tensor([0.3, 0.3]))
        self.log_width = nn.Parameter(torch.log(torch.tensor([0.05, 0.05])))
        self.log_zeta0 = nn.Parameter(torch.log(torch.tensor([0.2, 0.2])))
        self.slope = nn.Parameter(torch.tensor([5.0, 5.0]))
        self.phi_raw = nn.Parameter(torch.tensor([_softplus_inverse(1.0)] * 2))
        self.acceptance_raw = nn.Parameter(torch.tensor(_softplus_inverse(3.0)))

    @property
    def acceptance_exponent(self) -> torch.Tensor:
        return 1.0 + nn.functional.softplus(self.acceptance_raw)

    def effective_size_ratio(self, size_ratio, gravel_gsd_sigma, fine_gsd_sigma) -> torch.Tensor:
        a, b = self.sigma_exponents
        s = size_ratio * fine_gsd_sigma ** a * gravel_gsd_sigma ** b
        return torch.clamp(s, *self.bounds)

    def stacked_coefficients(self, size_ratio, gravel_porosity, fine_porosity, gravel_gsd_sigma, fine_gsd_sigma):
        s = self.effective_size_ratio(size_ratio, gravel_gsd_sigma, fine_gsd_sigma).unsqueeze(-1)
        f_n = torch.sigmoid(-(s - self.midpoint) / torch.exp(self.log_width))
        zeta0 = torch.exp(self.log_zeta0 + self.slope * (s - self.reference_size_ratio))
        phi = nn.functional.softplus(self.phi_raw).expand_as(zeta0)
        return f_n, zeta0, phi

    def parameters_json(self, valid_ranges: dict, provenance: str, fit: dict | None = None) -> dict:
        """The ``CuiClosure`` parameter file of these values (bedsorting.closure.cui)."""
        layers = {}
        with torch.no_grad():
            for k, layer in enumerate(LAYERS):
                layers[layer] = {
                    "bridging_midpoint": float(self.midpoint[k]), "bridging_width": float(torch.exp(self.log_width[k])),
                    "zeta0_at_reference": float(torch.exp(self.log_zeta0[k])),
                    "reference_size_ratio": self.reference_size_ratio, "zeta0_log_slope": float(self.slope[k]),
                    "phi": float(nn.functional.softplus(self.phi_raw[k]))}
            kappa = float(self.acceptance_exponent)
        return {"contract_version": CONTRACT_VERSION, "provisional": False, "provenance": provenance,
                "effective_size_ratio": {"fine_sigma_exponent": self.sigma_exponents[0],
                                         "gravel_sigma_exponent": self.sigma_exponents[1],
                                         "bounds": [float(b) for b in self.bounds]},
                "surface_acceptance_exponent": kappa, "layers": layers,
                "valid_ranges": {k: [float(v[0]), float(v[1])] for k, v in valid_ranges.items()},
                "fit": dict(fit or {})}

    @classmethod
    def from_parameters(cls, params: dict) -> "CuiNet":
        """The module of a parameter file written by :meth:`parameters_json`."""
        e = params["effective_size_ratio"]
        layers = [params["layers"][layer] for layer in LAYERS]
        net = cls(reference_size_ratio=layers[0]["reference_size_ratio"],
                  sigma_exponents=(e["fine_sigma_exponent"], e["gravel_sigma_exponent"]),
                  bounds=tuple(e.get("bounds", (1e-9, 1e9))))
        dtype = torch.get_default_dtype()
        with torch.no_grad():
            net.midpoint.copy_(torch.tensor([c["bridging_midpoint"] for c in layers], dtype=dtype))
            net.log_width.copy_(torch.log(torch.tensor([c["bridging_width"] for c in layers], dtype=dtype)))
            net.log_zeta0.copy_(torch.log(torch.tensor([c["zeta0_at_reference"] for c in layers], dtype=dtype)))
            net.slope.copy_(torch.tensor([c["zeta0_log_slope"] for c in layers], dtype=dtype))
            net.phi_raw.copy_(torch.tensor([_softplus_inverse(max(c["phi"], 1e-12)) for c in layers], dtype=dtype))
            net.acceptance_raw.copy_(torch.tensor(_softplus_inverse(params["surface_acceptance_exponent"] - 1.0),
                                                  dtype=dtype))
        from bedsorting.surrogate.pulse_training import set_entry_edges

        set_entry_edges(net, params)
        return net

    @staticmethod
    def bounds_from(size_ratio, gravel_gsd_sigma, fine_gsd_sigma, sigma_exponents=(Z85, Z85)) -> tuple:
        """The clamp of ``s``: its range over training rows (numpy)."""
        a, b = sigma_exponents
        s = np.asarray(size_ratio) * np.asarray(fine_gsd_sigma) ** a * np.asarray(gravel_gsd_sigma) ** b
        return float(s.min()), float(s.max())
