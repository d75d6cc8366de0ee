"""Numerical-stability stress tests on pathological images (issue 7, image half).

Every image goes through ``pipeline.process_frame`` from a file (PNG or TIFF) with a
config that plans every stage (a ``[[loads]]`` entry), and the image-facing stage
functions are called on the raw arrays too. What is checked: the frame ends "ok" (an
all-black frame is a legitimate frame with no disks), no exception or warning leaks
from a stage (warnings are errors in the test run, and a stage that raises marks the
frame "failed"), every stage is either run or skipped with a reason, and every NaN in an
output table is explained by a regime, flag or validity column of its row.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from photoelastic import contacts as contacts_mod
from photoelastic import detect, photo, pipeline, schema
from photoelastic.detect.walls import box_walls, detect_walls
from photoelastic.io.frames import Frame
from photoelastic.io.listing import list_frames
from photoelastic.output.overlay import draw_overlay
from photoelastic.pipeline import graph as pipeline_graph
from photoelastic.pipeline.config import config_from_dict
from photoelastic.theory.fabric import fabric_tensors, phase_map
from synthetic_images import RenderOptions, make_scene

RADII = (20.0, 28.0)
RANGE = (18.0, 31.0)     # detection radius range: the scene's radii -10 % / +10 %


@pytest.fixture(scope="module")
def scene():
    """A small loaded jammed packing rendered as a float single-layout frame (no quantisation)."""
    sc = make_scene("jammed", n=40, radii=RADII,
                    loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.5}],
                    render=RenderOptions(layout="single", noise=0.02, bit_depth=0), rng=3)
    return sc


def _config(sc, **over) -> object:
    x0, y0, x1, y1 = sc.packing.box
    ld = sc.packing.loads.iloc[0]
    d = {"input": {"layout": "single", "px_per_mm": sc.options.px_per_m / 1000.0},
         "detect": {"radius_min": RANGE[0], "radius_max": RANGE[1]},
         "walls": {"mode": "config", "left": x0, "right": x1, "top": y0, "bottom": y1},
         "photo": {"f_sigma": sc.options.f_sigma},
         "loads": [{"x": float(ld[schema.X]), "y": float(ld[schema.Y]),
                    "fx": float(ld[schema.FX]), "fy": float(ld[schema.FY])}]}
    for k, v in over.items():
        d.setdefault(k, {}).update(v)
    return config_from_dict(d)


def _base(sc) -> np.ndarray:
    return np.asarray(sc.rendered.images["frame"], dtype=np.float32)


def _images(sc) -> dict[str, tuple[str, np.ndarray, bool]]:
    """name -> (file suffix, pixels as written, whether the scene's disks are visible)."""
    base = _base(sc)
    h, w = base.shape
    g = np.random.default_rng(7)
    nan = base.copy()
    nan[5:40, 5:200] = np.nan            # a band of dead pixels across the top rim
    nan[150:170, 60:70] = np.inf
    nan[200, 200] = -np.inf
    all_nan = np.full((h, w), np.nan, np.float32)
    one = make_scene("square", nx=1, ny=1, r=24.0,
                     render=RenderOptions(layout="single", noise=0.02), rng=1)
    return {
        "black": (".png", np.zeros((h, w), np.uint8), False),
        "black_16bit": (".png", np.zeros((h, w), np.uint16), False),
        "white": (".png", np.full((h, w), 255, np.uint8), False),
        "white_float": (".tiff", np.ones((h, w), np.float32), False),
        # 4x over-exposed: the fringes clip flat at 255 over most of every disk
        "saturated": (".png", np.clip(base * 4.0 * 255.0, 0, 255).astype(np.uint8), True),
        "nan_inf_float": (".tiff", nan, True),
        "all_nan_float": (".tiff", all_nan, False),
        "one_by_one": (".png", np.zeros((1, 1), np.uint8), False),
        "one_disk": (".png", one.rendered.images["frame"], False),
        # 16-bit with 13 grey levels in all: 1000..1012 of 65535
        "tiny_range_16bit": (".png", (1000 + np.round(base * 12)).astype(np.uint16), True),
        "extreme_noise": (".png", np.clip((base + g.normal(0.0, 0.5, base.shape)) * 255, 0, 255)
                          .astype(np.uint8), False),
    }


CASES = ("black", "black_16bit", "white", "white_float", "saturated", "nan_inf_float",
         "all_nan_float", "one_by_one", "one_disk", "tiny_range_16bit", "extreme_noise")


def _write(path: Path, img: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), img), path
    return path


