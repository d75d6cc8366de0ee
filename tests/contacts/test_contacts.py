"""Tests of photoelastic.contacts: candidate geometry, wall contacts, photoelastic validation."""

from __future__ import annotations

import importlib

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic import schema
from photoelastic.contacts import contact_points
from photoelastic.contacts.find import CONTRAST, OUTPUT_COLUMNS, find_contacts, valid_only
from photoelastic.contacts.levels import probe_means
from photoelastic.detect.walls import Wall, box_walls
from photoelastic.photo.g2 import contact_g2, g2_map
from tests.helpers.fringe_scenes import (
    WEAK,
    faint_lattice,
    fringe_order,
    lattice_scene,
    render_fringe,
)


def f1_pairs(found: set, truth: set) -> float:
    tp = len(found & truth)
    return 2 * tp / max(len(found) + len(truth), 1)


def pairs_of(df) -> set:
    return {(int(i), int(j)) for i, j in zip(df[schema.I], df[schema.J])}


# --------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------

def test_columns_and_empty_inputs():
    empty = pd.DataFrame({schema.ID: [], schema.X: [], schema.Y: [], schema.R: []})
    out = find_contacts(empty, validate=False)
    assert tuple(out.columns) == OUTPUT_COLUMNS and len(out) == 0
    one = pd.DataFrame({schema.ID: [3], schema.X: [10.0], schema.Y: [10.0], schema.R: [5.0]})
    out = find_contacts(one, np.zeros((30, 30), np.float32))
    assert tuple(out.columns) == OUTPUT_COLUMNS and len(out) == 0
    assert out[schema.VALID].dtype == bool and out[schema.I].dtype == np.int64


def test_missing_column_and_missing_signal_are_named():
    with pytest.raises(ValueError, match="column.*r"):
        find_contacts(pd.DataFrame({schema.ID: [0], schema.X: [1.0], schema.Y: [1.0]}))
    two = pd.DataFrame({schema.ID: [0, 1], schema.X: [10.0, 30.0], schema.Y: [10.0, 10.0],
                        schema.R: [10.0, 10.0]})
    with pytest.raises(ValueError, match="fringe"):
        find_contacts(two, validate=True)


@settings(deadline=None, derandomize=True, max_examples=40)
@given(ri=st.floats(5, 60), rj=st.floats(5, 60), gap=st.floats(-2.0, 1.0),
       ang=st.floats(-np.pi, np.pi), x0=st.floats(-100, 100), y0=st.floats(-100, 100))
def test_contact_point_on_line_of_centres_split_by_radii(ri, rj, gap, ang, x0, y0):
    d = ri + rj + gap
    xj, yj = x0 + d * np.cos(ang), y0 + d * np.sin(ang)
    disks = pd.DataFrame({schema.ID: [7, 2], schema.X: [x0, xj], schema.Y: [y0, yj],
                          schema.R: [ri, rj]})
    out = find_contacts(disks, gap_tol=0.5, validate=False)
    assert len(out) == 1
    row = out.iloc[0]
    assert (row[schema.I], row[schema.J]) == (2, 7)  # i < j by disk id
    # exact identities (round-off): on the segment, at d ri/(ri+rj) from centre of disk 7
    assert row[schema.GAP] == pytest.approx(gap, abs=1e-9)
    di = np.hypot(row[schema.X] - x0, row[schema.Y] - y0)
    dj = np.hypot(row[schema.X] - xj, row[schema.Y] - yj)
    assert di == pytest.approx(d * ri / (ri + rj), abs=1e-9)
    assert dj == pytest.approx(d * rj / (ri + rj), abs=1e-9)
    assert di + dj == pytest.approx(d, abs=1e-9)
    assert bool(row[schema.VALID]) and row[schema.KIND] == schema.KIND_DISK


@pytest.mark.parametrize("gap_tol, expected", [(0.0, {(0, 1)}), (0.03, {(0, 1), (1, 2)}),
                                               (0.1, {(0, 1), (1, 2), (2, 3)})])
def test_gap_tolerance_in_mean_diameters(gap_tol, expected):
    # r = 10 everywhere: mean diameter 20 px; gaps -0.5 (overlap), 0.5 and 1.5 px
    x = np.cumsum([0.0, 19.5, 20.5, 21.5])
    disks = pd.DataFrame({schema.ID: range(4), schema.X: x + 30, schema.Y: 30.0,
                          schema.R: 10.0})
    out = find_contacts(disks, gap_tol=gap_tol, validate=False)
    assert pairs_of(out) == expected


