"""Reliability of the infiltrator inside a coupled landlab river model
(examples/gravel_river.py: FlowAccumulator + GravelRiverTransporter + wash load +
FineSedimentInfiltrator): conservation of fines (docs/design.md section 1), the bounds of
Eqs. 3-4 (0 <= beta <= beta_sat, p_g p_f <= p <= p_g) at every node and step, and a bad
field written by another component stopping the step without changing anything."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

GRAVEL_POROSITY = 0.43
FINE_POROSITY = 0.43
GRAVEL_DIAMETER = 0.02
FINE_DIAMETER = 0.004
DT = 0.01 * 365.25 * 86400.0  # s


from example_modules import load_example


def mechanics_parameters():
    """The packaged CuiClosure parameters set to the regime these bookkeeping tests are about,
    whatever the shipped fit says (its regimes are tests/test_component_regimes.py's): at
    d/D = 0.2 a surface that saturates below the subsurface (degradation brings it subsurface
    material richer in fines than it can hold), the hard cap (no acceptance exponent: a surface
    reaches beta_sat exactly), no free-sifting blend, no no-entry gate."""
    from bedsorting.closure import CuiClosure

    p = copy.deepcopy(CuiClosure().parameters)
    for key in ("surface_acceptance_exponent", "free_sifting_edge", "entry_edge", "no_entry_edge"):
        p.pop(key, None)
    # coefficient functions of their own (an earlier fit's, surface midpoint moved to 0.15), so
    # that a refit of the shipped parameters leaves these tests' regime alone
    p["layers"] = {
        "surface": {"bridging_midpoint": 0.15, "bridging_width": 0.101, "phi": 1.361, "reference_size_ratio": 0.2,
                    "zeta0_at_reference": 0.375, "zeta0_log_slope": 5.631},
        "subsurface": {"bridging_midpoint": 0.280, "bridging_width": 0.0564, "phi": 1.065,
                       "reference_size_ratio": 0.2, "zeta0_at_reference": 0.361, "zeta0_log_slope": 5.687}}
    return p


def saturation_fractions():
    """beta_sat of both layers by hand: Eqs. 3-4 with the Cui bridging factor
    f_n = 1 / (1 + exp((d/D - s_mid) / w)) of mechanics_parameters()."""
    layers = mechanics_parameters()["layers"]
    out = []
    for layer in ("surface", "subsurface"):
        c = layers[layer]
        f_n = 1.0 / (1.0 + np.exp((FINE_DIAMETER / GRAVEL_DIAMETER - c["bridging_midpoint"]) / c["bridging_width"]))
        out.append((1.0 - FINE_POROSITY) * GRAVEL_POROSITY / (1.0 - FINE_POROSITY * GRAVEL_POROSITY) * f_n)
    return out


def small_river(closure=None):
    from bedsorting.closure import CuiClosure

    gravel_river = load_example("gravel_river")
    return gravel_river.GravelRiverModel(
        n_rows=4, n_cols=8, depression_finder=None, flow_update_interval=10,
        closure=CuiClosure(mechanics_parameters()) if closure is None else closure, wash_load_yield=3000.0,
        capture_fraction=0.3, gravel_diameter=GRAVEL_DIAMETER,
        fine_diameter=FINE_DIAMETER, gravel_porosity=GRAVEL_POROSITY, fine_porosity=FINE_POROSITY)


N_STEPS = 10_000


@pytest.fixture(scope="module")
def coupled_run():
    """10,000 coupled steps; per step the extremes of the layer states are recorded."""
    model = small_river()
    at = model.grid.at_node
    core = model.core
    beta_a, beta_s = at["bed_surface__fine_fraction"], at["bed_subsurface__fine_fraction"]
    por_a, por_s = at["bed_surface__porosity"], at["bed_subsurface__porosity"]
    sat_a, sat_s = saturation_fractions()
    record = {k: np.empty(N_STEPS) for k in ("beta_min", "beta_a_over_sat", "beta_s_over_sat", "por_min",
                                             "por_max", "dz_min", "dz_max")}
    degrading_at_worst = np.zeros(N_STEPS, dtype=bool)
    residuals = []
    for i in range(N_STEPS):
        model.advance(DT)
        a, s = beta_a[core], beta_s[core]
        ratio_a = a / sat_a
        worst = int(np.argmax(ratio_a))
        dz = model.bed_change[core]
        record["beta_min"][i] = min(a.min(), s.min())
        record["beta_a_over_sat"][i] = ratio_a[worst]
        record["beta_s_over_sat"][i] = s.max() / sat_s
        record["por_min"][i] = min(por_a[core].min(), por_s[core].min())
        record["por_max"][i] = max(por_a[core].max(), por_s[core].max())
        record["dz_min"][i], record["dz_max"][i] = dz.min(), dz.max()
        degrading_at_worst[i] = dz[worst] < 0.0
        if (i + 1) % 2000 == 0:
            mb = model.infiltrator.mass_balance()
            residuals.append((mb["residual"], mb["supplied"]))
    record["degrading_at_worst"] = degrading_at_worst
    return model, record, residuals


def test_ten_thousand_coupled_steps_conserve_fines(coupled_run):
    model, record, residuals = coupled_run
    for residual, supplied in residuals:  # every 2000 steps
        assert supplied > 0.0 and abs(residual) <= 1e-12 * supplied
    mb = model.infiltrator.mass_balance()
    assert abs(mb["residual"]) <= 1e-12 * mb["supplied"]
    budget = model.river_budget()
    assert abs(budget.residual) <= 1e-12 * (budget.produced_abrasion + budget.produced_yield)
    # the run went through the regimes the bounds are about
    assert (record["dz_max"] > 0).any() and (record["dz_min"] < 0).any()
    assert record["beta_a_over_sat"].max() >= 1.0 - 1e-9  # the surface saturated
    assert mb["excess"] > 0.0 and mb["eroded"] > 0.0 and mb["transferred_below"] != 0.0


def test_ten_thousand_coupled_steps_keep_porosity_and_subsurface_bounds(coupled_run):
    _, record, _ = coupled_run
    tol = 1e-12
    assert record["beta_min"].min() >= 0.0
    assert record["beta_s_over_sat"].max() <= 1.0 + tol
    assert record["por_min"].min() >= GRAVEL_POROSITY * FINE_POROSITY - tol
    assert record["por_max"].max() <= GRAVEL_POROSITY + tol


def test_ten_thousand_coupled_steps_keep_surface_below_saturation(coupled_run):
    """Eqs. 3-4 bound the surface too, through degradation (subsurface material of the higher
    beta_sat_subsurface entering the surface) and aggradation alike."""
    model, record, residuals = coupled_run
    sat_a, sat_s = saturation_fractions()
    assert sat_a < sat_s  # d/D = 0.2 with mechanics_parameters(): a surface that may take
    # subsurface material richer in fines than it can hold
    tol = 1e-12
    ratio = record["beta_a_over_sat"]
    assert ratio.max() <= 1.0 + tol, (f"{(ratio > 1.0 + tol).sum()} of {N_STEPS} steps end with a surface "
                                      f"fine fraction above beta_sat_surface, by up to {ratio.max() - 1.0:.2e}")
    assert record["beta_s_over_sat"].max() <= 1.0 + tol
    # the surface did saturate while the bed degraded there: the regime of the bound
    at_sat = ratio >= 1.0 - 1e-9
    assert (at_sat & record["degrading_at_worst"]).any()
    # fines capped off a layer are part of the excess returned to the flow (whether the
    # packaged closure's fit releases any here depends on the fit; the cap itself is
    # checked against hand computations in test_component_bookkeeping.py)
    mb = model.infiltrator.mass_balance()
    assert 0.0 <= mb["released"] <= mb["excess"]
    for residual, supplied in residuals:
        assert abs(residual) <= 1e-12 * supplied
    assert abs(mb["residual"]) <= 1e-12 * mb["supplied"]
    assert record["por_min"].min() >= GRAVEL_POROSITY * FINE_POROSITY - tol
    assert record["por_max"].max() <= GRAVEL_POROSITY + tol


class QuarterSurfaceSaturation:
    """The Cui closure of mechanics_parameters() with beta_sat_surface quartered: a fit whose
    surface holds far fewer fines than the subsurface, so degradation brings fine-rich
    subsurface material into the surface."""

    def __init__(self):
        from bedsorting.closure import CuiClosure

        self.base = CuiClosure(mechanics_parameters())
        self.valid_ranges = self.base.valid_ranges

    def evaluate(self, **inputs):
        out = dict(self.base.evaluate(**inputs))
        out["beta_sat_surface"] = 0.25 * np.asarray(out["beta_sat_surface"])
        return out


def test_coupled_degradation_into_a_low_saturation_surface_releases_fines_and_stays_bounded():
    closure = QuarterSurfaceSaturation()
    model = small_river(closure=closure)
    sat = closure.evaluate(size_ratio=FINE_DIAMETER / GRAVEL_DIAMETER, gravel_porosity=GRAVEL_POROSITY,
                           fine_porosity=FINE_POROSITY, gravel_gsd_sigma=1.0, fine_gsd_sigma=1.0,
                           beta_surface=0.0, beta_subsurface=0.0)
    sat_a, sat_s = float(sat["beta_sat_surface"]), float(sat["beta_sat_subsurface"])
    assert sat_a < 0.3 * sat_s
    at, core = model.grid.at_node, model.core
    worst_a = worst_s = 0.0
    for _ in range(3000):
        model.advance(DT)
        worst_a = max(worst_a, at["bed_surface__fine_fraction"][core].max() / sat_a)
        worst_s = max(worst_s, at["bed_subsurface__fine_fraction"][core].max() / sat_s)
    assert worst_a <= 1.0 + 1e-12 and worst_s <= 1.0 + 1e-12
    mb = model.infiltrator.mass_balance()
    assert mb["released"] > 0.0 and mb["excess"] >= mb["released"]
    assert abs(mb["residual"]) <= 1e-12 * mb["supplied"]
    # the released fines go back to the flow with the excess: the river budget still closes
    budget = model.river_budget()
    assert abs(budget.residual) <= 1e-12 * (budget.produced_abrasion + budget.produced_yield)


def _state(model):
    at = model.grid.at_node
    return ({name: at[name].copy() for name in at.keys()}, model.infiltrator.mass_balance(),
            copy.deepcopy(model.budget), model.time)


def _assert_same_state(before, after):
    fields_before, mb_before, budget_before, time_before = before
    fields_after, mb_after, budget_after, time_after = after
    assert fields_before.keys() == fields_after.keys()
    for name, values in fields_before.items():
        assert np.array_equal(values, fields_after[name], equal_nan=True), name
    assert mb_after == mb_before
    assert budget_after == budget_before and time_after == time_before


def _nan_supply(model, node):
    model.supply[node] = np.nan


def _negative_supply(model, node):
    model.supply[node] = -1e-9


def _nan_bed_change(model, node):
    model.bed_change[node] = np.nan


def _fine_fraction_above_one(model, node):
    model.grid.at_node["bed_surface__fine_fraction"][node] = 1.5


@pytest.mark.parametrize("corrupt, field", [
    (_nan_supply, "fine_sediment__supply_flux"),
    (_negative_supply, "fine_sediment__supply_flux"),
    (_nan_bed_change, "bed_elevation_change"),
    (_fine_fraction_above_one, "bed_surface__fine_fraction"),
])
def test_bad_field_mid_run_stops_the_step_and_changes_nothing(corrupt, field):
    model = small_river()
    for _ in range(30):
        model.advance(DT)
    node = int(model.core[len(model.core) // 2])
    model.route_flow_and_gravel(DT)
    model.supply_fines(DT)
    good_supply = model.supply.copy()
    good_bed_change = model.bed_change.copy()
    good_beta = model.grid.at_node["bed_surface__fine_fraction"].copy()
    corrupt(model, node)
    before = _state(model)
    with pytest.raises(ValueError, match=field) as error:
        model.infiltrate(DT)
    assert f"node {node}" in str(error.value)
    _assert_same_state(before, _state(model))
    # repaired, the same step goes through and the run carries on conserving fines
    model.supply[:] = good_supply
    model.bed_change[:] = good_bed_change
    model.grid.at_node["bed_surface__fine_fraction"][:] = good_beta
    model.infiltrate(DT)
    for _ in range(10):
        model.advance(DT)
    mb = model.infiltrator.mass_balance()
    assert abs(mb["residual"]) <= 1e-12 * mb["supplied"]
    budget = model.river_budget()
    assert abs(budget.residual) <= 1e-12 * (budget.produced_abrasion + budget.produced_yield)
