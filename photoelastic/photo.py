"""Photoelastic signal: gradient-squared (G^2) maps and per-disk / per-contact values.

Stencil "central4" (the default): the mean of the squared central differences along
the horizontal, vertical and both diagonal directions, each divided by its spacing
(2 px for the axes, 2*sqrt(2) px for the diagonals), so a linear ramp of slope s
(intensity per px) gives G^2 = s^2 / 2 in every direction. Units: intensity^2 / px^2
with intensities in [0, 1].

Per disk (:func:`disk_g2`): the mean over the disk shrunk by ``max(rim r, 1.5 px)``.
Per contact (:func:`contact_g2`, :func:`contact_columns`): probes just inside each disk
at the contact point. :func:`disk_wavenumber` measures fringe fineness (saturation),
:func:`reference_difference` gives the loaded-minus-unloaded signal, and
:func:`disk_columns` writes g2, force and saturated (with a ``calibration.Calibration``).
Conventions and measured figures: docs/photo_and_chains.md.
"""

from __future__ import annotations

import numpy as np
import cv2

from . import schema

_DIAG = 1.0 / (2.0 * np.sqrt(2.0))


def _kernel(pairs) -> np.ndarray:
    k = np.zeros((3, 3), np.float32)
    for (r, c), v in pairs:
        k[r, c] = v
    return k


# differences along x, y and the two diagonals, each divided by its spacing
_CENTRAL4 = (
    _kernel([((1, 2), 0.5), ((1, 0), -0.5)]),
    _kernel([((2, 1), 0.5), ((0, 1), -0.5)]),
    _kernel([((2, 2), _DIAG), ((0, 0), -_DIAG)]),
    _kernel([((2, 0), _DIAG), ((0, 2), -_DIAG)]),
)


#: mean G^2 of white noise of std s, in units of s^2, per stencil: central4 averages
#: (dI/dx)^2 + (dI/dy)^2 of spacing-2 differences (var s^2 / 2 each) and the two diagonals
#: (s^2 / 4 each), times 1/4; sobel's normalised kernels have squared weights 12 / 64, and
#: G^2 is half the sum over x and y
NOISE_G2 = {"central4": 0.375, "sobel": 0.1875}


