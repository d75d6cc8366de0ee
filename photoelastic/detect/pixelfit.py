"""Final sub-pixel disk fit on the pixels themselves (a blurred-disk intensity model).

The ray-based edge fits in :mod:`photoelastic.detect` estimate a level, a contrast and a
shift on every ray and then a circle through the shifts. At high noise that is far from
efficient: each ray spends its few samples on its own level and contrast, and the shift is a
ratio of two noisy coefficients. Here every pixel of a band around the rim enters one
least-squares fit per disk of

    I(p) = a + C * min(Phi_i(p) + sum_j Phi_j(p), 1),  Phi_k(p) = Phi((R_k - |p - c_k|) / w)

(``Phi`` the normal CDF, ``w`` the edge width: optical blur and the pixel's area; j runs
over the other disks whose bands hold p, at their current circles, so the blurred rims of
touching disks add as the optics add them), in the five unknowns (cx, cy, R, a, C) of each
disk: a least-squares estimate (the maximum-likelihood one under white Gaussian noise,
but for the robust weights), solved by a few Jacobi-style Gauss-Newton steps from the ray
fit's circles. Where the sensor clips, the model is the clipped mean E[clip(I + noise)].
Pixels inside another disk's interior are left out, and residuals are Tukey-weighted
against the larger of the frame's noise and the residuals' spread at the start, so
fringes, text or a neighbour the detector missed do not pull the circle.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.special import ndtr

from photoelastic._shared.masks import fill_disks

# Half width of the band fitted around each rim, in edge widths (+ 0.5 px): beyond 3 w the model is
# flat and the pixels only measure a and C.
_BAND = 3.0
# Tukey's biweight constant, in noise sigmas (95 % efficiency under Gaussian noise).
_TUKEY = 4.685
# A step that moves the circle by more than this (px) from its start is not trusted: the
# ray fit is within ~1 px, so a larger move means the model does not describe the rim.
_MAX_MOVE = 1.5
# A disk's fitted contrast must exceed this many of its standard errors to be used.
_MIN_SNR = 5.0
# Largest last Gauss-Newton step (px, centre or radius) of a fit that is used.
_SETTLED = 0.1


class PixelFit(NamedTuple):
    """Result of :func:`fit_circles` (see there)."""

    circles: np.ndarray
    ok: np.ndarray
    contrast: np.ndarray
    inliers: np.ndarray
    se: np.ndarray


def _band_pixels(img, circ, half, inner):
    """Flat pixel lists of the band |rho - r| <= half around each circle, grouped by disk.

    ``circ`` (N, 3) must be sorted by its rounded radius (one template per radius).
    Pixels outside the image, NaN ones and those inside another disk's interior (``inner``
    (H, W) int32: k + 1 inside disk k's interior, else 0) are left out. Returns (disk, x,
    y, flat index, value): arrays (M,), sorted by disk.
    """
    H, W = img.shape
    img_f = img.ravel()
    inner_f = inner.ravel()
    out = [[] for _ in range(5)]
    ix = np.round(circ[:, 0]).astype(np.int32)
    iy = np.round(circ[:, 1]).astype(np.int32)
    r_int = np.round(circ[:, 2]).astype(int)
    for R in np.unique(r_int):
        sel = np.flatnonzero(r_int == R)
        # offsets that can lie in the band for any sub-pixel centre (|frac| <= 0.5) and
        # radius (|R - round(R)| <= 0.5): the band widened by 0.5 + sqrt(0.5)
        m = int(math.ceil(R + half + 1.3))
        g = np.arange(-m, m + 1, dtype=np.int32)
        gx, gy = np.meshgrid(g, g)
        rr = np.hypot(gx, gy)
        tpl = np.abs(rr - R) <= half + 1.21
        gx, gy = gx[tpl], gy[tpl]
        px = ix[sel, None] + gx[None]
        py = iy[sel, None] + gy[None]
        ex = (px - circ[sel, 0, None]).astype(np.float32)
        ey = (py - circ[sel, 1, None]).astype(np.float32)
        rho = np.sqrt(ex * ex + ey * ey)
        keep = (np.abs(rho - circ[sel, 2, None].astype(np.float32)) <= half) & (px >= 0) \
            & (px < W) & (py >= 0) & (py < H)
        flat = np.where(keep, py.astype(np.int64) * W + px, 0)
        own = inner_f[flat]
        val = img_f[flat]
        keep &= ((own == 0) | (own == sel[:, None] + 1)) & np.isfinite(val)
        d = np.broadcast_to(sel[:, None], px.shape)
        for lst, a in zip(out, (d, px, py, flat, val)):
            lst.append(a[keep])
    return tuple(np.concatenate(lst) for lst in out)


def fit_circles(image, circ, *, width, sigma_n, iters=2, clip=True):
    """Refine circles by a least-squares blurred-disk fit on the pixels of their rims.

    Parameters
    ----------
    image : array (H, W) float32
        Disks brighter than the background (flip it first for dark disks), unsmoothed.
    circ : array (N, 3)
        Starting circles (x, y, r), px, within ~1 px of the rim.
    width : float
        Edge width (px): the Gaussian sigma of the rim's step, optics and pixel area.
    sigma_n : float
        Pixel noise std (image units): the noise of the clipping model, and the least scale
        of the robust weights and of the standard errors (the residuals' spread at the
        start when larger).
    iters : int
        Gauss-Newton steps (>= 1).
    clip : bool
        Model the sensor's clipping where the image has it (see ``_clip_levels``). Off for
        an image whose pixels are averages (a shrunk frame): their mean is the clipped mean
        of the original pixels, whose noise is not ``sigma_n``.

    Returns
    -------
    PixelFit
        ``circles`` (N, 3): (x, y, R), px, R the radius where the model crosses half its
        contrast (the blurred step's middle; a blurred disk's half-level contour lies
        ~w^2 / 2R inside its rim, which :func:`photoelastic.detect.disks` adds back);
        ``ok`` (N,) bool: False where the fit was not used (too few pixels, a contrast
        below ``_MIN_SNR`` standard errors, a last step above ``_SETTLED`` and twice the
        centre's standard error, a move beyond ``_MAX_MOVE``), those rows holding the
        start; ``contrast`` (N,): the fitted C (image units, NaN where no pixel);
        ``inliers`` (N,): the fraction of the disk's pixels the robust weights keep at
        >= 0.5 (NaN where no pixel); ``se`` (N,): the centre's standard error (px, the
        root of the two coordinates' variances from the fit's normal equations; NaN
        where the fit was not used: it is the error of a circle the row does not hold).
    """
    if int(iters) < 1:
        raise ValueError(f"iters: expected >= 1, got {iters!r}")
    circ = np.asarray(circ, float)
    n = len(circ)
    out = circ.copy()
    ok = np.zeros(n, bool)
    nan = np.full(n, np.nan)
    if n == 0:
        return PixelFit(out, ok, nan, nan, nan)
    img = np.asarray(image, np.float32)
    H, W = img.shape
    w = float(width)
    half = _BAND * w + 0.5      # half width (px) of the band of pixels fitted
    # work in the order of the rounded radius (the band templates' order), undone at the end
    perm = np.argsort(np.round(circ[:, 2]), kind="stable")
    circ = circ[perm]
    # pixels inside another disk's interior say nothing about this disk's rim
    inner = np.zeros((H, W), np.int32)
    rad = circ[:, 2] - half - 0.5
    k = np.flatnonzero(rad > 0)
    fill_disks(inner, circ[k, 0], circ[k, 1], rad[k], values=k + 1)
    d, px, py, flat, val = _band_pixels(img, circ, half, inner)
    M = len(d)
    if M == 0:
        return PixelFit(out, ok, nan, nan, nan)
    # pixels in two or more bands (near contacts): their model is the sum of the disks.
    # Found on the interior map, free now that the band is read (sorting all M pixels took
    # ~45 ms of ~0.4 s on a 4 MP frame): each pixel keeps the index of its last entry, an
    # entry that lost that write has a pixel shared with a later one, and those pixels are
    # marked -1.
    last = inner.ravel()
    idx = np.arange(M, dtype=np.int32)
    last[flat] = idx            # repeated indices: the last value is assigned
    last[flat[last[flat] != idx]] = -1
    shared = np.flatnonzero(last[flat] == -1)
    sh_inv = np.unique(flat[shared], return_inverse=True)[1]    # one id per shared pixel
    pxf, pyf = px.astype(np.float32), py.astype(np.float32)
    counts = np.bincount(d, minlength=n)
    has = counts > 0
    seg_all = np.searchsorted(d, np.arange(n + 1))      # each disk's first pixel, and M
    seg = seg_all[:-1][has]
    cx, cy, R = (circ[:, i].astype(np.float32) for i in range(3))
    scale = np.float32(max(float(sigma_n), 1e-3) * _TUKEY)
    wt = np.ones(M, np.float32)
    inv_w = np.float32(1.0 / w)
    kg = np.float32(1.0 / (w * math.sqrt(2 * math.pi)))
    clip = _clip_levels(img) if clip else None
    sig = np.float32(max(float(sigma_n), 1e-3))
    a = C = None
    iu, ju = np.triu_indices(5)
    # normal equations accumulated over chunks of whole disks (~64k pixels): a small buffer
    # stays in cache and is not page-faulted in afresh, unlike a (20, M) one
    chunks = _chunks(seg_all, 1 << 16)
    buf = np.empty((20, max(p1 - p0 for _, _, p0, p1 in chunks)), np.float32)
    for _ in range(iters):
        ex = pxf - np.repeat(cx, counts)
        ey = pyf - np.repeat(cy, counts)
        rho = np.sqrt(ex * ex + ey * ey)
        u = (np.repeat(R, counts) - rho) * inv_w
        T = ndtr(u)
        # touching disks add their blurred coverages (the optics blur the sum); where the
        # sum passes 1 (overlapping disks of a synthetic scene) the pixel is saturated
        U = T.copy()
        free = None
        if len(shared):
            Ssh = np.bincount(sh_inv, weights=T[shared])[sh_inv].astype(np.float32)
            U[shared] = np.minimum(Ssh, 1.0)
            free = np.ones(M, np.float32)
            free[shared] = Ssh < 1.0
        first = a is None
        if first:
            a, C = _linear_ac(U, val, wt, seg, has, n)  # the linear unknowns at the start
        Cd = np.repeat(C.astype(np.float32), counts)
        m = np.repeat(a.astype(np.float32), counts) + Cd * U
        dm = None
        if clip is not None:
            # a clipped sensor records E[clip(m + noise)], not m: without this the clipped
            # side's level is biased by up to ~0.4 sigma and the rim moves towards it
            m, dm = _clipped_mean(m, clip, sig)
        res = val - m
        if first:
            # The weights' scale: the noise, or the spread of the residuals at the start
            # when larger. On clean real frames (JPEG: noise ~0) the model's own mismatch
            # (rim profile, fringe light) sets it; scaled to the noise alone the weights
            # would reject the rim and leave the circle where it started.
            spread = np.float32(1.4826 * np.median(np.abs(res)))
            scale = np.float32(max(float(scale), float(spread) * _TUKEY))
            sig_se = max(float(sig), float(spread))
        z = res / scale
        z *= z
        wt = np.maximum(1.0 - z, 0.0)
        wt *= wt
        g = np.exp(np.float32(-0.5) * u * u)
        g *= kg
        g *= Cd                                                          # d model / d R
        if dm is not None:
            g *= dm
        if free is not None:
            g *= free
        gr = g / np.maximum(rho, np.float32(1e-6))
        jc = U if dm is None else U * dm
        J = (gr * ex, gr * ey, g, dm, jc)       # dm None: the constant column of ones
        cols = [J[0] * wt, J[1] * wt, J[2] * wt, wt if dm is None else dm * wt, J[4] * wt]
        tot = np.zeros((20, n))
        for k0, k1, p0, p1 in chunks:
            L = p1 - p0
            sl = slice(p0, p1)
            cs = [None if c is None else c[sl] for c in cols]
            js = [None if j is None else j[sl] for j in J]
            for q, (i, j) in enumerate(zip(iu, ju)):
                if js[j] is None:
                    buf[q, :L] = cs[i]
                else:
                    np.multiply(cs[i], js[j], out=buf[q, :L])
            r_ = res[sl]
            for i in range(5):
                np.multiply(cs[i], r_, out=buf[15 + i, :L])
            nz = counts[k0:k1] > 0
            tot[:, k0:k1][:, nz] = np.add.reduceat(buf[:, :L], seg_all[k0:k1][nz] - p0, axis=1)
        A = np.zeros((n, 5, 5))
        A[:, iu, ju] = tot[:15].T
        A[:, ju, iu] = tot[:15].T
        b = tot[15:].T
        A += 1e-9 * np.eye(5) * (1.0 + np.trace(A, axis1=1, axis2=2))[:, None, None]
        Ainv = np.linalg.inv(A)
        step = (Ainv @ b[..., None])[..., 0]
        step = np.where(np.isfinite(step), step, 0.0)
        cx += step[:, 0].astype(np.float32)
        cy += step[:, 1].astype(np.float32)
        R += step[:, 2].astype(np.float32)
        a = a + step[:, 3]
        C = C + step[:, 4]
    last = np.maximum(np.hypot(step[:, 0], step[:, 1]), np.abs(step[:, 2]))
    cx, cy, R = (v.astype(float) for v in (cx, cy, R))
    move = np.hypot(cx - circ[:, 0], cy - circ[:, 1])
    enough = counts >= 20
    # the contrast must be measured, not merely positive: > _MIN_SNR standard errors
    se_c = sig_se * np.sqrt(np.maximum(Ainv[:, 4, 4], 0.0))
    enough &= C > _MIN_SNR * se_c
    # and the fit must have settled: a last step above _SETTLED px and above twice the
    # centre's standard error means the steps were still walking (a start too far for the
    # iterations given, or a rim the model misfits); within the error it is noise
    se_xy = sig_se * np.sqrt(np.maximum(Ainv[:, 0, 0] + Ainv[:, 1, 1], 0.0))
    enough &= last <= np.maximum(_SETTLED, 2.0 * se_xy)
    ok = enough & (C > 0) & (move <= _MAX_MOVE) & (np.abs(R - circ[:, 2]) <= _MAX_MOVE) \
        & np.isfinite(cx) & np.isfinite(cy) & np.isfinite(R)
    fitted = circ.copy()
    fitted[ok] = np.c_[cx, cy, R][ok]
    inl = np.zeros(n)
    inl[has] = np.add.reduceat((wt >= 0.5).astype(np.float32), seg) / counts[has]
    # back to the caller's order
    back = np.empty(n, np.int64)
    back[perm] = np.arange(n)
    return PixelFit(fitted[back], ok[back], np.where(has, C, np.nan)[back],
                    np.where(has, inl, np.nan)[back], np.where(ok, se_xy, np.nan)[back])


def _chunks(seg, size):
    """Runs of whole disks: (k0, k1, p0, p1) with disks k0..k1-1 holding pixels p0..p1-1,
    each run at most ``size`` pixels unless one disk alone has more. ``seg`` (N + 1,) are
    the disks' first pixels and the total."""
    out = []
    k0, n = 0, len(seg) - 1
    while k0 < n:
        k1 = int(np.searchsorted(seg, seg[k0] + size, side="right")) - 1
        k1 = min(max(k1, k0 + 1), n)
        out.append((k0, k1, int(seg[k0]), int(seg[k1])))
        k0 = k1
    return out


