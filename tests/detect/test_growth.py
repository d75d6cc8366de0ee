"""Short circles grown to the lit outline of their disk (photoelastic.detect.growth;
incline-flow's loaded chain at the base: circles 3-8 px short inside fringed disks)."""

from __future__ import annotations

import numpy as np
import pytest

from photoelastic.detect import detector
from photoelastic.detect.growth import grow_short, outline_seeds
from photoelastic.detect.vacancies import lit_fraction, vacancy_seeds
from tests.helpers.disk_scenes import SHAPE, interior, render, touching_packing

RANGE = (16, 27)


def _scene(seed=5):
    xs, ys, rs = touching_packing(40, (18.0, 24.0), SHAPE, rng=seed, gap=(0.0, 1.0))
    img = render(xs, ys, rs, SHAPE, noise=0.02)
    return xs, ys, rs, detector._normalise(img)


def _refit(a, sigma):
    def refit(cand):
        return detector._fit_polarity(a, cand, *RANGE, w1=4.0, sigma_n=sigma, refine=True,
                                      min_quality=0.3, raw=(a, True))
    return refit


def _lit(a, fit, sigma):
    _, lit = vacancy_seeds(a, fit, rmin=RANGE[0], rmax=RANGE[1], sigma_n=sigma)
    assert lit is not None
    return lit


def _grow(a, fit, sigma):
    lit = _lit(a, fit, sigma)
    return grow_short(fit, lit, _refit(a, sigma), rmin=RANGE[0], rmax=RANGE[1], rounds=3,
                      lit_fraction=lambda c: lit_fraction(lit, c))


def test_whole_circles_stay_as_they_are():
    # every circle is its disk: no lit circle containing one is larger, nothing is refitted
    xs, ys, rs, a = _scene()
    fit = np.c_[xs, ys, rs, np.full(len(xs), 0.9)]
    sigma = detector._noise_sigma(a)
    seeds = outline_seeds(_lit(a, fit, sigma), fit, rmax=RANGE[1])
    inside = interior(xs, ys, rs, SHAPE, margin=3.0)
    # no whole disk has lit area beyond its rim that no circle covers, so none is looked at
    # (or, looked at, its seed is within the growth threshold: the lit mask's pixel steps)
    grown = np.nan_to_num(seeds[inside, 2] - rs[inside], nan=0.0)
    assert grown.max() < 1.5
    np.testing.assert_array_equal(_grow(a, fit, sigma), fit)


@pytest.mark.parametrize("shrink, shift", [(5.0, 3.0), (7.0, 4.0), (3.0, 1.0)])
@pytest.mark.parametrize("pick", [7, 18])
def test_a_short_circle_grows_to_its_disk(shrink, shift, pick):
    # a circle inscribed in part of its disk (shrink px short, its centre shift px off, as
    # the fits settle inside fringed disks) is refitted to the disk; the others stay
    xs, ys, rs, a = _scene()
    k = np.flatnonzero(interior(xs, ys, rs, SHAPE, margin=3.0))[pick]
    fit = np.c_[xs, ys, rs, np.full(len(xs), 0.9)]
    fit[k, :4] = xs[k] + shift, ys[k], rs[k] - shrink, 0.3
    out = _grow(a, fit, detector._noise_sigma(a))
    # the refit's accuracy on these 2 %-noise ideal disks: well under half a px
    assert np.hypot(out[k, 0] - xs[k], out[k, 1] - ys[k]) < 0.5
    assert abs(out[k, 2] - rs[k]) < 0.5
    others = np.setdiff1d(np.arange(len(xs)), [k])
    np.testing.assert_array_equal(out[others], fit[others])


def test_a_circle_is_not_grown_over_the_background():
    # a short circle whose disk is gone from the image (only a lit disc of the short
    # circle's size is there) has no larger lit circle around it: it stays
    xs, ys, rs, _ = _scene()
    k = np.flatnonzero(interior(xs, ys, rs, SHAPE, margin=3.0))[7]
    r2 = rs.copy()
    r2[k] = rs[k] - 6.0
    a = detector._normalise(render(xs, ys, r2, SHAPE, noise=0.02))
    fit = np.c_[xs, ys, r2, np.full(len(xs), 0.9)]
    np.testing.assert_array_equal(_grow(a, fit, detector._noise_sigma(a)), fit)
