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


def resolve_loads(loads_cfg, disks: pd.DataFrame, contacts: pd.DataFrame, *,
                  walls=None) -> pd.DataFrame:
    """Turn config loads into the loads table.

    Parameters
    ----------
    loads_cfg : list of dict
        Keys ``x, y`` (px), ``fx, fy`` (force), ``along`` in {None, "vector", "inward"}.
        ``"vector"`` (or None) uses (fx, fy) as given. ``"inward"`` applies the force
        along the inward normal of the packing at the point (see :func:`inward_normal`),
        with magnitude ``f`` if given, else |(fx, fy)|, else 1.
    disks, contacts : the frame's tables; walls : list of Wall, optional (inferred from
        wall contacts when None).

    Returns
    -------
    DataFrame ``load, x, y, fx, fy, disk, inx, iny``: ``load`` is the index in
    ``loads_cfg``; ``disk`` the grain containing the point, else the one with the nearest
    surface; (inx, iny) the inward normal. A load more than one mean diameter from every
    grain surface lies on no grain: it is dropped with a warning.
    """
    if walls is None and len(contacts) and (contacts[S.J].to_numpy() < 0).any():
        walls = infer_walls(disks, contacts)
    xy = disks[[S.X, S.Y]].to_numpy(float)
    r = disks[S.R].to_numpy(float)
    ids = disks[S.ID].to_numpy(np.int64)
    cols = [S.LOAD, S.X, S.Y, S.FX, S.FY, S.DISK, INWARD_X, INWARD_Y]
    if len(xy) == 0:
        if loads_cfg:
            log.warning("%d loads dropped: the packing is empty", len(loads_cfg))
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c in (S.LOAD, S.DISK) else float)
                             for c in cols})
    tree = cKDTree(xy)
    dmean = 2.0 * float(r.mean())
    rows = []
    for k, cfg in enumerate(loads_cfg or []):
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
        rows.append({S.LOAD: k, S.X: x, S.Y: y, S.FX: fx, S.FY: fy, S.DISK: int(ids[g]),
                     INWARD_X: float(n_in[0]), INWARD_Y: float(n_in[1])})
    out = pd.DataFrame(rows, columns=cols)
    return out.astype({S.LOAD: np.int64, S.DISK: np.int64}) if len(out) else out.astype(
        {c: np.int64 if c in (S.LOAD, S.DISK) else float for c in cols})