def g2_map(image: np.ndarray, *, stencil: str = "central4") -> np.ndarray:
    """Per-pixel gradient squared of a grey image.

    Parameters
    ----------
    image : (H, W) float array
        Fringe intensity, nominally in [0, 1]. Non-finite pixels count as 0.
    stencil : {"central4", "sobel"}
        "central4": mean of squared central differences along x, y and the two
        diagonals, each scaled by its spacing. For a linear ramp I = s * (x cos a +
        y sin a) this gives exactly s^2 / 2 for every direction a (rotation
        invariant for ramps). "sobel": (Gx^2 + Gy^2) / 2 of the normalised 3x3
        Sobel derivatives, which gives the same s^2 / 2 on ramps.

    Returns
    -------
    (H, W) float32 array, intensity^2 / px^2; border pixels use replicated edges.
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError(f"g2_map expects a 2-D image, got shape {img.shape}")
    img = np.where(np.isfinite(img), img, 0.0).astype(np.float32)
    if stencil == "central4":
        # four 3x3 correlations with replicated borders (= np.pad(..., "edge")), squared
        # and summed in place: ~4x faster than slicing a padded copy on a 4 MP frame
        out = np.zeros(img.shape, np.float32)
        for kern in _CENTRAL4:
            d = cv2.filter2D(img, cv2.CV_32F, kern, borderType=cv2.BORDER_REPLICATE)
            np.multiply(d, d, out=d)
            out += d
        out *= 0.25
        return out
    if stencil == "sobel":
        gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
        gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
        return ((gx * gx + gy * gy) * 0.5).astype(np.float32)
    raise ValueError(f"unknown G^2 stencil {stencil!r} (use 'central4' or 'sobel')")


#: disc_mean sums the kernel at the points directly (instead of filtering the whole
#: field) while ``4 * points * kernel pixels`` stays below this many times the field size.
_DIRECT_FACTOR = 2.0
_DIRECT_CHUNK = 1 << 22  # gathered values per chunk (bounds the temporary memory)


def _disc_kernel(radius: float) -> tuple[np.ndarray, int]:
    rad = max(float(radius), 0.5)
    k = int(np.ceil(rad))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    kernel = (xx * xx + yy * yy <= rad * rad).astype(np.float32)
    kernel /= kernel.sum()
    return kernel, k


def _reflect(i: np.ndarray, n: int) -> np.ndarray:
    """Indices mirrored as cv2.BORDER_REFLECT (fedcba|abcdef|fedcba), any distance out."""
    m = np.mod(i, 2 * n)
    return np.where(m >= n, 2 * n - 1 - m, m)


def _filtered_at(f: np.ndarray, kernel: np.ndarray, k: int, rows: np.ndarray,
                 cols: np.ndarray) -> np.ndarray:
    """cv2.filter2D(f, kernel, BORDER_REFLECT)[rows, cols] without filtering the whole field.

    Only the kernel's non-zero taps are gathered; sums are float64, so the values agree
    with the full-frame filter to float32 round-off.
    """
    h, w = f.shape
    flat = np.ascontiguousarray(f).ravel()
    ky, kx = np.nonzero(kernel)
    kv = kernel[ky, kx].astype(np.float64)
    span = np.arange(-k, k + 1)
    out = np.empty(rows.shape, np.float64)
    step = max(1, _DIRECT_CHUNK // max(kv.size, 1))
    for a in range(0, rows.size, step):
        # mirror the 2k+1 rows and columns of each window, then index its disc taps
        rr = _reflect(rows[a:a + step, None] + span, h) * w
        cc = _reflect(cols[a:a + step, None] + span, w)
        out[a:a + step] = flat.take(rr[:, ky] + cc[:, kx]) @ kv
    return out


def disc_mean(field: np.ndarray, x, y, radius: float) -> np.ndarray:
    """Mean of ``field`` over discs of one radius (px) centred at points (x, y) (px).

    Defined as the field averaged with a normalised disc kernel (reflected borders),
    sampled bilinearly at the points. With few points the kernel is summed at the four
    pixels around each point only; otherwise the field is filtered once, so the cost
    never exceeds one pass over the field. Points outside the image give NaN.
    """
    f = np.asarray(field, dtype=np.float32)
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y, dtype=np.float64))
    kernel, k = _disc_kernel(radius)
    h, w = f.shape
    out = np.full(x.shape, np.nan)
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    if not inside.any():
        return out
    xs, ys = x[inside], y[inside]
    x0 = np.minimum(np.floor(xs).astype(int), w - 2 if w > 1 else 0)
    y0 = np.minimum(np.floor(ys).astype(int), h - 2 if h > 1 else 0)
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx, fy = xs - x0, ys - y0
    if 4.0 * xs.size * np.count_nonzero(kernel) <= _DIRECT_FACTOR * f.size:
        rr = np.concatenate([y0, y0, y1, y1])
        cc = np.concatenate([x0, x1, x0, x1])
        s00, s01, s10, s11 = np.split(_filtered_at(f, kernel, k, rr, cc), 4)
    else:
        smooth = cv2.filter2D(f, cv2.CV_32F, kernel, borderType=cv2.BORDER_REFLECT)
        s00, s01, s10, s11 = smooth[y0, x0], smooth[y0, x1], smooth[y1, x0], smooth[y1, x1]
    out[inside] = ((1 - fx) * (1 - fy) * s00 + fx * (1 - fy) * s01
                   + (1 - fx) * fy * s10 + fx * fy * s11)
    return out


def probe_g2(g2: np.ndarray, xs, ys, xc, yc, rad) -> np.ndarray:
    """Mean G^2 in probe discs of radius ``rad`` (px, one per probe) centred ``rad + 1`` px
    from each contact point (xc, yc) towards its disk centre (xs, ys): the contact probes
    of :func:`contact_columns` and ``contacts.find_contacts`` (one definition for both).

    disc_mean's kernel holds the pixels with dx^2 + dy^2 <= rad^2 (integers), so probes
    with the same floor(rad^2) share one filtered image: one filter2D per group, not per
    contact (radii vary continuously); each probe keeps its own inset.
    """
    xs, ys, xc, yc, rad = (np.atleast_1d(np.asarray(a, dtype=np.float64))
                           for a in (xs, ys, xc, yc, rad))
    out = np.full(xs.shape, np.nan)
    key = np.floor(np.maximum(rad, 0.5) ** 2)
    for kval in np.unique(key):
        m = key == kval
        rep = float(np.maximum(rad[m], 0.5).max())
        dx, dy = xs[m] - xc[m], ys[m] - yc[m]
        dd = np.hypot(dx, dy)
        dd = np.where(dd > 0, dd, 1.0)
        inset = rad[m] + 1.0
        out[m] = disc_mean(g2, xc[m] + inset * dx / dd, yc[m] + inset * dy / dd, rep)
    return out


def contact_g2(g2: np.ndarray, xi, yi, xc, yc, *, probe: float,
               inset: float | None = None) -> np.ndarray:
    """G^2 in a small disc just inside a disk at each of its contact points.

    Parameters
    ----------
    g2 : (H, W) array, the G^2 map.
    xi, yi : (N,) disk centres, px.
    xc, yc : (N,) contact points, px.
    probe : radius of the probe disc, px.
    inset : distance of the probe centre from the contact point towards the disk centre,
        px (default ``probe + 1``, so the probe stays inside the disk and off the rim).

    Returns
    -------
    (N,) mean G^2 in each probe (NaN where the probe centre leaves the image).
    """
    xi, yi, xc, yc = (np.asarray(a, dtype=np.float64) for a in (xi, yi, xc, yc))
    d = np.hypot(xi - xc, yi - yc)
    d = np.where(d > 0, d, 1.0)
    s = probe + 1.0 if inset is None else float(inset)
    px = xc + s * (xi - xc) / d
    py = yc + s * (yi - yc) / d
    return disc_mean(g2, px, py, probe)


# --------------------------------------------------------------------------------
# per-disk G^2
# --------------------------------------------------------------------------------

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
    ri = inner_radius(np.asarray(disks[schema.R], float), rim=rim)
    for x, y, r in zip(np.asarray(disks[schema.X], float), np.asarray(disks[schema.Y], float), ri):
        if np.isfinite(x) and np.isfinite(y) and np.isfinite(r):
            cv2.circle(m, (int(round(x * 16)), int(round(y * 16))), int(round(r * 16)), 1, -1,
                       shift=4)
    return m.astype(bool)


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
                noise: float) -> np.ndarray:
    """disk_wavenumber from the disks' mean G^2 (shared with disk_columns)."""
    if img.ndim != 2:
        raise ValueError(f"disk_wavenumber expects a 2-D fringe image, got shape {img.shape}")
    s = noise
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
    gg = g2_mean - NOISE_G2[stencil] * s * s
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.sqrt(np.maximum(gg, 0.0) / var)
        return np.where(var > max(4.0 * s * s, 1e-12), k, np.nan)


