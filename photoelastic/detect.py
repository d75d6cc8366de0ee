"""Disk detection: coarse gradient voting, then sub-pixel edge-ring refinement.

The heart is :func:`disks`. It works on any single 2-D signal in which a disk's rim
is an intensity step: the particle (unpolarised) image, one colour channel, or a
dark-field fringe image where disks are seen by their own photoelastic light.

Algorithm (details, figures and tuning in ``docs/detection.md``):

1. *Normalise*: non-finite pixels are filled, intensities are rescaled between robust
   percentiles; for "dark" disks the image is inverted so later steps see bright disks.
2. *Coarse*: on a copy shrunk so that the smallest radius is ~7 px, every strong-gradient
   pixel votes for centres up-gradient at all radii in the range (a signed radial-symmetry
   transform, 1/r weighted); accumulator peaks are candidates, with up to two radius
   hypotheses each from the mean inward gradient on rays around them.
3. *Polarity* ("auto"): both signs are voted; the 100 strongest candidates of each are
   fitted cheaply and the better-fitting sign wins. The other sign is run as well when it
   scores >= 0.6 of the winner (frames holding both: dim disks with bright rims and bright
   loaded disks); the two results are merged by quality.
4. *Refine* (full resolution, all disks at once, no per-disk Python loop): intensity
   profiles on rays through the candidate rim are sampled with ``cv2.remap``.
   First a wide pass takes the edge on each ray at the sub-pixel peak of the outward drop
   and a robust (Tukey IRLS) least-squares fit of ``rho = R + dx cos t + dy sin t`` updates
   centre and radius; overlapping candidates are suppressed by quality. A narrow pass
   repeats this with rays that end at a touching neighbour left out. Two final passes fit a
   blurred-step model to every sample of each ray by linear least squares (one matrix
   product for all rays), with the touching neighbour's rim, whose position along the ray
   is known from its own fit, as a second step in the same fit: the rays at contacts then
   count instead of being dropped (only closed gaps, < 1 px, are left out).
   The step template's width is the assumed optical blur (``blur``, 1 px) combined with
   our smoothing and the sampling, or, with ``blur="auto"``, measured on the mean profile
   of the free rims; the curvature shift of the whole blurred rim is removed.
   At high noise (> 10 % of the robust range) the coarse vote and the peak-mode passes
   work on a smoother copy and poor candidates get a second wide fit.
5. *Quality* = fraction of usable rays (inside the image, not at a closed contact) whose
   edge is a fit inlier with a contrast well above the noise, scaled down when the inliers
   bunch on one side of the usable rim and when part of it steps the wrong way (corners,
   bars, clamps). Disks cut by the image border are kept and flagged in ``border``. A rim
   that is a band of light rather than a step (dark-field frames) keeps the quality the
   peak pass gave it when the step model fits it worse.
6. *Holes* (dark-field frames, where the darkest pixels are the background): "disks" whose
   interior is at the background's level (a patch of background ringed by lit disks) are
   removed.

:func:`chroma` gives the particle signal of bright-field colour frames (coloured disks on
a neutral back-light).
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from . import diskfit, schema

log = logging.getLogger(__name__)

POLARITIES = ("auto", "bright", "dark")

# Smallest radius (px) at the coarse scale: big enough for a clean vote, small enough to be fast.
_COARSE_R = 7.0
# Smoothing (px) of the full-resolution image before edge profiles: averages noise along
# and across the rim; the edge position of a blurred step is unbiased under it.
_SMOOTH = 1.0
# A ray whose edge point lies closer than this to a neighbour's rim (px) sees a blurred,
# biased gap rather than an edge: it is left out of the narrow fit and of the quality.
_CONTACT_GAP = 3.0
# Narrow refinement passes after the wide first fit: (half window px, step-model fit?).
_NARROW_PASSES = ((3.0, False), (3.0, True), (3.0, True))
# Model passes drop a ray only where the neighbour's rim is closer than this (px): there the
# two steps cannot be told apart.
_CLOSED_GAP = 1.0
# The wide first fit keeps candidates down to this fraction of min_quality: a disk whose
# coarse circle was poor often fits badly at first and well after the narrow passes.
_FIRST_PASS_Q = 0.2
# The same above _HIGH_NOISE: there a real disk's wide first fit often keeps only a few
# inlier rays (bright field at 20 % noise: 3 of 600 disks lost at 0.2, 0 at 0.05), and
# the narrow passes and min_quality still decide.
_FIRST_PASS_Q_NOISY = 0.05
# (only where the pixel fit may run: its evidence, not the ray quality, keeps those disks)
# A ray's edge counts when its contrast exceeds this many standard errors of a ray's
# contrast, measured as ~0.45 sigma_n for both edge estimators (robust spread over the rays
# of 20 %-noise synthetic scenes). Two are enough: the quality sums many rays, and a noise
# ray must also land within the inlier tolerance. (Five times an assumed 0.3 sigma_n, i.e.
# ~3.3 real standard errors, rejected half the rim of bright-field disks with a per-ray SNR
# of ~3.5: 15 of 120 disks found on the scene.)
_TAU_SIGMAS = 2.0
_RAY_CONTRAST_SE = 0.45
# Gaussian smoothing (coarse px) before the coarse gradients, used only when the noise
# (normalised units) exceeds _HIGH_NOISE: there the gradient direction scatters and
# smears a large disk's vote over r x the angle error, and smoothing at the coarse scale
# (where ~1 coarse px accuracy is all that is needed) keeps the peak sharp. On clean frames
# it costs recall instead: it blurs the narrow gaps of touching, fringed disks
# (brightfield-box: 38 disks with it, 43 without).
_COARSE_BLUR = 1.0
_HIGH_NOISE = 0.1
# Extra smoothing (px) of the image the peak-mode passes (wide and first narrow) see, at the
# same noise level: there the sharpest drop on a ray is often a noise spike and the circle
# walks off (bright field, 20 % noise: 195 of 200 found without, 198 with). The model
# passes, which fit every sample, keep the 1 px image; a symmetric edge does not move under
# smoothing, so this costs only a little of the peak passes' resolution.
_PEAK_EXTRA = 1.0
# blur="auto" uses the measured edge width only within this factor range of the default
# template: the +-3 px window and the linearised fit are built for edges ~1-2 px wide, and a
# much wider "edge" is usually not a blurred step (JPEG chroma subsampling, soft ramps).
_WIDTH_TRUST = (0.67, 1.5)
# Greedy suppression after the wide first fit: two circles clash when they overlap by more
# than this fraction of the smaller radius + 1 px. Pressed disks can overlap in the image
# by a fifth of a radius (synthetic jammed scenes at 6 % mean overlap: up to 5.7 px on 20 px
# disks, and 0.15 dropped 2-3 disks in 100 there); brightfield-box's red channel: 29 -> 39
# fringed disks found at 0.25, incline-flow 396 -> 399 (12 new, 9 re-fitted or lost); the
# particle-image figures of scripts/bench_detect.py are unchanged.
_FIRST_OVERLAP = 0.25
# Candidates (the strongest by votes) on which "auto" polarity is decided.
_POLARITY_VOTERS = 100
# "auto" also runs the other polarity when its vote is at least this fraction of the winner's.
_SECOND_POLARITY = 0.6


# Pixel fit ("auto"): run when the pixel noise is at least this fraction of the rim
# contrast. Below it the ray fit is already within ~0.06 px (jammed scenes, r 20-44 px) and
# the pixel fit, about as costly as the rest of detection, gains ~0.02 px; above it the ray
# fit's error grows ~1.5x faster with noise than the pixel fit's (20 % noise: 0.22 against
# 0.15 px; docs/detection.md).
_PIXEL_FIT_NOISE = 0.12
# Share of a disk's pixels the pixel fit's robust weights must keep for its contrast to
# count as evidence of a disk, and the share of the frame's median disk contrast it must
# reach (see _fit_polarity; the weak real disks of the bright-field 20 % noise scenes
# measure 0.81-0.97 of it).
_PIXEL_INLIERS = 0.95
_PIXEL_EVIDENCE = 0.5
# Floor of the pixel fit's edge width (px): the pixel's own area, sigma sqrt(1/12).
_MIN_PIXEL_WIDTH = 0.3


def radius_range_px(radius_mm, px_per_mm: float) -> tuple[float, float]:
    """Convert a radius or radius range in millimetres to pixels.

    Parameters
    ----------
    radius_mm : float or (float, float)
        One radius (monodisperse) or ``(min, max)`` in mm.
    px_per_mm : float
        Image scale, pixels per millimetre (> 0).

    Returns
    -------
    (rmin, rmax) : tuple of float, px
    """
    if not (np.isfinite(px_per_mm) and px_per_mm > 0):
        raise ValueError(f"px_per_mm: expected a positive number, got {px_per_mm!r}")
    lo, hi = (radius_mm, radius_mm) if np.ndim(radius_mm) == 0 else tuple(radius_mm)
    if not 0 < lo <= hi:
        raise ValueError(f"radius_mm: expected 0 < min <= max, got {radius_mm!r}")
    return float(lo) * px_per_mm, float(hi) * px_per_mm


def chroma(rgb) -> np.ndarray:
    """Colour saturation max(R, G, B) - min(R, G, B) of an (H, W, 3) image, float32 (H, W).

    The particle signal for coloured disks on a white or grey back-light (bright-field
    colour frames): the background is neutral (~0) while a disk stays coloured, fringes
    included, so its rim is a clean step where any single channel is cut by dark fringes.
    """
    a = np.asarray(rgb, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"rgb: expected an (H, W, 3) array, got shape {a.shape}")
    a = a[..., :3]
    return (a.max(axis=2) - a.min(axis=2)).astype(np.float32)


def empty_disks() -> pd.DataFrame:
    """An empty disks table with the contract's columns and dtypes."""
    return pd.DataFrame({
        schema.ID: pd.Series(dtype=np.int64), schema.X: pd.Series(dtype=np.float64),
        schema.Y: pd.Series(dtype=np.float64), schema.R: pd.Series(dtype=np.float64),
        schema.QUALITY: pd.Series(dtype=np.float64), schema.BORDER: pd.Series(dtype=bool)})


