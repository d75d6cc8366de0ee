"""Photoelastic signal: G^2 maps, per-disk and per-contact values, and the force calibration."""

from __future__ import annotations

from photoelastic.photo.g2 import g2_map, disc_mean, probe_g2, contact_g2, reference_difference
from photoelastic.photo.disks import inner_radius, interior_mask, disk_g2, noise_sigma, disk_wavenumber, fringe_amplitude
from photoelastic.photo.columns import disk_columns, contact_columns
from photoelastic.photo.calibration import Calibration, calibrate

__all__ = ["g2_map", "disc_mean", "probe_g2", "contact_g2", "reference_difference", "inner_radius", "interior_mask", "disk_g2", "noise_sigma", "disk_wavenumber", "fringe_amplitude", "disk_columns", "contact_columns", "Calibration", "calibrate"]
