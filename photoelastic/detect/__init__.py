"""Disk detection: sub-pixel disks, the radius range, walls and tracking across frames."""

from __future__ import annotations

from photoelastic.detect.detector import chroma, disks, empty_disks, radius_range_px
from photoelastic.detect.radius import estimate_radius_range
from photoelastic.detect.rim import RimFit, correct_rim
from photoelastic.detect.tracking import link, link_series
from photoelastic.detect.walls import Wall, box_walls, detect_walls, walls_from_options

__all__ = [
    "disks", "empty_disks", "radius_range_px", "chroma", "estimate_radius_range", "Wall",
    "box_walls", "detect_walls", "walls_from_options", "link", "link_series", "RimFit",
    "correct_rim",
]
