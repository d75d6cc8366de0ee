"""Image-level ridges: chains as ridges of the G^2 map, for comparison with the grain rules."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.chains.extract import OUTPUT_COLUMNS, _load_disk, _unit
from photoelastic.photo.disks import interior_mask

log = logging.getLogger(__name__)


def ridge_mask(g2map: np.ndarray, *, disk_scale: float, smooth: float = 0.25,
               k: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed G^2 map and its skeletonised strong region.

    Parameters
    ----------
    g2map : (H, W) G^2 map.
    disk_scale : typical disk diameter, px.
    smooth : Gaussian sigma in disk scales (0.25: fringes merge within a grain while
        neighbouring chains stay apart).
    k : threshold ``mean + k std`` over the finite pixels of the smoothed map.

    Returns
    -------
    (smoothed (H, W) float32, skeleton (H, W) bool)
    """
    import cv2
    from skimage.morphology import skeletonize

    f = np.asarray(g2map, dtype=np.float32)
    f = np.where(np.isfinite(f), f, 0.0).astype(np.float32)
    sig = max(smooth * disk_scale, 0.5)
    s = cv2.GaussianBlur(f, (0, 0), sig, borderType=cv2.BORDER_REFLECT)
    thr = float(s.mean() + k * s.std())
    mask = s > thr
    return s, skeletonize(mask)


def _skeleton_graph(skel: np.ndarray):
    from scipy import sparse

    rr, cc = np.nonzero(skel)
    n = rr.size
    index = -np.ones(skel.shape, dtype=np.int64)
    index[rr, cc] = np.arange(n)
    h, w = skel.shape
    srcs: list[np.ndarray] = []
    dsts: list[np.ndarray] = []
    wts: list[np.ndarray] = []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r2, c2 = rr + dr, cc + dc
        ok = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        j = np.full(n, -1)
        j[ok] = index[r2[ok], c2[ok]]
        ok = j >= 0
        srcs.append(np.flatnonzero(ok))
        dsts.append(j[ok])
        wts.append(np.full(ok.sum(), np.hypot(dr, dc)))
    src, dst, wt = (np.concatenate(a) for a in (srcs, dsts, wts))
    g = sparse.coo_matrix((wt, (src, dst)), shape=(n, n)).tocsr()
    return rr, cc, g + g.T


def _valid_length(pts: np.ndarray, d0: np.ndarray, side_sign: float, seg: float,
                  cos_cone: float) -> tuple[float, np.ndarray]:
    """Arc length of a path (from the start) that obeys the half-space/side/cone rules.

    The path is cut into segments of arc length ``seg``; the first must point into the
    load half-space, the path must first leave the load line (by a quarter segment) on
    the required side, and
    each next segment turns by at most the cone.
    Returns (valid length, vertex points of the kept segments, start included).
    """
    d = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(d)])
    if s[-1] < seg:
        return 0.0, pts[:1]
    marks = np.arange(0.0, s[-1] + 1e-9, seg)
    vx = np.interp(marks, s, pts[:, 0])
    vy = np.interp(marks, s, pts[:, 1])
    v = np.column_stack([vx, vy])
    u = _unit(np.diff(v, axis=0))
    # the side is read where the path first leaves the load line by a quarter segment:
    # the skeleton often leaves the load point along d0 for a stub of a few segments
    # before it forks (read on a fixed chord, both forks of a symmetric Y were "+"); a
    # path that never leaves the line counts as "+"
    rel = v[1:] - v[0]
    off = d0[0] * rel[:, 1] - d0[1] * rel[:, 0]
    away = np.flatnonzero(np.abs(off) > 0.25 * seg)
    cross = float(off[away[0]]) if len(away) else 0.0
    if u[0] @ d0 <= 0 or np.sign(cross if cross != 0 else 1.0) != side_sign:
        return 0.0, pts[:1]
    nseg = 1
    for a, b in zip(u[:-1], u[1:]):
        if a @ b < cos_cone - 1e-12:
            break
        nseg += 1
    return nseg * seg, v[: nseg + 1]


