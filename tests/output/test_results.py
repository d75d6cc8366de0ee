"""read_results: a finished run as long tables across frames, with frame and time columns."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import photoelastic as pe
from photoelastic import schema
from photoelastic.output.results import read_results, time_of
from tests.helpers.output_folders import frame_folder as _frame
from tests.helpers.output_folders import summary as _summary


def test_read_results_of_a_run_are_its_frames_tables_with_a_frame_column(real_run):
    res = pe.read_results(real_run)
    names = sorted(p.name for p in real_run.iterdir() if (p / schema.FRAME_FILE).is_file())
    assert list(res.frames["frame"]) == names and "time" not in res.frames
    for attr, fname in (("disks", schema.DISKS_FILE), ("contacts", schema.CONTACTS_FILE),
                        ("fabric", schema.FABRIC_FILE), ("chains", schema.CHAINS_FILE)):
        df = getattr(res, attr)
        assert list(df.columns[:1]) == ["frame"] and "time" not in df
        for name in names:      # each frame's rows are its file's rows, in order
            own = pd.read_csv(real_run / name / fname)
            mine = df[df["frame"] == name].drop(columns="frame").reset_index(drop=True)
            pd.testing.assert_frame_equal(mine, own, check_dtype=False)
    # one score row per frame, the summary's score_ columns without the prefix
    summ = res.summary.set_index("frame")
    assert len(res.score) == 3 and res.score["scored"].sum() == 2
    for _, row in res.score[res.score["scored"]].iterrows():
        assert row["f1_w1"] == pytest.approx(summ.loc[row["frame"], "score_f1_w1"], rel=1e-6)
    assert set(res.loads["frame"]) == set(names) and schema.DISK in res.loads
    assert res.warnings == [] and res.forces.empty and "frame" in res.forces  # not requested


def test_time_column_from_frame_json_or_the_file_name(tmp_path):
    _frame(tmp_path, "run_t=0.5s", extra={})
    _frame(tmp_path, "b", extra={"time": 2.0})
    _frame(tmp_path, "frame_0150")               # a bare index is no time
    _summary(tmp_path, ["run_t=0.5s", "b", "frame_0150"])
    res = read_results(tmp_path)
    assert list(res.disks.columns[:2]) == ["frame", "time"]
    t = res.frames.set_index("frame")["time"]
    assert t["run_t=0.5s"] == 0.5 and t["b"] == 2.0 and np.isnan(t["frame_0150"])
    assert time_of("cam_12.5s", {}) == 12.5 and time_of("x", {"path": "/d/t0.25.png"}) == 0.25
    assert time_of("frame_12", {}) is None and time_of("x", {"time": True}) is None


def test_only_listed_tables_and_named_tables_are_read(tmp_path):
    _frame(tmp_path, "a", outputs=[schema.DISKS_FILE])
    _summary(tmp_path, ["a"])
    res = read_results(tmp_path, tables=("disks", "fabric"))
    assert len(res.disks) == 2 and res.fabric.empty        # fabric.csv exists, not listed
    with pytest.raises(ValueError, match="unknown table 'disk'"):
        read_results(tmp_path, tables=("disk",))
    with pytest.raises(FileNotFoundError):
        read_results(tmp_path / "nope")


def test_parquet_tables_are_read_like_csv(tmp_path):
    pytest.importorskip("pyarrow")
    from photoelastic.output.sinks import FolderSink
    s = FolderSink(tmp_path / "a", table_format="parquet")
    written = s.table(schema.DISKS_FILE, pd.DataFrame({schema.ID: [0, 1], schema.X: [1.0, 2.0],
                                                       schema.Y: 0.0, schema.R: 3.0}))
    s.json(schema.FRAME_FILE, {"frame": "a", "status": "ok", "outputs": [written]})
    _summary(tmp_path, ["a"])
    res = read_results(tmp_path)
    assert written == "disks.parquet" and list(res.disks[schema.X]) == [1.0, 2.0]
    assert list(res.disks["frame"]) == ["a", "a"]
