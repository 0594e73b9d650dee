"""Run folders: one resumable DEM run (bed + fine feeding) per folder (docs/design.md section 5).

Layout of a run folder::

    RUN/
      config.toml          resolved configuration (every key, defaults included)
      config.sha256        hash of the hashed keys (RunConfig.hash), one line
      manifest.json        status, snapshots (file, time, step), checkpoint, counts,
                           versions, timings, stop reason, error
      run.log              human-readable log (rewritten atomically, so never half written)
      run.lock             held while a process works in the folder (experiments.lock)
      bed.npz              the settled bed, when the run built it or a sweep gave it
                           (absent with bed.file)
      snapshots/snap_XXXXXX.npz   Snapshot.save, index from 0 (bed only) upwards
      checkpoints/ckpt_SSSSSSSSS.npz  engine checkpoint at step S (Simulation.save_checkpoint)
      checkpoints/ckpt_SSSSSSSSS.json feeder state (random stream included), stop-criterion
                                      history, counters

Every file is written through :mod:`bedsorting.io.files` (temporary name, fsync,
rename): a killed run leaves at worst an orphan ``.*.tmp`` file, which the next start
removes.  Starting a run on an existing folder resumes it from its last checkpoint (the
manifest only names a checkpoint once both of its files are complete); the folder's config
hash must equal the new config's, otherwise the run is refused with the differing keys.  A
resumed run continues the same trajectory: the result is bit-identical to an uninterrupted run,
on any thread count with our engine (its kernels sum in a fixed order), with the same ranks
with LAMMPS.  The manifest names the last two checkpoints; when
the newer one cannot be read the run resumes from the older one, with a warning in the log.

A run folder is trusted no further than its own layout: every path read from its manifest
must resolve inside the folder (:meth:`RunFolder.inside`, symlinks resolved), otherwise the
run stops with an error naming the manifest key before it reads, writes or deletes anything.
One process at a time works in a folder (``run.lock``); a second one gets
:class:`~bedsorting.experiments.lock.FolderLockedError`.

Stepping: the feeding run advances in chunks of ``round(fines.feed_interval / dt)`` steps;
fines are inserted, lost fines removed and stop criteria evaluated at chunk boundaries;
snapshots and checkpoints are taken at the chunk boundaries nearest their intervals, so all
decisions depend on integer step counts only (never on wall time).

Stopping: Ctrl-C (SIGINT) or SIGTERM during the feeding phase ends the run at the end of the
current chunk, after a checkpoint of that step, so the run resumes where it stopped
(:class:`RunStopped`, the run's status ``interrupted``); a second signal stops at once, from
the last checkpoint.  A run started with SIGINT ignored (a background job) keeps ignoring it;
in a worker thread (a sweep's) the signals are left to the process.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
import signal
import threading
import time as _time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bedsorting.io.files import atomic_write_bytes, atomic_write_json, atomic_write_text, sha256_file
from bedsorting.experiments.config import RunConfig, load_config
from bedsorting.experiments.lock import FolderLock, FolderLockedError
from bedsorting.experiments.layers import layer_contents
from bedsorting.io.snapshot import FINE, GRAVEL, Snapshot

__all__ = ["RunFolder", "RunResult", "run", "MANIFEST_FORMAT", "FolderLockedError", "update_config_hash",
           "mark_interrupted", "RunStopped"]

MANIFEST_FORMAT = 1
KEEP_CHECKPOINTS = 2
#: a settled bed holds contact overlaps (about 1 % of D for the paper's soft material under
#: the bed's weight); re-inserting it must accept them
BED_OVERLAP_TOLERANCE = 0.1
#: what reading a damaged checkpoint raises (truncated zip, bad JSON, missing arrays or keys)
_UNREADABLE = (OSError, EOFError, ValueError, KeyError, TypeError, zipfile.BadZipFile, zlib.error)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _versions() -> dict:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("bedsorting", "numpy", "numba", "scipy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


class RunFolder:
    """Paths and manifest of one run folder (layout in the module doc)."""

    #: the folder's own files and subfolders; none may lead outside it (:meth:`check_layout`)
    LAYOUT = ("config.toml", "config.sha256", "manifest.json", "run.log", "run.lock", "bed.npz",
              "pulses.json", "snapshots", "checkpoints")

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.config_path = self.path / "config.toml"
        self.hash_path = self.path / "config.sha256"
        self.manifest_path = self.path / "manifest.json"
        self.log_path = self.path / "run.log"
        self.bed_path = self.path / "bed.npz"
        self.snapshots = self.path / "snapshots"
        self.checkpoints = self.path / "checkpoints"

    def inside(self, relpath, key: str, under: str | None = None) -> Path:
        """``path / relpath``, checked to stay inside the run folder (or its ``under`` subfolder).

        Every path read from the manifest goes through here, so a tampered or hostile folder
        cannot make a resume read, overwrite or delete a file elsewhere.  Symlinks are
        resolved: a link that leads out of the folder is refused like ``..``.

        Parameters
        ----------
        relpath : str
            Path relative to the folder, as the manifest holds it.
        key : str
            Where ``relpath`` came from (e.g. ``"snapshots[3].file"``), for the error.
        under : str, optional
            Subfolder the path must lie in (``"snapshots"``, ``"checkpoints"``).

        Raises
        ------
        ValueError
            If ``relpath`` is not a relative path, or resolves outside the folder (or ``under``).
        """
        where = f"{self.manifest_path}: key '{key}'"
        if not isinstance(relpath, str) or not relpath or "\x00" in relpath:
            raise ValueError(f"{where} is {relpath!r}; valid: a path relative to the run folder")
        if Path(relpath).is_absolute():
            raise ValueError(f"{where} is the absolute path {relpath!r}; valid: a path relative to the run "
                             f"folder (the folder may have been tampered with; nothing was changed)")
        target = self._escape(relpath, under)
        if target is not None:
            inner = f"{under}/ of " if under else ""
            raise ValueError(f"{where} names {relpath!r}, which resolves to {target}, outside {inner}the run "
                             f"folder {self.path.resolve()}; refusing to use it (the folder may have been "
                             f"tampered with; nothing was changed)")
        return self.path / relpath

    def _escape(self, relpath: str, under: str | None = None) -> Path | None:
        """Where ``relpath`` resolves when that is outside the folder (or ``under``), else None."""
        base = self.path.resolve()
        root = (base / under).resolve() if under else base
        target = (base / relpath).resolve()
        if not root.is_relative_to(base):
            return root
        return target if not target.is_relative_to(root) or target == root else None

    def check_layout(self) -> None:
        """Refuse a folder whose own files or subfolders are symlinks leading out of it."""
        for name in self.LAYOUT:
            target = self._escape(name)
            if target is not None:
                raise ValueError(f"run folder {self.path.resolve()}: its {name!r} is a link to {target}, outside "
                                 f"the folder; refusing to use it (the folder may have been tampered with; "
                                 f"nothing was changed)")

    def check_manifest(self, manifest: dict) -> None:
        """Check every path the manifest names (:meth:`inside`); raise ValueError naming the key."""
        if not isinstance(manifest, dict):
            raise ValueError(f"{self.manifest_path}: not a JSON object; the run folder is damaged")
        snapshots = manifest.get("snapshots", [])
        if not isinstance(snapshots, list):
            raise ValueError(f"{self.manifest_path}: key 'snapshots' is not a list; the run folder is damaged")
        for i, entry in enumerate(snapshots):
            self.inside(_field(entry, "file", f"snapshots[{i}]", self), f"snapshots[{i}].file", "snapshots")
            _field(entry, "step", f"snapshots[{i}]", self)
        for key, entry in _checkpoint_entries(manifest, self):
            for part in ("engine", "state"):
                self.inside(_field(entry, part, key, self), f"{key}.{part}", "checkpoints")
            _field(entry, "step", key, self)

    def read_manifest(self) -> dict | None:
        if not self.manifest_path.is_file():
            return None
        try:
            return json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{self.manifest_path}: not valid JSON ({exc}); the run folder is damaged") from None

    def write_manifest(self, manifest: dict) -> None:
        manifest["updated"] = _now()
        atomic_write_json(self.manifest_path, manifest)

    def config_hash(self) -> str | None:
        return self.hash_path.read_text().strip() if self.hash_path.is_file() else None

    @property
    def status(self) -> str:
        manifest = self.read_manifest()
        return "new" if manifest is None else manifest["status"]

    def lock(self) -> FolderLock:
        """Take the folder's lock (``run.lock``; :mod:`bedsorting.experiments.lock`)."""
        return FolderLock(self.path).acquire()

    def remove_orphans(self) -> list[Path]:
        """Delete temporary files left by a killed writer (``.NAME.XXXX.tmp``); return them."""
        removed = []
        for folder in (self.path, self.snapshots, self.checkpoints):
            if folder.is_dir():
                for tmp in folder.glob(".*.tmp"):
                    tmp.unlink()
                    removed.append(tmp)
        return removed

    def snapshot_files(self) -> list[Path]:
        manifest = self.read_manifest() or {"snapshots": []}
        self.check_manifest(manifest)
        return [self.inside(s["file"], f"snapshots[{i}].file", "snapshots")
                for i, s in enumerate(manifest["snapshots"])]

    def final_snapshot(self) -> Snapshot:
        files = self.snapshot_files()
        if not files:
            raise FileNotFoundError(f"{self.path}: the run has written no snapshot yet")
        return Snapshot.load(files[-1])


