"""Dark-field frames: "disks" that are holes in the background, and their removal."""

from __future__ import annotations

import logging
import math

import numpy as np

from photoelastic._shared.masks import fill_disks
from photoelastic.detect.rays import _remap

log = logging.getLogger(__name__)


# A pixel is "void" (the black background between disks) below this fraction of the median
# interior level of the disks found (normalised units): on incline-flow the void pixels sit
# at 0-0.03, the disk interiors at 0.3 (median) down to 0.03, the threshold lands at 0.10,
# in the histogram's valley at 0.05-0.1.
_VOID_FRAC = 0.35


# The void is the background (a dark-field frame) when at least this fraction of the void
# pixels in the box of the disks found lies outside every disk that is not a hole. Measured:
# incline-flow 0.95, pegs-step09 red 1.00, brightfield-box chroma 0.92 (a neutral background
# is ~0 there too), synthetic particle 1.00 and fringe-only 0.93; bright field:
# brightfield-box red 0.50, bar-descent 0.43 (or too few void pixels to judge).
_VOID_OUTSIDE = 0.85


# A disk whose interior median lies within this fraction of the way from the void's level
# to the void threshold is the background seen through a ring of lit neighbours
# (incline-flow: 10 such "disks" at 0.000-0.001; the dimmest real disks at 0.36-0.42 of the
# way, then 0.7 and up).
_HOLE_FRAC = 0.25


# More holes than this fraction of the disks means the dark "disks" are the disks (bright
# field), not holes in a dark-field background.
_MAX_HOLES = 0.25


def _interior_median(b, fit):
    """(N,) median of b on 6 rings x 16 rays within 0.7 r of each circle (NaN if none inside)."""
    n = len(fit)
    fr = np.linspace(0.0, 0.7, 6, dtype=np.float32)
    t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    c, s = np.cos(t).astype(np.float32), np.sin(t).astype(np.float32)
    cx, cy, r = (fit[:, i].astype(np.float32) for i in range(3))
    rr = r[:, None, None] * fr[None, None, :]
    inner = _remap(b, cx[:, None, None] + c[None, :, None] * rr,
                   cy[:, None, None] + s[None, :, None] * rr).reshape(n, -1)
    fin = np.isfinite(inner)
    cnt = fin.sum(axis=1)
    srt = np.sort(np.where(fin, inner, np.inf), axis=1)  # samples outside the image last
    med = np.take_along_axis(srt, (np.maximum(cnt - 1, 0) // 2)[:, None], 1)[:, 0]
    return np.where(cnt > 0, med, np.nan)


def _holes(b, fit):
    """(N,) bool: rows of ``fit`` (x, y, r, ...) whose interior is at the level of the black
    background of a dark-field frame (holes between lit disks, not disks). All False unless
    the frame is dark-field: the darkest pixels ("void") lie outside the disks that are not
    holes, and holes are a minority (in bright field the dark pixels are the disks).
    """
    dark, hole = _dark_field(b, fit)
    return hole if dark else np.zeros(len(fit), bool)


def _dark_field(b, fit):
    """(dark, hole): whether the frame ``b`` (disks bright) is dark-field -- its darkest
    pixels are the background outside the disks ``fit`` (rows x, y, r, ...) that are not
    holes -- and (N,) which rows are holes in that background (see :func:`_holes`)."""
    n = len(fit)
    no = np.zeros(n, bool)
    if n < 3:
        return False, no
    H, W = b.shape
    med = _interior_median(b, fit)
    fin = np.isfinite(med)
    level = float(np.median(med[fin])) if fin.any() else 0.0
    if not level > 0:
        return False, no
    t_void = _VOID_FRAC * level
    cx, cy, r = fit[:, 0], fit[:, 1], fit[:, 2]
    x0, x1 = int(max(0, (cx - r).min())), int(min(W, (cx + r).max() + 1))
    y0, y1 = int(max(0, (cy - r).min())), int(min(H, (cy + r).max() + 1))
    if x1 <= x0 or y1 <= y0:
        return False, no
    # pixel statistics on a subsample (a fraction and a median need no more than ~250k)
    st = max(1, int(math.sqrt((x1 - x0) * (y1 - y0) / 250_000)))
    sub = b[y0:y1:st, x0:x1:st]
    box = sub < t_void
    nvoid = int(box.sum())
    if nvoid < 0.01 * box.size:
        return False, no
    v0 = float(np.median(sub[box]))
    hole = fin & (med < v0 + _HOLE_FRAC * (t_void - v0))
    if hole.mean() > _MAX_HOLES:
        return False, no
    inside = np.zeros(box.shape, np.uint8)
    # on the subsample's grid, with 4 fractional bits
    fill_disks(inside, cx[~hole] - x0, cy[~hole] - y0, r[~hole], scale=16.0 / st)
    frac_out = int((box & (inside == 0)).sum()) / nvoid
    log.debug("void < %.3f: %.3f of the box, %.3f of it outside the disks; %d holes", t_void,
              nvoid / box.size, frac_out, int(hole.sum()))
    if frac_out < _VOID_OUTSIDE:
        return False, no
    return True, hole
