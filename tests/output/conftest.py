"""Fixtures of the output tests: one small pipeline run, shared by the modules that read it."""

from __future__ import annotations

import pytest

from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.runner import run
from synthetic_images import scenes
from synthetic_images.render import RenderOptions


@pytest.fixture(scope="session")
def real_run(tmp_path_factory):
    """A small pipeline run: three frames of a loaded packing with every default output (two
    frames scored, the third without an observed chain)."""
    scene = tmp_path_factory.mktemp("scene")
    scenes.write_series(scene, frames=3, drift=0.3, rng=1, kind="jammed", n=40,
                        radii=(14.0, 19.0), loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.5}],
                        render=RenderOptions(layout="channels", noise=0.03))
    out = tmp_path_factory.mktemp("out")
    res = run([str(scene)], load_config(scene / "config.toml"), out, write_report=True)
    assert res.exit_code == 0
    return out
