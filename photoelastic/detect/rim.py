"""The physical edge of a frame's disks behind an optical rim, from their mean edge profile.

Real disks rarely show a clean step at their edge: back-lit disks have a dark refraction band
just inside it, some rigs a bright halo just outside, dark-field disks a band of their own
light. The detector's fits take the steepest part of the whole rim as the edge, so such a
rim moves every radius of the frame by the same fraction of its width (~0.4-0.8 px for a
1.5 px band of 30-50 % contrast). Because the optics are the frame's, the shift is common:
:func:`rim_offset` averages the radial profile of every free rim (rays that do not reach
another disk), aligned at the fitted radius, and fits it twice by variable projection:
a blurred step alone, and a blurred step with a one-sided exponential band inside and one
outside it (widths free, amplitudes of any sign). When the bands describe the profile
clearly better, the physical edge is the second model's step (the boundary between the
inner and the outer band), and the offset of it from the plain step's position is added
to every radius.
"""

from __future__ import annotations

import logging
import warnings
from typing import NamedTuple

import cv2
import numpy as np
import pandas as pd
from scipy.optimize import least_squares
from scipy.special import log_ndtr, ndtr

from photoelastic import schema
from photoelastic._shared.geometry import roi_bounds
from photoelastic._shared.masks import fill_disks
from photoelastic.detect.touching import touch_offset

log = logging.getLogger(__name__)

#: profile samples, px from the fitted radius (inside, outside) and their step
_E_IN, _E_OUT, _STEP = 6.0, 6.0, 0.25
#: the band model must leave at most this fraction of the plain step's residual (RMS) to
#: be taken: a rim the step describes needs no correction
MIN_GAIN = 0.5
#: a band's amplitude must reach this fraction of the step's (the issue's rims: 10-50 %)
MIN_BAND = 0.1
#: narrowest band, px: a narrower one is the shape of the blurred step itself (anti-aliased
#: coverage through a narrow blur is not a Gaussian step), not a rim (real ones: 1-4 px)
_MIN_W = 0.7
#: a band's amplitude must stay below this fraction of the step's
MAX_BAND = 1.0
#: corrections smaller than this (px) are below the fits' own accuracy and not applied
MIN_OFFSET = 0.1
#: largest correction, px and fraction of the mean radius (a larger "rim" is not a rim)
MAX_OFFSET = 4.0
MAX_OFFSET_R = 0.15
#: disks whose free rims make the mean profile (spread over the frame's list): 256 disks'
#: ~2000-4000 free rays leave the fitted edge within ~0.01 px of all 500's, at half the cost
PROFILE_DISKS = 256