def _field(entry, name: str, key: str, folder: RunFolder):
    """``entry[name]`` of a manifest entry, or ValueError naming the key."""
    if not isinstance(entry, dict) or name not in entry:
        raise ValueError(f"{folder.manifest_path}: key '{key}' has no '{name}'; the run folder is damaged")
    return entry[name]


def _checkpoint_entries(manifest: dict, folder: RunFolder) -> list[tuple[str, dict]]:
    """``(manifest key, entry)`` of every checkpoint the manifest names."""
    listed = manifest.get("checkpoints") or []
    if not isinstance(listed, list):
        raise ValueError(f"{folder.manifest_path}: key 'checkpoints' is not a list; the run folder is damaged")
    out = [(f"checkpoints[{i}]", e) for i, e in enumerate(listed)]
    if manifest.get("checkpoint") is not None:
        out.append(("checkpoint", manifest["checkpoint"]))
    return out


def update_config_hash(folder: RunFolder, cfg: RunConfig, manifest: dict | None, reason: str) -> None:
    """Rewrite the folder's config and config hash as ``cfg``'s (the same run, a new hash rule).

    For folders made before bed files were hashed by content, and for sweep runs found under
    their old names; the caller holds the folder's lock.  ``reason`` goes to ``run.log``.
    """
    old = folder.config_hash()
    atomic_write_text(folder.config_path, cfg.to_toml())
    atomic_write_text(folder.hash_path, cfg.hash + "\n")
    if manifest is not None:
        manifest["config_hash"] = cfg.hash
        folder.write_manifest(manifest)
    log = _Log(folder.log_path, None)
    log(f"config hash {str(old)[:12]} -> {cfg.hash[:12]}: {reason}")
    log.flush()


