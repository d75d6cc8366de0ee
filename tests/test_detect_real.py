"""Real-frame tests for photoelastic.detect (skipped when ../shared/data/real is absent).

None of the frames has ground truth; PeGS2's detections of pegs-step09 are a peer's answer.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from photoelastic import detect, schema

pytestmark = pytest.mark.real


def _rgb(path):
    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert im is not None, path
    return (im[..., ::-1] if im.ndim == 3 else im).astype(np.float32) / 255.0


@pytest.fixture
def pegs(real_dir):
    red = _rgb(real_dir / "pegs-step09" / "pegs2-Step09-0001.tif")[..., 0]  # particles
    ref = np.loadtxt(real_dir / "pegs-step09" / "pegs2-Step09-0001_centers.txt", delimiter=",")
    ref[:, :2] -= 1.0  # MATLAB 1-based -> pixel-centre 0-based
    return detect.disks(red, radius_range=(45, 80)), ref


def test_pegs_all_29_found(pegs):
    det, ref = pegs
    assert len(det) == 29
    d, j = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(ref[:, :2])
    assert len(set(j)) == 29
    # one-to-one and within 3 px (PeGS2 radii are whole pixels; its centres scatter ~1 px)
    assert d.max() < 3.0
    assert np.abs(det[schema.R].to_numpy()[j] - ref[:, 2]).max() < 2.0


@pytest.mark.xfail(strict=True, reason="target: all 29 within 1.5 px of PeGS2; measured 22/29 "
                   "(median 1.0 px, max 2.0 px, no common offset)")
def test_pegs_within_1p5_px_of_pegs2(pegs):
    det, ref = pegs
    d, _ = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(ref[:, :2])
    assert (d <= 1.5).all()


def test_bar_descent_ignores_walls_bar_and_clamp(real_dir):
    # one frame at half resolution keeps the test fast; radii ~ 80 px -> ~ 40 px
    rgb = _rgb(real_dir / "bar-descent" / "frame_150.jpg")
    red = cv2.resize(rgb[..., 0], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    det = detect.disks(red, radius_range=(32, 48))
    inner = det[~det[schema.BORDER]]
    # every interior disk lies inside the cell (at half size: inner walls at x ~ 575 and
    # ~ 1445 px, y ~ 290-1020 px)
    assert inner[schema.X].between(560, 1445).all() and inner[schema.Y].between(280, 1025).all()
    assert 60 <= len(inner) <= 75  # ~66 disks by eye


def test_incline_flow_fringe_only_finds_hundreds(real_dir):
    grey = _rgb(real_dir / "incline-flow" / "Rawimg.tif")
    det = detect.disks(grey, radius_range=(14, 30))
    # the empty black top must stay empty; measured 397 (the source says 500-600: the
    # target is not met, see test_incline_flow_finds_the_source_count)
    assert len(det) >= 380
    assert (det[schema.Y] > 150).all()


@pytest.mark.xfail(strict=True, reason="target: the source's ~500-600 disks; measured 397 "
                   "(unloaded disks with a dark rim are missed on fringe light alone)")
def test_incline_flow_finds_the_source_count(real_dir):
    grey = _rgb(real_dir / "incline-flow" / "Rawimg.tif")
    assert len(detect.disks(grey, radius_range=(14, 30))) >= 500


def test_brightfield_colour_frame_via_chroma(real_dir):
    rgb = _rgb(real_dir / "brightfield-box" / "image.jpg")
    det = detect.disks(detect.chroma(rgb), radius_range=(28, 45))
    # ~45 disks by eye (fringed and unfringed); the blank white top holds none
    assert 38 <= len(det) <= 48
    assert (det[schema.Y] > 380).all()
