"""Force calibration of disk G^2 on synthetic diametric disks."""

from __future__ import annotations

import importlib
import json
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic import photo
from photoelastic.photo import columns as photo_columns
from photoelastic.photo.calibration import (
    Calibration,
    _disk_values,
    calibrate,
    diametric_retardation,
    render_diametric,
)


@cache
def cal_for(radius, blur=1.0, polarity="dark"):
    return calibrate(f_sigma=None, radius_px=radius, px_per_m=None, blur_sigma=blur,
                     polarity=polarity)


@cache
def newton_cal_for(radius, f_sigma=100.0, px_per_m=10000.0):
    """A calibration in newtons (cached: each radius class renders its sweep once)."""
    return calibrate(f_sigma=f_sigma, radius_px=radius, px_per_m=px_per_m)


def measure(cal, load):
    return _disk_values(load, radius_px=cal.radius_px, stencil=cal.stencil, rim=cal.rim,
                        blur_sigma=cal.blur_sigma, polarity=cal.polarity,
                        supersample=cal.supersample)


# --------------------------------------------------------------------------------
# the diametric field
# --------------------------------------------------------------------------------

@settings(deadline=None, derandomize=True, max_examples=40)
@given(t=st.floats(-0.95, 0.95), radius=st.floats(5, 80))
def test_diametric_field_matches_classic_solution(t, radius):
    """Frocht's closed forms on both diameters (D = 2R, load P, unit thickness)."""
    D, P = 2 * radius, 1.0
    x = t * radius
    sxx = 2 * P / (np.pi * D) * ((D * D - 4 * x * x) / (D * D + 4 * x * x)) ** 2
    syy = -2 * P / (np.pi * D) * (4 * D ** 4 / (D * D + 4 * x * x) ** 2 - 1)
    want_h = abs(sxx - syy) * radius / P  # sxy = 0 on the horizontal diameter
    y = t * radius
    syy_v = -2 * P / np.pi * (2 / (D - 2 * y) + 2 / (D + 2 * y) - 1 / D)
    want_v = abs(2 * P / (np.pi * D) - syy_v) * radius / P
    got = diametric_retardation(np.array([x, 0.0]), np.array([0.0, y]), radius=radius, cap=0.0)
    np.testing.assert_allclose(got, [want_h, want_v], rtol=1e-10)


def test_diametric_field_matches_synthetic_images_stress():
    stress = importlib.import_module("synthetic_images.stress")
    rng = np.random.default_rng(0)
    radius, f = 40.0, 2.5
    t = rng.uniform(0, 2 * np.pi, 200)
    rr = radius * np.sqrt(rng.uniform(0, 0.98, 200))
    x, y = rr * np.cos(t), rr * np.sin(t)
    sxx, sxy, syy = stress.disk_stress(x, y, radius=radius, angles=[-np.pi / 2, np.pi / 2],
                                       forces=[[0.0, f], [0.0, -f]], cap=0.03 * radius)
    want = stress.principal_difference(sxx, sxy, syy) * radius / f
    # same Flamant superposition and cap convention: round-off only
    np.testing.assert_allclose(diametric_retardation(x, y, radius=radius), want, rtol=1e-9)


def test_diametric_centre_and_cap():
    assert diametric_retardation(0.0, 0.0, radius=50.0, cap=0.0) == pytest.approx(4 / np.pi,
                                                                                 rel=1e-12)
    # the smooth cap 1/sqrt(rho^2 + cap^2) at rho = R
    assert diametric_retardation(0.0, 0.0, radius=50.0) == pytest.approx(
        4 / np.pi / np.sqrt(1 + 0.03 ** 2), rel=1e-12)
    assert np.isfinite(diametric_retardation(0.0, -50.0, radius=50.0))  # at a load point


