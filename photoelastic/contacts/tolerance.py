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

from photoelastic.detect.touching import MIN_DISKS, touching_peak, usable_disks

log = logging.getLogger(__name__)

#: candidates reach this many peak widths beyond the touching gap (4 sigma of a normal peak
#: keeps 99.99 % of the touching pairs; validation rejects the near misses it lets in)
WIDTHS = 4.0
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
    x, y, r = usable_disks(x, y, r)
    n = len(x)
    d = 2.0 * float(np.mean(r)) if n else 0.0
    fallback = GapCalibration(0.0, float("nan"), margin * d, False, 0, "auto")
    if n < MIN_DISKS:
        return fallback
    found = touching_peak(x, y, r)
    if found is None:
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