# ------------------------------------------------------------------------------------------
# public entry point
# ------------------------------------------------------------------------------------------

def disks(image, *, radius_range, polarity="auto", refine=True, min_quality=0.3,
          max_disks=None, roi=None, prior=None, blur=1.0, downscale=1.0, pixel_fit="auto",
          rng=None) -> pd.DataFrame:
    """Find disks in one image, with sub-pixel centres and radii.

    Parameters
    ----------
    image : array (H, W) float
        The particle signal, or the fringe image when that is all there is; nominally in
        [0, 1] (any range works: it is rescaled). A (H, W, C) array is averaged over C.
        NaN/inf pixels are filled from their surroundings (inpainted) before detection,
        so a missing patch reads as its neighbourhood, not as an edge.
    radius_range : (float, float)
        Smallest and largest disk radius, px (see :func:`radius_range_px` for mm).
    polarity : {"auto", "bright", "dark"}
        "bright": disks brighter than the background (dark-field frames, particle images
        on black); "dark": disks darker (bright-field, back-lit). "auto" fits the 100
        strongest candidates of each sign cheaply and runs the sign that fits better; the
        other sign too when it scores >= 0.6 of the winner (frames holding both kinds),
        keeping its disks not cut by the border. A given polarity is ~20 % faster.
    refine : bool
        Sub-pixel edge refinement. False returns the coarse centres (~f/3 px accurate,
        f = rmin / 7) with the quality of the first wide fit.
    min_quality : float in [0, 1]
        Disks whose edge quality is below this are dropped, unless the pixel fit (below)
        finds them (they keep their edge quality).
    max_disks : int or None
        Keep at most this many (the best by quality).
    roi : (x0, y0, x1, y1) or None
        Analyse only this box (px, x1/y1 exclusive); coordinates stay those of ``image``
        and ``border`` means cut by the box edge.
    prior : DataFrame or None
        Disks of the previous frame of a series (columns x, y, r): refined first, from
        their positions, then the image is searched for new disks.
    blur : float or "auto"
        Optical blur of the disk rims (Gaussian sigma, px) that the edge template assumes
        (1.0). "auto" measures the edge width on the free rims of the detected disks and uses
        it when within 0.67-1.5 x the default template (else the default; up to ~2 px
        of optical blur). A wrong template biases touching disks: with 1.0 assumed, radius
        -0.25 px and centre RMS 0.16 px at 1.5 px true blur; with "auto" -0.09 / 0.07 px.
        Isolated disks are unbiased either way to ~0.01 px at low noise.
    downscale : float in (0, 1]
        Detect on the image (or ROI) shrunk by this factor (``cv2.INTER_AREA``), for
        throughput; centres and radii are mapped back to this image's px (pixel centres:
        x + 0.5 = (x_small + 0.5) / factor). 0.5 on jammed scenes with r 20-28 px: ~35 %
        less detection time, centre RMS 0.15 px and radius RMS 0.20 px instead of 0.055
        and 0.046 (docs/benchmarks.md). Keep the shrunk radii above ~7 px.
    pixel_fit : {"auto", True, False}
        Last refinement: a least-squares fit of a blurred-disk intensity model to every
        pixel of a band around each rim (touching disks' rims added, sensor clipping
        modelled; :mod:`photoelastic.diskfit`), whose contrast also keeps disks the ray
        fit found weak (>= half the frame's median disk contrast, on a rim the model
        explains). On jammed scenes (r 20/28 px) at 20 % noise it cuts
        the centre RMS from 0.22 to 0.15 px (half-contrast bright field: 0.47 to 0.29 px,
        recall 0.990 to 0.995) and the radius bias from -0.09 to -0.02 px; it about
        doubles the detection time (4 MP, 520 disks: 0.24 -> 0.48 s). "auto" runs it when
        the pixel noise is >= 0.12 of the median rim contrast, except on a downscaled
        frame (True runs it there, without the clipping model; docs/detection.md).
        Needs ``refine``.
    rng : None, int or numpy.random.Generator
        Accepted for API uniformity; detection is deterministic and does not use it.

    Returns
    -------
    DataFrame
        Columns ``id, x, y, r`` (px), ``quality`` (0..1), ``border`` (bool), one row per
        disk, ids 0..N-1 in raster order of the centres (rows of rmin px, then column).
        Empty with the same columns when nothing is found.
    """
    rmin, rmax = _check_radius_range(radius_range)
    if polarity not in POLARITIES:
        raise ValueError(f"polarity: expected one of {POLARITIES}, got {polarity!r}")
    if not 0.0 <= float(min_quality) <= 1.0:
        raise ValueError(f"min_quality: expected a value in [0, 1], got {min_quality!r}")
    del rng  # deterministic
    if isinstance(blur, str):
        if blur != "auto":
            raise ValueError(f"blur: expected a sigma in px or 'auto', got {blur!r}")
    elif not (np.isfinite(blur) and 0.0 <= float(blur) <= 20.0):
        raise ValueError(f"blur: expected a sigma in px (0..20) or 'auto', got {blur!r}")
    if not (np.isfinite(downscale) and 0.0 < float(downscale) <= 1.0):
        raise ValueError(f"downscale: expected a factor in (0, 1], got {downscale!r}")
    if not (pixel_fit == "auto" or isinstance(pixel_fit, (bool, np.bool_))):
        raise ValueError(f"pixel_fit: expected 'auto', True or False, got {pixel_fit!r}")

    img = np.asarray(image)
    if img.ndim == 3:
        img = img.astype(np.float32).mean(axis=2)
    if img.ndim != 2:
        raise ValueError(f"image: expected a (H, W) array, got shape {np.shape(image)}")
    x_off, y_off = 0, 0
    if roi is not None:
        box = roi_bounds(roi, img.shape)
        if box is None:
            return empty_disks()
        x0, y0, x1, y1 = box
        img, x_off, y_off = img[y0:y1, x0:x1], x0, y0

    sx = sy = 1.0
    srmin, srmax = rmin, rmax
    if downscale < 1.0:
        h, w = img.shape
        img = cv2.resize(np.asarray(img, np.float32),
                         (max(1, round(w * downscale)), max(1, round(h * downscale))),
                         interpolation=cv2.INTER_AREA)
        sx, sy = img.shape[1] / w, img.shape[0] / h
        srmin, srmax = max(2.0, rmin * downscale), max(2.0, rmax * downscale)
    a = _normalise(img)
    if a is None or min(a.shape) < 3:
        return empty_disks()

    pri = None
    if prior is not None and len(prior):
        pri = np.c_[(np.asarray(prior[schema.X], float) - x_off + 0.5) * sx - 0.5,
                    (np.asarray(prior[schema.Y], float) - y_off + 0.5) * sy - 0.5,
                    np.asarray(prior[schema.R], float) * np.sqrt(sx * sy)]
        pri = pri[np.isfinite(pri).all(axis=1) & (pri[:, 2] > 0)]

    # the optical blur is given in the frame's pixels; a shrunk frame sees it shrunk
    sblur = blur if isinstance(blur, str) or downscale >= 1.0 else float(blur) * math.sqrt(sx * sy)
    res = _detect(a, srmin, srmax, polarity=polarity, refine=refine,
                  min_quality=float(min_quality), prior=pri, blur=sblur,
                  # a shrunk frame is detected for throughput: "auto" leaves the fit out
                  pixel_fit=False if (downscale < 1.0 and pixel_fit == "auto") else pixel_fit,
                  downscaled=downscale < 1.0)
    if res is None or len(res) == 0:
        return empty_disks()
    x, y, r, q = res.T
    H, W = a.shape
    # Cut by the border when the circle leaves the box of pixel centres by > a quarter pixel
    # (its rim within a quarter pixel of the image's edge, where the blurred rim is cut).
    border = (x - r < -0.25) | (y - r < -0.25) | (x + r > W - 0.75) | (y + r > H - 0.75)
    if downscale < 1.0:
        x, y, r = (x + 0.5) / sx - 0.5, (y + 0.5) / sy - 0.5, r / np.sqrt(sx * sy)
    df = pd.DataFrame({schema.X: x + x_off, schema.Y: y + y_off, schema.R: r,
                       schema.QUALITY: np.clip(q, 0.0, 1.0), schema.BORDER: border})
    if max_disks is not None and len(df) > max_disks:
        df = df.nlargest(int(max_disks), schema.QUALITY, keep="first")
    # Raster order on a coarse row grid, so ids do not depend on sub-pixel jitter.
    band = np.floor((df[schema.Y] - y_off) / max(rmin, 1.0))
    df = df.assign(_b=band).sort_values(["_b", schema.X], kind="stable").drop(columns="_b")
    df.insert(0, schema.ID, np.arange(len(df), dtype=np.int64))
    return df.reset_index(drop=True)


