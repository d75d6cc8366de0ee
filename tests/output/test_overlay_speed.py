"""The faster overlay (issue 23) draws the pixels of the code it replaced: P's axes grain by
grain, and the background of a frame with and without non-finite pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.io.frames import Frame
from photoelastic.output import overlay as ov


def _glyphs_before(img, disks, fabric, s, lw) -> set:
    """The per-grain loop before issue 23."""
    f = fabric.merge(disks[[schema.ID, schema.X, schema.Y, schema.R]], on=schema.ID)
    f = f[np.isfinite(f[schema.PXX]) & np.isfinite(f[schema.PXY]) & np.isfinite(f[schema.PYY])]
    P = np.stack([np.stack([f[schema.PXX], f[schema.PXY]], -1),
                  np.stack([f[schema.PXY], f[schema.PYY]], -1)], -2)
    vals, vecs = np.linalg.eigh(P)
    scale = np.nanmax(np.abs(vals))
    signs: set = set()
    for k in range(len(f)):
        c = np.array([f[schema.X].iloc[k], f[schema.Y].iloc[k]])
        r = f[schema.R].iloc[k] * 0.6
        for m in range(2):
            L = r * np.sqrt(abs(vals[k, m]) / scale)
            if L * s < 1:
                continue
            e = vecs[k, :, m]
            col = ov.GLYPH_COLOUR if vals[k, m] > 0 else ov.GLYPH_NEG_COLOUR
            signs.add(1 if vals[k, m] > 0 else -1)
            p0, p1 = ov._pts([c - L * e], s)[0], ov._pts([c + L * e], s)[0]
            cv2.line(img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), col,
                     max(1, lw), cv2.LINE_AA, 4)
    return signs


@pytest.mark.parametrize("s", [1.0, 0.37])
def test_glyphs_are_the_pixels_of_the_per_grain_loop(s):
    rng = np.random.default_rng(5)
    n = 60
    disks = pd.DataFrame({schema.ID: np.arange(n), schema.X: rng.uniform(20, 480, n),
                          schema.Y: rng.uniform(20, 380, n), schema.R: rng.uniform(8, 25, n)})
    fabric = pd.DataFrame({schema.ID: np.arange(n), schema.PXX: rng.normal(0, 100, n),
                           schema.PXY: rng.normal(0, 60, n), schema.PYY: rng.normal(0, 100, n)})
    fabric.loc[3, schema.PXX] = np.nan             # a grain without P
    fabric.loc[4, [schema.PXX, schema.PXY, schema.PYY]] = [1e-6, 0.0, 1e-6]  # too short
    a = np.zeros((400, 500, 3), np.uint8)
    b = a.copy()
    assert ov._draw_glyphs(a, disks, fabric, s, 1) == _glyphs_before(b, disks, fabric, s, 1)
    np.testing.assert_array_equal(a, b)
    assert a.any()


def test_background_of_a_frame_with_non_finite_pixels_is_as_before():
    rng = np.random.default_rng(0)
    img = rng.uniform(0.2, 0.8, (300, 400)).astype(np.float32)
    bad = img.copy()
    bad[5, 6], bad[7, 8], bad[9, 10] = np.nan, np.inf, -np.inf
    for arr in (img, bad):
        fr = Frame(ref=None, particle=arr, fringe=arr, polarity="dark")
        want = Frame(ref=None, particle=np.nan_to_num(arr, nan=0.0, posinf=1.0, neginf=0.0),
                     fringe=None, polarity="dark")
        want.fringe = want.particle
        for s in (1.0, 0.5):
            np.testing.assert_array_equal(ov._base_image(fr, s, "fringe"),
                                          ov._base_image(want, s, "fringe"))
    assert np.isnan(bad[5, 6])          # the frame itself is not modified
