"""The pulse-and-settle protocol (experiments.pulses): volume bookkeeping, settling and the
saturation stop, resume, and the replay of a run in the component (analysis.replay)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bedsorting.experiments import build_bed, load_config, run
from bedsorting.experiments.pulses import REGIONS, PulseProtocol
from bedsorting.io.snapshot import FINE, Snapshot

#: d/D 0.45: about 24 fines of 4.5 mm per pulse, nothing enters the bed (docs/design.md
#: section 3, case 1: no infiltration for d/D >= 0.4), so the bed saturates in a few pulses
COARSE = {"fines.size_ratio": 0.45, "run.threads": 1, "run.progress": False, "pulses.max_pulses": 12,
          "output.checkpoint_interval": 0.2}


@pytest.fixture(scope="module")
def bed_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("pulse-bed") / "bed.npz"
    build_bed(load_config("closure-saturation", {"run.threads": 1}), log=lambda m: None).snapshot.save(path)
    return path


@pytest.fixture(scope="module")
def coarse_run(bed_file, tmp_path_factory):
    cfg = load_config("closure-saturation", {**COARSE, "bed.file": str(bed_file)})
    return cfg, run(cfg, tmp_path_factory.mktemp("coarse") / "run", echo=None)


def test_every_pulse_is_accounted_for_and_the_run_stops_when_saturated(coarse_run):
    cfg, result = coarse_run
    assert result.status == "completed" and result.stop_reason == "saturation"
    data = json.loads((result.folder.path / "pulses.json").read_text())
    pulses = data["pulses"]
    n = cfg["pulses.saturation_count"]
    assert len(pulses) >= n and all(p["settled"] for p in pulses)
    assert all(p["took"] < cfg["pulses.saturation_take"] for p in pulses[-n:])
    geometry = data["summary"]["geometry"]
    pulse_volume = cfg["pulses.fraction"] * geometry["pore_volume"]
    final = result.final_snapshot()
    fines = final.material == FINE
    total = float(np.sum(np.pi / 6 * final.diameters[fines] ** 3))
    fed = 0.0
    for p in pulses:
        # what a pulse fed is what the regions gained (no fine leaves a closed box), to round-off
        assert sum(p["change"][k] for k in REGIONS) == pytest.approx(p["fed_volume"], rel=1e-9, abs=1e-15)
        # the pulse's own fines, by id, are all somewhere
        assert sum(p["own"][k] for k in REGIONS) == pytest.approx(p["fed_volume"], rel=1e-9)
        # a pulse is the set part of the two layers' pore volume, within one grain
        assert abs(p["fed_volume"] - pulse_volume) <= np.pi / 6 * cfg.fine_diameter ** 3
        fed += p["fed_volume"]
    assert fed == pytest.approx(total, rel=1e-12)
    # one snapshot per recorded pulse (plus the bed at the start), the last the end state
    assert len(result.manifest["snapshots"]) == len(pulses) + 1
    assert result.manifest["protocol"]["pulses"] == len(pulses)
    # one log line per pulse, naming where it went
    lines = [line for line in (result.folder.path / "run.log").read_text().splitlines() if " pulse " in line]
    assert len(lines) == len(pulses) and "pulse 0 settled at t = " in lines[0]
    assert f"(bed took {pulses[-1]['took']:.2f})" in lines[-1]


def test_coarse_fines_rest_on_the_bed(coarse_run):
    """d/D = 0.45 cannot pass a throat (the widest between three touching spheres is 0.155 D,
    an octahedral hole 0.41 D): nothing reaches the subsurface, and the crest pockets fill
    before the fines pile on top."""
    _, result = coarse_run
    pulses = json.loads((result.folder.path / "pulses.json").read_text())["pulses"]
    fed = sum(p["fed_volume"] for p in pulses)
    below_surface = sum(p["change"]["subsurface"] + p["change"]["below"] for p in pulses)
    assert below_surface <= 1e-3 * fed
    assert pulses[-1]["change"]["top"] >= 0.95 * pulses[-1]["fed_volume"]


def test_an_interrupted_pulse_run_resumes_bit_identical(coarse_run, bed_file, tmp_path, monkeypatch):
    cfg, reference = coarse_run
    original = PulseProtocol.after_chunk
    calls = {"n": 0}

    def interrupted(self, sim, t):
        calls["n"] += 1
        if calls["n"] == 150:            # inside the second pulse, after a checkpoint
            raise KeyboardInterrupt
        return original(self, sim, t)

    monkeypatch.setattr(PulseProtocol, "after_chunk", interrupted)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        run(cfg, out, echo=None)
    assert json.loads((out / "manifest.json").read_text())["checkpoint"] is not None
    monkeypatch.setattr(PulseProtocol, "after_chunk", original)
    resumed = run(cfg, out, echo=None)
    assert resumed.status == "completed" and resumed.manifest["resumes"] == 1
    a, b = reference.final_snapshot(), resumed.final_snapshot()
    assert np.array_equal(a.ids, b.ids) and np.array_equal(a.positions, b.positions)
    ref_pulses = json.loads((reference.folder.path / "pulses.json").read_text())["pulses"]
    got = json.loads((out / "pulses.json").read_text())["pulses"]
    assert got == ref_pulses
    for f in (out / "snapshots").glob("*.npz"):
        Snapshot.load(f)


def test_pulse_protocol_refuses_a_mobile_bed_and_a_supply_limit():
    with pytest.raises(ValueError, match="bed.freeze"):
        from bedsorting.experiments.protocols import make_protocol

        cfg = load_config("closure-saturation", {"bed.freeze": False})
        make_protocol(cfg, None, None, 0.08, 0.005, 1e-5)
    with pytest.raises(ValueError, match="fines.total_mass"):
        cfg = load_config("closure-saturation", {"fines.total_mass": 0.01})
        make_protocol(cfg, None, None, 0.08, 0.005, 1e-5)
