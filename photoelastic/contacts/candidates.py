"""Contact candidates from geometry: disk pairs and disk-wall pairs within the gap tolerance."""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from photoelastic.detect.walls import Wall

log = logging.getLogger(__name__)


def disk_candidates(x, y, r, *, tol_px: float):
    """Disk pairs whose surface gap is at most ``tol_px``.

    Parameters
    ----------
    x, y, r : (N,) arrays, px.
    tol_px : largest surface gap, px (overlaps always qualify).

    Returns
    -------
    a, b : (M,) int arrays of row indices with a < b; gap : (M,) surface gap, px
    (negative = overlap).
    """
    n = len(x)
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    tree = cKDTree(np.column_stack([x, y]))
    pairs = tree.query_pairs(2.0 * float(r.max()) + max(tol_px, 0.0), output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    a, b = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    d = np.hypot(x[b] - x[a], y[b] - y[a])
    gap = d - r[a] - r[b]
    keep = (gap <= tol_px) & (d > 0)
    if (d == 0).any():
        log.warning("ignoring %d pair(s) of disks with coincident centres", int((d == 0).sum()))
    a, b, gap = a[keep], b[keep], gap[keep]
    swap = a > b
    a[swap], b[swap] = b[swap], a[swap].copy()
    return a, b, gap


def wall_candidates(x, y, r, walls: Sequence[Wall], *, tol_px: float):
    """Disk-wall pairs within ``tol_px`` of a wall.

    Returns
    -------
    a : (M,) disk row indices; wid : (M,) wall ids (< 0); gap : (M,) px (distance of the
    disk surface from the wall's inner face, negative = overlap); xf, yf : (M,) foot of
    the perpendicular from the centre on the wall, px.
    """
    out: list[list[np.ndarray]] = [[], [], [], [], []]
    for w in walls:
        gap = np.asarray(w.distance(x, y), dtype=np.float64) - r
        # a disk whose centre is behind the wall is not touching it from the inside
        sel = np.flatnonzero((gap <= tol_px) & (gap > -r))
        xf, yf = w.foot(x[sel], y[sel])
        for lst, v in zip(out, (sel, np.full(len(sel), w.id), gap[sel], xf, yf)):
            lst.append(np.asarray(v))
    if not walls:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0),
                np.zeros(0))
    a, wid, gap, xf, yf = (np.concatenate(v) for v in out)
    return a.astype(np.int64), wid.astype(np.int64), gap, xf, yf


#: fewer disk-disk candidates than this per disk, in a frame of at least _FEW_MIN_DISKS
#: disks, is worth a warning: a packing whose disks touch has ~2 per disk (z ~ 4), and
#: rims fitted a few px inside the contact line (soft, bevelled or banded rims: PeGS-style
#: frames) leave every pair beyond a small gap_tol (pegs-step09: 0 of ~40 at the default)
_FEW_PER_DISK = 0.5


_FEW_MIN_DISKS = 10


def _warn_if_few_candidates(x, y, r, n_pairs, gap_tol, tol_px):
    n = len(x)
    if n < _FEW_MIN_DISKS or n_pairs >= _FEW_PER_DISK * n:
        return
    dist, k = cKDTree(np.column_stack([x, y])).query(np.column_stack([x, y]), k=2)
    near = dist[:, 1] - r - r[k[:, 1]]          # each disk's nearest surface gap, px
    med = float(np.median(near))
    d = 2.0 * float(np.mean(r))
    log.warning("only %d disk-disk contact candidates among %d disks within gap_tol = %g "
                "diameters (%.1f px); the median nearest-neighbour gap is %.1f px (%.3f "
                "diameters): if the disks touch, their fitted rims sit inside the contact "
                "line; raise contacts.gap_tol above it", n_pairs, n, gap_tol, tol_px, med,
                med / d)
