"""End to end: ``bedsorting pipeline --preset tiny`` (DEM -> data sets -> training -> ONNX -> report),
its resumption (also moved, copied or named relative), untrusted folders (planted weights, records
pointing outside), installation, and the shipped model's card against the shipped data set."""
from __future__ import annotations

import dataclasses
import io
import json
import shutil

import numpy as np
import pytest
import torch

from bedsorting.closure import CuiClosure, OnnxClosure, default_model_path, load_closure
from bedsorting.io.files import sha256_file
from bedsorting.surrogate import builders
from bedsorting.surrogate.datasets import TabularDataset
from bedsorting.surrogate.fits import load_closure_net
from bedsorting.surrogate.pipeline import run_pipeline, stage_install
from bedsorting.surrogate.preset import load_preset
from bedsorting.surrogate.pulse_training import entry_edges


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline") / "tiny"
    log = []
    records = run_pipeline("tiny", out=out, workers=2, echo=log.append)
    return out, records, log


def test_every_stage_ran_and_wrote_its_outputs(tiny):
    out, records, _ = tiny
    assert list(records) == ["dem", "datasets", "train", "export", "report"]
    for rec in records.values():
        assert all((out / f).exists() for f in rec["outputs"])
    names = sorted(p.stem for p in (out / "datasets").glob("ds*.csv"))
    assert len(names) == 12 and names[0] == "ds01_z_bridging_half" and names[-1].startswith("ds12_x_percolation")
    z = TabularDataset.load(out / "datasets" / "ds01_z_bridging_half.csv")
    assert z.n_rows <= 100 and z.is_test.sum() == round(0.2 * z.n_rows) and z.input_names[0] == "depth"
    for png in ("fig10_depth_profiles.png", "fig11_flume_profiles.png", "closure_vs_size_ratio.png"):
        assert (out / "report" / png).stat().st_size > 10_000
    assert "paper_r2" in (out / "report" / "metrics.md").read_text()


def test_exported_closure_carries_its_provenance(tiny):
    out, records, _ = tiny
    clo = load_closure(out / "export" / "closure.onnx")
    assert isinstance(clo, OnnxClosure)
    digest = sha256_file(out / "datasets" / "closure.csv")
    assert clo.metadata["bedsorting.training_data_sha256"] == digest
    card = json.loads((out / "export" / "model_card.json").read_text())
    assert card["provenance"]["training_data_sha256"] == digest
    assert card["onnx"]["sha256"] == sha256_file(out / "export" / "closure.onnx")
    assert card["onnx"]["onnxruntime_vs_torch"]["ok"]
    ds = TabularDataset.load(out / "datasets" / "closure.csv")
    # the closure's valid ranges: the training runs' widened to what users meet (issue 10 item 6;
    # surrogate.builders.PULSE_RANGES), the rule in the card
    train = ~ds.is_test
    lo, hi = clo.valid_ranges["size_ratio"]
    assert lo == pytest.approx(min(1e-3, ds.column("size_ratio")[train].min()))
    assert hi == pytest.approx(max(1.0, ds.column("size_ratio")[train].max()))
    assert clo.valid_ranges["gravel_gsd_sigma"] == pytest.approx([1.0, 4.0])
    assert "free sifting" in card["valid_ranges_rule"]
    # below the smallest throat ratio of the training runs (uniform sizes: d/D) the runtime blends
    # toward free sifting (docs/design.md section 2)
    assert clo.free_sifting_edge == pytest.approx(ds.column("size_ratio")[train].min())
    assert CuiClosure(out / "models" / "cui_parameters.json").free_sifting_edge == clo.free_sifting_edge
    # the surface acceptance exponent travels with the model: the one the replay of the training runs
    # chose (analysis.replay.select_acceptance_exponent), the smallest mean worst pulse of its scan
    assert clo.surface_acceptance_exponent == pytest.approx(card["training"]["surface_acceptance_exponent"])
    sel = card["training"]["acceptance_exponent_selection"]
    assert sel["selected"] == pytest.approx(clo.surface_acceptance_exponent) and sel["runs"] >= 1
    assert min(e["worst_pulse"] for e in sel["scan"]) == next(e["worst_pulse"] for e in sel["scan"]
                                                            if e["kappa"] == sel["selected"])
    mid = {n: 0.5 * sum(clo.valid_ranges[n]) for n in ds.input_names}
    mid.update(size_ratio=ds.column("size_ratio")[train].min(), gravel_gsd_sigma=1.0, fine_gsd_sigma=1.0)
    res = clo.evaluate(**dict(mid, beta_surface=0.0, beta_subsurface=0.0))
    assert 0 < res["beta_sat_surface"] < 1 and np.isfinite(res["zeta_surface"])
    # the no-entry gate comes from the training runs and travels with the model (docs/design.md
    # section 2): at and above no_entry_edge the surface passes nothing
    edges = entry_edges(ds)
    assert (clo.entry_edge, clo.no_entry_edge) == pytest.approx(edges)
    cui = CuiClosure(out / "models" / "cui_parameters.json")
    assert (cui.entry_edge, cui.no_entry_edge) == pytest.approx(edges)
    if edges[1] > 0:
        shut = clo.evaluate(**dict(mid, size_ratio=edges[1], beta_surface=0.0, beta_subsurface=0.0))
        assert np.isinf(shut["zeta_surface"]) and np.isfinite(shut["zeta_subsurface"])


