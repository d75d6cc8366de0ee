"""The whole pipeline on the real frames with the example configs in docs/examples.

No ground truth exists for these frames: the checks are counts a person can verify on the
overlays (docs/examples/README.md) and that every stage runs without failing."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.runner import run

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"

# (example config, frame, plausible disk count range as counted by eye on the frame)
CASES = [
    ("pegs-step09", "pegs-step09/pegs2-Step09-0001.tif", (29, 29)),
    ("pegs-step09", "pegs-step09/pegs-Step09-0001.jpg", (29, 29)),
    ("incline-flow", "incline-flow/Rawimg.tif", (300, 650)),
    ("brightfield-box", "brightfield-box/image.jpg", (38, 46)),
    ("bar-descent", "bar-descent/frame_150.jpg", (60, 75)),  # ~66 by eye
]


@pytest.mark.real
@pytest.mark.parametrize("example, frame, count", CASES)
def test_real_frame_runs_every_stage(real_dir, tmp_path, example, frame, count):
    cfg = load_config(EXAMPLES / f"{example}.toml")
    res = run([str(real_dir / frame)], cfg, tmp_path, write_report=False)
    assert res.exit_code == 0, res.rows
    name = res.rows[0]["frame"]
    info = json.loads((tmp_path / name / schema.FRAME_FILE).read_text())
    assert info["status"] == "ok"
    disks = pd.read_csv(tmp_path / name / schema.DISKS_FILE)
    assert count[0] <= len(disks) <= count[1]
    contacts = pd.read_csv(tmp_path / name / schema.CONTACTS_FILE)
    valid = contacts[contacts[schema.VALID]]
    assert len(valid) >= len(disks) // 2   # loaded packings: most disks carry load
    fabric = pd.read_csv(tmp_path / name / schema.FABRIC_FILE)
    assert set(fabric[schema.REGIME]) <= set(schema.REGIMES)
    assert (tmp_path / name / schema.OVERLAY_FILE).is_file()
    # a chain passes only through valid contacts: each link of chains.csv is one
    chains = pd.read_csv(tmp_path / name / schema.CHAINS_FILE)
    links = {frozenset(p) for p in zip(valid[schema.I], valid[schema.J])}
    for _, g in chains.groupby(schema.CHAIN):
        path = g.sort_values(schema.ORDER)[schema.DISK].tolist()
        assert all(frozenset(p) in links for p in zip(path, path[1:])), path
    # the touching gap the contacts used is on record
    assert info["contact_gap"]["mode"] == "auto" and info["contact_gap"]["tol"] > 0


@pytest.mark.real
def test_pegs_frame_without_loads_shows_the_central_column_chain(real_dir, tmp_path):
    # The example config has no load point: the chains are the strong network's (load -1).
    # By eye the brightest fringes of this frame run down its central column
    # (docs/photo_and_chains.md, "Real frames"): one chain of >= 4 grains there, nearly
    # vertical (x spread < one small-disk radius, ~50 px; y span > 5 radii).
    cfg = load_config(EXAMPLES / "pegs-step09.toml")
    res = run([str(real_dir / "pegs-step09/pegs2-Step09-0001.tif")], cfg, tmp_path,
              write_report=False)
    name = res.rows[0]["frame"]
    chains = pd.read_csv(tmp_path / name / schema.CHAINS_FILE)
    assert len(chains) and (chains[schema.LOAD] == -1).all()
    info = json.loads((tmp_path / name / schema.FRAME_FILE).read_text())
    assert "no load point" in info["skipped"]["loads"]
    cols = [g for _, g in chains.groupby(schema.CHAIN)
            if len(g) >= 4 and g[schema.X].max() - g[schema.X].min() < 50
            and g[schema.Y].max() - g[schema.Y].min() > 250
            and abs(g[schema.X].mean() - 450) < 150]     # the frame is 900 px wide
    assert cols