def ridge_chains(g2map: np.ndarray, loads: pd.DataFrame, *, disk_scale: float,
                 disks: pd.DataFrame | None = None, smooth: float = 0.25, k: float = 0.0,
                 cone_deg: float = 60.0, min_grains: int = 3, search: float = 1.5,
                 rim: float = 0.1) -> pd.DataFrame:
    """Chains traced on the skeleton of the thresholded, smoothed G^2 map.

    Parameters
    ----------
    g2map : (H, W) G^2 map (``photo.g2_map``).
    loads : DataFrame load, x, y, fx, fy (px; the force gives only the direction).
    disk_scale : typical disk diameter, px; sets the smoothing, the segment length of
        the cone rule and the sampling of the output.
    disks : optional disks DataFrame (id, x, y, r): G^2 outside the disk interiors
        (shrunk as in ``photo.disk_g2`` with ``rim``) is set to 0 first, since the rims
        light up in every grain, and rows become the disks the path crosses (centre
        coordinates, consecutive repeats merged); without it rows are path points every
        half disk scale with disk = -1.
    smooth, k : see :func:`ridge_mask`.
    cone_deg : largest turn between successive segments of one disk scale, degrees.
    min_grains : a branch is kept when it has this many grains (with disks) or is at
        least ``(min_grains - 1) * disk_scale`` long (without).
    search : largest distance from the load point to the skeleton, disk scales.

    Returns
    -------
    DataFrame with columns chain, order, disk, x, y, load, branch (as
    :func:`observed_chains`; order 0 is the load point).
    """
    from scipy.sparse.csgraph import dijkstra

    if disk_scale <= 0:
        raise ValueError(f"ridge_chains: disk_scale must be positive, got {disk_scale}")
    if loads is None or len(loads) == 0:
        return schema.empty("chains")
    if disks is not None and len(disks):
        # disk rims (edge glints, refraction rings) carry strong G^2 in every grain:
        # keep only the interiors used for disk G^2
        g2map = np.where(interior_mask(np.shape(g2map), disks, rim=rim), g2map, 0.0)
    _, skel = ridge_mask(g2map, disk_scale=disk_scale, smooth=smooth, k=k)
    if not skel.any():
        return schema.empty("chains")
    rr, cc, graph = _skeleton_graph(skel)
    pts_all = np.column_stack([cc, rr]).astype(np.float64)
    degree = np.diff(graph.indptr)
    cos_cone = np.cos(np.radians(cone_deg))
    if disks is not None and len(disks):
        dxy = np.column_stack([np.asarray(disks[schema.X], float),
                               np.asarray(disks[schema.Y], float)])
        dr = np.asarray(disks[schema.R], float)
        dids = np.asarray(disks[schema.ID], dtype=np.int64)
    rows, chain_id = [], 0
    for _, ld in loads.iterrows():
        ld = ld.to_dict()
        p = np.array([ld[schema.X], ld[schema.Y]], dtype=np.float64)
        f = np.array([ld.get(schema.FX, np.nan), ld.get(schema.FY, np.nan)], dtype=np.float64)
        if not (np.all(np.isfinite(f)) and np.hypot(*f) > 0):
            raise ValueError(f"ridge_chains: load {ld.get(schema.LOAD)} needs a force direction")
        d0 = f / np.hypot(*f)
        dist = np.hypot(*(pts_all - p).T)
        s0 = int(np.argmin(dist))
        if dist[s0] > search * disk_scale:
            log.info("ridge_chains: no ridge within %.1f px of load %s", search * disk_scale,
                     ld.get(schema.LOAD))
            continue
        geo, pred = dijkstra(graph, indices=s0, return_predecessors=True)
        ends = np.flatnonzero(np.isfinite(geo) & (degree <= 1) & (geo >= disk_scale))
        if ends.size == 0:  # a loop-only component: any far pixel will do
            ends = np.flatnonzero(np.isfinite(geo) & (geo >= disk_scale))
        best: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
        for e in ends[np.argsort(-geo[ends])]:
            path = [e]
            while path[-1] != s0:
                path.append(pred[path[-1]])
            pts = np.vstack([p, pts_all[path[::-1]]])
            for name, sgn in ((schema.BRANCH_PLUS, 1.0), (schema.BRANCH_MINUS, -1.0)):
                length, verts = _valid_length(pts, d0, sgn, disk_scale, cos_cone)
                if length > best.get(name, (0.0, None))[0]:
                    best[name] = (length, pts, verts)
        for name in (schema.BRANCH_PLUS, schema.BRANCH_MINUS):
            if name not in best:
                continue
            length, pts, verts = best[name]
            keep_len = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
            pts = pts[keep_len <= length + 1e-9]
            if disks is not None and len(disks):
                first = _load_disk(ld, dids, dxy, dr)
                seq = [int(np.flatnonzero(dids == first)[0])]
                for q in pts:
                    dd = np.hypot(*(dxy - q).T)
                    j = int(np.argmin(dd))
                    if dd[j] <= dr[j] and (not seq or seq[-1] != j):
                        seq.append(j)
                if len(seq) < min_grains:
                    continue
                out = [(int(dids[j]), dxy[j, 0], dxy[j, 1]) for j in seq]
            else:
                if length < (min_grains - 1) * disk_scale - 1e-9:
                    continue
                s = keep_len[keep_len <= length + 1e-9]
                marks = np.arange(0.0, s[-1] + 1e-9, disk_scale / 2.0)
                out = [(-1, float(np.interp(m, s, pts[:, 0])), float(np.interp(m, s, pts[:, 1])))
                       for m in marks]
            for order, (d, x, y) in enumerate(out):
                rows.append((chain_id, order, d, float(x), float(y), int(ld[schema.LOAD]), name))
            chain_id += 1
    if not rows:
        return schema.empty("chains")
    return pd.DataFrame(rows, columns=list(OUTPUT_COLUMNS))
