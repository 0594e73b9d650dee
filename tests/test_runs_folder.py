"""Run folders: layout, metadata, mass balance, refusal of another config, kill + resume."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bedsorting.experiments import build_bed, load_config, run
from bedsorting.io.snapshot import FINE, GRAVEL, Snapshot

SHORT = {"fines.size_ratio": 0.25, "stop.duration": 0.5, "output.snapshot_interval": 0.05,
         "output.checkpoint_interval": 0.05, "run.threads": 1, "run.progress": False}


@pytest.fixture(scope="module")
def bed_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("bed") / "bed.npz"
    result = build_bed(load_config("case1-scaled", {"run.threads": 1}), log=lambda m: None)
    result.snapshot.save(path)
    return path


@pytest.fixture(scope="module")
def reference(bed_file, tmp_path_factory):
    """One uninterrupted short run."""
    cfg = load_config("case1-scaled", {**SHORT, "bed.file": str(bed_file)})
    out = tmp_path_factory.mktemp("ref") / "run"
    return cfg, run(cfg, out, echo=None)


def test_bed_is_settled_and_reported(bed_file):
    bed = Snapshot.load(bed_file)
    meta = bed.metadata
    assert np.all(bed.material == GRAVEL) and np.all(bed.frozen)
    assert 0.35 < meta["bed_porosity"] < 0.5  # random packing of equal spheres
    prof = np.array(meta["porosity_profile"]["porosity"])
    assert np.all((prof >= 0) & (prof <= 1)) and prof[-1] > 0.9  # open above the grains
    # the surface lies within one diameter below the top of the highest grain
    assert meta["bed_top_z"] - 0.01 < meta["bed_surface_z"] < meta["bed_top_z"]
    assert bed.positions[:, 2].min() > 0.0045  # resting on the floor (z = 0), small overlaps only


def test_run_folder_layout_metadata_and_mass_balance(reference):
    cfg, result = reference
    folder = result.folder
    assert result.status == "completed" and result.stop_reason == "duration"
    assert folder.hash_path.read_text().strip() == cfg.hash
    assert load_config(folder.config_path) == cfg
    manifest = json.loads(folder.manifest_path.read_text())
    assert manifest["config_hash"] == cfg.hash and manifest["versions"]["numpy"] == np.__version__
    times = [s["time"] for s in manifest["snapshots"]]
    assert times[0] == 0.0 and abs(times[-1] - 0.5) <= manifest["dt"] and np.all(np.diff(times) > 0)
    assert (folder.path / manifest["checkpoint"]["engine"]).is_file()
    assert "completed" in folder.log_path.read_text()
    fed_before = 0.0
    grain = 2350 * math.pi / 6 * 0.0025 ** 3
    batch = manifest["chunk_steps"] * manifest["dt"]
    for entry in manifest["snapshots"]:
        snap = Snapshot.load(folder.path / entry["file"])
        meta = snap.metadata
        for key in ("fines_fed_volume", "fines_fed_count", "fines_lost_volume", "gravel_diameter",
                    "fine_diameter", "bed_surface_z", "config_hash"):
            assert key in meta, key
        assert meta["config_hash"] == cfg.hash and math.isclose(meta["fine_diameter"], 0.0025)
        # mass balance: fed = in the box + lost (wall floor: nothing lost)
        fine = snap.material == FINE
        in_box = float(np.sum(math.pi / 6 * snap.diameters[fine] ** 3))
        assert math.isclose(meta["fines_fed_volume"], in_box + meta["fines_lost_volume"], rel_tol=1e-12)
        assert meta["fines_fed_count"] == int(fine.sum()) and meta["fines_fed_volume"] >= fed_before
        fed_before = meta["fines_fed_volume"]
        # feed rate 0.00475 kg/s up to the supply of 1.9 g; the last batch went in one batch
        # interval before the snapshot; within one grain
        if snap.time > 0:
            expected = min(0.00475 * (snap.time - batch), 0.0019)
            assert abs(meta["fines_fed_volume"] * 2350 - expected) <= grain
    assert abs(fed_before * 2350 - 0.0019) <= grain


def test_completed_run_is_skipped_and_other_config_refused(reference):
    cfg, result = reference
    again = run(cfg, result.folder.path, echo=None)
    assert again.skipped and again.status == "completed"
    with pytest.raises(ValueError, match=r"another configuration.*fines\.size_ratio: 0\.25 -> 0\.3"):
        run(cfg.replace({"fines.size_ratio": 0.3}), result.folder.path, echo=None)
    # thread count is not part of the hash: a resume with other threads is accepted
    assert run(cfg.replace({"run.threads": 2}), result.folder.path, echo=None).skipped


def _all_files(path: Path) -> list[Path]:
    return [p for p in path.rglob("*") if p.is_file()]


def _signal_once_checkpointed(cfg, tmp_path, name, sig):
    """Start ``bedsorting dem run`` of ``cfg`` in ``tmp_path/name``; send ``sig`` once the feeding
    phase has written a checkpoint.  Returns the process (ended), its stderr, the run folder and
    the time of that checkpoint (None: the run ended first)."""
    config_file = tmp_path / "short.toml"
    config_file.write_text(cfg.to_toml())
    out = tmp_path / name
    # Python's Ctrl-C handler, also where the test runs in a background job (which starts with
    # SIGINT ignored, and a child keeps that)
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from bedsorting.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "dem", "run", str(config_file), "--out", str(out),
                             "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    manifest_path = out / "manifest.json"
    deadline = time.time() + 120
    signalled_at = None
    while time.time() < deadline and proc.poll() is None:
        if manifest_path.is_file():
            try:
                manifest = json.loads(manifest_path.read_text())
            except json.JSONDecodeError:  # would mean a half-written manifest
                raise AssertionError("manifest.json was half written")
            ck = manifest.get("checkpoint")
            if ck is not None and ck["step"] > 0 and manifest["status"] == "running":
                os.kill(proc.pid, sig)
                signalled_at = ck["time"]
                break
        time.sleep(0.005)
    _, err = proc.communicate(timeout=60)
    return proc, err.decode(), out, signalled_at


def test_killed_run_resumes_bit_identical(reference, tmp_path):
    cfg, ref = reference
    proc, err, out, killed_at = _signal_once_checkpointed(cfg, tmp_path, "killed", signal.SIGKILL)
    manifest_path = out / "manifest.json"
    assert killed_at is not None, f"the run ended before it could be killed: {err[-2000:]}"
    assert proc.returncode == -signal.SIGKILL
    manifest = json.loads(manifest_path.read_text())
    assert manifest["status"] == "running" and killed_at < 0.5
    # nothing half written: every complete file loads (orphan *.tmp may exist until the resume)
    for f in _all_files(out):
        if f.name.endswith(".tmp"):
            continue
        if f.parent.name == "snapshots":
            Snapshot.load(f)
        elif f.suffix == ".npz":
            np.load(f).files
        elif f.suffix == ".json":
            json.loads(f.read_text())
    resumed = run(cfg, out, echo=None)
    assert resumed.status == "completed" and resumed.manifest["resumes"] == 1
    assert not [f for f in _all_files(out) if f.name.endswith(".tmp")]
    ref_snaps = [s["time"] for s in ref.manifest["snapshots"]]
    assert [s["time"] for s in resumed.manifest["snapshots"]] == ref_snaps
    for f in (out / "snapshots").glob("*.npz"):
        Snapshot.load(f)
    a, b = ref.final_snapshot(), resumed.final_snapshot()
    assert np.array_equal(a.ids, b.ids) and np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)
    assert a.metadata["fines_fed_volume"] == b.metadata["fines_fed_volume"]
    assert "resuming" in (out / "run.log").read_text()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_says_how_to_resume_and_resumes_bit_identical(reference, tmp_path, sig):
    """Ctrl-C (SIGINT) or SIGTERM: the run stops at the end of the chunk with a checkpoint of the
    step it stopped at (not earlier than the one seen when the signal was sent; the same one when
    the signal came right after it was written), exit status 128 + the signal without a
    traceback, status 'interrupted', the log names the checkpoint and the command that resumes
    it; the resumed run ends as the uninterrupted one."""
    cfg, ref = reference
    proc, err, out, interrupted_at = _signal_once_checkpointed(cfg, tmp_path, "interrupted", sig)
    manifest_path = out / "manifest.json"
    assert interrupted_at is not None, f"the run ended before it could be interrupted: {err[-2000:]}"
    assert proc.returncode == 128 + sig and "Traceback" not in err
    manifest = json.loads(manifest_path.read_text())
    assert manifest["status"] == "interrupted"
    stopped_at = manifest["checkpoint"]["time"]
    assert stopped_at >= interrupted_at
    log = (out / "run.log").read_text()
    assert f"{signal.Signals(sig).name} at t = {stopped_at:.6g} s: checkpoint written at the end of the batch" in log
    assert "interrupted; resumes from its checkpoint at t = " in log and f"bedsorting dem run {out}" in log
    resumed = run(cfg, out, echo=None)
    assert resumed.status == "completed" and resumed.manifest["resumes"] == 1
    a, b = ref.final_snapshot(), resumed.final_snapshot()
    assert np.array_equal(a.ids, b.ids) and np.array_equal(a.positions, b.positions)


def test_open_floor_counts_lost_fines(tmp_path):
    """A thin frozen bed on an open floor: fines that fall through are removed and counted."""
    base = {"domain.length": 0.03, "domain.width": 0.03, "domain.height": 0.1, "bed.thickness": 0.015,
            "domain.periodic_x": True, "domain.periodic_y": True, "run.threads": 1, "run.progress": False}
    bed = build_bed(load_config(base), log=lambda m: None)
    bed.snapshot.save(tmp_path / "thin.npz")
    cfg = load_config({**base, "bed.file": str(tmp_path / "thin.npz"), "domain.floor": "open",
                       "fines.size_ratio": 0.12, "fines.feed_rate": 400.0, "fines.total_count": 60,
                       "stop.duration": 0.5, "output.snapshot_interval": 0.25})
    result = run(cfg, tmp_path / "open", echo=None)
    snap = result.final_snapshot()
    meta = snap.metadata
    fine = snap.material == FINE
    assert meta["fines_fed_count"] == 60
    assert meta["fines_lost_count"] > 0
    assert meta["fines_fed_count"] == int(fine.sum()) + meta["fines_lost_count"]
    in_box = float(np.sum(math.pi / 6 * snap.diameters[fine] ** 3))
    assert math.isclose(meta["fines_fed_volume"], in_box + meta["fines_lost_volume"], rel_tol=1e-12)
    assert np.all(snap.positions[fine, 2] >= 0.0)


def test_stop_on_saturation_and_on_supply(bed_file, tmp_path):
    """d/D = 0.45: fines stay on the surface, so once the supply (1.9 g in 0.4 s) is in, the
    infiltration rate drops to zero and the saturation criterion ends the run early."""
    common = {"fines.size_ratio": 0.45, "bed.file": str(bed_file), "stop.duration": 2.0,
              "output.snapshot_interval": 0.5, "run.threads": 1, "run.progress": False}
    sat = {**common, "stop.saturation_rate": 1e-5, "stop.saturation_time": 0.2, "output.snapshot_interval": 0.005}
    result = run(load_config("case1-scaled", sat), tmp_path / "sat", echo=None)
    steps = result.manifest["chunk_steps"]
    assert round(0.005 / (steps * result.manifest["dt"])) == 1  # one snapshot per batch
    snaps = [Snapshot.load(result.folder.path / s["file"]) for s in result.manifest["snapshots"]]
    t_end = snaps[-1].time
    assert result.stop_reason == "saturation" and 0.2 <= t_end < 2.0
    # independent check of the criterion: the mean infiltration rate over the last 0.2 s (40
    # batches), from the snapshots, is below 1e-5 m/s now and was not one batch earlier
    z_s, area, window = snaps[-1].metadata["bed_surface_z"], 0.04 * 0.04, 40

    def rate(k):
        return (volume_in(snaps[k], z_s) - volume_in(snaps[k - window], z_s)) / (snaps[k].time - snaps[k - window].time) / area

    assert rate(len(snaps) - 1) < 1e-5 <= rate(len(snaps) - 2)
    cfg = load_config("case1-scaled", {**common, "stop.on_supply": True, "stop.after_supply": 0.1})
    result = run(cfg, tmp_path / "supply", echo=None)
    t_end = result.final_snapshot().time
    grain = 2350 * math.pi / 6 * 0.0045 ** 3
    assert result.stop_reason == "supply"
    assert abs(result.final_snapshot().metadata["fines_fed_volume"] * 2350 - 0.0019) <= grain
    batch = result.manifest["chunk_steps"] * result.manifest["dt"]
    # supply 1.9 g at 4.75 g/s in grains of mass m: the last of the N = ceil(1.9 g / m) grains
    # goes in at the first batch time where the target mass reaches (N - 1/2) m; the run
    # ends 0.1 s later, at the next batch boundary
    n = math.ceil(0.0019 / grain)
    t_last = math.ceil((n - 0.5) * grain / 0.00475 / batch) * batch
    assert t_last + 0.1 - result.manifest["dt"] <= t_end <= t_last + 0.1 + batch


def volume_in(snap, z_top):
    from bedsorting.experiments.layers import volume_in_slabs

    fine = snap.material == FINE
    return float(volume_in_slabs(snap.positions[fine, 2], snap.diameters[fine], np.array([-1.0, z_top]))[0])


def test_cli_presets_resume_and_convert(reference, tmp_path, capsys):
    from bedsorting.cli import main

    assert main(["dem", "presets"]) == 0
    out = capsys.readouterr().out
    assert "case1-scaled" in out and "case3-percolation" in out
    assert main(["dem", "presets", "--keys"]) == 0
    assert "fines.size_ratio" in capsys.readouterr().out
    cfg, result = reference
    assert main(["dem", "run", str(result.folder.path)]) == 0
    assert "already completed" in capsys.readouterr().out
    assert main(["dem", "run", str(result.folder.path), "--set", "fines.size_ratio=0.3"]) == 1
    assert "another configuration" in capsys.readouterr().err
    src = result.folder.path / result.manifest["snapshots"][-1]["file"]
    assert main(["dem", "convert", str(src), str(tmp_path / "last.dump")]) == 0
    assert main(["dem", "convert", str(tmp_path / "last.dump"), str(tmp_path / "back.npz")]) == 0
    a, b = Snapshot.load(src), Snapshot.load(tmp_path / "back.npz")
    assert np.array_equal(a.material, b.material) and np.allclose(a.positions, b.positions, rtol=1e-10)
    assert main(["dem", "bed", "case1-scaled", "--out", str(tmp_path / "bed.npz"), "--set", "bed.thickness=0.02",
                 "--set", "domain.height=0.08", "--set", "run.threads=1"]) == 0
    bed = Snapshot.load(tmp_path / "bed.npz")
    assert np.all(bed.material == GRAVEL) and 0.015 < bed.metadata["bed_top_z"] < 0.035
