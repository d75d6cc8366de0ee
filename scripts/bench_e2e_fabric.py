#!/usr/bin/env python
"""End to end accuracy of the fabric field: P and characteristic directions from DETECTED disks
and contacts against P from the ground-truth geometry, on seeded synthetic jammed scenes.

Usage: python scripts/bench_e2e_fabric.py [--seeds 5] [--n 200] [--noise 0.05 0.2]

Per scene: render -> detect.disks -> contacts.find_contacts (validated) -> fabric_tensors, and
the same fabric_tensors on the truth disks + truth contacts. Detected grains are matched to truth
grains by nearest neighbour (within 0.5 r). Over interior grains (truth regime hyperbolic or
elliptic, i.e. not boundary/rattler/degenerate) it reports the median relative error
||P_det - P_true||_F / ||P_true||_F, and over grains hyperbolic in both the median angle error of
the characteristic directions (both branches, as undirected lines). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

from photoelastic import (
    detect_disks,
    directions,
    fabric_tensors,
    find_contacts,
    schema,
    valid_only,
)
from synthetic_images import scenes

render_mod = importlib.import_module("synthetic_images.render")


def _line_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between undirected lines, degrees in [0, 90]."""
    c = np.abs(np.sum(a * b, axis=-1)) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(c, 0, 1)))


def one_scene(seed: int, n: int, noise: float) -> dict:
    opts = render_mod.RenderOptions(layout="channels", noise=noise, blur_sigma=1.0)
    sc = scenes.make_scene("jammed", n=n, radii=(20.0, 28.0), render=opts, rng=seed)
    pk = sc.packing
    truth = fabric_tensors(pk.disks, pk.contacts, walls=pk.walls)
    t0 = time.perf_counter()
    det = detect_disks(sc.rendered.particle, radius_range=(18.0, 31.0))
    con = valid_only(find_contacts(det, sc.rendered.fringe, walls=pk.walls))
    fab = fabric_tensors(det, con, walls=pk.walls)
    secs = time.perf_counter() - t0
    tx = pk.disks[[schema.X, schema.Y]].to_numpy()
    dx = det[[schema.X, schema.Y]].to_numpy()
    d, k = cKDTree(dx).query(tx)
    ok = d < 0.5 * pk.disks[schema.R].to_numpy()
    interior = truth[schema.REGIME].isin([schema.HYPERBOLIC, schema.ELLIPTIC]).to_numpy()
    sel = ok & interior
    Pt = truth[[schema.PXX, schema.PXY, schema.PYY]].to_numpy()[sel]
    Pd = fab.set_index(schema.ID).loc[det[schema.ID].to_numpy()[k[sel]],
                                      [schema.PXX, schema.PXY, schema.PYY]].to_numpy()

    def fro(P):
        return np.sqrt(P[:, 0] ** 2 + 2 * P[:, 1] ** 2 + P[:, 2] ** 2)

    fin = np.isfinite(Pd).all(axis=1)
    rel = fro(Pd[fin] - Pt[fin]) / fro(Pt[fin])
    tp_t, tm_t, h_t = directions(Pt[:, 0], Pt[:, 1], Pt[:, 2])
    tp_d, tm_d, h_d = directions(Pd[:, 0], Pd[:, 1], Pd[:, 2])
    both = h_t & h_d
    # branch labels can swap under small perturbations near degeneracy: compare as a set
    same = np.maximum(_line_angle(tp_t[both], tp_d[both]), _line_angle(tm_t[both], tm_d[both]))
    swap = np.maximum(_line_angle(tp_t[both], tm_d[both]), _line_angle(tm_t[both], tp_d[both]))
    ang = np.minimum(same, swap)
    return {"seed": seed, "noise": noise, "grains": int(sel.sum()),
            "missing_P": int((~fin).sum()), "median_rel_err": float(np.median(rel)),
            "frac_rel_err_lt_5pct": float(np.mean(rel < 0.05)),
            "median_angle_err_deg": float(np.median(ang)) if ang.size else float("nan"),
            "p90_angle_err_deg": float(np.percentile(ang, 90)) if ang.size else float("nan"),
            "seconds_detect_to_fabric": secs}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.05, 0.2])
    a = ap.parse_args(argv)
    import cv2
    cv2.setNumThreads(1)
    print(f"machine: {platform.platform()}, {os.cpu_count()} cpus, numpy {np.__version__}, "
          f"opencv {cv2.__version__}")
    rows = [one_scene(s, a.n, nz) for nz in a.noise for s in range(1, a.seeds + 1)]
    cols = list(rows[0])
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                for v in r.values()) + " |")
    for nz in a.noise:
        sub = [r for r in rows if r["noise"] == nz]
        print(f"noise {nz}: median over scenes of median rel err "
              f"{np.median([r['median_rel_err'] for r in sub]):.4f}, of median angle err "
              f"{np.median([r['median_angle_err_deg'] for r in sub]):.3f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
