"""Outputs: sinks that write a frame's tables and images, the overlay and the HTML report."""

from __future__ import annotations

from photoelastic.output.overlay import draw_overlay
from photoelastic.output.report import build_report
from photoelastic.output.sinks import FolderSink, Sink

__all__ = [
    "Sink", "FolderSink", "draw_overlay", "build_report",
]
