#!/usr/bin/env python
"""Run time against error of the accuracy knobs that cost time, on seeded synthetic scenes.

Usage::

    python scripts/bench_time_error.py [--out /tmp/bench_te] [--seeds 3] [--n 150]
                                       [--noise 0.05] [--threads 1]

Each scene is a planted-chain jammed packing (``synthetic_images``, seeds 1..S, channels
layout, blur 1 px, gaussian noise ``--noise``) written to disk with its matching run config;
every setting runs ``pipeline.process_frame`` on it (all outputs, so every stage runs) and is
scored against the truth:

- centre / radius RMS (px) of detections matched to truth by nearest neighbour (< 0.5 r),
  and the detection F1;
- contact F1: valid detected contacts (disk pairs mapped to truth ids, wall contacts by
  wall id) against the truth contacts;
- P error: median ||P_det - P_true||_F / ||P_true||_F over grains interior in the truth
  (hyperbolic or elliptic), P_true from ``fabric_tensors`` on the truth disks and contacts;
- characteristic-angle error: median angle (deg) between the characteristic lines of
  P_det and P_true over grains hyperbolic in both (branch labels may swap: set distance);
- chain F1: grains of the observed chains against the planted chains' grains.

Times are the per-stage figures of ``frame.json`` (median over scenes); end to end is the
frame's total (load + stages + writing). The first run of a scene warms the calibration
cache of the pipeline and is discarded. ``downscale``: ``detect.downscale`` (detection on a
cv2.INTER_AREA-downscaled image, coordinates and radii mapped back; every other stage sees
the full-resolution image).

``near_front``: no other setting is more than 10 % faster (timing noise on a shared machine)
and at least as good in every error. ``--kind jammed`` runs jammed packings with a
top-centre load instead (uniform forces; no planted chains, so no chain error).

Writes ``--out``/time_error.csv, time_error.md, time_error.png (time vs error per metric,
Pareto front joined, default circled) and time_error.json (machine, versions, seeds).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import (
    directions,
    fabric_tensors,
    list_frames,
    load_config,
    pipeline,
    process_frame,
    schema,
)
from photoelastic.pipeline import config_from_dict, config_to_dict, machine, versions
from photoelastic.score import flatten
from synthetic_images import RenderOptions, make_scene, write_scene

log = logging.getLogger("bench_time_error")

# name -> config overrides
SETTINGS: dict[str, dict] = {
    "default": {},
    "no_refine": {"detect": {"refine": False}},
    "detect_on_fringe": {"detect": {"signal": "fringe"}},
    "downscale_0.5": {"detect": {"downscale": 0.5}},
    "downscale_0.5_no_refine": {"detect": {"refine": False, "downscale": 0.5}},
    "no_validation": {"contacts": {"validate": False}},
    "sobel": {"photo": {"stencil": "sobel"}},
    "smooth_step_0.1": {"trace": {"field": "smooth", "step": 0.1}},
    "smooth_step_0.25": {"trace": {"field": "smooth", "step": 0.25}},
    "smooth_step_0.5": {"trace": {"field": "smooth", "step": 0.5}},
    "ridge_chains": {"chains": {"method": "ridge"}},
}
ERRORS = ("centre_rms_px", "radius_rms_px", "contact_1mF1", "P_rel_err", "angle_err_deg",
          "chain_1mF1")
STAGES = ("load", *pipeline.plan(["all"]))
NEAR = 0.10             # relative time within which a setting counts as near the front


# ---------------------------------------------------------------------------------------
# the emulated knob
# ---------------------------------------------------------------------------------------

# ---------------------------------------------------------------------------------------
# errors against the truth
# ---------------------------------------------------------------------------------------

def _f1(tp: int, n_pred: int, n_true: int) -> float:
    return 2.0 * tp / (n_pred + n_true) if n_pred + n_true else float("nan")


def _line_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between undirected lines, degrees in [0, 90]."""
    c = np.abs(np.sum(a * b, axis=-1)) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))


