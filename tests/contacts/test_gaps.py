"""The visible-gap test of contact candidates (photoelastic.contacts.gaps; incline-flow: the
near misses whose dark gap the image shows, all valid by their lit spots)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.contacts.find import find_contacts
from photoelastic.contacts.gaps import DIP_MAX, dip_applies, gap_dips
from synthetic_images.ideal import render

SHAPE = (120, 400)
R = 20.0
HALO = 1.5


def _row(gaps, *, fg=0.65, bg=0.05, rim=0.0, noise=0.01):
    """Disks of radius R on one row, the surface gaps between neighbours ``gaps`` (px),
    plus a row of well separated disks below (the background and disk levels); ``rim``:
    a dark band 2 px wide inside each rim, at that fraction of the disk level."""
    xs = [30.0]
    for g in gaps:
        xs.append(xs[-1] + 2 * R + g)
    xs = np.array(xs)
    ys = np.full(len(xs), 35.0)
    x2 = 30.0 + 50.0 * np.arange(7)
    allx, ally = np.r_[xs, x2], np.r_[ys, np.full(7, 90.0)]
    r = np.full(len(allx), R)
    img = render(allx, ally, r, SHAPE, fg=fg, bg=bg, noise=0.0, blur=1.0)
    if rim:
        inner = render(allx, ally, r - 2.0, SHAPE, fg=1.0, bg=0.0, noise=0.0, blur=1.0)
        band = np.clip(render(allx, ally, r, SHAPE, fg=1.0, bg=0.0, noise=0.0, blur=1.0)
                       - inner, 0, 1)
        img = img - rim * (fg - bg) * band
    img = img + np.random.default_rng(0).normal(0, noise, SHAPE).astype(np.float32)
    return allx, ally, r, img.astype(np.float32), len(xs)


@pytest.mark.parametrize("bright", [True, False])
def test_touching_pairs_do_not_dip_and_gaps_do(bright):
    # lit disks on a dark field and (bright=False) dark disks on a bright one: the light
    # between touching rims stays near the disks' level (at a point contact the 1 px blur
    # mixes in the background wedges on both sides: measured 0.16-0.18); a gap of 3 px or
    # more falls more than half-way to the background (2 px: 0.57)
    gaps = [0.0, -1.0, 3.0, 5.0, 0.5]
    fg, bg = (0.65, 0.05) if bright else (0.2, 0.8)
    x, y, r, img, n = _row(gaps, fg=fg, bg=bg)
    a = np.arange(n - 1)
    d = gap_dips(img, x, y, r, a, a + 1)
    assert d[[0, 1, 4]].max() < 0.3, d
    assert d[[2, 3]].min() > DIP_MAX, d


def test_no_dip_where_the_disks_do_not_stand_out():
    # disks at the background's level (a dark-field frame whose unloaded disks are dark):
    # the test decides nothing
    x, y, r, img, n = _row([0.0, 4.0], fg=0.05, bg=0.05)
    a = np.arange(n - 1)
    assert np.isnan(gap_dips(img, x, y, r, a, a + 1)).all()


def test_dark_rims_that_meet_dip_and_turn_the_test_off():
    # dark optical rims meet in a dark line at a contact (pegs-step09): touching pairs dip,
    # and the frame's touching pairs tell the test not to apply
    x, y, r, img, n = _row([0.0] * 5, rim=0.8)
    a = np.arange(n - 1)
    d = gap_dips(img, x, y, r, a, a + 1)
    assert np.median(d) > 0.3, d
    rel = np.zeros(12)
    assert not dip_applies(np.resize(d, 12), rel, 1.0)
    assert dip_applies(np.zeros(12), rel, 1.0)
    assert not dip_applies(np.zeros(5), rel[:5], 1.0)       # too few pairs to tell
    # no touching peak: the pairs within 1 px of touching are the core
    assert dip_applies(np.zeros(12), rel + 0.9, float("nan"))
    assert not dip_applies(np.zeros(12), rel + 1.1, float("nan"))


def _banded(xs, ys, r, shape, *, band=0.3, noise=0.01):
    """Lit disks whose rim glows: a band 2.5 px wide inside each rim, ``band`` brighter
    (incline-flow's look: the band lights every contact spot, loaded or not)."""
    img = render(xs, ys, r, shape, noise=0.0)
    inner = render(xs, ys, r - 2.5, shape, fg=1.0, bg=0.0, noise=0.0)
    outer = render(xs, ys, r, shape, fg=1.0, bg=0.0, noise=0.0)
    img = img + band * np.clip(outer - inner, 0.0, 1.0)
    return (img + np.random.default_rng(0).normal(0, noise, shape)).astype(np.float32)


def _lit_pairs(n_pairs=12, gap=3.0):
    """Touching pairs and, on the last row, near misses ``gap`` px apart, of lit disks with
    a glowing rim (every spot bright: the spot contrast takes them all)."""
    xs, ys = [], []
    for k in range(n_pairs):
        row, col = divmod(k, 4)
        x0, y0 = 30.0 + 100.0 * col, 30.0 + 50.0 * row
        xs += [x0, x0 + 2 * R]
        ys += [y0, y0]
    miss = []
    for col in range(4):
        x0, y0 = 30.0 + 100.0 * col, 30.0 + 50.0 * (n_pairs // 4)
        miss.append(len(xs))
        xs += [x0, x0 + 2 * R + gap]
        ys += [y0, y0]
    xs, ys = np.array(xs), np.array(ys)
    shape = (int(ys.max() + 40), 420)
    img = _banded(xs, ys, np.full(len(xs), R), shape)
    # the detected radii run HALO px long, as on incline-flow (its touching peak: -3.3 px)
    disks = pd.DataFrame({schema.ID: np.arange(len(xs)), schema.X: xs, schema.Y: ys,
                          schema.R: np.full(len(xs), R + HALO)})
    return disks, img, miss


def test_near_misses_with_lit_spots_are_not_contacts():
    disks, img, miss = _lit_pairs()
    # a window 0.1 d (4.3 px) beyond the touching peak holds the near misses, as the
    # window of a real frame whose touching peak is 1.5 px wide does
    on = find_contacts(disks, img, gap_tol=0.1, particle=img)
    off = find_contacts(disks, img, gap_tol=0.1, particle=img, gap_dip=None)
    key = {(int(i), int(j)): v for i, j, v in zip(on[schema.I], on[schema.J], on[schema.VALID])}
    key_off = {(int(i), int(j)): v for i, j, v in zip(off[schema.I], off[schema.J],
                                                     off[schema.VALID])}
    near = [(m, m + 1) for m in miss]
    # lit disks: the spots take every candidate, the near misses too, without the test
    assert all(key_off[p] for p in near)
    assert not any(key[p] for p in near)
    touching = [(2 * k, 2 * k + 1) for k in range(12)]
    assert all(key[p] for p in touching)
    assert on[schema.GAP_DIP].notna().all()
    # without a particle image there is no test (a fringe image's light is its fringes)
    plain = find_contacts(disks, img, gap_tol=0.1)
    assert plain[schema.GAP_DIP].isna().all()
    np.testing.assert_array_equal(plain[schema.VALID], off[schema.VALID])