def test_kdtree_candidates_match_brute_force():
    rng = np.random.default_rng(3)
    n = 300
    x, y, r = rng.uniform(0, 600, n), rng.uniform(0, 600, n), rng.uniform(8, 20, n)
    disks = pd.DataFrame({schema.ID: np.arange(n), schema.X: x, schema.Y: y, schema.R: r})
    tol = 0.03 * 2 * r.mean()
    brute = {(i, j) for i in range(n) for j in range(i + 1, n)
             if np.hypot(x[i] - x[j], y[i] - y[j]) - r[i] - r[j] <= tol}
    assert pairs_of(find_contacts(disks, validate=False)) == brute


def test_wall_contacts_foot_and_ids():
    walls = box_walls(left=0.0, right=100.0, top=0.0, bottom=80.0)
    disks = pd.DataFrame({schema.ID: [0, 1, 2], schema.X: [10.3, 50.0, 90.0],
                          schema.Y: [40.0, 70.5, 11.0], schema.R: [10.0, 10.0, 10.0]})
    out = find_contacts(disks, gap_tol=0.03, walls=walls, validate=False)
    w = out[out[schema.KIND] == schema.KIND_WALL]
    got = {(int(i), int(j)): (x, y, g) for i, j, x, y, g in
           w[[schema.I, schema.J, schema.X, schema.Y, schema.GAP]].to_numpy()}
    # disk 0 touches the left wall (gap 0.3 px < 0.6 px tolerance), disk 1 the bottom
    # (overlap 0.5 px), disk 2 the right wall (exact contact) but not the top (gap 1 px)
    assert set(got) == {(0, -1), (1, -4), (2, -2)}
    assert got[(0, -1)] == pytest.approx((0.0, 40.0, 0.3))
    assert got[(1, -4)] == pytest.approx((50.0, 80.0, -0.5))
    assert got[(2, -2)] == pytest.approx((100.0, 11.0, 0.0))
    assert (out.iloc[:len(out) - len(w)][schema.KIND] == schema.KIND_DISK).all()


def test_probe_means_agree_with_photo_contact_g2():
    rng = np.random.default_rng(0)
    g2 = rng.random((120, 140)).astype(np.float32)
    g2 = np.asarray(__import__("cv2").GaussianBlur(g2, (0, 0), 3.0))  # smooth: rounding is benign
    xi, yi = rng.uniform(30, 110, 50), rng.uniform(30, 90, 50)
    ang = rng.uniform(0, 2 * np.pi, 50)
    xc, yc = xi + 20 * np.cos(ang), yi + 20 * np.sin(ang)
    ref = contact_g2(g2, xi, yi, xc, yc, probe=4.0)
    d = np.hypot(xi - xc, yi - yc)
    px, py = xc + 5.0 * (xi - xc) / d, yc + 5.0 * (yi - yc) / d
    got = probe_means(g2, px, py, 4.0)
    # centres rounded to the pixel (<= 0.7 px shift) on a field smooth over ~3 px
    assert np.allclose(got, ref, rtol=0.03, atol=0.0)
    assert np.isnan(probe_means(g2, [-50.0], [-50.0], 4.0)).all()


# --------------------------------------------------------------------------------------
# photoelastic validation
# --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def jammed_scenes():
    """Small jammed scenes of the synthetic generator (truth contacts = loaded pairs)."""
    scenes = importlib.import_module("synthetic_images.scenes")
    render = importlib.import_module("synthetic_images.render")

    def make(polarity, seed):
        return scenes.make_scene("jammed", n=60, radii=(20.0, 28.0), render=render.RenderOptions(
            layout="paired", noise=0.05, blur_sigma=1.0, polarity=polarity, bit_depth=8),
            rng=seed)
    return {key: make(*key) for key in [("dark", 1), ("dark", 5), ("bright", 1)]}


@pytest.mark.parametrize("key", [("dark", 1), ("dark", 5), ("bright", 1)])
def test_validation_f1_on_synthetic_jammed_scene(jammed_scenes, key):
    sc = jammed_scenes[key]
    truth = {(int(i), int(j)) for i, j in sc.packing.contacts[[schema.I, schema.J]].to_numpy()}
    out = find_contacts(sc.packing.disks, sc.rendered.fringe, walls=sc.packing.walls)
    assert truth <= pairs_of(out)  # every truth contact is a candidate (truth disks)
    found = pairs_of(valid_only(out))
    # F1 >= 0.97 at 5 % noise (issue target); on the benchmark's 100-200 disk scenes F1
    # is 0.960-0.983 with truth disks (docs/contacts.md); the misses are the faintest
    # contacts (< 0.01 N: peak fringe order ~0.2 at 3 px)
    assert f1_pairs(found, truth) >= 0.97
    # no false contact at all in these scenes: every valid candidate is a truth contact
    assert found <= truth


