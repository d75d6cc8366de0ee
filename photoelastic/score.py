"""Scoring predicted characteristic curves against observed force chains.

Geometry first (pure functions on (M, 2) polylines in px), then the frame-level
comparison that pairs predicted rays with observed chains, then the null
predictors' scores, skill and the score.json content. Definitions, choices and
their reasons are in docs/scoring.md; in short:

- buffer matching is exact on the polylines (no sampling): the part of a curve
  within ``width`` of the other is the union of its intersections with the
  capsules (segment dilated by ``width``) of the other's segments;
- a predicted ray is cut to the observed chain's reach before the pair metrics:
  where it first gets farther from the load point than the chain ever does,
  plus ``reach * d`` (default half a diameter: the rim of the last grain), so a
  correct ray is not punished because the chain faded, while a wrong ray keeps
  all of the length it is compared over;
- rays and chains of one load are paired by ``linear_sum_assignment`` on
  ``1 - mean_w F1_w``; every unmatched ray or chain counts as one item with
  precision = recall = F1 = Jaccard = 0 in the frame means.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from . import schema as S
from .nulls import NULL_KINDS, null_curves, null_rays

log = logging.getLogger(__name__)

__all__ = [
    "resample", "buffer_scores", "frechet", "direction_error", "coherence_depth", "jaccard",
    "compare", "null_curves", "score_frame", "aggregate", "flatten", "skill", "width_key",
    "polyline_length", "cut_to_reach", "NULL_KINDS",
]

# Gaps in coverage shorter than this fraction of the width are round-off, not separation.
_GAP_TOL = 1e-9


# --------------------------------------------------------------------------------
# polylines
# --------------------------------------------------------------------------------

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
# exact buffer coverage
# --------------------------------------------------------------------------------

def _linear_in(g0: np.ndarray, g1: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray):
    """Interval of t with lo <= g0 + t g1 <= hi (elementwise); empty gives (inf, -inf)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1 = (lo - g0) / g1
        t2 = (hi - g0) / g1
    a = np.minimum(t1, t2)
    b = np.maximum(t1, t2)
    flat = g1 == 0
    inside = (g0 >= lo) & (g0 <= hi)
    a = np.where(flat, np.where(inside, -np.inf, np.inf), a)
    b = np.where(flat, np.where(inside, np.inf, -np.inf), b)
    return a, b


def _disk_in(f: np.ndarray, d: np.ndarray, dd: np.ndarray, width: float):
    """Interval of t with |f + t d| <= width; f, d (..., 2), dd = d.d > 0."""
    b = 2.0 * np.sum(f * d, axis=-1)
    c = np.sum(f * f, axis=-1) - width * width
    disc = b * b - 4.0 * dd * c
    root = np.sqrt(np.maximum(disc, 0.0))
    lo = np.where(disc >= 0, (-b - root) / (2.0 * dd), np.inf)
    hi = np.where(disc >= 0, (-b + root) / (2.0 * dd), -np.inf)
    return lo, hi


# Below this many segment pairs every pair is tried; above, a k-d tree prunes them.
_DENSE_PAIRS = 20000


def _candidate_pairs(a: np.ndarray, b: np.ndarray, width: float):
    """Indices (k, m) of a's segment k and b's segment m that may come within ``width``."""
    na, nb = len(a) - 1, max(len(b) - 1, 1)
    if na * nb <= _DENSE_PAIRS:
        k, m = np.divmod(np.arange(na * nb), nb)
        return k, m
    bs = b if len(b) > 1 else np.vstack([b, b])
    mid_a, mid_b = (a[1:] + a[:-1]) / 2, (bs[1:] + bs[:-1]) / 2
    half_a = np.hypot(*np.diff(a, axis=0).T) / 2
    half_b = np.hypot(*np.diff(bs, axis=0).T) / 2
    # two segments within width have midpoints within width + both half-lengths
    hits = cKDTree(mid_b).query_ball_point(mid_a, width + half_a + half_b.max())
    k = np.repeat(np.arange(na), [len(h) for h in hits])
    m = np.fromiter((j for h in hits for j in h), dtype=np.intp, count=len(k))
    return k, m