def _explained(out: Path) -> None:
    """Every NaN in an output table has a column of its row saying why."""
    fab = out / schema.FABRIC_FILE
    if fab.exists():
        f = pd.read_csv(fab)
        bad = f[[schema.PXX, schema.PXY, schema.PYY]].isna().any(axis=1)
        # P exists exactly for the classified grains: a NaN P must be a rattler/boundary/degenerate
        assert not f.loc[bad, schema.REGIME].isin([schema.HYPERBOLIC, schema.ELLIPTIC]).any()
        assert f[schema.REGIME].notna().all()
    dk = out / schema.DISKS_FILE
    if dk.exists():
        d = pd.read_csv(dk)
        num = [c for c in (schema.X, schema.Y, schema.R, schema.QUALITY) if c in d]
        assert not d[num].isna().any().any()
        for c in (schema.G2, schema.FORCE):
            if c in d:
                # the disk mean of G^2 is undefined only for a disk without finite pixels,
                # which can only be one cut by the border
                miss = d[c].isna()
                assert d.loc[miss, schema.BORDER].astype(bool).all(), c
    ct = out / schema.CONTACTS_FILE
    if ct.exists():
        c = pd.read_csv(ct)
        assert not c[[schema.I, schema.J, schema.X, schema.Y]].isna().any().any()
        if schema.FORCE in c and len(c):
            # a contact force is NaN only where a disk force is: none here (checked above)
            d = pd.read_csv(dk)
            if schema.FORCE in d and d[schema.FORCE].notna().all():
                assert c[schema.FORCE].notna().all()
    cv = out / schema.CURVES_FILE
    if cv.exists():
        k = pd.read_csv(cv, keep_default_na=True)
        assert not k[[schema.X, schema.Y]].isna().any().any()
        # a step off any grain has no regime: its flag says why (void, wall, no_direction...)
        assert (k[schema.REGIME].notna() | k[schema.FLAG].notna()).all()
    ch = out / schema.CHAINS_FILE
    if ch.exists():
        assert not pd.read_csv(ch)[[schema.X, schema.Y, schema.DISK]].isna().any().any()
    sc = out / schema.SCORE_FILE
    if sc.exists():
        s = json.loads(sc.read_text())
        if not s.get("scored"):
            assert s.get("reason")


def _run(tmp_path: Path, name: str, suffix: str, img: np.ndarray, cfg):
    p = _write(tmp_path / f"{name}{suffix}", img)
    ref = list_frames([str(p)], layout="single")[0]
    res = pipeline.process_frame(ref, cfg, tmp_path / "out")
    out = tmp_path / "out" / ref.name
    info = json.loads((out / schema.FRAME_FILE).read_text())
    return res, info, out


@pytest.mark.parametrize("name", CASES)
def test_process_frame_survives(scene, tmp_path, name):
    suffix, img, visible = _images(scene)[name]
    res, info, out = _run(tmp_path, name, suffix, img, _config(scene))
    assert res.row["status"] == schema.STATUS_OK, res.row["error"]
    for stage in pipeline_graph.STAGES:
        assert stage in info["timings"] or info["skipped"].get(stage), stage
    _explained(out)
    n = res.row["n_disks"]
    if visible:
        # the scene's disks are still in the image: most of them must be found
        truth = scene.packing.disks
        d = pd.read_csv(out / schema.DISKS_FILE)
        dist, _ = cKDTree(d[[schema.X, schema.Y]].to_numpy()).query(
            truth[[schema.X, schema.Y]].to_numpy())
        # 0.25 r: a detection that far off is another disk's
        assert np.mean(dist < 0.25 * truth[schema.R].to_numpy()) >= 0.6, name
    if n == 0:
        # nothing to stand on: the load cannot be resolved, and every later stage says so
        assert info["skipped"]["loads"]
        for stage in ("trace", "chains", "score"):
            assert "skipped" in info["skipped"][stage]
        cols = pd.read_csv(out / schema.DISKS_FILE).columns.tolist()
        assert cols[:6] == list(schema.DISK_COLUMNS)


