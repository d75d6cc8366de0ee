"""Synthetic photoelastic scenes with ground truth in photoelastic's output schema.

Modules: :mod:`.packings` (lattices, jammed packings with balanced contact forces, planted
chains), :mod:`.stress` (Flamant disk stress), :mod:`.render` (images from a packing),
:mod:`.scenes` (packing + render, scene folders with truth and a matching run config),
:mod:`.realism` (the realism ladder: rungs of rims, white light, noise, JPEG, defocus, framing;
helpers in :mod:`.optics`, :mod:`.whitelight`, :mod:`.camera`, :mod:`.framing`,
:mod:`.visibility`).
Command line: ``python -m synthetic_images -o OUT [--kind jammed --n 200 ...]``.
"""

from __future__ import annotations

import logging

from synthetic_images.packings import Packing, honeycomb, jammed, plant_chains, square, triangular
from synthetic_images.render import Rendered, RenderOptions, render
from synthetic_images.scenes import Scene, demo, make_scene, write_scene, write_series
from synthetic_images.stress import disk_stress

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["Packing", "triangular", "square", "honeycomb", "jammed", "plant_chains",
           "disk_stress", "RenderOptions", "Rendered", "render", "Scene", "make_scene",
           "write_scene", "write_series", "demo"]
