"""Cost that follows what moves (:mod:`bedsorting.dem.sleeping`): frozen-frozen pairs are not
listed; a settled pile falls asleep, a falling grain wakes it, and sleeping changes the
outcome less than a grain's size; checkpoints and thread counts stay bit-identical."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from bedsorting.dem import Fluid, Material, Simulation, Sleep

D = 0.002          # fines, m
L = 0.016          # periodic box side (8 d)


def pile(sleep=None, threads=1, threaded=False, gravel=True, n=200):
    """Fines poured in water on a floor between four frozen 6 mm grains (periodic x, y)."""
    rng = np.random.default_rng(11)
    sim = Simulation(material={"gravel": Material(), "fine": Material()}, box=((0, 0, 0), (L, L, 0.05)),
                     periodic=(True, True), walls=("zlo",), fluid=Fluid(), sleep=sleep, threads=threads,
                     sort_every=5)
    if threaded:
        sim.serial_below = 0
        sim.choose_kernels = False    # always the threaded build
    if gravel:
        g = np.array([[0.004, 0.004, 0.003], [0.012, 0.004, 0.003], [0.004, 0.012, 0.003],
                      [0.012, 0.012, 0.003]])
        sim.add_particles(g, 0.006, material="gravel", frozen=True)
    side = (np.arange(6) + 0.5) * (L / 6)
    z = 0.0075 + np.arange(8) * 0.0026
    X, Y, Z = np.meshgrid(side, side, z, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])[:n]
    sim.add_particles(pos + rng.uniform(-2e-4, 2e-4, pos.shape), D, material="fine",
                      velocities=rng.normal(0, 0.02, pos.shape))
    return sim


def fines(sim):
    return sim.material == 1


def test_frozen_frozen_pairs_are_not_in_the_neighbour_list():
    sim = Simulation(box=((0, 0, 0), (0.1, 0.03, 0.05)), walls=("zlo",))
    row = np.array([[0.005 + 0.00999 * k, 0.015, 0.005] for k in range(9)])
    sim.add_particles(row, 0.01, frozen=True)                    # touching frozen grains
    top = sim.add_particles(row[:4] + [0.005, 0, 0.0095], 0.01)  # mobile grains resting on them
    sim.run(steps=10)
    frozen = sim._frozen
    nbr = sim._nbr
    owner = np.repeat(np.arange(sim.n_particles), np.diff(sim._offsets))
    assert nbr.size > 0 and not np.any(frozen[owner] & frozen[nbr])
    listed = {frozenset((int(sim._ids[a]), int(sim._ids[b]))) for a, b in zip(owner, nbr)}
    tree = cKDTree(sim.positions)
    close = tree.query_pairs(0.01 + sim.skin)
    want = {frozenset((a, b)) for a, b in close if not (sim.frozen[a] and sim.frozen[b])}
    assert listed == want and len(close) > len(want) >= 7       # 8 frozen-frozen pairs left out
    c = sim.contacts()
    pairs = c.id_j >= 0
    assert pairs.sum() > 0 and not np.any(sim.frozen[c.id_i[pairs]] & sim.frozen[c.id_j[pairs]])
    assert set(c.id_i[pairs]) | set(c.id_j[pairs]) >= set(top.tolist())


@pytest.fixture(scope="module")
def settled():
    sim = pile(Sleep())
    sim.run(duration=2.4)     # the last grains roll on the floor and slow with tau = rho d^2/(30 mu) ~ 0.3 s
    return sim


def test_a_settled_pile_falls_asleep(settled):
    sim = settled
    assert sim.n_awake == 0 and sim.asleep[fines(sim)].all()
    assert not sim.asleep[~fines(sim)].any()                  # frozen grains never sleep
    assert np.abs(sim.velocities).max() == 0.0
    # asleep, the pile still carries its weight: floor + gravel carry the fines' submerged weight
    c = sim.contacts()
    floor = c.normal_force[c.wall == "zlo"].sum()
    n_f = int(fines(sim).sum())
    weight = n_f * (2350 - 1000) * np.pi * D ** 3 / 6 * 9.81
    on_i = c.normal_force * c.normal[:, 2] + c.tangential_force[:, 2]     # vertical force on id_i
    fine_i = (c.id_j >= 0) & sim.frozen[np.maximum(c.id_j, 0)] & ~sim.frozen[c.id_i]
    fine_j = (c.id_j >= 0) & sim.frozen[c.id_i] & ~sim.frozen[np.maximum(c.id_j, 0)]
    on_gravel = on_i[fine_i].sum() - on_i[fine_j].sum()
    assert floor + on_gravel == pytest.approx(weight, rel=1e-3)
    # a run of sleeping particles is nearly free and changes nothing
    before = sim.positions.copy()
    sim.run(steps=2000)
    assert np.array_equal(sim.positions, before)


def test_a_falling_grain_wakes_the_pile_and_it_sleeps_again(settled):
    sim = settled
    top = sim.positions[fines(sim), 2].max()
    new = sim.add_particles([[L / 2, L / 2, top + 3 * D]], D, material="fine", velocities=[[0, 0, -0.1]])
    awake = []
    sim.run(duration=1.0, callback=lambda s: awake.append(s.n_awake), callback_interval=0.005)
    assert max(awake) > 3                   # the impact woke neighbours, not only the grain
    assert awake[-1] == 0                   # ... and all fell asleep again
    z_new = sim.positions[sim.ids == new[0], 2][0]
    assert top - D < z_new < top + 1.5 * D  # it came to rest on the pile


def test_sleeping_changes_the_settled_pile_by_less_than_a_grain():
    results = {}
    for label, sleep in (("sleep", Sleep()), ("none", None)):
        sim = pile(sleep)
        sim.run(duration=2.4)
        z = sim.positions[fines(sim), 2]
        results[label] = (np.mean(z), np.sort(z)[-20:].mean(), sim.n_awake)
    (m_s, top_s, awake_s), (m_n, top_n, awake_n) = results["sleep"], results["none"]
    assert awake_s == 0 and awake_n > 0
    assert abs(m_s - m_n) < 0.05 * D and abs(top_s - top_n) < 0.1 * D


def test_checkpoint_with_sleepers_is_bit_identical(tmp_path):
    a = pile(Sleep(time=0.02))
    a.run(duration=0.45)
    assert 0 < a.n_awake < a.n_particles - 4 and a.asleep.any()
    a.save_checkpoint(tmp_path / "c.npz")
    a.run(duration=0.15)
    b = Simulation.load_checkpoint(tmp_path / "c.npz")
    assert b.sleep == Sleep(time=0.02)
    b.run(duration=0.15)
    for x, y in ((a.positions, b.positions), (a.velocities, b.velocities),
                 (a.angular_velocities, b.angular_velocities), (a.asleep, b.asleep),
                 (a.forces, b.forces)):
        assert np.array_equal(x, y)
    assert np.array_equal(a.contacts().tangential_force, b.contacts().tangential_force)


def test_sleeping_runs_are_identical_on_one_and_two_threads():
    a = pile(Sleep(time=0.02), threads=2, threaded=True)
    c = pile(Sleep(time=0.02), threads=1)
    for s in (a, c):
        s.run(duration=0.45)
    assert a.n_rebuilds > 3 and 0 < a.n_awake < a.n_particles
    for x, y in ((a.positions, c.positions), (a.velocities, c.velocities), (a.asleep, c.asleep)):
        assert np.array_equal(x, y)


def _pairs(sim):
    """{(id_i, id_j): history} of the neighbour list, the pair read from the lower id."""
    owner = np.repeat(np.arange(sim.n_particles), np.diff(sim._offsets))
    out = {}
    for a, b, h in zip(sim._ids[owner], sim._ids[sim._nbr], sim._hist):
        out[(int(a), int(b)) if a < b else (int(b), int(a))] = tuple(h if a < b else -h)
    return out


def test_list_updates_around_moving_grains_match_a_full_build(settled, tmp_path):
    """While most of a pile sleeps, the list is updated around the grains that move
    (neighbour.update_neighbour_list): the same pairs and histories as a full build, and runs
    stay bit-identical across a checkpoint and on two threads."""
    settled.save_checkpoint(tmp_path / "settled.npz")
    runs = []
    for threads in (1, 2):
        sim = Simulation.load_checkpoint(tmp_path / "settled.npz")
        sim._threads = threads
        sim.serial_below = 0
        sim.choose_kernels = threads == 1
        top = sim.positions[fines(sim), 2].max()
        sim.add_particles([[0.25 * L, 0.3 * L, top + 2 * D], [0.7 * L, 0.6 * L, top + 3 * D]], D,
                          material="fine", velocities=[[0, 0, -0.1], [0, 0, -0.1]])
        sim.run(duration=0.1)
        if threads == 1:
            sim.save_checkpoint(tmp_path / "mid.npz")
        sim.run(duration=0.1)
        runs.append(sim)
    a, b = runs
    assert a.n_list_updates > 3 and a.asleep.any()
    resumed = Simulation.load_checkpoint(tmp_path / "mid.npz")
    resumed.run(duration=0.1)
    for other in (b, resumed):
        for x, y in ((a.positions, other.positions), (a.velocities, other.velocities), (a.asleep, other.asleep)):
            assert np.array_equal(x, y)
    # the updated list against a full build of the same state
    from bedsorting.dem.neighbour import assign_levels, build_neighbour_list_serial

    level, rmax = assign_levels(a._radius)
    n = a.n_particles
    full = build_neighbour_list_serial(a._xref, a._radius, a._frozen, level, rmax, float(a.skin), a._box_lo,
                                       a._box_len, a._periodic, a._ids, np.arange(n), a._offsets, a._nbr,
                                       a._ids, a._hist)
    ref = Simulation.load_checkpoint(tmp_path / "mid.npz")      # any simulation of the same particles
    ref._offsets, ref._nbr, ref._hist = full[0], full[1], full[2]
    ref._ids = a._ids
    assert _pairs(a) == _pairs(ref) and len(_pairs(a)) > 100


def test_sleep_validation():
    with pytest.raises(ValueError, match="Sleep.speed"):
        Sleep(speed=0.0)
    with pytest.raises(ValueError, match="Sleep.wake"):
        Sleep(wake=0.5)
    with pytest.raises(ValueError, match="sleep must be a Sleep"):
        Simulation(box=((0, 0, 0), (1, 1, 1)), sleep=True)
