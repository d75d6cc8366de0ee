"""Contacts: candidates from geometry, validated by the photoelastic signal (and optionally a force
fit)."""

from __future__ import annotations

from photoelastic._shared.geometry import contact_points
from photoelastic.contacts.candidates import disk_candidates, wall_candidates
from photoelastic.contacts.checks import loaded_without_contacts, warn_loaded_without_contacts
from photoelastic.contacts.find import find_contacts, valid_only
from photoelastic.contacts.tolerance import GapCalibration, calibrate_gap, fixed_gap

__all__ = [
    "find_contacts", "valid_only", "disk_candidates", "wall_candidates", "contact_points",
    "GapCalibration", "calibrate_gap", "fixed_gap", "loaded_without_contacts",
    "warn_loaded_without_contacts",
]
