"""Closure data from settled pulses (surrogate.pulse_data), their fit (surrogate.pulse_training)
and the replay of a pulse run in the component (analysis.replay), on synthetic run folders
whose answers are known by construction."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from bedsorting.analysis.replay import (bed_spread, bed_spread_table, dataset_pulse_runs, load_pulse_run, replay,
                                       select_acceptance_exponent)
from bedsorting.experiments.config import load_config
from bedsorting.surrogate import torch_physics
from bedsorting.surrogate.cui_net import CuiNet
from bedsorting.surrogate.pulse_data import PulseDataSettings, build_pulse_dataset, pulse_rows
from bedsorting.surrogate.pulse_training import (PulseFitSettings, _batch, entry_edges, fit_pulse_closure,
                                                 fix_acceptance_exponent, predict_split, pulse_metrics,
                                                 validation_runs)
from bedsorting.surrogate.training import TrainingSettings

D, AREA, P_G, P_F = 0.01, 0.0016, 0.4, 0.4
#: a column like closure-saturation's: surface 2 D (crest level = bed surface), subsurface 5 D,
#: no bed below (the floor under the subsurface)
GEOMETRY = {"area": AREA, "bed_surface_z": 0.07, "edges": [0.0, 0.05, 0.07, 0.07],
            "thickness": [0.02, 0.05], "gravel_volume": [AREA * 0.02 * (1 - P_G), AREA * 0.05 * (1 - P_G)],
            "pore_volume": AREA * 0.07 * P_G, "floor_z": 0.0, "below_gravel_volume": 0.0}


def write_run(folder, size_ratio, changes, fed_count=200, stop_reason="saturation", bed=None, overrides=None):
    """A pulse run folder: config.toml, manifest.json and pulses.json with the given per-pulse
    region changes ``(surface, subsurface, top)`` in m^3 (``bed``: the bed file's hash;
    ``overrides``: more config keys)."""
    folder.mkdir(parents=True)
    cfg = load_config("closure-saturation", {"fines.size_ratio": size_ratio, **(overrides or {})})
    (folder / "config.toml").write_text(cfg.to_toml())
    manifest = {"stop_reason": stop_reason, "bed_surface_z": 0.07}
    if bed is not None:
        manifest["bed"] = {"sha256": bed}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    pulses = []
    for k, (sur, sub, top) in enumerate(changes):
        change = {"below": 0.0, "subsurface": sub, "surface": sur, "crest": 0.0, "top": top}
        pulses.append({"index": k, "fed_volume": sur + sub + top, "fed_count": fed_count, "change": change,
                       "settled": True})
    (folder / "pulses.json").write_text(json.dumps({"pulses": pulses, "summary": {"geometry": GEOMETRY}}))
    return folder


def _v_g(n):
    return n * D * (1 - P_G) * AREA


def test_rows_read_trapping_and_saturation_from_the_pulses(tmp_path):
    v = 1e-6
    # pulse 1: a quarter passes the surface; pulse 2: an eighth; pulse 3: the surface is full
    changes = [(0.75 * v, 0.25 * v, 0.0), (0.875 * v, 0.125 * v, 0.0), (0.0, 0.0, v)]
    run = load_pulse_run(write_run(tmp_path / "r", 0.2, changes))
    rows = pulse_rows(run, PulseDataSettings(fine_porosity=P_F))
    # Eqs. 1-2: E_pass = exp(-zeta*_a n_a), n_a = 2: zeta* = ln 4 / 2, ln 8 / 2
    assert rows["zeta_surface"][:2] == pytest.approx([math.log(4) / 2, math.log(8) / 2], rel=1e-12)
    assert rows["zeta_surface_bound"][:2].tolist() == [0.0, 0.0]
    # nothing passed in pulse 3: a lower bound at E_pass = 1 / (2 N)
    assert rows["zeta_surface"][2] == pytest.approx(math.log(400) / 2) and rows["zeta_surface_bound"][2] == 1.0
    # beta before each pulse = V_f / (V_f + L (1 - p_g) A), by hand
    v_a = 0.75 * v
    assert rows["beta_surface"][1] == pytest.approx(v_a / (v_a + _v_g(2)), rel=1e-12)
    # the saturated end on the last row: the surface holds 1.625 v
    assert rows["beta_sat_surface"][2] == pytest.approx(1.625 * v / (1.625 * v + _v_g(2)), rel=1e-12)
    assert np.isnan(rows["beta_sat_surface"][:2]).all()
    # 0.375 v in 5 D is far below Eq. 3 with f_n = 1 (0.4 * 0.6 / 0.84 = 0.286): the surface
    # sealed above it, so its beta is a lower bound
    assert rows["beta_sat_subsurface_bound"][2] == 1.0
    assert rows["split_top"].tolist() == [0.0, 0.0, 1.0]


def _synthetic_runs(tmp_path, law, ratios, n_pulses=14, pulse=3e-7):
    """Runs whose pulses follow the two-layer split of ``law`` (a CuiNet) exactly."""
    folders = []
    for r in ratios:
        held = np.zeros(2)
        changes = []
        for _ in range(n_pulses):
            beta = held / (held + np.array([_v_g(2), _v_g(5)]))
            t = lambda x: torch.tensor([x], dtype=torch.float64)  # noqa: E731
            with torch.no_grad():
                f_n, zeta0, phi = law.stacked_coefficients(t(r), t(P_G), t(P_F), t(1.0), t(1.0))
                beta_sat = torch_physics.saturation_fine_fraction(t(P_G), t(P_F), f_n)
                b = torch.as_tensor(beta[None, :], dtype=torch.float64)
                zeta = torch_physics.trapping_coefficient(b, beta_sat, zeta0, phi)
                n = torch.tensor([[2.0, 5.0]], dtype=torch.float64)
                room = (torch_physics.layer_volume(beta_sat, n, t(P_G)) - torch_physics.layer_volume(b, n, t(P_G)))
                kept_a, kept_s, top = torch_physics.two_layer_split(
                    t(pulse / AREA / D), torch.clamp(zeta[:, 0], max=1e30) * 2.0, room[:, 0], room[:, 1],
                    b[:, 0] / beta_sat[:, 0], law.acceptance_exponent)
            part = np.array([float(kept_a), float(kept_s), float(top)]) * AREA * D
            changes.append(tuple(part))
            held += part[:2]
        folders.append(write_run(tmp_path / f"r{r:.3f}", r, changes, fed_count=2000))
    return folders


def test_pulse_fit_recovers_the_splits_of_a_known_closure(tmp_path):
    torch.set_default_dtype(torch.float64)
    try:
        law = CuiNet(reference_size_ratio=0.2, sigma_exponents=(0.0, 0.0))
        with torch.no_grad():
            law.midpoint.copy_(torch.tensor([0.32, 0.45]))
            law.log_zeta0.copy_(torch.log(torch.tensor([0.3, 0.1])))
        train = _synthetic_runs(tmp_path, law, [0.12, 0.18, 0.24, 0.3, 0.36])
        held = _synthetic_runs(tmp_path, law, [0.21])
        ds = build_pulse_dataset(train + held, PulseDataSettings(fine_porosity=P_F), test_runs=["r0.210"])
        model, result = fit_pulse_closure(ds, PulseFitSettings(hidden=(8, 8), validation_every=99),
                                          TrainingSettings(optimizer="adam", learning_rate=0.02, max_steps=600,
                                                           patience=600, weight_decay=0.0))
        metrics = pulse_metrics(model, ds, np.flatnonzero(ds.is_test))
    finally:
        torch.set_default_dtype(torch.float32)
    assert metrics["split"]["mae"] < 0.02, metrics
    assert metrics["split"]["max"] < 0.1, metrics


def component_changes(closure, ratio, pulses, volume=6e-7):
    """The per-pulse ``(surface, subsurface, top)`` volumes (m^3) of a one-node component with
    ``closure`` fed ``pulses`` pulses of ``volume`` over the column's area: a 'DEM' run the
    component made."""
    from landlab import RasterModelGrid

    from bedsorting.components import FineSedimentInfiltrator

    grid = RasterModelGrid((3, 3), xy_spacing=1.0)
    supply = grid.add_zeros("fine_sediment__supply_flux", at="node")
    model = FineSedimentInfiltrator(grid, gravel_diameter=D, fine_diameter=ratio * D, gravel_porosity=P_G,
                                    fine_porosity=P_F, closure=closure, out_of_range="clip")
    node, at = grid.core_nodes[0], grid.at_node
    changes = []
    for _ in range(pulses):
        supply[node] = volume / AREA
        model.run_one_step(1.0)
        changes.append(tuple(at[f][node] * AREA for f in ("fine_sediment__surface_trapping_flux",
                                                          "fine_sediment__subsurface_trapping_flux",
                                                          "fine_sediment__excess_flux")))
    return changes


def test_replay_of_a_run_the_component_made_is_exact(tmp_path):
    """A 'DEM' run whose pulses are the component's own split replays with no error: the
    mapping (volumes -> beta, layer thicknesses, materials) loses nothing."""
    changes = component_changes("cui", 0.2, 12)
    result = replay(write_run(tmp_path / "made", 0.2, changes), closure="cui", fine_porosity=P_F,
                    out_of_range="clip")
    assert result.pulse_errors().max() < 1e-9
    assert np.allclose(result.dem_beta, result.model_beta, rtol=1e-9, atol=1e-12)
    assert result.summary()["final_split_error"] < 1e-9


def test_a_closure_data_set_holds_what_the_replay_of_its_runs_needs(tmp_path):
    """The runs rebuilt from a saved data set's rows (dataset_pulse_runs) replay exactly as their
    folders do: a component-made run replays with no error from either, a run of another split
    gives the same figures from both, and the test/train selection follows the data set's split."""
    made = write_run(tmp_path / "made", 0.2, component_changes("cui", 0.2, 12), bed="a" * 64)
    v = 2e-7
    other = write_run(tmp_path / "other", 0.3, [(0.9 * v, 0.1 * v, 0.0)] * 6 + [(0.2 * v, 0.0, 0.8 * v)] * 4,
                      bed="b" * 64)
    ds = build_pulse_dataset([made, other], PulseDataSettings(fine_porosity=P_F), test_runs=["other"])
    ds.save(tmp_path / "ds")
    runs = {r.name: r for r in dataset_pulse_runs(tmp_path / "ds" / f"{ds.name}.csv")}
    assert sorted(runs) == ["made", "other"] and runs["made"].bed == "a" * 64
    assert [r.name for r in dataset_pulse_runs(ds, which="test")] == ["other"]
    assert [r.name for r in dataset_pulse_runs(ds, which="train")] == ["made"]
    assert runs["made"].material()["fine_porosity"] == P_F         # the data set's p_f, not the packing model's
    exact = replay(runs["made"], closure="cui", out_of_range="clip")
    assert exact.pulse_errors().max() < 1e-9 and exact.summary()["final_split_error"] < 1e-9
    for name, folder in (("made", made), ("other", other)):
        a = replay(folder, closure="cui", fine_porosity=P_F, out_of_range="clip")
        b = replay(runs[name], closure="cui", out_of_range="clip")
        assert np.allclose(a.model_fractions, b.model_fractions, rtol=1e-9, atol=1e-12)
        assert np.allclose(a.dem_beta, b.dem_beta, rtol=1e-9, atol=1e-12)
        assert np.allclose(a.model_beta, b.model_beta, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="no run 'nope'.*'all', 'train', 'test'"):
        dataset_pulse_runs(ds, which="nope")
    # the command line: bedsorting replay --dataset CSV
    from bedsorting.cli import main

    out = tmp_path / "cli"
    assert main(["replay", "--dataset", str(tmp_path / "ds" / f"{ds.name}.csv"), "--which", "all", "--closure", "cui",
                 "--fine-porosity", str(P_F), "--clip", "--out", str(out)]) == 0
    written = json.loads((out / "replay.json").read_text())
    assert [r["run"] for r in written["runs"]] == ["made", "other"]
    assert written["runs"][0]["final_split_error"] < 1e-9 and (out / "replay.png").is_file()
    with pytest.raises(SystemExit, match="RUN_DIR.*or --dataset"):
        main(["replay", str(made), "--dataset"])


