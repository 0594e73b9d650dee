"""``bedsorting pipeline``: DEM sweeps -> data sets -> training -> ONNX -> report.

::

    bedsorting pipeline [--preset NAME|FILE.toml] [--out DIR] [--scheduler ADDRESS] [--workers N]
                        [--until STAGE] [--install [DIR]] [--from-dataset [CSV] [--add-runs RUN_DIR|CSV ...]]
    bedsorting pipeline --presets | --keys | --show [--preset NAME|FILE.toml]

Stages (each skipped when its settings and the content of its inputs are unchanged and its
recorded outputs are intact, so a re-run resumes, also in a moved or copied folder):
``dem`` (the preset's sweeps on Dask; a LocalCluster unless ``--scheduler``), ``datasets``
(closure data set and the paper's 12 section data sets), ``train`` (closure network,
CuiClosure least-squares fit, 12 section FNNs), ``export`` (ONNX + model card), ``report``
(metrics table beside the paper's, figures).

``--from-dataset [CSV]`` starts from a closure data set instead of the DEM sweeps (without a
value: the shipped closure's, ``default_closure_dataset.csv``): the preset's training, export
and report on those rows, in about a minute; ``--add-runs RUN_DIR|CSV ...`` appends the settled
pulses of more pulse runs (run folders, or data sets of runs whose folders are gone) to those
rows first, as training runs.

``--install`` copies the exported model, its card, the closure data set and the fitted
CuiClosure parameters into the package's closure data folder (then
``bedsorting.closure.load_closure()`` returns the new model); ``--install DIR`` into DIR.

Presets are TOML files (``--presets`` lists the shipped ones, ``--keys`` prints every key with
its type, default, range and meaning, ``--show`` the resolved preset); see
``bedsorting.surrogate.preset``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile

_PACKAGE = "the package's closure data folder"


def register(subparsers) -> None:
    from bedsorting.surrogate.pipeline import STAGES
    from bedsorting.surrogate.preset import list_presets

    names = ", ".join(list_presets())
    parser = subparsers.add_parser("pipeline", help="DEM sweep -> data sets -> FNN training -> ONNX closure -> report",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="quick", metavar="NAME|FILE",
                        help=f"pipeline preset: {names}, or a preset TOML file (default: quick)")
    parser.add_argument("--out", help="output folder (default: pipeline-<preset>); an existing one is resumed")
    parser.add_argument("--scheduler", help="address of a running Dask scheduler for the DEM sweeps")
    parser.add_argument("--workers", type=int, help="LocalCluster worker processes (default: one per core)")
    parser.add_argument("--until", choices=STAGES, default=STAGES[-1],
                        help=f"last stage to run (default: {STAGES[-1]})")
    parser.add_argument("--install", nargs="?", const=_PACKAGE, metavar="DIR",
                        help="after the report, install the result as the default closure: into DIR, or "
                             "without DIR into the package's closure data folder (load_closure() then returns it)")
    parser.add_argument("--from-dataset", nargs="?", const="shipped", default=None, metavar="CSV",
                        help="start from a closure data set (a pipeline's datasets/closure.csv; without a value: the "
                             "shipped closure's) instead of the preset's DEM sweeps: train, export and report in a "
                             "minute")
    parser.add_argument("--add-runs", nargs="+", default=None, metavar="RUN_DIR|CSV",
                        help="with --from-dataset: append the settled pulses of these pulse-run folders (ours, or "
                             "LAMMPS runs read as ours) or closure data sets of pulse runs (e.g. docs/data/*.csv) "
                             "to the data set as training runs before training")
    parser.add_argument("--presets", action="store_true", help="list the shipped presets and exit")
    parser.add_argument("--keys", action="store_true", help="print every preset key (type, default, range) and exit")
    parser.add_argument("--show", action="store_true", help="print the resolved --preset (TOML) and exit")
    parser.set_defaults(func=_run)


def _install_target(args):
    if args.install is None:
        return None
    if args.install == _PACKAGE:
        from bedsorting.surrogate.pipeline import package_data_folder

        target = package_data_folder()
        print(f"--install without a folder: the result will be installed into {_PACKAGE}, {target} "
              f"(load_closure() returns it from then on)")
        return target
    return args.install


def _dataset(value):
    if value != "shipped":
        return value
    from bedsorting.closure import default_dataset_path

    return default_dataset_path()


def _added_runs(dataset, folders, tmp: str):
    """The closure data set ``dataset`` with the pulses of ``folders`` (run folders or data sets) appended
    (:func:`~bedsorting.surrogate.pulse_data.extend_pulse_dataset`), saved in ``tmp``."""
    from bedsorting.surrogate.datasets import TabularDataset
    from bedsorting.surrogate.pulse_data import extend_pulse_dataset

    base = TabularDataset.load(dataset)
    grown = extend_pulse_dataset(base, folders)
    print(f"--add-runs: {grown.n_rows - base.n_rows} pulses of {len(grown.metadata['runs']) - len(base.metadata['runs'])} runs appended to {dataset} "
          f"({grown.n_rows} rows)")
    return grown.save(tmp)


def _run(args) -> int:
    from bedsorting.surrogate import preset as presets

    if args.presets:
        for name, description in presets.list_presets().items():
            print(f"{name:16s} {description}")
        return 0
    if args.keys:
        print(presets.schema_table(), end="")
        return 0
    if args.show:
        print(presets.load_preset(args.preset).to_toml(), end="")
        return 0
    from bedsorting.surrogate.pipeline import run_pipeline

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.add_runs and args.from_dataset is None:
        raise SystemExit("bedsorting pipeline: --add-runs extends a closure data set: give --from-dataset [CSV] too")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            dataset = _dataset(args.from_dataset)
            if args.add_runs:
                dataset = _added_runs(dataset, args.add_runs, tmp)
            run_pipeline(args.preset, out=args.out, scheduler=args.scheduler, workers=args.workers,
                         install=_install_target(args), until=args.until, dataset=dataset)
    except KeyboardInterrupt:
        print("bedsorting pipeline: interrupted; run the same command again to go on (completed stages and "
              "DEM runs are kept, stopped runs resume from their checkpoints)", file=sys.stderr)
        return 130
    return 0
