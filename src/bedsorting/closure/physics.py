"""The two-layer model's formulas (docs/design.md section 1): one place for each.

Equation numbers follow Bui et al., "The Prediction of Fine Sediment Distribution in
Gravel-Bed Rivers Using a Combination of DEM and FNN":

* Eqs. 1-2 -- trapping (Cui et al. 2008 form): a downward flux ``q`` of fines is trapped at
  the rate ``dq/dz = -zeta q`` with ``zeta = zeta_0 exp(phi x / (1 - x))``,
  ``x = beta / beta_sat``  (:func:`trapping_coefficient`).
* Eqs. 3-4 -- saturation (Wooster et al. 2008 form):
  ``beta_sat = (1 - p_f) p_g / (1 - p_f p_g) * f_n``  (:func:`saturation_fine_fraction`).

Layer algebra, per unit bed area, for a layer of thickness ``L`` (m) over a gravel framework
of porosity ``p_g``: gravel solids ``V_g = L (1 - p_g)``, fine solids ``V_f`` (both m^3/m^2 =
m), fine fraction ``beta = V_f / (V_f + V_g)``, porosity ``p = p_g - V_f / L``.

All functions are plain vectorised numpy: arguments broadcast, results are float64 arrays.
The layer-algebra functions and :func:`two_layer_split` take an optional ``out`` (arrays of
the result's shape, written in place, with the same operations and so the same bits): the
component's fused step reuses a few scratch arrays per thread instead of allocating fresh
ones for every operation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "saturation_fine_fraction",
    "trapping_coefficient",
    "gravel_solid_volume",
    "fine_fraction_from_volume",
    "fine_volume_from_fraction",
    "porosity_from_volume",
    "fine_capacity",
    "exchange_rates_to_trapping",
    "trapping_to_exchange_rates",
    "LayerSplit",
    "surface_acceptance",
    "THROAT_Z85",
    "FREE_SIFTING_THROAT_RATIO",
    "CLOG_FREE_THROAT_RATIO",
    "throat_ratio",
    "free_sifting_weight",
    "toward_free_sifting",
    "surface_passage_weight",
    "toward_no_entry",
    "two_layer_split",
    "LayerRearrangement",
    "rearrange_layers",
]


def saturation_fine_fraction(gravel_porosity, fine_porosity, bridging_factor=1.0):
    """Saturation fine fraction of a layer, Eqs. 3-4 (Wooster et al. form).

    ``beta_sat = (1 - p_f) p_g / (1 - p_f p_g) * f_n``.  With ``f_n = 1`` this is exactly
    the fine fraction of a layer whose voids are filled by a fine deposit of porosity
    ``p_f``; ``f_n`` in [0, 1] reduces it where fines bridge at pore throats.

    Parameters
    ----------
    gravel_porosity : array_like
        Porosity ``p_g`` of the clean gravel framework (-).
    fine_porosity : array_like
        Porosity ``p_f`` of a deposit of fines (-).
    bridging_factor : array_like, optional
        ``f_n`` (-), in [0, 1].

    Returns
    -------
    ndarray
        ``beta_sat`` (-), fine solid volume over all solid volume at saturation.
    """
    p_g = np.asarray(gravel_porosity, dtype=np.float64)
    p_f = np.asarray(fine_porosity, dtype=np.float64)
    return (1.0 - p_f) * p_g / (1.0 - p_f * p_g) * np.asarray(bridging_factor, dtype=np.float64)


def _multiply_into(a, t):
    """``a * t``, written into ``t`` when the broadcast shape is ``t``'s (no allocation)."""
    if np.broadcast_shapes(np.shape(a), t.shape) == t.shape:
        return np.multiply(a, t, out=t)
    return np.asarray(a * t)


