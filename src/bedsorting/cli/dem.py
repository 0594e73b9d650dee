"""``bedsorting dem``: DEM runs, sweeps, presets and file conversion.

::

    bedsorting dem run CONFIG.toml|PRESET|RUN_FOLDER [--out DIR] [--set key=value ...]
                   [--engine native|lammps] [--ranks N]
    bedsorting dem export-lammps CONFIG.toml|PRESET DECK_DIR [--set key=value ...] [--bed BED.npz]
    bedsorting dem import-lammps DECK_DIR RUN_DIR
    bedsorting dem bed CONFIG.toml|PRESET --out BED.npz [--set key=value ...]
    bedsorting dem sweep SWEEP.toml [--out DIR] [--scheduler ADDRESS] [--workers N]
    bedsorting dem convert SRC DST
    bedsorting dem presets [--keys] [--show NAME]

``run`` on an existing run folder (given directly, or as ``--out``) resumes it from its last
checkpoint; it is refused if the configuration differs from the folder's, or while another
process works in the folder (its ``run.lock``).

``--engine lammps`` runs the feeding phase on LAMMPS through its Python module
(:mod:`bedsorting.experiments.lammps_engine`; the same runner and run folder), on ``--ranks N``
MPI ranks with ``mpirun`` (:mod:`bedsorting.experiments.lammps_mpi`).  ``export-lammps`` writes
the run as a LAMMPS input deck for a cluster (:mod:`bedsorting.experiments.lammps_export`) and
``import-lammps`` turns that run's dumps into a run folder (:mod:`bedsorting.experiments.lammps_import`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bedsorting.cli import positive_int


def register(subparsers) -> None:
    parser = subparsers.add_parser("dem", help="DEM runs: presets, resumable run folders, sweeps on Dask",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="dem_command", metavar="DEM_COMMAND")

    p = sub.add_parser("run", help="run (or resume) one DEM experiment in a run folder")
    p.add_argument("config", help="config TOML file, preset name (see `bedsorting dem presets`) or run folder")
    p.add_argument("--out", help="run folder (default: runs/<run.name>); an existing one is resumed")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (TOML value syntax), e.g. --set fines.size_ratio=0.25")
    p.add_argument("--threads", type=int, help="numba threads (run.threads)")
    p.add_argument("--engine", choices=("native", "lammps"),
                   help="engine of the feeding phase (engine.backend; lammps: the [lammps] extra)")
    p.add_argument("--ranks", type=positive_int, default=1,
                   help="MPI ranks of a LAMMPS run (mpirun from the [lammps] extra; default 1, in this process)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)

    p = sub.add_parser("export-lammps", help="write a run configuration as a LAMMPS input deck (for a cluster)")
    p.add_argument("config", help="config TOML file or preset name")
    p.add_argument("out", help="deck folder (created; in.bedsorting, bed.data, ...)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--bed", help="settled bed snapshot (.npz) to use instead of building one")
    p.set_defaults(func=_export_lammps)

    p = sub.add_parser("import-lammps", help="turn the dumps of an exported deck's run into a run folder")
    p.add_argument("deck", help="deck folder after the LAMMPS run (its dumps under snapshots/ and pulses/)")
    p.add_argument("out", help="run folder to write (new)")
    p.set_defaults(func=_import_lammps)

    p = sub.add_parser("bed", help="pour and settle a gravel bed only; save it as a snapshot (.npz)")
    p.add_argument("config", help="config TOML file or preset name")
    p.add_argument("--out", required=True, help="bed snapshot file (.npz)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=_bed)

    p = sub.add_parser("sweep", help="run a parameter grid on Dask (LocalCluster or --scheduler)")
    p.add_argument("sweep", help="sweep TOML file ([sweep] base, [set], [grid])")
    p.add_argument("--out", help="sweep folder (default: sweeps/<sweep.name>)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (e.g. from dask-jobqueue)")
    p.add_argument("--workers", type=positive_int, help="LocalCluster worker processes (default: one per core)")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("convert", help="convert particle files (snapshot .npz, LAMMPS/LIGGGHTS dump, VTK)")
    p.add_argument("src")
    p.add_argument("dst")
    p.set_defaults(func=_convert)

    p = sub.add_parser("presets", help="list the presets with their descriptions")
    p.add_argument("--keys", action="store_true", help="print every config key: type, default, range, units")
    p.add_argument("--show", metavar="NAME", help="print one preset's resolved config (TOML)")
    p.set_defaults(func=_presets)

    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _overrides(args) -> list[str]:
    extra = list(args.overrides)
    if getattr(args, "threads", None) is not None:
        extra.append(f"run.threads={args.threads}")
    if getattr(args, "engine", None) is not None:
        extra.append(f"engine.backend={args.engine!r}")
    return extra


def _under_mpirun(args) -> int | None:
    """Run this very command again on ``--ranks`` MPI ranks (experiments.lammps_mpi); None when
    it is to run here (one rank, or this is rank 0 of that run already)."""
    from bedsorting.experiments import lammps_engine

    if args.ranks == 1 or lammps_engine.SESSION is not None:
        return None
    import subprocess

    from bedsorting.experiments.lammps_mpi import mpirun_command

    argv = ["dem", "run", args.config, *(["--out", args.out] if args.out else [])]
    argv += [a for o in _overrides(args) for a in ("--set", o)]
    if args.no_progress:
        argv.append("--no-progress")
    return subprocess.run(mpirun_command(args.ranks, argv), check=False).returncode


def _run(args) -> int:
    from bedsorting.experiments import load_config, run

    source, out = args.config, args.out
    if Path(source).is_dir():
        if not (Path(source) / "config.toml").is_file():
            raise ValueError(f"{source}: not a run folder (no config.toml)")
        out = out or source
        source = str(Path(source) / "config.toml")
    cfg = load_config(source, _overrides(args))
    if args.ranks > 1:
        if cfg["engine.backend"] != "lammps":
            raise ValueError(f"--ranks {args.ranks}: only a LAMMPS run (--engine lammps, engine.backend = 'lammps') "
                             f"runs on MPI ranks; our engine uses threads (--threads)")
        code = _under_mpirun(args)
        if code is not None:
            return code
    try:
        result = run(cfg, out, progress=False if args.no_progress else None)
    except KeyboardInterrupt as exc:
        # the runner has logged where the run stands and how to resume it; 128 + the signal
        return 128 + getattr(exc, "signum", 2)
    m = result.manifest
    c = m.get("counts", {})
    print(f"{result.folder.path}: {m['status']} ({m.get('stop_reason')}); {len(m['snapshots'])} snapshots; "
          f"fines fed {c.get('fines_fed_count')}, lost {c.get('fines_lost_count')}")
    return 0


def _export_lammps(args) -> int:
    from bedsorting.experiments import load_config
    from bedsorting.experiments.lammps_export import export_deck

    deck = export_deck(load_config(args.config, _overrides(args)), args.out, bed=args.bed)
    print(deck.summary())
    return 0


def _import_lammps(args) -> int:
    from bedsorting.experiments.lammps_import import import_deck_run

    folder = import_deck_run(args.deck, args.out)
    print(f"{args.deck} -> {folder.path}: {len(folder.snapshot_files())} snapshots")
    return 0


def _bed(args) -> int:
    from bedsorting.experiments import build_bed, load_config

    result = build_bed(load_config(args.config, _overrides(args)))
    result.snapshot.save(args.out)
    print(result.report())
    print(f"saved {args.out}")
    return 0


def _sweep(args) -> int:
    from bedsorting.experiments import Sweep

    sweep = Sweep.from_toml(args.sweep, out=args.out)
    try:
        rows = sweep.run(scheduler=args.scheduler, workers=args.workers, echo=print)
    except KeyboardInterrupt:
        return 130          # the sweep has said where its runs stand and how to go on
    failed = [r for r in rows if r["status"] == "failed"]
    return 1 if failed else 0


def _convert(args) -> int:
    from bedsorting.io import convert

    written = convert(args.src, args.dst)
    print(f"{args.src} -> {args.dst} ({len(written)} file(s))")
    return 0


def _presets(args) -> int:
    from bedsorting.experiments.config import list_presets, load_config, schema_table

    if args.keys:
        print(schema_table())
        return 0
    if args.show:
        cfg = load_config(args.show)
        sys.stdout.write(cfg.to_toml())
        return 0
    presets = list_presets()
    width = max(len(n) for n in presets)
    for name, desc in presets.items():
        print(f"{name:{width}s}  {desc}")
    print("\n`bedsorting dem presets --show NAME` prints one (notes: scaling, paper, cost); "
          "`--keys` lists every config key.")
    return 0
