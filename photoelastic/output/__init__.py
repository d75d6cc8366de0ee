"""Outputs: sinks that write a frame's tables and images, the overlay and the HTML report.

The names load on first use: the report's plots import matplotlib (~0.4 s), which a worker
process writing a frame's tables never needs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from photoelastic.output.overlay import draw_overlay
    from photoelastic.output.report import build_report
    from photoelastic.output.sinks import FolderSink, Sink

__all__ = [
    "Sink", "FolderSink", "draw_overlay", "build_report",
]

_HOME = {"Sink": "sinks", "FolderSink": "sinks", "draw_overlay": "overlay",
         "build_report": "report"}


def __getattr__(name: str) -> Any:
    if name in _HOME:
        return getattr(importlib.import_module(f"photoelastic.output.{_HOME[name]}"), name)
    raise AttributeError(f"module 'photoelastic.output' has no attribute {name!r}")
