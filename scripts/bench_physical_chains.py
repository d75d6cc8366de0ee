"""Benchmark: chains the extractor finds in the image against the truth chains of physical scenes.

Scenes (``synthetic_images.physical.physical_scene``, n = ``--n`` (200) disks, aspect 0.6, 5 %
gaussian noise): every combination of friction mu in {0, 0.1, 0.3, 0.5, 1.0}, coordination
("iso": nearly isostatic, frictionless overlap 0.002 / frictional overlap 0.005 thinned towards
z = 3; "over": overlap 0.04, over-constrained), load ("point" on the top-centre disk or "line",
a bar 4 diameters long) and boundary ("box": closed, no gravity, pressure 0.03 N; "gravity":
closed box under gravity 6e-7 N/px^2 (3e-6 left 2 of 16 such scenes a truth chain: the weight
outshines a top load the box can bear); "free": a free surface under gravity 5e-6 N/px^2): 60
configurations x ``--seeds`` (2) packings, seed ``--seed`` + 1000 x configuration + 10 x
repetition (+1, +2, ... when the packing cannot
carry its load: two seeds at each load ratio, the ratio halved twice, so 6 tries; every failure
is counted). Loads are 5 x (free surface: 3 x) the mean disk-disk force of the unloaded
packing.

Each scene is written as a scene folder and its frame read back the way the CLI reads it
(``list_frames`` + ``load_frame`` with the scene's config.toml: one point load per pressed disk
of a bar), then ``photoelastic.analyse_frame(frame, cfg, outputs=("chains",))``, nothing tuned.

Measures, per truth load row (a point load; a bar's pressed disk):
- the longest truth chain from it by the extractor's rule on the true forces (truth/chains.csv,
  rule "extractor"), its length and whether its force decays (the truth contact force of its
  last link / its first link < 0.5);
- its grain Jaccard with the observed chains from the same load (the best of them; detected
  disks matched to truth by ``synthetic_images.truth.match_disks``, an undetected truth grain
  never matches); a load without a truth chain of 3+ grains is counted, not scored;
- per scene: Jaccard >= 0.8 for every load that has a truth chain.

Run: .venv/bin/python scripts/bench_physical_chains.py [--n 200] [--seed 1] [--seeds 2]
     [--limit 60] [--json out.json] [--keep DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import itertools
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.io.frames import load_frame
from photoelastic.io.listing import list_frames
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.stages import analyse_frame
from synthetic_images import write_scene
from synthetic_images.physical import physical_scene
from synthetic_images.truth import match_disks

MUS = (0.0, 0.1, 0.3, 0.5, 1.0)
ZS = ("iso", "over")
LOADS = ("point", "line")
BOUNDS = ("box", "gravity", "free")
PASS = 0.8
LONG = 10


def _kwargs(mu: float, z: str, load: str, bound: str, n: int) -> dict:
    kw: dict = {"n": n, "mu": mu, "load": load, "aspect": 0.6, "noise": 0.05}
    if z == "iso":
        kw.update(overlap=0.002) if mu == 0 else kw.update(overlap=0.005, z_target=3.0)
    else:
        kw.update(overlap=0.04)
    if bound == "gravity":
        kw.update(gravity=6e-7)
    elif bound == "free":
        kw.update(gravity=5e-6, free_surface=True, load_ratio=3.0)
    return kw


def _read(folder: Path):
    cfg = load_config(folder / "config.toml")
    opts = dataclasses.asdict(cfg.input)
    return load_frame(list_frames(folder, **opts)[0], **opts), cfg


def _link_forces(contacts: pd.DataFrame, disks: list[int]) -> list[float]:
    """|f| of the truth contacts between successive chain grains."""
    c = contacts
    f = np.hypot(c[schema.FX], c[schema.FY]).to_numpy()
    key = {frozenset((int(a), int(b))): float(v) for a, b, v in zip(c[schema.I], c[schema.J], f)}
    return [key.get(frozenset((a, b)), np.nan) for a, b in zip(disks, disks[1:])]


def _score(sc, folder: Path, data) -> list[dict]:
    t = sc.packing.disks
    truth = sc.truth_tables["chains"]
    truth = truth[truth["rule"] == "extractor"]
    peters = sc.truth_tables["chains"]
    peters = peters[peters["rule"] == "peters"]
    det = data.disks if data.disks is not None else pd.DataFrame(columns=[schema.ID])
    ti, di = match_disks(det, t[schema.X], t[schema.Y], t[schema.R]) if len(det) else \
        (np.zeros(0, int), np.zeros(0, int))
    to_truth = {int(det[schema.ID].iloc[q]): int(t[schema.ID].iloc[k]) for k, q in zip(ti, di)}
    obs = data.chains if data.chains is not None else pd.DataFrame(
        columns=[schema.CHAIN, schema.LOAD, schema.DISK])
    src = {}
    if data.loads is not None and len(data.loads):
        ids = data.loads[schema.LOAD].to_numpy(int)
        srcs = data.loads["source"].to_numpy(int) if "source" in data.loads else ids
        src = dict(zip(ids.tolist(), srcs.tolist()))
    observed: dict[int, list[set]] = {}
    for (_, ld), g in obs.groupby([schema.CHAIN, schema.LOAD]):
        members = {to_truth.get(int(d), -1 - int(d)) for d in g[schema.DISK]}
        observed.setdefault(src.get(int(ld), int(ld)), []).append(members)
    rows = []
    for _, ld in sc.packing.loads.iterrows():
        k = int(ld[schema.LOAD])
        mine = truth[truth[schema.LOAD] == k]
        pet = peters[peters[schema.LOAD] == k]
        row = {"load": k, "truth_len": 0, "peters_len": int(pet.groupby(schema.CHAIN).size()
                                                             .max()) if len(pet) else 0,
               "jaccard": np.nan, "decay": np.nan, "observed": len(observed.get(k, []))}
        if len(mine):
            sizes = mine.groupby(schema.CHAIN).size()
            best = mine[mine[schema.CHAIN] == sizes.idxmax()].sort_values(schema.ORDER)
            members = best[schema.DISK].astype(int).tolist()
            tset = set(members)
            jac = max((len(tset & o) / len(tset | o) for o in observed.get(k, [])),
                      default=0.0)
            links = _link_forces(sc.packing.contacts, members)
            row.update(truth_len=len(members), jaccard=float(jac),
                       decay=float(links[-1] / links[0]) if links and links[0] > 0 else np.nan)
        rows.append(row)
    return rows


def _summary(rows: list[dict], scenes: list[dict]) -> dict:
    if not rows:
        return {"scenes": len(scenes), "scenes_scored": 0, "loads_with_truth_chain": 0,
                "long_chains": 0,
                **{k: np.nan for k in ("truth_len_median", "decaying_frac", "jaccard_median",
                                       "load_pass_frac", "scene_pass_frac")}}
    df = pd.DataFrame(rows)
    have = df[df["truth_len"] >= 3]
    sc = pd.DataFrame(scenes)
    scored = sc[sc["n_truth_loads"] > 0]
    long_ = have[have["truth_len"] >= LONG]
    return {
        "scenes": int(len(sc)), "scenes_scored": int(len(scored)),
        "scene_pass_frac": float(scored["pass"].mean()) if len(scored) else np.nan,
        "loads": int(len(df)), "loads_with_truth_chain": int(len(have)),
        "jaccard_median": float(have["jaccard"].median()) if len(have) else np.nan,
        "jaccard_mean": float(have["jaccard"].mean()) if len(have) else np.nan,
        "load_pass_frac": float((have["jaccard"] >= PASS).mean()) if len(have) else np.nan,
        "truth_len_median": float(have["truth_len"].median()) if len(have) else np.nan,
        "truth_len_max": int(have["truth_len"].max()) if len(have) else 0,
        "long_chains": int(len(long_)),
        "long_jaccard_median": float(long_["jaccard"].median()) if len(long_) else np.nan,
        "decaying_frac": float((have["decay"] < 0.5).mean()) if len(have) else np.nan,
        "decay_median": float(have["decay"].median()) if len(have) else np.nan,
        "peters_len_median": float(df.loc[df["peters_len"] >= 3, "peters_len"].median())
        if (df["peters_len"] >= 3).any() else np.nan,
    }


def _fmt(v) -> str:
    if isinstance(v, float):
        return "n/a" if not np.isfinite(v) else f"{v:.2f}"
    return str(v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--limit", type=int, default=0, help="run only the first N configurations")
    ap.add_argument("--seeds", type=int, default=2, help="scenes (packings) per configuration")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--keep", type=Path, default=None, help="keep the scene folders here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    configs = list(itertools.product(MUS, ZS, LOADS, BOUNDS))
    if args.limit:
        configs = configs[:args.limit]
    runs = [(c, rep, cfg) for c, cfg in enumerate(configs) for rep in range(args.seeds)]
    rows, scenes, failed = [], [], []
    t_all = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for c, rep, (mu, z, load, bound) in runs:
            kw = _kwargs(mu, z, load, bound, args.n)
            base_ratio = kw.get("load_ratio", 5.0)
            for attempt in range(6):
                # two seeds at each load: the nominal one, then halved twice
                seed = args.seed + 1000 * c + 10 * rep + attempt
                kw["load_ratio"] = base_ratio * 0.5 ** (attempt // 2)
                t0 = time.time()
                try:
                    sc = physical_scene(seed, **kw)
                except ValueError as exc:
                    failed.append({"mu": mu, "z": z, "load": load, "bound": bound,
                                   "seed": seed, "load_ratio": kw["load_ratio"],
                                   "error": str(exc)[:120]})
                    continue
                name = f"mu{mu}_{z}_{load}_{bound}_s{seed}"
                folder = write_scene(sc, root / name)
                frame, cfg = _read(folder)
                try:
                    data = analyse_frame(frame, cfg, outputs=("chains",))
                    res = _score(sc, folder, data)
                except Exception as exc:          # a failing stage is a result too
                    print(f"  {name}: {type(exc).__name__}: {exc}", flush=True)
                    res = [{"load": int(k), "truth_len": 0, "peters_len": 0,
                            "jaccard": 0.0, "decay": np.nan, "observed": 0}
                           for k in sc.packing.loads[schema.LOAD]]
                info = sc.packing.info
                tag = {"scene": name, "mu": mu, "z_class": z, "load_kind": load,
                       "bound": bound, "seed": seed, "z": info["z"],
                       "load_path": info["load_path"], "load_ratio": kw["load_ratio"]}
                for r in res:
                    rows.append({**tag, **r})
                scored = [r for r in res if r["truth_len"] >= 3]
                scenes.append({**tag, "n_loads": len(res), "n_truth_loads": len(scored),
                               "pass": bool(scored) and all(r["jaccard"] >= PASS
                                                            for r in scored),
                               "seconds": time.time() - t0})
                best = max(res, key=lambda r: r["truth_len"])
                print(f"[{c + 1}/{len(configs)}, {rep + 1}/{args.seeds}] {name}: z={info['z']:.2f} "
                      f"load {kw['load_ratio']:g}x "
                      f"path={info['load_path']} loads={len(res)} longest truth chain "
                      f"{best['truth_len']} (J={_fmt(best['jaccard'])}, decay "
                      f"{_fmt(best['decay'])}) {time.time() - t0:.0f}s", flush=True)
                break
    total = _summary(rows, scenes)
    df = pd.DataFrame(rows)
    sc = pd.DataFrame(scenes)
    print(f"\n{len(scenes)} scenes ({len(failed)} packings could not carry their load and were "
          f"re-seeded), {time.time() - t_all:.0f} s; {datetime.date.today()}, "
          f"{platform.node()} ({os.cpu_count()} cores)\n")
    print("| group | scenes | scenes with a truth chain | loads with a truth chain | median "
          "truth length | 10+ grain chains | decaying (last/first link < 0.5) | median Jaccard | "
          "loads J >= 0.8 | scenes J >= 0.8 |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    groups = [("all", df, sc)]
    for col, vals in (("mu", MUS), ("z_class", ZS), ("load_kind", LOADS), ("bound", BOUNDS)):
        groups += [(f"{col}={v}", df[df[col] == v], sc[sc[col] == v]) for v in vals]
    out = {"total": total, "groups": {}}
    for name, d, s in groups:
        summ = _summary(d.to_dict("records"), s.to_dict("records"))
        out["groups"][name] = summ
        print(f"| {name} | {summ['scenes']} | {summ.get('scenes_scored', 0)} | "
              f"{summ['loads_with_truth_chain']} | "
              f"{_fmt(summ['truth_len_median'])} | {summ['long_chains']} | "
              f"{_fmt(summ['decaying_frac'])} | {_fmt(summ['jaccard_median'])} | "
              f"{_fmt(summ['load_pass_frac'])} | {_fmt(summ['scene_pass_frac'])} |")
    lengths = df.loc[df["truth_len"] >= 3, "truth_len"].value_counts().sort_index()
    print("\ntruth chain lengths (longest per load, extractor rule):",
          ", ".join(f"{int(k)}: {int(v)}" for k, v in lengths.items()))
    long_ = df[df["truth_len"] >= LONG]
    if len(long_):
        print("10+ grain chains: length, decay, Jaccard:",
              "; ".join(f"{int(r.truth_len)}, {_fmt(r.decay)}, {_fmt(r.jaccard)}"
                        for r in long_.itertuples()))
    print("load paths:", sc["load_path"].value_counts().to_dict(), "; mean z by class:",
          sc.groupby(["z_class", sc["mu"] > 0])["z"].mean().round(3).to_dict())
    print("load ratio used (x the mean contact force):",
          sc["load_ratio"].value_counts().sort_index().to_dict())
    if failed:
        fd = pd.DataFrame(failed)
        print("packings that could not carry their load (re-seeded, then the load halved):",
              fd.groupby(["mu", "z", "bound"]).size().to_dict())
        missing = len(runs) - len(scenes)
        print(f"runs (configuration x seed) without a scene after 6 tries: {missing}")
    if args.json:
        out.update(rows=rows, scenes=scenes, failed=failed)
        args.json.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