# --------------------------------------------------------------------------------
# loaded minus unloaded
# --------------------------------------------------------------------------------

def reference_difference(image: np.ndarray, reference: np.ndarray, *,
                         mode: str = "g2_of_difference", stencil: str = "central4") -> np.ndarray:
    """G^2 signal of the response to the load: loaded frame against an unloaded reference.

    Parameters
    ----------
    image, reference : (H, W) float arrays of the same shape
        Fringe images (intensity in [0, 1]) of the loaded and the unloaded packing,
        disks in the same places.
    mode : {"g2_of_difference", "difference_of_g2"}
        "g2_of_difference" (default): ``g2_map(image - reference)``. Light that does
        not depend on the load (stray light, finite extinction, edge glints, an
        illumination gradient) adds to both frames and cancels exactly, so only the
        load's fringes remain. "difference_of_g2": ``g2_map(image) - g2_map(reference)``,
        clipped at 0; it keeps the cross term ``2 grad(signal) . grad(static)`` and is
        given for comparison with tools that use it. Neither undoes residual
        birefringence exactly (fringe intensity is not additive in stress).
    stencil : G^2 stencil, see :func:`g2_map`.

    Returns
    -------
    (H, W) float32 G^2 map, intensity^2 / px^2.
    """
    a = np.asarray(image, dtype=np.float32)
    b = np.asarray(reference, dtype=np.float32)
    if a.shape != b.shape:
        raise ValueError(f"reference frame shape {b.shape} does not match the image shape "
                         f"{a.shape}")
    if a.ndim != 2:
        raise ValueError(f"reference_difference expects 2-D images, got shape {a.shape}")
    if mode == "g2_of_difference":
        return g2_map(a - b, stencil=stencil)
    if mode == "difference_of_g2":
        return np.maximum(g2_map(a, stencil=stencil) - g2_map(b, stencil=stencil), 0.0)
    raise ValueError(f"unknown reference mode {mode!r} (use 'g2_of_difference' or "
                     "'difference_of_g2')")


