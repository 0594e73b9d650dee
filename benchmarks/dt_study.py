"""The DEM time step as a validated choice: restitution, packing and a regime result at 0.1, 0.15
and 0.2 of the Rayleigh time (issue 11 item 4).

Three checks, each at every ``engine.dt_fraction`` (``--fractions``, default 0.1 0.15 0.2):

1. **Restitution.** A 1 cm and a 2 mm sphere of the paper's material (e = 0.4) hit the floor
   wall at 0.3 m/s, about the terminal speed of the fines. Printed: the measured
   ``v_out / v_in`` against ``e``.
2. **Packing.** Uniform 1 cm spheres poured in air and settled (``experiments.packing``, seed 1).
   Printed: the porosity of the window, against the seed-to-seed spread of such packings (0.003,
   docs/porosity.md).
3. **Regime.** ``closure-saturation`` runs at d/D 0.3 (``--size-ratio``) on the beds ``--seeds`` (default 1),
   pulse and settle to saturation. Printed: the final split of the arrived fines (surface /
   subsurface / top, ``analysis.replay``'s mapping) and the surface's ``beta``, mean over the
   beds, against the DEM's own bed-to-bed spread at that ratio (``benchmarks/bed_spread.py``:
   0.10 in the split, 0.035 in ``beta``). On one bed a changed time step is another
   trajectory, so a single bed's change is a sample of that spread; a trend with dt that
   repeats on every bed is a real effect: with several ``--seeds`` the bed-by-bed
   differences against the first fraction are printed too (mean, standard error, how many
   beds share the sign).

Each fraction pours its own gravel bed by default (the bed's settling follows the time step
too), so a bed-by-bed difference mixes the bed's change with the feeding's. ``--same-bed`` feeds
every fraction on the bed the first fraction poured (``bed.file``): the difference is then the
feeding's time step alone, on one gravel skeleton.

A fraction passes when every result stays within 1 % of ``e``, within the packing spread and
within the bed-to-bed spread of the 0.1 result. The largest fraction that passes is the
candidate default of the closure presets. Runs are run folders under ``--out``, so an
interrupted study resumes.

    python benchmarks/dt_study.py [--out runs/dt-study] [--fractions 0.1 0.15 0.2] [--seeds 1 2 3]
        [--same-bed] [--size-ratio 0.3]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

E, SPEED = 0.4, 0.3
PACKING_SPREAD = 0.003              # one packing's standard deviation (docs/porosity.md)
SPLIT_SPREAD, BETA_SPREAD = 0.10, 0.035   # beds 1-4 at d/D 0.3 (benchmarks/bed_spread.py)


def restitution(fraction: float, diameter: float) -> float:
    """``v_out / v_in`` of one sphere hitting the floor wall at ``SPEED`` (no gravity, no fluid)."""
    from bedsorting.dem import Material, Simulation
    from bedsorting.dem.material import rayleigh_time

    mat = Material.paper()
    r = diameter / 2
    dt = fraction * float(rayleigh_time(r, mat))
    sim = Simulation(material=mat, box=((0, 0, 0), (10 * diameter, 10 * diameter, 10 * diameter)),
                     walls=("zlo",), gravity=(0, 0, 0), dt=dt)
    sim.add_particles([[5 * diameter, 5 * diameter, r + 5 * dt * SPEED]], diameter, velocities=[[0, 0, -SPEED]])
    for _ in range(1_000_000):
        sim.run(steps=1)
        if sim.velocities[0, 2] > 0 and sim.positions[0, 2] > r:
            break
    return float(sim.velocities[0, 2] / SPEED)


def packing(fraction: float) -> float:
    from bedsorting.experiments.packing import PackingSpec, pour_packing

    return float(pour_packing(PackingSpec(seed=1, overrides=(("engine.dt_fraction", fraction),)),
                              log=lambda _m: None).porosity)


def _folder_name(fraction: float, seed: int, size_ratio: float, same_bed: bool) -> str:
    """The run folder of one regime run (the names of the earlier studies kept for d/D 0.3)."""
    return (f"regime-dt{fraction:g}" + ("" if seed == 1 else f"-bed{seed}") + ("-samebed" if same_bed else "")
            + ("" if size_ratio == 0.3 else f"-r{size_ratio:g}"))


def regime(fraction: float, out: Path, seed: int = 1, bed_file: Path | None = None,
           size_ratio: float = 0.3) -> tuple[np.ndarray, float, float]:
    """Final split (surface, subsurface, top), surface beta and wall time of a pulse run at
    ``size_ratio`` (default d/D 0.3); ``bed_file``: feed on that settled bed instead of pouring one."""
    from bedsorting.analysis.replay import load_pulse_run
    from bedsorting.experiments import load_config, run

    over = {"fines.size_ratio": size_ratio, "bed.seed": seed, "engine.dt_fraction": fraction,
            "run.progress": False, "run.threads": 1}
    if bed_file is not None:
        over["bed.file"] = str(bed_file)
    cfg = load_config("closure-saturation", over)
    folder = out / _folder_name(fraction, seed, size_ratio, bed_file is not None)
    t0 = time.perf_counter()
    run(cfg, out=folder, echo=lambda _m: None)
    pulses = load_pulse_run(folder)
    split = pulses.parts.sum(axis=0) / pulses.fed.sum()
    return split, float(pulses.beta()[-1, 0]), time.perf_counter() - t0


def regime_or_failure(fraction: float, out: Path, seed: int, bed_file: Path | None = None,
                      size_ratio: float = 0.3):
    """:func:`regime`, or NaNs when the run fails (a gravel bed that does not settle at this time
    step is a result of the study too: printed, left out of the means, and the fraction fails)."""
    try:
        return regime(fraction, out, seed, bed_file, size_ratio)
    except ValueError as exc:
        print(f"dt_fraction {fraction:g}, bed {seed}: FAILED: {exc}", flush=True)
        return np.full(3, np.nan), float("nan"), 0.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/dt-study"))
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.1, 0.15, 0.2])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1], help="beds of the regime runs")
    ap.add_argument("--same-bed", action="store_true",
                    help="feed every fraction on the bed the first fraction poured (the feeding's time step alone)")
    ap.add_argument("--size-ratio", type=float, default=0.3, help="d/D of the regime runs (default 0.3)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for f in args.fractions:
        e1, e2 = restitution(f, 0.01), restitution(f, 0.002)
        p = packing(f)
        per_bed = [regime_or_failure(f, args.out, seed, _first_bed(args, seed) if f != args.fractions[0] else None,
                                     args.size_ratio) for seed in args.seeds]
        for seed, (sp, b, w) in zip(args.seeds, per_bed):
            if np.isfinite(b):
                print(f"dt_fraction {f:g}, bed {seed}: d/D {args.size_ratio:g} split " + "/".join(f"{v:.3f}" for v in sp)
                      + f", surface beta {b:.3f} ({w:.0f} s)", flush=True)
        split = np.nanmean([sp for sp, _, _ in per_bed], axis=0)
        beta = float(np.nanmean([b for _, b, _ in per_bed]))
        wall = float(np.sum([w for _, _, w in per_bed]))
        rows.append((f, e1, e2, p, split, beta, wall, per_bed))
        print(f"dt_fraction {f:g}: e {e1:.4f} (1 cm) {e2:.4f} (2 mm); porosity {p:.4f}", flush=True)
    ref = rows[0]
    print(f"\nagainst dt_fraction {ref[0]:g}: restitution within 1 % of e = {E}, porosity within {PACKING_SPREAD}, "
          f"split within {SPLIT_SPREAD}, beta within {BETA_SPREAD}")
    print(f"| dt_fraction | e (1 cm) | e (2 mm) | porosity | d/D {args.size_ratio:g} split surface/sub/top (mean of beds "
          f"{args.seeds}) | surface beta | run wall s | passes |")
    print("|---|---|---|---|---|---|---|---|")
    best = ref[0]
    for f, e1, e2, p, split, beta, wall, per_bed in rows:
        ok = (all(np.isfinite(b) for _, b, _ in per_bed) and abs(e1 / E - 1) <= 0.01 and abs(e2 / E - 1) <= 0.01 and abs(p - ref[3]) <= PACKING_SPREAD
              and np.abs(split - ref[4]).max() <= SPLIT_SPREAD and abs(beta - ref[5]) <= BETA_SPREAD)
        if ok:
            best = max(best, f)
        print(f"| {f:g} | {e1:.4f} | {e2:.4f} | {p:.4f} | " + "/".join(f"{v:.3f}" for v in split)
              + f" | {beta:.3f} | {wall:.0f} | {'yes' if ok else 'no'} |")
    print(f"\nlargest fraction within the spreads: {best:g} (mean of {len(args.seeds)} bed(s); look for a trend "
          f"with dt that repeats on every bed before changing a default)")
    if len(args.seeds) > 1:
        print_paired(rows, args.seeds)
    return 0


def _first_bed(args, seed: int) -> Path | None:
    """With ``--same-bed``, the bed file of the first fraction's run on bed ``seed`` (None: pour one)."""
    if not args.same_bed:
        return None
    bed = args.out / _folder_name(args.fractions[0], seed, args.size_ratio, False) / "bed.npz"
    return bed if bed.is_file() else None


