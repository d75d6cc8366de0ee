"""Video files as frame stacks: each video frame a page (``FrameRef.page``), read by OpenCV.

Recognised by content (AVI's ``RIFF....AVI ``, the ISO base media ``ftyp`` box of MP4 / MOV /
M4V, Matroska / WebM's EBML header) and decoded with ``cv2.VideoCapture`` (the FFmpeg backend
of opencv-python-headless). Frames are 8-bit colour, returned in RGB order like the images.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

#: file name endings listed from folders as videos
VIDEO_SUFFIXES = frozenset({".avi", ".mp4", ".mov", ".m4v", ".mkv", ".webm"})


def is_video(head: bytes) -> bool:
    """Whether the first 12 bytes of a file are those of a video container."""
    return ((head[:4] == b"RIFF" and head[8:12] == b"AVI ") or head[4:8] == b"ftyp"
            or head[:4] == b"\x1a\x45\xdf\xa3")


def _open(path: Path, fail):
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise fail(path, "a video OpenCV cannot open (codec or container not supported)")
    return cap


def video_frame_count(path: Path, fail) -> int:
    """Frames of the video (the container's count; counted by reading when it has none)."""
    cap = _open(path, fail)
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if n <= 0:
            n = 0
            while cap.grab():
                n += 1
        return max(n, 1)
    finally:
        cap.release()


def read_video_frame(path: Path, page: int | None, max_pixels: int, fail
                     ) -> tuple[np.ndarray, dict]:
    """Frame ``page`` (default 0) of the video: (H, W, 3) uint8 RGB and its facts.
    ``fail(path, why)`` makes the FrameError."""
    k = 0 if page is None else int(page)
    cap = _open(path, fail)
    try:
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if w * h > max_pixels:
            raise fail(path, f"{w} x {h} px video frames, above input.max_pixels = {max_pixels}")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if k < 0 or (n > 0 and k >= n):
            raise fail(path, f"frame {k} out of range (the video has {n} frames)")
        if k:
            cap.set(cv2.CAP_PROP_POS_FRAMES, k)
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        ok, img = cap.read()
        if not ok or img is None:
            raise fail(path, f"video frame {k} could not be decoded")
    finally:
        cap.release()
    img = img[:, :, ::-1].copy() if img.ndim == 3 else img
    # the frame's time from the container's rate (frame.json "time"; read_results' time)
    time = k / fps if fps > 0 else None
    return img, {"format": "video", "bit_depth": 8, "frames": n, "time": time}