@pytest.mark.parametrize("load", [0.1, 0.5, 1.3])
def test_render_centre_intensity_and_polarity(load):
    img = render_diametric(load, radius_px=30.0, blur_sigma=0.0, supersample=1)
    c = (img.shape[0] - 1) // 2
    ret = diametric_retardation(0.0, 0.0, radius=30.0)
    # THEORY: diametric centre I = sin^2(4F / (R f_sigma)) = sin^2(pi a ret)
    assert img[c, c] == pytest.approx(np.sin(np.pi * load * ret) ** 2, abs=1e-6)
    bright = render_diametric(load, radius_px=30.0, polarity="bright")
    np.testing.assert_allclose(bright, 1 - render_diametric(load, radius_px=30.0), atol=1e-6)
    with pytest.raises(ValueError, match="polarity"):
        render_diametric(load, radius_px=30.0, polarity="grey")


# --------------------------------------------------------------------------------
# calibration
# --------------------------------------------------------------------------------

def test_bright_field_has_the_same_curve():
    d, b = cal_for(20.0), cal_for(20.0, polarity="bright")
    # cos^2 = 1 - sin^2 has the same gradients: float32 round-off only
    np.testing.assert_allclose(b.g2, d.g2, rtol=1e-4, atol=1e-9)
    assert b.linear_max_g2 == pytest.approx(d.linear_max_g2, rel=1e-4)


@pytest.mark.parametrize("radius,blur", [(20.0, 1.0), (28.0, 1.0), (28.0, 0.5)])
def test_loads_recovered_inside_linear_range(radius, blur):
    cal = cal_for(radius, blur)
    o = np.asarray(cal.orders)
    g = np.asarray(cal.g2)
    lo = o[np.flatnonzero(g == cal.linear_min_g2)[0]]
    hi = o[np.flatnonzero(g == cal.linear_max_g2)[0]]
    assert lo < 1.0 < hi  # the linear range spans at least the first fringe
    rng = np.random.default_rng(int(radius))
    loads = np.geomspace(lo, hi, 7)[1:-1] * np.exp(rng.uniform(-0.04, 0.04, 5)) * np.pi / 4
    for a in loads:  # fresh loads between the sweep points
        g2, _, _ = measure(cal, a)
        want = a / cal.load_slope  # G^2 units: the linear-law G^2 of load a
        # issue target 10 %; the README claims 5 % (the curve inverse does ~1 %)
        assert cal.force(g2) == pytest.approx(want, rel=0.05)
        # the linear law stays within the 15 % that defines the range
        assert cal.force(g2, method="linear") == pytest.approx(want, rel=0.15)
        assert not cal.saturated(g2)


@pytest.mark.parametrize("radius", [20.0, 28.0])
def test_saturation_flags_loads_past_the_range(radius):
    cal = cal_for(radius)
    o = np.asarray(cal.orders)
    g = np.asarray(cal.g2)
    peak = o[np.argmax(g)]
    g2, _, k = measure(cal, 1.1 * peak * np.pi / 4)
    assert g2 > cal.linear_max_g2 and cal.saturated(g2)
    # past the plateau G^2 falls back into the linear range: G^2 alone cannot tell, the
    # fringe wavenumber does
    g2, _, k = measure(cal, 2.0 * peak * np.pi / 4)
    assert cal.linear_min_g2 <= g2 < cal.linear_max_g2 and not cal.saturated(g2)
    assert cal.saturated(g2, wavenumber=k)
    # fine texture on an unloaded disk: high wavenumber but G^2 below the range
    assert not cal.saturated(0.5 * cal.linear_min_g2, wavenumber=0.6)
    lo = o[np.flatnonzero(g == cal.linear_min_g2)[0]]
    hi = o[np.flatnonzero(g == cal.linear_max_g2)[0]]
    for order in np.geomspace(0.03, hi, 6)[:-1] * 1.02:  # below the end of the range
        g2, _, k = measure(cal, order * np.pi / 4)
        assert not cal.saturated(g2, wavenumber=k), (order, lo, hi)
    assert cal.saturated(np.nan) == np.False_


