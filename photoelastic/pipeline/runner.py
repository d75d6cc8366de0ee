"""Batch runner: frames -> executors -> per-frame outputs, resume, run records.

No science here: it lists frames, skips those whose outputs are current (resume),
hands the rest to an executor (in-process, a process pool, or dask.distributed),
reports progress through a callback, and writes ``summary.csv``, ``run.json`` and
the report. A frame that fails is recorded and the run goes on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import importlib.util
import json
import logging
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from photoelastic import __version__, schema
from photoelastic.data import FrameData
from photoelastic.io.decode import FrameError, read_image
from photoelastic.io.listing import list_frames
from photoelastic.output.sinks import (
    FolderSink,
    file_digest,
    listed_output,
    read_table,
    remove_path,
    spreadsheet_safe,
)
from photoelastic.pipeline.config import Config, ConfigError, config_to_dict
from photoelastic.pipeline.executors import (
    check_reachable,
    check_scheduler,
    dask_executor,
    run_pool,
    single_threaded_env,
)
from photoelastic.pipeline.frame import (
    STAGING_DIR,
    STATUS_SUSPECT,
    FrameResult,
    process_frame,
    summary_row,
)
from photoelastic.pipeline.graph import expand_outputs
from photoelastic.pipeline.keys import config_key, frame_key
from photoelastic.pipeline.loads_file import file_loads
from photoelastic.pipeline.lock import output_lock
from photoelastic.pipeline.radius import radius_range, resolve_radius
from photoelastic.pipeline.stages import next_track_id
from photoelastic.score.aggregate import aggregate_rows

log = logging.getLogger(__name__)

Progress = Callable[[int, int, dict], None]


@dataclasses.dataclass
class RunResult:
    """A run's outcome: its summary rows, counts and output folder."""

    rows: list[dict]
    n_failed: int
    n_skipped: int
    seconds: float
    out_dir: Path
    report: Path | None = None    # report.html when it was built

    @property
    def exit_code(self) -> int:
        """0 when every frame is ok, 1 when some failed."""
        return 1 if self.n_failed else 0

    def __repr__(self) -> str:
        # the rows are the summary table: a run of 3000 frames must not print them all
        return (f"RunResult({len(self.rows)} frames, {self.n_failed} failed, {self.n_skipped} "
                f"resumed, {self.seconds:.2f} s, out_dir={str(self.out_dir)!r})")


def build_report(out: Path) -> Path:
    """``output.report.build_report``, imported when a report is built: its plots load
    matplotlib (~0.4 s), which the run's worker processes never need."""
    from photoelastic.output.report import build_report as build
    return build(out)


def versions() -> dict:
    """Versions of Python, the package and its dependencies, for run.json."""
    import cv2
    import numpy
    import scipy
    import skimage
    return {"photoelastic": __version__, "python": sys.version.split()[0],
            "numpy": numpy.__version__, "scipy": scipy.__version__,
            "opencv": getattr(cv2, "__version__", "?"),
            "scikit-image": getattr(skimage, "__version__", "?"), "pandas": pd.__version__}


def machine() -> dict:
    """The machine a run ran on (platform, processor, cores), for run.json."""
    return {"platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor(), "cpus": os.cpu_count(),
            "python_implementation": platform.python_implementation()}


def _intact(folder: Path, info: dict) -> bool:
    """Whether every file frame.json lists is there, a plain file of its recorded size and
    hash (a file replaced, truncated or edited after the run makes the frame stale)."""
    files = info.get("files")
    outputs = info.get("outputs")
    if not isinstance(files, dict) or not isinstance(outputs, list):
        return False
    for name in outputs:
        rec = files.get(name)
        if not isinstance(name, str) or Path(name).name != name or name in ("", ".", ".."):
            return False         # a tampered record must not point the check out of OUT
        path = folder / name
        if not isinstance(rec, dict) or path.is_symlink() or not path.is_file():
            return False
        try:
            if path.stat().st_size != rec.get("size") or file_digest(path) != rec.get("blake2b"):
                return False
        except OSError:
            return False
    return True


