"""Score a pipeline run against the real-frame truth tables (tests/e2e/test_real_truth.py and
scripts/bench_real.py use it).

Disks: nearest-neighbour match within half the truth radius, one-to-one; recall over truth disks
>= 50 % visible, precision over detected disks whose match (if any) is >= 50 % visible (a detection
matching a mostly hidden truth disk counts neither way). Contacts: a detected valid contact is a
true positive when its pair is tabled touching and loaded, a false positive when tabled not
touching or not a candidate at all (disk-disk pairs both inside the tabled region); touching but
unloaded pairs count neither way. Recall = detected loaded pairs / tabled loaded pairs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.runner import run

ROOT = Path(__file__).resolve().parents[2]
TRUTH = ROOT / "tests" / "data" / "real"
EXAMPLES = ROOT / "docs" / "examples"

# (case, truth set, frame file, example config, frame number in disks.csv or None, truth table)
CASES = [
    ("pegs-tif", "pegs-step09", "pegs-step09/pegs2-Step09-0001.tif", None, "disks.csv"),
    ("pegs-jpg", "pegs-step09", "pegs-step09/pegs-Step09-0001.jpg", None, "disks_jpeg.csv"),
    ("incline-flow", "incline-flow", "incline-flow/Rawimg.tif", None, "disks.csv"),
    ("brightfield-box", "brightfield-box", "brightfield-box/image.jpg", None, "disks.csv"),
    ("bar-150", "bar-descent", "bar-descent/frame_150.jpg", 150, "disks.csv"),
    ("bar-162", "bar-descent", "bar-descent/frame_162.jpg", 162, "disks.csv"),
    ("bar-174", "bar-descent", "bar-descent/frame_174.jpg", 174, "disks.csv"),
]


def truth_disks(set_name: str, table: str, frame: int | None) -> pd.DataFrame:
    d = pd.read_csv(TRUTH / set_name / table)
    if frame is not None:
        d = d[d.frame == frame].reset_index(drop=True)
    return d


def run_pipeline(real: Path, set_name: str, frame_file: str, out: Path):
    cfg = load_config(EXAMPLES / f"{set_name}.toml")
    res = run([str(real / frame_file)], cfg, out, write_report=False)
    name = res.rows[0]["frame"]
    folder = out / name
    info = json.loads((folder / schema.FRAME_FILE).read_text())
    disks = pd.read_csv(folder / schema.DISKS_FILE)
    cpath = folder / schema.CONTACTS_FILE
    contacts = pd.read_csv(cpath) if cpath.is_file() else None
    return info, disks, contacts


def match(truth: pd.DataFrame, det: pd.DataFrame) -> dict[int, int]:
    """Truth row -> detected row, greedy nearest first, within half the truth radius."""
    if not len(truth) or not len(det):
        return {}
    d = np.hypot(truth.x.values[:, None] - det.x.values[None, :],
                 truth.y.values[:, None] - det.y.values[None, :])
    pairs = sorted((d[i, j], i, j) for i, j in zip(*np.nonzero(d <= 0.5 * truth.r.values[:, None])))
    out, used = {}, set()
    for _, i, j in pairs:
        if i not in out and j not in used:
            out[int(i)] = int(j)
            used.add(j)
    return out


def disk_scores(truth: pd.DataFrame, det: pd.DataFrame) -> dict:
    m = match(truth, det)
    vis = truth.visible.values >= 0.5
    inv = {j: i for i, j in m.items()}
    n_true = int(vis.sum())
    tp = sum(1 for i in m if vis[i])
    counted_det = [j for j in range(len(det)) if j not in inv or vis[inv[j]]]
    err = [float(np.hypot(truth.x[i] - det.x[j], truth.y[i] - det.y[j])) for i, j in m.items()
           if vis[i]]
    derr = [float(det.r[j] - truth.r[i]) for i, j in m.items() if vis[i]]
    return {"truth": n_true, "detected": len(det), "matched": tp,
            "recall": tp / max(n_true, 1), "precision": tp / max(len(counted_det), 1),
            "centre_err_median": float(np.median(err)) if err else float("nan"),
            "centre_err_p95": float(np.percentile(err, 95)) if err else float("nan"),
            "centre_err_max": float(np.max(err)) if err else float("nan"),
            "radius_bias_median": float(np.median(derr)) if derr else float("nan"),
            "radius_off_fraction": float(np.mean(np.abs(derr) > 1.5)) if derr else float("nan"),
            "match": m}


def contact_scores(truth: pd.DataFrame, det: pd.DataFrame, m: dict[int, int],
                   tcontacts: pd.DataFrame, region=None) -> dict:
    """region(truth_row) -> bool: which truth disks the contacts table covers (None: all)."""
    inv = {j: i for i, j in m.items()}
    call = {}
    for _, c in tcontacts.iterrows():
        call[(int(c.i), int(c.j))] = (int(c.touching), int(c.loaded))
    loaded = {k for k, v in call.items() if v == (1, 1)}
    valid = det[det[schema.VALID].astype(bool)] if len(det) else det
    tp, fp, found = 0, 0, set()
    for _, c in valid.iterrows():
        i = inv.get(int(c[schema.I]))
        if i is None:
            continue
        if int(c[schema.J]) < 0:
            key = (i, int(c[schema.J]))
        else:
            j = inv.get(int(c[schema.J]))
            if j is None:
                continue
            key = (min(i, j), max(i, j))
        covered = region is None or (region(truth.loc[key[0]]) and
                                     (key[1] < 0 or region(truth.loc[key[1]])))
        if not covered:
            continue
        v = call.get(key)
        if v == (1, 1):
            tp += 1
            found.add(key)
        elif v is None or v[0] == 0:
            fp += 1
    return {"loaded": len(loaded), "valid_detected": tp + fp, "tp": tp, "fp": fp,
            "recall": len(found) / max(len(loaded), 1), "precision": tp / max(tp + fp, 1)}


def crop_region(set_name: str):
    p = TRUTH / set_name / "crop.json"
    if not p.is_file():
        return None
    c = json.loads(p.read_text())
    return lambda d: c["x0"] <= d.x < c["x1"] and c["y0"] <= d.y < c["y1"]


def score_case(real: Path, case: tuple, out: Path) -> dict:
    key, set_name, frame_file, frame, table = case
    truth = truth_disks(set_name, table, frame)
    info, det, dcont = run_pipeline(real, set_name, frame_file, out)
    ds = disk_scores(truth, det)
    res = {"case": key, "status": info.get("status"),
           **{k: v for k, v in ds.items() if k != "match"}}
    cpath = TRUTH / set_name / "contacts.csv"
    if cpath.is_file() and dcont is not None and frame is None:
        tc = pd.read_csv(cpath)
        tc = tc[(tc.touching.astype(str) != "") & tc.touching.notna()]
        if len(tc):
            # pegs-jpg: disks_jpeg.csv has the same rows (ids) as disks.csv, shifted
            cs = contact_scores(truth, dcont, ds["match"], tc, crop_region(set_name))
            res.update({f"contact_{k}": v for k, v in cs.items()})
    return res
