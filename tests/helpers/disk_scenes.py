"""The detect tests' scenes: ideal disk images (synthetic_images.ideal), their frame size and
the disks wholly inside it."""

from __future__ import annotations

from synthetic_images.ideal import render, touching_packing

__all__ = ["SHAPE", "interior", "render", "touching_packing"]


SHAPE = (300, 420)


def interior(xs, ys, rs, shape, margin=3.0):
    """Mask of the disks wholly inside the frame, ``margin`` px clear of every edge."""
    H, W = shape
    return ((xs - rs > margin) & (ys - rs > margin)
            & (xs + rs < W - 1 - margin) & (ys + rs < H - 1 - margin))
