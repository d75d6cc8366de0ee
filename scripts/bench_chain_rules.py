#!/usr/bin/env python
"""Chain rules on mechanical scenes: how long, how decaying, how robust to image noise.

Usage: .venv/bin/python scripts/bench_chain_rules.py [--seeds 30] [--load 0.3] [--pressure 0.01]
                                                    [--noise 0.05]

Per seed: a jammed packing of 200 disks (``synthetic_images.make_scene("jammed")``) whose
point load on the top-centre disk is carried by the frictional linear elastic response of the
contact network (``packings.jammed``), rendered twice from the same packing: with ``--noise``
and without. For each rule (``observed_chains`` keywords) the chains are extracted from the
TRUTH disks and contacts twice, with the disk G^2 of the noiseless render (the rule on the true
forces) and of the noisy one minus its white-noise floor (the rule on the image), so only the
image noise separates them: the grain Jaccard of the longest truth chain from the load with
its best observed chain, the truth chains' lengths and how much their G^2 falls along them
(last grain / first link). ``--pressure`` sets the packing's ambient contact force (N):
0.01 keeps the background at ~0.05 fringe orders so G^2 grows with the force along a chain;
at the generator's default 0.1 the background is ~0.5 orders and G^2 saturates on chains.
The full pipeline (detected disks and contacts) is measured by scripts/bench_physical_chains.py.
"""

from __future__ import annotations

import argparse
import datetime
import platform

import numpy as np

from photoelastic import chains, schema
from photoelastic.photo.disks import disk_g2, noise_sigma
from photoelastic.photo.g2 import NOISE_G2, g2_map
from synthetic_images import RenderOptions, make_scene

RULES = {
    "default": {},
    "default without ties (tie_ratio 1)": {"tie_ratio": 1.0},
    "old default (45 deg, memory 1, floor 0.6)": {"cone_deg": 45.0, "memory": 1,
                                                    "min_ratio": 0.6, "tie_ratio": 1.0},
    "Peters": dict(chains.PETERS_RULE),
    "60 deg / 3 links, no floor": {"min_ratio": 0.0, "tie_ratio": 1.0},
    "60 deg / 3 links, floor 0.6": {"min_ratio": 0.6, "tie_ratio": 1.0},
}


def _scene(seed, *, load, pressure, noise):
    kw = dict(n=200, rng=seed, loads=[{"disk": "top-centre", "fx": 0.0, "fy": load}],
              pressure=pressure)
    a = make_scene("jammed", render=RenderOptions(noise=noise), **kw)
    b = make_scene("jammed", render=RenderOptions(noise=0.0), **kw)
    d = a.packing.disks.copy()
    fa, fb = a.rendered.fringe, b.rendered.fringe
    floor = NOISE_G2["central4"] * noise_sigma(fa.astype(np.float32)) ** 2
    c = a.packing.contacts.copy()
    c[schema.VALID] = True
    loads = a.packing.loads.copy()
    if schema.LOAD not in loads.columns:
        loads[schema.LOAD] = np.arange(len(loads))
    return {"disks": d, "contacts": c, "loads": loads,
            "g_image": disk_g2(g2_map(fa), d) - floor, "g_true": disk_g2(g2_map(fb), d)}


def _chains(sc, g, rule):
    d = sc["disks"].copy()
    d[schema.G2] = g
    return chains.observed_chains(d, sc["contacts"], sc["loads"], **rule)


def _longest(ch):
    if not len(ch):
        return []
    return max((g.sort_values(schema.ORDER)[schema.DISK].tolist()
                for _, g in ch.groupby(schema.CHAIN)), key=len)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--load", type=float, default=0.3)
    ap.add_argument("--pressure", type=float, default=0.01)
    ap.add_argument("--noise", type=float, default=0.05)
    a = ap.parse_args(argv)
    print(f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {platform.platform()}, "
          f"python {platform.python_version()}, numpy {np.__version__}")
    print(f"seeds 1-{a.seeds}, load {a.load} N, pressure {a.pressure} N, noise {a.noise}")
    scenes = [_scene(s, load=a.load, pressure=a.pressure, noise=a.noise)
              for s in range(1, a.seeds + 1)]
    print("| rule | scenes with J >= 0.8 | median J | median truth length | truth chains "
          ">= 10 grains | median G^2 last/first |")
    print("|---|---|---|---|---|---|")
    for name, rule in RULES.items():
        js, lens, decay = [], [], []
        for sc in scenes:
            truth = _longest(_chains(sc, sc["g_true"], rule))
            obs = _chains(sc, sc["g_image"], rule)
            t = set(truth)
            best = max((len(t & set(g[schema.DISK])) / len(t | set(g[schema.DISK]))
                        for _, g in obs.groupby(schema.CHAIN)), default=0.0) if t else np.nan
            js.append(best)
            lens.append(len(truth))
            if len(truth) > 2:
                decay.append(sc["g_true"][truth[-1]] / sc["g_true"][truth[1]])
        js = np.array(js, float)
        ok = np.isfinite(js)
        print(f"| {name} | {(js[ok] >= 0.8).mean():.2f} ({ok.sum()} with a chain) | "
              f"{np.median(js[ok]) if ok.any() else float('nan'):.2f} | {np.median(lens):.1f} | "
              f"{int((np.array(lens) >= 10).sum())} | "
              f"{np.median(decay) if decay else float('nan'):.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
