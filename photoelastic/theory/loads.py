"""Load points: resolved to the grain they press on and the packing's inward normal there."""

from __future__ import annotations

import logging
import math

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import schema as S
from photoelastic.theory.eigenform import INWARD_X, INWARD_Y
from photoelastic.theory.network import infer_walls

log = logging.getLogger(__name__)


ALONG = ("vector", "inward")
SOURCE = S.SOURCE


def inward_normal(x: float, y: float, disks: pd.DataFrame, *, walls=None,
                  reach: float = 3.0) -> np.ndarray:
    """Inward unit normal of the packing at a boundary point (px).

    The inward normal of a wall within one mean diameter of the point, if any (the
    nearest); otherwise the direction from the point to the centroid of the grain
    centres within ``reach`` mean diameters (to the packing centroid if none).
    """
    xy = disks[[S.X, S.Y]].to_numpy(float)
    d = 2.0 * float(disks[S.R].mean())
    p = np.array([x, y], float)
    best = None
    for w in walls or []:
        dist = abs(float(w.distance(x, y)))
        if dist <= d and (best is None or dist < best[0]):
            best = (dist, np.array([w.nx, w.ny]))
    if best is not None:
        return best[1]
    near = np.hypot(*(xy - p).T) <= reach * d
    c = xy[near].mean(axis=0) if near.any() else xy.mean(axis=0)
    v = c - p
    n = np.hypot(*v)
    if not n > 0:
        raise ValueError(f"cannot tell the inward direction at ({x}, {y}): it is the centroid")
    return v / n


def _inward_or_none(x, y, disks, walls):
    """:func:`inward_normal`, or None where it is undefined (the point is the centroid)."""
    try:
        return inward_normal(x, y, disks, walls=walls)
    except ValueError:
        return None


def _containing(tree: cKDTree, r: np.ndarray, p: np.ndarray) -> tuple[int, float]:
    """Row of the grain containing p (-1 if none) and p's distance to the nearest surface."""
    k = min(6, len(r))
    dist, idx = tree.query(p, k=k)
    dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
    gap = dist - r[idx]
    inside = np.flatnonzero(gap <= 0)
    g = int(idx[inside[0]]) if len(inside) else -1
    return g, float(gap.min())


SEGMENT_KEYS = ("x0", "y0", "x1", "y1")
SPLITS = ("photo", "equal")


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (N,) of points p (N, 2) to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    q = a[None, :] + t[:, None] * ab[None, :]
    return np.hypot(*(p - q).T)


def pressed_disks(segment, disks: pd.DataFrame, *, reach: float | None = None) -> np.ndarray:
    """Rows of the disks a straight edge (a bar, an intruder's face) presses.

    Parameters
    ----------
    segment : (x0, y0, x1, y1), px: the pressing edge.
    disks : DataFrame with x, y, r (px).
    reach : largest gap (px) between a disk's circle and the edge for the disk to count as
        pressed; default max(2 px, 0.1 x the median radius): an edge drawn by eye is
        ~1-2 px off, and detected radii carry the frame's rim offset.

    Returns
    -------
    (K,) int rows of ``disks`` whose circle comes within ``reach`` of the segment (the
    edge's ends included), ordered along the segment.
    """
    a = np.asarray(segment[:2], float)
    b = np.asarray(segment[2:], float)
    if not np.hypot(*(b - a)) > 0:
        raise ValueError(f"segment {tuple(segment)}: its ends coincide")
    xy = disks[[S.X, S.Y]].to_numpy(float)
    r = disks[S.R].to_numpy(float)
    if len(r) == 0:
        return np.zeros(0, np.int64)
    if reach is None:
        reach = max(2.0, 0.1 * float(np.median(r)))
    dist = _segment_distance(xy, a, b)
    rows = np.flatnonzero(dist - r <= reach)
    t = (xy[rows] - a) @ (b - a)
    return rows[np.argsort(t, kind="stable")]


def _split_weights(disks: pd.DataFrame, rows: np.ndarray, split: str) -> tuple[np.ndarray, str]:
    """Fractions of a segment's total force per pressed disk, and the rule used."""
    n = len(rows)
    if split == "photo" and n:
        if S.FORCE in disks.columns:
            w = disks[S.FORCE].to_numpy(float)[rows]
        elif S.G2 in disks.columns:
            # a disk's G^2 grows as (F / r)^2 for the same material: r sqrt(G^2) ~ F
            w = disks[S.R].to_numpy(float)[rows] * np.sqrt(
                np.maximum(disks[S.G2].to_numpy(float)[rows], 0.0))
        else:
            w = None
        if w is not None and np.isfinite(w).all() and (w >= 0).all() and w.sum() > 0:
            return w / w.sum(), "photo"
        if w is not None:
            log.warning("segment load: the pressed disks' photoelastic signal is missing or "
                        "zero, the total split equally")
    return np.full(n, 1.0 / max(n, 1)), "equal"


