"""Reading frames: decoding image files, the particle and fringe signals, listing and pairing
frames."""

from __future__ import annotations

from photoelastic.io.decode import FrameError, count_pages, natural_key, read_image
from photoelastic.io.frames import Frame, FrameRef, load_frame
from photoelastic.io.listing import iter_frames, list_frames
from photoelastic.io.signals import colour_deviation, luma, to_float, unstressed_colours

__all__ = [
    "FrameError", "read_image", "count_pages", "natural_key", "FrameRef", "Frame",
    "load_frame", "to_float", "luma", "unstressed_colours", "colour_deviation", "list_frames",
    "iter_frames",
]