# ------------------------------------------------------------------------------------------
# stages
# ------------------------------------------------------------------------------------------

def roi_bounds(roi, shape) -> tuple[int, int, int, int] | None:
    """``roi`` (x0, y0, x1, y1), px, x1/y1 exclusive, rounded and clipped to an image of
    ``shape`` (H, W); None when nothing of it is inside."""
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, shape[1]), min(y1, shape[0])
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def _check_radius_range(radius_range):
    try:
        rmin, rmax = (float(v) for v in radius_range)
    except (TypeError, ValueError):
        raise ValueError(
            f"radius_range: expected (rmin, rmax) in px, got {radius_range!r}") from None
    if not (np.isfinite(rmin) and np.isfinite(rmax) and 1.0 <= rmin <= rmax):
        raise ValueError(f"radius_range: expected 1 <= rmin <= rmax px, got {radius_range!r}")
    return rmin, rmax


def _normalise(img):
    """float32 copy rescaled so the robust 0.5-99.5 % range maps to [0, 1]; None if flat."""
    a = img.astype(np.float32, copy=True)
    finite = np.isfinite(a)
    if not finite.all():
        # filled from their surroundings (a NaN blob in the background becomes background);
        # one global level made false edges around it (a NaN disk was found as a disk)
        a[~finite] = np.median(a[finite]) if finite.any() else 0.0
        if finite.any():
            a = cv2.inpaint(a, (~finite).astype(np.uint8), 3, cv2.INPAINT_TELEA)
    step = max(1, int(math.sqrt(a.size / 250_000)))
    sub = a[::step, ::step]
    lo, hi = np.percentile(sub, [0.5, 99.5])
    if not hi - lo > 1e-6 * max(1.0, abs(hi)):
        lo, hi = float(a.min()), float(a.max())
        if not hi - lo > 1e-6 * max(1.0, abs(hi)):
            return None
    a -= lo
    a *= 1.0 / (hi - lo)
    np.clip(a, -0.5, 1.5, out=a)
    return a


def _noise_sigma(a):
    """Robust std of pixel noise (Immerkaer's Laplacian-difference estimator, median form)."""
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    step = max(1, int(math.sqrt(a.size / 250_000)))  # a subsample is plenty for a median
    c = cv2.filter2D(a, -1, k, borderType=cv2.BORDER_REFLECT)[1:-1:step, 1:-1:step]
    if c.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(c)) / 6.0)


