"""Comparing predicted curves with observed chains, pair by pair and per frame."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from photoelastic import schema as S
from photoelastic._shared.jsonsafe import jsonable
from photoelastic.score.buffers import _buffers, _coherence, _pair_coverages
from photoelastic.score.polylines import (
    _arclength,
    _cut,
    _direction,
    _distinct,
    _frechet_many,
    _resample,
    jaccard,
)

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
            assert loads is not None  # has_load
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


def _pair_buffers(rays: list[np.ndarray], obs: list[np.ndarray], d, widths, reach) -> list:
    """(cut, tidy cut, {width key: buffer scores}, coverages) of each ray and tidy chain of
    ``zip(rays, obs)``, their coverages in one pass (they serve the pairs' coherence depth
    too)."""
    wd = np.asarray(widths, float) * d
    cuts = [xy if reach is None else _cut(xy, o, reach * d) for xy, o in zip(rays, obs)]
    tidy = [_tidy(c) for c in cuts]
    covs = _pair_coverages(list(zip(tidy, obs)), wd)
    return [(cut, ct, {width_key(w): b for w, b in zip(widths, _buffers(ct, o, wd, cv))}, cv)
            for cut, ct, o, cv in zip(cuts, tidy, obs, covs)]


def _pair_metrics(ray, chain, obs_tidy, cut, cut_tidy, buf, covs, de, obs_steps, d, widths,
                  step, direction_length):
    """A matched pair's metrics, and the two curves its Frechet distance is measured on (it
    is filled in by :func:`_fill_frechet`, many pairs at once); ``covs``, ``de`` (the
    direction error) and ``obs_steps`` (the chain resampled at ``step`` d) as the matching
    computed them."""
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
            _coherence(cut_tidy, obs_tidy, np.asarray(widths, float) * d, covs) / d).tolist())),
        "frechet_d": None,
        "direction_error_deg": de,
        "jaccard": jaccard(_grains_within(p_xy, p_disk, l_cut), o_disk),
    }
    return out, (_tidy(_resample(cut_tidy, step * d)), obs_steps)


def _fill_frechet(states: list[dict]) -> None:
    """Every matched pair's ``frechet_d`` of ``states`` (:func:`_match`), in batched sweeps."""
    jobs = [job for st in states for job in st["frechet"]]
    for (pair, _, _, d), v in zip(jobs, _frechet_many([(p, o) for _, p, o, _ in jobs])):
        pair["frechet_d"] = v / d
    for st in states:
        st["frechet"] = []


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


def _compare(rays: dict, chains: dict, has_load: bool, **opts) -> dict:
    """The frame comparison of :func:`compare` (``opts``: those of :func:`_match`)."""
    st = _match(rays, chains, has_load, **opts)
    _fill_frechet([st])
    return _summary(st)


def _match(rays: dict, chains: dict, has_load: bool, *, d: float, widths: list[float],
           reach: float | None, frechet_step: float, direction_length: float,
           load_points: Mapping | None) -> dict:
    """Pair rays with chains and score each pair but for its Frechet distance (a state for
    :func:`_fill_frechet`, then :func:`_summary`)."""
    chains = dict(chains)  # prefixing with the load point must not leak to the caller
    # a ray of one point (the tracer found no direction) predicts nothing: scoring it
    # would credit a point at the load with the start of every chain
    empty_rays = [list(k) for k, (xy, _) in rays.items() if len(xy) < 2]
    rays = {k: v for k, v in rays.items() if len(v[0]) >= 2}
    starts: dict[int, np.ndarray] = {}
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
    frechet: list[tuple] = []
    for gk in sorted(groups, key=repr):
        rkeys, cids = groups[gk]
        if rkeys and cids:
            cost = np.zeros((len(rkeys), len(cids)))
            cache = {}
            tidy = {cid: _tidy(chains[cid][1]) for cid in cids}
            cells = [(a, b) for a in range(len(rkeys)) for b in range(len(cids))]
            scored = _pair_buffers([rays[rkeys[a]][0] for a, _ in cells],
                                   [tidy[cids[b]] for _, b in cells], d, widths, reach)
            for (a, b), (cut, cut_tidy, buf, covs) in zip(cells, scored):
                rk, cid = rkeys[a], cids[b]
                mean_f1 = float(np.mean([buf[k]["f1"] for k in keys]))
                # direction breaks ties between pairs of equal F1 (e.g. all 0)
                de = _direction(rays[rk][0], tidy[cid], direction_length * d)
                cache[a, b] = (cut, cut_tidy, buf, covs, de)
                cost[a, b] = (1.0 - mean_f1) + 1e-6 * (de / 180.0 if np.isfinite(de) else 1.0)
            ra, cb = linear_sum_assignment(cost)
            for a, b in zip(ra, cb):
                rk, cid = rkeys[a], cids[b]
                m, curves = _pair_metrics(rays[rk], chains[cid][1:], tidy[cid], *cache[a, b],
                                          _tidy(_resample(tidy[cid], frechet_step * d)), d,
                                          widths, frechet_step, direction_length)
                pairs.append({"load": rk[0], "branch": rk[1], "chain": cid, **m})
                # the distance in d: the sweep's px over d, as one pair at a time
                frechet.append((pairs[-1], *curves, d))
            unmatched_rays += [list(rkeys[a]) for a in range(len(rkeys)) if a not in set(ra)]
            unmatched_chains += [cids[b] for b in range(len(cids)) if b not in set(cb)]
        else:
            unmatched_rays += [list(rk) for rk in rkeys]
            unmatched_chains += list(cids)

    return {"widths": widths, "keys": keys, "n_rays": len(rays), "n_chains": len(chains),
            "pairs": pairs, "unmatched_rays": unmatched_rays,
            "unmatched_chains": unmatched_chains, "empty_rays": empty_rays,
            "empty_chains": empty_chains, "frechet": frechet}


def _summary(st: dict) -> dict:
    """The frame values of a :func:`_match` state whose Frechet distances are filled in."""
    assert not st["frechet"], "_fill_frechet first"
    widths, keys, pairs = st["widths"], st["keys"], st["pairs"]
    unmatched_rays, unmatched_chains = st["unmatched_rays"], st["unmatched_chains"]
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
        "n_rays": st["n_rays"], "n_chains": st["n_chains"], "n_pairs": len(pairs),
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
        "empty_rays": st["empty_rays"],
        "empty_chains": st["empty_chains"],
    }
    return jsonable(out)
