"""Disk detection: sub-pixel disks, the radius range, walls and tracking across frames."""

from __future__ import annotations

from photoelastic.detect.detector import disks, empty_disks, radius_range_px, chroma
from photoelastic.detect.radius import estimate_radius_range
from photoelastic.detect.walls import Wall, box_walls, detect_walls, walls_from_options
from photoelastic.detect.tracking import link

__all__ = ["disks", "empty_disks", "radius_range_px", "chroma", "estimate_radius_range", "Wall", "box_walls", "detect_walls", "walls_from_options", "link"]
