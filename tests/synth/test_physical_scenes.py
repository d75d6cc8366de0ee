"""Physical scenes (synthetic_images.physical): the truth chains by the extractor's rule and by
Peters' rule from the noiseless G^2 of the true forces, written with the scene; config.toml
describes the loads."""

from __future__ import annotations

import dataclasses
import functools
import json
import tomllib

import numpy as np
import pandas as pd
import pytest

from photoelastic import observed_chains, schema
from synthetic_images import packings as pk
from synthetic_images import write_scene
from synthetic_images.physical import RULES, chain_rules, physical_scene, truth_photo

# seed 5: every case has truth chains (seeds 1-6 at n = 90: 0-6 chains a scene; a load that
# spreads at once gives none by either rule, a valid truth)
SEED = 5


@functools.cache
def _scene(load: str, mu: float):
    return physical_scene(SEED, n=90, mu=mu, load=load, aspect=0.6)


@pytest.fixture(scope="module", params=[("point", 0.5), ("line", 0.5), ("point", 0.0),
                                        ("line", 1.0)], ids=lambda v: f"{v[0]}-mu{v[1]}")
def written(request, tmp_path_factory):
    load, mu = request.param
    s = _scene(load, mu)
    return s, write_scene(s, tmp_path_factory.mktemp(f"{load}{mu}"))


def test_truth_chain_files_are_consistent(written):
    s, folder = written
    t = folder / schema.TRUTH_DIR
    ch = pd.read_csv(t / "chains.csv")
    assert list(ch.columns) == ["rule", "chain", "load", "branch", "order", "disk", "x", "y"]
    assert set(ch["rule"]) <= set(RULES) and len(ch)
    contacts = pd.read_csv(t / "contacts.csv")
    loads = pd.read_csv(t / "loads.csv")
    disks = pd.read_csv(t / "disks.csv")
    pairs = {frozenset(p) for p in zip(contacts[schema.I], contacts[schema.J])}
    load_disk = dict(zip(loads[schema.LOAD], loads[schema.DISK]))
    for (_, _), g in ch.groupby(["rule", "chain"]):
        g = g.sort_values("order")
        assert g["order"].tolist() == list(range(len(g)))
        assert len(g) >= chain_rules()["extractor"]["min_grains"]
        # a chain starts on its load's disk and every link is a truth contact
        assert g["disk"].iloc[0] == load_disk[g["load"].iloc[0]]
        d = g["disk"].tolist()
        assert all(frozenset((a, b)) in pairs for a, b in zip(d, d[1:]))
        assert set(d) <= set(disks[schema.ID])
    photo = pd.read_csv(t / "photo.csv")
    assert list(photo.columns) == [schema.ID, schema.G2, schema.FORCE]
    assert len(photo) == len(disks) and np.isfinite(photo[schema.G2]).all()
    meta = json.loads((folder / schema.SCENE_FILE).read_text())
    assert meta["params"]["mu"] == s.packing.info["mu"]
    assert meta["params"]["z"] == pytest.approx(s.packing.info["z"])
    assert meta["params"]["chain_rules"]["peters"]["strength"] == "g2"


def test_config_describes_the_loads(written):
    s, folder = written
    text = (folder / "config.toml").read_text()
    cfg = tomllib.loads(text)
    ld = s.packing.loads
    assert len(cfg["loads"]) == len(ld)
    for spec, (_, row) in zip(cfg["loads"], ld.iterrows()):
        assert (spec["x"], spec["y"], spec["fy"]) == (row[schema.X], row[schema.Y],
                                                     row[schema.FY])
    segs = [line for line in text.splitlines() if line.startswith("# segment:")]
    if pk.SEGMENT in ld:
        (seg,) = s.packing.info["segments"]
        x0, y0, x1, y1, f = map(float, segs[0].split(":")[1].split())
        assert (x0, y0, x1, y1, f) == (seg["x0"], seg["y0"], seg["x1"], seg["y1"],
                                       seg["force"])
        assert ld[schema.FY].sum() == pytest.approx(f, rel=1e-12)
        assert "top" in cfg["walls"]        # a closed box
    else:
        assert not segs