@pytest.mark.parametrize("noise", [0.05, 0.2])
@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_unloaded_touching_pairs_and_rattlers_are_rejected(noise, polarity):
    disks, truth, loads, shape = lattice_scene(rattlers=(9, 40), rng=1)
    img = render_fringe(disks, loads, shape, noise=noise, polarity=polarity, rng=2)
    out = find_contacts(disks, img)
    # between-row pairs touch exactly but carry no force: candidates, to be rejected
    assert len(out) > 2.5 * len(truth)
    assert f1_pairs(pairs_of(valid_only(out)), truth) >= 0.97
    # rattlers (shrunk by 3 px) have no candidate at all
    assert not ({9, 40} & {k for p in pairs_of(out) for k in p})


def _row(out, i, j):
    return out.set_index([schema.I, schema.J]).loc[(i, j)]


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("seed", [2, 3])
def test_faint_touch_between_loaded_disks_is_recovered(polarity, seed):
    # 0.5 fringe-px: peak fringe order ~0.1, contrast below the main threshold
    disks, loads, shape = faint_lattice(0.5, 0.0)
    img = render_fringe(disks, loads, shape, noise=0.05, polarity=polarity, rng=seed)
    out = find_contacts(disks, img)
    faint = _row(out, 19, 20)
    assert 0.3 < faint[CONTRAST] < 1.0 and bool(faint[schema.VALID])
    # the first level alone misses it; nothing else changes between the two rules
    plain = find_contacts(disks, img, touch_threshold=None)
    assert not bool(_row(plain, 19, 20)[schema.VALID])
    changed = out[schema.VALID] != plain[schema.VALID]
    assert changed.sum() == 1
    # the same spot with a 0.5 px gap (disk 20 fitted 0.5 px small) is not a touch
    small = disks.copy()
    small.loc[small[schema.ID] == 20, schema.R] -= 0.5
    gapped = _row(find_contacts(small, img), 19, 20)
    assert gapped[schema.GAP] == pytest.approx(0.5) and not bool(gapped[schema.VALID])
    # ... unless the touch tolerance covers it (0.5 px = 0.0125 diameters)
    assert bool(_row(find_contacts(small, img, touch_gap=0.013), 19, 20)[schema.VALID])


@pytest.mark.parametrize("seed", [2, 3])
def test_faint_touch_on_large_disks_is_recovered(seed):
    # 0.5 fringe-px on 50 px disks: below the main threshold (contrast < 1), recovered by
    # the second level; chain forces of 2-3 fringe-px load both disks (first level)
    # without lighting the pair's point 100 px away (order < 0.02), so the same touching
    # pair without load stays rejected
    weak = dict(r=50.0, f_chain=(2.0, 3.0))
    disks, loads, shape = faint_lattice(0.5, 0.0, **weak)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=seed)
    faint = _row(find_contacts(disks, img), 19, 20)
    assert faint[CONTRAST] < 1.0 and bool(faint[schema.VALID])
    # the same touching pair without load is not a contact
    disks0, loads0, _ = faint_lattice(0.0, 0.0, **weak)
    img0 = render_fringe(disks0, loads0, shape, noise=0.05, rng=seed)
    assert not bool(_row(find_contacts(disks0, img0), 19, 20)[schema.VALID])


def test_touch_options_are_checked():
    disks, _, _, _ = lattice_scene(rng=1)
    with pytest.raises(ValueError, match="touch_threshold"):
        find_contacts(disks, validate=False, touch_threshold=-1.0)
    with pytest.raises(ValueError, match="touch_gap"):
        find_contacts(disks, validate=False, touch_gap=np.nan)


@pytest.mark.parametrize("seed", [2, 3])
def test_faint_touch_with_an_unloaded_disk_is_rejected(seed):
    # 1 fringe-px on (19, 26): clearly above the unloaded level (contrast > 0.25, ~3
    # noise sigmas at 5 %) but disk 26 carries no other contact, so it is not "loaded"
    disks, loads, shape = faint_lattice(20.0, 1.0)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=seed)
    cross = _row(find_contacts(disks, img), 19, 26)
    assert 0.25 < cross[CONTRAST] < 1.0 and not bool(cross[schema.VALID])


def _pressed(disks, i, j, by_px):
    """``disks`` with disk j grown by ``by_px`` towards i (a detected overlap)."""
    out = disks.copy()
    out.loc[out[schema.ID] == j, schema.R] += by_px
    return out


def _valid_count(f, overlap, draws=20, **kw):
    """Noise draws (of ``draws``) in which the (19, 26) pair of the weak lattice, carrying
    ``f`` fringe-px and detected with ``overlap`` px of overlap, is valid."""
    disks, loads, shape = faint_lattice(2.5, f, **WEAK)
    grown = _pressed(disks, 19, 26, overlap) if overlap else disks
    return sum(bool(_row(find_contacts(grown, render_fringe(
        disks, loads, shape, noise=0.05, rng=100 + k), **kw), 19, 26)[schema.VALID])
        for k in range(draws))


