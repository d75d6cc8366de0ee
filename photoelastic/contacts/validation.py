"""Contact validation rules: spot contrast, faint touches, force-fit evidence and probe G^2."""

from __future__ import annotations

import logging

import numpy as np

from photoelastic.contacts.forcefit import fit_disks
from photoelastic.contacts.levels import (
    _disk_levels,
    _probe_offsets,
    _unloaded_is_dark,
    probe_means,
)
from photoelastic.photo.g2 import probe_g2

log = logging.getLogger(__name__)


#: brightness (fraction of the dark-to-bright fringe range) that is one unit of
#: ``contrast``: an unresolved fringe region averages 0.5, i.e. contrast 2.5.
SPOT_UNIT = 0.2


#: noise floor of the fringe range, in pixel-noise standard deviations: keeps frames
#: without fringes (range = noise) from turning every contact spot into a "fringe".
NOISE_FLOOR = 4.0


#: least contrast of a faint touch whatever the noise: a noiseless (or quantised flat)
#: frame has a noise sigma of ~0, and a tenth of the main unit is still a real spot
TOUCH_FLOOR = 0.1


#: gap (px) between the contact point and the near edge of each disk's spot: the two
#: spots of a pair must not see each other through the blur at the contact
SPOT_CLEARANCE = 0.5


def _spot_contrast(img, x, y, r, a, b, xc, yc, wa, wxf, wyf, *, spot, polarity, inset=0.0):
    """The validation statistic of each disk and wall candidate (module docstring)."""
    nd = len(a)
    side_k = np.concatenate([a, b, wa])
    cx = np.concatenate([xc, xc, wxf])
    cy = np.concatenate([yc, yc, wyf])
    rmin = np.minimum(r[a], r[b])
    rad = 1.0 + inset + spot * np.concatenate([rmin, rmin, r[wa]])
    dx, dy = x[side_k] - cx, y[side_k] - cy
    d = np.hypot(dx, dy)
    d = np.where(d > 0, d, 1.0)
    depth = rad + SPOT_CLEARANCE
    if inset > 0:
        # d - r: distance of the contact point outside the disk's own rim
        depth = np.maximum(depth, d - r[side_k] + inset + rad)
    rad_med = 1.0 + inset + spot * float(np.median(r))
    m = probe_means(img, cx + depth * dx / d, cy + depth * dy / d, rad)
    lost = int(np.isnan(m).sum())
    if len(m) and lost > 0.05 * len(m):
        # spots off the image: the disks were found on another image (a crop, a shrunk
        # copy), and those candidates cannot be validated
        log.warning("contacts: %d of %d validation spots lie outside the %d x %d fringe "
                    "image: do the disks belong to it?", lost, len(m), img.shape[1],
                    img.shape[0])
    dark, bright, sigma = _disk_levels(img, x, y, r, rad=rad_med, margin=max(2.0, inset))
    if not np.isfinite(dark):
        return np.full(len(wa) + nd, np.nan), np.nan
    span = max(bright - dark, NOISE_FLOOR * sigma)
    if _unloaded_is_dark(img, x, y, r, dark, bright, polarity):
        u = (m - dark) / span if span > 0 else np.zeros_like(m)
    else:
        u = (bright - m) / span if span > 0 else np.zeros_like(m)
    u = u / SPOT_UNIT
    # noise sigma of one spot mean in contrast units (white pixel noise, median spot)
    n_spot = len(_probe_offsets(rad_med)[0])
    u_sigma = sigma / np.sqrt(n_spot) / span / SPOT_UNIT if span > 0 else np.nan
    # the dimmer side decides: a real contact is loaded in both disks
    return np.concatenate([np.minimum(u[:nd], u[nd:2 * nd]), u[2 * nd:]]), float(u_sigma)


