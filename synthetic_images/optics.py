"""Disk surface optics: in-disk texture and scratches, as a transmission map of the frame.

Real disks are cast or cut plastic: their transmission varies smoothly across a disk (a few
per cent: bubbles, thickness, dye) and polishing leaves thin scratches that scatter light out
of the camera's aperture. :func:`surface_map` returns the relative transmission of the disk
material per pixel (1 where nothing is in the way); the renderer multiplies every image's
disk light by ``1 + coverage (map - 1)``, so the background is untouched and the edge
anti-aliasing is kept.
"""

from __future__ import annotations

import cv2
import numpy as np

from synthetic_images.camera import gaussian


def surface_map(shape: tuple[int, int], x, y, r, *, texture: float = 0.0,
                texture_scale: float = 3.0, scratches: float = 0.0,
                scratch_depth: float = 0.3, rng=None) -> np.ndarray:
    """Relative transmission of the disk material: smooth texture times scratches.

    Parameters
    ----------
    shape : (H, W) px.
    x, y, r : (N,) disk centres and radii, px.
    texture : relative std of the transmission texture (0.05: +-5 %); a Gaussian random
        field of correlation length ``texture_scale`` px, the same field under every disk.
    texture_scale : px.
    scratches : mean number of scratches per disk (Poisson); each a straight chord 1 px wide
        (anti-aliased) at a random angle, within 0.8 r of the centre.
    scratch_depth : relative transmission loss on a scratch's centre line.
    rng : Generator or seed.

    Returns
    -------
    (H, W) float32 map, 1 where there is neither texture nor a scratch.
    """
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    h, w = shape
    out = np.ones(shape, np.float32)
    if texture > 0:
        field = g.standard_normal(shape, dtype=np.float32)
        field = gaussian(field, texture_scale)
        sd = float(field.std())
        if sd > 0:
            out += np.float32(texture / sd) * field
    if scratches > 0 and len(x):
        x, y, r = (np.asarray(v, float) for v in (x, y, r))
        counts = g.poisson(scratches, size=len(x))
        lines = np.zeros(shape, np.uint8)
        for k in np.flatnonzero(counts):
            for _ in range(int(counts[k])):
                th = g.uniform(0, np.pi)
                off = g.uniform(-0.8, 0.8) * r[k]
                half = np.sqrt(max(r[k] ** 2 - off ** 2, 0.0))
                nx, ny = -np.sin(th), np.cos(th)
                mx, my = x[k] + off * nx, y[k] + off * ny
                p0 = (mx - half * np.cos(th), my - half * np.sin(th))
                p1 = (mx + half * np.cos(th), my + half * np.sin(th))
                s = 1 << 4
                cv2.line(lines, (int(round(p0[0] * s)), int(round(p0[1] * s))),
                         (int(round(p1[0] * s)), int(round(p1[1] * s))), 255, 1,
                         lineType=cv2.LINE_AA, shift=4)
        out *= 1.0 - np.float32(scratch_depth / 255.0) * lines.astype(np.float32)
    return np.clip(out, 0.0, None)