class RimFit(NamedTuple):
    """Result of :func:`rim_offset`: ``offset`` px to add to every radius (0 when not
    applied), the band model's ``sigma``, ``w_in``, ``w_out`` (px) and its residual as a
    fraction of the plain step's (``gain``), and the number of disks averaged; ``touch``:
    the correction the touching pairs then add (:func:`photoelastic.detect.touching.
    touch_offset`, px; 0 when none)."""

    offset: float
    sigma: float
    w_in: float
    w_out: float
    gain: float
    n_disks: int
    touch: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready fields (frame.json), NaN as None."""
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in self._asdict().items()}


def border_flags(x, y, r, shape) -> np.ndarray:
    """Disks cut by the image border: the circle leaves the box of pixel centres by more
    than a quarter pixel (its rim within a quarter pixel of the edge, where it is cut)."""
    h, w = shape[:2]
    return (x - r < -0.25) | (y - r < -0.25) | (x + r > w - 0.75) | (y + r > h - 0.75)


def apply_rim(img: np.ndarray, x, y, r, *, rmin: float) -> tuple[np.ndarray, RimFit]:
    """Radii moved to the physical edge by :func:`rim_offset`, then by the touching pairs
    (:func:`photoelastic.detect.touching.touch_offset`), never below rmin / 2."""
    fit = rim_offset(img, x, y, r)
    if fit.offset:
        log.info("optical rim: radii moved %+.2f px to the physical edge (%d disks)",
                 fit.offset, fit.n_disks)
    r1 = np.maximum(np.asarray(r, float) + fit.offset, 0.5 * float(rmin))
    touch = touch_offset(x, y, r1, rim=fit.offset)
    if touch:
        log.info("touching pairs: radii moved %+.2f px (%s)", touch,
                 "half the gap touching pairs showed" if touch > 0
                 else "the rim correction taken back as far as touching pairs overlapped")
    return np.maximum(r1 + touch, 0.5 * float(rmin)), fit._replace(touch=touch)


def correct_rim(image: np.ndarray, disks: pd.DataFrame, *, rmin: float,
                roi=None) -> tuple[pd.DataFrame, RimFit]:
    """:func:`apply_rim` on a disks table (x, y, r, border) found on ``image`` (H, W):
    what ``photoelastic.detect.disks(rim=True)`` does, with the fit returned. ``roi``
    (x0, y0, x1, y1), px: the box the disks were found in (rays leave it as they leave the
    image: beyond it are disks nobody detected, whose light is not this disk's profile)."""
    ok = np.isfinite(disks[[schema.X, schema.Y, schema.R]].to_numpy(float)).all(axis=1)
    ok &= disks[schema.R].to_numpy(float) > 0
    img = np.asarray(image, np.float32)
    x0 = y0 = 0
    if roi is not None and img.ndim == 2:
        box = roi_bounds(roi, img.shape)
        if box is None:
            return disks, rim_offset(np.zeros((1, 1), np.float32), [], [], [])
        x0, y0, x1, y1 = box
        img = img[y0:y1, x0:x1]
    if not len(disks) or not ok.any() or img.ndim != 2:
        return disks, rim_offset(np.zeros((1, 1), np.float32), [], [], [])
    if not np.isfinite(img).all():
        img = np.where(np.isfinite(img), img, np.float32(np.nanmedian(img)))
    x, y, r = (disks[c].to_numpy(float)[ok] for c in (schema.X, schema.Y, schema.R))
    x, y = x - x0, y - y0
    r2, fit = apply_rim(img, x, y, r, rmin=rmin)
    out = disks.copy()
    rr = out[schema.R].to_numpy(float).copy()
    rr[ok] = r2
    out[schema.R] = rr
    if schema.BORDER in out.columns:
        bb = out[schema.BORDER].to_numpy(bool).copy()
        bb[ok] = border_flags(x, y, r2, img.shape)
        out[schema.BORDER] = bb
    return out, fit


def mean_profile(img: np.ndarray, x, y, r, *,
                 n_rays: int = 32) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean radial profile of the free rims, sign-aligned so the disk side is the higher.

    Returns
    -------
    e : (E,) px from the fitted radius (negative inside); prof : (E,) the mean profile
    (NaN where no sample), the level far outside subtracted; n : disks averaged.
    """
    x, y, r = (np.asarray(v, np.float64) for v in (x, y, r))
    e = np.arange(-_E_IN, _E_OUT + 1e-9, _STEP)
    h, w = img.shape
    lab = np.zeros((h, w), np.int32)
    # each disk's area, grown by 1.5 px: a ray sample there belongs to that disk (or the gap
    # of a touching pair) and leaves this disk's profile
    fill_disks(lab, x, y, r + 1.5, np.arange(1, len(x) + 1))
    # the frame's mean profile from at most PROFILE_DISKS of them, spread over the list
    pick = np.unique(np.linspace(0, len(x) - 1, PROFILE_DISKS).round().astype(int)) \
        if len(x) > PROFILE_DISKS else np.arange(len(x))
    t = np.linspace(0.0, 2.0 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    acc = np.zeros(len(e))
    cnt = 0
    for k0 in range(0, len(pick), 256):
        k = pick[k0:k0 + 256]
        rho = r[k, None, None] + e[None, None, :]
        mx = (x[k, None, None] + rho * c[None, :, None]).astype(np.float32)
        my = (y[k, None, None] + rho * s[None, :, None]).astype(np.float32)
        flat_x, flat_y = mx.reshape(len(k), -1), my.reshape(len(k), -1)
        v = cv2.remap(img, flat_x, flat_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=np.nan).reshape(mx.shape)
        ix = np.clip(np.rint(mx).astype(np.int64), 0, w - 1)
        iy = np.clip(np.rint(my).astype(np.int64), 0, h - 1)
        owner = lab[iy, ix]
        other = (owner != 0) & (owner != (k[:, None, None] + 1))
        v[other] = np.nan
        # a ray that meets another disk anywhere outside this one is not a free rim
        bad = np.isnan(v[:, :, e > 0]).any(axis=2) | np.isnan(v).all(axis=2)
        v[bad] = np.nan
        ok_rays = (~bad).sum(axis=1)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)    # disks without a free ray
            p = np.nanmean(v, axis=1)
        use = ok_rays >= max(4, n_rays // 8)
        p = p[use]
        if not len(p):
            continue
        # rows that are all NaN (no usable ray) were dropped by ``use`` above
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            inner = np.nanmean(p[:, (e >= -3.0) & (e < 0.0)], axis=1)
            outer = np.nanmean(p[:, (e > 1.0) & (e <= 4.0)], axis=1)
            far = np.nanmean(p[:, e >= _E_OUT - 1.5], axis=1)
        sign = np.where(inner >= outer, 1.0, -1.0)
        q = sign[:, None] * (p - far[:, None])
        fin = np.isfinite(q).all(axis=1)
        acc += q[fin].sum(axis=0)
        cnt += int(fin.sum())
    prof = acc / cnt if cnt else np.full(len(e), np.nan)
    return e, prof, cnt


def _basis(e: np.ndarray, e0: float, sigma: float, w_in: float, w_out: float,
           bands: bool) -> np.ndarray:
    """Columns: constant, blurred step (1 inside), blurred inner and outer bands.

    A one-sided exponential band exp(u / w) (u < 0) seen through a Gaussian blur sigma is
    exp(u / w + sigma^2 / 2 w^2) Phi(-(u + sigma^2 / w) / sigma) (evaluated in logs).
    """
    u = e - e0
    cols = [np.ones_like(e), ndtr(-u / sigma)]
    if bands:
        for w, sgn in ((w_in, 1.0), (w_out, -1.0)):
            a = sgn * u / w + 0.5 * (sigma / w) ** 2
            cols.append(np.exp(a + log_ndtr(-(sgn * u + sigma ** 2 / w) / sigma)))
    return np.column_stack(cols)


def _fit(e, prof, bands: bool):
    """(params, rms) of the step (bands=False: e0, sigma) or the band model."""
    def resid(p):
        w_in, w_out = (p[2], p[3]) if bands else (1.0, 1.0)
        X = _basis(e, p[0], p[1], w_in, w_out, bands=bands)
        beta, *_ = np.linalg.lstsq(X, prof, rcond=None)
        return X @ beta - prof
    best = None
    lo = [-_E_IN + 1, 0.3] + ([_MIN_W, _MIN_W] if bands else [])
    hi = [_E_OUT - 1, 4.0] + ([5.0, 5.0] if bands else [])
    # the plain step starts at the detector's fit; the band model's step may sit a band
    # width away from it, either side
    for e0 in ((-1.0, 0.0, 1.0) if bands else (0.0,)):
        p0 = np.array([e0, 1.0] + ([1.5, 1.5] if bands else []), float)
        res = least_squares(resid, p0, bounds=(lo, hi), max_nfev=60)
        if best is None or res.cost < best.cost:
            best = res
    assert best is not None
    p = best.x
    w_in, w_out = (float(p[2]), float(p[3])) if bands else (1.0, 1.0)
    X = _basis(e, float(p[0]), float(p[1]), w_in, w_out, bands=bands)
    beta, *_ = np.linalg.lstsq(X, prof, rcond=None)
    return p, float(np.sqrt(np.mean(best.fun ** 2))), beta


def rim_offset(img: np.ndarray, x, y, r, *, min_disks: int = 5) -> RimFit:
    """The radius correction of a frame whose disks show an optical rim.

    Parameters
    ----------
    img : (H, W) float32 detection image (any polarity: each disk's profile is aligned so
        its side of the rim is the higher).
    x, y, r : (N,) fitted circles, px.
    min_disks : fewest free-rim disks to fit the mean profile (fewer: no correction).

    Returns
    -------
    RimFit; ``offset`` is 0 unless the band model leaves at most ``MIN_GAIN`` of the step's
    residual and the step moves by ``MIN_OFFSET`` .. min(``MAX_OFFSET``, ``MAX_OFFSET_R`` r) px.
    """
    x, y, r = (np.asarray(v, float) for v in (x, y, r))
    nan = RimFit(0.0, float("nan"), float("nan"), float("nan"), float("nan"), 0)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)
    x, y, r = x[ok], y[ok], r[ok]
    if len(r) < min_disks:
        return nan
    e, prof, n = mean_profile(np.asarray(img, np.float32), x, y, r)
    if n < min_disks or not np.isfinite(prof).all():
        return nan._replace(n_disks=n)
    p0, rms0, _ = _fit(e, prof, bands=False)
    p1, rms1, beta = _fit(e, prof, bands=True)
    gain = rms1 / rms0 if rms0 > 0 else 1.0
    offset = float(p1[0] - p0[0])
    cap = min(MAX_OFFSET, MAX_OFFSET_R * float(np.mean(r)))
    # a rim is a band of real contrast beside the step, not a slight misfit of its shape
    # and smaller than the step: a "band" larger than it is the edge itself, shifted
    amp = max(abs(beta[2]), abs(beta[3])) / max(abs(beta[1]), 1e-12)
    band = MIN_BAND <= amp <= MAX_BAND
    use = gain <= MIN_GAIN and band and MIN_OFFSET <= abs(offset) <= cap
    fit = RimFit(offset if use else 0.0, float(p1[1]), float(p1[2]), float(p1[3]), gain, n)
    log.debug("rim amplitudes step %.3f in %.3f out %.3f", beta[1], beta[2], beta[3])
    log.debug("rim profile of %d disks: band model residual %.2f of the step's, edge %+.2f px "
              "(%s)", n, gain, offset, "applied" if use else "not applied")
    return fit