def test_entry_edges_come_from_the_training_runs_and_close_the_surface_in_the_loss(tmp_path):
    """entry_edge = the largest throat ratio of a training run that put fines below the surface,
    no_entry_edge = the smallest above it (held-out runs do not count); with them the two-layer
    split of the loss passes nothing into the subsurface at and above the no-entry edge and
    changes nothing at and below the entry edge (docs/design.md section 2)."""
    v = 1e-7
    entering, sealed = [(0.8 * v, 0.2 * v, 0.0)] * 3, [(v, 0.0, 0.0)] * 3
    runs = {0.3: sealed, 0.325: entering, 0.35: entering, 0.4: sealed, 0.45: sealed, 0.375: entering}
    folders = [write_run(tmp_path / f"r{r:.3f}", r, ch) for r, ch in runs.items()]
    ds = build_pulse_dataset(folders, PulseDataSettings(fine_porosity=P_F), test_runs=["r0.375"])
    assert entry_edges(ds) == pytest.approx((0.35, 0.4), rel=1e-12)
    ds_none = build_pulse_dataset(folders[:3], PulseDataSettings(fine_porosity=P_F))
    assert entry_edges(ds_none) == (0.0, 0.0)                 # no training run above the last entry
    law = CuiNet(reference_size_ratio=0.2)
    batch = _batch(ds, np.arange(ds.n_rows))
    with torch.no_grad():
        open_split = predict_split(law, batch)[0].numpy()
        law.entry_edges = entry_edges(ds)
        gated = predict_split(law, batch)[0].numpy()
    r = ds.column("size_ratio")
    assert (open_split[r >= 0.4, 1] > 0.05).sum() >= 3          # the plain form leaks into the subsurface
    assert np.all(gated[r >= 0.4, 1] == 0.0)
    np.testing.assert_array_equal(gated[r <= 0.35], open_split[r <= 0.35])
    between = np.isclose(r, 0.375)
    assert np.all(gated[between, 1] <= open_split[between, 1]) and np.any(gated[between, 1] < open_split[between, 1])
    np.testing.assert_allclose(gated.sum(axis=1), 1.0, rtol=1e-6)              # float32: the pulse is conserved


