"""Ideal disk images: exactly anti-aliased disks whose edges are known to round-off.

4x4 supersampled coverage, a Gaussian PSF and Gaussian noise (no clipping): the reference
scenes of the detector's tests and benchmarks (``synthetic_images.render`` is the realistic
photoelastic renderer).
"""

from __future__ import annotations

import cv2
import numpy as np


def touching_packing(n, radii, shape, rng, gap=(0.0, 1.0)):
    """Bidisperse disks grown by attaching each new disk to a random earlier one."""
    rng = np.random.default_rng(rng)
    H, W = shape
    xs, ys, rs = [], [], []
    for _ in range(60 * n):
        if len(xs) >= n:
            break
        r = radii[int(rng.random() < 0.5)]
        if not xs:
            x, y = rng.uniform(r, W - r), rng.uniform(r, H - r)
        else:
            i = rng.integers(len(xs))
            th = rng.uniform(0, 2 * np.pi)
            d = rs[i] + r + rng.uniform(*gap)
            x, y = xs[i] + d * np.cos(th), ys[i] + d * np.sin(th)
        if not (-0.3 * r < x < W - 1 + 0.3 * r and -0.3 * r < y < H - 1 + 0.3 * r):
            continue
        if xs and (np.hypot(np.array(xs) - x, np.array(ys) - y) - np.array(rs) - r).min() < gap[0]:
            continue
        xs.append(x)
        ys.append(y)
        rs.append(r)
    return np.array(xs), np.array(ys), np.array(rs, float)


def render(xs, ys, rs, shape, *, fg=0.65, bg=0.05, blur=1.0, noise=0.05, rng=0):
    """Float32 image (H, W): disks at level fg on bg, PSF blur (px), noise std (full scale).

    The default contrast (0.6 of full scale) is that of the synthetic particle image; no
    clipping, so noise stays Gaussian (clipping at 0 biases edges outwards-dark).
    """
    rng = np.random.default_rng(rng)
    H, W = shape
    cov = np.zeros(shape, np.float64)
    o = (np.arange(4) + 0.5) / 4 - 0.5
    for x, y, r in zip(xs, ys, rs):
        x0, x1 = max(0, int(x - r - 2)), min(W, int(x + r + 3))
        y0, y1 = max(0, int(y - r - 2)), min(H, int(y + r + 3))
        if x0 >= x1 or y0 >= y1:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        c = sum(((xx + ox - x) ** 2 + (yy + oy - y) ** 2 <= r * r) for oy in o for ox in o) / 16
        cov[y0:y1, x0:x1] = np.maximum(cov[y0:y1, x0:x1], c)
    img = (bg + (fg - bg) * cov).astype(np.float32)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    return (img + rng.normal(0, noise, shape)).astype(np.float32)
