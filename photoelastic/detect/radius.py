"""Estimate the disk radius range of a frame, for a first run on a new rig.

The detector needs a radius range (``detect.radius_min/max``). :func:`estimate_radius_range`
finds it by running :func:`photoelastic.detect.disks` over a ladder of overlapping octave
bands (each band twice its lower bound, lower bounds a factor sqrt(2) apart) and keeping
the band whose disks cover the most of the image, weighted by their edge quality:

    score(band) = sum over disks with a radius inside the band of quality x pi r^2 / area

At the wrong scale the detector still returns circles (fringes, texture and gaps at
small bands; clusters of disks at large ones), but their edges fit poorly or they cover
little: the true band wins. Disks whose radius sits at a band's edge (within 5 %) are
left out of its score, since the true radius is then outside the band. The range returned
spans the 2nd-98th percentile radii found in the winning band and in an adjacent band that
scores at least ``NEIGHBOUR_SHARE`` of it or towards which ``EDGE_SHARE`` of the winner's
disks (by quality x area) sit at its edge (a bidisperse or polydisperse packing may
straddle two bands), widened by ``MARGIN``. Below ``MIN_SCORE`` there is no range. A
mixture whose radii differ by more than ~2x gets the range of the disks that cover most of
the image (docs/detection.md).

Cost: each band is detected on the frame shrunk so that its lower bound is ``SHRUNK_RMIN``
px (never enlarged), and on at most ``PIXEL_BUDGET`` shrunk pixels (beyond that, the
crop of that size where the image varies most: the packing, not an empty margin): a frame
of any size takes a few seconds. A packing that covers a small part of a large frame
dilutes the large bands' scores, not the small ones' (which see the crop): check the band
table (``photoelastic radius``) on such frames.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import cv2
import numpy as np

from photoelastic import schema
from photoelastic.detect import detector

log = logging.getLogger(__name__)

#: smallest radius (px) the ladder starts from
R_FLOOR = 4.0
#: radius (px) each band's lower bound is shrunk to
SHRUNK_RMIN = 8.0
#: most pixels (after shrinking) a band is detected on; a textured crop beyond that
PIXEL_BUDGET = 500_000
#: an adjacent band whose score is at least this share of the best joins the range
NEIGHBOUR_SHARE = 0.6
#: an adjacent band also joins when this share of the best band's disks sit at its edge on
#: that side (the radii go on beyond the best band: bidisperse mixtures straddling it)
EDGE_SHARE = 0.2
#: least score of a frame with disks (pure noise scores < 0.001, the real frames in
#: ../shared 0.16-0.51)
MIN_SCORE = 0.01
#: fractional widening of the range found
MARGIN = 0.1
#: disks with a radius within this fraction of a band's bounds do not count for it
EDGE = 0.05


def _bands(r_floor: float, r_ceiling: float) -> list[tuple[float, float]]:
    """Octave bands from r_floor, each sqrt(2) above the last, the last ending at
    r_ceiling (radii between the last full octave and the ceiling were never scanned, and
    10 sqrt(2)^2 = 20.000000000000004 dropped an exact last band)."""
    out, lo = [], r_floor
    while 2.0 * lo <= r_ceiling * (1.0 + 1e-9):
        out.append((lo, 2.0 * lo))
        lo *= np.sqrt(2.0)
    if r_ceiling >= 2.0 * r_floor and (not out or out[-1][1] < r_ceiling * (1.0 - 1e-9)):
        out.append((0.5 * r_ceiling, r_ceiling))
    return out


def _textured_crop(img: np.ndarray, scale: float) -> np.ndarray:
    """The part of ``img`` holding at most PIXEL_BUDGET pixels once shrunk, placed where
    the image varies most (the packing, not an empty margin or a black background)."""
    h, w = img.shape
    budget = PIXEL_BUDGET / (scale * scale)  # in pixels of img
    if h * w <= budget:
        return img
    side = int(np.sqrt(budget))
    ch = min(h, max(side, int(budget // w)))
    cw = min(w, int(budget // ch))
    # local variance over crop-sized windows, on a ~256 px thumbnail
    f = min(1.0, 256.0 / max(h, w))
    # non-finite pixels would spread through the resize and blurs, and argmax picks NaN
    finite = np.isfinite(img)
    src = img if finite.all() else np.where(finite, img, np.median(img[finite]) if finite.any()
                                            else 0.0)
    small = cv2.resize(np.asarray(src, np.float32), (max(int(w * f), 1), max(int(h * f), 1)),
                       interpolation=cv2.INTER_AREA)
    kh, kw = max(int(ch * f), 1), max(int(cw * f), 1)
    m = cv2.blur(small, (kw, kh), borderType=cv2.BORDER_REPLICATE)
    m2 = cv2.blur(small * small, (kw, kh), borderType=cv2.BORDER_REPLICATE)
    var = m2 - m * m
    # window centres that keep the crop inside the image
    sh, sw = var.shape
    y_lo, y_hi = kh // 2, max(sh - (kh - kh // 2), kh // 2 + 1)
    x_lo, x_hi = kw // 2, max(sw - (kw - kw // 2), kw // 2 + 1)
    sub = var[y_lo:y_hi, x_lo:x_hi]
    iy, ix = np.unravel_index(int(np.argmax(sub)), sub.shape)
    cy, cx = (iy + y_lo + 0.5) / f, (ix + x_lo + 0.5) / f
    y0 = int(np.clip(round(cy - ch / 2), 0, h - ch))
    x0 = int(np.clip(round(cx - cw / 2), 0, w - cw))
    return img[y0:y0 + ch, x0:x0 + cw]


def estimate_radius_range(image, *, polarity: str = "auto",
                          bounds: tuple[float, float] | None = None) -> dict:
    """The radius range of the disks in ``image`` (px), for :func:`detect.disks`.

    Parameters
    ----------
    image : (H, W) array
        The detection image (particle signal, or the fringe image when that is all
        there is), any dtype or range; (H, W, C) is averaged over C.
    polarity : {"auto", "bright", "dark"}
        As for :func:`photoelastic.detect.disks`.
    bounds : (float, float) or None
        Smallest and largest radius (px) to consider; default 4 px to a sixth of the
        smaller image side.

    Returns
    -------
    dict with ``radius_min``, ``radius_max`` (px, None when no band found disks),
    ``median`` (px, of the disks found in the winning band), ``n`` (their count),
    ``band`` (the winning band's (lo, hi) px) and ``bands``: one dict per band tried
    (lo, hi, found, counted, score, seconds).
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 3:
        img = img.mean(axis=2)
    if img.ndim != 2:
        raise ValueError(f"image: expected a (H, W) array, got shape {np.shape(image)}")
    h, w = img.shape
    out: dict[str, Any] = {"radius_min": None, "radius_max": None, "median": None, "n": 0,
                           "band": None, "bands": []}
    if bounds is None:
        lo_b, hi_b = R_FLOOR, min(h, w) / 6.0
        if hi_b < 2.0 * lo_b:
            return out  # too small a frame for any band
    else:
        lo_b, hi_b = bounds
        if not (np.isfinite(lo_b) and np.isfinite(hi_b) and 1.0 <= lo_b and 2 * lo_b <= hi_b):
            raise ValueError(f"bounds: expected 1 <= smallest <= largest / 2 radius px, got "
                             f"{bounds!r}")
    rows, radii, edges = [], [], []
    for lo, hi in _bands(float(lo_b), float(hi_b)):
        scale = min(1.0, SHRUNK_RMIN / lo)
        part = _textured_crop(img, scale)
        t0 = time.perf_counter()
        d = detector.disks(part, radius_range=(lo, hi), polarity=polarity, downscale=scale)
        r = d[schema.R].to_numpy()
        q = d[schema.QUALITY].to_numpy()
        whole = ~d[schema.BORDER].to_numpy(bool)
        inner = (r > lo * (1 + EDGE)) & (r < hi * (1 - EDGE)) & whole
        score = float(np.sum(q[inner] * np.pi * r[inner] ** 2) / part.size)
        rows.append({"lo": float(lo), "hi": float(hi), "found": int(len(d)),
                     "counted": int(inner.sum()), "score": score,
                     "seconds": time.perf_counter() - t0})
        radii.append(r[inner])
        # quality x area shares, like the score: faint junk circles at an edge weigh little
        wq = np.where(whole, q * r * r, 0.0)
        tot = max(float(wq.sum()), 1e-12)
        edges.append((float(wq[r <= lo * (1 + EDGE)].sum() / tot),
                      float(wq[r >= hi * (1 - EDGE)].sum() / tot)))
        log.debug("radius band %.1f-%.1f px: %d disks, %d counted, score %.3f, edge shares "
                  "%.2f / %.2f", lo, hi, len(d), inner.sum(), score, *edges[-1])
    out["bands"] = rows
    if not rows or max(b["score"] for b in rows) < MIN_SCORE:
        return out
    best = int(np.argmax([b["score"] for b in rows]))
    use = [best]
    for k, side in ((best - 1, 0), (best + 1, 1)):
        if 0 <= k < len(rows) and (rows[k]["score"] >= NEIGHBOUR_SHARE * rows[best]["score"]
                                   or edges[best][side] >= EDGE_SHARE):
            use.append(k)
    r_all = np.concatenate([radii[k] for k in use])
    q_lo, q_hi = np.quantile(r_all, [0.02, 0.98])
    out.update(radius_min=float(max(q_lo * (1 - MARGIN), 1.0)),
               radius_max=float(q_hi * (1 + MARGIN)), median=float(np.median(radii[best])),
               n=int(len(radii[best])), band=(rows[best]["lo"], rows[best]["hi"]))
    return out
