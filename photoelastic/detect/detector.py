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
7. *Band interiors* (dark-field frames, before the merge): dark-sign circles in a bright band are
   refitted at its outer edge (:mod:`.bands`). 8. *Vacancies*: disks the vote missed are
   seeded from the lit area no disk covers (:mod:`.vacancies`).

:func:`chroma` gives the particle signal of bright-field colour frames (coloured disks on
a neutral back-light).
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic._shared.geometry import roi_bounds
from photoelastic.detect import pixelfit as diskfit
from photoelastic.detect.bands import repair_band_interiors
from photoelastic.detect.coarse import _coarse_peaks, _coarse_radii, _shrink
from photoelastic.detect.constants import _SMOOTH
from photoelastic.detect.growth import grow_short
from photoelastic.detect.holes import _holes
from photoelastic.detect.rays import (
    _EDGE_SIGMA,
    _contact_masks,
    _edge_width,
    _n_rays,
    _neighbour_entry,
    _refine,
    _template_width,
)
from photoelastic.detect.rim import apply_rim, border_flags
from photoelastic.detect.suppression import _best_first, _suppress
from photoelastic.detect.vacancies import fill_vacancies, lit_fraction

log = logging.getLogger(__name__)


POLARITIES = ("auto", "bright", "dark")


# Smallest radius (px) at the coarse scale: big enough for a clean vote, small enough to be fast.
_COARSE_R = 7.0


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


# Vacancy seeds (.vacancies) in up to 3 rounds: two missed neighbours make one vacancy, and
# a wrong circle between them can win a round and fail (incline-flow's chain at the base).
_VACANCIES, _VACANCY_ROUNDS = True, 3
# Short circles grown to their disk's lit outline (.growth) after the vacancy rounds.
_GROWTH = True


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
    return schema.empty("disks")


# ------------------------------------------------------------------------------------------
# public entry point
# ------------------------------------------------------------------------------------------

def disks(image, *, radius_range, polarity="auto", refine=True, min_quality=0.3,
          max_disks=None, roi=None, prior=None, blur=1.0, downscale=1.0, pixel_fit="auto",
          rim=True, rng=None) -> pd.DataFrame:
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
        modelled; :mod:`photoelastic.detect.pixelfit`), whose contrast also keeps disks the ray
        fit found weak (>= half the frame's median disk contrast, on a rim the model
        explains). On jammed scenes (r 20/28 px) at 20 % noise it cuts
        the centre RMS from 0.22 to 0.15 px (half-contrast bright field: 0.47 to 0.29 px,
        recall 0.990 to 0.995) and the radius bias from -0.09 to -0.02 px; it about
        doubles the detection time (4 MP, 520 disks: 0.24 -> 0.48 s). "auto" runs it when
        the pixel noise is >= 0.12 of the median rim contrast, except on a downscaled
        frame (True runs it there, without the clipping model; docs/detection.md).
        Needs ``refine``.
    rim : bool
        Radii to the physical edge: an optical rim common to the frame's disks fitted on
        the mean profile of the free rims (:mod:`photoelastic.detect.rim`), then half the
        gap touching pairs show added (:mod:`photoelastic.detect.touching`: touching disks
        show none; False for disks held apart at one common gap). docs/detection.md.
        Needs ``refine``; not on a downscaled frame (area-averaged rims are not the
        optics' profile).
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
    if not isinstance(rim, (bool, np.bool_)):
        raise ValueError(f"rim: expected True or False, got {rim!r}")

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
    if rim and refine and downscale >= 1.0 and len(r):
        # the rim is the frame's optics: one offset for all its disks, to the physical edge
        r, _ = apply_rim(a, x, y, r, rmin=srmin)
    border = border_flags(x, y, r, a.shape)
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
        log.debug("polarity %s: %d disks", pol, len(fit))
        results.append((pol, fit))
    dark_field = False
    if polarity == "auto":
        results, dark_field = repair_band_interiors(results, sm, rmin=rmin, rmax=rmax,
                                                     sigma_n=sigma_n, min_quality=min_quality)
    H, W = a.shape
    for k, (pol, fit) in enumerate(results):
        # The second sign must earn its place: a disk of the minority polarity cut by the
        # border is more often a background hole between disks than a disk -- except the
        # bright sign of a dark-field frame, the disks' own, which keeps the cut disks whose
        # centre is in the frame (most of the disk seen)
        if k == 0:
            continue
        x, y, r = fit[:, 0], fit[:, 1], fit[:, 2]
        reach = r * (0.0 if dark_field and pol == "bright" else 1.0)  # centre / whole disk
        keep = (x - reach >= -0.25) & (y - reach >= -0.25) & (x + reach <= W - 0.75) \
            & (y + reach <= H - 0.75)
        results[k] = (pol, fit[keep])
    results = [f for _, f in results]
    fit = np.concatenate(results) if results else np.zeros((0, 4))
    if len(results) > 1:
        # After refinement both members of a moderate overlap are usually real disks, one
        # with a slightly wrong radius: only a gross overlap (a duplicate) is removed here.
        fit = _suppress(fit[_best_first(fit, rmin, rmax)], overlap=0.4)
    if len(fit):
        # dark-field frames: a ring of lit disks round a patch of background fits as a
        # "dark disk"; its interior is at the background's level, a real disk's is not
        fit = fit[~_holes(sm, fit)]
    if refine and len(fit) and _VACANCIES:
        # the disks' own polarity: bright on a dark-field frame, else the vote's winner
        pol = "bright" if dark_field else trials[0][1]
        img = sm if pol == "bright" else 1.0 - sm

        def refit(cand):
            return _fit_polarity(img, cand, rmin, rmax, w1=w1, sigma_n=sigma_n, refine=True,
                                 min_quality=min_quality, blur=blur, raw=(a, pol == "bright"),
                                 pixel_fit=pixel_fit, downscaled=downscaled)

        fit, lit = fill_vacancies(img, fit, refit, rmin=rmin, rmax=rmax, sigma_n=sigma_n,
                                  rounds=_VACANCY_ROUNDS)
        if lit is not None and _GROWTH:
            fit = grow_short(fit, lit, refit, rmin=rmin, rmax=rmax, rounds=_VACANCY_ROUNDS,
                             lit_fraction=lambda c: lit_fraction(lit, c))
    log.debug("detected %d disks", len(fit))
    return fit


def _fit_polarity(b, cand, rmin, rmax, *, w1, sigma_n, refine, min_quality, blur=1.0,
                  raw=None, pixel_fit="auto", downscaled=False):
    """Wide first fit, suppression, narrow contact-masked fits, then (``pixel_fit``) the
    pixel-level fit of :mod:`photoelastic.detect.pixelfit` on ``raw`` = (the unsmoothed image, its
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
    fit = _suppress(fit[_best_first(fit, rmin, rmax, bonus)])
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
    return _suppress(fit[_best_first(fit, rmin, rmax)], overlap=0.4)


def _pixel_fit_wanted(pixel_fit, sigma_n, contrast):
    """Whether to run the pixel fit: always, never, or ("auto") when the frame's noise is
    at least ``_PIXEL_FIT_NOISE`` of the disks' median rim contrast."""
    if pixel_fit != "auto":
        return bool(pixel_fit)
    c = contrast[contrast > 0]
    return bool(len(c)) and sigma_n >= _PIXEL_FIT_NOISE * float(np.median(c))
