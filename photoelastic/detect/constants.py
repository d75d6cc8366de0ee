"""Tuning constants of the disk detector, each with its reason (shared by its stages)."""

from __future__ import annotations

# Smoothing (px) of the full-resolution image before edge profiles: averages noise along
# and across the rim; the edge position of a blurred step is unbiased under it.
_SMOOTH = 1.0
