"""Disk masks: filled disks drawn at 1/16 px, the one drawer every stage uses."""

from __future__ import annotations

import cv2
import numpy as np


def fill_disks(canvas: np.ndarray, x, y, r, values=1, *, scale: float = 16.0) -> np.ndarray:
    """Draw filled disks into ``canvas`` in place and return it.

    Parameters
    ----------
    canvas : (H, W) integer array
        Drawn on in place.
    x, y, r : sequences of float
        Centres and radii, px (times ``scale / 16`` on the canvas' grid); all finite.
    values : int or sequence of int
        The value each disk is filled with.
    scale : float
        Canvas units per px times 16: the disks are drawn with 4 fractional bits, so
        centres and radii keep 1/16 px (16: the canvas is the image's pixel grid).
    """
    vals = np.broadcast_to(np.asarray(values), (len(x),))
    for xi, yi, ri, v in zip(x, y, r, vals):
        cv2.circle(canvas, (int(round(xi * scale)), int(round(yi * scale))),
                   int(round(ri * scale)), int(v), -1, cv2.LINE_8, 4)
    return canvas
