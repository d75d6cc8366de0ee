"""Fake output folders for the report and reader tests: a frame folder and a summary.csv."""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.output.sinks import FolderSink


def frame_folder(out, name, *, n=2, outputs=None, extra=None, g2=0.1):
    """OUT/name with a disks and a fabric table of n disks (G^2 = g2) and a frame.json listing
    ``outputs`` (default: both tables), updated with ``extra``."""
    s = FolderSink(out / name)
    s.table(schema.DISKS_FILE, pd.DataFrame({schema.ID: np.arange(n), schema.X: 10.0 * np.arange(n),
                                             schema.Y: 5.0, schema.R: 3.0, schema.G2: g2}))
    s.table(schema.FABRIC_FILE, pd.DataFrame({schema.ID: np.arange(n), schema.PXX: 1.0,
                                              schema.PXY: 0.0, schema.PYY: -1.0,
                                              schema.AREA: 2.0, schema.REGIME: "hyperbolic"}))
    info = {"frame": name, "path": f"/data/{name}.png", "status": "ok",
            "outputs": outputs if outputs is not None else [schema.DISKS_FILE,
                                                            schema.FABRIC_FILE]}
    info.update(extra or {})
    s.json(schema.FRAME_FILE, info)


def summary(out, names):
    """OUT/summary.csv naming the frames ``names``."""
    FolderSink(out).table(schema.SUMMARY_FILE, pd.DataFrame(
        {"frame": names, "status": "ok", "n_disks": 2, "z_mean": 3.0}))