def _faint_touches(strong, contrast, c_sigma, a, b, wa, gap, n_disks, *, touch_threshold,
                   touch_px):
    """Candidates below the main threshold accepted as faint contacts (find_contacts).

    A touch (gap <= ``touch_px``) between disks that each carry another contact above
    the main threshold, whose spots both stand ``touch_threshold`` noise sigmas above
    the unloaded level (and by at least ``TOUCH_FLOOR``). Only the main-threshold
    contacts count as "loaded", so the rule does not feed on itself.
    """
    nd = len(a)
    if not np.isfinite(c_sigma) or len(strong) == 0:
        return np.zeros(len(strong), dtype=bool)
    side = np.concatenate([a, b, wa])
    weight = np.concatenate([strong[:nd], strong[:nd], strong[nd:]]).astype(np.int64)
    n_strong = np.bincount(side, weights=weight, minlength=n_disks)
    # the candidate itself is weak, so n_strong counts only the disk's other contacts
    loaded = np.concatenate([(n_strong[a] >= 1) & (n_strong[b] >= 1), n_strong[wa] >= 1])
    c = np.nan_to_num(contrast, nan=-np.inf)
    level = max(touch_threshold * c_sigma, TOUCH_FLOOR)
    return (~strong) & (gap <= touch_px) & loaded & (c > level)


def _fit_evidence(img, x, y, r, a, b, wa, px, py, valid, *, blur, cap, radius, rng):
    """Force-fit evidence of each candidate not yet valid (NaN for the others).

    Every disk with such a candidate is fitted with all its candidates (px, py: the
    contact points of the disk rows, then the wall rows); the evidence of a candidate
    is the smaller over its disks (one for a wall).
    """
    nd = len(a)
    n = nd + len(wa)
    row = np.concatenate([np.arange(nd), np.arange(nd), nd + np.arange(len(wa))])
    disk = np.concatenate([a, b, wa])
    todo = ~valid[row]
    fit = np.unique(disk[todo])
    out = np.full(n, np.nan)
    if not len(fit):
        return out, out.copy()
    sel = np.isin(disk, fit)
    row, disk = row[sel], disk[sel]
    order = np.argsort(disk, kind="stable")
    row, disk = row[order], disk[order]
    slot = np.arange(len(disk)) - np.searchsorted(disk, disk)
    q = np.searchsorted(fit, disk)
    k = int(slot.max()) + 1
    ang = np.full((len(fit), k), np.nan)
    ang[q, slot] = np.arctan2(py[row] - y[disk], px[row] - x[disk])
    test = np.zeros((len(fit), k), bool)
    test[q, slot] = ~valid[row]
    known = np.zeros((len(fit), k), bool)
    known[q, slot] = valid[row]
    fits = fit_disks(img, x[fit], y[fit], r[fit], ang, test, known=known, blur=blur, cap=cap,
                     radius=radius, rng=rng)
    ev = fits.evidence[q, slot]
    fn = fits.forces[q, slot, 0]
    t = test[q, slot]
    # the smaller evidence over a contact's disks (a disk not fitted gives NaN), and the
    # larger fitted normal force
    worst = np.full(n, np.inf)
    np.minimum.at(worst, row[t], np.nan_to_num(ev[t], nan=-np.inf))
    force = np.full(n, -np.inf)
    np.maximum.at(force, row[t], np.nan_to_num(fn[t], nan=np.inf))
    tested = (worst < np.inf) & (worst > -np.inf)
    out[tested] = worst[tested]
    f_out = np.full(n, np.nan)
    ok = tested & np.isfinite(force)
    f_out[ok] = force[ok]
    return out, f_out


def _probe_g2(field, from_image, x, y, r, a, b, xc, yc, wa, wxf, wyf, *, probe):
    """The smaller probe G^2 of each disk and wall candidate (photo.contact_g2 geometry)."""
    nd = len(a)
    side_k = np.concatenate([a, b, wa])
    cx = np.concatenate([xc, xc, wxf])
    cy = np.concatenate([yc, yc, wyf])
    rmin = np.minimum(r[a], r[b])
    rad = probe * np.concatenate([rmin, rmin, r[wa]])
    dx, dy = x[side_k] - cx, y[side_k] - cy
    d = np.hypot(dx, dy)
    d = np.where(d > 0, d, 1.0)
    if from_image:
        # no G^2 map: the sparse probes of the image (the same discs, centres rounded)
        s = rad + 1.0  # photo.contact_g2's default inset: the probe clears the rim by 1 px
        g = probe_means(field, cx + s * dx / d, cy + s * dy / d, rad, from_image=True)
    else:
        # on a map: the probes of photo.contact_columns, so the column is the same number
        # whichever stage writes it last (the sparse probes differed from them by up to 38 %)
        g = probe_g2(field, x[side_k], y[side_k], cx, cy, rad)
    return np.concatenate([np.fmin(g[:nd], g[nd:2 * nd]), g[2 * nd:]])
