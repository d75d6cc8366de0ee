"""The output folder's lock: one run at a time writes into an ``-o`` folder.

The lock is an ``flock`` on ``OUT/.photoelastic.lock`` held for the run's lifetime; the
file names its holder (pid, host, start time) for the refusal message. The kernel drops an
flock when its process dies (kill -9 included), so a dead run's lock is taken over with a
log line; the file is emptied when a run ends normally. A holder on another host is never
taken over (its pid cannot be checked from here): the message says which file to remove.
Trusted on local file systems and on NFS with working locks (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

log = logging.getLogger(__name__)

LOCK_FILE = ".photoelastic.lock"


class OutputLocked(RuntimeError):
    """The output folder is in use by another run (the message names the holder)."""


def _holder(fd: int) -> dict | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        info = json.loads(os.read(fd, 4096).decode("utf-8", "replace") or "null")
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None


def _describe(info: dict | None) -> str:
    if not info:
        return "holder unknown"
    return (f"pid {info.get('pid', '?')} on host {info.get('host', '?')}, started "
            f"{info.get('started', '?')}")


def _alive(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:     # someone else's live process
        return True
    return True


def still_held(out: str | Path, holder: dict) -> bool:
    """Whether the lock of ``out`` still names the run ``holder`` (what :func:`output_lock`
    yielded). A pool worker of a killed run can live on for a moment; it checks this before
    it swaps a frame in, so a run that took over is never overwritten by it."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(Path(out) / LOCK_FILE, flags)
    except OSError:
        return False
    try:
        info = _holder(fd)
    finally:
        os.close(fd)
    return info is not None and info.get("run") == holder.get("run")


@contextlib.contextmanager
def output_lock(out: str | Path) -> Iterator[dict]:
    """Hold the exclusive lock of the output folder ``out`` (which must exist).

    Raises :class:`OutputLocked` naming the holder when another run holds it. Yields the
    holder record written into the lock file.
    """
    import fcntl

    out = Path(out)
    path = out / LOCK_FILE
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError:
        if path.is_symlink():    # a planted link must not point the lock outside OUT
            raise OutputLocked(f"{path}: is a symlink; remove it") from None
        raise
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputLocked(f"{out}: in use by another run ({_describe(_holder(fd))}); "
                               f"wait for it or use another -o") from None
        prev = _holder(fd)
        host = socket.gethostname()
        if prev and prev.get("host") not in (None, host):
            fcntl.flock(fd, fcntl.LOCK_UN)
            raise OutputLocked(f"{out}: locked by a run on another host ({_describe(prev)}); "
                               f"if it is gone, remove {path}")
        if prev:
            # the kernel dropped its flock: it died (kill -9, a crash), or its pid was reused
            state = "its pid now another process" if _alive(prev.get("pid")) else "not running"
            log.warning("%s: taking over the lock of a run that did not end cleanly (%s; %s)",
                        out, _describe(prev), state)
        me = {"pid": os.getpid(), "host": host,
              "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
              "run": uuid.uuid4().hex}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        os.fsync(fd)
        try:
            yield me
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)     # a clean end leaves no holder to take over
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
