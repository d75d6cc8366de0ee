"""Output sinks: where a frame's tables, JSON and pictures go, written atomically.

Every file is written under a temporary name in the same folder and renamed into
place, so a killed run never leaves a half-written file: a reader sees the old
file or the new one. Names are checked so nothing is ever written outside the
sink's folder.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
import pandas as pd

from photoelastic._shared.jsonsafe import jsonable


class Sink(Protocol):
    """The tiny interface a frame's outputs are written through."""

    def table(self, name: str, df: pd.DataFrame) -> str:
        """Write a table as ``name``; return the name written."""
        ...

    def json(self, name: str, obj: Any) -> str:
        """Write a JSON-able object as ``name``; return the name written."""
        ...

    def image(self, name: str, img: np.ndarray) -> str:
        """Write an (H, W) or (H, W, 3) RGB uint8 image as ``name``; return the name written."""
        ...


def _json_default(o: Any) -> Any:
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def dumps_json(obj: Any) -> str:
    """Standard JSON (NaN and inf become null), indented, UTF-8 safe."""
    return json.dumps(jsonable(obj), indent=2, default=_json_default, allow_nan=False)


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    """The process umask, read once (reading it means setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def digest(data: bytes) -> str:
    """The content hash frame.json records per output file (blake2b, 16 bytes, hex)."""
    return hashlib.blake2b(data, digest_size=16).hexdigest()


def file_digest(path: str | Path) -> str:
    """:func:`digest` of a file's bytes, read in chunks."""
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_atomic(path: str | Path, data: bytes, *, create: bool = True) -> None:
    """Write bytes to ``path`` via a temporary file in the same folder and a rename.

    The rename replaces a symlink at ``path`` by the file: nothing is written through it.
    ``create``: make the folder if missing (else a missing folder is an error).
    """
    path = Path(path)
    if create:
        path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        # mkstemp makes the file private (0600): give it the mode an ordinary open() would,
        # so the lab can read the report and tables
        if hasattr(os, "fchmod"):       # POSIX; elsewhere mkstemp's mode is the default
            os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
            # disk full said "[Errno 28] No space left on device", naming no file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


#: the characters a spreadsheet reads as the start of a formula (OWASP's CSV injection list)
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_safe(df: pd.DataFrame, columns: tuple[str, ...]) -> pd.DataFrame:
    """A copy of ``df`` whose text cells in ``columns`` that start like a formula get a
    leading single quote (a spreadsheet then shows them as text, never runs them)."""
    out = df.copy()
    for c in columns:
        if c in out:
            out[c] = [("'" + v) if isinstance(v, str) and v.startswith(FORMULA_START) else v
                      for v in out[c]]
    return out


def new_folder(parent: str | Path, prefix: str) -> Path:
    """A new empty folder ``parent/prefix<random>`` with the mode an ordinary mkdir gives;
    a symlink (or a file) at ``parent`` is removed first, never followed."""
    parent = Path(parent)
    if parent.is_symlink() or (parent.exists() and not parent.is_dir()):
        remove_path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    os.chmod(folder, 0o777 & ~_umask())   # mkdtemp's 0700 would hide the frame from the lab
    return folder


