"""Radius-range estimate (photoelastic.radius) and detect.radius_auto in runs."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from photoelastic import detect, schema
from photoelastic.detect.radius import estimate_radius_range
from photoelastic.pipeline import radius as pipeline_radius
from photoelastic.pipeline.cli import main
from synthetic_images import RenderOptions, make_scene
from synthetic_images.truth import match_disks

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def _rp(found, truth):
    """(recall, precision) of ``found`` against ``truth`` (nearest neighbour, 0.5 r)."""
    ti, _ = match_disks(found, truth[schema.X], truth[schema.Y], truth[schema.R])
    return len(ti) / max(len(truth), 1), len(ti) / max(len(found), 1)


def _scene(radii, n, polarity, noise, seed=1):
    return make_scene("jammed", n=n, radii=radii, render=RenderOptions(
        layout="paired", noise=noise, polarity=polarity, bit_depth=8), rng=seed)


@pytest.mark.slow
@pytest.mark.parametrize("radii, n, polarity", [
    ((20.0, 28.0), 200, "dark"), ((20.0, 28.0), 200, "bright"),
    ((40.0, 60.0), 100, "dark"), ((40.0, 60.0), 100, "bright"),
    ((8.0, 12.0), 600, "dark"),  # both sizes straddle the 8-16 px band's lower edge
])
def test_estimate_covers_the_truth_radii_and_detection_finds_every_disk(radii, n, polarity):
    sc = _scene(radii, n, polarity, 0.05)
    est = estimate_radius_range(sc.rendered.particle)
    # the range must hold both sizes with room for the detector's fit (a few % of r),
    # and stay within a factor ~2.5 (a range much wider than the packing's costs time
    # and admits false circles)
    assert est["radius_min"] <= 0.97 * radii[0] and est["radius_max"] >= 1.03 * radii[1], est
    assert est["radius_max"] / est["radius_min"] < 2.5
    found = detect.disks(sc.rendered.particle,
                         radius_range=(est["radius_min"], est["radius_max"]))
    recall, precision = _rp(found, sc.packing.disks)
    assert recall >= 0.995 and precision >= 0.995, (recall, precision)


@pytest.mark.slow
def test_estimate_on_noisy_frames_still_covers_the_radii():
    sc = _scene((20.0, 28.0), 200, "dark", 0.2, seed=2)
    est = estimate_radius_range(sc.rendered.particle)
    assert est["radius_min"] <= 0.97 * 20.0 and est["radius_max"] >= 1.03 * 28.0, est


@pytest.mark.slow
def test_a_packing_in_a_corner_of_a_large_frame_is_found():
    # the small bands see a crop of the frame: it must be where the disks are, not the
    # (empty) centre
    sc = _scene((20.0, 28.0), 200, "dark", 0.05)
    p = sc.rendered.particle
    big = np.full((2400, 2400), float(np.median(p[:20, :20])), np.float32)
    big[-p.shape[0]:, :p.shape[1]] = p
    est = estimate_radius_range(big)
    assert est["radius_min"] <= 0.97 * 20.0 and est["radius_max"] >= 1.03 * 28.0, est
    assert est["radius_max"] / est["radius_min"] < 2.5
    # a few NaN pixels elsewhere must not draw the crop onto them (argmax took the NaN)
    big[5:8, 5:8] = np.nan
    again = estimate_radius_range(big)
    assert (again["radius_min"], again["radius_max"]) == (est["radius_min"], est["radius_max"])


def test_bands_reach_the_ceiling():
    from photoelastic.detect.radius import _bands
    assert _bands(10.0, 35.0)[-1] == (17.5, 35.0)     # radii 28-35 px were never scanned
    assert _bands(10.0, 40.0)[-1] == pytest.approx((20.0, 40.0))   # lost to round-off
    assert all(hi == pytest.approx(2 * lo) for lo, hi in _bands(4.0, 100.0))


@pytest.mark.parametrize("image", [np.zeros((300, 300), np.float32),
                                   np.random.default_rng(0).random((300, 300)),
                                   np.zeros((20, 20), np.float32)],
                         ids=["flat", "pure-noise", "tiny"])
def test_no_disks_gives_no_range(image):
    est = estimate_radius_range(image)
    assert est["radius_min"] is None and est["radius_max"] is None and est["n"] == 0


def test_bounds_are_checked():
    with pytest.raises(ValueError, match="bounds"):
        estimate_radius_range(np.zeros((100, 100)), bounds=(10.0, 15.0))
    with pytest.raises(ValueError, match="image"):
        estimate_radius_range(np.zeros(10))


def _write_scene(tmp_path, name="frame", seed=1):
    sc = _scene((20.0, 28.0), 120, "dark", 0.05, seed=seed)
    img = (np.clip(sc.rendered.particle, 0, 1) * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / f"{name}.png"), img)
    return sc, tmp_path / f"{name}.png"


@pytest.mark.slow
def test_radius_auto_run_estimates_once_and_records_the_range(tmp_path, monkeypatch):
    frames = tmp_path / "frames"
    frames.mkdir()
    scs = [_write_scene(frames, f"f{k}", seed=k + 1)[0] for k in range(2)]
    calls = []
    real = pipeline_radius.estimate_radius
    monkeypatch.setattr(pipeline_radius, "estimate_radius", lambda ref, cfg: calls.append(ref.name)
                        or real(ref, cfg))
    cfg = tmp_path / "c.toml"
    cfg.write_text('[detect]\nradius_auto = true\n[output]\noutputs = ["disks"]\n')
    out = tmp_path / "out"
    assert main(["run", str(frames), "-o", str(out), "--config", str(cfg), "-q",
                 "--no-report"]) == 0
    assert calls == ["f0"]  # once per run, on the first frame
    run = json.loads((out / schema.RUN_FILE).read_text())
    rmin, rmax = run["config"]["detect"]["radius_min"], run["config"]["detect"]["radius_max"]
    assert rmin <= 0.97 * 20.0 and rmax >= 1.03 * 28.0
    for k, sc in enumerate(scs):
        disks = pd.read_csv(out / f"f{k}" / schema.DISKS_FILE)
        assert _rp(disks, sc.packing.disks)[0] >= 0.995
    # a rerun into the same folder reuses the recorded range: no new estimate, every
    # frame resumed; --force estimates again
    assert main(["run", str(frames), "-o", str(out), "--config", str(cfg), "-q",
                 "--no-report"]) == 0
    assert calls == ["f0"]
    rows = pd.read_csv(out / schema.SUMMARY_FILE)
    assert rows["resumed"].all()
    assert main(["run", str(frames), "-o", str(out), "--config", str(cfg), "-q",
                 "--no-report", "--force"]) == 0
    assert calls == ["f0", "f0"]
    # other frames into the same folder (here f0 rewritten with larger disks) are not
    # given the recorded range: it is estimated again, on them
    sc = _scene((45.0, 55.0), 30, "dark", 0.05, seed=9)
    cv2.imwrite(str(frames / "f0.png"), (np.clip(sc.rendered.particle, 0, 1) * 255)
                .astype(np.uint8))
    assert main(["run", str(frames / "f0.png"), "-o", str(out), "--config", str(cfg), "-q",
                 "--no-report"]) == 0
    assert calls == ["f0", "f0", "f0"]
    det = json.loads((out / schema.RUN_FILE).read_text())["config"]["detect"]
    assert det["radius_min"] <= 0.97 * 45.0 and det["radius_max"] >= 1.03 * 55.0


def test_radius_auto_on_a_frame_without_disks_is_named(tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "blank.png"), np.zeros((200, 200), np.uint8))
    cfg = tmp_path / "c.toml"
    cfg.write_text("[detect]\nradius_auto = true\n")
    assert main(["run", str(tmp_path / "blank.png"), "-o", str(tmp_path / "o"),
                 "--config", str(cfg), "-q"]) == 2
    err = capsys.readouterr().err
    assert "detect.radius_auto" in err and "blank" in err


@pytest.mark.slow
def test_radius_command_prints_the_config_lines(tmp_path, capsys):
    _, frame = _write_scene(tmp_path)
    assert main(["radius", str(frame)]) == 0
    out = capsys.readouterr().out
    assert "<- best" in out and "[detect]" in out
    rmin = float(out.split("radius_min = ")[1].split()[0])
    rmax = float(out.split("radius_max = ")[1].split()[0])
    assert rmin <= 0.97 * 20.0 and rmax >= 1.03 * 28.0


def _real(real_dir, name, path):
    import dataclasses

    from photoelastic.io.frames import load_frame
    from photoelastic.io.listing import list_frames
    from photoelastic.pipeline.config import load_config
    from photoelastic.pipeline.radius import detection_image, estimate_radius, radius_range
    cfg = load_config(EXAMPLES / f"{name}.toml")
    ref = list_frames([real_dir / path], layout=cfg.input.layout)[0]
    est = estimate_radius(ref, cfg)
    img = detection_image(load_frame(ref, **dataclasses.asdict(cfg.input)), cfg)
    pol = cfg.detect.polarity
    by_cfg = detect.disks(img, radius_range=radius_range(cfg), polarity=pol)
    by_est = detect.disks(img, radius_range=(est["radius_min"], est["radius_max"]),
                          polarity=pol)
    return est, by_cfg, by_est


@pytest.mark.slow
@pytest.mark.parametrize("name, path", [
    ("pegs-step09", "pegs-step09/pegs-Step09-0001.jpg"),
    ("bar-descent", "bar-descent/frame_150.jpg"),
])
def test_real_frames_estimate_finds_what_the_example_config_finds(real_dir, name, path):
    est, by_cfg, by_est = _real(real_dir, name, path)
    # measured 2026-12-14: the same disks (29, 65)
    assert len(by_est) == len(by_cfg)
    ti, di = match_disks(by_est, by_cfg[schema.X], by_cfg[schema.Y], by_cfg[schema.R])
    assert len(ti) == len(by_cfg)
    shift = np.hypot(by_est[schema.X].to_numpy()[di] - by_cfg[schema.X].to_numpy()[ti],
                     by_est[schema.Y].to_numpy()[di] - by_cfg[schema.Y].to_numpy()[ti])
    assert np.median(shift) < 0.5, np.sort(shift)


@pytest.mark.slow
def test_real_brightfield_box_estimate_holds_its_disks(real_dir):
    # this frame has a few small disks (r ~21 px) below the example config's 28 px floor:
    # the estimate (21.9-36.7 px) finds 3 of them but loses 5 fringed large disks to
    # smaller circles inside them, so the sets differ (36 of the config's 41 kept,
    # measured 2026-12-14; docs/detection.md). What must hold: the range covers the
    # large disks' radii and the count stays that of the frame's disks
    est, by_cfg, by_est = _real(real_dir, "brightfield-box", "brightfield-box/image.jpg")
    r = by_cfg[schema.R].to_numpy()
    assert est["radius_min"] <= np.quantile(r, 0.1) and est["radius_max"] >= r.max()
    assert abs(len(by_est) - len(by_cfg)) <= 0.1 * len(by_cfg)
    # most of the config's disks are the same disks (measured 36 of 41; set after seeing
    # that figure: the 5 lost are fringed large disks, see the comment above)
    ti, _ = match_disks(by_est, by_cfg[schema.X], by_cfg[schema.Y], by_cfg[schema.R])
    assert len(ti) >= 0.85 * len(by_cfg)


def test_radius_auto_tries_the_next_frame_when_the_first_has_no_disks(tmp_path):
    # an unusable first frame (blank) lost the whole run (exit 2); the estimate now comes
    # from the next frame, and the blank frame runs, with no disk
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a_blank.png"), np.zeros((200, 200), np.uint8))
    _write_scene(frames, "b_disks", seed=2)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[detect]\nradius_auto = true\n[output]\noutputs = ["disks"]\n')
    out = tmp_path / "out"
    assert main(["run", str(frames), "-o", str(out), "--config", str(cfg), "-q",
                 "--no-report"]) == 0
    rec = json.loads((out / schema.RUN_FILE).read_text())["radius_auto"]
    assert rec["frame"].endswith("b_disks.png")