def test_validation_every_zero_fits_every_training_run_and_one_is_refused(tmp_path):
    v = 1e-7
    folders = [write_run(tmp_path / f"r{r:.3f}", r, [(0.8 * v, 0.2 * v, 0.0)] * 2) for r in (0.2, 0.25, 0.3, 0.35)]
    ds = build_pulse_dataset(folders, PulseDataSettings(fine_porosity=P_F), test_runs=["r0.350"])
    assert not validation_runs(ds, 0).any()
    assert set(ds.groups[validation_runs(ds, 2)]) == {"r0.250"}          # every second training run by name
    with pytest.raises(ValueError, match="validation_every 1 is invalid"):
        validation_runs(ds, 1)


def test_bed_spread_compares_runs_of_the_same_grains_on_other_beds_only(tmp_path):
    """The replay's figures between DEM runs of one d/D on different beds, by hand: pairs of runs on
    one bed are skipped, the same run in two folders counts once, a ratio with one run has no
    spread, nor a run that has not stopped; per-pulse differences over the pulses both runs have."""
    v = 1e-6
    a = write_run(tmp_path / "a", 0.3, [(v, 0.0, 0.0), (0.5 * v, 0.0, 0.5 * v)], bed="bed-1")
    b = write_run(tmp_path / "b", 0.3, [(0.8 * v, 0.2 * v, 0.0), (0.1 * v, 0.0, 0.9 * v), (0.0, 0.0, v)], bed="bed-2")
    # a's bed, another configuration: no pair with a
    c = write_run(tmp_path / "c", 0.3, [(0.6 * v, 0.4 * v, 0.0)], bed="bed-1", overrides={"engine.sleep": True})
    alone = write_run(tmp_path / "d", 0.2, [(v, 0.0, 0.0)], bed="bed-3")
    running = write_run(tmp_path / "e", 0.3, [(0.0, 0.0, v)], bed="bed-4", stop_reason=None)   # not an end state
    again = write_run(tmp_path / "a-in-another-sweep", 0.3, [(v, 0.0, 0.0), (0.5 * v, 0.0, 0.5 * v)], bed="bed-1")
    spreads = bed_spread([a, b, c, alone, running, again])
    assert len(spreads) == 1
    s = spreads[0]
    assert s.material["size_ratio"] == pytest.approx(0.3) and len(s.runs) == 3
    # a-b: pulse 2 differs by 0.4 (surface 0.5 / 0.1, top 0.5 / 0.9); b-c: pulse 1 by 0.2
    np.testing.assert_allclose(s.pulse, [0.4, 0.2], atol=1e-12)
    # cumulative splits: a 0.75 / 0 / 0.25, b 0.3 / 0.2/3 / 1.9/3, c 0.6 / 0.4 / 0
    np.testing.assert_allclose(s.final_split, [0.45, max(0.3, 0.4 - 0.2 / 3, 1.9 / 3)], atol=1e-12)
    beta = lambda vol, n: vol / (vol + _v_g(n))  # noqa: E731
    want_ab = max(abs(beta(1.5 * v, 2) - beta(0.9 * v, 2)), abs(0.0 - beta(0.2 * v, 5)))
    want_bc = max(abs(beta(0.9 * v, 2) - beta(0.6 * v, 2)), abs(beta(0.2 * v, 5) - beta(0.4 * v, 5)))
    np.testing.assert_allclose(s.beta, [want_ab, want_bc], rtol=1e-9)
    assert s.summary()["worst_pulse"] == {"min": pytest.approx(0.2), "median": pytest.approx(0.3),
                                          "max": pytest.approx(0.4)}
    assert "0.200/0.300/0.400" in bed_spread_table(spreads)


