"""Per-disk photoelastic values: G^2 inside each disk, the fringe wavenumber, the image noise and
the fringe amplitude."""

from __future__ import annotations

import cv2
import numpy as np

from photoelastic import schema
from photoelastic._shared.masks import fill_disks
from photoelastic.photo.g2 import g2_map, noise_g2, smoothed_noise

#: Smallest inset (px) of the disk-G^2 region from the fitted rim, whatever ``rim`` says:
#: the edge pixels carry the disk/background step and the refraction ring.
MIN_RIM_PX = 1.5


def inner_radius(r, *, rim: float = 0.1) -> np.ndarray:
    """Radius (px) of the region averaged for disk G^2: ``r - max(rim * r, 1.5)``, at least 0.5."""
    r = np.asarray(r, dtype=np.float64)
    return np.maximum(r - np.maximum(rim * r, MIN_RIM_PX), 0.5)


def interior_mask(shape, disks, *, rim: float) -> np.ndarray:
    """Boolean mask of shape ``shape``: the pixels within :func:`inner_radius` of a disk centre."""
    m = np.zeros(shape, dtype=np.uint8)
    x, y = np.asarray(disks[schema.X], float), np.asarray(disks[schema.Y], float)
    ri = inner_radius(np.asarray(disks[schema.R], float), rim=rim)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(ri)
    return fill_disks(m, x[ok], y[ok], ri[ok]).astype(bool)


def disk_g2(g2: np.ndarray, disks, *, rim: float = 0.1) -> np.ndarray:
    """Mean G^2 over the interior of each disk, rim excluded.

    A pixel belongs to disk k when its centre lies within ``inner_radius(r_k, rim=rim)``
    of (x_k, y_k), i.e. the disk shrunk by ``max(rim * r, 1.5)`` px. Non-finite G^2
    pixels and pixels outside the image are left out of the mean. Disks are handled
    independently (overlapping disks share pixels).
    This uses a summed-area table: the cost is one pass over the image plus one chord
    per disk row (about 10 ms for 500 disks on 4 MP).

    Parameters
    ----------
    g2 : (H, W) array
        G^2 map (``g2_map``), intensity^2 / px^2.
    disks : DataFrame with columns x, y, r (px), or an (N, 3) array of (x, y, r).
    rim : float
        Fraction of the radius excluded at the rim (0 <= rim < 1).

    Returns
    -------
    (N,) float64 array of mean G^2 (NaN for a disk with no usable pixel).
    """
    if not 0.0 <= rim < 1.0:
        raise ValueError(f"disk_g2: rim must be in [0, 1), got {rim}")
    f = np.asarray(g2)
    if f.ndim != 2:
        raise ValueError(f"disk_g2 expects a 2-D G^2 map, got shape {f.shape}")
    xyr = _xyr(disks)
    chords = _disk_chords(xyr, f.shape, rim=rim)
    if chords is None:
        return np.full(len(xyr), np.nan)
    finite = np.isfinite(f)
    all_finite = bool(finite.all())
    dt = np.float64 if f.dtype == np.float64 else np.float32
    vals = f if all_finite else np.where(finite, f, 0.0)
    sat = cv2.integral(np.ascontiguousarray(vals, dtype=dt), sdepth=cv2.CV_64F)
    cat = None if all_finite else cv2.integral(finite.astype(np.uint8), sdepth=cv2.CV_64F)
    return _chord_means(chords, sat, cat)


def _xyr(disks) -> np.ndarray:
    if hasattr(disks, "columns"):
        return np.column_stack([np.asarray(disks[c], dtype=np.float64)
                                for c in (schema.X, schema.Y, schema.R)])
    return np.asarray(disks, dtype=np.float64).reshape(-1, 3)


