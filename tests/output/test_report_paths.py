"""What the report and read_results refuse to read: frame folders outside OUT, symlinks out of
it, unusable frame.json or run.json; and the report of a real run: its plots and verdict."""

from __future__ import annotations

import json
import logging
import os

import numpy as np
import pytest

from photoelastic import schema
from photoelastic.output.report import build_report
from photoelastic.output.results import read_results
from photoelastic.output.sinks import FolderSink
from tests.helpers.output_folders import frame_folder as _frame
from tests.helpers.output_folders import summary as _summary

#: a value no honest frame of these tests has: finding it in a report means a leak
SECRET = 987654.321


def test_the_report_of_a_real_run_has_its_plots_and_a_verdict(real_run):
    html = (real_run / schema.REPORT_FILE).read_text()
    for caption in ("per-disk G^2 distribution", "observed chain lengths",
                    "stress regime of each grain", "time series over 3 frames",
                    "skill against each null"):
        assert f"<figcaption>{caption}" in html, caption
    assert 'class="verdict"' in html and "at w = 1 d on" in html and "of 2 scored frame" in html
    assert "1 frame(s) not scored (no observed chain: 1)" in html


def _secret_folder(tmp_path):
    """A folder beside OUT holding a frame's files whose values must never be read."""
    secret = tmp_path / "secretdir"
    _frame(tmp_path, "secretdir", g2=SECRET,
           outputs=[schema.DISKS_FILE, schema.FABRIC_FILE, schema.OVERLAY_FILE])
    FolderSink(secret).image(schema.OVERLAY_FILE, np.full((8, 8, 3), 77, np.uint8))
    return secret


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlink"])
def test_frames_outside_the_output_folder_are_skipped_with_a_warning(tmp_path, how, caplog):
    out = tmp_path / "out"
    secret = _secret_folder(tmp_path)
    _frame(out, "good")
    name = {"dotdot": "../secretdir", "absolute": str(secret), "symlink": "link"}[how]
    if how == "symlink":
        os.symlink(secret, out / "link", target_is_directory=True)
    _summary(out, ["good", name])
    with caplog.at_level(logging.WARNING, logger="photoelastic"):
        res = read_results(out)
        html = build_report(out).read_text()
    assert list(res.frames["frame"]) == ["good"] and SECRET not in set(res.disks[schema.G2])
    assert len(res.warnings) == 1 and "skipped" in res.warnings[0]
    assert any("skipped" in r.getMessage() for r in caplog.records)
    assert "Report warnings" in html and html.count('alt="overlay of') == 0
    # the good frame's G^2 are all equal (no distribution to draw): with the secret's there is one
    assert "G^2 distribution" not in html


def test_a_symlinked_file_out_of_the_folder_is_not_read(tmp_path):
    out = tmp_path / "out"
    secret = _secret_folder(tmp_path)
    _frame(out, "a", outputs=[schema.DISKS_FILE, schema.OVERLAY_FILE])
    (out / "a" / schema.DISKS_FILE).unlink()
    os.symlink(secret / schema.DISKS_FILE, out / "a" / schema.DISKS_FILE)
    os.symlink(secret / schema.OVERLAY_FILE, out / "a" / schema.OVERLAY_FILE)
    _summary(out, ["a"])
    res = read_results(out)
    assert res.disks.empty and any("disks.csv skipped" in w for w in res.warnings)
    html = build_report(out).read_text()
    assert "data:image/jpeg" not in html and "disks.csv skipped" in html


@pytest.mark.parametrize("info", [[1, 2], "text", 3, None,
                                  {"frame": "a", "outputs": "disks.csv"},
                                  {"frame": "a", "outputs": [1]},
                                  {"frame": "a", "timings": {"detect": "fast"}},
                                  {"frame": "a", "warnings": "one"},
                                  {"frame": "a", "skipped": ["x"]},
                                  {"frame": "a", "status": 1}])
def test_an_unusable_frame_json_skips_its_frame_without_a_traceback(tmp_path, info):
    _frame(tmp_path, "good")
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / schema.FRAME_FILE).write_text(json.dumps(info))
    _summary(tmp_path, ["good", "a"])
    res = read_results(tmp_path)
    assert list(res.frames["frame"]) == ["good"]
    html = build_report(tmp_path).read_text()
    assert "frame &#x27;a&#x27; skipped" in html and "unusable frame.json" in html


def test_report_cli_on_a_tampered_folder_exits_clean(tmp_path, capsys):
    from photoelastic.pipeline.cli import main
    out = tmp_path / "out"
    _secret_folder(tmp_path)
    _frame(out, "good")
    (out / "bad").mkdir()
    (out / "bad" / schema.FRAME_FILE).write_text("[]")
    _summary(out, ["good", "../secretdir", "bad"])
    (out / schema.RUN_FILE).write_text("[1, 2]")          # not an object either
    assert main(["report", str(out)]) == 0
    html = (out / schema.REPORT_FILE).read_text()
    assert html.count('class="warn"') == 3 and str(SECRET) not in html


def test_a_table_with_text_in_number_columns_leaves_its_frame_out_of_the_plots(tmp_path):
    _frame(tmp_path, "good", n=3)
    _frame(tmp_path, "bad")
    (tmp_path / "bad" / schema.FABRIC_FILE).write_text(
        "id,pxx,pxy,pyy,area,regime\nzero,a,b,c,d,hyperbolic\n")
    _summary(tmp_path, ["bad", "good"])
    html = build_report(tmp_path).read_text()
    assert "frame &#x27;bad&#x27;: its tables could not be plotted" in html
    assert "frame good (the first frame with disks and fabric" in html
