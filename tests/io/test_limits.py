"""Decoder checks: every decoder reads the image size from the header and refuses a frame above
``max_pixels`` before decoding it; libjpeg's corrupt-data lines become the frame's warnings."""

from __future__ import annotations

import time
import zlib

import cv2
import numpy as np
import pytest
import tifffile

from photoelastic.io.decode import FrameError, read_image
from photoelastic.io.frames import FrameRef, load_frame


def _img(tmp_path, fmt):
    arr = (np.arange(120 * 100) % 251).astype(np.uint8).reshape(120, 100)
    path = tmp_path / f"a.{fmt}"
    if fmt == "tif":
        tifffile.imwrite(path, arr, compression="zlib")
    else:
        cv2.imwrite(str(path), arr)
    return path


@pytest.mark.parametrize("fmt", ["png", "jpg", "tif"])
def test_each_decoder_refuses_an_image_above_the_limit(tmp_path, fmt):
    path = _img(tmp_path, fmt)
    assert read_image(path, max_pixels=12_000).shape == (120, 100)
    with pytest.raises(FrameError, match=r"100x120 px .*above the limit.*input.max_pixels"):
        read_image(path, max_pixels=11_999)
    with pytest.raises(FrameError, match="above the limit"):
        load_frame(FrameRef(path=path, page=0, index=0, name="a"), max_pixels=11_999)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (len(data).to_bytes(4, "big") + kind + data
            + zlib.crc32(kind + data).to_bytes(4, "big"))


def test_a_small_png_claiming_a_huge_image_fails_at_once(tmp_path):
    # 60000 x 60000 grey: ~100 KB of zlib, 3.6 GB decoded; refused from the header
    w = h = 60_000
    row = b"\x00" + bytes(w)
    comp = zlib.compressobj(9)
    data = b"".join(comp.compress(row) for _ in range(200)) + comp.flush()
    png = (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", w.to_bytes(4, "big") + h.to_bytes(4, "big")
                                         + bytes([8, 0, 0, 0, 0]))
           + _chunk(b"IDAT", data) + _chunk(b"IEND", b""))
    path = tmp_path / "bomb.png"
    path.write_bytes(png)
    t0 = time.perf_counter()
    with pytest.raises(FrameError, match=r"60000x60000 px \(3600 MP\), above the limit of 200 MP"):
        read_image(path)
    assert time.perf_counter() - t0 < 0.5


def test_corrupt_jpeg_scan_data_is_a_decoder_warning_of_the_frame(tmp_path, capfd):
    arr = (np.random.default_rng(0).random((200, 200)) * 255).astype(np.uint8)
    data = bytearray(cv2.imencode(".jpg", arr)[1].tobytes())
    j = data.index(b"\xff\xda") + 400
    data[j:j + 2] = b"\xff\xd3"          # a restart marker mid-scan; the end marker intact
    bad, good = tmp_path / "bad.jpg", tmp_path / "good.jpg"
    bad.write_bytes(bytes(data))
    cv2.imwrite(str(good), arr)
    said = load_frame(FrameRef(path=bad, page=0, index=0, name="bad")).meta["decoder_warnings"]
    assert said and "Corrupt JPEG data" in said[0]
    assert load_frame(FrameRef(path=good, page=0, index=0, name="good")).meta[
        "decoder_warnings"] == []
    assert "Corrupt JPEG" not in capfd.readouterr().err     # caught, not left raw on stderr
