"""Benchmark and viewer for photoelastic.detect: synthetic accuracy, real frames, speed.

Usage::

    python scripts/bench_detect.py [--out /tmp/detect_bench] [--quick]
                                   [--only synth|real|speed] [--baseline OLD_DETECTOR_PY]

--baseline times a saved copy of an earlier ``photoelastic/detect/detector.py`` (it imports the
installed package's other detect modules, so it measures a change to detector.py) on the same
speed cases in the same run (column ``x_baseline`` = this version's time / the baseline's), so a
change's cost is a ratio measured under the same load. Writes overlays (PNG) of every real
frame to --out, prints a table of figures and writes them to --out/bench_detect.json. Speed
is measured on one core (cv2.setNumThreads(1)).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import logging
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import detect, schema
from synthetic_images.ideal import render as render_disks
from synthetic_images.ideal import touching_packing
from synthetic_images.truth import match_disks

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"
log = logging.getLogger("bench_detect")


# ---------------------------------------------------------------------------------------
# real frames: which signal, which radius range (the only per-rig settings)
# ---------------------------------------------------------------------------------------

def _rgb(path):
    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if im is None:
        raise FileNotFoundError(path)
    if im.ndim == 3:
        im = im[..., ::-1]  # BGR -> RGB
    return im.astype(np.float32) / (65535.0 if im.dtype == np.uint16 else 255.0)


REAL_FRAMES = {
    # name: (relative path, signal: RGB channel index, "chroma" (detect.chroma) or None for
    # grey, radius range px)
    "pegs-step09": ("pegs-step09/pegs2-Step09-0001.tif", 0, (45, 80)),
    "pegs-step09-jpg": ("pegs-step09/pegs-Step09-0001.jpg", 0, (45, 80)),
    "incline-flow": ("incline-flow/Rawimg.tif", None, (14, 30)),
    "brightfield-box": ("brightfield-box/image.jpg", "chroma", (28, 45)),
    "brightfield-box-red": ("brightfield-box/image.jpg", 0, (28, 45)),
    "bar-descent-150": ("bar-descent/frame_150.jpg", 0, (65, 95)),
    "bar-descent-174": ("bar-descent/frame_174.jpg", 0, (65, 95)),
}


def real_signal(name):
    rel, ch, rr = REAL_FRAMES[name]
    im = _rgb(REAL / rel)
    sig = im if im.ndim == 2 else detect.chroma(im) if ch == "chroma" else im[..., ch]
    return im, sig, rr


def overlay(rgb, df, path, scale=1.0):
    """Save rgb (H, W[, 3]) in [0, 1] with the detected circles drawn (green ok, red border)."""
    im = np.clip(rgb * 255, 0, 255).astype(np.uint8)
    if im.ndim == 2:
        im = cv2.cvtColor(im, cv2.COLOR_GRAY2RGB)
    im = np.ascontiguousarray(im[..., ::-1])
    sh = 4
    for row in df.itertuples():
        col = (0, 0, 255) if getattr(row, schema.BORDER) else (0, 255, 0)
        c = (int(round(row.x * (1 << sh))), int(round(row.y * (1 << sh))))
        cv2.circle(im, c, int(round(row.r * (1 << sh))), col, 1, cv2.LINE_AA, sh)
        cv2.circle(im, c, 2 << sh, col, -1, cv2.LINE_AA, sh)
        cv2.putText(im, f"{row.id}", (int(row.x) - 8, int(row.y) - 4), cv2.FONT_HERSHEY_SIMPLEX,
                    0.35, (255, 255, 0), 1, cv2.LINE_AA)
    cv2.putText(im, f"{len(df)} disks", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 0, 255), 2)
    if scale != 1.0:
        im = cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), im)


def bench_real(out):
    res = {}
    if not REAL.is_dir():
        log.warning("real frames not found at %s", REAL)
        return res
    for name in REAL_FRAMES:
        rgb, sig, rr = real_signal(name)
        t = time.perf_counter()
        df = detect.disks(sig, radius_range=rr)
        dt = time.perf_counter() - t
        overlay(rgb, df, out / f"overlay_{name}.png", scale=0.5 if rgb.shape[1] > 2000 else 1.0)
        entry = {"n": int(len(df)), "n_border": int(df[schema.BORDER].sum()),
                 "time_s": round(dt, 3),
                 "quality_median": round(float(df[schema.QUALITY].median()), 3)
                 if len(df) else None}
        if name == "pegs-step09":  # PeGS2's file is for the TIFF (the JPEG is cropped differently)
            ref = np.loadtxt(REAL / "pegs-step09/pegs2-Step09-0001_centers.txt", delimiter=",")
            ref[:, :2] -= 1.0  # MATLAB is 1-based
            d, _ = cKDTree(df[[schema.X, schema.Y]].to_numpy()).query(ref[:, :2]) if len(df) \
                else (np.full(len(ref), np.inf), None)
            entry.update(pegs2_found_within_1p5=int((d <= 1.5).sum()), pegs2_n=len(ref),
                         pegs2_max_dist=round(float(d.max()), 3),
                         pegs2_median_dist=round(float(np.median(d)), 3))
        res[name] = entry
        print(f"real {name:18s} {entry}")
    return res


# ---------------------------------------------------------------------------------------
# synthetic scenes: accuracy against truth
# ---------------------------------------------------------------------------------------

def match(det, truth):
    """One-to-one nearest-neighbour match within 0.5 r; dict of recall, precision, RMS."""
    xs, ys, rs = (truth[c].to_numpy(float) for c in (schema.X, schema.Y, schema.R))
    out = {"n_true": len(xs), "n_det": len(det)}
    if len(det) == 0:
        return {**out, "recall": 0.0, "precision": 0.0}
    ti, di = match_disks(det, xs, ys, rs)
    dx = det[schema.X].to_numpy()[di] - xs[ti]
    dy = det[schema.Y].to_numpy()[di] - ys[ti]
    dr = det[schema.R].to_numpy()[di] - rs[ti]
    return {**out, "recall": len(ti) / len(xs), "precision": len(ti) / len(det),
            "centre_rms": float(np.sqrt(np.mean(dx ** 2 + dy ** 2))) if len(ti) else None,
            "radius_rms": float(np.sqrt(np.mean(dr ** 2))) if len(ti) else None,
            "radius_bias": float(dr.mean()) if len(ti) else None}


def hough_baseline(img, rr):
    """Plain OpenCV HOUGH_GRADIENT on the 8-bit image (the usual quick answer)."""
    u8 = np.clip(img * 255, 0, 255).astype(np.uint8)
    c = cv2.HoughCircles(cv2.GaussianBlur(u8, (0, 0), 1.5), cv2.HOUGH_GRADIENT, dp=1,
                         minDist=rr[0], param1=80, param2=20, minRadius=int(rr[0]),
                         maxRadius=int(rr[1]))
    c = np.zeros((0, 3)) if c is None else c[0]
    return pd.DataFrame({schema.X: c[:, 0], schema.Y: c[:, 1], schema.R: c[:, 2]})


def bench_synth(out, quick=False):
    try:
        # package-level names: the package's render() function shadows its render module
        from synthetic_images import RenderOptions, make_scene
    except ImportError as e:  # pragma: no cover
        log.warning("synthetic_images not importable (%s): synthetic bench skipped", e)
        return {}
    rows = []
    seeds = (1,) if quick else (1, 2, 3)
    for noise in (0.02, 0.05, 0.1, 0.2):
        for seed in seeds:
            sc = make_scene("jammed", n=200, radii=(20.0, 28.0), render=RenderOptions(
                layout="paired", noise=noise, blur_sigma=1.0, polarity="dark", bit_depth=8),
                rng=seed)
            truth = sc.packing.disks
            # bright field: back-lit background 0.9, disks 0.6, so half the contrast of the
            # dark-field particle image and, at high noise, a background clipped at 1.0
            bf = make_scene("jammed", n=200, radii=(20.0, 28.0), render=RenderOptions(
                layout="paired", noise=noise, blur_sigma=1.0, polarity="bright", bit_depth=8),
                rng=seed)
            signals = {"particle/bright": sc.rendered.particle,
                       "particle/dark (inverted)": 1.0 - sc.rendered.particle,
                       "particle/bright field (clipped bg)": bf.rendered.particle,
                       "fringe only": sc.rendered.fringe}
            for name, img in signals.items():
                t = time.perf_counter()
                det = detect.disks(img, radius_range=(18, 30))
                dt = time.perf_counter() - t
                tr = bf.packing.disks if "bright field" in name else truth
                extra = fringe_misses(det, truth, seed) if name == "fringe only" else {}
                rows.append({"signal": name, "noise": noise, "seed": seed, "time_s": dt,
                             **match(det, tr), **extra})
                if seed == seeds[0] and noise in (0.05, 0.2):
                    tag = name.split(" (")[0].replace("/", "_").replace(" ", "-")
                    overlay(img, det, out / f"synth_{tag}_{noise}.png")
            t = time.perf_counter()
            hb = hough_baseline(sc.rendered.particle, (18, 30))
            rows.append({"signal": "particle, plain cv2 Hough", "noise": noise, "seed": seed,
                         "time_s": time.perf_counter() - t, **match(hb, truth)})
    df = pd.DataFrame(rows)
    agg = df.groupby(["signal", "noise"], sort=False).agg(
        recall=("recall", "min"), precision=("precision", "min"),
        centre_rms=("centre_rms", "max"), radius_rms=("radius_rms", "max"),
        radius_bias=("radius_bias", "mean"), time_s=("time_s", "median")).reset_index()
    print("\nsynthetic jammed scenes, 200 bidisperse disks r = 20/28 px, blur 1 px "
          f"(worst of {len(seeds)} seeds):")
    print(agg.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    fr = df[df.signal == "fringe only"].groupby("noise").agg(
        missed=("missed", "sum"), missed_rim_lit=("missed_rim_lit", "sum"),
        missed_rim_dark=("missed_rim_dark", "sum"), found_rim_lit=("found_rim_lit", "mean"))
    print("\nfringe-only misses (all seeds): rim lit = > 25 % of the rim (0.85 r) above 0.1 "
          "on the noise-free fringe render; rim dark = < 5 %")
    print(fr.to_string(float_format=lambda v: f"{v:.3f}"))
    return agg.to_dict(orient="records")


def fringe_misses(det, truth, seed):
    """Of the disks missed on the fringe-only image, how many show fringe light at the rim
    (on the noise-free render of the same scene): dict of counts."""
    from synthetic_images import RenderOptions, make_scene
    clean = make_scene("jammed", n=200, radii=(20.0, 28.0), render=RenderOptions(
        layout="paired", noise=0.0, blur_sigma=1.0, polarity="dark", bit_depth=8), rng=seed)
    f = clean.rendered.fringe.astype(np.float32)
    xs, ys, rs = (truth[c].to_numpy(float) for c in (schema.X, schema.Y, schema.R))
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    mx = (xs[:, None] + 0.85 * rs[:, None] * np.cos(t)).astype(np.float32)
    my = (ys[:, None] + 0.85 * rs[:, None] * np.sin(t)).astype(np.float32)
    rim = cv2.remap(f, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=float("nan"))
    lit = np.nanmean(rim > 0.1, axis=1)
    if len(det):
        d, _ = cKDTree(det[[schema.X, schema.Y]].to_numpy()).query(np.c_[xs, ys])
        found = d < 0.5 * rs
    else:
        found = np.zeros(len(xs), bool)
    return {"missed": int((~found).sum()), "missed_rim_lit": int((~found & (lit > 0.25)).sum()),
            "missed_rim_dark": int((~found & (lit < 0.05)).sum()),
            "found_rim_lit": float(lit[found].mean()) if found.any() else float("nan")}


# ---------------------------------------------------------------------------------------
# speed: one core, growth with image size and disk count
# ---------------------------------------------------------------------------------------

# the speed cases are ideal disk images (synthetic_images.ideal, as the detect tests use)


def _local_scene(shape, n, radii, rng):
    """Touching bidisperse disks (attach each to an earlier one), rendered with blur 1 px."""
    xs, ys, rs = touching_packing(n, radii, shape, rng=rng)
    img = render_disks(xs, ys, rs, shape, noise=0.05, rng=rng)
    return img, pd.DataFrame({schema.X: xs, schema.Y: ys, schema.R: rs})


def _time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        res = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), float(np.median(ts)), res


def load_baseline(path):
    """An earlier detect/detector.py loaded as photoelastic.detect.detector_baseline."""
    spec = importlib.util.spec_from_file_location("photoelastic.detect.detector_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def bench_speed(quick=False, baseline=None):
    cv2.setNumThreads(1)
    rep = 3
    rows = []
    # (H, W), n disks, radii: the 4 MP / ~500 disk target, then size and count series
    cases = [((1700, 2400), 520, (34.0, 44.0)),
             ((600, 800), 60, (34.0, 44.0)), ((1200, 1600), 240, (34.0, 44.0)),
             ((2400, 3400), 1040, (34.0, 44.0)),
             ((1700, 2400), 130, (68.0, 88.0)), ((1700, 2400), 2000, (17.0, 22.0))]
    for shape, n, radii in cases[:3] if quick else cases:
        img, truth = _local_scene(shape, n, radii, rng=1)
        rr = (0.9 * radii[0], 1.1 * radii[1])
        for pol in ("auto", "bright", "auto+pixel fit"):
            mods = [("", detect)] + ([("baseline ", baseline)] if baseline is not None
                                     and pol != "auto+pixel fit" else [])
            for tag, mod in mods:
                # this scene (5 % noise) is below the pixel fit's "auto" level: forced on
                kw = ({"polarity": "auto", "pixel_fit": True} if pol == "auto+pixel fit"
                      else {"polarity": pol})
                tmin, tmed, det = _time(functools.partial(mod.disks, img, radius_range=rr,
                                                          **kw), rep)
                m = match(det, truth)
                rows.append({"H": shape[0], "W": shape[1], "MP": shape[0] * shape[1] / 1e6,
                             "disks": len(truth), "r": f"{radii[0]:.0f}/{radii[1]:.0f}",
                             "polarity": tag + pol, "t_min_s": tmin, "t_median_s": tmed,
                             "recall": m["recall"], "centre_rms": m.get("centre_rms")})
        tmin, tmed, hb = _time(functools.partial(hough_baseline, img, rr), rep)
        m = match(hb, truth)
        rows.append({"H": shape[0], "W": shape[1], "MP": shape[0] * shape[1] / 1e6,
                     "disks": len(truth), "r": f"{radii[0]:.0f}/{radii[1]:.0f}",
                     "polarity": "cv2 Hough", "t_min_s": tmin, "t_median_s": tmed,
                     "recall": m["recall"], "centre_rms": m.get("centre_rms")})
    df = pd.DataFrame(rows)
    # the machine may be shared: a ratio to plain Hough measured in the same run is steadier
    hough = df[df.polarity == "cv2 Hough"].set_index(["H", "W", "disks"])["t_min_s"]
    df["x_hough"] = [row.t_min_s / hough.loc[(row.H, row.W, row.disks)]
                     for row in df.itertuples()]
    if baseline is not None:
        base = {(row.H, row.W, row.disks, row.polarity.removeprefix("baseline ")): row.t_min_s
                for row in df.itertuples() if row.polarity.startswith("baseline ")}
        df["x_baseline"] = [row.t_min_s / base.get((row.H, row.W, row.disks, row.polarity), np.nan)
                            for row in df.itertuples()]
    print("\nspeed, one core (cv2.setNumThreads(1)), load average "
          f"{' '.join(f'{v:.1f}' for v in os.getloadavg())}:")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    return df.to_dict(orient="records")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/detect_bench"))
    ap.add_argument("--only", choices=["synth", "real", "speed"], default=None)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="an earlier detect.py to time against in the same run")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    cv2.setNumThreads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    res = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                       "numpy": np.__version__, "opencv": cv2.__version__}}
    if args.only in (None, "synth"):
        res["synth"] = bench_synth(args.out, quick=args.quick)
    if args.only in (None, "real"):
        res["real"] = bench_real(args.out)
    if args.only in (None, "speed"):
        base = load_baseline(args.baseline) if args.baseline else None
        res["speed"] = bench_speed(quick=args.quick, baseline=base)
    (args.out / "bench_detect.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
