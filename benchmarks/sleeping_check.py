"""What sleeping changes in pulse-and-settle runs, and what it saves (issue 11 item 1).

For every case ``RATIO:SEED[,SEED...]`` it takes the completed ``closure-saturation`` run of that
size ratio and bed under ``--reference`` (a pipeline or sweep folder, runs without sleeping),
runs the same configuration with ``engine.sleep = true`` on the same bed (its ``bed.npz``) in
``--out``/on, and compares, run by run:

- the final split of the arrived fines (surface / subsurface / top, ``analysis.replay``'s
  mapping) and both layers' ``beta`` at the end;
- the pulse outcomes: the largest difference, over the pulses both runs have, of the
  cumulative split;
- the number of pulses to saturation and the feeding wall time.

The yardstick is the DEM's own bed-to-bed spread at that ratio (the reference runs on other
beds, as ``benchmarks/bed_spread.py``): a run with sleeping is another trajectory of the same
bed, so it passes when it differs from the run without sleeping by no more than two beds
differ.  Cases given with ``--side-by-side`` are also rerun without sleeping in ``--out``/off,
concurrently with their sleeping run, so the speed ratio is measured at one load.  ``--set
KEY=VALUE`` changes the sleeping runs' configuration (e.g. ``engine.sleep_speed=0.003`` for a
threshold study); their folders then go to ``--out``/on-<the settings>, so runs of different
settings never mix.  Run folders resume; a figure of the cumulative split per pulse goes to
``--out``/sleeping_check.png.

    python benchmarks/sleeping_check.py --reference PIPELINE_DIR --out runs/sleeping-check \\
        --cases 0.45:1,2 0.3:1,2 0.2:1,2 --side-by-side 0.3:1 --jobs 2 [--set engine.sleep_speed=0.003]
"""
from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def parse_cases(items: list[str]) -> list[tuple[float, int]]:
    out = []
    for item in items:
        ratio, _, seeds = item.partition(":")
        if not seeds:
            raise SystemExit(f"case {item!r}: expected RATIO:SEED[,SEED...], e.g. 0.3:1,2")
        out += [(float(ratio), int(s)) for s in seeds.split(",")]
    return out


def reference_runs(folder: Path) -> dict[tuple[float, int], Path]:
    """Completed pulse runs under ``folder`` by (size ratio, bed seed)."""
    import json
    import re

    found = {}
    for manifest in sorted(folder.glob("**/runs/*/manifest.json")):
        m = re.match(r"size_ratio=([0-9.]+)_seed=(\d+)-", manifest.parent.name)
        if m and (manifest.parent / "pulses.json").is_file() and \
                json.loads(manifest.read_text()).get("status") == "completed":
            found.setdefault((float(m.group(1)), int(m.group(2))), manifest.parent)
    return found


def parse_settings(items: list[str]) -> dict:
    """``KEY=VALUE`` overrides (TOML values) of the sleeping runs; only ``engine.sleep_*`` keys."""
    import tomllib

    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.startswith("engine.sleep_"):
            raise SystemExit(f"--set {item!r}: expected engine.sleep_<name>=VALUE, e.g. engine.sleep_speed=0.003")
        out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
    return out


def one_run(ref: str, out: str, sleep: bool, settings: dict | None = None) -> float:
    """Run the reference folder's configuration (with or without sleeping; ``settings``
    override the sleeping keys) in ``out``; wall s."""
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    from bedsorting.experiments import load_config, run

    overrides = {"engine.sleep": sleep, "run.progress": False}
    if sleep:
        overrides.update(settings or {})
    cfg = load_config(str(Path(ref) / "config.toml"), overrides)
    t0 = time.perf_counter()
    run(cfg, out=out, echo=None, shared_bed=str(Path(ref) / "bed.npz"))
    return time.perf_counter() - t0


