"""Frame reader: image files, folders and globs to float32 particle and fringe images.

Formats are recognised by their content (magic bytes), never by the file extension:
PNG and JPEG are decoded by OpenCV, TIFF (including multi-page stacks) by tifffile,
with OpenCV as the fallback for TIFF compressions tifffile cannot decode without
``imagecodecs`` (LZW, PackBits, JPEG-in-TIFF). OpenCV returns ``None`` or a partial
image for a broken file, so every file's structure is checked before decoding
(PNG chunks up to ``IEND``, JPEG segments up to the end-of-image marker): a broken
file raises :class:`FrameError` with a one-line message naming it.

Intensities: ``uint8 / 255``, ``uint16 / 65535`` (other unsigned integers by their
maximum, signed integers by their maximum so they span [-1, 1], booleans 0/1), floats
as given, non-finite values kept. Colour images are RGB (OpenCV's BGR is reordered);
an alpha channel is ignored. The pixel grid is the stored one: EXIF orientation is
not applied, so coordinates refer to the pixels as stored in the file.

Signal layouts (configured, never guessed from names):

* ``"single"``: one image carries both signals; colour is converted to luma
  (ITU-R BT.601: 0.299 R + 0.587 G + 0.114 B); ``particle`` and ``fringe`` are the
  same array object.
* ``"channels"``: ``particle = particle_channel``, ``fringe = fringe_channel -
  crosstalk * particle`` (clipped at 0 when ``crosstalk > 0``) of a colour image. Besides
  the colour planes and luma: ``"chroma"`` (colour saturation) and ``"colourdev"`` (colour
  distance from the frame's unstressed colours, for white-light colour fringes).
* ``"paired"``: a particle file (name contains ``particle_token``) and its fringe
  partner (the token replaced by ``fringe_token``), each converted to luma. A particle
  file without its partner is listed and fails alone when loaded.

A truncated TIFF stack (a page chain tifffile cuts short, logging an error) or page (image
data past the end of the file) fails with a :class:`FrameError` too: tifffile's log
records are held back while a TIFF is read (its warnings are logged again, naming the file).
"""

from __future__ import annotations

import glob
import logging
import os
import re
import threading
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np
import tifffile
from scipy import ndimage as ndi

from . import schema

log = logging.getLogger(__name__)

LAYOUTS = ("single", "channels", "paired")
CHANNELS = ("grey", "red", "green", "blue", "chroma", "colourdev")
POLARITIES = ("dark", "bright")

# Extensions only decide which files of a folder or glob are *meant* as images (so a
# broken one fails loudly instead of vanishing); the format always comes from content.
IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".jpe", ".jfif", ".tif", ".tiff"})

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_TIFF_MAGICS = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")  # classic and BigTIFF

# A marker inside JPEG entropy-coded data: 0xFF followed by anything but a stuffed
# zero, a restart marker RST0-7 or another fill 0xFF.
_JPEG_SCAN_MARKER = re.compile(rb"\xff(?=[^\x00\xd0-\xd7\xff])")
# SOFn markers carry the frame header (precision, size, components); C4, C8, CC do not.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}

# tifffile decodes these without optional packages; others go to OpenCV (libtiff).
_TIFFFILE_CODECS = frozenset({1, 8, 32946})  # none, Adobe deflate, deflate

_LUMA = (0.299, 0.587, 0.114)
_WINDOWS_RESERVED = frozenset({"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)),
                               *(f"lpt{i}" for i in range(10))})
# Files the runner writes into the output root, next to the frame folders: a frame must
# never be named like one (summary.csv becomes summary.parquet with table_format parquet).
_RUN_LEVEL_NAMES = frozenset(n.casefold() for n in (
    schema.SUMMARY_FILE, schema.SUMMARY_FILE.rsplit(".", 1)[0] + ".parquet",
    schema.RUN_FILE, schema.REPORT_FILE))


class FrameError(ValueError):
    """An input image that cannot be listed or read (the message names the file)."""


# --------------------------------------------------------------------------------
# records
# --------------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameRef:
    """Where one frame comes from; cheap to build, no pixels.

    Attributes
    ----------
    path : Path
        Source file (the particle file in the paired layout), as found in the inputs.
    page : int
        Page within a TIFF stack (0 for single-image files).
    index : int
        Position of the frame in the whole listing (0, 1, ...).
    name : str
        Output name unique within the listing, safe as a folder name.
    pair : Path or None
        The fringe file in the paired layout, else None.
    missing_pair : Path or None
        Paired layout: the fringe file the particle file names but which was not found
        when listing (``pair`` is then None); :func:`load_frame` fails on this frame
        alone, naming the particle file and its missing partner.
    """

    path: Path
    page: int
    index: int
    name: str
    pair: Path | None = None
    missing_pair: Path | None = None


@dataclass
class Frame:
    """One decoded frame.

    Attributes
    ----------
    ref : FrameRef
    particle, fringe : (H, W) float32 arrays
        Intensities nominally in [0, 1]; non-finite values of float sources are kept.
        In the single layout both are the same array object: do not modify in place.
    polarity : {"dark", "bright"}
        Polariscope field (bright field: fringes dark on a light background). Nothing
        is inverted (the "colourdev" channel uses it to pick the unstressed colours).
    meta : dict
        JSON-ready facts about the source: ``format``, ``dtype``, ``bit_depth``,
        ``shape`` (as decoded, before channel selection), ``channels``, ``page``,
        ``layout``, ``has_nonfinite`` (particle or fringe); in the paired layout
        ``fringe_source`` holds the same facts for the fringe file.
    """

    ref: FrameRef
    particle: np.ndarray
    fringe: np.ndarray
    polarity: str
    meta: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The frame's output name (``ref.name``: the file stem, ``_p0003`` for a page)."""
        return self.ref.name


