"""Our numba DEM against LAMMPS, side by side on the same problem and machine.

Problem (``shared/peers/lammps``): 5000 spheres of 1 cm with the paper's material settle from
a jittered lattice in a closed 0.12 x 0.12 x 0.62 m box (``in.settle``, 10,000 steps of
5e-5 s, skin 2 mm), then the dense bed is timed (``in.bench``).  LAMMPS runs
``pair_style granular hertz/material ... tangential mindlin`` (the same law as ours, the
LIGGGHTS ``hertz tangential history``); LAMMPS and our engine run in turns: settle, bench on
1 rank / 1 thread, bench on 2 ranks / 2 threads.  Printed: particle-steps per second (wall
clock), the same per CPU-second of the process (less sensitive to other load on the
machine), ratios, the machine load (``/proc/loadavg``) beside each figure, and the packing
of both settled beds.

Extra cases of our engine only: a bidisperse bed (size ratio 20: 30 gravel grains of 10 mm
among 50,000 fines of 0.5 mm), with the neighbour-list build timed with the multi-size grids
and with one single grid; and a scaling series 1e3 -> 1e6 particles (cost per particle-step
and memory per particle).

LAMMPS comes from PyPI (``lammps[mpi]==2025.7.22.4.0``) in its own virtual environment
(``$LMP_VENV``, default ``~/.cache/lammps-peer-venv``), created here if missing; its MPI
library needs ``LD_LIBRARY_PATH=<venv>/lib``.

Usage::

    python benchmarks/dem_vs_lammps.py [--nbench 2000] [--skip-lammps] [--skip-extra]
        [--peers PATH] [--scaling 1e3,1e4,1e5,1e6]
"""
from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
LAMMPS_SPEC = "lammps[mpi]==2025.7.22.4.0"


def load() -> str:
    with open("/proc/loadavg") as fh:
        return "load " + " ".join(fh.read().split()[:3])


def find_peers(arg: str | None) -> Path:
    for cand in ([Path(arg)] if arg else []) + [REPO.parent / "shared" / "peers" / "lammps"]:
        if (cand / "in.settle").is_file() and (cand / "in.bench").is_file():
            return cand
    raise SystemExit("cannot find the LAMMPS peer inputs (in.settle, in.bench); give --peers")


# ----------------------------------------------------------------------------- LAMMPS
def lammps_venv() -> tuple[Path | None, str]:
    venv = Path(os.environ.get("LMP_VENV", Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                               / "lammps-peer-venv"))
    if (venv / "bin" / "lmp").exists():
        return venv, "found"
    try:
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, text=True)
        r = subprocess.run([str(venv / "bin" / "pip"), "install", "-q", LAMMPS_SPEC],
                           capture_output=True, text=True)
        if r.returncode != 0:
            return None, f"pip install {LAMMPS_SPEC} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    except (OSError, subprocess.CalledProcessError) as exc:
        return None, f"creating {venv} failed: {exc}"
    return (venv, "installed") if (venv / "bin" / "lmp").exists() else (None, "no lmp after install")


def run_lammps(venv: Path, work: Path, script: str, ranks: int, extra: list[str], log: str) -> dict:
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = str(venv / "lib") + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    cmd = [str(venv / "bin" / "lmp"), "-in", script, "-log", log, "-screen", "none"] + extra
    if ranks > 1:
        cmd = [str(venv / "bin" / "mpirun"), "-np", str(ranks)] + cmd + ["-var", "px", str(ranks)]
    before = load()
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"LAMMPS failed ({' '.join(cmd)}):\n{r.stdout[-1500:]}\n{r.stderr[-1500:]}")
    text = (work / log).read_text()
    m = re.search(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", text)
    cpu = re.search(r"([\d.]+)% CPU use", text)
    loop, procs, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    cpu_frac = float(cpu.group(1)) / 100 if cpu else float("nan")
    return {"rate": atoms * steps / loop,
            "loop": loop, "steps": steps, "atoms": atoms, "procs": procs, "cpu_frac": cpu_frac,
            "load": before, "wall": wall}


# ----------------------------------------------------------------------------- ours
def settle_problem(threads: int):
    from bedsorting.dem import Material, Simulation

    rng = np.random.default_rng(4711)
    g = (np.arange(10) + 0.5) * 0.012
    gz = (np.arange(50) + 0.5) * 0.012
    X, Y, Z = np.meshgrid(g, g, gz, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]) + rng.uniform(-5e-4, 5e-4, (5000, 3))
    sim = Simulation(material=Material.paper(), box=((0, 0, 0), (0.12, 0.12, 0.62)),
                     walls=("xlo", "xhi", "ylo", "yhi", "zlo", "zhi"), dt=5e-5, skin=0.002,
                     threads=threads)
    sim.add_particles(pos, 0.01)
    return sim


