"""Radii at the physical edge behind an optical rim (photoelastic.detect.rim)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from photoelastic import detect, schema
from photoelastic.detect.rim import rim_offset
from synthetic_images import RenderOptions, make_scene


def _bias(edge_dark: float, edge_width: float, *, rim: bool, seed: int = 2):
    sc = make_scene("jammed", n=120, loads=[{"disk": "top-centre", "fx": 0, "fy": 0.5}],
                    render=RenderOptions(layout="channels", noise=0.05, edge_dark=edge_dark,
                                         edge_width=edge_width), rng=seed)
    img = sc.rendered.images["frame"][..., 0].astype(np.float32) / 255.0
    t = sc.packing.disks
    d = detect.disks(img, radius_range=(18, 31), rim=rim)
    _, j = cKDTree(t[[schema.X, schema.Y]].to_numpy()).query(d[[schema.X, schema.Y]].to_numpy())
    return float((d[schema.R].to_numpy() - t[schema.R].to_numpy()[j]).mean()), len(d), len(t)


@pytest.mark.parametrize("edge_dark, edge_width", [
    (0.3, 1.5), (0.5, 1.5), (0.5, 3.0),   # dark bands inside the edge, 30-50 % contrast
    (-0.3, 1.5),                           # a bright band inside the edge
])
def test_rimmed_disks_get_their_physical_radius(edge_dark, edge_width):
    # the truth radius is the physical edge; without the correction the fits sit on the
    # band's steepest part (measured -0.41, -0.73, -0.77, +0.21 px); the target of the
    # issue is |bias| <= 0.3 px (measured with it: -0.05, -0.15, -0.03, +0.03 px)
    before, n, nt = _bias(edge_dark, edge_width, rim=False)
    after, n2, _ = _bias(edge_dark, edge_width, rim=True)
    assert n == n2 == nt
    assert abs(after) <= 0.3, (before, after)
    assert abs(after) < 0.5 * abs(before), (before, after)


def test_plain_rims_are_left_alone():
    # no rim: the band model does not describe the profile clearly better, no offset
    before, _, _ = _bias(0.0, 1.5, rim=False)
    after, _, _ = _bias(0.0, 1.5, rim=True)
    assert after == before


def test_too_few_disks_give_no_correction():
    img = np.zeros((50, 50), np.float32)
    fit = rim_offset(img, [25.0], [25.0], [10.0])
    assert fit.offset == 0.0 and fit.n_disks == 0


def test_correct_rim_is_what_disks_does():
    # the pipeline detects with rim=False and applies detect.correct_rim to keep the fit for
    # frame.json: the same radii as detect.disks(rim=True) (the fit runs on the normalised
    # image there; an affine change of intensities moves it by round-off of the solver)
    sc = make_scene("jammed", n=80, render=RenderOptions(layout="channels", noise=0.05,
                                                         edge_dark=0.5, edge_width=1.5), rng=4)
    img = sc.rendered.images["frame"][..., 0].astype(np.float32) / 255.0
    on = detect.disks(img, radius_range=(18, 31))
    off = detect.disks(img, radius_range=(18, 31), rim=False)
    fixed, fit = detect.correct_rim(img, off, rmin=18)
    assert fit.offset > 0.3
    np.testing.assert_allclose(fixed[schema.R], on[schema.R], atol=0.01)
    assert (fixed[schema.BORDER] == on[schema.BORDER]).all()

