"""Parameter sweeps: a grid of run configurations executed on Dask (one run folder each).

A sweep file (TOML)::

    [sweep]
    base = "case1-scaled"          # preset name, or a run config path (relative to this file)
    name = "case1"                 # optional; default: the file's stem
    share_beds = true              # build each distinct gravel bed once, reuse it (default)

    [set]                          # optional: overrides for every run (dotted keys)
    "stop.duration" = 0.6

    [grid]                         # dotted keys -> lists; the runs are their product
    "fines.size_ratio" = [0.45, 0.25, 0.10]
    "bed.seed" = [1, 2]            # other packings, hence other porosities

Every combination is validated before anything runs.  The sweep folder OUT defaults to
``sweeps/<name>`` in the current folder.  Run folders live in
``OUT/runs/<key=value_...>-<hash8>`` (last part of each grid key, then the first 8 hex digits
of the run's config hash).  With ``share_beds`` the runs that need the same bed (same
:data:`~bedsorting.experiments.bed.BED_KEYS`) get it from ``OUT/beds/bed_<hash12>.npz``,
built once by its own task and copied into each run folder as its ``bed.npz``
(``run(..., shared_bed=)``, which checks the bed's ``bed_hash``).

Nothing in a run's name or hash depends on where OUT lies: the configs name no path (a
``bed.file`` of the base config is hashed by its content), so a sweep folder moved or copied
elsewhere finds all its runs again and reruns none.  Run folders made before this rule
(``bed.file`` naming the shared bed by its absolute path, another hash in the name) are
found by their run name and adopted: renamed, their config and hash rewritten, not rerun.

Execution: ``dask.distributed``.  By default a ``LocalCluster`` of ``workers`` processes (one
per core) with ``threads_per_worker=1``, and every run uses ``run.threads = 1``; or
``scheduler=ADDRESS`` connects to a running scheduler, for instance one started by
dask-jobqueue on SLURM::

    from dask_jobqueue import SLURMCluster
    cluster = SLURMCluster(cores=1, processes=1, memory="4GB", walltime="24:00:00")
    cluster.scale(jobs=40)
    print(cluster.scheduler_address)   # pass to: bedsorting dem sweep FILE --scheduler ADDRESS

(the workers need this package installed and the sweep's OUT folder on a shared file system).
Runs whose folder is already ``completed`` with the same config hash are skipped; a run that
fails is reported in the summary (status ``failed`` and its error) without stopping the
others; a run that was interrupted resumes from its checkpoint.  The summary table is
written to ``OUT/summary.csv`` and printed.
"""
from __future__ import annotations

import csv
import io
import itertools
import os
import re
import time as _time
import tomllib
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from bedsorting.io.files import atomic_write_text
from bedsorting.experiments.config import KEYS, RunConfig, load_config

__all__ = ["Sweep", "SweepRun", "summary_row", "SUMMARY_COLUMNS"]

SWEEP_KEYS = {"base": str, "name": str, "share_beds": bool}

SUMMARY_COLUMNS = [
    "name", "status", "stop_reason", "size_ratio", "fine_diameter", "gravel_diameter", "bed_porosity",
    "fines_fed_count", "fines_fed_volume", "fines_lost_volume", "frac_above", "frac_surface",
    "frac_subsurface", "frac_below", "pore_filling_surface", "pore_filling_subsurface",
    "sim_time", "feed_wall_s", "particle_steps_per_s", "folder", "error",
]


@dataclass
class SweepRun:
    """One point of the grid: its parameters, resolved config and folder name."""

    params: dict[str, Any]
    config: RunConfig
    name: str = ""
    folder: Path | None = None
    bed: Path | None = None  # the shared bed it is given (share_beds), built by the sweep


def _fmt(value: Any) -> str:
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return re.sub(r"[^A-Za-z0-9.+-]", "-", text)