def trapping_coefficient(fine_fraction, saturation_fraction, zeta0, phi):
    """Trapping coefficient of a layer, Eqs. 1-2 (Cui et al. form).

    ``zeta = zeta_0 exp(phi x / (1 - x))`` with ``x = beta / beta_sat``.  ``zeta`` grows
    without bound as the layer approaches saturation and is ``inf`` at or beyond it (and
    wherever ``beta_sat <= 0``: a layer that can hold no fines traps everything it can,
    i.e. nothing, and seals).

    Parameters
    ----------
    fine_fraction : array_like
        ``beta`` of the layer (-).
    saturation_fraction : array_like
        ``beta_sat`` of the layer (-).
    zeta0 : array_like
        Trapping coefficient of the clean layer, in any unit (1/m, or dimensionless
        ``zeta_0 D``); the result has the same unit.
    phi : array_like
        Clogging exponent (-), >= 0.

    Returns
    -------
    ndarray
        ``zeta`` in the unit of ``zeta0``.
    """
    beta = np.asarray(fine_fraction, dtype=np.float64)
    beta_sat = np.asarray(saturation_fraction, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x = np.asarray(np.divide(beta, beta_sat))   # inf, or nan for 0/0, where beta_sat == 0
        saturated = ~(x < 1.0)
        any_saturated = bool(saturated.any())
        if any_saturated:
            np.copyto(x, 0.0, where=saturated)
        t = np.asarray(np.subtract(1.0, x))
        np.divide(x, t, out=t)                      # x / (1 - x), in place
        t = _multiply_into(phi, t)
        np.exp(t, out=t)
        zeta = _multiply_into(zeta0, t)
    if any_saturated:
        np.copyto(zeta, np.inf, where=saturated)
    return zeta[()]


def gravel_solid_volume(thickness, gravel_porosity):
    """Gravel solid volume per bed area ``V_g = L (1 - p_g)`` (m)."""
    return np.asarray(thickness, dtype=np.float64) * (1.0 - np.asarray(gravel_porosity, dtype=np.float64))


def _ratio_over_complement(x, scale, out=None):
    """``scale * x / (1 - x)`` with one fresh array, or into ``out`` (the hot path of the component)."""
    x = np.asarray(x, dtype=np.float64)
    t = np.asarray(np.subtract(1.0, x, out=out))
    np.divide(x, t, out=t)
    return _multiply_into(scale, t)[()] if out is None else np.multiply(scale, t, out=t)


def fine_fraction_from_volume(fine_volume, thickness, gravel_porosity, out=None):
    """Fine fraction ``beta = V_f / (V_f + V_g)`` (-) of a layer holding ``V_f`` (m); 0 where
    the layer holds no solids at all."""
    v_f = np.asarray(fine_volume, dtype=np.float64)
    total = np.asarray(np.add(v_f, gravel_solid_volume(thickness, gravel_porosity), out=out))
    empty = None if total.size and total.min() > 0.0 else total <= 0.0   # (NaN: min fails, mask clean)
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.divide(v_f, total, out=total)
    if empty is not None and empty.any():
        np.copyto(beta, 0.0, where=empty)
    return beta[()] if out is None else beta


def fine_volume_from_fraction(fine_fraction, thickness, gravel_porosity, out=None):
    """Fine solid volume per bed area ``V_f = V_g beta / (1 - beta)`` (m)."""
    return _ratio_over_complement(fine_fraction, gravel_solid_volume(thickness, gravel_porosity), out)


def porosity_from_volume(fine_volume, thickness, gravel_porosity, out=None):
    """Layer porosity ``p = p_g - V_f / L`` (-)."""
    t = np.divide(np.asarray(fine_volume, dtype=np.float64), np.asarray(thickness, dtype=np.float64), out=out)
    return np.subtract(np.asarray(gravel_porosity, dtype=np.float64), t, out=out)


def fine_capacity(thickness, gravel_porosity, saturation_fraction, out=None):
    """Fine solid volume per bed area a layer holds at saturation (m).

    ``V_f,max = V_g beta_sat / (1 - beta_sat)``: the fine volume at which ``beta`` reaches
    ``beta_sat``.  With ``f_n = 1`` this equals docs/design.md's ``L p_g (1 - p_f)``; for ``f_n < 1``
    it is the capacity that keeps ``beta <= beta_sat`` exactly (``L p_g (1 - p_f) f_n``
    would overshoot ``beta_sat`` slightly), so the two-layer model never exceeds the
    saturation fraction its closure reports.
    """
    return _ratio_over_complement(saturation_fraction, gravel_solid_volume(thickness, gravel_porosity), out)


def exchange_rates_to_trapping(surface_exchange_rate, subsurface_exchange_rate):
    """Optical depths ``zeta L`` of the two layers from measured exchange rates (Eqs. 9-11).

    ``E_sur = trapped_a / q_in`` and ``E_sub = trapped_s / q_in`` give
    ``zeta_a L_a = -ln(1 - E_sur)`` and ``zeta_s L_s = -ln(1 - E_sub / (1 - E_sur))``.

    Returns
    -------
    (ndarray, ndarray)
        ``zeta_a L_a`` and ``zeta_s L_s`` (-); ``inf`` where a layer trapped everything it
        received.
    """
    e_sur = np.asarray(surface_exchange_rate, dtype=np.float64)
    e_sub = np.asarray(subsurface_exchange_rate, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau_a = -np.log1p(-e_sur)
        passed = 1.0 - e_sur
        tau_s = np.where(passed > 0.0, -np.log1p(-np.where(passed > 0.0, e_sub / passed, 0.0)), 0.0)
    return tau_a, tau_s


def trapping_to_exchange_rates(surface_optical_depth, subsurface_optical_depth):
    """Inverse of :func:`exchange_rates_to_trapping`: ``(E_sur, E_sub)`` from ``zeta L``."""
    tau_a = np.asarray(surface_optical_depth, dtype=np.float64)
    tau_s = np.asarray(subsurface_optical_depth, dtype=np.float64)
    e_sur = -np.expm1(-tau_a)
    return e_sur, (1.0 - e_sur) * -np.expm1(-tau_s)


@dataclass
class LayerSplit:
    """Where one step's supply of fines went (all m^3 of fine solids per m^2 of bed = m)."""

    trapped_surface: np.ndarray
    trapped_subsurface: np.ndarray
    passed_below: np.ndarray
    excess: np.ndarray


def surface_acceptance(fine_fraction, saturation_fraction, exponent, out=None):
    """The part of the fines a surface layer stops that it takes in (docs/design.md section 1):
    ``A = 1 - x^kappa``, ``x = beta / beta_sat`` clipped to [0, 1].

    As the surface fills, a growing part of the arriving fines lands on pores already full
    and stays on top (excess); ``kappa`` is a constant of the closure (its
    ``surface_acceptance_exponent``), ``inf`` the hard cap (``A = 1`` below saturation).
    Settled DEM pulses give ``kappa`` about 4 (docs/closure-data.md).
    """
    beta = np.asarray(fine_fraction, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.divide(beta, saturation_fraction, out=out)
    x = np.asarray(x)
    np.nan_to_num(x, copy=False, nan=1.0)                   # beta_sat = 0: nothing goes in
    np.clip(x, 0.0, 1.0, out=x)
    np.power(x, exponent, out=x)
    return np.subtract(1.0, x, out=x)[()]


#: ``Phi^-1(0.85)``: d85 and D15 of lognormals by mass lie ``z85`` geometric standard deviations
#: above and below their geometric means
THROAT_Z85 = 1.0364333894937898
#: The throat ratio d85/D15 at and below which fines sift freely through the gravel's throats:
#: the paper found the size ratio's effect "not significant when it was smaller than 0.1"
#: (uniform sizes, where d85/D15 is d/D); the free-sifting point of a closure file without
#: ``free_sifting_ratio``
FREE_SIFTING_THROAT_RATIO = 0.1
#: The throat ratio d85/D15 at which fines in suspension no longer clog a gravel's throats, the
#: free-sifting point of closures whose DEM data reach d/D 0.1 (``free_sifting_ratio``;
#: docs/design.md section 2): the narrowest throat of a packing of uniform spheres,
#: ``(2/sqrt(3) - 1) D = 0.155 D``, three fines wide, above which a suspension flows through a
#: constriction without clogging (neck-to-particle ratio about 3: Marin et al. 2018, Phys. Rev. E
#: 97, 021102; frictional dry grains need about 5, Zuriguel et al. 2005, i.e. 0.031: this is the
#: upper end).  Not DEM data: the closure-saturation runs at d/D 0.1 still trap in the surface.
CLOG_FREE_THROAT_RATIO = 0.05


def throat_ratio(size_ratio, fine_gsd_sigma=1.0, gravel_gsd_sigma=1.0):
    """``d85 / D15 = (d/D) (sigma_f sigma_g)^z85`` of lognormal sizes by mass (docs/design.md
    section 2): the coarse tail of the fines against the fine tail of the gravel, the ratio of
    filter and bridging criteria (Sherard et al. 1984; Gibson et al. 2009); ``d/D`` for uniform
    sizes."""
    s = np.asarray(fine_gsd_sigma, dtype=np.float64) * np.asarray(gravel_gsd_sigma, dtype=np.float64)
    return (np.asarray(size_ratio, dtype=np.float64) * s ** THROAT_Z85)[()]


def free_sifting_weight(throat, edge, free=FREE_SIFTING_THROAT_RATIO):
    """Weight of a closure's own coefficients below the smallest throat ratio of its data
    (docs/design.md section 2): 1 at and above ``edge``, 0 at and below ``free`` (free sifting),
    linear in ``ln t`` between; ``edge <= free`` gives 1 above ``free`` and 0 at and below it."""
    t = np.asarray(throat, dtype=np.float64)
    if edge <= free:
        return np.where(t > free, 1.0, 0.0)[()]
    with np.errstate(divide="ignore"):
        w = (np.log(t) - np.log(free)) / (np.log(edge) - np.log(free))
    return np.clip(w, 0.0, 1.0)[()]


def toward_free_sifting(outputs, weight, gravel_porosity, fine_porosity):
    """Blend a closure's outputs toward free sifting, in place: ``zeta* -> w zeta*``,
    ``beta_sat -> w beta_sat + (1 - w) beta_full`` with ``beta_full`` Eq. 3 at ``f_n = 1``
    (fines pass every throat, no layer stops them, and they fill the voids from the base up).
    ``outputs``: the four closure outputs (arrays of one shape); returns it."""
    w = np.asarray(weight, dtype=np.float64)
    full = saturation_fine_fraction(gravel_porosity, fine_porosity)
    for name in ("zeta_surface", "zeta_subsurface"):
        z = outputs[name]
        with np.errstate(invalid="ignore"):                # zeta* may be inf (a full layer): inf * 0 is 0 here
            z[...] = np.where(w > 0.0, w * z, 0.0)
    for name in ("beta_sat_surface", "beta_sat_subsurface"):
        b = outputs[name]
        b[...] = w * b + (1.0 - w) * full
    return outputs


def surface_passage_weight(throat, entry_edge, no_entry_edge):
    """Weight ``g`` of the share of fines a surface layer lets through, by throat ratio
    (docs/design.md section 2, "No entry above the data's entry edge"): 1 at and below
    ``entry_edge`` (the largest throat ratio d85/D15 at which a closure's DEM data put fines
    below the surface), 0 at and above ``no_entry_edge`` (the smallest above it, where none
    entered), linear in ``ln t`` between; ``no_entry_edge <= 0`` (off) gives 1 everywhere."""
    t = np.asarray(throat, dtype=np.float64)
    if not no_entry_edge > 0.0:
        return np.ones_like(t)[()]
    if not entry_edge < no_entry_edge:
        return np.where(t < no_entry_edge, 1.0, 0.0)[()]
    with np.errstate(divide="ignore"):
        g = (np.log(no_entry_edge) - np.log(t)) / (np.log(no_entry_edge) - np.log(entry_edge))
    g = np.where(t <= entry_edge, 1.0, np.where(t >= no_entry_edge, 0.0, g))     # exact at the edges
    return np.clip(g, 0.0, 1.0)[()]


def toward_no_entry(outputs, weight):
    """Scale the surface layer's passage by ``g`` (:func:`surface_passage_weight`), in place:
    ``zeta*_surface -> zeta*_surface / g`` (``inf`` where ``g = 0``), so that the share passed
    through a surface of ``n_a`` grain diameters, ``exp(-zeta* n_a / g)``, falls to 0 at the
    no-entry edge whatever ``n_a``; ``g = 1`` changes nothing.  ``outputs``: the four closure
    outputs (arrays of one shape); returns it."""
    g = np.asarray(weight, dtype=np.float64)
    z = outputs["zeta_surface"]
    with np.errstate(divide="ignore", invalid="ignore"):
        z[...] = np.where(g > 0.0, z / np.where(g > 0.0, g, 1.0), np.inf)
    return outputs


def two_layer_split(supply, surface_optical_depth, subsurface_optical_depth,
                    surface_room, subsurface_room, base="impermeable", *, out=None, work=None,
                    acceptance=None):
    """Split one step's supply of fines between the two layers (docs/design.md section 1).

    ::

        trapped_a = q_in dt (1 - exp(-zeta_a L_a)) A  capped by the surface room; the rest
                                                    (1 - A of it, and the surplus over the
                                                    room) joins excess (a full surface seals)
        passed_a  = q_in dt exp(-zeta_a L_a)
        trapped_s = passed_a (1 - exp(-zeta_s L_s))  capped by the subsurface room
        passed_s  = passed_a - trapped_s   base="open": leaves the two layers (passed_below);
                                           base="impermeable": fills the subsurface
                                           bottom-up up to its room, then the surface from
                                           below up to its room (counted as trapped there);
                                           the rest is excess (what no layer could take)

    so ``supply = trapped_surface + trapped_subsurface + passed_below + excess`` to
    round-off.  With an impermeable base the subsurface thus takes ``min(passed_a, room)``
    whatever ``zeta_s`` (trapped or filled from the bottom up), which is how it is computed.
    Written with in-place operations into fresh arrays, or into ``out`` (the component calls
    it on every active node each step).

    Parameters
    ----------
    supply : array_like
        Fine solid volume per bed area arriving on the surface this step, ``q_in dt`` (m).
    surface_optical_depth, subsurface_optical_depth : array_like
        ``zeta_a L_a`` and ``zeta_s L_s`` (-), may be ``inf``; ``subsurface_optical_depth``
        may be None with ``base="impermeable"`` (it does not matter there).
    surface_room, subsurface_room : array_like
        Capacity left in each layer, ``V_f,max - V_f`` (m); negative values count as 0.
    base : {"impermeable", "open"}
        What lies below the subsurface layer.
    acceptance : array_like, optional
        ``A`` of :func:`surface_acceptance` (-): the part of the fines the surface stops that
        it takes in; default 1 (the hard cap).  What fills the surface from below (a full
        subsurface over an impermeable base) is not affected.
    out : LayerSplit, optional
        Four float64 arrays of the broadcast shape to write the result into.
    work : ndarray, optional
        A fifth such array, overwritten (scratch); only with ``out``.

    Returns
    -------
    LayerSplit
        Arrays of the broadcast shape (scalars for scalar inputs); ``out`` if given.
    """
    if base not in ("impermeable", "open"):
        raise ValueError(f"base must be 'impermeable' or 'open', got {base!r}")
    if base == "open" and subsurface_optical_depth is None:
        raise ValueError("two_layer_split: base='open' needs the subsurface optical depth")
    shape = np.broadcast_shapes(np.shape(supply), np.shape(surface_optical_depth),
                                np.shape(subsurface_optical_depth), np.shape(surface_room),
                                np.shape(subsurface_room))
    if out is None:
        trapped_a, trapped_s, excess, work, room = (np.empty(shape) for _ in range(5))
    else:
        trapped_a, trapped_s, excess, work, room = (out.trapped_surface, out.trapped_subsurface, out.excess,
                                                    out.passed_below, work)
    # work = passed_a = supply exp(-zeta_a L_a); excess = what the surface wants to trap
    np.negative(surface_optical_depth, out=work)
    np.exp(work, out=work)
    np.multiply(supply, work, out=work)
    np.subtract(supply, work, out=excess)
    np.maximum(surface_room, 0.0, out=trapped_a)
    if acceptance is None:
        np.minimum(excess, trapped_a, out=trapped_a)
    else:                                               # what the surface takes in of it
        np.minimum(np.multiply(excess, acceptance, out=room), trapped_a, out=trapped_a)
    np.subtract(excess, trapped_a, out=excess)          # the rest stays on top: excess
    room = np.maximum(subsurface_room, 0.0, out=room)
    if base == "impermeable":
        # trapped or filling bottom-up, what passes the surface stays in the subsurface until
        # it is full: min(passed_a (1 - exp(-zeta_s L_s)), room) + the bottom-up fill of the
        # rest up to the room left is min(passed_a, room), whatever zeta_s
        np.minimum(work, room, out=trapped_s)
        np.subtract(work, trapped_s, out=work)          # what a full subsurface sends back up
        np.maximum(surface_room, 0.0, out=room)         # fills the surface from below
        np.subtract(room, trapped_a, out=room)
        np.minimum(work, room, out=room)
        np.add(trapped_a, room, out=trapped_a)
        np.subtract(work, room, out=work)
        np.add(excess, work, out=excess)
        work.fill(0.0)
    else:
        # trapped_s = passed_a (1 - exp(-zeta_s L_s)), capped by the subsurface room
        np.negative(subsurface_optical_depth, out=trapped_s)
        np.exp(trapped_s, out=trapped_s)
        np.multiply(work, trapped_s, out=trapped_s)
        np.subtract(work, trapped_s, out=trapped_s)
        np.minimum(trapped_s, room, out=trapped_s)
        np.subtract(work, trapped_s, out=work)          # passed below
    passed_below = work
    if out is not None:
        return out
    return LayerSplit(trapped_a[()], trapped_s[()], passed_below[()], excess[()])


@dataclass
class LayerRearrangement:
    """The two layers after a bed elevation change, and where the fines went (all m: fine
    solids per bed area); see :func:`rearrange_layers`.

    ``surface_volume + subsurface_volume + eroded + transferred_below`` equals the fine volume
    before plus ``deposited_with_gravel``, to round-off.
    """

    surface_volume: np.ndarray
    subsurface_volume: np.ndarray
    deposited_with_gravel: np.ndarray
    eroded: np.ndarray
    transferred_below: np.ndarray


#: Increments of an aggradation applied one by one before the closed-form remainder
#: (:func:`rearrange_layers`): with the default ``mixing_weight`` the surface reaches its
#: fixed point to round-off in about 50, so the cap binds only for ``alpha`` below ~0.03.
MAX_EXACT_INCREMENTS = 1024


def _power_difference_quotient(x, y, x_minus_y, n):
    """``sum_{j<n} x^(n-1-j) y^j = (x^n - y^n) / (x - y)`` for ``x, y`` in [0, 1], ``n >= 0``.

    ``x_minus_y`` is passed computed from the model's parameters (not as a difference of the
    rounded ``x`` and ``y``), so the quotient keeps its precision as ``x -> y``: with
    ``hi = max(x, y)`` and ``g = |x - y|``, ``x^n - y^n = hi^n (1 - (1 - g/hi)^n) sign``, and
    ``1 - (1 - g/hi)^n = -expm1(n log1p(-g/hi))`` has no cancellation.  ``x == y`` gives
    ``n x^(n-1)``; ``n`` may be far beyond the int64 range (``n = 1e22``: the powers vanish).
    """
    hi = np.maximum(x, y)
    gap = np.abs(x_minus_y)
    n = np.asarray(n, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        same = n * np.power(hi, n - 1.0)
        # gap <= hi up to the rounding of x and y: clip the ratio (1 = the smaller is 0)
        apart = np.power(hi, n) * -np.expm1(n * np.log1p(-np.minimum(gap / hi, 1.0))) / gap
        out = np.where(gap > 0.0, apart, same)
    return np.where(n > 0.0, out, 0.0)


def _power_minus_one(c, n):
    """``(1 - c)^n - 1`` for ``c`` in [0, 1] without the cancellation of ``1 - c`` and ``- 1``
    (so a tiny change moves a layer by a tiny, accurate amount)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(n > 0.0, np.expm1(n * np.log1p(-c)), 0.0)


def _aggrade_by_increments(v_a, v_s, n_increments, h, l_a, l_s, p_g, alpha, beta_deposit, max_exact):
    """The first increments of an aggradation one by one (the rule of :func:`rearrange_layers`),
    in place on ``v_a``, ``v_s``; returns how many each node took.  A node stops after its
    ``n_increments``, after ``max_exact``, or once its surface is so close to its fixed point
    ``V* = L_a (1 - p_g) r_d`` that the linearised remainder is exact to round-off."""
    r_d = beta_deposit / (1.0 - beta_deposit)
    g_a = gravel_solid_volume(l_a, p_g)
    v_star = g_a * r_d
    curvature = (1.0 - alpha) * (1.0 - beta_deposit) / (1.0 - (1.0 - alpha) * beta_deposit)
    tolerance = np.finfo(np.float64).eps * (v_a + v_s + v_star)
    done = np.zeros(v_a.shape)
    live = np.arange(v_a.size)
    for k in range(int(max_exact)):
        if k:  # drop the nodes that are finished (all their increments, or converged)
            w = v_a[live] - v_star[live]
            finished = (n_increments[live] <= k) | (curvature[live] * w * w <= g_a[live] * tolerance[live])
            live = live[~finished]
        if live.size == 0:
            break
        hk, la, ls, pg = h[live], l_a[live], l_s[live], p_g[live]
        va, vs, bd = v_a[live], v_s[live], beta_deposit[live]
        f_transfer = alpha[live] * fine_fraction_from_volume(va, la, pg) + (1.0 - alpha[live]) * bd
        v_transfer = fine_volume_from_fraction(f_transfer, hk, pg)
        v_a[live] = va + fine_volume_from_fraction(bd, hk, pg) - v_transfer
        v_s[live] = vs - vs * (hk / ls) + v_transfer
        done[live] += 1.0
    return done


def rearrange_layers(surface_volume, subsurface_volume, bed_elevation_change, surface_thickness,
                     subsurface_thickness, gravel_porosity, mixing_weight=0.3, deposit_fine_fraction=0.0,
                     substrate_fine_fraction=0.0, *, max_exact_increments=MAX_EXACT_INCREMENTS):
    r"""Move the boundaries of the two layers by a bed elevation change (docs/design.md section 1).

    Both layers keep their thicknesses ``L_a``, ``L_s``.  The change ``dz`` of a node is
    applied as ``N = max(ceil(|dz| / min(L_a, L_s)), 1)`` equal increments ``h = |dz| / N``
    (no thicker than a layer), each by the rule (volumes ``V`` of fine solids per bed area,
    ``r(beta) = beta / (1 - beta)``, so a thickness ``h`` of gravel of fine fraction ``beta``
    carries ``(1 - p_g) h r(beta)`` of fines):

    * aggradation: a deposit of thickness ``h`` and fine fraction ``beta_d`` lands on the
      surface; a thickness ``h`` passes from the surface to the subsurface with fine fraction
      ``f_I = alpha beta_a + (1 - alpha) beta_d`` (Toro-Escobar et al. 1996, ``alpha`` =
      ``mixing_weight``); the subsurface buries ``h`` of its own mixture below the layers::

          V_a <- V_a + (1 - p_g) h r(beta_d) - (1 - p_g) h r(f_I)
          V_s <- V_s (1 - h / L_s) + (1 - p_g) h r(f_I)

    * degradation: the top ``h`` of the surface is eroded with its mixture, ``h`` of the
      subsurface enters the surface, the subsurface takes ``h`` from the substrate (fine
      fraction ``beta_b``)::

          V_a <- V_a (1 - h / L_a) + V_s h / L_s
          V_s <- V_s (1 - h / L_s) + (1 - p_g) h r(beta_b)

    This function gives the result of the ``N`` increments at a cost that does not grow
    with ``N`` (``bed_elevation_change=1e20`` returns at once).  Derivation:

    *Degradation* is affine: with ``a = 1 - h/L_a``, ``s = 1 - h/L_s`` and the fixed points
    ``V_s* = L_s (1 - p_g) r(beta_b)``, ``V_a* = (L_a / L_s) V_s*`` (both layers of the
    substrate's mixture; ``"subsurface"``: ``V_s* = V_s``), ``V_s,j = V_s* + s^j (V_s - V_s*)``
    and the surface recursion ``V_a,j+1 = a V_a,j + (h/L_s) V_s,j`` sums as a geometric series::

        V_s,N = V_s* + s^N (V_s - V_s*)
        V_a,N = V_a* + a^N (V_a - V_a*) + (h / L_s) (V_s - V_s*) Q(a, s, N),
        Q(x, y, N) = sum_{j<N} x^(N-1-j) y^j = (x^N - y^N) / (x - y)

    exactly, to round-off.  It is evaluated as a change of the state
    (``V_s + (s^N - 1)(V_s - V_s*)``, ``s^N - 1 = expm1(N log1p(-h/L_s))``), so a tiny ``dz``
    moves the layers by a tiny, accurate amount even far from the fixed point.

    *Aggradation*: the subsurface is affine given the transfers, but the transfer
    ``(1 - p_g) h r(f_I)`` is a Moebius function of ``u = V_a / (L_a (1 - p_g))``:
    ``R(u) = ((alpha + c) u + c) / ((1 - alpha)(1 - beta_d) u + 1 - c)``, ``c = (1 - alpha)
    beta_d``.  Its fixed point ``u* = r(beta_d)`` (a surface of the deposit's mixture passes
    the deposit on) makes the denominator 1, so with ``w = u - u*``,
    ``R(u* + w) = r(beta_d) + alpha w / (1 + rho w)``, ``rho = (1 - alpha)(1 - beta_d)``, and
    one increment maps ``w -> w (1 - k alpha / (1 + rho w))``, ``k = h / L_a <= 1``: a
    monotone contraction to 0 (``1 + rho w >= 1 - (1 - alpha) beta_d >= k alpha``).  The
    increments are applied one by one (at most ``max_exact_increments``, and only while the
    surface is away from its fixed point); the remaining ``M`` follow the linearisation
    ``w -> lambda w``, ``lambda = 1 - k alpha``, under which both layers are affine again
    (evaluated as changes of the state, as above)::

        V_a,M = V_a* + lambda^M delta,   delta = V_a - V_a*,  V_a* = L_a (1 - p_g) r(beta_d)
        V_s,M = V_s* + s^M (V_s - V_s*) + alpha k delta Q(lambda, s, M),  V_s* = L_s (1 - p_g) r(beta_d)

    Tolerance: the remainder's error obeys ``e_{m+1} = lambda e_m + k alpha rho w_m^2 /
    (1 + rho w_m)``, so ``|e| <= rho w_K^2 / (1 - (1 - alpha) beta_d)`` (units of ``u``;
    ``w_K`` where the remainder starts).  A node switches to it once this bound is below the
    round-off of its column (``eps (V_a + V_s + V_a*)``), or after ``max_exact_increments``
    ``K`` (``|w_K| <= |w_0| (1 - k alpha / (1 + rho w_0))^K``: binding only for small
    ``alpha``; ``alpha = 0.01``, ``u_0 = 0.1``, ``K = 1024``: about 1e-9 of ``u_0``).  For
    ``N <= K`` the result is that of the increments to round-off; ``alpha`` in {0, 1} is
    linear, hence exact, for any ``N``.  The bookkeeping follows from the layers' balances:
    ``deposited_with_gravel = (1 - p_g) |dz| r(beta_d)``, ``transferred_below`` = fines
    buried below the subsurface minus those taken from the substrate (``-(|dz| / L_s) V_s*``
    on degradation), ``eroded`` = what left with the eroded top.

    Parameters
    ----------
    surface_volume, subsurface_volume : array_like
        Fine solid volume per bed area in each layer before the change, ``V_a``, ``V_s`` (m).
    bed_elevation_change : array_like
        ``dz`` (m), finite; > 0 aggradation, < 0 degradation.
    surface_thickness, subsurface_thickness : array_like
        ``L_a``, ``L_s`` (m), > 0.
    gravel_porosity : array_like
        ``p_g`` (-), in (0, 1).
    mixing_weight : array_like, optional
        ``alpha`` (-), in [0, 1].
    deposit_fine_fraction : array_like, optional
        ``beta_d`` of deposited gravel (-), in [0, 1).
    substrate_fine_fraction : array_like or "subsurface", optional
        ``beta_b`` of the substrate below the subsurface (-), in [0, 1), or "subsurface":
        the subsurface's own fraction.
    max_exact_increments : int, optional
        Aggradation increments applied one by one at most (>= 1).

    Returns
    -------
    LayerRearrangement
        Fresh float64 arrays of the broadcast shape (m).

    Examples
    --------
    Three increments of an aggradation of 0.05 m on layers of 0.02 and 0.05 m:

    >>> out = rearrange_layers(0.001, 0.002, 0.05, 0.02, 0.05, 0.4, mixing_weight=1.0)
    >>> v_a, v_s = 0.001, 0.002
    >>> for _ in range(3):  # alpha = 1, clean deposit: f_I = beta_a, V_transfer = V_a h / L_a
    ...     v_a, v_s = v_a - v_a * (0.05 / 3) / 0.02, v_s * (1 - (0.05 / 3) / 0.05) + v_a * (0.05 / 3) / 0.02
    >>> bool(abs(out.surface_volume - v_a) < 1e-18 and abs(out.subsurface_volume - v_s) < 1e-18)
    True
    >>> total = out.surface_volume + out.subsurface_volume + out.eroded + out.transferred_below
    >>> bool(abs(total - 0.003) < 1e-18)
    True
    """
    subsurface_mix = isinstance(substrate_fine_fraction, str)
    if subsurface_mix and substrate_fine_fraction != "subsurface":
        raise ValueError(f"substrate_fine_fraction must be in [0, 1) or 'subsurface', "
                         f"got {substrate_fine_fraction!r}")
    if int(max_exact_increments) < 1:
        raise ValueError(f"max_exact_increments must be >= 1, got {max_exact_increments!r}")
    args = [surface_volume, subsurface_volume, bed_elevation_change, surface_thickness, subsurface_thickness,
            gravel_porosity, mixing_weight, deposit_fine_fraction] + ([] if subsurface_mix else
                                                                      [substrate_fine_fraction])
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in args))
    shape = arrays[0].shape
    v_a, v_s, dz, l_a, l_s, p_g, alpha, beta_d = (a.ravel() for a in arrays[:8])
    beta_b = None if subsurface_mix else arrays[8].ravel()
    n_increments = np.maximum(np.ceil(np.abs(dz) / np.minimum(l_a, l_s)), 1.0)
    columns = (v_a, v_s, n_increments, np.abs(dz) / n_increments, l_a, l_s, p_g)
    out = [v_a.copy(), v_s.copy(), np.zeros(v_a.shape), np.zeros(v_a.shape), np.zeros(v_a.shape)]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        for where, move in ((np.flatnonzero(dz > 0.0), _aggrade), (np.flatnonzero(dz < 0.0), _degrade)):
            if where.size:
                extra = (alpha[where], beta_d[where], max_exact_increments) if move is _aggrade else (
                    None if beta_b is None else beta_b[where],)
                for target, values in zip(out, move(*(c[where] for c in columns), *extra)):
                    target[where] = values
    return LayerRearrangement(*(x.reshape(shape)[()] for x in out))


def _aggrade(v_a, v_s, n, h, l_a, l_s, p_g, alpha, beta_d, max_exact):
    """Aggradation by ``n`` increments ``h`` (the derivation of :func:`rearrange_layers`):
    exact increments first, then the linearised remainder in closed form. Returns
    ``(V_a, V_s, deposited, eroded = 0, transferred_below)``."""
    va, vs = v_a.copy(), v_s.copy()
    remaining = n - _aggrade_by_increments(va, vs, n, h, l_a, l_s, p_g, alpha, beta_d, max_exact)
    r_d = beta_d / (1.0 - beta_d)
    delta = va - gravel_solid_volume(l_a, p_g) * r_d
    vs_star = gravel_solid_volume(l_s, p_g) * r_d
    quotient = _power_difference_quotient(1.0 - alpha * h / l_a, 1.0 - h / l_s, h * (l_a - alpha * l_s) / (l_a * l_s),
                                          remaining)
    # written as changes of the state, (x^M - 1) by expm1: exact to the state's round-off
    new_a = np.maximum(va + _power_minus_one(alpha * h / l_a, remaining) * delta, 0.0)
    new_s = np.maximum(vs + _power_minus_one(h / l_s, remaining) * (vs - vs_star)
                       + alpha * (h / l_a) * delta * quotient, 0.0)
    deposited = gravel_solid_volume(n * h, p_g) * r_d
    return new_a, new_s, deposited, np.zeros(v_a.shape), v_a + v_s + deposited - new_a - new_s


def _degrade(v_a, v_s, n, h, l_a, l_s, p_g, beta_b):
    """Degradation by ``n`` increments ``h`` in closed form (:func:`rearrange_layers`);
    ``beta_b`` None: the substrate has the subsurface's mixture. Returns
    ``(V_a, V_s, deposited = 0, eroded, transferred_below)``."""
    vs_star = v_s if beta_b is None else fine_volume_from_fraction(beta_b, l_s, p_g)
    va_star = vs_star * (l_a / l_s)
    quotient = _power_difference_quotient(1.0 - h / l_a, 1.0 - h / l_s, h * (l_a - l_s) / (l_a * l_s), n)
    # as changes of the state (see _aggrade); round-off may take a volume that should be 0 a
    # few ulps below it: clip
    new_s = np.maximum(v_s + _power_minus_one(h / l_s, n) * (v_s - vs_star), 0.0)
    new_a = np.maximum(v_a + _power_minus_one(h / l_a, n) * (v_a - va_star) + (h / l_s) * (v_s - vs_star) * quotient,
                       0.0)
    transferred = -(n * h / l_s) * vs_star
    eroded = np.maximum(v_a + v_s - transferred - new_a - new_s, 0.0)
    return new_a, new_s, np.zeros(v_a.shape), eroded, transferred
