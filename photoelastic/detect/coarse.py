"""Coarse disk search: shrunk-image vote peaks and a first radius per candidate."""

from __future__ import annotations

import math

import cv2
import numpy as np

from photoelastic.detect.rays import _remap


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
