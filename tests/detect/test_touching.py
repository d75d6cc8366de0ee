"""The touching peak of the neighbour gaps and the radius correction it measures
(photoelastic.detect.touching; docs/detection.md step 11)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import detect, schema
from photoelastic.detect import touching
from photoelastic.detect.touching import touch_offset, touching_peak


def _lattice(r=20.0, rows=10, cols=12, jitter=0.05, seed=0):
    """A triangular lattice of touching disks (centre spacing 2 r) with centre noise (px)."""
    g = np.random.default_rng(seed)
    xs, ys = [], []
    for i in range(rows):
        for j in range(cols):
            xs.append(50.0 + 2 * r * j + (r if i % 2 else 0.0))
            ys.append(50.0 + np.sqrt(3.0) * r * i)
    x = np.asarray(xs) + g.normal(0, jitter, len(xs))
    y = np.asarray(ys) + g.normal(0, jitter, len(ys))
    return x, y, np.full(len(x), r)


@pytest.mark.parametrize("short", [0.3, 0.6, 1.5])
def test_short_radii_are_measured_by_the_gap_of_touching_pairs(short):
    # every radius short by `short`: touching pairs show a gap of 2 x short; the peak's
    # median is read to ~0.05 px (the centre noise is 0.05 px, the histogram bin 0.05 px)
    x, y, r = _lattice()
    peak = touching_peak(x, y, r - short)
    assert peak is not None and peak.offset == pytest.approx(2 * short, abs=0.05)
    assert touch_offset(x, y, r - short) == pytest.approx(short, abs=0.03)


def test_overlapping_pairs_take_back_only_a_rim_correction():
    # radii long by 0.6 px: touching pairs overlap by 1.2 px. Without a rim correction that
    # is ambiguous (disks overlapping in projection) and left alone; after a rim correction
    # that moved the radii outward, as much of it is taken back as the overlap shows
    x, y, r = _lattice()
    assert touch_offset(x, y, r + 0.6) == 0.0
    assert touch_offset(x, y, r + 0.6, rim=1.0) == pytest.approx(-0.6, abs=0.03)
    assert touch_offset(x, y, r + 0.6, rim=0.3) == pytest.approx(-0.3, abs=1e-12)
    assert touch_offset(x, y, r + 0.6, rim=-0.5) == 0.0


def test_no_touching_pairs_no_correction():
    # a dilute frame: disks 0.5-2 diameters apart have no touching peak
    g = np.random.default_rng(1)
    pts = []
    while len(pts) < 60:
        p = g.uniform(0, 1500, 2)
        if all(np.hypot(*(p - q)) > 60.0 for q in pts):
            pts.append(p)
    x, y = np.asarray(pts).T
    r = np.full(len(x), 20.0)
    assert touching_peak(x, y, r) is None and touch_offset(x, y, r) == 0.0


def test_small_and_out_of_reach_corrections():
    x, y, r = _lattice()
    # below MIN_TOUCH (0.1 px): within the peak's resolution, not applied
    assert touch_offset(x, y, r - 0.04) == 0.0
    # the peak is sought within 0.15 d = 6 px of gap on r 20: radii 2.5 px short (5 px gap)
    # are measured, 4 px short (8 px gap) are beyond the search: no peak, no correction
    assert touch_offset(x, y, r - 2.5) == pytest.approx(2.5, abs=0.03)
    assert touching_peak(x, y, r - 4.0) is None and touch_offset(x, y, r - 4.0) == 0.0


def test_too_few_disks():
    x, y, r = _lattice(rows=2, cols=4)
    assert touching_peak(x, y, r) is None


@pytest.mark.slow
def test_halo_rung_radii_within_the_target(monkeypatch):
    # rim_halo (a dark band inside the edge and a bright halo outside): the band model
    # alone leaves the radii -0.42 px short on average over seeds 1-2 (2026-12-22); the
    # touching pairs bring them within the 0.3 px target of issue 20 (measured -0.11)
    from synthetic_images.realism import rung_scene
    from synthetic_images.truth import match_disks

    def bias(seed):
        sc = rung_scene("rim_halo", n=200, seed=seed,
                        loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.5}],
                        base={"noise": 0.05})
        img = sc.rendered.particle.astype(np.float32)
        t = sc.packing.disks
        d = detect.disks(img, radius_range=(18.0, 31.0))
        ti, di = match_disks(d, t[schema.X], t[schema.Y], t[schema.R])
        return float(np.mean(d[schema.R].to_numpy()[di] - t[schema.R].to_numpy()[ti]))

    with_touch = bias(1)
    assert abs(with_touch) <= 0.3, with_touch
    monkeypatch.setattr(touching, "MIN_TOUCH", np.inf)
    assert bias(1) < -0.3                              # the test can fail without the step


def test_correct_rim_applies_and_records_the_touching_step():
    # the pipeline's correct_rim (detect.disks(rim=True) runs the same apply_rim): a frame
    # without a rim to fit (a blank image), radii 0.5 px short: the touching step alone
    x, y, r = _lattice(rows=8, cols=8)
    d = pd.DataFrame({schema.X: x, schema.Y: y, schema.R: r - 0.5,
                      schema.BORDER: np.zeros(len(x), bool)})
    img = np.zeros((400, 700), np.float32)
    out, fit = detect.correct_rim(img, d, rmin=15.0)
    assert fit.offset == 0.0 and fit.touch == pytest.approx(0.5, abs=0.03)
    np.testing.assert_allclose(out[schema.R], r - 0.5 + fit.touch)
