"""The faster colour signals (issue 23) against the code they replaced: the same values on
frames up to 1 MP (every pixel in the histogram), within a stated tolerance above it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from photoelastic.io import signals
from photoelastic.io.signals import _channel, _channels, colour_deviation, unstressed_colours
from tests.helpers.colour_reference import colour_deviation_before, unstressed_colours_before
from tests.io.test_frames import colour_scene

#: above HIST_PIXELS the histogram samples every few rows: a mode's mean colour moves by
#: ~noise / sqrt(pixels in the mode), 2e-4 on the 4K bar-descent frames (1/20 of an 8-bit
#: level); 5e-4 leaves room for other frames, an eighth of a level
SAMPLED_TOL = 5e-4


def _u8(rgb: np.ndarray) -> np.ndarray:
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


@pytest.mark.parametrize("noise", [0.0, 0.01, 0.03])
@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_small_frames_give_the_colours_and_deviation_of_before(noise, polarity):
    rgb, _, _ = colour_scene(noise)
    img = _u8(rgb)
    f = img.astype(np.float32) / 255
    want = unstressed_colours_before(f, polarity=polarity)
    for src in (f, img):      # the float path and the 8-bit tables
        got = unstressed_colours(src, polarity=polarity)
        assert got.shape == want.shape
        # per-bin sums instead of a mean per mask: float64 rounding only
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(colour_deviation(src, polarity=polarity),
                                   colour_deviation_before(f, polarity=polarity),
                                   rtol=0, atol=1e-6)
    # float input that is not 8-bit levels (the noisy float scene itself)
    np.testing.assert_allclose(colour_deviation(rgb, polarity=polarity),
                               colour_deviation_before(rgb, polarity=polarity), rtol=0,
                               atol=1e-6)


def test_non_finite_pixels_and_channels_match_before():
    rgb, _, _ = colour_scene(0.01)
    img = _u8(rgb)
    rgb[3, 4, 1] = np.nan
    rgb[7, 9, 0] = np.inf
    got, want = colour_deviation(rgb), colour_deviation_before(rgb)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    f = img.astype(np.float32) / 255
    np.testing.assert_array_equal(_channel(img, "chroma"), f.max(axis=2) - f.min(axis=2))
    for k, name in enumerate(("red", "green", "blue")):
        np.testing.assert_array_equal(_channel(img, name), f[:, :, k])
    f16 = (img.astype(np.uint16) * 257)
    np.testing.assert_array_equal(_channel(f16, "chroma"), f.max(axis=2) - f.min(axis=2))


def test_colour_signals_of_one_frame_share_its_unstressed_colours(monkeypatch):
    rgb, _, _ = colour_scene(0.01)
    img = _u8(rgb)
    calls = []
    real = signals.unstressed_colours
    monkeypatch.setattr(signals, "unstressed_colours",
                        lambda *a, **k: calls.append(k) or real(*a, **k))
    particle, fringe = _channels(img, ("backlight", "colourdev"), "bright")
    assert len(calls) == 1
    np.testing.assert_array_equal(fringe, colour_deviation(img, polarity="bright"))
    np.testing.assert_array_equal(particle, signals.backlight_distance(img))


def test_large_frames_sample_rows_within_the_stated_tolerance():
    # the test scene tiled to 1.3 MP: the histogram reads every 2nd row (of 59-row tiles,
    # so that the rows read cover every row of the scene)
    rgb, _, _ = colour_scene(0.03, seed=4)
    big = _u8(np.tile(rgb[:59], (17, 16, 1)))
    assert big.shape[0] * big.shape[1] > signals.HIST_PIXELS
    f = big.astype(np.float32) / 255
    want = unstressed_colours_before(f)
    got = unstressed_colours(big)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=SAMPLED_TOL)
    np.testing.assert_allclose(colour_deviation(big), colour_deviation_before(f), rtol=0,
                               atol=SAMPLED_TOL)


@pytest.mark.real
@pytest.mark.parametrize("name", [
    "brightfield-box/image.jpg", "pegs-step09/pegs-Step09-0001.jpg",
    # the code before takes ~5 s per call on a 4K frame
    pytest.param("bar-descent/frame_150.jpg", marks=pytest.mark.slow)])
def test_real_frames_give_the_colours_of_before(real_dir, name):
    path = real_dir / name
    if not path.exists():
        pytest.skip(f"{path} not found")
    img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    f = img.astype(np.float32) / 255
    exact = img.shape[0] * img.shape[1] <= signals.HIST_PIXELS
    tol = 1e-6 if exact else SAMPLED_TOL
    for polarity in ("bright", "dark"):
        want = unstressed_colours_before(f, polarity=polarity)
        got = unstressed_colours(img, polarity=polarity)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 if exact else SAMPLED_TOL)
        np.testing.assert_allclose(colour_deviation(img, polarity=polarity),
                                   colour_deviation_before(f, polarity=polarity), rtol=0,
                                   atol=tol)
