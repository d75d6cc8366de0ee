#!/usr/bin/env python
"""Cost growth: time and peak memory of each pipeline stage against disk count and image size.

Usage::

    python scripts/bench_growth.py [--out /tmp/bench_growth] [--quick] [--threads 1]

Two sweeps, one scene per size (generated once, not timed):

- disks: loaded jammed packings (``make_scene("jammed")``, radii (8, 11.2) px, a 0.3 N
  top-centre load), N = 100 .. 10,000 (the image grows with N at fixed density: ~0.04 MP
  per 100 disks, so this sweep is also one of pixels);
- pixels: 400-disk jammed packings whose radii grow with the image, about 1 .. 24 MP.

Each scene runs with its own run config (``synthetic_images`` config.toml: radius range,
walls, load, f_sigma; every other option at its default) through
``photoelastic.analyse_frame`` (every stage, in plan order, on an in-memory frame of the
rendered float signals: no file I/O). ``--lattice`` uses touching triangular lattices
instead (cheap to make at any size, but force-free: contact validation off, gap tolerance
0.1 d, and every grain degenerate, so the tracer stops at once). The calibration is warmed
by one untimed run. Time: the stage's ``FrameData.timings`` (``time.perf_counter``), best of
``--repeat``; memory: ``tracemalloc`` peak above the stage's starting level, in a separate
pass (traced from before the call; the ``on_stage`` callback reads and resets the peak after
each stage). tracemalloc sees numpy and Python allocations, and cv2 output arrays, which are
numpy; not cv2's internal scratch buffers. A stage the frame does not allow (skipped) has no
figures. The fitted growth exponent is the least-squares slope of log(time) against log(N)
or log(MP) over the sweep (sizes where a stage takes < 2 ms are left out: timer noise).
Stages whose work depends on the physics (trace, chains, score run only as far as the load's
curves and chains go) do not follow a clean power law: read their rows, not only the
exponent.

Writes ``--out``/growth.csv, growth.md and growth.json (machine, versions, seeds).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
import tomllib
import tracemalloc
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

import photoelastic as pe
from photoelastic import pipeline, schema
from photoelastic.io import Frame, FrameRef
from photoelastic.pipeline import config_from_dict, machine, versions
from synthetic_images import RenderOptions, make_scene
from synthetic_images.render import image_shape
from synthetic_images.scenes import config_toml, make_packing

log = logging.getLogger("bench_growth")
# lattice disorder, in radii: 0, a perfect touching lattice (a jittered touching lattice
# overlaps its disks, and detection then loses about half of them: see docs/benchmarks.md)
DISORDER = 0.0
SEED = 1
STAGES = [s for s in pipeline.plan(["all"]) if s != "overlay"] + ["overlay"]


def lattice_scene(nx: int, ny: int, r: float):
    return make_scene("triangular", nx=nx, ny=ny, r=r, disorder=DISORDER * r,
                      render=RenderOptions(layout="channels", noise=0.02, blur_sigma=1.0), rng=SEED)


def radius_for(pixels: float) -> float:
    """Disk radius giving a 20 x 20 lattice image of about ``pixels`` (packing only: cheap)."""
    r = 25.0
    for _ in range(3):
        pk, _ = make_packing("triangular", nx=20, ny=20, r=r, disorder=DISORDER * r, rng=SEED)
        h, w = image_shape(pk, RenderOptions().margin)
        r *= float(np.sqrt(pixels / (h * w)))
    return r


JAMMED_RADII = 1.4       # jammed scenes: radii (r, 1.4 r), bidisperse
LOAD = [{"disk": "top-centre", "fx": 0.0, "fy": 0.3}]


def jammed_scene(n: int, r: float):
    return make_scene("jammed", n=n, radii=(r, JAMMED_RADII * r), loads=LOAD,
                      render=RenderOptions(layout="channels", noise=0.02, blur_sigma=1.0), rng=SEED)


def jammed_radius_for(pixels: float, n: int = 400) -> float:
    """Small radius of an n-disk jammed scene of about ``pixels`` (the packing scales with r)."""
    r = 10.0
    for _ in range(2):   # the fixed margin makes it not quite proportional: iterate
        pk, _ = make_packing("jammed", n=n, radii=(r, JAMMED_RADII * r), loads=LOAD, rng=SEED)
        h, w = image_shape(pk, RenderOptions().margin)
        r *= float(np.sqrt(pixels / (h * w)))
    return r


def config_for(sc) -> object:
    if sc.params.get("kind") == "jammed":
        # the scene's own run config (radius range, walls, load, f_sigma), every default kept
        cfg = tomllib.loads(config_toml(sc.packing, sc.options))
        return config_from_dict(cfg)
    d = sc.packing.disks
    r = d[schema.R]
    xc = float(d[schema.X].median())
    k = int(((d[schema.X] - xc).abs() + (d[schema.Y] - float((d[schema.Y] - r).min()))).idxmin())
    load = {"x": float(d.at[k, schema.X]), "y": float(d.at[k, schema.Y] - d.at[k, schema.R]),
            "fx": 0.0, "fy": 1.0}
    return config_from_dict({
        "input": {"layout": "channels", "px_per_mm": sc.options.px_per_m / 1000.0},
        "detect": {"radius_min": float(0.9 * r.min()), "radius_max": float(1.1 * r.max())},
        # touching lattice disks: with the default 0.03 d gap tolerance most detected
        # touching pairs are not even candidates (46 of 849 at r = 10 px)
        "contacts": {"validate": False, "gap_tol": 0.1},
        "photo": {"f_sigma": sc.options.f_sigma},
        "loads": [load]})


def run_stages(frame: Frame, cfg, *, memory: bool) -> dict:
    """Seconds (or, with ``memory``, the tracemalloc peak above the stage's start, MiB) of
    each stage of ``analyse_frame`` on ``frame``; NaN for a stage that was skipped."""
    peaks: dict[str, float] = {}
    base = 0

    def on_stage(stage: str, data) -> None:
        nonlocal base
        if not memory or stage in data.skipped:  # the not-scored record of a skipped score
            return
        current, peak = tracemalloc.get_traced_memory()
        peaks[stage] = (peak - base) / 2**20
        tracemalloc.reset_peak()
        base = current

    if memory:
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
    try:
        data = pe.analyse_frame(frame, cfg, on_stage=on_stage)
    finally:
        if memory:
            tracemalloc.stop()
    for stage in STAGES:
        if stage in data.skipped:
            log.warning("%s skipped: %s", stage, data.skipped[stage])
    figures = peaks if memory else data.timings
    out = {s: float("nan") if s in data.skipped else figures[s] for s in STAGES}
    out["n_disks_found"] = len(data.disks) if data.disks is not None else 0
    return out


def measure(sc, repeat: int) -> dict:
    # the rendered float signals (what frames.load_frame gives for a channels frame, before
    # 8-bit quantisation): decoding is not part of any stage
    img = np.asarray(sc.rendered.particle, np.float32)
    frame = Frame(ref=FrameRef(path=Path("mem"), page=0, index=0, name="mem"), particle=img,
                  fringe=np.asarray(sc.rendered.fringe, np.float32), polarity="dark")
    cfg = config_for(sc)
    run_stages(frame, cfg, memory=False)        # warm: calibration cache, imports
    times = [run_stages(frame, cfg, memory=False) for _ in range(repeat)]
    t = {s: min(x[s] for x in times) for s in STAGES}
    mem = run_stages(frame, cfg, memory=True)
    row = {"n_disks": sc.packing.n, "n_found": times[0]["n_disks_found"],
           "megapixels": img.size / 1e6, "r_px": float(sc.packing.disks[schema.R].mean())}
    row.update({f"t_{s}": t[s] for s in STAGES})
    row["t_total"] = sum(t[s] for s in STAGES)
    row.update({f"mb_{s}": mem[s] for s in STAGES})
    return row


def exponent(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(y) & (y > 2e-3)
    if ok.sum() < 3:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_growth"))
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--lattice", action="store_true",
                    help="triangular lattices (validation off) instead of loaded jammed packings")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("photoelastic").setLevel(logging.ERROR)
    cv2.setNumThreads(a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    counts = [100, 300, 1000] if a.quick else [100, 300, 1000, 3000, 10000]
    mps = [1, 2, 4] if a.quick else [1, 2, 4, 8, 16, 24]
    rows = []
    for n in counts:
        side = int(round(np.sqrt(n)))
        t0 = time.perf_counter()
        sc = (lattice_scene(side, int(round(n / side)), 10.0) if a.lattice
              else jammed_scene(n, 8.0))
        log.info("disks %d: scene %.1f s, %.2f MP", sc.packing.n, time.perf_counter() - t0,
                 sc.rendered.particle.size / 1e6)
        rows.append({"sweep": "disks", **measure(sc, a.repeat)})
        log.info("  total %.2f s", rows[-1]["t_total"])
    for mp in mps:
        # 20 x 20 triangular lattice: width ~ 40 r, height ~ 20 sqrt(3) r (+ 2 r margins)
        r = radius_for(mp * 1e6) if a.lattice else jammed_radius_for(mp * 1e6)
        t0 = time.perf_counter()
        sc = lattice_scene(20, 20, r) if a.lattice else jammed_scene(400, r)
        log.info("%d MP: r = %.1f px, scene %.1f s, %.2f MP", mp, r, time.perf_counter() - t0,
                 sc.rendered.particle.size / 1e6)
        rows.append({"sweep": "pixels", **measure(sc, a.repeat)})
        log.info("  total %.2f s", rows[-1]["t_total"])
    df = pd.DataFrame(rows)
    df.to_csv(a.out / "growth.csv", index=False)
    fits = []
    for s in STAGES + ["total"]:
        dn = df[df.sweep == "disks"]
        dp = df[df.sweep == "pixels"]
        fits.append({"stage": s, "exp_vs_disks": exponent(dn.n_disks.to_numpy(float),
                                                          dn[f"t_{s}"].to_numpy(float)),
                     "exp_vs_megapixels": exponent(dp.megapixels.to_numpy(float),
                                                   dp[f"t_{s}"].to_numpy(float)),
                     "mem_exp_vs_disks": exponent(dn.n_disks.to_numpy(float),
                                                  dn[f"mb_{s}"].to_numpy(float))
                     if s != "total" else float("nan"),
                     "mem_exp_vs_megapixels": exponent(dp.megapixels.to_numpy(float),
                                                       dp[f"mb_{s}"].to_numpy(float))
                     if s != "total" else float("nan")})
    fit = pd.DataFrame(fits)
    fit.to_csv(a.out / "growth_exponents.csv", index=False)

    def md(d: pd.DataFrame) -> str:
        cols = list(d.columns)
        lines = ["| " + " | ".join(cols) + " |", "|---" * len(cols) + "|"]
        for _, row in d.iterrows():
            lines.append("| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v)
                                           for v in row) + " |")
        return "\n".join(lines)

    tcols = ["sweep", "n_disks", "n_found", "megapixels"] + [f"t_{s}" for s in STAGES] + ["t_total"]
    mcols = ["sweep", "n_disks", "megapixels"] + [f"mb_{s}" for s in STAGES]
    text = ("## time (s)\n\n" + md(df[tcols]) + "\n\n## peak memory above start (MiB, tracemalloc)"
            "\n\n" + md(df[mcols]) + "\n\n## growth exponents\n\n" + md(fit) + "\n")
    (a.out / "growth.md").write_text(text, encoding="utf-8")
    meta = {"machine": machine(), "versions": versions(), "seed": SEED, "disorder_r": DISORDER,
            "cv2_threads": a.threads, "repeat": a.repeat, "memory": "tracemalloc peak per stage",
            "scenes": ("triangular lattices (disorder 0), contacts: validate off, gap_tol 0.1"
                       if a.lattice else f"jammed, radii (r, {JAMMED_RADII} r), load {LOAD}, "
                       "the scene's config.toml"),
            "seconds": round(time.perf_counter() - t_start, 1)}
    (a.out / "growth.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
    print(text)
    print(f"wrote {a.out}/growth.{{csv,md,json}} in {meta['seconds']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