# --------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------

def natural_key(s: str) -> tuple:
    """Sort key ordering embedded numbers numerically: ``frame_2`` before ``frame_10``.

    Text runs compare case-insensitively; the original string breaks ties, so the
    order is total and deterministic (``f_02`` and ``f_2`` keep a fixed order).
    """
    s = str(s)
    parts = re.split(r"(\d+)", s)
    # re.split alternates text / digits starting with text, so the types line up.
    key = tuple(int(p) if i % 2 else p.casefold() for i, p in enumerate(parts))
    return (key, s)


def _one_line(text: object, limit: int = 300) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _fail(path: os.PathLike | str, what: str) -> FrameError:
    return FrameError(f"{_one_line(os.fspath(path))}: {_one_line(what)}")


def _missing_partner(particle: Path, partner: Path) -> FrameError:
    """The one error of a paired particle file without its fringe file."""
    return _fail(particle, f"paired layout: its fringe partner {partner.name} is missing "
                           f"(looked for it next to {particle.name})")


def _is_dir(path: Path) -> bool:
    try:
        return path.is_dir()
    except OSError as exc:  # e.g. a parent folder without search permission
        raise _fail(path, f"cannot access ({exc.strerror or exc})") from None


# tifffile reports a broken page chain (a truncated stack) only as an ERROR log record and
# returns the pages before the break. While this module reads a TIFF, the records of the
# reading thread are held back from the 'tifffile' logger and judged here: errors fail the
# file with a FrameError naming it, warnings are logged again with the file name.

class _TiffLogCatcher(logging.Filter):
    def __init__(self) -> None:
        super().__init__()
        self.active: dict[int, list[logging.LogRecord]] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        caught = self.active.get(threading.get_ident())  # filters run in the caller's thread
        if caught is None:
            return True
        caught.append(record)
        return False


_TIFF_LOG = _TiffLogCatcher()
logging.getLogger("tifffile").addFilter(_TIFF_LOG)


@contextmanager
def _tifffile_log(path: Path) -> Iterator[list[logging.LogRecord]]:
    """Hold back tifffile's records while reading ``path``; re-log its warnings."""
    tid = threading.get_ident()
    outer = _TIFF_LOG.active.get(tid)
    caught: list[logging.LogRecord] = []
    _TIFF_LOG.active[tid] = caught
    failed = True
    try:
        yield caught
        failed = False
    finally:
        if outer is None:
            _TIFF_LOG.active.pop(tid, None)
        else:
            _TIFF_LOG.active[tid] = outer
        seen = set()
        for rec in caught:
            msg = _tifffile_message(rec)
            if rec.levelno < logging.ERROR and msg not in seen:
                seen.add(msg)  # a failed read has its own error: the notes are details
                log.log(logging.DEBUG if failed else logging.WARNING, "%s: tifffile: %s",
                        path, msg)


def _tifffile_message(rec: logging.LogRecord) -> str:
    # "<tifffile.TiffPages @8> invalid page offset 12256" -> "invalid page offset 12256"
    return _one_line(re.sub(r"<tifffile\.[^>]*>\s*", "", rec.getMessage()), 160)


def _tiff_log_errors(path: Path, caught: list[logging.LogRecord], tif: tifffile.TiffFile,
                     n_pages: int | None = None) -> None:
    """Raise if tifffile reported an error (a broken page chain, corrupt tags)."""
    errors = [r for r in caught if r.levelno >= logging.ERROR]
    if not errors:
        return
    where = "" if n_pages is None else \
        f"; the page chain breaks after {n_pages} page{'s' if n_pages != 1 else ''}"
    try:
        size = f", file size {tif.filehandle.size} bytes"
    except Exception:
        size = ""
    raise _fail(path, f"truncated or corrupt TIFF (tifffile: {_tifffile_message(errors[0])}"
                      f"{where}{size})")


def _sniff(head: bytes) -> str | None:
    if head.startswith(_PNG_MAGIC):
        return "png"
    if head.startswith(_JPEG_MAGIC):
        return "jpeg"
    if head[:4] in _TIFF_MAGICS:
        return "tiff"
    return None


def _head(path: Path, n: int = 8) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(n)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except IsADirectoryError:
        raise _fail(path, "is a folder, not an image file") from None
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror or exc})") from None


def _format_of(path: Path, head: bytes) -> str:
    if not head:
        raise _fail(path, "empty file (0 bytes)")
    fmt = _sniff(head)
    if fmt is None:
        raise _fail(path, f"not a PNG, JPEG or TIFF image (content starts with {head[:8]!r})")
    return fmt


# --------------------------------------------------------------------------------
# structure checks (cheap: no decoding)
# --------------------------------------------------------------------------------

def _check_png(path: Path, buf: bytes) -> dict:
    """Walk the PNG chunks up to IEND; return IHDR facts."""
    n, pos, info = len(buf), 8, {}
    while True:
        if pos + 8 > n:
            raise _fail(path, f"truncated PNG (file ends at byte {n} before the IEND chunk)")
        length = int.from_bytes(buf[pos:pos + 4], "big")
        kind = buf[pos + 4:pos + 8]
        end = pos + 12 + length
        if end > n:
            raise _fail(path, f"truncated PNG ({kind.decode('latin-1')!r} chunk at byte {pos} "
                              f"needs {end} bytes, file has {n})")
        if pos == 8:
            if kind != b"IHDR" or length < 13:
                raise _fail(path, "corrupt PNG (first chunk is not IHDR)")
            info = {"bit_depth": buf[pos + 16], "color_type": buf[pos + 17]}
        if kind == b"IEND":
            return info
        pos = end


