"""The colour signals as they were before issue 23 (whole-frame histogram, a mask per mode,
(H, W, 3) temporaries per colour): the reference the faster code in photoelastic.io.signals
is compared against (tests/io/test_signals_speed.py)."""

from __future__ import annotations

import numpy as np

from photoelastic.io.decode import POLARITIES
from photoelastic.io.signals import COLOUR_BINS, COLOUR_MIN_SHARE, _materials, _modes


def unstressed_colours_before(rgb: np.ndarray, *, polarity: str = "bright",
                              bins: int = COLOUR_BINS,
                              min_share: float = COLOUR_MIN_SHARE) -> np.ndarray:
    """The code before issue 23, kept to compare against."""
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"unstressed_colours needs an (H, W, 3) RGB image, got {rgb.shape}")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity: {polarity!r} is not one of {', '.join(POLARITIES)}")
    px = rgb[:, :, :3].reshape(-1, 3)
    px = px[np.isfinite(px).all(axis=1)]
    if len(px) == 0:
        return np.zeros((0, 3))
    idx = np.clip((px * bins).astype(np.int64), 0, bins - 1)
    flat = (idx[:, 0] * bins + idx[:, 1]) * bins + idx[:, 2]
    hist = np.bincount(flat, minlength=bins ** 3).reshape(bins, bins, bins).astype(np.float64)
    keep = _modes(hist, min_share)       # the peak rule, unchanged by issue 23
    modes = []
    for b in keep:
        near = np.all(np.abs(idx - b) <= 2, axis=1)
        modes.append(px[near].mean(axis=0, dtype=np.float64))
    if not modes:
        return np.median(px, axis=0).astype(np.float64)[None, :]
    # the dark and shade rules, unchanged by issue 23
    return _materials(np.array(modes), polarity)


def colour_deviation_before(rgb: np.ndarray, colours: np.ndarray | None = None, *,
                            polarity: str = "bright") -> np.ndarray:
    """The code before issue 23 (its argument checks left out), kept to compare against."""
    rgb = np.asarray(rgb, dtype=np.float32)
    ref = (unstressed_colours_before(rgb, polarity=polarity) if colours is None
           else np.asarray(colours, np.float64))
    out = np.full(rgb.shape[:2], np.inf, dtype=np.float32)
    for c in ref.astype(np.float32):
        d = rgb[:, :, :3] - c
        out = np.minimum(out, np.sqrt(np.einsum("ijk,ijk->ij", d, d)))
    out[~np.isfinite(rgb[:, :, :3]).all(axis=2)] = np.nan
    return out / np.float32(np.sqrt(3.0))
