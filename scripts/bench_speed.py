#!/usr/bin/env python
"""Speed benchmark (issue 23): every stage as a ratio to the warm decode of the same file.

Usage: .venv/bin/python scripts/bench_speed.py [--parts synthetic,real,hough,batch]
       [--work DIR] [--real-frames 3] [--batch-frames 1000] [--before CHECKOUT] [--json OUT]
       [--clock cpu|wall]

One core: OMP/OPENBLAS/MKL threads 1 (set before numpy loads) and cv2.setNumThreads(1), as
scripts/bench_runner.py. Each figure is the best of a few repeats in CPU seconds of the process
(--clock wall for wall time; the machine may be shared), and each ratio divides by the warm
``cv2.imread`` of the same file measured in the same run and clock.

Parts:
  synthetic  a 3840x2160 white-light bright-field colour JPEG of 1000 disks
             (synthetic_images.realism rung "whitelight_lab", its own config: particle
             "backlight", fringe "colourdev"), every output; then the load stage alone for
             each channel choice (particle red + fringe X) on the same file.
  real       the first --real-frames 4K frames of ../shared/data/real/bar-descent with
             docs/examples/bar-descent.toml (red/green), every output, each frame alone; and
             their load stage with fringe_channel = "colourdev".
  hough      0.6-1.7 MP synthetic frames (jammed, r 20/28 px, 5 % noise): our detection
             (analyse_frame, outputs disks) beside plain OpenCV HoughCircles
             (scripts/bench_detect.py's baseline), time ratio and centre RMS against truth.
  batch      --batch-frames small frames (a 10-frame 313x313 series of 30 disks with a load,
             repeated; --batch-outputs, default all but the score): single-frame
             process_frame time, then photoelastic.run with --jobs 1,
             --jobs 2 and a dask LocalCluster of 2 workers: wall time, frames/s, RSS of the
             run and its workers against the frame count.
--before CHECKOUT: the synthetic and real parts are also run (in a subprocess, PYTHONPATH =
CHECKOUT) on another checkout of the package, e.g. a git worktree of the commit before the
change, and printed side by side.
"""

from __future__ import annotations

import os

# one thread for BLAS/OpenMP (set before numpy loads), as scripts/bench_runner.py
os.environ["OMP_NUM_THREADS"] = "1"
os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"

import argparse
import dataclasses
import json
import logging
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

import photoelastic as pe
from photoelastic import load_config, load_frame
from photoelastic.io.listing import list_frames

