"""The run's disk radius range: from the config, or estimated on the first readable frame."""

from __future__ import annotations

import dataclasses
import logging
import typing

import numpy as np

from photoelastic._shared.geometry import roi_bounds
from photoelastic.detect.radius import estimate_radius_range
from photoelastic.io.decode import FrameError
from photoelastic.io.frames import load_frame
from photoelastic.pipeline.config import Config
from photoelastic.pipeline.keys import input_hash

log = logging.getLogger(__name__)


def radius_range(cfg: Config) -> tuple[float, float] | None:
    """The configured disk radius range in px (from mm with input.px_per_mm), or None."""
    d = cfg.detect
    if d.radius_mm is not None:
        if cfg.input.px_per_mm is None:
            raise ValueError("detect.radius_mm needs input.px_per_mm")
        return (d.radius_mm[0] * cfg.input.px_per_mm, d.radius_mm[1] * cfg.input.px_per_mm)
    if d.radius_min is not None or d.radius_max is not None:
        # one of the two is set: the other defaults to half or twice it
        lo = d.radius_min if d.radius_min is not None else 0.5 * typing.cast(float, d.radius_max)
        hi = d.radius_max if d.radius_max is not None else 2.0 * typing.cast(float, d.radius_min)
        return (float(lo), float(hi))
    return None


#: frames tried in turn by resolve_radius when the first ones cannot be read
RADIUS_TRIES = 3


def estimate_radius(ref, cfg: Config) -> dict:
    """:func:`photoelastic.detect.estimate_radius_range` on the detection image of the frame
    ``ref`` (inside ``run.roi`` when set), with the configured input and detection polarity."""
    frame = load_frame(ref, **dataclasses.asdict(cfg.input))
    img = detection_image(frame, cfg)
    if cfg.run.roi is not None:
        box = roi_bounds(cfg.run.roi, img.shape)
        x0, y0, x1, y1 = box if box else (0, 0, 0, 0)
        img = img[y0:y1, x0:x1]
    return estimate_radius_range(img, polarity=cfg.detect.polarity)


def _same_source(previous: dict, refs) -> bool:
    """Whether ``previous`` (see :func:`resolve_radius`) was estimated on one of the frames
    ``refs`` would try, with the same content."""
    for ref in refs[:RADIUS_TRIES]:
        if str(ref.path) == previous.get("frame") and ref.page == previous.get("page"):
            try:
                return input_hash(ref) == previous.get("hash")
            except OSError:
                return False
    return False


def resolve_radius(cfg: Config, refs, previous: dict | None = None
                   ) -> tuple[Config, dict | None]:
    """The radius range of a run: ``(cfg, None)`` when ``cfg`` gives one; else
    (``detect.radius_auto``) a copy with ``radius_min/max`` set, and where they came from
    (``{"radius_min", "radius_max", "frame", "page", "hash"}``, recorded in run.json).
    ``previous``: that record of an earlier run of the same output folder, reused (so that
    resumed frames keep their keys) when it was estimated on a frame this run would try,
    unchanged; else the range is estimated on the first readable frame of ``refs`` (of the
    first ``RADIUS_TRIES``). Raises ValueError naming the frames when none can be read or
    nothing disk-like is found."""
    if radius_range(cfg) is not None or not cfg.detect.radius_auto or not refs:
        return cfg, None
    if previous is not None and _same_source(previous, refs):
        rmin, rmax = float(previous["radius_min"]), float(previous["radius_max"])
        source = dict(previous)
        log.info("detect.radius_auto: radius range %.1f-%.1f px of the earlier run reused",
                 rmin, rmax)
    else:
        est, ref, tried, read = None, None, refs[:RADIUS_TRIES], 0
        for ref in tried:  # a bad file, or one without disks, is also named by its frame later
            try:
                got = estimate_radius(ref, cfg)
            except FrameError as exc:
                log.warning("detect.radius_auto: %s", exc)
                continue
            read += 1
            if got["radius_min"] is not None:
                est = got
                break
            log.warning("detect.radius_auto: no disks found in %s; trying the next frame",
                        ref.name)
        if est is None:
            names = ", ".join(r.name for r in tried)
            what = "no disks found in" if read else "no frame could be read of"
            raise ValueError(f"detect.radius_auto: {what} the frames tried ({names}) to "
                             f"estimate the radius from; set detect.radius_min and radius_max")
        assert ref is not None     # est was found on one of the tried frames
        # on the console: a range the user did not give decides every detection of the run
        log.warning("no radius range given (detect.radius_min/max): %.1f-%.1f px estimated on "
                    "%s (%d disks, median %.1f px) and used for every frame",
                    est["radius_min"], est["radius_max"], ref.name, est["n"], est["median"])
        rmin, rmax = round(est["radius_min"], 2), round(est["radius_max"], 2)
        source = {"radius_min": rmin, "radius_max": rmax, "frame": str(ref.path),
                  "page": ref.page, "hash": input_hash(ref)}
    detect_opts = dataclasses.replace(cfg.detect, radius_min=rmin, radius_max=rmax)
    return dataclasses.replace(cfg, detect=detect_opts), source


def detection_image(frame, cfg: Config) -> np.ndarray:
    """The image disks are detected on: ``detect.signal``, or by the layout when 'auto'."""
    sig = cfg.detect.signal
    if sig == "auto":
        sig = "fringe" if cfg.input.layout == "single" else "particle"
    return frame.fringe if sig == "fringe" else frame.particle
