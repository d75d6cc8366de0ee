"""Print candidate 'add' lines for edits.csv: disks of another table (e.g. a photoelastic run's
disks.csv, or hand-picked points) that no truth disk matches (centre within half a radius).

    .venv/bin/python scripts/real_truth/propose_edits.py tests/data/real/SET/disks.csv OTHER.csv \
        --reason "seed from photoelastic run 2026-12-22; confirmed by eye" [--frame N]

Each proposed line is only a seed: build.py refits it with the ray fit, and every added disk is
confirmed by eye on the check tiles before the line is kept.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("truth")
    ap.add_argument("other")
    ap.add_argument("--reason", default="seed missed by the Hough seeds")
    ap.add_argument("--frame", type=int, default=None)
    a = ap.parse_args(argv)
    t = pd.read_csv(a.truth)
    if a.frame is not None and "frame" in t.columns:
        t = t[t.frame == a.frame]
    o = pd.read_csv(a.other)
    if len(t):
        d = np.hypot(o.x.values[:, None] - t.x.values, o.y.values[:, None] - t.y.values)
        miss = o[d.min(axis=1) > 0.5 * o.r.values]
    else:
        miss = o
    for _, m in miss.iterrows():
        pre = f"{a.frame}," if a.frame is not None else ""
        print(f"{pre}add,{m.x:.1f},{m.y:.1f},{m.r:.1f},{a.reason}")


if __name__ == "__main__":
    main()
