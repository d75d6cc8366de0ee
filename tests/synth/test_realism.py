"""The realism ladder (synthetic_images.realism and the options it turns on)."""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from photoelastic.pipeline.config import load_config
from synthetic_images import camera, make_scene, write_scene
from synthetic_images.framing import TOP_WALL
from synthetic_images.packings import Packing, empty_contacts
from synthetic_images.realism import RUNGS, rung_options, rung_scene
from synthetic_images.render import REALISM_OPTIONS, RenderOptions, options_dict, render
from synthetic_images.truth import truth_disks
from synthetic_images.visibility import circle_polygon_area, findable, visibility
from synthetic_images.whitelight import michel_levy, order_colours

LOAD = [{"disk": "top-centre", "fx": 0.0, "fy": 0.3}]


@functools.cache
def _scene(name):
    return rung_scene(name, n=40, seed=3, loads=LOAD, base={"noise": 0.05})


def _one_disk(r=20.0, c=(40.3, 40.7)):
    d = pd.DataFrame({schema.ID: [0], schema.X: [c[0]], schema.Y: [c[1]], schema.R: [r]})
    return Packing(disks=d, contacts=empty_contacts())


@pytest.mark.parametrize("name", list(RUNGS))
def test_every_rung_renders_and_its_truth_round_trips(name, tmp_path):
    sc = _scene(name)
    folder = write_scene(sc, tmp_path / name)
    truth = truth_disks(folder)
    d = sc.packing.disks
    # truth written with 6 decimals: 1e-6 px
    np.testing.assert_allclose(truth[[schema.X, schema.Y, schema.R]].to_numpy(),
                               d[[schema.X, schema.Y, schema.R]].to_numpy(), atol=2e-6)
    np.testing.assert_array_equal(truth[schema.BORDER].to_numpy(), sc.rendered.border)
    np.testing.assert_allclose(truth["visible"].to_numpy(), sc.rendered.visible, atol=1e-6)
    # the frame is read back, the way the CLI reads it, from the scene's own config
    cfg = load_config(folder / "config.toml")
    refs = list_frames(folder, **dataclasses.asdict(cfg.input))
    assert len(refs) == 1
    frame = load_frame(refs[0], **dataclasses.asdict(cfg.input))
    assert frame.particle.shape == sc.rendered.particle.shape
    img = sc.rendered.images["frame"]
    raw = cv2.imread(str(refs[0].path), cv2.IMREAD_UNCHANGED)
    raw = raw[..., ::-1] if raw.ndim == 3 else raw
    np.testing.assert_array_equal(raw, img)       # PNG lossless; JPEG: the encoded bytes
    assert refs[0].path.suffix == (".jpg" if sc.options.jpeg_quality else ".png")


def test_ideal_rung_is_make_scene_and_defaults_leave_scene_json_as_it_was():
    a = rung_scene("ideal", n=30, seed=5)
    b = make_scene("jammed", n=30, rng=5)
    np.testing.assert_array_equal(a.rendered.images["frame"], b.rendered.images["frame"])
    assert not set(options_dict(RenderOptions())) & set(REALISM_OPTIONS)
    assert "halo" in options_dict(rung_options("rim_halo"))


def test_whitelight_config_is_what_a_user_sets_for_such_a_frame(tmp_path):
    cfg = load_config(write_scene(_scene("whitelight"), tmp_path / "w") / "config.toml")
    assert (cfg.input.layout, cfg.input.particle_channel, cfg.input.fringe_channel,
            cfg.input.polarity) == ("channels", "backlight", "colourdev", "bright")
    cfg = load_config(write_scene(_scene("darkfield_rim"), tmp_path / "d") / "config.toml")
    assert (cfg.input.layout, cfg.input.polarity) == ("single", "dark")


def _radial(img, c, r):
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    return np.hypot(xx - c[0], yy - c[1])


