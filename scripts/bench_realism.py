"""Benchmark of photoelastic on the realism ladder (synthetic_images.realism): what each rung costs.

For every rung and seed (default 3; ``--quick`` 1): a jammed scene of ``--n`` (200) disks with a
0.5 N point load on the top-centre disk (5 % gaussian noise where the rung sets no noise) is
written as a scene folder; its frame is read back the way the CLI reads files (``list_frames`` +
``load_frame`` with the scene's own config.toml, ``photoelastic.pipeline.frame``) and analysed
by ``photoelastic.analyse_frame(frame, cfg, outputs=("disks", "contacts", "fabric"))``,
nothing else tuned. Against the truth:

- disks: recall and precision of a nearest-neighbour match within half a radius
  (``synthetic_images.truth.match_disks``); border-cut or occluded disks count when >= 50 %
  visible (``synthetic_images.visibility.findable``), less visible ones neither way;
  centre RMS (px) and radius bias (mean detected - true r, px) over matched findable disks;
- contacts: F1 of the valid detected contacts (disk pairs by the matched ids, wall contacts
  by wall id) against the truth contacts; contacts under 5 % of the mean truth contact force,
  and contacts of unfindable disks, count neither way;
- fabric: median relative error ||P_det - P_true||_F / ||P_true||_F over grains interior in
  the truth (regime not boundary or rattler; truth P from ``photoelastic.fabric_tensors`` on
  the truth disks and contacts), and the median error of the characteristic directions
  (deg, ``photoelastic.directions``; grains hyperbolic in both, the two lines paired best);
- time: detect + contacts (``FrameData.timings``) on a ~4 MP frame (~500 disks of r ~ 50 px)
  of the rung (``--quick``: ideal, lab and whitelight_lab only).

Targets (printed beside, pass/fail): recall/precision >= 0.99, centre RMS <= 0.25 px,
|radius bias| <= 0.3 px, contact F1 >= 0.95, P error <= 5 %, angle error <= 2 deg,
detect + contacts <= 0.4 s on 4 MP. photoelastic is measured as the tree holds it.

Run: .venv/bin/python scripts/bench_realism.py [--quick] [--seeds 3] [--rungs lab,jpeg]
     [--no-timing] [--figures docs/figures/realism] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.stages import analyse_frame
from photoelastic.theory.eigenform import directions
from photoelastic.theory.fabric import fabric_tensors
from synthetic_images import write_scene
from synthetic_images.realism import RUNGS, rung_scene
from synthetic_images.truth import match_disks, truth_disks
from synthetic_images.visibility import findable

LOAD = [{"disk": "top-centre", "fx": 0.0, "fy": 0.5}]
WEAK = 0.05               # contacts under this fraction of the mean force count neither way
TARGETS = {"recall": (">=", 0.99), "precision": (">=", 0.99), "centre_rms": ("<=", 0.25),
           "radius_bias": ("abs<=", 0.3), "contact_f1": (">=", 0.95), "p_err": ("<=", 0.05),
           "angle_err": ("<=", 2.0), "time_s": ("<=", 0.4)}
INTERIOR = (schema.HYPERBOLIC, schema.ELLIPTIC, schema.DEGENERATE)


def _ok(key, v):
    op, t = TARGETS[key]
    if v is None or not np.isfinite(v):
        return False
    return {">=": v >= t, "<=": v <= t, "abs<=": abs(v) <= t}[op]


def _read(folder: Path):
    cfg = load_config(folder / "config.toml")
    opts = dataclasses.asdict(cfg.input)
    return load_frame(list_frames(folder, **opts)[0], **opts), cfg


def _pairs(i, j):
    return {(min(a, b), max(a, b)) if b >= 0 else (a, b) for a, b in zip(i, j)}


def _score(sc, folder: Path, data) -> dict:
    t = truth_disks(folder)
    tc = pd.read_csv(folder / schema.TRUTH_DIR / schema.CONTACTS_FILE)
    det = data.disks
    find = findable(t["visible"].to_numpy())
    ti, di = match_disks(det, t[schema.X], t[schema.Y], t[schema.R])
    hit_f = find[ti]
    recall = float(hit_f.sum() / max(find.sum(), 1))
    n_counted = len(det) - int((~hit_f).sum())          # detections of unfindable disks: ignored
    precision = float(hit_f.sum() / max(n_counted, 1))
    tm, dm = ti[hit_f], di[hit_f]
    dx = det[schema.X].to_numpy()[dm] - t[schema.X].to_numpy()[tm]
    dy = det[schema.Y].to_numpy()[dm] - t[schema.Y].to_numpy()[tm]
    rms = float(np.sqrt(np.mean(dx ** 2 + dy ** 2))) if len(tm) else np.nan
    bias = float(np.mean(det[schema.R].to_numpy()[dm] - t[schema.R].to_numpy()[tm])) \
        if len(tm) else np.nan
    # contacts: detected ids -> truth ids
    to_t = {int(det[schema.ID].iloc[q]): int(t[schema.ID].iloc[k]) for k, q in zip(ti, di)}
    fmag = np.hypot(tc[schema.FX], tc[schema.FY]).to_numpy()
    ci, cj = tc[schema.I].to_numpy(int), tc[schema.J].to_numpy(int)
    unf = set(np.flatnonzero(~find).tolist())
    weak = (fmag < WEAK * fmag.mean()) if len(fmag) else np.zeros(0, bool)
    ignore = _pairs(ci[weak], cj[weak]) | {p for p in _pairs(ci, cj)
                                           if p[0] in unf or (p[1] >= 0 and p[1] in unf)}
    truth = _pairs(ci, cj) - ignore
    c = data.contacts
    v = c[c[schema.VALID].to_numpy(bool)] if c is not None and len(c) else c
    found = set()
    for a, b in zip(v[schema.I].to_numpy(int), v[schema.J].to_numpy(int)) if v is not None \
            else []:
        ta = to_t.get(int(a), -10 ** 9 - int(a))
        tb = int(b) if b < 0 else to_t.get(int(b), -10 ** 9 - int(b))
        found.add((min(ta, tb), max(ta, tb)) if tb >= 0 else (ta, tb))
    found -= ignore
    tp = len(found & truth)
    f1 = 2 * tp / max(len(found) + len(truth), 1)
    # fabric on the truth, and the detected one at the matched grains
    tcon = tc.copy()
    pt = fabric_tensors(t[[schema.ID, schema.X, schema.Y, schema.R]], tcon,
                        walls=list(sc.packing.walls) or None)
    pdet = data.fabric
    p_err, a_err = [], []
    if pdet is not None and len(pdet):
        drow = {int(i): k for k, i in enumerate(pdet[schema.ID].to_numpy())}
        for k, q in zip(tm, dm):
            if pt[schema.REGIME].iloc[k] not in INTERIOR:
                continue
            did = int(det[schema.ID].iloc[q])
            if did not in drow:
                continue
            a = pt[[schema.PXX, schema.PXY, schema.PYY]].iloc[k].to_numpy(float)
            b = pdet[[schema.PXX, schema.PXY, schema.PYY]].iloc[drow[did]].to_numpy(float)
            na = np.sqrt(a[0] ** 2 + 2 * a[1] ** 2 + a[2] ** 2)
            if not np.isfinite(b).all():
                p_err.append(np.inf)
                continue
            p_err.append(float(np.sqrt((b[0] - a[0]) ** 2 + 2 * (b[1] - a[1]) ** 2
                                       + (b[2] - a[2]) ** 2) / na))
            tp_, tm_, h1 = directions(*a)
            dp_, dm_, h2 = directions(*b)
            if h1 and h2:
                def ang(u, w):
                    return np.degrees(np.arccos(min(1.0, abs(float(np.dot(u, w))))))
                a_err.append(min(max(ang(tp_, dp_), ang(tm_, dm_)),
                                 max(ang(tp_, dm_), ang(tm_, dp_))))
    return {"recall": recall, "precision": precision, "centre_rms": rms, "radius_bias": bias,
            "contact_f1": f1, "p_err": float(np.median(p_err)) if p_err else np.nan,
            "angle_err": float(np.median(a_err)) if a_err else np.nan,
            "n_findable": int(find.sum()), "n_det": int(len(det))}


def _timing(name: str, tmp: Path) -> float:
    sc = rung_scene(name, n=500, seed=0, loads=[{"disk": "top-centre", "fx": 0.0, "fy": 2.0}],
                    radii=(47.5, 52.5), base={"noise": 0.05}, margin=5.0)
    folder = write_scene(sc, tmp / f"t_{name}")
    frame, cfg = _read(folder)
    data = analyse_frame(frame, cfg, outputs=("disks", "contacts"))
    return float(data.timings.get("detect", 0.0) + data.timings.get("contacts", 0.0)), \
        frame.particle.size / 1e6


def _figure(sc, path: Path, size: int = 200) -> None:
    img = sc.rendered.images["frame"]
    h, w = img.shape[:2]
    y0, x0 = max(0, h // 3 - size // 2), max(0, w // 2 - size // 2)
    if sc.options.occluders or "border_cut" in RUNGS[sc.params["realism"]["rung"]].scene:
        y0, x0 = max(0, int(0.62 * h) - size // 2), 0
    crop = img[y0:y0 + size, x0:x0 + size]
    if crop.dtype != np.uint8:
        crop = (crop.astype(np.float32) / 257).astype(np.uint8)
    if crop.ndim == 3:
        crop = crop[..., ::-1]
    if sc.options.layout == "single" and sc.options.polarity == "dark":
        crop = np.clip(crop.astype(np.float32) * 2.0, 0, 255).astype(np.uint8)  # shown x2
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), crop, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def _fmt(key, v):
    if v is None or not np.isfinite(v):
        return "n/a" if v is None or np.isnan(v) else "inf"
    return f"{v:.3f}" if key not in ("angle_err",) else f"{v:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed; timing on 3 rungs")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--rungs", default=",".join(RUNGS), help="comma-separated rung names")
    ap.add_argument("--no-timing", action="store_true")
    ap.add_argument("--figures", type=Path, default=None,
                    help="write a 200x200 px crop of each rung's first scene here")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    rungs = [r.strip() for r in args.rungs.split(",") if r.strip()]
    seeds = range(1, 2 if args.quick else args.seeds + 1)
    print(f"platform: {platform.platform()}; python {platform.python_version()}; cpu count "
          f"{os.cpu_count()}; numpy {np.__version__}; {datetime.date.today().isoformat()}; "
          f"load average {os.getloadavg() if hasattr(os, 'getloadavg') else 'n/a'}")
    print(f"scenes: jammed n={args.n}, 0.5 N top-centre load, seeds {list(seeds)}, noise 0.05 "
          "unless the rung sets it")
    keys = ["recall", "precision", "centre_rms", "radius_bias", "contact_f1", "p_err",
            "angle_err"]
    rows = {}
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        for name in rungs:
            res = []
            for s in seeds:
                sc = rung_scene(name, n=args.n, seed=s, loads=LOAD, base={"noise": 0.05})
                folder = write_scene(sc, tmp / f"{name}_{s}")
                if args.figures is not None and s == seeds[0]:
                    _figure(sc, args.figures / f"{name}.png")
                frame, cfg = _read(folder)
                try:
                    data = analyse_frame(frame, cfg, outputs=("disks", "contacts", "fabric"))
                    res.append(_score(sc, folder, data))
                except Exception as exc:          # a failing stage is a result too
                    print(f"  {name} seed {s}: {type(exc).__name__}: {exc}")
                    res.append({k: np.nan for k in keys})
            row = {k: float(np.nanmean([r[k] for r in res])) if any(np.isfinite(r[k])
                   for r in res) else np.nan for k in keys}
            if not args.no_timing and (not args.quick or name in ("ideal", "lab",
                                                                  "whitelight_lab")):
                t0 = time.perf_counter()
                row["time_s"], row["mp"] = _timing(name, tmp)
                row["timing_wall_s"] = time.perf_counter() - t0
            rows[name] = row
            print(f"  {name}: " + ", ".join(f"{k} {_fmt(k, row.get(k, np.nan))}"
                                            for k in keys + ["time_s"]), flush=True)
    head = ["rung", *keys, "time_s"]
    print("\n| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    tgt = {k: f"{TARGETS[k][0].replace('abs<=', 'abs <=')} {TARGETS[k][1]:g}" for k in TARGETS}
    print("| target | " + " | ".join(tgt[k] for k in head[1:]) + " |")
    for name, row in rows.items():
        cells = []
        for k in head[1:]:
            v = row.get(k)
            cells.append("-" if v is None else f"{_fmt(k, v)} {'ok' if _ok(k, v) else 'FAIL'}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    mp = {round(r["mp"], 2) for r in rows.values() if "mp" in r}
    if mp:
        print(f"\ntime_s: detect + contacts on a {', '.join(map(str, sorted(mp)))} MP frame "
              "(~500 disks, r ~ 50 px), one run")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
