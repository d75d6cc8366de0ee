"""``photoelastic calibrate``: f_sigma from frames of one disk under known diametric loads.

Each frame is read with the config's input options, its disks are detected by the pipeline
(``analyse_frame(..., outputs=("disks",))``), the disk nearest the frame's centre is taken as
the loaded one, and :func:`photoelastic.forces.calibrate.fringe_constant` fits f_sigma.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from photoelastic import schema
from photoelastic.forces.calibrate import FringeCalibration, fringe_constant
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from photoelastic.pipeline.config import Config
from photoelastic.pipeline.stages import analyse_frame

log = logging.getLogger(__name__)


def calibrate_frames(inputs: list[str], loads: list[float], cfg: Config, *,
                     angle_deg: float = 90.0) -> tuple[FringeCalibration, list[dict]]:
    """f_sigma from the frames of ``inputs`` (in listing order), one known load (N) each.

    Returns the calibration and one record per frame (name, disk x, y, r px, load N, q).
    Raises ValueError naming the problem (counts that differ, no disk, no px_per_mm).
    """
    if cfg.input.px_per_mm is None:
        raise ValueError("input.px_per_mm: the image scale is needed to turn fringe-px into "
                         "N/m (set it in the config)")
    opts = dataclasses.asdict(cfg.input)
    refs = list_frames(inputs, layout=cfg.input.layout, particle_token=cfg.input.particle_token,
                       fringe_token=cfg.input.fringe_token)
    if len(refs) != len(loads):
        raise ValueError(f"--loads: {len(loads)} loads for {len(refs)} frames (one per frame, "
                         "in the order the frames are listed)")
    images, disks, names = [], [], []
    for ref in refs:
        frame = load_frame(ref, **opts)
        d = analyse_frame(frame, cfg, outputs=("disks",)).disks
        if d is None or not len(d):
            raise ValueError(f"{ref.name}: no disk found (check detect.radius_min/radius_max)")
        h, w = frame.fringe.shape[:2]
        k = int(np.argmin(np.hypot(d[schema.X] - (w - 1) / 2, d[schema.Y] - (h - 1) / 2)))
        row = d.iloc[k]
        images.append(frame.fringe)
        disks.append((float(row[schema.X]), float(row[schema.Y]), float(row[schema.R])))
        names.append(ref.name)
    cal = fringe_constant(images, loads, disks, px_per_mm=cfg.input.px_per_mm,
                          angle_deg=angle_deg, blur=cfg.photo.blur_sigma, cap=cfg.forces.cap,
                          rim=cfg.forces.rim, rng=cfg.forces.rng)
    recs = [{"frame": n, "x": x, "y": y, "r": r, "load": f, "q": q, "residual": e}
            for n, (x, y, r), f, q, e in zip(names, disks, loads, cal.q, cal.residual)]
    return cal, recs
