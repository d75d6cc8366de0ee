"""Dark-field disks seen through a bright band at their edge: the band's outer boundary.

A dark-field disk often shows a band of light a few px wide at its edge (light refracted
or scattered by the cylinder's wall) around a dimmer interior. Read with the "dark"
polarity, the interior is a darker disk ringed by something brighter, so a circle fits the
band's *inner* boundary, 3-5 px inside the material (incline-flow: 347 of the 382 circles
the dark polarity found there, radii ~4 px short, every contact between them lost). In a
dark-field frame no disk is darker than the background, so such a circle is the interior
of a lit disk: :func:`grow_band_interiors` refits it, in the bright polarity, from just
outside the band, where the outward drop to the background is the physical edge.
"""

from __future__ import annotations

import logging

import numpy as np

from photoelastic.detect.holes import _dark_field
from photoelastic.detect.rays import _n_rays, _refine

log = logging.getLogger(__name__)

#: the refit starts this far (px) outside the interior circle and searches +-_SEARCH px:
#: bands of 1-5 px (the realism ladder's rims: 1-4 px; incline-flow's: 4-5 px) end inside
#: the window
_START, _SEARCH = 4.0, 5.0

#: a refit is taken when it stays concentric (centre moved < max(2 px, 0.1 r)), grows the
#: radius by 0.5-9 px, and keeps at least this quality (that of the detector's first pass)
_MIN_GROWTH, _MAX_GROWTH = 0.5, 9.0
_MAX_SHIFT_PX, _MAX_SHIFT_R = 2.0, 0.1


def grow_band_interiors(bright, fit, *, rmin, rmax, sigma_n, min_quality):
    """Circles of ``fit`` (rows x, y, r, quality; px) moved to the outer edge of their band.

    Parameters
    ----------
    bright : (H, W) float32 smoothed detection image, disks brighter than the background.
    fit : (N, 4) circles found with the dark polarity on a dark-field frame.
    rmin, rmax : radius range, px. sigma_n : pixel noise (normalised units).
    min_quality : the detector's ``min_quality``; the refit must keep a fifth of it.

    Returns
    -------
    (N, 4) rows, refitted where the refit is accepted (else as given), and (N,) bool which.
    """
    fit = np.asarray(fit, float)
    if not len(fit):
        return fit.copy(), np.zeros(0, bool)
    start = np.c_[fit[:, :2], fit[:, 2] + _START]
    out = _refine(bright, start, window=_SEARCH, rmin=rmin, rmax=rmax, sigma_n=sigma_n,
                  masks=None, n_rays=_n_rays(rmax, 64))
    shift = np.hypot(out[:, 0] - fit[:, 0], out[:, 1] - fit[:, 1])
    growth = out[:, 2] - fit[:, 2]
    ok = (out[:, 3] >= 0.2 * min_quality) & (out[:, 3] > 0) \
        & (shift < np.maximum(_MAX_SHIFT_PX, _MAX_SHIFT_R * fit[:, 2])) \
        & (growth > _MIN_GROWTH) & (growth < _MAX_GROWTH)
    res = fit.copy()
    res[ok] = out[ok]
    log.debug("band interiors: %d of %d dark-polarity circles moved to their band's outer "
              "edge (median %+.2f px)", int(ok.sum()), len(fit),
              float(np.median(growth[ok])) if ok.any() else 0.0)
    return res, ok


def repair_band_interiors(results, sm, *, rmin, rmax, sigma_n, min_quality):
    """On a dark-field frame, the "dark" polarity's circles are the interiors of lit disks
    behind a bright edge band: refitted at the band's outer edge (:func:`grow_band_interiors`).

    ``results``: [(polarity, (N, 4) fit), ...]; returns them (the dark ones refitted) and
    whether the frame is dark-field.
    """
    if "dark" not in [p for p, _ in results]:
        return results, False
    dark, _ = _dark_field(sm, np.concatenate([f for _, f in results]))
    if not dark:
        return results, False
    out = []
    for pol, f in results:
        if pol == "dark" and len(f):
            f, moved = grow_band_interiors(sm, f, rmin=rmin, rmax=rmax, sigma_n=sigma_n,
                                           min_quality=min_quality)
            log.info("dark-field frame: %d of %d circles inside a bright edge band moved to "
                     "its outer edge", int(moved.sum()), len(f))
        out.append((pol, f))
    return out, True
