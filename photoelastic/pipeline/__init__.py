"""The pipeline: config, stage plan, per-frame analysis, the batch runner and the CLI."""

from __future__ import annotations

from photoelastic.pipeline.config import (
    Config,
    ConfigError,
    config_from_dict,
    config_to_dict,
    load_config,
)
from photoelastic.pipeline.frame import process_frame, read_frame_outputs
from photoelastic.pipeline.graph import expand_outputs, plan
from photoelastic.pipeline.radius import detection_image, radius_range
from photoelastic.pipeline.runner import machine, run, versions
from photoelastic.pipeline.stages import StageError, analyse_frame

__all__ = [
    "Config", "ConfigError", "load_config", "plan", "expand_outputs", "process_frame",
    "read_frame_outputs", "StageError", "analyse_frame", "run", "config_from_dict",
    "config_to_dict", "detection_image", "radius_range", "machine", "versions",
]
