#!/usr/bin/env python
"""End-to-end chain recovery on scenes with chains planted along the predicted characteristics.

Usage: python scripts/bench_planted.py [--seeds 30] [--first-seed 1] [--n 100] [--rotate 40]
                                      [--overlap 0.06] [--control load|rays|turned]

Per seed: a jammed packing (synthetic_images) with a point load on the top-centre disk ->
characteristics traced from the TRUE geometry -> chains planted along them
(``make_scene("planted", curves="characteristics")``) -> rendered (channels, noise 0.02) ->
written as a scene folder -> the full pipeline (``pipeline.process_frame`` with the scene's
config.toml: detection, contacts, G^2, fabric from the DETECTED geometry, trace, chains with
the default rule, score), and the same outputs re-extracted with Peters et al.'s rule
(PETERS) and scored with the stage functions. Control (``--control``): one straight chain
from the load point along the load direction (``straight="load"``, default); ``rays``: two
straight rays, one each side of the load direction, as far from the prediction as the
packing allows (``straight=True``); ``turned``: the predicted curves turned by ``rotate``
degrees towards the load direction. Each frame also gets the F1 of its planted chains
themselves against the prediction (``truth.planted_chains``): the ceiling along the
prediction, and on a control the F1 a correct extractor gets. Prints the machine and a
Markdown table: grain Jaccard of each planted chain (>= 3 grains) with its best
extracted chain (detected grains matched to truth by nearest centre within 0.5 r), the
frame's F1 per width, skill per null, the agreement of the pipeline's rays with the truth
rays, the Peters variant, seconds; then per-rotation summaries over all scored frames and
over those whose two planted chains both have >= 3 grains (the extractor's min_grains: a
shorter planted chain cannot be recovered, which caps F1 at 0.5 by construction).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from photoelastic import (
    chains,
    list_frames,
    load_config,
    process_frame,
    read_frame_outputs,
    resolve_loads,
    schema,
    score_frame,
    valid_only,
)
from photoelastic.score import buffer_scores
from synthetic_images.truth import planted_chains, planted_jaccards

scenes = importlib.import_module("synthetic_images.scenes")
render = importlib.import_module("synthetic_images.render")
NULLS = ("straight", "fixed30", "random_walk")
#: observed_chains options of Peters et al.'s rule (the brightest neighbour, no strength floor)
PETERS = dict(chains.PETERS_RULE)


def prediction_agreement(truth_curves, od: Path, rotate: float) -> list[float]:
    """F1 at w = 1 d of each pipeline ray (detected geometry) with the truth-geometry ray
    it was planted from (without rotation), best match; diagnostic of the trace's input."""
    if rotate or not (od / schema.CURVES_FILE).exists():
        return []
    cur = pd.read_csv(od / schema.CURVES_FILE)
    d = 2.0 * float(pd.read_csv(od / schema.DISKS_FILE)[schema.R].mean())
    out = []
    for _, g in cur.groupby([schema.LOAD, schema.BRANCH]):
        xy = g.sort_values(schema.STEP)[[schema.X, schema.Y]].to_numpy()
        if len(xy) < 2:
            continue
        out.append(max(buffer_scores(xy, np.asarray(t), width=d)["f1"] for t in truth_curves))
    return out


def stage_inputs(od: Path, cfg) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame,
                                          pd.DataFrame, list]:
    """(disks, valid contacts, resolved loads, curves, the tracer's per-load splits) of a
    frame's pipeline outputs ``od``: what the chain and score stages take."""
    data = read_frame_outputs(od)
    det = data.disks
    vc = valid_only(data.contacts)
    loads = resolve_loads([dataclasses.asdict(ld) for ld in cfg.loads], det, vc)
    return det, vc, loads, data.curves, data.load_traces or []


def planted_scene(seed: int, *, n: int = 100, rotate: float = 0.0,
                  background: float | None = None, width: float | None = None,
                  field: str = "grain", overlap: float = 0.06, straight: bool | str = True,
                  scene_kw: dict | None = None):
    """The bench's scene of one seed (chains along the prediction, or its control)."""
    opts = render.RenderOptions(layout="channels", noise=0.02)
    return scenes.make_scene("planted", n=n, radii=(20.0, 28.0), rng=seed, render=opts,
                             loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}],
                             curves="characteristics", rotate_deg=rotate, field=field,
                             overlap=overlap,
                             **({"straight": straight} if straight and rotate else {}),
                             **(scene_kw or {}),
                             **({} if background is None else {"background": background}),
                             **({} if width is None else {"width": width}))


