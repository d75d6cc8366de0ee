"""Video files as frame stacks (photoelastic.io.video): each video frame a page."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from photoelastic.io.decode import FrameError, count_pages, read_image
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from synthetic_images.ideal import render, touching_packing


def _video(path, n=3, shape=(120, 160)):
    xs, ys, rs = touching_packing(30, (10.0, 12.0), shape, rng=3, gap=(0.0, 0.5))
    frames = [np.clip(render(xs + 2.0 * k, ys, rs, shape, noise=0.0) * 255, 0, 255)
              .astype(np.uint8) for k in range(n)]
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5, shape[::-1])
    if not w.isOpened():
        pytest.skip("this OpenCV cannot write MJPG video")
    for f in frames:
        w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    w.release()
    return frames


def test_a_video_is_a_stack_of_frames(tmp_path):
    frames = _video(tmp_path / "run.avi")
    (tmp_path / "notes.txt").write_text("not a frame")
    refs = list_frames([tmp_path])
    assert [(r.name, r.page) for r in refs] == [("run_p0000", 0), ("run_p0001", 1),
                                                ("run_p0002", 2)]
    assert count_pages(tmp_path / "run.avi") == 3
    for ref, truth in zip(refs, frames):
        fr = load_frame(ref)
        assert fr.meta["format"] == "video" and fr.particle.shape == truth.shape
        # MJPEG is lossy: within a few grey levels on average
        assert np.abs(fr.particle * 255 - truth).mean() < 3.0
    with pytest.raises(FrameError, match="out of range"):
        read_image(tmp_path / "run.avi", page=3)
    with pytest.raises(FrameError, match="max_pixels"):
        read_image(tmp_path / "run.avi", max_pixels=100)


def test_a_video_runs_through_the_pipeline(tmp_path):
    from photoelastic.pipeline.config import Config
    from photoelastic.pipeline.runner import run
    _video(tmp_path / "run.avi")
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 8.0, 14.0
    cfg.output.outputs = ["disks"]
    res = run([str(tmp_path / "run.avi")], cfg, tmp_path / "out", write_report=False)
    assert res.exit_code == 0 and [r["status"] for r in res.rows] == ["ok"] * 3
    # frames named by index, timed by the container's rate (5 fps): read_results' time
    from photoelastic.output.results import read_results
    got = read_results(tmp_path / "out", tables=("disks",)).frames
    assert got["frame"].tolist() == ["run_p0000", "run_p0001", "run_p0002"]
    np.testing.assert_allclose(got["time"], [0.0, 0.2, 0.4])
