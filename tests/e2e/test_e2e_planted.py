"""End to end: chains planted along the predicted characteristics, recovered from the image.

Per seed: jammed packing (synthetic_images, 100 disks, r = 20/28 px, mean overlap 6 % of the
mean radius: z ~ 4.2 geometric contacts per disk) with a point load on the top-centre disk ->
fabric and characteristics from the TRUE geometry -> chains planted along them
(``make_scene("planted", curves="characteristics")``: contact paths turning <= 45 deg, chain
force in the linear G^2 range, background contacts at 0.2 of it so that a detector sees the
network and none below 0.1 of it, every disk balanced exactly; plant and trace again from
the planted load until the load stops turning) -> rendered (channels, noise 0.02) -> written
as a scene folder -> the full pipeline (``pipeline.process_frame`` with the scene's
config.toml, defaults otherwise: detect.disks, contacts.find_contacts (validated), photo,
fabric and characteristics.trace from the DETECTED geometry, chains.observed_chains with its
defaults, score.score_frame).
Peters et al.'s rule (strength G^2, no strength floor, every branch kept) is run on the same
pipeline outputs with the stage functions.

Targets (issue 5): planted chains recovered with grain Jaccard >= 0.9; F1 >= 0.9 at
w = 1 d and skill >= 0.5 against every null (straight, fixed30, random_walk). Control
(chains planted elsewhere, ``rotate_deg=40, straight="load"``): one straight chain from the
load point along the load direction, carrying the whole load (the control scene has the
same load and prediction): F1 <= 0.3 at w = 1 d and ``skill_vs_best_null`` <= 0.1. (The
earlier control, two straight rays as far from the prediction as a 10 x 10 box allows, was
only 31-38 deg from it: its planted chains themselves scored F1 0.37-0.79 against the
prediction, so no correct extractor could meet the target there; bench_planted
``--control rays``.)

Seeds: the first six of 1-30 whose two planted chains both have >= 3 grains (the
extractor's min_grains: with a shorter planted chain half the rays have no chain, F1 <= 0.5
by construction), and for the control the first six whose control chain has >= 3 grains
and leaves the load >= 40 deg from both predicted branches.
Selected on the planting, not on the extraction; scripts/bench_planted.py gives all 30
(docs/photo_and_chains.md). Targets not met are xfail(strict=True) with the figure.
"""

from __future__ import annotations

import dataclasses
import importlib
import json

import numpy as np
import pandas as pd
import pytest

from photoelastic import chains, schema
from photoelastic.io.listing import list_frames
from photoelastic.photo.calibration import calibrate
from photoelastic.pipeline.config import load_config
from photoelastic.pipeline.frame import process_frame
from photoelastic.pipeline.stages import valid_contacts
from photoelastic.score.frame import score_frame
from photoelastic.theory.loads import resolve_loads
from synthetic_images.truth import planted_chains, planted_jaccards

scenes = importlib.import_module("synthetic_images.scenes")
planting = importlib.import_module("synthetic_images.planting")
render = importlib.import_module("synthetic_images.render")
pk = importlib.import_module("synthetic_images.packings")

N = 100
OVERLAP = 0.06
LOAD = [{"disk": "top-centre", "fx": 0.0, "fy": 0.3}]
ROTATE = 40.0
SEEDS = (3, 4, 5, 11, 12, 13)
CONTROL_SEEDS = (3, 4, 7, 8, 10, 13)
PETERS = dict(chains.PETERS_RULE)
NULLS = ("straight", "fixed30", "random_walk")
_CACHE: dict = {}


def _scene(seed: int, rotate: float = 0.0):
    opts = render.RenderOptions(layout="channels", noise=0.02)
    return scenes.make_scene("planted", n=N, radii=(20.0, 28.0), rng=seed, render=opts,
                             loads=LOAD, curves="characteristics", rotate_deg=rotate,
                             overlap=OVERLAP, **({"straight": "load"} if rotate else {}))


