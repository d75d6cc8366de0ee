"""The pixel-level disk fit (photoelastic.diskfit) and its use in detect.disks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.special import ndtr

from photoelastic import detect, schema
from photoelastic.detect import pixelfit as diskfit
from synthetic_images.truth import match_disks as match
from tests.helpers.disk_scenes import SHAPE, interior, render, touching_packing

# The tests' renderer: 4x4-supersampled coverage blurred by a 1 px Gaussian, so the edge
# width the fit must assume is that blur and the pixel's area.
WIDTH = math.sqrt(1.0 + 1.0 / 12.0)


@pytest.fixture(scope="module")
def packing():
    return touching_packing(70, (20.0, 26.0), SHAPE, rng=3)


def _errors(det, xs, ys, rs, shape=SHAPE):
    ti, di = match(det, xs, ys, rs)
    inner = interior(xs[ti], ys[ti], rs[ti], shape)
    dx = det[schema.X].to_numpy()[di] - xs[ti]
    dy = det[schema.Y].to_numpy()[di] - ys[ti]
    dr = det[schema.R].to_numpy()[di] - rs[ti]
    return len(ti), dx[inner], dy[inner], dr[inner]


def test_noise_free_disk_recovered_from_an_offset_start():
    x, y, r = 40.3, 37.8, 21.6
    img = render([x], [y], [r], (80, 84), noise=0.0)
    start = np.array([[x + 0.6, y - 0.5, r + 0.5]])
    out, ok = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01, iters=4)[:2]
    assert ok.all()
    # the model's R is the step of the unblurred disk; a blurred circle's half level lies
    # w^2 / (2 R) inside it (detect adds that back): 0.025 px here
    assert math.hypot(out[0, 0] - x, out[0, 1] - y) < 0.01
    assert abs(out[0, 2] + WIDTH ** 2 / (2 * out[0, 2]) - r) < 0.02


def render_sum(xs, ys, rs, shape, *, fg=0.65, bg=0.05, blur=1.0):
    """Noise-free render like test_detect.render, but touching disks' coverages add (the
    optics blur the sum; test_detect.render keeps the larger, which at an exact touch
    darkens the pixels the two disks share)."""
    cov = np.zeros(shape, np.float64)
    o = (np.arange(4) + 0.5) / 4 - 0.5
    H, W = shape
    for x, y, r in zip(xs, ys, rs):
        x0, x1 = max(0, int(x - r - 2)), min(W, int(x + r + 3))
        y0, y1 = max(0, int(y - r - 2)), min(H, int(y + r + 3))
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        cov[y0:y1, x0:x1] += sum(((xx + ox - x) ** 2 + (yy + oy - y) ** 2 <= r * r)
                                 for oy in o for ox in o) / 16
    img = (bg + (fg - bg) * np.minimum(cov, 1.0)).astype(np.float32)
    import cv2
    return cv2.GaussianBlur(img, (0, 0), blur)


def test_touching_rims_add_rather_than_mask():
    # A row of three disks touching exactly and a fourth 0.5 px off: within 4 px of each
    # contact a rim's band holds the neighbour's blurred edge, and no pixel of the contact
    # is left out. The sum model fits all four to the renderer's round-off.
    xs = np.array([25.0, 25.0 + 20.0 + 18.0, 25.0 + 20.0 + 36.0 + 19.0,
                   25.0 + 20.0 + 36.0 + 38.0 + 17.5])
    ys, rs = np.array([40.2, 40.7, 39.9, 40.3]), np.array([20.0, 18.0, 19.0, 17.0])
    img = render_sum(xs, ys, rs, (80, 180))
    start = np.c_[xs + 0.3, ys - 0.3, rs + 0.3]
    out, ok = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01, iters=4)[:2]
    assert ok.all()
    assert np.hypot(out[:, 0] - xs, out[:, 1] - ys).max() < 0.02
    assert np.abs(out[:, 2] + WIDTH ** 2 / (2 * out[:, 2]) - rs).max() < 0.03


def test_clean_frame_start_is_not_stuck():
    # Noise ~0 (a JPEG frame's estimate): weights scaled to the noise alone would reject
    # the rim of a circle that starts 0.8 px off and leave it there, reported as fitted.
    # The weights' scale follows the residuals' spread instead: the fit either settles on
    # the disk or says it did not.
    x, y, r = 40.3, 37.8, 21.6
    img = render([x], [y], [r], (80, 84), noise=0.0)
    for off in ([0.6, -0.5, 0.5], [1.2, 0.0, -0.8]):
        out, ok = diskfit.fit_circles(img, np.array([[x, y, r]]) + off, width=WIDTH,
                                      sigma_n=0.0)[:2]
        err = math.hypot(out[0, 0] - x, out[0, 1] - y)
        assert (ok[0] and err < 0.05) or (not ok[0] and np.allclose(out[0], [x, y, r] + np.
                                                                     array(off))), (ok, err)
    out, ok = diskfit.fit_circles(img, np.array([[x + 0.6, y - 0.5, r + 0.5]]), width=WIDTH,
                                  sigma_n=0.0)[:2]
    assert ok[0]      # 0.8 px is within the two default steps' reach


def test_flat_patch_and_far_start_are_not_used():
    img = np.full((60, 60), 0.3, np.float32)
    start = np.array([[30.0, 30.0, 15.0]])
    pf = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.02)
    assert not pf.ok.any() and np.array_equal(pf.circles, start)
    # the row holds the start, so no standard error of the (unused) fit goes with it
    assert np.isnan(pf.se).all()
    out, ok = diskfit.fit_circles(img, np.zeros((0, 3)), width=WIDTH, sigma_n=0.02)[:2]
    assert out.shape == (0, 3) and ok.shape == (0,)


@pytest.mark.parametrize("shift", [(3, 0), (-4, 7)])
def test_integer_shift_equivariance(packing, shift):
    xs, ys, rs = packing
    pad = 12
    big = render(xs + pad, ys + pad, rs, (SHAPE[0] + 2 * pad, SHAPE[1] + 2 * pad), noise=0.1,
                 rng=5)
    sx, sy = shift
    a = big[pad:-pad, pad:-pad]
    b = big[pad - sy:big.shape[0] - pad - sy, pad - sx:big.shape[1] - pad - sx]
    inner = interior(xs, ys, rs, SHAPE, margin=12.0)
    circ = np.c_[xs, ys, rs][inner] + [0.2, -0.1, 0.1]
    fa, oka = diskfit.fit_circles(a, circ, width=WIDTH, sigma_n=0.1)[:2]
    fb, okb = diskfit.fit_circles(b, circ + [sx, sy, 0.0], width=WIDTH, sigma_n=0.1)[:2]
    assert oka.all() and okb.all()
    # same pixels, same model: only float32 round-off in the shifted coordinates differs
    np.testing.assert_allclose(fb - [sx, sy, 0.0], fa, atol=2e-3)


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_pixel_fit_beats_the_ray_fit_at_high_noise(packing, polarity):
    xs, ys, rs = packing
    rms = {}
    for pf in (False, True):
        e = []
        for seed in (11, 12):
            img = render(xs, ys, rs, SHAPE, noise=0.2, rng=seed)
            if polarity == "dark":
                img = 1.0 - img
            n, dx, dy, dr = _errors(detect.disks(img, radius_range=(18, 30), pixel_fit=pf),
                                    xs, ys, rs)
            assert n >= 0.98 * len(xs)
            e.append(dx ** 2 + dy ** 2)
        rms[pf] = float(np.sqrt(np.mean(np.concatenate(e))))
    # measured on these draws: ray fit 0.174 px, pixel fit 0.113 px (both polarities); the
    # bounds leave ~15 % for platform round-off in the ray fit's candidate set
    assert rms[True] <= 0.75 * rms[False], rms
    assert rms[True] <= 0.16, rms


@pytest.mark.slow
def test_clipped_background_leaves_no_radius_bias(monkeypatch):
    # Bright field: back-light 0.9, disks 0.6, 20 % noise, clipped at 1 like a saturated
    # sensor (~10 % of the pixels). A model of the unclipped mean reads the background low
    # and pulls every rim outwards-dark; the clipped-mean model does not.
    xs, ys, rs = touching_packing(70, (20.0, 26.0), SHAPE, rng=8)
    imgs = [np.clip(render(xs, ys, rs, SHAPE, fg=0.6, bg=0.9, noise=0.2, rng=seed), 0, 1)
            for seed in range(20, 28)]

    def bias():
        out = []
        for img in imgs:
            # rim=False: the scene's pairs sit 0-1 px apart, not touching (the touching-pair
            # step would read that as a radius bias: docs/detection.md step 11)
            n, dx, dy, dr = _errors(detect.disks(img, radius_range=(18, 30), pixel_fit=True,
                                                 rim=False), xs, ys, rs)
            # half contrast at 20 % noise: the detector misses ~1 % (1-2 here, border disks)
            assert n >= len(xs) - 3
            out.append(dr.mean())
        return float(np.mean(out))

    with_clip = bias()
    monkeypatch.setattr(diskfit, "_clip_levels", lambda img: None)
    without = bias()
    # measured: -0.024 and -0.105 px, each +-0.011 (standard error over the 8 draws of
    # ~37 interior disks)
    assert abs(with_clip) < 0.05, with_clip
    assert without < with_clip - 0.04, (without, with_clip)


def test_auto_runs_only_on_noisy_frames(packing):
    xs, ys, rs = packing
    clean = render(xs, ys, rs, SHAPE, noise=0.02, rng=1)
    noisy = render(xs, ys, rs, SHAPE, noise=0.2, rng=1)
    kw = dict(radius_range=(18, 30))
    # noise / contrast: 0.02 / 0.6 = 0.03 (off) and 0.2 / 0.6 = 0.33 (on)
    assert detect.disks(clean, **kw).equals(detect.disks(clean, pixel_fit=False, **kw))
    on = detect.disks(noisy, pixel_fit=True, **kw)
    assert detect.disks(noisy, **kw).equals(on)
    assert not on.equals(detect.disks(noisy, pixel_fit=False, **kw))


def test_pixel_fit_option_checked():
    with pytest.raises(ValueError, match="pixel_fit"):
        detect.disks(np.zeros((50, 50), np.float32), radius_range=(5, 8), pixel_fit="yes")


@settings(deadline=None, derandomize=True, max_examples=60)
@given(m=st.floats(-0.5, 1.5), sig=st.floats(0.02, 0.4),
       lo=st.sampled_from([-np.inf, 0.0, 0.1]), hi=st.sampled_from([np.inf, 1.0, 0.9]))
def test_clipped_mean_is_the_mean_of_the_clipped_normal(m, sig, lo, hi):
    # exact by quadrature over the normal density (the closed form's only approximation is
    # float32 round-off), and the derivative by central differences
    mm = np.array([m], np.float32)
    e, dm = diskfit._clipped_mean(mm, (lo, hi), np.float32(sig))
    z = np.linspace(-9, 9, 20001)
    pdf = np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
    ref = np.trapezoid(np.clip(m + sig * z, lo, hi) * pdf, z)
    assert abs(float(e[0]) - ref) < 2e-5 + 1e-5 * abs(ref)
    h = 1e-3
    ep, _ = diskfit._clipped_mean(np.array([m + h], np.float64), (lo, hi), sig)
    em, _ = diskfit._clipped_mean(np.array([m - h], np.float64), (lo, hi), sig)
    assert abs(float(dm[0]) - float(ep[0] - em[0]) / (2 * h)) < 2e-3
    # the analytic derivative is P(lo < X < hi)
    p = ndtr((hi - m) / sig) - ndtr((lo - m) / sig)
    assert abs(float(dm[0]) - p) < 1e-5


def test_clip_levels():
    img = np.linspace(0, 1, 10_000, dtype=np.float32).reshape(100, 100)
    assert diskfit._clip_levels(img) is None
    img[:5] = 1.0
    assert diskfit._clip_levels(img) == (-np.inf, 1.0)
    img[-5:] = 0.0
    assert diskfit._clip_levels(img) == (0.0, 1.0)


def test_bright_field_high_noise_recall():
    # The scene of scripts/bench_detect.py where the ray fit alone lost 2 of 200 disks
    # (bright field, 20 % noise, 8 bit): one at the wide first fit, one at min_quality
    # (ray quality 0.06-0.19 at a pixel-fit contrast of 0.81-0.94 of the typical disk's).
    import synthetic_images as si
    sc = si.make_scene("jammed", n=200, radii=(20.0, 28.0), rng=3, render=si.RenderOptions(
        layout="paired", noise=0.2, blur_sigma=1.0, polarity="bright", bit_depth=8))
    truth = sc.packing.disks
    xs, ys, rs = (truth[c].to_numpy(float) for c in (schema.X, schema.Y, schema.R))
    det = detect.disks(sc.rendered.particle, radius_range=(18, 30))
    ti, di = match(det, xs, ys, rs)
    # the 99.5 % target: at most one miss and one false disk in 200 (measured: 199, none)
    assert len(ti) >= 0.995 * len(xs) and len(ti) >= 0.995 * len(det), (len(ti), len(det))


def test_overlapping_disks():
    # Pressed disks overlapping by 2 px: in the lens the sum of coverages passes 1 and the
    # image saturates at one disk's level, so there the model must not move with either
    # disk (the Jacobian's `free` factor). The two default steps from 0.36 px off land
    # within 0.02 px.
    xs, ys, rs = np.array([30.0, 30.0 + 20.0 + 18.0 - 2.0]), np.array([40.2, 40.6]), \
        np.array([20.0, 18.0])
    img = render_sum(xs, ys, rs, (80, 100))
    start = np.c_[xs + 0.3, ys - 0.2, rs + 0.2]
    out, ok = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01)[:2]
    assert ok.all()
    assert np.hypot(out[:, 0] - xs, out[:, 1] - ys).max() < 0.02


def test_quality_stays_the_edge_quality(packing):
    # the pixel fit moves circles and may keep weak disks, but a disk's quality is still
    # its ray-fit edge quality (schema: 1 = a perfect circle edge), with or without it
    xs, ys, rs = packing
    img = render(xs, ys, rs, SHAPE, noise=0.2, rng=3)
    on = detect.disks(img, radius_range=(18, 30), pixel_fit=True)
    off = detect.disks(img, radius_range=(18, 30), pixel_fit=False)
    d, j = cKDTree(off[[schema.X, schema.Y]].to_numpy()).query(
        on[[schema.X, schema.Y]].to_numpy())
    same = d < 1.0
    assert same.mean() > 0.95
    q_on = on[schema.QUALITY].to_numpy()[same]
    q_off = off[schema.QUALITY].to_numpy()[j[same]]
    # the candidates differ a little (more survive the wide pass when the fit may run), so
    # a few neighbours' ray fits differ; most qualities are identical
    assert np.mean(np.isclose(q_on, q_off, atol=1e-9)) > 0.9


def test_auto_leaves_a_downscaled_frame_alone(packing):
    xs, ys, rs = packing
    img = render(xs, ys, rs, SHAPE, noise=0.2, rng=3)
    kw = dict(radius_range=(18, 30), downscale=0.7)
    assert detect.disks(img, **kw).equals(detect.disks(img, pixel_fit=False, **kw))


def test_low_noise_radius_is_unbiased(packing):
    # 2 % noise on touching disks whose rims add (render_sum): the pixel fit's radius after
    # detect's curvature correction (w^2 / 2R = 0.023 px here) is unbiased to ~0.001 px
    # (measured -0.0007, centre RMS 0.013 px; the ray fit -0.015 / 0.022 px). Without the
    # correction, or with the ray template's width in it, the bias is -0.024 / +0.026 px.
    xs, ys, rs = packing
    img = render_sum(xs, ys, rs, SHAPE) + np.random.default_rng(1).normal(
        0, 0.02, SHAPE).astype(np.float32)
    # rim=False: the pairs sit 0-1 px apart, not touching (docs/detection.md step 11)
    n, dx, dy, dr = _errors(detect.disks(img, radius_range=(18, 30), pixel_fit=True,
                                         rim=False), xs, ys, rs)
    assert n >= len(xs) - 1
    assert abs(dr.mean()) < 0.008, dr.mean()
    assert np.sqrt(np.mean(dx ** 2 + dy ** 2)) < 0.02


def test_centre_error_matches_its_standard_error(packing):
    # The fit's standard error of the centre (from its normal equations) predicts its actual
    # error: over two 20 % noise draws of the touching packing the RMS error is within
    # 0.8-1.25 x the RMS standard error (measured 0.96: 0.113 against 0.118 px; the
    # standard error is a Cramer-Rao bound for this model, so the fit is efficient and its
    # uncertainty is calibrated).
    xs, ys, rs = packing
    err, se = [], []
    for seed in (31, 32):
        img = render(xs, ys, rs, SHAPE, noise=0.2, rng=seed)
        start = np.c_[xs, ys, rs - WIDTH ** 2 / (2 * rs)] + [0.15, -0.1, 0.1]
        inner = interior(xs, ys, rs, SHAPE, margin=6.0)
        pf = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.2)
        use = pf.ok & inner
        err.append(np.hypot(pf.circles[use, 0] - xs[use], pf.circles[use, 1] - ys[use]))
        se.append(pf.se[use])
    ratio = np.sqrt(np.mean(np.concatenate(err) ** 2)) / np.sqrt(np.mean(np.concatenate(se) ** 2))
    assert 0.8 < ratio < 1.25, ratio


# --------------------------------------------------------------------------------
# the acceptance rules of fit_circles
# --------------------------------------------------------------------------------

_ONE = (40.3, 37.8, 21.6)  # the single disk of the tests above, in an (80, 84) frame


def test_a_start_beyond_max_move_is_not_used():
    # The fit does reach the disk from 2 px off (two steps land within ~0.01 px), but a
    # move of more than _MAX_MOVE = 1.5 px from the start means the start was not the ray
    # fit's ~1 px guess at this rim: the row keeps the start. 1.2 px is within reach.
    x, y, r = _ONE
    img = render([x], [y], [r], (80, 84), noise=0.0)
    for off in ([2.0, 0.0, 0.0], [0.0, -2.1, 0.0], [1.4, 1.4, 0.0]):
        start = np.array([[x, y, r]]) + off
        pf = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01)
        assert not pf.ok[0], off
        assert np.array_equal(pf.circles, start) and np.isnan(pf.se[0])
    pf = diskfit.fit_circles(img, np.array([[x + 1.2, y, r]]), width=WIDTH, sigma_n=0.01)
    # noise-free: the centre within the renderer's round-off of the model (~0.01 px)
    assert pf.ok[0] and math.hypot(pf.circles[0, 0] - x, pf.circles[0, 1] - y) < 0.02


def test_a_radius_start_beyond_max_move_is_not_used():
    # Six steps from a radius 2 px too large settle on the disk (centre and radius within
    # ~0.01 px), but the radius moved by more than _MAX_MOVE: not used, the start kept
    x, y, r = _ONE
    img = render([x], [y], [r], (80, 84), noise=0.0)
    start = np.array([[x, y, r + 2.0]])
    pf = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01, iters=6)
    assert not pf.ok[0] and np.array_equal(pf.circles, start)
    # 1 px too large is within reach
    pf = diskfit.fit_circles(img, np.array([[x, y, r + 1.0]]), width=WIDTH, sigma_n=0.01,
                             iters=6)
    assert pf.ok[0] and abs(pf.circles[0, 2] + WIDTH ** 2 / (2 * pf.circles[0, 2]) - r) < 0.03


def test_an_unsettled_fit_is_not_used():
    # Noise free, two Gauss-Newton steps from a radius 0.7 px too large: the second step
    # measures 0.16 px (from 1.0 px: 0.39 px; one step from a centre 1.2 px off: 1.13 px),
    # above _SETTLED = 0.1 px and above twice the centre's standard error (~0.03 px here):
    # the circle is still walking, so it is not used; four steps settle. From 0.5 px the
    # second step is 0.074 px: settled in the default two.
    x, y, r = _ONE
    img = render([x], [y], [r], (80, 84), noise=0.0)
    for start, iters in (([x, y, r + 0.7], 2), ([x, y, r + 1.0], 2), ([x + 1.2, y, r], 1)):
        start = np.array([start])
        pf = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01, iters=iters)
        assert not pf.ok[0] and np.array_equal(pf.circles, start), (start, iters)
        pf = diskfit.fit_circles(img, start, width=WIDTH, sigma_n=0.01, iters=4)
        assert pf.ok[0] and math.hypot(pf.circles[0, 0] - x, pf.circles[0, 1] - y) < 0.02
    pf = diskfit.fit_circles(img, np.array([[x, y, r + 0.5]]), width=WIDTH, sigma_n=0.01)
    assert pf.ok[0] and math.hypot(pf.circles[0, 0] - x, pf.circles[0, 1] - y) < 0.02


def _band_contrast_se(x, y, r, shape, sigma):
    """Standard error of C in the linear fit I = a + C Phi((R - rho) / w) over the band,
    noise sigma: the 5-unknown fit's is a little larger (the geometry shares the data)."""
    half = diskfit._BAND * WIDTH + 0.5
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    rho = np.hypot(xx - x, yy - y)
    u = ndtr((r - rho[np.abs(rho - r) <= half]) / WIDTH)
    return sigma / math.sqrt(((u - u.mean()) ** 2).sum())


