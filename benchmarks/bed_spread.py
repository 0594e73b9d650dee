"""The DEM's own bed-to-bed spread of pulse runs: the floor a closure's replay is judged against.

Every pulse-and-settle run under a pipeline or sweep folder is read; for each d/D (and sortings)
with runs on more than one bed, it prints the final split of the arrived fines per run
(surface / subsurface / top, ``analysis.replay``'s mapping) and the surface's ``beta`` at the
end, then the replay's three figures between each pair of runs on different beds
(:func:`bedsorting.analysis.replay.bed_spread`: the largest per-pulse difference, pulses paired
by index; the final split; the layers' ``beta``), min / median / max over the pairs.  A closure,
which knows the grains but not the bed they were poured into, cannot be expected to replay a run
closer than another bed of the same grains does.  ``bedsorting replay`` prints the same table for
the runs it is given.

With a pipeline folder (its ``datasets/closure.csv``) it also prints the floor of the model card's
``log10 zeta*`` R^2: each run's measured trapping coefficients (unbounded, finite) predicted by the
mean over the other beds of the same d/D, each interpolated in ``beta`` before the pulse, pooled
over the runs.

A closure data set (``--dataset [CSV]``; without a value the shipped closure's) stands for its
runs (:func:`bedsorting.analysis.replay.dataset_pulse_runs`): the shipped data's floor needs no
DEM run folders.

    python benchmarks/bed_spread.py PIPELINE_OR_SWEEP_DIR
    python benchmarks/bed_spread.py --dataset [CSV]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bedsorting.analysis.replay import bed_spread, bed_spread_table, dataset_pulse_runs, load_pulse_run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path, nargs="?",
                    help="a pipeline folder (its dem/*/runs) or a sweep folder (its runs)")
    ap.add_argument("--dataset", nargs="?", const="shipped", default=None, metavar="CSV",
                    help="the runs of a closure data set instead (no value: the shipped closure's)")
    args = ap.parse_args(argv)
    if (args.folder is None) == (args.dataset is None):
        ap.error("give a folder or --dataset")
    if args.dataset is not None:
        from bedsorting.closure import default_dataset_path

        data = default_dataset_path() if args.dataset == "shipped" else Path(args.dataset)
        runs = dataset_pulse_runs(data)
    else:
        data = args.folder / "datasets" / "closure.csv"
        runs = [load_pulse_run(p.parent) for p in sorted(args.folder.glob("**/runs/*/pulses.json"))]
    spreads = bed_spread(runs)
    print("per run: final split surface/subsurface/top; surface beta at the end")
    for s in spreads:
        print(f"d/D {s.material['size_ratio']:g} (sigma_g {s.material['gravel_gsd_sigma']:g}, "
              f"sigma_f {s.material['fine_gsd_sigma']:g}):")
        for run in (r for r in runs if r.path in s.runs):
            print(f"  {run.path.name:<40} " + "/".join(f"{v:.2f}" for v in run.split)
                  + f"   {float(run.beta()[-1, 0]):.3f}")
    print()
    print(bed_spread_table(spreads))
    if data.is_file():
        print()
        for layer, (r2, rmse, rows) in zeta_floor(data).items():
            print(f"log10 {layer}: the other beds' mean at the same beta as the prediction: R^2 {r2:.3f}, "
                  f"RMSE {rmse:.3f} ({rows} pulses)")
    return 0


def zeta_floor(path) -> dict:
    """``{layer: (R^2, RMSE, rows)}`` of the module doc's prediction of ``log10 zeta*``."""
    import re

    import numpy as np

    from bedsorting.surrogate.datasets import TabularDataset

    ds = TabularDataset.load(path)
    col = ds.column
    groups = ds.groups.astype(str)
    out = {}
    for layer, bound, beta in (("zeta_surface", "zeta_surface_bound", "beta_surface"),
                               ("zeta_subsurface", None, "beta_subsurface")):
        z, x = col(layer), col(beta)
        free = (col(bound) == 0) if bound else np.ones(len(z), bool)
        runs = {}
        for name in sorted(set(groups)):
            m = (groups == name) & np.isfinite(z) & free & (z > 0)
            seed = re.search(r"seed=(\d+)", name)
            key = (round(float(col("size_ratio")[groups == name][0]), 6), seed.group(1) if seed else name)
            runs.setdefault(key[0], {})[key[1]] = (x[m], np.log10(z[m]))
        y_all, p_all = [], []
        for beds in runs.values():
            for bed, (x1, y1) in beds.items():
                preds = []
                for other, (x2, y2) in beds.items():
                    if other == bed or len(x2) < 2:
                        continue
                    o = np.argsort(x2)
                    p = np.interp(x1, x2[o], y2[o])
                    p[(x1 < x2.min()) | (x1 > x2.max())] = np.nan
                    preds.append(p)
                if not preds:
                    continue
                preds = np.array(preds)
                seen = np.isfinite(preds).any(axis=0)
                p = np.full(len(x1), np.nan)
                p[seen] = np.nanmean(preds[:, seen], axis=0)
                y_all += list(y1[seen]); p_all += list(p[seen])
        y, p = np.array(y_all), np.array(p_all)
        r2 = 1.0 - np.sum((y - p) ** 2) / np.sum((y - y.mean()) ** 2) if len(y) > 1 else float("nan")
        out[layer] = (float(r2), float(np.sqrt(np.mean((y - p) ** 2))) if len(y) else float("nan"), len(y))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