# --------------------------------------------------------------------------------
# table columns
# --------------------------------------------------------------------------------

def _pick_calibration(calibration, r: np.ndarray):
    """Index into a list of calibrations: the one whose radius is nearest each disk's."""
    cals = list(calibration) if isinstance(calibration, (list, tuple)) else [calibration]
    radii = np.array([c.radius_px for c in cals], dtype=np.float64)
    which = np.argmin(np.abs(np.log(np.maximum(r[:, None], 1e-9) / radii[None, :])), axis=1)
    return cals, which


def disk_columns(disks, g2: np.ndarray, *, rim: float = 0.1, calibration=None,
                 fringe: np.ndarray | None = None, method: str = "curve", i0: float = 1.0,
                 noise: float | None = 0.0, stencil: str = "central4"):
    """Copy of ``disks`` with the columns g2, and force and saturated when calibrated.

    Parameters
    ----------
    disks : DataFrame with id, x, y, r (px).
    g2 : (H, W) G^2 map.
    rim : rim fraction for :func:`disk_g2`.
    calibration : a ``calibration.Calibration``, a list of them (one per radius class:
        each disk uses the one with the nearest radius), or None (no force columns).
    fringe : optional (H, W) fringe image: with it the fringe wavenumber
        (:func:`disk_wavenumber`, noise estimated from the image) also flags saturated
        disks, independently of ``i0`` (see ``Calibration.saturated``).
    method : force method of ``Calibration.force`` ("curve" or "linear").
    i0 : fringe intensity of the polariscope, I = i0 sin^2(...) (1 for images scaled so a
        full fringe reaches 1; a dim camera frame has i0 < 1). G^2 is divided by i0^2
        before the calibration is applied; the g2 column keeps the measured value.
    noise : white-noise std of the fringe image; its G^2 (``NOISE_G2``: 3 s^2 / 8 for
        "central4", 3 s^2 / 16 for "sobel") is removed before the calibration (it biases light loads
        up). None: estimated from ``fringe`` with :func:`noise_sigma`.
    stencil : the stencil ``g2`` was made with (for the noise term).

    Returns
    -------
    DataFrame: the input columns plus g2 (intensity^2/px^2), force (N when the
    calibration has ``units == "N"``, else G^2 units) and saturated (bool).
    """
    out = disks.copy()
    v = disk_g2(g2, disks, rim=rim)
    out[schema.G2] = v
    if calibration is None:
        return out
    if not i0 > 0:
        raise ValueError(f"disk_columns: i0 must be positive, got {i0}")
    r = np.asarray(disks[schema.R], dtype=np.float64)
    if noise is None and fringe is None:
        raise ValueError("disk_columns: noise=None (estimate) needs the fringe image")
    wave = None
    if fringe is not None:
        img = np.asarray(fringe, dtype=np.float32)
        # one noise estimate serves the wavenumber and (noise=None) the G^2 floor
        s_img = noise_sigma(img)
        wave = _wavenumber(img, disks, rim=rim, g2_mean=v, stencil=stencil, noise=s_img)
        if noise is None:
            noise = s_img
    floor = NOISE_G2[stencil] * float(noise) ** 2
    v = np.maximum(v - floor, 0.0) / (i0 * i0)
    cals, which = _pick_calibration(calibration, r)
    force = np.full(len(out), np.nan)
    sat = np.zeros(len(out), dtype=bool)
    for n, cal in enumerate(cals):
        m = which == n
        if m.any():
            force[m] = cal.force(v[m], method=method)
            sat[m] = cal.saturated(v[m], wavenumber=None if wave is None else wave[m])
    out[schema.FORCE] = force
    out[schema.SATURATED] = sat
    return out


