"""Builders for the scoring tests: rays, curves and chains tables, a planted lattice scene."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import schema as S

D = 20.0  # px per disk diameter in the synthetic scenes


def ray(origin, angle_deg, length, spacing=1.0):
    """Points along a straight ray; angle measured from +y (down the image) towards +x."""
    u = np.array([math.sin(math.radians(angle_deg)), math.cos(math.radians(angle_deg))])
    s = np.append(np.arange(0.0, length, spacing), length)
    return np.asarray(origin, float) + s[:, None] * u


def curves_df(rays: dict, disks: pd.DataFrame | None = None, regime=S.HYPERBOLIC):
    """Curves DataFrame from {(load, branch): (M, 2) points}."""
    parts = []
    tree = cKDTree(disks[[S.X, S.Y]].to_numpy()) if disks is not None else None
    for (load, br), pts in rays.items():
        if tree is not None:
            dist, k = tree.query(pts)
            disk = np.where(dist <= disks[S.R].to_numpy()[k], disks[S.ID].to_numpy()[k], -1)
        else:
            disk = np.full(len(pts), -1)
        parts.append(pd.DataFrame({S.LOAD: load, S.BRANCH: br, S.STEP: np.arange(len(pts)),
                                   S.X: pts[:, 0], S.Y: pts[:, 1], S.DISK: disk,
                                   S.REGIME: regime}))
    return pd.concat(parts, ignore_index=True)


def chains_df(chains: dict, with_load=True):
    """Chains DataFrame from {chain: (load, (N, 2) points, disks or None)}."""
    parts = []
    for cid, (load, pts, disk) in chains.items():
        disk = np.arange(len(pts)) + 1000 * cid if disk is None else np.asarray(disk)
        df = pd.DataFrame({S.CHAIN: cid, S.ORDER: np.arange(len(pts)), S.DISK: disk,
                           S.X: pts[:, 0], S.Y: pts[:, 1]})
        if with_load:
            df[S.LOAD] = load
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


def lattice(d=D, nx=24, ny=16):
    """Triangular packing of touching disks (diameter d) and its contacts."""
    xy = np.array([(m * d + (d / 2 if k % 2 else 0.0), d / 2 + k * d * math.sqrt(3) / 2)
                   for k in range(ny) for m in range(nx)])
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: d / 2,
                          S.QUALITY: 1.0, S.BORDER: False})
    pairs = np.array(sorted(cKDTree(xy).query_pairs(d * 1.01)))
    mid = (xy[pairs[:, 0]] + xy[pairs[:, 1]]) / 2
    contacts = pd.DataFrame({S.I: pairs[:, 0], S.J: pairs[:, 1], S.X: mid[:, 0],
                             S.Y: mid[:, 1], S.KIND: S.KIND_DISK})
    return disks, contacts


#: the tracer's per-load record of planted_scene's load (score_frame(load_traces=...))
PLANTED_SPLIT = [{"load": 0, "A+": 0.5, "A-": 0.5, "tension": False}]


def planted_scene(theta=55.0, chain_theta=None, length=12.0, chain_reach=10.0):
    """A load on the top row, rays at +-theta, chains of grains planted along +-chain_theta.

    Chains are the grains whose centres lie within 0.45 d of the planted line, in
    order along it: a zigzag of touching and nearly touching grains, as real
    chains are, never the predicted polyline itself.
    """
    disks, contacts = lattice()
    xy = disks[[S.X, S.Y]].to_numpy()
    top = int(np.argmin(np.abs(xy[:, 0] - 240.0) + 1e3 * (xy[:, 1] > D)))
    p = xy[top] - [0.0, D / 2]
    loads = pd.DataFrame({S.LOAD: [0], S.X: [p[0]], S.Y: [p[1]], S.FX: [0.0], S.FY: [1.0],
                          S.DISK: [top]})
    curves = curves_df({(0, "+"): ray(p, theta, length * D, D / 2),
                        (0, "-"): ray(p, -theta, length * D, D / 2)}, disks)
    ct = theta if chain_theta is None else chain_theta
    chains = {}
    for cid, sign in enumerate((1.0, -1.0)):
        u = np.array([math.sin(math.radians(sign * ct)), math.cos(math.radians(sign * ct))])
        rel = xy - p
        s = rel @ u
        off = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
        sel = np.flatnonzero((off <= 0.45 * D) & (s > 0) & (s <= chain_reach * D))
        sel = sel[np.argsort(s[sel])]
        if top not in sel:
            sel = np.concatenate([[top], sel])
        chains[cid] = (0, xy[sel], sel)
    return curves, chains_df(chains), disks, contacts, loads
