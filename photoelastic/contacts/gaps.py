"""Visible gaps: a candidate pair whose line of centres shows the background between its rims.

Detected radii and centres are good to ~1-2 px on real frames, so the candidate window
(the touching peak plus four of its widths) holds near misses whose true gap is a few px:
on incline-flow (lit disks in a dark field, every disk above the spot threshold) all nine
false loaded contacts were such pairs, with their gap plainly dark on the image. Two disks
that touch leave no background between them: along the line of centres the light stays
at the level of their rims (brighter where the contact is loaded). The *dip* of a pair is
how far the light between its two rims falls from the dimmer rim towards the background,

    dip = (min(rim_a, rim_b) - min between the rims) / (min(rim_a, rim_b) - background),

each rim the brightest point within ``MARGIN`` px inside the detected rim on the line of
centres of the image lightly smoothed (``SMOOTH`` px). A pair whose dip exceeds
``DIP_MAX`` (the light falls more than half-way to the background) shows a gap and is no
contact. The test needs disks that stand out from the background in the image (lit disks
in dark field, dark disks on a bright field: the particle image); where they do not (a
dark-field frame whose unloaded disks are as dark as the background, or a pair whose dimmer
rim is not ``MIN_CONTRAST`` noise sigmas off the background) the dip is NaN and decides
nothing. Nor does it where touching pairs themselves dip (:func:`dip_applies`: dark
optical rims meet in a dark line at a contact, as on pegs-step09).
"""

from __future__ import annotations

import cv2
import numpy as np

from photoelastic._shared.images import diff_sigma, sample_bilinear
from photoelastic.contacts.levels import _background_level

#: a pair shows a gap when the light between its rims falls more than this fraction of the
#: way from the dimmer rim to the background (the half-way level, as for "lit" disks)
DIP_MAX = 0.5
#: the rims are sought this far (px) on each side of the detected rim: the detector's
#: error on real frames (1-2 px) plus a glowing rim band's width (~2 px)
MARGIN = 4.0
#: smoothing of the image (Gaussian sigma, px) before the profiles: pixel noise, not edges
SMOOTH = 0.7
#: the disks (and each pair's dimmer rim) must stand this many noise sigmas off the
#: background for the dip to mean anything
MIN_CONTRAST = 5.0
#: profile step along the line of centres, px
STEP = 0.5
#: the test applies on a frame whose touching pairs (the core of the touching peak, within
#: one width of it) show merged rims: their median dip at most this (incline-flow,
#: brightfield-box: 0.0; pegs-step09, whose dark optical rims meet in a dark line at a
#: contact: 0.31)
TOUCH_DIP = 0.1
#: fewest core pairs for that median
MIN_CORE = 10
#: the core's half-width (px) without a measured touching peak (a fixed tolerance): the
#: detector's gap error on real frames
FIXED_CORE = 1.0


def gap_dips(image, x, y, r, a, b) -> np.ndarray:
    """The dip of each disk pair (a[k], b[k]) (module docstring); NaN where undefined.

    Parameters
    ----------
    image : (H, W) float, the particle image (disks distinct from the background).
    x, y, r : (N,) disk centres and radii, px.
    a, b : (M,) int, the pairs' disk indices.

    Returns
    -------
    (M,) float: 0 for a pair whose rims merge, ~1 for a gap at the background level.
    """
    a = np.asarray(a, int)
    b = np.asarray(b, int)
    out = np.full(len(a), np.nan)
    img = np.asarray(image, np.float32)
    if not len(a) or img.ndim != 2 or len(x) < 3:
        return out
    fin = np.isfinite(img)
    if not fin.all():
        img = np.where(fin, img, np.float32(np.median(img[fin]) if fin.any() else 0.0))
    bg = _background_level(img, x, y, r)
    level = _interior_level(img, x, y, r)
    sigma = diff_sigma(np.diff(img[::max(1, img.shape[0] // 200)], axis=1).ravel())
    if not (np.isfinite(bg) and np.isfinite(level)) or abs(level - bg) <= MIN_CONTRAST * sigma:
        return out
    if level < bg:          # dark disks on a bright field: the same test on the negative
        img, bg = -img, -bg
    sm = cv2.GaussianBlur(img, (0, 0), SMOOTH)
    dx, dy = x[b] - x[a], y[b] - y[a]
    d = np.hypot(dx, dy)
    d = np.where(d > 0, d, 1.0)
    ux, uy = dx / d, dy / d
    ea, eb = r[a], d - r[b]                  # the two detected rims on the line, from a
    s0 = np.minimum(ea, eb) - MARGIN
    s1 = np.maximum(ea, eb) + MARGIN
    n = np.ceil((s1 - s0) / STEP).astype(int) + 1
    k = np.arange(int(n.max()))
    t = s0[:, None] + STEP * k[None, :]
    inside = k[None, :] < n[:, None]
    px = (x[a, None] + t * ux[:, None]).astype(np.float32)
    py = (y[a, None] + t * uy[:, None]).astype(np.float32)
    prof = sample_bilinear(sm, px, py)
    prof[~inside] = np.nan
    # each rim: the brightest sample on its own disk's side, from MARGIN px inside the
    # detected rim to 1 px beyond it (a window reaching across the gap finds the other rim)
    ka = _argmax_in(prof, t, ea - MARGIN, ea + 1.0)
    kb = _argmax_in(prof, t, eb - 1.0, eb + MARGIN)
    rows = np.arange(len(a))
    ra, rb = prof[rows, ka], prof[rows, kb]
    lo_k, hi_k = np.minimum(ka, kb), np.maximum(ka, kb)
    between = (k[None, :] >= lo_k[:, None]) & (k[None, :] <= hi_k[:, None]) & inside
    low = np.nanmin(np.where(between, prof, np.inf), axis=1)
    rim = np.fmin(ra, rb)
    s_sm = sigma / (2.0 * np.sqrt(np.pi) * SMOOTH)   # noise of the smoothed image
    ok = np.isfinite(rim) & np.isfinite(low) & (rim - bg > MIN_CONTRAST * max(s_sm, 1e-12))
    out[ok] = np.clip((rim[ok] - low[ok]) / (rim[ok] - bg), 0.0, None)
    return out


def _argmax_in(prof, t, lo, hi):
    """Column of the largest finite sample of each row at positions lo..hi (px, per row)."""
    near = (t >= lo[:, None] - 1e-9) & (t <= hi[:, None] + 1e-9)
    v = np.where(near & np.isfinite(prof), prof, -np.inf)
    return np.argmax(v, axis=1)


def _interior_level(img, x, y, r) -> float:
    """Median of the image on a ring at half the radius of every disk (NaN if none)."""
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    px = (x[:, None] + 0.5 * r[:, None] * np.cos(t)).astype(np.float32)
    py = (y[:, None] + 0.5 * r[:, None] * np.sin(t)).astype(np.float32)
    v = sample_bilinear(img, px, py)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def dip_applies(dips, rel, width) -> bool:
    """Whether the frame's touching pairs show merged rims: the median dip of the disk pairs
    within one peak ``width`` (px; NaN: ``FIXED_CORE``) of the touching gap (``rel``: gaps
    relative to it) is at most ``TOUCH_DIP``, over at least ``MIN_CORE`` such pairs."""
    if not np.isfinite(width):
        width = FIXED_CORE
    core = np.asarray(dips)[np.abs(np.asarray(rel)) <= width]
    core = core[np.isfinite(core)]
    return len(core) >= MIN_CORE and float(np.median(core)) <= TOUCH_DIP
