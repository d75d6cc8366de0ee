"""Small planar packings for the network and fabric tests: a few lines of numpy each."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import Delaunay, cKDTree

from photoelastic import schema as S
from photoelastic.contacts import contact_points as _contact_points


def lattice_xy(kind: str, nx: int, ny: int, r: float = 10.0) -> np.ndarray:
    """Centres of a touching square, triangular or honeycomb lattice of radius r."""
    a = 2 * r
    if kind == "square":
        return np.array([(a * i, a * j) for j in range(ny) for i in range(nx)], float)
    ij = [(i, j) for j in range(ny) for i in range(nx)]
    if kind == "honeycomb":  # triangular lattice with every third site removed
        ij = [(i, j) for i, j in ij if (i - j) % 3 != 0]
    return np.array([(a * (i + 0.5 * j), a * j * np.sqrt(3) / 2) for i, j in ij], float)


def frames(xy, r, i, j) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Disks and the disk-disk contacts (i, j), contact points on the line of centres."""
    r = np.broadcast_to(np.asarray(r, float), (len(xy),)).copy()
    c = contact_points(xy[i], r[i], xy[j], r[j])
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: r})
    con = pd.DataFrame({S.I: i, S.J: j, S.X: c[:, 0], S.Y: c[:, 1], S.KIND: S.KIND_DISK})
    return disks, con


def touching(xy, r=10.0, tol=1e-6):
    """Every pair closer than the largest diameter (x (1 + tol)) is a contact."""
    pairs = cKDTree(xy).query_pairs(2 * np.max(r) * (1 + tol), output_type="ndarray")
    return frames(xy, r, pairs[:, 0], pairs[:, 1])


def random_planar(side: int, drop: float, seed: int):
    """Jittered points, Delaunay edges with a random fraction dropped: a planar graph."""
    g = np.random.default_rng(seed)
    xy = lattice_xy("triangular", side, side) + g.normal(0, 2.0, (side * side, 2))
    tri = Delaunay(xy)
    e = np.vstack([tri.simplices[:, [0, 1]], tri.simplices[:, [1, 2]], tri.simplices[:, [0, 2]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[g.random(len(e)) >= drop]
    return frames(xy, g.uniform(7.0, 10.0, len(xy)), e[:, 0], e[:, 1])


def contact_points(xy_i, r_i, xy_j, r_j) -> np.ndarray:
    """(K, 2) contact points of the (K, 2) centre arrays: the package's contact_points
    (gap split by radius on the line of centres) stacked as rows."""
    xy_i, xy_j = np.asarray(xy_i, float), np.asarray(xy_j, float)
    return np.column_stack(_contact_points(xy_i[:, 0], xy_i[:, 1], np.asarray(r_i, float),
                                           xy_j[:, 0], xy_j[:, 1], np.asarray(r_j, float)))
