"""The camera side of a render: illumination field, the PSF (uniform or varying defocus), JPEG.

Coordinates as everywhere: pixels, x = column, y = row, origin at the centre of the top-left
pixel. ``rho`` below is the distance from the frame centre ((W - 1) / 2, (H - 1) / 2) over
the distance of a corner pixel's centre, so rho = 1 at the corners.
"""

from __future__ import annotations

import cv2
import numpy as np

#: blur levels the varying defocus interpolates between (linearly in rho^2)
DEFOCUS_LEVELS = 5


def rho2(shape: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 squared distance from the frame centre, 1 at the corner pixels."""
    h, w = shape
    cy, cx = (h - 1) / 2.0, (w - 1) / 2.0
    yy = ((np.arange(h, dtype=np.float32) - np.float32(cy)) ** 2)[:, None]
    xx = ((np.arange(w, dtype=np.float32) - np.float32(cx)) ** 2)[None, :]
    return (yy + xx) / np.float32(max(cx * cx + cy * cy, 1e-12))


def illumination(shape: tuple[int, int], *, gradient: float = 0.0, angle_deg: float = 0.0,
                 vignette: float = 0.0) -> np.ndarray:
    """Relative illumination of the frame: a linear gradient times a radial vignette.

    Parameters
    ----------
    shape : (H, W) px.
    gradient : total relative change of the light across the frame along the direction
        ``angle_deg`` (0 = along +x, 90 = along +y, down): ``1 + gradient (u - 0.5)`` with u
        the position along that direction, 0 at one extreme pixel and 1 at the other.
    vignette : relative loss at the corners, ``1 - vignette rho^2`` (0.3: the corners get 70 %).

    Returns
    -------
    (H, W) float32 (or (1, W) when only an x gradient is asked for, as the renderer has
    always used it).
    """
    h, w = shape
    a = np.deg2rad(angle_deg)
    if not vignette and angle_deg == 0.0:
        ill = 1.0 + gradient * (np.arange(w, dtype=np.float32) / max(w - 1, 1) - 0.5)
        return ill[None, :].astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    proj = np.cos(a) * xx + np.sin(a) * yy
    lo, hi = float(proj.min()), float(proj.max())
    u = (proj - lo) / max(hi - lo, 1e-12)
    out = (1.0 + gradient * (u - 0.5)) * (1.0 - vignette * rho2(shape))
    return out.astype(np.float32)


def gaussian(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of std ``sigma`` px (reflecting border); ``img`` itself when sigma <= 0."""
    if sigma <= 0:
        return img
    return cv2.GaussianBlur(img, (0, 0), sigmaX=float(sigma), sigmaY=float(sigma),
                            borderType=cv2.BORDER_REFLECT)


def defocus_blur(img: np.ndarray, sigma: float, defocus: float, *,
                 levels: int = DEFOCUS_LEVELS, r2: np.ndarray | None = None) -> np.ndarray:
    """A PSF whose std grows toward the corners: ``sigma + defocus rho^2`` px.

    The image is blurred at ``levels`` stds evenly spaced from ``sigma`` to ``sigma +
    defocus`` and each pixel interpolates linearly between the two levels around its own
    std (field curvature of a lens focused on the frame centre).

    Parameters
    ----------
    img : (H, W) float32.
    sigma : std at the centre, px.
    defocus : extra std at the corners, px (0: a uniform blur of ``sigma``).
    levels : blur levels (>= 2).
    r2 : optional precomputed :func:`rho2` of the shape.

    Returns
    -------
    (H, W) float32.
    """
    if defocus <= 0:
        return gaussian(img, sigma)
    t = (rho2(img.shape[:2]) if r2 is None else r2) * np.float32(levels - 1)
    k = np.minimum(t.astype(np.int64), levels - 2)
    frac = t - k
    out = np.zeros_like(img, dtype=np.float32)
    prev = None
    for lev in range(levels):
        cur = gaussian(img, sigma + defocus * lev / (levels - 1)).astype(np.float32, copy=False)
        if lev < levels - 1:
            m = k == lev
            out[m] += cur[m] * (1 - frac[m])
        if prev is not None:
            m = k == lev - 1
            out[m] += cur[m] * frac[m]
        prev = cur
    return out


def jpeg_roundtrip(img: np.ndarray, quality: int) -> tuple[np.ndarray, bytes]:
    """Encode an 8-bit image as JPEG (OpenCV/libjpeg, 4:2:0 chroma for colour) and decode it.

    Parameters
    ----------
    img : (H, W) or (H, W, 3) RGB uint8.
    quality : 1..100.

    Returns
    -------
    decoded : the decoded pixels (same shape, uint8): what a reader of the file gets.
    data : the JPEG file's bytes.
    """
    if img.dtype != np.uint8:
        raise ValueError(f"JPEG needs 8-bit images, got {img.dtype}")
    src = np.ascontiguousarray(img[..., ::-1]) if img.ndim == 3 else img
    ok, buf = cv2.imencode(".jpg", src, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise OSError("cv2 could not encode the JPEG")
    data = buf.tobytes()
    flag = cv2.IMREAD_COLOR if img.ndim == 3 else cv2.IMREAD_GRAYSCALE
    dec = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if dec is None:
        raise OSError("cv2 could not decode the JPEG it encoded")
    if img.ndim == 3:
        dec = np.ascontiguousarray(dec[..., ::-1])
    return dec, data