def summary_row(folder: Path, params: Mapping[str, Any] | None = None) -> dict:
    """Summary of one run folder (see :data:`SUMMARY_COLUMNS`); fractions are of the fed volume."""
    from bedsorting.experiments.runner import RunFolder

    rf = RunFolder(folder)
    manifest: dict = {}
    snap, damage = None, ""
    try:
        manifest = rf.read_manifest() or {}
        if manifest.get("snapshots"):
            snap = rf.final_snapshot()
    except (ValueError, OSError) as exc:  # a damaged or tampered folder: the row says so
        damage = f"{type(exc).__name__}: {exc}"
    row: dict[str, Any] = {c: "" for c in SUMMARY_COLUMNS}
    row.update(name=folder.name, folder=str(folder), status=manifest.get("status", "new"),
               stop_reason=manifest.get("stop_reason") or "", error=manifest.get("error") or damage)
    for key, value in (params or {}).items():
        row[key] = value
    if snap is not None:
        meta = snap.metadata
        fed = meta.get("fines_fed_volume", 0.0)
        layers = meta.get("layers", {})
        row.update(size_ratio=meta.get("size_ratio"), fine_diameter=meta.get("fine_diameter"),
                   gravel_diameter=meta.get("gravel_diameter"), bed_porosity=meta.get("bed_porosity"),
                   fines_fed_count=meta.get("fines_fed_count"), fines_fed_volume=fed,
                   fines_lost_volume=meta.get("fines_lost_volume"), sim_time=snap.time,
                   pore_filling_surface=layers.get("pore_filling_surface"),
                   pore_filling_subsurface=layers.get("pore_filling_subsurface"))
        for part in ("above", "surface", "subsurface", "below"):
            row[f"frac_{part}"] = layers.get(f"fines_{part}", 0.0) / fed if fed > 0 else 0.0
    timings = manifest.get("timings", {})
    row["feed_wall_s"] = timings.get("feed_wall_s", "")
    row["particle_steps_per_s"] = timings.get("particle_steps_per_s", "")
    return row


# ----------------------------------------------------------------- tasks (run on workers)
def _bed_task(cfg: RunConfig, path: str) -> str | None:
    """Build the bed of ``cfg`` into ``path`` unless it exists; return an error text or None."""
    from bedsorting.experiments.bed import build_bed

    try:
        if not Path(path).is_file():
            build_bed(cfg, log=lambda msg: None).snapshot.save(path)
        return None
    except Exception as exc:  # reported per run, never stops the sweep
        return f"bed {Path(path).name}: {type(exc).__name__}: {exc}"


def _kill_workers(cluster) -> None:
    """SIGKILL the worker processes of a ``LocalCluster`` (those its nannies started)."""
    import signal

    for nanny in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(getattr(getattr(nanny, "process", None), "process", None), "pid", None)
        if pid:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def _run_task(cfg: RunConfig, folder: str, params: dict, bed_error: str | None = None,
              shared_bed: str | None = None) -> dict:
    from bedsorting.experiments.runner import run

    t0 = _time.perf_counter()
    if bed_error:
        row = summary_row(Path(folder), params)
        row.update(status="failed", error=bed_error)
        return row
    try:
        run(cfg, folder, progress=False, echo=None, shared_bed=shared_bed)
    except Exception as exc:
        row = summary_row(Path(folder), params)
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        row["traceback"] = traceback.format_exc(limit=5)
        return row
    row = summary_row(Path(folder), params)
    row["task_wall_s"] = _time.perf_counter() - t0
    return row