def test_rerun_skips_every_stage(tiny):
    out, records, _ = tiny
    log = []
    again = run_pipeline("tiny", out=out, workers=2, echo=log.append)
    assert all(again[k]["key"] == records[k]["key"] for k in records)
    assert sum("skipped" in line for line in log) == 5


def _skipped(log) -> int:
    return sum("skipped" in line for line in log)


def test_moved_copied_or_relatively_named_folder_reruns_no_stage(tiny, tmp_path, monkeypatch):
    out, records, _ = tiny
    shutil.copytree(out, tmp_path / "copy")
    log = []
    again = run_pipeline("tiny", out=tmp_path / "copy", workers=2, echo=log.append)
    assert _skipped(log) == 5 and all(again[k]["key"] == records[k]["key"] for k in records)
    (tmp_path / "copy").rename(tmp_path / "moved")
    monkeypatch.chdir(tmp_path)
    log = []
    again = run_pipeline("tiny", out="moved", workers=2, echo=log.append)  # relative now
    assert _skipped(log) == 5 and all(again[k]["key"] == records[k]["key"] for k in records)


class Planted:
    """Unpickling this would create the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(path, marker):
    buf = io.BytesIO()
    torch.save({"format": 1, "state_dict": {}, "meta": {"hidden": [4], "info": Planted(marker)}}, buf)
    path.write_bytes(buf.getvalue())


def test_planted_weights_are_retrained_or_refused_never_unpickled(tiny, tmp_path):
    out, records, _ = tiny
    copy, marker = tmp_path / "copy", tmp_path / "marker"
    shutil.copytree(out, copy)
    net = copy / "models" / "closure_net.pt"
    _plant(net, marker)
    log = []
    run_pipeline("tiny", out=copy, workers=2, until="export", echo=log.append)  # hash differs: retrained
    assert not marker.exists()
    assert "stage train: running (models/closure_net.pt changed (its SHA-256 differs from the record))" in log
    assert sha256_file(net) == records["train"]["outputs"]["models/closure_net.pt"]  # deterministic retraining
    # training.json holds wall times, so the export reruns -- and writes the same model file
    assert sha256_file(copy / "export" / "closure.onnx") == records["export"]["outputs"]["export/closure.onnx"]
    load_closure_net(net)
    # a consistent forgery: the record lists the planted file's hash, so the export stage loads it
    _plant(net, marker)
    record = copy / "stages" / "train.json"
    rec = json.loads(record.read_text())
    rec["outputs"]["models/closure_net.pt"] = sha256_file(net)
    record.write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="closure_net.pt: not a plain weights file"):
        run_pipeline("tiny", out=copy, workers=2, echo=lambda m: None)
    assert not marker.exists()


@pytest.mark.parametrize("where", ["outputs", "dem runs"])
def test_record_pointing_outside_the_folder_stops_the_run(tiny, tmp_path, where):
    out, _, _ = tiny
    copy, victim = tmp_path / "copy", tmp_path / "victim.txt"
    shutil.copytree(out, copy)
    victim.write_text("keep")
    name = "report" if where == "outputs" else "dem"
    rec = json.loads((copy / "stages" / f"{name}.json").read_text())
    if where == "outputs":
        rec["outputs"]["../victim.txt"] = sha256_file(victim)
    else:  # the datasets stage reruns (its input changed) and reads the run folders the record names
        rec["info"]["runs"]["closure"][0] = "../../victim.txt"
    (copy / "stages" / f"{name}.json").write_text(json.dumps(rec))
    with pytest.raises(ValueError, match="outside the folder"):
        run_pipeline("tiny", out=copy, workers=2, echo=lambda m: None)
    assert victim.read_text() == "keep"


def test_a_plugged_in_builder_and_fit_run_in_the_pipeline(tiny, tmp_path, monkeypatch):
    out, records, _ = tiny
    calls = []

    def fit(dataset, fit_settings, training):
        calls.append(dataset.n_rows)
        return builders.fit_on_pulses(dataset, fit_settings, training)

    new = dataclasses.replace(builders.DEM_PULSES, name="test-pulses", fit=fit)
    monkeypatch.setitem(builders.BUILDERS, new.name, new)
    data = load_preset("tiny").to_dict()
    data["closure_data"]["builder"] = "test-pulses"
    shutil.copytree(out, tmp_path / "copy")
    log = []
    again = run_pipeline(load_preset(data), out=tmp_path / "copy", workers=2, until="train", echo=log.append)
    assert log[:2] == ["stage dem: up to date, skipped", "stage datasets: running (settings changed: builder)"]
    assert calls == [TabularDataset.load(tmp_path / "copy" / "datasets" / "closure.csv").n_rows]
    assert again["datasets"]["outputs"] == records["datasets"]["outputs"]  # the same rows from the same runs


def test_install_refuses_files_that_differ_from_their_record(tiny, tmp_path):
    out, _, _ = tiny
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    with (copy / "export" / "model_card.md").open("a") as fh:
        fh.write("edited\n")
    with pytest.raises(ValueError, match="model_card.md is missing or differs"):
        stage_install(copy, target=tmp_path / "installed", echo=lambda m: None)
    assert not (tmp_path / "installed").exists()
    with pytest.raises(ValueError, match="give the target folder"):
        run_pipeline("tiny", out=copy, install=True)


def test_install_copies_a_loadable_default(tiny, tmp_path):
    out, _, _ = tiny
    files = stage_install(out, echo=lambda m: None, target=tmp_path)
    assert {f.name for f in files} >= {"default_closure.onnx", "default_closure_card.json", "cui_parameters.json"}
    OnnxClosure(tmp_path / "default_closure.onnx")
    cui = CuiClosure(tmp_path / "cui_parameters.json")
    assert not cui.provisional and "pulse loss" in cui.provenance and "tiny" in cui.provenance


def test_shipped_model_card_matches_the_shipped_data_set():
    model = default_model_path()
    if not model.is_file():
        pytest.skip("no default_closure.onnx is shipped (the package falls back to CuiClosure)")
    data = model.parent
    card = json.loads((data / "default_closure_card.json").read_text())
    digest = sha256_file(data / "default_closure_dataset.csv")
    assert card["provenance"]["training_data_sha256"] == digest
    assert OnnxClosure(model).metadata["bedsorting.training_data_sha256"] == digest
    assert card["onnx"]["sha256"] == sha256_file(model)
    ds = TabularDataset.load(data / "default_closure_dataset.csv")  # also checks its sidecar hash
    assert ds.n_rows > 0 and (data / "default_closure_dataset.csv").stat().st_size < 1_000_000


def test_a_pipeline_started_from_a_closure_data_set_remakes_the_closure_without_the_dem(tiny, tmp_path):
    """``bedsorting pipeline --from-dataset CSV``: no DEM run, the data set copied as it is, the
    same trained and exported closure as the pipeline that made the data (same rows, same
    settings), and the same held-out replays and acceptance exponent scan (both read from the
    data set's rows, which hold what a replay needs: tests/test_surrogate_pulses.py)."""
    out, records, _ = tiny
    data = load_preset("tiny").to_dict()
    with pytest.raises(ValueError, match="sections.enabled needs the DEM run folders"):
        run_pipeline(load_preset(data), out=tmp_path / "refused", dataset=out / "datasets" / "closure.csv",
                     echo=lambda m: None)
    data["sections"]["enabled"] = False
    log = []
    again = run_pipeline(load_preset(data), out=tmp_path / "from-data", dataset=out / "datasets" / "closure.csv",
                         echo=log.append)
    new = tmp_path / "from-data"
    assert again["dem"]["outputs"] == {} and not (new / "dem").exists()
    assert sha256_file(new / "datasets" / "closure.csv") == sha256_file(out / "datasets" / "closure.csv")
    assert sha256_file(new / "models" / "closure_net.pt") == sha256_file(out / "models" / "closure_net.pt")
    import onnx

    # the same network in the file (its metadata names the preset: 'custom' for one made from a dict)
    assert onnx.load(new / "export" / "closure.onnx").graph == onnx.load(out / "export" / "closure.onnx").graph
    card, card0 = (json.loads((f / "export" / "model_card.json").read_text()) for f in (new, out))
    assert card["training"]["acceptance_exponent_selection"] == card0["training"]["acceptance_exponent_selection"]
    replays, replays0 = (json.loads((f / "report" / "replay_held_out.json").read_text()) for f in (new, out))
    assert len(replays) == len(replays0) > 0
    for a, b in zip(replays, replays0):
        assert a["name"] == b["name"] and a["closure"] == b["closure"]
        for key in ("final_split_error", "beta_error", "worst_pulse_error"):
            assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12)