@pytest.mark.parametrize("name", ("black", "white", "saturated", "nan_inf_float",
                                  "tiny_range_16bit"))
def test_bright_field_config_survives(scene, tmp_path, name):
    # the same pixels read as a bright-field frame: the polarity-dependent paths (contact
    # validation level, calibration, detection sign) must hold up as well
    suffix, img, _ = _images(scene)[name]
    res, info, out = _run(tmp_path, name, suffix, img,
                          _config(scene, input={"polarity": "bright"}))
    assert res.row["status"] == schema.STATUS_OK, res.row["error"]
    for stage in pipeline_graph.STAGES:
        assert stage in info["timings"] or info["skipped"].get(stage), stage
    _explained(out)


@pytest.mark.parametrize("name", ("black", "black_16bit", "white", "white_float", "one_by_one",
                                  "all_nan_float"))
def test_featureless_frames_have_no_disks(scene, tmp_path, name):
    suffix, img, _ = _images(scene)[name]
    res, _, _ = _run(tmp_path, name, suffix, img, _config(scene))
    assert res.row["n_disks"] == 0


def test_one_disk_frame_finds_it(scene, tmp_path):
    suffix, img, _ = _images(scene)["one_disk"]
    cfg = _config(scene, walls={"mode": "none", "left": None, "right": None, "top": None,
                                "bottom": None})
    res, info, out = _run(tmp_path, "one_disk", suffix, img, cfg)
    assert res.row["status"] == schema.STATUS_OK, res.row["error"]
    d = pd.read_csv(out / schema.DISKS_FILE)
    assert len(d) == 1
    f = pd.read_csv(out / schema.FABRIC_FILE)
    assert f[schema.REGIME].tolist() == [schema.RATTLER]   # no contact: no loop, no P


@pytest.mark.parametrize("validate", (True, False))
def test_saturated_frame_contact_forces_are_finite(scene, tmp_path, validate):
    # clipped fringes give G^2 = 0 at many probes: the force split must not turn into 0/0
    suffix, img, _ = _images(scene)["saturated"]
    cfg = _config(scene, contacts={"validate": validate})
    res, _, out = _run(tmp_path, "saturated", suffix, img, cfg)
    assert res.row["status"] == schema.STATUS_OK, res.row["error"]
    c = pd.read_csv(out / schema.CONTACTS_FILE)
    assert len(c) and c[schema.FORCE].notna().all()


# ------------------------------------------------------------------------------------
# stage functions on raw arrays
# ------------------------------------------------------------------------------------

def _arrays(sc) -> dict[str, np.ndarray]:
    base = _base(sc)
    nan = base.copy()
    nan[::7, ::5] = np.nan
    nan[3, :] = np.inf
    return {"zeros": np.zeros_like(base), "ones": np.ones_like(base), "nan_inf": nan,
            "all_nan": np.full_like(base, np.nan), "1x1": np.zeros((1, 1), np.float32),
            "2x2_nan": np.array([[np.nan, 1.0], [np.inf, 0.0]], np.float32),
            "tiny_range": (1000 + np.round(base * 12)).astype(np.float32) / 65535.0,
            "huge_values": base * np.float32(1e6)}  # raw counts of a float camera export


ARRAYS = ("zeros", "ones", "nan_inf", "all_nan", "1x1", "2x2_nan", "tiny_range", "huge_values")


@pytest.mark.parametrize("name", ARRAYS)
@pytest.mark.parametrize("stencil", ("central4", "sobel"))
def test_g2_map_is_finite(scene, name, stencil):
    img = _arrays(scene)[name]
    g2 = photo.g2_map(img, stencil=stencil)
    assert g2.shape == img.shape
    assert np.isfinite(g2).all() and (g2 >= 0).all()


