"""The pipeline: config, stage plan, per-frame analysis, the batch runner and the CLI."""

from __future__ import annotations

from photoelastic.pipeline.config import Config, ConfigError, load_config
from photoelastic.pipeline.graph import plan, expand_outputs
from photoelastic.pipeline.frame import process_frame, read_frame_outputs
from photoelastic.pipeline.stages import StageError, analyse_frame
from photoelastic.pipeline.runner import run

__all__ = ["Config", "ConfigError", "load_config", "plan", "expand_outputs", "process_frame", "read_frame_outputs", "StageError", "analyse_frame", "run"]