class _Log:
    """Log lines kept in memory and rewritten atomically; optionally echoed."""

    def __init__(self, path: Path, echo):
        self.path = path
        self.echo = echo
        self.lines = path.read_text(encoding="utf-8").splitlines() if path.is_file() else []

    def __call__(self, message: str) -> None:
        line = f"{_now()} {message}"
        self.lines.append(line)
        if self.echo:
            self.echo(message)

    def flush(self) -> None:
        atomic_write_text(self.path, "\n".join(self.lines) + "\n")


@dataclass
class RunResult:
    """Outcome of :func:`run`: the folder, its final manifest, whether it was already complete."""

    folder: RunFolder
    manifest: dict
    skipped: bool = False

    @property
    def status(self) -> str:
        return self.manifest["status"]

    @property
    def stop_reason(self) -> str | None:
        return self.manifest.get("stop_reason")

    def final_snapshot(self) -> Snapshot:
        return self.folder.final_snapshot()


def _config_difference(folder: RunFolder, cfg: RunConfig) -> str:
    try:
        old = load_config(folder.config_path)
    except (ValueError, FileNotFoundError) as exc:
        return f"(its config.toml cannot be read: {exc})"
    diff = [f"{k}: {v!r} -> {cfg[k]!r}" for k, v in old.to_dict().items()
            if cfg[k] != v and k != "bed.file"]
    if old["bed.file"] or cfg["bed.file"]:
        there, here = _bed_identity(old), _bed_identity(cfg)
        if there != here:
            diff.append(f"bed.file: {str(old.bed_file)!r} ({there}) -> {str(cfg.bed_file)!r} ({here})")
    return "; ".join(diff) if diff else "(the hash rule differs; the keys agree)"


def _bed_identity(cfg: RunConfig) -> str:
    """How ``bed.file`` enters the hash, for messages: its content's SHA-256, or why not."""
    if not cfg["bed.file"]:
        return "none: the run builds its bed"
    try:
        return "content sha256 " + cfg.bed_file_sha256()[:12]
    except FileNotFoundError:
        return "missing"


def _check_config_hash(folder: RunFolder, manifest: dict | None, cfg: RunConfig) -> bool:
    """Refuse a folder of another configuration (ValueError naming the differing keys).

    Returns True when the folder holds this configuration under the hash of the earlier rule
    (``RunConfig.legacy_hash``: ``bed.file`` by its path): the caller rewrites it."""
    old_hash = folder.config_hash() or (manifest or {}).get("config_hash")
    if old_hash is None or old_hash == cfg.hash:
        return False
    if cfg["bed.file"] and old_hash == cfg.legacy_hash:
        return True
    raise ValueError(f"run folder {folder.path} holds a run of another configuration (config hash "
                     f"{str(old_hash)[:12]} there, {cfg.hash[:12]} here): "
                     f"{_config_difference(folder, cfg)}; use another --out to start a new run")


def _refuse_foreign_folder(folder: RunFolder) -> None:
    """A folder that exists, holds files and is no run folder is not ours to write into."""
    if not folder.path.is_dir() or folder.manifest_path.is_file() or folder.hash_path.is_file():
        return
    if any(p.name != "run.lock" for p in folder.path.iterdir()):
        raise ValueError(f"--out {folder.path}: the folder exists and is not a run folder (no manifest.json); "
                         f"valid: a new or empty folder, or an existing run folder")


def _progress_enabled(cfg: RunConfig, progress: bool | None) -> bool:
    if os.environ.get("CI"):
        return False
    return cfg["run.progress"] if progress is None else bool(progress)


def run(config, out: str | os.PathLike | None = None, *, progress: bool | None = None,
        echo=print, shared_bed: str | os.PathLike | None = None) -> RunResult:
    """Run (or resume) one DEM experiment in a run folder.

    Parameters
    ----------
    config : RunConfig, preset name, TOML path or mapping
    out : path, optional
        Run folder (default ``runs/<run.name>``).  An existing folder with the same config
        hash is resumed from its last checkpoint, or returned as is when complete.
    progress : bool, optional
        tqdm progress bar (default ``run.progress``; never when the CI variable is set).
    echo : callable(str) or None
        Where log lines are echoed besides ``run.log``.
    shared_bed : path, optional
        A settled bed (``build_bed``) to copy into the folder as ``bed.npz`` instead of
        building one, when the config has no ``bed.file`` and the folder no bed yet; it must
        have been built from this config's bed keys (its ``bed_hash``).  Sweeps build each
        distinct bed once and pass it to all its runs.

    Returns
    -------
    RunResult

    Raises
    ------
    ValueError
        If ``out`` holds a run of another configuration (the differing keys are named), or its
        manifest names a path outside the folder (the key is named; nothing is changed).
    FolderLockedError
        If another process works in ``out`` (its pid and the lock file are named).
    FileNotFoundError
        If ``bed.file`` does not exist.
    """
    cfg = load_config(config)
    cfg.hash  # noqa: B018 -- a missing bed.file stops the run here, before the folder is touched
    folder = RunFolder(out if out is not None else Path("runs") / cfg["run.name"])
    _refuse_foreign_folder(folder)
    folder.path.mkdir(parents=True, exist_ok=True)
    folder.check_layout()
    with folder.lock() as lock:
        return _run_locked(cfg, folder, lock, progress, echo, shared_bed)