def paired(ref_values, values) -> tuple[float, float, int, int]:
    """Mean bed-by-bed difference, its standard error, how many beds share the mean's sign, and
    how many pairs there were (beds where both runs ended)."""
    d = np.asarray(values, float) - np.asarray(ref_values, float)
    d = d[np.isfinite(d)]
    se = float(d.std(ddof=1) / np.sqrt(d.size))
    return float(d.mean()), se, int(np.sum(np.sign(d) == np.sign(d.mean()))), int(d.size)


def print_paired(rows, seeds) -> None:
    """The systematic part: each bed run at two time steps is a pair, so the mean of the
    differences over the beds, against its standard error, separates a trend with dt from the
    bed-to-bed scatter that a difference of means hides."""
    ref = rows[0]
    ref_surface = [sp[0] for sp, _, _ in ref[7]]
    ref_beta = [b for _, b, _ in ref[7]]
    print(f"\nbed-by-bed differences against dt_fraction {ref[0]:g} (beds {seeds}): mean +- standard error, "
          f"beds with that sign")
    print("| dt_fraction | surface share | surface beta |")
    print("|---|---|---|")
    for f, *_rest, per_bed in rows[1:]:
        ds = paired(ref_surface, [sp[0] for sp, _, _ in per_bed])
        db = paired(ref_beta, [b for _, b, _ in per_bed])
        print(f"| {f:g} | {ds[0]:+.3f} +- {ds[1]:.3f} ({ds[2]}/{ds[3]}) | "
              f"{db[0]:+.3f} +- {db[1]:.3f} ({db[2]}/{db[3]}) |")


if __name__ == "__main__":
    raise SystemExit(main())
