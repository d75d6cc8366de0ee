"""Line loads: a pressing edge (a bar, an intruder's face) resolved to the disks it presses."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema as S
from photoelastic.pipeline.config import ConfigError, config_from_dict
from photoelastic.theory.loads import pressed_disks, resolve_loads

R = 20.0
NO_CONTACTS = pd.DataFrame({S.I: pd.Series(dtype=np.int64), S.J: pd.Series(dtype=np.int64)})


def row_of_disks(gaps):
    """Five disks of r = 20 px in a row below a bar at y = 0; disk k's top is gaps[k] px
    below the bar (negative: the bar overlaps it), and a second row below them."""
    x = 50.0 + 2 * R * np.arange(5)
    top = pd.DataFrame({S.X: x, S.Y: R + np.asarray(gaps, float), S.R: R})
    below = pd.DataFrame({S.X: x, S.Y: 3 * R + 2.0, S.R: R})
    d = pd.concat([top, below], ignore_index=True)
    d.insert(0, S.ID, np.arange(len(d), dtype=np.int64))
    return d


BAR = {"x0": 30.0, "y0": 0.0, "x1": 230.0, "y1": 0.0}


def test_the_edge_presses_the_disks_it_touches_and_no_other():
    # reach: max(2 px, 0.1 r) = 2 px; 1.5 px off counts (an edge drawn by eye), 3 px does not
    d = row_of_disks([0.0, 1.5, -1.0, 3.0, 0.5])
    rows = pressed_disks((30.0, 0.0, 230.0, 0.0), d)
    assert rows.tolist() == [0, 1, 2, 4]          # ordered along the edge
    # the edge's ends bound it: a shorter bar presses only the disks under it
    assert pressed_disks((30.0, 0.0, 100.0, 0.0), d).tolist() == [0, 1]


@pytest.mark.parametrize("split", ["equal", "photo"])
def test_the_total_is_split_among_the_pressed_disks(split):
    d = row_of_disks([0.0] * 5)
    d[S.G2] = [1.0, 4.0, 9.0, 16.0, 25.0] + [1.0] * 5
    L = resolve_loads([dict(BAR, f=10.0, split=split)], d, NO_CONTACTS)
    assert L[S.DISK].tolist() == [0, 1, 2, 3, 4]
    assert L[S.LOAD].tolist() == [0, 1, 2, 3, 4] and (L[S.SOURCE] == 0).all()
    # pushes down (+y), into the disks, and nothing along the bar
    np.testing.assert_allclose(L[S.FX], 0.0, atol=1e-12)
    assert np.isclose(L[S.FY].sum(), 10.0, rtol=0, atol=1e-12)
    if split == "equal":
        np.testing.assert_allclose(L[S.FY], 2.0, rtol=1e-12)
    else:
        # r sqrt(G^2) ~ force: equal radii, so in proportion to sqrt(G^2) = 1..5
        np.testing.assert_allclose(L[S.FY], 10.0 * np.arange(1, 6) / 15.0, rtol=1e-12)
    # each acts where the edge meets the disk's rim, along the inward normal
    np.testing.assert_allclose(L[S.Y], 0.0, atol=1e-12)
    np.testing.assert_allclose(L[S.X], d[S.X][:5], atol=1e-12)
    np.testing.assert_allclose(L[[S.INWARD_X, S.INWARD_Y]].to_numpy(), [[0.0, 1.0]] * 5)


def test_a_calibrated_force_column_sets_the_split():
    d = row_of_disks([0.0] * 5)
    d[S.G2] = 1.0
    d[S.FORCE] = [1.0, 1.0, 2.0, 0.0, 0.0] + [1.0] * 5
    L = resolve_loads([dict(BAR, f=4.0)], d, NO_CONTACTS)
    # the two dark disks are touched, not pressed: no load row there
    assert L[S.DISK].tolist() == [0, 1, 2]
    np.testing.assert_allclose(L[S.FY], [1.0, 1.0, 2.0], atol=1e-12)


def test_without_photoelastic_signal_the_split_is_equal(caplog):
    d = row_of_disks([0.0] * 5)
    L = resolve_loads([dict(BAR, f=5.0)], d, NO_CONTACTS)
    np.testing.assert_allclose(L[S.FY], 1.0, rtol=1e-12)
    d[S.G2] = 0.0
    with caplog.at_level("WARNING"):
        L = resolve_loads([dict(BAR, f=5.0)], d, NO_CONTACTS)
    np.testing.assert_allclose(L[S.FY], 1.0, rtol=1e-12)
    assert "split equally" in caplog.text


def test_direction_given_or_normal_and_errors_named():
    d = row_of_disks([0.0] * 5)
    # an oblique push keeps its direction; its magnitude is the total without f
    L = resolve_loads([dict(BAR, fx=3.0, fy=4.0, split="equal")], d, NO_CONTACTS)
    np.testing.assert_allclose(L[[S.FX, S.FY]].sum().to_numpy(), [3.0, 4.0], atol=1e-12)
    with pytest.raises(ValueError, match="load 0: the force .* points away"):
        resolve_loads([dict(BAR, fx=0.0, fy=-1.0)], d, NO_CONTACTS)
    with pytest.raises(ValueError, match="load 0: give x, y .* not both"):
        resolve_loads([dict(BAR, x=1.0, y=2.0, fx=0.0, fy=1.0)], d, NO_CONTACTS)
    # an edge through the packing presses disks on both sides: not a pressing edge
    mid = {"x0": 30.0, "y0": 2 * R + 1.0, "x1": 230.0, "y1": 2 * R + 1.0}
    with pytest.raises(ValueError, match="both sides"):
        resolve_loads([mid], d, NO_CONTACTS)


def test_an_edge_that_presses_nothing_is_dropped_and_point_loads_keep_their_source(caplog):
    d = row_of_disks([0.0] * 5)
    far = {"x0": 30.0, "y0": -50.0, "x1": 230.0, "y1": -50.0}
    with caplog.at_level("WARNING"):
        L = resolve_loads([far, {"x": 50.0, "y": 1.0, "fx": 0.0, "fy": 1.0}], d, NO_CONTACTS)
    assert "presses no detected disk" in caplog.text
    assert L[S.LOAD].tolist() == [0] and L[S.SOURCE].tolist() == [1]
    assert L[S.DISK].tolist() == [0]


def test_config_line_loads_checked_with_the_key_named():
    cfg = config_from_dict({"loads": [dict(BAR, f=2.0)]})
    assert cfg.loads[0].x0 == 30.0 and cfg.loads[0].split == "photo"
    cases = [
        ({"x0": 0.0, "y0": 0.0, "x1": 5.0}, "loads\\[0\\].y1: a line load needs"),
        ({"x": 0.0, "x0": 0.0, "y0": 0.0, "x1": 5.0, "y1": 0.0}, "not both"),
        ({"x0": 1.0, "y0": 1.0, "x1": 1.0, "y1": 1.0}, "ends coincide"),
        (dict(BAR, fx=0.0, fy=0.0), "is not a direction"),
        (dict(BAR, split="mean"), "split"),
        ({"y": 3.0, "fx": 0.0, "fy": 1.0}, "loads\\[0\\].x: a load needs x and y"),
    ]
    for spec, msg in cases:
        with pytest.raises(ConfigError, match=msg):
            config_from_dict({"loads": [spec]})


def test_a_line_load_runs_through_the_pipeline(tmp_path):
    from photoelastic.pipeline.config import load_config
    from photoelastic.pipeline.frame import read_frame_outputs
    from photoelastic.pipeline.runner import run
    from synthetic_images import make_scene, write_scene

    folder = write_scene(make_scene("jammed", n=60, rng=3,
                                    loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}]),
                         tmp_path / "scene")
    base = load_config(folder / "config.toml")
    # the top wall's face as a bar: the disks jammed against it are the pressed ones
    w = base.walls
    text = (folder / "config.toml").read_text().split("[[loads]]")[0]
    text += f"[[loads]]\nx0 = {w.left}\ny0 = {w.top}\nx1 = {w.right}\ny1 = {w.top}\nf = 1.0\n"
    (folder / "config.toml").write_text(text)
    cfg = load_config(folder / "config.toml")
    res = run(sorted(folder.glob("frame*.png")), cfg, tmp_path / "out", write_report=False)
    name = res.rows[0]["frame"]
    info = json.loads((tmp_path / "out" / name / S.FRAME_FILE).read_text())
    assert info["status"] == "ok", info["error"]
    loads = pd.DataFrame(info["resolved_loads"])
    assert len(loads) >= 2 and (loads[S.SOURCE] == 0).all()
    assert loads[S.LOAD].tolist() == list(range(len(loads)))
    assert np.isclose(loads[S.FY].sum(), 1.0, atol=1e-9) and (loads[S.FY] >= 0).all()
    back = read_frame_outputs(tmp_path / "out" / name)
    assert back.loads is not None and back.loads[S.DISK].tolist() == loads[S.DISK].tolist()
    # every pressed disk starts its own pair of characteristics
    curves = pd.read_csv(tmp_path / "out" / name / S.CURVES_FILE)
    assert set(curves[S.LOAD]) == set(loads[S.LOAD])