def test_radius_scaling_law():
    """G^2 ~ c a with c R nearly constant: G^2 ~ F px_per_m / (f_sigma R_px^2)."""
    cr = [r / cal_for(r).load_slope for r in (20.0, 28.0, 40.0)]
    # measured c R = 0.230, 0.221, 0.218 (R = 20, 28, 40 px; see scripts/bench_photo.py):
    # the 1/R law holds to ~6 % over this range
    assert max(cr) / min(cr) < 1.08


def test_newtons_with_scale_and_forces_sweep():
    f_sigma, px_per_m, r = 200.0, 4000.0, 20.0
    cal = calibrate(f_sigma=f_sigma, radius_px=r, px_per_m=px_per_m)
    assert cal.units == "N"
    r_m = r / px_per_m
    assert cal.slope == pytest.approx(cal.load_slope * r_m * f_sigma, rel=1e-12)
    assert cal.newtons(1.0) == pytest.approx(r_m * f_sigma)
    # an explicit sweep in newtons over the same loads gives the same curve
    forces = np.asarray(cal.orders) * np.pi / 4 * r_m * f_sigma
    cal2 = calibrate(f_sigma=f_sigma, radius_px=r, px_per_m=px_per_m, forces=forces[::2])
    np.testing.assert_allclose(cal2.g2, cal.g2[::2], rtol=1e-6)
    assert cal2.slope == pytest.approx(cal.slope, rel=0.05)  # fewer points, same fit range
    g2, _, _ = measure(cal, 0.6)
    assert cal.force(g2) == pytest.approx(0.6 * r_m * f_sigma, rel=0.10)
    assert np.isnan(cal_for(20.0).newtons(1.0))


def test_provenance_round_trip():
    cal = cal_for(20.0)
    d = json.loads(json.dumps(cal.to_dict()))
    back = Calibration.from_dict(d)
    assert back == cal
    assert "central4" in cal.convention and "0.1" in cal.convention
    with pytest.raises(ValueError, match="unknown key"):
        Calibration.from_dict({**d, "colour": 1})


def test_calibrate_errors():
    with pytest.raises(ValueError, match="newtons"):
        calibrate(f_sigma=None, radius_px=20.0, px_per_m=None, forces=[1, 2, 3])
    with pytest.raises(ValueError, match="radius"):
        calibrate(f_sigma=None, radius_px=2.0, px_per_m=None)
    with pytest.raises(ValueError, match="positive"):
        calibrate(f_sigma=-1.0, radius_px=20.0, px_per_m=1.0)
    with pytest.raises(ValueError, match="method"):
        cal_for(20.0).force(1.0, method="spline")


def test_bidisperse_disk_columns_pick_their_class_in_newtons():
    # In G^2 units a class's force is ~ its G^2 whichever class converts it (c a with
    # c = 1 / load_slope), so only newtons tell the classes apart: the same G^2 is a load
    # ~1.4x larger on a 28 px disk's curve than on a 20 px one's (c R ~ constant), and
    # F = a R_m f_sigma scales with R again.
    import pandas as pd

    from photoelastic import schema

    fs, ppm = 100.0, 10000.0
    small, large = newton_cal_for(20.0, fs, ppm), newton_cal_for(28.0, fs, ppm)
    load = 0.8  # centre order 1.02: inside both classes' linear ranges
    imgs = [render_diametric(load, radius_px=r) for r in (20.0, 28.0)]
    h = max(im.shape[0] for im in imgs)
    frame = np.zeros((h, sum(im.shape[1] for im in imgs)), np.float32)
    xs, ys, x0 = [], [], 0
    for im in imgs:  # both disks in one frame, apart (margins of 4 px each)
        y0 = (h - im.shape[0]) // 2
        frame[y0:y0 + im.shape[0], x0:x0 + im.shape[1]] = im
        c = (im.shape[0] - 1) / 2
        xs.append(x0 + c)
        ys.append(y0 + c)
        x0 += im.shape[1]
    radii = np.array([20.0, 28.0])
    disks = pd.DataFrame({schema.ID: [0, 1], schema.X: xs, schema.Y: ys, schema.R: radii})
    want = load * radii / ppm * fs  # F = a R_m f_sigma, N
    for cals, picked in (([small, large], [0, 1]), ([large, small], [1, 0])):
        out = photo.disk_columns(disks, photo.g2_map(frame), calibration=cals)
        # the curve inverse recovers its own class's renders to ~1 %; the other class's
        # curve gives 2.08x (20 px disk) or 0.495x (28 px disk)
        np.testing.assert_allclose(out[schema.FORCE], want, rtol=0.03)
        # the nearest radius on a log scale picks each disk's class, in either list order
        np.testing.assert_array_equal(photo_columns._pick_calibration(cals, radii)[1], picked)
    # the boundary is the geometric mean sqrt(20 * 28) = 23.66 px
    np.testing.assert_array_equal(
        photo_columns._pick_calibration([small, large], np.array([1.0, 23.5, 23.8, 100.0]))[1],
        [0, 0, 1, 1])


