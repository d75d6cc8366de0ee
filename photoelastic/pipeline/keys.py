"""Resume keys: content hashes of a frame's inputs and of the config that shaped its outputs."""

from __future__ import annotations

import functools
import hashlib
import os

from photoelastic import __version__
from photoelastic.output.sinks import dumps_json
from photoelastic.pipeline.config import Config, config_to_dict


@functools.lru_cache(maxsize=8)
def _file_hash(path: str, stamp: tuple[int, int, int]) -> str:
    # cached per (inode, size, mtime): a reference frame is hashed once per run, not per frame
    del stamp
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def content_hash(path: str | os.PathLike) -> str:
    """Content hash of a file the results depend on (e.g. ``photo.reference``)."""
    st = os.stat(path)
    return _file_hash(os.fspath(path), (st.st_ino, st.st_size, st.st_mtime_ns))


def _config_for_key(cfg: Config) -> dict:
    d = config_to_dict(cfg)
    if cfg.photo.reference:
        # by content, not by name: a reference frame changed in place changes every result
        d["photo"]["reference"] = content_hash(cfg.photo.reference)
    if cfg.input.loads_file:
        # by content, like the reference frame: the table edited in place changes the loads
        d["input"]["loads_file"] = content_hash(cfg.input.loads_file)
    d.pop("run", None)           # jobs and scheduling never change a frame's result
    d["input"].pop("max_pixels", None)    # a limit: a frame it refuses fails, never current
    d.get("output", {}).pop("outputs", None)  # outputs are checked separately
    roi = cfg.run.roi
    d["roi"] = roi
    d["series"] = cfg.run.series
    if cfg.run.series:
        # the tracker's reach sets the track ids written to disks.csv
        d["max_displacement"] = cfg.run.max_displacement
    return d


def config_key(cfg: Config) -> str:
    """Hash of the config as it shapes a frame's results (no inputs, no version): the key
    run.json records, so a run into a folder of another config's results is refused. The
    reference frame and the loads table count as inputs here (a new one makes the frames
    stale, as a new image does), not as another config."""
    d = _config_for_key(cfg)
    d["photo"].pop("reference", None)
    d["input"].pop("loads_file", None)      # the loads table too: a new one restales frames
    return hashlib.blake2b(dumps_json(d).encode(), digest_size=16).hexdigest()


def _hash_inputs(h, ref) -> None:
    for p in (ref.path, getattr(ref, "pair", None)):
        if p is None:
            continue
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    h.update(f"page={ref.page}".encode())


def input_hash(ref) -> str:
    """Content hash of the frame's input file(s) and page."""
    h = hashlib.blake2b(digest_size=16)
    _hash_inputs(h, ref)
    return h.hexdigest()


def frame_key(ref, cfg: Config) -> str:
    """Content hash of the frame's input file(s), the config and the package version."""
    h = hashlib.blake2b(digest_size=16)
    _hash_inputs(h, ref)
    h.update(dumps_json(_config_for_key(cfg)).encode())
    h.update(__version__.encode())
    return h.hexdigest()
