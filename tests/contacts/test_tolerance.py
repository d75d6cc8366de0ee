"""The touching gap measured from a frame's neighbour gaps (photoelastic.contacts.tolerance)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from photoelastic import contacts, schema
from photoelastic.contacts import calibrate_gap, find_contacts
from photoelastic.contacts.tolerance import GapCalibration


def _lattice(gap: float, r: float = 20.0, n: int = 8, jitter: float = 0.0, rng=0):
    """Triangular lattice of disks of radius r whose neighbours' surface gap is ``gap`` px
    (centres jittered by ``jitter`` px)."""
    g = np.random.default_rng(rng)
    a = 2 * r + gap
    xs, ys = [], []
    for row in range(n):
        for col in range(n):
            xs.append(60 + col * a + (row % 2) * a / 2)
            ys.append(60 + row * a * np.sqrt(3) / 2)
    x = np.array(xs) + jitter * g.normal(size=len(xs))
    y = np.array(ys) + jitter * g.normal(size=len(ys))
    return x, y, np.full(len(x), r)


@pytest.mark.parametrize("gap", [-1.0, 0.0, 1.5, 3.0])
def test_the_touching_peak_is_the_lattice_gap(gap):
    # a radius bias b common to the frame shows as a peak at -2 b; jitter 0.1 px per
    # coordinate gives gaps spread by ~0.14 px: the offset within 0.05 px
    x, y, r = _lattice(gap, jitter=0.1)
    cal = calibrate_gap(x, y, r)
    assert cal.peak and cal.mode == "auto"
    assert abs(cal.offset - gap) < 0.05, cal
    assert cal.width < 0.3
    # the candidates reach 4 widths or the margin (0.03 diameters) beyond the peak
    assert cal.tol == pytest.approx(cal.offset + max(4 * cal.width, 0.03 * 40), abs=1e-12)


def test_no_touching_peak_in_random_disks_warns_and_falls_back(caplog):
    # uniform random centres: a continuum of gaps, no peak (8 seeds checked when written)
    rng = np.random.default_rng(1)
    x, y, r = rng.uniform(0, 600, 300), rng.uniform(0, 600, 300), rng.uniform(8, 20, 300)
    with caplog.at_level("WARNING", logger="photoelastic.contacts"):
        cal = calibrate_gap(x, y, r)
    assert not cal.peak and cal.offset == 0.0
    assert cal.tol == pytest.approx(0.03 * 2 * r.mean())
    assert any("no touching peak" in rec.getMessage() for rec in caplog.records)


def test_few_disks_are_not_calibrated():
    x, y, r = _lattice(2.0, n=3)
    cal = calibrate_gap(x, y, r)
    assert not cal.peak and cal.offset == 0.0


def test_a_common_radius_bias_keeps_every_contact():
    # radii 1.5 px short (an optical rim): every touching pair shows a 3 px gap, beyond a
    # fixed 0.03-diameter tolerance (1.2 px); the calibrated gap keeps all of them
    x, y, r = _lattice(0.0, jitter=0.05)
    short = pd.DataFrame({schema.ID: np.arange(len(x)), schema.X: x, schema.Y: y,
                          schema.R: r - 1.5})
    fixed = find_contacts(short, validate=False, calibrate=False)
    auto = find_contacts(short, validate=False)
    full = find_contacts(short.assign(r=r), validate=False, calibrate=False)
    assert len(fixed) == 0
    pairs = {(i, j) for i, j in zip(auto[schema.I], auto[schema.J])}
    assert pairs == {(i, j) for i, j in zip(full[schema.I], full[schema.J])}


def test_the_calibration_round_trips_through_json():
    cal = GapCalibration(1.25, 0.2, 2.5, True, 40, "auto")
    assert GapCalibration.from_dict(json.loads(json.dumps(cal.to_dict()))) == cal
    nan = contacts.fixed_gap(np.array([10.0, 12.0]), 0.03)
    d = json.loads(json.dumps(nan.to_dict()))
    assert d["width"] is None and GapCalibration.from_dict(d).tol == nan.tol


def test_bad_disks_do_not_spoil_the_calibration():
    # a NaN or zero radius is left out, as find_contacts leaves it out
    x, y, r = _lattice(1.5, jitter=0.05)
    r = r.copy()
    r[3], r[7] = np.nan, 0.0
    cal = calibrate_gap(x, y, r)
    assert cal.peak and np.isfinite(cal.tol) and abs(cal.offset - 1.5) < 0.05
    bad = GapCalibration(0.0, float("nan"), float("nan"), False, 0, "auto")
    disks = pd.DataFrame({schema.ID: np.arange(len(x)), schema.X: x, schema.Y: y,
                          schema.R: 20.0})
    with pytest.raises(ValueError, match="gap_tol"):
        find_contacts(disks, validate=False, gap_tol=bad)
    assert GapCalibration.from_dict(json.loads(json.dumps(bad.to_dict()))).mode == "auto"


def test_an_unloaded_frame_has_no_loaded_disks():
    # G^2 of pure noise: the top quartile is not "loaded" (below 3 x the median)
    rng = np.random.default_rng(0)
    disks = pd.DataFrame({schema.ID: np.arange(200), schema.G2: 1e-4 * (1 + 0.1 *
                                                                        rng.standard_normal(200)),
                          schema.BORDER: False})
    assert contacts.loaded_without_contacts(disks, None).tolist() == []


def test_loaded_disks_without_two_contacts_are_flagged():
    disks = pd.DataFrame({schema.ID: np.arange(8), schema.G2: [9.0, 8, 7, 1, 1, 1, 1, 1],
                          schema.BORDER: [False, False, True] + [False] * 5})
    c = pd.DataFrame({schema.I: [0, 0, 1, 3], schema.J: [1, -1, 4, 4],
                      schema.VALID: [True, True, False, True]})
    # disk 0: two valid contacts (one a wall); disk 1: one valid; disk 2: border-cut
    assert contacts.loaded_without_contacts(disks, c).tolist() == [1]
    assert contacts.loaded_without_contacts(disks, None).tolist() == [0, 1]
