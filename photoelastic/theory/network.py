"""Contact network of a disk packing: pruning, neighbour rings and loops (faces).

The network is the planar graph whose nodes are load-bearing grains (plus the walls
they touch) and whose edges are contacts. Rattlers (no contact) and dangling grains
(one contact) are removed iteratively, since a grain with at most one contact cannot
be in static equilibrium under load. Loops are the bounded faces of the embedded
graph, found with a half-edge face walk that is fully vectorised (numpy + one sparse
connected-components call), so the cost is O(E log E) in the number of contacts.

Walls are nodes too. A straight wall is a grain "centred at infinity" behind its
face: its neighbours are ordered along the wall, and two walls whose lines cross
beyond all their contacts (the corners of a box) are joined by a virtual edge at the
crossing point, so that the voids between a wall, a corner and the grains there are
closed loops. Grains that touch the unbounded face are flagged as boundary grains:
their fabric tensor misses the contribution of the open side.

Conventions: positions in px, image coordinates (x = column, y = row, y down). All
angles are ``atan2`` of the stored coordinates, so every orientation statement below is
relative to the coordinate system as given. The walk gives bounded faces a positive
shoelace area in these coordinates and the unbounded face a negative one; each connected
component's unbounded face is the one whose polygon through contact points and grain
centres has the most negative area (robust to noisy contact points on thin loops).
Nested components (a cluster floating inside a void) are not detected: the cluster's
rim grains are boundary grains and the void around it is a loop without the cluster.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from photoelastic import schema as S
from photoelastic._shared.geometry import contact_points
from photoelastic.detect.walls import Wall

log = logging.getLogger(__name__)

__all__ = ["Network", "build_network", "infer_walls"]


@dataclass
class Network:
    """Pruned contact network of one frame.

    Nodes ``0..N-1`` are the disks in the order of the ``disks`` table (pruned ones
    included, but without edges); nodes ``N..N+W-1`` are the walls in ``walls``.
    Half-edge ``h`` goes from node ``he_src[h]`` to ``he_dst[h]`` through the contact
    point ``he_point[h]`` (px); ``he_next[h]`` is the next half-edge of the same face
    and ``he_face[h]`` its face. Face ``f`` is bounded (a loop) when
    ``face_bounded[f]``.

    Half-edges ``ring[ring_ptr[k]:ring_ptr[k + 1]]`` leave node ``k`` in increasing
    ``he_angle`` (the ``atan2`` angle of the neighbour seen from a grain; the position
    along the wall for a wall).

    Attributes
    ----------
    ids : (N,) int array
        Disk ids, in the order of the input table.
    xy : (N, 2) float array
        Disk centres, px.
    r : (N,) float array
        Disk radii, px.
    walls : list of Wall
        Walls used as nodes (given, or inferred from wall contacts).
    active : (N,) bool array
        Grain belongs to the pruned (load-bearing) network.
    rattlers, danglers : int arrays
        Ids of grains without any contact, and of grains removed by iterative pruning.
    degree : (N,) int array
        Number of contacts in the pruned network (walls included).
    boundary : (N,) bool array
        Active grain touching an unbounded face.
    face_area : (F,) float array
        Signed area of the contact-point polygon of each face, px^2 (> 0 for loops).
    face_quadron_area : (F,) float array
        Signed area of the polygon through the face's contact points and grain centres
        (the union of its quadrons), px^2; the most negative face of each connected
        component is its unbounded face.
    face_mean, face_centroid : (F, 2) float arrays
        Vertex mean and polygon area centroid of each face's contact points, px.
    face_size : (F,) int array
        Number of half-edges (contact points, with repetition) of each face.
    """

    ids: np.ndarray
    xy: np.ndarray
    r: np.ndarray
    walls: list
    active: np.ndarray
    rattlers: np.ndarray
    danglers: np.ndarray
    degree: np.ndarray
    boundary: np.ndarray
    he_src: np.ndarray
    he_dst: np.ndarray
    he_point: np.ndarray
    he_twin: np.ndarray
    he_angle: np.ndarray
    he_next: np.ndarray
    he_face: np.ndarray
    ring_ptr: np.ndarray
    ring: np.ndarray
    face_area: np.ndarray
    face_quadron_area: np.ndarray
    face_bounded: np.ndarray
    face_mean: np.ndarray
    face_centroid: np.ndarray
    face_size: np.ndarray
    _id_index: dict = field(default_factory=dict, repr=False)

    @property
    def n_grains(self) -> int:
        """Number of disks (all of them, pruned included)."""
        return len(self.ids)

    @property
    def load_bearing(self) -> np.ndarray:
        """Ids of the grains kept in the pruned network."""
        return self.ids[self.active]

    @property
    def boundary_ids(self) -> np.ndarray:
        """Ids of the load-bearing grains touching an unbounded face."""
        return self.ids[self.boundary]

    @property
    def node_ids(self) -> np.ndarray:
        """(N+W,) ids of the nodes: disk ids, then wall ids (negative)."""
        return np.concatenate([self.ids, np.array([w.id for w in self.walls], dtype=int)])

    def index_of(self, disk_id: int) -> int:
        """Row index of a disk id; ``KeyError`` naming the id when unknown."""
        if not self._id_index:
            self._id_index = {int(k): n for n, k in enumerate(self.ids)}
        try:
            return self._id_index[int(disk_id)]
        except KeyError:
            raise KeyError(f"disk id {disk_id} is not in the network") from None

    def neighbours(self, disk_id: int) -> np.ndarray:
        """Neighbour ids of a disk in the pruned network, sorted by angle (walls < 0)."""
        n = self.index_of(disk_id)
        hs = self.ring[self.ring_ptr[n]:self.ring_ptr[n + 1]]
        return self.node_ids[self.he_dst[hs]]

    def face_near(self, row: int, x: float, y: float) -> int:
        """Face entered from grain ``row`` (a row index) in the direction of point (x, y).

        The face of the angular sector of the grain, between two consecutive contacts,
        that contains the direction; -1 for a grain without contacts.
        """
        lo, hi = self.ring_ptr[row], self.ring_ptr[row + 1]
        if hi == lo:
            return -1
        hs = self.ring[lo:hi]
        ang = np.arctan2(y - self.xy[row, 1], x - self.xy[row, 0])
        k = int(np.searchsorted(self.he_angle[hs], ang, side="right")) - 1
        return int(self.he_face[hs[k]])  # k = -1 wraps to the last sector, as it should

    def loops(self, *, bounded: bool = True) -> list[dict]:
        """Faces as cycles: ``{"face", "nodes", "points", "area", "bounded"}`` per face.

        ``nodes`` are the node ids met along the walk (disk ids, walls < 0) and
        ``points`` the (k, 2) contact points, in walk order (positive orientation).
        A convenience view built with a Python loop; the fabric code does not use it.
        """
        node_ids = self.node_ids
        out = []
        seen = np.zeros(len(self.he_next), bool)
        for h0 in range(len(self.he_next)):
            if seen[h0]:
                continue
            f = int(self.he_face[h0])
            if bounded and not self.face_bounded[f]:
                seen[self.he_face == f] = True
                continue
            cyc = [h0]
            seen[h0] = True
            h = self.he_next[h0]
            while h != h0:
                cyc.append(int(h))
                seen[h] = True
                h = self.he_next[h]
            ring = np.array(cyc)
            out.append({"face": f, "nodes": node_ids[self.he_dst[ring]],
                        "points": self.he_point[cyc].copy(), "area": float(self.face_area[f]),
                        "bounded": bool(self.face_bounded[f])})
        return out


def _frame(disks: pd.DataFrame, contacts: pd.DataFrame) -> tuple:
    for col in (S.ID, S.X, S.Y, S.R):
        if col not in disks.columns:
            raise ValueError(f"disks table lacks column {col!r}")
    for col in (S.I, S.J):
        if col not in contacts.columns:
            raise ValueError(f"contacts table lacks column {col!r}")
    ids = disks[S.ID].to_numpy(dtype=np.int64)
    if len(np.unique(ids)) != len(ids):
        raise ValueError("disks table has duplicate ids")
    xy = disks[[S.X, S.Y]].to_numpy(dtype=float)
    r = disks[S.R].to_numpy(dtype=float)
    if not (np.isfinite(xy).all() and np.isfinite(r).all()):
        raise ValueError("disks table has non-finite x, y or r")
    if len(r) and not (r > 0).all():
        raise ValueError(f"disks table has radii <= 0 px (ids {ids[r <= 0][:5].tolist()})")
    return ids, xy, r


def _index(ids: np.ndarray, values: np.ndarray, what: str) -> np.ndarray:
    """Row indices of ``values`` in ``ids``; ``ValueError`` naming unknown ids."""
    values = np.asarray(values, dtype=np.int64)
    if len(values) == 0:
        return np.zeros(0, dtype=int)
    if len(ids) == 0:
        raise ValueError(f"contacts refer to disk ids in {what} but the disks table is empty")
    order = np.argsort(ids, kind="stable")
    pos = np.clip(np.searchsorted(ids, values, sorter=order), 0, len(ids) - 1)
    idx = order[pos]
    bad = ids[idx] != values
    if bad.any():
        raise ValueError(f"contacts refer to unknown disk id(s) in {what}: "
                         f"{np.unique(values[bad])[:5].tolist()}")
    return idx


def infer_walls(disks: pd.DataFrame, contacts: pd.DataFrame) -> list[Wall]:
    """Walls implied by the wall rows of ``contacts`` (j < 0) when no geometry is given.

    Each wall's inward normal is the mean direction from its contact points to the
    centres of the grains touching it; its face passes through the mean contact point.
    Good enough to order the contacts along the wall and to find box corners.
    """
    ids, xy, _ = _frame(disks, contacts)
    j = contacts[S.J].to_numpy(dtype=np.int64)
    rows = contacts[j < 0]
    if rows.empty:
        return []
    if S.X not in rows.columns or S.Y not in rows.columns:
        raise ValueError("wall contacts need x, y (the contact point) when walls are not given")
    gi = _index(ids, rows[S.I].to_numpy(dtype=np.int64), "column i")
    pts = rows[[S.X, S.Y]].to_numpy(dtype=float)
    out = []
    for wid in np.unique(rows[S.J].to_numpy(dtype=np.int64)):
        sel = rows[S.J].to_numpy() == wid
        d = xy[gi[sel]] - pts[sel]
        nrm = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-300)[:, None]
        n = nrm.mean(axis=0)
        p0 = pts[sel].mean(axis=0)
        out.append(Wall(int(wid), float(p0[0]), float(p0[1]), float(n[0]), float(n[1]),
                        "inferred"))
    return out


def _fsum(labels: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Float per-label sums; ``np.bincount`` returns ints for empty input."""
    return np.bincount(labels, weights, minlength=n).astype(float)