def _segment_rows(k: int, cfg: dict, disks: pd.DataFrame, ids: np.ndarray) -> list[dict]:
    """Rows of the loads table for config load ``k``, a pressing segment."""
    try:
        seg = tuple(float(cfg[c]) for c in SEGMENT_KEYS)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"load {k}: a segment needs numeric x0, y0, x1, y1 (px), "
                         f"got {cfg!r}") from None
    if not np.isfinite(seg).all():
        raise ValueError(f"load {k}: x0, y0, x1, y1 must be finite (px), got {seg}")
    split = cfg.get("split") or "photo"
    if split not in SPLITS:
        raise ValueError(f"load {k}: split must be one of {SPLITS}, got {split!r}")
    rows = pressed_disks(seg, disks)
    if not len(rows):
        log.warning("load %d: the segment (%.1f, %.1f)-(%.1f, %.1f) presses no detected disk: "
                    "dropped", k, *seg)
        return []
    a, b = np.array(seg[:2]), np.array(seg[2:])
    u = (b - a) / np.hypot(*(b - a))
    normal = np.array([-u[1], u[0]])
    xy_all = disks[[S.X, S.Y]].to_numpy(float)[rows]
    side = (xy_all - a) @ normal
    # disks facing the edge along its length say which side it presses; a disk beside an
    # end touches the bar's side face or corner, not the pressing edge
    t = (xy_all - a) @ u / np.hypot(*(b - a))
    facing = (t > 0.0) & (t < 1.0)
    fx, fy = cfg.get("fx"), cfg.get("fy")
    along = cfg.get("along")
    if along not in (None, "vector", "inward"):
        raise ValueError(f"load {k}: along must be one of {ALONG} or None, got {along!r}")
    v = None
    if fx is not None or fy is not None:
        if along == "inward":
            raise ValueError(f"load {k}: along = 'inward' excludes fx/fy")
        v = np.array([float(fx or 0.0), float(fy or 0.0)])
        if not (np.isfinite(v).all() and np.hypot(*v) > 0):
            raise ValueError(f"load {k}: force (fx, fy) = {tuple(v)} is not a direction")
    if (side[facing] > 0).any() and (side[facing] < 0).any():
        raise ValueError(f"load {k}: the segment has pressed disks on both sides: it must be "
                         "the pressing edge, outside the packing")
    if facing.any():
        sgn = 1.0 if side[facing].sum() >= 0 else -1.0
    elif v is not None:
        sgn = 1.0 if v @ normal >= 0 else -1.0
    else:
        sgn = 1.0 if side.sum() >= 0 else -1.0
    n_in = sgn * normal                               # from the edge into the disks it presses
    keep = sgn * side > 0
    if not keep.all():
        log.info("load %d: %d disks beside the segment's ends are not pressed by it", k,
                 int((~keep).sum()))
    rows, xy = rows[keep], xy_all[keep]
    r = disks[S.R].to_numpy(float)[rows]
    if v is not None:
        if v @ n_in <= 0:
            raise ValueError(f"load {k}: the force ({v[0]:g}, {v[1]:g}) points away from the "
                             "disks the segment presses: a bar pushes, it does not pull")
        direction = v / np.hypot(*v)
        total = float(cfg["f"]) if cfg.get("f") is not None else float(np.hypot(*v))
    else:
        direction = n_in
        total = float(cfg["f"]) if cfg.get("f") is not None else 1.0
    if not (math.isfinite(total) and total > 0):
        raise ValueError(f"load {k}: the total force f must be positive, got {total}")
    frac, used = _split_weights(disks, rows, split)
    log.info("load %d: segment presses %d disks, total %.4g split %s", k, len(rows), total, used)
    carry = frac > 0
    if not carry.all():
        # touched but dark: the edge rests on them without pressing; no load acts there
        log.info("load %d: %d touched disks show no photoelastic signal and take no share",
                 k, int((~carry).sum()))
    out = []
    for g, c, rad, fr in zip(rows[carry], xy[carry], r[carry], frac[carry]):
        px, py = c - rad * n_in                     # where the edge meets the disk's rim
        out.append({S.X: float(px), S.Y: float(py), S.FX: float(total * fr * direction[0]),
                    S.FY: float(total * fr * direction[1]), S.DISK: int(ids[g]),
                    INWARD_X: float(n_in[0]), INWARD_Y: float(n_in[1]), SOURCE: k})
    return out


