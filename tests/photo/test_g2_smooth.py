"""G^2 on a pre-smoothed fringe image (photo.smooth): ramps kept, noise floor and its std exact."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic.photo.disks import _wavenumber, disk_g2, disk_wavenumber
from photoelastic.photo.g2 import NOISE_G2, g2_map, noise_g2, smoothed_noise


@settings(max_examples=25, deadline=None)
@given(slope=st.floats(0.001, 0.05), angle=st.floats(0.0, np.pi),
       smooth=st.floats(0.3, 6.0))
def test_a_ramp_keeps_its_g2_under_smoothing(slope, angle, smooth):
    # a Gaussian blur maps a linear ramp to itself, so away from the border G^2 = s^2 / 2
    y, x = np.mgrid[0:120, 0:120].astype(np.float64)
    img = (slope * (x * np.cos(angle) + y * np.sin(angle))).astype(np.float32)
    g = g2_map(img, smooth=smooth)
    m = int(np.ceil(4 * smooth)) + 3
    # float32 filtering of values up to ~8: relative error ~1e-5
    np.testing.assert_allclose(g[m:-m, m:-m], slope ** 2 / 2, rtol=2e-4)


@pytest.mark.parametrize("stencil", ["central4", "sobel"])
@pytest.mark.parametrize("smooth", [0.0, 0.7, 1.5, 4.0])
def test_noise_floor_and_std_match_white_noise(stencil, smooth):
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1.0, (700, 700)).astype(np.float32)
    inner = (slice(40, -40), slice(40, -40))
    if smooth == 0:
        assert noise_g2(stencil, 0.0) == NOISE_G2[stencil] and smoothed_noise(0.0) == 1.0
    # 380k correlated samples: the empirical mean is within ~2 % of the expectation
    measured = float(g2_map(noise, stencil=stencil, smooth=smooth)[inner].mean())
    assert measured == pytest.approx(noise_g2(stencil, smooth), rel=0.03)
    import cv2
    blurred = cv2.GaussianBlur(noise, (0, 0), smooth) if smooth else noise
    assert float(blurred[inner].std()) == pytest.approx(smoothed_noise(smooth), rel=0.02)


def test_wavenumber_of_smoothed_fringes_removes_the_smoothed_noise():
    # the same fringes with and without noise: the wavenumber's noise corrections use the
    # smoothed noise, so both agree (to the noise's sampling error)
    y, x = np.mgrid[0:200, 0:200].astype(np.float64)
    clean = (0.5 + 0.4 * np.sin(2 * np.pi * x / 40.0)).astype(np.float32)
    noisy = clean + np.random.default_rng(2).normal(0.0, 0.05, clean.shape).astype(np.float32)
    disks = np.array([[100.0, 100.0, 80.0]])
    for smooth in (0.0, 2.0):
        def k(img, noise, smooth=smooth):
            g = g2_map(img, smooth=smooth)
            return _wavenumber(img, disks, rim=0.1, g2_mean=disk_g2(g, disks),
                               stencil="central4", noise=noise, smooth=smooth)[0]
        # a plane wave's central4 G^2 is half its |grad I|^2: k / sqrt(2), the blur's
        # attenuation cancelling between G^2 and the variance
        assert k(clean, 0.0) == pytest.approx(2 * np.pi / 40 / np.sqrt(2), rel=0.02)
        assert k(noisy, 0.05) == pytest.approx(k(clean, 0.0), rel=0.03)
    assert disk_wavenumber(noisy, disks, noise=0.05)[0] == pytest.approx(
        2 * np.pi / 40 / np.sqrt(2), rel=0.03)