def _run(seed: int, rotate: float, extractor: str, tmp_path_factory):
    """(scene, detected disks, chains, score) of the pipeline run; "peters" re-extracts."""
    key = (seed, rotate)
    if key not in _CACHE:
        work = tmp_path_factory.mktemp(f"planted_{seed}_{int(rotate)}")
        sc = _scene(seed, rotate)
        folder = scenes.write_scene(sc, work / "scene")
        cfg = load_config(folder / "config.toml")
        ref = list_frames([str(folder)], layout=cfg.input.layout)[0]
        res = process_frame(ref, cfg, work / "out")
        assert res.row["status"] == schema.STATUS_OK, res.row["error"]
        od = work / "out" / ref.name
        score = json.loads((od / schema.SCORE_FILE).read_text())
        det = pd.read_csv(od / schema.DISKS_FILE)
        ch = pd.read_csv(od / schema.CHAINS_FILE)
        vc = valid_contacts(pd.read_csv(od / schema.CONTACTS_FILE))
        curves = pd.read_csv(od / schema.CURVES_FILE)
        split = json.loads((od / schema.FRAME_FILE).read_text())["loads"]
        loads = resolve_loads([dataclasses.asdict(ld) for ld in cfg.loads], det, vc)
        rch = chains.observed_chains(det, vc, loads, **PETERS)
        rscore = score_frame(curves, rch, det, vc, loads, n_walks=cfg.score.n_walks,
                             rng=cfg.score.rng, fabric=pd.read_csv(od / schema.FABRIC_FILE),
                             load_traces=split)
        och = planted_chains(sc.packing, det)
        oscore = score_frame(curves, och, det, vc, loads, n_walks=cfg.score.n_walks,
                             rng=cfg.score.rng, load_traces=split)
        _CACHE[key] = {"default": (sc, det, ch, score), "peters": (sc, det, rch, rscore),
                       "planted": (sc, det, och, oscore)}
    return _CACHE[key][extractor]


def _cases(xfails: dict, seeds=SEEDS):
    """(seed, extractor) parameters, xfail(strict) where the measured figure misses."""
    out = []
    for seed in seeds:
        for ex in ("default", "peters"):
            why = xfails.get((seed, ex))
            marks = [pytest.mark.xfail(strict=True, reason=f"target not met, measured: {why}")] \
                if why else []
            out.append(pytest.param(seed, ex, marks=marks, id=f"{seed}-{ex}"))
    return out


# --------------------------------------------------------------------------------
# the planted scene itself (no pipeline)
# --------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", SEEDS)
def test_planted_scene_load_is_the_load_of_its_prediction(seed):
    # seed 12 oscillated (21.4 deg) while the tracer started in the grain of the nearest
    # centre rather than the loaded grain
    p = _scene(seed).packing
    assert p.info["load_turn_deg"] < planting.LOAD_TURN_TOL


