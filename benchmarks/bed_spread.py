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

    python benchmarks/bed_spread.py PIPELINE_OR_SWEEP_DIR
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bedsorting.analysis.replay import bed_spread, bed_spread_table, load_pulse_run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path, help="a pipeline folder (its dem/*/runs) or a sweep folder (its runs)")
    args = ap.parse_args(argv)
    runs = [load_pulse_run(p.parent) for p in sorted(args.folder.glob("**/runs/*/pulses.json"))]
    spreads = bed_spread(runs)
    print("per run: final split surface/subsurface/top; surface beta at the end")
    for s in spreads:
        print(f"d/D {s.material['size_ratio']:g} (sigma_g {s.material['gravel_gsd_sigma']:g}, "
              f"sigma_f {s.material['fine_gsd_sigma']:g}):")
        for run in (r for r in runs if r.path in s.runs):
            split = run.parts.sum(axis=0) / run.fed.sum()
            print(f"  {run.path.name:<40} " + "/".join(f"{v:.2f}" for v in split)
                  + f"   {float(run.beta()[-1, 0]):.3f}")
    print()
    print(bed_spread_table(spreads))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