def _coverage(a: np.ndarray, b: np.ndarray, widths: np.ndarray):
    """Parts of a's segments within each width of polyline b, as intervals.

    All widths in one pass: the scorer asks for two or more per curve pair, and the cost
    of a pass is mostly per call, not per segment pair.

    Returns
    -------
    wi, row, lo, hi : (K,) arrays, sorted by (wi, row, lo)
        For width ``widths[wi]``, segment ``row`` of a, parametrised by t in [0, 1], has
        [lo, hi] inside the capsule (segment dilated by the width) of one of b's
        segments; only non-empty intervals are listed.
    seglen : (n_seg_a,) segment lengths of a, px.
    """
    k, m = _candidate_pairs(a, b, float(np.max(widths)))
    nw, npair = len(widths), len(k)
    w = np.repeat(widths, npair)
    wi = np.repeat(np.arange(nw), npair)
    k, m = np.tile(k, nw), np.tile(m, nw)
    p0 = a[:-1][k]
    d = (a[1:] - a[:-1])[k]
    dd = np.sum(d * d, axis=-1)
    bs = b if len(b) > 1 else np.vstack([b, b])
    A = bs[:-1][m]
    B = bs[1:][m]
    u = B - A
    L = np.hypot(u[..., 0], u[..., 1])
    safe = np.where(L > 0, L, 1.0)
    ux, uy = u[..., 0] / safe, u[..., 1] / safe
    f = p0 - A
    s0 = f[..., 0] * ux + f[..., 1] * uy
    s1 = d[..., 0] * ux + d[..., 1] * uy
    q0 = -f[..., 0] * uy + f[..., 1] * ux
    q1 = -d[..., 0] * uy + d[..., 1] * ux
    sa, sb = _linear_in(s0, s1, 0.0, L)
    qa, qb = _linear_in(q0, q1, -w, w)
    slab_lo = np.maximum(sa, qa)
    slab_hi = np.minimum(sb, qb)
    slab_hi = np.where(L > 0, slab_hi, -np.inf)  # a point segment is covered by its disk
    da_lo, da_hi = _disk_in(f, d, dd, w)
    db_lo, db_hi = _disk_in(p0 - B, d, dd, w)
    los, his = [], []
    for lo_k, hi_k in ((slab_lo, slab_hi), (da_lo, da_hi), (db_lo, db_hi)):
        lo_c, hi_c = np.maximum(lo_k, 0.0), np.minimum(hi_k, 1.0)
        empty = lo_c > hi_c
        los.append(np.where(empty, np.inf, lo_c))
        his.append(np.where(empty, -np.inf, hi_c))
    # the capsule is convex, so its chord is the hull of the three pieces' chords
    lo = np.minimum.reduce(los)
    hi = np.maximum.reduce(his)
    keep = lo <= hi
    wi, row, lo, hi = wi[keep], k[keep], lo[keep], hi[keep]
    order = np.lexsort((lo, row, wi))
    return (wi[order], row[order], lo[order], hi[order],
            np.sqrt(np.sum(np.diff(a, axis=0) ** 2, axis=1)))


def _point_dist(p: np.ndarray, b: np.ndarray) -> float:
    """Distance (px) from point p (2,) to polyline b."""
    if len(b) == 1:
        return float(np.hypot(*(p - b[0])))
    A, B = b[:-1], b[1:]
    u = B - A
    uu = np.sum(u * u, axis=1)
    t = np.clip(np.sum((p - A) * u, axis=1) / np.where(uu > 0, uu, 1.0), 0.0, 1.0)
    q = A + t[:, None] * u
    return float(np.min(np.hypot(*(p - q).T)))


