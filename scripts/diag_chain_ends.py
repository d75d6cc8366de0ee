#!/usr/bin/env python
"""Where extracted chains stop on the planted bench: can any signal tell the planted chain's
next grain from the other candidates?

Usage: python scripts/diag_chain_ends.py [--seeds 70] [--first-seed 1] [--work DIR]

Per seed and rotation (0: chains along the prediction; 40: the load control) the planted
scene of ``scripts/bench_planted.py`` runs through the pipeline (outputs kept in ``--work``,
reused when present). The default ``chains.observed_chains`` is applied to the outputs; each
extracted chain of >= 3 grains is matched to the planted chain it shares most grains with
(``truth.planted_chains``). At the grain where it stopped, every strong neighbour within the
45 deg cone not already in the chain is a candidate: "next" if it is the planted chain's
next grain, "other" if not. Per candidate:

* ``force``: its G^2 r^2 over the median of the chain's grains after the load disk;
* ``turn``: degrees between the link to it and the chain's last link;
* ``contact``: the contact's probe G^2 (contacts.csv g2) over the median of the chain's links;
* ``inverted``: the normal force of its contact from a network inversion (a bounded least
  squares over every valid contact: each disk balanced, with the load along its direction,
  weight 3, and each disk's contact forces summing to twice its G^2 r^2, scaled by the
  frame's largest) over the median of the chain's links after the first;
* ``out_in``: the stopping grain's own probe G^2 at the contact towards the candidate over
  its probe at the incoming link (a grain passing the chain on reads ~1).

Prints the machine, then per group the count and the 10/25/50/75/90 % quantiles of each
signal. A rule that tells the groups apart would show them apart here.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import platform
import sys
from pathlib import Path

import bench_planted  # a sibling script: scripts/ is on sys.path when run as a script
import numpy as np
import pandas as pd
from scipy.optimize import lsq_linear

from photoelastic import chains, list_frames, load_config, load_frame, photo, schema
from synthetic_images.truth import planted_chains

CONE = np.cos(np.radians(45.0))
BALANCE_WEIGHT = 3.0
SIGNALS = ("force", "turn", "contact", "inverted", "out_in")


def inverted_forces(det: pd.DataFrame, vc: pd.DataFrame, loads: pd.DataFrame) -> dict:
    """{(i, j): normal force} of every valid disk-disk contact (both orders), in units of the
    frame's largest G^2 r^2."""
    pos = {int(d): k for k, d in enumerate(det[schema.ID])}
    xy = det[[schema.X, schema.Y]].to_numpy(float)
    proxy = np.nan_to_num((det[schema.G2] * det[schema.R] ** 2).to_numpy(float))
    n, m = len(det), len(vc)
    a = np.zeros((3 * n, m + 1))
    b = np.zeros(3 * n)
    for c, (i, j, x, y) in enumerate(zip(vc[schema.I], vc[schema.J], vc[schema.X], vc[schema.Y])):
        for d in ((i,) if j < 0 else (i, j)):
            u = np.array([x, y]) - xy[pos[d]]
            u /= np.hypot(*u)
            a[2 * pos[d]:2 * pos[d] + 2, c] -= u * BALANCE_WEIGHT  # a contact pushes d away
            a[2 * n + pos[d], c] += 1.0
    ld = loads.iloc[0]
    L = pos[int(ld[schema.DISK])]
    d0 = np.array([ld[schema.FX], ld[schema.FY]], float)
    a[2 * L:2 * L + 2, m] += d0 / np.hypot(*d0) * BALANCE_WEIGHT
    a[2 * n + L, m] += 1.0
    b[2 * n:] = 2.0 * proxy / proxy.max()
    f = lsq_linear(a, b, bounds=(0.0, np.inf)).x[:m]
    out = {}
    for c, (i, j) in enumerate(zip(vc[schema.I], vc[schema.J])):
        if j >= 0:
            out[int(i), int(j)] = out[int(j), int(i)] = float(f[c])
    return out


