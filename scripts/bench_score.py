#!/usr/bin/env python
"""Score-stage benchmark: seconds per frame, its share of the frame, and identity against a
git revision.

Usage: python scripts/bench_score.py [--seeds 10] [--against REV] [--repeat 3]

Per seed: a planted scene (as ``scripts/bench_planted.py``: 100 disks, chains along the
predicted characteristics, and its load control) run once through the pipeline, untimed but
for its own stage timings; then ``score.score_frame`` on the frame's outputs (detected disks,
valid contacts, resolved loads, curves, chains; the config's null walks and seed), timed
``--repeat`` times (the median is kept). With ``--against REV`` the same inputs are scored by
the ``photoelastic`` package of that revision (``git archive``, imported under another
name) in alternation with the working tree's, so both see the same machine load, and the
two score dicts are compared whole (JSON). Prints the machine, per-frame rows and the means.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import json
import logging
import platform
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import bench_planted  # a sibling script: scripts/ is on sys.path when run as a script
import numpy as np
import pandas as pd

from photoelastic import load_config, schema, score_frame

ROOT = Path(__file__).resolve().parents[1]
#: an absolute import of the package, at the start of a line (the package's own style)
_OWN_IMPORT = re.compile(r"^(\s*)(from|import) photoelastic\b", re.MULTILINE)


def package_at(rev: str, into: Path):
    """The photoelastic package of git revision ``rev``, imported as ``photoelastic_ref``
    (its absolute imports of ``photoelastic`` renamed, so that it imports itself, not the
    working tree's package)."""
    tar = subprocess.run(["git", "archive", rev, "photoelastic"], cwd=ROOT, check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(tar)) as t:
        t.extractall(into, filter="data")
    for src in (into / "photoelastic").rglob("*.py"):
        text = src.read_text(encoding="utf-8")
        src.write_text(_OWN_IMPORT.sub(r"\1\2 photoelastic_ref", text), encoding="utf-8")
    spec = importlib.util.spec_from_file_location(
        "photoelastic_ref", into / "photoelastic" / "__init__.py",
        submodule_search_locations=[str(into / "photoelastic")])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["photoelastic_ref"] = mod
    spec.loader.exec_module(mod)
    return importlib.import_module("photoelastic_ref.score")


def older_call(score_frame_ref):
    """``score_frame_ref`` called with this tree's arguments: a revision from before the
    ``rng`` and ``load_traces`` parameters took ``seed`` and the splits in
    ``curves.attrs["loads"]``."""
    params = inspect.signature(score_frame_ref).parameters
    if "load_traces" in params:
        return score_frame_ref

    def call(curves, *args, rng=0, load_traces=None, **kw):
        curves.attrs["loads"] = list(load_traces or [])   # this tree's score_frame ignores it
        return score_frame_ref(curves, *args, seed=rng, **kw)

    return call


def inputs(work: Path, seed: int, rotate: float):
    """score_frame's inputs from a frame's pipeline outputs, and its frame.json timings."""
    od = next((work / f"out_{seed}_{rotate:g}").iterdir())
    if not (od / schema.CURVES_FILE).exists() or not (od / schema.CHAINS_FILE).exists():
        return None
    cfg = load_config(work / f"scene_{seed}_{rotate:g}" / "config.toml")
    det, vc, loads, curves, traces = bench_planted.stage_inputs(od, cfg)
    args = (curves, pd.read_csv(od / schema.CHAINS_FILE), det, vc, loads)
    kw = dict(n_walks=cfg.score.n_walks, rng=cfg.score.rng, load_traces=traces)
    return args, kw, json.loads((od / schema.FRAME_FILE).read_text()).get("timings", {})


def timed(fn, args, kw) -> tuple[float, dict]:
    t = time.perf_counter()
    out = fn(*args, **kw)
    return time.perf_counter() - t, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--against", default=None, help="git revision to compare with")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    print(f"machine: {platform.platform()}, python {platform.python_version()}, "
          f"numpy {np.__version__}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ref = (older_call(package_at(a.against, Path(tmp) / "ref").score_frame)
               if a.against else None)
        for seed in range(1, a.seeds + 1):
            for rotate in (0.0, 40.0):
                work = Path(tmp) / f"w{seed}_{rotate:g}"
                work.mkdir()
                bench_planted.run_scene(seed, rotate=rotate, work=work, straight="load")
                got = inputs(work, seed, rotate)
                if got is None:
                    continue
                args, kw, timings = got
                new_t, ref_t = [], []
                for _ in range(a.repeat):
                    t, new = timed(score_frame, args, kw)
                    new_t.append(t)
                    if ref is not None:
                        t, old = timed(ref, args, kw)
                        ref_t.append(t)
                row = {"seed": seed, "rotate": rotate, "scored": bool(new.get("scored")),
                       "score_s": statistics.median(new_t),
                       "frame_s": float(sum(timings.values())),
                       "pipeline_score_s": float(timings.get("score", np.nan))}
                if ref is not None:
                    row["ref_s"] = statistics.median(ref_t)
                    row["identical"] = (json.dumps(new, sort_keys=True)
                                        == json.dumps(old, sort_keys=True))
                rows.append(row)
    df = pd.DataFrame(rows)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    sc = df[df.scored]
    line = (f"{len(df)} frames ({len(sc)} scored): score_frame {sc.score_s.mean():.3f} s per "
            f"scored frame; in the pipeline the score stage took {sc.pipeline_score_s.mean():.3f}"
            f" s of {sc.frame_s.mean():.3f} s per scored frame")
    if a.against:
        line += (f"; revision {a.against}: {sc.ref_s.mean():.3f} s, ratio (this tree / it) "
                 f"{sc.score_s.sum() / sc.ref_s.sum():.2f}; identical score dicts on "
                 f"{int(sc.identical.sum())} of {len(sc)} scored frames (unscored: "
                 f"{int(df[~df.scored].identical.sum())} of {int((~df.scored).sum())})")
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