def run_scene(seed: int, *, n: int = 100, rotate: float = 0.0, work: Path,
              background: float | None = None, validate: bool = True,
              width: float | None = None, field: str = "grain",
              overlap: float = 0.06, straight: bool | str = True,
              scene_kw: dict | None = None, force_fit: bool = False) -> dict:
    t0 = time.perf_counter()
    sc = planted_scene(seed, n=n, rotate=rotate, background=background, width=width,
                       field=field, overlap=overlap, straight=straight, scene_kw=scene_kw)
    folder = scenes.write_scene(sc, work / f"scene_{seed}_{rotate:g}")
    cfg = load_config(folder / "config.toml")
    cfg.contacts.validate = validate
    cfg.contacts.force_fit = force_fit
    cfg.trace.field = field
    ref = list_frames([str(folder)], layout=cfg.input.layout)[0]
    res = process_frame(ref, cfg, work / f"out_{seed}_{rotate:g}")
    od = work / f"out_{seed}_{rotate:g}" / ref.name
    row = {"seed": seed, "rotate": rotate, "status": res.row["status"],
           "members": [len(m) for m in sc.packing.info["chain_members"]],
           "sep": sc.packing.info.get("control_sep_deg", np.inf)}
    if res.row["status"] != schema.STATUS_OK or not (od / schema.SCORE_FILE).exists():
        row["error"] = res.row.get("error")
        return row
    score = json.loads((od / schema.SCORE_FILE).read_text())
    det, vc, loads, curves, traces = stage_inputs(od, cfg)
    ch = pd.read_csv(od / schema.CHAINS_FILE) if (od / schema.CHAINS_FILE).exists() else \
        pd.DataFrame(columns=[schema.CHAIN, schema.DISK])
    row["pred_vs_truth_f1"] = prediction_agreement(sc.params["curves"], od, rotate)
    row.update({"jaccard": planted_jaccards(sc.packing, det, ch), "scored": score["scored"],
                "f1": score.get("f1") or {}, "skill": score.get("skill") or {},
                "skill_best": score.get("skill_vs_best_null") or {},
                "n_chains": score.get("n_chains"), "n_rays": score.get("n_rays"),
                "seconds": time.perf_counter() - t0})
    # the same frame with Peters' rule (chains.strength, min_ratio, branch_ratio in a run
    # config; re-extracted here from the same outputs), and the planted chains themselves
    # (truth.planted_chains): what an extractor
    # that recovers them exactly scores against the prediction, its ceiling along it and
    # on a control how far "elsewhere" the planted chains are
    own = score_frame(curves, planted_chains(sc.packing, det), det, vc, loads, n_walks=1,
                      rng=cfg.score.rng, load_traces=traces)
    row["oracle_f1"] = (own.get("f1") or {}).get("1")
    rch = chains.observed_chains(det, vc, loads, **PETERS)
    rs = score_frame(curves, rch, det, vc, loads, n_walks=cfg.score.n_walks, rng=cfg.score.rng,
                     load_traces=traces)
    row.update({"jaccard_peters": planted_jaccards(sc.packing, det, rch),
                "f1_peters": rs.get("f1") or {},
                "skill_best_peters": rs.get("skill_vs_best_null") or {}})
    return row