def _clip_levels(img):
    """(lo, hi) of a sensor's clipping when >= 0.1 % of the pixels sit at the image's
    extreme value on that side (+-inf on a side that is not clipped), or None."""
    v = img.ravel()
    sub = v[::max(1, v.size // 250_000)]
    sub = sub[np.isfinite(sub)]
    if sub.size == 0:
        return None
    lo, hi = float(sub.min()), float(sub.max())
    lo_c = (sub <= lo).mean() >= 1e-3
    hi_c = (sub >= hi).mean() >= 1e-3
    if not (lo_c or hi_c):
        return None
    return (lo if lo_c else -np.inf, hi if hi_c else np.inf)


def _clipped_mean(m, clip, sig):
    """E[clip(m + e)] for e ~ N(0, sig^2) and its derivative in m (float32 arrays).

    Exact: clip(x) = x + (lo - x)+ - (x - hi)+ for lo <= hi, and each ramp's mean is
    closed-form; the derivative is P(lo < m + e < hi).
    """
    lo, hi = clip
    e = np.zeros_like(m)
    dm = np.ones_like(m)
    if np.isfinite(lo):
        al = (m - np.float32(lo)) / sig
        Pl = ndtr(al)
        # E[max(X, lo)] = lo + (m - lo) Phi(al) + sig phi(al)
        e += (np.float32(lo) - m) * (1 - Pl) + sig * _phi(al)
        dm -= 1 - Pl
    if np.isfinite(hi):
        bh = (np.float32(hi) - m) / sig
        Ph = ndtr(bh)
        e -= (m - np.float32(hi)) * (1 - Ph) + sig * _phi(bh)
        dm -= 1 - Ph
    return m + e, dm


def _phi(x):
    return np.exp(np.float32(-0.5) * x * x) * np.float32(1.0 / math.sqrt(2 * math.pi))


def _linear_ac(T, val, wt, seg, has, n):
    """Per-disk weighted linear fit val ~ a + C T; (a, C) arrays (n,)."""
    cols = np.empty((5, len(T)), np.result_type(wt, T, val))
    cols[0] = wt
    np.multiply(wt, T, out=cols[1])
    np.multiply(cols[1], T, out=cols[2])
    np.multiply(wt, val, out=cols[3])
    np.multiply(cols[1], val, out=cols[4])
    s = np.zeros((5, n))
    s[:, has] = np.add.reduceat(cols, seg, axis=1)
    s0, s1, s2, sy, sty = s
    det = s0 * s2 - s1 * s1
    with np.errstate(invalid="ignore", divide="ignore"):
        C = np.where(det > 1e-12, (s0 * sty - s1 * sy) / det, 1.0)
        a = np.where(s0 > 0, (sy - C * s1) / s0, 0.0)
    return a, C
