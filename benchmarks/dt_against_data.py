"""A larger feeding time step against the shipped closure's own DEM runs, on the very same beds.

``benchmarks/dt_study.py`` compares time steps on beds each time step pours itself, so a
difference mixes the bed's change with the feeding's.  Here every run picked from the shipped
closure's data set (``default_closure_dataset.csv``; its runs are the ``closure-saturation``
pipeline preset's, found by their config hash) is run again with ``engine.dt_fraction`` set to
``--fraction`` (default 0.2) and ``bed.dt_fraction`` set to the run's own step, so the gravel is
poured exactly as it was (the same bed file, checked by its SHA-256 against the data set's record
when it has one) and only the feeding's step changes.  Printed per run: the replay's three figures
between the run and its rerun (:func:`bedsorting.analysis.replay.run_difference`: the worst pulse,
the final split, the layers' ``beta``), each against the data's bed-to-bed spread at that ratio
(the median pair, ``benchmarks/bed_spread.py --dataset``), the pulses of both, and the rerun's
feeding wall time and simulated time; then the mean bed-by-bed shift of the surface's share and
``beta`` with its standard error (a trend with dt that repeats on every bed is a real effect; a
single bed's change is one more trajectory).  A figure (``--out``/dt_against_data.png) shows
each run's cumulative split pulse by pulse, the shipped run against the rerun.

Runs are run folders under ``--out``, so an interrupted study resumes::

    python benchmarks/dt_against_data.py --runs 'size_ratio=0.15_seed=4-*' 'size_ratio=0.3_seed=*' \\
        [--fraction 0.2] [--out runs/dt-against-data] [--threads 1]

``--pipeline DIR`` runs nothing: it takes the finished runs of a ``bedsorting pipeline`` output
folder (``DIR/dem/<sweep>/runs/*``) that are sweep points of the shipped data set (the same
``size_ratio=..._seed=...`` name, the same bed recipe), e.g. the preset's sweeps run with another
protocol, and compares each with its shipped run the same way (``--runs`` defaults to every run)::

    python benchmarks/dt_against_data.py --pipeline runs/sweep-fast [--runs PATTERN ...]
"""
from __future__ import annotations

import argparse
import fnmatch
import json
import time
from pathlib import Path

import numpy as np


def shipped_configs() -> dict:
    """``{config hash: RunConfig}`` of every run of the ``closure-saturation`` pipeline preset."""
    from bedsorting.surrogate.preset import load_preset

    return {r.config.hash: r.config for spec in load_preset("closure-saturation").sweeps
            for r in spec.sweep().expand()}


