"""Per-run aggregation of the frames' scores."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from photoelastic.score.frame import _METRICS, _PER_WIDTH
from photoelastic.score.matching import skill, width_key
from photoelastic.score.nulls import NULL_KINDS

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
        raw = [r.get(c) for r in scored]
        vals = [float(v) for v in raw if v is not None and not isinstance(v, str)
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
