#!/usr/bin/env python
"""The science figure on mechanical scenes: does the theory's prediction find the chains?

Scenes: the 60 configurations x 2 seeds of scripts/bench_physical_chains.py (friction mu in {0, 0.1,
0.3, 0.5, 1.0}, nearly isostatic or over-constrained, point or line load, closed box / gravity
/ free surface; ``synthetic_images.physical.physical_scene``, 200 disks, 5 % noise), each read
back as the CLI reads it and run through ``photoelastic.analyse_frame(frame, cfg,
outputs=("score",))`` with its own config.toml (the fabric, the predicted characteristics and
the observed chains from the DETECTED disks and contacts), nothing tuned.

Reports, over the scored scenes: the prediction's F1 at w = 1 d and its skill against each
null (straight, fixed30, random walk) and the best null, median and the fraction > 0; the
same split by coordination (mean z of the detected network, walls included: below / above the
median) and by the hyperbolic fraction of the grains the rays cross; and the angle at which
the observed chains leave each load against the predicted characteristic's
(``score.departures``), with its Pearson correlation. ``--figures DIR`` writes the scatter and
skill-against-z / -hyperbolic-fraction plots as SVG (``photoelastic.output.plots``).

Run: .venv/bin/python scripts/bench_physical_science.py [--n 200] [--seed 1] [--seeds 2]
     [--limit 60] [--figures docs/figures/physical] [--json out.json]
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import logging
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_physical_chains as bpc  # noqa: E402

from photoelastic.output.plots import scatter  # noqa: E402
from photoelastic.pipeline.stages import analyse_frame  # noqa: E402
from photoelastic.score import departure_agreement  # noqa: E402
from synthetic_images import write_scene  # noqa: E402
from synthetic_images.physical import physical_scene  # noqa: E402

NULLS = ("straight", "fixed30", "random_walk")


def _one(seed: int, kw: dict, tmp: Path) -> dict | None:
    base = kw.get("load_ratio", 5.0)
    for attempt in range(6):
        # as bench_physical_chains: two seeds at each load ratio, the ratio halved twice
        try:
            sc = physical_scene(seed + attempt, **{**kw, "load_ratio": base / 2 ** (attempt // 2)})
            break
        except ValueError:
            continue
    else:
        return None
    folder = write_scene(sc, tmp / f"s{seed}")
    frame, cfg = bpc._read(folder)
    data = analyse_frame(frame, cfg, outputs=("score",))
    s = data.score or {}
    rec: dict = {"seed": seed, **{k: kw.get(k) for k in ("mu", "load", "free_surface")},
                 "scored": bool(s.get("scored")), "reason": s.get("reason"),
                 "z_truth": sc.params.get("z"), "frac_hyperbolic": s.get("frac_hyperbolic")}
    if data.phase:    # the fabric stage's two-phase summary (theory.phase_map)
        rec["z_mean"] = data.phase.get("z_mean")
    if rec["scored"]:
        rec["f1"] = s["f1"].get("1")
        rec["skill"] = {k: s["skill"][k].get("1") for k in NULLS}
        rec["skill_best"] = s["skill_vs_best_null"].get("1")
        rec["departures"] = [(d["predicted_deg"], d["observed_deg"])
                             for d in s.get("departures", [])
                             if d["predicted_deg"] is not None and d["observed_deg"] is not None]
    return rec


def _stats(v) -> str:
    v = np.array([x for x in v if x is not None and np.isfinite(x)], float)
    if not len(v):
        return "n/a"
    return f"median {np.median(v):+.2f}, > 0 on {(v > 0).mean():.2f} (n = {len(v)})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--limit", type=int, default=60)
    ap.add_argument("--seeds", type=int, default=2, help="scenes (packings) per configuration")
    ap.add_argument("--figures", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {platform.platform()}, "
          f"{os.cpu_count()} cpus, python {platform.python_version()}, numpy {np.__version__}")
    configs = list(itertools.product(bpc.MUS, bpc.ZS, bpc.LOADS, bpc.BOUNDS))[:a.limit]
    recs = []
    with tempfile.TemporaryDirectory() as tmp:
        runs = [(k, rep, c) for k, c in enumerate(configs) for rep in range(a.seeds)]
        for k, rep, (mu, z, load, bound) in runs:
            kw = bpc._kwargs(mu, z, load, bound, a.n)
            rec = _one(a.seed + 1000 * k + 10 * rep, kw, Path(tmp))
            if rec is None:
                print(f"config {k} ({mu}, {z}, {load}, {bound}): no packing carried the load")
                continue
            rec.update(z_kind=z, bound=bound)
            recs.append(rec)
            print(f"{k:2d} mu {mu:<4} {z:4s} {load:5s} {bound:7s} z {rec.get('z_mean') or 0:.2f} "
                  f"scored {rec['scored']} f1 {rec.get('f1')} best-null skill "
                  f"{rec.get('skill_best')} ({rec.get('reason') or ''})", flush=True)
    scored = [r for r in recs if r["scored"]]
    print(f"\n{len(recs)} scenes, {len(scored)} scored")
    print(f"F1 at 1 d: {_stats([r['f1'] for r in scored])}")
    for k in NULLS:
        print(f"skill vs {k}: {_stats([r['skill'][k] for r in scored])}")
    print(f"skill vs the best null: {_stats([r['skill_best'] for r in scored])}")
    zs = np.array([r.get("z_mean") or np.nan for r in scored], float)
    hf = np.array([r.get("frac_hyperbolic") if r.get("frac_hyperbolic") is not None else np.nan
                   for r in scored], float)
    sb = np.array([r["skill_best"] if r["skill_best"] is not None else np.nan for r in scored])
    if np.isfinite(zs).any():
        zm = float(np.nanmedian(zs))
        print(f"z <= {zm:.2f}: {_stats(sb[zs <= zm])}; z > {zm:.2f}: {_stats(sb[zs > zm])}")
    if np.isfinite(hf).any():
        hm = float(np.nanmedian(hf))
        print(f"hyperbolic fraction <= {hm:.2f}: {_stats(sb[hf <= hm])}; > {hm:.2f}: "
              f"{_stats(sb[hf > hm])}")
    pairs = [p for r in scored for p in r.get("departures", [])]
    if len(pairs) >= 3:
        p, o = np.array(pairs).T
        ag = departure_agreement(p, o)
        signed = float(np.corrcoef(p, o)[0, 1])
        rng = np.random.default_rng(0)
        shuffled = []
        for _ in range(1000):   # the signed r a prediction with no information gets
            q = p.copy()
            for side in (p > 0, p <= 0):
                q[side] = rng.permutation(q[side])
            shuffled.append(float(np.corrcoef(q, o)[0, 1]))
        print(f"departure angles: {ag['n']} pairs; |angle| (sides folded) Pearson r = "
              f"{ag['r']:.2f}; signed r = {signed:.2f} (predictions shuffled within each side: "
              f"median {np.median(shuffled):.2f}); median |obs - pred| = "
              f"{ag['median_abs_diff_deg']:.1f} deg, |obs -+ 30 deg| (the fixed30 null) = "
              f"{np.median(np.abs(o - np.sign(p) * 30.0)):.1f} deg; median |pred| "
              f"{np.median(np.abs(p)):.1f}, |obs| {np.median(np.abs(o)):.1f} deg")
        if a.figures:
            a.figures.mkdir(parents=True, exist_ok=True)
            (a.figures / "departures.svg").write_text(scatter(
                f"chains leaving the load: observed vs predicted |angle| off the load "
                f"direction, deg (n = {ag['n']}, r = {ag['r']:.2f})", np.abs(p), np.abs(o),
                xlabel="predicted characteristic, |angle| deg", lim=(0.0, 90.0),
                diagonal=True))
    if a.figures and np.isfinite(sb).any():
        a.figures.mkdir(parents=True, exist_ok=True)
        (a.figures / "skill_vs_z.svg").write_text(scatter(
            "skill vs the best null at w = 1 d against mean z", zs, sb, xlabel="mean z"))
        (a.figures / "skill_vs_hyperbolic.svg").write_text(scatter(
            "skill vs the best null at w = 1 d against the hyperbolic fraction", hf, sb,
            xlabel="hyperbolic fraction of the grains the rays cross"))
    if a.json:
        a.json.write_text(json.dumps(recs, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
