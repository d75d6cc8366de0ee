"""Polylines: checks, resampling, cuts to reach, Frechet distance, direction error and Jaccard."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

# Gaps in coverage shorter than this fraction of the width are round-off, not separation.
_GAP_TOL = 1e-9


def _polyline(p: Any, name: str = "polyline") -> np.ndarray:
    """(M, 2) float64 copy with consecutive duplicate points removed; M >= 1."""
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name}: expected an (M, 2) array of x, y points, got shape {a.shape}")
    if len(a) == 0:
        raise ValueError(f"{name}: has no points")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: has non-finite coordinates")
    return a[_distinct(a)]


def _distinct(a: np.ndarray) -> np.ndarray:
    """(M,) mask dropping points within round-off of the previous one.

    Segments shorter than 1e-12 of the coordinate scale carry no length worth
    measuring and would make the interval algebra divide by ~0.
    """
    keep = np.ones(len(a), dtype=bool)
    if len(a) < 2:
        return keep
    tol = 1e-12 * max(1.0, float(np.max(np.abs(a))))
    keep[1:] = np.any(np.abs(np.diff(a, axis=0)) > tol, axis=1)
    return keep


def _arclength(a: np.ndarray) -> np.ndarray:
    """(M,) cumulative arc length, 0 at the first point."""
    seg = np.hypot(*np.diff(a, axis=0).T) if len(a) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def polyline_length(polyline: Any) -> float:
    """Arc length (px) of an (M, 2) polyline."""
    return float(_arclength(_polyline(polyline))[-1])


def _point_at(a: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` (px, clipped to the curve) along polyline ``a``."""
    cum = _arclength(a)
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, cum[-1])
    if len(a) == 1:
        return np.repeat(a, len(np.atleast_1d(s)), axis=0)
    return np.column_stack([np.interp(s, cum, a[:, 0]), np.interp(s, cum, a[:, 1])])


def resample(polyline: Any, step: float) -> np.ndarray:
    """Evenly spaced points along a polyline, starting at its first point.

    Parameters
    ----------
    polyline : (M, 2) array
        x, y points in px, in order from the load point.
    step : float
        Spacing along the arc, px (> 0).

    Returns
    -------
    (K, 2) float64 array: the points at arc length 0, step, 2 step, ... and the
    last point of the polyline (so the final spacing is in (0, step]). A
    polyline of zero length gives its single point.
    """
    if not step > 0:
        raise ValueError(f"resample: step must be positive, got {step!r}")
    return _resample(_polyline(polyline), step)


def _resample(a: np.ndarray, step: float) -> np.ndarray:
    """:func:`resample` of a clean polyline (as :func:`_polyline` returns one)."""
    total = _arclength(a)[-1]
    if total == 0:
        return a[:1].copy()
    n = int(math.floor(total / step * (1 + 1e-12)))
    s = np.arange(n + 1) * step
    s = s[s < total * (1 - 1e-12)]
    out = _point_at(a, np.append(s, total))
    out[-1] = a[-1]
    return out


def cut_to_reach(pred: Any, obs: Any, *, margin: float) -> np.ndarray:
    """The prediction up to where it first leaves the observed chain's reach.

    The reach is ``R = max |obs - pred[0]|``, the farthest the chain gets from the
    prediction's start (the load point); the prediction is cut where it first
    gets farther than ``R + margin`` px from its start (the whole curve if it
    never does). Radial, not arc length: a chain zigzagging along a straight
    characteristic has a longer arc than its reach, and a cut by arc length would
    leave a correct ray sticking out past the chain's end.

    Parameters
    ----------
    pred, obs : (M, 2), (N, 2) arrays, px
    margin : float, px (>= 0)

    Returns
    -------
    (K, 2) array: a prefix of ``pred``, its last point on the circle of radius
    R + margin about ``pred[0]`` when it was cut.
    """
    return _cut(_polyline(pred, "pred"), _polyline(obs, "obs"), margin)


def _cut(p: np.ndarray, o: np.ndarray, margin: float) -> np.ndarray:
    """:func:`cut_to_reach` of clean polylines."""
    origin = p[0]
    limit = float(np.max(np.hypot(*(o - origin).T))) + margin
    dist = np.hypot(*(p - origin).T)
    out = np.flatnonzero(dist > limit)
    if len(out) == 0:
        return p
    k = int(out[0])
    a, b = p[k - 1] - origin, p[k] - origin
    u = b - a
    # |a + t u| = limit has one root in (0, 1]: a is inside the circle, b outside
    uu, au, aa = float(u @ u), float(a @ u), float(a @ a)
    t = (-au + math.sqrt(max(au * au - uu * (aa - limit * limit), 0.0))) / uu
    cut = origin + a + min(max(t, 0.0), 1.0) * u
    return np.vstack([p[:k], cut]) if np.any(cut != p[k - 1]) else p[:k]


# --------------------------------------------------------------------------------
# Frechet, direction, Jaccard
# --------------------------------------------------------------------------------

def frechet(pred: Any, obs: Any) -> float:
    """Discrete Frechet distance (px) between two point sequences.

    The coupling distance of Eiter and Mannila (1994) over the given vertices, in
    order (resample first for a distance close to the continuous one: it is
    within half the spacing of it). Symmetric, >= the discrete Hausdorff
    distance of the two point sets, and 0 only for identical sequences (after
    consecutive duplicates are dropped).
    """
    return _frechet(_polyline(pred, "pred"), _polyline(obs, "obs"))


def _frechet(p: np.ndarray, o: np.ndarray) -> float:
    """:func:`frechet` of clean point sequences."""
    return _frechet_many([(p, o)])[0]