def _f(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--rotate", type=float, default=40.0,
                    help="control: least angle asked between the control chains and the "
                         "prediction (a warning below it), or the turn of --control turned")
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--overlap", type=float, default=0.06,
                    help="mean overlap of the jammed packing, mean radii (sets z)")
    ap.add_argument("--control", choices=("load", "rays", "turned"), default="load",
                    help="control scenes: one straight chain along the load direction "
                         "(default), two straight rays as far from the prediction as the "
                         "packing allows, or the predicted curves turned by --rotate "
                         "towards the load")
    ap.add_argument("--force-fit", action="store_true",
                    help="validate contacts with the force fit too (contacts.force_fit)")
    ap.add_argument("--min-force", type=float, default=None,
                    help="plant with this floor on every contact's normal force (units of "
                         "the chain force; plant_chains' min_force; default the scenes' "
                         "PLANTED_MIN_FORCE)")
    ap.add_argument("--no-floor", action="store_true",
                    help="plant without the floor (the least-squares balance alone)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    import cv2
    cv2.setNumThreads(1)
    print(f"machine: {platform.platform()}, {os.cpu_count()} cpus, python "
          f"{platform.python_version()}, numpy {np.__version__}")
    with tempfile.TemporaryDirectory() as tmp:
        rows = [run_scene(s, n=a.n, rotate=rot, work=Path(tmp), overlap=a.overlap,
                          straight={"load": "load", "rays": True, "turned": False}[a.control],
                          force_fit=a.force_fit,
                          scene_kw={"min_force": None} if a.no_floor
                          else None if a.min_force is None
                          else {"min_force": a.min_force})
                for rot in (0.0, a.rotate)
                for s in range(a.first_seed, a.first_seed + a.seeds)]
    print("| rotate | seed | grains per planted chain | Jaccard (chains >= 3 grains) | F1 w=0.5 "
          "| F1 w=1 | skill w=1 straight / fixed30 / random_walk | best null w=1 "
          "| rays vs truth rays F1 | planted chains' own F1 w=1 "
          "| Peters: Jaccard / F1 w=1 / best null w=1 | s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "f1" not in r:
            print(f"| {r['rotate']:g} | {r['seed']} | {r['members']} | failed: {r.get('error')} "
                  "| | | | | |")
            continue
        sk = " / ".join(_f((r["skill"].get(nl) or {}).get("1")) for nl in NULLS)
        print(f"| {r['rotate']:g} | {r['seed']} | {r['members']} | "
              f"{', '.join(f'{j:.2f}' for j in r['jaccard']) or '-'} | {_f(r['f1'].get('0.5'))} | "
              f"{_f(r['f1'].get('1'))} | {sk} | {_f(r['skill_best'].get('1'))} | "
              f"{', '.join(f'{v:.2f}' for v in r['pred_vs_truth_f1']) or '-'} | "
              f"{_f(r['oracle_f1'])} | "
              f"{', '.join(f'{j:.2f}' for j in r['jaccard_peters']) or '-'} / "
              f"{_f(r['f1_peters'].get('1'))} / {_f(r['skill_best_peters'].get('1'))} | "
              f"{r['seconds']:.1f} |")
    for rot, qual in ((0.0, False), (0.0, True), (a.rotate, False), (a.rotate, True)):
        sub = [r for r in rows if r["rotate"] == rot and r.get("scored")
               and (not qual or min(r["members"]) >= 3)
               and (not qual or not rot or r.get("sep", np.inf) >= rot)]
        if not sub:
            continue
        js = [j for r in sub for j in r["jaccard"]]
        f1 = [r["f1"].get("1") for r in sub if r["f1"].get("1") is not None]
        tag = (" (qualifying: planted chains >= 3 grains" +
               (f", >= {rot:g} deg from the prediction)" if rot else ")")) if qual else ""
        line = (f"rotate {rot:g}{tag}: "
                f"{len(sub)} scored frames ({', '.join(str(r['seed']) for r in sub)}); "
                f"F1 w=1 >= 0.9: {sum((r['f1'].get('1') or 0) >= 0.9 for r in sub)}, "
                f"<= 0.3: {sum((r['f1'].get('1') or 0) <= 0.3 for r in sub)}; Jaccard mean "
                f"{np.mean(js) if js else float('nan'):.2f}, >= 0.9: "
                f"{sum(j >= 0.9 for j in js)}/{len(js)}; F1 w=1 mean {np.mean(f1):.2f}, "
                f"min {np.min(f1):.2f}")
        for nl in NULLS:
            s = [(r["skill"].get(nl) or {}).get("1") for r in sub]
            s = [v for v in s if v is not None]
            line += (f"; skill {nl} w=1 mean {np.mean(s):.2f} min {np.min(s):.2f} "
                     f"max {np.max(s):.2f}")
        sb = [r["skill_best"].get("1") for r in sub if r["skill_best"].get("1") is not None]
        line += f"; skill vs best null w=1 mean {np.mean(sb):.2f} max {np.max(sb):.2f}"
        jr = [j for r in sub for j in r["jaccard_peters"]]
        fr = [r["f1_peters"].get("1") for r in sub if r["f1_peters"].get("1") is not None]
        jm = np.mean(jr) if jr else float("nan")
        line += (f"; Peters' rule {PETERS}: Jaccard mean {jm:.2f}"
                 f", >= 0.9: {sum(j >= 0.9 for j in jr)}/{len(jr)}, F1 w=1 mean {np.mean(fr):.2f}")
        orc = [r["oracle_f1"] for r in sub if r.get("oracle_f1") is not None]
        if orc:
            line += (f"; planted chains' own F1 w=1 mean {np.mean(orc):.2f}, <= 0.3: "
                     f"{sum(v <= 0.3 for v in orc)}, >= 0.9: {sum(v >= 0.9 for v in orc)}")
        ag = [v for r in sub for v in r["pred_vs_truth_f1"]]
        if ag:
            line += f"; pipeline rays vs truth rays F1 w=1 mean {np.mean(ag):.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
