"""Render the by-eye check images for the truth tables (to /tmp; never commit them).

    .venv/bin/python scripts/real_truth/render_checks.py --real /work/shared/data/real \
        --set incline-flow --out /tmp/real_truth_checks

Writes per set: tiles of the frame (contrast-stretched, upscaled, truth circles drawn thin, ids
written at the centres; cyan = fitted, magenta = hand-fixed/adjusted via edits, yellow = cut or
partly hidden), and contact sheets of the candidate pairs (zoomed on the fringe channel, the pair's
contact point marked, the pair's ids and gap written under each panel).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sets import FRAMES, TRUTH, load  # noqa: E402


def stretch(img: np.ndarray, lo_pct=1.0, hi_pct=99.5) -> np.ndarray:
    f = img.astype(np.float64)
    lo, hi = np.percentile(f, lo_pct), np.percentile(f, hi_pct)
    return np.clip((f - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)


def fringe_view(name: str, img: np.ndarray) -> np.ndarray:
    """The channel a person reads fringes on, as BGR 8-bit."""
    if name == "pegs-step09":
        g = stretch(img[:, :, 1], 1, 99.8)
        return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)
    if img.ndim == 2:
        return cv2.cvtColor(stretch(img, 0.5, 99.5), cv2.COLOR_GRAY2BGR)
    return img.copy()


def disk_view(name: str, img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        g = np.sqrt(img.astype(np.float64) / 255.0) * 255   # gamma: faint disks show
        return cv2.cvtColor(stretch(g, 0.5, 99.8), cv2.COLOR_GRAY2BGR)
    if name == "pegs-step09":
        return np.dstack([stretch(img[:, :, k], 0.5, 99.8) for k in range(3)])
    return img.copy()


def draw(view: np.ndarray, disks: pd.DataFrame, x0: int, y0: int, scale: float,
         ids=True) -> np.ndarray:
    out = view
    sh = 4                                 # cv2 sub-pixel shift bits
    for k, d in disks.iterrows():
        # pixel-centre convention: pixel (c, r) spans c-0.5..c+0.5; in the upscaled crop its
        # centre is at (c - x0 + 0.5) * scale - 0.5
        cx = (d.x - x0 + 0.5) * scale - 0.5
        cy = (d.y - y0 + 0.5) * scale - 0.5
        col = (255, 255, 0)
        if str(d.get("source", "fit")) != "fit":
            col = (255, 0, 255)
        if bool(d.get("cut", False)) or float(d.get("visible", 1.0)) < 0.999:
            col = (0, 255, 255)
        cv2.circle(out, (int(round(cx * 2 ** sh)), int(round(cy * 2 ** sh))),
                   int(round(d.r * scale * 2 ** sh)), col, 1, cv2.LINE_AA, sh)
        cv2.circle(out, (int(round(cx)), int(round(cy))), 1, col, -1)
        if ids:
            cv2.putText(out, str(k), (int(cx) - 8, int(cy) + 4), cv2.FONT_HERSHEY_SIMPLEX,
                        0.35 * max(scale, 1), (0, 0, 255), 1, cv2.LINE_AA)
    return out


def tiles(name, img, disks, out: Path, tile: int, scale: float, tag: str = ""):
    view = disk_view(name, img)
    h, w = view.shape[:2]
    n = 0
    for ty in range(0, h, tile):
        for tx in range(0, w, tile):
            crop = view[ty:ty + tile, tx:tx + tile]
            big = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
            sel = disks[(disks.x + disks.r > tx) & (disks.x - disks.r < tx + tile)
                        & (disks.y + disks.r > ty) & (disks.y - disks.r < ty + tile)]
            big = draw(big, sel, tx, ty, scale)
            cv2.imwrite(str(out / f"{name}{tag}_tile_y{ty:04d}_x{tx:04d}.png"), big)
            n += 1
    return n


def contact_sheets(name, img, disks, contacts, out: Path, per_sheet=12, half=None, scale=None,
                   cols=4):
    view = fringe_view(name, img)
    rmean = float(disks.r.mean())
    half = int(half or max(16, round(0.55 * rmean)))
    scale = scale or max(2.0, 160 / (2 * half))
    panels = []
    h, w = view.shape[:2]
    for _, c in contacts.iterrows():
        a = disks.loc[int(c.i)]
        if c.j >= 0:
            b = disks.loc[int(c.j)]
            ux, uy = b.x - a.x, b.y - a.y
            dist = math.hypot(ux, uy)
            px = a.x + ux / dist * (a.r + c.gap_px / 2)
            py = a.y + uy / dist * (a.r + c.gap_px / 2)
        else:
            wid = int(c.j)
            px, py = {-1: (a.x - a.r, a.y), -2: (a.x + a.r, a.y),
                      -3: (a.x, a.y - a.r), -4: (a.x, a.y + a.r)}[wid]
        x0, y0 = int(round(px)) - half, int(round(py)) - half
        crop = np.zeros((2 * half, 2 * half, 3), np.uint8)
        sx0, sy0 = max(x0, 0), max(y0, 0)
        sx1, sy1 = min(x0 + 2 * half, w), min(y0 + 2 * half, h)
        crop[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = view[sy0:sy1, sx0:sx1]
        big = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        sel = disks.loc[[int(c.i)] + ([int(c.j)] if c.j >= 0 else [])]
        big = draw(big, sel, x0, y0, scale, ids=False)
        lab = np.zeros((18, big.shape[1], 3), np.uint8)
        cv2.putText(lab, f"{int(c.i)}-{int(c.j)} g{c.gap_px:.1f}", (2, 13),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        panels.append(np.vstack([big, lab]))
    for s in range(0, len(panels), per_sheet):
        grp = panels[s:s + per_sheet]
        ph, pw = grp[0].shape[:2]
        sheet = np.zeros((ph * math.ceil(len(grp) / cols), pw * cols, 3), np.uint8)
        for k, p in enumerate(grp):
            sheet[(k // cols) * ph:(k // cols + 1) * ph, (k % cols) * pw:(k % cols + 1) * pw] = p
        cv2.imwrite(str(out / f"{name}_contacts_{s // per_sheet:02d}.png"), sheet)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--set", required=True, choices=sorted(FRAMES))
    ap.add_argument("--out", type=Path, default=Path("/tmp/real_truth_checks"))
    ap.add_argument("--tile", type=int, default=250)
    ap.add_argument("--scale", type=float, default=3.0)
    ap.add_argument("--frame", type=int, default=None, help="bar-descent: frame number")
    ap.add_argument("--no-tiles", action="store_true")
    ap.add_argument("--no-contacts", action="store_true")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    disks_all = pd.read_csv(TRUTH / a.set / "disks.csv")
    frames = FRAMES[a.set]
    if a.set == "bar-descent":
        nums = [a.frame] if a.frame is not None else [150]
        frames = [f"bar-descent/frame_{n}.jpg" for n in nums]
    for fr in frames:
        img = load(a.real / fr)
        disks = disks_all
        tag = ""
        if "frame" in disks_all.columns:
            num = int(Path(fr).stem.split("_")[1])
            disks = disks_all[disks_all.frame == num].reset_index(drop=True)
            tag = f"_{num}"
        if not a.no_tiles:
            n = tiles(a.set, img, disks, a.out, a.tile, a.scale, tag)
            print(f"{fr}: {n} tiles -> {a.out}")
        cpath = TRUTH / a.set / "contacts.csv"
        if not a.no_contacts and cpath.is_file():
            contacts = pd.read_csv(cpath)
            contact_sheets(a.set, img, disks, contacts, a.out,
                           per_sheet=20 if len(contacts) > 100 else 12,
                           cols=5 if len(contacts) > 100 else 4)
            print(f"{fr}: {len(contacts)} contact panels -> {a.out}")


if __name__ == "__main__":
    main()