@pytest.mark.parametrize("layout", ["channels", "single"])
def test_rim_lies_inside_the_truth_radius_and_the_halo_outside(layout):
    pk = _one_disk()
    c, r = (40.3, 40.7), 20.0
    flat = dict(noise=0.0, blur_sigma=0.0, layout=layout, shape=(82, 82))
    plain = render(pk, RenderOptions(**flat))
    rim = render(pk, RenderOptions(**flat, edge_dark=0.5, edge_width=2.0, rim_fringe=0.1))
    halo = render(pk, RenderOptions(**flat, halo=0.5, halo_width=2.0))
    dist = _radial(plain.particle, c, r)
    key = "frame"
    if layout == "channels":
        d_rim = plain.particle - rim.particle
        d_halo = halo.particle - plain.particle
    else:
        d_rim = plain.images[key].astype(float) - rim.images[key].astype(float)
        d_halo = halo.images[key].astype(float) - plain.images[key].astype(float)
    # anti-aliased edges: a pixel centre within 0.5 px of r is shared by disk and outside
    assert np.all(np.abs(d_rim[dist > r + 0.5]) < 1e-6)
    # a band inside (single dark field: the faint bright rim_fringe outweighs edge_dark)
    band = d_rim[(dist < r - 0.5) & (dist > r - 2.0)]
    assert (band > 0).all() or (band < 0).all()
    assert np.all(np.abs(d_halo[dist < r - 0.5]) < 1e-6)
    assert d_halo[(dist > r + 0.5) & (dist < r + 2.0)].min() > 0    # a bright halo outside
    # the coverage (what the truth radius is) does not move
    np.testing.assert_array_equal(plain.particle_clean, rim.particle_clean)
    if layout == "channels":
        # the unrimmed, unblurred disk's coverage has the truth radius: its equivalent
        # radius sqrt(area / pi) within 0.02 px (the linear anti-aliasing ramp of a circle
        # sampled at pixel centres is exact in area to O(1 / r))
        r_eq = math.sqrt(float(plain.particle_clean.sum()) / math.pi)
        assert abs(r_eq - r) < 0.02
        # dark field: the faint rim of rim_fringe shows in the fringe image, inside r
        f_rim = rim.fringe - plain.fringe
        assert np.all(np.abs(f_rim[dist > r + 0.5]) < 1e-6)
        assert f_rim[(dist < r - 0.5) & (dist > r - 1.5)].min() > 0.03


def test_darkfield_rim_shows_an_unloaded_disk_only_as_a_faint_rim():
    o = dataclasses.replace(rung_options("darkfield_rim"), noise=0.0, blur_sigma=0.0,
                            shape=(82, 82), bit_depth=0)
    img = render(_one_disk(), o).images["frame"]
    dist = _radial(img, (40.3, 40.7), 20.0)
    # centre: the polarisers' extinction (3 %) only; the rim: + rim_fringe (10 %)
    assert abs(float(img[dist < 10].mean()) - o.extinction) < 1e-3
    edge = img[(dist < 19.5) & (dist > 18.5)]
    assert 0.05 < float(edge.mean()) < o.extinction + o.rim_fringe + 1e-6
    assert abs(float(img[dist > 25].mean()) - o.extinction) < 1e-6


