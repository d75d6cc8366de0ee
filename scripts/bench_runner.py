#!/usr/bin/env python
"""Batch-runner benchmark: throughput against --jobs, orchestration overhead, resume cost.

Usage: python scripts/bench_runner.py [--frames 8] [--n 440] [--work DIR]

Writes a folder of ~4-megapixel synthetic frames (one jammed packing of --n bidisperse disks,
r = 40/55 px, drifting between frames, with a point load), then on this machine:
  1. runs the whole pipeline with --jobs 1 and --jobs 2 in the order 1, 2, 2, 1 after
     reading every frame once and one untimed warm-up frame, and averages each (fresh output
     folders; one thread per process for OpenCV and BLAS in both) and reports the throughput
     ratio;
  2. orchestration overhead of the --jobs 1 runs: wall time minus the sum of every frame's stage
     timings (frame.json, decoding included), as a fraction of the wall time, with and without
     building the report;
  3. a resumed run over the finished frames, as a fraction of the first run's time.
All figures of one invocation come from one run, so their ratios are comparable.
"""

from __future__ import annotations

import os

# one thread for BLAS/OpenMP in this process too (set before numpy loads), so that --jobs 1 and
# --jobs 2 compare one core against two; the pool's workers are single-threaded as well
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import json
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import photoelastic as pe
from photoelastic import load_config, run, schema
from synthetic_images import scenes
from synthetic_images.render import RenderOptions


def stage_seconds(out: Path) -> tuple[float, float]:
    """Summed stage compute time and summed output-writing time over the run's frames."""
    total = write = 0.0
    for f in out.glob("*/" + schema.FRAME_FILE):
        info = json.loads(f.read_text())
        total += sum(info["timings"].values())
        write += info.get("write_seconds", 0.0)
    return total, write


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--n", type=int, default=440)
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args(argv)
    work = a.work or Path(tempfile.mkdtemp(prefix="pe-bench-runner-"))
    scene = work / "scene"
    if scene.exists():
        shutil.rmtree(scene)
    t = time.perf_counter()
    scenes.write_series(scene, frames=a.frames, drift=0.5, rng=3, kind="jammed", n=a.n,
                        radii=(40.0, 55.0), loads=[{"disk": "top-centre", "fx": 0.0, "fy": 1.0}],
                        render=RenderOptions(layout="channels", noise=0.05))
    import cv2
    import numpy as np
    cv2.setNumThreads(1)
    shape = cv2.imread(str(scene / "frame_0000.png")).shape
    print(f"machine: {platform.platform()}, {os.cpu_count()} cpus, python "
          f"{platform.python_version()}, numpy {np.__version__}, opencv {cv2.__version__}")
    print(f"scene: {a.frames} frames of {shape[1]}x{shape[0]} px "
          f"({shape[0] * shape[1] / 1e6:.1f} MP), {a.n} disks; generated in "
          f"{time.perf_counter() - t:.1f} s")
    cfg = load_config(scene / "config.toml")
    for f in scene.glob("*.png"):      # warm the file cache: neither run reads cold files
        f.read_bytes()
    # one untimed frame first: imports and the per-radius force calibration (cached per
    # process) are paid once per process, not per run
    cfg.run.jobs = 1
    run([str(sorted(scene.glob("*.png"))[0])], cfg, work / "warm", write_report=False)
    results: dict[int, list] = {1: [], 2: []}
    # ABBA order: a drift of the machine's load over the bench affects both settings alike
    for rep, jobs in enumerate((1, 2, 2, 1)):
        out = work / f"out_j{jobs}_{rep}"
        shutil.rmtree(out, ignore_errors=True)
        cfg.run.jobs = jobs
        t = time.perf_counter()
        res = run([str(scene)], cfg, out, write_report=False)
        wall = time.perf_counter() - t
        assert res.exit_code == 0, res.rows
        stages, writes = stage_seconds(out)
        results[jobs].append((wall, stages, writes))
        print(f"jobs={jobs}: {wall:.2f} s wall, {a.frames / wall:.3f} frames/s, "
              f"stage time summed over frames {stages:.2f} s, writing outputs {writes:.2f} s")
    results = {k: tuple(np.mean(v, axis=0)) for k, v in results.items()}
    w1, s1, wr1 = results[1]
    w2 = results[2][0]
    print(f"throughput ratio jobs2/jobs1: {w1 / w2:.2f} (ideal 2.00 on 2 cores)")
    over = w1 - s1 - wr1
    print(f"writing outputs (jobs=1): {wr1 / w1 * 100:.2f} % of wall time "
          f"({wr1 / a.frames * 1000:.1f} ms per frame)")
    print(f"orchestration overhead (jobs=1, no report; everything but stages and writes): "
          f"{over / w1 * 100:.2f} % of wall time ({over / a.frames * 1000:.1f} ms per frame)")
    out = work / "out_j1_0"
    t = time.perf_counter()
    pe.build_report(out)   # loaded on first use: the import is part of the report's cost
    rep = time.perf_counter() - t
    print(f"report build: {rep:.2f} s ({rep / (w1 + rep) * 100:.2f} % of a run with report)")
    cfg.run.jobs = 1
    t = time.perf_counter()
    res = run([str(scene)], cfg, out, write_report=False)
    resumed = time.perf_counter() - t
    assert res.n_skipped == a.frames
    print(f"resumed run over {a.frames} finished frames: {resumed:.3f} s = "
          f"{resumed / w1 * 100:.2f} % of the first run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