def _current(out_dir: Path, ref, key: str, requested: tuple[str, ...]) -> dict | None:
    """The stored summary row when the frame's outputs are current, else None."""
    folder = out_dir / ref.name
    if folder.is_symlink():      # never read (or later write) through a link out of OUT
        return None
    try:
        info = json.loads((folder / schema.FRAME_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or info.get("key") != key \
            or info.get("status") not in (schema.STATUS_OK, STATUS_SUSPECT):
        return None
    if not set(requested) <= set(info.get("requested", [])):
        return None
    if not _intact(folder, info):
        log.info("%s: outputs changed since they were written; redone", ref.name)
        return None
    summary = info.get("summary")
    return summary if isinstance(summary, dict) else None


#: a gap_tol above this (mean diameters) was likely set for the fixed tolerance of old
GAP_TOL_NOTE = 0.05


def check_runnable(cfg: Config) -> None:
    """Options a run needs that the defaults cannot supply (raises ConfigError naming them)."""
    try:
        rr = radius_range(cfg)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if rr is None and not cfg.detect.radius_auto:
        raise ConfigError("detect.radius_min: the disk radius range is required (radius_min and "
                          "radius_max in px, or radius_mm with input.px_per_mm), or set "
                          "detect.radius_auto = true to estimate it from the first frame "
                          "(`photoelastic radius FRAME` shows the estimate)")
    if cfg.contacts.calibrate_gap and cfg.contacts.gap_tol > GAP_TOL_NOTE:
        # the old advice (raise gap_tol above the nearest-neighbour gap) now counts twice
        log.warning("contacts.gap_tol = %g: with contacts.calibrate_gap (the default) it is "
                    "the reach beyond the frame's measured touching gap, not from 0; a "
                    "gap_tol raised to make up for short radii is no longer needed (the "
                    "default 0.03 suffices; docs/contacts.md)", cfg.contacts.gap_tol)
    if cfg.photo.reference:
        _check_reference(Path(cfg.photo.reference), cfg.input.max_pixels)
    file_loads(cfg.input.loads_file)     # the loads table read and checked before any work
    if cfg.output.table_format == "parquet" and importlib.util.find_spec("pyarrow") is None:
        # checked here, not when the first frame writes its tables (then every frame failed)
        raise ConfigError("output.table_format: 'parquet' needs pyarrow (pip install "
                          "'photoelastic[parquet]'), or use 'csv'")
    if cfg.walls.mode == "config" and all(v is None for v in (
            cfg.walls.left, cfg.walls.right, cfg.walls.top, cfg.walls.bottom)):
        raise ConfigError("walls.mode: 'config' needs at least one of walls.left/right/top/bottom")


def _refuse_other_config(out: Path, key: str) -> None:
    """A folder holding the results of another config is not overwritten without --force
    (its run.json's config_key; a folder of an older version without one is not refused)."""
    try:
        prev = json.loads((out / schema.RUN_FILE).read_text(encoding="utf-8")).get("config_key")
    except (OSError, ValueError, AttributeError):
        return
    if isinstance(prev, str) and prev != key:
        raise ConfigError(f"{out} holds the results of another config (its run.json): give a "
                          f"new output folder, or --force to replace them")


def _check_reference(path: Path, max_pixels: int) -> None:
    """photo.reference must be one readable image (a folder took its first frame)."""
    if not path.exists():
        raise ConfigError(f"photo.reference: {path}: no such file")
    if path.is_dir():
        raise ConfigError(f"photo.reference: {path} is a folder: give the unloaded frame's "
                          f"image file")
    try:
        read_image(path, max_pixels=max_pixels)
    except FrameError as exc:
        raise ConfigError(f"photo.reference: {exc}") from None


def _previous_radius(out: Path) -> dict | None:
    """Where the radius range of an earlier ``detect.radius_auto`` run came from (its
    run.json's ``radius_auto`` record; see ``pipeline.resolve_radius``)."""
    try:
        rec = json.loads((out / schema.RUN_FILE).read_text(encoding="utf-8"))["radius_auto"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if isinstance(rec, dict) and all(k in rec for k in ("radius_min", "radius_max", "frame",
                                                         "page", "hash")):
        return rec
    return None


def _stored_disks(out: Path, ref) -> pd.DataFrame | None:
    """A finished frame's disks table as its frame.json lists it (csv or parquet), or None."""
    try:
        info = json.loads((out / ref.name / schema.FRAME_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not listed_output(info, schema.DISKS_FILE):
        return None
    return read_table(out / ref.name, schema.DISKS_FILE)


def _remove_stale_parts(out: Path) -> None:
    """Temporary files and staged frames a killed run left behind (never under a final
    name); called under the output lock, so no other run's are among them."""
    for part in list(out.glob(".*.part")) + list(out.glob("*/.*.part")):
        try:
            part.unlink()
        except OSError:
            pass
    with contextlib.suppress(OSError):
        if os.path.lexists(out / STAGING_DIR):
            remove_path(out / STAGING_DIR)


def _score_summary(rows: list[dict]) -> dict | None:
    """The run's score aggregate (``score.aggregate_rows``) over the frames that have a
    score (summary.csv's ``score_*`` columns), or None when no frame has one."""
    flat = [{k[len("score_"):]: v for k, v in r.items() if k.startswith("score_")}
            for r in rows]
    flat = [f for f in flat if f]
    return aggregate_rows(flat) if flat else None


def run(inputs: list[str], cfg: Config, out_dir: str | Path, *, force: bool = False,
        scheduler: str | None = None, progress: Progress | None = None,
        command: list[str] | None = None, write_report: bool = True,
        dashboard: bool = False, force_jobs: bool = False) -> RunResult:
    """Run the pipeline over every frame of ``inputs`` and write the run's records.

    Raises ``FrameError``/``ValueError`` before any work when an input matches nothing
    or an option is unusable (``--scheduler`` checked and, if remote, reached within a
    few seconds), and :class:`~photoelastic.pipeline.lock.OutputLocked` when another run
    holds ``out_dir``; a frame that fails later is recorded, not raised. ``run.jobs`` is
    capped at the machine's cores unless ``force_jobs``; ``dashboard``: a local dask
    cluster's dashboard, on 127.0.0.1 (off by default).
    """
    check_runnable(cfg)
    if scheduler is not None:
        kind, where = check_scheduler(scheduler)
        if kind == "remote":
            check_reachable(str(where))
    cores = os.cpu_count() or 1
    if cfg.run.jobs > cores and not force_jobs:
        # more workers than cores only costs memory and time (12 on 2 cores: 8x slower)
        log.warning("run.jobs = %d is above this machine's %d cores: %d used (--force-jobs "
                    "to use %d)", cfg.run.jobs, cores, cores, cfg.run.jobs)
        cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, jobs=cores))
    t_start = time.perf_counter()
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    out = Path(out_dir)
    refs = list_frames(inputs, layout=cfg.input.layout, particle_token=cfg.input.particle_token,
                       fringe_token=cfg.input.fringe_token)
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out) as owner:
        return _run_locked(inputs, refs, cfg, out, force=force, scheduler=scheduler,
                           progress=progress, command=command, write_report=write_report,
                           t_start=t_start, started=started, dashboard=dashboard, owner=owner)


def _run_locked(inputs: list[str], refs: list, cfg: Config, out: Path, *, force: bool,
                scheduler: str | None, progress: Progress | None, command: list[str] | None,
                write_report: bool, t_start: float, started: str,
                dashboard: bool, owner: dict) -> RunResult:
    """:func:`run` once the output folder's lock is held."""
    # the config as given (an estimated radius range follows the frames, not the config)
    ckey = config_key(cfg)
    if not force:
        _refuse_other_config(out, ckey)
    cfg, radius_source = resolve_radius(cfg, refs,
                                        previous=None if force else _previous_radius(out))
    _remove_stale_parts(out)
    requested = expand_outputs(cfg.output.outputs)
    total = len(refs)
    rows: dict[int, dict] = {}
    pending = []
    n_skipped = 0
    for ref in refs:
        try:
            key = frame_key(ref, cfg)
        except OSError:     # unreadable: not current; loading it names the file and fails it
            key = None
        row = None if force or key is None else _current(out, ref, key, requested)
        if row is not None:
            rows[ref.index] = dict(row, resumed=True)
            n_skipped += 1
        else:
            pending.append((ref, key))
    done = len(rows)
    if progress:
        progress(done, total, {})

    def finish(ref, res: FrameResult) -> None:
        nonlocal done
        rows[ref.index] = dict(res.row, resumed=False)
        done += 1
        if progress:
            progress(done, total, res.row)

    parallel = bool(pending) and not cfg.run.series and (cfg.run.jobs > 1 or scheduler)
    interrupted = False
    try:
        if not parallel:
            todo = {ref.index: key for ref, key in pending}
            prior = None
            # one above every track id of the series so far, resumed frames included: a
            # stored table holds only its own frame's ids, and a disk that left before it
            # must not lend its id to one that appears later
            next_track = 0
            for ref in refs:
                if ref.index not in todo:
                    # resumed: a series links the next frame to its stored disks
                    if cfg.run.series:
                        stored = _stored_disks(out, ref)
                        if stored is not None:
                            next_track = next_track_id(stored, None, next_track)
                            prior = FrameData(name=ref.name, disks=stored, next_track=next_track)
                    continue
                if cfg.run.series and prior is None and ref is not refs[0]:
                    log.warning("run.series: track ids restart at %s (no disks of an earlier "
                                "frame to link to)", ref.name)
                res = process_frame(ref, cfg, out, prior=prior, key=todo[ref.index],
                                    owner=owner)
                if cfg.run.series and res.data is not None:
                    prior = res.data   # a failed frame is bridged: its successor links past it
                    next_track = max(next_track, int(prior.next_track or 0))
                finish(ref, res)
        else:
            # workers start on the first submit (pool) or with the cluster (dask): they must
            # inherit one-thread BLAS/OpenMP settings, which are read when numpy loads
            with single_threaded_env():
                if scheduler is None:
                    run_pool(pending, cfg, str(out), cfg.run.jobs, finish, owner)
                else:
                    submit, completed, close = dask_executor(*check_scheduler(scheduler),
                                                             cfg.run.jobs, dashboard=dashboard)
                    try:
                        futs = {submit(ref, cfg, str(out), key, owner): ref
                                for ref, key in pending}
                        for fut in completed(list(futs)):
                            ref = futs[fut]
                            try:
                                res = fut.result()
                            except Exception as exc:
                                # process_frame never raises for a bad frame: this is the
                                # worker (a lost dask worker, KilledWorker); it fails alone
                                msg = " ".join(str(exc).split()) or type(exc).__name__
                                log.warning("frame %s failed: worker: %s", ref.name, msg)
                                res = FrameResult(row=summary_row(
                                    ref, None, schema.STATUS_FAILED, f"worker: {msg}", 0.0))
                            finish(ref, res)
                    finally:
                        close()
    except KeyboardInterrupt:
        # Ctrl-C (or SIGTERM, which the CLI turns into it): the finished frames keep their
        # records; the rest are listed as not run, and a rerun resumes
        interrupted = True
        log.warning("interrupted: %d of %d frames done", len(rows), total)

    ordered = [rows.get(r.index) or summary_row(r, None, schema.STATUS_NOT_RUN,
                                                 "the run was interrupted", 0.0) for r in refs]
    n_failed = sum(1 for r in ordered if r.get("status") == schema.STATUS_FAILED)
    seconds = time.perf_counter() - t_start
    sink = FolderSink(out)
    # one column order whichever frame comes first (a failed first frame put resumed
    # before n_disks): the summary row's own keys, then the rest as they appear
    first = ("frame", "path", "page", "status", "error", "seconds", "resumed")
    cols = list(dict.fromkeys(list(first) + [k for r in ordered for k in r]))
    # the paths and errors hold the user's file names: a spreadsheet must not run them
    sink.table(schema.SUMMARY_FILE, spreadsheet_safe(pd.DataFrame(ordered, columns=cols),
                                                     ("path", "error")))
    record = {
        "photoelastic": __version__, "command": command, "inputs": [str(i) for i in inputs],
        "started": started, "seconds": round(seconds, 4), "frames": total,
        "failed": n_failed, "resumed": n_skipped, "interrupted": interrupted,
        "scheduler": scheduler, "jobs": cfg.run.jobs,
        "config": config_to_dict(cfg), "config_key": ckey, "radius_auto": radius_source,
        "versions": versions(), "machine": machine(),
        "frame_status": [{"frame": r.get("frame"), "status": r.get("status"),
                          "error": r.get("error") or None} for r in ordered],
        "score_summary": _score_summary(ordered),
    }
    sink.json(schema.RUN_FILE, record)
    with contextlib.suppress(OSError):      # empty once every frame is in place
        (out / STAGING_DIR).rmdir()
    report = None
    if write_report:
        try:
            report = build_report(out)
        except Exception as exc:  # the tables are the results; a report failure must not lose them
            log.error("report.html could not be built: %s", exc)
    if interrupted:
        raise KeyboardInterrupt
    return RunResult(rows=ordered, n_failed=n_failed, n_skipped=n_skipped, seconds=seconds,
                     out_dir=out, report=report)