def frame_rows(work: Path, seed: int, rotate: float) -> list[dict]:
    od = work / f"out_{seed}_{rotate:g}"
    od = next(od.iterdir()) if od.is_dir() else None
    if od is None or not (od / schema.CURVES_FILE).exists():
        return []
    scene = work / f"scene_{seed}_{rotate:g}"
    cfg = load_config(scene / "config.toml")
    det, vc, loads, _, _ = bench_planted.stage_inputs(od, cfg)
    if loads is None or not len(loads):
        return []
    ext = chains.observed_chains(det, vc, loads)
    packing = bench_planted.planted_scene(seed, rotate=rotate, straight="load").packing
    truth = [list(t.sort_values(schema.ORDER)[schema.DISK])
             for _, t in planted_chains(packing, det).groupby(schema.CHAIN)]
    frame = load_frame(list_frames([str(scene)], layout=cfg.input.layout)[0],
                       **dataclasses.asdict(cfg.input))
    g2map = photo.g2_map(frame.fringe, stencil=cfg.photo.stencil)
    inv = inverted_forces(det, vc, loads)
    g = det.set_index(schema.ID)
    proxy = g[schema.G2] * g[schema.R] ** 2
    strong = set(g.index[g[schema.G2] > g[schema.G2].mean()])
    probe, nbrs, point = {}, {}, {}
    for i, j, x, y, v in zip(vc[schema.I], vc[schema.J], vc[schema.X], vc[schema.Y],
                             vc[schema.G2]):
        if j >= 0:
            probe[i, j] = probe[j, i] = v
            point[i, j] = point[j, i] = (x, y)
            nbrs.setdefault(i, []).append(j)
            nbrs.setdefault(j, []).append(i)

    def side(d, other):
        x, y = point[d, other]
        rad = 0.2 * min(g.at[d, schema.R], g.at[other, schema.R])
        return float(photo.probe_g2(g2map, np.array([g.at[d, schema.X]]),
                                    np.array([g.at[d, schema.Y]]), np.array([x]),
                                    np.array([y]), np.array([rad]))[0])

    def xy(d):
        return g.loc[d, [schema.X, schema.Y]].to_numpy(float)

    rows = []
    for _, e in ext.groupby(schema.CHAIN):
        path = [int(v) for v in e.sort_values(schema.ORDER)[schema.DISK]]
        if len(path) < 3 or not truth:
            continue
        best = max(truth, key=lambda t: len(set(t) & set(path)) / len(set(t) | set(path)))
        links = list(zip(path[:-1], path[1:]))
        med_force = float(np.median(proxy.loc[path[1:]]))
        med_contact = float(np.median([probe[lk] for lk in links]))
        med_inv = float(np.median([inv[lk] for lk in links[1:]]))
        cur, back = path[-1], path[-2]
        dirn = xy(cur) - xy(back)
        dirn /= np.hypot(*dirn)
        nxt = best[best.index(cur) + 1] if cur in best[:-1] else None
        s_in = side(cur, back)
        for cand in nbrs.get(cur, []):
            if cand in path or cand not in strong:
                continue
            u = xy(cand) - xy(cur)
            u /= np.hypot(*u)
            if u @ dirn < CONE:
                continue
            rows.append({"seed": seed, "rotate": rotate,
                         "group": "next" if cand == nxt else "other",
                         "force": float(proxy.loc[cand]) / med_force,
                         "turn": float(np.degrees(np.arccos(np.clip(u @ dirn, -1, 1)))),
                         "contact": probe[cur, cand] / med_contact,
                         "inverted": inv[cur, cand] / med_inv,
                         "out_in": side(cur, cand) / s_in if s_in > 0 else np.nan})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=70)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--work", type=Path, required=True,
                    help="folder for the scenes and pipeline outputs (reused when present)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print(f"machine: {platform.platform()}, python {platform.python_version()}, "
          f"numpy {np.__version__}")
    rows = []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        for rotate in (0.0, 40.0):
            work = a.work / f"w{seed}_{rotate:g}"
            if not (work / f"out_{seed}_{rotate:g}").is_dir():
                work.mkdir(parents=True, exist_ok=True)
                bench_planted.run_scene(seed, rotate=rotate, work=work, straight="load")
            rows += frame_rows(work, seed, rotate)
    df = pd.DataFrame(rows, columns=["seed", "rotate", "group", *SIGNALS])
    q = [0.1, 0.25, 0.5, 0.75, 0.9]
    for name, grp in df.groupby("group"):
        print(f"{name}: {len(grp)} candidates")
        for sig in SIGNALS:
            vals = grp[sig].dropna().quantile(q).to_numpy()
            print(f"  {sig:9s} 10/25/50/75/90 %: " + " / ".join(f"{v:.2f}" for v in vals))
    print(json.dumps({"frames": int(df.groupby(["seed", "rotate"]).ngroups) if len(df) else 0}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
