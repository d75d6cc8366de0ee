"""Detections against the ground truth of a scene: the matching the tests and benchmarks share.

Matching is by nearest neighbour, never by order: a detection matches the truth disk whose
centre is nearest, within half that disk's radius, each detection at most once (closest pairs
first).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import schema

__all__ = ["match_disks", "planted_chains", "planted_jaccards", "truth_disks"]


def truth_disks(folder) -> pd.DataFrame:
    """A scene's truth disks (``truth/disks.csv``) with ``border`` and ``visible`` always there.

    Parameters
    ----------
    folder : the scene folder (or its ``truth`` folder).

    Returns
    -------
    DataFrame ``id, x, y, r`` (+ the optional columns written), ``border`` bool (cut by the
    frame border) and ``visible`` float (visible area fraction): a file without them had
    every disk whole and visible (False, 1.0). Findable disks:
    ``synthetic_images.visibility.findable(df.visible)``.
    """
    folder = Path(folder)
    if (folder / schema.TRUTH_DIR).is_dir():
        folder = folder / schema.TRUTH_DIR
    d = pd.read_csv(folder / schema.DISKS_FILE)
    if schema.BORDER not in d:
        d[schema.BORDER] = False
    if "visible" not in d:
        d["visible"] = 1.0
    d[schema.BORDER] = d[schema.BORDER].astype(bool)
    return d


def match_disks(det: pd.DataFrame, xs, ys, rs) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest-neighbour match of detections to truth disks.

    Parameters
    ----------
    det : DataFrame with ``x, y`` (px), the detections.
    xs, ys, rs : (N,) truth centres and radii, px.

    Returns
    -------
    (ti, di): int arrays of equal length, truth row ``ti[k]`` matched to detection row
    ``di[k]`` (positions, not ids); pairs within 0.5 r of the truth radius only.
    """
    xs, ys, rs = (np.asarray(v, float) for v in (xs, ys, rs))
    if len(det) == 0 or len(xs) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    # every pair within 0.5 r, closest first, each truth and detection used once (a
    # truth's nearest detection may be taken by another truth while a second one within
    # reach is free)
    tree = cKDTree(det[[schema.X, schema.Y]].to_numpy(float))
    cand = tree.query_ball_point(np.c_[xs, ys], 0.5 * rs)
    pt = np.array([k for k, js in enumerate(cand) for _ in js], int)
    pd_ = np.array([j for js in cand for j in js], int)
    if not len(pt):
        return np.zeros(0, int), np.zeros(0, int)
    dxy = det[[schema.X, schema.Y]].to_numpy(float)[pd_] - np.c_[xs, ys][pt]
    dist = np.hypot(dxy[:, 0], dxy[:, 1])
    keep = dist < 0.5 * rs[pt]
    pt, pd_, dist = pt[keep], pd_[keep], dist[keep]
    used_t, used_d, ti, di = set(), set(), [], []
    for q in np.lexsort((pd_, pt, dist)):
        if pt[q] not in used_t and pd_[q] not in used_d:
            used_t.add(int(pt[q]))
            used_d.add(int(pd_[q]))
            ti.append(int(pt[q]))
            di.append(int(pd_[q]))
    return np.array(ti, int), np.array(di, int)


def _truth_rows(packing, det: pd.DataFrame) -> dict[int, int]:
    """{truth disk row: matched detection row} (positions) by :func:`match_disks`."""
    t = packing.disks
    ti, di = match_disks(det, t[schema.X], t[schema.Y], t[schema.R])
    return dict(zip(ti.tolist(), di.tolist()))


def planted_jaccards(packing, det: pd.DataFrame, chains: pd.DataFrame,
                     min_grains: int = 3) -> list[float]:
    """Best grain Jaccard of each planted chain with an extracted chain.

    Parameters
    ----------
    packing : the scene's Packing (``info["chain_members"]``: truth disk ids per chain).
    det : detected disks (``id, x, y``); matched to truth with :func:`match_disks`.
    chains : extracted chains (``chain, disk``, detected ids).
    min_grains : planted chains shorter than this are left out (the extractor's minimum).

    Returns
    -------
    One value in [0, 1] per planted chain of >= ``min_grains`` grains; an undetected truth
    grain never matches.
    """
    rows = _truth_rows(packing, det)
    to_det = {m: int(det[schema.ID].iloc[q]) for m, q in rows.items()}
    out = []
    for members in packing.info["chain_members"]:
        if len(members) < min_grains:
            continue
        truth = {to_det.get(m, -1 - m) for m in members}
        out.append(max((len(truth & set(g[schema.DISK])) / len(truth | set(g[schema.DISK]))
                        for _, g in chains.groupby(schema.CHAIN)), default=0.0))
    return out


def planted_chains(packing, det: pd.DataFrame) -> pd.DataFrame:
    """The planted chains as an extractor that recovered them exactly would give them.

    Parameters
    ----------
    packing : the scene's Packing (``info["chain_members"]``: truth disk ids per chain,
        from the load disk).
    det : detected disks (``id, x, y``); matched to truth with :func:`match_disks`.

    Returns
    -------
    DataFrame chain, order, disk, x, y, load, branch (``photoelastic.chains`` output
    columns; detected ids and centres, load 0, branch "+" for even chains and "-" for
    odd ones); an undetected truth grain is left out. Scored against the prediction
    (``score.score_frame``) it gives the F1 of the planted chains themselves: the ceiling
    of chains planted along the prediction, and on a control the F1 a correct extractor
    gets.
    """
    to_det = _truth_rows(packing, det)
    rows = []
    for k, members in enumerate(packing.info["chain_members"]):
        found = [to_det[m] for m in members if m in to_det]
        for order, q in enumerate(found):
            row = det.iloc[q]
            rows.append((k, order, int(row[schema.ID]), float(row[schema.X]),
                         float(row[schema.Y]), 0,
                         (schema.BRANCH_PLUS, schema.BRANCH_MINUS)[k % 2]))
    cols = (*schema.CHAIN_COLUMNS, schema.LOAD, schema.BRANCH)
    return pd.DataFrame(rows, columns=list(cols))


def normal_tangential(packing) -> tuple[np.ndarray, np.ndarray]:
    """(fn, ft) of every truth contact in the forces stage's convention: fn >= 0 pressing, ft
    along (-uy, ux), u the unit vector from disk i's centre to the contact point."""
    d = packing.disks.set_index(schema.ID)
    c = packing.contacts
    xy = [schema.X, schema.Y]
    u = c[xy].to_numpy(float) - d.loc[c[schema.I], xy].to_numpy(float)
    u /= np.hypot(u[:, 0], u[:, 1])[:, None]
    f = c[[schema.FX, schema.FY]].to_numpy(float)
    return -(f * u).sum(1), (f * np.column_stack([-u[:, 1], u[:, 0]])).sum(1)