ROOT = Path(__file__).resolve().parent.parent
REAL = ROOT.parent / "shared" / "data" / "real" / "bar-descent"
STAGE_ORDER = ("decode", "load", "detect", "walls", "contacts", "photo", "fabric", "loads",
               "trace", "chains", "forces", "score", "overlay")


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                cpu = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return (f"{platform.platform()}, {cpu}, {os.cpu_count()} cpus, python "
            f"{platform.python_version()}, numpy {np.__version__}, opencv {cv2.__version__}, "
            f"load average {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


#: the clock of every per-stage figure: CPU time of this (single-threaded) process, which a
#: shared machine's other jobs inflate far less than wall time (seen here: load average 11
#: on 2 cores made wall times 1.5-3x noisy); --clock wall for wall time
CLOCK = {"cpu": time.process_time, "wall": time.perf_counter}
clock = time.process_time


def best(fn, repeat: int) -> tuple[float, object]:
    """Least time of ``repeat`` calls (:data:`clock`), and the last result."""
    t_best, res = np.inf, None
    for _ in range(repeat):
        t = clock()
        res = fn()
        t_best = min(t_best, clock() - t)
    return t_best, res


def analyse_timed(frame, cfg, outputs) -> tuple[object, dict[str, float]]:
    """analyse_frame and the :data:`clock` seconds of each stage that ran (from its
    on_stage calls; a skipped stage's few microseconds go to the next one that runs)."""
    times: dict[str, float] = {}
    last = [clock()]

    def on_stage(stage, data):
        now = clock()
        times[stage] = now - last[0]
        last[0] = now
    data = pe.analyse_frame(frame, cfg, outputs=outputs, on_stage=on_stage)
    return data, times


def decode_time(path: Path) -> float:
    cv2.imread(str(path))                         # warm: file cache and decoder
    return best(lambda: cv2.imread(str(path)), 7)[0]


def frame_times(path: Path, cfg, *, outputs=("all",), repeat: int = 1,
                load_repeat: int = 3) -> dict:
    """Seconds of the decode, the load stage and each stage of analyse_frame (least over
    ``repeat`` analyses), and the end-to-end sum (load + stages)."""
    ref = list_frames([str(path)], layout=cfg.input.layout)[0]
    opts = dataclasses.asdict(cfg.input)
    dec = decode_time(path)
    t_load, frame = best(lambda: load_frame(ref, **opts), load_repeat)
    stages: dict[str, float] = {}
    ran: dict[str, bool] = {}
    for _ in range(repeat):
        data, times = analyse_timed(frame, cfg, outputs)
        for k, v in times.items():
            stages[k] = min(stages.get(k, np.inf), v)
        ran.update({k: False for k in data.skipped
                    if data.skipped[k] != "not needed for the requested outputs"})
    out = {"decode": dec, "load": t_load, **stages}
    out["end_to_end"] = t_load + sum(stages.values())
    out["skipped"] = sorted(ran)
    out["n_disks"] = int(len(data.disks)) if data.disks is not None else 0
    out["shape"] = list(frame.fringe.shape)
    return out


def load_times(path: Path, cfg, channels: list[tuple[str, str]]) -> dict:
    """Load-stage seconds per (particle, fringe) channel choice (layout "channels")."""
    ref = list_frames([str(path)], layout="channels")[0]
    out = {}
    for pc, fc in channels:
        opts = {**dataclasses.asdict(cfg.input), "layout": "channels",
                "particle_channel": pc, "fringe_channel": fc}
        out[f"{pc}+{fc}"] = best(lambda opts=opts: load_frame(ref, **opts), 3)[0]
    return out


def synthetic_scene(work: Path) -> Path:
    folder = work / "whitelight4k"
    if not (folder / "config.toml").exists():
        from synthetic_images.realism import rung_scene
        from synthetic_images.scenes import write_scene
        t = time.perf_counter()
        sc = rung_scene("whitelight_lab", n=1000, seed=1, radii=(38.0, 50.0), aspect=16 / 9,
                        base={"shape": (2160, 3840)},
                        loads=[{"disk": "top-centre", "fx": 0.0, "fy": 1.0}])
        write_scene(sc, folder)
        print(f"  rendered the 4K scene in {time.perf_counter() - t:.1f} s", flush=True)
    return folder


CHANNELS = [("red", "green"), ("red", "grey"), ("red", "chroma"), ("red", "colourdev"),
            ("red", "backlight"), ("backlight", "colourdev")]


def part_synthetic(work: Path) -> dict:
    folder = synthetic_scene(work)
    cfg = load_config(folder / "config.toml")
    path = folder / "frame_0000.jpg"
    res = {"frame": frame_times(path, cfg), "decode": decode_time(path)}
    res["load_channels"] = load_times(path, cfg, CHANNELS)
    return res


def part_real(n_frames: int) -> dict:
    frames = sorted(REAL.glob("frame_*.jpg"))[:n_frames]
    if not frames:
        return {"absent": str(REAL)}
    cfg = load_config(ROOT / "docs" / "examples" / "bar-descent.toml")
    out = {}
    for f in frames:
        r = frame_times(f, cfg)
        r["load_colourdev"] = load_times(f, cfg, [("red", "colourdev")])["red+colourdev"]
        out[f.name] = r
    return out


def part_hough(work: Path) -> dict:
    sys.path.insert(0, str(ROOT / "scripts"))
    from bench_detect import hough_baseline, match

    from synthetic_images import RenderOptions, make_scene
    from synthetic_images.scenes import write_scene
    rows = {}
    for n in (250, 450, 700):
        folder = work / f"hough_{n}"
        sc = make_scene("jammed", n=n, radii=(20.0, 28.0), rng=1, render=RenderOptions(
            layout="paired", noise=0.05, blur_sigma=1.0, polarity="dark", bit_depth=8))
        if not (folder / "config.toml").exists():
            write_scene(sc, folder)
        cfg = load_config(folder / "config.toml")
        refs = list_frames([str(folder)], layout=cfg.input.layout,
                           particle_token=cfg.input.particle_token,
                           fringe_token=cfg.input.fringe_token)
        frame = load_frame(refs[0], **dataclasses.asdict(cfg.input))
        truth = sc.packing.disks
        ours, det = np.inf, None
        for _ in range(3):
            data, times = analyse_timed(frame, cfg, ("disks",))
            ours, det = min(ours, times["detect"]), data.disks
        rr = (cfg.detect.radius_min, cfg.detect.radius_max)
        t_h, hb = best(lambda img=frame.particle, rr=rr: hough_baseline(img, rr), 3)
        mo, mh = match(det, truth), match(hb, truth)
        h, w = frame.particle.shape
        rows[f"{w}x{h}"] = {"mp": h * w / 1e6, "disks": len(truth), "ours_s": ours,
                            "hough_s": t_h, "ratio": ours / t_h,
                            "ours_rms": mo.get("centre_rms"), "hough_rms": mh.get("centre_rms"),
                            "ours_recall": mo["recall"], "hough_recall": mh["recall"]}
    return rows


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process and its finished descendants."""
    import resource
    return sum(ru.ru_utime + ru.ru_stime for ru in (
        resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)))


def _rss_mb() -> tuple[float, float]:
    """RSS (MB) of this process and of all its descendants (pool or dask workers)."""
    import psutil
    me = psutil.Process()
    kids = 0.0
    for p in me.children(recursive=True):
        try:
            kids += p.memory_info().rss
        except psutil.Error:
            pass
    return me.memory_info().rss / 2 ** 20, kids / 2 ** 20


def part_batch(work: Path, n_frames: int, outputs: list[str]) -> dict:
    from synthetic_images import scenes
    from synthetic_images.render import RenderOptions
    series = work / "batch_series"
    if not (series / "config.toml").exists():
        scenes.write_series(series, frames=10, drift=0.5, rng=3, kind="jammed", n=30,
                            radii=(20.0, 28.0),
                            loads=[{"disk": "top-centre", "fx": 0.0, "fy": 1.0}],
                            render=RenderOptions(layout="channels", noise=0.05))
    src = sorted(series.glob("frame_*.png"))
    inputs = work / f"batch_{n_frames}"
    if not inputs.is_dir() or len(list(inputs.glob("*.png"))) != n_frames:
        shutil.rmtree(inputs, ignore_errors=True)
        inputs.mkdir(parents=True)
        for k in range(n_frames):
            shutil.copyfile(src[k % len(src)], inputs / f"f{k:05d}.png")
    cfg = load_config(series / "config.toml")
    cfg = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, outputs=outputs))
    shape = cv2.imread(str(src[0])).shape
    from photoelastic.pipeline.frame import process_frame
    refs = list_frames([str(inputs)], layout=cfg.input.layout)
    one = work / "batch_single"
    process_frame(refs[0], cfg, one)      # warm: imports, calibration caches
    cpu0, singles = _cpu_s(), []
    for r in refs[1:11]:     # wall time: the runs' throughput below is wall time too
        t = time.perf_counter()
        process_frame(r, cfg, one)
        singles.append(time.perf_counter() - t)
    single = float(np.median(singles))
    single_cpu = (_cpu_s() - cpu0) / len(singles)
    res = {"frame_shape": list(shape), "frames": n_frames, "single_frame_s": single,
           "single_frame_cpu_s": single_cpu, "outputs": outputs, "runs": {}}
    print(f"  batch: {n_frames} frames of {shape[1]}x{shape[0]} px, single frame "
          f"{single:.3f} s wall, {single_cpu:.3f} s CPU (median and mean of 10, process_frame "
          f"alone)", flush=True)
    marks = sorted({m for m in (1, 10, 100, 250, 500, 1000, 2000, 5000, n_frames)
                    if m <= n_frames})
    for label, jobs, scheduler in (("jobs1", 1, None), ("jobs2", 2, None),
                                   ("dask2", 2, "local:2")):
        out = work / f"batch_out_{label}"
        shutil.rmtree(out, ignore_errors=True)
        c = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, jobs=jobs))
        rss: dict[int, tuple[float, float]] = {}
        peak = [0.0]

        def progress(done, total, row, rss=rss, peak=peak):
            if done in marks or done % 50 == 0:
                me, kids = _rss_mb()
                peak[0] = max(peak[0], me + kids)
                if done in marks:
                    rss[done] = (round(me, 1), round(kids, 1))
        try:
            load0, cpu0 = os.getloadavg()[0], _cpu_s()
            t = time.perf_counter()
            r = pe.run([str(inputs)], c, out, scheduler=scheduler, progress=progress,
                       write_report=False, force=True)
            wall = time.perf_counter() - t
            cpu = _cpu_s() - cpu0
        except Exception as exc:   # dask absent or a cluster that cannot start
            res["runs"][label] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        res["runs"][label] = {"wall_s": wall, "frames_per_s": n_frames / wall,
                              "per_frame_s": wall / n_frames, "failed": r.n_failed,
                              "x_single": (wall / n_frames) / single,
                              # CPU s per frame, run and workers: the work itself, whatever
                              # share of the cores other processes left the run
                              "cpu_per_frame_s": cpu / n_frames,
                              "load_average_1min": [round(load0, 2),
                                                    round(os.getloadavg()[0], 2)],
                              "rss_mb_parent_workers": rss, "peak_rss_mb": peak[0]}
        print(f"  batch {label}: {wall:.1f} s, {n_frames / wall:.2f} frames/s, per frame "
              f"{wall / n_frames:.3f} s = {wall / n_frames / single:.2f}x single, CPU "
              f"{cpu / n_frames:.3f} s per frame (single {single_cpu:.3f}); RSS (parent, "
              f"workers) MB at frames {rss}; load average {load0:.1f} -> "
              f"{os.getloadavg()[0]:.1f}", flush=True)
        shutil.rmtree(out, ignore_errors=True)
    j1 = res["runs"].get("jobs1", {}).get("wall_s")
    for label in ("jobs2", "dask2"):
        w = res["runs"].get(label, {}).get("wall_s")
        if j1 and w:
            res["runs"][label]["speedup_vs_jobs1"] = j1 / w
    return res


def _ratio_table(cols: dict[str, dict]) -> str:
    """Markdown table: a row per stage, per column seconds and the ratio to decode."""
    head = "| stage | " + " | ".join(f"{k} s | {k} x decode" for k in cols) + " |"
    lines = [head, "|" + "---|" * (1 + 2 * len(cols))]
    for st in (*STAGE_ORDER, "end_to_end"):
        cells = []
        for c in cols.values():
            v = c.get(st)
            if isinstance(v, float):
                cells += [f"{v:.3f}", f"{v / c['decode']:.1f}"]
            else:
                cells += ["", ""]
        if any(cells):
            lines.append(f"| {st} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(res: dict, before: dict | None) -> None:
    print(f"\nmachine: {res['machine']}\nclock: {res['clock']} (seconds of every stage)")
    if "synthetic" in res:
        s = res["synthetic"]
        f = s["frame"]
        print(f"\n(a) synthetic 4K white-light frame {f['shape'][1]}x{f['shape'][0]}, "
              f"{f['n_disks']} disks detected, every output (skipped: {f['skipped']})")
        cols = {"after": f}
        if before and "synthetic" in before:
            cols = {"before": before["synthetic"]["frame"], "after": f}
        print(_ratio_table(cols))
        so = (f.get("score", 0) + f.get("overlay", 0)) / f["end_to_end"]
        print(f"score + overlay: {so * 100:.1f} % of the end-to-end time")
        print("\nload stage per channel choice (particle+fringe), x decode:")
        for k, v in s["load_channels"].items():
            b = (before or {}).get("synthetic", {}).get("load_channels", {}).get(k)
            bb = f"  (before {b:.3f} s = {b / before['synthetic']['decode']:.1f}x)" if b else ""
            print(f"  {k:22s} {v:.3f} s = {v / s['decode']:.1f}x{bb}")
    if "real" in res:
        for name, f in res["real"].items():
            if name == "absent":
                print(f"\n(b) real frames absent ({f})")
                continue
            cols = {"after": f}
            if before and name in before.get("real", {}):
                cols = {"before": before["real"][name], "after": f}
            print(f"\n(b) real {name} (bar-descent.toml), {f['n_disks']} disks, skipped "
                  f"{f['skipped']}; load with fringe colourdev {f['load_colourdev']:.3f} s = "
                  f"{f['load_colourdev'] / f['decode']:.1f}x decode")
            print(_ratio_table(cols))
    if "hough" in res:
        print("\n(c) detection beside plain OpenCV HoughCircles (one core):")
        print("| frame | MP | disks | ours s | Hough s | ours / Hough | ours RMS px | "
              "Hough RMS px | recall ours / Hough |")
        print("|---|---|---|---|---|---|---|---|---|")
        for k, r in res["hough"].items():
            print(f"| {k} | {r['mp']:.2f} | {r['disks']} | {r['ours_s']:.3f} | "
                  f"{r['hough_s']:.3f} | {r['ratio']:.1f} | {r['ours_rms']:.3f} | "
                  f"{r['hough_rms']:.3f} | {r['ours_recall']:.3f} / {r['hough_recall']:.3f} |")
    if "batch" in res:
        b = res["batch"]
        print(f"\n(d) batch of {b['frames']} frames {b['frame_shape'][1]}x"
              f"{b['frame_shape'][0]}: single frame {b['single_frame_s']:.3f} s")
        for k, r in b["runs"].items():
            print(f"  {k}: {json.dumps(r)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="synthetic,real,hough,batch")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--real-frames", type=int, default=3)
    ap.add_argument("--batch-frames", type=int, default=1000)
    # the score's 50 null walks are 60 % of a small frame (measured in part synthetic): the
    # batch measures the runner, so by default without it (--batch-outputs all to include it)
    ap.add_argument("--batch-outputs", default="disks,contacts,fabric,curves,chains,overlay")
    ap.add_argument("--before", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--clock", choices=tuple(CLOCK), default="cpu")
    a = ap.parse_args(argv)
    global clock
    clock = CLOCK[a.clock]
    cv2.setNumThreads(1)
    # the frames' own warnings (a small synthetic frame has some) are not the benchmark's
    logging.basicConfig(level=logging.ERROR)
    work = a.work or Path(tempfile.mkdtemp(prefix="pe-bench-speed-"))
    work.mkdir(parents=True, exist_ok=True)
    parts = a.parts.split(",")
    res: dict = {"machine": machine(), "package": pe.__file__, "clock": a.clock}
    print(f"machine: {res['machine']}\npackage: {res['package']}", flush=True)
    before = None
    if a.before is not None:
        keep = [p for p in parts if p in ("synthetic", "real")]
        if "synthetic" in keep:
            synthetic_scene(work)      # rendered by this checkout, read by both
        child = work / "before.json"
        env = {**os.environ, "PYTHONPATH": str(a.before.resolve())}
        subprocess.run([sys.executable, __file__, "--parts", ",".join(keep), "--work",
                        str(work), "--real-frames", str(a.real_frames), "--json", str(child),
                        "--clock", a.clock],
                       env=env, check=True, stdout=subprocess.DEVNULL)
        before = json.loads(child.read_text())
        print(f"before: {before['package']}", flush=True)
    if "synthetic" in parts:
        res["synthetic"] = part_synthetic(work)
    if "real" in parts:
        res["real"] = part_real(a.real_frames)
    if "hough" in parts:
        res["hough"] = part_hough(work)
    if "batch" in parts:
        res["batch"] = part_batch(work, a.batch_frames, a.batch_outputs.split(","))
    report(res, before)
    if a.json:
        a.json.write_text(json.dumps({**res, "before": before}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
