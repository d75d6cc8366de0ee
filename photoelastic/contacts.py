"""Contacts: candidate pairs from geometry, confirmed by the photoelastic signal.

Candidates are disk pairs (from a KD-tree) and disk-wall pairs whose surface gap is at
most ``gap_tol`` mean diameters (overlaps always qualify). The contact point lies on the
line of centres, splitting the gap or overlap in proportion to the radii; for a wall it
is the foot of the perpendicular from the centre on the wall.

Validation. A loaded contact is a stress singularity: the fringe order grows like 1/rho
towards the contact point (capped only by the contact width), so the fringe image is
never at its unloaded level there: a weak contact shows a bright spot, a strong one
fringes too dense to resolve, which blur into grey (half the fringe range). The
statistic is the brightness of a small *spot* in each disk (a disc of radius
1 px + ``spot`` x the smaller radius, on the line of centres, its near edge
``SPOT_CLEARANCE`` px from the contact point so the two spots of a pair do not see each
other through the blur) above the frame's unloaded level,

    contrast = min over the disks of the contact of (m - I_unloaded) / (SPOT_UNIT * range)

with ``range`` = the frame's dark-to-bright fringe range (2nd and 98th percentiles of
spot means inside the disks, floored at ``NOISE_FLOOR`` pixel-noise sigmas so a frame
without fringes has no range to speak of), and ``I_unloaded`` = the dark level in dark
field, the bright one in bright field (``polarity``). A candidate is valid when
``contrast > threshold`` (default 1: a fifth of the range; an unresolved contact
averages 2.5). Percentiles and ratios of one image: the statistic does not change with the
image's gain or offset, and dark and bright field give the same value. A gap between
two disks (or a disk and a wall) shows the unloaded background; a touching pair without
force shows the disks' own fringe level there, so it is rejected where its disks are
unloaded but not where a fringe of other contacts happens to pass through the point.

Second level (``touch_threshold``): a contact below ~0.01 N barely lifts its spots
above the unloaded level, like a force-free near miss. A candidate below ``threshold``
is still valid when it is a touch (gap <= ``touch_gap``), both its disks carry another
contact above ``threshold``, and its contrast exceeds ``touch_threshold`` noise sigmas
of the contrast (pixel noise over the spot's pixel count, in contrast units: scale-free).

Pressed pairs (``press_gap``, with the second level): a disk pair whose detected overlap
exceeds ``press_gap`` mean diameters (default 0.02, ~1 px on 20-28 px disks: ten times
the detector's gap error at 5 % noise, twice it at 20 %) has deformed disks, so it is
valid when its contrast exceeds ``touch_threshold`` noise sigmas (without ``TOUCH_FLOOR``:
the overlap is the evidence, the signal must only not deny it) and without the "loaded"
condition (a disk whose contacts are all faint has none above ``threshold``). Like the
faint touches, it cannot tell a force-free pressed pair from a loaded one where another
contact's fringes light the contact point.

Rims (``inset``): an optical rim that shows the same with or without load (real frames,
not the synthetic ones) fills the default spot at a touching contact. With ``inset`` > 0
px the spot moves ``inset`` px past each disk's detected rim and grows by ``inset``.

G^2 in a probe disc just inside each disk at the contact point (``probe``, as in
:func:`photoelastic.photo.contact_g2`) is reported in column g2 but does not decide:
G^2 falls as fringes become unresolved near strong contacts, so it does not separate
loaded from unloaded candidates in realistic jammed scenes (docs/contacts.md).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from . import schema
from .forcefit import FIT_MAX_FORCE, FIT_RADIUS, FIT_THRESHOLD, fit_disks
from .walls import Wall

log = logging.getLogger(__name__)

#: column of the validation statistic (the spot brightness at the contact point above the
#: unloaded level, in units of a fifth of the frame's fringe range; see the module
#: docstring and docs/contacts.md).
CONTRAST = schema.CONTRAST

#: column of the force-fit evidence (third level, ``force_fit``; docs/contacts.md)
FIT_EVIDENCE = schema.FIT_EVIDENCE
#: column of the force fit's normal force of a tested candidate, fringe-px (the larger over
#: its disks; F = fit_force x f_sigma / px_per_m)
FIT_FORCE = schema.FIT_FORCE

#: columns of :func:`find_contacts` output, in order (plus FIT_EVIDENCE and FIT_FORCE
#: with force_fit).
OUTPUT_COLUMNS = (schema.I, schema.J, schema.X, schema.Y, schema.KIND, schema.GAP,
                  schema.VALID, schema.G2, CONTRAST)



def _fit_columns(out: pd.DataFrame, force_fit: bool) -> pd.DataFrame:
    """With ``force_fit`` every table has the fit columns (NaN where nothing was fitted:
    no candidates, ``validate=False``, candidates the other levels took), so every frame
    of a run writes the same columns."""
    if force_fit:
        for col in (FIT_EVIDENCE, FIT_FORCE):
            if col not in out.columns:
                out[col] = np.full(len(out), np.nan)
    return out


def _empty() -> pd.DataFrame:
    return pd.DataFrame({
        schema.I: pd.Series(dtype="int64"), schema.J: pd.Series(dtype="int64"),
        schema.X: pd.Series(dtype="float64"), schema.Y: pd.Series(dtype="float64"),
        schema.KIND: pd.Series(dtype="object"), schema.GAP: pd.Series(dtype="float64"),
        schema.VALID: pd.Series(dtype="bool"), schema.G2: pd.Series(dtype="float64"),
        CONTRAST: pd.Series(dtype="float64"),
    })


def _disk_arrays(disks: pd.DataFrame):
    missing = [c for c in (schema.ID, schema.X, schema.Y, schema.R) if c not in disks.columns]
    if missing:
        raise ValueError(f"disks table lacks column(s) {', '.join(missing)}")
    ids = disks[schema.ID].to_numpy(dtype=np.int64)
    x = disks[schema.X].to_numpy(dtype=np.float64)
    y = disks[schema.Y].to_numpy(dtype=np.float64)
    r = disks[schema.R].to_numpy(dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)
    if not ok.all():
        log.warning("ignoring %d disk(s) with a non-finite centre or a non-positive radius",
                    int((~ok).sum()))
    # ids name the rows of contacts.csv: a repeat gave i == j rows, a negative one a wall's
    u, cnt = np.unique(ids, return_counts=True)
    if (cnt > 1).any() or (len(ids) and ids.min() < 0):
        bad = u[cnt > 1].tolist()[:5] or sorted(i for i in ids.tolist() if i < 0)[:5]
        raise ValueError(f"disks: ids must be unique and >= 0 (wall ids are negative), got "
                         f"{bad}")
    return ids[ok], x[ok], y[ok], r[ok]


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


def contact_points(xi, yi, ri, xj, yj, rj):
    """Contact points on the line of centres, splitting gap/overlap in proportion to the radii.

    The point lies at distance ``d * ri / (ri + rj)`` from centre i (``= ri`` for touching
    disks). Arrays of equal shape in px; returns (xc, yc).
    """
    f = np.asarray(ri, dtype=np.float64) / (np.asarray(ri) + np.asarray(rj))
    return xi + f * (np.asarray(xj) - xi), yi + f * (np.asarray(yj) - yi)


def wall_candidates(x, y, r, walls: Sequence[Wall], *, tol_px: float):
    """Disk-wall pairs within ``tol_px`` of a wall.

    Returns
    -------
    a : (M,) disk row indices; wid : (M,) wall ids (< 0); gap : (M,) px (distance of the
    disk surface from the wall's inner face, negative = overlap); xf, yf : (M,) foot of
    the perpendicular from the centre on the wall, px.
    """
    out = [[], [], [], [], []]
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


def _disc_offsets(rad: float, step: int = 1):
    k = int(np.ceil(rad))
    g = np.arange(-(k // step) * step, k + 1, step)
    yy, xx = np.meshgrid(g, g, indexing="ij")
    m = xx * xx + yy * yy <= rad * rad
    return yy[m].astype(np.int64), xx[m].astype(np.int64)


#: largest sub-grid step (px) of probe_means on wide probes
MAX_SAMPLE_STEP = 3


def _probe_offsets(rad: float):
    """The pixel offsets probe_means averages for a probe of radius ``rad`` (px): its
    radius rounded to 0.25 px, on the sub-grid of wide probes."""
    rv = max(round(max(float(rad), 0.5) * 4.0) / 4.0, 0.5)
    return _disc_offsets(rv, int(min(max(rv // 4, 1), MAX_SAMPLE_STEP)))


def _g2_at(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """G^2 of ``img`` at pixels (rows, cols), same stencil as photo.g2_map("central4")."""
    h, w = img.shape
    flat = img.ravel()

    def at(dr, dc):
        return flat[(rows + dr).clip(0, h - 1) * w + (cols + dc).clip(0, w - 1)]

    gx = (at(0, 1) - at(0, -1)) * 0.5
    gy = (at(1, 0) - at(-1, 0)) * 0.5
    k = 1.0 / (2.0 * np.sqrt(2.0))
    d1 = (at(1, 1) - at(-1, -1)) * k
    d2 = (at(1, -1) - at(-1, 1)) * k
    return (gx * gx + gy * gy + d1 * d1 + d2 * d2) * 0.25


def probe_means(g2: np.ndarray, px, py, rad, *, from_image: bool = False) -> np.ndarray:
    """Mean of ``g2`` over discs of radius ``rad`` (px, per point) centred at (px, py).

    With ``from_image`` the array is the fringe image and G^2 is computed only at the
    probe pixels (the "central4" stencil of :func:`photoelastic.photo.g2_map`), which
    spares the full-frame map when only the probes are needed. Probes of radius >= 8 px
    are sampled on a sub-grid of step ``floor(rad / 4)`` px (at most ``MAX_SAMPLE_STEP``):
    50-80 pixels per probe estimate its mean well within the spread of G^2 between
    probes, and keep the cost of 50 px disks near that of 20 px ones.

    Sparse: only the probe pixels are read, so the cost grows with the number of probes,
    not with the frame size. Centres are rounded to the nearest pixel and radii to
    0.25 px (a probe is several px wide: the rounding changes its mean by a few per cent
    of the local variation). Pixels outside the image are left out of the mean; a probe
    with none inside gives NaN.
    """
    px = np.atleast_1d(np.asarray(px, dtype=np.float64))
    py = np.atleast_1d(np.asarray(py, dtype=np.float64))
    rad = np.broadcast_to(np.asarray(rad, dtype=np.float64), px.shape)
    out = np.full(px.shape, np.nan)
    if px.size == 0:
        return out
    h, w = g2.shape
    g2 = np.ascontiguousarray(g2, dtype=np.float32)
    if from_image:
        g2 = np.where(np.isfinite(g2), g2, np.float32(0.0))
    flat = g2.ravel()
    fin = np.isfinite(px) & np.isfinite(py) & np.isfinite(rad)
    rq = np.round(np.maximum(np.where(fin, rad, 0.5), 0.5) * 4.0) / 4.0
    cx = np.rint(np.where(fin, px, -1e9)).clip(-1e9, 1e9).astype(np.int64)
    cy = np.rint(np.where(fin, py, -1e9)).clip(-1e9, 1e9).astype(np.int64)
    for rv in np.unique(rq[fin]):
        sel = np.flatnonzero(fin & (rq == rv))
        dy, dx = _probe_offsets(float(rv))
        rows = cy[sel, None] + dy[None, :]
        cols = cx[sel, None] + dx[None, :]
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        if from_image:
            vals = _g2_at(g2, rows.clip(0, h - 1), cols.clip(0, w - 1))
        else:
            vals = flat[(rows.clip(0, h - 1) * w + cols.clip(0, w - 1))]
        vals = np.where(inside, vals, 0.0)
        cnt = inside.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[sel] = np.where(cnt > 0, vals.sum(axis=1, dtype=np.float64) / cnt, np.nan)
    return out


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``img`` at (x, y) px; points outside the image give NaN."""
    h, w = img.shape
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    xs = np.where(inside, x, 0.0)
    ys = np.where(inside, y, 0.0)
    x0 = np.minimum(np.floor(xs).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(ys).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = xs - x0, ys - y0
    flat = img.ravel()
    v = ((1 - fx) * (1 - fy) * flat[y0 * w + x0] + fx * (1 - fy) * flat[y0 * w + x1]
         + (1 - fx) * fy * flat[y1 * w + x0] + fx * fy * flat[y1 * w + x1])
    return np.where(inside, v, np.nan)


def _disk_levels(img: np.ndarray, x, y, r, *, rad: float, margin: float = 2.0,
                 npts: int = 4000):
    """Unloaded and fully-bright fringe levels of a frame, and its pixel noise.

    Spot means (discs of radius ``rad`` px, like the contact spots) are taken on a
    regular grid of about ``npts`` points inside the disks (``margin`` px clear of the
    rims); their 2nd and 98th percentiles, moved inwards by 2.05 noise sigmas of a spot
    mean (where those percentiles of a noisy constant level fall), are the dark and
    bright fringe levels. The pixel noise sigma is the MAD of horizontal pixel
    differences at the same points (white noise assumed).
    Returns (dark, bright, sigma) in image units.
    """
    h, w = img.shape
    area = float(np.sum(np.pi * r * r))
    step = max(np.sqrt(area / npts), 1.0)
    x0, x1 = max(float((x - r).min()), 0.0), min(float((x + r).max()), w - 1.0)
    y0, y1 = max(float((y - r).min()), 0.0), min(float((y + r).max()), h - 1.0)
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    gx, gy = gx.ravel(), gy.ravel()
    dist, k = cKDTree(np.column_stack([x, y])).query(np.column_stack([gx, gy]))
    inside = dist <= r[k] - margin
    gx, gy = gx[inside], gy[inside]
    if gx.size < 10:
        return np.nan, np.nan, np.nan
    spots = probe_means(img, gx, gy, rad)
    spots = spots[np.isfinite(spots)]
    q_dark, q_bright = np.quantile(spots, [0.02, 0.98])
    cx = np.clip(np.rint(gx).astype(np.int64), 0, w - 2)
    cy = np.clip(np.rint(gy).astype(np.int64), 0, h - 1)
    diff = img[cy, cx + 1].astype(np.float64) - img[cy, cx]
    sigma = 1.4826 * np.median(np.abs(diff - np.median(diff))) / np.sqrt(2.0)
    # the percentiles sit ~2 noise sigmas of a spot mean outside the levels themselves
    # pixels a spot mean averages (wide spots are sampled on a sub-grid: counting the full
    # disc understated its noise 1.9x at radius 8-9 px)
    s_spot = sigma / np.sqrt(len(_probe_offsets(rad)[0]))
    dark = q_dark + 2.05 * s_spot
    bright = max(q_bright - 2.05 * s_spot, dark)
    return float(dark), float(bright), float(sigma)


def _background_level(img: np.ndarray, x, y, r, *, margin: float = 3.0, npts: int = 2000):
    """Median intensity between the disks (``margin`` px clear of every rim), or NaN."""
    h, w = img.shape
    x0, x1 = max(float((x - r).min()), 0.0), min(float((x + r).max()), w - 1.0)
    y0, y1 = max(float((y - r).min()), 0.0), min(float((y + r).max()), h - 1.0)
    step = max(np.sqrt((x1 - x0 + 1) * (y1 - y0 + 1) / npts), 1.0)
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    gx, gy = gx.ravel(), gy.ravel()
    # nearest centres are not always the nearest rims for unequal radii: check a few
    kk = min(len(x), 4)
    dist, k = cKDTree(np.column_stack([x, y])).query(np.column_stack([gx, gy]), k=kk)
    dist, k = dist.reshape(len(gx), kk), k.reshape(len(gx), kk)
    out = np.all(dist - r[k] >= margin, axis=1)
    if out.sum() < 10:
        return np.nan
    return float(np.median(img[np.rint(gy[out]).astype(int), np.rint(gx[out]).astype(int)]))


def _unloaded_is_dark(img, x, y, r, dark, bright, polarity: str) -> bool:
    if polarity == "dark":
        return True
    if polarity == "bright":
        return False
    if polarity != "auto":
        raise ValueError(f"polarity must be 'auto', 'dark' or 'bright', got {polarity!r}")
    # a circular polariscope shows the unstressed background at the unloaded level:
    # dark in dark field, bright in bright field
    bg = _background_level(img, x, y, r)
    if not np.isfinite(bg):
        return True
    return abs(bg - dark) <= abs(bg - bright)


#: brightness (fraction of the dark-to-bright fringe range) that is one unit of
#: ``contrast``: an unresolved fringe region averages 0.5, i.e. contrast 2.5.
SPOT_UNIT = 0.2
#: noise floor of the fringe range, in pixel-noise standard deviations: keeps frames
#: without fringes (range = noise) from turning every contact spot into a "fringe".
NOISE_FLOOR = 4.0
#: default ``touch_threshold`` of :func:`find_contacts`, in noise sigmas of contrast
TOUCH_THRESHOLD = 1.0
#: default ``touch_gap`` of :func:`find_contacts`, mean disk diameters. scripts/bench_contacts.py,
#: detected disks, 5-20 % noise (bright field at 20 % aside), measured before the detector's
#: touching-disk radius fix: F1 0.952-0.970 at 0, 0.960-0.979 at 0.005, 0.960-0.981 at 0.01,
#: with 1-2 false contacts in 428 from truth disks at 0.005 and 3 at 0.01 (near misses
#: < 0.5 px between loaded disks); after the fix, at 0.005: 0.956-0.981
TOUCH_GAP = 0.005
#: least contrast of a faint touch whatever the noise: a noiseless (or quantised flat)
#: frame has a noise sigma of ~0, and a tenth of the main unit is still a real spot
TOUCH_FLOOR = 0.1
#: default ``press_gap`` of :func:`find_contacts`, mean disk diameters
PRESS_GAP = 0.02


def find_contacts(disks: pd.DataFrame, fringe: np.ndarray | None = None, *,
                  gap_tol: float = 0.03, validate: bool = True, threshold: float = 1.0,
                  walls: Sequence[Wall] | None = None, probe: float = 0.2,
                  g2: np.ndarray | None = None, spot: float = 0.05,
                  polarity: str = "auto", touch_threshold: float | None = TOUCH_THRESHOLD,
                  touch_gap: float = TOUCH_GAP, inset: float = 0.0,
                  press_gap: float | None = PRESS_GAP, force_fit: bool = False,
                  fit_threshold: float = FIT_THRESHOLD, fit_blur: float = 1.0,
                  fit_cap: float = 1.5, fit_radius: float = FIT_RADIUS,
                  rng=0) -> pd.DataFrame:
    """Contact candidates between disks (and walls), validated by the photoelastic signal.

    Parameters
    ----------
    disks : DataFrame with columns id, x, y, r (px).
    fringe : (H, W) float image of the fringe signal (intensities nominally in [0, 1]);
        needed when ``validate``. Non-finite pixels are replaced by the image median.
    gap_tol : largest surface gap of a candidate, in mean disk diameters (overlaps of any
        size are candidates).
    validate : mark candidates valid by the photoelastic statistic; when False every
        candidate is marked valid (the signal columns are still filled when a fringe
        image is given, else NaN).
    threshold : a candidate is valid when ``contrast > threshold``. contrast is the
        fringe brightness of the contact spot above the frame's unloaded level, in units
        of ``SPOT_UNIT`` (a fifth) of the frame's unloaded-to-brightest-fringe range,
        the smaller over the disks of the contact (module docstring). Scale-free: the
        same for any gain and offset of the image and for either polarity.
    walls : walls (:class:`photoelastic.walls.Wall`) to find disk-wall contacts with.
    probe : radius of the G^2 probe disc (column g2) as a fraction of the smaller radius
        of the pair (of the disk for a wall contact); the probe sits just inside each
        disk at the contact point, as in :func:`photoelastic.photo.contact_g2`.
    g2 : (H, W) precomputed G^2 map (:func:`photoelastic.photo.g2_map`) of the fringe
        image for the g2 column, probed as :func:`photoelastic.photo.contact_columns`
        does (else G^2 is computed at the probe pixels only, centres rounded to whole
        pixels: within a few per cent on most contacts, not the same number).
    spot : contact spot radius = 1 px + ``spot`` x the smaller radius of the pair (the
        1 px covers the blur, the term follows the contact width and fringe scale).
    polarity : "dark" (unloaded = dark, dark-field polariscope), "bright" (bright field)
        or "auto": the unloaded level is the fringe level nearer to the background
        between the disks (dark if there is no background in view).
    touch_threshold : second, lower level for faint contacts (None: off). A candidate
        below ``threshold`` is still valid when its geometry is a touch (gap <=
        ``touch_gap``), each of its disks has another contact above ``threshold``
        (it is loaded), and ``contrast > touch_threshold x`` the noise sigma of
        ``contrast`` (both spots above the unloaded level by that many noise sigmas).
    touch_gap : largest surface gap of a touch for ``touch_threshold``, in mean disk
        diameters (0: overlapping or exactly touching). The default :data:`TOUCH_GAP`
        (0.005, 0.25 px on 20-28 px disks) absorbs part of the detector's errors on
        touching disks (radius bias ~-0.1 px, centre errors 0.05-0.3 px).
    press_gap : mean disk diameters (None or 0: off; only with ``touch_threshold``). A
        disk pair overlapping by at least this (gap <= -press_gap) is valid when its
        contrast exceeds ``touch_threshold`` noise sigmas, whatever its disks' other
        contacts (module docstring). Wall candidates are left to the other rules.
    inset : px (0: off). Real disks often show an optical rim (a refraction ring a few
        px wide, dark in bright field, bright in colour-distance images) that looks the
        same whether the disk is loaded or not, and detected radii may run short of it.
        With ``inset`` > 0 each spot's near edge lies at least ``inset`` px inside its
        disk's detected rim (as well as ``SPOT_CLEARANCE`` from the contact point), and
        the spot radius grows by ``inset`` so that, away from the singularity, it still
        averages over a fringe period. Set it to the rim width plus the detector's radius
        shortfall (brightfield-box: 3 px; docs/contacts.md).
    force_fit : third level (:mod:`photoelastic.forcefit`): fit the normal and tangential
        forces of every candidate of each disk that has a candidate still not valid to
        the disk's whole fringe pattern; such a candidate becomes valid when its
        evidence (the drop of the residual when its force is freed, in the disk's
        residual variance) exceeds ``fit_threshold`` on each of its disks and its fitted
        normal force is faint (at most ``forcefit.FIT_MAX_FORCE`` fringe-px on both).
        Never removes a contact. Costs about 0.1 s per fitted disk (docs/contacts.md);
        off by default.
    fit_threshold : evidence level of the third level (default 9: "3 sigma").
    fit_blur : Gaussian PSF sigma of the fit's model, px (the rig's blur).
    fit_cap : contact width of the fit's model (the length capping the 1/rho stress
        singularity), px.
    fit_radius : px; disks larger than this are force-fitted on a block-averaged image
        (speed against evidence: 14 instead of 32 on 20-28 px disks is ~4.6x faster, mean
        F1 at 20 % noise 0.976 instead of 0.979; docs/contacts.md).
    rng : seed or Generator of the force fit's random restarts (default 0: reproducible).

    Returns
    -------
    DataFrame with columns i, j, x, y, kind, gap, valid, g2, contrast: one row per
    candidate (every candidate, not only the valid ones: use :func:`valid_only`). Disk
    rows have i < j (disk ids), kind "disk", and come first, sorted by (i, j); wall rows
    have j = the wall id (< 0), kind "wall". x, y: contact point, px; gap: surface gap,
    px (negative = overlap); g2: the smaller of the probe G^2 of the contact
    (intensity^2 / px^2); contrast: the validation statistic (NaN without a fringe
    image or where the spot leaves the image: such a candidate is not valid when
    ``validate``); with ``force_fit``, also fit_evidence: the smaller evidence over the
    contact's disks (NaN where not tested: candidates valid by the other levels).
    """
    if not np.isfinite(gap_tol) or gap_tol <= -1.0:
        raise ValueError(f"gap_tol must be a finite number of diameters > -1, got {gap_tol}")
    if not 0 < probe < 0.5:
        raise ValueError(f"probe must be a fraction of the radius in (0, 0.5), got {probe}")
    if not 0 <= spot < 0.5:
        raise ValueError(f"spot must be a fraction of the radius in [0, 0.5), got {spot}")
    if touch_threshold is not None and not (np.isfinite(touch_threshold)
                                            and touch_threshold >= 0):
        raise ValueError(f"touch_threshold must be None or a finite number of noise sigmas "
                         f">= 0, got {touch_threshold}")
    if not np.isfinite(touch_gap):
        raise ValueError(f"touch_gap must be a finite number of diameters, got {touch_gap}")
    if not (np.isfinite(inset) and inset >= 0):
        raise ValueError(f"inset must be a finite number of px >= 0, got {inset}")
    if press_gap is not None and not (np.isfinite(press_gap) and press_gap >= 0):
        raise ValueError(f"press_gap must be None or a number of diameters >= 0, got {press_gap}")
    if not np.isfinite(fit_threshold):
        raise ValueError(f"fit_threshold must be a finite number, got {fit_threshold}")
    if not (np.isfinite(fit_blur) and fit_blur >= 0):
        raise ValueError(f"fit_blur must be a finite number of px >= 0, got {fit_blur}")
    if not (np.isfinite(fit_cap) and fit_cap > 0):
        raise ValueError(f"fit_cap must be a finite number of px > 0, got {fit_cap}")
    if not (isinstance(fit_radius, (int, float, np.integer, np.floating))
            and np.isfinite(fit_radius) and fit_radius >= 4):
        raise ValueError(f"fit_radius must be a finite number of px >= 4, got {fit_radius}")
    ids, x, y, r = _disk_arrays(disks)
    if validate and fringe is None:
        raise ValueError("find_contacts: validate=True needs the fringe image")
    walls = list(walls or [])
    wid = [w.id for w in walls]
    if len(set(wid)) < len(wid):
        raise ValueError(f"walls: ids must be unique, got {wid}")
    if len(ids) == 0:
        return _fit_columns(_empty(), force_fit)
    tol_px = float(gap_tol) * 2.0 * float(r.mean())

    a, b, gap = disk_candidates(x, y, r, tol_px=tol_px)
    _warn_if_few_candidates(x, y, r, len(a), gap_tol, tol_px)
    xc, yc = contact_points(x[a], y[a], r[a], x[b], y[b], r[b])
    wa, wid, wgap, wxf, wyf = wall_candidates(x, y, r, walls, tol_px=tol_px)
    nd, nw = len(a), len(wa)
    if nd + nw == 0:
        return _fit_columns(_empty(), force_fit)

    g2c = np.full(nd + nw, np.nan)
    contrast = np.full(nd + nw, np.nan)
    c_sigma = np.nan
    if fringe is not None:
        img = np.asarray(fringe, dtype=np.float32)
        if img.ndim != 2:
            raise ValueError(f"fringe must be a 2-D image, got shape {img.shape}")
        if g2 is not None and np.shape(g2) != img.shape:
            raise ValueError(f"g2 map shape {np.shape(g2)} differs from the fringe image "
                             f"{img.shape}")
        fin = np.isfinite(img)
        if not fin.all():
            img = np.where(fin, img, np.float32(np.median(img[fin]) if fin.any() else 0.0))
        contrast, c_sigma = _spot_contrast(img, x, y, r, a, b, xc, yc, wa, wxf, wyf,
                                           spot=spot, polarity=polarity, inset=inset)
        g2c = _probe_g2(img if g2 is None else np.asarray(g2), g2 is None, x, y, r, a, b,
                        xc, yc, wa, wxf, wyf, probe=probe)
    if validate:
        valid = np.nan_to_num(contrast, nan=-np.inf) > threshold
        if touch_threshold is not None:
            valid |= _faint_touches(valid, contrast, c_sigma, a, b, wa,
                                    np.concatenate([gap, wgap]), len(x),
                                    touch_threshold=touch_threshold,
                                    touch_px=float(touch_gap) * 2.0 * float(r.mean()))
            if press_gap:
                # pressed pairs: an overlap far beyond the detector's errors is a contact
                # whatever its neighbours carry, so the signal must only stand above the
                # noise (no TOUCH_FLOOR: the overlap, not the spot, is the evidence).
                # Disk pairs only: a wall's position is not known to a detector's accuracy
                pressed = np.concatenate([gap <= -float(press_gap) * 2.0 * float(r.mean()),
                                          np.zeros(nw, bool)])
                c = np.nan_to_num(contrast, nan=-np.inf)
                level = touch_threshold * c_sigma if np.isfinite(c_sigma) else np.inf
                valid |= pressed & (c > level)
    else:
        valid = np.ones(nd + nw, dtype=bool)
    evidence = None
    if force_fit and validate:
        evidence, fit_force = _fit_evidence(img, x, y, r, a, b, wa, np.concatenate([xc, wxf]),
                                            np.concatenate([yc, wyf]), valid, blur=fit_blur,
                                            cap=fit_cap, radius=fit_radius, rng=rng)
        # the fit may only add faint contacts: a stronger force would have lit the spot
        # (first level), so a large fitted force on a dark spot is the model's mismatch
        faint = np.nan_to_num(fit_force, nan=np.inf) <= FIT_MAX_FORCE
        valid = valid | ((np.nan_to_num(evidence, nan=-np.inf) > fit_threshold) & faint)

    ii = np.concatenate([ids[a], ids[wa]])
    jj = np.concatenate([ids[b], wid])
    # ids can be in any order in the disks table: restore i < j for disk pairs
    swap = (np.arange(nd + nw) < nd) & (ii > jj)
    ii[swap], jj[swap] = jj[swap], ii[swap]
    out = pd.DataFrame({
        schema.I: ii, schema.J: jj,
        schema.X: np.concatenate([xc, wxf]), schema.Y: np.concatenate([yc, wyf]),
        schema.KIND: [schema.KIND_DISK] * nd + [schema.KIND_WALL] * nw,
        schema.GAP: np.concatenate([gap, wgap]),
        schema.VALID: valid, schema.G2: g2c, CONTRAST: contrast,
    })
    if evidence is not None:
        out[FIT_EVIDENCE] = evidence
        out[FIT_FORCE] = fit_force
    out["_w"] = np.arange(nd + nw) >= nd
    out = out.sort_values(["_w", schema.I, schema.J], kind="stable").drop(columns="_w")
    return _fit_columns(out.reset_index(drop=True), force_fit)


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
        from .photo import probe_g2
        g = probe_g2(field, x[side_k], y[side_k], cx, cy, rad)
    return np.concatenate([np.fmin(g[:nd], g[nd:2 * nd]), g[2 * nd:]])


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


def valid_only(contacts: pd.DataFrame) -> pd.DataFrame:
    """The rows of a :func:`find_contacts` table marked valid (index reset)."""
    if schema.VALID not in contacts.columns:
        raise ValueError("contacts table has no 'valid' column")
    return contacts[contacts[schema.VALID].to_numpy(dtype=bool)].reset_index(drop=True)