def _prune(n: int, ei: np.ndarray, ej: np.ndarray, is_wall_j: np.ndarray) -> np.ndarray:
    """Iteratively drop grains of degree <= 1 (walls are never dropped)."""
    active = np.ones(n, bool)
    keep = np.ones(len(ei), bool)
    while True:
        deg = np.bincount(ei[keep], minlength=n)
        deg += np.bincount(ej[keep & ~is_wall_j], minlength=n)
        drop = active & (deg <= 1)
        if not drop.any():
            return active
        active &= ~drop
        keep &= active[ei] & (is_wall_j | active[np.where(is_wall_j, 0, ej)])


#: a corner edge joins two walls only where their lines cross within this many mean disk
#: diameters of the packing's bounding box: two side walls 0.2 deg off parallel "cross"
#: ~10^5 px away, and that edge closed the open free surface into one loop of ~10^7 px^2
#: (a box's corners lie on its packing's bounding box, whichever disks touch the walls)
CORNER_REACH = 2.0


def _corner_edges(walls: list[Wall], wall_pts: list[np.ndarray],
                  bbox: tuple[float, float, float, float] | None = None) -> list[tuple]:
    """Virtual wall-wall edges at the crossing of two wall lines beyond their contacts
    (and inside ``bbox`` = (x0, y0, x1, y1) px when given)."""
    out = []
    for a in range(len(walls)):
        for b in range(a + 1, len(walls)):
            wa, wb = walls[a], walls[b]
            cross = wa.nx * wb.ny - wa.ny * wb.nx
            if abs(cross) < 1e-6:
                continue  # parallel walls never meet
            # Solve n_a.p = n_a.p0a and n_b.p = n_b.p0b for the crossing point p.
            ca = wa.nx * wa.x0 + wa.ny * wa.y0
            cb = wb.nx * wb.x0 + wb.ny * wb.y0
            p = np.array([(ca * wb.ny - cb * wa.ny) / cross, (wa.nx * cb - wb.nx * ca) / cross])
            ok = bbox is None or (bbox[0] <= p[0] <= bbox[2] and bbox[1] <= p[1] <= bbox[3])
            if not ok:
                log.debug("walls %d and %d cross far from the packing (%.0f, %.0f): nearly "
                          "parallel, no corner edge", wa.id, wb.id, p[0], p[1])
                continue
            for w, pts in ((wa, wall_pts[a]), (wb, wall_pts[b])):
                t = np.array([-w.ny, w.nx])
                s = (pts - (w.x0, w.y0)) @ t
                sp = (p - (w.x0, w.y0)) @ t
                if len(s) and s.min() < sp < s.max():
                    ok = False  # the crossing lies among this wall's contacts: not a corner
            for k, w in enumerate(walls):
                if k not in (a, b) and w.distance(*p) < -1e-6 * (1 + abs(p).max()):
                    ok = False  # corner hidden behind another wall
            if ok:
                out.append((a, b, p))
            else:
                log.debug("walls %d and %d cross away from a corner; no corner edge", wa.id, wb.id)
    return out