def _detect(a, rmin, rmax, *, polarity, refine, min_quality, prior, blur=1.0,
            pixel_fit="auto", downscaled=False):
    f = max(1.0, rmin / _COARSE_R)
    sigma_n = _noise_sigma(a)
    sm = cv2.GaussianBlur(a, (0, 0), _SMOOTH)
    pols = ("bright", "dark") if polarity == "auto" else (polarity,)
    w1 = max(3.0, 1.5 * f + 1.0)  # first search window: covers the coarse error
    trials = []
    shrunk = _shrink(sm, f, blur=_COARSE_BLUR if sigma_n > _HIGH_NOISE else 0.0)
    for pol in pols:
        b = sm if pol == "bright" else 1.0 - sm
        peaks = _coarse_peaks(shrunk, 1 if pol == "bright" else -1, sm.shape, rmin, rmax)
        score = 0.0
        if len(pols) > 1:
            # polarity vote on the strongest candidates with a cheap, sparse-ray fit
            top = _coarse_radii(peaks, limit=_POLARITY_VOTERS)
            top = top[np.argsort(-top[:, 3], kind="stable")[:_POLARITY_VOTERS]]
            if len(top):
                score = float(_refine(b, top[:, :3], window=w1, rmin=rmin, rmax=rmax,
                                      sigma_n=sigma_n, masks=None, n_rays=32)[:, 3].sum())
            log.debug("polarity %s: %d peaks, score %.2f", pol, len(peaks[0]), score)
        trials.append((score, pol, b, peaks))
    trials.sort(key=lambda tr: -tr[0])
    results = []
    for rank, (score, pol, b, peaks) in enumerate(trials):
        # "auto": the other polarity too when it is nearly as plausible (a frame may hold
        # both: dim disks seen by their bright rims, and bright loaded disks)
        if rank > 0 and not score >= _SECOND_POLARITY * trials[0][0]:
            break
        cand = _coarse_radii(peaks)
        if prior is not None and len(prior):
            # previous-frame disks first: they win ties in the suppression below
            cand = np.r_[np.c_[prior, np.full(len(prior), np.inf)], cand]
        fit = _fit_polarity(b, cand, rmin, rmax, w1=w1, sigma_n=sigma_n, refine=refine,
                            min_quality=min_quality, blur=blur,
                            raw=(a, pol == "bright"), pixel_fit=pixel_fit,
                            downscaled=downscaled)
        if rank > 0:
            # The second sign must earn its place: a disk of the minority polarity cut by
            # the border is more often a background hole between disks than a disk.
            H, W = a.shape
            x, y, r = fit[:, 0], fit[:, 1], fit[:, 2]
            inside = (x - r >= -0.25) & (y - r >= -0.25) & (x + r <= W - 0.75) & (y + r <= H - 0.75)
            fit = fit[inside]
        log.debug("polarity %s: %d disks", pol, len(fit))
        results.append(fit)
    fit = np.concatenate(results) if results else np.zeros((0, 4))
    if len(results) > 1:
        # After refinement both members of a moderate overlap are usually real disks, one
        # with a slightly wrong radius: only a gross overlap (a duplicate) is removed here.
        fit = _suppress(fit[np.argsort(-fit[:, 3], kind="stable")], overlap=0.4)
    if len(fit):
        # dark-field frames: a ring of lit disks round a patch of background fits as a
        # "dark disk"; its interior is at the background's level, a real disk's is not
        fit = fit[~_holes(sm, fit)]
    log.debug("detected %d disks", len(fit))
    return fit


def _fit_polarity(b, cand, rmin, rmax, *, w1, sigma_n, refine, min_quality, blur=1.0,
                  raw=None, pixel_fit="auto", downscaled=False):
    """Wide first fit, suppression, narrow contact-masked fits, then (``pixel_fit``) the
    pixel-level fit of :mod:`photoelastic.diskfit` on ``raw`` = (the unsmoothed image, its
    disks are bright), flipped like b; rows (x, y, r, quality)."""
    if len(cand) == 0:
        return np.zeros((0, 4))
    bp = b if sigma_n <= _HIGH_NOISE else cv2.GaussianBlur(b, (0, 0), _PEAK_EXTRA)
    fit = _refine(bp, cand[:, :3], window=w1, rmin=rmin, rmax=rmax, sigma_n=sigma_n,
                  masks=None, n_rays=_n_rays(rmax, 64))
    # At high noise a coarse centre can be off by more than the window (large disks) and
    # moves only part of the way: a second wide fit from there, for the candidates not yet
    # good. Not on clean frames: there it lets false candidates grow into real disks' places
    # (incline-flow: 393 -> 386 disks).
    redo = (fit[:, 3] < min_quality) & (sigma_n > _HIGH_NOISE)
    if redo.any():
        again = _refine(bp, fit[redo, :3], window=w1, rmin=rmin, rmax=rmax, sigma_n=sigma_n,
                        masks=None, n_rays=_n_rays(rmax, 64))
        better = again[:, 3] > fit[redo, 3]
        fit[np.flatnonzero(redo)[better]] = again[better]
    bonus = np.isinf(cand[:, 3]).astype(float)  # prior-seeded candidates first
    noisy = sigma_n > _HIGH_NOISE and pixel_fit is not False and raw is not None
    keep = fit[:, 3] >= (_FIRST_PASS_Q_NOISY if noisy else _FIRST_PASS_Q) * min_quality
    fit, bonus = fit[keep], bonus[keep]
    fit = _suppress(fit[np.lexsort((-fit[:, 3], -bonus))])
    if not refine or len(fit) == 0:
        return fit[(fit[:, 3] >= min_quality) & (fit[:, 3] > 0)]
    K = _n_rays(rmax)
    width = _EDGE_SIGMA if blur == "auto" else _template_width(blur)
    n_model = 0
    for window, model in _NARROW_PASSES:
        if model and n_model == 1 and blur == "auto":
            # after a first model pass the circles are close enough to average their rims
            good = fit[np.argsort(-fit[:, 3], kind="stable")]
            width = _edge_width(b, good[good[:, 3] >= min_quality, :3])
            log.debug("edge width %.3f px (template default %.3f)", width, _EDGE_SIGMA)
            if not _WIDTH_TRUST[0] <= width / _EDGE_SIGMA <= _WIDTH_TRUST[1]:
                width = _EDGE_SIGMA
        n_model += model
        # narrow passes from the improved circles, leaving out rays that end at a contact
        # (the model passes fit the neighbour's rim instead, unless the gap is closed)
        entry = _neighbour_entry(fit[:, :3], K, reach=window + 3.0) if model else None
        masks = (entry[0] < _CLOSED_GAP) if model else _contact_masks(fit[:, :3], K)
        fit = _refine(b if model else bp, fit[:, :3], window=window, rmin=rmin, rmax=rmax,
                      sigma_n=sigma_n, masks=masks, n_rays=K, model=model, entry=entry,
                      width=width, with_contrast=model)
        if not model:
            q_peak = fit[:, 3].copy()
        else:
            fit, contrast = fit
            # A rim that is a bright band (dark-field frames: the light scattered at the
            # disk's edge) rather than a step fits the step template on few rays, though the
            # peak pass sees its outer drop all round (incline-flow, a lit disk: 0.75 peak,
            # 0.36 model). The model pass keeps the position (on steps it is the better
            # estimator), the quality is the better of the two evidences.
            fit[:, 3] = np.where(fit[:, 3] > 0, np.maximum(fit[:, 3], q_peak), 0.0)
    # q = 0 marks a failed fit (too little rim, radius out of range): never returned
    valid = (fit[:, 3] > 0) & np.isfinite(fit).all(axis=1)
    fit, contrast = fit[valid], contrast[valid]
    kept = fit[:, 3] >= min_quality
    keep = kept.copy()
    # The step fitted to a blurred circular rim lies ~sigma^2 / (2 R) inside it, sigma the
    # whole edge width: for the ray fit the template's (optics, our smoothing, sampling),
    # for the pixel fit the optics' and the pixel's.
    corr = np.full(len(fit), width ** 2)
    if raw is not None and kept.any() and _pixel_fit_wanted(pixel_fit, sigma_n,
                                                            contrast[kept]):
        w_pix = math.sqrt(max(width ** 2 - _SMOOTH ** 2 - 1.0 / 6.0, _MIN_PIXEL_WIDTH ** 2))
        # every candidate the ray fit did not reject enters, the weak ones too: their rims
        # are in their neighbours' bands, and at high noise the ray quality undersells them
        img = raw[0] if raw[1] else 1.0 - raw[0]
        pf = diskfit.fit_circles(img, fit[:, :3], width=w_pix, sigma_n=sigma_n,
                                 clip=not downscaled)
        fit[pf.ok, :3] = pf.circles[pf.ok]
        corr[pf.ok] = w_pix ** 2
        ref = pf.contrast[pf.ok & kept]
        if len(ref):
            # The pixel evidence keeps a disk the ray fit found weak (its quality stays the
            # ray fit's): its contrast against the frame's typical disk's (one material,
            # one light), where the model explains its rim (>= 0.95 of its pixels kept by
            # the robust weights: ~0.99 for a disk under Gaussian noise; fringe light
            # inside a rim, which the model does not describe, keeps 0.5-0.9, and there
            # the contrast says little).
            evidence = pf.ok & (pf.inliers >= _PIXEL_INLIERS) \
                & (pf.contrast >= _PIXEL_EVIDENCE * np.median(ref))
            keep |= evidence
        log.debug("pixel fit: %d of %d disks", int(pf.ok.sum()), len(fit))
    fit[:, 2] += corr / (2.0 * fit[:, 2])
    fit = fit[keep]
    return _suppress(fit[np.argsort(-fit[:, 3], kind="stable")], overlap=0.4)


