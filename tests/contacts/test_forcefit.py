"""Tests of photoelastic.forcefit (the third contact-validation level) and its wiring."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.contacts.find import FIT_EVIDENCE, FIT_FORCE, find_contacts
from photoelastic.contacts.forcefit import FIT_MAX_FORCE, FIT_THRESHOLD, fit_disks
from tests.helpers.fringe_scenes import WEAK, faint_lattice, lattice_scene, render_fringe


def _lattice_fit(f_row, *, noise, seed, gain=1.0, offset=0.0, invert=False):
    """fit_disks on disks 19 and 20 of the weak-chain lattice (50 px disks, 2-3 fringe-px
    chains, ``f_row`` fringe-px on (19, 20)), rendered by the tests' own renderer (normal
    forces only; its contact width enters differently from the fit's model). Returns the
    fits and the slot of the (19, 20) contact in each disk's row."""
    disks, loads, shape = faint_lattice(f_row, 0.0, **WEAK)
    img = render_fringe(disks, loads, shape, noise=noise, rng=seed)
    if invert:
        img = 1.0 - img
    img = offset + gain * img
    x, y, r = (disks[c].to_numpy() for c in (schema.X, schema.Y, schema.R))
    cand = find_contacts(disks, validate=False)
    sel = [19, 20]
    rows = [cand[(cand[schema.I] == d) | (cand[schema.J] == d)] for d in sel]
    k = max(len(rw) for rw in rows)
    ang = np.full((2, k), np.nan)
    slot = []
    for q, (d, rw) in enumerate(zip(sel, rows)):
        ang[q, :len(rw)] = np.arctan2(rw[schema.Y].to_numpy() - y[d],
                                      rw[schema.X].to_numpy() - x[d])
        pair = ((rw[schema.I] == 19) & (rw[schema.J] == 20)).to_numpy()
        slot.append(int(np.flatnonzero(pair)[0]))
    test = np.zeros((2, k), bool)
    test[0, slot[0]] = test[1, slot[1]] = True
    # as find_contacts does: the tested candidate is not among the known (loaded) ones
    fits = fit_disks(img, x[sel], y[sel], r[sel], ang, test, known=~test, rng=0)
    return fits, slot


def _pair(fits, slot):
    """Contact-level values of (19, 20): the smaller evidence and the mean normal force
    over its two disks (find_contacts takes the smaller evidence)."""
    ev = min(fits.evidence[0, slot[0]], fits.evidence[1, slot[1]])
    return ev, 0.5 * (fits.forces[0, slot[0], 0] + fits.forces[1, slot[1], 0])


@pytest.mark.slow
def test_faint_contact_force_and_evidence_on_a_loaded_disk():
    # 0.5 fringe-px: peak fringe order ~0.1, below the spot statistic's first level; the
    # chains of both disks make the fringe order non-zero there, so the faint field
    # changes the image to first order. 10 noise draws at 5 %
    faint = [_pair(*_lattice_fit(0.5, noise=0.05, seed=300 + k)) for k in range(10)]
    free = [_pair(*_lattice_fit(0.0, noise=0.05, seed=300 + k)) for k in range(10)]
    assert sum(ev > FIT_THRESHOLD for ev, _ in faint) >= 9
    assert sum(ev > FIT_THRESHOLD for ev, _ in free) <= 1
    forces = np.array([f for _, f in faint])
    # 0.1 fringe-px on the median, 0.2 on each draw: 5 % noise (per-draw scatter ~0.05)
    # and the two renderers' different contact widths
    assert abs(np.median(forces) - 0.5) < 0.1 and (np.abs(forces - 0.5) < 0.2).all()
    assert max(f for _, f in free) < 0.4


def test_evidence_does_not_depend_on_gain_offset_or_polarity():
    ref, slot = _lattice_fit(0.5, noise=0.05, seed=300)
    for kw in (dict(gain=0.4, offset=0.3), dict(invert=True)):
        other, _ = _lattice_fit(0.5, noise=0.05, seed=300, **kw)
        # float32 model arithmetic: the fits agree to rounding, not to the last digit
        np.testing.assert_allclose(other.evidence[[0, 1], slot], ref.evidence[[0, 1], slot],
                                   rtol=2e-2)
        np.testing.assert_allclose(other.forces[[0, 1], slot, 0], ref.forces[[0, 1], slot, 0],
                                   rtol=2e-2)


