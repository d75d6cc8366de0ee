"""The stage graph runs only what the requested outputs need."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import photoelastic as pe
from photoelastic import schema
from photoelastic.data import FrameData
from photoelastic.pipeline import stages as pipeline_stages
from photoelastic.pipeline.graph import ALL_OUTPUTS, STAGES, plan


def _ctx(frame=None, cfg=None, prior=None, **fields):
    """A stage adapter's context with the given FrameData fields."""
    return pipeline_stages._Ctx(frame=frame, cfg=cfg, prior=prior, data=FrameData(**fields))


def test_disks_and_contacts_never_compute_g2_fabric_or_scores():
    assert plan(["disks", "contacts"]) == ["detect", "walls", "contacts"]


def test_disks_only():
    assert plan(["disks"]) == ["detect"]


def test_score_pulls_in_both_branches():
    assert plan(["score"]) == ["detect", "walls", "contacts", "photo", "fabric", "loads",
                               "trace", "chains", "score"]


def test_all_is_every_stage_in_order():
    assert plan(["all"]) == list(STAGES)
    assert plan(list(ALL_OUTPUTS)) == list(STAGES)


@pytest.mark.parametrize("out", ALL_OUTPUTS)
def test_dependencies_come_first(out):
    p = plan([out])
    for k, stage in enumerate(p):
        for dep in STAGES[stage]:
            assert dep in p[:k]


@pytest.mark.parametrize("blur_auto, expected", [(False, 1.7), (True, "auto")])
def test_detect_stage_passes_the_config_options(monkeypatch, blur_auto, expected):

    from photoelastic import detect
    from photoelastic.pipeline.config import Config

    seen = {}

    def fake(image, **kw):
        seen.update(kw)
        return detect.empty_disks()

    monkeypatch.setattr(detect, "disks", fake)
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 5.0, 8.0
    cfg.detect.blur, cfg.detect.blur_auto, cfg.detect.min_quality = 1.7, blur_auto, 0.4
    cfg.detect.downscale = 0.5
    img = np.zeros((20, 20), np.float32)
    frame = type("F", (), {"particle": img, "fringe": img})()
    pe.analyse_frame(frame, cfg, outputs=("disks",))
    assert seen["blur"] == expected and seen["min_quality"] == 0.4 and seen["downscale"] == 0.5
    assert seen["radius_range"] == (5.0, 8.0)


def test_g2_map_is_computed_only_where_the_roi_needs_it():

    from photoelastic.pipeline.config import Config

    rng = np.random.default_rng(0)
    img = rng.random((120, 160)).astype(np.float32)
    frame = type("F", (), {"particle": img, "fringe": img})()
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 5.0, 8.0
    full = pipeline_stages._g2(_ctx(frame, cfg))
    cfg.run.roi = [40, 30, 100, 80]
    part = pipeline_stages._g2(_ctx(frame, cfg))
    # box = roi grown by rmax + 2 = 10 px: (30, 20, 110, 90); inside it, one pixel in from
    # its edge (the stencil's reach), the map is the full frame's to round-off
    assert np.array_equal(part[21:89, 31:109], full[21:89, 31:109])
    assert not part[:20].any() and not part[:, :30].any() and not part[90:].any()
    assert part.shape == full.shape


def test_a_reference_frame_of_another_size_is_named(tmp_path):
    import cv2

    from photoelastic.pipeline.config import Config

    ref = tmp_path / "unloaded.png"
    cv2.imwrite(str(ref), np.zeros((50, 70), np.uint8))
    img = np.zeros((60, 80), np.float32)
    frame = type("F", (), {"particle": img, "fringe": img})()
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 5.0, 8.0
    cfg.photo.reference = str(ref)
    with pytest.raises(ValueError, match="photo.reference: .*unloaded.png is 70x50 px, the "
                                         "frame 80x60"):
        pipeline_stages._g2(_ctx(frame, cfg))
    cfg.run.roi = [10, 10, 40, 40]   # a ROI does not hide the mismatch
    with pytest.raises(ValueError, match="photo.reference"):
        pipeline_stages._g2(_ctx(frame, cfg))


def test_contacts_stage_passes_the_force_fit_options(monkeypatch):

    from photoelastic import contacts
    from photoelastic.pipeline.config import Config

    seen = {}

    table = schema.empty("contacts")

    def fake(disks, image=None, **kw):
        seen.update(kw)
        return table

    monkeypatch.setattr(contacts, "find_contacts", fake)
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 5.0, 8.0
    cfg.contacts.force_fit, cfg.contacts.fit_radius, cfg.contacts.fit_cap = True, 14.0, 1.2
    img = np.zeros((20, 20), np.float32)
    frame = type("F", (), {"particle": img, "fringe": img})()
    data = pe.analyse_frame(frame, cfg, outputs=("contacts",))
    assert data.contacts is table and np.array_equal(seen["g2"], data.g2map)
    assert seen["force_fit"] is True and seen["fit_radius"] == 14.0 and seen["fit_cap"] == 1.2