class Sweep:
    """A grid of runs (module doc).

    Parameters
    ----------
    base : preset name, config path, mapping or RunConfig
    grid : mapping of dotted key -> list of values
    overrides : mapping of dotted key -> value, applied to every run before the grid
    out : folder of the sweep (default ``sweeps/<name>``)
    name : str
    share_beds : bool
        Build each distinct bed once (``OUT/beds``) and reuse it.

    Examples
    --------
    >>> sw = Sweep("case1-scaled", {"fines.size_ratio": [0.45, 0.1]}, out="/tmp/sw")
    >>> [r.name.split("-")[0] for r in sw.expand()]
    ['size_ratio=0.45', 'size_ratio=0.1']
    """

    def __init__(self, base, grid: Mapping[str, list], overrides: Mapping[str, Any] | None = None,
                 out: str | os.PathLike | None = None, name: str | None = None, share_beds: bool = True):
        self.base = load_config(base)
        self.grid = {}
        for key, values in dict(grid).items():
            if key not in KEYS:
                raise ValueError(f"sweep [grid] key '{key}' is not a config key; valid: the dotted keys of "
                                 f"`bedsorting dem presets --keys`")
            if not isinstance(values, (list, tuple)) or len(values) == 0:
                raise ValueError(f"sweep [grid] key '{key}': expected a non-empty list, got {values!r}")
            self.grid[key] = list(values)
        if not self.grid:
            raise ValueError("sweep [grid]: empty; valid: at least one dotted key with a list of values")
        self.overrides = dict(overrides or {})
        self.name = name or self.base["run.name"]
        # absolute, so that OUT given relative or absolute plans the same folders
        self.out = (Path(out) if out is not None else Path("sweeps") / self.name).resolve()
        self.share_beds = bool(share_beds)

    @classmethod
    def from_toml(cls, path: str | os.PathLike, out: str | os.PathLike | None = None) -> "Sweep":
        """Read a sweep file (module doc); ``base`` is resolved relative to the file.

        ``out`` defaults to ``sweeps/<name>`` in the current folder."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
        unknown = set(data) - {"sweep", "set", "grid"}
        if unknown:
            raise ValueError(f"{path}: unknown table(s) {sorted(unknown)}; valid: [sweep], [set], [grid]")
        head = data.get("sweep", {})
        for key, value in head.items():
            if key not in SWEEP_KEYS:
                raise ValueError(f"{path}: unknown key 'sweep.{key}'; valid: "
                                 f"{', '.join('sweep.' + k for k in SWEEP_KEYS)}")
            if not isinstance(value, SWEEP_KEYS[key]):
                raise ValueError(f"{path}: 'sweep.{key}' = {value!r}; valid: a {SWEEP_KEYS[key].__name__}")
        if "base" not in head:
            raise ValueError(f"{path}: 'sweep.base' is missing; valid: a preset name or a config path")
        base = head["base"]
        candidate = (path.parent / base)
        if base.endswith(".toml") or candidate.is_file():
            base = str(candidate)
        overrides = _flat(data.get("set", {}))
        grid = _flat(data.get("grid", {}))
        return cls(base, grid, overrides, out=out, name=head.get("name", path.stem),
                   share_beds=head.get("share_beds", True))

    def expand(self) -> list[SweepRun]:
        """Every grid point as a validated :class:`SweepRun` (bed files not yet assigned)."""
        keys = list(self.grid)
        runs = []
        for values in itertools.product(*(self.grid[k] for k in keys)):
            params = dict(zip(keys, values))
            label = "_".join(f"{k.split('.')[-1]}={_fmt(v)}" for k, v in params.items())
            try:
                cfg = self.base.replace({**self.overrides, **params, "run.name": label})
            except ValueError as exc:
                raise ValueError(f"sweep point {label}: {exc}") from None
            runs.append(SweepRun(params=params, config=cfg, name=label))
        return runs

    def plan(self) -> tuple[list[SweepRun], dict[str, RunConfig]]:
        """Runs with their folders and (``share_beds``) shared beds; beds to build by path.

        Folder names and config hashes do not depend on where the sweep folder lies, and
        are known before any bed is built."""
        from bedsorting.experiments.bed import bed_hash

        runs = self.expand()
        beds: dict[str, RunConfig] = {}
        for r in runs:
            if self.share_beds and r.config.bed_file is None:
                r.bed = self.out / "beds" / f"bed_{bed_hash(r.config)[:12]}.npz"
                beds.setdefault(str(r.bed), r.config)
            r.folder = self.out / "runs" / f"{r.name}-{r.config.hash[:8]}"
        return runs, beds

    def adopt_earlier_folder(self, r: SweepRun) -> Path | None:
        """Find the folder of run ``r`` made under the earlier naming rule and adopt it.

        Earlier sweeps put the shared bed's absolute path into each run's config, so the
        hash in the folder name changed whenever the sweep folder moved.  A folder
        ``OUT/runs/<r.name>-<8 hex>`` whose config has the same hashed keys as ``r`` except
        ``bed.file``, and whose bed was built from ``r``'s bed keys (same ``bed_hash``), is
        the same run: it is renamed to ``r.folder``, its config and hash rewritten (under
        its lock).  Returns the old path, or None."""
        from bedsorting.experiments.bed import bed_hash
        from bedsorting.experiments.runner import RunFolder, update_config_hash

        runs_dir = self.out / "runs"
        if r.folder.exists() or not runs_dir.is_dir():
            return None
        pattern = re.compile(re.escape(r.name) + r"-[0-9a-f]{8}")
        want = {k: v for k, v in r.config.hashed_values().items() if k != "bed.file"}
        for old in sorted(p for p in runs_dir.iterdir() if pattern.fullmatch(p.name)):
            rf = RunFolder(old)
            try:
                old_cfg = load_config(rf.config_path)
                manifest = rf.read_manifest()
            except (ValueError, OSError):
                continue
            same_keys = {k: v for k, v in old_cfg.hashed_values().items() if k != "bed.file"} == want
            bed = (manifest or {}).get("bed") or {}
            if not (same_keys and old_cfg["bed.file"] and bed.get("bed_hash") == bed_hash(r.config)):
                continue
            if rf.config_hash() not in (old_cfg.legacy_hash, None):
                continue  # not made by the earlier rule
            with rf.lock():
                update_config_hash(rf, r.config, manifest, f"adopted as {r.folder.name}: the run of the sweep "
                                   f"point {r.name}, made when configs named the shared bed by its path")
            old.rename(r.folder)
            return old
        return None

    def run(self, scheduler: str | None = None, workers: int | None = None, echo=print) -> list[dict]:
        """Execute the sweep on Dask; return the summary rows (also ``OUT/summary.csv``).

        Parameters
        ----------
        scheduler : str, optional
            Address of a running Dask scheduler; default: a new LocalCluster.
        workers : int, optional
            LocalCluster worker processes (default: the number of cores).
        echo : callable(str) or None
        """
        import logging

        from dask.distributed import Client, LocalCluster, as_completed

        from bedsorting.experiments.runner import RunFolder, mark_interrupted

        say = echo or (lambda msg: None)
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ValueError(f"--workers {workers!r}: valid: an integer >= 1 (default: one per core)")
        runs, beds = self.plan()
        self.out.mkdir(parents=True, exist_ok=True)
        rows: dict[str, dict] = {}
        todo = []
        for r in runs:
            old = self.adopt_earlier_folder(r)
            if old is not None:
                say(f"  {r.name}: adopted the earlier run folder {old.name} as {r.folder.name}")
            rf = RunFolder(r.folder)
            manifest = rf.read_manifest()
            if manifest is not None and manifest["status"] == "completed" and rf.config_hash() == r.config.hash:
                row = summary_row(r.folder, r.params)
                row["status"] = "skipped (completed)"
                rows[r.name] = row
            else:
                todo.append(r)
        say(f"sweep {self.name}: {len(runs)} runs, {len(runs) - len(todo)} already completed, "
            f"{len(todo)} to run, {sum(1 for p in beds if not Path(p).is_file())} bed(s) to build")
        t0 = _time.perf_counter()
        if todo:
            cluster = None
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                cluster = LocalCluster(n_workers=min(n, len(todo)), threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.ERROR)
                client = Client(cluster)
            else:
                client = Client(scheduler)
            try:
                needed = {str(r.bed) for r in todo if r.bed is not None}
                bed_futures = {p: client.submit(_bed_task, beds[p], p, pure=False, key=f"bed-{Path(p).stem}")
                               for p in needed}
                futures = {}
                for r in todo:
                    cfg = r.config if r.config["run.threads"] else r.config.replace({"run.threads": 1})
                    dep = bed_futures.get(str(r.bed))
                    shared = None if r.bed is None else str(r.bed)
                    futures[client.submit(_run_task, cfg, str(r.folder), r.params, dep, shared, pure=False,
                                          key=f"run-{r.folder.name}")] = r
                for fut in as_completed(list(futures)):
                    r = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as exc:  # worker died etc.: report, continue
                        row = summary_row(r.folder, r.params)
                        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
                    rows[r.name] = row
                    say(f"  {r.name}: {row['status']}" + (f" ({row['error']})" if row.get("error") else ""))
            except KeyboardInterrupt:
                # a worker busy in a compiled step loop does not answer the cluster's close for a
                # long while: stop this cluster's worker processes now (a run loses at most what it
                # did since its last checkpoint) and say where each run stands
                if cluster is not None:
                    _kill_workers(cluster)
                stopped = [r for r in todo if r.name not in rows]
                for r in stopped:
                    mark_interrupted(r.folder, "the sweep was interrupted")
                say(f"sweep {self.name}: interrupted; {len(todo) - len(stopped)} run(s) ended, {len(stopped)} stopped "
                    f"(each resumes from its last checkpoint): run the same command again to go on")
                raise
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
        ordered = [rows[r.name] for r in runs]
        self.write_summary(ordered)
        say(self.format_table(ordered))
        say(f"sweep {self.name}: done in {_time.perf_counter() - t0:.1f} s; summary in {self.out / 'summary.csv'}")
        return ordered

    def write_summary(self, rows: list[dict]) -> Path:
        columns = list(self.grid) + [c for c in SUMMARY_COLUMNS if c not in self.grid]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow(row)
        path = self.out / "summary.csv"
        atomic_write_text(path, buf.getvalue())
        return path

    def format_table(self, rows: list[dict]) -> str:
        cols = list(self.grid) + ["status", "fines_fed_count", "frac_surface", "frac_subsurface", "frac_below",
                                  "feed_wall_s"]

        def cell(v):
            return f"{v:.4g}" if isinstance(v, float) else str(v)

        table = [cols] + [[cell(row.get(c, "")) for c in cols] for row in rows]
        widths = [max(len(line[i]) for line in table) for i in range(len(cols))]
        return "\n".join("  ".join(v.ljust(w) for v, w in zip(line, widths)) for line in table)


def _flat(table: Mapping, prefix: str = "") -> dict:
    out = {}
    for key, value in table.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