def _balanced_disk(forces_px, angles, *, r=24.0, noise=0.05, seed=0, blur=1.0):
    """A lone disk loaded at rim angles by normal forces (fringe-px), rendered through
    synthetic_images.stress (the generator's Flamant superposition, tangential-free)."""
    import cv2

    from synthetic_images.stress import dark_field, disk_stress, principal_difference

    h = int(r) + 8
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
    u = np.stack([np.cos(angles), np.sin(angles)], 1)
    f = -np.asarray(forces_px, float)[:, None] * u
    sd = principal_difference(*disk_stress(xx, yy, radius=r, angles=angles, forces=f, cap=1.5))
    img = np.where(xx ** 2 + yy ** 2 <= r * r, 0.03 + 0.97 * dark_field(sd, 1.0), 0.03)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur)
    img = img + noise * np.random.default_rng(seed).standard_normal(img.shape)
    return np.clip(img, 0, 1).astype(np.float32), float(h), float(h)


def test_strong_forces_of_a_lone_disk_are_recovered():
    # three balanced normal forces (120 deg apart, equal: 8 fringe-px, ~0.4 fringes at the
    # centre of a 24 px disk), plus a fourth force-free candidate
    ang = np.array([0.3, 0.3 + 2 * np.pi / 3, 0.3 + 4 * np.pi / 3])
    img, x0, y0 = _balanced_disk([8.0, 8.0, 8.0], ang)
    cand = np.r_[ang, 0.3 + np.pi][None, :]
    fits = fit_disks(img, [x0], [y0], [24.0], cand, np.ones((1, 4), bool), rng=1)
    # 10 %: 5 % noise over ~1700 px fits the forces to ~2 % (measured); the rest is
    # the local minima the restarts must escape
    np.testing.assert_allclose(fits.forces[0, :3, 0], 8.0, rtol=0.1)
    assert fits.forces[0, 3, 0] < 0.5
    assert (fits.evidence[0, :3] > 100).all() and fits.evidence[0, 3] < FIT_THRESHOLD


def test_fit_disks_inputs():
    img = np.zeros((40, 40), np.float32)
    with pytest.raises(ValueError, match="angles"):
        fit_disks(img, [20.0], [20.0], [10.0], np.zeros((2, 3)), np.zeros((2, 3), bool))
    empty = fit_disks(img, [], [], [], np.zeros((0, 0)), np.zeros((0, 0), bool))
    assert empty.forces.shape == (0, 0, 2) and empty.evidence.shape == (0, 0)
    # a flat frame (no signal anywhere) gives no evidence for anything
    flat = fit_disks(img + 0.5, [20.0], [20.0], [10.0], np.array([[0.0, np.pi]]),
                     np.array([[True, True]]), rng=0)
    assert not (flat.evidence > FIT_THRESHOLD).any()


@pytest.mark.slow
def test_find_contacts_force_fit_adds_the_faint_contact_and_only_it():
    # the weak-chain lattice (50 px disks, 2-3 fringe-px chains) with 0.5 fringe-px on
    # (19, 20), the second level off so that only the spot's first level and the fit
    # decide; rows 1-3 of the lattice only (disks 8-31), to keep the fit small
    disks, loads, shape = faint_lattice(0.5, 0.0, **WEAK)
    img = render_fringe(disks, loads, shape, noise=0.05, rng=301)
    sub = disks[disks[schema.ID].between(8, 31)].reset_index(drop=True)
    plain = find_contacts(sub, img, touch_threshold=None)
    fit = find_contacts(sub, img, touch_threshold=None, force_fit=True)
    assert FIT_EVIDENCE not in plain.columns and FIT_FORCE not in plain.columns
    same = [c for c in plain.columns if c != schema.VALID]
    pd.testing.assert_frame_equal(fit[same], plain[same])
    before = plain[schema.VALID].to_numpy()
    after = fit[schema.VALID].to_numpy()
    added = after & ~before
    pairs = set(zip(fit.loc[added, schema.I], fit.loc[added, schema.J]))
    # the faint touch is the one contact added (truth: the chain pairs and (19, 20); the
    # between-row touches carry nothing)
    assert pairs == {(19, 20)}
    row = fit[(fit[schema.I] == 19) & (fit[schema.J] == 20)].iloc[0]
    assert row[FIT_EVIDENCE] > FIT_THRESHOLD
    assert row[FIT_FORCE] == pytest.approx(0.5, abs=0.2)   # as in the fit_disks test
    assert (fit.loc[added, FIT_FORCE] <= FIT_MAX_FORCE).all()
    # the fit never removes a contact, and only candidates not valid before are tested
    assert not (before & ~after).any()
    assert fit.loc[before, FIT_EVIDENCE].isna().all()
    assert fit.loc[~before, FIT_EVIDENCE].notna().all()


