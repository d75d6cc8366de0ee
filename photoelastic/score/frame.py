"""A frame's score.json: the comparison, the null predictors and skill."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from photoelastic import schema as S
from photoelastic._shared.jsonsafe import jsonable
from photoelastic.score.matching import (
    _chains,
    _checked_widths,
    _compare,
    _dedup,
    _fill_frechet,
    _match,
    _nanmean,
    _rays,
    _summary,
    skill,
    width_key,
)
from photoelastic.score.nulls import NULL_KINDS, null_rays
from photoelastic.score.polylines import _arclength, _point_at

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


def _average(results: Sequence[Mapping], keys: list[str]) -> dict:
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


def _load_split(split: Sequence[S.LoadTrace] | None, notes: list[str]):
    if not split:
        notes.append("tension: no load split given (load_traces)")
        return None, []
    rows = [jsonable(dict(s)) for s in split]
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
    keep = [(int(ld), str(b)) not in bad for ld, b in zip(curves[S.LOAD], curves[S.BRANCH])]
    return curves[np.array(keep, dtype=bool)], dropped


#: arclength over which a ray's or chain's departure from its load is measured, diameters
DEPARTURE_D = 2.0


def departures(curves: pd.DataFrame | None, chains: pd.DataFrame | None,
               loads: pd.DataFrame | None, *, d: float,
               length: float = DEPARTURE_D) -> list[dict[str, Any]]:
    """The angle at which each observed chain leaves its load, beside the predicted one.

    Angles are degrees from the load's direction (fx, fy), positive towards the side
    ``cross(f, u) > 0``, of the chord from the load point to the point ``length``
    diameters along the predicted ray (curves of the load) or along the chain (from the
    load point through its grains). An observed chain is paired with the predicted ray
    on its side of the load direction (the characteristic branches' names and the
    chains' side names are different conventions); a chain with no ray on its side, or a
    ray with no chain, is listed with None for the other.

    Returns
    -------
    list of dict ``load, side ("+"/"-"), predicted_deg, observed_deg``.
    """
    out: list[dict[str, Any]] = []
    if loads is None or not len(loads) or not d > 0:
        return out
    for n, (_, ld) in enumerate(loads.iterrows()):
        lid = int(ld[S.LOAD]) if S.LOAD in loads.columns else n
        f = np.array([ld[S.FX], ld[S.FY]], float)
        if not np.hypot(*f) > 0:
            continue
        f /= np.hypot(*f)
        p0 = np.array([ld[S.X], ld[S.Y]], float)

        def angle(q, p0=p0, f=f):
            u = q - p0
            if not np.hypot(*u) > 0:
                return None
            return float(np.degrees(np.arctan2(f[0] * u[1] - f[1] * u[0], f @ u)))

        pred: dict[str, float] = {}
        if curves is not None and len(curves):
            cu = curves[curves[S.LOAD] == lid]
            for _, ray in cu.groupby(S.BRANCH):
                xy = ray.sort_values(S.STEP)[[S.X, S.Y]].to_numpy(float)
                if len(xy) < 2:      # an empty ray (no direction found) predicts nothing
                    continue
                a = angle(_point_at(xy, np.array([length * d]))[0])
                if a is not None:
                    pred.setdefault("+" if a >= 0 else "-", a)
        obs: dict[str, float] = {}
        if chains is not None and len(chains) and S.LOAD in chains.columns:
            ch = chains[chains[S.LOAD] == lid]
            for _, c in ch.groupby(S.CHAIN):
                xy = np.vstack([p0, c.sort_values(S.ORDER)[[S.X, S.Y]].to_numpy(float)])
                a = angle(_point_at(xy, np.array([length * d]))[0])
                if a is not None:
                    obs.setdefault("+" if a >= 0 else "-", a)
        for side in ("+", "-"):
            if side in pred or side in obs:
                out.append({"load": lid, "side": side, "predicted_deg": pred.get(side),
                            "observed_deg": obs.get(side)})
    return out


def departure_agreement(predicted: Sequence[float], observed: Sequence[float]) -> dict:
    """How the angles chains leave their loads at follow the predicted ones.

    Angles as :func:`departures` (degrees from the load direction, signed by side). The
    sides are folded (``|angle|``) before the correlation: the pairs are matched by side,
    so signed angles correlate by construction (physical scenes: r = 0.75 signed, 0.74
    with the predictions shuffled within each side, 0.08 folded).

    Returns
    -------
    dict ``n``, ``r`` (Pearson of |predicted| and |observed|; NaN for n < 3 or no
    spread), ``median_abs_diff_deg`` (median |observed - predicted|, NaN for n = 0).
    """
    p = np.abs(np.asarray(predicted, dtype=float))
    o = np.abs(np.asarray(observed, dtype=float))
    n = len(p)
    r = float(np.corrcoef(p, o)[0, 1]) if n >= 3 and np.std(p) > 0 and np.std(o) > 0 \
        else float("nan")
    diff = np.abs(np.asarray(observed, float) - np.asarray(predicted, float))
    return {"n": n, "r": r, "median_abs_diff_deg": float(np.median(diff)) if n else float("nan")}


def score_frame(curves: pd.DataFrame | None, chains: pd.DataFrame | None,
                disks: pd.DataFrame | None, contacts: pd.DataFrame | None,
                loads: pd.DataFrame | None, *, widths: Sequence[float] = (0.5, 1.0),
                n_walks: int = 50, rng: int | np.random.Generator = 0,
                fabric: pd.DataFrame | None = None,
                load_traces: Sequence[S.LoadTrace] | None = None,
                reach: float | None = 0.5, frechet_step: float = 0.1,
                direction_length: float = 4.0,
                drop_tensile: bool = False) -> S.Score:
    """Score one frame's predicted curves against its observed chains: score.json content.

    Parameters
    ----------
    curves : DataFrame
        Tracer output: load, branch, step, x, y (px), disk (+ regime).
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
    n_walks : int
        Random-walk null samples.
    rng : int or numpy.random.Generator
        Seed of the null predictors (each null kind draws from a generator seeded alike).
    fabric : DataFrame, optional
        id, regime: used for the hyperbolic fraction when curves have no regime.
    load_traces : sequence of dict, optional
        The tracer's per-load record (``trace(..., return_loads=True)``): "A+", "A-",
        "tension" (+ "load"); without it the tension flag and load split are None.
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
    if drop_tensile and load_traces is None:
        raise ValueError("score_frame: drop_tensile needs load_traces (the A+ and A- of each "
                         "load: trace(..., return_loads=True))")
    # every null kind draws from a generator seeded alike, so adding a kind changes no other
    seed = rng if not isinstance(rng, np.random.Generator) else int(rng.integers(2**63))
    keys = [width_key(w) for w in widths]
    notes: list[str] = []
    out: dict[str, Any] = {"scored": False, "reason": None, "diameter": None, "widths": widths}

    if curves is not None and len(curves) > 0:
        out["frac_hyperbolic"], out["n_traced_grains"] = _regime_fraction(curves, fabric, notes)
        out["tension"], out["load_split"] = _load_split(load_traces, notes)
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
        return jsonable(out)

    d = out["diameter"]
    assert loads is not None and chains is not None    # reason is None only with both
    out["departures"] = departures(curves, chains, loads, d=d)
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
    lengths = {ld: max([float(_arclength(xy)[-1]) for (k, _), (xy, _) in rays.items() if k == ld],
                       default=longest) for ld in load_points}
    # a ray without grain labels (no disk column, or all -1) gets its length in grains
    n_grains = {k: len({g for g in disk if g >= 0}) or int(round(float(_arclength(xy)[-1]) / d)) + 1
                for k, (xy, disk) in rays.items()}
    for ld in load_points:
        known = [n for (k, _), n in n_grains.items() if k == ld]
        for br in (S.BRANCH_PLUS, S.BRANCH_MINUS):
            n_grains.setdefault((ld, br), max(known) if known else int(round(lengths[ld] / d)) + 1)

    out["nulls"], out["skill"] = {}, {}
    for kind in NULL_KINDS:
        samples = null_rays(kind, loads, disks, contacts, diameter=d, length=lengths,
                            rng=np.random.default_rng(seed), n_walks=n_walks,
                            n_grains=n_grains)
        states = [_match({k: _dedup(*v) for k, v in sorted(c.items())}, *parsed,
                         load_points=load_points, **opts) for c in samples]
        _fill_frechet(states)     # every sample's pairs in a few batched sweeps
        results = [_summary(st) for st in states]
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
    return jsonable(out)


def not_scored(reason: str, *, widths: Sequence[float] = (0.5, 1.0)) -> S.Score:
    """The score dict of a frame that was not scored for ``reason`` before
    :func:`score_frame` could run (a pipeline stage it needs was skipped): ``scored``
    False, the reason, the widths, and None or empty for everything a frame without
    curves or chains has."""
    widths = _checked_widths(widths, "not_scored")
    return jsonable({"scored": False, "reason": str(reason), "diameter": None,
                   "widths": widths, "frac_hyperbolic": None, "n_traced_grains": 0,
                   "tension": None, "load_split": [], "dropped_rays": [], "empty_rays": [],
                   "notes": []})