def _check_jpeg(path: Path, buf: bytes) -> dict:
    """Walk the JPEG segments and scans up to the EOI marker; return frame-header facts."""
    n, pos, info = len(buf), 2, {}
    truncated = "truncated JPEG (no end-of-image marker)"
    while True:
        if pos >= n:
            raise _fail(path, truncated)
        if buf[pos] != 0xFF:
            raise _fail(path, f"corrupt JPEG (expected a marker at byte {pos})")
        while pos < n and buf[pos] == 0xFF:  # fill bytes before a marker
            pos += 1
        if pos >= n:
            raise _fail(path, truncated)
        marker = buf[pos]
        pos += 1
        if marker == 0xD9:
            return info
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:  # stand-alone markers
            continue
        if pos + 2 > n:
            raise _fail(path, truncated)
        length = int.from_bytes(buf[pos:pos + 2], "big")
        if length < 2:
            raise _fail(path, f"corrupt JPEG (segment length {length} at byte {pos})")
        if pos + length > n:
            raise _fail(path, truncated)
        if marker in _JPEG_SOF and length >= 8:
            info = {"bit_depth": buf[pos + 2], "components": buf[pos + 7]}
        pos += length
        if marker == 0xDA:  # start of scan: entropy-coded data up to the next marker
            m = _JPEG_SCAN_MARKER.search(buf, pos)
            if m is None:
                raise _fail(path, truncated)
            pos = m.start()


# --------------------------------------------------------------------------------
# decoding
# --------------------------------------------------------------------------------

