"""photoelastic: photoelastic granular images to disks, contacts, fabric, force chains and scores.

The stage functions are importable from the package (loaded on first use, so
``import photoelastic`` stays cheap)::

    import photoelastic as pe
    frames = pe.list_frames(["data/"], layout="channels")
    frame = pe.load_frame(frames[0], layout="channels")
    disks = pe.detect_disks(frame.particle, radius_range=(40, 60))
    contacts = pe.find_contacts(disks, frame.fringe)   # gap_tol=0.1 where rims fit inside
    fabric = pe.fabric_tensors(disks, pe.valid_only(contacts))

or a whole frame in memory, every stage its outputs need (a :class:`FrameData`)::

    data = pe.analyse_frame(frame, pe.load_config("rig.toml"))
    data.disks, data.contacts, data.fabric, data.curves, data.chains, data.score

Coordinates are pixels, x = column, y = row, origin at the centre of the top-left pixel; column
names are the constants in :mod:`photoelastic.schema`.
"""

from __future__ import annotations

import importlib
import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

# public name -> (module, attribute)
_API = {
    "list_frames": ("io.listing", "list_frames"),
    "load_frame": ("io.frames", "load_frame"),
    "iter_frames": ("io.listing", "iter_frames"),
    "read_image": ("io.decode", "read_image"),
    "FrameError": ("io.decode", "FrameError"),
    "detect_disks": ("detect.detector", "disks"),
    "estimate_radius_range": ("detect.radius", "estimate_radius_range"),
    "find_contacts": ("contacts.find", "find_contacts"),
    "valid_only": ("contacts.find", "valid_only"),
    "Wall": ("detect.walls", "Wall"),
    "box_walls": ("detect.walls", "box_walls"),
    "detect_walls": ("detect.walls", "detect_walls"),
    "build_network": ("theory.network", "build_network"),
    "fabric_tensors": ("theory.fabric", "fabric_tensors"),
    "phase_map": ("theory.fabric", "phase_map"),
    "smoothed_field": ("theory.field", "smoothed_field"),
    "directions": ("theory.eigenform", "directions"),
    "split_load": ("theory.eigenform", "split_load"),
    "resolve_loads": ("theory.loads", "resolve_loads"),
    "trace": ("theory.tracer", "trace"),
    "g2_map": ("photo.g2", "g2_map"),
    "disk_g2": ("photo.disks", "disk_g2"),
    "disk_columns": ("photo.columns", "disk_columns"),
    "contact_columns": ("photo.columns", "contact_columns"),
    "calibrate": ("photo.calibration", "calibrate"),
    "observed_chains": ("chains.extract", "observed_chains"),
    "network_chains": ("chains.extract", "network_chains"),
    "ridge_chains": ("chains.ridges", "ridge_chains"),
    "score_frame": ("score.frame", "score_frame"),
    "load_config": ("pipeline.config", "load_config"),
    "Config": ("pipeline.config", "Config"),
    "analyse_frame": ("pipeline.stages", "analyse_frame"),
    "StageError": ("pipeline.stages", "StageError"),
    "FrameData": ("data", "FrameData"),
    "process_frame": ("pipeline.frame", "process_frame"),
    "read_frame_outputs": ("pipeline.frame", "read_frame_outputs"),
    "run": ("pipeline.runner", "run"),
    "build_report": ("output.report", "build_report"),
    "read_results": ("output.results", "read_results"),
    "link_tracks": ("detect.tracking", "link"),
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'photoelastic' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