def test_a_contrast_of_a_few_standard_errors_is_not_used():
    # A faint disk whose contrast is 3 standard errors (~980 band pixels, noise 0.1:
    # SE(C) ~ 0.0078, C = 0.023) is below _MIN_SNR = 5 on every draw; at 10 standard
    # errors every draw is used. Eight draws each (the fitted contrast scatters by ~1 SE).
    x, y, r = _ONE
    sig = 0.1
    se = _band_contrast_se(x, y, r, (80, 84), sig)
    for snr, want in ((3.0, False), (10.0, True)):
        for seed in range(8):
            img = render([x], [y], [r], (80, 84), fg=0.05 + snr * se, bg=0.05, noise=sig,
                         rng=seed)
            pf = diskfit.fit_circles(img, np.array([[x, y, r]]), width=WIDTH, sigma_n=sig)
            assert pf.ok[0] == want, (snr, seed, pf.contrast[0] / se)


def test_a_disk_with_fewer_than_20_band_pixels_is_not_used():
    # A frame whose pixels are NaN but on a grid (a sparse valid mask): every 7th pixel
    # leaves 19 of the rim band's ~980 pixels, every 6th 25. Noise free, both fits would
    # land within ~0.05 px, but a fit on fewer than 20 pixels is not used.
    x, y, r = _ONE
    img = render([x], [y], [r], (80, 84), noise=0.0)
    yy, xx = np.mgrid[:80, :84]
    half = diskfit._BAND * WIDTH + 0.5
    band = np.abs(np.hypot(xx - x, yy - y) - r) <= half
    start = np.array([[x, y, r]])
    for step, want in ((7, False), (6, True)):
        keep = (yy % step == 0) & (xx % step == 0)
        assert (np.count_nonzero(band & keep) >= 20) == want
        pf = diskfit.fit_circles(np.where(keep, img, np.nan), start, width=WIDTH,
                                 sigma_n=0.01)
        assert pf.ok[0] == want, step
        if not want:
            assert np.array_equal(pf.circles, start)


