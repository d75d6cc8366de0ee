"""Benchmark: network + fabric + phase map + tracing versus the number of grains.

Packings are jittered triangular lattices whose Delaunay edges are thinned at random
(35 % dropped: mean coordination ~3.9, loops of 3-8 sides, a mix of hyperbolic and
elliptic grains), so the cost is that of a realistic contact graph without running a
packing simulation. Prints machine info, the best of ``--repeat`` runs per stage, and the
time per N log N normalised to the smallest size (flat or falling = no worse than N log N).

Usage: python scripts/bench_fabric.py [--sizes 500 1000 2000 5000 10000 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import Delaunay

from photoelastic import build_network, fabric_tensors, phase_map, resolve_loads, trace
from photoelastic import schema as S
from photoelastic.contacts import contact_points


def packing(n: int, seed: int = 0, r: float = 20.0):
    g = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    ij = np.array([(i, j) for j in range(side) for i in range(side)], float)[:n]
    xy = 2 * r * np.column_stack([ij[:, 0] + 0.5 * (ij[:, 1] % 2), ij[:, 1] * np.sqrt(3) / 2])
    xy += g.normal(0, 0.1 * r, xy.shape)
    tri = Delaunay(xy)
    e = np.unique(np.sort(np.vstack([tri.simplices[:, [0, 1]], tri.simplices[:, [1, 2]],
                                     tri.simplices[:, [0, 2]]]), axis=1), axis=0)
    e = e[g.random(len(e)) >= 0.35]
    rad = np.full(len(xy), r)
    i, j = e[:, 0], e[:, 1]
    cx, cy = contact_points(xy[i, 0], xy[i, 1], rad[i], xy[j, 0], xy[j, 1], rad[j])
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: rad})
    con = pd.DataFrame({S.I: i, S.J: j, S.X: cx, S.Y: cy, S.KIND: S.KIND_DISK})
    return disks, con


def best(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{platform.platform()} | {cpu} | {os.cpu_count()} logical CPUs | "
            f"python {platform.python_version()} numpy {np.__version__} "
            f"pandas {pd.__version__}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000, 5000, 10000, 20000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--loads", type=int, default=2, help="load points traced per frame")
    args = ap.parse_args(argv)
    print(machine())
    print(f"{'N':>7} {'E':>7} {'network':>8} {'fabric':>8} {'phase':>8} {'trace':>8} "
          f"{'steps':>6} {'us/step':>8} {'total':>8} {'total/NlogN':>12}  "
          f"(seconds; trace = {args.loads} loads, both branches)")
    ref = None
    for n in args.sizes:
        disks, con = packing(n)
        t_net, net = best(partial(build_network, disks, con), args.repeat)
        t_fab, fab = best(partial(fabric_tensors, disks, con, network=net), args.repeat)
        t_ph, _ = best(partial(phase_map, fab, disks, con), args.repeat)
        xs = np.linspace(disks[S.X].min(), disks[S.X].max(), args.loads + 2)[1:-1]
        cfg = [{"x": float(x), "y": float(disks[S.Y].min() - 20.0), "along": "inward"} for x in xs]
        loads = resolve_loads(cfg, disks, con)
        # The pipeline builds the network once and hands it to both stages.
        t_tr, cur = best(partial(trace, disks, con, fab, loads, network=net), args.repeat)
        total = t_net + t_fab + t_ph + t_tr
        norm = total / (n * np.log(n))
        ref = ref or norm
        print(f"{n:>7} {len(con):>7} {t_net:8.4f} {t_fab:8.4f} {t_ph:8.4f} {t_tr:8.4f} "
              f"{len(cur):>6} {1e6 * t_tr / max(len(cur), 1):8.1f} {total:8.4f} {norm / ref:12.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
