"""Dark-field disks behind a bright edge band: circles on the band's inner boundary moved to
its outer one, the physical edge (photoelastic.detect.bands; incline-flow's look)."""

from __future__ import annotations

import numpy as np
import pytest

from photoelastic.detect import detector
from photoelastic.detect.bands import grow_band_interiors, repair_band_interiors

R, BAND = 20.0, 4.0
KW = {"rmin": 15, "rmax": 25, "min_quality": 0.3}


def _banded_frame(*, interior=0.3, band=1.0, background=0.02, noise=0.02, seed=0):
    """Disks of radius R on a 44 px grid: a dim interior inside a bright band BAND px wide
    (dark field: the background the darkest), 4x supersampled edges, gaussian noise."""
    rng = np.random.default_rng(seed)
    n, pitch, s = 5, 44.0, 4
    size = int(n * pitch + 10)
    yy, xx = np.mgrid[0:size * s, 0:size * s]
    xx = (xx + 0.5) / s - 0.5
    yy = (yy + 0.5) / s - 0.5
    img = np.full(xx.shape, background, np.float64)
    centres = [(27.0 + pitch * i + 0.3 * j, 27.0 + pitch * j + 0.2 * i)
               for i in range(n) for j in range(n)]
    for cx, cy in centres:
        d = np.hypot(xx - cx, yy - cy)
        img[d <= R] = band
        img[d <= R - BAND] = interior
    img = img.reshape(size, s, size, s).mean(axis=(1, 3))
    img += rng.normal(0.0, noise, img.shape)
    return img.astype(np.float32), np.array(centres)


def test_band_interiors_grow_to_the_outer_edge():
    img, c = _banded_frame()
    inner = np.c_[c, np.full(len(c), R - BAND), np.full(len(c), 0.8)]
    a = detector._normalise(img)
    out, moved = grow_band_interiors(a, inner, rmin=15, rmax=25,
                                     sigma_n=detector._noise_sigma(a), min_quality=0.3)
    assert moved.all()
    # the outer edge of a 4x supersampled step: the peak pass is within ~0.3 px of it
    # (its sub-pixel peak on 0.5 px samples of the smoothed image)
    assert np.abs(out[:, 2] - R).max() <= 0.5, out[:, 2]
    assert np.hypot(*(out[:, :2] - c).T).max() <= 0.3


def test_band_interiors_are_only_repaired_on_dark_field_frames():
    img, c = _banded_frame()
    inner = np.c_[c, np.full(len(c), R - BAND), np.full(len(c), 0.8)]
    a = detector._normalise(img)
    sm = a  # smoothing does not matter for the decision
    sigma = detector._noise_sigma(a)
    res, dark = repair_band_interiors([("dark", inner.copy())], sm, **KW, sigma_n=sigma)
    assert dark and np.abs(res[0][1][:, 2] - R).max() <= 0.5
    # bright field (dark disks on a light back-light, the background the lightest): the
    # dark polarity's circles are the disks, left as they were fitted
    bf, _ = _banded_frame(interior=0.1, band=0.1, background=0.9)
    disks = np.c_[c, np.full(len(c), R), np.full(len(c), 0.8)]
    bfa = detector._normalise(bf)
    res, dark = repair_band_interiors([("dark", disks.copy())], bfa, **KW,
                                      sigma_n=detector._noise_sigma(bfa))
    assert not dark
    np.testing.assert_array_equal(res[0][1], disks)
    # bright-polarity circles are never touched
    res, _ = repair_band_interiors([("bright", inner.copy())], sm, **KW, sigma_n=sigma)
    np.testing.assert_array_equal(res[0][1], inner)


@pytest.mark.parametrize("shift", [0.0, 2.5])
def test_a_refit_that_is_not_concentric_is_refused(shift):
    # a circle with no band outside it (a plain disk's true edge): the refit from 4 px
    # outside finds nothing (or a neighbour) and the circle is kept as it was
    img, c = _banded_frame(band=0.3)   # no band: interiors and rims alike
    circ = np.c_[c + shift, np.full(len(c), R), np.full(len(c), 0.8)]
    a = detector._normalise(img)
    out, moved = grow_band_interiors(a, circ, rmin=15, rmax=25,
                                     sigma_n=detector._noise_sigma(a), min_quality=0.3)
    assert not moved.any()
    np.testing.assert_array_equal(out, circ)
