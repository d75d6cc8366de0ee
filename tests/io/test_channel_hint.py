"""A colour frame with distinct channels read as grey says so (photoelastic.io.frames)."""

from __future__ import annotations

import cv2
import numpy as np

from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames


def _load(tmp_path, img, caplog, **kw):
    path = tmp_path / "f.png"
    cv2.imwrite(str(path), img)
    with caplog.at_level("WARNING", logger="photoelastic.io"):
        load_frame(list_frames([str(path)])[0], **kw)
    return [r.getMessage() for r in caplog.records if "distinct channels" in r.getMessage()]


def test_two_colour_frame_read_as_grey_suggests_the_channels_layout(tmp_path, caplog):
    img = np.zeros((64, 64, 3), np.uint8)
    img[16:48, 16:48, 2] = 200          # particles in red (BGR order on disk)
    img[24:40, 24:40, 1] = 120          # fringes in green
    msg = _load(tmp_path, img, caplog)
    assert len(msg) == 1 and "input.layout = 'channels'" in msg[0]


def test_monochromatic_light_in_a_colour_file_is_quiet(tmp_path, caplog):
    # green light seen by a colour camera: every channel is a scaled copy of one picture
    g = np.zeros((64, 64), np.float32)
    g[16:48, 16:48] = 200
    g[24:40, 24:40] = 120
    img = np.dstack([0.1 * g, g, 0.05 * g]).astype(np.uint8)    # BGR on disk
    assert _load(tmp_path, img, caplog) == []


def test_grey_content_in_a_colour_file_is_quiet(tmp_path, caplog):
    g = (np.arange(64 * 64).reshape(64, 64) % 256).astype(np.uint8)
    assert _load(tmp_path, np.dstack([g, g, g]), caplog) == []
    img = np.zeros((64, 64, 3), np.uint8)
    img[16:48, 16:48, 2] = 200
    assert _load(tmp_path, img, caplog, layout="channels") == []