def test_replay_selects_the_acceptance_exponent_that_made_the_runs(tmp_path):
    """Runs the component made with kappa = 3 (d/D 0.2 and 0.3, fed past the surface's capacity):
    started from kappa = 8, the replay's selection returns 3, where every pulse replays exactly,
    and leaves the closure it was given unchanged."""
    import copy

    from bedsorting.closure import load_closure

    made = copy.copy(load_closure("cui"))
    made.surface_acceptance_exponent = 3.0
    folders = [write_run(tmp_path / f"r{ratio}", ratio, component_changes(made, ratio, 16)) for ratio in (0.2, 0.3)]
    start = copy.copy(made)
    start.surface_acceptance_exponent = 8.0
    sel = select_acceptance_exponent(start, folders, fine_porosity=P_F)
    assert sel["fitted"] == 8.0 and sel["selected"] == 3.0 and sel["runs"] == 2
    assert start.surface_acceptance_exponent == 8.0
    scan = {e["kappa"]: e for e in sel["scan"]}
    assert scan[3.0]["worst_pulse"] < 1e-9 and scan[8.0]["worst_pulse"] > 0.02       # kappa matters here


def test_a_fixed_acceptance_exponent_stays_through_the_fit(tmp_path):
    """closure_fit.acceptance_exponent: the fit moves the coefficient functions, not kappa; 0 leaves
    kappa to the fit; below 1 is refused."""
    torch.set_default_dtype(torch.float64)
    try:
        law = CuiNet(reference_size_ratio=0.2, sigma_exponents=(0.0, 0.0))
        ds = build_pulse_dataset(_synthetic_runs(tmp_path, law, [0.15, 0.3], n_pulses=8),
                                 PulseDataSettings(fine_porosity=P_F))
        quick = TrainingSettings(optimizer="adam", learning_rate=0.05, max_steps=30, patience=30, weight_decay=0.0)
        fixed, _ = fit_pulse_closure(ds, PulseFitSettings(hidden=(4,), validation_every=0, acceptance_exponent=3.5), quick)
        free, _ = fit_pulse_closure(ds, PulseFitSettings(hidden=(4,), validation_every=0), quick)
        with pytest.raises(ValueError, match="acceptance_exponent"):
            fix_acceptance_exponent(free, 0.5)
    finally:
        torch.set_default_dtype(torch.float32)
    assert float(fixed.acceptance_exponent.detach()) == pytest.approx(3.5, rel=1e-12)
    assert float(free.acceptance_exponent.detach()) != pytest.approx(3.0, rel=1e-6)     # 3: the initial value, moved