#: :func:`_frechet_many` sweeps at most this many table cells (float64) at a time
FRECHET_BATCH_CELLS = 1 << 20


def _frechet_many(pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
    """:func:`_frechet` of each (p, o) of ``pairs``, several tables in one sweep.

    The pairs' anti-diagonal tables are stacked (padded with inf) and swept together: a
    cell depends only on cells of its own table, so each value is the one a sweep of its
    own gives (min and max are exact), at one sweep's per-diagonal cost for the batch."""
    out = [0.0] * len(pairs)
    sizes = [(len(p) + len(o) - 1, min(len(p), len(o))) for p, o in pairs]
    order = sorted(range(len(pairs)), key=lambda i: sizes[i])
    start = 0
    while start < len(order):
        stop = start + 1   # similar sizes together: little padding
        while (stop < len(order) and (stop + 1 - start) * (sizes[order[stop]][0] + 1)
               * (sizes[order[stop]][1] + 1) <= FRECHET_BATCH_CELLS):
            stop += 1
        batch = order[start:stop]
        for i, v in zip(batch, _frechet_batch([pairs[i] for i in batch])):
            out[i] = v
        start = stop
    return out


def _frechet_batch(pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
    """The sweep of :func:`_frechet_many` over one batch of tables."""
    tables = []
    for p, o in pairs:
        if len(p) < len(o):
            p, o = o, p  # the sweep's vectors run along the shorter curve; the value is symmetric
        n, m = len(p), len(o)
        d = np.hypot(p[:, None, 0] - o[None, :, 0], p[:, None, 1] - o[None, :, 1])
        # sweep the anti-diagonals k = i + j of the coupling table; a diagonal is stored
        # by j (the shorter curve's index), so cell (i, j) needs (i-1, j) = prev[j],
        # (i, j-1) = prev[j-1] and (i-1, j-1) = prev2[j-1], inf outside the table
        k = np.arange(n + m - 1)[:, None]
        j = np.arange(m)[None, :]
        i = k - j
        tables.append(np.where((i >= 0) & (i < n), d[np.clip(i, 0, n - 1), j], np.inf))
    K = max(t.shape[0] for t in tables)
    M = max(t.shape[1] for t in tables)
    skew = np.full((K, len(pairs), M), np.inf)
    for b, t in enumerate(tables):
        skew[:t.shape[0], b, :t.shape[1]] = t
    # each diagonal sits in a buffer of M + 1 whose slot 0 stays inf, so diagonal[j - 1] is
    # buffer[:-1] with no copy; three buffers take turns, their views made once
    bufs = [np.full((len(pairs), M + 1), np.inf) for _ in range(3)]
    head = [b[:, 1:] for b in bufs]
    tail = [b[:, :-1] for b in bufs]
    p2, p1, c = 0, 1, 2
    bufs[p1][:, 1] = skew[0, :, 0]
    # a table's value is its last cell: diagonal n + m - 2, column m - 1 (buffer slot m)
    last: dict[int, list[int]] = {}
    for b, t in enumerate(tables):
        last.setdefault(t.shape[0] - 1, []).append(b)
    res = [0.0] * len(pairs)
    for b in last.get(0, []):
        res[b] = float(bufs[p1][b, tables[b].shape[1]])
    for kk in range(1, K):
        out = head[c]
        np.minimum(head[p1], tail[p1], out=out)
        np.minimum(out, tail[p2], out=out)
        np.maximum(out, skew[kk], out=out)
        p2, p1, c = p1, c, p2
        for b in last.get(kk, []):
            res[b] = float(bufs[p1][b, tables[b].shape[1]])
    return res


def _initial_direction(a: np.ndarray, length: float) -> np.ndarray | None:
    end = _point_at(a, np.array([length]))[0]
    v = end - a[0]
    nv = float(np.hypot(*v))
    return v / nv if nv > 0 else None


def direction_error(pred: Any, obs: Any, *, length: float) -> float:
    """Angle (degrees, in [0, 180]) between the initial directions of two curves.

    The initial direction of a curve is the chord from its first point to its
    point at arc length ``L = min(length, L_pred, L_obs)`` px, the same span on
    both curves (a short chain is not compared with a longer stretch of the
    ray). NaN when either curve has zero length or a chord of zero length.
    """
    if not length > 0:
        raise ValueError(f"direction_error: length must be positive, got {length!r}")
    return _direction(_polyline(pred, "pred"), _polyline(obs, "obs"), length)


def _direction(p: np.ndarray, o: np.ndarray, length: float) -> float:
    """:func:`direction_error` of clean polylines."""
    span = min(length, _arclength(p)[-1], _arclength(o)[-1])
    if span <= 0:
        return float("nan")
    u, v = _initial_direction(p, span), _initial_direction(o, span)
    if u is None or v is None:
        return float("nan")
    c = float(np.clip(np.dot(u, v), -1.0, 1.0))
    s = float(u[0] * v[1] - u[1] * v[0])
    return float(np.degrees(abs(math.atan2(s, c))))


def jaccard(a: Iterable, b: Iterable) -> float:
    """Jaccard index |a & b| / |a | b| of two grain-id sets, in [0, 1].

    Negative ids (points outside any grain, walls) are ignored. NaN when both
    sets are empty (nothing to compare).
    """
    sa = {int(g) for g in a if int(g) >= 0}
    sb = {int(g) for g in b if int(g) >= 0}
    union = sa | sb
    if not union:
        return float("nan")
    return len(sa & sb) / len(union)