def _decode_cv2(path: Path, buf: bytes, fmt: str,
                flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    try:
        img = cv2.imdecode(np.frombuffer(buf, np.uint8), flags)
    except cv2.error as exc:  # e.g. an image beyond OpenCV's pixel-count limit
        raise _fail(path, f"cannot decode {fmt.upper()} (OpenCV: {_one_line(exc, 120)})") \
            from None
    if img is None:
        raise _fail(path, f"corrupt {fmt.upper()} (OpenCV could not decode it)")
    return img


def _bgr_to_rgb(img: np.ndarray) -> np.ndarray:
    """OpenCV order (B, G, R[, A]) to RGB; alpha dropped; grey passes through."""
    if img.ndim == 3:
        if img.shape[2] == 1:
            return img[:, :, 0]
        if img.shape[2] == 2:  # grey + alpha
            return img[:, :, 0]
        if img.dtype in (np.uint8, np.uint16, np.float32):  # cvtColor is ~8x faster
            return cv2.cvtColor(img, cv2.COLOR_BGR2RGB if img.shape[2] == 3
                                else cv2.COLOR_BGRA2RGB)
        return np.ascontiguousarray(img[:, :, 2::-1])
    return img


def _read_png(path: Path, buf: bytes) -> tuple[np.ndarray, dict]:
    ihdr = _check_png(path, buf)
    img = _decode_cv2(path, buf, "png")
    if ihdr.get("color_type") in (0, 4) and img.ndim == 3:
        img = img[:, :, 0]  # OpenCV expands grey + alpha to BGRA; the signal is grey
    else:
        img = _bgr_to_rgb(img)
    return img, {"format": "png", "bit_depth": int(ihdr.get("bit_depth", img.dtype.itemsize * 8))}


def _read_jpeg(path: Path, buf: bytes) -> tuple[np.ndarray, dict]:
    sof = _check_jpeg(path, buf)
    if sof.get("components") == 4:
        # CMYK / YCCK: let OpenCV convert to colour (orientation still ignored).
        img = _decode_cv2(path, buf, "jpeg", cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    else:
        img = _decode_cv2(path, buf, "jpeg")
    return _bgr_to_rgb(img), {"format": "jpeg", "bit_depth": int(sof.get("bit_depth", 8))}


def _open_tiff(path: Path) -> tifffile.TiffFile:
    try:
        return tifffile.TiffFile(path)
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except PermissionError as exc:
        raise _fail(path, f"cannot read ({exc.strerror or exc})") from None
    except IsADirectoryError:
        raise _fail(path, "is a folder, not an image file") from None
    except Exception as exc:  # tifffile raises many kinds for a broken header
        raise _fail(path, f"corrupt TIFF ({_one_line(exc, 120)})") from None


def _tiff_page_count(path: Path, tif: tifffile.TiffFile,
                     caught: list[logging.LogRecord]) -> int:
    """Pages of the IFD chain; a chain tifffile had to cut short (truncated stack) fails."""
    _tiff_log_errors(path, caught, tif)  # the first page, read on opening
    try:
        n = len(tif.pages)  # walks the whole chain
    except Exception as exc:
        raise _fail(path, f"corrupt TIFF ({_one_line(exc, 120)})") from None
    _tiff_log_errors(path, caught, tif, n)
    if n == 0:
        why = f" (tifffile: {_tifffile_message(caught[-1])})" if caught else ""
        raise _fail(path, f"truncated or corrupt TIFF (no image page{why})")
    return n


def _tiff_page_array(path: Path, tif: tifffile.TiffFile, page: int,
                     caught: list[logging.LogRecord]) -> tuple[np.ndarray, dict]:
    n = _tiff_page_count(path, tif, caught)
    if not 0 <= page < n:
        raise _fail(path, f"page {page} out of range (the TIFF has {n} page"
                          f"{'s' if n != 1 else ''})")
    try:
        p = tif.pages[page]
        size = tif.filehandle.size
        ends = [int(o) + int(c) for o, c in zip(p.dataoffsets, p.databytecounts) if c]
    except Exception as exc:
        raise _fail(path, f"corrupt TIFF (page {page}: {_one_line(exc, 120)})") from None
    _tiff_log_errors(path, caught, tif)
    if ends and max(ends) > size:
        raise _fail(path, f"truncated TIFF (page {page}: its image data ends at byte "
                          f"{max(ends)}, the file has {size} bytes)")
    photometric = int(p.photometric)
    info = {"format": "tiff", "bit_depth": int(p.bitspersample)}
    if int(p.compression) not in _TIFFFILE_CODECS:
        return _tiff_page_cv2(path, page, photometric), info
    try:
        img = p.asarray()
    except Exception as exc:  # short reads (truncation), zlib errors, ...
        raise _fail(path, f"truncated or corrupt TIFF (page {page}: {_one_line(exc, 120)})") \
            from None
    _tiff_log_errors(path, caught, tif)
    if p.samplesperpixel > 1 and int(p.planarconfig) == 2 and img.ndim == 3:
        img = np.moveaxis(img, 0, -1)  # separate planes (S, H, W) -> (H, W, S)
    if img.ndim == 3 and img.shape[-1] == 1:
        img = img[:, :, 0]
    if photometric == 3 and p.colormap is not None and img.ndim == 2:
        img = np.ascontiguousarray(np.asarray(p.colormap).T[img])  # palette -> 16-bit RGB
        info["bit_depth"] = 16
    elif photometric in (0, 1):
        if img.ndim == 3:
            img = img[:, :, 0]  # grey with extra samples (alpha)
        if photometric == 0 and img.dtype.kind in "ub":  # min-is-white: 0 means white
            img = (np.iinfo(img.dtype).max - img) if img.dtype.kind == "u" else ~img
    elif photometric == 2:
        if img.ndim == 3 and img.shape[-1] > 3:
            img = img[:, :, :3]  # RGB + extra samples (alpha)
    else:
        raise _fail(path, "unsupported TIFF photometric interpretation "
                          f"{getattr(p.photometric, 'name', p.photometric)}")
    if img.ndim not in (2, 3):
        raise _fail(path, f"unsupported TIFF page shape {img.shape}")
    return img, info


def _tiff_page_cv2(path: Path, page: int, photometric: int) -> np.ndarray:
    try:
        ok, mats = cv2.imreadmulti(os.fspath(path), start=page, count=1,
                                   flags=cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise _fail(path, f"corrupt TIFF (OpenCV: {_one_line(exc, 120)})") from None
    if not ok or not mats or mats[0] is None:
        raise _fail(path, f"truncated or corrupt TIFF (OpenCV could not decode page {page})")
    img = mats[0]
    if photometric in (0, 1) and img.ndim == 3:
        return img[:, :, 0]
    return _bgr_to_rgb(img)


def _read(path: Path, page: int | None) -> tuple[np.ndarray, dict]:
    """Decode one image: (native array, HxW or HxWx3 RGB; facts)."""
    path = Path(path)
    if _is_dir(path):
        raise _fail(path, "is a folder, not an image file")
    try:
        head = _head(path, 8)
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror or exc})") from None
    fmt = _format_of(path, head)
    if fmt == "tiff":
        with _tifffile_log(path) as caught, _open_tiff(path) as tif:
            img, info = _tiff_page_array(path, tif, 0 if page is None else int(page), caught)
    else:
        if page not in (None, 0):
            raise _fail(path, f"page {page} out of range (a {fmt.upper()} has 1 page)")
        buf = _read_bytes(path)
        img, info = _read_png(path, buf) if fmt == "png" else _read_jpeg(path, buf)
    if img.size == 0:
        raise _fail(path, f"image has no pixels (shape {img.shape})")
    if img.dtype.kind not in "buif":
        raise _fail(path, f"unsupported sample type {img.dtype}")
    return img, info


def read_image(path: os.PathLike | str, *, page: int | None = None) -> np.ndarray:
    """Decode one image in its native dtype.

    Parameters
    ----------
    path : path-like
        PNG, JPEG or TIFF file; the format is recognised by content, not extension.
    page : int, optional
        Page of a TIFF stack (default: the first). Must be None or 0 for PNG/JPEG.

    Returns
    -------
    (H, W) or (H, W, 3) array, native dtype (uint8, uint16, float32, ...), colour in
    RGB order, alpha dropped.

    Raises
    ------
    FrameError
        Missing, empty, truncated, corrupt or non-image file; page out of range.
    """
    return _read(Path(path), page)[0]


def count_pages(path: os.PathLike | str) -> int:
    """Number of pages (IFDs) of a TIFF; 1 for PNG and JPEG (which are not decoded).

    Raises
    ------
    FrameError
        Missing, unreadable, empty or non-image file, a TIFF whose header cannot be
        parsed, or a stack whose page chain is broken (truncated: tifffile would
        silently return only the pages before the break).
    """
    path = Path(path)
    if _is_dir(path):
        raise _fail(path, "is a folder, not an image file")
    try:
        head = _head(path, 8)
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror or exc})") from None
    if _format_of(path, head) != "tiff":
        return 1
    with _tifffile_log(path) as caught, _open_tiff(path) as tif:
        return _tiff_page_count(path, tif, caught)