def _pixel_fit_wanted(pixel_fit, sigma_n, contrast):
    """Whether to run the pixel fit: always, never, or ("auto") when the frame's noise is
    at least ``_PIXEL_FIT_NOISE`` of the disks' median rim contrast."""
    if pixel_fit != "auto":
        return bool(pixel_fit)
    c = contrast[contrast > 0]
    return bool(len(c)) and sigma_n >= _PIXEL_FIT_NOISE * float(np.median(c))


def _shrink(b, f, blur=0.0):
    """Copy of b shrunk by ~f (area average), smoothed by ``blur`` coarse px, and its Scharr
    gradients; (s, gx, gy, fx, fy)."""
    H, W = b.shape
    if f > 1:
        w, h = max(3, int(round(W / f))), max(3, int(round(H / f)))
        s = cv2.resize(b, (w, h), interpolation=cv2.INTER_AREA)
        fx, fy = W / w, H / h
    else:
        s, fx, fy = b, 1.0, 1.0
    if blur > 0:
        s = cv2.GaussianBlur(s, (0, 0), blur)
    gx = cv2.Scharr(s, cv2.CV_32F, 1, 0) / 32.0
    gy = cv2.Scharr(s, cv2.CV_32F, 0, 1) / 32.0
    return s, gx, gy, fx, fy


def _coarse(shrunk, sign, shape, rmin, rmax, limit=None):
    """Candidate (x, y, r, score) rows, px, from signed gradient voting on a shrunk copy.

    shrunk is :func:`_shrink` of the bright-disk image; sign -1 flips it (dark disks);
    limit keeps only the strongest peaks (by votes).
    """
    return _coarse_radii(_coarse_peaks(shrunk, sign, shape, rmin, rmax), limit)


def _coarse_peaks(shrunk, sign, shape, rmin, rmax):
    """Accumulator peaks of the signed vote, strongest first; a tuple for _coarse_radii."""
    s, gx, gy, fx, fy = shrunk
    if sign < 0:
        gx, gy = -gx, -gy
    H, W = shape
    fs = 0.5 * (fx + fy)
    r0, r1 = rmin / fs, rmax / fs
    none = (np.zeros(0), np.zeros(0), np.zeros(0), gx, gy, r0, r1, fx, fy)
    mag = np.hypot(gx, gy)
    mref = float(np.percentile(mag[::2, ::2], 99))
    if not mref > 0:
        return none
    sel = mag > 0.2 * mref
    ys, xs = np.nonzero(sel)
    if xs.size == 0:
        return none
    m = mag[sel]
    ux, uy = gx[sel] / m, gy[sel] / m
    wgt = np.minimum(m / mref, 1.0).astype(np.float32)
    pad = int(math.ceil(0.6 * r1)) + 1
    Hp, Wp = s.shape[0] + 2 * pad, s.shape[1] + 2 * pad
    acc = np.zeros(Hp * Wp, np.float32)
    radii = np.arange(math.floor(r0 * 0.9), math.ceil(r1 * 1.1) + 1, 1.0)
    radii = radii[radii >= 1.0]
    for rho in radii:
        # bright disk: the gradient points up-hill, into the disk, at its rim
        cx = np.rint(xs + rho * ux).astype(np.int64) + pad
        cy = np.rint(ys + rho * uy).astype(np.int64) + pad
        ok = (cx >= 0) & (cx < Wp) & (cy >= 0) & (cy < Hp)
        # 1/rho: a full rim gives the same peak at every radius
        acc += np.bincount(cy[ok] * Wp + cx[ok], weights=wgt[ok] / rho, minlength=Hp * Wp
                           ).astype(np.float32)
    acc = cv2.GaussianBlur(acc.reshape(Hp, Wp), (0, 0), 1.0)
    k = 2 * max(1, int(round(0.6 * r0))) + 1
    dil = cv2.dilate(acc, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    # A full one-pixel-wide rim at full weight gives 2 pi (before the blur); 0.08 is a
    # deliberately permissive floor: the edge fit, not the vote, decides what is a disk.
    thr = 0.08
    pk = (acc >= dil) & (acc > thr)
    py, px = np.nonzero(pk)
    score = acc[py, px]
    nmax = int(4 * (H * W) / (math.pi * rmin * rmin)) + 20
    top = np.argsort(-score, kind="stable")[:nmax]
    px, py, score = px[top], py[top], score[top]
    cxs, cys = (px - pad).astype(np.float64), (py - pad).astype(np.float64)
    return cxs, cys, score, gx, gy, r0, r1, fx, fy


def _coarse_radii(peaks, limit=None):
    """Candidate (x, y, r, score) rows, full-resolution px, for the strongest peaks."""
    cxs, cys, score, gx, gy, r0, r1, fx, fy = peaks
    if limit is not None:
        cxs, cys, score = cxs[:limit], cys[:limit], score[:limit]
    if cxs.size == 0:
        return np.zeros((0, 4))
    fs = 0.5 * (fx + fy)
    idx, rad = _ring_radius(gx, gy, cxs, cys, r0, r1)
    cx_full = (cxs[idx] + 0.5) * fx - 0.5
    cy_full = (cys[idx] + 0.5) * fy - 0.5
    return np.c_[cx_full, cy_full, rad * fs, score[idx]]


def _ring_radius(gx, gy, cx, cy, r0, r1, n_rays=32):
    """Radius hypotheses (coarse px) at peaks of the mean inward gradient on rays around
    each centre; returns (centre index, radius) arrays."""
    lo, hi = max(1.0, 0.85 * r0), 1.15 * r1 + 1.0
    rho = np.arange(lo, hi + 0.25, 0.5, dtype=np.float32)
    t = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t).astype(np.float32), np.sin(t).astype(np.float32)
    mx = cx[:, None, None].astype(np.float32) + c[None, :, None] * rho[None, None, :]
    my = cy[:, None, None].astype(np.float32) + s[None, :, None] * rho[None, None, :]
    sx = _remap(gx, mx, my)
    sy = _remap(gy, mx, my)
    inward = -(sx * c[None, :, None] + sy * s[None, :, None])
    inward = np.where(np.isfinite(inward), np.maximum(inward, 0.0), 0.0)
    prof = inward.mean(axis=1)  # (N, S)
    # Up to two radius hypotheses per centre (a small disk among big ones also sees their
    # far rims); the edge fit and the overlap suppression decide between them.
    S = prof.shape[1]
    pp = np.pad(prof, ((0, 0), (1, 1)), constant_values=-1.0)
    locmax = (prof >= pp[:, :-2]) & (prof > pp[:, 2:])
    cand = np.where(locmax, prof, -1.0)
    top = np.argsort(-cand, axis=1)[:, :2]
    i = np.arange(len(prof))[:, None].repeat(2, axis=1)
    val = cand[i, top]
    keep = (val > 0) & (val >= 0.5 * val[:, :1])
    keep[:, 0] = True
    i, k = i[keep], np.clip(top[keep], 1, S - 2)
    y0, y1, y2 = prof[i, k - 1], prof[i, k], prof[i, k + 1]
    den = y0 - 2 * y1 + y2
    off = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    return i, rho[k] + np.clip(off, -1, 1) * 0.5