def _run_locked(cfg: RunConfig, folder: RunFolder, lock: FolderLock, progress, echo, shared_bed) -> RunResult:
    """:func:`run` once the folder is locked: check, start or resume, bed phase, feed phase."""
    manifest = folder.read_manifest()
    if manifest is not None:
        folder.check_manifest(manifest)
    if _check_config_hash(folder, manifest, cfg):
        update_config_hash(folder, cfg, manifest, "made before bed files were hashed by content; "
                           "same keys, same bed.file")
    if manifest is not None and manifest["status"] == "completed":
        if echo:
            echo(f"{folder.path}: already completed (config hash {cfg.hash[:12]}), nothing to do")
        return RunResult(folder, manifest, skipped=True)
    log = _Log(folder.log_path, echo)
    if lock.stale is not None:
        log(lock.stale_message())
    orphans = folder.remove_orphans()
    if manifest is None:
        manifest = _new_manifest(cfg, folder)
        log(f"new run {cfg['run.name']!r} in {folder.path} (config hash {cfg.hash[:12]})")
    else:
        manifest["resumes"] = manifest.get("resumes", 0) + 1
        manifest["status"] = "running"
        manifest["error"] = None
        ck = manifest.get("checkpoint")
        log(f"resuming {folder.path} " + (f"from checkpoint at t = {ck['time']:.6g} s (step {ck['step']})"
                                           if ck else "from the start (no checkpoint yet)")
            + (f"; removed {len(orphans)} orphan temporary file(s)" if orphans else ""))
        if manifest.get("threads") != cfg["run.threads"] and cfg["engine.backend"] != "native":
            # our engine gives the same bits on any thread count (dem.integrate); LAMMPS does not
            log(f"warning: run.threads = {cfg['run.threads']} differs from the first start "
                f"({manifest.get('threads')}): the continuation will not be bit-identical")
    folder.write_manifest(manifest)
    log.flush()
    try:
        bed = _ensure_bed(cfg, folder, manifest, log, progress, shared_bed)
        _feed(cfg, folder, manifest, bed, log, progress)
    except BaseException as exc:
        manifest["error"] = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, KeyboardInterrupt):
            manifest["status"] = "interrupted"
            log(_interrupted_line(manifest, "interrupted") + f" with: bedsorting dem run {folder.path}")
        else:
            manifest["status"] = "failed"
            log(f"failed: {manifest['error']}")
        folder.write_manifest(manifest)
        log.flush()
        raise
    return RunResult(folder, manifest)


def _interrupted_line(manifest: dict, what: str) -> str:
    """``what``, then where an interrupted run resumes from (its last checkpoint, or the start)."""
    ck = manifest.get("checkpoint")
    return f"{what}; " + (f"resumes from its checkpoint at t = {ck['time']:.6g} s" if ck else
                          "no checkpoint yet: resumes from the start")


def mark_interrupted(path, why: str, wait: float = 5.0) -> bool:
    """Mark a run folder whose process was stopped from outside (a sweep's killed worker) as
    ``interrupted``, with a log line naming its checkpoint, as the run itself does on Ctrl-C.
    Only a run that is ``running`` is marked, once no process holds its lock (waiting up to
    ``wait`` seconds for a killed holder to be gone); returns whether it was."""
    folder = RunFolder(path)
    deadline = _time.monotonic() + wait
    while True:
        try:
            with FolderLock(folder.path):
                manifest = folder.read_manifest()
                if manifest is None or manifest.get("status") != "running":
                    return False
                manifest["status"] = "interrupted"
                manifest["error"] = f"KeyboardInterrupt: {why}"
                folder.write_manifest(manifest)
                log = _Log(folder.log_path, None)
                log(_interrupted_line(manifest, f"interrupted ({why})"))
                log.flush()
                return True
        except FolderLockedError:       # its process still works in it (or is not gone yet)
            if _time.monotonic() > deadline:
                return False
            _time.sleep(0.05)
        except (ValueError, FileNotFoundError):     # no folder yet, or a damaged manifest
            return False


def _new_manifest(cfg: RunConfig, folder: RunFolder) -> dict:
    """Write config.toml and config.sha256 of a new run; return its first manifest."""
    atomic_write_text(folder.config_path, cfg.to_toml())
    atomic_write_text(folder.hash_path, cfg.hash + "\n")
    return {
        "format": MANIFEST_FORMAT, "name": cfg["run.name"], "status": "running", "phase": "bed",
        "config_hash": cfg.hash, "created": _now(), "snapshots": [], "checkpoint": None, "checkpoints": [],
        "bed": None, "counts": {}, "stop_reason": None, "error": None, "resumes": 0,
        "versions": _versions(), "threads": cfg["run.threads"],
        "timings": {"bed_wall_s": 0.0, "feed_wall_s": 0.0, "particle_steps": 0},
    }


