"""DEM engine mechanics: neighbour lists, energy, checkpoints, reproducibility, API."""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bedsorting.dem import Material, Simulation
from bedsorting.dem.material import effective_youngs_modulus
from bedsorting.dem.neighbour import assign_levels, build_neighbour_list
from bedsorting.io.snapshot import FINE, GRAVEL, Snapshot


def jittered_lattice(n, lo, hi, spacing, rng, jitter=0.1):
    """n centres on a simple cubic lattice of the given spacing filling the box from below."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    counts = np.floor((hi - lo) / spacing).astype(int)
    idx = np.indices(counts).reshape(3, -1).T
    idx = idx[np.lexsort((idx[:, 0], idx[:, 1], idx[:, 2]))][:n]
    assert idx.shape[0] == n, "box too small for the lattice"
    return lo + (idx + 0.5) * spacing + rng.uniform(-jitter, jitter, (n, 3)) * spacing


def test_multigrid_full_list_equals_brute_force_pairs():
    """Size ratio 20, periodic x and y: the half list holds exactly the pairs within cutoff."""
    rng = np.random.default_rng(3)
    n = 3000
    L = np.array([0.06, 0.05, 0.04])
    d = np.where(rng.random(n) < 0.01, 0.01, 0.0005) * rng.uniform(0.7, 1.0, n)
    pos = rng.random((n, 3)) * L
    r = d / 2
    skin = 1e-4
    periodic = np.array([True, True, False])
    level, rmax = assign_levels(r)
    assert rmax.size >= 2
    offsets, nbr, hist, t_off, t_ent, t_rows = build_neighbour_list(
        pos, r, np.zeros(n, np.bool_), level, rmax, skin, np.zeros(3), L, periodic, np.arange(n, dtype=np.int64),
        np.full(n, -1, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0, np.int64),
        np.zeros((0, 3)))
    got = []
    for i in range(n):
        got.extend((min(i, int(j)), max(i, int(j))) for j in nbr[offsets[i]:offsets[i + 1]])
    assert len(got) == len(set(got))                     # each pair exactly once
    got = set(got)
    # transposed index: entries where j is the neighbour, ascending
    for j in range(0, n, 7):
        ent = t_ent[t_off[j]:t_off[j + 1]]
        assert np.all(np.diff(ent) > 0) and np.all(nbr[ent] == j)
        rows = t_rows[t_off[j]:t_off[j + 1]]
        assert np.all((offsets[rows] <= ent) & (ent < offsets[rows + 1]))   # the owning rows
    assert t_off[-1] == nbr.size
    tree = cKDTree(pos, boxsize=[L[0], L[1], 1e9])
    want = set()
    for i, j in tree.query_pairs(2 * r.max() + skin):
        dv = pos[i] - pos[j]
        dv[:2] -= L[:2] * np.round(dv[:2] / L[:2])
        if np.linalg.norm(dv) < r[i] + r[j] + skin:
            want.add((min(i, j), max(i, j)))
    assert got == want


@pytest.mark.parametrize("cells", [2, 3])
def test_periodic_boxes_of_two_and_three_cells_hold_the_brute_force_pairs(cells):
    """A search reads each row of cells along x as one or two runs of consecutive cells (two
    where the row wraps around a periodic side); with 2 or 3 cells per periodic side every
    search wraps: the half list holds exactly the pairs within cutoff under the minimum image."""
    rng = np.random.default_rng(11 + cells)
    r0, skin = 5e-4, 2e-4
    L = np.array([(cells + 0.5) * (2 * r0 + skin), (cells + 0.5) * (2 * r0 + skin), 0.004])
    n = 60 * cells
    pos = rng.random((n, 3)) * L
    r = np.full(n, r0)
    periodic = np.array([True, True, False])
    level, rmax = assign_levels(r)
    offsets, nbr = build_neighbour_list(
        pos, r, np.zeros(n, np.bool_), level, rmax, skin, np.zeros(3), L, periodic, np.arange(n, dtype=np.int64),
        np.full(n, -1, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0, np.int64),
        np.zeros((0, 3)))[:2]
    got = [(min(i, int(j)), max(i, int(j))) for i in range(n) for j in nbr[offsets[i]:offsets[i + 1]]]
    assert len(got) == len(set(got))
    want = set()
    for i in range(n):
        for j in range(i + 1, n):
            dv = pos[i] - pos[j]
            dv[:2] -= L[:2] * np.round(dv[:2] / L[:2])
            if np.linalg.norm(dv) < 2 * r0 + skin:
                want.add((i, j))
    assert len(want) > 2 * n and set(got) == want


def test_rows_longer_than_the_one_pass_buffer_give_the_same_list():
    """A build searches each row once into a buffer of a few entries per row, sized from the old
    list's mean row length; a longer row is searched again.  Dense spheres with a large skin (about
    nine entries per half row): with an old list of mean 0 (a 4-entry buffer, most rows too long)
    and of mean 30 (no row too long) the lists are the same, and hold the brute-force pairs."""
    rng = np.random.default_rng(5)
    n, r = 1728, np.full(1728, 5e-4)
    pos = jittered_lattice(n, (0, 0, 0), (0.0125, 0.0125, 0.0125), 1.02e-3, rng, jitter=0.05)
    skin = 6e-4
    level, rmax = assign_levels(r)
    common = (pos, r, np.zeros(n, np.bool_), level, rmax, skin, np.zeros(3), np.full(3, 0.0125),
              np.zeros(3, np.bool_), np.arange(n, dtype=np.int64), np.full(n, -1, np.int64))
    rest = (np.zeros(0, np.int32), np.zeros(0, np.int64), np.zeros((0, 3)))
    short = build_neighbour_list(*common, np.zeros(n + 1, np.int64), *rest)
    roomy = build_neighbour_list(*common, np.arange(n + 1, dtype=np.int64) * 30, *rest)
    rows = np.diff(short[0])
    assert (rows > 4).mean() > 0.5 and rows.max() < 64
    for a, b in zip(short, roomy):
        np.testing.assert_array_equal(a, b)
    want = {(i, j) for i, j in cKDTree(pos).query_pairs(2 * 5e-4 + skin)}
    got = {(min(i, int(j)), max(i, int(j))) for i in range(n) for j in short[1][short[0][i]:short[0][i + 1]]}
    assert got == want


def test_elastic_frictionless_gas_conserves_energy():
    """e = 1, mu = 0, periodic x/y between two walls: KE + Hertz energy drifts < 0.2 %."""
    mat = Material(restitution=1.0, friction=0.0)
    rng = np.random.default_rng(1)
    L = 0.05
    pos = jittered_lattice(250, np.zeros(3), np.full(3, L), 0.00625, rng)
    dia = np.full(250, 0.004)
    sim = Simulation(material=mat, box=((0, 0, 0), (L, L, L)), periodic=(True, True),
                     walls=("zlo", "zhi"), gravity=(0, 0, 0))
    sim.add_particles(pos, dia, velocities=rng.normal(0, 0.5, (len(pos), 3)))
    ystar_pp = effective_youngs_modulus(mat, mat)

    def energy(s):
        c = s.contacts()
        d = s.diameters
        m = 2350 * np.pi * d ** 3 / 6
        ke = 0.5 * np.sum(m * np.sum(s.velocities ** 2, axis=1))
        idx = {int(k): q for q, k in enumerate(s.ids)}
        pe = 0.0
        for i, j, delta in zip(c.id_i, c.id_j, c.overlap):
            ri = d[idx[int(i)]] / 2
            rs = ri if j < 0 else ri * (d[idx[int(j)]] / 2) / (ri + d[idx[int(j)]] / 2)
            pe += 8 / 15 * ystar_pp * math.sqrt(rs) * delta ** 2.5
        return ke + pe

    e0 = energy(sim)
    sim.run(duration=0.3)
    assert sim.n_rebuilds > 5
    assert abs(energy(sim) - e0) / e0 < 2e-3
    assert np.abs(sim.angular_velocities).max() == 0.0


def small_bed(threads=2, n=400, seed=5, threaded=False):
    rng = np.random.default_rng(seed)
    L = 0.05
    pos = jittered_lattice(n, np.zeros(3), np.array([L, L, 0.15]), 0.0075, rng, 0.05)
    dia = rng.uniform(0.003, 0.006, n)
    sim = Simulation(material=Material(), box=((0, 0, 0), (L, L, 0.15)), periodic=(True, False),
                     threads=threads, sort_every=3)
    if threaded:
        sim.serial_below = 0      # use the threaded kernels even for this small bed
        sim.choose_kernels = False
    sim.add_particles(pos, dia, velocities=rng.normal(0, 0.1, (len(pos), 3)))
    return sim


def state(sim):
    return [sim.positions, sim.velocities, sim.angular_velocities, sim.ids]


def test_checkpoint_restart_is_bit_identical(tmp_path):
    a = small_bed()
    a.run(steps=600)
    a.save_checkpoint(tmp_path / "c.npz")
    a.run(steps=600)
    b = Simulation.load_checkpoint(tmp_path / "c.npz")
    assert b.step == 600 and b.time == pytest.approx(600 * b.dt)
    b.run(steps=600)
    for x, y in zip(state(a), state(b)):
        assert np.array_equal(x, y)
    assert a.n_rebuilds == b.n_rebuilds and a.n_rebuilds > 3
    ca, cb = a.contacts(), b.contacts()
    assert np.array_equal(ca.tangential_force, cb.tangential_force)


def test_two_runs_with_two_threads_and_one_thread_are_identical():
    a, b = small_bed(2, threaded=True), small_bed(2, threaded=True)
    c = small_bed(1)
    for s in (a, b, c):
        s.run(steps=500)
    assert a.n_rebuilds > 2
    for x, y, z in zip(state(a), state(b), state(c)):
        assert np.array_equal(x, y)
        assert np.array_equal(x, z)


def test_contact_history_survives_rebuild_and_sort():
    sim = small_bed()
    sim.run(duration=0.3)
    before = sim.contacts()
    key = lambda c: {(int(i), int(j), w): q for q, (i, j, w) in enumerate(zip(c.id_i, c.id_j, c.wall))}  # noqa: E731
    assert np.count_nonzero(np.linalg.norm(before.tangential_force, axis=1)) > 50
    sim._n_rebuilds = 0            # the next build also sorts the particles spatially
    sim._rebuild()
    after = sim.contacts()
    kb, ka = key(before), key(after)
    assert set(kb) == set(ka)
    for k, q in kb.items():
        assert np.array_equal(before.tangential_force[q], after.tangential_force[ka[k]])


def test_frozen_particles_push_but_do_not_move_and_removal():
    sim = Simulation(box=((0, 0, 0), (0.1, 0.1, 0.1)), walls=())
    base = sim.add_particles([[0.05, 0.05, 0.02]], 0.01, frozen=True)
    top = sim.add_particles([[0.05, 0.05, 0.0302]], 0.01)
    sim.run(duration=0.3)
    p = sim.positions
    assert np.array_equal(p[0], [0.05, 0.05, 0.02])
    assert p[1, 2] == pytest.approx(0.03, abs=1e-4)   # resting on the frozen grain
    c = sim.contacts()
    assert len(c) == 1 and (c.id_i[0], c.id_j[0]) in ((0, 1), (1, 0))
    assert c.normal_force[0] == pytest.approx(2350 * np.pi * 0.01 ** 3 / 6 * 9.81, rel=1e-3)
    sim.remove_particles(base)
    sim.run(duration=0.05)
    assert sim.ids.tolist() == [1] and sim.removed_ids == [0]
    assert sim.velocities[0, 2] < -0.3
    assert np.array_equal(top, [1])


def test_snapshot_dump_and_kinetic_energy(tmp_path):
    sim = Simulation(material={"gravel": Material(), "fine": Material(restitution=0.5)},
                     box=((0, 0, 0), (0.1, 0.1, 0.1)), periodic=(True, True))
    sim.add_particles([[0.05, 0.05, 0.05]], 0.01, velocities=[[1.0, 0, 0]])
    sim.add_particles([[0.02, 0.02, 0.02]], 0.001, material="fine", angular_velocities=[[0, 0, 10.0]])
    m0 = 2350 * np.pi * 0.01 ** 3 / 6
    m1 = 2350 * np.pi * 0.001 ** 3 / 6
    assert sim.kinetic_energy() == pytest.approx(0.5 * m0 + 0.5 * 0.4 * m1 * 0.0005 ** 2 * 100)
    snap = sim.snapshot()
    assert isinstance(snap, Snapshot)
    assert snap.material.tolist() == [GRAVEL, FINE] and snap.periodic.tolist() == [True, True, False]
    sim.write_dump(tmp_path / "a.dump")
    lines = (tmp_path / "a.dump").read_text().splitlines()
    assert lines[0] == "ITEM: TIMESTEP" and lines[2] == "ITEM: NUMBER OF ATOMS" and lines[3] == "2"
    assert lines[4] == "ITEM: BOX BOUNDS pp pp ff"
    assert lines[8] == "ITEM: ATOMS id type x y z radius vx vy vz"
    row = lines[10].split()
    assert row[:2] == ["2", "2"] and float(row[5]) == pytest.approx(0.0005)


def test_callback_stops_the_run():
    sim = Simulation(box=((0, 0, 0), (0.1, 0.1, 0.1)))
    sim.add_particles([[0.05, 0.05, 0.09]], 0.01)
    seen = []
    sim.run(duration=1.0, callback=lambda s: seen.append(s.time) or s.time >= 0.05,
            callback_interval=0.01)
    assert len(seen) == 5
    assert sim.time == pytest.approx(0.05, abs=sim.dt)