@pytest.mark.parametrize("noise", [0.0, 0.02])
@pytest.mark.parametrize("radius", [20.0, 28.0])
def test_generator_diametric_disks_recovered(radius, noise):
    """Disks rendered by synthetic_images (its own cap, sampling, extinction, noise)."""
    pd = importlib.import_module("pandas")
    render = importlib.import_module("synthetic_images.render")
    packings = importlib.import_module("synthetic_images.packings")
    from photoelastic import schema

    fs, ppm = 100.0, 10000.0
    cal = newton_cal_for(radius, fs, ppm)
    o, g = np.asarray(cal.orders), np.asarray(cal.g2)
    lo = o[np.flatnonzero(g == cal.linear_min_g2)[0]]
    hi = o[np.flatnonzero(g == cal.linear_max_g2)[0]]
    c = 3 * radius
    disks = pd.DataFrame({schema.ID: [0], schema.X: [c], schema.Y: [c], schema.R: [radius]})
    for order in np.geomspace(lo, hi, 5)[:-1] * 1.01:  # inside the range
        f = order * np.pi / 4 * (radius / ppm) * fs  # N
        loads = pd.DataFrame({schema.LOAD: [0, 1], schema.X: [c, c],
                              schema.Y: [c - radius, c + radius], schema.FX: [0.0, 0.0],
                              schema.FY: [f, -f], schema.DISK: [0, 0]})
        pk = packings.Packing(disks=disks, contacts=packings.empty_contacts(), loads=loads)
        opts = render.RenderOptions(shape=(int(6 * radius),) * 2, f_sigma=fs, px_per_m=ppm,
                                    layout="paired", noise=noise, bit_depth=0)
        fr = render.render(pk, opts, rng=0).fringe
        out = photo.disk_columns(disks, photo.g2_map(fr), calibration=cal, fringe=fr,
                                 noise=None)
        # issue target 10 %; the README claims 5 % (measured: -4.5 % .. +2 %; the
        # generator caps the contacts at 1.5 px and samples pixels its own way)
        assert out[schema.FORCE].iloc[0] == pytest.approx(f, rel=0.05), order
        assert not out[schema.SATURATED].iloc[0], order


def test_a_sweep_without_a_linear_range_is_refused():
    # only the seed point lies within 15 % of the through-origin fit: the whole rising
    # branch was reported as the linear range (fit deviations -0.998 .. -0.40)
    from photoelastic.photo.calibration import _linear_range
    with pytest.raises(ValueError, match="no linear range"):
        _linear_range(np.array([0.1, 1.0, 3.0, 6.0]), np.array([1e-4, 0.5, 0.9, 1.0]), 0.15)
    # a sweep that has one: the run is the points within tolerance
    a = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 8.0])
    c, run = _linear_range(a, np.minimum(2.0 * a, 5.0), 0.15)
    assert c == pytest.approx(2.0) and run == (0, 4)