def summary(folder: Path) -> dict:
    import json

    from bedsorting.analysis.replay import load_pulse_run

    pulses = load_pulse_run(folder)
    cum = np.cumsum(pulses.parts, axis=0) / np.cumsum(pulses.fed)[:, None]
    manifest = json.loads((folder / "manifest.json").read_text())
    return {"split": cum[-1], "cum": cum, "beta": pulses.beta()[-1], "pulses": len(pulses.fed),
            "wall": float(manifest.get("timings", {}).get("feed_wall_s") or np.nan)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", type=Path, required=True, help="pipeline or sweep folder of runs without sleeping")
    ap.add_argument("--out", type=Path, default=Path("runs/sleeping-check"))
    ap.add_argument("--cases", nargs="+", required=True, help="RATIO:SEED[,SEED...]")
    ap.add_argument("--side-by-side", nargs="*", default=[], help="cases also rerun without sleeping, concurrently")
    ap.add_argument("--jobs", type=int, default=2, help="runs at once (one thread each)")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                    help="sleeping key of the sleeping runs, e.g. engine.sleep_speed=0.003 (repeatable)")
    args = ap.parse_args(argv)
    settings = parse_settings(args.settings)
    on_dir = "on" + "".join(f"-{k.removeprefix('engine.')}={v:g}" for k, v in sorted(settings.items()))
    refs = reference_runs(args.reference)
    cases = parse_cases(args.cases)
    side = parse_cases(args.side_by_side)
    missing = [c for c in cases + side if c not in refs]
    if missing:
        raise SystemExit(f"no completed reference run under {args.reference} for (d/D, bed) {missing}")
    todo = []                           # side-by-side pairs first, so each pair runs at one load
    for c in side:
        todo += [(c, True), (c, False)]
    todo += [(c, True) for c in cases if c not in side]
    folders = {(c, s): args.out / (on_dir if s else "off") / refs[c].name for c, s in todo}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        jobs = {(c, s): pool.submit(one_run, str(refs[c]), str(folders[(c, s)]), s, settings) for c, s in todo}
        for (c, s), job in jobs.items():
            print(f"d/D {c[0]:g} bed {c[1]} sleep {'on' if s else 'off'}: {job.result():.0f} s", flush=True)
    rows = []
    for c in cases + [c for c in side if c not in cases]:
        off = summary(refs[c])
        on = summary(folders[(c, True)])
        rerun = summary(folders[(c, False)]) if c in side else None
        others = [summary(refs[k]) for k in refs if k[0] == c[0] and k[1] != c[1]]
        spread_split = max((float(np.abs(off["split"] - o["split"]).max()) for o in others), default=np.nan)
        spread_beta = max((float(np.abs(off["beta"] - o["beta"]).max()) for o in others), default=np.nan)
        n = min(len(off["cum"]), len(on["cum"]))
        rows.append((c, off, on, rerun, float(np.abs(off["split"] - on["split"]).max()),
                     float(np.abs(off["beta"] - on["beta"]).max()),
                     float(np.abs(off["cum"][:n] - on["cum"][:n]).max()), spread_split, spread_beta))
    print("\n| d/D | bed | pulses off/on | final split surface/sub/top off | on | split diff | beta surface/sub "
          "off | on | beta diff | worst pulse diff | bed-to-bed split / beta | feed wall s off/on | speed-up |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for c, off, on, rerun, ds, db, dp, ss, sb in rows:
        f3 = lambda v: "/".join(f"{x:.3f}" for x in v)  # noqa: E731
        w_off = rerun["wall"] if rerun else off["wall"]
        note = "" if rerun else " (reference's own load)"
        print(f"| {c[0]:g} | {c[1]} | {off['pulses']}/{on['pulses']} | {f3(off['split'])} | {f3(on['split'])} | "
              f"{ds:.3f} | {f3(off['beta'])} | {f3(on['beta'])} | {db:.3f} | {dp:.3f} | {ss:.3f} / {sb:.3f} | "
              f"{w_off:.0f}/{on['wall']:.0f}{note} | {w_off / on['wall']:.2f}x |")
        if rerun is not None and not np.array_equal(rerun["split"], off["split"]):
            print(f"   note: the rerun without sleeping differs from the reference (split {f3(rerun['split'])})")
    if len(rows) > 1:
        print_paired(rows)
    figure = args.out / ("sleeping_check.png" if not settings else f"sleeping_check_{on_dir}.png")
    _figure(rows, figure)
    print(f"\nfigure: {figure}")
    return 0


def print_paired(rows) -> None:
    """Whether sleeping shifts results one way: the mean over the runs of (with - without) in the
    final surface share and surface ``beta``, its standard error and how many runs share the
    sign (a shift within each run's spread can still be systematic)."""
    from dt_study import paired          # benchmarks/ is the script's folder, on sys.path

    print("\nwith - without sleeping over the runs: mean +- standard error (runs with that sign)")
    for name, key in (("surface share", "split"), ("surface beta", "beta")):
        mean, se, same, n = paired([r[1][key][0] for r in rows], [r[2][key][0] for r in rows])
        print(f"  {name}: {mean:+.4f} +- {se:.4f} ({same}/{n})")


def _figure(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = min(4, len(rows))
    nrow = -(-len(rows) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.9 * nrow), squeeze=False, sharey=True)
    for ax in axes.flat[len(rows):]:
        ax.set_visible(False)
    for ax, (c, off, on, *_rest) in zip(axes.flat, rows):
        for run, style, label in ((off, "-", "no sleeping"), (on, "--", "sleeping")):
            x = np.arange(1, len(run["cum"]) + 1)
            for k, (name, colour) in enumerate(zip(("surface", "subsurface", "top"), ("C0", "C1", "C2"))):
                ax.plot(x, run["cum"][:, k], style, color=colour, label=f"{name}, {label}")
        ax.set_title(f"d/D {c[0]:g}, bed {c[1]}")
        ax.set_xlabel("pulse")
    for row in axes:
        row[0].set_ylabel("cumulative share of arrived fines")
    axes.flat[0].legend(fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
