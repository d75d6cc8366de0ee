"""Contact forces fitted to the fringes (photoelastic.forces.contact_forces) against the true
forces of mechanical scenes (synthetic_images.physical: frictional static equilibrium)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema as S
from photoelastic.forces import contact_forces
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.stages import analyse_frame
from synthetic_images import RenderOptions, write_scene
from synthetic_images.physical import physical_scene
from synthetic_images.truth import match_disks, normal_tangential

N = 60


@functools.cache
def _scene(noise: float, polarity: str, mu: float = 0.5):
    opts = RenderOptions(noise=noise, polarity=polarity)
    return physical_scene(3, n=N, mu=mu, load="point", aspect=0.6, render_options=opts)


def _truth_nt(sc):
    return normal_tangential(sc.packing)


def _fit(sc, **kw):
    c = sc.packing.contacts.copy()
    c[S.VALID] = True
    o = sc.options
    return contact_forces(sc.rendered.fringe, sc.packing.disks, c, loads=sc.packing.loads,
                          blur=o.blur_sigma, to_newton=o.f_sigma / o.px_per_m, **kw)


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("noise", [0.02, 0.05])
def test_forces_of_the_true_contacts_match_the_mechanics(noise, polarity):
    sc = _scene(noise, polarity)
    f, bal = _fit(sc)
    tn, tt = _truth_nt(sc)
    assert len(f) == len(sc.packing.contacts)
    big = tn >= 0.1 * tn.mean()        # the target: contacts of >= 10 % of the mean
    rel = np.abs(f[S.FN].to_numpy() - tn)[big] / tn[big]
    # the target is a median of 5 %; the model is the renderer's own Flamant field here, so
    # a few % is the noise (measured 0.3-1.2 % on these scenes, 2026-12-22)
    assert np.median(rel) <= 0.03, np.median(rel)
    # tangential error in units of the normal force: target 10 % (measured ~1 %)
    terr = np.abs(f[S.FT].to_numpy() - tt)[big] / tn[big]
    assert np.median(terr) <= 0.05, np.median(terr)
    # every disk's fitted forces nearly balance (nothing forces them to): median < 5 %
    assert np.nanmedian(bal[S.FORCE_IMBALANCE]) < 0.05
    # every disk with a contact has its forces (rattlers have none)
    touched = set(sc.packing.contacts[S.I]) | set(sc.packing.contacts[S.J])
    assert (bal.loc[bal[S.ID].isin(touched), S.N_FORCES] > 0).all()


def test_standard_errors_describe_the_scatter():
    sc = _scene(0.05, "dark")
    f, _ = _fit(sc)
    tn, _ = _truth_nt(sc)
    big = tn >= 0.1 * tn.mean()
    z = ((f[S.FN].to_numpy() - tn) / f[S.FN_ERR].to_numpy())[big]
    z = z[np.isfinite(z)]
    # a robust spread of the pulls near 1 (a Gauss-Newton covariance at the optimum; a fit
    # caught in another minimum is outside it): measured 1.06-1.13
    spread = 1.4826 * np.median(np.abs(z - np.median(z)))
    assert 0.6 < spread < 1.6, spread
    # the two disks of a contact give two estimates; the combined error is below each
    both = f[S.J].to_numpy() >= 0
    assert np.isfinite(f.loc[both, [S.FN_I, S.FN_J]].to_numpy()).mean() > 0.9


def test_units_scale_exactly_and_the_force_vector_is_on_disk_i():
    sc = _scene(0.02, "dark")
    c = sc.packing.contacts.copy()
    c[S.VALID] = True
    a, _ = contact_forces(sc.rendered.fringe, sc.packing.disks, c, to_newton=None)
    b, _ = contact_forces(sc.rendered.fringe, sc.packing.disks, c, to_newton=2.5)
    for col in (S.FN, S.FT, S.FN_ERR, S.FX, S.FY):
        np.testing.assert_allclose(b[col].to_numpy(), 2.5 * a[col].to_numpy(), rtol=1e-12)
    # fx, fy = -fn u + ft t on disk i: |f| = hypot(fn, ft) and f . u = -fn
    d = sc.packing.disks.set_index(S.ID)
    u = a[[S.X, S.Y]].to_numpy(float) - d.loc[a[S.I], [S.X, S.Y]].to_numpy(float)
    u /= np.hypot(u[:, 0], u[:, 1])[:, None]
    fv = a[[S.FX, S.FY]].to_numpy()
    np.testing.assert_allclose((fv * u).sum(1), -a[S.FN].to_numpy(), atol=1e-12)
    np.testing.assert_allclose(np.hypot(fv[:, 0], fv[:, 1]),
                               np.hypot(a[S.FN], a[S.FT]).to_numpy(), rtol=1e-12)


def test_only_valid_contacts_are_fitted_and_no_contact_gives_empty_tables():
    sc = _scene(0.02, "dark")
    c = sc.packing.contacts.copy()
    c[S.VALID] = np.arange(len(c)) % 2 == 0
    f, bal = contact_forces(sc.rendered.fringe, sc.packing.disks, c)
    assert len(f) == int(c[S.VALID].sum())
    assert list(f.columns) == list(S.TABLES["forces"].columns)
    assert list(bal.columns) == list(S.TABLES["balance"].columns) and len(bal) == N
    f0, b0 = contact_forces(sc.rendered.fringe, sc.packing.disks, c.iloc[:0])
    assert len(f0) == 0 and list(f0.columns) == list(S.TABLES["forces"].columns)
    assert len(b0) == N and b0[S.FORCE_IMBALANCE].isna().all()


def test_the_pipeline_writes_forces_in_newtons(tmp_path):
    sc = _scene(0.02, "dark")
    folder = write_scene(sc, tmp_path / "scene")
    cfg = load_config(folder / "config.toml")
    assert cfg.photo.f_sigma is not None and cfg.input.px_per_mm is not None
    opts = dataclasses.asdict(cfg.input)
    data = analyse_frame(load_frame(list_frames(folder, **opts)[0], **opts), cfg,
                         outputs=("forces",))
    assert "forces" not in data.skipped and data.forces is not None and len(data.forces)
    # detected disks matched to the truth's, contacts by their pair: the median relative
    # error of fn on contacts of >= 10 % of the mean force, within the 5 % (the
    # detected geometry adds sub-pixel centre and contact-point errors)
    t = sc.packing.disks
    ti, di = match_disks(data.disks, t[S.X], t[S.Y], t[S.R])
    to_truth = {int(data.disks[S.ID].iloc[q]): int(t[S.ID].iloc[k]) for k, q in zip(ti, di)}
    tn, _ = _truth_nt(sc)
    tc = sc.packing.contacts
    truth = {frozenset((int(a), int(b))): v for a, b, v in zip(tc[S.I], tc[S.J], tn)}
    rel = []
    for a, b, fn in zip(data.forces[S.I], data.forces[S.J], data.forces[S.FN]):
        v = truth.get(frozenset((to_truth.get(int(a), -99), to_truth.get(int(b), -99)
                                 if b >= 0 else int(b))))
        if v is not None and v >= 0.1 * tn.mean():
            rel.append(abs(fn - v) / v)
    assert len(rel) >= 0.7 * (tn >= 0.1 * tn.mean()).sum()
    assert np.median(rel) <= 0.05, np.median(rel)
    assert set(data.skipped) >= {"trace", "chains", "score"}     # not needed for forces


def test_forces_skip_a_frame_without_valid_contacts(tmp_path):
    import cv2

    from photoelastic.pipeline.config import Config
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((120, 160), 40, np.uint8))
    frame = load_frame(list_frames(tmp_path)[0])
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 8.0, 12.0
    data = analyse_frame(frame, cfg, outputs=("forces",))
    assert data.forces is None and "forces" in data.skipped, data.skipped


def test_a_run_with_forces_writes_the_tables_overlay_and_distribution(tmp_path):
    from photoelastic.output.overlay import draw_overlay
    from photoelastic.pipeline.frame import read_frame_outputs
    from photoelastic.pipeline.runner import run

    sc = _scene(0.02, "dark")
    folder = write_scene(sc, tmp_path / "scene")
    cfg = load_config(folder / "config.toml")
    cfg.output.outputs = ["all"]
    run([str(folder)], cfg, tmp_path / "out")
    (name,) = [p.name for p in (tmp_path / "out").iterdir() if p.is_dir()]
    back = read_frame_outputs(tmp_path / "out" / name)
    S.check("forces", back.forces)
    S.check("balance", back.balance)
    assert len(back.forces) and len(back.balance) == len(back.disks)
    html = (tmp_path / "out" / S.REPORT_FILE).read_text()
    assert "contact force distribution P(f / &lt;f&gt;)" in html
    # each grain's stress and closure residual beside P; the frame's summary in score.json
    # and summary.csv; both residuals are in [0, 1] where defined
    S.check("fabric", back.fabric)
    clo = back.fabric[[S.CLOSURE, S.CLOSURE_NULL]].to_numpy(float)
    assert np.isfinite(clo).any() and np.nanmin(clo) >= 0 and np.nanmax(clo) <= 1 + 1e-12
    assert back.score["closure"]["n_grains"] == int(np.isfinite(clo[:, 0]).sum())
    summary = pd.read_csv(tmp_path / "out" / S.SUMMARY_FILE)
    assert summary["closure_median"].iloc[0] == pytest.approx(
        back.score["closure"]["closure_median"])
    assert "closure residual per grain" in html
    # the force segments change the overlay at the contact points, and only with forces
    opts = dataclasses.asdict(cfg.input)
    frame = load_frame(list_frames(folder, **opts)[0], **opts)
    plain = draw_overlay(frame, disks=back.disks, contacts=back.contacts)
    with_f = draw_overlay(frame, disks=back.disks, contacts=back.contacts, forces=back.forces)
    h = plain.shape[0] // 2      # the lower half of the picture (the legend is beside it)
    k = plain.shape[0] / frame.fringe.shape[0]
    w = int(round(frame.fringe.shape[1] * k))
    lower = back.forces[S.Y].to_numpy() * k > h + 5
    assert (plain[h:, :w] != with_f[h:, :w]).any(axis=2).sum() > 5 * lower.sum() > 0


def test_a_wall_contact_is_seen_from_its_disk_alone_and_pairs_combine_by_weight():
    sc = _scene(0.02, "dark")
    f, _ = _fit(sc)
    wall = f[S.J].to_numpy() < 0
    assert wall.any() and f.loc[wall, S.FN_J].isna().all()
    np.testing.assert_array_equal(f.loc[wall, S.FN].to_numpy(), f.loc[wall, S.FN_I].to_numpy())
    pair = ~wall & np.isfinite(f[[S.FN_I, S.FN_J, S.FN_ERR]].to_numpy()).all(1)
    lo = np.minimum(f[S.FN_I], f[S.FN_J])[pair].to_numpy()
    hi = np.maximum(f[S.FN_I], f[S.FN_J])[pair].to_numpy()
    fn = f.loc[pair, S.FN].to_numpy()
    # an inverse-variance mean lies between its two estimates
    assert (fn >= lo - 1e-12).all() and (fn <= hi + 1e-12).all()


def test_a_consistency_pass_never_raises_a_refitted_disks_cost():
    from photoelastic.contacts.forcefit import fit_disks
    from photoelastic.forces.invert import BALANCE_TOL, _imbalance, _refit_from_neighbours, _slots
    sc = _scene(0.05, "dark")
    c = sc.packing.contacts.copy()
    d = sc.packing.disks
    ang, per = _slots(d, c, sc.packing.loads)
    xyr = [d[k].to_numpy(float) for k in (S.X, S.Y, S.R)]
    kw = {"rng": 0}
    fits = fit_disks(sc.rendered.fringe, *xyr, ang, np.zeros(ang.shape, bool), **kw)
    before = fits.rss.copy()
    bad = _imbalance(ang, fits.forces) > BALANCE_TOL
    _refit_from_neighbours(sc.rendered.fringe, xyr, ang, per, fits, kw)
    assert (np.nan_to_num(fits.rss, nan=np.inf) <= np.nan_to_num(before, nan=np.inf)).all()
    np.testing.assert_array_equal(fits.rss[~bad], before[~bad])     # the others untouched
