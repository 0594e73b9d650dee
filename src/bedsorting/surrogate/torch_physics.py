"""Eqs. 1-4 as torch operations, mirroring :mod:`bedsorting.closure.physics`.

The structured closure network (docs/design.md section 2) ends in these two functions, so the ONNX
graph contains them and a caller in any language gets admissible outputs by construction.
They follow :func:`bedsorting.closure.physics.saturation_fine_fraction` and
:func:`bedsorting.closure.physics.trapping_coefficient` operation for operation; the tests
check them against those numpy functions.

Infinity: ``zeta`` is ``+inf`` wherever ``beta >= beta_sat`` (and wherever
``beta_sat <= 0``), exactly as in the numpy reference.  IEEE float32 ``inf`` survives the
ONNX export and onnxruntime; a caller computing ``exp(-zeta L)`` gets ``0``: a saturated
layer passes all the fines it receives on (the two-layer model caps the trapping by the
layer's remaining room, which is zero).

For training, :func:`log_trapping_coefficient` returns ``ln zeta`` with ``x`` capped just
below 1 (``x_cap``), so that a prediction on the wrong side of saturation gives a large but
finite loss with a gradient instead of ``inf``.
"""
from __future__ import annotations

import math

import torch

from bedsorting.closure.physics import THROAT_Z85


def throat_ratio(size_ratio: torch.Tensor, fine_gsd_sigma: torch.Tensor, gravel_gsd_sigma: torch.Tensor) -> torch.Tensor:
    """``d85 / D15 = (d/D) (sigma_f sigma_g)^z85``, :func:`bedsorting.closure.physics.throat_ratio`."""
    return size_ratio * (fine_gsd_sigma * gravel_gsd_sigma) ** THROAT_Z85


def saturation_fine_fraction(gravel_porosity: torch.Tensor, fine_porosity: torch.Tensor,
                             bridging_factor: torch.Tensor) -> torch.Tensor:
    """``beta_sat = (1 - p_f) p_g / (1 - p_f p_g) * f_n`` (Eqs. 3-4), all dimensionless."""
    return (1.0 - fine_porosity) * gravel_porosity / (1.0 - fine_porosity * gravel_porosity) * bridging_factor


def trapping_coefficient(fine_fraction: torch.Tensor, saturation_fraction: torch.Tensor,
                         zeta0: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """``zeta = zeta_0 exp(phi x / (1 - x))``, ``x = beta / beta_sat`` (Eqs. 1-2); ``+inf`` at and
    beyond saturation.

    Evaluated as ``exp(ln zeta_0 + phi x / (1 - x))`` so that ``zeta_0 -> 0`` never meets an
    overflowing exponential in a product (``0 * inf``); ``zeta_0`` is floored at 1e-30.

    Parameters
    ----------
    fine_fraction, saturation_fraction : Tensor
        ``beta`` and ``beta_sat`` of the layer (-).
    zeta0 : Tensor
        Clean-layer trapping coefficient, here dimensionless ``zeta_0 D`` (-).
    phi : Tensor
        Clogging exponent (-), >= 0.

    Returns
    -------
    Tensor
        ``zeta D`` (-), ``+inf`` where the layer is saturated.
    """
    # scalars, not full_like tensors, in torch.where: the exported graph broadcasts them
    # instead of materialising constant batches (fewer Expand nodes, faster in onnxruntime)
    saturated = (fine_fraction >= saturation_fraction) | (saturation_fraction <= 0.0)
    x = fine_fraction / torch.where(saturated, 1.0, saturation_fraction)
    x_safe = torch.where(saturated, 0.0, x)
    log_zeta = torch.log(torch.clamp(zeta0, min=1e-30)) + phi * x_safe / (1.0 - x_safe)
    return torch.where(saturated, float("inf"), torch.exp(log_zeta))


def log_trapping_coefficient(fine_fraction: torch.Tensor, saturation_fraction: torch.Tensor,
                             zeta0: torch.Tensor, phi: torch.Tensor, x_cap: float = 0.995) -> torch.Tensor:
    """``ln zeta`` of Eqs. 1-2 with ``x = beta / beta_sat`` capped at ``x_cap`` (training loss only).

    Finite and differentiable everywhere: a row whose measured ``beta`` lies at or beyond the
    predicted ``beta_sat`` contributes ``ln zeta_0 + phi x_cap / (1 - x_cap)``, a large value
    whose gradient pushes ``beta_sat`` up and ``phi`` down.
    """
    x = torch.clamp(fine_fraction / torch.clamp(saturation_fraction, min=1e-12), max=x_cap)
    return torch.log(torch.clamp(zeta0, min=1e-30)) + phi * x / (1.0 - x)


def surface_passage_weight(throat: torch.Tensor, entry_edge: float, no_entry_edge: float) -> torch.Tensor:
    """``g`` of :func:`bedsorting.closure.physics.surface_passage_weight`: 1 at and below
    ``entry_edge``, 0 at and above ``no_entry_edge``, linear in ``ln t`` between; all ones when
    ``no_entry_edge <= 0`` (off)."""
    if not no_entry_edge > 0.0:
        return torch.ones_like(throat)
    if not entry_edge < no_entry_edge:
        return torch.where(throat < no_entry_edge, 1.0, 0.0).to(throat.dtype)
    g = (math.log(no_entry_edge) - torch.log(throat)) / (math.log(no_entry_edge) - math.log(entry_edge))
    g = torch.where(throat <= entry_edge, 1.0, torch.where(throat >= no_entry_edge, 0.0, g))   # exact at the edges
    return torch.clamp(g, 0.0, 1.0)


def layer_volume(beta: torch.Tensor, thickness: torch.Tensor, gravel_porosity: torch.Tensor) -> torch.Tensor:
    """Fine volume per bed area of a layer of fine fraction ``beta`` (in the unit of
    ``thickness``): ``V_f = L (1 - p_g) beta / (1 - beta)`` (docs/design.md section 1)."""
    return thickness * (1.0 - gravel_porosity) * beta / (1.0 - beta)


def two_layer_split(supply: torch.Tensor, surface_optical_depth: torch.Tensor, surface_room: torch.Tensor,
                    subsurface_room: torch.Tensor, surface_fill: torch.Tensor,
                    acceptance_exponent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The settled split of one supply over an impermeable base, mirroring
    :func:`bedsorting.closure.physics.two_layer_split` (``base="impermeable"``) with the surface
    acceptance ``A = 1 - x_a^kappa`` (docs/design.md section 1): returns the volumes kept by the
    surface layer, by the subsurface layer, and the excess (same unit as ``supply``).

    ``surface_fill`` is ``x_a = beta_a / beta_sat,a`` (clamped to [0, 1] here); rooms are
    floored at 0.  Written with ``min``/``max`` (piecewise linear, so subgradients at the
    caps) for training.
    """
    room_a = torch.clamp(surface_room, min=0.0)
    room_s = torch.clamp(subsurface_room, min=0.0)
    passed = supply * torch.exp(-surface_optical_depth)
    stopped = supply - passed
    accepted = stopped * (1.0 - torch.clamp(surface_fill, 1e-12, 1.0) ** acceptance_exponent)
    kept_a = torch.minimum(accepted, room_a)
    kept_s = torch.minimum(passed, room_s)
    from_below = torch.minimum(passed - kept_s, room_a - kept_a)   # a full subsurface fills the surface from below
    kept_a = kept_a + from_below
    return kept_a, kept_s, supply - kept_a - kept_s
