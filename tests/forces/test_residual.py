"""Each disk's residual image (photoelastic.forces.residual_image): the fringe image minus the
force model of the fitted forces, at the pixel noise where the fit is right, with the
fringes the model misses where it is not; and its opt-in picture, residual.png."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from photoelastic import schema as S
from photoelastic.forces import fit_contact_forces, residual_image, residual_picture
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.stages import analyse_frame
from synthetic_images import write_scene
from synthetic_images.truth import normal_tangential
from tests.forces.test_contact_forces import _scene as mechanical_scene
from tests.forces.test_single_disk_roundtrip import _scene

NOISE = 0.02    # the rendered gaussian noise std, fraction of full scale


def _fit(case, radius):
    pk, rd, o = _scene(case, radius, noise=NOISE)
    c = pk.contacts.assign(**{S.VALID: True})
    to_n = o.f_sigma / o.px_per_m
    fit = fit_contact_forces(rd.fringe, pk.disks, c, blur=o.blur_sigma, to_newton=to_n)
    return pk, rd, o, fit, to_n


@pytest.mark.parametrize("radius", [28.0, 48.0])
def test_a_right_fit_leaves_the_pixel_noise_on_the_fitted_pixels_only(radius):
    pk, rd, o, fit, to_n = _fit("diametric", radius)
    res = residual_image(rd.fringe, pk.disks, fit.forces, loads=fit.loads,
                         blur=o.blur_sigma, to_newton=to_n)
    assert res.shape == rd.fringe.shape and res.dtype == np.float32
    # finite exactly on the pixels within r - rim of the centre, NaN elsewhere
    d = pk.disks.iloc[0]
    rr, cc = np.mgrid[:res.shape[0], :res.shape[1]]
    inside = np.hypot(cc - d[S.X], rr - d[S.Y]) <= d[S.R] - 2.0
    np.testing.assert_array_equal(np.isfinite(res), inside)
    # measured 2026-12-22: std 1.02 x the noise at 28 px (the model is the renderer's), 1.17 x
    # at 48 px (fitted on the block-averaged image, modelled at full resolution); 8-bit
    # quantisation adds 0.06 x. A wrong fit leaves 6 x (next test)
    std = float(np.nanstd(res))
    assert NOISE * 0.9 < std < NOISE * (1.1 if radius <= 32 else 1.3), std
    assert abs(float(np.nanmean(res))) < 0.1 * NOISE       # the offset is refitted
    # the true forces give the noise too; the same disk without its forces shows its fringes
    fn, ft = normal_tangential(pk)
    true = residual_image(rd.fringe, pk.disks, fit.forces.assign(fn_i=fn, ft_i=ft),
                          blur=o.blur_sigma, to_newton=to_n)
    assert NOISE * 0.9 < float(np.nanstd(true)) < NOISE * 1.1
    none = residual_image(rd.fringe, pk.disks, fit.forces.assign(fn_i=0.0, ft_i=0.0),
                          blur=o.blur_sigma, to_newton=to_n)
    assert float(np.nanstd(none)) > 5 * NOISE


def test_a_wrong_basin_shows_in_the_residual_and_an_unfitted_disk_is_nan():
    # a known wrong basin (tests/forces/test_single_disk_roundtrip.py's xfails): balanced,
    # unflagged, but its residual is 7 x the noise (measured 2026-12-22: std 0.142)
    pk, rd, o, fit, to_n = _fit("tangential", 28.0)
    res = residual_image(rd.fringe, pk.disks, fit.forces, blur=o.blur_sigma, to_newton=to_n)
    assert float(np.nanstd(res)) > 3 * NOISE
    gone = residual_image(rd.fringe, pk.disks, fit.forces.assign(fn_i=np.nan, ft_i=np.nan),
                          blur=o.blur_sigma, to_newton=to_n)
    assert np.isnan(gone).all()


def test_the_picture_is_white_at_zero_red_above_blue_below_black_off_disks():
    # robust sigma 0.01 / 0.6745 from the many pixels at +-0.01: full colour at 4 of them
    res = np.full((1, 105), 0.01, np.float32)
    res[0, 50:] = -0.01
    res[0, :5] = [0.0, 1.0, -1.0, np.nan, 0.03]
    pic = residual_picture(res)
    assert pic.shape == (1, 105, 3) and pic.dtype == np.uint8
    assert tuple(pic[0, 0]) == (255, 255, 255)
    assert tuple(pic[0, 1]) == (255, 0, 0) and tuple(pic[0, 2]) == (0, 0, 255)
    assert tuple(pic[0, 3]) == (0, 0, 0)
    # 0.03 is 0.51 of the full scale 4 x 0.01 / 0.6745: half faded
    assert pic[0, 4, 0] == 255 and pic[0, 4, 1] == pic[0, 4, 2] == int(255 * (1 - 0.03 / (
        4 * 0.01 / 0.6745)))
    assert not residual_picture(np.full((2, 2), np.nan)).any()


def test_the_stage_keeps_the_residual_and_writes_it_only_when_asked(tmp_path):
    from photoelastic.pipeline.runner import run

    sc = mechanical_scene(0.02, "dark")
    folder = write_scene(sc, tmp_path / "scene")
    cfg = load_config(folder / "config.toml")
    opts = dataclasses.asdict(cfg.input)
    frame = load_frame(list_frames(folder, **opts)[0], **opts)
    data = analyse_frame(frame, cfg, outputs=("forces",))
    assert data.residual is None
    cfg.forces.residual = True
    data = analyse_frame(frame, cfg, outputs=("forces",))
    assert data.residual is not None and data.residual.shape == frame.fringe.shape
    # the loaded scene's disks explained to near the noise: the median |residual| over disk
    # pixels within 2 x that of gaussian noise of the rendered std (0.6745 sigma)
    med = float(np.nanmedian(np.abs(data.residual)))
    assert med < 2 * 0.6745 * 0.02, med
    cfg.output.outputs = ["forces"]
    run([str(folder)], cfg, tmp_path / "out")
    (name,) = [p.name for p in (tmp_path / "out").iterdir() if p.is_dir()]
    assert (tmp_path / "out" / name / S.RESIDUAL_FILE).is_file()
    cfg.forces.residual = False
    run([str(folder)], cfg, tmp_path / "out2")
    assert not (tmp_path / "out2" / name / S.RESIDUAL_FILE).exists()