# ----------------------------------------------------------------------------- bed phase
def _copy_shared_bed(cfg: RunConfig, folder: RunFolder, path: str | os.PathLike, log) -> Snapshot:
    """Copy a sweep's shared bed into the folder as ``bed.npz`` once it proves to be this
    config's bed (its ``bed_hash``, the hash of the bed keys); return it."""
    from bedsorting.experiments.bed import bed_hash

    path = Path(path)
    bed = Snapshot.load(path)
    if bed.metadata.get("bed_hash") != bed_hash(cfg):
        raise ValueError(f"shared bed {path}: built from other bed keys than this config's (bed_hash "
                         f"{str(bed.metadata.get('bed_hash'))[:12]} there, {bed_hash(cfg)[:12]} here)")
    atomic_write_bytes(folder.bed_path, path.read_bytes())
    log(f"bed: {bed.n_particles} grains, copied from the shared bed {path}")
    return bed


def _ensure_bed(cfg: RunConfig, folder: RunFolder, manifest: dict, log, progress, shared_bed=None) -> Snapshot:
    from bedsorting.experiments.bed import bed_hash, build_bed

    source = cfg.bed_file
    if source is not None:
        if not source.is_file():
            raise FileNotFoundError(f"config key 'bed.file': {source} does not exist")
        bed = Snapshot.load(source)
        log(f"bed: {bed.n_particles} grains from {source}")
    elif folder.bed_path.is_file():
        bed = Snapshot.load(folder.bed_path)
        source = folder.bed_path
    elif shared_bed is not None:
        bed = _copy_shared_bed(cfg, folder, shared_bed, log)
        source = folder.bed_path
    else:
        t0 = _time.perf_counter()
        result = build_bed(cfg, progress=False, log=log)
        result.snapshot.save(folder.bed_path)
        bed, source = result.snapshot, folder.bed_path
        manifest["timings"]["bed_wall_s"] = _time.perf_counter() - t0
        log(result.report())
    L, W = cfg["domain.length"], cfg["domain.width"]
    box = bed.box_hi - bed.box_lo
    if not (math.isclose(box[0], L, rel_tol=1e-9) and math.isclose(box[1], W, rel_tol=1e-9)):
        raise ValueError(f"config key 'bed.file': the bed's box is {box[0]:.4g} x {box[1]:.4g} m but "
                         f"domain.length x domain.width = {L:.4g} x {W:.4g} m; valid: the same box")
    if cfg["domain.floor"] == "open" and not cfg["bed.freeze"]:
        raise ValueError("config key 'domain.floor': 'open' needs bed.freeze = true (a mobile bed would "
                         "fall through the open floor); valid: 'wall', or bed.freeze = true")
    meta = bed.metadata
    if cfg.bed_file is None and meta.get("bed_hash") not in (None, bed_hash(cfg)):
        raise ValueError(f"{source}: the bed was built from other bed keys than this config's")
    # "file" is a record for people, never opened again; "sha256" identifies the grains
    manifest["bed"] = {"file": str(source if cfg.bed_file is not None else source.name),
                       "sha256": cfg.bed_file_sha256() if cfg.bed_file is not None else sha256_file(source),
                       "bed_hash": meta.get("bed_hash"), "gravel_count": bed.n_particles,
                       "porosity": meta.get("bed_porosity"), "surface_z": meta.get("bed_surface_z"),
                       "top_z": meta.get("bed_top_z")}
    manifest["phase"] = "feed"
    folder.write_manifest(manifest)
    log.flush()
    return bed


# ----------------------------------------------------------------------------- feed phase
def _bed_levels(bed: Snapshot, cfg: RunConfig) -> tuple[float, float]:
    from bedsorting.experiments.layers import bed_surface

    gravel = bed.material == GRAVEL
    top = float(bed.metadata.get("bed_top_z") or (bed.positions[gravel, 2] + 0.5 * bed.diameters[gravel]).max())
    z_s = bed.metadata.get("bed_surface_z")
    if z_s is None:
        z_s = bed_surface(bed, cfg.gravel_diameter)[0]
    return top, float(z_s)


def _write_protocol_records(folder: RunFolder, protocol) -> None:
    """``pulses.json``: every pulse recorded so far (pulse protocol; atomic, so never half written)."""
    records = getattr(protocol, "records", None)
    if records is not None:
        atomic_write_json(folder.path / "pulses.json", {"format": 1, "pulses": records,
                                                        "summary": protocol.summary()})


def _save_checkpoint(sim, path: Path) -> None:
    """Engine checkpoint (``Simulation.save_checkpoint`` writes atomically itself)."""
    sim.save_checkpoint(path)


_CHECKPOINT_NAME = re.compile(r"ckpt_(\d{9})\.npz")


def _checkpoint_candidates(folder: RunFolder, manifest: dict) -> list[tuple[str, dict]]:
    """``(manifest key, entry)`` of the checkpoints to resume from, newest first.

    Those the manifest names (``checkpoints``; older manifests name only ``checkpoint``),
    then complete older pairs in ``checkpoints/`` that it does not name (the previous
    checkpoint of folders written before the manifest listed two)."""
    entries = {int(e["step"]): (key, e) for key, e in _checkpoint_entries(manifest, folder)}
    if entries and folder.checkpoints.is_dir():
        newest = max(entries)
        for npz in folder.checkpoints.iterdir():
            match = _CHECKPOINT_NAME.fullmatch(npz.name)
            if match and int(match[1]) < newest and int(match[1]) not in entries \
                    and npz.with_suffix(".json").is_file():
                step = int(match[1])
                entries[step] = (f"checkpoints/{npz.name} (not in the manifest)",
                                 {"engine": f"checkpoints/{npz.name}", "state": f"checkpoints/{npz.stem}.json",
                                  "step": step, "time": None})
    return [entries[step] for step in sorted(entries, reverse=True)]