def _disk_chords(xyr: np.ndarray, shape, *, rim: float):
    """Row chords of each disk interior (see :func:`disk_g2`), or None when there is none.

    Returns (n, idx, rows, c0, c1, owner): disk count, the indices of the usable disks,
    and per chord its row, its column span [c0, c1) and its position in ``idx``.
    """
    n = len(xyr)
    if n == 0:
        return None
    h, w = shape
    x, y = xyr[:, 0], xyr[:, 1]
    ri = inner_radius(xyr[:, 2], rim=rim)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(ri)
    if not ok.any():
        return None
    # A summed-area table turns each disk into one chord sum per row it spans, so the
    # cost is ~ (image pixels + sum of disk diameters), not the disk areas.
    idx = np.flatnonzero(ok)
    xs, ys, rs = x[idx], y[idx], ri[idx]
    # pixel centres exactly on the circle count as inside despite round-off
    eps = 1e-9
    r0 = np.ceil(ys - rs - eps).astype(np.int64)
    nrows = np.maximum(np.floor(ys + rs + eps).astype(np.int64) - r0 + 1, 0)
    owner = np.repeat(np.arange(len(idx)), nrows)
    rows = r0[owner] + (np.arange(owner.size) - np.repeat(np.cumsum(nrows) - nrows, nrows))
    half = np.sqrt(np.maximum(rs[owner] ** 2 - (rows - ys[owner]) ** 2, 0.0)) + eps
    c0 = np.ceil(xs[owner] - half).astype(np.int64)
    c1 = np.floor(xs[owner] + half).astype(np.int64)
    keep = (rows >= 0) & (rows < h)
    c0 = np.clip(c0, 0, w)
    c1 = np.clip(c1 + 1, 0, w)  # exclusive end
    keep &= c1 > c0
    return n, idx, rows[keep], c0[keep], c1[keep], owner[keep]


def _chord_means(chords, sat: np.ndarray, cat: np.ndarray | None) -> np.ndarray:
    """Per-disk means from a summed-area table ``sat`` (and the pixel-count table ``cat``,
    None when every pixel counts)."""
    n, idx, rows, c0, c1, owner = chords

    def chord(t):  # sum over row `rows`, columns [c0, c1) of the table's source
        return (t[rows + 1, c1] - t[rows + 1, c0]) - (t[rows, c1] - t[rows, c0])

    out = np.full(n, np.nan)
    tot = np.bincount(owner, chord(sat), minlength=len(idx))
    if cat is None:
        cnt = np.bincount(owner, (c1 - c0).astype(np.float64), minlength=len(idx))
    else:
        cnt = np.bincount(owner, chord(cat), minlength=len(idx))
    with np.errstate(invalid="ignore", divide="ignore"):
        out[idx] = np.where(cnt > 0, tot / np.maximum(cnt, 1.0), np.nan)
    return out


