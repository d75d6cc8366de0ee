"""The in-memory frame API: analyse_frame, and process_frame / read_frame_outputs around it."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

import photoelastic as pe
from photoelastic import schema
from photoelastic.pipeline.config import load_config
from synthetic_images import scenes
from synthetic_images.render import RenderOptions


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """One small loaded jammed packing, its config and its first frame loaded."""
    folder = tmp_path_factory.mktemp("scene")
    scenes.write_series(folder, frames=2, drift=0.3, rng=5, kind="jammed", n=40,
                        radii=(14.0, 19.0), loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}],
                        render=RenderOptions(layout="channels", noise=0.03))
    cfg = load_config(folder / "config.toml")
    refs = pe.list_frames([folder], layout=cfg.input.layout)
    return folder, cfg, refs


def _load(ref, cfg):
    return pe.load_frame(ref, **dataclasses.asdict(cfg.input))


def test_analyse_frame_fills_every_stage_without_attrs(scene):
    _, cfg, refs = scene
    data = pe.analyse_frame(_load(refs[0], cfg), cfg, outputs="all")
    assert isinstance(data, pe.FrameData)
    for name in ("disks", "contacts", "fabric", "loads", "curves", "chains", "forces",
                 "balance"):
        table = getattr(data, name)
        schema.check(name, table)          # the contract's columns and dtypes
        assert not table.attrs, name       # nothing travels in DataFrame.attrs
    assert {"scored", "reason", "widths"} <= set(data.score)
    assert data.overlay.dtype == np.uint8
    assert data.load_traces and {"A+", "A-", "tension"} <= set(data.load_traces[0])
    assert data.next_track == int(data.disks[schema.TRACK].max()) + 1
    assert data.skipped == {} and set(data.timings) >= {"detect", "score", "overlay"}


def test_the_default_outputs_leave_out_only_the_forces(scene):
    _, cfg, refs = scene
    data = pe.analyse_frame(_load(refs[0], cfg), cfg)
    assert data.skipped == {"forces": "not needed for the requested outputs"}
    assert data.forces is None and data.score is not None


def test_outputs_run_only_the_stages_they_need(scene):
    _, cfg, refs = scene
    data = pe.analyse_frame(_load(refs[0], cfg), cfg, outputs=("disks",))
    assert data.disks is not None and data.contacts is None and data.score is None
    assert data.skipped["contacts"] == "not needed for the requested outputs"
    assert list(data.timings) == ["detect"]


def test_process_frame_writes_what_analyse_frame_returns(scene, tmp_path):
    # the on-disk frame is the in-memory one: tables to CSV round-off, score and loads exactly
    _, cfg, refs = scene
    mem = pe.analyse_frame(_load(refs[0], cfg), cfg)
    res = pe.process_frame(refs[0], cfg, tmp_path)
    assert res.row["status"] == schema.STATUS_OK
    back = pe.read_frame_outputs(tmp_path / refs[0].name)
    for name in ("disks", "contacts", "fabric", "curves", "chains"):
        a, b = getattr(mem, name), getattr(back, name)
        schema.check(name, b)
        # CSV holds 17 significant digits: the values come back to the last bit
        pd.testing.assert_frame_equal(a.reset_index(drop=True), b, check_dtype=False)
    assert back.score == json.loads(json.dumps(mem.score))
    assert back.load_traces == json.loads(json.dumps(mem.load_traces))
    assert np.array_equal(back.overlay, mem.overlay)
    assert back.skipped == mem.skipped
    # the touching gap and the rim correction the run used come back from frame.json
    assert mem.contact_gap is not None and back.contact_gap == mem.contact_gap
    assert mem.rim is not None
    assert json.dumps(back.rim.to_dict()) == json.dumps(mem.rim.to_dict())


def test_a_series_continues_track_ids_from_the_prior(scene):
    _, cfg, refs = scene
    first = pe.analyse_frame(_load(refs[0], cfg), cfg, outputs=("disks",))
    second = pe.analyse_frame(_load(refs[1], cfg), cfg, outputs=("disks",), prior=first)
    # the disks drift by 0.3 px: every disk keeps its track
    assert sorted(second.disks[schema.TRACK]) == sorted(first.disks[schema.TRACK])
    assert second.next_track == first.next_track


def test_a_failing_stage_is_named(scene, monkeypatch):
    _, cfg, refs = scene
    from photoelastic import theory

    def boom(*a, **k):
        raise RuntimeError("no fabric today")

    monkeypatch.setattr(theory, "fabric_tensors", boom)
    with pytest.raises(pe.StageError, match="^fabric: no fabric today$") as err:
        pe.analyse_frame(_load(refs[0], cfg), cfg)
    assert err.value.stage == "fabric" and err.value.data.contacts is not None


def test_read_frame_outputs_needs_a_finished_frame(tmp_path):
    with pytest.raises(FileNotFoundError, match="frame.json"):
        pe.read_frame_outputs(tmp_path)


def test_the_score_carries_the_tracers_load_split(scene):
    # the load split travels from trace to score_frame as load_traces (it rode in attrs)
    _, cfg, refs = scene
    data = pe.analyse_frame(_load(refs[0], cfg), cfg)
    assert data.score["load_split"] == json.loads(json.dumps(data.load_traces))
    assert data.score["tension"] is any(t["tension"] for t in data.load_traces)


def test_outputs_default_to_the_config_and_are_checked(scene):
    _, cfg, refs = scene
    frame = _load(refs[0], cfg)
    only = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, outputs=["disks"]))
    assert list(pe.analyse_frame(frame, only).timings) == ["detect"]
    assert list(pe.analyse_frame(frame, cfg, outputs="disks").timings) == ["detect"]
    with pytest.raises(ValueError, match="outputs: unknown output 'disk'"):
        pe.analyse_frame(frame, cfg, outputs=["disk"])


def test_warnings_are_collected_in_memory(scene):
    _, cfg, refs = scene
    tight = dataclasses.replace(cfg, detect=dataclasses.replace(cfg.detect, radius_max=10_000.0))
    data = pe.analyse_frame(_load(refs[0], cfg), tight, outputs=("disks",))
    assert any("radius_max" in w and "capped" in w for w in data.warnings), data.warnings


def test_a_failed_stage_keeps_what_ran_before_it(scene, tmp_path, monkeypatch):
    _, cfg, refs = scene
    from photoelastic import theory

    def boom(*a, **k):
        raise RuntimeError("no fabric today")

    monkeypatch.setattr(theory, "fabric_tensors", boom)
    res = pe.process_frame(refs[0], cfg, tmp_path)
    row = res.row
    assert row["status"] == schema.STATUS_FAILED and row["error"] == "fabric: no fabric today"
    assert row["n_disks"] > 0 and row["n_contacts"] > 0      # counted from the stages that ran
    info = json.loads((tmp_path / refs[0].name / schema.FRAME_FILE).read_text())
    assert {"load", "detect", "contacts", "photo", "fabric"} <= set(info["timings"])
    assert schema.DISKS_FILE in info["outputs"] and schema.FABRIC_FILE not in info["outputs"]
    assert (tmp_path / refs[0].name / schema.CONTACTS_FILE).is_file()
    assert not (tmp_path / refs[0].name / schema.FABRIC_FILE).exists()


def test_small_disks_with_auto_polarity_warn(tmp_path, caplog):
    # below 6 px the 'auto' polarity takes gaps of a touching packing for dark disks (ideal
    # touching disks of r 4 px: 570 circles for 400 disks): the detect stage says so, and
    # not when the polarity is given
    import logging

    from synthetic_images.ideal import render, touching_packing
    shape = (120, 160)
    xs, ys, rs = touching_packing(200, (4.0, 4.8), shape, rng=1, gap=(0.0, 0.3))
    img = render(xs, ys, rs, shape, noise=0.02)
    import cv2
    cv2.imwrite(str(tmp_path / "small.png"), np.clip(img * 255, 0, 255).astype(np.uint8))
    frame = pe.load_frame(pe.list_frames([tmp_path / "small.png"])[0])
    for pol, warned in (("auto", True), ("bright", False)):
        cfg = pe.Config()
        cfg.detect.radius_min, cfg.detect.radius_max, cfg.detect.polarity = 3.6, 5.2, pol
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="photoelastic.pipeline.stages"):
            pe.analyse_frame(frame, cfg, outputs=("disks",))
        assert any("polarity" in r.getMessage() for r in caplog.records) == warned


def test_loads_act_on_the_frames_their_frames_key_names(scene):
    # a moving indenter: one [[loads]] entry per frame (frames = names or glob patterns);
    # an entry without frames acts on every frame; source is the entry's index in the config
    from photoelastic.pipeline.config import LoadSpec
    folder, cfg, refs = scene
    assert refs[0].name[-1] != refs[1].name[-1]     # the patterns below tell them apart
    disks = [pe.analyse_frame(_load(r, cfg), cfg, outputs=("disks",)).disks for r in refs]
    a, b = (d.iloc[len(d) // 2] for d in disks)
    cfg = dataclasses.replace(cfg)
    cfg.loads = [LoadSpec(x=float(a.x), y=float(a.y), fx=0.0, fy=1.0, frames=[refs[0].name]),
                 LoadSpec(x=float(b.x), y=float(b.y), fx=1.0, fy=0.0,
                          frames=["*" + refs[1].name[-1]])]
    got = [pe.analyse_frame(_load(r, cfg), cfg, outputs=("disks", "contacts", "fabric",
                                                         "curves")).loads for r in refs]
    assert list(got[0][schema.SOURCE]) == [0] and list(got[1][schema.SOURCE]) == [1]
    assert got[0][schema.FX].iloc[0] == 0.0 and got[1][schema.FX].iloc[0] == 1.0
    cfg.loads = [LoadSpec(x=float(a.x), y=float(a.y), fx=0.0, fy=1.0, frames=["nothing*"])]
    data = pe.analyse_frame(_load(refs[0], cfg), cfg, outputs=("disks", "contacts", "fabric",
                                                              "curves"))
    assert "no [[loads]] entry acts on frame" in data.skipped["loads"]


def test_loads_from_a_csv_act_on_their_frames(scene, tmp_path):
    # input.loads_file: a moving indenter in one table (frame, then the [[loads]] keys)
    from photoelastic.pipeline.config import ConfigError
    from photoelastic.pipeline.runner import check_runnable
    folder, cfg, refs = scene
    disks = [pe.analyse_frame(_load(r, cfg), cfg, outputs=("disks",)).disks for r in refs]
    a, b = (d.iloc[len(d) // 2] for d in disks)
    table = tmp_path / "loads.csv"
    table.write_text(f"frame,x,y,fx,fy,f\n{refs[0].name},{a.x},{a.y},0,1,\n"
                     f"{refs[1].name},{b.x},{b.y},1,0,\n")
    cfg = dataclasses.replace(cfg, loads=[])
    cfg.input.loads_file = str(table)
    check_runnable(cfg)
    outs = ("disks", "contacts", "fabric", "curves")
    got = [pe.analyse_frame(_load(r, cfg), cfg, outputs=outs).loads for r in refs]
    assert list(got[0][schema.SOURCE]) == [0] and list(got[1][schema.SOURCE]) == [1]
    assert got[0][schema.FY].iloc[0] == 1.0 and got[1][schema.FX].iloc[0] == 1.0
    # a bad cell is named with the file, its row and the key, before any work
    table.write_text(f"frame,x,y,fx,fy,f\n{refs[0].name},{a.x},{a.y},0,1,-2\n")
    with pytest.raises(ConfigError, match=r"loads.csv, row 2: .*f: -2.0 is below"):
        check_runnable(cfg)
    table.write_text("frame,x,y\n,1,2\n")
    with pytest.raises(ConfigError, match="row 2: no frame"):
        check_runnable(cfg)