def test_robust_weights_keep_gaussian_noise_and_drop_a_blob():
    # Tukey's biweight at c = 4.685 sigma keeps a weight >= 0.5 for |res| <=
    # c sqrt(1 - 1/sqrt(2)) = 2.535 sigma: 98.88 % of Gaussian residuals. Over 8 draws of
    # ~980 band pixels the fraction is known to ~0.0015 (measured 0.9913; the scale, the
    # residuals' spread at the start, includes the renderer's small mismatch).
    x, y, r = _ONE
    sig = 0.05
    want = 2 * ndtr(4.685 * math.sqrt(1 - 1 / math.sqrt(2))) - 1   # 0.98877
    frac = [diskfit.fit_circles(render([x], [y], [r], (80, 84), noise=sig, rng=seed),
                                np.array([[x, y, r]]), width=WIDTH, sigma_n=sig).inliers[0]
            for seed in range(8)]
    assert np.mean(frac) == pytest.approx(want, abs=0.006)
    # a dust blob (19 px at +0.6 = 12 sigma) on the rim's outer side: weight 0, so the
    # circle stays where it is without the blob (measured 0.001 px; unweighted least
    # squares pulls it 0.17 px towards the blob)
    img = render([x], [y], [r], (80, 84), noise=sig, rng=0)
    yy, xx = np.mgrid[:80, :84]
    dusty = img + np.where(np.hypot(xx - (x + r + 1.5), yy - y) <= 2.5, 0.6, 0.0)
    a, b = (diskfit.fit_circles(im, np.array([[x, y, r]]), width=WIDTH, sigma_n=sig, iters=4)
            for im in (img, dusty.astype(np.float32)))
    assert a.ok[0] and b.ok[0]
    assert np.abs(b.circles - a.circles).max() < 0.02
