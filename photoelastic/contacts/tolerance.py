"""The contact gap of a frame, measured from its own neighbour-gap distribution.

Detected radii are not the physical edge on every rig: an optical rim (a dark band inside
the edge of back-lit disks, a bright halo outside it, a rim of fringe light) moves the
fitted edge by up to a few px, the same way on every disk of a frame. Touching disks then
show surface gaps that are not 0 but a common offset (twice the radius bias), and a fixed
gap tolerance either misses them or, made wide enough by hand, admits near misses on
other rigs. In a packing whose disks touch, the gaps of neighbouring pairs have a sharp
peak at the touching gap (the detector's errors wide, ~0.1-0.5 px) above a flat
continuum of near misses: :func:`calibrate_gap` finds that peak and its width, and the
candidates are the pairs within the peak plus a margin. Without a peak (a dilute frame,
disks that do not touch) the tolerance falls back to a fixed gap from 0 and the frame says so.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

#: fewest disks for a gap distribution worth reading (fewer: the fixed tolerance)
MIN_DISKS = 10
#: gaps searched for the touching peak, in mean diameters either side of 0 (a rim a few px
#: wide on 20 px disks is ~0.1 d; a quarter diameter is no longer a touch)
SEARCH = 0.15
#: histogram bin and smoothing of the gap density, px (finer than the detector's errors)
_BIN = 0.05
_SMOOTH = 0.15
#: the touching peak's width is floored here (px): centres and radii are never better known
MIN_WIDTH = 0.1
#: candidates reach this many peak widths beyond the touching gap (4 sigma of a normal peak
#: keeps 99.99 % of the touching pairs; validation rejects the near misses it lets in)
WIDTHS = 4.0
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
#: a touching gap beyond this many mean diameters is worth a warning (1.2 px on 20 px disks)
LARGE_OFFSET = 0.03


@dataclass(frozen=True)
class GapCalibration:
    """The contact gap of a frame (px).

    Attributes
    ----------
    offset : surface gap of touching disk pairs (the peak), px; 0 without a peak. The
        touch and pressed-pair rules of :func:`photoelastic.contacts.find_contacts` read
        gaps relative to it, disk-wall gaps relative to half of it (one radius).
    width : robust standard deviation of the peak, px (NaN without a peak).
    tol : largest disk-pair surface gap of a candidate, px.
    peak : whether a touching peak was found (False: ``tol`` is the fixed fallback).
    n_peak : disk pairs within two widths of the offset.
    mode : "auto" (measured) or "fixed" (a tolerance given in diameters).
    """

    offset: float
    width: float
    tol: float
    peak: bool
    n_peak: int
    mode: str

    def to_dict(self) -> dict:
        """JSON-ready fields (frame.json)."""
        d = asdict(self)
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> GapCalibration:
        """The inverse of :meth:`to_dict`."""
        def num(k):
            return float("nan") if d.get(k) is None else float(d[k])
        return cls(num("offset"), num("width"), num("tol"), bool(d["peak"]), int(d["n_peak"]),
                   str(d["mode"]))


def _usable(x, y, r):
    """The disks with a finite centre and a positive radius (as find_contacts uses them)."""
    x, y, r = (np.asarray(v, float) for v in (x, y, r))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)
    return x[ok], y[ok], r[ok]


def fixed_gap(r: np.ndarray, gap_tol: float) -> GapCalibration:
    """The fixed tolerance: ``gap_tol`` mean diameters from a zero gap."""
    r = np.asarray(r, float)
    r = r[np.isfinite(r) & (r > 0)]
    d = 2.0 * float(np.mean(r)) if len(r) else 0.0
    return GapCalibration(0.0, float("nan"), float(gap_tol) * d, False, 0, "fixed")


def calibrate_gap(x, y, r, *, margin: float = 0.03) -> GapCalibration:
    """Measure the surface gap of touching disks and the candidate tolerance of a frame.

    Parameters
    ----------
    x, y, r : (N,) arrays, px (detected disks).
    margin : least reach of the candidates beyond the touching gap, in mean diameters
        (also the fixed tolerance from 0 when the frame shows no touching peak).

    Returns
    -------
    GapCalibration: ``tol = offset + max(WIDTHS * width, margin * d)`` with a peak, else
    ``margin * d`` (d the mean diameter). A frame of at least ``MIN_DISKS`` disks without a
    peak logs a warning.
    """
    x, y, r = _usable(x, y, r)
    n = len(x)
    d = 2.0 * float(np.mean(r)) if n else 0.0
    fallback = GapCalibration(0.0, float("nan"), margin * d, False, 0, "auto")
    if n < MIN_DISKS:
        return fallback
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
    g = g[np.abs(g) <= far]
    found = _peak(g, reach, MAX_WIDTH * d, MIN_WINDOW * d)
    if found is None or found[2] < max(5, MIN_PEAK_FRACTION * n):
        log.warning("no touching peak in the gaps of neighbouring disks (%d disks): the "
                    "contact candidates are the pairs within %.2f px (%.3f diameters) of "
                    "touching; if the disks touch, check the radius range and the overlay",
                    n, margin * d, margin)
        return fallback
    offset, width, n_peak = found
    tol = offset + max(WIDTHS * width, margin * d)
    log.info("touching gap %.2f px (width %.2f px, %d pairs): contact candidates within "
             "%.2f px", offset, width, n_peak, tol)
    if abs(offset) > LARGE_OFFSET * d:
        # a gap this large is a radius bias of the detection or disks that do not touch
        log.warning("touching disks show a surface gap of %.1f px (%.3f diameters): the "
                    "fitted radii run %.1f px %s of the contact line (or the disks do not "
                    "touch); contacts are sought relative to it (docs/contacts.md)", offset,
                    offset / d, abs(offset) / 2, "short" if offset > 0 else "long")
    return GapCalibration(float(offset), float(width), float(tol), True, int(n_peak), "auto")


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