def _remap(img, mx, my):
    """Bilinear samples of img at (mx, my) (equal shapes (..., S)), NaN outside the image."""
    shape = mx.shape
    S = shape[-1]
    fx = mx.reshape(-1, S)
    fy = my.reshape(-1, S)
    out = np.empty(fx.shape, np.float32)
    rows = 30000  # cv2.remap wants map sides below 2^15
    for i in range(0, len(fx), rows):
        out[i:i + rows] = cv2.remap(img, fx[i:i + rows], fy[i:i + rows], cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
    return out.reshape(shape)


def _n_rays(rmax, cap=128):
    """Rays per disk: about one per 1.5 px of the largest rim, 32..cap, a multiple of 8."""
    return int(np.clip(8 * round(2 * math.pi * rmax / 1.5 / 8), 32, cap))


def _contact_masks(circ, n_rays, gap=_CONTACT_GAP):
    """(N, K) bool: True where ray k of disk i ends within gap px of another rim."""
    n = len(circ)
    masks = np.zeros((n, n_rays), bool)
    if n < 2:
        return masks
    t = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    tree = cKDTree(circ[:, :2])
    pairs = tree.query_pairs(2 * circ[:, 2].max() + gap + 1.0, output_type="ndarray")
    if len(pairs) == 0:
        return masks
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    ex = circ[i, 0, None] + circ[i, 2, None] * c[None]
    ey = circ[i, 1, None] + circ[i, 2, None] * s[None]
    d = np.hypot(ex - circ[j, 0, None], ey - circ[j, 1, None]) - circ[j, 2, None]
    hit = d < gap
    np.logical_or.at(masks, i, hit)
    return masks


def _neighbour_entry(circ, n_rays, reach):
    """(N, K) offset (px, from each rim along ray k) where the ray enters the nearest other
    disk (+inf when none within ``reach`` px of the rim), and (N, K) the cosine between the
    ray and that rim's normal there (1 where none)."""
    n = len(circ)
    g = np.full((n, n_rays), np.inf)
    if n < 2:
        return g, np.ones((n, n_rays))
    t = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    pairs = cKDTree(circ[:, :2]).query_pairs(2 * circ[:, 2].max() + reach + 1.0,
                                             output_type="ndarray")
    if len(pairs) == 0:
        return g, np.ones((n, n_rays))
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    dx = circ[j, 0] - circ[i, 0]
    dy = circ[j, 1] - circ[i, 1]
    bb = dx[:, None] * c[None] + dy[:, None] * s[None]                  # (P, K)
    cc = (dx * dx + dy * dy - circ[j, 2] ** 2)[:, None]
    disc = bb * bb - cc
    with np.errstate(invalid="ignore"):
        t1 = bb - np.sqrt(disc)                                         # first entry
    off = np.where((disc > 0) & (bb > 0), t1 - circ[i, 2, None], np.inf)
    off = np.where(off <= reach, off, np.inf)
    # cosine between the ray and the neighbour's rim normal at the entry point: a ray
    # crossing the rim obliquely sees its blurred step stretched by 1 / cos
    with np.errstate(invalid="ignore"):
        cos = np.sqrt(np.maximum(disc, 0.0)) / circ[j, 2, None]
    best = np.full((n, n_rays), np.inf)
    np.minimum.at(best, i, off)
    hit = np.isfinite(off) & (off == best[i])
    cosg = np.ones((n, n_rays))
    ii, kk = np.nonzero(hit)
    cosg[i[ii], kk] = cos[ii, kk]
    return best, cosg


def _refine(b, circ, *, window, rmin, rmax, sigma_n, masks, n_rays=None, model=False,
            entry=None, width=None, with_contrast=False):
    """Sub-pixel circle fit to the outward intensity drop on rays; rows (x, y, r, quality).

    b is the smoothed bright-disk image; circ (N, 3) starting circles (px); window the half
    width (px) of the radial search around each starting radius; masks (N, K) rays to leave
    out (contacts) or None; n_rays K (default from rmax). model=False takes the edge on each
    ray at the sub-pixel peak of the intensity drop (robust to a far start); model=True fits
    a blurred step (level, contrast, shift) to all samples within +-window by linear least
    squares (for starts already within ~1 px). with_contrast: also return (N,) the mean
    step contrast of each disk's usable rays (0 where none).
    """
    n = len(circ)
    K = _n_rays(rmax) if n_rays is None else n_rays
    if n == 0:
        return np.zeros((0, 4))
    H, W = b.shape
    step = 0.5
    # samples: the search window (+ 2.5 px each side for the peak mode's contrast means)
    nw = int(math.ceil(window / step))
    nc = 0 if model else int(round(2.5 / step))  # the model fit measures its own contrast
    off = (np.arange(-(nw + nc), nw + nc + 1) * step).astype(np.float32)
    t = np.linspace(0, 2 * np.pi, K, endpoint=False)
    c, s = np.cos(t).astype(np.float32), np.sin(t).astype(np.float32)
    cx, cy, r = (circ[:, i].astype(np.float32) for i in range(3))
    rho = r[:, None] + off[None, :]                                   # (N, S)
    mx = cx[:, None, None] + c[None, :, None] * rho[:, None, :]       # (N, K, S)
    my = cy[:, None, None] + s[None, :, None] * rho[:, None, :]
    prof = _remap(b, mx, my)
    del mx, my
    if model:
        rho_e, contrast, ok = _step_model(prof, off, r, window, entry, width=width)
    else:
        rho_e, contrast, ok = _peak_edges(prof, off, r, nc)
    usable = np.isfinite(prof[..., nc])  # the ray starts inside the image
    with np.errstate(invalid="ignore"):
        ok &= np.isfinite(contrast)
    # An edge at the image border is seen with half its blur kernel missing: biased.
    ex = cx[:, None] + r[:, None] * c[None]
    ey = cy[:, None] + r[:, None] * s[None]
    m = _CONTACT_GAP
    usable &= (ex >= m) & (ex <= W - 1 - m) & (ey >= m) & (ey <= H - 1 - m)
    if masks is not None:
        usable &= ~masks
    ok &= usable
    raw_contrast = contrast
    contrast = np.where(ok, contrast, 0.0)
    tau_noise = _TAU_SIGMAS * _RAY_CONTRAST_SE * sigma_n
    cnt = ok.sum(axis=1)
    cmean = contrast.sum(axis=1) / np.maximum(cnt, 1)
    cref = float(np.median(cmean[cmean > 0])) if (cmean > 0).any() else 0.0
    tau = max(tau_noise, 0.2 * cref, 1e-3)
    good = ok & (contrast > tau)
    p = _robust_fit(rho_e, good, t)  # (N, 3): R, dx, dy
    R = p[:, 0]
    nx = circ[:, 0] + p[:, 1]
    ny = circ[:, 1] + p[:, 2]
    resid = rho_e - (R[:, None] + p[:, 1, None] * c[None] + p[:, 2, None] * s[None])
    # Inlier tolerance adapts to how well edges fit in this image (noise, JPEG, lens):
    # 4 robust sigmas of the typical disk's residuals, within [0.5, 1 + 0.015 R] px.
    cntg = good.sum(axis=1)
    absr_sorted = np.sort(np.where(good, np.abs(resid), np.inf), axis=1)
    med = np.take_along_axis(absr_sorted, (np.maximum(cntg - 1, 0) // 2)[:, None], 1)[:, 0]
    med = med[np.isfinite(med) & (cntg >= 8)]
    typical = float(np.median(med)) if len(med) else 1.0
    tol = np.clip(4.0 * 1.4826 * typical, 0.5, 1.0 + 0.015 * R[:, None])
    inl = good & (np.abs(resid) <= tol)
    nuse = usable.sum(axis=1)
    ninl = inl.sum(axis=1)
    # A rim mostly hidden (border, contacts) is weaker evidence: the denominator never
    # drops below 40 % of the rays, so a disk seen on a few rays cannot score high.
    q = ninl / np.maximum(nuse, 0.4 * K)
    # Inliers bunched on one side of the usable rim (a corner, a straight edge, a curved
    # clamp) locate a circle poorly: scale by 1 - |mean direction of inliers - that of the
    # usable rays| (0 for a real rim seen wherever it is visible, ~0.75 for a 40 % arc).
    zi = (inl * (c + 1j * s)[None]).sum(axis=1) / np.maximum(ninl, 1)
    zu = (usable * (c + 1j * s)[None]).sum(axis=1) / np.maximum(nuse, 1)
    q = q * np.clip(1.0 - np.abs(zi - zu), 0.0, 1.0)
    if model:
        # a step of the wrong sign (brighter outside than in) on part of the usable rim is
        # evidence against a disk (a bar or clamp edge), not just missing evidence
        with np.errstate(invalid="ignore"):
            neg = usable & (raw_contrast < -tau)
        q = q * (1.0 - neg.sum(axis=1) / np.maximum(nuse, 0.4 * K))
    bad = (ninl < max(6, 0.08 * K)) | ~np.isfinite(R)
    bad |= (R < 0.8 * rmin - 1.0) | (R > 1.2 * rmax + 1.0)
    bad |= np.hypot(p[:, 1], p[:, 2]) > window + 3.0
    q = np.where(bad, 0.0, q)
    R = np.where(np.isfinite(R), R, circ[:, 2])
    nx = np.where(np.isfinite(nx), nx, circ[:, 0])
    ny = np.where(np.isfinite(ny), ny, circ[:, 1])
    if with_contrast:
        return np.c_[nx, ny, R, q], cmean
    return np.c_[nx, ny, R, q]


def _peak_edges(prof, off, r, nc):
    """Edge radius per ray at the sub-pixel peak of the outward drop; (rho_e, contrast, ok)."""
    S = len(off)
    step = float(off[1] - off[0])
    # outward drop between neighbours of each sample in the search window (index nc..S-nc-1)
    lo, hi = nc - 1, S - nc + 1
    d = prof[..., lo - 1:hi - 1] - prof[..., lo + 1:hi + 1]           # centred on lo..hi-1
    dz = np.where(np.isnan(d), -np.inf, d)
    kk = np.argmax(dz[..., 1:-1], axis=2)[..., None] + 1              # in 1..len-2 of d
    y0 = np.take_along_axis(d, kk - 1, 2)[..., 0]
    y1 = np.take_along_axis(d, kk, 2)[..., 0]
    y2 = np.take_along_axis(d, kk + 1, 2)[..., 0]
    den = y0 - 2 * y1 + y2
    with np.errstate(invalid="ignore"):
        ok = (den < 0) & (y1 > 0)                                     # False on NaN
    sub = np.clip(0.5 * (y0 - y2) / np.where(ok, den, -1.0), -0.5, 0.5)
    k = kk[..., 0] + lo                                               # index into off
    rho_e = r[:, None] + off[k] + np.where(ok, sub, 0.0) * step      # (N, K)
    # contrast: mean of 2 samples 1.5-2 px inside the edge minus 2 samples 1.5-2 px outside
    kin = np.clip(k - nc, 0, S - 2)[..., None]
    kout = np.clip(k + nc - 1, 0, S - 2)[..., None]
    pin = 0.5 * (np.take_along_axis(prof, kin, 2) + np.take_along_axis(prof, kin + 1, 2))[..., 0]
    pout = 0.5 * (np.take_along_axis(prof, kout, 2) + np.take_along_axis(prof, kout + 1, 2))[..., 0]
    contrast = pin - pout
    return rho_e, contrast, ok


# Width (px) of the blurred-step template in the model fit: our smoothing, a typical ~1 px
# optical blur, the pixel's area (variance 1/12) and bilinear sampling (~1/6). On a single
# edge a mismatch only widens the error, but next to a touching neighbour's rim (the two-step
# fit) a template narrower than the edge pulls the edge inward: with the old 1.41 px instead
# of 1.5 px, -0.12 to -0.17 px on contact rays and -0.08 px mean radius bias on touching disks.
_EDGE_SIGMA = math.sqrt(_SMOOTH ** 2 + 1.0 + 1.0 / 12.0 + 1.0 / 6.0)


def _template_width(blur):
    """Step-template width (px) for an optical blur sigma (px): with our smoothing, the
    pixel's area and bilinear sampling."""
    return math.sqrt(_SMOOTH ** 2 + float(blur) ** 2 + 1.0 / 12.0 + 1.0 / 6.0)


def _step_model(prof, off, r, window, entry=None, width=None):
    """Least-squares blurred-step fit on each ray; (rho_e, contrast, ok), all (N, K).

    Model: prof(o) = a + C * T(o - delta), T(o) = Phi(-o / w); linearised in delta,
    prof ~ a + C T(o) - C delta T'(o), a linear fit in (a, C, C delta) whose design matrix
    is the same for every ray, so all rays are solved by one matrix product.
    """
    from scipy.special import ndtr
    sel = np.abs(off) <= window + 1e-6
    o = off[sel].astype(np.float64)
    w = _EDGE_SIGMA if width is None else float(width)
    T = ndtr(-o / w)
    dT = -np.exp(-0.5 * (o / w) ** 2) / (w * math.sqrt(2 * math.pi))
    X = np.stack([np.ones_like(o), T, dT], axis=1)                     # (S', 3)
    P = np.linalg.pinv(X)                                              # (3, S')
    y = prof[..., sel]
    ok = np.isfinite(y).all(axis=2)
    y = np.where(ok[..., None], y, 0.0)
    if entry is None:
        coef = y @ P.T                                                 # (N, K, 3)
    else:
        # A touching neighbour's rim at a known offset g along the ray adds a rising step
        # U(o) = Phi((o - g) / w): fitted jointly (4th column) instead of dropping the ray.
        # The 3x3 block X'X is shared by all rays: solve by its Schur complement.
        g, cosg = entry
        wn = w / np.maximum(cosg, 0.25)
        U = ndtr((o[None, None, :] - g[..., None]) / wn[..., None]).astype(np.float32)
        Ai = np.linalg.inv(X.T @ X)
        xu = U @ X                                                     # (N, K, 3)
        v1 = y @ X                                                     # (N, K, 3)
        v2 = np.einsum("nks,nks->nk", y, U)
        Aiu = xu @ Ai                                                  # Ai symmetric
        schur = np.einsum("nks,nks->nk", U, U) - np.einsum("nki,nki->nk", xu, Aiu) + 1e-6
        c4 = (v2 - np.einsum("nki,nki->nk", Aiu, v1)) / schur
        coef = (v1 - xu * c4[..., None]) @ Ai
    C = coef[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(C > 0, -coef[..., 2] / C, 0.0)
    # beyond ~1 px the linearisation is poor: such rays wait for the next pass
    ok &= (C > 0) & (np.abs(delta) <= 1.5)
    rho_e = r[:, None] + np.clip(delta, -1.5, 1.5)
    return rho_e, C, ok


def _edge_width(b, circ, *, w0=None, n_disks=300, window=3.0):
    """Edge width (px, the sigma of the blurred step in b) measured on the free rim.

    The profiles of the rays of the first ``n_disks`` circles (N, 3, the best first) that
    meet no other circle within ``window + 3`` px are averaged (noise-free enough to fit even at
    20 % noise; averaging before fitting avoids the bias of per-ray width estimates, which
    are ratios of noisy coefficients), and the step template is fitted to the mean profile
    for each width on a grid (level, contrast and shift linear). Returns ``w0`` (default
    ``_EDGE_SIGMA``) when fewer than 24 rays qualify. A template narrower than the image's
    edges pulls the edges of touching disks inward (see ``_EDGE_SIGMA``).
    """
    from scipy.special import ndtr
    w0 = _EDGE_SIGMA if w0 is None else float(w0)
    if len(circ) == 0:
        return w0
    K = 32
    free_all = np.isinf(_neighbour_entry(circ, K, reach=window + 3.0)[0])[:n_disks]
    circ = circ[:n_disks]  # neighbours were looked up among all of them
    off = np.arange(-window, window + 1e-6, 0.25).astype(np.float32)
    t = np.linspace(0, 2 * np.pi, K, endpoint=False)
    c, s = np.cos(t).astype(np.float32), np.sin(t).astype(np.float32)
    cx, cy, r = (circ[:, i].astype(np.float32) for i in range(3))
    rho = r[:, None] + off[None, :]
    prof = _remap(b, cx[:, None, None] + c[None, :, None] * rho[:, None, :],
                  cy[:, None, None] + s[None, :, None] * rho[:, None, :])
    free = free_all & np.isfinite(prof).all(axis=2)
    if free.sum() < 24:
        return w0
    y = prof[free].mean(axis=0).astype(np.float64)                     # (S,)
    o = off.astype(np.float64)
    grid = np.arange(0.5 * w0, 4.0 * w0, 0.01)
    T = ndtr(-o[None, :] / grid[:, None])                               # (G, S)
    u = o[None, :] / grid[:, None]
    dT = -np.exp(-0.5 * u * u) / (grid[:, None] * math.sqrt(2 * math.pi))
    X = np.stack([np.ones_like(T), T, dT], axis=2)                      # (G, S, 3)
    XtX = np.einsum("gsi,gsj->gij", X, X)
    Xty = np.einsum("gsi,s->gi", X, y)
    beta = np.linalg.solve(XtX, Xty[..., None])[..., 0]
    res = ((np.einsum("gsi,gi->gs", X, beta) - y) ** 2).sum(axis=1)
    if not beta[np.argmin(res), 1] > 0:
        return w0
    return float(grid[np.argmin(res)])


def _robust_fit(rho, w0, t, iters=5):
    """Batched Tukey-IRLS fit of rho = R + dx cos t + dy sin t; returns (N, 3)."""
    c, s = np.cos(t), np.sin(t)
    A = np.stack([np.ones_like(t), c, s], axis=1)                      # (K, 3)
    AA = np.stack([np.ones_like(t), c, s, c * c, c * s, s * s], axis=1)  # (K, 6)
    w = w0.astype(np.float64)
    rho = np.where(w0, rho, 0.0).astype(np.float64)
    cnt = w0.sum(axis=1)
    p = np.zeros((len(rho), 3))
    for it in range(iters):
        m = w @ AA                                                     # (N, 6)
        M = m[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(-1, 3, 3) + 1e-9 * np.eye(3)
        v = (w * rho) @ A                                              # (N, 3)
        p = np.linalg.solve(M, v[..., None])[..., 0]
        if it == iters - 1:
            break
        res = rho - p @ A.T
        # median |residual| over the rays in use (unused rays sort last as +inf)
        absr = np.sort(np.where(w0, np.abs(res), np.inf), axis=1)
        kmed = np.maximum(cnt - 1, 0) // 2
        mad = np.take_along_axis(absr, kmed[:, None], 1)[:, 0]
        scale = np.maximum(np.where(np.isfinite(mad), 1.4826 * mad, 1.0), 0.3)
        u = res / (4.685 * scale[:, None])
        w = np.where(w0 & (np.abs(u) < 1), (1 - u * u) ** 2, 0.0)
    return p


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



# ------------------------------------------------------------------------------------------
# dark-field frames: "disks" that are holes in the background
# ------------------------------------------------------------------------------------------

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
    n = len(fit)
    no = np.zeros(n, bool)
    if n < 3:
        return no
    H, W = b.shape
    med = _interior_median(b, fit)
    fin = np.isfinite(med)
    level = float(np.median(med[fin])) if fin.any() else 0.0
    if not level > 0:
        return no
    t_void = _VOID_FRAC * level
    cx, cy, r = fit[:, 0], fit[:, 1], fit[:, 2]
    x0, x1 = int(max(0, (cx - r).min())), int(min(W, (cx + r).max() + 1))
    y0, y1 = int(max(0, (cy - r).min())), int(min(H, (cy + r).max() + 1))
    if x1 <= x0 or y1 <= y0:
        return no
    # pixel statistics on a subsample (a fraction and a median need no more than ~250k)
    st = max(1, int(math.sqrt((x1 - x0) * (y1 - y0) / 250_000)))
    sub = b[y0:y1:st, x0:x1:st]
    box = sub < t_void
    nvoid = int(box.sum())
    if nvoid < 0.01 * box.size:
        return no
    v0 = float(np.median(sub[box]))
    hole = fin & (med < v0 + _HOLE_FRAC * (t_void - v0))
    if hole.mean() > _MAX_HOLES:
        return no
    inside = np.zeros(box.shape, np.uint8)
    sc = 16.0 / st  # cv2.circle with 4 fractional bits, on the subsample's grid
    for px, py, pr in zip(cx[~hole] - x0, cy[~hole] - y0, r[~hole]):
        cv2.circle(inside, (int(round(px * sc)), int(round(py * sc))), int(round(pr * sc)),
                   1, -1, cv2.LINE_8, 4)
    frac_out = int((box & (inside == 0)).sum()) / nvoid
    log.debug("void < %.3f: %.3f of the box, %.3f of it outside the disks; %d holes", t_void,
              nvoid / box.size, frac_out, int(hole.sum()))
    if frac_out < _VOID_OUTSIDE:
        return no
    return hole