# --------------------------------------------------------------------------------
# intensities and signals
# --------------------------------------------------------------------------------

def _scale(dt: np.dtype) -> float:
    """Divisor taking native samples to nominal [0, 1] (1 for floats and booleans)."""
    if dt.kind in "ui":
        return float(np.iinfo(dt).max)
    if dt.kind in "fb":
        return 1.0
    raise ValueError(f"unsupported sample type {dt}")


def to_float(img: np.ndarray) -> np.ndarray:
    """Native intensities to float32: uint8 / 255, uint16 / 65535, floats as given.

    Other unsigned integers are divided by their maximum, signed integers by their
    maximum (range [-1, 1]), booleans give 0 / 1. Shape is kept.
    """
    dt = img.dtype
    scale = _scale(dt)
    if dt.kind == "f":
        return img.astype(np.float32, copy=False)
    if dt.itemsize >= 4:
        # float64 keeps 32-bit integers exact before the single rounding to float32
        return (img.astype(np.float64) / scale).astype(np.float32)
    out = img.astype(np.float32)
    if scale != 1.0:
        out /= np.float32(scale)
    return out


def _grey(img: np.ndarray) -> np.ndarray:
    """Native (H, W) or (H, W, 3) RGB image to (H, W) float32 grey (luma for colour)."""
    if img.ndim == 2:
        return to_float(img)
    if img.dtype == np.uint8 or img.dtype == np.uint16:
        # One fused weighted sum with the intensity scale folded into the weights.
        weights = np.array([_LUMA], dtype=np.float64) / _scale(img.dtype)
        return cv2.transform(img.astype(np.float32), weights)
    return luma(to_float(img))


def luma(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) float RGB to (H, W) float32 luma, 0.299 R + 0.587 G + 0.114 B.

    ITU-R BT.601 weights, as OpenCV's RGB2GRAY. A (H, W) input is returned as
    float32. Non-finite values propagate.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim == 2:
        return rgb.astype(np.float32, copy=False)
    return cv2.transform(np.ascontiguousarray(rgb, dtype=np.float32),
                         np.array([_LUMA], dtype=np.float64))


#: colour histogram of :func:`colour_deviation`: bins per RGB axis, and the least share
#: of the frame's pixels a colour mode must hold (within +-2 bins) to count as unstressed.
#: Unloaded disks and the back-light hold several per cent each (brightfield-box: 12 % and
#: 6 %); a stressed region's colours run through the isochromatic sequence, each band a
#: small share (<= 2 % in tests/test_frames.py's scene, where one stressed disk covers a
#: sixth of the frame)
COLOUR_BINS = 32
COLOUR_MIN_SHARE = 0.03
#: bright field: modes darker (luma) than this fraction of the brightest are dark fringes
DARK_MODE_FRACTION = 0.2