def _finite_mean(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise mean of the finite values of a and b (NaN where neither is)."""
    both = np.column_stack([a, b])
    fin = np.isfinite(both)
    tot = np.where(fin, both, 0.0).sum(axis=1)
    cnt = fin.sum(axis=1)
    return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)


def contact_columns(contacts, disks, g2: np.ndarray, *, probe: float = 0.2):
    """Copy of ``contacts`` with g2 per contact, and force split from the disk forces.

    Contact G^2 follows ``contacts.find_contacts``: a :func:`contact_g2` probe of radius
    ``probe`` times the smaller radius of the pair (the disk's radius for a wall
    contact) just inside each disk at the contact point, and the smaller of the two
    probe values. When ``disks`` has a force column (see :func:`disk_columns`), each
    disk's equivalent diametric load F is split over its contacts as
    ``2 F w_k / sum(w)``, with w_k the disk's own probe G^2 at contact k (a diametric
    disk gives F to each of its two contacts); a contact's force is the mean of its
    disks' shares (equal shares ``2 F / n`` when all of a disk's probes read zero, e.g. a
    clipped frame). This is a magnitude estimate, not a vector force; it is NaN only where
    the disk forces are.

    Parameters
    ----------
    contacts : DataFrame i, j, x, y, kind (px; wall rows have j < 0).
    disks : DataFrame id, x, y, r (+ force).
    g2 : (H, W) G^2 map.
    probe : probe radius as a fraction of the smaller radius (0 < probe < 0.5).

    Returns
    -------
    DataFrame: the input columns plus g2 (intensity^2/px^2) and, when available, force.
    """
    out = contacts.copy()
    n = len(out)
    if n == 0:
        out[schema.G2] = np.zeros(0)
        if schema.FORCE in disks.columns:
            out[schema.FORCE] = np.zeros(0)
        return out
    d = disks.set_index(schema.ID)
    i = np.asarray(out[schema.I], dtype=np.int64)
    j = np.asarray(out[schema.J], dtype=np.int64)
    missing = np.setdiff1d(np.concatenate([i, j[j >= 0]]), d.index.to_numpy())
    if len(missing):
        raise ValueError(f"contact_columns: contacts name disks the disks table does not "
                         f"hold (ids {missing[:5].tolist()}{' ...' if len(missing) > 5 else ''})")
    xc = np.asarray(out[schema.X], dtype=np.float64)
    yc = np.asarray(out[schema.Y], dtype=np.float64)
    is_disk = j >= 0
    ri = d.loc[i, schema.R].to_numpy(float)
    rj = np.where(is_disk, d.reindex(np.where(is_disk, j, i))[schema.R].to_numpy(float), ri)
    if not 0.0 < probe < 0.5:
        raise ValueError(f"contact_columns: probe must be in (0, 0.5) radii, got {probe}")
    pr = probe * np.minimum(ri, rj)
    gi = np.full(n, np.nan)
    gj = np.full(n, np.nan)
    xi_, yi_ = d.loc[i, schema.X].to_numpy(float), d.loc[i, schema.Y].to_numpy(float)
    jj = np.where(is_disk, j, i)
    xj_, yj_ = d.loc[jj, schema.X].to_numpy(float), d.loc[jj, schema.Y].to_numpy(float)
    gi[:] = probe_g2(g2, xi_, yi_, xc, yc, pr)
    gj[is_disk] = probe_g2(g2, xj_[is_disk], yj_[is_disk], xc[is_disk], yc[is_disk],
                           pr[is_disk])
    out[schema.G2] = np.where(is_disk, np.fmin(gi, gj), gi)
    if schema.FORCE in disks.columns:
        ends = np.concatenate([i, j[is_disk]])
        w = np.concatenate([gi, gj[is_disk]])
        w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
        uniq, inv = np.unique(ends, return_inverse=True)
        tot = np.bincount(inv, w, minlength=uniq.size)
        cnt = np.bincount(inv, minlength=uniq.size)
        fdisk = d.loc[uniq, schema.FORCE].to_numpy(float)
        # a disk whose probes all read G^2 = 0 (flat: unloaded or clipped) carries no
        # information on the split: equal shares, the limit of equal weights
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(tot[inv] > 0, 2.0 * fdisk[inv] * w / tot[inv],
                             2.0 * fdisk[inv] / cnt[inv])
        si = share[:n]
        sj = np.full(n, np.nan)
        sj[is_disk] = share[n:]
        out[schema.FORCE] = _finite_mean(si, np.where(is_disk, sj, si))
    return out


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