@pytest.mark.slow
def test_pressed_pair_is_a_contact_even_next_to_an_unloaded_disk():
    # 0.6 fringe-px on (19, 26), disk 26 otherwise unloaded: below the main threshold and
    # rejected as a touch (26 is not "loaded"), valid with 3 px of detected overlap
    # (> press_gap 0.02 x 100 px = 2 px); rejected again with 1 px (below press_gap) or
    # with the rule off. Counts over 20 noise draws (measured 2026-12-14: 0, 17, 0, 0);
    # the bounds leave room for the draws' spread (a binomial sd of ~2)
    assert _valid_count(0.6, 0.0) <= 4
    assert _valid_count(0.6, 3.0) >= 13
    assert _valid_count(0.6, 1.0) <= 4
    assert _valid_count(0.6, 3.0, press_gap=None) <= 4


@pytest.mark.slow
def test_pressed_pair_without_load_is_rejected_as_often_as_noise_allows():
    # the same 3 px overlap with no force: its spots sit at the unloaded level, and the
    # 1-sigma level on the smaller of two spots passes noise alone in well under 16 % of
    # frames; more than 8 of 20 (p < 0.01 at 16 %) would mean
    # the rule takes geometry for a contact whatever the signal. With 1 fringe-px the same
    # draws pass (measured 2026-12-14: 0 of 20 without force, 20 of 20 with)
    assert _valid_count(0.0, 3.0) <= 8
    assert _valid_count(1.0, 3.0) >= 18


def test_pressed_wall_candidates_are_left_to_the_other_rules():
    # a wall's position is not known to the detector's accuracy, so an apparent overlap
    # with a wall does not count as pressing: spectator disk 26 pushed on a wall 3 px
    # inside its rim by 0.6 fringe-px (below the main threshold, 26 otherwise unloaded)
    # stays rejected, as it would be at gap 0; a disk pair in its place would be valid
    # (test above)
    disks, loads, shape = faint_lattice(2.5, 0.0, **WEAK)
    x, y, r = (disks[c].to_numpy() for c in (schema.X, schema.Y, schema.R))
    k = 26
    loads = loads + [(k, float(x[k]), float(y[k] + r[k]), 0.6)]
    wall = Wall(id=-1, x0=0.0, y0=float(y[k] + r[k] - 3.0), nx=0.0, ny=-1.0, name="bottom")
    rows = []
    for seed in range(10):
        out = find_contacts(disks, render_fringe(disks, loads, shape, noise=0.05,
                                                 rng=200 + seed), walls=[wall])
        rows.append(out[(out[schema.I] == k) & (out[schema.J] == -1)].iloc[0])
    assert all(row[schema.GAP] == pytest.approx(-3.0) for row in rows)
    # the wall spot does see the load (most draws above the faint level) ...
    assert sum(row[CONTRAST] > 0.1 for row in rows) >= 7
    # ... but no draw makes it a contact
    assert not any(bool(row[schema.VALID]) for row in rows)


def test_press_gap_is_checked():
    disks, _, _, _ = lattice_scene(rng=1)
    with pytest.raises(ValueError, match="press_gap"):
        find_contacts(disks, validate=False, press_gap=-0.1)


def test_polarity_auto_matches_explicit_and_inversion():
    disks, truth, loads, shape = lattice_scene(rng=3)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=4)
    auto = find_contacts(disks, img)
    dark = find_contacts(disks, img, polarity="dark")
    inv = find_contacts(disks, 1.0 - img)  # the bright-field view of the same frame
    pd.testing.assert_frame_equal(auto, dark)
    assert np.allclose(inv[CONTRAST], auto[CONTRAST], atol=1e-4)
    # forcing the wrong polarity reads dark contacts as bright: the answer changes
    wrong = find_contacts(disks, img, polarity="bright")
    assert f1_pairs(pairs_of(valid_only(wrong)), truth) < 0.5


def test_scale_free_gain_and_offset():
    disks, truth, loads, shape = lattice_scene(rng=4)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=5).astype(np.float64)
    ref = find_contacts(disks, img)
    assert ref[schema.VALID].any() and not ref[schema.VALID].all()
    for gain, offset in [(3.7, 0.0), (0.01, 0.0), (1.0, 0.4), (250.0, -12.0)]:
        out = find_contacts(disks, (gain * img + offset).astype(np.float64))
        # the statistic is invariant up to float32 round-off of the scaled image
        assert np.allclose(out[CONTRAST], ref[CONTRAST], rtol=1e-4, atol=1e-4)
        assert out[schema.VALID].tolist() == ref[schema.VALID].tolist()


