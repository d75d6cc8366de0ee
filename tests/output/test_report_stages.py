"""The report says which stages ran on each frame (issue 23): seconds where a stage ran,
"skipped" where the frame did not allow it, "-" where the outputs did not need it."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from photoelastic import analyse_frame, schema
from photoelastic.io.frames import Frame
from photoelastic.output.report import NOT_NEEDED, build_report
from photoelastic.output.sinks import FolderSink
from photoelastic.pipeline.config import Config
from tests.helpers.output_folders import frame_folder


def _row(html: str, frame: str) -> list[str]:
    table = html.split("<h2>Stages run per frame</h2>", 1)[1].split("</table>", 1)[0]
    for tr in re.findall(r"<tr[^>]*>(.*?)</tr>", table, flags=re.S):
        cells = re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", tr, flags=re.S)
        if cells and cells[0] == frame:
            return cells
    raise AssertionError(f"no row for {frame}")


def test_each_frame_lists_the_stages_that_ran(tmp_path):
    frame_folder(tmp_path, "loaded", extra={
        "timings": {"load": 0.01, "detect": 0.25, "loads": 0.001, "trace": 0.02},
        "skipped": {"forces": NOT_NEEDED}})
    frame_folder(tmp_path, "no_load", extra={
        "timings": {"load": 0.01, "detect": 0.2, "loads": 0.0},
        "skipped": {"loads": "no load point in the config ([[loads]])",
                    "trace": "needs loads, which was skipped", "forces": NOT_NEEDED}})
    FolderSink(tmp_path).table(schema.SUMMARY_FILE, pd.DataFrame(
        {"frame": ["loaded", "no_load"], "status": "ok", "n_disks": 2}))
    html = build_report(tmp_path).read_text()
    header = _row(html, "frame")
    assert header == ["frame", "load", "detect", "loads", "trace", "forces"]
    assert _row(html, "loaded") == ["loaded", "0.010", "0.250", "0.001", "0.020", "-"]
    assert _row(html, "no_load") == ["no_load", "0.010", "0.200", "skipped", "skipped", "-"]


def test_a_frame_without_a_load_runs_only_what_its_outputs_need():
    # the no-load frame: loads skipped, then what needs a load (trace, score) does not run;
    # what the outputs need without one (chains overview, overlay) does
    img = np.zeros((60, 80), np.float32)
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 8.0, 12.0
    frame = Frame(ref=None, particle=img, fringe=img, polarity="dark")
    data = analyse_frame(frame, cfg, outputs=("disks", "overlay"))
    assert set(data.timings) == {"detect", "overlay"}
    assert all(data.skipped[s] == NOT_NEEDED for s in data.skipped)
    data = analyse_frame(frame, cfg, outputs=("score",))
    assert "trace" not in data.timings and "score" not in data.timings
    assert data.skipped["loads"].startswith("no load point")
    assert data.score is not None and data.score["scored"] is False
