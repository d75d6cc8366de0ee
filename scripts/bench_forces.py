#!/usr/bin/env python
"""Benchmark: contact forces fitted to the fringes against the mechanics' true forces.

Scenes: ``synthetic_images.physical.physical_scene`` (frictional static equilibrium, a point or
bar load; n = ``--n`` disks, 5 % gaussian noise, dark and bright field), the configurations of
scripts/bench_physical_chains.py with a closed boundary (box and box under gravity) for
mu in {0, 0.1, 0.3, 0.5, 1.0}, nearly isostatic and over-constrained, point and line load
(``--limit`` of them). Each scene is written as a scene folder, read back as the CLI reads it,
and run through ``analyse_frame(frame, cfg, outputs=("forces",))``: detected disks, validated
contacts, the forces stage with its defaults, newtons from the scene's config (f_sigma,
px_per_mm). Detected disks are matched to truth (``synthetic_images.truth.match_disks``),
contacts by their pair of matched disks (walls by id).

Per scene and over all: the median relative error of fn on contacts carrying >= 10 % of the
mean true contact force (those flagged neither ``saturated``, a disk with more fringes than
G^2 resolves, nor ``suspect``, a disk out of balance; the flagged ones separately), the
median tangential error |ft - ft_true| / fn_true, the fraction of such true contacts that
were fitted at all (a contact not found or not validated has no force), the robust spread
of the pulls (fn - fn_true) / fn_err, and the forces stage's time
per disk (one core, the same run).

Run: .venv/bin/python scripts/bench_forces.py [--n 200] [--limit 40] [--only 0,24] [--json out.json]
[--dump DIR] (``--dump``: each scene's forces-stage inputs and truth pickled into DIR, for
scripts/bench_forces_ab.py: the stage of several trees side by side on the same inputs)
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import logging
import os
import pickle
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_physical_chains as bpc  # noqa: E402

from photoelastic import schema as S  # noqa: E402
from photoelastic.pipeline.stages import analyse_frame  # noqa: E402
from synthetic_images import RenderOptions, write_scene  # noqa: E402
from synthetic_images.physical import physical_scene  # noqa: E402
from synthetic_images.truth import match_disks, normal_tangential  # noqa: E402


def _truth(sc):
    c = sc.packing.contacts
    tn, tt = normal_tangential(sc.packing)
    return {frozenset((int(a), int(b))): (n, t, int(a)) for a, b, n, t in
            zip(c[S.I], c[S.J], tn, tt)}, tn


def _score(sc, data) -> dict:
    truth, tn = _truth(sc)
    big = 0.1 * float(tn.mean())
    t = sc.packing.disks
    det = data.disks
    ti, di = match_disks(det, t[S.X], t[S.Y], t[S.R])
    to_t = {int(det[S.ID].iloc[q]): int(t[S.ID].iloc[k]) for k, q in zip(ti, di)}
    rel, terr, pull, rel_sat, rel_sus = [], [], [], [], []
    f = data.forces
    for a, b, fn, ft, e, sat, sus in zip(f[S.I], f[S.J], f[S.FN], f[S.FT], f[S.FN_ERR],
                                         f[S.SATURATED], f[S.SUSPECT]):
        ta = to_t.get(int(a))
        tb = to_t.get(int(b)) if b >= 0 else int(b)
        hit = truth.get(frozenset((ta, tb))) if ta is not None and tb is not None else None
        if hit is None or hit[0] < big:
            continue
        n, tt, _ = hit       # fn and ft read the same from either disk of the contact
        if sat:              # flagged: more fringes than G^2 resolves on one of its disks
            rel_sat.append(abs(fn - n) / n)
            continue
        if sus:              # flagged: a disk of it out of balance (a fit in a wrong minimum)
            rel_sus.append(abs(fn - n) / n)
            continue
        rel.append(abs(fn - n) / n)
        terr.append(abs(ft - tt) / n)
        if np.isfinite(e) and e > 0:
            pull.append((fn - n) / e)
    z = np.array(pull)
    return {"n_true": int((tn >= big).sum()), "n_fitted": len(rel) + len(rel_sat) + len(rel_sus),
            "n_saturated": len(rel_sat), "n_suspect": len(rel_sus),
            "fn_rel_median_suspect": float(np.median(rel_sus)) if rel_sus else np.nan,
            "fn_rel_median_saturated": float(np.median(rel_sat)) if rel_sat else np.nan,
            "fn_rel_median": float(np.median(rel)) if rel else np.nan,
            "fn_rel_p90": float(np.percentile(rel, 90)) if rel else np.nan,
            "ft_err_median": float(np.median(terr)) if terr else np.nan,
            "pull_spread": float(1.4826 * np.median(np.abs(z - np.median(z)))) if len(z)
            else np.nan,
            "ms_per_disk": 1000.0 * data.timings.get("forces", np.nan) / max(len(det), 1)}


def _dump(folder: Path, k: int, frame, cfg, data, sc) -> None:
    """Scene k's forces-stage inputs (``contact_forces`` arguments, as the stage passes them)
    and its truth, for scripts/bench_forces_ab.py."""
    f, p = cfg.forces, cfg.photo
    to_n = (p.f_sigma / (cfg.input.px_per_mm * 1000.0)
            if p.f_sigma is not None and cfg.input.px_per_mm is not None else None)
    vc = data.contacts[data.contacts[S.VALID].astype(bool)] if S.VALID in data.contacts \
        else data.contacts
    kw = dict(loads=data.loads, blur=p.blur_sigma, cap=f.cap, mu=f.mu, rim=f.rim,
              radius=f.radius, restarts=f.restarts, iters=f.iters, to_newton=to_n,
              consistency=f.consistency, rng=f.rng)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / f"args_{k}.pkl", "wb") as fh:
        pickle.dump(((frame.fringe, data.disks, vc), kw), fh)
    with open(folder / f"truth_{k}.pkl", "wb") as fh:
        pickle.dump((sc.packing, data.disks), fh)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--limit", type=int, default=40)
    ap.add_argument("--only", default=None, help="comma-separated scene indices to run")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--dump", type=Path, default=None)
    a = ap.parse_args(argv)
    only = None if a.only is None else {int(v) for v in a.only.split(",")}
    logging.basicConfig(level=logging.ERROR)
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {platform.platform()}, "
          f"{os.cpu_count()} cpus, python {platform.python_version()}, numpy {np.__version__}")
    configs = list(itertools.product(bpc.MUS, bpc.ZS, bpc.LOADS, ("box", "gravity"),
                                     ("dark", "bright")))[:a.limit]
    recs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (mu, z, load, bound, pol) in enumerate(configs):
            if only is not None and k not in only:
                continue
            kw = bpc._kwargs(mu, z, load, bound, a.n)
            kw["render_options"] = RenderOptions(noise=kw.pop("noise"), polarity=pol)
            sc = None
            for attempt in range(6):
                try:
                    sc = physical_scene(a.seed + 1000 * k + attempt,
                                        **{**kw, "load_ratio": 5.0 / 2 ** (attempt // 2)})
                    break
                except ValueError:
                    continue
            if sc is None:
                print(f"{k}: no packing carried the load")
                continue
            folder = write_scene(sc, Path(tmp) / f"s{k}")
            frame, cfg = bpc._read(folder)
            t0 = time.perf_counter()
            data = analyse_frame(frame, cfg, outputs=("forces",))
            if a.dump is not None and data.forces is not None:
                _dump(a.dump, k, frame, cfg, data, sc)
            wall = time.perf_counter() - t0
            if data.forces is None:
                print(f"{k}: forces skipped: {data.skipped.get('forces')}")
                continue
            rec = {"mu": mu, "z": z, "load": load, "bound": bound, "polarity": pol,
                   "seconds": wall, **_score(sc, data)}
            recs.append(rec)
            print(f"{k:2d} mu {mu:<4} {z:4s} {load:5s} {bound:7s} {pol:6s} fitted "
                  f"{rec['n_fitted']}/{rec['n_true']} ({rec['n_saturated']} flagged saturated, "
                  f"their fn err {rec['fn_rel_median_saturated']:.3f}; {rec['n_suspect']} "
                  f"suspect, {rec['fn_rel_median_suspect']:.3f}) fn err median "
                  f"{rec['fn_rel_median']:.3f} "
                  f"p90 {rec['fn_rel_p90']:.3f} ft err {rec['ft_err_median']:.3f} pulls "
                  f"{rec['pull_spread']:.2f} {rec['ms_per_disk']:.0f} ms/disk", flush=True)
    if not recs:
        return 1
    col = {key: np.array([r[key] for r in recs], float) for key in recs[0]
           if isinstance(recs[0][key], (int, float))}
    print(f"\n{len(recs)} scenes: median over scenes of the median fn error "
          f"{np.nanmedian(col['fn_rel_median']):.3f} (worst scene "
          f"{np.nanmax(col['fn_rel_median']):.3f}); "
          f"ft error {np.nanmedian(col['ft_err_median']):.3f} of fn; fitted "
          f"{col['n_fitted'].sum() / col['n_true'].sum():.3f} of the true contacts >= 10 % of "
          f"the mean, {col['n_saturated'].sum() / max(col['n_fitted'].sum(), 1):.3f} of them "
          f"flagged saturated (their median error "
          f"{np.nanmedian(col['fn_rel_median_saturated']):.3f}), "
          f"{col['n_suspect'].sum() / max(col['n_fitted'].sum(), 1):.3f} flagged suspect "
          f"({np.nanmedian(col['fn_rel_median_suspect']):.3f}); "
          f"pull spread {np.nanmedian(col['pull_spread']):.2f}; "
          f"{np.nanmedian(col['ms_per_disk']):.0f} ms per disk (median; "
          f"{np.nanmax(col['ms_per_disk']):.0f} max)")
    for pol in ("dark", "bright"):
        m = [r for r in recs if r["polarity"] == pol]
        if m:
            print(f"  {pol}: median fn error {np.nanmedian([r['fn_rel_median'] for r in m]):.3f}"
                  f", ft {np.nanmedian([r['ft_err_median'] for r in m]):.3f} ({len(m)} scenes)")
    if a.json:
        a.json.write_text(json.dumps(recs, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