def test_noiseless_unloaded_frame_has_no_valid_contacts():
    disks, _, _, shape = lattice_scene(rng=6)
    img = render_fringe(disks, [], shape, noise=0.0, rng=7)
    out = find_contacts(disks, img)
    assert len(out) > 0 and not out[schema.VALID].any()


def test_pure_noise_frame_has_few_valid_contacts():
    disks, _, _, shape = lattice_scene(rng=8)
    img = render_fringe(disks, [], shape, noise=0.2, rng=9)
    out = find_contacts(disks, img)
    # without fringes the range is the noise floor: null contrast ~0 +- 0.45, and
    # threshold 1 rejects nearly all (expected ~1.5 %)
    assert out[schema.VALID].mean() <= 0.05


def test_wall_contact_validated_with_one_probe():
    disks = pd.DataFrame({schema.ID: [0, 1], schema.X: [30.0, 90.0], schema.Y: [60.0, 60.0],
                          schema.R: [20.0, 20.0]})
    walls = box_walls(bottom=80.0)
    loads = [(0, 30.0, 80.0, 20.0), (0, 30.0, 40.0, 20.0)]  # disk 0 squeezed against the wall
    img = render_fringe(disks, loads, (100, 130), noise=0.05, rng=3)
    out = find_contacts(disks, img, walls=walls)
    w = out[out[schema.KIND] == schema.KIND_WALL].set_index(schema.I)
    assert set(w.index) == {0, 1} and (w[schema.J] == -4).all()
    assert bool(w.loc[0, schema.VALID]) and not bool(w.loc[1, schema.VALID])


def test_validate_false_keeps_every_candidate_valid_and_reports_signal():
    disks, truth, loads, shape = lattice_scene(rng=10)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=11)
    out = find_contacts(disks, img, validate=False)
    assert out[schema.VALID].all() and np.isfinite(out[CONTRAST]).all()
    assert len(valid_only(find_contacts(disks, img))) < len(out)


def test_non_finite_pixels_do_not_crash():
    disks, truth, loads, shape = lattice_scene(rng=12)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=13)
    img[::7, ::5] = np.nan
    out = find_contacts(disks, img)
    assert len(out) > 0 and np.isfinite(out[CONTRAST]).all()


def test_precomputed_g2_gives_the_same_answer():
    disks, truth, loads, shape = lattice_scene(rng=14)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=15)
    a = find_contacts(disks, img)
    g2 = g2_map(img)
    b = find_contacts(disks, img, g2=g2)
    # validation does not use the map: identical
    pd.testing.assert_frame_equal(a.drop(columns=[schema.G2]), b.drop(columns=[schema.G2]))
    # on a map the g2 column is photo.contact_columns' (one probe definition for both)
    from photoelastic.photo.columns import contact_columns
    np.testing.assert_allclose(b[schema.G2], contact_columns(b, disks, g2)[schema.G2],
                               rtol=1e-12)
    # without one, G^2 at the probe pixels with centres rounded to whole pixels: close on
    # most contacts (measured median 3 %), not equal (steep G^2 beside a contact)
    rel = np.abs(a[schema.G2] - b[schema.G2]) / np.abs(b[schema.G2])
    assert np.nanmedian(rel) < 0.06


@pytest.mark.real
def test_real_frame_contacts_follow_the_fringes(real_dir):
    import cv2

    from photoelastic.detect.walls import detect_walls
    from photoelastic.photo.g2 import disc_mean

    d = real_dir / "pegs-step09"
    img = cv2.imread(str(d / "pegs2-Step09-0001.tif"), cv2.IMREAD_UNCHANGED)
    c = np.loadtxt(d / "pegs2-Step09-0001_centers.txt", delimiter=",")
    disks = pd.DataFrame({schema.ID: np.arange(len(c)), schema.X: c[:, 0] - 1,
                          schema.Y: c[:, 1] - 1, schema.R: c[:, 2]})  # MATLAB is 1-based
    fringe = img[:, :, 1].astype(np.float32) / 255  # green = fringes, red = particles
    walls = detect_walls(img[:, :, 2].astype(np.float32) / 255, disks)
    # PeGS2's radii are whole px and run ~2 px small here: touching disks show 2-5 px gaps
    out = valid_only(find_contacts(disks, fringe, gap_tol=0.1, walls=walls))
    deg = np.bincount(out[schema.I].to_numpy(), minlength=len(disks))
    deg += np.bincount(out[schema.J][out[schema.J] >= 0].to_numpy(), minlength=len(disks))
    # the disks' own fringe activity (interior G^2), independent of the contact test
    g2 = g2_map(fringe)
    act = np.array([disc_mean(g2, [x], [y], 0.8 * r)[0] for x, y, r in
                    disks[[schema.X, schema.Y, schema.R]].to_numpy()])
    act /= np.median(act)
    # fringe-free disks (interior G^2 < 0.35 x median: 3 of the 29) carry no contact ...
    assert (act < 0.35).sum() >= 2 and (deg[act < 0.35] == 0).all()
    # ... and a loaded disk balances only with 2+ contacts: all disks busier than the
    # median have at least two
    assert (deg[act > 1.0] >= 2).all()