def errors(out: Path, truth_disks: pd.DataFrame, truth_contacts: pd.DataFrame, walls,
           truth_fabric: pd.DataFrame) -> dict:
    """Error figures of one frame's outputs against the scene truth (see module docstring)."""
    det = pd.read_csv(out / schema.DISKS_FILE)
    res = {k: float("nan") for k in ERRORS}
    res["detect_F1"] = 0.0
    if not len(det):
        return res
    tr = truth_disks[schema.R].to_numpy()
    dist, k = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(
        truth_disks[[schema.X, schema.Y]].to_numpy())
    ok = dist < 0.5 * tr
    # one detection per truth disk: a detection claimed twice counts once
    k_ok = k[ok]
    tp = len(np.unique(k_ok))
    res["detect_F1"] = _f1(tp, len(det), len(truth_disks))
    res["centre_rms_px"] = float(np.sqrt(np.mean(dist[ok] ** 2)))
    res["radius_rms_px"] = float(np.sqrt(np.mean((det[schema.R].to_numpy()[k_ok] - tr[ok]) ** 2)))
    det_to_truth = {int(det[schema.ID].iat[kk]): int(truth_disks[schema.ID].iat[t])
                    for t, kk in zip(np.flatnonzero(ok), k_ok)}

    con = pd.read_csv(out / schema.CONTACTS_FILE)
    if schema.VALID in con:
        con = con[con[schema.VALID].astype(bool)]

    def pairs(c, mapping=None):
        s = set()
        for i, j in zip(c[schema.I].to_numpy(int), c[schema.J].to_numpy(int)):
            if mapping is not None:
                i = mapping.get(i)
                j = j if j < 0 else mapping.get(j)
                if i is None or j is None:
                    s.add(("unmatched", len(s)))
                    continue
            s.add((min(i, j), max(i, j)) if j >= 0 else (i, j))
        return s

    pt, pd_ = pairs(truth_contacts), pairs(con, det_to_truth)
    res["contact_1mF1"] = 1.0 - _f1(len(pt & pd_), len(pd_), len(pt))

    fab = pd.read_csv(out / schema.FABRIC_FILE).set_index(schema.ID)
    tf = truth_fabric.set_index(schema.ID)
    interior = tf[schema.REGIME].isin([schema.HYPERBOLIC, schema.ELLIPTIC])
    rows = [(t, d) for d, t in det_to_truth.items() if interior.get(t, False) and d in fab.index]
    if rows:
        cols = [schema.PXX, schema.PXY, schema.PYY]
        Pt = tf.loc[[t for t, _ in rows], cols].to_numpy(float)
        Pd = fab.loc[[d for _, d in rows], cols].to_numpy(float)

        def fro(P):
            return np.sqrt(P[:, 0] ** 2 + 2 * P[:, 1] ** 2 + P[:, 2] ** 2)

        fin = np.isfinite(Pd).all(axis=1)
        # a grain the detection left without P counts as a 100 % error
        rel = np.where(fin, fro(np.nan_to_num(Pd) - Pt) / fro(Pt), 1.0)
        res["P_rel_err"] = float(np.median(rel))
        a_t, b_t, h_t = directions(Pt[:, 0], Pt[:, 1], Pt[:, 2])
        a_d, b_d, h_d = directions(*np.nan_to_num(Pd).T)
        both = h_t & h_d & fin
        if both.any():
            same = np.maximum(_line_angle(a_t[both], a_d[both]), _line_angle(b_t[both], b_d[both]))
            swap = np.maximum(_line_angle(a_t[both], b_d[both]), _line_angle(b_t[both], a_d[both]))
            res["angle_err_deg"] = float(np.median(np.minimum(same, swap)))

    chain = truth_disks.get("chain", pd.Series(-1, index=truth_disks.index))
    truth_chain = set(truth_disks.loc[chain >= 0, schema.ID].astype(int))
    ch_file = out / schema.CHAINS_FILE
    obs = set()
    if ch_file.exists():
        ch = pd.read_csv(ch_file)
        obs = {det_to_truth.get(int(d), -1 - n) for n, d in enumerate(ch[schema.DISK]) if d >= 0}
    if truth_chain:
        res["chain_1mF1"] = 1.0 - _f1(len(obs & truth_chain), len(obs), len(truth_chain))
    score = out / schema.SCORE_FILE
    if score.exists():
        s = json.loads(score.read_text())
        res["score_f1_w1"] = flatten(s).get("f1_w1", float("nan"))
    return res


# ---------------------------------------------------------------------------------------
# scenes and runs
# ---------------------------------------------------------------------------------------

def build_scene(folder: Path, seed: int, n: int, noise: float, kind: str = "planted"):
    loads = [{"disk": "top-centre", "fx": 0.0, "fy": 0.5}] if kind == "jammed" else None
    sc = make_scene(kind, n=n, radii=(20.0, 28.0), loads=loads,
                    render=RenderOptions(layout="channels", noise=noise, blur_sigma=1.0), rng=seed)
    write_scene(sc, folder)
    pk = sc.packing
    truth_fab = fabric_tensors(pk.disks, pk.contacts, walls=pk.walls)
    return pk, truth_fab