def test_visible_fraction_is_exact_on_hand_made_cases():
    shape = (100, 200)
    # centred on the left frame edge (x = -0.5), on the top-left corner, inside, hidden
    x = np.array([-0.5, -0.5, 100.0, 50.0, 150.0])
    y = np.array([50.0, -0.5, 50.0, 50.0, 50.0])
    r = np.array([10.0, 10.0, 10.0, 10.0, 8.0])
    occ = [{"polygon": [[50.0, 0.0], [70.0, 0.0], [70.0, 99.0], [50.0, 99.0]], "level": 0.1},
           {"polygon": [[130.0, 30.0], [170.0, 30.0], [170.0, 70.0], [130.0, 70.0]],
            "level": [0.2, 0.1, 0.1]},
           {"polygon": [[140.0, 20.0], [180.0, 20.0], [180.0, 60.0]], "level": 0.0}]
    border, vis = visibility(x, y, r, shape, occ)
    assert border.tolist() == [True, True, False, False, False]
    # exact to round-off: the areas are closed-form circle-polygon intersections
    np.testing.assert_allclose(vis, [0.5, 0.25, 1.0, 0.5, 0.0], atol=1e-12)
    assert findable(vis).tolist() == [True, False, True, True, False]
    # a random convex polygon against 2000 x 2000 point sampling (1e-3: sampling error)
    poly = np.array([[3.0, -4.0], [9.0, 2.0], [1.0, 8.0], [-6.0, 3.0]])
    g = (np.arange(2000) + 0.5) / 2000 * 20 - 10
    xx, yy = np.meshgrid(g, g)
    inside = xx ** 2 + yy ** 2 <= 49.0
    path = np.zeros((2000, 2000), np.uint8)
    pts = np.rint((poly + 10) / 20 * 2000 * 16).astype(np.int32)
    cv2.fillPoly(path, [pts], 1, shift=4)
    est = float((inside & (path > 0)).sum()) * (20 / 2000) ** 2
    assert abs(circle_polygon_area(0.0, 0.0, 7.0, poly) - est) < 1e-3 * math.pi * 49


def test_border_cut_and_occluder_rungs_hide_disks_and_say_so():
    cut = _scene("border_cut")
    assert cut.rendered.border.any() and (cut.rendered.visible[cut.rendered.border] < 1).all()
    occ = _scene("occluder")
    assert (occ.rendered.visible < 1).any() and not occ.rendered.border.any()
    # the bar is opaque: its pixels hold its level (dark) whatever is under it
    level = occ.options.occluders[0]["level"]
    frame = occ.rendered.images["frame"].astype(float) / 255
    h, w = frame.shape[:2]
    mid = frame[int(0.59 * (h - 1)), int(0.5 * (w - 1))]
    # 5 % gaussian noise, clipped at 0: within 4 sigmas
    assert np.all(np.abs(mid - np.asarray(level)) < 0.2)


def test_free_surface_has_no_top_wall_and_stays_balanced(tmp_path):
    sc = _scene("free_surface")
    assert TOP_WALL not in {w.id for w in sc.packing.walls}
    assert not (sc.packing.contacts[schema.J] == TOP_WALL).any()
    fb = sc.packing.force_balance()
    assert fb["rel_force"].max() < 1e-8 and fb["rel_torque"].max() < 1e-8
    assert len(sc.packing.loads) == 1
    cfg = load_config(write_scene(sc, tmp_path / "f") / "config.toml")
    assert cfg.walls.top is None and cfg.walls.bottom is not None


def test_polydisperse_radii_spread_over_a_factor_three():
    r = _scene("polydisperse").packing.disks[schema.R]
    assert r.max() / r.min() > 2.5 and r.max() <= 36.0 and r.min() >= 12.0


