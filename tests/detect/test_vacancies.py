"""Disks the coarse vote missed, found from the lit area no detected disk covers
(photoelastic.detect.vacancies; incline-flow's loaded chain at the base, brightfield-box's
fringed disks)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from photoelastic.detect import detector
from photoelastic.detect.vacancies import fill_vacancies, lit_fraction, vacancy_seeds
from tests.helpers.disk_scenes import SHAPE, interior, render, touching_packing

RANGE = (16, 27)


def _scene(seed=5):
    xs, ys, rs = touching_packing(40, (18.0, 24.0), SHAPE, rng=seed, gap=(0.0, 1.0))
    img = render(xs, ys, rs, SHAPE, noise=0.02)
    return xs, ys, rs, img, detector._normalise(img)


def _refit(a, sigma):
    def refit(cand):
        return detector._fit_polarity(a, cand, *RANGE, w1=4.0, sigma_n=sigma, refine=True,
                                      min_quality=0.3, raw=(a, True))
    return refit


def test_no_vacancy_no_seed():
    # every disk found: the lit area is covered, nothing is seeded and nothing changes
    xs, ys, rs, img, a = _scene()
    fit = np.c_[xs, ys, rs, np.ones(len(xs))]
    seeds, _ = vacancy_seeds(a, fit, rmin=RANGE[0], rmax=RANGE[1],
                             sigma_n=detector._noise_sigma(a))
    assert len(seeds) == 0


@pytest.mark.parametrize("missing", [[7], [3, 11, 20], [14, 15]])
def test_missed_disks_are_found_where_they_are(missing):
    xs, ys, rs, img, a = _scene()
    inside = np.flatnonzero(interior(xs, ys, rs, SHAPE, margin=3.0))
    gone = inside[missing]
    keep = np.setdiff1d(np.arange(len(xs)), gone)
    fit = np.c_[xs[keep], ys[keep], rs[keep], np.ones(len(keep))]
    sigma = detector._noise_sigma(a)
    seeds, lit = vacancy_seeds(a, fit, rmin=RANGE[0], rmax=RANGE[1], sigma_n=sigma)
    # one seed at least in each missing disk, none elsewhere
    d, k = cKDTree(np.c_[xs, ys]).query(seeds[:, :2])
    assert set(gone) <= set(k[d < rs[k]]), (seeds, gone)
    assert set(k[d < rs[k]]) <= set(gone)
    out, _ = fill_vacancies(a, fit, _refit(a, sigma), rmin=RANGE[0], rmax=RANGE[1],
                            sigma_n=sigma)
    # the rows given stay as they were; the missed disks are added at their place (the
    # refit's accuracy on these 2 %-noise ideal disks: well under half a px)
    assert len(out) == len(xs)
    d, k = cKDTree(out[:, :2]).query(np.c_[xs[gone], ys[gone]])
    assert d.max() < 0.5
    np.testing.assert_allclose(np.abs(out[k, 2] - rs[gone]).max(), 0, atol=0.5)
    np.testing.assert_array_equal(np.sort(out[:len(keep)], axis=0), np.sort(fit, axis=0))


def test_lit_fraction_of_half_hidden_and_whole_disks():
    # the inner disc (0.8 r) of a circle: all lit, half lit (a bar across its middle), and
    # a circle over the dark: 1, ~0.5 (to the pixel grid's rounding), 0
    lit = np.zeros((200, 200), bool)
    lit[:, :100] = True
    circ = np.array([[50.0, 100.0, 20.0], [100.0, 100.0, 30.0], [160.0, 100.0, 20.0]])
    f = lit_fraction(lit, circ)
    assert f[0] == 1.0 and f[2] == 0.0
    assert abs(f[1] - 0.5) < 0.03


def test_a_lit_region_larger_than_a_few_disks_is_not_seeded():
    # a lit band along the frame's edge (bright field read as dark disks: the dark border
    # outside the box) is a vacancy of many disks' area: no seed there, while a missed disk
    # elsewhere is still seeded (bar-descent frame 174: the border and the bar made so many
    # seeds that nothing was seeded)
    xs, ys, rs, img, a = _scene()
    band = np.pad(img, ((0, 0), (0, 60)), constant_values=float(img.max()))
    a2 = detector._normalise(band)
    inside = np.flatnonzero(interior(xs, ys, rs, SHAPE, margin=3.0))
    gone = inside[[7]]
    keep = np.setdiff1d(np.arange(len(xs)), gone)
    fit = np.c_[xs[keep], ys[keep], rs[keep], np.ones(len(keep))]
    seeds, _ = vacancy_seeds(a2, fit, rmin=RANGE[0], rmax=RANGE[1],
                             sigma_n=detector._noise_sigma(a2))
    assert len(seeds) and (seeds[:, 0] < SHAPE[1]).all()
    d, k = cKDTree(np.c_[xs, ys]).query(seeds[:, :2])
    assert set(gone) <= set(k[d < rs[k]])


def test_a_fifth_of_the_disks_missed_is_still_seeded():
    # 8 of 40 disks missed (brightfield-box with the radius range estimated: 7 of 42): each
    # vacancy is seeded, and the guard against a failed detection counts vacancies, not the
    # many equal maxima of a distance-transform plateau (24 for 7 vacancies there, so that
    # nothing was seeded)
    xs, ys, rs, img, a = _scene()
    inside = np.flatnonzero(interior(xs, ys, rs, SHAPE, margin=3.0))
    gone = inside[[1, 4, 7, 10, 13, 16, 19, 22]]
    keep = np.setdiff1d(np.arange(len(xs)), gone)
    fit = np.c_[xs[keep], ys[keep], rs[keep], np.ones(len(keep))]
    sigma = detector._noise_sigma(a)
    out, _ = fill_vacancies(a, fit, _refit(a, sigma), rmin=RANGE[0], rmax=RANGE[1],
                            sigma_n=sigma, rounds=3)
    d, _ = cKDTree(out[:, :2]).query(np.c_[xs[gone], ys[gone]])
    assert (d < 0.5).all(), d


def test_lit_disk_sized_areas_left_uncovered_are_said(caplog):
    # two disks drawn overlapping by 8 px (rigid disks cannot): one is kept, and the lit
    # area of the other, no circle covering it, is a warning; a clean frame has none
    import logging

    from photoelastic import detect
    shape = (200, 400)
    xs, ys = np.array([60.0, 92.0, 200.0, 320.0]), np.full(4, 100.0)
    rs = np.array([20.0, 20.0, 25.0, 20.0])
    with caplog.at_level(logging.WARNING, logger="photoelastic.detect.vacancies"):
        d = detect.disks(render(xs, ys, rs, shape, noise=0.02), radius_range=(12, 28))
    assert len(d) == 3
    msg = [r.getMessage() for r in caplog.records if "disk-sized" in r.getMessage()]
    # the area left is the lost disk's (centre x 60, its left part beyond the kept one's rim)
    assert len(msg) == 1 and ("at (5" in msg[0] or "at (6" in msg[0]), msg
    caplog.clear()
    keep = [0, 2, 3]
    with caplog.at_level(logging.WARNING, logger="photoelastic.detect.vacancies"):
        d = detect.disks(render(xs[keep], ys[keep], rs[keep], shape, noise=0.02),
                         radius_range=(12, 28))
    assert len(d) == 3
    assert not [r for r in caplog.records if "disk-sized" in r.getMessage()]
