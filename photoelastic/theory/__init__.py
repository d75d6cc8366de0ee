"""Blumenfeld's theory on the detected packing: network, fabric tensor P, its field, load points
and characteristic curves."""

from __future__ import annotations

from photoelastic.theory.eigenform import directions, split_load
from photoelastic.theory.fabric import fabric_tensors, phase_map
from photoelastic.theory.field import sample_field, smoothed_field
from photoelastic.theory.loads import inward_normal, resolve_loads
from photoelastic.theory.network import Network, build_network, infer_walls
from photoelastic.theory.tracer import trace

__all__ = [
    "Network", "build_network", "infer_walls", "fabric_tensors", "phase_map", "smoothed_field",
    "sample_field", "directions", "split_load", "resolve_loads", "inward_normal", "trace",
]
