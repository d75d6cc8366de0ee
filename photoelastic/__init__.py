"""photoelastic: photoelastic granular images to disks, contacts, fabric, force chains and scores.

The stage functions are importable from the package (loaded on first use, so
``import photoelastic`` stays cheap)::

    import photoelastic as pe
    frames = pe.list_frames(["data/"], layout="channels")
    frame = pe.load_frame(frames[0], layout="channels")
    disks = pe.detect_disks(frame.particle, radius_range=(40, 60))
    contacts = pe.find_contacts(disks, frame.fringe)   # gap_tol=0.1 where rims fit inside
    fabric = pe.fabric_tensors(disks, pe.valid_only(contacts))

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
    "list_frames": ("frames", "list_frames"),
    "load_frame": ("frames", "load_frame"),
    "iter_frames": ("frames", "iter_frames"),
    "read_image": ("frames", "read_image"),
    "FrameError": ("frames", "FrameError"),
    "detect_disks": ("detect", "disks"),
    "estimate_radius_range": ("radius", "estimate_radius_range"),
    "find_contacts": ("contacts", "find_contacts"),
    "valid_only": ("contacts", "valid_only"),
    "Wall": ("walls", "Wall"),
    "box_walls": ("walls", "box_walls"),
    "detect_walls": ("walls", "detect_walls"),
    "build_network": ("network", "build_network"),
    "fabric_tensors": ("fabric", "fabric_tensors"),
    "phase_map": ("fabric", "phase_map"),
    "smoothed_field": ("fabric_field", "smoothed_field"),
    "directions": ("characteristics", "directions"),
    "split_load": ("characteristics", "split_load"),
    "resolve_loads": ("characteristics", "resolve_loads"),
    "trace": ("characteristics", "trace"),
    "g2_map": ("photo", "g2_map"),
    "disk_g2": ("photo", "disk_g2"),
    "calibrate": ("calibration", "calibrate"),
    "observed_chains": ("chains", "observed_chains"),
    "ridge_chains": ("chains", "ridge_chains"),
    "score_frame": ("score", "score_frame"),
    "load_config": ("config", "load_config"),
    "Config": ("config", "Config"),
    "process_frame": ("pipeline", "process_frame"),
    "run": ("runner", "run"),
    "build_report": ("report", "build_report"),
    "link_tracks": ("tracking", "link"),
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
