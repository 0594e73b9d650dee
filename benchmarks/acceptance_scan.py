"""Which surface acceptance exponent ``kappa`` each DEM run of a closure data set would choose.

The closure's coefficient functions are kept and only ``kappa`` (the surface acceptance
``1 - x_a^kappa``, docs/closure-data.md) is varied: every run of the data set (the shipped one by
default; ``--which test|train|all|RUN``) is replayed in the component with each candidate, and the
worst pulse and the final split error are printed per run and candidate, with each run's best.
Whether an exponent per regime would pay: the best ``kappa`` follows the bed more than the ratio
on the shipped data, and the held-out runs gain a few hundredths at their best.

    python benchmarks/acceptance_scan.py [--dataset CSV] [--closure PATH] [--which all]
        [--kappa 2 3 3.5 4 5 6 8 11]
"""
from __future__ import annotations

import argparse
import copy


def main(argv=None) -> int:
    from bedsorting.analysis.replay import dataset_pulse_runs, replay
    from bedsorting.closure import load_closure

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default=None, help="closure data set CSV (default: the shipped one)")
    ap.add_argument("--closure", default=None, help="closure file (default: the shipped one)")
    ap.add_argument("--which", default="all", help="'all' (default), 'train', 'test' or one run's name")
    ap.add_argument("--kappa", type=float, nargs="+", default=[2, 3, 3.5, 4, 5, 6, 8, 11])
    args = ap.parse_args(argv)
    closure = load_closure(args.closure)
    print(f"closure {getattr(closure, 'name', type(closure).__name__)}, its kappa "
          f"{closure.surface_acceptance_exponent:g}; per run and kappa: worst pulse / final split error")
    print(f"{'run':<34}" + "".join(f"{k:>11g}" for k in args.kappa) + "   best")
    for run in dataset_pulse_runs(args.dataset, which=args.which):
        cells = []
        for k in args.kappa:
            trial = copy.copy(closure)
            trial.surface_acceptance_exponent = k
            s = replay(run, closure=trial, out_of_range="clip").summary()
            cells.append((s["worst_pulse_error"], s["final_split_error"]))
        best = min(range(len(cells)), key=lambda i: cells[i][0])
        print(f"{run.name[:34]:<34}" + "".join(f"  {w:.2f}/{f:.2f}" for w, f in cells)
              + f"   {args.kappa[best]:g} ({cells[best][0]:.2f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