# --------------------------------------------------------------------------------------
# inset: spots clear of an optical rim; white-light colour fringes (frames.colourdev)
# --------------------------------------------------------------------------------------

def add_rim(img, disks, *, width=2.5, level=0.5):
    """The refraction rim of real disks: a ring of ``width`` px inside every rim that shows
    at least ``level`` (dark-field units) whatever the load."""
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    ring = np.zeros(img.shape, bool)
    for x, y, r in disks[[schema.X, schema.Y, schema.R]].to_numpy():
        d = np.hypot(xx - x, yy - y)
        ring |= (d <= r) & (d > r - width)
    out = img.copy()
    out[ring] = np.maximum(out[ring], level)
    return out


def test_inset_zero_is_the_default():
    disks, _, loads, shape = lattice_scene(rng=5)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=6)
    pd.testing.assert_frame_equal(find_contacts(disks, img, inset=0.0), find_contacts(disks, img))
    with pytest.raises(ValueError, match="inset"):
        find_contacts(disks, img, inset=-1.0)
    with pytest.raises(ValueError, match="inset"):
        find_contacts(disks, img, inset=np.inf)


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("inset", [3.0, 4.0])
def test_inset_clears_a_bright_rim(seed, inset):
    disks, truth, loads, shape = lattice_scene(rng=seed)
    img = add_rim(render_fringe(disks, loads, shape, noise=0.05, rng=seed + 1), disks)
    # at the contact the 2.5 px rim fills the default spot: every touching pair looks loaded
    plain = pairs_of(valid_only(find_contacts(disks, img)))
    assert len(plain - truth) > 2 * len(truth)
    # spots whose near edge clears the rim see the stress again: nothing false, nothing lost
    found = pairs_of(valid_only(find_contacts(disks, img, inset=inset)))
    assert found == truth


def colour_bright_field(disks, loads, shape, *, noise, rng):
    """White-light bright-field RGB frame: a green dye times cos^2 of the fringe order
    scaled per wavelength (R, G, B ~ 650, 550, 450 nm), a beige back-light, 1 px blur,
    8-bit. Returns (H, W, 3) float32."""
    import cv2

    order, inside = fringe_order(disks, loads, shape)
    dye, light = np.array([76, 108, 99]) / 255, np.array([212, 210, 195]) / 255
    lam = np.array([550 / 650, 1.0, 550 / 450])
    rgb = np.where(inside[..., None], dye * np.cos(np.pi * order[..., None] * lam) ** 2, light)
    rgb = cv2.GaussianBlur(rgb.astype(np.float32), (0, 0), 1.0)
    rgb = rgb + noise * np.random.default_rng(rng).standard_normal(rgb.shape)
    return (np.round(np.clip(rgb, 0, 1) * 255) / 255).astype(np.float32)


@pytest.mark.parametrize("noise", [0.01, 0.03])
@pytest.mark.parametrize("seed", [1, 3])
def test_colour_fringes_validate_through_colourdev(noise, seed):
    from photoelastic.io.signals import colour_deviation

    # forces of 2-10 fringe-order px keep the colours resolved (orders up to ~3 away
    # from the contacts): the regime where white light shows colour fringes at all
    disks, truth, loads, shape = lattice_scene(rng=seed, fmin=2.0, fmax=10.0)
    rgb = colour_bright_field(disks, loads, shape, noise=noise, rng=seed)
    out = find_contacts(disks, colour_deviation(rgb, polarity="bright"))
    found = pairs_of(valid_only(out))
    assert len(out) > 2.5 * len(truth)  # between-row touching pairs: unloaded candidates
    assert f1_pairs(found, truth) >= 0.97 and found <= truth


