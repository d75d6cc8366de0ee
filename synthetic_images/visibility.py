"""What of each disk the frame shows: frame-border cuts, opaque occluders, visible area fractions.

The frame is the rectangle of its pixels' areas, ``-0.5 <= x <= W - 0.5``, ``-0.5 <= y <=
H - 0.5`` (pixel centres at integer coordinates). An occluder is an opaque convex polygon
(px) in front of the scene, drawn at its own grey level or colour. A disk's visible fraction
is the area of the disk inside the frame and outside every occluder, over pi r^2, computed
exactly (the circle-polygon intersection area in closed form, overlapping occluders by
inclusion-exclusion). A disk is ``border`` when it is cut by the frame border (part of it
lies outside the frame).

Counting rule of the benchmarks (:func:`findable`): a disk is findable when at least
``FINDABLE_MIN_VISIBLE`` (half) of it is visible; disks less visible than that, fully hidden
ones included, count neither way (a detection matched to one is neither a hit nor a false
positive, and missing it is not a miss).
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np

#: least visible fraction of a findable disk
FINDABLE_MIN_VISIBLE = 0.5


def _seg_circle(ax, ay, bx, by, r):
    """Signed area of the triangle (0, a, b) intersected with the disk |p| <= r."""
    dx, dy = bx - ax, by - ay
    qa = dx * dx + dy * dy
    ts = [0.0]
    if qa > 0:
        qb = 2 * (ax * dx + ay * dy)
        qc = ax * ax + ay * ay - r * r
        disc = qb * qb - 4 * qa * qc
        if disc > 0:
            sq = math.sqrt(disc)
            ts += sorted(t for t in ((-qb - sq) / (2 * qa), (-qb + sq) / (2 * qa)) if 0 < t < 1)
    ts.append(1.0)
    area = 0.0
    for t0, t1 in zip(ts[:-1], ts[1:]):
        px, py = ax + t0 * dx, ay + t0 * dy
        qx, qy = ax + t1 * dx, ay + t1 * dy
        mx, my = ax + 0.5 * (t0 + t1) * dx, ay + 0.5 * (t0 + t1) * dy
        cross = px * qy - py * qx
        if mx * mx + my * my <= r * r:
            area += 0.5 * cross
        else:
            area += 0.5 * r * r * math.atan2(cross, px * qx + py * qy)
    return area


def circle_polygon_area(cx: float, cy: float, r: float, polygon) -> float:
    """Exact area of a disk intersected with a simple polygon.

    Parameters
    ----------
    cx, cy, r : disk centre and radius, px.
    polygon : (M, 2) vertices (px), either orientation, M >= 3.

    Returns
    -------
    Area, px^2 (0 for an empty intersection).
    """
    v = np.asarray(polygon, float) - (cx, cy)
    if len(v) < 3:
        return 0.0
    s = 0.0
    for k in range(len(v)):
        a, b = v[k], v[(k + 1) % len(v)]
        s += _seg_circle(a[0], a[1], b[0], b[1], r)
    return abs(s)


def _clip(poly: np.ndarray, clipper: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: ``poly`` clipped to the convex polygon ``clipper`` (both (M, 2))."""
    def side(p, a, b):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
    ccw = _signed_area(clipper) > 0
    out = [tuple(p) for p in poly]
    for k in range(len(clipper)):
        a, b = clipper[k], clipper[(k + 1) % len(clipper)]
        src, out = out, []
        if not src:
            break
        for q in range(len(src)):
            p, nxt = src[q], src[(q + 1) % len(src)]
            sp, sn = side(p, a, b), side(nxt, a, b)
            if not ccw:
                sp, sn = -sp, -sn
            if sp >= 0:
                out.append(p)
            if (sp >= 0) != (sn >= 0):
                t = sp / (sp - sn)
                out.append((p[0] + t * (nxt[0] - p[0]), p[1] + t * (nxt[1] - p[1])))
    return np.array(out, float).reshape(-1, 2)


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def frame_polygon(shape: tuple[int, int]) -> np.ndarray:
    """(4, 2) corners of the frame's pixel area, counter-clockwise in (x, y)."""
    h, w = shape
    return np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])


