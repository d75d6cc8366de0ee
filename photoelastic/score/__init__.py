"""Scoring predicted curves against observed chains, beside null predictors."""

from __future__ import annotations

from photoelastic.score.polylines import polyline_length, resample, cut_to_reach, frechet, direction_error, jaccard
from photoelastic.score.buffers import buffer_scores, coherence_depth
from photoelastic.score.matching import compare, skill, width_key
from photoelastic.score.frame import score_frame, not_scored
from photoelastic.score.aggregate import flatten, aggregate, aggregate_rows
from photoelastic.score.nulls import NULL_KINDS, null_curves, null_rays

__all__ = ["polyline_length", "resample", "cut_to_reach", "frechet", "direction_error", "jaccard", "buffer_scores", "coherence_depth", "compare", "skill", "width_key", "score_frame", "not_scored", "flatten", "aggregate", "aggregate_rows", "NULL_KINDS", "null_curves", "null_rays"]
