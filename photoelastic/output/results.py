"""A finished run read back: every frame's tables as long tables across frames.

:func:`read_results` is the notebook's view of an output folder (trackpy-style: one row per
disk per frame, a ``frame`` column, and ``time`` where a frame's time is known). It and the
report read only frame folders that resolve inside the output folder, and only the files
each frame's ``frame.json`` lists: a tampered ``summary.csv`` naming ``../elsewhere`` or a
symlink out of the folder is skipped with a warning, never read.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import warnings
from pathlib import Path
from typing import Any

import pandas as pd

from photoelastic import schema
from photoelastic.output.sinks import listed_output, read_table
from photoelastic.score.aggregate import flatten

log = logging.getLogger(__name__)

#: attribute of :class:`Results` -> the per-frame file it gathers
TABLE_FILES = {"disks": schema.DISKS_FILE, "contacts": schema.CONTACTS_FILE,
               "fabric": schema.FABRIC_FILE, "curves": schema.CURVES_FILE,
               "chains": schema.CHAINS_FILE, "forces": schema.FORCES_FILE,
               "balance": schema.BALANCE_FILE}

#: frame.json fields the readers use, with the JSON types each may have
_FIELDS: dict[str, tuple[type, ...]] = {
    "frame": (str,), "path": (str,), "status": (str,), "error": (str, type(None)),
    "outputs": (list,), "timings": (dict,), "skipped": (dict,), "warnings": (list,),
    "time": (int, float, type(None)), "resolved_loads": (list, type(None)),
}

# a time in a file name: "t=0.25s", "t0.25", "_12.5s" (seconds); a bare index is no time
_TIME_IN_NAME = re.compile(r"(?:^|[_\-\s.])(?:t=?(\d+(?:\.\d+)?)s?|(\d+(?:\.\d+)?)s)(?=$|[_\-\s.])",
                           re.IGNORECASE)


@dataclasses.dataclass
class FrameEntry:
    """A frame folder that resolved inside the output folder, with its checked frame.json."""

    name: str
    folder: Path
    info: dict[str, Any]
    time: float | None = None


@dataclasses.dataclass
class Results:
    """The tables of a finished run, long across frames.

    Every table has a ``frame`` column first (the frame's folder name) and, when any frame's
    time is known, ``time`` (seconds; NaN for frames without one) second; the other columns
    are those of :mod:`photoelastic.schema`. A table no frame wrote is empty.

    Attributes
    ----------
    frames : pandas.DataFrame
        One row per frame read: ``frame``, [``time``], ``status``, ``path``.
    summary : pandas.DataFrame
        ``summary.csv`` as written (empty when absent).
    disks, contacts, fabric, curves, chains, forces, balance : pandas.DataFrame
        The frames' tables of that name (``disks.csv`` ...).
    loads : pandas.DataFrame
        Each frame's resolved loads (``frame.json`` "resolved_loads").
    score : pandas.DataFrame
        One row per frame with a ``score.json``: its flattened metrics (``f1_w1``,
        ``skill_straight_w1``, ..., the columns ``score_*`` of summary.csv without the prefix).
    warnings : list of str
        Frames or files skipped, and why (also logged).
    """

    frames: pd.DataFrame
    summary: pd.DataFrame
    disks: pd.DataFrame
    contacts: pd.DataFrame
    fabric: pd.DataFrame
    curves: pd.DataFrame
    chains: pd.DataFrame
    forces: pd.DataFrame
    balance: pd.DataFrame
    loads: pd.DataFrame
    score: pd.DataFrame
    warnings: list[str]

    def tables(self) -> dict[str, pd.DataFrame]:
        """The per-frame tables by name (``disks``, ..., ``loads``, ``score``)."""
        return {k: getattr(self, k) for k in (*TABLE_FILES, "loads", "score")}


def read_json(path: Path) -> Any:
    """The JSON value in ``path``; None when absent or unreadable."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def inside(root: Path, path: Path) -> bool:
    """Whether ``path`` (following every symlink) lies inside the resolved folder ``root``."""
    try:
        return path.resolve().is_relative_to(root)
    except (OSError, RuntimeError):    # a symlink loop
        return False


def time_of(name: str, info: dict[str, Any]) -> float | None:
    """A frame's time in seconds: frame.json "time", else one written in the file name
    ("t=0.25s", "t0.25", "12.5s"; a bare number is an index, not a time), else None."""
    t = info.get("time")
    if isinstance(t, (int, float)) and not isinstance(t, bool):
        return float(t)
    for text in (name, Path(str(info.get("path") or "")).stem):
        m = _TIME_IN_NAME.search(text)
        if m:
            return float(m.group(1) or m.group(2))
    return None


def _field_problem(info: Any) -> str | None:
    if not isinstance(info, dict):
        return f"is a JSON {type(info).__name__}, not an object"
    for key, types in _FIELDS.items():
        if key in info and (not isinstance(info[key], types) or isinstance(info[key], bool)):
            return f"field {key!r} is a {type(info[key]).__name__}"
    for key in ("outputs", "warnings"):
        if any(not isinstance(v, str) for v in info.get(key) or []):
            return f"field {key!r} holds a non-string"
    if any(not isinstance(v, (int, float)) for v in (info.get("timings") or {}).values()):
        return "field 'timings' holds a non-number"
    return None


def _frame_names(out: Path, summary: pd.DataFrame | None) -> list[str]:
    if summary is not None and "frame" in summary:
        return [str(v) for v in summary["frame"] if isinstance(v, str) and v]
    # no summary.csv (a run killed before writing it): every subfolder with a frame.json
    return sorted(p.name for p in out.iterdir() if (p / schema.FRAME_FILE).is_file())


def frame_entries(out: str | Path, summary: pd.DataFrame | None = None
                  ) -> tuple[list[FrameEntry], list[str]]:
    """The frame folders of ``out`` that are safe to read, and a warning per skipped one.

    A frame is read when its name (from ``summary.csv``, else the subfolders holding a
    ``frame.json``) is a plain folder name, the folder resolves inside ``out`` (no symlink
    out of it), and its ``frame.json`` is an object whose fields have the types a run writes.
    """
    out = Path(out)
    root = out.resolve()
    entries, notes = [], []
    for name in _frame_names(out, summary):
        folder = out / name
        why = None
        if name in (".", "..") or any(c in name for c in "/\\\x00") or Path(name).is_absolute():
            why = "is not a plain folder name"
        elif not folder.is_dir():
            continue            # a failed frame may have no folder: nothing to read or warn
        elif not inside(root, folder):
            why = "resolves outside the output folder"
        else:
            info_path = folder / schema.FRAME_FILE
            if not info_path.exists():
                continue
            if not inside(root, info_path):
                why = f"has a {schema.FRAME_FILE} outside the output folder"
            else:
                info = read_json(info_path)
                problem = _field_problem(info)
                if problem is None:
                    entries.append(FrameEntry(name, folder, info, time_of(name, info)))
                    continue
                why = f"has an unusable {schema.FRAME_FILE} ({problem})"
        notes.append(f"frame {name!r} skipped: its folder {why}")
        log.warning(notes[-1])
    return entries, notes


def read_frame_table(entry: FrameEntry, name: str, root: Path,
                     notes: list[str] | None = None) -> pd.DataFrame | None:
    """The table ``name`` (``disks.csv`` ...) of a frame when its frame.json lists it and it
    lies inside ``root``; None otherwise (a file outside ``root`` is noted in ``notes``)."""
    if not listed_output(entry.info, name):
        return None
    for cand in (entry.folder / name, (entry.folder / name).with_suffix(".parquet")):
        if cand.exists() and not inside(root, cand):
            msg = (f"frame {entry.name!r}: {cand.name} skipped: it resolves outside the "
                   f"output folder")
            log.warning(msg)
            if notes is not None:
                notes.append(msg)
            return None
    return read_table(entry.folder, name)


def read_frame_json(entry: FrameEntry, name: str, root: Path) -> dict[str, Any] | None:
    """A JSON object file (``score.json``) of a frame, when listed, inside ``root`` and an
    object; None otherwise."""
    path = entry.folder / name
    if not listed_output(entry.info, name) or not inside(root, path):
        return None
    obj = read_json(path)
    return obj if isinstance(obj, dict) else None


def _long(parts: list[pd.DataFrame], with_time: bool, empty: pd.DataFrame) -> pd.DataFrame:
    parts = [p for p in parts if len(p)]
    if not parts:
        front = {"frame": pd.Series(dtype=object)}
        if with_time:
            front["time"] = pd.Series(dtype=float)
        return pd.concat([pd.DataFrame(front), empty], axis=1)
    with warnings.catch_warnings():
        # a column all-NaN in one frame and typed in another: the frames' union is meant
        warnings.simplefilter("ignore", FutureWarning)
        return pd.concat(parts, ignore_index=True)


def _tagged(df: pd.DataFrame, entry: FrameEntry, with_time: bool) -> pd.DataFrame:
    df = df.copy()
    df.insert(0, "frame", entry.name)
    if with_time:
        df.insert(1, "time", float("nan") if entry.time is None else entry.time)
    return df


def read_results(out: str | Path, *, tables: tuple[str, ...] | None = None,
                 max_frames: int | None = None) -> Results:
    """Read a finished run's outputs back as long tables across its frames.

    Parameters
    ----------
    out : str or Path
        The run's output folder (``photoelastic run ... -o OUT``).
    tables : tuple of str, optional
        Which of ``disks``, ``contacts``, ``fabric``, ``curves``, ``chains``, ``forces``,
        ``balance``, ``loads``, ``score`` to read (default: all); the others stay empty.
    max_frames : int, optional
        Read only the first this many frames (in summary order).

    Returns
    -------
    Results
        ``frames``, ``summary`` and each table with ``frame`` (and ``time``) columns;
        ``warnings`` lists the frames and files skipped.

    Raises
    ------
    FileNotFoundError
        When ``out`` is not a folder.

    Notes
    -----
    Only the files a frame's ``frame.json`` lists are read (an earlier run's files in the
    same folder are not this run's), and only frame folders and files that resolve inside
    ``out``. A frame's time is its ``frame.json`` "time", else one in its file name
    ("t=0.25s", "t0.25", "12.5s").

    Examples
    --------
    >>> res = read_results("OUT")                               # doctest: +SKIP
    >>> res.disks.groupby("frame")["g2"].mean()                 # doctest: +SKIP
    """
    out = Path(out)
    if not out.is_dir():
        raise FileNotFoundError(f"{out}: not an output folder")
    want = set(TABLE_FILES) | {"loads", "score"} if tables is None else set(tables)
    unknown = want - set(TABLE_FILES) - {"loads", "score"}
    if unknown:
        raise ValueError(f"read_results: unknown table {sorted(unknown)[0]!r}")
    summary = read_table(out, schema.SUMMARY_FILE, text=("frame",))
    entries, notes = frame_entries(out, summary)
    if max_frames is not None:
        entries = entries[:max_frames]
    root = out.resolve()
    with_time = any(e.time is not None for e in entries)
    parts: dict[str, list[pd.DataFrame]] = {k: [] for k in (*TABLE_FILES, "loads", "score")}
    for e in entries:
        for attr, fname in TABLE_FILES.items():
            if attr in want:
                df = read_frame_table(e, fname, root, notes)
                if df is not None:
                    parts[attr].append(_tagged(df, e, with_time))
        if "loads" in want and e.info.get("resolved_loads"):
            rows = [r for r in e.info["resolved_loads"] if isinstance(r, dict)]
            parts["loads"].append(_tagged(pd.DataFrame(rows), e, with_time))
        if "score" in want:
            sc = read_frame_json(e, schema.SCORE_FILE, root)
            if sc is not None:
                try:
                    row = flatten(sc)
                except (KeyError, TypeError, ValueError, AttributeError):
                    notes.append(f"frame {e.name!r}: score.json skipped: not a score")
                    log.warning(notes[-1])
                    continue
                parts["score"].append(_tagged(pd.DataFrame([row]), e, with_time))
    frames = pd.DataFrame({"frame": [e.name for e in entries]})
    if with_time:
        frames["time"] = [float("nan") if e.time is None else e.time for e in entries]
    frames["status"] = [str(e.info.get("status", "")) for e in entries]
    frames["path"] = [str(e.info.get("path", "")) for e in entries]
    built = {k: _long(v, with_time, schema.empty(k) if k in schema.TABLES else pd.DataFrame())
             for k, v in parts.items()}
    return Results(frames=frames, summary=summary if summary is not None else pd.DataFrame(),
                   warnings=notes, **built)
