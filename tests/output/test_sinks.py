"""Atomic writes, JSON hygiene and the no-escape rule of the folder sink."""

from __future__ import annotations

import io
import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from photoelastic.output import sinks
from photoelastic.output.sinks import FolderSink, dumps_json, write_atomic


def test_json_has_no_nan_tokens():
    text = dumps_json({"a": math.nan, "b": [1.0, math.inf], "c": np.float32(2.5),
                       "d": np.int64(3), "e": np.array([1, 2])})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": 2.5, "d": 3, "e": [1, 2]}


@pytest.mark.parametrize("name", ["../x.csv", "a/b.csv", "", "..", "c\\d.csv"])
def test_sink_refuses_names_that_leave_the_folder(tmp_path, name):
    with pytest.raises(ValueError):
        FolderSink(tmp_path).json(name, {})


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "t.json"
    write_atomic(p, b"old")

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(sinks.os, "fsync", boom)
    with pytest.raises(OSError):
        write_atomic(p, b"new")
    assert p.read_bytes() == b"old"
    assert [f for f in os.listdir(tmp_path)] == ["t.json"]  # no temporary left behind


def test_table_and_image_round_trip(tmp_path):
    s = FolderSink(tmp_path)
    df = pd.DataFrame({"id": [0, 1], "x": [1.5, 2.25]})
    s.table("d.csv", df)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "d.csv"), df)
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 255  # red in RGB
    s.image("o.png", img)
    import cv2
    back = cv2.imread(str(tmp_path / "o.png"))
    assert back[0, 0].tolist() == [0, 0, 255]  # BGR on disk: red stays red


def test_json_cleans_nan_inside_arrays_and_pd_na():
    from photoelastic.output.sinks import dumps_json
    out = json.loads(dumps_json({"a": np.array([np.nan, 1.0, np.inf]), "b": pd.NA}))
    assert out == {"a": [None, 1.0, None], "b": None}


def test_csv_keeps_sub_pixel_digits_far_from_the_origin():
    from photoelastic.output.sinks import table_bytes
    df = pd.DataFrame({"x": [4000.12345], "det": [1234567.891]})
    back = pd.read_csv(io.BytesIO(table_bytes(df)))
    # 6 digits had rounded x to 4000.12 and det by 1.9
    assert abs(back["x"][0] - 4000.12345) < 1e-5 and abs(back["det"][0] - 1234567.891) < 1e-2


def test_written_files_get_the_umask_mode_not_mkstemps_private_one(tmp_path):
    # every output was 0600 (tempfile.mkstemp), so labmates could not read a report
    import os
    import stat

    from photoelastic.output.sinks import _umask, write_atomic
    write_atomic(tmp_path / "a.txt", b"x")
    mode = stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode)
    assert mode == 0o666 & ~_umask()
    with open(tmp_path / "b.txt", "wb") as fh:     # what a plain open() gives
        fh.write(b"x")
    assert mode == stat.S_IMODE(os.stat(tmp_path / "b.txt").st_mode)
