"""One frame end to end on disk: load, analyse, write through a sink; and reading it back.

:func:`process_frame` is load + :func:`~photoelastic.pipeline.stages.analyse_frame` + write:
each stage's outputs are written as soon as the stage has run (a failure later keeps them)
into a staging folder under ``OUT/.photoelastic-tmp``, ``frame.json`` (status, timings, skips,
warnings, resume key, each file's size and hash) last, and the folder is then swapped in whole:
a frame folder is always one run's. :func:`read_frame_outputs` reads a
finished frame's folder back into a :class:`~photoelastic.data.FrameData`.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import json
import logging
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from photoelastic import __version__, contacts, detect, forces, schema
from photoelastic._shared.jsonsafe import jsonable
from photoelastic.data import FrameData
from photoelastic.io.frames import load_frame
from photoelastic.output.sinks import FolderSink, new_folder, read_table, remove_path, swap_in
from photoelastic.pipeline.config import Config
from photoelastic.pipeline.graph import expand_outputs
from photoelastic.pipeline.lock import still_held
from photoelastic.pipeline.stages import StageError, _Collect, analyse_frame, valid_contacts
from photoelastic.score.aggregate import flatten

log = logging.getLogger(__name__)

#: the name of the frame being processed (None between frames): FrameNameFilter reads it
_FRAME: contextvars.ContextVar[str | None] = contextvars.ContextVar("photoelastic_frame",
                                                                    default=None)


class FrameNameFilter(logging.Filter):
    """A filter for console handlers: prefixes what is logged while a frame is processed
    with ``[frame name]``, so a warning in a run of many frames says which one it is about.
    The CLI (and the runner's worker processes) put it on their handlers."""

    def filter(self, record: logging.LogRecord) -> bool:
        """Prefix the record with the current frame's name (once)."""
        name = _FRAME.get()
        if name is not None and not getattr(record, "_pe_frame", False):
            record.msg = f"[{name}] {record.msg}"
            record._pe_frame = True
        return True


# what each stage writes: (output name, file, FrameData field)
_WRITES = {
    "detect": [("disks", schema.DISKS_FILE, "disks")],
    "contacts": [("contacts", schema.CONTACTS_FILE, "contacts")],
    "fabric": [("fabric", schema.FABRIC_FILE, "fabric")],
    "trace": [("curves", schema.CURVES_FILE, "curves")],
    "chains": [("chains", schema.CHAINS_FILE, "chains")],
    "forces": [("forces", schema.FORCES_FILE, "forces"),
               ("forces", schema.BALANCE_FILE, "balance"),
               # with forces.residual: the residual image, as a picture (_PICTURES)
               ("forces", schema.RESIDUAL_FILE, "residual"),
               # the grains' stress and closure residual join P: fabric.csv rewritten
               ("fabric", schema.FABRIC_FILE, "fabric")],
    "score": [("score", schema.SCORE_FILE, "score")],
    "overlay": [("overlay", schema.OVERLAY_FILE, "overlay")],
    # photo adds columns to disks.csv and contacts.csv: rewritten after it
    "photo": [("disks", schema.DISKS_FILE, "disks"),
              ("contacts", schema.CONTACTS_FILE, "contacts")],
}


#: FrameData fields written as pictures of them (a float image is no PNG)
_PICTURES = {"residual": forces.residual_picture}

#: a frame whose image the decoder called damaged (corrupt JPEG scan data) but decoded: its
#: results are written, its warnings say why; resumed like "ok", never counted as failed
STATUS_SUSPECT = "suspect"

#: where frames are written before they are swapped in (under OUT; emptied as a run starts)
STAGING_DIR = ".photoelastic-tmp"


def staging_folder(out: Path, name: str) -> Path:
    """A new empty folder for frame ``name``'s outputs under ``out/.photoelastic-tmp``."""
    return new_folder(out / STAGING_DIR, f"{name}.")


def _write(sink: FolderSink, name: str, value: Any) -> str:
    if isinstance(value, pd.DataFrame):
        return sink.table(name, value)
    if isinstance(value, np.ndarray):
        return sink.image(name, value)
    return sink.json(name, value)


def summary_row(ref, st: FrameData | None, status: str, error: str | None,
                seconds: float) -> dict:
    """The frame's row of summary.csv: status, error, time, counts and flattened scores."""
    row: dict[str, Any] = {"frame": ref.name, "path": str(ref.path), "page": ref.page,
                           "status": status, "error": error or "", "seconds": round(seconds, 4)}
    if st is None:
        return row
    if st.disks is not None:
        row["n_disks"] = int(len(st.disks))
    if st.contacts is not None:
        vc = valid_contacts(st.contacts)
        assert vc is not None
        row["n_contacts"] = int(len(vc))
        if schema.KIND in vc:
            row["n_wall_contacts"] = int((vc[schema.KIND] == schema.KIND_WALL).sum())
    if st.phase:
        for k, v in st.phase.items():
            if np.isscalar(v):
                row[k] = v
    if st.closure:
        row.update({f"closure_{k}" if not k.startswith("closure") else k: v
                    for k, v in st.closure.items()})
    if st.disks is not None and schema.G2 in st.disks and len(st.disks):
        row["g2_mean"] = float(np.nanmean(st.disks[schema.G2]))
    if st.score:
        row.update({f"score_{k}": v for k, v in flatten(st.score).items()})
    return row


@dataclasses.dataclass
class FrameResult:
    """What process_frame returns: the summary row, and in a series what seeds the next frame."""

    row: dict
    data: FrameData | None = None   # kept only for time series (seeds the next frame)


def process_frame(ref, cfg: Config, out_dir: str | Path, *,
                  prior: FrameData | pd.DataFrame | None = None,
                  key: str | None = None, owner: dict | None = None) -> FrameResult:
    """Run the planned stages on one frame and write its outputs to ``out_dir/<name>/``.

    Returns the frame's summary row (also stored in ``frame.json``) and, for time series,
    its results (to seed the next frame). Never raises for a bad frame: the error is
    recorded and the row has status "failed". ``owner``: the runner's output-lock record;
    the frame is put in place only while that lock still names it.
    """
    t_start = time.perf_counter()
    folder = Path(out_dir) / ref.name
    try:
        staged = staging_folder(Path(out_dir), ref.name)
    except OSError as exc:
        why = f"cannot write {folder}: {exc.strerror or exc}"
        log.warning("frame %s failed: %s", ref.name, why)
        return FrameResult(row=summary_row(ref, None, schema.STATUS_FAILED, why, 0.0))
    # a staging folder removed meanwhile (a run that took over cleans up) is not remade
    sink = FolderSink(staged, table_format=cfg.output.table_format, create=False)
    outputs = expand_outputs(cfg.output.outputs)
    timings: dict[str, float] = {}
    written: list[str] = []
    status, error = schema.STATUS_OK, None
    frame = None
    data: FrameData | None = None
    t_write = 0.0
    collect = _Collect()
    pe_log = logging.getLogger("photoelastic")
    pe_log.addHandler(collect)
    token: contextvars.Token[str | None] | None = _FRAME.set(ref.name)

    def save(stage: str, d: FrameData) -> None:
        nonlocal t_write, data
        data = d
        t0 = time.perf_counter()
        for out, fname, attr in _WRITES.get(stage, []):
            value = getattr(d, attr)
            if out in outputs and value is not None:
                if attr in _PICTURES:
                    value = _PICTURES[attr](value)
                written.append(_write(sink, fname, value))
        t_write += time.perf_counter() - t0

    try:
        t0 = time.perf_counter()
        frame = load_frame(ref, **dataclasses.asdict(cfg.input))
        timings["load"] = time.perf_counter() - t0
        data = analyse_frame(frame, cfg, outputs=outputs, prior=prior, on_stage=save)
        data.name = ref.name
        timings.update(data.timings)
    except Exception as exc:  # a bad frame fails alone, with a one-line reason
        status = schema.STATUS_FAILED
        if isinstance(exc, StageError):
            error = str(exc)
            data = exc.data
        else:
            error = " ".join(str(exc).split()) or type(exc).__name__
        timings.update(data.timings if data is not None else {})
        if token is not None:    # the failure is logged outside the frame's name prefix
            _FRAME.reset(token)
        token = None
        log.warning("frame %s failed: %s", ref.name, error)
        log.debug("%s", traceback.format_exc())
    finally:
        if token is not None:
            _FRAME.reset(token)
        pe_log.removeHandler(collect)
    if data is not None:
        data.warnings = list(collect.messages)
    if status == schema.STATUS_OK and frame is not None and frame.meta.get("decoder_warnings"):
        status = STATUS_SUSPECT     # results from a damaged image: never plain "ok"
    seconds = time.perf_counter() - t_start
    row = summary_row(ref, data, status, error, seconds)
    info = {
        "frame": ref.name, "path": str(ref.path), "page": ref.page,
        "pair": str(ref.pair) if getattr(ref, "pair", None) else None,
        "status": status, "error": error, "key": key, "version": __version__,
        "outputs": sorted(set(written)), "requested": list(outputs),
        "timings": {k: round(v, 5) for k, v in timings.items()},
        "write_seconds": round(t_write, 5),
        "skipped": data.skipped if data is not None else {},
        "warnings": collect.messages, "summary": row, "files": dict(sink.files),
    }
    if frame is not None and frame.meta.get("time") is not None:
        info["time"] = float(frame.meta["time"])    # a video frame's time, s
    if data is not None and data.calibration:
        info["calibration"] = [c.to_dict() for c in data.calibration]
    if data is not None and data.rim is not None:
        info["rim"] = data.rim.to_dict()
    if data is not None and data.contact_gap is not None:
        info["contact_gap"] = data.contact_gap.to_dict()
    if data is not None and data.walls:
        # the walls as found or given: a point on the inner face and the inward normal, px
        info["walls"] = [{"id": int(w.id), "name": w.name, "x0": float(w.x0),
                          "y0": float(w.y0), "nx": float(w.nx), "ny": float(w.ny)}
                         for w in data.walls]
    if data is not None and data.load_traces is not None:
        info["loads"] = data.load_traces
    if data is not None and data.loads is not None and len(data.loads):
        # the loads as resolved on the grains (a line load: one row per pressed disk)
        info["resolved_loads"] = jsonable(data.loads.to_dict(orient="records"))
    try:
        sink.json(schema.FRAME_FILE, info)
        if owner is not None and not still_held(out_dir, owner):
            raise OSError("the run no longer holds the output folder's lock (a worker of a "
                          "killed run?); the frame is not put in place")
        swap_in(staged, folder)
    except OSError as exc:  # disk full, a folder in the way: the frame is not recorded
        row["status"] = schema.STATUS_FAILED
        row["error"] = f"cannot write {folder}: {exc.strerror or exc}"
        log.warning("frame %s failed: %s", ref.name, row["error"])
        with contextlib.suppress(OSError):
            remove_path(staged)
    keep = None
    if data is not None and cfg.run.series and status == schema.STATUS_OK:
        # only what seeds the next frame: the images and maps are not held across frames
        keep = FrameData(name=ref.name, disks=data.disks, next_track=data.next_track)
    return FrameResult(row=row, data=keep)


def _read_table(folder: Path, fname: str, table: schema.Table) -> pd.DataFrame | None:
    """A written table with its text columns as written ("" stays "", as in memory)."""
    path = folder / fname
    if not path.is_file():
        return read_table(folder, fname)    # parquet, or absent
    header = pd.read_csv(path, nrows=0).columns
    text = [c for c in header if table.kind(c) == "text"]
    na = {c: ["", "nan", "NaN"] for c in header if c not in text}
    return pd.read_csv(path, dtype={c: str for c in text}, keep_default_na=False, na_values=na)


_TABLES = (("disks", schema.DISKS_FILE), ("contacts", schema.CONTACTS_FILE),
           ("fabric", schema.FABRIC_FILE), ("curves", schema.CURVES_FILE),
           ("chains", schema.CHAINS_FILE), ("forces", schema.FORCES_FILE),
           ("balance", schema.BALANCE_FILE))


def read_frame_outputs(folder: str | Path) -> FrameData:
    """Read a finished frame's folder (``OUT/<frame name>/``) back into a FrameData.

    Tables that were written (CSV or Parquet) are read with their schema dtypes, the score
    and the frame's record (timings, skips, warnings, per-load traces) from their JSON
    files, and the overlay as an RGB array. Fields not written stay None.

    Raises
    ------
    FileNotFoundError
        When ``folder`` has no ``frame.json`` (not a finished frame).
    """
    folder = Path(folder)
    info_path = folder / schema.FRAME_FILE
    if not info_path.is_file():
        raise FileNotFoundError(f"{folder}: no {schema.FRAME_FILE} (not a finished frame)")
    info = json.loads(info_path.read_text())
    data = FrameData(name=str(info.get("frame", folder.name)))
    for field, fname in _TABLES:
        setattr(data, field, _read_table(folder, fname, schema.TABLES[field]))
    score_path = folder / schema.SCORE_FILE
    if score_path.is_file():
        data.score = json.loads(score_path.read_text())
    ov = folder / schema.OVERLAY_FILE
    if ov.is_file():
        import cv2  # only a reader of overlays needs OpenCV's PNG decoder
        img = cv2.imread(str(ov), cv2.IMREAD_COLOR)
        data.overlay = None if img is None else img[..., ::-1].copy()
    data.load_traces = info.get("loads")
    if isinstance(info.get("resolved_loads"), list) and info["resolved_loads"]:
        lt = pd.DataFrame(info["resolved_loads"])
        kind = schema.TABLES["loads"].kind
        data.loads = lt.astype({c: np.int64 if kind(c) == "int" else np.float64
                                for c in lt.columns if kind(c) in ("int", "float")})
    if isinstance(info.get("rim"), dict):
        rim = {k: float("nan") if v is None else float(v) for k, v in info["rim"].items()}
        data.rim = detect.RimFit(rim["offset"], rim["sigma"], rim["w_in"], rim["w_out"],
                                 rim["gain"], int(rim["n_disks"]),
                                 rim.get("touch", 0.0))  # older runs: no touching step
    if isinstance(info.get("contact_gap"), dict):
        data.contact_gap = contacts.GapCalibration.from_dict(info["contact_gap"])
    data.timings = dict(info.get("timings", {}))
    data.skipped = dict(info.get("skipped", {}))
    data.warnings = list(info.get("warnings", []))
    return data