def config_for(base_cfg, overrides: dict):
    d = config_to_dict(base_cfg)
    for sec, vals in overrides.items():
        d[sec].update(vals)
    if d["trace"]["field"] == "smooth" and not d["fabric"]["smooth"]:
        d["fabric"]["smooth"] = 2.0   # the tracer's own fallback width, made explicit
    d["output"]["outputs"] = ["all"]
    return config_from_dict(d)


def run_setting(ref, cfg, out_dir: Path) -> tuple[dict, Path]:
    t0 = time.perf_counter()
    res = process_frame(ref, cfg, out_dir)
    total = time.perf_counter() - t0
    folder = out_dir / ref.name
    info = json.loads((folder / schema.FRAME_FILE).read_text())
    if res.row["status"] != schema.STATUS_OK:
        raise RuntimeError(f"{ref.path}: {res.row['error']}")
    t = {f"t_{s}": info["timings"].get(s, float("nan")) for s in STAGES}
    t["t_total"] = total
    return t, folder


def pareto(times: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Mask of the points no other point beats in both time and error (lower is better)."""
    keep = np.ones(len(times), bool)
    for a in range(len(times)):
        if not np.isfinite(err[a]):
            keep[a] = False
            continue
        better = (times <= times[a]) & (err <= err[a]) & ((times < times[a]) | (err < err[a]))
        keep[a] = not better.any()
    return keep


# ---------------------------------------------------------------------------------------
# the plot (cv2: matplotlib is not a dependency)
# ---------------------------------------------------------------------------------------

def plot(table: pd.DataFrame, path: Path) -> None:
    pw, ph, m = 420, 320, 50
    ncol = 3
    nrow = int(np.ceil(len(ERRORS) / ncol))
    img = np.full((nrow * ph, ncol * pw, 3), 255, np.uint8)
    t = table["t_total"].to_numpy()
    tlo, thi = t.min() * 0.95, t.max() * 1.05
    font = cv2.FONT_HERSHEY_SIMPLEX
    for n, col in enumerate(ERRORS):
        ox, oy = (n % ncol) * pw, (n // ncol) * ph
        e = table[col].to_numpy(float)
        fin = np.isfinite(e)
        cv2.putText(img, col, (ox + m, oy + 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        x0, y0, x1, y1 = ox + m, oy + ph - m, ox + pw - 15, oy + 30
        cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
        if not fin.any():
            continue
        elo, ehi = 0.0, float(np.nanmax(e)) * 1.1 or 1.0

        def xy(tt, ee, x0=x0, y0=y0, x1=x1, y1=y1, elo=elo, ehi=ehi):
            return (int(x0 + (tt - tlo) / (thi - tlo) * (x1 - x0)),
                    int(y0 - (ee - elo) / (ehi - elo) * (y0 - y1)))

        for v, label in ((tlo, f"{tlo:.2f}s"), (thi, f"{thi:.2f}s")):
            cv2.putText(img, label, (xy(v, 0)[0] - 15, y0 + 15), font, 0.35, (0, 0, 0), 1,
                        cv2.LINE_AA)
        cv2.putText(img, f"{ehi:.3g}", (ox + 2, y1 + 10), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, "0", (ox + 30, y0), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
        front = pareto(t, e)
        order = np.argsort(t[front])
        pts = [xy(a, b) for a, b in zip(t[front][order], e[front][order])]
        for p, q in zip(pts, pts[1:]):
            cv2.line(img, p, q, (0, 160, 0), 2, cv2.LINE_AA)
        for k in np.flatnonzero(fin):
            p = xy(t[k], e[k])
            colour = (0, 160, 0) if front[k] else (200, 80, 0)
            cv2.circle(img, p, 4, colour, -1, cv2.LINE_AA)
            if table.index[k] == "default":
                cv2.circle(img, p, 9, (0, 0, 220), 2, cv2.LINE_AA)
            cv2.putText(img, str(k), (p[0] + 5, p[1] - 4), font, 0.33, (60, 60, 60), 1,
                        cv2.LINE_AA)
    # legend: index -> setting
    leg = np.full((18 * (len(table) + 1), img.shape[1], 3), 255, np.uint8)
    for k, name in enumerate(table.index):
        cv2.putText(leg, f"{k}: {name}", (10 + (k % 3) * pw, 15 + 18 * (k // 3)), font, 0.45,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(leg, "x: end-to-end s/frame; green = Pareto front; red ring = default",
                (10, leg.shape[0] - 5), font, 0.45, (0, 0, 220), 1, cv2.LINE_AA)
    out = np.vstack([img, leg])
    cv2.imwrite(str(path), out)


def markdown(df: pd.DataFrame) -> str:
    cols = [str(c) for c in df.columns]
    lines = ["| setting | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name, row in df.iterrows():
        lines.append(f"| {name} | " + " | ".join(
            f"{v:.4g}" if isinstance(v, (float, np.floating)) else str(v) for v in row) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_time_error"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--n", type=int, default=150)
    ap.add_argument("--noise", type=float, default=0.05)
    ap.add_argument("--kind", choices=("planted", "jammed"), default="planted")
    ap.add_argument("--repeat", type=int, default=2, help="runs per setting and scene (min time)")
    ap.add_argument("--threads", type=int, default=1, help="cv2 threads (1: one-core figures)")
    ap.add_argument("--only", nargs="*", default=None, help="subset of settings")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("photoelastic").setLevel(logging.ERROR)
    cv2.setNumThreads(a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    names = a.only or list(SETTINGS)
    rows = []
    t_start = time.perf_counter()
    seeds: list[int] = []
    seed = 0
    while len(seeds) < a.seeds:
        seed += 1
        folder = a.out / f"scene_{seed}"
        pk, truth_fab = build_scene(folder, seed, a.n, a.noise, a.kind)
        planted = (pk.disks.get("chain", -1) >= 0).any()
        if not len(pk.contacts) or (a.kind == "planted" and not planted):
            # a scene the generator could not plant chains in has nothing to score
            log.warning("seed %d: generator made no contacts/chains, skipped", seed)
            continue
        seeds.append(seed)
        base = load_config(folder / "config.toml")
        ref = list_frames([str(folder / "frame_0000.png")], layout=base.input.layout)[0]
        run_setting(ref, config_for(base, {}), a.out / "warm")   # calibration cache
        for name in names:
            over = SETTINGS[name]
            runs = [run_setting(ref, config_for(base, over), a.out / name / str(seed))
                    for _ in range(a.repeat)]
            res_dir = runs[0][1]
            # the fastest of the repeats: the machine is shared, slow outliers are other jobs
            t = {k: min(r[0][k] for r in runs) for k in runs[0][0]}
            e = errors(res_dir, pk.disks, pk.contacts, pk.walls, truth_fab)
            rows.append({"setting": name, "seed": seed, **t, **e})
            log.info("seed %d %-24s %.2fs  centre %.3f px  contact 1-F1 %.3f  P %.3f  "
                     "angle %.2f deg  chain 1-F1 %.3f", seed, name, t["t_total"],
                     e["centre_rms_px"], e["contact_1mF1"], e["P_rel_err"], e["angle_err_deg"],
                     e["chain_1mF1"])
    raw = pd.DataFrame(rows)
    raw.to_csv(a.out / "time_error_raw.csv", index=False)
    med = raw.drop(columns="seed").groupby("setting", sort=False).median()
    t = med["t_total"].to_numpy()
    med["pareto"] = [",".join(c.replace("_px", "").replace("_deg", "")
                              for c in ERRORS if pareto(t, med[c].to_numpy(float))[k]) or "-"
                     for k in range(len(med))]
    # a setting dominated in every metric at once is off the joint front
    errs = med[list(ERRORS)].to_numpy(float)
    allobj = np.column_stack([t, np.nan_to_num(errs, nan=np.inf)])
    med["joint_front"] = [not any((allobj[o] <= allobj[k]).all() and (allobj[o] < allobj[k]).any()
                                  for o in range(len(med)) if o != k) for k in range(len(med))]
    # timing noise on a shared machine is ~10 %: "near" = no setting is more than 10 % faster
    # and at least as good in every error
    med["near_front"] = [not any(t[o] * (1 + NEAR) < t[k] and (allobj[o, 1:] <= allobj[k, 1:]).all()
                                 for o in range(len(med)) if o != k) for k in range(len(med))]
    med.to_csv(a.out / "time_error.csv")
    show = ["t_total", "t_detect", "t_contacts", "t_photo", "t_fabric", "t_trace", "t_chains",
            "t_score", "detect_F1", *ERRORS, "joint_front", "near_front", "pareto"]
    md = markdown(med[show])
    (a.out / "time_error.md").write_text(md + "\n", encoding="utf-8")
    plot(med, a.out / "time_error.png")
    meta = {"machine": machine(), "versions": versions(), "seeds": seeds, "kind": a.kind,
            "repeat": a.repeat, "n": a.n, "noise": a.noise, "cv2_threads": a.threads, "settings":
            {k: {"overrides": v} for k, v in SETTINGS.items()
             if k in names},
            "scene": f"{a.kind}, radii (20, 28) px, channels layout, blur 1 px",
            "seconds": round(time.perf_counter() - t_start, 1)}
    (a.out / "time_error.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
    print(md)
    print(json.dumps(meta["machine"]), json.dumps(meta["versions"]))
    print(f"wrote {a.out}/time_error.{{csv,md,png,json}} in {meta['seconds']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