def check_occluders(occluders) -> list[dict]:
    """Validated occluders: ``[{"polygon": (M, 2) array, "level": float or (3,)}]``.

    Raises ValueError for a polygon that is not convex with >= 3 vertices, or a level
    outside [0, 1].
    """
    out = []
    for k, occ in enumerate(occluders):
        if not isinstance(occ, dict) or "polygon" not in occ:
            raise ValueError(f"occluders[{k}]: a dict with 'polygon' (and 'level') is needed")
        poly = np.asarray(occ["polygon"], float)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise ValueError(f"occluders[{k}]: polygon must be (M >= 3, 2) vertices, px")
        e = np.roll(poly, -1, axis=0) - poly
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        if not ((cross >= 0).all() or (cross <= 0).all()) or abs(_signed_area(poly)) == 0:
            raise ValueError(f"occluders[{k}]: polygon is not convex")
        level = np.atleast_1d(np.asarray(occ.get("level", 0.08), float))
        if level.shape not in ((1,), (3,)) or (level < 0).any() or (level > 1).any():
            raise ValueError(f"occluders[{k}]: level must be one value or RGB in [0, 1]")
        out.append({"polygon": poly, "level": level})
    return out


def occluder_mask(shape: tuple[int, int], occluders) -> list[np.ndarray]:
    """Anti-aliased (H, W) float32 coverage of each occluder (1 inside, 0 outside)."""
    shift = 4
    masks = []
    for occ in check_occluders(occluders):
        m = np.zeros(shape, np.uint8)
        pts = np.rint(occ["polygon"] * (1 << shift)).astype(np.int32)
        cv2.fillPoly(m, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
        masks.append(m.astype(np.float32) / np.float32(255.0))
    return masks


def visibility(x, y, r, shape: tuple[int, int], occluders=()) -> tuple[np.ndarray, np.ndarray]:
    """Border flags and visible area fractions of disks in a frame.

    Parameters
    ----------
    x, y, r : (N,) disk centres and radii, px.
    shape : (H, W) frame, px.
    occluders : see :func:`check_occluders`.

    Returns
    -------
    border : (N,) bool, the disk is cut by the frame border.
    visible : (N,) float64 in [0, 1], visible area / (pi r^2) (inside the frame, outside
        every occluder).
    """
    x, y, r = (np.asarray(v, float) for v in (x, y, r))
    h, w = shape
    border = (x - r < -0.5) | (x + r > w - 0.5) | (y - r < -0.5) | (y + r > h - 0.5)
    frame = frame_polygon(shape)
    occ = [_clip(o["polygon"], frame) for o in check_occluders(occluders)]
    occ = [o for o in occ if len(o) >= 3]
    # inclusion-exclusion over the occluders (each clipped to the frame): intersections of
    # convex polygons are convex
    terms = []
    for k in range(1, len(occ) + 1):
        for combo in itertools.combinations(range(len(occ)), k):
            p = occ[combo[0]]
            for q in combo[1:]:
                p = _clip(p, occ[q]) if len(p) >= 3 else p
            if len(p) >= 3:
                terms.append(((-1) ** (k + 1), p))
    visible = np.ones(len(x))
    for n in range(len(x)):
        if not border[n] and not terms:
            continue
        full = math.pi * r[n] * r[n]
        area = full if not border[n] else circle_polygon_area(x[n], y[n], r[n], frame)
        for sign, p in terms:
            lo, hi = p.min(axis=0), p.max(axis=0)
            if (x[n] + r[n] < lo[0] or x[n] - r[n] > hi[0] or y[n] + r[n] < lo[1]
                    or y[n] - r[n] > hi[1]):
                continue
            area -= sign * circle_polygon_area(x[n], y[n], r[n], p)
        visible[n] = min(max(area / full, 0.0), 1.0)
    return border, visible


def findable(visible, *, min_visible: float = FINDABLE_MIN_VISIBLE) -> np.ndarray:
    """(N,) bool: disks a detector is expected to find (visible fraction >= ``min_visible``,
    less 1e-9 for the round-off of the area: a disk centred on the border is findable)."""
    return np.asarray(visible, float) >= min_visible - 1e-9
