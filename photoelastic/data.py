"""The typed results of one frame: every stage's value, and what is carried to the next frame.

:class:`FrameData` is what :func:`photoelastic.analyse_frame` returns and
:func:`photoelastic.read_frame_outputs` reads back from a finished frame's folder. A field is
None when its stage did not run (not requested, skipped: see ``skipped``) or was not written.
Tables follow :mod:`photoelastic.schema`; coordinates are pixels, x = column, y = row.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from photoelastic.contacts.tolerance import GapCalibration
    from photoelastic.detect.rim import RimFit
    from photoelastic.detect.walls import Wall
    from photoelastic.io.frames import Frame
    from photoelastic.photo.calibration import Calibration
    from photoelastic.schema import LoadTrace, Score
    from photoelastic.theory.network import Network


@dataclasses.dataclass
class FrameData:
    """Every stage's result for one frame.

    Attributes
    ----------
    name : str
        The frame's name (its output folder's name).
    frame : Frame or None
        The loaded frame (particle and fringe signals), when analysed in memory.
    disks, contacts, fabric, loads, curves, chains, forces, balance : DataFrame or None
        The stage tables (columns in :mod:`photoelastic.schema`).
    residual : (H, W) float32 array or None
        With ``forces.residual``: each fitted disk's fringe image minus its force model
        (``forces.residual_image``), in the fringe's intensity units; NaN off the disks.
    rim : RimFit or None
        The optical-rim correction the detect stage applied to the radii (px).
    walls : list of Wall or None
        The walls used for contacts (given or detected).
    contact_gap : GapCalibration or None
        The touching gap and candidate tolerance the contact stage used (px).
    g2map : (H, W) float32 array or None
        The frame's G^2 map, 1/px^2 in intensity units.
    calibration : list of Calibration or None
        The G^2-to-force calibrations used (one per radius class), when ``photo.f_sigma`` is set.
    network : Network or None
        The contact network the fabric was built from.
    fabric_contacts : DataFrame or None
        The contacts the network and fabric were built from.
    phase : dict or None
        The frame's regime fractions (``photoelastic.phase_map``).
    load_traces : list of dict or None
        Per load, the tracer's split and stop reasons (``schema.LoadTrace``).
    score : dict or None
        The frame's score (``schema.Score``).
    overlay : (H, W, 3) uint8 array or None
        The overlay picture, RGB.
    next_track : int or None
        In a time series, the first track id not yet used (new tracks start there).
    lost : DataFrame or None
        In a time series, the disks of earlier frames this frame did not link (x, y, r,
        track, age: frames since last seen, <= ``detect.tracking.MEMORY``): the next frame may
        still link them (a disk missed for a few frames keeps its id).
    timings : dict
        Seconds per stage run.
    skipped : dict
        Stage name -> why it did not run.
    warnings : list of str
        The warnings logged while the frame was analysed.
    """

    name: str = ""
    frame: Frame | None = None
    disks: pd.DataFrame | None = None
    rim: RimFit | None = None
    walls: list[Wall] | None = None
    contacts: pd.DataFrame | None = None
    contact_gap: GapCalibration | None = None
    g2map: np.ndarray | None = None
    calibration: list[Calibration] | None = None
    network: Network | None = None
    fabric_contacts: pd.DataFrame | None = None
    fabric: pd.DataFrame | None = None
    phase: dict[str, Any] | None = None
    loads: pd.DataFrame | None = None
    curves: pd.DataFrame | None = None
    load_traces: list[LoadTrace] | None = None
    chains: pd.DataFrame | None = None
    forces: pd.DataFrame | None = None
    balance: pd.DataFrame | None = None
    residual: np.ndarray | None = None
    closure: dict[str, Any] | None = None
    score: Score | None = None
    overlay: np.ndarray | None = None
    next_track: int | None = None
    lost: pd.DataFrame | None = None
    timings: dict[str, float] = dataclasses.field(default_factory=dict)
    skipped: dict[str, str] = dataclasses.field(default_factory=dict)
    warnings: list[str] = dataclasses.field(default_factory=list)

    def __repr__(self) -> str:
        have = [f.name for f in dataclasses.fields(self)
                if f.name not in ("name", "timings", "skipped", "warnings")
                and getattr(self, f.name) is not None]
        return f"FrameData({self.name!r}: {', '.join(have) or 'empty'})"