@pytest.mark.real
def test_real_brightfield_contacts_follow_the_colour_fringes(real_dir):
    from photoelastic import detect
    from photoelastic.io.frames import load_frame
    from photoelastic.io.listing import list_frames

    ref = list_frames([real_dir / "brightfield-box" / "image.jpg"])[0]
    frame = load_frame(ref, layout="channels", particle_channel="chroma",
                       fringe_channel="colourdev", polarity="bright")
    disks = detect.disks(frame.particle, radius_range=(28, 45))
    # detected radii run ~2 px short of the rims here: touching disks show 3-5 px gaps
    out = find_contacts(disks, frame.fringe, gap_tol=0.1, inset=3.0)
    by_id = disks.set_index(schema.ID)
    xi, yi = (by_id.loc[out[schema.I], c].to_numpy() for c in (schema.X, schema.Y))
    xj, yj = (by_id.loc[out[schema.J], c].to_numpy() for c in (schema.X, schema.Y))
    # the upper left of the frame (x < 340 px, y < 640 px) holds fringe-free disks only
    calm = (xi < 340) & (xj < 340) & (yi < 640) & (yj < 640)
    assert calm.sum() >= 10
    assert not out[schema.VALID][calm].any()
    # the fringe-laden rest: most candidates there carry load (21 of 29 on 2026-12-14; the
    # detection misses or shrinks several fringe-laden disks, so there are few candidates)
    busy = ~calm
    assert out[schema.VALID][busy].sum() >= 15
    # the default spot on the same candidates sits on the rims: it accepts 13 of the 20 calm ones
    plain = find_contacts(disks, frame.fringe, gap_tol=0.1)
    assert plain[schema.VALID][calm].mean() > 0.5


@pytest.mark.parametrize("rad", [3.0, 8.5, 9.0])
def test_spot_noise_counts_the_pixels_a_spot_averages(rad):
    # wide spots are sampled on a sub-grid: their noise is that of the sampled pixels
    # (counting the whole disc made it 1.9x too small at radius 8-9 px)
    from photoelastic.contacts.levels import _probe_offsets, probe_means
    rng = np.random.default_rng(0)
    img = (0.5 + 0.05 * rng.standard_normal((600, 600))).astype(np.float32)
    px, py = rng.uniform(20, 580, 4000), rng.uniform(20, 580, 4000)
    m = probe_means(img, px, py, rad)
    expect = 0.05 / np.sqrt(len(_probe_offsets(rad)[0]))
    # 4000 spots, partly overlapping: the std is within ~5 % of its expectation
    assert m.std() == pytest.approx(expect, rel=0.08)


def test_repeated_disk_or_wall_ids_are_refused():
    from photoelastic.detect.walls import box_walls
    disks = pd.DataFrame({schema.ID: [0, 1, 0], schema.X: [20.0, 60.0, 100.0],
                          schema.Y: [20.0, 20.0, 20.0], schema.R: [20.0, 20.0, 20.0]})
    with pytest.raises(ValueError, match="unique"):      # gave an i == j row
        find_contacts(disks, None, validate=False)
    with pytest.raises(ValueError, match="unique"):      # a negative id is a wall's
        find_contacts(disks.assign(**{schema.ID: [0, 1, -1]}), None, validate=False)
    ok = disks.assign(**{schema.ID: [0, 1, 2]})
    walls = box_walls(left=0.0) + box_walls(left=0.5)   # both id -1: duplicated rows
    with pytest.raises(ValueError, match="walls: ids"):
        find_contacts(ok, None, validate=False, walls=walls)
    assert len(find_contacts(ok, None, validate=False, walls=box_walls(left=0.0)))