def unstressed_colours(rgb: np.ndarray, *, polarity: str = "bright", bins: int = COLOUR_BINS,
                       min_share: float = COLOUR_MIN_SHARE) -> np.ndarray:
    """The dominant colours of a frame: the modes of its colour histogram.

    Unstressed material (unloaded disks, the back-light, a painted-out region) shows one
    colour each, up to noise and texture, so each makes a sharp mode of the RGB
    histogram; stressed regions spread over the isochromatic colour sequence and make
    none. A mode is a local maximum of the histogram (``bins`` per axis, smoothed by a
    1-bin Gaussian) within the 5-bin cube around it, and that cube must hold at least
    ``min_share`` of the finite pixels; the mode's colour is the mean of those pixels.

    Dark fringes gather near black whatever their hue, so they can make a mode too: in
    bright field unstressed material transmits, and a mode darker (luma) than
    ``DARK_MODE_FRACTION`` of the brightest mode is extinction (a dark fringe, an opaque
    object), not an unstressed colour; in dark field the unstressed colour is the
    extinction itself, the darkest mode.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1]; non-finite pixels are
        left out.
    polarity : "bright" or "dark" polariscope field (see above).
    bins : histogram bins per axis over [0, 1].
    min_share : least fraction of the pixels in a mode's 5-bin cube.

    Returns
    -------
    (K, 3) float64 array of colours, the most populous first; K >= 1 (the whole frame's
    median colour when no mode qualifies, or an empty (0, 3) array without finite pixels).
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"unstressed_colours needs an (H, W, 3) RGB image, got {rgb.shape}")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity: {polarity!r} is not one of {', '.join(POLARITIES)}")
    px = rgb[:, :, :3].reshape(-1, 3)
    px = px[np.isfinite(px).all(axis=1)]
    if len(px) == 0:
        return np.zeros((0, 3))
    idx = np.clip((px * bins).astype(np.int64), 0, bins - 1)
    flat = (idx[:, 0] * bins + idx[:, 1]) * bins + idx[:, 2]
    hist = np.bincount(flat, minlength=bins ** 3).reshape(bins, bins, bins).astype(np.float64)
    smooth = ndi.gaussian_filter(hist, 1.0, mode="constant")
    # a 5-bin cube: modes closer than ~2 bins (0.06 of the range) are one colour
    peaks = np.argwhere((smooth == ndi.maximum_filter(smooth, size=5, mode="constant"))
                        & (smooth > 0))
    mass = ndi.uniform_filter(hist, size=5, mode="constant") * 125.0
    share = mass[tuple(peaks.T)] / len(px)
    keep = peaks[share >= min_share]
    order = np.argsort(-mass[tuple(keep.T)], kind="stable")
    colours = []
    for b in keep[order]:
        near = np.all(np.abs(idx - b) <= 2, axis=1)
        colours.append(px[near].mean(axis=0, dtype=np.float64))
    if not colours:
        return np.median(px, axis=0).astype(np.float64)[None, :]
    colours = np.array(colours)
    lum = colours @ np.array(_LUMA)
    if polarity == "dark":
        return colours[[int(np.argmin(lum))]]
    return colours[lum >= DARK_MODE_FRACTION * lum.max()]


def colour_deviation(rgb: np.ndarray, colours: np.ndarray | None = None, *,
                     polarity: str = "bright") -> np.ndarray:
    """Per pixel, the RGB distance to the nearest unstressed colour of the frame.

    A white-light polariscope shows stress as a change of colour away from the
    unstressed one (dark bands and the isochromatic colour sequence in bright field,
    light in dark field), whatever the hue: the distance turns that into a
    monochromatic dark-field fringe signal (unstressed disks and the background ~0,
    stressed regions bright) for :func:`photoelastic.contacts.find_contacts`.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1].
    colours : (K, 3) reference colours; default :func:`unstressed_colours` of ``rgb``.
    polarity : polariscope field, for :func:`unstressed_colours`.

    Returns
    -------
    (H, W) float32: Euclidean RGB distance / sqrt(3), in [0, 1] for inputs in [0, 1];
    NaN where a pixel is not finite.
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"colour_deviation needs an (H, W, 3) RGB image, got {rgb.shape}")
    ref = (unstressed_colours(rgb, polarity=polarity) if colours is None
           else np.asarray(colours, np.float64))
    if ref.ndim != 2 or ref.shape[1] != 3:
        raise ValueError(f"colours must be a (K, 3) array, got shape {ref.shape}")
    if len(ref) == 0:
        return np.full(rgb.shape[:2], np.nan, dtype=np.float32)
    out = np.full(rgb.shape[:2], np.inf, dtype=np.float32)
    for c in ref.astype(np.float32):
        d = rgb[:, :, :3] - c
        out = np.minimum(out, np.sqrt(np.einsum("ijk,ijk->ij", d, d)))
    out[~np.isfinite(rgb[:, :, :3]).all(axis=2)] = np.nan
    return out / np.float32(np.sqrt(3.0))


def _channel(img: np.ndarray, name: str, polarity: str = "dark") -> np.ndarray:
    """One named channel of a native (H, W, 3) RGB image as (H, W) float32."""
    if name == "grey":
        return _grey(img)
    if name == "colourdev":
        return colour_deviation(to_float(img[:, :, :3]), polarity=polarity)
    if name == "chroma":  # colour saturation: coloured disks on a neutral back-light
        f = to_float(img[:, :, :3])
        return (f.max(axis=2) - f.min(axis=2)).astype(np.float32)
    return to_float(img[:, :, CHANNELS.index(name) - 1])


def _facts(img: np.ndarray, info: dict) -> dict:
    return {"format": info["format"], "dtype": str(img.dtype), "bit_depth": info["bit_depth"],
            "shape": [int(s) for s in img.shape],
            "channels": 1 if img.ndim == 2 else int(img.shape[2])}


def _check_options(layout: str, particle_channel: str, fringe_channel: str,
                   crosstalk: float, polarity: str) -> None:
    if layout not in LAYOUTS:
        raise ValueError(f"layout: {layout!r} is not one of {', '.join(LAYOUTS)}")
    for key, val in (("particle_channel", particle_channel), ("fringe_channel", fringe_channel)):
        if val not in CHANNELS:
            raise ValueError(f"{key}: {val!r} is not one of {', '.join(CHANNELS)}")
    if not 0.0 <= float(crosstalk) <= 1.0:
        raise ValueError(f"crosstalk: {crosstalk!r} is outside [0, 1]")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity: {polarity!r} is not one of {', '.join(POLARITIES)}")


