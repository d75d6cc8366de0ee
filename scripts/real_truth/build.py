"""Rebuild the real-frame truth tables from the raw frames and the committed edits files.

    .venv/bin/python scripts/real_truth/build.py --real /work/shared/data/real [--set NAME]

Per set (tests/data/real/<set>/): disks.csv = fit(seeds) + edits.csv; contacts.csv = the candidate
pairs (surface gap < 0.1 r) with the by-eye calls of contact_calls.csv. docs/real_truth.md.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit as F  # noqa: E402
from sets import (  # noqa: E402  # noqa: E402
    FRAMES,
    PEGS_JPEG,
    PEGS_JPEG_DY,
    SPECS,
    TRUTH,
    edge_source,
    load,
    occluder,
    seed_image,
    walls,
)

GAP_FRAC = 0.1
# bar-descent frames fitted (they seed the next frame) but not tabled: the bar strikes the pile
# between frames 164 and 167 and the top disks fly, motion-blurred, until ~172 (several wrong
# circles and misses on the 0.5x check views); frame 174 has settled and is tabled
BAR_UNTABLED = {167, 169, 171}
MONODISPERSE = {"bar-descent"}


def _usable(shape, occ):
    h, w = shape

    def usable(x, y):
        if not (-0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5):
            return False
        if occ is None:
            return True
        return not occ[min(max(int(round(y)), 0), h - 1), min(max(int(round(x)), 0), w - 1)]
    return usable


def disks_for_frame(name: str, img, edits: list[dict], prior: list[dict] | None = None):
    spec = SPECS[name]
    e = F.edge_image(edge_source(name, img), spec.edge_sigma)
    occ = occluder(name, img)
    usable = _usable(e.shape, occ)
    seeds = F.hough_seeds(seed_image(name, img), spec)
    fits = [f for f in (F.fit_disk(e, s, spec, usable) for s in seeds) if f is not None]
    fits = F.dedupe(fits)
    fits = F.refit_until_stable(e, fits, spec, usable)
    fits = F.dedupe(fits)
    fits = [f for f in fits if f.inlier_frac >= spec.min_inliers]
    if prior:
        # a time series: the previous frame's confirmed disks, refitted here, come first (kept
        # whatever their inlier fraction, as an 'add' is); Hough fits fill in what they miss
        got = [F.fit_disk(e, (d["x"], d["y"], d["r"]), spec, usable) for d in prior]
        # a disk that moved too far for the first window: seed it moved with its neighbours
        # (the mean displacement of its 4 nearest refitted neighbours), with a wider window
        ok = [(d, f) for d, f in zip(prior, got) if f is not None]
        wide = dataclasses.replace(spec, window=0.45)
        for k, (d, f) in enumerate(zip(prior, got)):
            if f is not None or not ok:
                continue
            near = sorted(ok, key=lambda p: math.hypot(p[0]["x"] - d["x"], p[0]["y"] - d["y"]))[:4]
            dx = float(np.mean([q.x - p["x"] for p, q in near]))
            dy = float(np.mean([q.y - p["y"] for p, q in near]))
            got[k] = (F.fit_disk(e, (d["x"] + dx, d["y"] + dy, d["r"]), spec, usable)
                      or F.fit_disk(e, (d["x"] + dx, d["y"] + dy, d["r"]), wide, usable))
        pf = F.dedupe(F.refit_until_stable(e, [f for f in got if f is not None], spec, usable))
        lost = len(prior) - len(pf)
        if lost:
            print(f"  {lost} disks of the previous frame found no fit here")
        fits = pf + [f for f in fits
                     if all(math.hypot(f.x - k.x, f.y - k.y) > 0.8 * (f.r + k.r) for k in pf)]
    fits, log = F.apply_edits(e, fits, edits, spec, usable)
    if name in MONODISPERSE and fits:
        # one disk size: a free radius > 1.5 px off the median means part of the outline was
        # lost (against the floor or a side wall): refit that disk's centre at the median radius
        r0 = float(np.median([f.r for f in fits]))
        fits = [F.refit_fixed_radius(e, f, r0, spec, usable)
                if f.n_rays and abs(f.r - r0) > 1.5 else f for f in fits]
    rows = []
    for f in fits:
        cut, vis = F.flags(f.x, f.y, f.r, e.shape, occ)
        rows.append({"x": round(f.x, 2), "y": round(f.y, 2), "r": round(f.r, 2), "cut": cut,
                     "visible": round(vis, 3),
                     "source": "fit" if f.n_rays else "hand",
                     "inliers": round(f.inlier_frac, 3),
                     "rms": round(f.rms, 3) if f.n_rays else ""})
    return F.sort_disks(rows), log, e.shape, occ


DISK_COLS = ["x", "y", "r", "cut", "visible", "source", "inliers", "rms"]


def write_csv(path: Path, rows: list[dict], cols: list[str]):
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow(r)


def read_bar_edits(folder: Path) -> dict[int, list[dict]]:
    path = folder / "edits.csv"
    out: dict[int, list[dict]] = {}
    if not path.is_file():
        return out
    lines = [ln for ln in path.read_text().splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    for row in csv.DictReader(lines):
        out.setdefault(int(row["frame"]), []).append(
            {"action": row["action"].strip(), "x": float(row["x"]), "y": float(row["y"]),
             "r": float(row["r"]) if row.get("r", "").strip() else float("nan"),
             "reason": row.get("reason", "").strip()})
    return out


def contacts(name: str, disks: list[dict], region=None) -> list[dict]:
    folder = TRUTH / name
    cand = F.pair_candidates(disks, GAP_FRAC, region)
    cand += F.wall_candidates(disks, walls(name), GAP_FRAC, region)
    calls = {}
    cpath = folder / "contact_calls.csv"
    if cpath.is_file():
        lines = [ln for ln in cpath.read_text().splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
        for row in csv.DictReader(lines):
            calls[(int(row["i"]), int(row["j"]))] = row
    rows, missing = [], []
    for i, j, gap in cand:
        c = calls.get((i, j))
        if c is None:
            missing.append((i, j))
        rows.append({"i": i, "j": j, "gap_px": round(gap, 2),
                     "touching": c["touching"].strip() if c else "",
                     "loaded": c["loaded"].strip() if c else "",
                     "note": c.get("note", "").strip() if c else ""})
    extra = set(calls) - {(i, j) for i, j, _ in cand}
    if missing:
        print(f"  {name}: {len(missing)} candidate pairs without a call, e.g. {missing[:5]}")
    if extra:
        print(f"  {name}: calls for pairs that are not candidates: {sorted(extra)[:10]}")
    return rows


CONTACT_COLS = ["i", "j", "touching", "loaded", "gap_px", "note"]


def build_set(name: str, real: Path):
    folder = TRUTH / name
    folder.mkdir(parents=True, exist_ok=True)
    if name == "bar-descent":
        by_frame = read_bar_edits(folder)
        all_rows, prior = [], None
        for fr in FRAMES[name]:
            num = int(Path(fr).stem.split("_")[1])
            img = load(real / fr)
            rows, log, _, _ = disks_for_frame(name, img, by_frame.get(num, []), prior)
            for r in rows:
                r["frame"] = num
            if num not in BAR_UNTABLED:
                all_rows += rows
            prior = rows
            print(f"{fr}: {len(rows)} disks; edits: {len(log)}")
            for ln in log:
                print("   ", ln)
        write_csv(folder / "disks.csv", all_rows, ["frame", *DISK_COLS])
        return
    img = load(real / FRAMES[name][0])
    rows, log, shape, _ = disks_for_frame(name, img, F.read_edits(folder / "edits.csv"))
    write_csv(folder / "disks.csv", rows, DISK_COLS)
    print(f"{FRAMES[name][0]}: {len(rows)} disks; edits: {len(log)}")
    for ln in log:
        print("   ", ln)
    region = None
    if name == "pegs-step09":
        # the JPEG is the same scene: the TIFF's rows 20..819
        jimg = load(real / PEGS_JPEG)
        jrows = []
        for d in rows:
            y = round(d["y"] + PEGS_JPEG_DY, 2)
            cut, vis = F.flags(d["x"], y, d["r"], jimg.shape[:2], None)
            jrows.append({**d, "y": y, "cut": cut, "visible": round(vis, 3)})
        write_csv(folder / "disks_jpeg.csv", jrows, DISK_COLS)
    if name == "incline-flow":
        crop = json.loads((folder / "crop.json").read_text())

        def region(d, c=crop):   # both disks' centres inside the crop
            return c["x0"] <= d["x"] < c["x1"] and c["y0"] <= d["y"] < c["y1"]
    if (folder / "walls.csv").is_file() or name != "bar-descent":
        rows_c = contacts(name, rows, region)
        write_csv(folder / "contacts.csv", rows_c, CONTACT_COLS)
        nt = sum(r["touching"] == "1" for r in rows_c)
        nl = sum(r["loaded"] == "1" for r in rows_c)
        print(f"  contacts: {len(rows_c)} candidates, {nt} touching, {nl} loaded")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--set", action="append", choices=sorted(FRAMES))
    a = ap.parse_args(argv)
    for name in a.set or sorted(FRAMES):
        build_set(name, a.real)
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
