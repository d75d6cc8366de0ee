"""The score in plain words: one sentence per run, and what each "-" of the skill table means.

Both read ``summary.csv``'s ``score_*`` columns (the frames' flattened scores), so the words
always follow from the numbers the report shows beside them.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from photoelastic.score.matching import PERFECT_TOL
from photoelastic.score.nulls import NULL_KINDS

_F1 = re.compile(r"^score_f1_w(.+)$")


def _truthy(v: object) -> bool:
    return v is True or (isinstance(v, (int, float, np.integer, np.floating))
                         and not isinstance(v, bool) and v == 1) \
        or (isinstance(v, str) and v.strip().lower() == "true")


def _num(summary: pd.DataFrame, col: str) -> np.ndarray:
    if col not in summary:
        return np.full(len(summary), np.nan)
    return pd.to_numeric(summary[col], errors="coerce").to_numpy(float)


def scored_mask(summary: pd.DataFrame) -> np.ndarray:
    """Which rows of ``summary`` are scored frames."""
    if "score_scored" not in summary:
        return np.zeros(len(summary), bool)
    return np.array([_truthy(v) for v in summary["score_scored"]], bool)


def widths(summary: pd.DataFrame) -> list[str]:
    """The buffer-width keys ("0.5", "1", ...) the summary has F1 columns for."""
    return [m.group(1) for c in summary.columns if (m := _F1.match(str(c)))]


def main_width(keys: list[str]) -> str | None:
    """The width the verdict speaks of: 1 d when scored at it, else the first."""
    return "1" if "1" in keys else (keys[0] if keys else None)


def _reasons(summary: pd.DataFrame, rows: np.ndarray) -> str:
    if "score_reason" not in summary or not rows.any():
        return ""
    counts = summary.loc[rows, "score_reason"].fillna("no reason given").astype(str) \
        .value_counts()
    return "; ".join(f"{k}: {v}" for k, v in counts.items())


def verdict(summary: pd.DataFrame | None) -> str:
    """One plain-words sentence (or two) saying what the run's score means.

    Parameters
    ----------
    summary : pandas.DataFrame or None
        The run's summary.csv.

    Returns
    -------
    str
        E.g. "The prediction beats every null at w = 1 d on 7 of 9 scored frames ..." or
        "No skill: ...", with the median skill against the best null.
    """
    if summary is None or "score_scored" not in summary:
        return ("Not scored: no frame has a score (no load points, or the score output was "
                "not requested).")
    scored = scored_mask(summary)
    n = int(scored.sum())
    if n == 0:
        why = _reasons(summary, ~scored)
        return f"Not scored: none of the {len(summary)} frame(s) could be scored" + \
            (f" ({why})." if why else ".")
    w = main_width(widths(summary))
    nulls = [k for k in NULL_KINDS if f"score_skill_{k}_w{w}" in summary]
    if w is None or not nulls:
        return f"{n} frame(s) scored, but summary.csv holds no skill against a null."
    sk = np.column_stack([_num(summary, f"score_skill_{k}_w{w}") for k in nulls])[scored]
    beats = (sk > 0).all(axis=1)          # an undefined skill (NaN) is not a win
    k = int(beats.sum())
    best = _num(summary, f"score_skill_best_null_w{w}")[scored]
    best = best[np.isfinite(best)]
    med = f"{np.median(best):+.2f}" if best.size else None
    every = "every null (" + ", ".join(n.replace("_", " ") for n in nulls) + ")"
    on = f"at w = {w} d on {k} of {n} scored frame{'s' if n != 1 else ''}"
    words = (f"The prediction beats {every} {on}" if k else
             f"No skill: the prediction beats {every} {on}")
    if med is not None:
        words += f"; its median skill against the best null is {med}"
        if k == 0 and best.size and np.median(best) < 0:
            words += (" (below 0: a null path follows the observed chains better than the "
                      "predicted characteristics do)")
    words += "."
    undefined = int((~np.isfinite(sk)).any(axis=1).sum())
    if undefined:
        words += (f" On {undefined} of them a skill is undefined (the null matched the chains "
                  f"perfectly, or there was no F1 to compare).")
    if (~scored).any():
        why = _reasons(summary, ~scored)
        words += f" {int((~scored).sum())} frame(s) not scored" + (f" ({why})." if why else ".")
    return words


def dash_note(summary: pd.DataFrame, columns: list[str]) -> str:
    """What the "-" (no value) cells of the score table ``columns`` mean, by cause, counted."""
    scored = scored_mask(summary)
    causes: dict[str, int] = {}
    for c in columns:
        if c in ("frame", "score_scored", "score_reason"):
            continue
        v = _num(summary, c)
        empty = ~np.isfinite(v)
        if not empty.any():
            continue
        cause = np.full(len(summary), "", dtype=object)
        cause[empty & ~scored] = "not_scored"
        m = re.match(r"^score_skill_(.+)_w(.+)$", c)
        if m:
            kind, w = m.groups()
            kinds = NULL_KINDS if kind == "best_null" else (kind,)
            f1s = np.column_stack([_num(summary, f"score_{k}_f1_w{w}") for k in kinds])
            null_f1 = np.where(np.isfinite(f1s), f1s, -np.inf).max(axis=1)
            f1 = _num(summary, f"score_f1_w{w}")
            left = empty & scored
            cause[left & (null_f1 >= 1.0 - PERFECT_TOL)] = "perfect_null"
            cause[left & (cause == "") & ~np.isfinite(f1)] = "no_f1"
        cause[empty & scored & (cause == "")] = "undefined"
        for k in cause[empty]:
            causes[k] = causes.get(k, 0) + 1
    if not causes:
        return ""
    words = {"not_scored": "the frame was not scored (score_reason says why)",
             "perfect_null": "the null matched the observed chains perfectly (F1 of the null "
                             "= 1), so no skill can be defined against it",
             "no_f1": "the prediction has no F1 at that width (no rays or no chains to compare)",
             "undefined": "the metric is undefined for the frame (e.g. no matched pair for a "
                          "Frechet distance or direction error)"}
    parts = [f"{words[k]} ({v} cell{'s' if v != 1 else ''})" for k, v in causes.items()]
    return "&ldquo;-&rdquo; means no value: " + "; ".join(parts) + "."
