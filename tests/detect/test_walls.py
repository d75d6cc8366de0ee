"""Tests of photoelastic.walls: the Wall geometry, wall detection and the [walls] options."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic import schema
from photoelastic.detect.walls import Wall, box_walls, detect_walls, walls_from_options

BOX = (40.3, 31.7, 347.6, 262.2)  # inner faces left, top, right, bottom (px, sub-pixel)


def boxed_scene(*, noise=0.05, draw_walls=True, press=True, rng=0):
    """Disks (r = 20 px) in a box; the walls are darker than the cell's background.

    With ``press`` the outer disks touch the walls (rims exactly on the faces), else
    the disks sit 6-13 px away at uneven distances. Pixel values are area coverages
    (anti-aliased edges), then blur 1 px and noise. Returns (image, disks).
    """
    rng = np.random.default_rng(rng)
    x0, y0, x1, y1 = BOX
    r = 20.0
    xs, ys = [], []
    if press:
        for cy in np.arange(y0 + r, y1 - r + 1e-9, 2 * r + 3.0):
            for cx in np.arange(x0 + r, x1 - r + 1e-9, 2 * r + 2.5):
                xs.append(cx)
                ys.append(cy)
        xs = np.array(xs)
        ys = np.array(ys)
        # the last row and column touch the far walls too
        xs = np.where(xs == xs.max(), x1 - r, xs)
        ys = np.where(ys == ys.max(), y1 - r, ys)
    else:
        for cx, cy in [(70, 70), (75, 150), (68, 228), (160, 60), (230, 75),
                       (310, 70), (318, 150), (312, 226), (160, 232),
                       (235, 234), (190, 150)]:
            xs.append(cx)
            ys.append(cy)
        xs, ys = np.array(xs, float), np.array(ys, float)
    h, w = int(y1 + 40), int(x1 + 45)
    ss = 2  # supersampling for coverage
    yy, xx = np.mgrid[0:h * ss, 0:w * ss]
    xx = (xx + 0.5) / ss - 0.5
    yy = (yy + 0.5) / ss - 0.5
    inside = (xx >= x0) & (xx <= x1) & (yy >= y0) & (yy <= y1)
    img = np.where(inside, 0.35, 0.05) if draw_walls else np.full(xx.shape, 0.35)
    for cx, cy in zip(xs, ys):
        img = np.where((xx - cx) ** 2 + (yy - cy) ** 2 <= r * r, 0.8, img)
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 1.0) + noise * rng.standard_normal(img.shape)
    disks = pd.DataFrame({schema.ID: np.arange(len(xs)), schema.X: xs, schema.Y: ys,
                          schema.R: r})
    return np.clip(img, 0, 1).astype(np.float32), disks


def faces(walls):
    return {w.name: (w.x0 if w.nx else w.y0) for w in walls}


# --------------------------------------------------------------------------------------
# the Wall geometry
# --------------------------------------------------------------------------------------

def test_box_walls_ids_normals_and_distance():
    walls = box_walls(left=1.0, right=9.0, top=2.0, bottom=8.0)
    assert [w.id for w in walls] == [-1, -2, -3, -4]
    for w in walls:  # the box centre is inside: positive distance from every face
        assert w.distance(5.0, 5.0) > 0
    assert walls[0].distance(1.0, 4.0) == 0.0


@settings(deadline=None, derandomize=True, max_examples=40)
@given(ang=st.floats(0, 2 * np.pi), x=st.floats(-50, 50), y=st.floats(-50, 50))
def test_wall_foot_is_on_the_wall_and_normal_to_it(ang, x, y):
    w = Wall(-7, 3.0, -2.0, 2 * np.cos(ang), 2 * np.sin(ang))  # normal renormalised
    assert np.hypot(w.nx, w.ny) == pytest.approx(1.0)
    xf, yf = w.foot(x, y)
    assert w.distance(xf, yf) == pytest.approx(0.0, abs=1e-9)
    # the foot is the point itself minus its distance along the normal
    assert np.hypot(x - xf, y - yf) == pytest.approx(abs(w.distance(x, y)), abs=1e-9)


def test_wall_rejects_bad_id_and_normal():
    with pytest.raises(ValueError, match="negative"):
        Wall(1, 0, 0, 1, 0)
    with pytest.raises(ValueError, match="normal"):
        Wall(-1, 0, 0, 0, 0)


# --------------------------------------------------------------------------------------
# detection
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("noise", [0.02, 0.1])
@pytest.mark.parametrize("invert", [False, True])
@pytest.mark.parametrize("press", [True, False])
def test_detect_walls_finds_the_box(noise, invert, press):
    img, disks = boxed_scene(noise=noise, press=press, rng=1)
    if invert:
        img = 1.0 - img  # bright walls on a darker cell: either sign of step is a wall
    got = faces(detect_walls(img, disks))
    assert set(got) == {"left", "right", "top", "bottom"}
    want = dict(zip(("left", "top", "right", "bottom"), BOX))
    for side in got:
        # anti-aliased steps located by a parabola: a few tenths of a px (blur 1 px)
        assert got[side] == pytest.approx(want[side], abs=0.35), side


def test_detected_walls_have_ids_and_inward_normals():
    img, disks = boxed_scene(rng=2)
    walls = detect_walls(img, disks)
    assert [w.id for w in walls] == [-1, -2, -3, -4]
    cx, cy = disks[schema.X].mean(), disks[schema.Y].mean()
    assert all(w.distance(cx, cy) > 0 for w in walls)


def test_no_walls_in_view_gives_none():
    img, disks = boxed_scene(draw_walls=False, press=False, rng=3)
    assert detect_walls(img, disks) == []
    assert detect_walls(img, disks.iloc[:0]) == []


def test_disks_pressed_on_an_invisible_wall_still_give_its_face():
    # no step in the image, but the rims of the outer disks line up on the faces
    img, disks = boxed_scene(draw_walls=False, press=True, rng=4)
    got = faces(detect_walls(img, disks))
    want = dict(zip(("left", "top", "right", "bottom"), BOX))
    assert set(got) == set(want)
    for side in got:
        assert got[side] == pytest.approx(want[side], abs=1e-9)


def test_disks_without_a_position_are_left_out():
    # a NaN centre crashed detect_walls (cannot convert NaN to integer); a disk of r <= 0
    # moved the top face; find_contacts drops both, and so must the wall search
    img, disks = boxed_scene(draw_walls=False, press=True, rng=4)
    want = faces(detect_walls(img, disks))
    bad = pd.concat([disks, disks.iloc[:2].assign(**{schema.X: [np.nan, 300.0],
                                                     schema.R: [20.0, -1.0],
                                                     schema.Y: [100.0, 5.0]})],
                    ignore_index=True)
    assert faces(detect_walls(img, bad)) == want


def test_gain_and_offset_do_not_change_detection():
    img, disks = boxed_scene(noise=0.05, press=False, rng=5)
    ref = faces(detect_walls(img, disks))
    for gain, offset in [(7.0, 0.0), (0.2, 0.5)]:
        got = faces(detect_walls(gain * img + offset, disks))
        assert set(got) == set(ref)
        # float32 round-off of the scaled image only
        assert all(got[k] == pytest.approx(ref[k], abs=1e-4) for k in ref)


def test_detect_walls_errors_are_named():
    img, disks = boxed_scene()
    with pytest.raises(ValueError, match="side"):
        detect_walls(img, disks, sides=("north",))
    with pytest.raises(ValueError, match="2-D"):
        detect_walls(np.zeros(5), disks)


# --------------------------------------------------------------------------------------
# options
# --------------------------------------------------------------------------------------

def test_walls_from_options_modes():
    assert walls_from_options(mode="none", left=3.0) == []
    assert walls_from_options(mode="config", left=3.0, bottom=9.0) == box_walls(left=3.0,
                                                                                  bottom=9.0)
    with pytest.raises(ValueError, match="walls.left"):
        walls_from_options(mode="config")
    with pytest.raises(ValueError, match="mode"):
        walls_from_options(mode="auto")
    with pytest.raises(ValueError, match="image"):
        walls_from_options(mode="detect")
    img, disks = boxed_scene(rng=6)
    det = walls_from_options(mode="detect", image=img, disks=disks)
    assert faces(det) == pytest.approx(faces(detect_walls(img, disks)))
    # a side given explicitly replaces the detected one
    over = faces(walls_from_options(mode="detect", left=12.5, image=img, disks=disks))
    assert over["left"] == 12.5 and over["right"] == pytest.approx(faces(det)["right"])


@pytest.mark.real
def test_real_frame_walls_at_the_flagged_disks(real_dir):
    frame = real_dir / "pegs-step09" / "pegs2-Step09-0001.tif"
    centres = real_dir / "pegs-step09" / "pegs2-Step09-0001_centers.txt"
    img = cv2.imread(str(frame), cv2.IMREAD_UNCHANGED)
    c = np.loadtxt(centres, delimiter=",")
    disks = pd.DataFrame({schema.ID: np.arange(len(c)), schema.X: c[:, 0] - 1,
                          schema.Y: c[:, 1] - 1, schema.R: c[:, 2]})
    walls = {w.name: w for w in detect_walls(img[:, :, 2].astype(np.float32) / 255, disks)}
    assert set(walls) == {"left", "right", "top", "bottom"}
    # PeGS2 flags the disks touching each wall (edge column): their rims are within a few
    # px of the face (its radii are whole px and run ~2 px small on this frame)
    rims = {"left": disks.x - disks.r, "right": disks.x + disks.r,
            "top": disks.y - disks.r, "bottom": disks.y + disks.r}
    flags = {"left": -1, "right": 1, "top": -2, "bottom": 2}
    for side, w in walls.items():
        face = w.x0 if w.nx else w.y0
        touching = rims[side][c[:, 3] == flags[side]].to_numpy()
        assert np.all(np.abs(touching - face) <= 5.0), (side, face, touching)
