"""Resume keys: content hashes of a frame's inputs and of the config that shaped its outputs."""

from __future__ import annotations

import hashlib

from photoelastic import __version__
from photoelastic.output.sinks import dumps_json
from photoelastic.pipeline.config import Config, config_to_dict


def _config_for_key(cfg: Config) -> dict:
    d = config_to_dict(cfg)
    d.pop("run", None)           # jobs and scheduling never change a frame's result
    d.get("output", {}).pop("outputs", None)  # outputs are checked separately
    roi = cfg.run.roi
    d["roi"] = roi
    d["series"] = cfg.run.series
    if cfg.run.series:
        # the tracker's reach sets the track ids written to disks.csv
        d["max_displacement"] = cfg.run.max_displacement
    return d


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
