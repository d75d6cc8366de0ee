"""Photoelastic signal: G^2 maps, per-disk and per-contact values, and the force calibration."""

from __future__ import annotations

from photoelastic.photo.calibration import Calibration, calibrate, render_diametric
from photoelastic.photo.columns import contact_columns, disk_columns
from photoelastic.photo.disks import (
    disk_g2,
    disk_wavenumber,
    fringe_amplitude,
    inner_radius,
    interior_mask,
    noise_sigma,
)
from photoelastic.photo.g2 import contact_g2, disc_mean, g2_map, probe_g2, reference_difference

__all__ = [
    "g2_map", "disc_mean", "probe_g2", "contact_g2", "reference_difference", "inner_radius",
    "interior_mask", "disk_g2", "noise_sigma", "disk_wavenumber", "fringe_amplitude",
    "disk_columns", "contact_columns", "Calibration", "calibrate", "render_diametric",
]