def _covered_fractions(a: np.ndarray, b: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(W,) fraction of a's arc length within each width of b (a point curve: 1 or 0)."""
    if len(a) == 1:
        return (_point_dist(a[0], b) <= widths).astype(np.float64)
    wi, row, lo, hi, seglen = _coverage(a, b, widths)
    out = np.zeros(len(widths))
    cut = np.searchsorted(wi, np.arange(len(widths) + 1))
    for j in range(len(widths)):
        r, l0, h0 = (v[cut[j]:cut[j + 1]] for v in (row, lo, hi))
        if len(r) == 0:
            continue
        # offsetting row r's t values by 2r makes one running max serve every row:
        # a row's values all exceed the previous rows', so nothing leaks across rows
        lo2, hi2 = l0 + 2.0 * r, h0 + 2.0 * r
        prev = np.concatenate([[-np.inf], np.maximum.accumulate(hi2)[:-1]])
        gain = np.maximum(hi2 - np.maximum(lo2, prev), 0.0)
        measure = np.bincount(r, weights=gain, minlength=len(seglen))
        out[j] = np.clip(np.sum(np.minimum(measure, 1.0) * seglen) / np.sum(seglen), 0.0, 1.0)
    return out


def _covered_prefixes(a: np.ndarray, b: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(W,) arc length (px) along a from its start until a first leaves b's buffer of each
    width."""
    if len(a) == 1:
        return np.zeros(len(widths))
    wi, row, lo, hi, seglen = _coverage(a, b, widths)
    nseg = len(seglen)
    bounds = np.searchsorted(wi * nseg + row, np.arange(len(widths) * nseg + 1))
    out = np.zeros(len(widths))
    for j, width in enumerate(widths):
        done = 0.0
        for k in range(nseg):
            eps = _GAP_TOL * width / seglen[k]
            cur = 0.0
            g = j * nseg + k
            for l0, h0 in zip(lo[bounds[g]:bounds[g + 1]], hi[bounds[g]:bounds[g + 1]]):
                if l0 > cur + eps:
                    break
                cur = max(cur, h0)
            if cur < 1.0 - eps:
                done += cur * seglen[k]
                break
            done += seglen[k]
        out[j] = done
    return out


def _buffers(p: np.ndarray, o: np.ndarray, widths: np.ndarray) -> list[dict]:
    """:func:`buffer_scores` of two clean polylines at each width (px)."""
    precision = _covered_fractions(p, o, widths)
    recall = _covered_fractions(o, p, widths)
    lp, lo = float(_arclength(p)[-1]), float(_arclength(o)[-1])
    out = []
    for pr, rc in zip(precision.tolist(), recall.tolist()):
        tot = pr + rc
        out.append({"precision": pr, "recall": rc, "f1": 2.0 * pr * rc / tot if tot > 0 else 0.0,
                    "length_pred": lp, "length_obs": lo})
    return out


def buffer_scores(pred: Any, obs: Any, *, width: float) -> dict:
    """Buffer-matched precision, recall and F1 of a predicted curve against an observed one.

    Parameters
    ----------
    pred, obs : (M, 2), (N, 2) arrays
        Polylines in px. Lengths are measured exactly on the polylines (no
        sampling). A single-point curve counts as wholly matched when its point
        is within ``width`` of the other curve, else not at all.
    width : float
        Buffer width, px (> 0); a point is matched when its distance to the other
        curve is <= width.

    Returns
    -------
    dict with ``precision`` (fraction of the prediction's length within width of
    the observation), ``recall`` (the converse), ``f1`` (harmonic mean, 0 when
    both are 0), all in [0, 1], and ``length_pred``, ``length_obs`` in px.
    """
    if not width > 0:
        raise ValueError(f"buffer_scores: width must be positive, got {width!r}")
    p, o = _polyline(pred, "pred"), _polyline(obs, "obs")
    return _buffers(p, o, np.array([float(width)]))[0]


def _coherence(p: np.ndarray, o: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """:func:`coherence_depth` of two clean polylines at each width (px)."""
    return np.minimum(_covered_prefixes(p, o, widths), _covered_prefixes(o, p, widths))


def coherence_depth(pred: Any, obs: Any, *, width: float) -> float:
    """Arc length (px) from the start over which the two curves stay within ``width``.

    The depth is ``min(D(pred | obs), D(obs | pred))`` where ``D(a | b)`` is the
    arc length along ``a``, from its first point, until ``a`` first leaves the
    width-buffer of ``b`` (the whole length of ``a`` if it never does). Both
    directions are needed: a ray that loops away and back, or a chain that does,
    separates from the other curve even if the other stays close to it. Exact on
    the polylines; 0 when either start lies farther than ``width`` from the other
    curve, or a curve is a single point.
    """
    if not width > 0:
        raise ValueError(f"coherence_depth: width must be positive, got {width!r}")
    p, o = _polyline(pred, "pred"), _polyline(obs, "obs")
    return float(_coherence(p, o, np.array([float(width)]))[0])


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
    ok = (i >= 0) & (i < n)
    skew = np.where(ok, d[np.clip(i, 0, n - 1), j], np.inf)
    # each diagonal sits in a buffer of m + 1 whose slot 0 stays inf, so diagonal[j - 1]
    # is buffer[:-1] with no copy; three buffers take turns (the sweep allocates nothing)
    prev2, prev, cur = (np.full(m + 1, np.inf) for _ in range(3))
    prev[1] = d[0, 0]
    for kk in range(1, n + m - 1):
        out = cur[1:]
        np.minimum(prev[1:], prev[:-1], out=out)
        np.minimum(out, prev2[:-1], out=out)
        np.maximum(out, skew[kk], out=out)
        prev2, prev, cur = prev, cur, prev2
    return float(prev[-1])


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


# --------------------------------------------------------------------------------
# frame comparison
# --------------------------------------------------------------------------------

#: an F1 this close to 1 is a perfect score (round-off of the buffer coverage)
PERFECT_TOL = 1e-9


def width_key(width: float) -> str:
    """The key of a buffer width (disk diameters) in score dicts: 0.5 -> "0.5", 1.0 -> "1"."""
    return f"{float(width):g}"


def _checked_widths(widths, who: str) -> list[float]:
    """Widths as floats: positive, and each with its own key in the score dicts."""
    widths = [float(w) for w in widths]
    if not widths or any(not w > 0 for w in widths):
        raise ValueError(f"{who}: widths must be positive, got {widths!r}")
    keys = [width_key(w) for w in widths]
    if len(set(keys)) < len(keys):
        raise ValueError(f"{who}: widths {widths!r} share the keys {keys}: one would overwrite "
                         "another's scores")
    return widths


def skill(f1: float | None, f1_null: float | None) -> float | None:
    """Skill (F1 - F1_null) / (1 - F1_null): 1 perfect, 0 no better than the null.

    None when either score is missing or the null is perfect (F1_null = 1 to within
    ``PERFECT_TOL``: a ray cut at its chain's reach ends on the buffer's edge when the cut
    margin equals the width, and its coverage then falls short of 1 by round-off, which
    would divide by ~1e-16).
    """
    if f1 is None or f1_null is None or not np.isfinite(f1) or not np.isfinite(f1_null):
        return None
    if f1_null >= 1.0 - PERFECT_TOL:
        return None
    return float((f1 - f1_null) / (1.0 - f1_null))


def _dedup(xy: np.ndarray, disk: np.ndarray):
    keep = _distinct(xy)
    return xy[keep], disk[keep]


def _finite_xy(df: pd.DataFrame, what: str) -> np.ndarray:
    xy = df[[S.X, S.Y]].to_numpy(float)
    if not np.all(np.isfinite(xy)):
        raise ValueError(f"{what}: has non-finite x, y")
    return xy


def _groups(keys: list[np.ndarray], order_by: np.ndarray):
    """Row indices of each group of equal keys, sorted within the group by ``order_by``."""
    idx = np.lexsort([order_by] + keys[::-1])
    if len(idx) == 0:
        return []
    change = np.zeros(len(idx), dtype=bool)
    change[0] = True
    for k in keys:
        ks = k[idx]
        change[1:] |= ks[1:] != ks[:-1]
    starts = np.flatnonzero(change)
    return np.split(idx, starts[1:])


def _rays(curves: pd.DataFrame | None) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
    """{(load, branch): (xy (M, 2) px, disk (M,))} ordered by step, duplicates dropped."""
    if curves is None or len(curves) == 0:
        return {}
    for c in (S.LOAD, S.BRANCH, S.STEP, S.X, S.Y):
        if c not in curves.columns:
            raise ValueError(f"curves: missing column {c!r}")
    load = curves[S.LOAD].to_numpy(int)
    branch = curves[S.BRANCH].astype(str).to_numpy(dtype=str)
    xy = _finite_xy(curves, "curves")
    disk = curves[S.DISK].to_numpy(int) if S.DISK in curves.columns else np.full(len(xy), -1)
    out = {}
    for g in _groups([load, branch], curves[S.STEP].to_numpy(float)):
        out[(int(load[g[0]]), str(branch[g[0]]))] = _dedup(xy[g], disk[g])
    return dict(sorted(out.items()))


def _chains(chains: pd.DataFrame | None):
    """{chain: (load or None, xy, disks)} and whether the chains carry their load."""
    if chains is None or len(chains) == 0:
        return {}, False
    for c in (S.CHAIN, S.ORDER, S.X, S.Y):
        if c not in chains.columns:
            raise ValueError(f"chains: missing column {c!r}")
    has_load = S.LOAD in chains.columns and bool(chains[S.LOAD].notna().any())
    cid = chains[S.CHAIN].to_numpy(int)
    xy = _finite_xy(chains, "chains")
    disk = chains[S.DISK].to_numpy(int) if S.DISK in chains.columns else np.full(len(xy), -1)
    loads = chains[S.LOAD].to_numpy(float) if has_load else None
    out = {}
    for g in _groups([cid], chains[S.ORDER].to_numpy(float)):
        load = None
        if has_load:
            v = loads[g[0]]
            load = int(v) if np.isfinite(v) and v >= 0 else None
        out[int(cid[g[0]])] = (load, *_dedup(xy[g], disk[g]))
    return dict(sorted(out.items())), has_load


def _grains_within(xy: np.ndarray, disk: np.ndarray, length: float) -> set[int]:
    cum = _arclength(xy)
    return {int(g) for g in disk[cum <= length + 1e-9] if g >= 0}


def _tidy(a: np.ndarray) -> np.ndarray:
    """``a`` without points within round-off of the previous one (what the public metrics'
    checks drop: a ray cut on a vertex, or a chain prefixed with a load point it starts
    within round-off of, gains such a point)."""
    return a[_distinct(a)]


def _pair_buffer(pred_xy, obs_tidy, d, widths, reach):
    """(cut, tidy cut, {width key: buffer scores}) of a ray and a tidy chain."""
    cut = pred_xy if reach is None else _cut(pred_xy, obs_tidy, reach * d)
    cut_tidy = _tidy(cut)
    buf = _buffers(cut_tidy, obs_tidy, np.asarray(widths, float) * d)
    return cut, cut_tidy, {width_key(w): b for w, b in zip(widths, buf)}


def _pair_metrics(ray, chain, obs_tidy, cut, cut_tidy, buf, d, widths, step,
                  direction_length):
    (p_xy, p_disk), (o_xy, o_disk) = ray, chain
    l_cut = float(_arclength(cut)[-1])
    out = {
        "length_pred_d": float(_arclength(p_xy)[-1]) / d,
        "length_pred_scored_d": l_cut / d,
        "length_obs_d": float(_arclength(o_xy)[-1]) / d,
        "f1": {k: b["f1"] for k, b in buf.items()},
        "precision": {k: b["precision"] for k, b in buf.items()},
        "recall": {k: b["recall"] for k, b in buf.items()},
        "coherence_depth_d": dict(zip(map(width_key, widths), (
            _coherence(cut_tidy, obs_tidy, np.asarray(widths, float) * d) / d).tolist())),
        "frechet_d": _frechet(_tidy(_resample(cut_tidy, step * d)),
                              _tidy(_resample(obs_tidy, step * d))) / d,
        "direction_error_deg": _direction(p_xy, obs_tidy, direction_length * d),
        "jaccard": jaccard(_grains_within(p_xy, p_disk, l_cut), o_disk),
    }
    return out


def _nanmean(vals: Sequence[float]) -> float | None:
    v = [x for x in vals if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def compare(pred_curves: pd.DataFrame, obs_chains: pd.DataFrame, *, diameter: float,
            widths: Sequence[float] = (0.5, 1.0), reach: float | None = 0.5,
            frechet_step: float = 0.1, direction_length: float = 4.0,
            load_points: Mapping[int, Sequence[float]] | None = None) -> dict:
    """Pair predicted rays with observed chains and score them, in disk diameters.

    Parameters
    ----------
    pred_curves : DataFrame
        Curves: load, branch, step, x, y (px), disk; one ray per (load, branch),
        ordered by step from the load point.
    obs_chains : DataFrame
        Chains: chain, order, x, y (px), disk (+ load, branch); one chain per
        ``chain`` id, ordered from the load grain. When a ``load`` column is
        present, a chain competes only for the rays of its load and is prefixed
        with that load's point (so both curves start at the load point); a chain
        with a missing load is left unmatched. Without a ``load`` column every
        chain competes for every ray and nothing is prefixed.
    diameter : float
        Disk diameter d, px: the unit of every length and width.
    widths : sequence of float
        Buffer widths, disk diameters.
    reach : float or None
        Margin (disk diameters) of the cut of each ray to its chain's reach
        before the pair metrics (:func:`cut_to_reach`; None: not cut). See
        docs/scoring.md.
    frechet_step : float
        Resampling step for the discrete Frechet distance, disk diameters (the
        discrete distance is within half a step of the continuous one).
    direction_length : float
        Span of the initial-direction error, disk diameters (3-5 in THEORY 5).
    load_points : mapping load -> (x, y), optional
        Load points (px); default: each load's rays' first point.

    Returns
    -------
    dict: ``empty_rays`` ([load, branch] of single-point rays, which predict
    nothing and are left out: their load's chains then count as unmatched),
    ``empty_chains`` (ids of chains of a single point after the load prefix, which
    observe nothing: listed also among the unmatched chains),
    ``pairs`` (one dict per matched ray and chain: load, branch, chain,
    f1 / precision / recall / coherence_depth_d per width key, frechet_d,
    direction_error_deg, jaccard, lengths in d), ``unmatched_rays``
    ([load, branch]), ``unmatched_chains`` (ids), counts, and the frame values:
    f1, precision, recall per width and jaccard as means over all items (pairs,
    unmatched rays and unmatched chains, the unmatched scoring 0; jaccard None when no
    pair has grain labels);
    coherence_depth_d per width, frechet_d and direction_error_deg as means over
    the pairs (None when there are none).
    """
    if not diameter > 0 or not np.isfinite(diameter):
        raise ValueError(f"compare: diameter must be a positive number of px, got {diameter!r}")
    widths = _checked_widths(widths, "compare")
    chains, has_load = _chains(obs_chains)
    return _compare(_rays(pred_curves), chains, has_load, d=float(diameter), widths=widths,
                    reach=reach, frechet_step=frechet_step, direction_length=direction_length,
                    load_points=load_points)


def _compare(rays: dict, chains: dict, has_load: bool, *, d: float, widths: list[float],
             reach: float | None, frechet_step: float, direction_length: float,
             load_points: Mapping | None) -> dict:
    chains = dict(chains)  # prefixing with the load point must not leak to the caller
    # a ray of one point (the tracer found no direction) predicts nothing: scoring it
    # would credit a point at the load with the start of every chain
    empty_rays = [list(k) for k, (xy, _) in rays.items() if len(xy) < 2]
    rays = {k: v for k, v in rays.items() if len(v[0]) >= 2}
    starts = {}
    for (load, _), (xy, _) in rays.items():
        starts.setdefault(load, xy[0])
    if load_points is not None:
        starts.update({int(k): np.asarray(v, float) for k, v in load_points.items()})

    groups: dict[Any, tuple[list, list]] = {}
    for key in rays:
        groups.setdefault(key[0] if has_load else None, ([], []))[0].append(key)
    empty_chains = []
    for cid, (load, xy, disk) in chains.items():
        if has_load and load is None:
            groups.setdefault(("no load", cid), ([], []))[1].append(cid)
            continue
        if has_load and load in starts:
            p = starts[load]
            if not np.all(np.isfinite(p)):
                raise ValueError(f"load_points: load {load} has non-finite x, y {tuple(p)}")
            if np.any(xy[0] != p):
                chains[cid] = (load, np.vstack([p, xy]), np.concatenate([disk[:1], disk]))
        if len(chains[cid][1]) < 2:
            # a single point (a chain at its load point) has no reach: every ray cut to it
            # would score 1, so it is observed nothing and counts as unmatched
            empty_chains.append(cid)
            continue
        groups.setdefault(load if has_load else None, ([], []))[1].append(cid)

    keys = [width_key(w) for w in widths]
    pairs, unmatched_rays, unmatched_chains = [], [], list(empty_chains)
    for gk in sorted(groups, key=repr):
        rkeys, cids = groups[gk]
        if rkeys and cids:
            cost = np.zeros((len(rkeys), len(cids)))
            cache = {}
            tidy = {cid: _tidy(chains[cid][1]) for cid in cids}
            for a, rk in enumerate(rkeys):
                for b, cid in enumerate(cids):
                    cut, cut_tidy, buf = _pair_buffer(rays[rk][0], tidy[cid], d, widths, reach)
                    cache[a, b] = (cut, cut_tidy, buf)
                    mean_f1 = float(np.mean([buf[k]["f1"] for k in keys]))
                    # direction breaks ties between pairs of equal F1 (e.g. all 0)
                    de = _direction(rays[rk][0], tidy[cid], direction_length * d)
                    cost[a, b] = (1.0 - mean_f1) + 1e-6 * (de / 180.0 if np.isfinite(de) else 1.0)
            ra, cb = linear_sum_assignment(cost)
            for a, b in zip(ra, cb):
                rk, cid = rkeys[a], cids[b]
                m = _pair_metrics(rays[rk], chains[cid][1:], tidy[cid], *cache[a, b], d, widths,
                                  frechet_step, direction_length)
                pairs.append({"load": rk[0], "branch": rk[1], "chain": cid, **m})
            unmatched_rays += [list(rkeys[a]) for a in range(len(rkeys)) if a not in set(ra)]
            unmatched_chains += [cids[b] for b in range(len(cids)) if b not in set(cb)]
        else:
            unmatched_rays += [list(rk) for rk in rkeys]
            unmatched_chains += list(cids)

    n_items = len(pairs) + len(unmatched_rays) + len(unmatched_chains)

    def item_mean(name: str, k: str | None = None) -> float | None:
        if n_items == 0:
            return None
        vals = [(p[name][k] if k is not None else p[name]) for p in pairs]
        if vals and not any(v is not None and np.isfinite(v) for v in vals):
            return None     # undefined on every pair (no grain labels): not a score of 0
        vals = [v if v is not None and np.isfinite(v) else 0.0 for v in vals]
        return float(np.sum(vals) / n_items)

    out = {
        "widths": widths,
        "n_rays": len(rays), "n_chains": len(chains), "n_pairs": len(pairs),
        "n_unmatched_rays": len(unmatched_rays), "n_unmatched_chains": len(unmatched_chains),
        "f1": {k: item_mean("f1", k) for k in keys},
        "precision": {k: item_mean("precision", k) for k in keys},
        "recall": {k: item_mean("recall", k) for k in keys},
        "jaccard": item_mean("jaccard"),
        "coherence_depth_d": {k: _nanmean([p["coherence_depth_d"][k] for p in pairs])
                              for k in keys},
        "frechet_d": _nanmean([p["frechet_d"] for p in pairs]),
        "direction_error_deg": _nanmean([p["direction_error_deg"] for p in pairs]),
        "pairs": pairs,
        "unmatched_rays": unmatched_rays,
        "unmatched_chains": unmatched_chains,
        "empty_rays": empty_rays,
        "empty_chains": empty_chains,
    }
    return _clean(out)


def _clean(obj: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, NaN and inf to None."""
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


# --------------------------------------------------------------------------------
# a frame's score.json
# --------------------------------------------------------------------------------

_METRICS = ("f1", "precision", "recall", "coherence_depth_d", "frechet_d",
            "direction_error_deg", "jaccard")
_PER_WIDTH = ("f1", "precision", "recall", "coherence_depth_d")


def _frame_metrics(res: Mapping) -> dict:
    return {m: res[m] for m in _METRICS} | {
        k: res[k] for k in ("n_rays", "n_chains", "n_pairs", "n_unmatched_rays",
                            "n_unmatched_chains")}


def _average(results: list[Mapping], keys: list[str]) -> dict:
    """Mean of frame metrics over null samples (None entries skipped), with the F1 spread."""
    out: dict[str, Any] = {}
    for m in _METRICS:
        if m in _PER_WIDTH:
            out[m] = {k: _nanmean([r[m][k] for r in results]) for k in keys}
        else:
            out[m] = _nanmean([r[m] for r in results])
    out["f1_std"] = {k: float(np.std([r["f1"][k] for r in results])) for k in keys}
    out["n_samples"] = len(results)
    return out


def _regime_fraction(curves: pd.DataFrame, fabric: pd.DataFrame | None, notes: list[str]):
    if S.DISK not in curves.columns:
        notes.append("frac_hyperbolic: curves have no disk column")
        return None, 0
    grains = curves[curves[S.DISK] >= 0].drop_duplicates(S.DISK)
    if len(grains) == 0:
        notes.append("frac_hyperbolic: no traced point lies in a grain")
        return None, 0
    if S.REGIME in curves.columns:
        regime = grains[S.REGIME].astype(str).to_numpy()
    elif fabric is not None and S.REGIME in fabric.columns:
        lut = dict(zip(fabric[S.ID].astype(int), fabric[S.REGIME].astype(str)))
        regime = np.array([lut.get(int(g), "") for g in grains[S.DISK]])
    else:
        notes.append("frac_hyperbolic: curves have no regime column and no fabric was given")
        return None, int(len(grains))
    return float(np.mean(regime == S.HYPERBOLIC)), int(len(grains))


def _load_split(curves: pd.DataFrame, notes: list[str]):
    split = curves.attrs.get("loads") if hasattr(curves, "attrs") else None
    if not split:
        notes.append("tension: curves carry no load split (attrs['loads'])")
        return None, []
    rows = [_clean(dict(s)) for s in split]
    flags = [bool(s.get("tension")) for s in rows if s.get("tension") is not None]
    if not flags:
        notes.append("tension: the load split has no tension flag")
        return None, rows
    return any(flags), rows


def _drop_tensile(curves: pd.DataFrame, split: list[dict]) -> tuple[pd.DataFrame, list]:
    dropped = []
    for n, s in enumerate(split):
        load = int(s.get("load", n))
        for br in (S.BRANCH_PLUS, S.BRANCH_MINUS):
            amp = s.get("A" + br)
            if amp is not None and amp < 0:
                dropped.append([load, br])
    if not dropped:
        return curves, []
    bad = set(map(tuple, dropped))
    keep = [(int(l), str(b)) not in bad for l, b in zip(curves[S.LOAD], curves[S.BRANCH])]
    return curves[np.array(keep, dtype=bool)], dropped


def score_frame(curves: pd.DataFrame | None, chains: pd.DataFrame | None,
                disks: pd.DataFrame | None, contacts: pd.DataFrame | None,
                loads: pd.DataFrame | None, *, widths: Sequence[float] = (0.5, 1.0),
                n_walks: int = 50, seed: int = 0, fabric: pd.DataFrame | None = None,
                reach: float | None = 0.5, frechet_step: float = 0.1,
                direction_length: float = 4.0,
                drop_tensile: bool = False) -> dict:
    """Score one frame's predicted curves against its observed chains: score.json content.

    Parameters
    ----------
    curves : DataFrame
        Tracer output: load, branch, step, x, y (px), disk (+ regime);
        ``attrs["loads"]`` a list of dicts with "A+", "A-", "tension" (+ "load").
    chains : DataFrame
        Observed chains: chain, order, disk, x, y (px) (+ load, branch).
    disks : DataFrame
        id, x, y, r (px). The unit d of every score is their mean diameter 2 mean(r).
    contacts : DataFrame
        i, j (+ kind, valid): the random-walk null's network.
    loads : DataFrame
        load, x, y, fx, fy (+ disk): load points and directions.
    widths : sequence of float
        Buffer widths, disk diameters.
    n_walks, seed : int
        Random-walk null samples and their seed.
    fabric : DataFrame, optional
        id, regime: used for the hyperbolic fraction when curves have no regime.
    reach, frechet_step, direction_length
        As in :func:`compare`.
    drop_tensile : bool
        Remove rays whose load amplitude (A+ or A-) is negative before scoring
        (theory predicts rearrangement there, not a chain); default False: every
        traced ray is scored and the tension flag is reported beside the score.

    Returns
    -------
    dict, JSON-serialisable without NaN: scored, reason (why not, else None),
    diameter (px), widths, the frame metrics of :func:`compare` (f1, precision,
    recall, coherence_depth_d keyed by width; frechet_d, direction_error_deg,
    jaccard), pairs, nulls {kind: same metrics}, skill {kind: {width: value}},
    skill_vs_best_null {width: skill against the null with the highest F1},
    frac_hyperbolic, n_traced_grains, tension, load_split, dropped_rays,
    empty_rays (single-point rays, left out) and notes (the reason for every None
    value).
    """
    widths = _checked_widths(widths, "score_frame")
    keys = [width_key(w) for w in widths]
    notes: list[str] = []
    out: dict[str, Any] = {"scored": False, "reason": None, "diameter": None, "widths": widths}

    if curves is not None and len(curves) > 0:
        out["frac_hyperbolic"], out["n_traced_grains"] = _regime_fraction(curves, fabric, notes)
        out["tension"], out["load_split"] = _load_split(curves, notes)
    else:
        out.update(frac_hyperbolic=None, n_traced_grains=0, tension=None, load_split=[])
    out["dropped_rays"] = []
    if drop_tensile and curves is not None and len(curves) > 0:
        curves, out["dropped_rays"] = _drop_tensile(curves, out["load_split"])

    if disks is not None and len(disks) > 0:
        out["diameter"] = float(2.0 * disks[S.R].astype(float).mean())
    rays = _rays(curves)
    out["empty_rays"] = [list(k) for k, (xy, _) in rays.items() if len(xy) < 2]
    rays = {k: v for k, v in rays.items() if len(v[0]) >= 2}
    if out["empty_rays"]:
        notes.append("empty_rays: single-point rays (no direction found) predict nothing and "
                     "are not scored")
    if loads is None or len(loads) == 0:
        reason = "no load"
    elif curves is None or len(curves) == 0:
        reason = ("no predicted curve (every ray tensile and dropped)" if out["dropped_rays"]
                  else "no predicted curve")
    elif not rays:
        reason = "no predicted curve (every ray is a single point: no direction found)"
    elif chains is None or len(chains) == 0:
        reason = "no observed chain"
    elif out["diameter"] is None or not out["diameter"] > 0:
        reason = "no disks: the disk diameter, the unit of every score, is unknown"
    else:
        reason = None
    if reason is not None:
        out["reason"] = reason
        out["notes"] = notes
        return _clean(out)

    d = out["diameter"]
    load_points = {int(r[S.LOAD]) if S.LOAD in loads.columns else n: (r[S.X], r[S.Y])
                   for n, (_, r) in enumerate(loads.iterrows())}
    opts = dict(d=d, widths=widths, reach=reach, frechet_step=frechet_step,
                direction_length=direction_length)
    parsed = _chains(chains)
    res = _compare(rays, *parsed, load_points=load_points, **opts)
    out.update(scored=True, **_frame_metrics(res), pairs=res["pairs"],
               unmatched_rays=res["unmatched_rays"], unmatched_chains=res["unmatched_chains"],
               empty_chains=res["empty_chains"])
    if res["pairs"] and res["jaccard"] is None:
        notes.append("jaccard: no paired ray or chain carries grain labels (disk column)")
    if res["empty_chains"]:
        notes.append("empty_chains: single-point chains observe nothing and count as unmatched")

    # nulls get the prediction's budget: its length per load, its grain count per ray
    longest = max(float(_arclength(xy)[-1]) for xy, _ in rays.values())
    lengths = {ld: max([float(_arclength(xy)[-1]) for (l, _), (xy, _) in rays.items() if l == ld],
                       default=longest) for ld in load_points}
    # a ray without grain labels (no disk column, or all -1) gets its length in grains
    n_grains = {k: len({g for g in disk if g >= 0}) or int(round(float(_arclength(xy)[-1]) / d)) + 1
                for k, (xy, disk) in rays.items()}
    for ld in load_points:
        known = [n for (l, _), n in n_grains.items() if l == ld]
        for br in (S.BRANCH_PLUS, S.BRANCH_MINUS):
            n_grains.setdefault((ld, br), max(known) if known else int(round(lengths[ld] / d)) + 1)

    out["nulls"], out["skill"] = {}, {}
    for kind in NULL_KINDS:
        samples = null_rays(kind, loads, disks, contacts, diameter=d, length=lengths,
                            rng=np.random.default_rng(seed), n_walks=n_walks,
                            n_grains=n_grains)
        results = [_compare({k: _dedup(*v) for k, v in sorted(c.items())}, *parsed,
                            load_points=load_points, **opts) for c in samples]
        out["nulls"][kind] = _average(results, keys)
        out["skill"][kind] = {}
        for k in keys:
            s = skill(out["f1"][k], out["nulls"][kind]["f1"][k])
            out["skill"][kind][k] = s
            if s is None:
                notes.append(f"skill {kind} at w = {k} d: the null scores F1 = 1")
    # the honest summary: skill against whichever null did best on this frame
    out["skill_vs_best_null"] = {}
    for k in keys:
        best = max((r["f1"][k] for r in out["nulls"].values() if r["f1"][k] is not None),
                   default=None)
        out["skill_vs_best_null"][k] = skill(out["f1"][k], best)
        if out["skill_vs_best_null"][k] is None:
            notes.append(f"skill_vs_best_null at w = {k} d: a null scores F1 = 1")
    if out["frechet_d"] is None:
        notes.append("frechet_d, direction_error_deg, coherence_depth_d: no ray was paired")
    out["notes"] = notes
    return _clean(out)


def not_scored(reason: str, *, widths: Sequence[float] = (0.5, 1.0)) -> dict:
    """The score dict of a frame that was not scored for ``reason`` before
    :func:`score_frame` could run (a pipeline stage it needs was skipped): ``scored``
    False, the reason, the widths, and None or empty for everything a frame without
    curves or chains has."""
    widths = _checked_widths(widths, "not_scored")
    return _clean({"scored": False, "reason": str(reason), "diameter": None,
                   "widths": widths, "frac_hyperbolic": None, "n_traced_grains": 0,
                   "tension": None, "load_split": [], "dropped_rays": [], "empty_rays": [],
                   "notes": []})


# --------------------------------------------------------------------------------
# per-run aggregation
# --------------------------------------------------------------------------------

def flatten(score: Mapping) -> dict:
    """One flat row (summary.csv) of a frame's score dict: metric_w<width> columns."""
    row: dict[str, Any] = {k: score.get(k) for k in (
        "scored", "reason", "diameter", "n_rays", "n_chains", "n_pairs", "frac_hyperbolic",
        "tension")}
    if not score.get("scored"):
        return row
    keys = [width_key(w) for w in score["widths"]]
    for m in _METRICS:
        if m in _PER_WIDTH:
            row.update({f"{m}_w{k}": score[m][k] for k in keys})
        else:
            row[m] = score[m]
    for kind, res in score.get("nulls", {}).items():
        row.update({f"{kind}_f1_w{k}": res["f1"][k] for k in keys})
        row.update({f"skill_{kind}_w{k}": score["skill"][kind][k] for k in keys})
    row.update({f"skill_best_null_w{k}": score.get("skill_vs_best_null", {}).get(k)
                for k in keys})
    return row


def aggregate(scores: Sequence[Mapping]) -> dict:
    """Per-run means and medians of frame scores (over scored frames, None skipped).

    Returns a flat dict: n_frames, n_scored, n_tension, not_scored ("reason: count"
    joined by "; "), <metric>_mean and <metric>_median for every numeric column
    of :func:`flatten`, and skill_pooled_<null>_w<width>: the skill of the mean
    F1 against the null's mean F1 (steadier than the mean of frame skills, which
    a frame with F1_null near 1 can dominate).
    """
    return aggregate_rows([flatten(s) for s in scores])


def aggregate_rows(rows: Sequence[Mapping]) -> dict:
    """:func:`aggregate` of rows already flattened (:func:`flatten`: summary.csv's
    ``score_*`` columns without the prefix)."""
    rows = list(rows)
    scored = [r for r in rows if r.get("scored")]
    reasons: dict[str, int] = {}
    for r in rows:
        if not r.get("scored"):
            reasons[str(r.get("reason"))] = reasons.get(str(r.get("reason")), 0) + 1
    out: dict[str, Any] = {
        "n_frames": len(rows), "n_scored": len(scored),
        "n_tension": sum(1 for r in scored if r.get("tension")),
        "not_scored": "; ".join(f"{k}: {v}" for k, v in sorted(reasons.items())),
    }
    skip = {"scored", "reason", "tension"}
    cols = [c for c in dict.fromkeys(k for r in scored for k in r) if c not in skip]
    for c in cols:
        vals = [r.get(c) for r in scored]
        vals = [float(v) for v in vals if v is not None and not isinstance(v, str)
                and np.isfinite(float(v))]
        out[f"{c}_mean"] = float(np.mean(vals)) if vals else None
        out[f"{c}_median"] = float(np.median(vals)) if vals else None
    for c in cols:
        if c.startswith("skill_"):
            kind, wk = c[len("skill_"):].rsplit("_w", 1)
            if kind == "best_null":
                # against the null whose pooled F1 is highest over the run
                pooled = [out.get(f"{k}_f1_w{wk}_mean") for k in NULL_KINDS]
                null_f1 = max((v for v in pooled if v is not None), default=None)
            else:
                null_f1 = out.get(f"{kind}_f1_w{wk}_mean")
            out[f"skill_pooled_{kind}_w{wk}"] = skill(out.get(f"f1_w{wk}_mean"), null_f1)
    return out
