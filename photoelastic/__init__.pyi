"""Type stub of the facade: the names ``photoelastic`` loads on first use."""

from __future__ import annotations

from photoelastic.chains.extract import network_chains as network_chains
from photoelastic.chains.extract import observed_chains as observed_chains
from photoelastic.chains.ridges import ridge_chains as ridge_chains
from photoelastic.contacts.find import find_contacts as find_contacts
from photoelastic.contacts.find import valid_only as valid_only
from photoelastic.data import FrameData as FrameData
from photoelastic.detect.detector import disks as detect_disks
from photoelastic.detect.radius import estimate_radius_range as estimate_radius_range
from photoelastic.detect.tracking import link as link_tracks
from photoelastic.detect.walls import Wall as Wall
from photoelastic.detect.walls import box_walls as box_walls
from photoelastic.detect.walls import detect_walls as detect_walls
from photoelastic.io.decode import FrameError as FrameError
from photoelastic.io.decode import read_image as read_image
from photoelastic.io.frames import load_frame as load_frame
from photoelastic.io.listing import iter_frames as iter_frames
from photoelastic.io.listing import list_frames as list_frames
from photoelastic.output.report import build_report as build_report
from photoelastic.output.results import read_results as read_results
from photoelastic.photo.calibration import calibrate as calibrate
from photoelastic.photo.columns import contact_columns as contact_columns
from photoelastic.photo.columns import disk_columns as disk_columns
from photoelastic.photo.disks import disk_g2 as disk_g2
from photoelastic.photo.g2 import g2_map as g2_map
from photoelastic.pipeline.config import Config as Config
from photoelastic.pipeline.config import load_config as load_config
from photoelastic.pipeline.frame import process_frame as process_frame
from photoelastic.pipeline.frame import read_frame_outputs as read_frame_outputs
from photoelastic.pipeline.runner import run as run
from photoelastic.pipeline.stages import StageError as StageError
from photoelastic.pipeline.stages import analyse_frame as analyse_frame
from photoelastic.score.frame import score_frame as score_frame
from photoelastic.theory.eigenform import directions as directions
from photoelastic.theory.eigenform import split_load as split_load
from photoelastic.theory.fabric import fabric_tensors as fabric_tensors
from photoelastic.theory.fabric import phase_map as phase_map
from photoelastic.theory.field import smoothed_field as smoothed_field
from photoelastic.theory.loads import resolve_loads as resolve_loads
from photoelastic.theory.network import build_network as build_network
from photoelastic.theory.tracer import trace as trace

__version__: str
__all__ = [
    "__version__",
    "list_frames",
    "load_frame",
    "iter_frames",
    "read_image",
    "FrameError",
    "detect_disks",
    "estimate_radius_range",
    "find_contacts",
    "valid_only",
    "Wall",
    "box_walls",
    "detect_walls",
    "build_network",
    "fabric_tensors",
    "phase_map",
    "smoothed_field",
    "directions",
    "split_load",
    "resolve_loads",
    "trace",
    "g2_map",
    "disk_g2",
    "disk_columns",
    "contact_columns",
    "calibrate",
    "observed_chains",
    "network_chains",
    "ridge_chains",
    "score_frame",
    "load_config",
    "Config",
    "analyse_frame",
    "StageError",
    "FrameData",
    "process_frame",
    "read_frame_outputs",
    "run",
    "build_report",
    "read_results",
    "link_tracks",
]