def load_frame(ref: FrameRef, *, layout: str = "single", particle_channel: str = "red",
               fringe_channel: str = "green", crosstalk: float = 0.0, polarity: str = "dark",
               **ignored) -> Frame:
    """Decode one listed frame into float32 particle and fringe images.

    Parameters
    ----------
    ref : FrameRef
        From :func:`list_frames`.
    layout : {"single", "channels", "paired"}
        How the two signals are stored (see the module docstring).
    particle_channel, fringe_channel : {"grey", "red", "green", "blue", "chroma", "colourdev"}
        Channels of a colour image (layout "channels"); "grey" is the luma, "chroma" the
        colour saturation max(R, G, B) - min(R, G, B) (coloured disks on a white light),
        "colourdev" the colour distance from the frame's unstressed colours
        (:func:`colour_deviation`: white-light colour fringes as a dark-field signal,
        stress bright whatever the polariscope).
    crosstalk : float in [0, 1]
        Layout "channels": fraction of the particle channel subtracted from the
        fringe channel; the result is clipped at 0.
    polarity : {"dark", "bright"}
        Stored on the frame; nothing is inverted. The "colourdev" channel uses it to
        tell unstressed colours from dark fringes (:func:`unstressed_colours`).
    **ignored
        Other input options (so the caller can pass a whole options mapping).

    Returns
    -------
    Frame
        ``particle`` and ``fringe`` are (H, W) float32, intensities nominally in [0, 1].

    Raises
    ------
    FrameError
        Unreadable file, a grey image in the channels layout, a paired frame without
        a partner or with a partner of another shape.
    ValueError
        An option outside its allowed values.
    """
    _check_options(layout, particle_channel, fringe_channel, crosstalk, polarity)
    img, info = _read(ref.path, ref.page)
    meta = _facts(img, info)
    meta.update(page=int(ref.page), layout=layout)
    pair_img = None
    if layout == "single":
        particle = fringe = _grey(img)
    elif layout == "channels":
        if img.ndim != 3:
            raise _fail(ref.path, "grey image, but layout 'channels' needs a colour image "
                                  "(use layout 'single' for grey frames)")
        particle = _channel(img, particle_channel, polarity)
        fringe = _channel(img, fringe_channel, polarity)
        if crosstalk > 0:
            # np.maximum keeps NaN, so non-finite pixels stay visible to the stages
            fringe = np.maximum(fringe - np.float32(crosstalk) * particle, np.float32(0))
    else:
        if ref.pair is None:
            if ref.missing_pair is not None:
                raise _missing_partner(Path(ref.path), Path(ref.missing_pair))
            raise _fail(ref.path, "layout 'paired' but the frame has no fringe partner "
                                  "(list it with layout='paired')")
        if not os.path.lexists(ref.pair):  # removed since listing: the same error
            raise _missing_partner(Path(ref.path), Path(ref.pair))
        particle = _grey(img)
        pair_img, pair_info = _read(ref.pair, ref.page)
        fringe = _grey(pair_img)
        meta["fringe_source"] = _facts(pair_img, pair_info)
        if fringe.shape != particle.shape:
            raise _fail(ref.path, f"image is {particle.shape[0]}x{particle.shape[1]} px (rows x "
                                  f"columns) but its fringe partner {ref.pair.name} is "
                                  f"{fringe.shape[0]}x{fringe.shape[1]} px")
    # Integer sources are finite by construction; only float sources need the scan.
    float_src = img.dtype.kind == "f" or (pair_img is not None and pair_img.dtype.kind == "f")
    arrays = (particle,) if fringe is particle else (particle, fringe)
    meta["has_nonfinite"] = bool(float_src and not all(np.isfinite(a).all() for a in arrays))
    return Frame(ref=ref, particle=particle, fringe=fringe, polarity=polarity, meta=meta)


# --------------------------------------------------------------------------------
# listing
# --------------------------------------------------------------------------------

def _looks_like_image(path: Path) -> bool:
    """Folder/glob member test: image content, or an image extension (so a broken
    image is listed and fails in its own frame instead of being skipped silently)."""
    if path.name.startswith("."):  # hidden files, macOS "._x.jpg" resource forks
        return False
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return True
    try:
        return _sniff(_head(path, 8)) is not None
    except OSError:
        return False


def _has_magic(s: str) -> bool:
    return any(c in s for c in "*?[")


def _expand(item: os.PathLike | str) -> list[Path]:
    text = os.fspath(item)
    path = Path(text)
    try:
        is_dir = path.is_dir()
        exists = is_dir or path.exists()
    except OSError as exc:  # e.g. a parent folder without search permission
        raise _fail(text, f"cannot access ({exc.strerror or exc})") from None
    if is_dir:
        try:
            found = [p for p in path.iterdir() if p.is_file() and _looks_like_image(p)]
        except OSError as exc:  # an unreadable folder, or entries it cannot stat
            raise _fail(path, f"cannot read the folder ({exc.strerror or exc})") from None
        if not found:
            raise _fail(path, "folder contains no image files")
        return found
    if exists:
        return [path]  # an explicit file is always listed; decoding decides later
    if _has_magic(text):
        hits = [Path(h) for h in glob.glob(text, recursive=True)]
        found = []
        for p in hits:
            try:
                if p.is_file() and _looks_like_image(p):
                    found.append(p)
            except OSError as exc:
                raise _fail(p, f"cannot access ({exc.strerror or exc})") from None
        if not found:
            raise _fail(text, "pattern matches no image files")
        return found
    raise _fail(text, "no such file or folder")


def _safe_name(text: str) -> str:
    """Readable, portable folder name: keeps letters, digits, '.', '-', '+', '_'.

    Windows device names (``con``, ``nul.txt``) and the run-level files of the output
    root (``summary.csv``, ``summary.parquet``, ``run.json``, ``report.html``, in any
    case) get a trailing ``_``, so a frame folder never takes one's place.
    """
    name = re.sub(r"[^\w.+-]+", "_", text, flags=re.UNICODE).strip("._ ")
    name = name or "frame"
    if (name.split(".")[0].casefold() in _WINDOWS_RESERVED
            or name.casefold() in _RUN_LEVEL_NAMES):
        name += "_"
    return name


def _unique_names(bases: list[str], parents: list[str]) -> list[str]:
    """Disambiguate equal names (case-insensitively, for case-insensitive file
    systems): with the parent folder name when that separates the group, else a
    numeric suffix ``_2``, ``_3`` in listing order."""
    names = list(bases)
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        groups.setdefault(n.casefold(), []).append(i)
    for idx in groups.values():
        if len(idx) > 1:
            pars = [parents[i].casefold() for i in idx]
            if all(pars) and len(set(pars)) == len(pars):
                for i in idx:
                    names[i] = _safe_name(f"{parents[i]}_{bases[i]}")
    taken = Counter(n.casefold() for n in names)
    seen: set[str] = set()
    for i, n in enumerate(names):
        if n.casefold() in seen:
            k = 2
            while f"{n}_{k}".casefold() in taken or f"{n}_{k}".casefold() in seen:
                k += 1
            n = f"{n}_{k}"
            names[i] = n
        seen.add(n.casefold())
    return names


