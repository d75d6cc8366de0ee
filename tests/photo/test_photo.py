"""G^2 maps, per-disk and per-contact G^2, loaded-minus-unloaded signal."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from photoelastic import photo, schema
from photoelastic.photo import disks as photo_disks
from photoelastic.photo import g2 as photo_g2


def brute_disk_mean(f, x, y, r, rim):
    """Reference: mean over pixel centres within the shrunk radius (finite pixels only)."""
    h, w = f.shape
    yy, xx = np.mgrid[:h, :w]
    m = ((xx - x) ** 2 + (yy - y) ** 2 <= photo.inner_radius(r, rim=rim) ** 2) & np.isfinite(f)
    return f[m].mean() if m.any() else np.nan


@pytest.mark.parametrize("stencil", ["central4", "sobel"])
@pytest.mark.parametrize("angle", [0.0, 0.3, np.pi / 4, 2.0])
def test_g2_map_ramp_gives_half_slope_squared(stencil, angle):
    s = 0.01  # intensity per px
    yy, xx = np.mgrid[:40, :50].astype(np.float64)
    img = s * (xx * np.cos(angle) + yy * np.sin(angle))
    g = photo.g2_map(img, stencil=stencil)
    # interior pixels are exact for a linear ramp (float32 round-off only)
    np.testing.assert_allclose(g[2:-2, 2:-2], s * s / 2, rtol=1e-4)


@settings(deadline=None, derandomize=True, max_examples=20)
@given(h=st.integers(1, 40), w=st.integers(1, 40), seed=st.integers(0, 100))
def test_g2_map_central4_matches_the_stencil_definition(h, w, seed):
    img = np.random.default_rng(seed).random((h, w)).astype(np.float32)
    p = np.pad(img.astype(np.float64), 1, mode="edge")  # borders replicate the edge pixels
    diag = 1.0 / (2.0 * np.sqrt(2.0))
    want = ((p[1:-1, 2:] - p[1:-1, :-2]) ** 2 / 4 + (p[2:, 1:-1] - p[:-2, 1:-1]) ** 2 / 4
            + ((p[2:, 2:] - p[:-2, :-2]) * diag) ** 2
            + ((p[2:, :-2] - p[:-2, 2:]) * diag) ** 2) / 4
    # float32 arithmetic on values in [0, 1]
    np.testing.assert_allclose(photo.g2_map(img), want, atol=2e-6)


def test_g2_map_rejects_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        photo.g2_map(np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match="stencil"):
        photo.g2_map(np.zeros((3, 3)), stencil="nope")
    assert np.isfinite(photo.g2_map(np.full((5, 5), np.nan))).all()


@settings(deadline=None, derandomize=True, max_examples=60)
@given(x=st.floats(-15, 95), y=st.floats(-15, 75), r=st.floats(0.5, 30),
       rim=st.floats(0, 0.5), dtype=st.sampled_from([np.float32, np.float64]))
def test_disk_g2_matches_brute_force(x, y, r, rim, dtype):
    rng = np.random.default_rng(3)
    f = rng.random((60, 80)).astype(dtype)
    f[7, 9] = np.nan
    yy, xx = np.mgrid[:60, :80]
    d = np.hypot(xx - x, yy - y)
    # a pixel centre within round-off of the circle may fall either way
    assume(not np.any(np.abs(d - photo.inner_radius(r, rim=rim)) < 1e-6))
    got = photo.disk_g2(f, np.array([[x, y, r]]), rim=rim)[0]
    want = brute_disk_mean(f.astype(np.float64), x, y, r, rim)
    if np.isnan(want):
        assert np.isnan(got)
    else:
        # float32 input is summed in float64 from float32 values: round-off only
        assert got == pytest.approx(want, rel=1e-6 if dtype == np.float32 else 1e-12)


def test_disk_g2_rim_and_inputs():
    # the rim exclusion is max(rim r, 1.5 px)
    np.testing.assert_allclose(photo.inner_radius([10.0, 40.0], rim=0.1), [8.5, 36.0])
    f = np.zeros((50, 50))
    yy, xx = np.mgrid[:50, :50]
    f[(xx - 25) ** 2 + (yy - 25) ** 2 > 8.5 ** 2] = 1.0  # hot rim outside the kept region
    df = pd.DataFrame({schema.X: [25.0, 200.0], schema.Y: [25.0, 25.0], schema.R: [10.0, 5.0]})
    v = photo.disk_g2(f, df, rim=0.1)
    assert v[0] == 0.0 and np.isnan(v[1])  # second disk lies outside the image
    assert photo.disk_g2(f, np.zeros((0, 3))).shape == (0,)
    with pytest.raises(ValueError, match="rim"):
        photo.disk_g2(f, df, rim=1.0)


def test_disk_g2_of_a_ramp_disk_is_exact():
    s = 0.02
    yy, xx = np.mgrid[:120, :120].astype(np.float64)
    g = photo.g2_map(s * xx)
    v = photo.disk_g2(g, np.array([[40.3, 50.7, 20.0], [80.0, 70.0, 25.0]]))
    np.testing.assert_allclose(v, s * s / 2, rtol=1e-4)


@pytest.mark.parametrize("stencil", ["central4", "sobel"])
def test_reference_difference_cancels_static_light(stencil):
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[:64, :64].astype(np.float32)
    fringe = (np.sin(0.3 * xx + 0.1 * yy) ** 2 * 0.5).astype(np.float32)
    static = (0.05 + 0.002 * xx + 0.03 * rng.random((64, 64))).astype(np.float32)
    got = photo.reference_difference(fringe + static, static, stencil=stencil)
    # additive light cancels exactly: only float32 round-off of the sum remains
    np.testing.assert_allclose(got, photo.g2_map(fringe, stencil=stencil), atol=1e-6)
    d = photo.reference_difference(fringe + static, static, mode="difference_of_g2")
    assert (d >= 0).all()
    # the cross term makes difference-of-G^2 differ from the fringe G^2
    assert np.abs(d - photo.g2_map(fringe)).max() > 1e-4


def test_reference_difference_errors():
    with pytest.raises(ValueError, match="shape"):
        photo.reference_difference(np.zeros((4, 5)), np.zeros((5, 4)))
    with pytest.raises(ValueError, match="mode"):
        photo.reference_difference(np.zeros((4, 4)), np.zeros((4, 4)), mode="x")


def test_contact_columns_split_and_wall_rows():
    # two disks side by side, each with a bright patch at the shared contact
    r = 20.0
    disks = pd.DataFrame({schema.ID: [0, 1], schema.X: [40.0, 80.0], schema.Y: [40.0, 40.0],
                          schema.R: [r, r], schema.FORCE: [2.0, 4.0]})
    g2 = np.zeros((80, 130), np.float32)
    g2[30:50, 52:68] = 1.0   # around the disk-disk contact (60, 40)
    g2[52:60, 32:48] = 3.0   # around disk 0's wall contact (40, 60)
    contacts = pd.DataFrame({schema.I: [0, 0], schema.J: [1, -1], schema.X: [60.0, 40.0],
                             schema.Y: [40.0, 60.0],
                             schema.KIND: [schema.KIND_DISK, schema.KIND_WALL]})
    out = photo.contact_columns(contacts, disks, g2, probe=0.15)  # 3 px probes
    # the probes are float32 box means of a constant patch: round-off only
    np.testing.assert_allclose(out[schema.G2], [1.0, 3.0], rtol=1e-5)
    # disk 0: weights 1 (disk contact) and 3 (wall): shares 2*2*1/4 = 1 and 2*2*3/4 = 3;
    # disk 1: its only contact takes 2*4 = 8; the disk contact is the mean (1 + 8) / 2
    np.testing.assert_allclose(out[schema.FORCE], [4.5, 3.0], rtol=1e-5)
    # a contact naming a disk the table does not hold: named, not a bare KeyError
    bad = pd.concat([contacts, contacts.iloc[:1].assign(**{schema.I: 12345, schema.J: 1})])
    with pytest.raises(ValueError, match="12345"):
        photo.contact_columns(bad, disks, g2)


def test_disk_columns_without_and_with_calibration():
    from photoelastic.photo.calibration import calibrate, render_diametric

    r = 20.0
    cal = calibrate(f_sigma=None, radius_px=r, px_per_m=None)
    img = render_diametric(0.6, radius_px=r)  # centre order 4 * 0.6 / pi ~ 0.76: linear range
    c = (img.shape[0] - 1) / 2
    disks = pd.DataFrame({schema.ID: [0], schema.X: [c], schema.Y: [c], schema.R: [r]})
    g = photo.g2_map(img)
    out = photo.disk_columns(disks, g)
    assert list(out.columns) == [*disks.columns, schema.G2]
    out = photo.disk_columns(disks, g, calibration=[cal], fringe=img)
    # uncalibrated units: the linear-law G^2 of the load, c a with c = 1 / load_slope;
    # the curve inverse is exact on its own sweep up to interpolation (~1 %)
    assert out[schema.FORCE].iloc[0] == pytest.approx(0.6 / cal.load_slope, rel=0.02)
    assert not out[schema.SATURATED].iloc[0]


def test_calibration_exported_by_photo():
    from photoelastic.photo import calibration

    assert photo.calibrate is calibration.calibrate
    with pytest.raises(AttributeError):
        photo.nothing_here  # noqa: B018


@pytest.mark.parametrize("amp,offset", [(1.0, 0.0), (0.3, 0.2), (0.05, 0.6)])
def test_disk_wavenumber_is_free_of_gain_and_offset(amp, offset):
    yy, xx = np.mgrid[:120, :120].astype(np.float64)
    lam = 24.0  # fringe period, px
    base = np.sin(np.pi * (xx * 0.8 + yy * 0.6) / lam) ** 2
    disks = np.array([[60.0, 60.0, 40.0], [30.3, 70.2, 20.0]])
    k1 = photo.disk_wavenumber(base, disks)
    k2 = photo.disk_wavenumber(amp * base + offset, disks)
    # gain and offset cancel in sqrt(G^2 / var): float32 round-off only
    np.testing.assert_allclose(k2, k1, rtol=1e-3)
    # a sin^2 fringe of period lam: var = 1/8, G^2 = |grad I|^2 / 2 = (pi / lam)^2 / 4,
    # so k = sqrt(2) pi / lam; central differences read ~3 % low at this period
    assert k1[0] == pytest.approx(np.sqrt(2) * np.pi / lam, rel=0.05)


@pytest.mark.parametrize("sigma", [0.01, 0.05])
def test_noise_sigma_and_wavenumber_noise_correction(sigma):
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[:200, :200].astype(np.float64)
    clean = 0.5 * np.sin(np.pi * xx / 14.0) ** 2
    noisy = clean + rng.normal(0, sigma, clean.shape)
    # white noise on a smooth fringe: the MAD estimate is within a few per cent
    assert photo.noise_sigma(noisy) == pytest.approx(sigma, rel=0.06)
    disks = np.array([[100.0, 100.0, 60.0]])
    k0 = photo.disk_wavenumber(clean, disks)[0]
    k = photo.disk_wavenumber(noisy, disks, noise=None)[0]
    # without the correction noise (wavenumber ~0.6 px^-1) would pull k up
    assert k == pytest.approx(k0, rel=0.05)
    flat = 0.3 + rng.normal(0, sigma, clean.shape)
    assert np.isnan(photo.disk_wavenumber(flat, disks, noise=None)[0])  # noise only


@pytest.mark.parametrize("stencil", ["central4", "sobel"])
def test_noise_g2_of_each_stencil(stencil):
    # white noise of std s: the mean G^2 the corrections remove (sobel was taken as s^2 / 4,
    # 3 s^2 / 16 measured, so every disk's G^2 was pulled down by s^2 / 16)
    s = 0.05
    noise = np.random.default_rng(4).normal(0.0, s, (400, 400))
    g = photo.g2_map(noise, stencil=stencil)[2:-2, 2:-2]
    # 160k correlated samples: the mean is within ~1 % of its expectation
    assert g.mean() / s ** 2 == pytest.approx(photo_g2.NOISE_G2[stencil], rel=0.02)


def _pegs(real_dir):
    import cv2

    base = real_dir / "pegs-step09"
    im = cv2.imread(str(base / "pegs2-Step09-0001.tif"))
    assert im is not None, "pegs2-Step09-0001.tif must be readable"
    fringe = im[:, :, 1].astype(np.float32) / 255.0  # green channel = fringes
    cen = np.loadtxt(base / "pegs2-Step09-0001_centers.txt", delimiter=",")
    disks = pd.DataFrame({schema.ID: np.arange(len(cen)), schema.X: cen[:, 0] - 1,
                          schema.Y: cen[:, 1] - 1, schema.R: cen[:, 2]})  # 1-based
    return fringe, disks


@pytest.mark.slow
@pytest.mark.real
def test_pegs_frame_disk_g2_orders_loaded_and_unloaded_disks(real_dir):
    from photoelastic.photo.calibration import calibrate

    fringe, disks = _pegs(real_dir)
    g2 = photo.g2_map(fringe)
    cals = [calibrate(f_sigma=None, radius_px=r, px_per_m=None) for r in (51.0, 73.0)]
    out = photo.disk_columns(disks, g2, calibration=cals, fringe=fringe,
                             i0=photo.fringe_amplitude(fringe, disks))
    v = out[schema.G2].to_numpy()
    assert np.isfinite(v).all()
    # by eye: disks 15, 16 and 0 show no fringes; 8, 18, 13 (central column, bottom
    # right of it) and 26 show several bright fringe lobes at their contacts
    assert v[[15, 16, 0]].max() < v.mean() < v[[8, 18, 13, 26]].min()
    # fringe orders stay below one everywhere in this frame: nothing is saturated
    assert not out[schema.SATURATED].any()


# --------------------------------------------------------------------------------
# the fast paths against the full-frame definitions they replace
# --------------------------------------------------------------------------------

def _filtered_disc_mean(f, x, y, radius):
    """Reference: disc_mean by its definition, the whole field filtered then sampled."""
    import cv2

    f = np.asarray(f, np.float32)
    rad = max(float(radius), 0.5)
    k = int(np.ceil(rad))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    kern = (xx * xx + yy * yy <= rad * rad).astype(np.float32)
    kern /= kern.sum()
    sm = cv2.filter2D(f, cv2.CV_32F, kern, borderType=cv2.BORDER_REFLECT).astype(np.float64)
    h, w = f.shape
    out = np.full(np.shape(x), np.nan)
    for n, (px, py) in enumerate(zip(x, y)):
        if 0 <= px <= w - 1 and 0 <= py <= h - 1:
            x0, y0 = min(int(px), max(w - 2, 0)), min(int(py), max(h - 2, 0))
            x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
            fx, fy = px - x0, py - y0
            out[n] = ((1 - fx) * (1 - fy) * sm[y0, x0] + fx * (1 - fy) * sm[y0, x1]
                      + (1 - fx) * fy * sm[y1, x0] + fx * fy * sm[y1, x1])
    return out


@pytest.mark.parametrize("path", ["direct", "filter"])
@settings(deadline=None, derandomize=True, max_examples=30)
@given(h=st.integers(1, 40), w=st.integers(1, 40), radius=st.floats(0.2, 25.0),
       seed=st.integers(0, 10))
def test_disc_mean_matches_the_full_frame_filter(path, h, w, radius, seed):
    rng = np.random.default_rng(seed)
    f = rng.random((h, w)).astype(np.float32)
    # points inside, on the last row/column, and outside (NaN)
    x = np.concatenate([rng.uniform(-1, w, 20), [0.0, w - 1.0, -0.5]])
    y = np.concatenate([rng.uniform(-1, h, 20), [h - 1.0, 0.0, 0.0]])
    old = photo_g2._DIRECT_FACTOR
    photo_g2._DIRECT_FACTOR = np.inf if path == "direct" else 0.0
    try:
        got = photo.disc_mean(f, x, y, radius)
    finally:
        photo_g2._DIRECT_FACTOR = old
    want = _filtered_disc_mean(f, x, y, radius)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    # values in [0, 1]: float32 filtering round-off (cv2 may use a DFT for big kernels)
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)


def test_contact_columns_direct_probes_match_the_filtered_field(monkeypatch):
    rng = np.random.default_rng(4)
    g2 = rng.random((90, 140)).astype(np.float32) ** 3
    disks = pd.DataFrame({schema.ID: [0, 1, 2], schema.X: [40.0, 80.2, 119.0],
                          schema.Y: [40.0, 41.0, 70.0], schema.R: [20.0, 20.5, 19.0],
                          schema.FORCE: [1.0, 2.0, 3.0]})
    contacts = pd.DataFrame({schema.I: [0, 1, 0, 2], schema.J: [1, 2, -1, -2],
                             schema.X: [60.1, 100.0, 40.0, 138.0],
                             schema.Y: [40.5, 56.0, 60.0, 70.0],
                             schema.KIND: [schema.KIND_DISK, schema.KIND_DISK,
                                           schema.KIND_WALL, schema.KIND_WALL]})
    monkeypatch.setattr(photo_g2, "_DIRECT_FACTOR", np.inf)
    direct = photo.contact_columns(contacts, disks, g2)
    monkeypatch.setattr(photo_g2, "_DIRECT_FACTOR", 0.0)
    filtered = photo.contact_columns(contacts, disks, g2)
    # same probes, float64 sums against cv2's float32 filter: round-off only
    for col in (schema.G2, schema.FORCE):
        np.testing.assert_allclose(direct[col], filtered[col], rtol=1e-5)


def _median_noise(img):
    """Reference: noise_sigma as defined, np.median over the whole response."""
    import cv2

    img = np.where(np.isfinite(img), img, 0.0).astype(np.float32)
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    resp = cv2.filter2D(img, cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    return float(np.median(np.abs(resp)) / (0.6745 * 6.0))


@pytest.mark.parametrize("shape", [(3, 3), (40, 61), (300, 301), (301, 301)])
@pytest.mark.parametrize("content", ["noise", "quantised", "nan"])
def test_noise_sigma_equals_the_full_median(shape, content):
    rng = np.random.default_rng(2)
    img = (0.5 + rng.normal(0, 0.05, shape)).astype(np.float32)
    if content == "quantised":  # 8-bit frames: many ties around the median
        img = np.round(img * 255) / 255
    if content == "nan":
        img[rng.random(shape) < 0.05] = np.nan
    # the bracketed selection is exact: identical to np.median
    assert photo.noise_sigma(img) == _median_noise(img)


@settings(deadline=None, derandomize=True, max_examples=40)
@given(n=st.integers(1, 200_000), levels=st.sampled_from([0, 2, 50]), seed=st.integers(0, 5))
def test_exact_median_is_np_median(n, levels, seed):
    rng = np.random.default_rng(seed)
    a = rng.random(n).astype(np.float32)
    if levels:
        a = np.floor(a * levels).astype(np.float32)
    assert float(photo_disks._exact_median(a.copy())) == float(np.median(a))


@pytest.mark.parametrize("with_nan", [False, True])
def test_disk_wavenumber_and_disk_columns_match_separate_means(with_nan):
    from photoelastic.photo.calibration import calibrate

    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[:130, :150].astype(np.float64)
    img = (0.4 * np.sin((xx * 0.7 + yy * 0.3) / 3.0) ** 2 + rng.normal(0, 0.02, xx.shape))
    img = img.astype(np.float32)
    if with_nan:
        img[60:63, 40:90] = np.nan
    disks = pd.DataFrame({schema.ID: [0, 1, 2], schema.X: [40.0, 100.3, 75.0],
                          schema.Y: [50.0, 60.7, 129.0], schema.R: [30.0, 25.0, 20.0]})
    g = photo.g2_map(img)
    s = _median_noise(img)
    # reference: the definition with one disk_g2 per moment
    m1 = photo.disk_g2(img, disks)
    m2 = photo.disk_g2(img.astype(np.float64) ** 2, disks)
    var = m2 - m1 * m1 - s * s
    gg = photo.disk_g2(g, disks) - 0.375 * s * s
    want = np.where(var > 4 * s * s, np.sqrt(np.maximum(gg, 0) / var), np.nan)
    got = photo.disk_wavenumber(img, disks, g2=g, noise=None)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    # integral2 and cv2.integral of the float64 squares sum the same numbers: round-off
    np.testing.assert_allclose(got, want, rtol=1e-9)
    cal = calibrate(f_sigma=None, radius_px=25.0, px_per_m=None)
    out = photo.disk_columns(disks, g, calibration=cal, fringe=img, noise=None)
    floor = 0.375 * s * s
    np.testing.assert_allclose(out[schema.FORCE], cal.force(np.maximum(out[schema.G2] - floor, 0)),
                               rtol=1e-12)
    np.testing.assert_array_equal(out[schema.SATURATED],
                                  cal.saturated(np.maximum(out[schema.G2] - floor, 0),
                                                wavenumber=want))


@pytest.mark.parametrize("n", [100_000, 100_001])
def test_exact_median_when_the_subsample_misleads(n):
    # every subsampled value is 0 but most values are 1: the bracket misses, full partition
    a = np.ones(n, np.float32)
    a[::61] = 0.0
    assert float(photo_disks._exact_median(a.copy())) == float(np.median(a)) == 1.0


@settings(deadline=None, derandomize=True, max_examples=40)
@given(n=st.integers(16, 200_000), levels=st.sampled_from([0, 3, 256]), seed=st.integers(0, 5))
def test_percentiles_match_np_percentile(n, levels, seed):
    rng = np.random.default_rng(seed)
    a = rng.random(n).astype(np.float32) ** 2
    if levels:
        a = np.floor(a * levels).astype(np.float32) / levels
    want = np.percentile(a, [0.5, 99.5]).astype(np.float64)
    # exact order statistics; the interpolation differs from numpy's only in round-off
    np.testing.assert_allclose(photo_disks._percentiles(a.copy(), (0.5, 99.5)), want, rtol=1e-6,
                               atol=1e-7)


def test_fringe_amplitude_is_the_interior_percentile_spread():
    from photoelastic.photo.disks import interior_mask

    rng = np.random.default_rng(6)
    img = (0.1 + 0.7 * rng.random((320, 300)) ** 2).astype(np.float32)
    img[5:9, 5:200] = np.nan
    disks = pd.DataFrame({schema.ID: [0, 1, 2], schema.X: [80.0, 200.0, 150.0],
                          schema.Y: [80.0, 90.0, 240.0], schema.R: [70.0, 60.0, 75.0]})
    v = img[interior_mask(img.shape, disks, rim=0.1)]
    lo, hi = np.percentile(v[np.isfinite(v)], [0.5, 99.5])
    # intensities in [0, 1]: float32 round-off of the interpolation only
    assert photo.fringe_amplitude(img, disks) == pytest.approx(hi - lo, abs=1e-6)


# --------------------------------------------------------------------------------
# i0 scaling, equal-share fallback, wavenumber signal threshold
# --------------------------------------------------------------------------------

def _side_by_side(imgs):
    """Rendered single-disk frames placed left to right, vertically centred, on a black
    canvas; returns the canvas and the disk centres (px)."""
    h = max(im.shape[0] for im in imgs)
    canvas = np.zeros((h, sum(im.shape[1] for im in imgs)), np.float32)
    centres, x0 = [], 0
    for im in imgs:
        y0 = (h - im.shape[0]) // 2
        canvas[y0:y0 + im.shape[0], x0:x0 + im.shape[1]] = im
        c = (im.shape[0] - 1) / 2
        centres.append((x0 + c, y0 + c))
        x0 += im.shape[1]
    return canvas, centres


def test_disk_columns_divides_g2_by_i0_squared():
    from photoelastic.photo.calibration import calibrate, render_diametric

    r = 20.0
    cal = calibrate(f_sigma=None, radius_px=r, px_per_m=None)
    # centre orders 0.76 (inside the linear range 0.17 .. 1.32 of R = 20 px) and 1.6
    # (past its end, below the plateau at 1.86): one plain and one saturated disk
    full, cen = _side_by_side([render_diametric(a, radius_px=r) for a in (0.6, 1.26)])
    disks = pd.DataFrame({schema.ID: [0, 1], schema.X: [c[0] for c in cen],
                          schema.Y: [c[1] for c in cen], schema.R: [r, r]})
    dim = full * np.float32(0.5)  # a polariscope of half the intensity: I = 0.5 sin^2(...)
    a = photo.disk_columns(disks, photo.g2_map(full), calibration=cal, fringe=full)
    b = photo.disk_columns(disks, photo.g2_map(dim), calibration=cal, fringe=dim, i0=0.5)
    # halving is exact in binary floating point, so the measured G^2 is exactly a quarter
    # and G^2 / i0^2 gives back the full-amplitude value: identical forces (round-off)
    np.testing.assert_array_equal(b[schema.G2], 0.25 * a[schema.G2])
    np.testing.assert_allclose(b[schema.FORCE], a[schema.FORCE], rtol=1e-12)
    assert a[schema.FORCE].iloc[0] == pytest.approx(0.6 / cal.load_slope, rel=0.02)
    np.testing.assert_array_equal(b[schema.SATURATED], [False, True])
    np.testing.assert_array_equal(a[schema.SATURATED], [False, True])


def test_contact_columns_equal_shares_when_all_probes_read_zero():
    # a flat (clipped or unloaded) frame: every probe reads G^2 = 0, so no weight says how
    # a disk's load F splits, and each of its n contacts gets the equal share 2 F / n
    disks = pd.DataFrame({schema.ID: [0, 1], schema.X: [40.0, 80.0], schema.Y: [40.0, 40.0],
                          schema.R: [20.0, 20.0], schema.FORCE: [3.0, 4.0]})
    contacts = pd.DataFrame({schema.I: [0, 0, 0], schema.J: [1, -1, -1],
                             schema.X: [60.0, 40.0, 20.0], schema.Y: [40.0, 60.0, 40.0],
                             schema.KIND: [schema.KIND_DISK, schema.KIND_WALL,
                                           schema.KIND_WALL]})
    out = photo.contact_columns(contacts, disks, np.zeros((80, 130), np.float32))
    np.testing.assert_array_equal(out[schema.G2], [0.0, 0.0, 0.0])
    # disk 0: three contacts, 2 * 3 / 3 = 2 each; disk 1: one contact, 2 * 4 = 8; the
    # disk-disk contact is the mean of its two disks' shares, (2 + 8) / 2 = 5 (exact)
    np.testing.assert_allclose(out[schema.FORCE], [5.0, 2.0, 2.0], rtol=1e-12)


def test_disk_wavenumber_is_nan_below_four_noise_variances():
    # the rule: var(I) minus the noise variance s^2 must exceed 4 s^2, else NaN. A weak
    # fringe of amplitude A (var A^2 / 8) under noise s: A = 0.09 at s = 0.02 leaves
    # ~2.5 s^2 of signal variance (no wavenumber), A = 0.16 leaves ~8 s^2 (a wavenumber)
    s = 0.02
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[:100, :200].astype(np.float64)
    fringe = np.sin(np.pi * xx / 14.0) ** 2
    amp = np.where(xx < 100, 0.09, 0.16)
    img = (0.3 + amp * fringe + rng.normal(0, s, xx.shape)).astype(np.float32)
    disks = np.array([[50.0, 50.0, 40.0], [150.0, 50.0, 40.0]])
    sn = photo.noise_sigma(img)
    m1 = photo.disk_g2(img, disks)
    m2 = photo.disk_g2(img.astype(np.float64) ** 2, disks)
    var = (m2 - m1 * m1 - sn * sn) / (sn * sn)
    # ~4000 pixels per disk: the variance is known to ~3 %, so the two disks sit clearly
    # inside (1, 4) and above 4 noise variances
    assert 1.5 < var[0] < 3.5 and var[1] > 6.0, var
    k = photo.disk_wavenumber(img, disks, noise=None)
    assert np.isnan(k[0])
    # sin^2(pi x / 14): k = sqrt(2) pi / 14 = 0.317 px^-1; central differences read ~3 %
    # low at this period and the noise residue adds a few %
    assert k[1] == pytest.approx(np.sqrt(2) * np.pi / 14.0, rel=0.1)
