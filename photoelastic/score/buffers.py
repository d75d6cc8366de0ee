"""Exact buffer coverage of one polyline by another: precision, recall, F1 and coherence depth."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from photoelastic.score.polylines import _GAP_TOL, _arclength, _polyline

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


def _disk_in(f: np.ndarray, d: np.ndarray, dd: np.ndarray, width: float | np.ndarray):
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
    return _coverage_many([(a, b)], widths)[0]


def _coverage_many(pairs: list[tuple[np.ndarray, np.ndarray]], widths: np.ndarray) -> list:
    """:func:`_coverage` of each (a, b) of ``pairs`` (each ``a`` of >= 2 points) in one
    vectorised pass: element by element the same float operations as one pair at a time
    (so the same values), at one call's cost (the scorer's pairs are small: a call's
    overhead was most of its time)."""
    nw = len(widths)
    wmax = float(np.max(widths))
    parts = []
    for n, (a, b) in enumerate(pairs):
        k, m = _candidate_pairs(a, b, wmax)
        npair = len(k)
        bs = b if len(b) > 1 else np.vstack([b, b])
        k, m = np.tile(k, nw), np.tile(m, nw)
        parts.append((np.full(nw * npair, n), np.repeat(widths, npair),
                      np.repeat(np.arange(nw), npair), k, a[:-1][k], (a[1:] - a[:-1])[k],
                      bs[:-1][m], bs[1:][m]))
    pid, w, wi, k, p0, d, A, B = (np.concatenate(c) for c in zip(*parts))
    dd = np.sum(d * d, axis=-1)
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
    pid, wi, row, lo, hi = pid[keep], wi[keep], k[keep], lo[keep], hi[keep]
    order = np.lexsort((lo, row, wi, pid))
    pid, wi, row, lo, hi = pid[order], wi[order], row[order], lo[order], hi[order]
    cut = np.searchsorted(pid, np.arange(len(pairs) + 1))
    return [(wi[i:j], row[i:j], lo[i:j], hi[i:j],
             np.sqrt(np.sum(np.diff(a, axis=0) ** 2, axis=1)))
            for i, j, (a, _) in zip(cut[:-1], cut[1:], pairs)]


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


def _covered_fractions(a: np.ndarray, b: np.ndarray, widths: np.ndarray,
                       cov: tuple | None = None) -> np.ndarray:
    """(W,) fraction of a's arc length within each width of b (a point curve: 1 or 0);
    ``cov``: ``_coverage(a, b, widths)`` when already computed."""
    if len(a) == 1:
        return (_point_dist(a[0], b) <= widths).astype(np.float64)
    wi, row, lo, hi, seglen = cov if cov is not None else _coverage(a, b, widths)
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


def _covered_prefixes(a: np.ndarray, b: np.ndarray, widths: np.ndarray,
                      cov: tuple | None = None) -> np.ndarray:
    """(W,) arc length (px) along a from its start until a first leaves b's buffer of each
    width; ``cov`` as in :func:`_covered_fractions`."""
    if len(a) == 1:
        return np.zeros(len(widths))
    wi, row, lo, hi, seglen = cov if cov is not None else _coverage(a, b, widths)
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


def _pair_coverage(p: np.ndarray, o: np.ndarray, widths: np.ndarray) -> tuple:
    """``(_coverage(p, o), _coverage(o, p))`` at the widths (None for a point curve), which
    the buffer scores and the coherence depth of one pair both read."""
    return _pair_coverages([(p, o)], widths)[0]


def _pair_coverages(pairs: list[tuple[np.ndarray, np.ndarray]], widths: np.ndarray) -> list:
    """:func:`_pair_coverage` of each (p, o) of ``pairs``, in one pass."""
    todo = [(x, y) for p, o in pairs for x, y in ((p, o), (o, p)) if len(x) > 1]
    done = iter(_coverage_many(todo, widths) if todo else [])
    return [(next(done) if len(p) > 1 else None, next(done) if len(o) > 1 else None)
            for p, o in pairs]


def _buffers(p: np.ndarray, o: np.ndarray, widths: np.ndarray,
             covs: tuple = (None, None)) -> list[dict]:
    """:func:`buffer_scores` of two clean polylines at each width (px); ``covs`` from
    :func:`_pair_coverage` when already computed."""
    precision = _covered_fractions(p, o, widths, covs[0])
    recall = _covered_fractions(o, p, widths, covs[1])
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


def _coherence(p: np.ndarray, o: np.ndarray, widths: np.ndarray,
               covs: tuple = (None, None)) -> np.ndarray:
    """:func:`coherence_depth` of two clean polylines at each width (px); ``covs`` as in
    :func:`_buffers`."""
    return np.minimum(_covered_prefixes(p, o, widths, covs[0]),
                      _covered_prefixes(o, p, widths, covs[1]))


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
