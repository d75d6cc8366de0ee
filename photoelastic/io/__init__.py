"""Reading frames: decoding image files, the particle and fringe signals, listing and pairing frames."""

from __future__ import annotations

from photoelastic.io.decode import FrameError, read_image, count_pages, natural_key
from photoelastic.io.frames import FrameRef, Frame, load_frame
from photoelastic.io.signals import to_float, luma, unstressed_colours, colour_deviation
from photoelastic.io.listing import list_frames, iter_frames

__all__ = ["FrameError", "read_image", "count_pages", "natural_key", "FrameRef", "Frame", "load_frame", "to_float", "luma", "unstressed_colours", "colour_deviation", "list_frames", "iter_frames"]