def _pair_up(paths: list[Path], particle_token: str, fringe_token: str
             ) -> list[tuple[Path, Path, bool]]:
    """(particle, fringe partner, partner found) per particle file."""
    if not particle_token or not fringe_token or particle_token == fringe_token:
        raise ValueError(f"paired layout needs two different non-empty tokens, got "
                         f"particle_token={particle_token!r}, fringe_token={fringe_token!r}")
    pairs, used = [], set()
    for p in paths:
        if particle_token not in p.name:
            continue
        head, _, tail = p.name.rpartition(particle_token)
        partner = p.with_name(head + fringe_token + tail)
        # A missing partner fails this frame alone (in load_frame), not the listing.
        found = os.path.isfile(partner)
        pairs.append((p, partner, found))
        if found:
            used.add(partner.resolve())
    for p in paths:
        if particle_token not in p.name and p.resolve() not in used:
            log.warning("%s: ignored in the paired layout: no particle image names it as "
                        "its partner (particle names contain %r)", p, particle_token)
    if not pairs:
        raise FrameError(f"paired layout: no input file name contains the particle token "
                         f"{particle_token!r}")
    return pairs


def _collect(inputs) -> list[Path]:
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    items = list(inputs)
    if not items:
        raise FrameError("no inputs given")
    paths, seen = [], set()
    for item in items:
        for p in _expand(item):
            key = p.resolve()
            if key not in seen:
                seen.add(key)
                paths.append(p)
    paths.sort(key=lambda p: natural_key(os.fspath(p)))
    return paths


def _pages(path: Path) -> int:
    # A broken file is listed once and fails in load_frame, not the whole listing.
    try:
        return max(1, count_pages(path))
    except FrameError as exc:
        log.debug("page count failed, listing one page: %s", exc)
        return 1


def list_frames(inputs: Iterable[os.PathLike | str] | os.PathLike | str, *,
                layout: str = "single", particle_token: str = "_unpol",
                fringe_token: str = "_pol", **ignored) -> list[FrameRef]:
    """List the frames of files, folders (non-recursive) and glob patterns.

    Files are sorted naturally by path and duplicates (same resolved file) removed.
    A folder or glob contributes only files that are images by content or by image
    extension (hidden files skipped), so a scene's ``truth/`` subfolder and its CSV /
    JSON files are ignored. Each TIFF page is a frame. No pixel data is decoded.

    Parameters
    ----------
    inputs : path-like or iterable of path-like
        Files, folders and glob patterns (``**`` recursive globs allowed).
    layout : {"single", "channels", "paired"}
        In the paired layout only particle files (name contains ``particle_token``)
        are frames, each with ``pair`` = the file whose name has the token replaced by
        ``fringe_token`` (searched on disk next to it); other files are skipped with a
        logged warning. A particle file whose partner is missing is still listed
        (``pair`` None, ``missing_pair`` the file looked for) and fails alone in
        :func:`load_frame`.
    particle_token, fringe_token : str
        Paired layout tokens.
    **ignored
        Other input options (so the caller can pass a whole options mapping).

    Returns
    -------
    list of FrameRef, ``index`` 0..N-1 in listing order, unique ``name`` per frame:
    the file stem, ``stem_p0003`` for page 3 of a multi-page TIFF, prefixed with the
    parent folder name (or suffixed ``_2``...) when stems collide.

    Raises
    ------
    FrameError
        An input matching nothing or that cannot be read (an unreadable folder); in the
        paired layout, no particle file at all.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout: {layout!r} is not one of {', '.join(LAYOUTS)}")
    paths = _collect(inputs)
    if layout == "paired":
        pairs: list[tuple[Path, Path | None, bool]] = list(_pair_up(paths, particle_token,
                                                                    fringe_token))
    else:
        pairs = [(p, None, True) for p in paths]
    entries = []
    for path, partner, found in pairs:
        n = _pages(path)
        for page in range(n):
            base = _safe_name(path.stem) + (f"_p{page:04d}" if n > 1 else "")
            entries.append((path, page, partner, found, base))
    names = _unique_names([e[4] for e in entries], [_safe_name(e[0].parent.name)
                                                    if e[0].parent.name else "" for e in entries])
    return [FrameRef(path=p, page=page, index=i, name=names[i],
                     pair=partner if found else None,
                     missing_pair=None if found else partner)
            for i, (p, page, partner, found, _) in enumerate(entries)]


def iter_frames(inputs, **input_options) -> Iterator[Frame]:
    """List and load frames one by one (convenience for library users).

    Takes the input options of :func:`list_frames` and :func:`load_frame` as keywords.
    A broken file raises :class:`FrameError` when its frame is reached; to skip bad
    frames, call :func:`list_frames` and :func:`load_frame` yourself.
    """
    for ref in list_frames(inputs, **input_options):
        yield load_frame(ref, **input_options)


__all__ = ["FrameError", "FrameRef", "Frame", "natural_key", "read_image", "count_pages",
           "to_float", "luma", "unstressed_colours", "colour_deviation", "list_frames",
           "load_frame", "iter_frames", "LAYOUTS", "CHANNELS", "POLARITIES", "IMAGE_SUFFIXES"]
