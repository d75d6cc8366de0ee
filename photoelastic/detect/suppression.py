"""Greedy suppression of clashing circles, best first (the detector's passes use it)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# Greedy suppression after the wide first fit: two circles clash when they overlap by more
# than this fraction of the smaller radius + 1 px. Pressed disks can overlap in the image
# by a fifth of a radius (synthetic jammed scenes at 6 % mean overlap: up to 5.7 px on 20 px
# disks, and 0.15 dropped 2-3 disks in 100 there); brightfield-box's red channel: 29 -> 39
# fringed disks found at 0.25, incline-flow 396 -> 399 (12 new, 9 re-fitted or lost); the
# particle-image figures of scripts/bench_detect.py are unchanged.
_FIRST_OVERLAP = 0.25


# A fitted radius within this fraction outside the given range still counts as inside it
# when clashing circles are ranked (_best_first): the range is an estimate (the user's, or
# pipeline.radius's from the frame: brightfield-box's 21.9-36.7 px holds disks of 37.6 px).
_RANGE_SLACK = 0.1


def _best_first(fit, rmin, rmax, bonus=None):
    """Order of the rows (x, y, r, quality) for :func:`_suppress`: prior-seeded rows
    (``bonus`` > 0) first, then circles within the radius range before those outside it
    (the fits allow 0.8 rmin - 1 .. 1.2 rmax + 1 px), then by quality. A circle outside the
    range (by more than ``_RANGE_SLACK``) that clashes with one inside it is the likelier
    error: on incline-flow, circles of r 10-12 px (range 14-30) round the bright fringe
    spot of a loaded disk out-scored the disk itself and took its place."""
    out = (fit[:, 2] < (1.0 - _RANGE_SLACK) * rmin) | (fit[:, 2] > (1.0 + _RANGE_SLACK) * rmax)
    keys = [-fit[:, 3], out]
    if bonus is not None:
        keys.append(-bonus)
    return np.lexsort(keys)


def _suppress(fit, overlap=_FIRST_OVERLAP):
    """Greedy non-overlap suppression of rows already sorted best first.

    Two circles clash when they overlap by more than ``overlap`` x the smaller radius + 1 px.
    """
    n = len(fit)
    if n < 2:
        return fit
    tree = cKDTree(fit[:, :2])
    keep = np.ones(n, bool)
    pairs = tree.query_pairs(2 * fit[:, 2].max(), output_type="ndarray")
    if len(pairs) == 0:
        return fit
    i, j = pairs.min(axis=1), pairs.max(axis=1)
    d = np.hypot(*(fit[i, :2] - fit[j, :2]).T)
    rmin_pair = np.minimum(fit[i, 2], fit[j, 2])
    # rigid disks do not overlap: more than ~15 % of the smaller radius means one is wrong
    clash = d < fit[i, 2] + fit[j, 2] - (overlap * rmin_pair + 1.0)
    i, j = i[clash], j[clash]
    order = np.argsort(i, kind="stable")
    i, j = i[order], j[order]
    starts = np.searchsorted(i, np.arange(n))
    ends = np.searchsorted(i, np.arange(n), side="right")
    for a in range(n):
        if keep[a]:
            keep[j[starts[a]:ends[a]]] = False
    return fit[keep]