def test_the_report_shows_the_bed_to_bed_floor():
    """The pipeline report's metrics.md carries the bed-to-bed floor (surrogate.report.metrics_text)."""
    from bedsorting.surrogate.report import metrics_text

    stats = {"min": 0.1, "median": 0.2, "max": 0.3}
    training = {"closure_metrics": {"test_runs": [], "closure_net": {}, "cui_fitted": {}}, "sections": {},
                "bed_spread": [{"size_ratio": 0.3, "gravel_gsd_sigma": 1.0, "fine_gsd_sigma": 1.0, "pairs": 6,
                                "worst_pulse": stats, "final_split": stats, "beta": stats}]}
    text = metrics_text(training)
    assert "## The floor of these figures" in text
    assert "| 0.3 | 1 | 1 | 6 | 0.100 / 0.200 / 0.300 | 0.100 / 0.200 / 0.300 | 0.100 / 0.200 / 0.300 |" in text


def test_a_data_set_extended_by_new_runs_equals_one_built_from_all_of_them(tmp_path):
    """extend_pulse_dataset: the rows and runs of a data set built from the old runs' folders plus
    the new ones, in that order (so the shipped data set can grow although its folders are gone);
    a run it already holds is refused."""
    from bedsorting.surrogate.pulse_data import extend_pulse_dataset

    v = 2e-7
    a = write_run(tmp_path / "a", 0.2, component_changes("cui", 0.2, 6), bed="a" * 64)
    b = write_run(tmp_path / "b", 0.3, [(0.9 * v, 0.1 * v, 0.0)] * 5 + [(0.2 * v, 0.0, 0.8 * v)] * 3, bed="b" * 64)
    c = write_run(tmp_path / "c", 0.25, [(0.6 * v, 0.4 * v, 0.0)] * 4 + [(0.1 * v, 0.0, 0.9 * v)] * 3, bed="c" * 64)
    settings = PulseDataSettings(fine_porosity=P_F)
    whole = build_pulse_dataset([a, b, c], settings, test_runs=["b", "c"])
    grown = extend_pulse_dataset(build_pulse_dataset([a, b], settings, test_runs=["b"]), [c], test_runs=["c"])
    assert grown.to_csv_text() == whole.to_csv_text()
    assert grown.metadata["runs"] == whole.metadata["runs"] and grown.metadata["test_runs"] == ["b", "c"]
    with pytest.raises(ValueError, match=r"already holds runs \['b'\]"):
        extend_pulse_dataset(whole, [b])
    # a data set of runs (their folders gone) serves as well as the folders, its rows as they are
    csv = build_pulse_dataset([c], settings, test_runs=["c"], name="other").save(tmp_path / "c-data")
    again = extend_pulse_dataset(build_pulse_dataset([a, b], settings, test_runs=["b"]), [csv], test_runs=["c"])
    assert again.to_csv_text() == whole.to_csv_text() and again.metadata["runs"] == whole.metadata["runs"]
    as_training = extend_pulse_dataset(build_pulse_dataset([a, b], settings), [csv])
    assert not as_training.is_test.any()
    with pytest.raises(ValueError, match="built with settings"):
        extend_pulse_dataset(build_pulse_dataset([a, b], PulseDataSettings(fine_porosity=0.3)), [csv])
    with pytest.raises(ValueError, match=r"test runs \['b'\] are not among the new runs"):
        extend_pulse_dataset(build_pulse_dataset([b], settings), [a], test_runs=["b"])
