"""Per-frame loads from a CSV (``input.loads_file``): a moving indenter in one table.

Columns: ``frame`` (a frame name or glob pattern) and any ``[[loads]]`` keys (``x, y, fx, fy,
f, along`` for a point load; ``x0, y0, x1, y1, f, split`` for a segment); an empty cell is an
unset key. Each row becomes a ``[[loads]]`` entry acting on its frames (``frames = [frame]``),
checked as a config file's entry is (the same messages, naming the file and row). The rows
follow the config's own ``[[loads]]`` (their ``source`` numbers continue after them).
"""

from __future__ import annotations

import csv
import functools
import os
from pathlib import Path

from photoelastic.pipeline.config import MAX_LIST, ConfigError, LoadSpec, config_from_dict

_TEXT = {"frame", "along", "split"}


@functools.lru_cache(maxsize=4)
def _read(path: str, stamp: tuple[int, int, int]) -> tuple[LoadSpec, ...]:
    del stamp       # cached per (inode, size, mtime): read once per run, not per frame
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(f"input.loads_file: {path}: cannot read ({exc})") from None
    if len(rows) > MAX_LIST:
        raise ConfigError(f"input.loads_file: {path}: {len(rows)} rows, more than the limit "
                          f"{MAX_LIST}")
    out = []
    for n, row in enumerate(rows, start=2):      # row 1 is the header
        if not (row.get("frame") or "").strip():
            raise ConfigError(f"input.loads_file: {path}, row {n}: no frame")
        entry: dict = {"frames": [row["frame"].strip()]}
        for key, text in row.items():
            text = (text or "").strip()
            if key is None or key == "frame" or not text:
                continue
            if key in _TEXT:
                entry[key] = text
                continue
            try:
                entry[key] = float(text)
            except ValueError:
                entry[key] = text       # the check below names the key and the value
        try:
            out.extend(config_from_dict({"loads": [entry]}, source=f"{path}, row {n}").loads)
        except ConfigError as exc:
            raise ConfigError(f"input.loads_file: {exc}") from None
    return tuple(out)


def file_loads(path: str | None) -> list[LoadSpec]:
    """The ``[[loads]]`` entries of ``input.loads_file`` (none when unset)."""
    if not path:
        return []
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ConfigError(f"input.loads_file: {path}: {exc.strerror or exc}") from None
    if Path(path).is_dir():
        raise ConfigError(f"input.loads_file: {path} is a folder, not a CSV file")
    return list(_read(os.fspath(path), (st.st_ino, st.st_size, st.st_mtime_ns)))
