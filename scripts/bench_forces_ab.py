#!/usr/bin/env python
"""Benchmark: the forces stage of several source trees side by side, on the same inputs.

Reads the scenes ``scripts/bench_forces.py --dump DIR`` wrote (each scene's forces-stage
inputs: fringe image, detected disks, validated contacts, loads and options; and its truth),
then, scene by scene, runs ``photoelastic.forces.contact_forces`` on them in each tree in
turn (a fresh interpreter with ``PYTHONPATH=<tree>``, pinned to one core with ``taskset``
when available), alternating the trees so that a shared machine's load falls on all of
them alike. Per scene and tree: the stage's CPU time per disk (``time.process_time``: one
core's seconds, whatever else the machine runs), its wall time per disk, and the accuracy
figures of scripts/bench_forces.py (median and 90th-percentile fn error on unflagged
contacts of >= 10 % of the mean force, suspect and saturated counts, tangential error).

Run: .venv/bin/python scripts/bench_forces_ab.py DIR TREE [TREE ...] [--only 1,3] [--json out]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

#: what each tree's interpreter runs on one scene (argv: dump folder, scene, this script's
#: folder for bench_forces._score, the tree it must import from); prints one JSON line
_CHILD = r"""
import json, pickle, sys, time, types
sys.path.insert(0, sys.argv[3])
import bench_forces
from photoelastic.forces import invert
assert invert.__file__.startswith(sys.argv[4]), (invert.__file__, sys.argv[4])
k = int(sys.argv[2])
(args, kw) = pickle.load(open(f"{sys.argv[1]}/args_{k}.pkl", "rb"))
packing, disks = pickle.load(open(f"{sys.argv[1]}/truth_{k}.pkl", "rb"))
t0, c0 = time.perf_counter(), time.process_time()
forces, _ = invert.contact_forces(*args, **kw)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
r = bench_forces._score(types.SimpleNamespace(packing=packing),
                        types.SimpleNamespace(disks=disks, forces=forces,
                                              timings={"forces": wall}))
r["cpu_ms_per_disk"] = 1000.0 * cpu / max(len(disks), 1)
print(json.dumps(r, default=float))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dump", type=Path)
    ap.add_argument("trees", nargs="+", type=Path)
    ap.add_argument("--only", default=None, help="comma-separated scene indices, in order")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    scenes = ([int(v) for v in a.only.split(",")] if a.only else
              sorted(int(p.stem.split("_")[1]) for p in a.dump.glob("args_*.pkl")))
    pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    here = str(Path(__file__).resolve().parent)
    out: dict[str, dict[int, dict]] = {str(t): {} for t in a.trees}
    for k in scenes:
        for t in a.trees:
            run = subprocess.run([*pin, sys.executable, "-c", _CHILD, str(a.dump.resolve()),
                                  str(k), here, str(t.resolve())],
                                 env={"PYTHONPATH": str(t), "PATH": "/usr/bin:/bin"},
                                 cwd=str(t),     # sys.path[0] of "-c" is the working folder
                                 capture_output=True, text=True, check=True)
            r = json.loads(run.stdout.strip().splitlines()[-1])
            out[str(t)][k] = r
            print(f"{t.name:12s} {k:2d}: cpu {r['cpu_ms_per_disk']:5.1f} ms/disk (wall "
                  f"{r['ms_per_disk']:5.1f}) fn median {r['fn_rel_median']:.4f} p90 "
                  f"{r['fn_rel_p90']:.3f} suspect {r['n_suspect']} saturated "
                  f"{r['n_saturated']} ft {r['ft_err_median']:.4f}", flush=True)
    for t, recs in out.items():
        v = list(recs.values())
        if v:
            col = {key: np.array([r[key] for r in v], float) for key in
                   ("cpu_ms_per_disk", "ms_per_disk", "fn_rel_median", "fn_rel_p90",
                    "ft_err_median", "n_suspect", "n_fitted")}
            print(f"{Path(t).name}: {len(v)} scenes, cpu ms/disk median "
                  f"{np.median(col['cpu_ms_per_disk']):.1f} (max "
                  f"{col['cpu_ms_per_disk'].max():.1f}), wall {np.median(col['ms_per_disk']):.1f}"
                  f"; fn error median {np.nanmedian(col['fn_rel_median']):.4f}, p90 median "
                  f"{np.nanmedian(col['fn_rel_p90']):.3f}; ft "
                  f"{np.nanmedian(col['ft_err_median']):.4f}"
                  f"; suspect {col['n_suspect'].sum() / max(col['n_fitted'].sum(), 1):.3f} of the "
                  f"fitted")
    if a.json:
        a.json.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
