"""Run configuration, size distributions, slab geometry and fine insertion (no DEM stepping)."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy import integrate, stats

from bedsorting.experiments.config import (
    KEYS, SCHEMA, RunConfig, list_presets, load_config, parse_override, schema_table,
)
from bedsorting.experiments.layers import bed_surface, layer_contents, volume_in_slabs
from bedsorting.experiments.sizes import mean_diameter_cubed, sample_diameters, size_bounds
from bedsorting.io.snapshot import FINE, GRAVEL, Snapshot


# ----------------------------------------------------------------------------- schema
def test_every_key_documented_with_default_that_validates():
    for key in SCHEMA:
        assert key.doc.strip(), key.name
        assert key.check(key.default) == key.default
        assert key.name in schema_table()
    assert RunConfig().to_dict() == {k.name: k.default for k in SCHEMA}


def test_unknown_key_named_with_valid_keys():
    with pytest.raises(ValueError, match=r"unknown config key 'bed\.thicknes'.*bed\.thickness"):
        RunConfig({"bed": {"thicknes": 0.1}})
    with pytest.raises(ValueError, match=r"unknown config key 'beds\.x': no section \[beds\]"):
        RunConfig({"beds.x": 1})


@pytest.mark.parametrize("key, value, fragment", [
    ("bed.thickness", -0.1, "> 0"),
    ("fines.size_ratio", 1.5, "<= 1"),
    ("material.poisson_ratio", 0.5, "< 0.5"),
    ("gravel.distribution", "normal", "'uniform', 'lognormal'"),
    ("run.seed", 1.5, "an integer"),
    ("fluid.enabled", 1, "true or false"),
    ("stop.duration", float("nan"), "> 0"),
])
def test_bad_values_name_key_and_range(key, value, fragment):
    with pytest.raises(ValueError) as err:
        RunConfig({key: value})
    assert f"'{key}'" in str(err.value) and fragment in str(err.value)


def test_cross_key_checks():
    with pytest.raises(ValueError, match="give only one"):
        RunConfig({"fines.feed_rate": 1.0, "fines.feed_mass_rate": 1.0})
    with pytest.raises(ValueError, match="domain.length"):
        RunConfig({"domain.length": 0.015})
    with pytest.raises(ValueError, match="fines.d_m"):
        RunConfig({"fines.d_m": 0.02})


def test_overrides_parse_toml_values():
    assert parse_override("fines.size_ratio=0.25") == ("fines.size_ratio", 0.25)
    assert parse_override("domain.floor=open") == ("domain.floor", "open")
    assert parse_override("domain.periodic_x = true") == ("domain.periodic_x", True)
    cfg = load_config("case1-scaled", ["fines.size_ratio=0.1", "bed.seed=7"])
    assert cfg["fines.size_ratio"] == 0.1 and cfg["bed.seed"] == 7
    assert math.isclose(cfg.fine_diameter, 0.001)


def test_hash_ignores_documentation_and_threads_only():
    cfg = load_config("case1-scaled")
    assert cfg.replace({"run.threads": 2, "run.description": "x", "run.progress": False}).hash == cfg.hash
    assert cfg.replace({"fines.size_ratio": 0.3}).hash != cfg.hash
    assert cfg.replace({"run.seed": 2}).hash != cfg.hash


def test_toml_round_trip(tmp_path):
    cfg = load_config("case2-bridging-scaled", {"fines.size_ratio": 0.0, "stop.duration": 0.7})
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    again = load_config(path)
    assert again == cfg and again.hash == cfg.hash
    assert set(tomllib.loads(path.read_text())) == {k.split(".")[0] for k in KEYS}


def test_presets_documented_and_paper_values():
    presets = list_presets()
    assert {"case1", "case1-scaled", "case2-bridging", "case2-bridging-scaled", "case3-percolation",
            "case3-percolation-scaled"} <= set(presets)
    for name in presets:
        cfg = load_config(name)
        assert presets[name] and len(cfg["run.notes"]) > 200, name
        assert "paper" in cfg["run.notes"].lower(), name
    c2, c3 = load_config("case2-bridging"), load_config("case3-percolation")
    assert (c2["fines.d_m"], c2["fines.sigma"], c2["gravel.d_m"], c2["gravel.sigma"]) == (0.000349, 1.98, 0.007427, 1.251)
    assert (c3["fines.d_m"], c3["fines.sigma"], c3["gravel.d_m"], c3["gravel.sigma"]) == (0.000235, 1.983, 0.010141, 1.462)
    for c in (c2, c3):
        assert (c["domain.length"], c["domain.width"], c["bed.thickness"]) == (0.5, 0.15, 0.1)
    # scaled versions keep the paper's size ratios d_m / D_m
    for full, scaled in (("case2-bridging", "case2-bridging-scaled"), ("case3-percolation", "case3-percolation-scaled")):
        a, b = load_config(full), load_config(scaled)
        assert math.isclose(a["fines.d_m"] / a["gravel.d_m"], b["fines.d_m"] / b["gravel.d_m"], rel_tol=2e-3)
        assert (a["fines.sigma"], a["gravel.sigma"]) == (b["fines.sigma"], b["gravel.sigma"])
    c1 = load_config("case1")
    assert (c1["domain.length"], c1["domain.width"], c1["bed.thickness"], c1["gravel.d_m"]) == (0.2, 0.2, 0.08, 0.01)


# ----------------------------------------------------------------------------- sizes
@pytest.mark.parametrize("sigma, t", [(1.98, 2.5), (1.462, 1.5), (1.251, 2.0)])
def test_truncated_lognormal_third_moment_against_quadrature(sigma, t):
    s = math.log(sigma)
    pdf = lambda z: stats.norm.pdf(z) / (stats.norm.cdf(t) - stats.norm.cdf(-t))  # noqa: E731
    expected, _ = integrate.quad(lambda z: math.exp(3 * s * z) * pdf(z), -t, t)
    assert math.isclose(mean_diameter_cubed("lognormal", 1.0, sigma, t), expected, rel_tol=1e-10)


def test_lognormal_samples_bounds_and_median():
    rng = np.random.default_rng(0)
    d = sample_diameters("lognormal", 3.49e-4, 1.98, 2.5, 200_000, rng)
    lo, hi = size_bounds("lognormal", 3.49e-4, 1.98, 2.5)
    assert d.min() >= lo and d.max() <= hi
    assert math.isclose(np.median(d), 3.49e-4, rel_tol=0.01)  # geometric mean = median
    assert math.isclose(np.mean(d ** 3), mean_diameter_cubed("lognormal", 3.49e-4, 1.98, 2.5), rel_tol=0.03)
    # geometric std of a normal truncated at +-2.5 sd: sd * sqrt(1 - 2 t phi(t)/(2 Phi(t)-1))
    t = 2.5
    factor = math.sqrt(1 - 2 * t * stats.norm.pdf(t) / (2 * stats.norm.cdf(t) - 1))
    assert math.isclose(np.std(np.log(d)), math.log(1.98) * factor, rel_tol=0.01)


# ----------------------------------------------------------------------------- geometry
def test_slab_volumes_hand_values():
    r = 0.01
    v = volume_in_slabs(np.array([0.0]), np.array([2 * r]), np.array([-1.0, 0.0, r / 2, 1.0]))
    full = 4 / 3 * math.pi * r ** 3
    cap = math.pi * (r / 2) ** 2 * (3 * r - r / 2) / 3  # cap of height r/2 above z = r/2
    assert np.allclose(v, [full / 2, full / 2 - cap, cap], rtol=1e-12)


def _lattice_bed(layers=6, n=4, D=0.01):
    """Simple cubic stack of spheres of diameter D touching; box n D x n D."""
    idx = np.arange(n)
    x, y, z = np.meshgrid(idx, idx, np.arange(layers), indexing="ij")
    pos = np.column_stack([(x.ravel() + 0.5) * D, (y.ravel() + 0.5) * D, (z.ravel() + 0.5) * D])
    return Snapshot(positions=pos, diameters=np.full(len(pos), D), material=np.full(len(pos), GRAVEL),
                    box_lo=np.zeros(3), box_hi=np.array([n * D, n * D, 1.0]))


def test_bed_surface_of_simple_cubic_stack():
    D = 0.01
    snap = _lattice_bed(layers=6, D=D)
    z_s, bulk = bed_surface(snap, D)
    assert math.isclose(bulk, math.pi / 6, rel_tol=2e-3)  # simple cubic solid fraction
    # top layer spans [5D, 6D]: its slab solid fraction is pi/4 (1 - (2u)^2) for u = (z - 5.5D)/D;
    # half the bulk value (pi/12) is reached where 1 - 4u^2 = 1/3, u = 1/sqrt(6)
    assert math.isclose(z_s, 5.5 * D + D / math.sqrt(6), abs_tol=0.02 * D)


def test_layer_contents_counts_fines_by_class():
    D = 0.01
    bed = _lattice_bed(layers=8, D=D)
    fines_z = np.array([7.0, 4.0, 0.5]) * D  # surface layer, subsurface layer, below
    pos = np.vstack([bed.positions, np.column_stack([np.full(3, 0.5 * D), np.full(3, 0.5 * D), fines_z])])
    snap = Snapshot(positions=pos, diameters=np.r_[bed.diameters, np.full(3, 0.001)],
                    material=np.r_[bed.material, np.full(3, FINE)], box_lo=bed.box_lo, box_hi=bed.box_hi)
    lc = layer_contents(snap, D, 2.0, 5.0, bed_surface_z=8.0 * D)
    v = math.pi / 6 * 0.001 ** 3
    assert math.isclose(lc.fines_surface, v) and math.isclose(lc.fines_subsurface, v)
    assert math.isclose(lc.fines_below, v) and lc.fines_above == 0.0
    assert math.isclose(lc.gravel_porosity_subsurface, 1 - math.pi / 6, rel_tol=1e-9)


# ----------------------------------------------------------------------------- feeding
def _feeder_sim(cfg):
    from bedsorting.experiments.engine import make_simulation

    sim = make_simulation(cfg, "feed")
    bed = _lattice_bed(layers=3, n=4, D=cfg.gravel_diameter)
    sim.add_particles(bed.positions, bed.diameters, material="gravel", frozen=True)
    return sim


def test_feeder_rate_no_overlap_and_state_restore():
    from bedsorting.experiments.feeding import FineFeeder

    cfg = RunConfig({"domain.length": 0.04, "domain.width": 0.04, "domain.height": 0.2,
                     "domain.periodic_x": True, "domain.periodic_y": True, "bed.thickness": 0.03,
                     "fines.distribution": "lognormal", "fines.d_m": 0.002, "fines.sigma": 1.5,
                     "fines.feed_mass_rate": 0.02, "run.seed": 5})
    sim = _feeder_sim(cfg)
    feeder = FineFeeder(cfg, bed_top=0.03)
    feeder.feed(sim, 0.01)
    saved = feeder.state()
    pos_after_first, d_after_first = sim.positions.copy(), sim.diameters.copy()
    feeder.feed(sim, 0.02)
    # mass rate: fed solid volume follows 0.02 kg/s / 2350 kg/m3 within half a grain
    target = 0.02 * 0.02 / 2350.0
    assert abs(feeder.fed_volume - target) <= 0.5 * math.pi / 6 * size_bounds("lognormal", 0.002, 1.5, 2.5)[1] ** 3
    assert feeder.fed_count == int(np.sum(sim.material == FINE))
    assert math.isclose(feeder.fed_volume, float(np.sum(math.pi / 6 * sim.diameters[sim.material == FINE] ** 3)))
    # no overlap anywhere (minimum image across the periodic sides)
    p, d = sim.positions, sim.diameters
    delta = p[:, None, :] - p[None, :, :]
    delta[..., :2] -= 0.04 * np.round(delta[..., :2] / 0.04)
    dist = np.sqrt((delta ** 2).sum(-1)) + np.eye(len(p))
    assert np.all(dist >= 0.5 * (d[:, None] + d[None, :]) - 1e-12)
    fines = sim.material == FINE
    assert np.all(sim.positions[fines, 2] - 0.5 * d[fines] >= feeder.z_lo - 1e-12)
    # restoring the state repeats the second batch exactly
    sim2 = _feeder_sim(cfg)
    sim2.add_particles(pos_after_first[48:], d_after_first[48:], material="fine")
    again = FineFeeder(cfg, bed_top=0.03)
    again.restore(saved)
    again.feed(sim2, 0.02)
    assert np.array_equal(sim2.positions, sim.positions) and again.state() == feeder.state()


def test_size_floor_moment_and_samples():
    """Floor at 0.48 d_m of sigma = 1.98: E[D^3] against quadrature; ~14 % of grains removed."""
    d_m, sigma, t, floor = 1.047e-3, 1.98, 2.5, 5e-4
    s = math.log(sigma)
    a = math.log(floor / d_m) / s
    norm = stats.norm.cdf(t) - stats.norm.cdf(a)
    expected, _ = integrate.quad(lambda z: d_m ** 3 * math.exp(3 * s * z) * stats.norm.pdf(z) / norm, a, t)
    assert math.isclose(mean_diameter_cubed("lognormal", d_m, sigma, t, floor), expected, rel_tol=1e-10)
    assert math.isclose(stats.norm.cdf(a) - stats.norm.cdf(-t), 0.14, abs_tol=0.01)
    d = sample_diameters("lognormal", d_m, sigma, t, 50_000, np.random.default_rng(3), floor)
    assert d.min() >= floor and size_bounds("lognormal", d_m, sigma, t, floor) == (pytest.approx(floor), d_m * sigma ** t)
    with pytest.raises(ValueError, match="fines.d_min"):
        RunConfig({"fines.distribution": "lognormal", "fines.sigma": 1.5, "fines.d_min": 0.01})


def test_engine_sleep_keys_reach_the_feeding_engine_only_and_stay_out_of_the_hash_while_off():
    from bedsorting.dem import Sleep
    from bedsorting.experiments.engine import make_simulation

    base = RunConfig({"fines.size_ratio": 0.3})
    assert base.hash == base.replace({"engine.sleep_time": 0.1}).hash   # off: its settings do not matter
    on = base.replace({"engine.sleep": True, "engine.sleep_speed": 2e-3, "engine.sleep_time": 0.02})
    assert on.hash != base.hash
    assert make_simulation(on, "feed").sleep == Sleep(speed=2e-3, time=0.02, wake=10.0)
    assert make_simulation(on, "bed").sleep is None          # beds are poured without sleeping
    assert make_simulation(base, "feed").sleep is None
    with pytest.raises(ValueError, match="engine.sleep = true needs engine.backend = 'native'"):
        make_simulation(on.replace({"engine.backend": "lammps"}), "feed")


def test_the_bed_keeps_its_time_step_when_the_feeding_takes_a_larger_one():
    """bed.dt_fraction: the bed's pour at its own fraction of the gravel's Rayleigh time, the
    feeding at engine.dt_fraction of the fine's; the bed then hashes as the bed of a run fed at
    the bed's step (one bed whatever the feeding's step), and the key is out of the hash while 0."""
    from bedsorting.dem.material import Material, rayleigh_time
    from bedsorting.experiments.bed import bed_hash
    from bedsorting.experiments.engine import time_step

    base = RunConfig({"fines.size_ratio": 0.1})
    assert base.hash == base.replace({"bed.dt_fraction": 0.0}).hash
    big = base.replace({"engine.dt_fraction": 0.2, "bed.dt_fraction": 0.1})
    mat = Material.paper()
    # T_R = pi r sqrt(rho/G) / (0.1631 nu + 0.8766) of the 1 cm gravel and of the 1 mm fines
    t_gravel, t_fine = float(rayleigh_time(0.005, mat)), float(rayleigh_time(0.0005, mat))
    assert time_step(big, "bed") == pytest.approx(0.1 * t_gravel, rel=1e-12) == time_step(base, "bed")
    assert time_step(big, "feed") == pytest.approx(0.2 * t_fine, rel=1e-12)
    assert bed_hash(big) == bed_hash(base) != bed_hash(base.replace({"engine.dt_fraction": 0.2}))
    assert big.hash != base.replace({"engine.dt_fraction": 0.2}).hash
