"""Real-frame tests for photoelastic.detect (skipped when ../shared/data/real is absent).

None of the frames has ground truth; PeGS2's detections of pegs-step09 are a peer's answer.
"""

from __future__ import annotations

import functools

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
    # rim=False: the steepest point of the rim's ramp, which PeGS2's imfindcircles aims at
    # too; the default moves radii to the physical edge (~1.9 px out here), which
    # tests/e2e/test_real_truth.py checks against our truth table
    return detect.disks(red, radius_range=(45, 80), rim=False), ref


def test_pegs_all_29_found(pegs):
    det, ref = pegs
    assert len(det) == 29
    d, j = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(ref[:, :2])
    assert len(set(j)) == 29
    # one-to-one and within 3 px (PeGS2 radii are whole pixels; its centres scatter ~1 px)
    assert d.max() < 3.0
    assert np.abs(det[schema.R].to_numpy()[j] - ref[:, 2]).max() < 2.0


@pytest.mark.xfail(strict=True, reason="target: all 29 within 1.5 px of PeGS2; measured 22/29 "
                   "(median 1.0 px, max 2.0 px, no common offset). At the 7 that differ PeGS2's "
                   "circle sits off the visible rim: mean |rim residual| 1.31 px vs ours 0.84 px "
                   "(test_pegs_circles_sit_on_the_rim); PeGS2 is the one that is off there")
def test_pegs_within_1p5_px_of_pegs2(pegs):
    det, ref = pegs
    d, _ = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(ref[:, :2])
    assert (d <= 1.5).all()


def rim_residuals(img, circ, *, n_rays=180, window=6.0, gap=4.0):
    """Per circle, (mean |e|, mean |e - mean e|) px, e = offset along each ray from the circle
    to the rim's steepest outward drop (1 px-smoothed img, within +-window px).

    Rays whose rim point lies within ``gap`` px of another circle's rim (contacts) are left
    out. The second figure ignores a common radius offset (PeGS2's radii are whole pixels):
    it measures how well the circle's centre sits on the rim.
    """
    sm = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0)
    t = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    off = np.arange(-window, window + 1e-6, 0.25)
    out = []
    for i, (x, y, r) in enumerate(circ):
        rho = r + off
        mx = (x + c[:, None] * rho[None]).astype(np.float32)
        my = (y + s[:, None] * rho[None]).astype(np.float32)
        p = cv2.remap(sm, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=float("nan"))
        drop = p[:, :-2] - p[:, 2:]
        k = np.argmax(np.where(np.isnan(drop), -np.inf, drop), axis=1)
        e = off[1:-1][k]
        others = np.delete(circ, i, axis=0)
        near = (np.hypot(x + r * c[:, None] - others[None, :, 0],
                         y + r * s[:, None] - others[None, :, 1]) - others[None, :, 2]).min(axis=1)
        use = (near > gap) & np.isfinite(p).all(axis=1)
        out.append((np.abs(e[use]).mean(), np.abs(e[use] - e[use].mean()).mean()))
    return np.array(out)


def test_pegs_circles_sit_on_the_rim(pegs, real_dir):
    # Where we and PeGS2 differ by > 1.5 px, who is on the visible rim? The rim in the red
    # channel is a soft 6-8 px ramp; its steepest point is the edge both methods aim at.
    det, ref = pegs
    red = _rgb(real_dir / "pegs-step09" / "pegs2-Step09-0001.tif")[..., 0]
    d, j = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(ref[:, :2])
    ours = det[[schema.X, schema.Y, schema.R]].to_numpy()[j]
    ro, rp = rim_residuals(red, ours), rim_residuals(red, ref[:, :3])
    far = d > 1.5
    assert far.sum() >= 1
    # measured: 0.84 vs 1.31 px at the 7 far disks; 0.79 vs 1.02 px centre-only over all 29
    assert ro[far, 0].mean() < 0.75 * rp[far, 0].mean()
    assert ro[far, 1].mean() < 0.75 * rp[far, 1].mean()
    assert (ro[:, 1] <= rp[:, 1] + 0.05).all()  # ours at least as close on every disk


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


@functools.lru_cache(maxsize=1)
def _incline_cached(path):
    grey = _rgb(path)
    return grey, detect.disks(grey, radius_range=(14, 30))


def _incline(real_dir):
    """(grey image, disks) of incline-flow, detected once for the tests below."""
    return _incline_cached(real_dir / "incline-flow" / "Rawimg.tif")


@pytest.mark.slow
def test_incline_flow_fringe_only_finds_hundreds(real_dir):
    grey, det = _incline(real_dir)
    # the empty black top must stay empty; measured 399 (396 before the first-pass
    # suppression change, 393 before the fringe-only work of issue 3, of which 10 were holes
    # in the background; 397 before the edge-width fix)
    assert len(det) >= 385
    assert (det[schema.Y] > 150).all()
    # No "disk" is a hole between disks: its interior (median within 0.7 r, 1 px-smoothed)
    # would sit at the black background's level. Measured: holes 0.000, the dimmest real
    # disks 0.031 (of full scale).
    sm = cv2.GaussianBlur(grey, (0, 0), 1.0)
    yy, xx = np.mgrid[:grey.shape[0], :grey.shape[1]]
    med = [np.median(sm[(xx - d.x) ** 2 + (yy - d.y) ** 2 < (0.7 * d.r) ** 2])
           for d in det.itertuples()]
    assert min(med) > 0.01


def test_incline_flow_region_counted_by_eye(real_dir):
    # x in [400, 600), y in [400, 600): 21 disk centres by eye (unloaded disks), all found and
    # nothing else (overlay checked at 3x); one disk of slack for a centre on the box edge.
    _, det = _incline(real_dir)
    inbox = det[schema.X].between(400, 600, inclusive="left") \
        & det[schema.Y].between(400, 600, inclusive="left")
    assert 20 <= inbox.sum() <= 22


@pytest.mark.xfail(strict=True, reason="target: the source's ~500-600 disks; measured 399. The "
                   "frame holds only ~405-415: after detection the lit area no circle covers "
                   "has room for 10-16 more disk cores (bright loaded disks in the force-chain "
                   "region), and 4 regions of 200x200 px counted by eye hold 19-25 disks each "
                   "over a ~0.72 Mpx packed area; see docs/detection.md")
def test_incline_flow_finds_the_source_count(real_dir):
    _, det = _incline(real_dir)
    assert len(det) >= 500


def test_brightfield_colour_frame_via_chroma(real_dir):
    rgb = _rgb(real_dir / "brightfield-box" / "image.jpg")
    det = detect.disks(detect.chroma(rgb), radius_range=(28, 45))
    # ~45 disks by eye (fringed and unfringed); the blank white top holds none
    assert 38 <= len(det) <= 48
    assert (det[schema.Y] > 380).all()
