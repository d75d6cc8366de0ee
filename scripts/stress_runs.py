#!/usr/bin/env python
"""Stress the runner's reliability: concurrent runs into one folder and kill -9 mid-run.

Usage: python scripts/stress_runs.py [--repeats 10] [--frames 6] [--work DIR]

Cases, each repeated ``--repeats`` times on a small synthetic time series:

* ``concurrent``: two ``photoelastic run`` into one ``-o`` at once, configs A and B. Counted:
  how often both ran (the lock failed), how often the second was refused, and frames whose
  files are not all one run's (a frame.json whose listed files do not match their recorded
  hashes, or whose tables are not the clean run of its config).
* ``kill``: a run killed with SIGKILL at a random moment (``--jobs`` 1 and 2 alternating),
  then a rerun with the same config. Counted: frames not identical to a clean run (every
  listed file's size and hash), half-written files, leftover staging folders, reruns that
  did not take over the dead run's lock.
* ``kill-other``: as ``kill``, but the rerun uses config B (with ``--force``: a folder holding
  another config's results is not overwritten without it): every frame must end up B's.

Prints one line per case with the counts; exit code 1 when any count that must be 0 is not.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from photoelastic import schema  # noqa: E402
from photoelastic.output.sinks import file_digest  # noqa: E402
from synthetic_images import scenes  # noqa: E402
from synthetic_images.render import RenderOptions  # noqa: E402


def _cmd(inp: Path, out: Path, cfg: Path, jobs: int = 1, force: bool = False) -> list[str]:
    return [sys.executable, "-m", "photoelastic", "run", str(inp), "-o", str(out), "--config",
            str(cfg), "--no-report", "-q", "--jobs", str(jobs)] + (["--force"] if force else [])


def _files(out: Path) -> dict[str, dict]:
    """Each frame's recorded files (name -> size, hash), from its frame.json."""
    res = {}
    for fj in sorted(out.glob("*/" + schema.FRAME_FILE)):
        info = json.loads(fj.read_text())
        res[fj.parent.name] = {"files": info.get("files", {}), "key": info.get("key"),
                               "status": info.get("status")}
    return res


def _mixed(out: Path) -> int:
    """Frames whose listed files do not match what their frame.json recorded."""
    bad = 0
    for name, rec in _files(out).items():
        for fname, meta in rec["files"].items():
            p = out / name / fname
            if not p.is_file() or p.stat().st_size != meta["size"] \
                    or file_digest(p) != meta["blake2b"]:
                bad += 1
                break
    return bad


def _half_written(out: Path) -> int:
    n = 0
    for f in out.rglob("*"):
        if not f.is_file() or ".photoelastic-tmp" in f.parts or f.name.endswith(".part"):
            continue
        try:
            if f.suffix == ".json":
                json.loads(f.read_text())
            elif f.suffix == ".csv":
                import pandas as pd
                pd.read_csv(f)
        except Exception:
            n += 1
    return n


def _not_clean(out: Path, clean: dict, n_frames: int) -> int:
    """Frames missing or whose files differ from the clean run's (size and hash)."""
    got = _files(out)
    return sum(1 for name, rec in clean.items()
               if name not in got or got[name]["files"] != rec["files"]) + max(
        0, n_frames - len(clean))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--work", type=Path)
    a = ap.parse_args(argv)
    work = a.work or Path(tempfile.mkdtemp(prefix="pe-stress-"))
    work.mkdir(parents=True, exist_ok=True)
    inp = work / "scene"
    if not inp.exists():
        scenes.write_series(inp, frames=a.frames, drift=0.3, rng=5, kind="jammed", n=60,
                            radii=(14.0, 19.0),
                            loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}],
                            render=RenderOptions(layout="channels", noise=0.03))
    cfg_a = inp / "config.toml"
    cfg_b = work / "config_b.toml"
    cfg_b.write_text(cfg_a.read_text().replace("[detect]", "[detect]\nrefine = false", 1))
    clean = {}
    t0 = time.perf_counter()
    for tag, cfg in (("A", cfg_a), ("B", cfg_b)):
        out = work / f"clean_{tag}"
        shutil.rmtree(out, ignore_errors=True)
        subprocess.run(_cmd(inp, out, cfg), check=True, stdout=subprocess.DEVNULL)
        clean[tag] = _files(out)
    t_run = (time.perf_counter() - t0) / 2
    print(f"work: {work}; {a.frames} frames; a clean run takes {t_run:.1f} s")
    rng = random.Random(0)
    failures = 0

    # concurrent runs into one folder
    both = refused = mixed = not_one = 0
    for k in range(a.repeats):
        out = work / f"conc_{k}"
        shutil.rmtree(out, ignore_errors=True)
        procs = [subprocess.Popen(_cmd(inp, out, c), stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for c in (cfg_a, cfg_b)]
        res = [(p.wait(), p.stderr.read() if p.stderr else "") for p in procs]
        codes = [c for c, _ in res]
        both += codes == [0, 0]
        refused += sum(c == 2 and "in use by another run" in e for c, e in res)
        mixed += _mixed(out)
        # every frame is the clean run of the config that won
        winner = "A" if codes[0] == 0 else "B"
        not_one += _not_clean(out, clean[winner], a.frames)
    print(f"concurrent: {a.repeats} tries; both ran {both}, second refused {refused}, "
          f"frames with a file not their run's {mixed}, frames not the winner's clean "
          f"result {not_one}")
    failures += both + mixed + not_one + (a.repeats - refused)

    for case in ("kill", "kill-other"):
        differ = half = leftover = no_takeover = killed_mid = 0
        for k in range(a.repeats):
            out = work / f"{case}_{k}"
            shutil.rmtree(out, ignore_errors=True)
            jobs = 1 + k % 2
            p = subprocess.Popen(_cmd(inp, out, cfg_a, jobs), stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
            time.sleep(rng.uniform(0.3 * t_run, 1.1 * t_run))
            if p.poll() is None:
                killed_mid += 1
                (os.killpg if jobs == 1 else os.kill)(p.pid, signal.SIGKILL)
            p.wait()
            if jobs > 1:
                time.sleep(1.5)     # orphaned pool workers notice their parent is gone
            half += _half_written(out)
            cfg, tag = (cfg_a, "A") if case == "kill" else (cfg_b, "B")
            # another config into a folder of A's results is refused without --force (when
            # A finished before the kill): replacing them is asked for
            r = subprocess.run(_cmd(inp, out, cfg, force=case == "kill-other"),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if r.returncode != 0:
                no_takeover += 1
            differ += _not_clean(out, clean[tag], a.frames)
            tmp = out / ".photoelastic-tmp"
            leftover += int(tmp.exists() and any(tmp.iterdir()))
        print(f"{case}: {a.repeats} tries ({killed_mid} killed mid-run); rerun failed or "
              f"refused {no_takeover}, frames not identical to a clean run {differ}, "
              f"half-written files {half}, staging left after the rerun {leftover}")
        failures += differ + half + leftover + no_takeover
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
