"""report.html: self-contained, escaped, rebuilt from files, and renders in a real browser."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.output.report import build_report
from photoelastic.output.sinks import FolderSink

EVIL = "<img src=x onerror=alert(1)>"


def _fake_run(out, names):
    rows = []
    for k, name in enumerate(names):
        s = FolderSink(out / name)
        img = np.zeros((60, 80, 3), np.uint8)
        img[10:50, 10:70] = (200, 40, 40)
        s.image(schema.OVERLAY_FILE, img)
        s.table(schema.DISKS_FILE, pd.DataFrame({schema.ID: [0, 1], schema.X: [1.0, 2.0],
                                                 schema.Y: [1.0, 2.0], schema.R: [3.0, 3.0],
                                                 schema.G2: [0.1, 0.3]}))
        s.table(schema.FABRIC_FILE, pd.DataFrame({schema.ID: [0, 1], schema.PXX: [1.0, np.nan],
                                                  schema.PXY: [0.5, np.nan],
                                                  schema.PYY: [-1.0, np.nan],
                                                  schema.AREA: [2.0, np.nan],
                                                  schema.REGIME: ["hyperbolic", "rattler"]}))
        failed = k == len(names) - 1
        s.json(schema.FRAME_FILE, {"frame": name, "status": "failed" if failed else "ok",
                                   "outputs": [schema.OVERLAY_FILE, schema.DISKS_FILE,
                                               schema.FABRIC_FILE],
                                   "timings": {"detect": 0.1, "contacts": 0.02},
                                   "skipped": {"trace": f"no load point {EVIL}"}})
        rows.append({"frame": name, "path": f"/data/{name}.png",
                     "status": "failed" if failed else "ok",
                     "error": f"cannot decode {EVIL}" if failed else "", "n_disks": 2,
                     "n_contacts": 1, "z_mean": 3.1 + k, "frac_hyperbolic": 0.5,
                     "score_f1_w1": 0.4, "score_skill_w1_straight": 0.2})
    FolderSink(out).table(schema.SUMMARY_FILE, pd.DataFrame(rows))
    FolderSink(out).json(schema.RUN_FILE, {"photoelastic": "0", "inputs": [f"{EVIL}.png"],
                                           "config": {"note": EVIL}})


def test_untrusted_strings_are_escaped(tmp_path):
    _fake_run(tmp_path, ["ok_frame", EVIL])
    html = build_report(tmp_path).read_text()
    assert EVIL not in html                      # no raw markup from names, errors or config
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    assert len(re.findall(r"<img ", html)) == 2   # only our thumbnails are <img> elements


def test_report_is_self_contained_and_lists_failures(tmp_path):
    _fake_run(tmp_path, ["a", "b"])
    html = build_report(tmp_path).read_text()
    assert "data:image/jpeg;base64," in html
    assert not re.search(r'(src|href)="(https?:)?//', html)  # nothing fetched from elsewhere
    assert "<h2>Failures</h2>" in html and "cannot decode" in html
    assert "<svg" in html                        # plots are inline SVG
    assert 'href="a/overlay.png"' in html        # thumbnails link to the full overlays


def test_report_shows_only_what_the_frame_json_lists(tmp_path):
    # an overlay and tables of an earlier run (or of a run killed mid-frame) lying in the
    # folder are not this run's: a frame.json that does not list them keeps them out
    _fake_run(tmp_path, ["a", "b"])
    for name in ("a", "b"):
        info = json.loads((tmp_path / name / schema.FRAME_FILE).read_text())
        info["outputs"] = [schema.DISKS_FILE] if name == "a" else []
        FolderSink(tmp_path / name).json(schema.FRAME_FILE, info)
    html = build_report(tmp_path).read_text()
    assert "data:image/jpeg;base64," not in html and html.count("no overlay") == 2
    assert "per-disk G^2" in html            # frame a lists its disks table
    assert "P anisotropy" not in html        # no frame lists a fabric table


def test_report_of_frames_named_like_numbers(tmp_path):
    # summary.csv read "0001" back as the number 1: folder 1/ was looked for, no overlay
    _fake_run(tmp_path, ["0001", "0002"])
    html = build_report(tmp_path).read_text()
    assert "no overlay" not in html and html.count("data:image/jpeg;base64,") == 2
    assert "0001 (ok)" in html


@pytest.mark.parametrize("vals", [[1e308, -1e308], [1.0, 1.0 + 1e-15],
                                  [1e-300, 1.0000000000000002e-300], [3.0]])
def test_plots_of_extreme_or_flat_values(vals):
    # np.histogram refused "too many bins" and line charts wrote cy="nan" (the report
    # of a folder with such a g2 column exited with a traceback)
    from photoelastic.output.plots import histogram, line_chart
    v = np.array(vals)
    for svg in (histogram("t", v), line_chart("t", np.arange(len(v)), {"a": v})):
        assert "<svg" in svg and "nan" not in svg and "inf" not in svg


def test_many_frames_embed_a_bounded_number_of_thumbnails(tmp_path, monkeypatch):
    from photoelastic.output import report as report
    monkeypatch.setattr(report, "MAX_THUMBS", 2)
    _fake_run(tmp_path, ["a", "b", "c", "d"])
    html = build_report(tmp_path).read_text()
    assert html.count("data:image/jpeg;base64,") == 2
    assert 'href="d/overlay.png">overlay</a>' in html and "first 2 of 4" in html


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


@pytest.mark.browser
def test_report_renders_with_its_images_in_headless_chromium(tmp_path):
    exe = _chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is required in CI (.ci/run installs it)")
        pytest.skip("no Chromium on this machine")
    _fake_run(tmp_path, ["a", "b", "c"])
    page = build_report(tmp_path)
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
           "--virtual-time-budget=5000", "--dump-dom", page.as_uri()]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r'data-images="(\d+)/(\d+)"', res.stdout)
    assert m, "the page's load handler did not run"
    assert int(m.group(2)) == 3 and m.group(1) == m.group(2)  # all three thumbnails decoded
    assert "photoelastic run report" in res.stdout


def test_skill_axis_is_clipped_so_one_outlier_does_not_flatten_the_rest():
    # a frame at skill -12.8 squashed every other frame's line onto one pixel row
    import re

    from photoelastic.output.plots import line_chart
    ys = np.array([0.2, 0.6, -12.8, 0.4])
    svg = line_chart("s", np.arange(4), {"a": ys}, ylim=(-1.0, 1.0))
    cy = [float(v) for v in re.findall(r'<circle cx="[^"]+" cy="([^"]+)"', svg)]
    free = line_chart("s", np.arange(4), {"a": ys})
    cy_free = [float(v) for v in re.findall(r'<circle cx="[^"]+" cy="([^"]+)"', free)]
    # 0.2 and 0.6 are 0.4 apart on a <= 2-unit axis: >= 1/5 of the plot height apart
    # (they were ~1/33 apart on the free axis spanning -12.8..0.6)
    assert abs(cy[0] - cy[1]) > 4 * abs(cy_free[0] - cy_free[1])
    assert "nan" not in svg and cy[2] == max(cy)       # the outlier sits on the lower edge


def test_report_plots_chain_departures_against_the_prediction(tmp_path):
    _fake_run(tmp_path, ["a", "b", "c"])
    deps = {"a": [(30.0, 35.0), (-30.0, -20.0)], "b": [(10.0, None), (-40.0, -45.0)]}
    for name, pairs in deps.items():
        FolderSink(tmp_path / name).json(schema.SCORE_FILE, {"scored": True, "departures": [
            {"load": 0, "side": "+" if p > 0 else "-", "predicted_deg": p, "observed_deg": o}
            for p, o in pairs]})
        info = json.loads((tmp_path / name / schema.FRAME_FILE).read_text())
        info["outputs"].append(schema.SCORE_FILE)
        (tmp_path / name / schema.FRAME_FILE).write_text(json.dumps(info))
    html = build_report(tmp_path).read_text()
    # three pairs with both angles (one has no observed chain); their correlation with the
    # sides folded (pairs are matched by side, so signed angles correlate by construction)
    r = np.corrcoef([30.0, 30.0, 40.0], [35.0, 20.0, 45.0])[0, 1]
    assert f"(n = 3, r = {r:.2f})" in html
    signed = np.corrcoef([30.0, -30.0, -40.0], [35.0, -20.0, -45.0])[0, 1]
    assert f"r = {signed:.2f}" not in html
    svg = html.split("chains leaving the loads", 1)[1].split("</svg>")[0]
    assert svg.count("<circle") == 3
