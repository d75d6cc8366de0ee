#!/usr/bin/env python
"""Benchmark of photoelastic.estimate_radius_range: does the estimated range hold
the disks, and what does detection with it find?

Synthetic jammed scenes (synthetic_images; particle image dark and bright field at 5 and
20 % noise, and the fringe image alone) with known radii; the real frames in
../shared/data/real (skipped when absent) against their example configs in docs/examples.
Prints the machine and Markdown tables: the estimate, its time, and the disks detection
finds with it (synthetic: recall / precision against the truth; real: count, and how many
of the example config's disks it keeps).

Run: .venv/bin/python scripts/bench_radius.py
"""

from __future__ import annotations

import dataclasses
import logging
import os
import platform
import time
from pathlib import Path

import numpy as np

from photoelastic import (
    detect,
    estimate_radius_range,
    list_frames,
    load_config,
    load_frame,
    schema,
)
from photoelastic.pipeline import detection_image, radius_range
from synthetic_images import RenderOptions, make_scene
from synthetic_images.truth import match_disks

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"
FRAMES = {"pegs-step09": "pegs-step09/pegs-Step09-0001.jpg",
          "incline-flow": "incline-flow/Rawimg.tif",
          "brightfield-box": "brightfield-box/image.jpg",
          "bar-descent": "bar-descent/frame_150.jpg"}


def _estimate(img, polarity="auto"):
    t0 = time.perf_counter()
    est = estimate_radius_range(img, polarity=polarity)
    return est, time.perf_counter() - t0


def synthetic() -> None:
    print("| scene | radii px | signal | noise | estimate px | s | recall | precision |")
    print("|---|---|---|---|---|---|---|---|")
    for radii, n in [((20.0, 28.0), 200), ((40.0, 60.0), 100), ((8.0, 12.0), 600),
                     ((10.0, 30.0), 300)]:
        for pol, noise, signal in [("dark", 0.05, "particle"), ("dark", 0.2, "particle"),
                                   ("bright", 0.05, "particle"), ("bright", 0.2, "particle"),
                                   ("dark", 0.05, "fringe")]:
            sc = make_scene("jammed", n=n, radii=radii, render=RenderOptions(
                layout="paired", noise=noise, polarity=pol, bit_depth=8), rng=1)
            img = sc.rendered.particle if signal == "particle" else sc.rendered.fringe
            est, dt = _estimate(img)
            if est["radius_min"] is None:
                print(f"| jammed n={n} | {radii[0]:g}/{radii[1]:g} | {signal} ({pol}) | "
                      f"{noise:.2f} | none | {dt:.1f} | - | - |")
                continue
            found = detect.disks(img, radius_range=(est["radius_min"], est["radius_max"]))
            tr = sc.packing.disks
            ti, _ = match_disks(found, tr[schema.X], tr[schema.Y], tr[schema.R])
            print(f"| jammed n={n} | {radii[0]:g}/{radii[1]:g} | {signal} ({pol}) | "
                  f"{noise:.2f} | {est['radius_min']:.1f}-{est['radius_max']:.1f} | {dt:.1f} | "
                  f"{len(ti) / len(tr):.3f} | {len(ti) / max(len(found), 1):.3f} |", flush=True)


def real() -> None:
    if not REAL.is_dir():
        print(f"(real frames skipped: {REAL} is absent)")
        return
    print("| frame | example config px | its disks | estimate px | s | disks found | "
          "of the config's kept |")
    print("|---|---|---|---|---|---|---|")
    for name, rel in FRAMES.items():
        cfg = load_config(ROOT / "docs" / "examples" / f"{name}.toml")
        ref = list_frames([REAL / rel], layout=cfg.input.layout)[0]
        img = detection_image(load_frame(ref, **dataclasses.asdict(cfg.input)), cfg)
        pol = cfg.detect.polarity
        est, dt = _estimate(img, pol)
        rr = radius_range(cfg)
        by_cfg = detect.disks(img, radius_range=rr, polarity=pol)
        by_est = detect.disks(img, radius_range=(est["radius_min"], est["radius_max"]),
                              polarity=pol)
        ti, _ = match_disks(by_est, by_cfg[schema.X], by_cfg[schema.Y], by_cfg[schema.R])
        print(f"| {name} | {rr[0]:g}-{rr[1]:g} | {len(by_cfg)} | {est['radius_min']:.1f}-"
              f"{est['radius_max']:.1f} | {dt:.1f} | {len(by_est)} | {len(ti)} |", flush=True)


def main() -> int:
    logging.basicConfig(level=logging.ERROR)
    print(f"machine: {platform.platform()}, {os.cpu_count()} cpus, numpy {np.__version__}")
    synthetic()
    print()
    real()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