def test_disks_off_the_fringe_image_are_reported(caplog):
    # a fringe image shrunk x2 against full-size disks: most spots fall off it, and the
    # candidates there cannot be validated; that was silent
    from synthetic_images import RenderOptions, make_scene
    sc = make_scene("jammed", n=60, radii=(20.0, 28.0), rng=2,
                    render=RenderOptions(layout="paired", noise=0.02))
    f = sc.rendered.fringe
    small = f[::2, ::2].copy()
    with caplog.at_level("WARNING", logger="photoelastic.contacts"):
        find_contacts(sc.packing.disks, small)
    assert any("outside" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level("WARNING", logger="photoelastic.contacts"):
        find_contacts(sc.packing.disks, f)
    assert not any("outside" in r.getMessage() for r in caplog.records)


def test_disk_behind_a_wall_is_no_wall_candidate():
    # a disk whose centre lies outside the box (behind the wall's inner face) does not
    # touch that wall from the inside, however deep its "overlap": no wall row. Disk 0 is
    # 4 px outside the left face (gap -14 px), disk 1 straddles it with its centre 4 px
    # inside (overlap 6 px < r: a candidate), disk 2 lies wholly outside the bottom
    walls = box_walls(left=0.0, right=200.0, top=0.0, bottom=100.0)
    disks = pd.DataFrame({schema.ID: [0, 1, 2], schema.X: [-4.0, 4.0, 100.0],
                          schema.Y: [20.0, 60.0, 130.0], schema.R: [10.0, 10.0, 10.0]})
    out = find_contacts(disks, gap_tol=0.03, walls=walls, validate=False)
    w = out[out[schema.KIND] == schema.KIND_WALL]
    assert pairs_of(w) == {(1, -1)}
    assert w[schema.GAP].tolist() == pytest.approx([-6.0], abs=1e-12)


@pytest.mark.parametrize("seed", [301, 302])
def test_force_fit_never_adds_a_dark_spot_that_fits_a_large_force(seed):
    # the weak-chain lattice with 6 fringe-px on (19, 20), but the contact's spots painted
    # at the unloaded level (dark field: extinction 0.03 + 5 % noise) within 9 px of the
    # contact point: the first level rejects it (contrast < 0), while the fit of disks 19
    # and 20 explains their fringes by a force of ~9 fringe-px there with overwhelming
    # evidence (~900, measured). A force above FIT_MAX_FORCE (2) would have lit the spot,
    # so it is the model's mismatch: the candidate stays invalid. Disks 18-21 only (two
    # fitted disks, ~0.3 s).
    from photoelastic.contacts.find import FIT_EVIDENCE, FIT_FORCE
    from photoelastic.contacts.forcefit import FIT_MAX_FORCE, FIT_THRESHOLD

    disks, loads, shape = faint_lattice(6.0, 0.0, **WEAK)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=seed)
    x, y, r = (disks[c].to_numpy() for c in (schema.X, schema.Y, schema.R))
    cx, cy = contact_points(x[19], y[19], r[19], x[20], y[20], r[20])
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    m = np.hypot(xx - cx, yy - cy) <= 9.0
    dark = 0.03 + 0.05 * np.random.default_rng(seed).standard_normal(int(m.sum()))
    img[m] = np.round(np.clip(dark, 0, 1) * 255) / 255
    sub = disks[disks[schema.ID].between(18, 21)].reset_index(drop=True)
    out = find_contacts(sub, img, touch_threshold=None, force_fit=True)
    row = _row(out, 19, 20)
    assert row[CONTRAST] < 1.0                      # a dark spot: the first level says no
    assert row[FIT_EVIDENCE] > 10 * FIT_THRESHOLD   # the fit's evidence is overwhelming
    assert row[FIT_FORCE] > 2 * FIT_MAX_FORCE       # for a large force
    assert not bool(row[schema.VALID])
    # the chain contacts either side are lit and valid by the first level
    assert bool(_row(out, 18, 19)[schema.VALID]) and bool(_row(out, 20, 21)[schema.VALID])


def _gapped_lattice(r: float = 50.0, gap: float = 5.0) -> pd.DataFrame:
    """5 x 4 square lattice of radius-r disks whose neighbours are ``gap`` px apart."""
    xs, ys = np.meshgrid(np.arange(5) * (2 * r + gap), np.arange(4) * (2 * r + gap))
    return pd.DataFrame({schema.ID: np.arange(20), schema.X: xs.ravel() + 60.0,
                         schema.Y: ys.ravel() + 60.0, schema.R: r})


def test_a_packing_without_candidates_warns_with_the_gap_to_raise(caplog):
    # PeGS-style frames: rims fitted ~2-3 px inside the contact line leave no pair within
    # a fixed gap_tol (pegs-step09: 0 of ~40 contacts, with only a rattler warning
    # downstream); the warning gives the median nearest gap to set gap_tol above
    import logging
    disks = _gapped_lattice()
    with caplog.at_level(logging.WARNING, logger="photoelastic.contacts"):
        out = find_contacts(disks, None, validate=False, calibrate=False)
    assert len(out) == 0
    msg = [rec.getMessage() for rec in caplog.records if "candidates" in rec.getMessage()]
    assert len(msg) == 1 and "5.0 px (0.050 diameters)" in msg[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="photoelastic.contacts"):
        out = find_contacts(disks, None, validate=False, gap_tol=0.06, calibrate=False)
    assert len(out) == 31 and not caplog.records   # 4 x 4 + 5 x 3 lattice neighbours


def test_the_touching_gap_is_measured_from_the_frame(caplog):
    # the same lattice with the default calibration: every neighbour gap is 5 px, a
    # touching peak (a radius bias of -2.5 px common to the frame), so the 31 lattice
    # neighbours are candidates; the one warning says the radii run 2.5 px short (a gap of
    # 0.05 diameters is beyond tolerance.LARGE_OFFSET)
    import logging
    disks = _gapped_lattice()
    with caplog.at_level(logging.WARNING, logger="photoelastic.contacts"):
        out = find_contacts(disks, None, validate=False)
    assert len(out) == 31   # 4 x 4 + 5 x 3 lattice neighbours
    msg = [rec.getMessage() for rec in caplog.records]
    assert len(msg) == 1 and "run 2.5 px short" in msg[0], msg
