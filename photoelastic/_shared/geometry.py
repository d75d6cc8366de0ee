"""Geometry helpers more than one stage uses."""

from __future__ import annotations

import numpy as np


def roi_bounds(roi, shape) -> tuple[int, int, int, int] | None:
    """``roi`` (x0, y0, x1, y1), px, x1/y1 exclusive, rounded and clipped to an image of
    ``shape`` (H, W); None when nothing of it is inside."""
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, shape[1]), min(y1, shape[0])
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def contact_points(xi, yi, ri, xj, yj, rj):
    """Contact points on the line of centres, splitting gap/overlap in proportion to the radii.

    The point lies at distance ``d * ri / (ri + rj)`` from centre i (``= ri`` for touching
    disks). Arrays of equal shape in px; returns (xc, yc).
    """
    f = np.asarray(ri, dtype=np.float64) / (np.asarray(ri) + np.asarray(rj))
    return xi + f * (np.asarray(xj) - xi), yi + f * (np.asarray(yj) - yi)
