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
    vals = np.broadcast_to(np.asarray(values), (len(x),)).tolist()
    # rounded in one call (np.rint, like round(), takes halves to even), drawn one by one
    ix, iy, ir = (np.rint(np.asarray(v, np.float64) * scale).astype(np.int64).tolist()
                  for v in (x, y, r))
    for xi, yi, ri, v in zip(ix, iy, ir, vals):
        cv2.circle(canvas, (xi, yi), ri, int(v), -1, cv2.LINE_8, 4)
    return canvas
