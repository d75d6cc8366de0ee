"""Intensities and signals: float conversion, luma, colour channels and the colour deviation from
the unstressed colours."""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy import ndimage as ndi

from photoelastic.io.decode import _LUMA, CHANNELS, POLARITIES

log = logging.getLogger(__name__)


def _scale(dt: np.dtype) -> float:
    """Divisor taking native samples to nominal [0, 1] (1 for floats and booleans)."""
    if dt.kind in "ui":
        return float(np.iinfo(dt).max)
    if dt.kind in "fb":
        return 1.0
    raise ValueError(f"unsupported sample type {dt}")


def to_float(img: np.ndarray) -> np.ndarray:
    """Native intensities to float32: uint8 / 255, uint16 / 65535, floats as given.

    Other unsigned integers are divided by their maximum, signed integers by their
    maximum (range [-1, 1]), booleans give 0 / 1. Shape is kept.
    """
    dt = img.dtype
    scale = _scale(dt)
    if dt.kind == "f":
        return img.astype(np.float32, copy=False)
    if dt.itemsize >= 4:
        # float64 keeps 32-bit integers exact before the single rounding to float32
        return (img.astype(np.float64) / scale).astype(np.float32)
    out = img.astype(np.float32)
    if scale != 1.0:
        out /= np.float32(scale)
    return out


def _grey(img: np.ndarray) -> np.ndarray:
    """Native (H, W) or (H, W, 3) RGB image to (H, W) float32 grey (luma for colour)."""
    if img.ndim == 2:
        return to_float(img)
    if img.dtype == np.uint8 or img.dtype == np.uint16:
        # One fused weighted sum with the intensity scale folded into the weights.
        weights = np.array([_LUMA], dtype=np.float64) / _scale(img.dtype)
        return cv2.transform(img.astype(np.float32), weights)
    return luma(to_float(img))


def luma(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) float RGB to (H, W) float32 luma, 0.299 R + 0.587 G + 0.114 B.

    ITU-R BT.601 weights, as OpenCV's RGB2GRAY. A (H, W) input is returned as
    float32. Non-finite values propagate.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim == 2:
        return rgb.astype(np.float32, copy=False)
    return cv2.transform(np.ascontiguousarray(rgb, dtype=np.float32),
                         np.array([_LUMA], dtype=np.float64))


#: colour histogram of :func:`colour_deviation`: bins per RGB axis, and the least share
#: of the frame's pixels a colour mode must hold (within +-2 bins) to count as unstressed.
#: Unloaded disks and the back-light hold several per cent each (brightfield-box: 12 % and
#: 6 %); a stressed region's colours run through the isochromatic sequence, each band a
#: small share (<= 2 % in tests/test_frames.py's scene, where one stressed disk covers a
#: sixth of the frame)
COLOUR_BINS = 32


COLOUR_MIN_SHARE = 0.03


#: bright field: modes darker (luma) than this fraction of the brightest are dark fringes
DARK_MODE_FRACTION = 0.2


#: bright field: a mode of (nearly) a brighter disk mode's hue (chromaticity within
#: SHADE_HUE) at less than SHADE_FRACTION of its luma is that material's dark fringe.
#: brightfield-box's modes (white paint, teal disks, beige back-light) differ in hue by
#: >= 0.06; a dyed disk's first extinction band keeps the dye's hue within ~0.02
SHADE_HUE = 0.03
SHADE_FRACTION = 0.7


def unstressed_colours(rgb: np.ndarray, *, polarity: str = "bright", bins: int = COLOUR_BINS,
                       min_share: float = COLOUR_MIN_SHARE) -> np.ndarray:
    """The dominant colours of a frame: the modes of its colour histogram.

    Unstressed material (unloaded disks, the back-light, a painted-out region) shows one
    colour each, up to noise and texture, so each makes a sharp mode of the RGB
    histogram; stressed regions spread over the isochromatic colour sequence and make
    none. A mode is a local maximum of the histogram (``bins`` per axis, smoothed by a
    1-bin Gaussian) within the 5-bin cube around it, and that cube must hold at least
    ``min_share`` of the finite pixels; the mode's colour is the mean of those pixels.

    Dark fringes gather near black whatever their hue, so they can make a mode too: in
    bright field unstressed material transmits, and a mode darker (luma) than
    ``DARK_MODE_FRACTION`` of the brightest mode is extinction (a dark fringe, an opaque
    object), not an unstressed colour; in dark field the unstressed colour is the
    extinction itself, the darkest mode.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1]; non-finite pixels are
        left out.
    polarity : "bright" or "dark" polariscope field (see above).
    bins : histogram bins per axis over [0, 1].
    min_share : least fraction of the pixels in a mode's 5-bin cube.

    Returns
    -------
    (K, 3) float64 array of colours, the most populous first; K >= 1 (the whole frame's
    median colour when no mode qualifies, or an empty (0, 3) array without finite pixels).
    """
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
    smooth = ndi.gaussian_filter(hist, 1.0, mode="constant")
    # a 5-bin cube: modes closer than ~2 bins (0.06 of the range) are one colour
    peaks = np.argwhere((smooth == ndi.maximum_filter(smooth, size=5, mode="constant"))
                        & (smooth > 0))
    mass = ndi.uniform_filter(hist, size=5, mode="constant") * 125.0
    share = mass[tuple(peaks.T)] / len(px)
    keep = peaks[share >= min_share]
    order = np.argsort(-mass[tuple(keep.T)], kind="stable")
    modes = []
    for b in keep[order]:
        near = np.all(np.abs(idx - b) <= 2, axis=1)
        modes.append(px[near].mean(axis=0, dtype=np.float64))
    if not modes:
        return np.median(px, axis=0).astype(np.float64)[None, :]
    colours = np.array(modes)
    lum = colours @ np.array(_LUMA)
    if polarity == "dark":
        return colours[[int(np.argmin(lum))]]
    keep = lum >= DARK_MODE_FRACTION * lum.max()
    # a darker copy of a dyed material's hue is its extinction band (the first dark fringe
    # through a dyed disk), not another unstressed colour. Not of the back-light's (the
    # brightest mode): grey disks on a white lamp, brown ones on a beige lamp are materials
    chroma = colours / np.maximum(colours.sum(axis=1, keepdims=True), 1e-9)
    lamp = int(np.argmax(lum))
    parent = keep.copy()
    parent[lamp] = False
    shade = np.zeros(len(colours), bool)
    for k in range(len(colours)):
        brighter = (lum > lum[k] / SHADE_FRACTION) & parent
        same_hue = np.abs(chroma - chroma[k]).max(axis=1) <= SHADE_HUE
        shade[k] = bool((brighter & same_hue).any())
    return colours[keep & ~shade]