def _load_checkpoint(folder: RunFolder, manifest: dict, log, cfg: RunConfig):
    """Engine and feeder state of the newest readable checkpoint: ``(sim, state)``, or None.

    A checkpoint that cannot be read (truncated or corrupt ``.npz`` or ``.json``, or one
    whose step disagrees with the manifest) is skipped with a warning in the log naming the
    file and the error; the next older one is tried.  ``manifest["checkpoint"]`` and
    ``manifest["checkpoints"]`` are set to the one used and the older ones (the unreadable
    files are deleted at the next checkpoint).  None when there is no checkpoint, or none
    is readable: the feeding phase then starts again from the bed, which reproduces the
    same trajectory.
    """
    from bedsorting.experiments.engine import load_checkpoint

    candidates = _checkpoint_candidates(folder, manifest)
    for k, (key, entry) in enumerate(candidates):
        engine = folder.inside(entry["engine"], f"{key}.engine", "checkpoints")
        state_path = folder.inside(entry["state"], f"{key}.state", "checkpoints")
        try:
            sim = load_checkpoint(cfg, engine)
            state = json.loads(state_path.read_text(encoding="utf-8"))
            if not int(sim.step) == int(state["step"]) == int(entry["step"]):
                raise ValueError(f"steps disagree: engine {sim.step}, state {state['step']}, manifest {entry['step']}")
        except _UNREADABLE as exc:
            older = (f"falling back to the previous checkpoint {candidates[k + 1][1]['engine']}"
                     if k + 1 < len(candidates) else "no older checkpoint is left: the feeding phase starts "
                     "again from the bed (same trajectory)")
            log(f"warning: checkpoint {entry['engine']} (step {entry['step']}) cannot be read "
                f"({type(exc).__name__}: {exc}); {older}")
            continue
        entry = dict(entry, time=float(state.get("time", sim.time)))
        manifest["checkpoint"] = entry
        manifest["checkpoints"] = [e for _, e in reversed(candidates[k + 1:k + KEEP_CHECKPOINTS])] + [entry]
        if k:
            log(f"resuming from checkpoint {entry['engine']} at t = {entry['time']:.6g} s (step {entry['step']})")
        return sim, state
    manifest["checkpoint"] = None
    manifest["checkpoints"] = []
    return None


def _prune_checkpoints(folder: RunFolder, kept: list[dict]) -> None:
    """Delete the checkpoint files in ``checkpoints/`` that ``kept`` does not name."""
    names = {Path(e[part]).name for e in kept for part in ("engine", "state")}
    for path in folder.checkpoints.glob("ckpt_*"):
        if path.name not in names and path.suffix in (".npz", ".json"):
            path.unlink()


def _drop_snapshots_after(folder: RunFolder, manifest: dict, step: int) -> None:
    """Forget and delete the snapshots taken after ``step`` (they are taken again)."""
    keep = [s for s in manifest["snapshots"] if s["step"] <= step]
    for i, s in enumerate(manifest["snapshots"][len(keep):], start=len(keep)):
        folder.inside(s["file"], f"snapshots[{i}].file", "snapshots").unlink(missing_ok=True)
    manifest["snapshots"] = keep


class RunStopped(KeyboardInterrupt):
    """A run stopped by a signal at the end of a chunk, after a checkpoint (module doc);
    ``signum`` the signal."""

    def __init__(self, signum: int):
        super().__init__(f"{signal.Signals(signum).name}: stopped at the end of a chunk, checkpoint written")
        self.signum = signum


class _StopAtChunkEnd:
    """While entered (in the main thread): the first SIGINT or SIGTERM only records itself in
    :attr:`signum`; a second raises :class:`KeyboardInterrupt` at once.  SIGINT is left alone
    when it was ignored (a background job)."""

    def __init__(self):
        self.signum = None
        self._previous = {}

    def _handler(self, signum, frame):
        if self.signum is not None:
            self._restore()
            raise KeyboardInterrupt(f"second {signal.Signals(signum).name}")
        self.signum = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous = signal.getsignal(sig)
                if sig == signal.SIGINT and previous is signal.SIG_IGN:
                    continue
                self._previous[sig] = previous
                signal.signal(sig, self._handler)
        return self

    def _restore(self):
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous = {}

    def __exit__(self, *exc):
        self._restore()
        return False


def _feed(cfg: RunConfig, folder: RunFolder, manifest: dict, bed: Snapshot, log, progress) -> None:
    """The feeding phase: start or resume, then chunks until a stop reason (module doc)."""
    feed = _FeedingRun(cfg, folder, manifest, bed, log)
    feed.start_or_resume()
    feed.loop(progress)
    feed.finish()