def main(argv=None) -> int:
    from bedsorting.analysis.replay import bed_spread, dataset_pulse_runs, load_pulse_run, run_difference
    from bedsorting.closure import default_dataset_path
    from bedsorting.experiments import run
    from bedsorting.io.files import sha256_file
    from bedsorting.surrogate.datasets import TabularDataset

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", nargs="+", default=None,
                    help="names of the data set's runs (shell-style patterns: 'size_ratio=0.3_seed=*'); "
                         "required unless --pipeline")
    ap.add_argument("--pipeline", type=Path, default=None,
                    help="compare the finished runs of this pipeline output folder instead of running")
    ap.add_argument("--fraction", type=float, default=0.2, help="the feeding's engine.dt_fraction (default 0.2)")
    ap.add_argument("--out", type=Path, default=Path("runs/dt-against-data"))
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    if args.runs is None and args.pipeline is None:
        ap.error("give --runs (runs to feed again) or --pipeline DIR (finished runs to compare)")
    ds = TabularDataset.load(default_dataset_path())
    shipped = {r.name: r for r in dataset_pulse_runs(ds)}
    configs = shipped_configs()
    floor = {round(s.material["size_ratio"], 6): s for s in bed_spread(list(shipped.values()))}
    info = ds.metadata["runs"]
    if args.pipeline is not None:
        return compare_pipeline(args.pipeline, shipped, {n: configs.get(info[n]["config_hash"]) for n in shipped},
                                floor, args.runs or ["*"])
    names = sorted({n for pat in args.runs for n in fnmatch.filter(shipped, pat)})
    if not names:
        raise SystemExit(f"no run of the shipped data set matches {args.runs}; runs: {', '.join(sorted(shipped))}")
    rows = []
    for name in names:
        cfg0 = configs.get(info[name]["config_hash"])
        if cfg0 is None:
            raise SystemExit(f"{name}: its config hash is not one of the closure-saturation preset's runs")
        cfg = cfg0.replace({"engine.dt_fraction": args.fraction, "bed.dt_fraction": cfg0["engine.dt_fraction"],
                            "run.threads": args.threads, "run.progress": False})
        folder = args.out / f"{name}-dt{args.fraction:g}"
        t0 = time.perf_counter()
        run(cfg, out=folder, echo=lambda _m: None)
        wall = time.perf_counter() - t0
        again = load_pulse_run(folder)
        recorded = info[name].get("bed")
        if recorded and sha256_file(folder / "bed.npz") != recorded:
            raise SystemExit(f"{folder}: the bed differs from the shipped run's ({recorded}): not the same pour")
        ref = shipped[name]
        pulse, final, beta = run_difference(ref, again)
        manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
        timings = manifest.get("timings", {})
        feed, per_h = timings.get("feed_wall_s", 0.0), timings.get("sim_s_per_wall_h", 0.0)
        spread = floor.get(round(ref.fine_diameter / ref.gravel_diameter, 6))
        rows.append((name, ref, again, pulse, final, beta, spread, manifest, wall))
        print(f"{name}: dt {cfg0['engine.dt_fraction']:g} -> {args.fraction:g}: "
              + compared(ref, again, pulse, final, beta, spread)
              + f"; feeding {feed:.0f} s wall for {feed * per_h / 3600:.1f} s simulated (this call {wall:.0f} s)",
              flush=True)
    summarise(rows)
    figure(rows, args.out / "dt_against_data.png", args.fraction)
    print(f"figure: {args.out / 'dt_against_data.png'}")
    return 0


def compared(ref, again, pulse: float, final: float, beta: float, spread) -> str:
    """One run against its shipped run: the replay's three figures beside the bed-to-bed medians."""
    return (f"worst pulse {pulse:.3f}, final split {final:.3f}, beta {beta:.3f}"
            + (f" (bed-to-bed median {np.median(spread.pulse):.3f} / {np.median(spread.final_split):.3f} / "
               f"{np.median(spread.beta):.3f})" if spread else " (one bed at this ratio: no spread)")
            + f"; pulses {len(ref.fed)} / {len(again.fed)}")


def summarise(rows) -> None:
    """The table of ``rows`` (``name, shipped run, rerun, worst pulse, final split, beta, spread, ...``),
    how many lie inside the bed-to-bed median, and the mean bed-by-bed shift with its standard error."""
    print("\n| run | pulses shipped / rerun | split surface/sub/top shipped | rerun | worst pulse | final split | beta |")
    print("|---|---|---|---|---|---|---|")
    for name, ref, again, pulse, final, beta, *_ in rows:
        print(f"| {name} | {len(ref.fed)} / {len(again.fed)} | " + "/".join(f"{v:.3f}" for v in ref.split) + " | "
              + "/".join(f"{v:.3f}" for v in again.split) + f" | {pulse:.3f} | {final:.3f} | {beta:.3f} |")
    with_spread = [(r[4], r[5], r[6]) for r in rows if r[6] is not None]
    if with_spread:
        inside_split = sum(final <= np.median(sp.final_split) for final, _, sp in with_spread)
        inside_beta = sum(beta <= np.median(sp.beta) for _, beta, sp in with_spread)
        print(f"inside the bed-to-bed median: final split {inside_split} of {len(with_spread)}, beta {inside_beta} of "
              f"{len(with_spread)} (runs at ratios with two or more shipped beds)")
    if len(rows) > 1:
        finals = np.array([r[4] for r in rows])
        betas = np.array([r[5] for r in rows])
        print(f"final split difference min / median / max {finals.min():.3f} / {np.median(finals):.3f} / "
              f"{finals.max():.3f}; beta {betas.min():.3f} / {np.median(betas):.3f} / {betas.max():.3f}")
        d_share = np.array([again.split[0] - ref.split[0] for _, ref, again, *_ in rows])
        d_beta = np.array([again.beta()[-1, 0] - ref.beta()[-1, 0] for _, ref, again, *_ in rows])
        for label, d in (("surface share", d_share), ("surface beta", d_beta)):
            se = d.std(ddof=1) / np.sqrt(len(d))
            print(f"rerun - shipped, {label}: {d.mean():+.4f} +- {se:.4f} (standard error, {len(d)} beds, "
                  f"{int(np.sum(np.sign(d) == np.sign(d.mean())))} with that sign)")


