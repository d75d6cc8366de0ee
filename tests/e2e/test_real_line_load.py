"""A bar's edge as a line load on a real frame (bar-descent frame_174, 4K, white light).

By eye on the frame (docs/examples/README.md): the descending bar's lower edge runs from
about (2366, 1008) to (2695, 969) px and rests on two disks, the one under its right end
covered in fringes, the one under its left corner barely lit; from the fringed disk a
column of fringed disks runs straight down (centres near x = 2645 px, y = 1061, 1228, 1395,
1561, 1725) and then bends to the lower left.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.pipeline.config import config_from_dict, load_config
from photoelastic.pipeline.runner import run

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
EDGE = {"x0": 2366.0, "y0": 1008.0, "x1": 2695.0, "y1": 969.0, "f": 1.0}
FRINGED, LIGHT = (2643.0, 1061.0), (2340.0, 1092.0)
COLUMN = [(2643.0, 1061.0), (2646.0, 1228.0), (2648.0, 1395.0), (2639.0, 1561.0),
          (2654.0, 1725.0)]


def _nearest(disks: pd.DataFrame, p) -> int:
    d = np.hypot(disks[schema.X] - p[0], disks[schema.Y] - p[1])
    k = int(np.argmin(d))
    assert d.iloc[k] < 0.5 * disks[schema.R].iloc[k], (p, d.iloc[k])
    return int(disks[schema.ID].iloc[k])


@pytest.mark.real
def test_the_bar_edge_loads_the_disks_it_presses_and_the_chain_runs_down_the_column(
        real_dir, tmp_path):
    base = load_config(EXAMPLES / "bar-descent.toml")
    cfg = config_from_dict({**_as_dict(base), "run": {"series": False}, "loads": [EDGE]})
    res = run([str(real_dir / "bar-descent" / "frame_174.jpg")], cfg, tmp_path,
              write_report=False)
    assert res.exit_code == 0, res.rows
    out = tmp_path / res.rows[0]["frame"]
    info = json.loads((out / schema.FRAME_FILE).read_text())
    disks = pd.read_csv(out / schema.DISKS_FILE)
    loads = pd.DataFrame(info["resolved_loads"])
    fringed, light = _nearest(disks, FRINGED), _nearest(disks, LIGHT)
    # the two disks the edge rests on, and no other; the bar itself is no disk
    assert sorted(loads[schema.DISK]) == sorted([fringed, light])
    assert (loads[schema.SOURCE] == 0).all()
    share = loads.set_index(schema.DISK)[schema.FY] / loads[schema.FY].sum()
    # the shares add up to the total, along the edge's normal into the disks (down, tilted
    # as the edge is: 0.118 / 0.993)
    total = np.hypot(loads[schema.FX].sum(), loads[schema.FY].sum())
    assert total == pytest.approx(EDGE["f"], abs=1e-12)
    assert loads[schema.FX].sum() / total == pytest.approx(39.0 / np.hypot(329.0, 39.0), abs=1e-9)
    # the split follows the fringes: the lit disk takes the larger part
    assert share[fringed] > 0.6
    chains = pd.read_csv(out / schema.CHAINS_FILE)
    from_bar = chains[chains[schema.LOAD] == int(loads.loc[loads[schema.DISK] == fringed,
                                                           schema.LOAD].iloc[0])]
    column = [_nearest(disks, p) for p in COLUMN]
    best = max((g.sort_values(schema.ORDER)[schema.DISK].tolist()
                for _, g in from_bar.groupby(schema.CHAIN)), key=len, default=[])
    # the observed chain follows the fringed column from the bar, all five grains of it
    assert best[:5] == column, best


def _as_dict(cfg) -> dict:
    import dataclasses
    d = dataclasses.asdict(cfg)
    d.pop("loads", None)
    return {k: {kk: vv for kk, vv in v.items() if vv is not None} if isinstance(v, dict) else v
            for k, v in d.items()}
