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


#: the colour histogram of :func:`unstressed_colours` is built on every ``s``-th row, ``s``
#: the least step leaving at most this many pixels (frames up to 1 MP use every pixel;
#: whole rows: a strided copy of every 3rd pixel of a 4K frame took 12 ms, of rows 0.1 ms).
#: A 3 % mode of a 4K frame still holds >= 27,000 sampled pixels: its mean colour moved
#: by <= 1.3e-4 (1/30 of an 8-bit level) on the frames of docs/speed.md
HIST_PIXELS = 1_000_000


def _row_step(h: int, w: int) -> int:
    """The least row step leaving at most :data:`HIST_PIXELS` pixels of an h x w frame (one
    row when a row holds more)."""
    s = max(1, -(-(h * w) // HIST_PIXELS))
    while s < h and -(-h // s) * w > HIST_PIXELS:
        s += 1
    return max(1, min(s, h))


def _levels(dt: np.dtype) -> np.ndarray:
    """The 256 float32 intensities of uint8 samples, as :func:`to_float` gives them."""
    return np.arange(256, dtype=np.float32) / np.float32(_scale(dt))


def _sample(img: np.ndarray, bins: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The sampled pixels of a native or float (H, W, >= 3) image: per channel, (N,) float32
    intensities in [0, 1] nominally (non-finite pixels left out), and their (N,) bins."""
    s = _row_step(*img.shape[:2])
    sub = np.ascontiguousarray(img[::s, :, :3])
    if img.dtype == np.uint8 and bins <= 256:
        # the bin of every 8-bit level with to_float's own float32 arithmetic: the bins of
        # the float path, exactly, without a float copy of the frame
        lev = _levels(img.dtype)
        lut = np.clip((lev * np.float32(bins)).astype(np.int64), 0, bins - 1).astype(np.uint8)
        planes = cv2.split(sub.reshape(-1, 1, 3))
        px = [cv2.LUT(p, lev).ravel() for p in planes]
        q = [cv2.LUT(p, lut).ravel().astype(np.int32) for p in planes]
    else:
        f = to_float(sub).reshape(-1, 3)
        f = f[np.isfinite(f).all(axis=1)]
        px = [f[:, c] for c in range(3)]
        q = [np.clip((c * bins).astype(np.int64), 0, bins - 1) for c in px]
    return px, (q[0] * bins + q[1]) * bins + q[2]


def unstressed_colours(rgb: np.ndarray, *, polarity: str = "bright", bins: int = COLOUR_BINS,
                       min_share: float = COLOUR_MIN_SHARE) -> np.ndarray:
    """The dominant colours of a frame: the modes of its colour histogram.

    Unstressed material (unloaded disks, the back-light, a painted-out region) shows one
    colour each, up to noise and texture, so each makes a sharp mode of the RGB
    histogram; stressed regions spread over the isochromatic colour sequence and make
    none. A mode is a local maximum of the histogram (``bins`` per axis, smoothed by a
    1-bin Gaussian) within the 5-bin cube around it, and that cube must hold at least
    ``min_share`` of the finite pixels; the mode's colour is the mean of those pixels.
    Frames over :data:`HIST_PIXELS` pixels are sampled (every few rows) for this.

    Dark fringes gather near black whatever their hue, so they can make a mode too: in
    bright field unstressed material transmits, and a mode darker (luma) than
    ``DARK_MODE_FRACTION`` of the brightest mode is extinction (a dark fringe, an opaque
    object), not an unstressed colour; in dark field the unstressed colour is the
    extinction itself, the darkest mode.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1]; non-finite pixels are
        left out. A uint8 image is read as :func:`to_float` reads it (the same colours).
    polarity : "bright" or "dark" polariscope field (see above).
    bins : histogram bins per axis over [0, 1].
    min_share : least fraction of the pixels in a mode's 5-bin cube.

    Returns
    -------
    (K, 3) float64 array of colours, the most populous first; K >= 1 (the whole frame's
    median colour when no mode qualifies, or an empty (0, 3) array without finite pixels).
    """
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8:
        rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"unstressed_colours needs an (H, W, 3) RGB image, got {rgb.shape}")
    if polarity not in POLARITIES:
        raise ValueError(f"polarity: {polarity!r} is not one of {', '.join(POLARITIES)}")
    px, flat = _sample(rgb, bins)
    if len(flat) == 0:
        return np.zeros((0, 3))
    hist = np.bincount(flat, minlength=bins ** 3).reshape(bins, bins, bins).astype(np.float64)
    keep = _modes(hist, min_share)
    modes = []
    if len(keep):
        # a mode's mean from per-bin sums: one pass over the pixels whatever the modes
        sums = np.stack([np.bincount(flat, weights=c, minlength=bins ** 3) for c in px],
                        axis=-1).reshape(bins, bins, bins, 3)
    for b in keep:
        cube = tuple(slice(max(0, int(v) - 2), int(v) + 3) for v in b)
        modes.append(sums[cube].reshape(-1, 3).sum(axis=0) / hist[cube].sum())
    if not modes:
        return np.median(np.stack(px, axis=1), axis=0).astype(np.float64)[None, :]
    return _materials(np.array(modes), polarity)


def _modes(hist: np.ndarray, min_share: float) -> np.ndarray:
    """(M, 3) bins of the histogram's modes holding ``min_share`` of its pixels, the most
    populous first (see :func:`unstressed_colours`)."""
    smooth = ndi.gaussian_filter(hist, 1.0, mode="constant")
    # a 5-bin cube: modes closer than ~2 bins (0.06 of the range) are one colour
    peaks = np.argwhere((smooth == ndi.maximum_filter(smooth, size=5, mode="constant"))
                        & (smooth > 0))
    mass = ndi.uniform_filter(hist, size=5, mode="constant") * 125.0
    share = mass[tuple(peaks.T)] / hist.sum()
    keep = peaks[share >= min_share]
    return keep[np.argsort(-mass[tuple(keep.T)], kind="stable")]


def _materials(colours: np.ndarray, polarity: str) -> np.ndarray:
    """The modes (K, 3), most populous first, that are unstressed materials (see
    :func:`unstressed_colours`): dark-field extinction, or the bright-field modes that are
    neither dark nor a darker shade of a disk's hue."""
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
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1]; a uint8 image is read as
        :func:`to_float` reads it (the same result, without a float copy).
    colours : (K, 3) reference colours; default :func:`unstressed_colours` of ``rgb``.
    polarity : polariscope field, for :func:`unstressed_colours`.

    Returns
    -------
    (H, W) float32: Euclidean RGB distance / sqrt(3), in [0, 1] for inputs in [0, 1];
    NaN where a pixel is not finite.
    """
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8:
        rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] < 3:
        raise ValueError(f"colour_deviation needs an (H, W, 3) RGB image, got {rgb.shape}")
    ref = (unstressed_colours(rgb, polarity=polarity) if colours is None
           else np.asarray(colours, np.float64))
    if ref.ndim != 2 or ref.shape[1] != 3:
        raise ValueError(f"colours must be a (K, 3) array, got shape {ref.shape}")
    if len(ref) == 0:
        return np.full(rgb.shape[:2], np.nan, dtype=np.float32)
    return _nearest(rgb, ref.astype(np.float32))


#: colour_deviation works through the frame in blocks of rows of about this many pixels, so
#: its per-colour planes stay in the processor's cache (a 4K frame: 2.7x faster than whole
#: planes, docs/speed.md)
BLOCK_PIXELS = 1 << 17


def _nearest(rgb: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(H, W) float32: the least RGB distance to the rows of ``ref`` (float32), / sqrt(3).

    The float32 arithmetic of ``sqrt(sum((rgb - c) ** 2)) / sqrt(3)`` channel by channel, a
    block of rows at a time into reused buffers (an 8-bit image through per-level tables:
    (v - c) ** 2 of its 256 levels), instead of (H, W, 3) temporaries per colour; NaN where
    a pixel is not finite."""
    h, w = rgb.shape[:2]
    out = np.empty((h, w), np.float32)
    rows = max(1, BLOCK_PIXELS // max(w, 1))
    acc = np.empty((rows, w), np.float32)
    term = np.empty((rows, w), np.float32)
    native = rgb.dtype == np.uint8
    if native:
        lev = _levels(rgb.dtype)
        luts = [[np.square(lev - c[ch]) for ch in range(3)] for c in ref]
    root3 = np.float32(np.sqrt(3.0))
    for y0 in range(0, h, rows):
        blk = rgb[y0:y0 + rows]
        n = len(blk)
        o, a, t = out[y0:y0 + n], acc[:n], term[:n]
        planes = cv2.split(np.ascontiguousarray(blk[:, :, :3])) if native else None
        for k, c in enumerate(ref):
            dst = o if k == 0 else a
            for ch in range(3):
                part = dst if ch == 0 else t
                if planes is not None:
                    cv2.LUT(planes[ch], luts[k][ch], dst=part)
                else:
                    np.subtract(blk[:, :, ch], c[ch], out=part)
                    np.multiply(part, part, out=part)
                if ch:
                    np.add(dst, t, out=dst)
            if k:
                np.minimum(o, a, out=o)
        np.sqrt(o, out=o)
        o /= root3
    if not native and not np.isfinite(out).all():
        out[~np.isfinite(rgb[:, :, :3]).all(axis=2)] = np.nan
    return out


def backlight_distance(rgb: np.ndarray, *, modes: np.ndarray | None = None) -> np.ndarray:
    """Per pixel, the RGB distance to the back-light's colour (bright-field particle signal).

    In a bright-field polariscope the back-light seen between the disks is the frame's
    brightest unstressed colour; everything a disk does to the light (its dye, its rim,
    dark fringes, the isochromatic colours) moves a pixel away from it. The distance is
    therefore high over whole disks, plain or covered in fringes, and ~0 between them,
    where colour saturation (``chroma``) drops to the background's level on dark fringes.

    Parameters
    ----------
    rgb : (H, W, 3) float RGB, intensities nominally in [0, 1] (or uint8, as in
        :func:`colour_deviation`).
    modes : (K, 3) bright-field :func:`unstressed_colours` of ``rgb`` when already known.

    Returns
    -------
    (H, W) float32 in [0, 1] (Euclidean distance / sqrt(3)); NaN where a pixel is not
    finite.
    """
    if modes is None:
        modes = unstressed_colours(rgb, polarity="bright")
    if len(modes) == 0:
        return np.full(np.shape(rgb)[:2], np.nan, dtype=np.float32)
    lamp = modes[[int(np.argmax(modes @ np.array(_LUMA)))]]
    return colour_deviation(rgb, lamp)


def _colour_input(img: np.ndarray) -> np.ndarray:
    """The first three channels of a native colour image as the colour signals read them:
    uint8 as it is (read through per-level tables), other types through :func:`to_float`."""
    rgb = img[:, :, :3]
    return rgb if rgb.dtype == np.uint8 else to_float(rgb)


def _channels(img: np.ndarray, names: tuple[str, ...],
              polarity: str = "dark") -> list[np.ndarray]:
    """Named channels of a native (H, W, 3) RGB image as (H, W) float32 arrays; the
    unstressed colours that "colourdev" and "backlight" read are found once."""
    cache: dict[str, np.ndarray] = {}

    def modes(pol: str) -> np.ndarray:
        if pol not in cache:
            cache[pol] = unstressed_colours(_colour_input(img), polarity=pol)
        return cache[pol]

    out = []
    for name in names:
        if name == "colourdev":
            out.append(colour_deviation(_colour_input(img), modes(polarity)))
        elif name == "backlight":
            if polarity == "dark":
                log.warning("particle/fringe channel 'backlight' is for bright-field frames "
                            "(the back-light is the brightest unstressed colour); polarity is "
                            "'dark'")
            out.append(backlight_distance(_colour_input(img), modes=modes("bright")))
        else:
            out.append(_channel(img, name, polarity))
    return out


def _channel(img: np.ndarray, name: str, polarity: str = "dark") -> np.ndarray:
    """One named channel of a native (H, W, 3) RGB image as (H, W) float32."""
    if name == "grey":
        return _grey(img)
    if name in ("colourdev", "backlight"):
        return _channels(img, (name,), polarity)[0]
    if name == "chroma":  # colour saturation: coloured disks on a neutral back-light
        if img.dtype == np.uint8:
            # max and min of the 8-bit levels, then their float32 levels' difference: the
            # float path's values, without reducing over a (H, W, 3) float axis (0.9 s on 4K)
            r, g, b = cv2.split(np.ascontiguousarray(img[:, :, :3]))
            lev = _levels(img.dtype)
            hi = cv2.LUT(cv2.max(cv2.max(r, g), b), lev)
            return np.subtract(hi, cv2.LUT(cv2.min(cv2.min(r, g), b), lev), out=hi)
        f = to_float(img[:, :, :3])
        hi = np.maximum(np.maximum(f[:, :, 0], f[:, :, 1]), f[:, :, 2])
        lo = np.minimum(np.minimum(f[:, :, 0], f[:, :, 1]), f[:, :, 2])
        return np.subtract(hi, lo, out=hi).astype(np.float32, copy=False)
    k = CHANNELS.index(name) - 1
    if img.dtype == np.uint8:
        return cv2.LUT(np.ascontiguousarray(img[:, :, k]), _levels(img.dtype))
    return to_float(img[:, :, k])
