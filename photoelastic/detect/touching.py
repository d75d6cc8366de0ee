"""The touching peak of a frame's neighbour gaps, and the radius offset it measures.

In a packing whose disks touch, the surface gaps of neighbouring pairs (centre distance minus
both radii) have a sharp peak at the gap touching disks show, above a flat continuum of near
misses. Rigid disks that touch have gap 0, so the peak's position is twice a radius bias that
every disk of the frame shares: an optical rim, JPEG ringing, a blur the edge template does
not match all move fitted edges the same way on every disk (docs/detection.md, step 11).
:func:`touching_peak` finds the peak (``photoelastic.contacts.calibrate_gap`` reads the
contact tolerance from it); :func:`touch_offset` turns it into the radius correction.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

#: gaps searched for the touching peak, in mean diameters either side of 0 (a rim a few px
#: wide on 20 px disks is ~0.1 d; a quarter diameter is no longer a touch)
SEARCH = 0.15
#: histogram bin and smoothing of the gap density, px (finer than the detector's errors)
_BIN = 0.05
_SMOOTH = 0.15
#: the touching peak's width is floored here (px): centres and radii are never better known
MIN_WIDTH = 0.1
#: a peak holds at least this many pairs per disk (0.1: a tenth of the disks' worth of
#: pairs), and this many times the pairs that a
#: flat continuum at the density just beyond it would put in the same window
MIN_PEAK_FRACTION = 0.1
MIN_CONTRAST = 3.0
#: a touching peak is narrow: its width is at most this many mean diameters (the detector's
#: errors on real rims, ~1-2 px on 40 px disks; a wider "peak" is the continuum itself)
MAX_WIDTH = 0.05
#: the gaps the peak's median and width are taken over reach at least this many mean
#: diameters either side (a window of a few smoothing lengths locks onto one spike of a
#: small frame's histogram: pegs-step09's 29 disks)
MIN_WINDOW = 0.02
#: fewest disks for a gap distribution worth reading
MIN_DISKS = 10
#: radius corrections below this (px) are within the peak's own resolution: not applied
#: (the largest is SEARCH / 2 diameters = 0.15 r, the peak's search window)
MIN_TOUCH = 0.1


class TouchingPeak(NamedTuple):
    """The touching peak: ``offset`` (its gap, px), ``width`` (robust std, px) and
    ``n_peak`` (pairs within two widths of it)."""

    offset: float
    width: float
    n_peak: int


def usable_disks(x, y, r):
    """(x, y, r) of the disks with a finite centre and a positive radius."""
    x, y, r = (np.asarray(v, float) for v in (x, y, r))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)
    return x[ok], y[ok], r[ok]


def touching_peak(x, y, r) -> TouchingPeak | None:
    """The touching peak of the gaps between neighbouring disks, or None without one.

    Parameters
    ----------
    x, y, r : (N,) disk centres and radii, px (non-finite or non-positive rows ignored).

    Returns
    -------
    TouchingPeak, or None when there are fewer than ``MIN_DISKS`` disks, or no narrow peak
    within ``SEARCH`` mean diameters of 0 holds ``MIN_PEAK_FRACTION`` pairs per disk (and at
    least 5) at ``MIN_CONTRAST`` times the density of the near misses beyond it.
    """
    x, y, r = usable_disks(x, y, r)
    n = len(x)
    if n < MIN_DISKS:
        return None
    d = 2.0 * float(np.mean(r))
    reach = SEARCH * d
    # the continuum beyond the peak is read out to offset + 12 widths: 0.75 d at most
    far = reach + 12.0 * MAX_WIDTH * d
    pairs = cKDTree(np.column_stack([x, y])).query_pairs(2.0 * float(r.max()) + far,
                                                         output_type="ndarray")
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        g = np.hypot(x[b] - x[a], y[b] - y[a]) - r[a] - r[b]
    else:
        g = np.zeros(0)
    found = _peak(g[np.abs(g) <= far], reach, MAX_WIDTH * d, MIN_WINDOW * d)
    if found is None or found[2] < max(5, MIN_PEAK_FRACTION * n):
        return None
    return TouchingPeak(*found)


def touch_offset(x, y, r, *, rim: float = 0.0) -> float:
    """The radius correction (px, added to every radius) the touching peak measures.

    A peak at a positive gap says the radii run short by half of it (touching rigid disks
    show no gap): the correction is half the gap. A peak at a negative gap is ambiguous
    (radii too long, or disks that overlap in projection: an oblique view, disks thick
    against their spacing), except where the rim correction (``rim``, px, already in ``r``)
    moved the radii outward: then as much of it is taken back as the overlap shows.
    Corrections below ``MIN_TOUCH`` px are 0; the peak's search window bounds them at 0.15
    mean radii.

    Parameters
    ----------
    x, y, r : (N,) disk centres and radii, px.
    rim : the rim correction already applied to ``r``, px.
    """
    peak = touching_peak(x, y, r)
    if peak is None:
        return 0.0
    if peak.offset > 0:
        shift = 0.5 * peak.offset
    elif rim > 0:
        shift = -min(rim, -0.5 * peak.offset)
    else:
        return 0.0
    return float(shift) if abs(shift) >= MIN_TOUCH else 0.0


def _peak(g: np.ndarray, reach: float, max_width: float,
          min_window: float) -> tuple[float, float, int] | None:
    """(offset, width, count) of the touching peak among gaps ``g`` (px), or None."""
    if len(g) < 5 or reach <= 0:
        return None
    edges = np.arange(-reach - 2.0 * _SMOOTH, reach + 2.0 * _SMOOTH + _BIN, _BIN)
    h, _ = np.histogram(g, edges)
    dens = gaussian_filter1d(h.astype(float), _SMOOTH / _BIN, mode="constant")
    mid = 0.5 * (edges[1:] + edges[:-1])
    inside = np.abs(mid) <= reach
    k = int(np.argmax(np.where(inside, dens, -1.0)))
    offset = float(mid[k])
    # robust width of the peak: MAD of the gaps around it, the window following the width
    width = max(MIN_WIDTH, 2.0 * _BIN)
    for _ in range(5):
        win = g[np.abs(g - offset) <= max(3.0 * width, min_window)]
        if len(win) < 3:
            return None
        offset = float(np.median(win))
        width = max(MIN_WIDTH, 1.4826 * float(np.median(np.abs(win - offset))))
    if width > max_width or abs(offset) > reach:
        return None
    n_peak = int((np.abs(g - offset) <= 2.0 * width).sum())
    # the continuum: the density of gaps between 4 and 4 + 8 widths beyond the peak (near
    # misses; a dense packing has few, a frame without touching disks as many as in the peak)
    lo, hi = offset + 4.0 * width, offset + 12.0 * width
    flat = (((g > lo) & (g <= hi)).sum() + 1.0) / (hi - lo)
    if n_peak < MIN_CONTRAST * flat * 4.0 * width:
        return None
    return offset, width, n_peak
