"""Listing frames: folders, globs and stacks to ordered, uniquely named frame references; paired
files."""

from __future__ import annotations

import glob
import logging
import os
import re
from collections import Counter
from collections.abc import Iterable, Iterator
from pathlib import Path

from photoelastic.io.decode import (
    _RUN_LEVEL_NAMES,
    _WINDOWS_RESERVED,
    IMAGE_SUFFIXES,
    LAYOUTS,
    FrameError,
    _fail,
    _head,
    _sniff,
    count_pages,
    natural_key,
)
from photoelastic.io.frames import Frame, FrameRef, load_frame
from photoelastic.io.video import VIDEO_SUFFIXES

log = logging.getLogger(__name__)


def _looks_like_image(path: Path) -> bool:
    """Folder/glob member test: image content, or an image extension (so a broken
    image is listed and fails in its own frame instead of being skipped silently)."""
    if path.name.startswith("."):  # hidden files, macOS "._x.jpg" resource forks
        return False
    if path.suffix.lower() in IMAGE_SUFFIXES or path.suffix.lower() in VIDEO_SUFFIXES:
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
            files = [p for p in path.iterdir() if p.is_file()]
            found = [p for p in files if _looks_like_image(p)]
        except OSError as exc:  # an unreadable folder, or entries it cannot stat
            raise _fail(path, f"cannot read the folder ({exc.strerror or exc})") from None
        hidden = sorted(p.name for p in files if p.name.startswith(".")
                        and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("._"))
        if hidden:
            # skipped like any hidden file, but said: "..png" is a frame someone meant
            log.warning("%s: %d hidden image file(s) skipped (%s%s); list one explicitly or "
                        "rename it without the leading dot to read it", path, len(hidden),
                        ", ".join(hidden[:3]), ", ..." if len(hidden) > 3 else "")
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
