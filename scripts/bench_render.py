"""Benchmark the renderer: ~500 disks of radius ~50 px in a ~4-megapixel frame.

Prints machine info, then the median wall time of several renders (one core is what
numpy uses here: the renderer has no threads) and the time per disk. The packing is
built once (not timed). Usage: ``python scripts/bench_render.py [--runs 5] [--n 500]``.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import statistics
import time

import numpy as np

from synthetic_images import packings
from synthetic_images.render import RenderOptions, render


def timed(fn, runs):
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--radius", type=float, default=50.0)
    args = ap.parse_args(argv)
    print(f"platform: {platform.platform()}; python {platform.python_version()}; "
          f"cpu count {os.cpu_count()}; numpy {np.__version__}; "
          f"load average {os.getloadavg() if hasattr(os, 'getloadavg') else 'n/a'}")
    t = time.perf_counter()
    pk = packings.jammed(args.n, radii=(0.95 * args.radius, 1.05 * args.radius), rng=0,
                         loads=[{"disk": "top-centre", "fx": 0.0, "fy": 2.0}], margin=5.0)
    t_pack = time.perf_counter() - t
    print(f"packing: {pk.n} disks, {len(pk.contacts)} contacts, built in {t_pack:.2f} s")
    cases = {
        "natural size, channels, 8-bit": RenderOptions(margin=5.0),
        "2000x2000 crop, channels, 8-bit": RenderOptions(shape=(2000, 2000)),
        "2000x2000 crop, single, 16-bit": RenderOptions(shape=(2000, 2000), layout="single",
                                                        bit_depth=16),
    }
    for name, opts in cases.items():
        out = render(pk, opts, rng=0)            # warm-up, and the frame size
        h, w = out.particle.shape
        inside = int(np.count_nonzero(
            (pk.disks["x"] + pk.disks["r"] > 0) & (pk.disks["x"] - pk.disks["r"] < w)
            & (pk.disks["y"] + pk.disks["r"] > 0) & (pk.disks["y"] - pk.disks["r"] < h)))
        times = timed(functools.partial(render, pk, opts, rng=0), args.runs)
        med = statistics.median(times)
        print(f"{name}: {h}x{w} = {h * w / 1e6:.2f} MP, {inside} disks in view: median "
              f"{med:.3f} s of {args.runs} (min {min(times):.3f}, max {max(times):.3f}); "
              f"{1e3 * med / inside:.2f} ms per disk; target <= 1 s: "
              f"{'met' if med <= 1.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