def timed_run(sim, steps: int) -> dict:
    before = load()
    c0, t0 = time.process_time(), time.perf_counter()
    sim.run(steps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = sim.n_particles
    return {"rate": n * steps / wall, "rate_cpu_total": n * steps / cpu, "wall": wall, "cpu": cpu,
            "load": before, "steps": steps, "atoms": n}


def packing(x, r, L=0.12):
    from scipy.spatial import cKDTree

    d = 2 * r.mean()
    H = np.sort(x[:, 2])[-100:].mean() + r.mean()
    tree = cKDTree(x)
    lo = np.array([3 * d, 3 * d, 3 * d]); hi = np.array([L - 3 * d, L - 3 * d, H - 4 * d])
    p = lo + (hi - lo) * np.random.default_rng(1).random((400000, 3))
    dist, idx = tree.query(p, k=1)
    phi = float(np.mean(dist < r[idx]))
    pairs = np.array(sorted(tree.query_pairs(2 * r.max())))
    dd = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    touch = pairs[dd < r[pairs[:, 0]] + r[pairs[:, 1]]]
    z_c = np.bincount(touch.ravel(), minlength=len(x))
    inner = ((x[:, 0] > 2 * d) & (x[:, 0] < L - 2 * d) & (x[:, 1] > 2 * d) & (x[:, 1] < L - 2 * d)
             & (x[:, 2] > 2 * d) & (x[:, 2] < H - 3 * d))
    return phi, float(z_c[inner].mean())


def read_dump(path):
    lines = Path(path).read_text().split("\n")
    i = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    cols = lines[i].split()[2:]
    a = np.array([list(map(float, line.split())) for line in lines[i + 1:] if line.strip()])
    return a[:, [cols.index("x"), cols.index("y"), cols.index("z")]], a[:, cols.index("radius")]


def bidisperse(threads: int):
    """30 gravel grains (10 mm, frozen on the floor) among 50,000 fines (0.5 mm) on a touching
    lattice around them, from 3 mm above the floor (size ratio 20, periodic x and y)."""
    from bedsorting.dem import Material, Simulation
    from bedsorting.dem import neighbour as nb

    rng = np.random.default_rng(2)
    L = 0.1          # 30 discs of 10.2 mm cover 25 % of the floor: random placement is quick
    sim = Simulation(material={"gravel": Material(), "fine": Material()}, box=((0, 0, 0), (L, L, 0.05)),
                     periodic=(True, True), walls=("zlo",), threads=threads)
    gravel = []
    while len(gravel) < 30:
        p = np.array([rng.uniform(0, L), rng.uniform(0, L), 0.005])
        if all(np.linalg.norm(((p - q + L / 2) % L) - L / 2) > 0.0102 for q in gravel):
            gravel.append(p)
    gravel = np.array(gravel)
    sim.add_particles(gravel, 0.01, material="gravel", frozen=True)
    d = 0.0005
    g = (np.arange(int(L / d)) + 0.5) * d
    gz = 0.003 + np.arange(10) * d     # a touching lattice through the gravel's lower half
    X, Y, Z = np.meshgrid(g, g, gz, indexing="ij")
    fines = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    fines = fines[np.lexsort((fines[:, 0], fines[:, 1], fines[:, 2]))]
    dv = fines[:, None, :] - gravel[None, :, :]
    dv[..., :2] -= L * np.round(dv[..., :2] / L)
    free = np.all(np.linalg.norm(dv, axis=2) > 0.00525 + 1e-6, axis=1)
    fines = fines[free][:50000]
    sim.add_particles(fines, d, material="fine", velocities=rng.normal(0, 0.01, fines.shape))
    sim.run(steps=100)
    res = timed_run(sim, 500)
    # neighbour build: multi-size grids vs one grid sized for the gravel
    pos, rad = sim._pos, sim._radius
    level, rmax = nb.assign_levels(rad)
    args = (float(sim.skin), sim._box_lo, sim._box_len, sim._periodic, sim._ids,
            np.full(len(rad), -1, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int32),
            np.zeros(0, np.int64), np.zeros((0, 3)))
    build = nb.build_neighbour_list if threads > 1 else nb.build_neighbour_list_serial
    times = {}
    for name, lv, rm, reps in (("multi", level, rmax, 3),
                               ("single", np.zeros(len(rad), np.int32), np.array([rad.max()]), 1)):
        t0 = time.perf_counter()
        for _ in range(reps):             # compiled already by the run above
            out = build(pos, rad, sim._frozen, lv, rm, *args)
        times[name] = (time.perf_counter() - t0) / reps
        times[name + "_pairs"] = int(out[1].size)
    return res, times, sim.dt


def scaling(sizes, threads: int):
    """Dense lattice beds of N 1 cm spheres resting in contact; cost and memory per particle."""
    from bedsorting.dem import Material, Simulation

    rows = []
    for n in sizes:
        side = int(round((n / 4) ** (1 / 3)))
        nx, nz = side, max(1, n // (side * side))
        n = nx * nx * nz
        sp = 0.00999                       # 10 um overlaps: every lattice neighbour touches
        g = (np.arange(nx) + 0.5) * sp
        gz = 0.005 + np.arange(nz) * sp
        X, Y, Z = np.meshgrid(g, g, gz, indexing="ij")
        pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
        pos += np.random.default_rng(0).uniform(-2e-6, 2e-6, pos.shape)
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        sim = Simulation(material=Material(), box=((0, 0, 0), (nx * sp, nx * sp, nz * sp + 0.02)),
                         periodic=(True, True), walls=("zlo",), dt=5e-5, skin=0.002, threads=threads)
        sim.add_particles(pos, 0.01, overlap_tolerance=0.01)
        steps = int(max(20, min(2000, 2e7 // n)))
        sim.run(steps=5)
        res = timed_run(sim, steps)
        state = sum(v.nbytes for v in vars(sim).values() if isinstance(v, np.ndarray))
        rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        rows.append((n, steps, res, state / n, max(rss1 - rss0, 0) * 1024 / n,
                     sim._nbr.size / n, sim.n_rebuilds))
        del sim
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nbench", type=int, default=2000)
    ap.add_argument("--nsettle", type=int, default=10000)
    ap.add_argument("--skip-lammps", action="store_true")
    ap.add_argument("--skip-extra", action="store_true")
    ap.add_argument("--only-extra", action="store_true", help="only the bidisperse and scaling cases")
    ap.add_argument("--peers", default=None)
    ap.add_argument("--scaling", default="1e3,1e4,1e5,1e6")
    args = ap.parse_args(argv)
    import numba

    print(f"machine: {os.cpu_count()} cores, numba {numba.__version__}, threading layer "
          f"{numba.config.THREADING_LAYER}; {load()}")
    work = Path(tempfile.mkdtemp(prefix="dem_vs_lammps_"))
    if not args.only_extra:
        main_comparison(args, work)
    if not args.skip_extra:
        extra_cases(args)
    print(f"\nfiles: {work}")
    return 0


def main_comparison(args, work: Path) -> None:
    lmp = {}
    if not args.skip_lammps:
        peers = find_peers(args.peers)
        venv, how = lammps_venv()
        print(f"LAMMPS: {how}" + (f" ({venv})" if venv else ""))
        if venv is not None:
            for f in ("in.settle", "in.bench"):
                shutil.copy(peers / f, work / f)
            try:
                lmp["settle"] = run_lammps(venv, work, "in.settle", 1, ["-var", "nsettle", str(args.nsettle)], "log.settle")
            except RuntimeError as exc:
                print(exc)
                venv = None
    from bedsorting.dem import warm_up

    # every kernel compiled (or loaded from numba's cache) before any timed region: on a fresh
    # install the first run would otherwise time the compilation (bench 2 at 0.19x, measured)
    print(f"kernels compiled or loaded from numba's cache in {warm_up():.1f} s (not timed)", flush=True)
    ours = {}
    sim = settle_problem(threads=1)
    ours["settle"] = timed_run(sim, args.nsettle)
    ckpt = work / "ours_settled.npz"
    sim.save_checkpoint(ckpt)
    sim.write_dump(work / "ours_settled.dump")
    from bedsorting.dem import Simulation

    for ranks in (1, 2):
        if lmp and "settle" in lmp and venv is not None:
            lmp[f"bench{ranks}"] = run_lammps(venv, work, "in.bench", ranks, ["-var", "nbench", str(args.nbench)],
                                              f"log.bench{ranks}")
        s = Simulation.load_checkpoint(ckpt)
        s._threads = ranks
        # the threaded build throughout: what the threads give.  A run's kernel choice
        # (Simulation.choose_kernels) would spend its first calls timing the one-thread build,
        # a large share of 2,000 steps; later it re-times that build once every 25 calls.
        s.choose_kernels = False
        s.run(steps=10)                        # warm caches (kernels are compiled already)
        ours[f"bench{ranks}"] = timed_run(s, args.nbench)

    print("\n== 5000 spheres, d = 1 cm, dt 5e-5 s (particle-steps per second) ==")
    print(f"{'phase':<10}{'LAMMPS':>12}{'ours':>12}{'ours/LAMMPS':>13}   loads (LAMMPS | ours)")
    for ph, label in (("settle", "settle 1"), ("bench1", "bench 1"), ("bench2", "bench 2")):
        o = ours[ph]
        l_ = lmp.get(ph)
        lr = f"{l_['rate']:.3g}" if l_ else "-"
        ratio = f"{o['rate'] / l_['rate']:.2f}" if l_ else "-"
        print(f"{label:<10}{lr:>12}{o['rate']:>12.3g}{ratio:>13}   {l_['load'] if l_ else '-'} | {o['load']}")
    print("per CPU-second of the process (LAMMPS: loop time x CPU use; ours: process time):")
    for ph in ("settle", "bench1", "bench2"):
        o = ours[ph]
        l_ = lmp.get(ph)
        lc = l_["atoms"] * l_["steps"] / (l_["loop"] * l_["cpu_frac"] * l_["procs"]) if l_ else float("nan")
        print(f"  {ph:<8} LAMMPS {lc:.3g}  ours {o['rate_cpu_total']:.3g} per core-second"
              + (f"  (LAMMPS CPU use {100 * l_['cpu_frac']:.0f}%)" if l_ else ""))
    x, r = read_dump(work / "ours_settled.dump")
    phi, zc = packing(x, r)
    print(f"settled bed, ours:   bulk phi {phi:.4f}, interior coordination {zc:.3f}")
    if (work / "settled.dump").exists():
        x, r = read_dump(work / "settled.dump")
        phi, zc = packing(x, r)
        print(f"settled bed, LAMMPS: bulk phi {phi:.4f}, interior coordination {zc:.3f}")



def extra_cases(args) -> None:
    """The bidisperse case and the scaling series (our engine only)."""
    for threads in (1, 2):
        res, times, dt = bidisperse(threads)
        print(f"\n== bidisperse, ratio 20: 30 gravel (10 mm, frozen) + 50,000 fines (0.5 mm), dt {dt:.3g} s, "
              f"{threads} thread(s) ==")
        print(f"  {res['rate']:.3g} particle-steps/s ({res['load']}); neighbour build: multi-size grids "
              f"{1e3 * times['multi']:.1f} ms, one grid {1e3 * times['single']:.1f} ms "
              f"({times['single'] / times['multi']:.1f}x), pairs {times['multi_pairs']} = {times['single_pairs']}")
    sizes = [int(float(s)) for s in args.scaling.split(",") if s]
    for threads in (1, 2):
        print(f"\n== scaling, dense beds of 1 cm spheres, {threads} thread(s) ==")
        print(f"{'N':>9}{'steps':>7}{'p-steps/s':>11}{'ns/p-step':>11}{'state B/p':>11}{'maxRSS B/p':>12}"
              f"{'pairs/p':>9}  load")
        for n, steps, res, state, rss, ppp, nreb in scaling(sizes, threads):
            print(f"{n:>9}{steps:>7}{res['rate']:>11.3g}{1e9 / res['rate']:>11.0f}{state:>11.0f}{rss:>12.0f}"
                  f"{ppp:>9.2f}  {res['load']}")


if __name__ == "__main__":
    sys.exit(main())