@pytest.mark.parametrize("name", ARRAYS)
def test_stage_functions_on_raw_arrays(scene, name):
    img = _arrays(scene)[name]
    found = detect.disks(img, radius_range=RANGE)
    assert list(found.columns[:6]) == list(schema.DISK_COLUMNS)
    # the truth disks too, so the later stages see grains on every image
    disks = scene.packing.disks[[schema.ID, schema.X, schema.Y, schema.R]].copy()
    if img.shape != _base(scene).shape:
        disks = found
    walls = detect_walls(img, disks)
    assert all(np.isfinite([w.x0, w.y0, w.nx, w.ny]).all() for w in walls)
    walls = walls or box_walls(**dict(zip(("left", "top", "right", "bottom"),
                                          scene.packing.box)))
    g2 = photo.g2_map(img)
    c = contacts_mod.find_contacts(disks, img, walls=walls, g2=g2)
    assert c[schema.VALID].dtype == bool
    assert np.isfinite(photo.fringe_amplitude(img, disks))
    cols = photo.disk_columns(disks, g2, fringe=img, noise=None)
    inside = ~cols[schema.G2].isna()
    if len(disks) and np.isfinite(img).all():
        assert inside.all()
    cc = photo.contact_columns(c, cols, g2)
    assert len(cc) == len(c)
    vc = c[c[schema.VALID]].reset_index(drop=True)
    fab = fabric_tensors(disks, vc, walls=walls)
    assert fab[schema.REGIME].notna().all()
    phase_map(fab, disks, vc)
    frame = Frame(ref=None, particle=img, fringe=img, polarity="dark")
    ov = draw_overlay(frame, disks=disks, contacts=c, fabric=fab, walls=walls)
    assert ov.ndim == 3 and ov.shape[2] == 3 and ov.dtype == np.uint8


def test_tiny_range_finds_the_same_disks_as_full_range(scene):
    # rescaling is part of detection: 13 grey levels must give (nearly) the full-range disks
    base = _base(scene)
    full = detect.disks(base, radius_range=RANGE)
    tiny = detect.disks((1000 + np.round(base * 12)).astype(np.float32) / 65535.0,
                        radius_range=RANGE)
    assert len(tiny) >= 0.8 * len(full)
    dist, _ = cKDTree(full[[schema.X, schema.Y]].to_numpy()).query(
        tiny[[schema.X, schema.Y]].to_numpy())
    # 1 px: quantisation to 13 levels shifts an anti-aliased edge by well under a pixel
    assert np.median(dist) < 1.0


def test_flat_g2_splits_disk_force_equally():
    # G^2 = 0 at every probe (a clipped or unloaded frame): the split has no information, so
    # each of a disk's n contacts gets 2 F / n (the limit of equal weights), never 0/0 = NaN
    disks = pd.DataFrame({schema.ID: [0, 1, 2], schema.X: [20.0, 40.0, 20.0],
                          schema.Y: [20.0, 20.0, 40.0], schema.R: [10.0] * 3,
                          schema.FORCE: [3.0, 1.0, 1.0]})
    c = pd.DataFrame({schema.I: [0, 0], schema.J: [1, 2], schema.X: [30.0, 20.0],
                      schema.Y: [20.0, 30.0], schema.KIND: [schema.KIND_DISK] * 2})
    out = photo.contact_columns(c, disks, np.zeros((60, 60), np.float32))
    # disk 0: 2 * 3 / 2 = 3 per contact; disks 1 and 2: 2 * 1 / 1 = 2; contact = mean of ends
    np.testing.assert_allclose(out[schema.FORCE], [2.5, 2.5], rtol=0, atol=1e-12)


def test_overlay_points_follow_the_shrunk_image():
    # a shrunk overlay's base image maps source x to (x + 0.5) s - 0.5 (cv2.resize by pixel
    # areas); drawing at x s put every mark ~0.3 output px off at s = 0.2
    import cv2

    from photoelastic.output.overlay import _pts
    img = np.zeros((1000, 1000), np.float32)
    img[502:507, 301:306] = 1.0          # a 5 x 5 px block centred at (303, 504)
    s = 0.2
    small = cv2.resize(img, (200, 200), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[:200, :200]
    cx, cy = (small * xx).sum() / small.sum(), (small * yy).sum() / small.sum()
    px, py = _pts([[303.0, 504.0]], s)[0] / 16.0
    assert abs(px - cx) < 0.07 and abs(py - cy) < 0.07, (px, py, cx, cy)