def test_acceptance_rounds_refit_until_the_replay_keeps_the_exponent_the_fit_held(tiny, tmp_path):
    """closure_fit.acceptance_rounds: fit, replay the training runs, refit with the exponent the
    replay chose, until it chooses the one held (a fixed point) or the rounds run out; the kept
    net, its ONNX file and the Cui fit carry the last exponent held, and the card says so."""
    out, _, _ = tiny
    data = load_preset("tiny").to_dict()
    data["sections"]["enabled"] = False
    data["closure_fit"]["acceptance_rounds"] = 2
    data["closure_fit"]["acceptance_exponent"] = 16.0    # held far from what the replay chooses: a refit
    run_pipeline(load_preset(data), out=tmp_path / "rounds", dataset=out / "datasets" / "closure.csv",
                 echo=lambda m: None)
    training = json.loads((tmp_path / "rounds" / "models" / "training.json").read_text())
    rounds = training["closure_net"]["acceptance_rounds"]
    assert 1 <= len(rounds) <= 3
    for before, after in zip(rounds, rounds[1:]):          # every refit held what the replay before it chose
        assert after["held"] == pytest.approx(before["selected"]) and before["held"] != before["selected"]
    assert len(rounds) >= 2 and rounds[0]["held"] == 16.0
    last = rounds[-1]
    assert last["held"] == last["selected"] or len(rounds) == 3
    kept = training["closure_net"]["info"]["surface_acceptance_exponent"]
    assert kept == pytest.approx(last["held"])
    # refitted: the net and the Cui form held it
    assert training["closure_net"]["fit_settings"]["acceptance_exponent"] == pytest.approx(last["held"])
    assert CuiClosure(tmp_path / "rounds" / "models" / "cui_parameters.json").surface_acceptance_exponent == \
        pytest.approx(last["held"])
    card = json.loads((tmp_path / "rounds" / "export" / "model_card.json").read_text())
    assert card["training"]["acceptance_rounds"] == rounds


