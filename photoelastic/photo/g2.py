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

import cv2
import numpy as np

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


def _impulse(smooth: float) -> np.ndarray:
    """A unit impulse centred in a square wide enough for a blur of sigma ``smooth`` px."""
    n = 2 * int(np.ceil(4.0 * smooth)) + 7
    delta = np.zeros((n, n), np.float32)
    delta[n // 2, n // 2] = 1.0
    return delta


def noise_g2(stencil: str = "central4", smooth: float = 0.0) -> float:
    """Mean G^2 of unit white noise for ``g2_map(..., stencil=stencil, smooth=smooth)``.

    ``NOISE_G2[stencil]`` without smoothing; with it, the sum of the squared taps of the
    smoothing-then-stencil filter (the variance it passes), computed on an impulse.
    """
    if stencil not in NOISE_G2:
        raise ValueError(f"unknown G^2 stencil {stencil!r} (use 'central4' or 'sobel')")
    if not smooth > 0:
        return NOISE_G2[stencil]
    # G^2 of one impulse sums, over the pixels, the squared filter taps of every derivative
    return float(g2_map(_impulse(smooth), stencil=stencil, smooth=smooth).sum())


def smoothed_noise(smooth: float) -> float:
    """Std of unit white noise after the Gaussian blur of :func:`g2_map` (sigma ``smooth`` px):
    the root sum of the squared taps (1 without smoothing; ~1 / (2 sqrt(pi) sigma))."""
    if not smooth > 0:
        return 1.0
    h = cv2.GaussianBlur(_impulse(smooth), (0, 0), float(smooth),
                         borderType=cv2.BORDER_REPLICATE)
    return float(np.sqrt(np.sum(h.astype(np.float64) ** 2)))


def g2_map(image: np.ndarray, *, stencil: str = "central4", smooth: float = 0.0) -> np.ndarray:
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
    smooth : float
        Gaussian sigma (px) the image is smoothed with first (0: none). Ramps keep their
        G^2; fringes finer than ~3 sigma lose theirs, and so do pixel-scale texture and
        JPEG noise (a 4K frame's fringes span tens of px: ``photo.smooth``).

    Returns
    -------
    (H, W) float32 array, intensity^2 / px^2; border pixels use replicated edges.
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError(f"g2_map expects a 2-D image, got shape {img.shape}")
    img = np.where(np.isfinite(img), img, 0.0).astype(np.float32)
    if smooth > 0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), float(smooth),
                                          borderType=cv2.BORDER_REPLICATE), np.float32)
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
# loaded minus unloaded
# --------------------------------------------------------------------------------

def reference_difference(image: np.ndarray, reference: np.ndarray, *,
                         mode: str = "g2_of_difference", stencil: str = "central4",
                         smooth: float = 0.0) -> np.ndarray:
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
    stencil, smooth : G^2 stencil and pre-smoothing, see :func:`g2_map`.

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
        return g2_map(a - b, stencil=stencil, smooth=smooth)
    if mode == "difference_of_g2":
        return np.maximum(g2_map(a, stencil=stencil, smooth=smooth)
                          - g2_map(b, stencil=stencil, smooth=smooth), 0.0)
    raise ValueError(f"unknown reference mode {mode!r} (use 'g2_of_difference' or "
                     "'difference_of_g2')")