def test_force_fit_columns_are_always_there():
    disks, _, _, _ = lattice_scene(rng=1)
    for df in (find_contacts(disks, validate=False, force_fit=True),
               find_contacts(disks.iloc[:1], np.zeros((300, 300), np.float32), force_fit=True)):
        assert {FIT_EVIDENCE, FIT_FORCE} <= set(df.columns)
        assert df[FIT_EVIDENCE].isna().all()


def test_force_fit_options_are_checked():
    disks, _, _, _ = lattice_scene(rng=1)
    for kw, name in ((dict(fit_threshold=np.nan), "fit_threshold"),
                     (dict(fit_blur=-1.0), "fit_blur"), (dict(fit_cap=0.0), "fit_cap"),
                     (dict(fit_radius=2.0), "fit_radius"), (dict(fit_radius=None), "fit_radius"),
                     (dict(fit_radius="32"), "fit_radius")):
        with pytest.raises(ValueError, match=name):
            find_contacts(disks, validate=False, **kw)


def test_fit_radius_block_averages_the_disk():
    # the lone 24 px disk of the test above fitted at radius 14: on the image averaged over
    # 2 x 2 blocks, a quarter of the pixels (to within the rim's rounding), and its three
    # loads are still found within 10 %
    ang = np.array([0.3, 0.3 + 2 * np.pi / 3, 0.3 + 4 * np.pi / 3])
    img, x0, y0 = _balanced_disk([8.0, 8.0, 8.0], ang)
    cand = np.r_[ang, 0.3 + np.pi][None, :]
    full = fit_disks(img, [x0], [y0], [24.0], cand, np.ones((1, 4), bool), rng=1)
    half = fit_disks(img, [x0], [y0], [24.0], cand, np.ones((1, 4), bool), rng=1,
                     radius=14.0)
    assert abs(half.pixels[0] / full.pixels[0] - 0.25) < 0.03, half.pixels / full.pixels
    np.testing.assert_allclose(half.forces[0, :3, 0], 8.0, rtol=0.1)
    with pytest.raises(ValueError, match="radius"):
        fit_disks(img, [x0], [y0], [24.0], cand, np.ones((1, 4), bool), radius=1.0)


@pytest.mark.slow
def test_pipeline_passes_the_force_fit_options(tmp_path):
    # a small paired-layout scene at 20 % noise through pipeline.process_frame from files:
    # with contacts.force_fit the contacts table gains the fit columns, and the fit adds
    # contacts (never removes one) to the run without it
    from photoelastic import pipeline
    from photoelastic.io.listing import list_frames
    from photoelastic.pipeline.config import config_from_dict
    from synthetic_images import RenderOptions, make_scene, write_scene

    sc = make_scene("jammed", n=40, radii=(20.0, 28.0), render=RenderOptions(
        layout="paired", noise=0.2, bit_depth=8), rng=4)
    folder = write_scene(sc, tmp_path / "scene")
    tables = {}
    for on in (False, True):
        cfg = config_from_dict({"input": {"layout": "paired"},
                                "detect": {"radius_min": 18.0, "radius_max": 31.0},
                                "contacts": {"force_fit": on},
                                "output": {"outputs": ["disks", "contacts"]}})
        ref = list_frames([str(folder)], layout="paired")[0]
        res = pipeline.process_frame(ref, cfg, tmp_path / f"out{on}")
        assert res.row["status"] == schema.STATUS_OK, res.row["error"]
        tables[on] = pd.read_csv(tmp_path / f"out{on}" / ref.name / schema.CONTACTS_FILE)
    assert FIT_EVIDENCE in tables[True].columns and FIT_EVIDENCE not in tables[False].columns
    before, after = (tables[k][schema.VALID].to_numpy(bool) for k in (False, True))
    assert not (before & ~after).any()
    assert (after & ~before).sum() >= 1     # measured: 1
    assert tables[True][FIT_EVIDENCE].notna().any()