def remove_path(path: str | Path) -> None:
    """Delete a file, a symlink (the link, never its target) or a folder tree."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        path.unlink(missing_ok=True)
    else:
        shutil.rmtree(path)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


@functools.lru_cache(maxsize=1)
def _renameat2():
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    fn = _renameat2()
    if fn is None:
        return False
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def swap_in(staged: str | Path, final: str | Path) -> None:
    """Put the folder ``staged`` at ``final`` whole, replacing what was there.

    A real folder at ``final`` is exchanged atomically where the OS can (Linux), else
    renamed aside first (``final`` is then absent for an instant, never mixed); a symlink
    or a file at ``final`` is replaced, never written through. ``staged`` must be on the
    same file system (beside ``final``).
    """
    staged, final = Path(staged), Path(final)
    if final.is_dir() and not final.is_symlink() and _exchange(staged, final):
        remove_path(staged)      # now holds the old folder
        return
    if os.path.lexists(final):
        old = staged.with_name(staged.name + ".old")
        os.rename(final, old)    # a symlink is moved as the link itself
        os.rename(staged, final)
        remove_path(old)
        return
    os.rename(staged, final)


def listed_output(info: dict | None, name: str) -> bool:
    """Whether a frame.json ``info`` lists ``name`` (or its parquet twin) among the outputs
    its run wrote: files of an earlier run, or of one killed mid-frame, may lie beside them."""
    outs = set((info or {}).get("outputs", []))
    return name in outs or str(Path(name).with_suffix(".parquet")) in outs


def read_table(folder: str | Path, name: str, *, text: tuple[str, ...] = ()
               ) -> pd.DataFrame | None:
    """A table :class:`FolderSink` wrote as ``name`` (``x.csv``, or ``x.parquet`` with
    table_format parquet); None when absent or unreadable. ``text``: columns read as
    strings (csv would turn a frame named "0001" into 1)."""
    p = Path(folder) / name
    try:
        if p.is_file():
            if text:
                return pd.read_csv(p, dtype={c: str for c in text}, keep_default_na=False,
                                   na_values=[""])
            return pd.read_csv(p)
        pq = p.with_suffix(".parquet")
        if pq.is_file():
            return pd.read_parquet(pq)
    except (ImportError, OSError, ValueError, pd.errors.EmptyDataError):
        return None
    return None


def table_bytes(df: pd.DataFrame, fmt: str = "csv") -> bytes:
    """A table's bytes as written to disk: CSV, or Parquet (``fmt = "parquet"``)."""
    if fmt == "csv":
        # 9 significant digits: 6 left steps of 0.005 px at x ~ 4000 and rounded det P by
        # up to 4 (relative 1e-6); float32-exact, far below any measured error
        return df.to_csv(index=False, float_format="%.9g", lineterminator="\n").encode()
    if fmt == "parquet":
        import io
        try:
            import pyarrow  # noqa: F401  (imported only to fail here, named, not per frame)
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ValueError("output.table_format = 'parquet' needs pyarrow "
                             "(pip install 'photoelastic[parquet]')") from exc
        buf = io.BytesIO()
        df.to_parquet(buf, index=False)
        return buf.getvalue()
    raise ValueError(f"unknown table format {fmt!r}")


def png_bytes(img: np.ndarray) -> bytes:
    """PNG bytes of an RGB (H, W, 3) or grey uint8/uint16 image."""
    arr = np.asarray(img)
    if arr.ndim == 3 and arr.shape[2] == 3:
        arr = arr[..., ::-1]  # OpenCV writes BGR
    ok, buf = cv2.imencode(".png", arr)
    if not ok:  # pragma: no cover - cv2 only fails on unsupported dtypes
        raise ValueError(f"cannot encode a {arr.dtype} image of shape {arr.shape} as PNG")
    return buf.tobytes()


class FolderSink:
    """Writes into one folder; file names must be plain names (no separators, no '..')."""

    def __init__(self, folder: str | Path, *, table_format: str = "csv",
                 create: bool = True) -> None:
        self.folder = Path(folder)
        self.table_format = table_format
        self.create = create      # False: a folder deleted meanwhile is an error, not remade
        #: every file written: name -> {"size", "blake2b"} of its last write (frame.json)
        self.files: dict[str, dict[str, Any]] = {}

    def _put(self, name: str, data: bytes) -> str:
        write_atomic(self._path(name), data, create=self.create)
        self.files[name] = {"size": len(data), "blake2b": digest(data)}
        return name

    def _path(self, name: str) -> Path:
        if not name or name in {".", ".."} or "/" in name or "\\" in name or "\x00" in name:
            raise ValueError(f"refusing to write output named {name!r}")
        return self.folder / name

    def table(self, name: str, df: pd.DataFrame) -> str:
        """Write ``df`` atomically (Parquet instead of CSV with table_format parquet)."""
        if self.table_format == "parquet" and name.endswith(".csv"):
            name = name[:-4] + ".parquet"
        return self._put(name, table_bytes(df, self.table_format))

    def json(self, name: str, obj: Any) -> str:
        """Write ``obj`` atomically as JSON (non-finite floats as null)."""
        return self._put(name, dumps_json(obj).encode())

    def image(self, name: str, img: np.ndarray) -> str:
        """Write an RGB image atomically as PNG."""
        return self._put(name, png_bytes(img))

    def text(self, name: str, text: str) -> str:
        """Write ``text`` atomically as UTF-8."""
        return self._put(name, text.encode())