def resolve_loads(loads_cfg, disks: pd.DataFrame, contacts: pd.DataFrame, *,
                  walls=None) -> pd.DataFrame:
    """Turn config loads into the loads table.

    Parameters
    ----------
    loads_cfg : list of dict
        A point load: keys ``x, y`` (px), ``fx, fy`` (force), ``along`` in {None,
        "vector", "inward"}. ``"vector"`` (or None) uses (fx, fy) as given. ``"inward"``
        applies the force along the inward normal of the packing at the point (see
        :func:`inward_normal`), with magnitude ``f`` if given, else |(fx, fy)|, else 1.
        A line load (a bar, an intruder's face): keys ``x0, y0, x1, y1`` (px, the pressing
        edge) instead of x, y; ``f`` the total force (default |(fx, fy)|, else 1); the
        direction (fx, fy) if given, else the edge's normal into the disks it presses. It
        acts on every disk whose circle comes within max(2 px, 0.1 median r) of the edge
        (:func:`pressed_disks`), at the point of its rim facing the edge, split by
        ``split``: "photo" (default) in proportion to each pressed disk's calibrated force,
        or r sqrt(G^2) without a calibration (the photoelastic signal it shows), equally
        when the disks carry no G^2; "equal". A touched disk whose share is zero (no
        signal: the edge rests on it) gets no row. The edge itself is not a disk.
    disks, contacts : the frame's tables; walls : list of Wall, optional (inferred from
        wall contacts when None).

    Returns
    -------
    DataFrame ``load, x, y, fx, fy, disk, inx, iny, source``: one row per loaded grain;
    ``load`` numbers the rows 0..n-1, ``source`` is the index in ``loads_cfg`` (equal to
    ``load`` while every entry is a point load that lies on a grain); ``disk`` the grain
    containing the point, else the one with the nearest surface; (inx, iny) the inward
    normal. A point load more than one mean diameter from every grain surface lies on no
    grain, and a segment that presses no disk: dropped with a warning.
    """
    if walls is None and len(contacts) and (contacts[S.J].to_numpy() < 0).any():
        walls = infer_walls(disks, contacts)
    xy = disks[[S.X, S.Y]].to_numpy(float)
    r = disks[S.R].to_numpy(float)
    ids = disks[S.ID].to_numpy(np.int64)
    cols = [S.LOAD, S.X, S.Y, S.FX, S.FY, S.DISK, INWARD_X, INWARD_Y, SOURCE]
    ints = (S.LOAD, S.DISK, SOURCE)
    if len(xy) == 0:
        if loads_cfg:
            log.warning("%d loads dropped: the packing is empty", len(loads_cfg))
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c in ints else float)
                             for c in cols})
    tree = cKDTree(xy)
    dmean = 2.0 * float(r.mean())
    rows = []
    for k, cfg in enumerate(loads_cfg or []):
        if any(cfg.get(c) is not None for c in SEGMENT_KEYS):
            if cfg.get("x") is not None or cfg.get("y") is not None:
                raise ValueError(f"load {k}: give x, y (a point) or x0, y0, x1, y1 (a "
                                 "segment), not both")
            rows.extend(_segment_rows(k, cfg, disks, ids))
            continue
        try:
            x, y = float(cfg["x"]), float(cfg["y"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"load {k}: needs numeric x and y (px), got {cfg!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"load {k}: x and y must be finite (px), got ({x}, {y})")
        along = cfg.get("along") or "vector"
        if along not in ALONG:
            raise ValueError(f"load {k}: along must be one of {ALONG} or None, got {along!r}")
        fx, fy = float(cfg.get("fx", 0.0) or 0.0), float(cfg.get("fy", 0.0) or 0.0)
        n_in = _inward_or_none(x, y, disks, walls)
        if n_in is None and along == "inward":
            log.warning("load %d at (%.1f, %.1f) is the centroid of its grains: no inward "
                        "direction, dropped", k, x, y)
            continue
        if along == "inward":
            mag = cfg.get("f")
            mag = float(mag) if mag is not None else (float(np.hypot(fx, fy)) or 1.0)
            fx, fy = mag * n_in
        elif not (np.isfinite([fx, fy]).all() and np.hypot(fx, fy) > 0):
            raise ValueError(f"load {k}: force (fx, fy) = ({fx}, {fy}) is not a direction; "
                             "give one or use along='inward'")
        if n_in is None:  # a load at the centroid: orient the rays along the force
            n_in = np.array([fx, fy]) / math.hypot(fx, fy)
        g, gap = _containing(tree, r, np.array([x, y]))
        if g < 0:
            if gap > dmean:
                log.warning("load %d at (%.1f, %.1f) is %.1f px from the nearest grain: "
                            "dropped", k, x, y, gap)
                continue
            dist, idx = tree.query([x, y], k=min(8, len(r)))
            idx = np.atleast_1d(idx)
            g = int(idx[np.argmin(np.atleast_1d(dist) - r[idx])])
        rows.append({S.X: x, S.Y: y, S.FX: fx, S.FY: fy, S.DISK: int(ids[g]),
                     INWARD_X: float(n_in[0]), INWARD_Y: float(n_in[1]), SOURCE: k})
    for n, row in enumerate(rows):
        row[S.LOAD] = n
    out = pd.DataFrame(rows, columns=cols)
    return out.astype({c: np.int64 for c in ints}) if len(out) else out.astype(
        {c: np.int64 if c in ints else float for c in cols})
