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
  the colour planes and luma: ``"chroma"`` (colour saturation), ``"backlight"`` (colour
  distance from the back-light, for bright-field disks plain or covered in fringes) and
  ``"colourdev"`` (colour distance from the frame's unstressed colours, for white-light
  colour fringes).
* ``"paired"``: a particle file (name contains ``particle_token``) and its fringe
  partner (the token replaced by ``fringe_token``), each converted to luma. A particle
  file without its partner is listed and fails alone when loaded.

A truncated TIFF stack (a page chain tifffile cuts short, logging an error) or page (image
data past the end of the file) fails with a :class:`FrameError` too: tifffile's log
records are held back while a TIFF is read (its warnings are logged again, naming the file).
"""

from __future__ import annotations

import logging
import os
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import cast

import cv2
import numpy as np
import tifffile

from photoelastic import schema
from photoelastic.io.native import native_messages
from photoelastic.io.video import is_video, read_video_frame, video_frame_count

log = logging.getLogger(__name__)


LAYOUTS = ("single", "channels", "paired")


CHANNELS = ("grey", "red", "green", "blue", "chroma", "colourdev", "backlight")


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


#: the largest image decoded by default, pixels (width x height): the header is read first, so
#: a small file that claims a huge image (a 109 KB PNG drove memory to 4.5 GB) fails at once
MAX_PIXELS = 200_000_000


class FrameError(ValueError):
    """An input image that cannot be listed or read (the message names the file)."""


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
    if is_video(head):
        return "video"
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
        # what kind of file, never its bytes: a link to a private file must not leak
        # them into summary.csv, run.json and the report
        kind = "text" if all(32 <= b < 127 or b in b"\t\r\n" for b in head) else "binary"
        raise _fail(path, f"not a PNG, JPEG or TIFF image or a video ({kind} content)")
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
            info = {"bit_depth": buf[pos + 16], "color_type": buf[pos + 17],
                    "width": int.from_bytes(buf[pos + 8:pos + 12], "big"),
                    "height": int.from_bytes(buf[pos + 12:pos + 16], "big")}
        if kind == b"IEND":
            return info
        pos = end


def _check_jpeg(path: Path, buf: bytes) -> dict:
    """Walk the JPEG segments and scans up to the EOI marker; return frame-header facts."""
    info: dict[str, int]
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
        if marker in _JPEG_SOF and length >= 8 and not info:
            info = {"bit_depth": buf[pos + 2], "components": buf[pos + 7],
                    "height": int.from_bytes(buf[pos + 3:pos + 5], "big"),
                    "width": int.from_bytes(buf[pos + 5:pos + 7], "big")}
        pos += length
        if marker == 0xDA:  # start of scan: entropy-coded data up to the next marker
            m = _JPEG_SCAN_MARKER.search(buf, pos)
            if m is None:
                raise _fail(path, truncated)
            pos = m.start()


# --------------------------------------------------------------------------------
# decoding
# --------------------------------------------------------------------------------

def _check_size(path: Path, width: int, height: int, max_pixels: int) -> None:
    """Refuse, before decoding, an image above the pixel-count limit."""
    if width * height > max_pixels:
        raise _fail(path, f"image is {width}x{height} px ({width * height / 1e6:.0f} MP), "
                          f"above the limit of {max_pixels / 1e6:g} MP (input.max_pixels)")


def _decode_cv2(path: Path, buf: bytes, fmt: str, flags: int = cv2.IMREAD_UNCHANGED,
                messages: list[str] | None = None) -> np.ndarray:
    try:
        with native_messages() as said:
            img = cv2.imdecode(np.frombuffer(buf, np.uint8), flags)
        if messages is not None:
            messages.extend(said)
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


def _read_png(path: Path, buf: bytes, max_pixels: int) -> tuple[np.ndarray, dict]:
    ihdr = _check_png(path, buf)
    _check_size(path, ihdr.get("width", 0), ihdr.get("height", 0), max_pixels)
    said: list[str] = []
    img = _decode_cv2(path, buf, "png", messages=said)
    if ihdr.get("color_type") in (0, 4) and img.ndim == 3:
        img = img[:, :, 0]  # OpenCV expands grey + alpha to BGRA; the signal is grey
    else:
        img = _bgr_to_rgb(img)
    return img, {"format": "png", "bit_depth": int(ihdr.get("bit_depth", img.dtype.itemsize * 8)),
                 "decoder_warnings": said}


def _read_jpeg(path: Path, buf: bytes, max_pixels: int) -> tuple[np.ndarray, dict]:
    sof = _check_jpeg(path, buf)
    _check_size(path, sof.get("width", 0), sof.get("height", 0), max_pixels)
    said: list[str] = []
    if sof.get("components") == 4:
        # CMYK / YCCK: let OpenCV convert to colour (orientation still ignored).
        img = _decode_cv2(path, buf, "jpeg", cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION,
                          messages=said)
    else:
        img = _decode_cv2(path, buf, "jpeg", messages=said)
    return _bgr_to_rgb(img), {"format": "jpeg", "bit_depth": int(sof.get("bit_depth", 8)),
                              "decoder_warnings": said}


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
                     caught: list[logging.LogRecord], max_pixels: int = MAX_PIXELS
                     ) -> tuple[np.ndarray, dict]:
    n = _tiff_page_count(path, tif, caught)
    if not 0 <= page < n:
        raise _fail(path, f"page {page} out of range (the TIFF has {n} page"
                          f"{'s' if n != 1 else ''})")
    try:
        # TiffPage for plain files; virtual TiffFrames (ScanImage/LSM/NDPI) fail below as before
        p = cast(tifffile.TiffPage, tif.pages[page])
        size = tif.filehandle.size
        ends = [int(o) + int(c) for o, c in zip(p.dataoffsets, p.databytecounts) if c]
    except Exception as exc:
        raise _fail(path, f"corrupt TIFF (page {page}: {_one_line(exc, 120)})") from None
    _tiff_log_errors(path, caught, tif)
    if ends and max(ends) > size:
        raise _fail(path, f"truncated TIFF (page {page}: its image data ends at byte "
                          f"{max(ends)}, the file has {size} bytes)")
    _check_size(path, int(p.imagewidth), int(p.imagelength) * max(1, int(p.imagedepth)),
                max_pixels)
    photometric = int(p.photometric)
    info = {"format": "tiff", "bit_depth": int(p.bitspersample)}
    if int(p.compression) not in _TIFFFILE_CODECS:
        said: list[str] = []
        info["decoder_warnings"] = said
        return _tiff_page_cv2(path, page, photometric, said), info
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


def _tiff_page_cv2(path: Path, page: int, photometric: int, said: list[str]) -> np.ndarray:
    try:
        with native_messages() as lines:
            ok, mats = cv2.imreadmulti(os.fspath(path), start=page, count=1,
                                       flags=cv2.IMREAD_UNCHANGED)
        said.extend(lines)
    except cv2.error as exc:
        raise _fail(path, f"corrupt TIFF (OpenCV: {_one_line(exc, 120)})") from None
    if not ok or not mats or mats[0] is None:
        raise _fail(path, f"truncated or corrupt TIFF (OpenCV could not decode page {page})")
    img = mats[0]
    if photometric in (0, 1) and img.ndim == 3:
        return img[:, :, 0]
    return _bgr_to_rgb(img)


def _file_head(path: Path) -> bytes:
    """The first 12 bytes of an image file (a video's container needs 12); FrameError
    naming a folder, a missing or an unreadable file."""
    if _is_dir(path):
        raise _fail(path, "is a folder, not an image file")
    try:
        return _head(path, 12)
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"cannot read ({exc.strerror or exc})") from None


def _read(path: Path, page: int | None, max_pixels: int = MAX_PIXELS
          ) -> tuple[np.ndarray, dict]:
    """Decode one image: (native array, HxW or HxWx3 RGB; facts)."""
    path = Path(path)
    head = _file_head(path)
    fmt = _format_of(path, head)
    if fmt == "video":
        img, info = read_video_frame(path, page, max_pixels, _fail)
    elif fmt == "tiff":
        with _tifffile_log(path) as caught, _open_tiff(path) as tif:
            img, info = _tiff_page_array(path, tif, 0 if page is None else int(page), caught,
                                         max_pixels)
    else:
        if page not in (None, 0):
            raise _fail(path, f"page {page} out of range (a {fmt.upper()} has 1 page)")
        buf = _read_bytes(path)
        img, info = (_read_png if fmt == "png" else _read_jpeg)(path, buf, max_pixels)
    if img.size == 0:
        raise _fail(path, f"image has no pixels (shape {img.shape})")
    if img.dtype.kind not in "buif":
        raise _fail(path, f"unsupported sample type {img.dtype}")
    return img, info


def read_image(path: os.PathLike | str, *, page: int | None = None,
               max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Decode one image in its native dtype.

    Parameters
    ----------
    path : path-like
        PNG, JPEG or TIFF file; the format is recognised by content, not extension.
    page : int, optional
        Page of a TIFF stack (default: the first). Must be None or 0 for PNG/JPEG.
    max_pixels : int
        Largest width x height decoded; a larger image fails before decoding.

    Returns
    -------
    (H, W) or (H, W, 3) array, native dtype (uint8, uint16, float32, ...), colour in
    RGB order, alpha dropped.

    Raises
    ------
    FrameError
        Missing, empty, truncated, corrupt or non-image file; page out of range; an image
        above ``max_pixels``.
    """
    return _read(Path(path), page, max_pixels)[0]


def count_pages(path: os.PathLike | str) -> int:
    """Number of pages (IFDs) of a TIFF, frames of a video; 1 for PNG and JPEG (which are
    not decoded).

    Raises
    ------
    FrameError
        Missing, unreadable, empty or non-image file, a TIFF whose header cannot be
        parsed, or a stack whose page chain is broken (truncated: tifffile would
        silently return only the pages before the break).
    """
    path = Path(path)
    head = _file_head(path)
    fmt = _format_of(path, head)
    if fmt == "video":
        return video_frame_count(path, _fail)
    if fmt != "tiff":
        return 1
    with _tifffile_log(path) as caught, _open_tiff(path) as tif:
        return _tiff_page_count(path, tif, caught)
