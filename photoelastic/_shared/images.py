"""Image statistics and sampling more than one stage uses."""

from __future__ import annotations

import cv2
import numpy as np


def diff_sigma(d: np.ndarray) -> float:
    """Pixel-noise std from differences of neighbouring pixels: 1.4826 MAD(d) / sqrt 2.

    The difference of two pixels carries twice the noise variance; the median absolute
    deviation ignores the few differences that straddle an edge.
    """
    return 1.4826 * float(np.median(np.abs(d - np.median(d)))) / np.sqrt(2.0)


def sample_bilinear(img: np.ndarray, mx: np.ndarray, my: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``img`` at (mx, my) (equal shapes (..., S), px), NaN outside."""
    shape = mx.shape
    S = shape[-1]
    fx = np.ascontiguousarray(mx, np.float32).reshape(-1, S)
    fy = np.ascontiguousarray(my, np.float32).reshape(-1, S)
    out = np.empty(fx.shape, np.float32)
    rows = 30000  # cv2.remap wants map sides below 2^15
    for i in range(0, len(fx), rows):
        out[i:i + rows] = cv2.remap(img, fx[i:i + rows], fy[i:i + rows], cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
    return out.reshape(shape)