def test_trace_stage_passes_the_tracer_options(monkeypatch):
    from photoelastic import theory
    from photoelastic.pipeline.config import Config

    seen = {}

    curves = pd.DataFrame()

    def fake(disks, contacts, fabric, loads, **kw):
        seen.update(kw)
        return curves, []

    monkeypatch.setattr(theory, "trace", fake)
    monkeypatch.setattr(pipeline_stages, "_network_contacts", lambda st: None)
    cfg = Config()
    cfg.trace.field, cfg.fabric.smooth, cfg.fabric.degenerate_tol = "smooth", 1.5, 0.02
    st = _ctx(cfg=cfg, disks=None, fabric=None, loads=None,
                        walls=None, network=None)
    pipeline_stages._stage_trace(st)
    assert st.data.curves is curves and st.data.load_traces == []
    assert seen["return_loads"] is True
    assert seen["field"] == "smooth" and seen["smooth_width"] == 1.5
    assert seen["degenerate_tol"] == 0.02


def test_smooth_width_default_is_the_documented_one_and_zero_is_refused(monkeypatch, tmp_path):
    # fabric.smooth = 0 was documented as "off" but traced with a 2 d kernel
    from photoelastic import theory
    from photoelastic.pipeline.config import Config, ConfigError, load_config

    seen = {}
    monkeypatch.setattr(theory, "trace",
                        lambda *a, **kw: seen.update(kw) or (pd.DataFrame(), []))
    monkeypatch.setattr(pipeline_stages, "_network_contacts", lambda st: None)
    cfg = Config()
    cfg.trace.field = "smooth"
    st = _ctx(cfg=cfg, disks=None, fabric=None, loads=None,
                        walls=None, network=None)
    pipeline_stages._stage_trace(st)
    assert seen["smooth_width"] == cfg.fabric.smooth == 2.0
    bad = tmp_path / "c.toml"
    bad.write_text("[fabric]\nsmooth = 0.0\n")
    with pytest.raises(ConfigError, match="fabric.smooth"):
        load_config(bad)


def test_overlay_stage_passes_the_pixel_scale(monkeypatch):
    # the scale bar read "10 px" on a frame with input.px_per_mm = 10
    from photoelastic import output
    from photoelastic.pipeline.config import Config

    seen = {}
    monkeypatch.setattr(output, "draw_overlay", lambda frame, **kw: seen.update(kw) or "img")
    cfg = Config()
    cfg.input.px_per_mm = 10.0
    img = np.zeros((20, 20), np.float32)
    frame = type("F", (), {"particle": img, "fringe": img})()
    data = pe.analyse_frame(frame, cfg, outputs=("overlay",))
    assert data.overlay == "img" and seen["px_per_mm"] == 10.0
    assert seen["background"] == "fringe"      # the default: chains against the fringes
    cfg.output.overlay_background = "mix"
    pe.analyse_frame(frame, cfg, outputs=("overlay",))
    assert seen["background"] == "mix"


def test_overlay_background_is_the_chosen_signal():
    # weak fringes were hidden under the particle image in the mixed picture; "fringe"
    # shows the fringe signal alone (a ramp here) and "particle" the particle one (flat)

    from photoelastic.io.frames import Frame
    from photoelastic.output.overlay import draw_overlay
    ramp = np.tile(np.linspace(0, 1, 64, dtype=np.float32), (48, 1))
    fr = Frame(ref=None, particle=np.zeros((48, 64), np.float32), fringe=ramp, polarity="dark")
    f_img = draw_overlay(fr, background="fringe")[:, :, 0].astype(int)
    p_img = draw_overlay(fr, background="particle")[:, :, 0].astype(int)
    m_img = draw_overlay(fr, background="mix")[:, :, 0].astype(int)
    row = 40                                   # below the legend box (too small here anyway)
    assert np.all(np.diff(f_img[row]) >= 0) and f_img[row, -1] - f_img[row, 0] > 150
    assert np.ptp(p_img[row]) == 0
    assert np.all(np.diff(m_img[row]) >= 0)
    with pytest.raises(ValueError, match="background"):
        draw_overlay(fr, background="colour")


def test_resume_key_follows_the_options_that_change_a_frame(tmp_path):
    # run.max_displacement sets a series' track ids (disks.csv) but was not in the key, so a
    # changed reach resumed frames tracked with the old one; jobs never change a result
    from photoelastic.io.listing import list_frames
    from photoelastic.pipeline.config import Config
    from photoelastic.pipeline.keys import frame_key

    img = tmp_path / "f.png"
    import cv2
    cv2.imwrite(str(img), np.zeros((8, 8), np.uint8))
    ref = list_frames([str(img)])[0]
    base = Config()
    key = frame_key(ref, base)
    other = Config()
    other.run.jobs = 2
    assert frame_key(ref, other) == key
    series = Config()
    series.run.series = True
    k_series = frame_key(ref, series)
    assert k_series != key
    series.run.max_displacement = 0.8
    assert frame_key(ref, series) != k_series
    alone = Config()
    alone.run.max_displacement = 0.8       # no series: no tracking, same result
    assert frame_key(ref, alone) == key
