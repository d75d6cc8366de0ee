"""Persistent disk ids across the frames of a time series (nearest-neighbour linking)."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from photoelastic import schema

log = logging.getLogger(__name__)

#: a new disk with a departed one within this many times the reach is a disk that moved too
#: far to be linked (said, so the user can raise the reach), not a new disk
JUMP = 3.0


def link(prev: pd.DataFrame, cur: pd.DataFrame, *, max_displacement: float = 0.5,
         next_id: int | None = None) -> np.ndarray:
    """Track ids for ``cur`` continuing those of ``prev``.

    Parameters
    ----------
    prev : disks of the previous frame with columns x, y, r, track.
    cur : disks of this frame with columns x, y, r.
    max_displacement : largest centre displacement between frames for a link, in units of
        the disk radius (of the disk in ``prev``).
    next_id : the first id a new track may take: one above every id the series has used
        (a disk that left in an earlier frame keeps its id to itself). Default: one above
        every id in ``prev``.

    Returns
    -------
    (len(cur),) int array: the linked disk's track id, or a new id (from ``next_id``) for
    a disk that has no partner. Links are one-to-one and
    minimise the total displacement among the candidate pairs.
    """
    return _link(prev, cur, max_displacement=max_displacement, next_id=next_id)[0]


def _link(prev, cur, *, max_displacement, next_id):
    """:func:`link`, and which of ``cur``'s disks got a new id as a jump (said once)."""
    n = len(cur)
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0, bool)
    prev_tracks = prev[schema.TRACK].to_numpy(dtype=int) if len(prev) else np.zeros(0, int)
    seen = int(prev_tracks.max()) + 1 if len(prev_tracks) else 0
    next_id = max(seen, int(next_id)) if next_id is not None else seen
    out = np.full(n, -1, dtype=int)
    if len(prev):
        pp = prev[[schema.X, schema.Y]].to_numpy(float)
        cp = cur[[schema.X, schema.Y]].to_numpy(float)
        reach = max_displacement * prev[schema.R].to_numpy(float)
        tree = cKDTree(cp)
        rows, cols, cost = [], [], []
        for a, (pt, rmax) in enumerate(zip(pp, reach)):
            for b in tree.query_ball_point(pt, rmax):
                rows.append(a)
                cols.append(b)
                cost.append(float(np.hypot(*(cp[b] - pt))))
        if rows:
            ua, ra = np.unique(rows, return_inverse=True)
            ub, cb = np.unique(cols, return_inverse=True)
            big = 1e9
            m = np.full((len(ua), len(ub)), big)
            m[ra, cb] = cost
            ia, ib = linear_sum_assignment(m)
            ok = m[ia, ib] < big
            out[ub[ib[ok]]] = prev_tracks[ua[ia[ok]]]
    new = out < 0
    jumped = np.zeros(n, bool)
    if len(prev) and new.any():
        jumped[np.flatnonzero(new)] = _warn_jumps(prev, cur, out, new, max_displacement)
    out[new] = np.arange(next_id, next_id + int(new.sum()))
    return out, jumped


def _warn_jumps(prev, cur, out, new, max_displacement):
    """Warn when a disk left without a link has a new disk within JUMP x the reach: it
    most likely moved more than ``max_displacement`` and got a new track id. Returns which
    of the new disks (``new``'s True entries, in order) are such jumps."""
    gone = ~np.isin(prev[schema.TRACK].to_numpy(dtype=int), out[~new])
    if not gone.any():
        return np.zeros(int(new.sum()), bool)
    pp = prev[[schema.X, schema.Y]].to_numpy(float)[gone]
    reach = max_displacement * prev[schema.R].to_numpy(float)[gone]
    d, k = cKDTree(pp).query(cur[[schema.X, schema.Y]].to_numpy(float)[new])
    jump = d <= JUMP * reach[np.minimum(k, len(reach) - 1)]
    if jump.any():
        r = prev[schema.R].to_numpy(float)[gone][k[jump]]
        log.warning("tracking: %d disk(s) moved %.1f-%.1f radii since the previous frame, more "
                    "than run.max_displacement = %g: they get new track ids (raise "
                    "run.max_displacement to follow them)", int(jump.sum()),
                    float((d[jump] / r).min()), float((d[jump] / r).max()), max_displacement)
    return jump


#: frames a disk may be missed and still keep its id (link_series)
MEMORY = 3


def link_series(prev: pd.DataFrame, lost: pd.DataFrame | None, cur: pd.DataFrame, *,
                max_displacement: float = 0.5, next_id: int | None = None
                ) -> tuple[np.ndarray, pd.DataFrame]:
    """Track ids for ``cur`` (:func:`link`) from the previous frame's disks and the disks
    ``lost`` before it (missed in up to ``MEMORY`` frames: bridged), and the disks not linked
    (the next frame's ``lost``, with their ``age``, the frames since they were last seen).

    ``prev`` and ``lost``: columns x, y, r, track (lost also age); the reach is
    ``max_displacement`` radii for all (a bridged disk is sought where it was last seen). A
    new track of a disk not cut by the frame's border (``cur``'s border column) is a warning.
    """
    cols = [schema.X, schema.Y, schema.R, schema.TRACK]
    both = prev[cols]
    if lost is not None and len(lost):
        keep = lost[~lost[schema.TRACK].isin(prev[schema.TRACK])]
        both = pd.concat([both, keep[cols]], ignore_index=True)
    tracks, jumped = _link(both, cur, max_displacement=max_displacement, next_id=next_id)
    gone = prev[~prev[schema.TRACK].isin(tracks)][cols].assign(age=1)
    if lost is not None and len(lost):
        old = lost[~lost[schema.TRACK].isin(tracks) & ~lost[schema.TRACK].isin(prev[schema.TRACK])]
        old = old[cols + ["age"]].assign(age=old["age"] + 1)
        gone = pd.concat([gone, old[old["age"] <= MEMORY]], ignore_index=True)
    seen = set(both[schema.TRACK].tolist())
    fresh = np.array([t not in seen for t in tracks], dtype=bool)
    inner = ~cur[schema.BORDER].to_numpy(bool) if schema.BORDER in cur else np.ones(len(cur), bool)
    inner &= ~jumped                                  # a jump was said once already
    if (fresh & inner).any():
        log.warning("tracking: %d new track(s) away from the frame's border (a disk missed for "
                    "more than %d frames, or found for the first time)", int((fresh & inner).sum()),
                    MEMORY)
    return tracks, gone.reset_index(drop=True)