def compare_pipeline(folder: Path, shipped: dict, configs: dict, floor: dict, patterns) -> int:
    """``--pipeline``: every finished run of ``folder`` that is a sweep point of the shipped data set
    against its shipped run (module doc).  ``configs``: each shipped run's configuration (or None),
    ``floor``: the bed-to-bed spreads by size ratio."""
    from bedsorting.analysis.replay import load_pulse_run, run_difference
    from bedsorting.experiments.bed import bed_hash
    from bedsorting.experiments.config import load_config

    by_point = {name.split("-")[0]: name for name in shipped}
    rows, skipped = [], []
    for run_dir in sorted((folder / "dem").glob("*/runs/*")):
        point = run_dir.name.split("-")[0]
        name = by_point.get(point)
        if name is None or not any(fnmatch.fnmatch(name, p) for p in patterns):
            continue
        again = load_pulse_run(run_dir)
        if again.stop_reason is None:
            skipped.append(f"{run_dir.name} (not finished)")
            continue
        ref = shipped[name]
        cfg0 = configs[name]
        if cfg0 is not None and bed_hash(cfg0) != bed_hash(load_config(run_dir / "config.toml")):
            skipped.append(f"{run_dir.name} (another bed recipe than the shipped run's)")
            continue
        pulse, final, beta = run_difference(ref, again)
        spread = floor.get(round(ref.fine_diameter / ref.gravel_diameter, 6))
        feed = json.loads((run_dir / "manifest.json").read_text(encoding="utf-8")).get("timings", {}).get("feed_wall_s", 0.0)
        rows.append((name, ref, again, pulse, final, beta, spread, feed))
        print(f"{run_dir.name}: " + compared(ref, again, pulse, final, beta, spread) + f"; feeding {feed:.0f} s wall",
              flush=True)
    for line in skipped:
        print(f"left out: {line}")
    if not rows:
        raise SystemExit(f"{folder}: no finished run of it is a sweep point of the shipped data set")
    summarise(rows)
    print(f"feeding of the {len(rows)} runs: {sum(r[7] for r in rows):.0f} s of wall time on one thread each")
    return 0


def figure(rows, path: Path, fraction: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bedsorting.io.files import atomic_path

    fig, axes = plt.subplots(1, len(rows), figsize=(3.2 * len(rows), 3.0), squeeze=False, sharey=True)
    for ax, (name, ref, again, *_rest) in zip(axes[0], rows):
        for run, style, label in ((ref, "-", "shipped (dt 0.1)"), (again, "--", f"rerun (dt {fraction:g})")):
            cum = np.cumsum(run.parts, axis=0) / np.cumsum(run.fed)[:, None]
            k = np.arange(1, len(run.fed) + 1)
            for j, (part, colour) in enumerate(zip(("surface", "subsurface", "top"), ("C0", "C1", "C2"))):
                ax.plot(k, cum[:, j], style, color=colour, label=f"{part}, {label}" if ax is axes[0][0] else None)
        ax.set_title(name.split("-")[0].replace("size_ratio=", "d/D ").replace("_seed=", ", bed "), fontsize=8)
        ax.set_xlabel("pulse")
    axes[0][0].set_ylabel("cumulative share of the arrived fines")
    axes[0][0].legend(fontsize=5)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