class _FeedingRun:
    """The engine, the feeder and the protocol of one feeding phase, and its outputs
    (snapshots, checkpoints, manifest); :func:`_feed` drives it."""

    def __init__(self, cfg: RunConfig, folder: RunFolder, manifest: dict, bed: Snapshot, log):
        from bedsorting.experiments.engine import time_step
        from bedsorting.experiments.feeding import FineFeeder
        from bedsorting.experiments.protocols import make_protocol

        self.cfg, self.folder, self.manifest, self.bed, self.log = cfg, folder, manifest, bed, log
        self.top, self.z_s = _bed_levels(bed, cfg)
        self.feeder = FineFeeder(cfg, self.top)
        self.dt = time_step(cfg, "feed")
        self.chunk = max(1, int(round(cfg["fines.feed_interval"] / self.dt)))
        chunk_time = self.chunk * self.dt
        self.chunks_per_snap = max(1, int(round(cfg["output.snapshot_interval"] / chunk_time)))
        self.chunks_per_ckpt = max(1, int(round(cfg["output.checkpoint_interval"] / chunk_time)))
        self.total_steps = max(1, int(round(cfg["stop.duration"] / self.dt)))
        self.protocol = make_protocol(cfg, self.feeder, bed, self.z_s, chunk_time, self.dt)
        self.timings = manifest["timings"]
        self.clock = _time.perf_counter()
        self.record_clock = self.clock      # wall clock at the last recorded pulse (or the start)
        self.sim = None

    # -- set-up
    def start_or_resume(self) -> None:
        """The engine from the last readable checkpoint, or a new one holding the bed."""
        from bedsorting.experiments.engine import make_simulation

        cfg, folder, manifest = self.cfg, self.folder, self.manifest
        loaded = _load_checkpoint(folder, manifest, self.log, cfg)
        if loaded is not None:
            self.sim, state = loaded
            self.feeder.restore(state["feeder"])
            # checkpoints written before protocols existed hold the continuous history only
            self.protocol.restore(state.get("protocol") or {"history": state["history"]})
            self.timings["particle_steps"] = state["particle_steps"]  # not the steps done after it
            _drop_snapshots_after(folder, manifest, int(self.sim.step))
        else:
            self.sim = make_simulation(cfg, "feed")
            bed, mobile = self.bed, not cfg["bed.freeze"]
            self.sim.add_particles(bed.positions, bed.diameters,
                                   velocities=bed.velocities if (mobile and bed.velocities is not None) else None,
                                   material="gravel", frozen=bool(cfg["bed.freeze"]),
                                   overlap_tolerance=BED_OVERLAP_TOLERANCE)
            manifest["snapshots"] = []
            for stale in sorted(folder.snapshots.glob("snap_*.npz")):
                stale.unlink()
        if not math.isclose(self.sim.dt, self.dt, rel_tol=1e-12):
            self.log(f"note: the engine's time step is {self.sim.dt:.6g} s (config gives {self.dt:.6g} s)")
            self.dt = self.sim.dt
        manifest.update(dt=self.dt, chunk_steps=self.chunk, bed_surface_z=self.z_s)
        if not manifest["snapshots"]:
            self.write_snapshot()
            self.flush_manifest()

    # -- outputs
    def counts(self) -> dict:
        mat, feeder = np.asarray(self.sim.material), self.feeder
        return {"gravel": int(np.sum(mat == GRAVEL)), "fines_in_box": int(np.sum(mat == FINE)),
                "fines_fed_count": feeder.fed_count, "fines_fed_volume": feeder.fed_volume,
                "fines_lost_count": feeder.lost_count, "fines_lost_volume": feeder.lost_volume}

    def write_snapshot(self) -> None:
        cfg, sim, manifest = self.cfg, self.sim, self.manifest
        snap = sim.snapshot()
        layers = layer_contents(snap, cfg.gravel_diameter, cfg["layers.surface"], cfg["layers.subsurface"],
                                bed_surface_z=self.z_s)
        snap.metadata = {
            "producer": "bedsorting.experiments.run", "config_hash": cfg.hash,
            "gravel_diameter": cfg.gravel_diameter, "fine_diameter": cfg.fine_diameter,
            "size_ratio": cfg.fine_diameter / cfg.gravel_diameter, "bed_surface_z": self.z_s,
            "bed_top_z": self.top, "bed_porosity": self.bed.metadata.get("bed_porosity"), **self.counts(),
            "layers": layers.as_dict(), "run_name": cfg["run.name"], "protocol": self.protocol.name,
            "pulses_recorded": getattr(self.protocol, "index", None)}
        name = f"snapshots/snap_{len(manifest['snapshots']):06d}.npz"
        snap.save(self.folder.path / name)
        manifest["snapshots"].append({"file": name, "time": float(sim.time), "step": int(sim.step),
                                      "n_particles": snap.n_particles})

    def write_checkpoint(self) -> None:
        sim, manifest = self.sim, self.manifest
        stem = f"checkpoints/ckpt_{int(sim.step):09d}"
        _save_checkpoint(sim, self.folder.path / f"{stem}.npz")
        atomic_write_json(self.folder.path / f"{stem}.json", {
            "step": int(sim.step), "time": float(sim.time), "feeder": self.feeder.state(),
            "protocol": self.protocol.state(), "particle_steps": self.timings["particle_steps"],
        })
        entry = {"engine": f"{stem}.npz", "state": f"{stem}.json", "step": int(sim.step), "time": float(sim.time)}
        kept = [e for e in manifest.get("checkpoints") or [] if e["step"] < entry["step"]]
        manifest["checkpoint"] = entry
        manifest["checkpoints"] = (kept + [entry])[-KEEP_CHECKPOINTS:]
        self.flush_manifest()
        _prune_checkpoints(self.folder, manifest["checkpoints"])

    def wall_time(self) -> float:
        return self.timings["feed_wall_s"] + _time.perf_counter() - self.clock

    def flush_manifest(self) -> None:
        timings = self.timings
        timings["feed_wall_s"] = self.wall_time()
        self.clock = _time.perf_counter()
        if timings["feed_wall_s"] > 0:
            timings["particle_steps_per_s"] = timings["particle_steps"] / timings["feed_wall_s"]
            timings["sim_s_per_wall_h"] = float(self.sim.time) / timings["feed_wall_s"] * 3600.0
        kernels = getattr(self.sim, "kernel_timings", None)     # native engine on several threads
        if kernels is not None:
            timings["kernel_s_per_step"] = kernels
        self.manifest["counts"] = self.counts()
        self.folder.write_manifest(self.manifest)
        self.log.flush()

    # -- the chunks
    def step_chunk(self) -> str | None:
        """Feed, advance one chunk, measure, write what is due; returns the stop reason."""
        sim, protocol = self.sim, self.protocol
        step0 = int(sim.step)
        protocol.feed(sim, step0 * self.dt)
        n_steps = min(self.chunk, self.total_steps - step0)
        n_part = sim.n_particles
        sim.run(steps=n_steps)
        self.timings["particle_steps"] += n_part * n_steps
        self.feeder.remove_lost(sim)
        step = int(sim.step)
        recorded, reason = protocol.after_chunk(sim, step * self.dt)
        if reason is None and step >= self.total_steps:
            reason = "duration"
        if recorded:
            _write_protocol_records(self.folder, protocol)
            self._log_record()
        k = (step + self.chunk - 1) // self.chunk
        if reason is not None or recorded or k % self.chunks_per_snap == 0:
            self.write_snapshot()
            self.flush_manifest()
        if reason is None and k % self.chunks_per_ckpt == 0:
            self.write_checkpoint()
        return reason

    def loop(self, progress) -> None:
        cfg, dt = self.cfg, self.dt
        bar = None
        if _progress_enabled(cfg, progress):
            from tqdm import tqdm

            bar = tqdm(total=self.total_steps, initial=int(self.sim.step), unit="step", desc=cfg["run.name"],
                       dynamic_ncols=True, mininterval=0.5)
        self.log(f"feeding ({self.protocol.name}): dt = {dt:.4g} s, {self.chunk} steps per batch, "
                 f"d = {cfg.fine_diameter:.4g} m, D = {cfg.gravel_diameter:.4g} m, bed surface "
                 f"z_s = {self.z_s:.4f} m, top {self.top:.4f} m")
        self.reason = None
        try:
            with _StopAtChunkEnd() as stop:
                while self.reason is None:
                    self.reason = self.step_chunk()
                    if self.reason is None and stop.signum is not None:
                        self._stop(stop.signum)
                    self._show(bar)
        finally:
            if bar is not None:
                bar.close()

    def _log_record(self) -> None:
        """One log line per recorded pulse: where it went, the layers' beta, its wall time."""
        records = getattr(self.protocol, "records", None)
        if not records:
            return
        r = records[-1]
        fed = r["fed_volume"]
        parts = ", ".join(f"{k} {v / fed:.2f}" for k, v in r["change"].items()) if fed > 0 else "nothing fed"
        now = _time.perf_counter()
        self.log(f"pulse {r['index']} {'settled' if r['settled'] else 'NOT settled (max_settle_time)'} at "
                 f"t = {r['t_end']:.4g} s: {parts} of {r['fed_count']} fines (bed took {r['took']:.2f}); beta "
                 f"surface {r['after']['beta_surface']:.3f}, subsurface {r['after']['beta_subsurface']:.3f}; "
                 f"{now - self.record_clock:.3g} s wall")
        self.record_clock = now

    def _stop(self, signum: int) -> None:
        """End the run here, at a chunk boundary, with a checkpoint of this step (module doc)."""
        ck = self.manifest.get("checkpoint")
        if ck is None or ck["step"] != int(self.sim.step):
            self.write_checkpoint()
        self.log(f"{signal.Signals(signum).name} at t = {self.sim.time:.6g} s: checkpoint written at the end "
                 f"of the batch")
        raise RunStopped(signum)

    def _show(self, bar) -> None:
        """The progress bar's state after a chunk."""
        if bar is None:
            return
        step, dt = int(self.sim.step), self.dt
        pulses = getattr(self.protocol, "index", None)
        bar.set_postfix_str(
            f"t={step * dt:.4g}/{self.total_steps * dt:.4g} s sim, {self.sim.n_particles} particles"
            + (f", {pulses} pulses" if pulses is not None else "")
            + f", {self.timings['particle_steps'] / max(self.wall_time(), 1e-9):.3g} particle-steps/s",
            refresh=False)
        bar.update(step - bar.n)

    def finish(self) -> None:
        manifest = self.manifest
        manifest["stop_reason"] = self.reason
        manifest["protocol"] = {"name": self.protocol.name, **self.protocol.summary()}
        manifest["status"] = "completed"
        c = self.counts()
        self.log(f"completed at t = {self.sim.time:.4f} s ({self.reason}): fed {c['fines_fed_count']} fines "
                 f"({c['fines_fed_volume']:.4g} m^3), lost {c['fines_lost_count']}, "
                 f"{self.timings['particle_steps']:.3g} particle-steps in {self.timings['feed_wall_s']:.1f} s wall")
        self.flush_manifest()