def colour_deviation(rgb: np.ndarray, colours: np.ndarray | None = None, *,
                     polarity: str = "bright") -> np.ndarray:
    """Per pixel, the RGB distance to the nearest unstressed colour of the frame.

    A white-light polariscope shows stress as a change of colour away from the
    unstressed one (dark bands and the isochromatic colour sequence in bright field,
    light in dark field), whatever the hue: the distance turns that into a
    monochromatic dark-field fringe signal (unstressed disks and the background ~0,
    stressed regions bright) for :func:`photoelastic.contacts.find_contacts`.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1].
    colours : (K, 3) reference colours; default :func:`unstressed_colours` of ``rgb``.
    polarity : polariscope field, for :func:`unstressed_colours`.

    Returns
    -------
    (H, W) float32: Euclidean RGB distance / sqrt(3), in [0, 1] for inputs in [0, 1];
    NaN where a pixel is not finite.
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"colour_deviation needs an (H, W, 3) RGB image, got {rgb.shape}")
    ref = (unstressed_colours(rgb, polarity=polarity) if colours is None
           else np.asarray(colours, np.float64))
    if ref.ndim != 2 or ref.shape[1] != 3:
        raise ValueError(f"colours must be a (K, 3) array, got shape {ref.shape}")
    if len(ref) == 0:
        return np.full(rgb.shape[:2], np.nan, dtype=np.float32)
    out = np.full(rgb.shape[:2], np.inf, dtype=np.float32)
    for c in ref.astype(np.float32):
        d = rgb[:, :, :3] - c
        out = np.minimum(out, np.sqrt(np.einsum("ijk,ijk->ij", d, d)))
    out[~np.isfinite(rgb[:, :, :3]).all(axis=2)] = np.nan
    return out / np.float32(np.sqrt(3.0))


def backlight_distance(rgb: np.ndarray) -> np.ndarray:
    """Per pixel, the RGB distance to the back-light's colour (bright-field particle signal).

    In a bright-field polariscope the back-light seen between the disks is the frame's
    brightest unstressed colour; everything a disk does to the light (its dye, its rim,
    dark fringes, the isochromatic colours) moves a pixel away from it. The distance is
    therefore high over whole disks, plain or covered in fringes, and ~0 between them,
    where colour saturation (``chroma``) drops to the background's level on dark fringes.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1].

    Returns
    -------
    (H, W) float32 in [0, 1] (Euclidean distance / sqrt(3)); NaN where a pixel is not
    finite.
    """
    modes = unstressed_colours(rgb, polarity="bright")
    if len(modes) == 0:
        return np.full(np.shape(rgb)[:2], np.nan, dtype=np.float32)
    lamp = modes[[int(np.argmax(modes @ np.array(_LUMA)))]]
    return colour_deviation(rgb, lamp)


def _channel(img: np.ndarray, name: str, polarity: str = "dark") -> np.ndarray:
    """One named channel of a native (H, W, 3) RGB image as (H, W) float32."""
    if name == "grey":
        return _grey(img)
    if name == "colourdev":
        return colour_deviation(to_float(img[:, :, :3]), polarity=polarity)
    if name == "backlight":
        if polarity == "dark":
            log.warning("particle/fringe channel 'backlight' is for bright-field frames (the "
                        "back-light is the brightest unstressed colour); polarity is 'dark'")
        return backlight_distance(to_float(img[:, :, :3]))
    if name == "chroma":  # colour saturation: coloured disks on a neutral back-light
        f = to_float(img[:, :, :3])
        return (f.max(axis=2) - f.min(axis=2)).astype(np.float32)
    return to_float(img[:, :, CHANNELS.index(name) - 1])