@pytest.mark.parametrize("seed", CONTROL_SEEDS)
def test_control_scene_has_the_load_of_the_prediction_and_chains_elsewhere(seed):
    along, control = _scene(seed).packing, _scene(seed, ROTATE)
    lo = along.loads[[schema.FX, schema.FY]].to_numpy()[0]
    lc = control.packing.loads[[schema.FX, schema.FY]].to_numpy()[0]
    # the control's chain pushes along the prediction's load: same direction to
    # round-off, same load disk
    assert abs(lo[0] * lc[1] - lo[1] * lc[0]) < 1e-9 * np.hypot(*lo) * np.hypot(*lc)
    assert lo @ lc > 0
    assert control.packing.loads[schema.DISK].iloc[0] == along.loads[schema.DISK].iloc[0]
    # one chain, leaving along the load, >= ROTATE deg from both branches (the seeds'
    # selection, on the planting)
    assert control.packing.info["control_sep_deg"] >= ROTATE
    members = control.packing.info["chain_members"]
    assert len(members) == 1 and len(members[0]) >= 3
    # its disks lie along the straight ray from the load point along the load: centres
    # within r + width (width = mean r, plant_chains' default) of the ray
    d = control.packing.disks
    xy = d[[schema.X, schema.Y]].to_numpy()[members[0]]
    start = np.asarray(control.params["curves"][0][0])
    u = lc / np.hypot(*lc)
    off = np.abs((xy - start) @ np.array([-u[1], u[0]]))
    assert np.all(off < d[schema.R].to_numpy()[members[0]] + d[schema.R].mean())
    assert np.all((xy[1:] - start) @ u > 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_planted_scene_is_balanced_contiguous_and_quasi_linear(seed):
    p = _scene(seed).packing
    fb = p.force_balance()
    # every disk balances force and torque to round-off
    assert fb["rel_force"].max() < pk.BALANCE_TOL and fb["rel_torque"].max() < pk.BALANCE_TOL
    xy = p.disks[[schema.X, schema.Y]].to_numpy()
    c = p.contacts
    pairs = set(zip(c[schema.I], c[schema.J]))
    load = p.loads[[schema.FX, schema.FY]].to_numpy()[0]
    assert [len(m) >= 3 for m in p.info["chain_members"]] == [True, True]
    for members in p.info["chain_members"]:
        assert members[0] == p.loads[schema.DISK].iloc[0]
        assert all((min(a, b), max(a, b)) in pairs for a, b in zip(members[:-1], members[1:]))
        e = np.diff(xy[members], axis=0)
        e /= np.hypot(*e.T)[:, None]
        assert e[0] @ load > 0            # the first link leaves into the load's half-space
        # Peters' quasi-linear rule: successive links turn by at most 45 deg
        assert np.all(np.sum(e[1:] * e[:-1], axis=1) >= np.cos(np.radians(45.0)) - 1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_chain_disks_carry_much_more_than_the_background(seed):
    p = _scene(seed).packing
    c = p.contacts
    f = np.hypot(c[schema.FX], c[schema.FY]).to_numpy()
    i, j = c[schema.I].to_numpy(), c[schema.J].to_numpy()
    load = np.zeros(p.n)         # equivalent diametric load: half the sum of |f|
    np.add.at(load, i, f / 2)
    np.add.at(load, j[j >= 0], f[j >= 0] / 2)
    chain = np.zeros(p.n, bool)
    for m in p.info["chain_members"]:
        chain[m] = True
    # chain disks carry about the chain force; a background disk ~0.3 of it (contacts at
    # 0.2 of the chain force, ~4.2 per disk, half their sum; measured 0.29-0.35): a chain
    # disk stands out by more than a factor 2
    assert np.median(load[chain]) > 0.9 * pk.CHAIN_FORCE
    assert np.median(load[~chain]) < 0.5 * np.median(load[chain])


@pytest.mark.parametrize("r", [20.0, 28.0])
def test_default_chain_force_is_in_the_linear_g2_range(r):
    cal = calibrate(f_sigma=100.0, radius_px=r, px_per_m=1e4, supersample=2)
    o, g = np.asarray(cal.orders), np.asarray(cal.g2)
    order = 4 * pk.CHAIN_FORCE / (np.pi * (r / 1e4) * 100.0)  # diametric centre fringe order
    lo = o[np.flatnonzero(g == cal.linear_min_g2)[0]]
    hi = o[np.flatnonzero(g == cal.linear_max_g2)[0]]
    peak = o[int(np.argmax(g))]
    assert lo < order < hi and order < 0.6 * peak


# --------------------------------------------------------------------------------
# end to end through the pipeline
# --------------------------------------------------------------------------------

# the default rule: seeds 3 and 5 miss by one grain at a chain's end (the planted chain
# ends in the bulk, its last grain spreads the force and falls below the floor), seed 11
# where a side disk is as bright as the chain's next (a planted chain that bends needs side
# support at its bends). Seed 4 (0.80 with both rules) was a planted chain ending at a
# grain whose wall contact lay 78 deg off the chain, so the force went on to the next
# grain; chains now end at a wall only through a contact ahead (packings.planted._walk_chain)
# Since 2026-12-22 the defaults are chosen on mechanical scenes, whose chains' force decays
# (cone 60 deg over 3 links, floor 0.4 of the chain's median; docs/photo_and_chains.md,
# "Physical chains"): on these planted ones they run a grain on at seeds 4 and 13 (the old
# 45 deg / 0.6 rule: 1.00 on both) and stay as before elsewhere. Near-equal candidates
# (within 10 %) are decided by the turn since the same day (chains.tie_ratio; measured on
# mechanical scenes, docs/physical_scenes.md): seeds 3 and 5 then take a straighter grain
# where the planted chain bends (ties off: 1.00, 0.80 and 1.00, 0.89), seed 11 moves from
# 0.80, 0.60
JACCARD_XFAIL = {(3, "default"): "Jaccard 0.75, 1.00",
                 (4, "default"): "Jaccard 1.00, 0.83",
                 (5, "default"): "Jaccard 0.60, 1.00", (11, "default"): "Jaccard 0.57, 0.67",
                 (13, "default"): "Jaccard 1.00, 0.80",
                 (3, "peters"): "Jaccard 0.38, 1.00",
                 (11, "peters"): "Jaccard 0.57, 0.50",
                 (13, "peters"): "Jaccard 1.00, 0.80"}


@pytest.mark.slow
@pytest.mark.parametrize("seed,extractor", _cases(JACCARD_XFAIL))
def test_planted_chains_recovered_with_jaccard_09(seed, extractor, tmp_path_factory):
    sc, det, ch, _ = _run(seed, 0.0, extractor, tmp_path_factory)
    js = planted_jaccards(sc.packing, det, ch)
    assert len(js) == 2 and min(js) >= 0.9, js


# Since the planted scenes hold every contact at >= 0.1 of the chain force
# (planting.PLANTED_MIN_FORCE, 2026-12-14) the pipeline's rays agree with the truth-geometry
# rays on all six seeds (F1 1.00 on both branches but seed 12's 0.87): the network it
# validates is the prediction's. Before, seed 11's rays agreed at 0.99 / 0.27 (it missed
# contacts of < 0.007 N the least-squares balance left). What misses now is the observed
# side: with Peters' rule on seeds 3 and 11 the extracted chains leave the planted ones
# (Jaccard 0.38 and 0.57 / 0.50), where a background disk beside the chain is as bright as
# the chain's next; the default's strength floor stops them (F1 0.98 and 0.94).
F1_XFAIL = {(3, "peters"): "F1 0.74 at w = 1 d",
            (11, "peters"): "F1 0.76 at w = 1 d",
            # the mechanics-chosen defaults (above): 0.98 and 0.94 with the old rule;
            # seed 3 with ties decided by the turn (seed 11: 0.76 -> 0.93 with them)
            (3, "default"): "F1 0.86 at w = 1 d",
            (4, "default"): "F1 0.90 at w = 1 d (0.898)"}


@pytest.mark.parametrize("seed,extractor", _cases(F1_XFAIL))
def test_planted_along_prediction_f1_09_at_1d(seed, extractor, tmp_path_factory):
    _, _, _, score = _run(seed, 0.0, extractor, tmp_path_factory)
    assert score["scored"] and score["f1"]["1"] >= 0.9, score["f1"]


SKILL_XFAIL = {(3, "peters"): "skill at w = 1 d 0.68 / 0.11 / 0.25 (straight / fixed30 / "
                              "random walk)",
               (11, "peters"): "skill at w = 1 d 0.60 / 0.09 / 0.36",
               (3, "default"): "skill at w = 1 d 0.83 / 0.38 / 0.50 (the mechanics-chosen "
                               "defaults, ties decided by the turn)"}


@pytest.mark.parametrize("seed,extractor", _cases(SKILL_XFAIL))
def test_planted_along_prediction_skill_05_against_every_null(seed, extractor,
                                                             tmp_path_factory):
    _, _, _, score = _run(seed, 0.0, extractor, tmp_path_factory)
    assert score["scored"]
    for null in NULLS:
        s = score["skill"][null]["1"]
        assert s is not None and s >= 0.5, (null, score["skill"])


# the planted chains themselves against the pipeline's prediction: what an extractor that
# recovers them exactly scores (the ceiling along the prediction; on a control, whether the
# chains are elsewhere at all)
@pytest.mark.parametrize("seed", SEEDS)
def test_planted_chains_themselves_match_the_prediction(seed, tmp_path_factory):
    _, _, och, score = _run(seed, 0.0, "planted", tmp_path_factory)
    assert och[schema.CHAIN].nunique() == 2
    assert score["scored"] and score["f1"]["1"] >= 0.9, score["f1"]


# seed 13: the control chain (4 grains) runs within 1 d of one predicted branch over that
# branch's first 4 d, though the branch leaves the load 43 deg from it (the separation is
# read on the chord over the tracer's first two events, and the branch turns after them)
CONTROL_PLANTED_XFAIL = {13: "F1 0.50 at w = 1 d (one ray matched at 1.00, the other none)"}


@pytest.mark.slow
@pytest.mark.parametrize("seed", [pytest.param(s, marks=pytest.mark.xfail(
    strict=True, reason=f"target not met, measured: {CONTROL_PLANTED_XFAIL[s]}"))
    if s in CONTROL_PLANTED_XFAIL else s for s in CONTROL_SEEDS])
def test_control_chains_themselves_are_elsewhere(seed, tmp_path_factory):
    _, _, _, score = _run(seed, ROTATE, "planted", tmp_path_factory)
    assert score["scored"] and score["f1"]["1"] <= 0.3, score["f1"]


# seed 10 with Peters' rule: the planted chain's own F1 is 0.16, the extracted chains score
# 0.60: the "+" branch's 1.6 d ray pairs with a 2.4 d chain beside the load (F1 1.00), the
# load's spill at a third of the planted chain's strength, which the default drops
# (branch_ratio); seed 13: as its planted chains' own F1 (above)
CONTROL_F1_XFAIL = {(13, "default"): "F1 0.50 at w = 1 d",
                    # the 60 deg cone follows the planted control chain's side grains
                    # into the prediction's path (0.6 floor, 45 deg: <= 0.3)
                    (4, "default"): "F1 0.44 at w = 1 d",
                    (10, "peters"): "F1 0.60 at w = 1 d",
                    (13, "peters"): "F1 0.50 at w = 1 d"}


@pytest.mark.parametrize("seed,extractor", _cases(CONTROL_F1_XFAIL, CONTROL_SEEDS))
def test_planted_elsewhere_f1_at_most_03(seed, extractor, tmp_path_factory):
    _, _, _, score = _run(seed, ROTATE, extractor, tmp_path_factory)
    if not score["scored"]:
        # nothing observed from the load matches nothing: F1 = 0 (only for this reason)
        assert "chain" in score["reason"], score["reason"]
        return
    assert score["f1"]["1"] <= 0.3, score["f1"]


@pytest.mark.parametrize("seed,extractor", _cases({}, CONTROL_SEEDS))
def test_planted_elsewhere_no_skill_against_the_best_null(seed, extractor, tmp_path_factory):
    _, _, _, score = _run(seed, ROTATE, extractor, tmp_path_factory)
    if not score["scored"]:
        assert "chain" in score["reason"], score["reason"]
        return
    s = score["skill_vs_best_null"]["1"]
    # None: a null scores F1 = 1, so the prediction cannot beat it (no skill either)
    assert s is None or s <= 0.1, score["skill_vs_best_null"]
