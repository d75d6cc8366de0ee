"""Sampling the fringe signal for contact validation: probe discs, disk and background levels."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from photoelastic._shared.images import diff_sigma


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
    sigma = diff_sigma(diff)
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
