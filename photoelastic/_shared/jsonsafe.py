"""JSON-ready values: the one cleaner the score dicts and the JSON sink share."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def jsonable(obj: Any) -> Any:
    """A copy of ``obj`` that standard JSON can hold: mappings to dicts with str keys,
    sequences and arrays to lists, numpy scalars to Python ones, NaN, inf and pd.NA to None,
    paths to str. Other objects are returned as they are."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if obj is pd.NA:
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj
