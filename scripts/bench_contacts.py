"""Benchmark of photoelastic.contacts: accuracy (contact F1) and speed.

Accuracy: synthetic jammed scenes (synthetic_images, bidisperse touching disks, blur
1 px, 8-bit), noise 5 %..20 %, dark and bright field, with the truth disks and with
the disks found by photoelastic.detect on the particle image. Detected disks are
matched one-to-one to truth disks by nearest neighbour (within half their radius), and
contacts by their (i, j) pair; wall contacts count too (j = wall id).
Speed: find_contacts on a ~4-megapixel frame with ~500 disks of radius ~50 px, with
and without a precomputed G^2 map (median of several runs, one core).

Sweep (--sweep SEEDS): the faint-touch level (touch_threshold 0..4 sigmas and the second
level off) over the same scene kinds for several seeds, truth and detected disks: mean and
least F1 per noise level (how TOUCH_THRESHOLD was chosen and checked, docs/contacts.md).

Force fit (--fit SEEDS): F1 without and with the third validation level
(``force_fit``, photoelastic.forcefit) on the same scene kinds, detected disks, and the time
the fit adds per frame.

Run: .venv/bin/python scripts/bench_contacts.py [--quick] [--sweep 1,2,3] [--fit 1,2,3]
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import time

import numpy as np

from photoelastic import detect, find_contacts, g2_map, schema
from photoelastic.schema import CONTRAST, FIT_EVIDENCE
from synthetic_images import scenes
from synthetic_images.truth import match_disks

render = importlib.import_module("synthetic_images.render")


def _pairs(out, idmap=None):
    res = []
    for i, j in zip(out[schema.I].to_numpy(), out[schema.J].to_numpy()):
        if idmap is not None:
            i = idmap.get(int(i), -10**9)
            j = idmap.get(int(j), -10**9) if j >= 0 else int(j)
        res.append((min(int(i), int(j)), max(int(i), int(j))) if j >= 0 else (int(i), int(j)))
    return res


def _f1(out, truth, idmap=None, threshold=None, ignore=frozenset()):
    """F1, precision, recall of the valid rows against ``truth`` (a set of pairs);
    pairs in ``ignore`` (truth contacts too faint to see) count neither way. With a
    ``threshold``, rows count as valid by ``contrast > threshold`` alone (a threshold sweep);
    by default the ``valid`` column decides (every rule of find_contacts)."""
    pairs = _pairs(out, idmap)
    keep = np.array([p not in ignore for p in pairs], dtype=bool)
    hit = np.array([p in truth for p in pairs], dtype=bool)[keep]
    if threshold is None:
        val = out[schema.VALID].to_numpy(dtype=bool)[keep]
    else:
        val = (np.nan_to_num(out[CONTRAST].to_numpy(), nan=-np.inf) > threshold)[keep]
    n_truth = len(truth - set(ignore))
    tp = int((val & hit).sum())
    prec = tp / max(int(val.sum()), 1)
    rec = tp / max(n_truth, 1)
    return 2 * tp / max(int(val.sum()) + n_truth, 1), prec, rec


def _faint(sc, min_order_px=1.0):
    """Truth contacts whose force / f_sigma is below ``min_order_px`` px: the fringe
    order at 3 px from them is below ~0.2 (THEORY.md section 3)."""
    c = sc.packing.contacts
    f = np.hypot(c[schema.FX].to_numpy(), c[schema.FY].to_numpy())
    f_px = f / sc.options.f_sigma * sc.options.px_per_m
    pairs = _pairs(c)
    return {p for p, v in zip(pairs, f_px) if v < min_order_px}


def _scene(radii, n, noise, pol, seed):
    return scenes.make_scene("jammed", n=n, radii=radii, render=render.RenderOptions(
        layout="paired", noise=noise, blur_sigma=1.0, polarity=pol, bit_depth=8), rng=seed)


def _detected(sc, radii):
    """Disks detected on the scene's particle image, the map of their ids to truth ids
    (synthetic_images.truth.match_disks) and the matched centre errors, px."""
    td = sc.packing.disks
    dd = detect.disks(sc.rendered.particle, radius_range=(0.8 * radii[0], 1.2 * radii[1]))
    ti, di = match_disks(dd, td[schema.X], td[schema.Y], td[schema.R])
    idmap = dict(zip(dd[schema.ID].to_numpy()[di].tolist(), td[schema.ID].to_numpy()[ti].tolist()))
    err = np.hypot(dd[schema.X].to_numpy()[di] - td[schema.X].to_numpy()[ti],
                   dd[schema.Y].to_numpy()[di] - td[schema.Y].to_numpy()[ti])
    return dd, idmap, err


def accuracy(quick: bool) -> None:
    print("| radii px | n | noise | field | disks | F1 | precision | recall | F1 visible |")
    print("|---|---|---|---|---|---|---|---|---|")
    cases = [((20.0, 28.0), 200), ((40.0, 60.0), 100)] if not quick else [((20.0, 28.0), 120)]
    for radii, n in cases:
        for noise in (0.05, 0.1, 0.2):
            for pol in ("dark", "bright"):
                sc = _scene(radii, n, noise, pol, 1)
                truth = set(_pairs(sc.packing.contacts))
                faint = _faint(sc)
                img, td = sc.rendered.fringe, sc.packing.disks
                out = find_contacts(td, img, walls=sc.packing.walls)
                f1, p, r = _f1(out, truth)
                f1v = _f1(out, truth, ignore=faint)[0]
                print(f"| {radii[0]:.0f}/{radii[1]:.0f} | {n} | {noise:.2f} | {pol} | truth | "
                      f"{f1:.3f} | {p:.3f} | {r:.3f} | {f1v:.3f} "
                      f"({len(faint)}/{len(truth)} faint) |")
                dd, idmap, err = _detected(sc, radii)
                if not idmap:
                    print(f"| {radii[0]:.0f}/{radii[1]:.0f} | {n} | {noise:.2f} | {pol} | "
                          f"detected: none matched ({len(dd)} found) | - | - | - | - |")
                    continue
                out = find_contacts(dd, img, walls=sc.packing.walls)
                f1, p, r = _f1(out, truth, idmap)
                f1v = _f1(out, truth, idmap, ignore=faint)[0]
                print(f"| {radii[0]:.0f}/{radii[1]:.0f} | {n} | {noise:.2f} | {pol} | detected "
                      f"({len(idmap)}/{len(td)}, median centre error "
                      f"{np.median(err):.2f} px) | {f1:.3f} | {p:.3f} | {r:.3f} | "
                      f"{f1v:.3f} |", flush=True)


def speed(quick: bool) -> None:
    n = 500 if not quick else 150
    sc = scenes.make_scene("jammed", n=n, radii=(45.0, 55.0), render=render.RenderOptions(
        layout="paired", noise=0.05, blur_sigma=1.0, polarity="dark", bit_depth=8), rng=2)
    img, d = sc.rendered.fringe, sc.packing.disks
    t0 = time.perf_counter()
    g2 = g2_map(img)
    t_g2 = time.perf_counter() - t0
    runs = {"without g2 map": {}, "with precomputed g2 map": {"g2": g2}}
    print(f"frame {img.shape[1]}x{img.shape[0]} px ({img.size / 1e6:.1f} MP), {len(d)} disks")
    for name, kw in runs.items():
        ts = []
        for _ in range(7):
            t0 = time.perf_counter()
            out = find_contacts(d, img, walls=sc.packing.walls, **kw)
            ts.append(time.perf_counter() - t0)
        print(f"find_contacts {name}: median {np.median(ts) * 1e3:.1f} ms over 7 runs "
              f"({len(out)} candidates)")
    print(f"(photo.g2_map of the frame, for reference: {t_g2 * 1e3:.0f} ms)")
    t0 = time.perf_counter()
    out = find_contacts(d, img, walls=sc.packing.walls, g2=g2, force_fit=True)
    t_fit = time.perf_counter() - t0
    print(f"find_contacts with force_fit (one run): {t_fit:.1f} s, "
          f"{_fitted_disks(out)} disks fitted, {int(out[schema.VALID].sum())} valid")


SWEEP_LEVELS = (None, 0.0, 1.0, 2.0, 3.0, 4.0)


def sweep(seeds: list[int]) -> None:
    rows = []
    for seed in seeds:
        for radii, n in [((20.0, 28.0), 200), ((40.0, 60.0), 100)]:
            for noise in (0.05, 0.1, 0.2):
                for pol in ("dark", "bright"):
                    sc = _scene(radii, n, noise, pol, seed)
                    truth, td = set(_pairs(sc.packing.contacts)), sc.packing.disks
                    dd, idmap, _ = _detected(sc, radii)
                    for src, disks, im in (("truth", td, None), ("detected", dd, idmap)):
                        for level in SWEEP_LEVELS:
                            out = find_contacts(disks, sc.rendered.fringe,
                                                walls=sc.packing.walls, touch_threshold=level)
                            f1, p, _ = _f1(out, truth, im)
                            rows.append((src, noise, level, f1, p))
    print(f"faint-touch level sweep, seeds {seeds}: mean F1 (least F1, least precision) over "
          f"{2 * 2 * len(seeds)} scenes per cell")
    print("| disks | noise | " + " | ".join("off" if v is None else f"{v:g} sigma"
                                           for v in SWEEP_LEVELS) + " |")
    print("|---|---|" + "---|" * len(SWEEP_LEVELS))
    for src in ("truth", "detected"):
        for noise in (0.05, 0.1, 0.2):
            cells = []
            for level in SWEEP_LEVELS:
                sel = [(f, p) for s_, nz, lv, f, p in rows
                       if s_ == src and nz == noise and lv == level]
                f1s, ps = np.array(sel).T
                cells.append(f"{f1s.mean():.4f} ({f1s.min():.3f}, {ps.min():.3f})")
            print(f"| {src} | {noise:.2f} | " + " | ".join(cells) + " |", flush=True)


def fit_table(seeds: list[int], quick: bool, fit_radius: float = 32.0) -> None:
    """F1 of detected disks' contacts without and with force_fit, per scene kind."""
    cases = [((20.0, 28.0), 200), ((40.0, 60.0), 100)] if not quick else [((20.0, 28.0), 120)]
    rows = []
    print("| radii px | noise | field | seed | F1 | F1 force_fit | false contacts | with fit | "
          "fitted disks | fit s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for radii, n in cases:
        for noise in (0.05, 0.1, 0.2):
            for pol in ("dark", "bright"):
                for seed in seeds:
                    sc = _scene(radii, n, noise, pol, seed)
                    truth = set(_pairs(sc.packing.contacts))
                    dd, idmap, _ = _detected(sc, radii)
                    base = find_contacts(dd, sc.rendered.fringe, walls=sc.packing.walls)
                    t0 = time.perf_counter()
                    fit = find_contacts(dd, sc.rendered.fringe, walls=sc.packing.walls,
                                        force_fit=True, fit_radius=fit_radius)
                    dt = time.perf_counter() - t0
                    f0, p0, _ = _f1(base, truth, idmap)
                    f1, p1, _ = _f1(fit, truth, idmap)
                    fp0 = _false(base, truth, idmap)
                    fp1 = _false(fit, truth, idmap)
                    nfit = _fitted_disks(fit)
                    rows.append((radii, noise, pol, f0, f1, fp0, fp1))
                    print(f"| {radii[0]:.0f}/{radii[1]:.0f} | {noise:.2f} | {pol} | {seed} | "
                          f"{f0:.4f} | {f1:.4f} | {fp0} | {fp1} | {nfit} | {dt:.1f} |",
                          flush=True)
    print()
    print("| radii px | noise | mean F1 | mean F1 force_fit | least F1 force_fit | "
          "false contacts per scene (without, with) |")
    print("|---|---|---|---|---|---|")
    for radii, _ in cases:
        for noise in (0.05, 0.1, 0.2):
            sel = np.array([(f0, f1, a, b) for rd, nz, _, f0, f1, a, b in rows
                            if rd == radii and nz == noise])
            print(f"| {radii[0]:.0f}/{radii[1]:.0f} | {noise:.2f} | {sel[:, 0].mean():.4f} | "
                  f"{sel[:, 1].mean():.4f} | {sel[:, 1].min():.4f} | "
                  f"{sel[:, 2].mean():.2f}, {sel[:, 3].mean():.2f} |")


def _false(out, truth, idmap):
    val = out[schema.VALID].to_numpy(dtype=bool)
    return int(sum(1 for p, v in zip(_pairs(out, idmap), val) if v and p not in truth))


def _fitted_disks(out):
    t = out[out[FIT_EVIDENCE].notna()]
    return len(set(t[schema.I]) | set(t.loc[t[schema.J] >= 0, schema.J]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small scenes only")
    ap.add_argument("--sweep", metavar="SEEDS", default=None,
                    help="comma-separated seeds: sweep the faint-touch level instead")
    ap.add_argument("--fit", metavar="SEEDS", default=None,
                    help="comma-separated seeds: F1 without and with force_fit instead")
    ap.add_argument("--fit-radius", type=float, default=32.0,
                    help="with --fit: contacts.fit_radius, px (the fit's block-averaging)")
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cpus, numpy {np.__version__}")
    if args.sweep:
        sweep([int(v) for v in args.sweep.split(",")])
        return 0
    if args.fit:
        fit_table([int(v) for v in args.fit.split(",")], args.quick, args.fit_radius)
        return 0
    speed(args.quick)
    accuracy(args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