def test_add_runs_appends_a_run_folder_s_pulses_to_the_data_set_it_starts_from(tiny, tmp_path):
    """``bedsorting pipeline --from-dataset CSV --add-runs RUN_DIR``: the data set without its last
    run, grown by that run's folder, holds that run's rows again (as a training run)."""
    from bedsorting.cli import main

    out, _, _ = tiny
    full = TabularDataset.load(out / "datasets" / "closure.csv")
    last = full.groups[-1]
    base = full.subset(full.groups != last)
    base.metadata = {**full.metadata, "runs": {k: v for k, v in full.metadata["runs"].items() if k != last},
                     "test_runs": [r for r in full.metadata["test_runs"] if r != last],
                     "run_folders": [f for f in full.metadata["run_folders"] if not f.endswith(last)]}
    folder = next(out / f for f in full.metadata["run_folders"] if f.endswith(last))
    data = load_preset("tiny").to_dict()
    data["sections"]["enabled"] = False
    preset = tmp_path / "tiny-nosections.toml"
    preset.write_text(load_preset(data).to_toml())
    args = ["pipeline", "--preset", str(preset), "--from-dataset", str(base.save(tmp_path / "base")),
            "--out", str(tmp_path / "grown"), "--until", "datasets"]
    with pytest.raises(SystemExit, match="give --from-dataset"):
        main(["pipeline", "--preset", str(preset), "--add-runs", str(folder)])
    assert main(args + ["--add-runs", str(folder)]) == 0
    grown = TabularDataset.load(tmp_path / "grown" / "datasets" / "closure.csv")
    assert grown.n_rows == full.n_rows and grown.groups[-1] == last
    mine = grown.groups == last
    np.testing.assert_array_equal(grown.inputs[mine], full.inputs[full.groups == last])
    np.testing.assert_array_equal(grown.targets[mine], full.targets[full.groups == last])
    assert not grown.is_test[mine].any() and grown.metadata["runs"][last] == full.metadata["runs"][last]
