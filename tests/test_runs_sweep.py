"""Sweeps on a Dask LocalCluster: expansion, shared bed, skip on relaunch, per-run failures,
a moved sweep folder that reruns nothing, run folders of the earlier naming rule adopted."""
from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import pytest

from bedsorting.experiments import Sweep, load_config
from bedsorting.experiments.runner import RunFolder
from bedsorting.io.files import sha256_file

SWEEP = """
[sweep]
base = "case1-scaled"
name = "tiny"

[set]
"stop.duration" = 0.15
"output.snapshot_interval" = 0.15
"output.checkpoint_interval" = 0.15
"domain.length" = 0.03
"domain.width" = 0.03
"bed.thickness" = 0.03

[grid]
"fines.size_ratio" = [0.45, 0.35]
"fines.region_gap" = [0.0, 0.2]
"""


def test_expand_validates_every_point(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SWEEP.replace("[0.45, 0.35]", "[0.45, 1.35]"))
    with pytest.raises(ValueError, match=r"sweep point size_ratio=1.35_region_gap=0: config key 'fines.size_ratio'"):
        Sweep.from_toml(path).expand()
    path.write_text(SWEEP.replace('"fines.region_gap"', '"fines.region_gapp"'))
    with pytest.raises(ValueError, match="fines.region_gapp"):
        Sweep.from_toml(path)


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("sweep")
    path = tmp_path / "tiny.toml"
    path.write_text(SWEEP)
    sweep = Sweep.from_toml(path, out=tmp_path / "tiny")
    runs, beds = sweep.plan()
    return path, sweep, runs, beds, sweep.run(workers=2, echo=None)


