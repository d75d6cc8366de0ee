"""The four real frame sets: which image carries the disk edges, its polarity, the seeds' Hough
settings, occluders and walls (walls.csv in each truth folder)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from fit import SetSpec
from scipy import ndimage

TRUTH = Path(__file__).resolve().parents[2] / "tests" / "data" / "real"

SPECS = {
    # red channel = particle light: disks bright on a dark background
    "pegs-step09": SetSpec("pegs-step09", 45, 80, +1, 1.0,
                           hough=[(1.5, 1.4, 60, 30), (1.5, 1.4, 40, 20), (1.0, 1.2, 40, 25)],
                           foot=0.65, min_inliers=0.4),
    # dark field, photoelastic light only: a bright rim at each disk's edge
    "incline-flow": SetSpec("incline-flow", 15, 28, +1, 0.8,
                            hough=[(1.2, 1.3, 60, 14), (1.0, 1.3, 40, 12), (1.5, 1.2, 50, 10)],
                            strong=0.7, min_inliers=0.5, foot=None),
    # bright field: the red channel, disks (green, with a dark outline) darker than the light box
    "brightfield-box": SetSpec("brightfield-box", 28, 45, -1, 1.0,
                               hough=[(1.2, 1.4, 60, 20), (1.0, 1.3, 40, 15), (1.5, 1.3, 50, 12)],
                               min_inliers=0.5, foot=None, strong=0.9, window=0.15),
    # 4K frames: red channel, green disks darker than the orange back-light
    "bar-descent": SetSpec("bar-descent", 65, 95, -1, 1.5,
                           hough=[(1.5, 1.4, 60, 30), (1.2, 1.3, 40, 20), (2.0, 1.3, 50, 15)],
                           min_inliers=0.5, foot=0.5),
}

FRAMES = {
    "pegs-step09": ["pegs-step09/pegs2-Step09-0001.tif"],
    "incline-flow": ["incline-flow/Rawimg.tif"],
    "brightfield-box": ["brightfield-box/image.jpg"],
    # all 11 frames, in order: each frame's disks seed the next one's (the bar pushes the
    # packing: 10-35 px between frames 162 and 174, so the steps between must be fitted too)
    "bar-descent": [f"bar-descent/frame_{n}.jpg" for n in
                    (150, 152, 155, 157, 159, 162, 164, 167, 169, 171, 174)],
}

# The JPEG of pegs-step09 is the TIFF's rows 20..819, pixel for pixel (checked: mean |diff| 0).
PEGS_JPEG = "pegs-step09/pegs-Step09-0001.jpg"
PEGS_JPEG_DY = -20.0


def load(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(path)
    return img


def edge_source(name: str, img: np.ndarray) -> np.ndarray:
    """The single-channel image the ray fit reads (float)."""
    if img.ndim == 2:
        return img.astype(np.float64)
    if name == "brightfield-box":
        # whiteness (min over channels): the light box is bright in every channel; the disks'
        # green, their dark outline and every fringe colour are low in at least one channel
        return img.min(axis=2).astype(np.float64)
    return img[:, :, 2].astype(np.float64)      # red (OpenCV stores BGR)


def seed_image(name: str, img: np.ndarray) -> np.ndarray:
    src = edge_source(name, img)
    if name == "incline-flow":
        src = np.clip(src * 2.0, 0, 255)         # faint unloaded disks
    return np.clip(src, 0, 255).astype(np.uint8)


def occluder(name: str, img: np.ndarray) -> np.ndarray | None:
    """Pixels where a disk, if there, is hidden. brightfield-box: the frame's whited-out top
    (pure white, connected to the top edge); bar-descent: the polygons in occluders.csv."""
    if name == "brightfield-box":
        white = (img.min(axis=2) >= 245)
        lab, _ = ndimage.label(white)
        top = set(np.unique(lab[0])) - {0}
        m = np.isin(lab, list(top))
        return ndimage.binary_dilation(m, iterations=2)
    path = TRUTH / name / "occluders.csv"
    if path.is_file():
        m = np.zeros(img.shape[:2], np.uint8)
        for ln in path.read_text().splitlines():
            if not ln.strip() or ln.startswith("#") or ln.startswith("name"):
                continue
            parts = ln.split(",")
            pts = np.array([float(v) for v in parts[1:-1]]).reshape(-1, 2)
            cv2.fillPoly(m, [np.rint(pts).astype(np.int32)], 1)
        return m.astype(bool)
    return None


def walls(name: str) -> dict[int, float]:
    """Inner wall faces (id -> x or y, px) from walls.csv (hand-measured, reason per line)."""
    path = TRUTH / name / "walls.csv"
    out: dict[int, float] = {}
    if path.is_file():
        for ln in path.read_text().splitlines():
            if not ln.strip() or ln.startswith("#") or ln.startswith("id"):
                continue
            wid, pos, *_ = ln.split(",")
            out[int(wid)] = float(pos)
    return out