def noise_sigma(image: np.ndarray) -> float:
    """Robust estimate of white pixel noise (same units as the image).

    Median absolute response to the 3x3 kernel [[1,-2,1],[-2,4,-2],[1,-2,1]] (which
    cancels locally linear signal; its response to white noise of std s has std 6 s),
    divided by 0.6745 * 6. Edges and fringes raise it only through the median.
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 3:
        raise ValueError(f"noise_sigma expects a 2-D image of at least 3x3, got {img.shape}")
    if not np.isfinite(img).all():
        img = np.where(np.isfinite(img), img, np.float32(0.0))
    resp = cv2.filter2D(img, cv2.CV_32F, _NOISE_KERNEL, borderType=cv2.BORDER_REFLECT)
    a = np.abs(resp[1:-1, 1:-1]).ravel()
    return float(_exact_median(a) / (0.6745 * 6.0))


def _exact_median(a: np.ndarray) -> float:
    """np.median of a finite 1-D array (which is reordered)."""
    n = a.size
    m = n // 2
    if n % 2:
        return _order_stats(a, [m])[0]
    return np.mean(_order_stats(a, [m - 1, m]))  # as np.median: mean of the middle two


def _order_stats(a: np.ndarray, ks) -> np.ndarray:
    """The values of rank ``ks`` (0-based) of a finite 1-D array (which is reordered).

    A strided subsample brackets each rank; only the values inside the bracket are
    partitioned, which is exact and a few times faster than partitioning all of a 4 MP
    frame. Falls back to a full partition when a bracket misses.
    """
    ks = [int(k) for k in ks]
    n = a.size
    if n < 1 << 16:
        a.partition(ks)
        return a[ks]
    sub = np.sort(a[::61])
    half = 6 * int(np.sqrt(sub.size)) + 2  # ~6 sigma of a sample rank, at least
    out = np.empty(len(ks), a.dtype)
    for i, k in enumerate(ks):
        q = (k * sub.size) // n
        lo, hi = sub[max(q - half, 0)], sub[min(q + half, sub.size - 1)]
        below = int(np.count_nonzero(a < lo))
        mid = a[(a >= lo) & (a <= hi)]
        if not below <= k < below + mid.size:
            a.partition(ks)
            return a[ks]
        mid.partition(k - below)
        out[i] = mid[k - below]
    return out


_NOISE_KERNEL = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def disk_wavenumber(fringe: np.ndarray, disks, *, rim: float = 0.1, g2: np.ndarray | None = None,
                    stencil: str = "central4", noise: float | None = 0.0) -> np.ndarray:
    """Fringe wavenumber of each disk, sqrt(G^2 / var(I)) over its interior, px^-1.

    Both G^2 and the intensity variance scale with the square of the fringe amplitude
    and ignore offsets, so the ratio is free of exposure, gain and background: it
    measures how fine the fringes are. It rises with the load and levels off near
    0.5-0.6 px^-1 once the fringes reach the pixel (and blur) scale, also far past the
    G^2 plateau where G^2 itself falls again; ``Calibration.saturated`` uses it.

    Parameters
    ----------
    fringe : (H, W) fringe image.
    disks : DataFrame x, y, r (px) or (N, 3) array.
    rim : rim fraction, as :func:`disk_g2`.
    g2 : its G^2 map (computed when None).
    noise : white-noise std of the image; its contributions (3 s^2 / 8 to "central4"
        G^2, s^2 to the variance) are removed first. None: estimated with
        :func:`noise_sigma`. Disks whose variance does not exceed 4 s^2 get NaN.

    Returns
    -------
    (N,) float64, px^-1 (NaN for disks without signal).
    """
    img = np.asarray(fringe, dtype=np.float32)
    if g2 is None:
        g2 = g2_map(img, stencil=stencil)
    s = noise_sigma(img) if noise is None else float(noise)
    return _wavenumber(img, disks, rim=rim, g2_mean=disk_g2(g2, disks, rim=rim),
                       stencil=stencil, noise=s)


def _wavenumber(img: np.ndarray, disks, *, rim: float, g2_mean: np.ndarray, stencil: str,
                noise: float, smooth: float = 0.0) -> np.ndarray:
    """disk_wavenumber from the disks' mean G^2 (shared with disk_columns); ``smooth``:
    the Gaussian sigma (px) g2_mean was made with: the variance is the smoothed image's."""
    if img.ndim != 2:
        raise ValueError(f"disk_wavenumber expects a 2-D fringe image, got shape {img.shape}")
    s = noise
    if smooth > 0:
        img = cv2.GaussianBlur(np.where(np.isfinite(img), img, 0.0).astype(np.float32), (0, 0),
                               float(smooth), borderType=cv2.BORDER_REPLICATE)
        s = noise * smoothed_noise(smooth)    # white noise through the blur
    xyr = _xyr(disks)
    chords = _disk_chords(xyr, img.shape, rim=rim)
    if chords is None:
        m1 = m2 = np.full(len(xyr), np.nan)
    elif np.isfinite(img).all():
        # one pass gives both tables; float32 squares are exact in float64, so these
        # equal the integrals of img and img.astype(float64) ** 2
        sat, sq = cv2.integral2(np.ascontiguousarray(img), sdepth=cv2.CV_64F,
                                sqdepth=cv2.CV_64F)
        m1, m2 = _chord_means(chords, sat, None), _chord_means(chords, sq, None)
    else:
        m1 = disk_g2(img, disks, rim=rim)
        m2 = disk_g2(img.astype(np.float64) ** 2, disks, rim=rim)
    var = m2 - m1 * m1 - s * s
    gg = g2_mean - noise_g2(stencil, smooth) * noise * noise
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.sqrt(np.maximum(gg, 0.0) / var)
        return np.where(var > max(4.0 * s * s, 1e-12), k, np.nan)


def fringe_amplitude(fringe: np.ndarray, disks) -> float:
    """Fringe amplitude I0 of I = I0 sin^2(...): the 0.5-99.5 % intensity spread inside the disks.

    A frame where no disk reaches a full fringe underestimates I0 (so over-estimates
    G^2-derived forces); set ``photo.i0`` when the polariscope's full-fringe level is known.
    Returns 1.0 when there are no disk pixels.
    """
    if disks is None or not len(disks):
        return 1.0
    f = np.asarray(fringe, dtype=np.float32)
    v = f[interior_mask(f.shape, disks, rim=0.1)]
    v = v[np.isfinite(v)]
    if v.size < 16:
        return 1.0
    lo, hi = _percentiles(v, (0.5, 99.5))
    return float(max(hi - lo, 1e-3))


def _percentiles(v: np.ndarray, qs) -> list[float]:
    """np.percentile(v, qs) (linear method) of a finite 1-D array, by exact selection."""
    pos = [q / 100.0 * (v.size - 1) for q in qs]
    ranks = sorted({int(np.floor(p)) for p in pos} | {min(int(np.floor(p)) + 1, v.size - 1)
                                                      for p in pos})
    at = dict(zip(ranks, _order_stats(v, ranks).astype(np.float64)))
    out = []
    for p in pos:
        k = int(np.floor(p))
        a, b, t = at[k], at[min(k + 1, v.size - 1)], p - k
        out.append(a + (b - a) * t)
    return out
