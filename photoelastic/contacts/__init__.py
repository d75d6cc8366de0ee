"""Contacts: candidates from geometry, validated by the photoelastic signal (and optionally a force
fit)."""

from __future__ import annotations

from photoelastic._shared.geometry import contact_points
from photoelastic.contacts.candidates import disk_candidates, wall_candidates
from photoelastic.contacts.find import find_contacts, valid_only

__all__ = [
    "find_contacts", "valid_only", "disk_candidates", "wall_candidates", "contact_points",
]
