"""Image statistics more than one stage uses."""

from __future__ import annotations

import numpy as np


def diff_sigma(d: np.ndarray) -> float:
    """Pixel-noise std from differences of neighbouring pixels: 1.4826 MAD(d) / sqrt 2.

    The difference of two pixels carries twice the noise variance; the median absolute
    deviation ignores the few differences that straddle an edge.
    """
    return 1.4826 * float(np.median(np.abs(d - np.median(d)))) / np.sqrt(2.0)