def test_sweep_on_local_cluster(tiny_sweep):
    path, sweep, runs, beds, rows = tiny_sweep
    tmp_path = path.parent
    assert len(runs) == 4 and len(beds) == 1  # one bed shared by all four runs
    assert len({r.folder for r in runs}) == 4 and all(r.folder.name.startswith("size_ratio=") for r in runs)
    status = {(r["fines.size_ratio"], r["fines.region_gap"]): r["status"] for r in rows}
    # region_gap 0.2 m puts the insertion region above the 0.2 m box: those runs fail, the others complete
    assert status == {(0.45, 0.0): "completed", (0.35, 0.0): "completed",
                      (0.45, 0.2): "failed", (0.35, 0.2): "failed"}, [(r["status"], r["error"]) for r in rows]
    failed = [r for r in rows if r["status"] == "failed"]
    assert all("domain.height" in r["error"] for r in failed)
    for r in rows:
        if r["status"] == "completed":
            assert r["fines_fed_count"] > 0 and r["frac_subsurface"] + r["frac_below"] < 0.05
    assert len(list((sweep.out / "beds").glob("*.npz"))) == 1
    with open(sweep.out / "summary.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 4 and {t["status"] for t in table} == {"completed", "failed"}
    # the completed runs' folders hold the shared bed (the same bytes) and the same hash
    done = [r for r in runs if status[(r.params["fines.size_ratio"], r.params["fines.region_gap"])] == "completed"]
    shared = next((sweep.out / "beds").glob("*.npz"))
    for r in done:
        folder = RunFolder(r.folder)
        assert r.bed == shared and sha256_file(folder.bed_path) == sha256_file(shared)
        assert load_config(folder.config_path).hash == folder.config_hash() == r.config.hash
    # relaunch: the completed runs are skipped, the failed ones tried again (and fail again)
    again = Sweep.from_toml(path, out=tmp_path / "tiny").run(workers=2, echo=None)
    assert sorted(r["status"] for r in again) == ["failed", "failed", "skipped (completed)", "skipped (completed)"]


def _completed_only(path, tmp_path):
    """The tiny sweep without its two failing points (same run names and hashes)."""
    only = tmp_path / "tiny.toml"
    only.write_text(path.read_text().replace('"fines.region_gap" = [0.0, 0.2]', '"fines.region_gap" = [0.0]'))
    return only


def _state(folder):
    return {p.relative_to(folder): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


def test_moved_sweep_folder_reruns_nothing(tiny_sweep, tmp_path):
    path, sweep, runs, _, _ = tiny_sweep
    moved = tmp_path / "elsewhere" / "tiny"
    shutil.copytree(sweep.out, moved)
    before = _state(moved)
    away = sweep.out.with_name("tiny.away")
    os.rename(sweep.out, away)  # the old location is gone while the copy runs
    try:
        rows = Sweep.from_toml(_completed_only(path, tmp_path), out=moved).run(workers=2, echo=None)
    finally:
        os.rename(away, sweep.out)
    assert [r["status"] for r in rows] == ["skipped (completed)"] * 2
    after = _state(moved)
    assert set(after) == set(before)  # no new run folder, no new bed
    assert {p for p in after if after[p] != before[p]} == {Path("summary.csv")}  # nothing else rewritten
    # no config of the copy names a path of the old location
    for folder in (moved / "runs").iterdir():
        assert str(sweep.out) not in (folder / "config.toml").read_text()


def test_run_folders_of_the_earlier_naming_rule_are_adopted(tiny_sweep, tmp_path):
    """Before bed files were hashed by content, a sweep run's config named the shared bed by
    its absolute path and the folder name carried that config's hash: such folders are
    found, renamed and kept, not rerun."""
    path, sweep, runs, _, _ = tiny_sweep
    out = tmp_path / "old" / "tiny"
    shutil.copytree(sweep.out, out)
    new = Sweep.from_toml(_completed_only(path, tmp_path), out=out)
    planned, _ = new.plan()
    for r in planned:  # turn each run folder into one the earlier code wrote
        old_cfg = r.config.replace({"bed.file": str(r.bed)})
        folder = RunFolder(r.folder)
        folder.config_path.write_text(old_cfg.to_toml())
        folder.hash_path.write_text(old_cfg.legacy_hash + "\n")
        manifest = json.loads(folder.manifest_path.read_text())
        manifest["config_hash"] = old_cfg.legacy_hash
        folder.manifest_path.write_text(json.dumps(manifest))
        folder.bed_path.unlink()
        r.folder.rename(r.folder.with_name(f"{r.name}-{old_cfg.legacy_hash[:8]}"))
    log = []
    rows = new.run(workers=2, echo=log.append)
    assert [r["status"] for r in rows] == ["skipped (completed)"] * 2
    assert sum("adopted the earlier run folder" in line for line in log) == 2
    for r in planned:
        folder = RunFolder(r.folder)
        assert load_config(folder.config_path).hash == folder.config_hash() == r.config.hash
        assert "made when configs named the shared bed by its path" in folder.log_path.read_text()
    assert len(list((out / "runs").iterdir())) == 4  # the two failed points' folders, the two adopted


def test_workers_must_be_positive(tiny_sweep, capsys):
    from bedsorting.cli import main

    path, sweep, _, _, _ = tiny_sweep
    with pytest.raises(ValueError, match=r"--workers 0: valid: an integer >= 1"):
        sweep.run(workers=0, echo=None)
    with pytest.raises(SystemExit) as exit_info:
        main(["dem", "sweep", str(path), "--workers", "0"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "argument --workers" in err and "integer >= 1" in err and "0" in err


def test_interrupted_sweep_stops_its_workers_says_so_and_resumes(tmp_path):
    """Ctrl-C (SIGINT) on ``bedsorting dem sweep``: the LocalCluster's workers, busy in the step
    loop, are stopped at once (not after the cluster's close times out), the CLI exits 130
    without a traceback, the stopped run is marked interrupted with its checkpoint in its log,
    and the same sweep run again resumes it to completion."""
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "long.toml"
    path.write_text(SWEEP.replace('"stop.duration" = 0.15', '"stop.duration" = 2.0')
                    .replace('"output.checkpoint_interval" = 0.15', '"output.checkpoint_interval" = 0.02')
                    .replace('"fines.size_ratio" = [0.45, 0.35]', '"fines.size_ratio" = [0.45]')
                    .replace('"fines.region_gap" = [0.0, 0.2]', '"fines.region_gap" = [0.0]')
                    .replace('name = "tiny"', 'name = "long"'))
    out = tmp_path / "long"
    # Python's Ctrl-C handler, also where the test runs in a background job (which starts with
    # SIGINT ignored, and a child keeps that)
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from bedsorting.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "dem", "sweep", str(path), "--out", str(out),
                             "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline, signalled = time.time() + 300, None
    while time.time() < deadline and proc.poll() is None and signalled is None:
        for manifest_path in out.glob("runs/*/manifest.json"):
            try:
                manifest = json.loads(manifest_path.read_text())
            except json.JSONDecodeError:
                raise AssertionError("manifest.json was half written")
            ck = manifest.get("checkpoint")
            if ck is not None and ck["step"] > 0 and manifest["phase"] != "bed":
                os.kill(proc.pid, signal.SIGINT)
                signalled = time.time()
        time.sleep(0.01)
    assert signalled is not None, "the run ended (or never checkpointed) before it could be interrupted"
    stdout, stderr = proc.communicate(timeout=120)
    assert time.time() - signalled < 30
    assert proc.returncode == 130 and b"Traceback" not in stderr, stderr.decode()[-2000:]
    assert b"interrupted; 0 run(s) ended, 1 stopped" in stdout
    folder = next(out.glob("runs/*"))
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["status"] == "interrupted"
    assert "interrupted (the sweep was interrupted); resumes from its checkpoint at t = " in (
        folder / "run.log").read_text()
    rows = Sweep.from_toml(path, out=out).run(workers=1, echo=None)
    assert rows[0]["status"] == "completed"
    assert json.loads((folder / "manifest.json").read_text())["resumes"] == 1