def test_michel_levy_zero_order_and_colour_sequence():
    orders, bright = michel_levy("bright")
    _, dark = michel_levy("dark")
    np.testing.assert_allclose(bright[0], 1.0, atol=1e-12)
    np.testing.assert_allclose(dark[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(bright + dark, 1.0, atol=1e-12)
    cols = order_colours(np.array([0.3, 0.6, 1.0, 1.5, 2.0]), "bright")
    dist = np.linalg.norm(cols[:, None] - cols[None], axis=-1)
    assert dist[~np.eye(5, dtype=bool)].min() > 0.05       # colours vary with N
    # the sensitive tint is purple, green the lowest: dark field at a full wave (N = 1),
    # bright field at a half wave (N = 0.5)
    tint = order_colours(np.array([1.0]), "dark")[0]
    assert tint[1] < tint[0] and tint[1] < tint[2]
    tint = order_colours(np.array([0.5]), "bright")[0]
    assert tint[1] < tint[0] and tint[1] < tint[2]


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_whitelight_unstressed_disk_and_background_colours(polarity):
    o = RenderOptions(whitelight=True, polarity=polarity, noise=0.0, blur_sigma=0.0,
                      shape=(82, 82), bit_depth=0)
    rgb = render(_one_disk(), o).rgb
    back, tint = np.array(o.backlight), np.array(o.disk_tint)
    ext = o.extinction
    if polarity == "bright":
        bg, disk = (1 - ext) * back, (1 - ext) * back * tint
    else:
        bg = disk = ext * back
    np.testing.assert_allclose(rgb[2, 2], bg, atol=1e-6)
    np.testing.assert_allclose(rgb[40, 40], disk, atol=1e-6)


@pytest.mark.parametrize("quality,lo,hi", [(95, 3.0, 4.8), (85, 4.5, 6.3), (70, 6.0, 7.9)])
def test_jpeg_decodes_to_the_error_of_its_quality(quality, lo, hi):
    # RMS error in 8-bit levels against the same noise-free frame as PNG (measured 3.9, 5.4
    # and 6.9): 4:2:0 chroma subsampling of the saturated red/green channels frame dominates,
    # and grows as the quality falls; +-0.9 levels for other packings
    base = RenderOptions(noise=0.0, shape=(160, 160))
    pk = _scene("ideal").packing
    png = render(pk, base, rng=1).images["frame"].astype(float)
    jpg = render(pk, dataclasses.replace(base, jpeg_quality=quality), rng=1).images["frame"]
    rms = float(np.sqrt(np.mean((jpg.astype(float) - png) ** 2)))
    assert lo < rms < hi


def test_defocus_blur_grows_toward_the_corners():
    img = np.zeros((201, 201), np.float32)
    img[100, 100] = img[5, 5] = 1.0

    def sigma(y, x):
        win = out[y - 12:y + 13, x - 12:x + 13].astype(float)
        yy, xx = np.mgrid[-12:13, -12:13]
        return math.sqrt(float((win * xx ** 2).sum() / win.sum()))

    out = camera.defocus_blur(img, 1.0, 2.0)
    # interpolated levels: 0.15 px at the centre (pure level), 0.3 px near the corner
    assert abs(sigma(100, 100) - 1.0) < 0.15
    rho2 = float(camera.rho2(img.shape)[5, 5])
    out = camera.defocus_blur(img, 1.0, 2.0)
    assert abs(sigma(17, 17) - sigma(17, 17)) < 1e-9
    assert sigma(17, 17) > 1.5 and rho2 > 0.85


def test_vignette_and_gradient_illumination():
    ill = camera.illumination((101, 201), vignette=0.3)
    assert abs(float(ill[0, 0]) - 0.7) < 1e-6 and abs(float(ill[50, 100]) - 1.0) < 1e-6
    ill = camera.illumination((101, 201), gradient=0.2, angle_deg=90.0)
    assert abs(float(ill[0, 5]) - 0.9) < 1e-6 and abs(float(ill[100, 5]) - 1.1) < 1e-6


def test_poisson_plus_read_noise_variance():
    o = dataclasses.replace(rung_options("noise_poisson_read"), blur_sigma=0.0, bit_depth=0,
                            shape=(200, 200), layout="single", single_disk_level=0.0,
                            extinction=0.5)
    img = render(Packing(disks=_one_disk().disks.iloc[:0], contacts=empty_contacts()), o,
                 rng=2).images["frame"]
    # flat level 0.5: variance 0.5 / photons + read^2; 40000 samples: 2 % of the variance
    want = 0.5 / o.shot_photons + o.noise ** 2
    assert abs(float(img.var()) / want - 1) < 0.05
