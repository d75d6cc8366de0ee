"""Scoring predicted curves against observed chains, beside null predictors."""

from __future__ import annotations

from photoelastic.score.aggregate import aggregate, aggregate_rows, flatten
from photoelastic.score.buffers import buffer_scores, coherence_depth
from photoelastic.score.frame import departure_agreement, departures, not_scored, score_frame
from photoelastic.score.matching import compare, skill, width_key
from photoelastic.score.nulls import NULL_KINDS, null_curves, null_rays
from photoelastic.score.polylines import (
    cut_to_reach,
    direction_error,
    frechet,
    jaccard,
    polyline_length,
    resample,
)

__all__ = [
    "polyline_length", "resample", "cut_to_reach", "frechet", "direction_error", "jaccard",
    "buffer_scores", "coherence_depth", "compare", "skill", "width_key", "score_frame",
    "not_scored", "flatten", "aggregate", "aggregate_rows", "NULL_KINDS", "null_curves",
    "null_rays", "departures", "departure_agreement",
]