def test_truth_follows_the_rule_and_peters():
    s = _scene("point", 0.5)
    photo = s.truth_tables["photo"]
    disks = s.packing.disks.merge(photo, on=schema.ID)
    contacts = s.packing.contacts.assign(valid=True)
    ch = s.truth_tables["chains"]
    # the extractor's rule is observed_chains with the pipeline's defaults
    ext = observed_chains(disks, contacts, s.packing.loads)
    got = ch[ch["rule"] == "extractor"].drop(columns="rule").reset_index(drop=True)
    pd.testing.assert_frame_equal(got, ext[got.columns], check_dtype=False)
    pet = observed_chains(disks, contacts, s.packing.loads, strength="g2", min_ratio=0.0,
                          branch_ratio=0.0)
    got = ch[ch["rule"] == "peters"].drop(columns="rule").reset_index(drop=True)
    pd.testing.assert_frame_equal(got, pet[got.columns], check_dtype=False)


def test_truth_g2_is_the_noiseless_measure():
    # the same scene with more image noise has the same truth G^2 (it is the noiseless
    # value), and the loaded disk is among the brightest
    s = _scene("point", 0.5)
    noisy = physical_scene(SEED, n=90, mu=0.5, load="point", aspect=0.6, noise=0.2)
    pd.testing.assert_frame_equal(s.truth_tables["photo"], noisy.truth_tables["photo"])
    g2 = s.truth_tables["photo"].set_index(schema.ID)[schema.G2]
    k = int(s.packing.loads[schema.DISK].iloc[0])
    assert g2[k] >= np.quantile(g2, 0.9)
    with pytest.raises(ValueError, match="white-light"):
        truth_photo(s.packing, dataclasses.replace(s.options, whitelight=True), rng=0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_free_surface_is_an_open_boundary_not_a_wall(seed, tmp_path):
    # a packing settled under gravity with no top wall and a point load on its top disk,
    # through the pipeline as the CLI reads it
    from photoelastic.io.frames import load_frame
    from photoelastic.io.listing import list_frames
    from photoelastic.pipeline.config import load_config
    from photoelastic.pipeline.stages import analyse_frame

    s = physical_scene(seed, n=120, mu=0.5, gravity=5e-6, free_surface=True, load="point",
                       load_ratio=1.0, aspect=0.6)
    assert sorted(set(s.packing.contacts[schema.J][s.packing.contacts[schema.J] < 0])) == \
        [-4, -2, -1]                                  # the truth has no top wall
    folder = write_scene(s, tmp_path / "scene")
    cfg = load_config(folder / "config.toml")
    opts = dataclasses.asdict(cfg.input)
    data = analyse_frame(load_frame(list_frames(folder, **opts)[0], **opts), cfg,
                         outputs=("fabric",))
    # no wall is detected above the packing (an inward normal pointing down the image)
    assert data.walls and not any(w.ny > 0.5 for w in data.walls), data.walls
    d = data.disks.merge(data.fabric[[schema.ID, schema.REGIME]], on=schema.ID, how="left")
    rm = float(d[schema.R].median())
    top = float((d[schema.Y] - d[schema.R]).min())
    band = d[d[schema.Y] - d[schema.R] < top + 2 * rm]          # the surface layer
    deep = d[d[schema.Y] > top + 6 * rm]                         # 3 diameters down and more
    # the surface grains sit on the unbounded face (or carry too few contacts for P)
    assert set(band[schema.REGIME]) <= {schema.BOUNDARY, schema.RATTLER}
    assert (band[schema.REGIME] == schema.BOUNDARY).sum() >= 2
    # the bulk is closed by loops: at most one grain in 50 on an open face (seed 3 has one)
    assert (deep[schema.REGIME] == schema.BOUNDARY).mean() <= 0.02
