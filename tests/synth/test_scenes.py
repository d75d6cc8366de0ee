"""Rendering layouts, bit depths and polarities; scene folders; seeds; config; CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.pipeline.config import load_config
from synthetic_images import packings as pk
from synthetic_images.__main__ import main
from synthetic_images.packings import base as pk_base
from synthetic_images.render import RenderOptions, render
from synthetic_images.scenes import demo, make_scene, write_scene, write_series


@pytest.fixture(scope="module")
def packing():
    return pk.jammed(40, radii=(12.0, 16.0), rng=3,
                     loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.5}])


DTYPES = {8: np.uint8, 16: np.uint16, 0: np.float32}


@pytest.mark.parametrize("layout", ["single", "channels", "paired"])
@pytest.mark.parametrize("bit_depth", [8, 16, 0])
@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_layouts_shapes_and_dtypes(packing, layout, bit_depth, polarity):
    out = render(packing, RenderOptions(layout=layout, bit_depth=bit_depth, polarity=polarity),
                 rng=0)
    h, w = out.particle.shape
    x1, y1 = packing.box[2], packing.box[3]
    assert w >= x1 and h >= y1
    for a in (out.fringe, out.particle, out.fringe_clean, out.particle_clean, out.s_diff):
        assert a.shape == (h, w) and a.dtype == np.float32
    for a in (out.fringe, out.particle, out.fringe_clean, out.particle_clean):
        assert a.min() >= 0 and a.max() <= 1
    if layout == "paired":
        assert set(out.images) == {"particle", "fringe"}
        shapes = [(h, w)] * 2
    else:
        assert set(out.images) == {"frame"}
        shapes = [(h, w, 3) if layout == "channels" else (h, w)]
    for img, shp in zip(out.images.values(), shapes):
        assert img.shape == shp and img.dtype == DTYPES[bit_depth]


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_signal_levels(packing, polarity):
    opts = RenderOptions(polarity=polarity, noise=0.0, blur_sigma=0.0, bit_depth=0,
                         layout="channels")
    out = render(packing, opts, rng=0)
    cov = out.particle_clean
    inside, outside = cov == 1, cov == 0
    # particle channel: disks at particle_level, background 0.05 (dark) / 0.9 (bright)
    bg = 0.05 if polarity == "dark" else 0.9
    np.testing.assert_allclose(out.particle[inside], 0.6, atol=1e-6)
    np.testing.assert_allclose(out.particle[outside], bg, atol=1e-6)
    # fringe channel: extinction background (dark) or light background (bright)
    fbg = 0.03 if polarity == "dark" else 0.97
    np.testing.assert_allclose(out.fringe[outside], fbg, atol=1e-6)
    # inside: extinction + (1 - extinction) I with I the ideal intensity
    ideal = out.fringe_clean[inside]
    if polarity == "dark":
        np.testing.assert_allclose(out.fringe[inside], 0.03 + 0.97 * ideal, atol=1e-5)
    else:
        np.testing.assert_allclose(out.fringe[inside], 0.97 * ideal, atol=1e-5)
    # channels frame: red = particle, green = fringe, blue = 0.15 particle
    frame = out.images["frame"]
    np.testing.assert_allclose(frame[..., 0], out.particle, atol=1e-6)
    np.testing.assert_allclose(frame[..., 1], out.fringe, atol=1e-6)
    np.testing.assert_allclose(frame[..., 2], 0.15 * out.particle, atol=1e-6)
    # dark-field identity I = sin^2(pi s_diff / f_sigma) at pixels 2 px inside one disk (at
    # overlapping edges the two disks' contributions are averaged instead)
    yy, xx = np.mgrid[0:cov.shape[0], 0:cov.shape[1]]
    deep = np.zeros_like(inside)
    for _, d in packing.disks.iterrows():
        deep |= np.hypot(xx - d[schema.X], yy - d[schema.Y]) < d[schema.R] - 2
    expect = np.sin(np.pi * out.s_diff[deep] / 100.0) ** 2
    if polarity == "bright":
        expect = 1 - expect
    # float32 sin of phases up to ~30 rad
    np.testing.assert_allclose(out.fringe_clean[deep], expect, atol=2e-4)


@pytest.mark.parametrize("noise", [0.02, 0.05])
def test_noise_level(packing, noise):
    clean = render(packing, RenderOptions(noise=0.0, bit_depth=0), rng=0)
    noisy = render(packing, RenderOptions(noise=noise, bit_depth=0), rng=0)
    # away from the clip at 0: the particle image inside disks (level 0.6)
    m = clean.particle_clean == 1
    d = noisy.particle[m] - clean.particle[m]
    assert np.std(d) == pytest.approx(noise, rel=0.05)      # > 10^4 samples: std error < 1 %


def test_realism_knobs_change_the_image(packing):
    base = RenderOptions(noise=0.0, bit_depth=0)
    ref = render(packing, base, rng=0).fringe
    for kw in ({"blur_sigma": 2.0}, {"gradient": 0.2}, {"gamma": 0.8}, {"crosstalk": 0.1},
               {"fsigma_scatter": 0.2}, {"edge_dark": 0.3}, {"shot_noise": True},
               {"extinction": 0.05}):
        out = render(packing, RenderOptions(**{**base.__dict__, **kw}), rng=0)
        assert not np.allclose(out.fringe, ref) or not np.allclose(out.particle,
                                                                    render(packing, base,
                                                                           rng=0).particle), kw


def test_bad_options_name_the_option(packing):
    with pytest.raises(ValueError, match="layout"):
        render(packing, RenderOptions(layout="stereo"))
    with pytest.raises(ValueError, match="bit_depth"):
        render(packing, RenderOptions(bit_depth=12))
    with pytest.raises(ValueError, match="kind"):
        make_scene("hexagonal")


def _folder_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("kind,kw", [("jammed", {"n": 30, "radii": (12.0, 16.0)}),
                                     ("planted", {"n": 40, "radii": (12.0, 16.0)}),
                                     ("honeycomb", {"nx": 4, "ny": 4, "r": 15.0})])
def test_same_seed_same_bytes(tmp_path, kind, kw):
    a = write_scene(make_scene(kind, rng=5, **kw), tmp_path / "a")
    b = write_scene(make_scene(kind, rng=5, **kw), tmp_path / "b")
    fa, fb = _folder_bytes(a), _folder_bytes(b)
    assert fa.keys() == fb.keys() and fa == fb
    c = write_scene(make_scene(kind, rng=6, **kw), tmp_path / "c")
    assert _folder_bytes(c)["frame_0000.png"] != fa["frame_0000.png"]


@pytest.mark.parametrize("layout,bit_depth", [("channels", 8), ("single", 16), ("paired", 8)])
def test_write_scene_folder(tmp_path, layout, bit_depth):
    loads = [{"disk": "top-centre", "fx": 0.0, "fy": 0.4}]
    sc = make_scene("jammed", n=30, radii=(12.0, 16.0), loads=loads, rng=2,
                    render=RenderOptions(layout=layout, bit_depth=bit_depth))
    out = write_scene(sc, tmp_path / "scene")
    names = ["frame_0000_unpol.png", "frame_0000_pol.png"] if layout == "paired" else \
        ["frame_0000.png"]
    for name in names:
        img = cv2.imread(str(out / name), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.dtype == (np.uint8 if bit_depth == 8 else np.uint16)
    if layout == "channels":
        img = cv2.imread(str(out / "frame_0000.png"), cv2.IMREAD_UNCHANGED)[..., ::-1]
        np.testing.assert_array_equal(img, sc.rendered.images["frame"])   # RGB order kept
    truth = out / schema.TRUTH_DIR
    disks = pd.read_csv(truth / schema.DISKS_FILE)
    contacts = pd.read_csv(truth / schema.CONTACTS_FILE)
    loads_df = pd.read_csv(truth / schema.LOADS_FILE)
    assert list(disks.columns[:4]) == [schema.ID, schema.X, schema.Y, schema.R]
    assert list(contacts.columns) == [schema.I, schema.J, schema.X, schema.Y, schema.KIND,
                                      schema.GAP, schema.FX, schema.FY]
    assert list(loads_df.columns) == [schema.LOAD, schema.X, schema.Y, schema.FX, schema.FY,
                                      schema.DISK]
    # the written truth still balances (CSV precision: 9 significant digits)
    fb = pk.force_balance(disks, contacts, loads_df)
    assert fb["rel_force"].max() < 1e-6 and fb["rel_torque"].max() < 1e-6
    meta = json.loads((out / schema.SCENE_FILE).read_text())
    assert meta["seed"] == 2 and meta["version"] and meta["units"]["fx"] == "N"
    assert meta["render"]["layout"] == layout and meta["frames"] == names
    cfg = load_config(out / "config.toml")
    assert cfg.input.layout == layout and cfg.input.polarity == "dark"
    if layout == "channels":
        assert (cfg.input.particle_channel, cfg.input.fringe_channel) == ("red", "green")
    assert cfg.detect.radius_min <= 12.0 and cfg.detect.radius_max >= 16.0
    assert cfg.walls.mode == "config"
    x0, y0, x1, y1 = sc.packing.box
    assert (cfg.walls.left, cfg.walls.top, cfg.walls.right, cfg.walls.bottom) == (x0, y0, x1, y1)
    assert len(cfg.loads) == 1
    # truth CSVs keep 9 significant digits; config.toml keeps full precision
    assert cfg.loads[0].x == pytest.approx(loads_df.at[0, schema.X], abs=1e-6)
    assert cfg.loads[0].y == pytest.approx(loads_df.at[0, schema.Y], abs=1e-6)
    assert cfg.loads[0].fy == 0.4


def test_lattice_scene_has_no_walls(tmp_path):
    out = write_scene(make_scene("square", nx=3, ny=3, r=15.0, rng=0), tmp_path / "sq")
    cfg = load_config(out / "config.toml")
    assert cfg.walls.mode == "none" and cfg.loads == []


def test_write_series(tmp_path):
    out = write_series(tmp_path / "series", frames=3, drift=0.5, rng=4, kind="jammed", n=25,
                       radii=(12.0, 16.0))
    frames = sorted(p.name for p in out.glob("frame_*.png"))
    assert frames == [f"frame_{k:04d}.png" for k in range(3)]
    shapes = {cv2.imread(str(out / f)).shape for f in frames}
    assert len(shapes) == 1
    d = [pd.read_csv(out / schema.TRUTH_DIR / f"frame_{k:04d}" / schema.DISKS_FILE)
         for k in range(3)]
    assert all((x[schema.TRACK] == x[schema.ID]).all() for x in d)
    step = np.hypot(d[1][schema.X] - d[0][schema.X], d[1][schema.Y] - d[0][schema.Y])
    assert 0 < step.mean() < 3 * 0.5        # a 2-D gaussian step of 0.5 px std per axis
    meta = json.loads((out / schema.SCENE_FILE).read_text())
    assert meta["series"]["frames"] == 3 and len(meta["frames"]) == 3
    load_config(out / "config.toml")


@pytest.mark.slow
def test_cli_main_and_demo(tmp_path):
    rc = main(["-o", str(tmp_path / "cli"), "--kind", "jammed", "--n", "25", "--radii", "12",
               "16", "--seed", "1", "--layout", "paired", "--noise", "0.05", "--polarity",
               "bright", "--load", "0.5"])
    assert rc == 0
    assert (tmp_path / "cli" / "frame_0000_pol.png").is_file()
    cfg = load_config(tmp_path / "cli" / "config.toml")
    assert cfg.input.polarity == "bright" and len(cfg.loads) == 1
    assert main(["-o", str(tmp_path / "bad"), "--kind", "square", "--nx", "2", "--ny", "2",
                 "--load", "1"]) == 2
    out = demo(tmp_path / "demo")
    assert (out / "frame_0000.png").is_file() and (out / "config.toml").is_file()
    assert (out / "frame_0002.png").is_file()  # the demo is a short time series
    assert main(["-o", str(tmp_path / "demo2"), "--demo"]) == 0
    assert (tmp_path / "demo2" / "config.toml").read_bytes() == (out / "config.toml").read_bytes()


# --------------------------------------------------------------------------------------
# control rays of planted scenes
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("load_deg", [0.0, 30.0, -20.0])
def test_away_rays_are_farthest_from_symmetric_branches(load_deg):
    from synthetic_images.planting import CONTROL_SPREAD, _away_rays, rotated
    a = np.radians(load_deg)
    u = np.array([-np.sin(a), np.cos(a)])      # load direction, "down" turned by load_deg
    start = np.array([250.0, 10.0])           # below the top face: rays must point down
    # predicted branches at +-60 deg from the load direction
    branches = [rotated(np.array([start, start + 100 * u, start + 200 * u]), s) for s in (60, -60)]
    rays, sep = _away_rays(branches, u, (0.0, 0.0, 500.0, 500.0))
    ang = [np.degrees(np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v)) for v in
           (r[1] - r[0] for r in rays)]
    # the best split of the 30 deg spread is symmetric: +-15 deg, 45 deg from each branch
    # (1 deg grid)
    assert sorted(np.round(ang, 6)) == [-CONTROL_SPREAD / 2, CONTROL_SPREAD / 2]
    assert sep == pytest.approx(45.0)
    for r in rays:
        assert np.allclose(r[0], start)
        assert (r[1] >= 1.0 - 1e-9).all() and (r[1] <= 499.0 + 1e-9).all()  # inside the box
        assert np.isclose(r[1], 1.0).any() or np.isclose(r[1], 499.0).any()  # reaches it


@pytest.mark.parametrize("load_deg", [0.0, 30.0, -20.0])
def test_branch_angles_are_signed_from_the_load(load_deg):
    from synthetic_images.planting import _branch_angles, rotated
    a = np.radians(load_deg)
    u = np.array([-np.sin(a), np.cos(a)])
    start = np.array([250.0, 10.0])
    branches = [rotated(np.array([start, start + 100 * u, start + 200 * u]), s)
                for s in (50.0, -35.0)]
    # rotated() turns by +s towards cross(u, v) > 0, the sign _branch_angles reports
    assert np.allclose(_branch_angles(branches, u), [50.0, -35.0])
    assert np.allclose(_branch_angles(branches, u, abs_=True), [50.0, 35.0])


def test_planted_straight_option_is_checked():
    from synthetic_images.scenes import make_scene
    with pytest.raises(ValueError, match="straight"):
        make_scene("planted", n=20, curves="characteristics", rotate_deg=40.0,
                   loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}], straight="loads")


def test_scene_config_carries_the_render_blur_and_crosstalk_only_for_channels():
    import tomllib

    from synthetic_images import RenderOptions, make_scene
    from synthetic_images.scenes import config_toml
    sc = make_scene("jammed", n=20, rng=1, render=None)
    for layout, ct in (("channels", 0.2), ("paired", 0.0), ("single", 0.0)):
        cfg = tomllib.loads(config_toml(sc.packing, RenderOptions(layout=layout, blur_sigma=2.5,
                                                                  crosstalk=0.2)))
        assert cfg["photo"]["blur_sigma"] == 2.5      # the force calibration's blur
        assert cfg["input"]["crosstalk"] == ct


def test_paired_fringe_has_no_crosstalk():
    # separate files do not leak into each other: the pipeline removes crosstalk only from
    # the channels layout, and a paired fringe image carried it (0.914 against 0.795)
    from synthetic_images import RenderOptions, make_scene
    a = make_scene("jammed", n=20, rng=1, render=RenderOptions(layout="paired", noise=0.0,
                                                               crosstalk=0.2))
    b = make_scene("jammed", n=20, rng=1, render=RenderOptions(layout="paired", noise=0.0))
    np.testing.assert_array_equal(a.rendered.fringe, b.rendered.fringe)


def test_cli_chain_force_default_is_the_library_one():
    from synthetic_images import __main__ as cli
    from synthetic_images.packings import CHAIN_FORCE
    assert cli.build_parser().parse_args(["-o", "x"]).chain_force == CHAIN_FORCE


def test_s_diff_at_a_shared_edge_is_a_mean_not_a_sum():
    # two touching disks in a horizontal chain: at the pixels their anti-aliased edges share,
    # s_diff was the sum of both disks' s1 - s2 (31.8 against 15.9 each at the contact)
    import pandas as pd

    from synthetic_images import packings as pk
    from synthetic_images.render import RenderOptions, disk_loads, render
    from synthetic_images.stress import disk_stress, principal_difference
    f, r = 0.1, 20.0
    d = pk_base._disk_frame([30.0, 70.0], [40.0, 40.0], [r, r])
    c = pd.DataFrame({"i": [0, 0, 1], "j": [1, -1, -2], "x": [50.0, 10.0, 90.0],
                      "y": [40.0, 40.0, 40.0], "kind": ["disk", "wall", "wall"],
                      "gap": [0.0, 0.0, 0.0], "fx": [-f, f, -f], "fy": [0.0, 0.0, 0.0]})
    p = pk.Packing(disks=d, contacts=c)
    o = RenderOptions(shape=(80, 100), blur_sigma=0, noise=0, bit_depth=0)
    out = render(p, o, rng=0)
    loads = disk_loads(p)
    for row in (36, 38, 40):
        own = []
        for k in (0, 1):
            x, y = p.disks.loc[k, ["x", "y"]]
            s = disk_stress(np.array([(50 - x) / o.px_per_m]), np.array([(row - y) / o.px_per_m]),
                            radius=r / o.px_per_m, angles=loads[k][0], forces=loads[k][1],
                            cap=o.contact_width / o.px_per_m)
            own.append(float(principal_difference(*s)[0]))
        assert min(own) - 1e-3 <= out.s_diff[row, 50] <= max(own) + 1e-3, (row, own)
