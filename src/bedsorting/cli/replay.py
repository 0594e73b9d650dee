"""``bedsorting replay``: a closure against pulse-and-settle DEM runs, inside the component."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    """Add the ``replay`` sub-command."""
    p = subparsers.add_parser(
        "replay", help="feed pulse-and-settle DEM runs into the component and compare model and DEM",
        description="Feed the settled pulses of each RUN_DIR (a run of fines.protocol = 'pulses', e.g. the "
                    "closure-saturation preset; ours or LAMMPS runs in the same layout) one step each into a "
                    "one-node FineSedimentInfiltrator with the run's geometry and materials, and print and plot "
                    "the split of every pulse (surface, subsurface, top) and the layers' fine fractions, model "
                    "against DEM (docs/closure-data.md).  Runs of the same grains on different beds are also compared "
                    "with each other: the floor of the figures a closure of the grains can reach.  With --dataset, the "
                    "runs of a closure data set instead (every row is one settled pulse): the shipped closure's "
                    "training and held-out DEM runs need no run folders.")
    p.add_argument("runs", metavar="RUN_DIR", nargs="*", help="pulse-and-settle run folder(s)")
    p.add_argument("--dataset", nargs="?", const="shipped", default=None, metavar="CSV",
                   help="replay the runs of a closure data set (a pipeline's datasets/closure.csv, its JSON sidecar "
                        "beside it; without a value: the shipped closure's data set)")
    p.add_argument("--which", default="test",
                   help="with --dataset: 'test' (the held-out runs, default), 'train', 'all' or one run's name")
    p.add_argument("--closure", default=None,
                   help="closure: 'cui', a .onnx or .json file (default: the shipped closure)")
    p.add_argument("--fine-porosity", type=float, default=None,
                   help="p_f of the fines (default: the packing model for the run's fines)")
    p.add_argument("--rough-top", choices=("surface", "top"), default="surface",
                   help="where fines among the gravel crests count (default: surface layer)")
    p.add_argument("--clip", action="store_true", help="clip closure inputs outside its valid ranges")
    p.add_argument("--out", default=None, help="folder for replay.json and replay.png (default: the first run's "
                                               "folder/replay)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bedsorting.analysis.replay import bed_spread, bed_spread_table, replay, replay_figure, replay_table
    from bedsorting.closure import load_closure
    from bedsorting.io.files import atomic_path, atomic_write_json

    if bool(args.runs) == (args.dataset is not None):
        raise SystemExit("bedsorting replay: give RUN_DIR(s) or --dataset, not both and not neither")
    if args.dataset is not None and args.rough_top != "surface":
        raise SystemExit("bedsorting replay: --rough-top needs run folders (a data set holds its rows' layers)")
    closure = load_closure(args.closure)
    if args.dataset is not None:
        from bedsorting.analysis.replay import dataset_pulse_runs

        try:
            runs = dataset_pulse_runs(None if args.dataset == "shipped" else args.dataset, which=args.which)
        except (OSError, ValueError) as exc:
            raise SystemExit(f"bedsorting replay: {exc}") from None
        if not runs:
            raise SystemExit(f"bedsorting replay: the data set holds no {args.which!r} runs")
    else:
        runs = args.runs
    results = []
    for run in runs:
        res = replay(run, closure=closure, fine_porosity=args.fine_porosity,
                     out_of_range="clip" if args.clip else "raise", rough_top=args.rough_top)
        print(replay_table(res))
        print()
        results.append(res)
    out = Path(args.out) if args.out else (Path(args.runs[0]) / "replay" if args.runs else Path("replay"))
    out.mkdir(parents=True, exist_ok=True)
    summaries = [r.summary() for r in results]
    spreads = bed_spread([r.run for r in results])
    if spreads:
        print(bed_spread_table(spreads))
        print()
    atomic_write_json(out / "replay.json", {"closure": str(args.closure or "default"), "runs": summaries,
                                            "bed_spread": [s.summary() for s in spreads]})
    with atomic_path(out / "replay.png") as tmp:
        replay_figure(results).savefig(tmp, dpi=120, format="png")
    worst = max(s["final_split_error"] for s in summaries)
    print(f"{len(results)} run(s); largest final split error {worst:.3f}, largest beta error "
          f"{max(s['beta_error'] for s in summaries):.3f}, worst pulse "
          f"{max(s['worst_pulse_error'] for s in summaries):.3f}; wrote {out / 'replay.json'} and "
          f"{out / 'replay.png'}")
    return 0