def build_network(disks: pd.DataFrame, contacts: pd.DataFrame, *,
                  walls: list[Wall] | None = None) -> Network:
    """Build the pruned contact network and its faces.

    Parameters
    ----------
    disks : DataFrame
        Columns ``id, x, y, r`` (px).
    contacts : DataFrame
        Columns ``i, j`` and optionally ``x, y`` (contact point, px) and ``kind``.
        Disk-disk rows have ``j >= 0``; wall rows have ``j < 0`` (the wall id). A
        missing or non-finite disk-disk contact point is put on the line of centres,
        split by radius; a wall point, at the foot of the centre on the wall.
    walls : list of Wall, optional
        Geometry of the walls. When ``None``, walls are inferred from the wall rows
        (see :func:`infer_walls`); with no wall rows there are no walls and every grain
        on the packing's rim is a boundary grain.

    Returns
    -------
    Network
    """
    ids, xy, r = _frame(disks, contacts)
    n = len(ids)
    c = contacts
    j_all = c[S.J].to_numpy(dtype=np.int64) if len(c) else np.zeros(0, np.int64)
    i_all = c[S.I].to_numpy(dtype=np.int64) if len(c) else np.zeros(0, np.int64)
    if walls is None:
        walls = infer_walls(disks, c) if np.any(j_all < 0) else []
    walls = list(walls)
    wall_index = {w.id: k for k, w in enumerate(walls)}
    has_pts = S.X in c.columns and S.Y in c.columns
    pts_all = c[[S.X, S.Y]].to_numpy(dtype=float) if has_pts else np.full((len(c), 2), np.nan)

    # Disk-disk edges, deduplicated and without self contacts.
    dd = j_all >= 0
    gi = _index(ids, i_all, "column i") if len(i_all) else np.zeros(0, int)
    di, dj, dpts = gi[dd], np.zeros(0, int), pts_all[dd]
    if dd.any():
        dj = _index(ids, j_all[dd], "column j")
    lo, hi = np.minimum(di, dj), np.maximum(di, dj)
    swap = di > dj
    keep = lo != hi
    _, first = np.unique(lo[keep] * (n + 1) + hi[keep], return_index=True)
    sel = np.flatnonzero(keep)[first]
    di, dj, dpts, swap = lo[sel], hi[sel], dpts[sel], swap[sel]
    bad = ~np.isfinite(dpts).all(axis=1)
    if bad.any():
        ii, jj = di[bad], dj[bad]
        dpts[bad] = np.column_stack(contact_points(xy[ii, 0], xy[ii, 1], r[ii],
                                                   xy[jj, 0], xy[jj, 1], r[jj]))

    # Wall edges (only walls with known geometry).
    wrow = ~dd
    wi = gi[wrow]
    wj_id = j_all[wrow]
    known = np.array([w in wall_index for w in wj_id], bool)
    if (~known).any():
        log.warning("ignoring %d contacts with unknown wall ids %s", int((~known).sum()),
                    np.unique(wj_id[~known])[:5].tolist())
    wi, wj_id, wpts = wi[known], wj_id[known], pts_all[wrow][known]
    wk = np.array([wall_index[w] for w in wj_id], dtype=int)
    _, first = np.unique(wi * (len(walls) + 1) + wk, return_index=True)
    wi, wk, wpts = wi[first], wk[first], wpts[first]
    bad = ~np.isfinite(wpts).all(axis=1)
    for q in np.flatnonzero(bad):
        wpts[q] = np.array(walls[wk[q]].foot(*xy[wi[q]]), float)

    # Prune on the combined edge list; walls are nodes n + k.
    ei = np.concatenate([di, wi])
    ej = np.concatenate([dj, n + wk])
    epts = np.vstack([dpts, wpts]) if len(ei) else np.zeros((0, 2))
    is_wall = np.concatenate([np.zeros(len(di), bool), np.ones(len(wi), bool)])
    raw_deg = np.bincount(ei, minlength=n) + np.bincount(ej[~is_wall], minlength=n)
    active = _prune(n, ei, np.where(is_wall, 0, ej), is_wall)
    ek = active[ei] & (is_wall | active[np.where(is_wall, 0, ej)])
    ei, ej, epts, is_wall = ei[ek], ej[ek], epts[ek], is_wall[ek]
    rattlers = ids[raw_deg == 0]
    danglers = ids[(raw_deg > 0) & ~active]

    # Corner edges between walls still in use.
    used = np.unique(ej[is_wall] - n)
    wall_pts = [epts[is_wall & (ej == n + k)] for k in range(len(walls))]
    bbox = None
    if n:
        m = CORNER_REACH * 2.0 * float(np.mean(r))
        bbox = (float((xy[:, 0] - r).min() - m), float((xy[:, 1] - r).min() - m),
                float((xy[:, 0] + r).max() + m), float((xy[:, 1] + r).max() + m))
    corners = _corner_edges([walls[k] for k in used], [wall_pts[k] for k in used], bbox)
    if corners:
        ca = np.array([used[a] for a, _, _ in corners]) + n
        cb = np.array([used[b] for _, b, _ in corners]) + n
        cp = np.array([p for _, _, p in corners])
        ei = np.concatenate([ei, ca])
        ej = np.concatenate([ej, cb])
        epts = np.vstack([epts, cp])

    # Half-edges: h and h + E are twins.
    m = len(ei)
    src = np.concatenate([ei, ej])
    dst = np.concatenate([ej, ei])
    hp = np.vstack([epts, epts]) if m else np.zeros((0, 2))
    twin = np.concatenate([np.arange(m) + m, np.arange(m)])
    nn = n + len(walls)
    node_xy = np.vstack([xy, np.full((len(walls), 2), np.nan)])
    key = np.zeros(2 * m)
    g = src < n
    # Around a grain: angle of the neighbour centre (disk) or of the contact point (wall).
    tgt = np.where((dst < n)[:, None], node_xy[np.minimum(dst, nn - 1)], hp)
    d = tgt[g] - node_xy[src[g]]
    key[g] = np.arctan2(d[:, 1], d[:, 0])
    # Around a wall (centre at infinity behind it): position along t = (-ny, nx), which
    # increases with the angle seen from far behind the wall.
    for k, w in enumerate(walls):
        s = src == n + k
        if s.any():
            key[s] = (hp[s] - (w.x0, w.y0)) @ np.array([-w.ny, w.nx])
    ring = np.lexsort((key, src))
    ring_ptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=nn))])
    pos = np.empty(2 * m, int)
    pos[ring] = np.arange(2 * m) - ring_ptr[src[ring]]
    deg = np.diff(ring_ptr)
    # Face walk: after u -> v, leave v along the neighbour preceding u in the angular
    # ring; this traverses bounded faces with positive signed area.
    t = twin
    v = dst
    prev_pos = (pos[t] - 1) % np.maximum(deg[v], 1)
    nxt = ring[ring_ptr[v] + prev_pos] if m else np.zeros(0, int)
    if m:
        gmat = sparse.coo_matrix((np.ones(2 * m), (np.arange(2 * m), nxt)), shape=(2 * m, 2 * m))
        nf, face = connected_components(gmat, directed=True, connection="weak")
    else:
        nf, face = 0, np.zeros(0, int)

    # Face geometry relative to a local origin, for round-off.
    o = xy.mean(axis=0) if n else np.zeros(2)
    p0 = hp - o
    p1 = p0[nxt] if m else p0
    cr = p0[:, 0] * p1[:, 1] - p0[:, 1] * p1[:, 0]
    area = 0.5 * _fsum(face, cr, nf)
    size = np.bincount(face, minlength=nf)
    mean = np.column_stack([_fsum(face, p0[:, 0], nf), _fsum(face, p0[:, 1], nf)])
    mean /= np.maximum(size, 1)[:, None]
    cx = _fsum(face, (p0[:, 0] + p1[:, 0]) * cr, nf)
    cy = _fsum(face, (p0[:, 1] + p1[:, 1]) * cr, nf)
    with np.errstate(divide="ignore", invalid="ignore"):
        centroid = np.column_stack([cx, cy]) / (6.0 * area)[:, None]
    # A polygon of (near) zero area has no centroid: fall back to the vertex mean.
    scale = _fsum(face, np.abs(cr), nf)
    flat = ~(np.abs(area) > 1e-9 * scale) | ~np.isfinite(centroid).all(axis=1)
    centroid[flat] = mean[flat]
    # One unbounded face per connected component: the face whose polygon through contact
    # points and grain centres (the union of its quadrons) has the most negative signed
    # area. Deciding by component rather than by sign alone keeps thin loops whose
    # contact points are noisy (inverted contact triangle) bounded.
    cq = np.zeros(2 * m)
    if m:
        vg = dst < n
        cv = node_xy[np.minimum(dst, nn - 1)] - o
        cq[vg] = (p0[vg, 0] * cv[vg, 1] - p0[vg, 1] * cv[vg, 0]
                  + cv[vg, 0] * p1[vg, 1] - cv[vg, 1] * p1[vg, 0])
        cq[~vg] = cr[~vg]
    quad_area = 0.5 * _fsum(face, cq, nf)
    ncomp = connected_components(sparse.coo_matrix((np.ones(m), (ei, ej)), shape=(nn, nn)),
                                 directed=False)[1] if m else np.zeros(nn, int)
    fcomp = np.zeros(nf, int)
    fcomp[face] = ncomp[src]
    order = np.lexsort((quad_area, fcomp))
    first = np.ones(nf, bool)
    first[1:] = fcomp[order[1:]] != fcomp[order[:-1]]
    bounded = np.ones(nf, bool)
    bounded[order[first]] = False
    if np.any(quad_area[bounded] <= 0) or np.any(quad_area[~bounded] >= 0):
        log.warning("%d loops with non-positive area: the contact graph is probably not "
                    "planar (overlapping disks or misplaced contacts?)",
                    int(np.sum(quad_area[bounded] <= 0)))

    boundary = np.zeros(n, bool)
    hb = (dst < n) & ~bounded[face] if m else np.zeros(0, bool)
    boundary[dst[hb]] = True
    degree = np.bincount(ei[ei < n], minlength=n) + np.bincount(ej[ej < n], minlength=n)
    return Network(ids=ids, xy=xy, r=r, walls=walls, active=active, rattlers=rattlers,
                   danglers=danglers, degree=degree[:n], boundary=boundary & active,
                   he_src=src, he_dst=dst, he_point=hp, he_twin=twin, he_angle=key, he_next=nxt,
                   he_face=face, ring_ptr=ring_ptr, ring=ring, face_area=area,
                   face_quadron_area=quad_area,
                   face_bounded=bounded, face_mean=mean + o, face_centroid=centroid + o,
                   face_size=size)
