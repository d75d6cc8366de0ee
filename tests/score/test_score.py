"""Scoring: buffer F1, Frechet, direction, coherence, Jaccard, pairing, nulls, skill, score.json."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema as S
from photoelastic.score import buffers as score_buffers
from photoelastic.score.aggregate import aggregate, flatten
from photoelastic.score.buffers import buffer_scores, coherence_depth
from photoelastic.score.frame import score_frame
from photoelastic.score.matching import compare, skill, width_key
from photoelastic.score.nulls import null_curves, null_rays
from photoelastic.score.polylines import (
    cut_to_reach,
    direction_error,
    frechet,
    jaccard,
    polyline_length,
    resample,
)
from tests.helpers.score_scenes import (
    PLANTED_SPLIT,
    D,
    chains_df,
    curves_df,
    lattice,
    planted_scene,
    ray,
)

# --------------------------------------------------------------------------------
# polylines
# --------------------------------------------------------------------------------

@pytest.mark.parametrize("step", [0.3, 1.0, 2.5])
def test_resample_spacing_and_ends(step):
    line = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]])  # arc length 11
    r = resample(line, step)
    gaps = np.hypot(*np.diff(r, axis=0).T)
    # points are on the arc, so chords across the corner are shorter than the step
    assert np.all(gaps <= step + 1e-12)
    assert np.array_equal(r[0], line[0]) and np.array_equal(r[-1], line[-1])
    assert len(r) == math.ceil(11.0 / step - 1e-9) + 1


def test_resample_degenerate_and_errors():
    assert resample([[1.0, 2.0], [1.0, 2.0]], 0.5).tolist() == [[1.0, 2.0]]
    with pytest.raises(ValueError, match="step"):
        resample([[0, 0], [1, 0]], 0)
    with pytest.raises(ValueError, match="non-finite"):
        resample([[0, 0], [np.nan, 0]], 1.0)
    with pytest.raises(ValueError, match=r"\(M, 2\)"):
        resample(np.zeros((3, 3)), 1.0)


def test_cut_to_reach_is_radial():
    chain = np.array([[0.0, 0.0], [1.0, 3.0], [-1.0, 6.0], [0.0, 9.0]])  # zigzag, reach 9
    long_ray = ray((0, 0), 0.0, 40.0)
    cut = cut_to_reach(long_ray, chain, margin=2.0)
    assert polyline_length(cut) == pytest.approx(11.0, abs=1e-12)
    # a wrong ray is cut at the same radius: it keeps all the length it is judged on
    wrong = ray((0, 0), 90.0, 40.0)
    assert polyline_length(cut_to_reach(wrong, chain, margin=2.0)) == pytest.approx(11.0,
                                                                                     abs=1e-12)
    short = ray((0, 0), 0.0, 5.0)
    assert np.array_equal(cut_to_reach(short, chain, margin=2.0), short)


# --------------------------------------------------------------------------------
# buffer scores
# --------------------------------------------------------------------------------

@pytest.mark.parametrize("theta", [20.0, 45.0, 70.0, 90.0])
@pytest.mark.parametrize("width", [0.5, 1.0, 2.0])
def test_buffer_two_rays_from_one_point(theta, width):
    """Two rays of length L at angle theta: each is within w of the other up to w / sin(theta)."""
    L = 10.0
    a = ray((0, 0), 0.0, L)
    b = ray((0, 0), theta, L)
    r = buffer_scores(a, b, width=width)
    expect = width / math.sin(math.radians(theta)) / L
    assert r["precision"] == pytest.approx(expect, abs=1e-12)
    assert r["recall"] == pytest.approx(expect, abs=1e-12)
    assert r["f1"] == pytest.approx(expect, abs=1e-12)


@pytest.mark.parametrize("angle", [0.0, 17.0, 90.0, 133.0])
def test_shifted_line_scores_one_at_1d_and_zero_at_half_d(angle):
    a = ray((5, 5), angle, 10 * D)
    n = np.array([math.cos(math.radians(angle)), -math.sin(math.radians(angle))])
    b = a + 0.75 * D * n
    assert buffer_scores(b, a, width=1.0 * D)["f1"] == 1.0
    assert buffer_scores(b, a, width=0.5 * D)["f1"] == 0.0


def test_shifted_arc():
    """Concentric arcs 0.75 d apart; 2000 vertices keep the chord sagitta < 1e-4 d."""
    t = np.linspace(0.0, 2.0, 2000)
    a = np.column_stack([np.cos(t), np.sin(t)]) * 6 * D
    b = np.column_stack([np.cos(t), np.sin(t)]) * 6.75 * D
    assert buffer_scores(b, a, width=1.0 * D)["f1"] == 1.0
    r = buffer_scores(b, a, width=0.5 * D)
    assert r["f1"] == 0.0 and r["precision"] == 0.0


def test_buffer_partial_overlap_of_collinear_segments():
    a = np.array([[0.0, 0.0], [10.0, 0.0]])
    b = np.array([[6.0, 0.0], [20.0, 0.0]])
    r = buffer_scores(a, b, width=1.0)
    assert r["precision"] == pytest.approx(5.0 / 10.0, abs=1e-12)  # a's x in [5, 10]
    assert r["recall"] == pytest.approx(5.0 / 14.0, abs=1e-12)     # b's x in [6, 11]


def test_buffer_single_point_curves():
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    near = buffer_scores([[5.0, 0.5]], line, width=1.0)
    # the point is matched; of the line, the chord of the unit disc about it is
    assert near["precision"] == 1.0
    assert near["recall"] == pytest.approx(2 * math.sqrt(1 - 0.5**2) / 10.0, abs=1e-12)
    assert buffer_scores([[5.0, 3.0]], line, width=1.0)["precision"] == 0.0
    assert buffer_scores([[1.0, 1.0]], [[1.0, 1.5]], width=1.0)["f1"] == 1.0


def test_buffer_rejects_bad_width():
    with pytest.raises(ValueError, match="width"):
        buffer_scores([[0, 0], [1, 0]], [[0, 0], [1, 0]], width=0)


# --------------------------------------------------------------------------------
# coherence, Frechet, direction, Jaccard
# --------------------------------------------------------------------------------

@pytest.mark.parametrize("theta", [10.0, 30.0, 60.0])
def test_coherence_depth_of_diverging_rays(theta):
    a = ray((0, 0), 0.0, 50.0)
    b = ray((0, 0), theta, 50.0)
    assert coherence_depth(a, b, width=2.0) == pytest.approx(2.0 / math.sin(math.radians(theta)),
                                                             abs=1e-9)


def test_coherence_depth_catches_a_detour_of_either_curve():
    obs = np.array([[0.0, 0.0], [10.0, 0.0]])
    pred = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [4.0, 3.0], [4.0, 0.0], [10.0, 0.0]])
    # obs stays within 1 of pred everywhere, but pred leaves obs at (3, 1), arc length 4
    assert coherence_depth(pred, obs, width=1.0) == pytest.approx(4.0, abs=1e-12)
    assert coherence_depth(obs, pred, width=1.0) == pytest.approx(4.0, abs=1e-12)


def test_coherence_depth_identical_and_far():
    a = ray((0, 0), 30.0, 25.0)
    assert coherence_depth(a, a, width=0.1) == pytest.approx(25.0, abs=1e-9)
    assert coherence_depth(a, a + [5.0, 0.0], width=1.0) == 0.0


def test_frechet_known_values():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    q = np.array([[0.0, 1.0], [2.0, 1.0]])
    # p's middle vertex must couple with a vertex of q: sqrt(2)
    assert frechet(p, q) == pytest.approx(math.sqrt(2.0), abs=1e-15)
    assert frechet(q, p) == frechet(p, q)
    a = resample(ray((0, 0), 20.0, 30.0), 0.5)
    assert frechet(a, a) == 0.0
    assert frechet(a, a + [0.0, 0.75]) == pytest.approx(0.75, abs=1e-12)
    # order matters, unlike Hausdorff: the reversed curve couples the two ends
    assert frechet(a, a[::-1]) == pytest.approx(30.0, abs=1e-9)


@pytest.mark.parametrize("theta", [0.0, 12.5, 90.0, 150.0, 180.0])
def test_direction_error_of_rays(theta):
    assert direction_error(ray((3, 4), 0.0, 100.0), ray((3, 4), theta, 100.0),
                           length=40.0) == pytest.approx(theta, abs=1e-9)


def test_direction_error_uses_the_common_span():
    # the prediction bends after 20 px; the chain is only 20 px long: they agree
    bent = np.vstack([ray((0, 0), 0.0, 20.0), ray((0, 20.0), 80.0, 60.0)[1:]])
    chain = ray((0, 0), 0.0, 20.0)
    assert direction_error(bent, chain, length=80.0) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(direction_error([[1, 1]], chain, length=10.0))


def test_jaccard():
    assert jaccard([1, 2, 3], [2, 3, 4]) == 0.5
    assert jaccard([1, 2, -1], [1, 2, -5]) == 1.0  # outside-any-grain marks are ignored
    assert jaccard([], [3]) == 0.0
    assert math.isnan(jaccard([-1], []))


def test_skill_identities():
    assert skill(0.4, 0.4) == 0.0
    assert skill(1.0, 0.3) == 1.0
    assert skill(0.1, 0.4) == pytest.approx(-0.5)
    assert skill(0.9, 1.0) is None and skill(None, 0.2) is None


@pytest.mark.parametrize("deg", [0.0, 17.0, 30.0, 45.0])
def test_skill_of_a_null_perfect_to_round_off_is_undefined(deg):
    # a ray cut at its chain's reach + 0.5 d ends on the 0.5 d buffer's edge: its F1 misses
    # 1 by round-off at some angles (measured 1 - 1.3e-15 at 17 deg), which gave a skill of
    # -5e14 before; it is a perfect null
    u = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg))])
    chain = np.array([0.0, 60.0, 160.0])[:, None] * u
    pred = np.array([0.0, 170.0])[:, None] * u
    f = buffer_scores(pred, chain, width=10.0)["f1"]
    assert f == pytest.approx(1.0, abs=1e-12)
    assert skill(0.3, f) is None
    assert skill(0.3, 1.0 - 1e-6) == pytest.approx((0.3 - 1 + 1e-6) / 1e-6)


# --------------------------------------------------------------------------------
# compare: pairing and aggregation
# --------------------------------------------------------------------------------

def two_ray_case(swap_chains=False, with_load=True):
    p = np.array([100.0, 0.0])
    rays = {(0, "+"): ray(p, 40.0, 10 * D, D / 4), (0, "-"): ray(p, -40.0, 10 * D, D / 4)}
    chains = {0: (0, ray(p, -40.0, 8 * D, D)[1:], None), 1: (0, ray(p, 40.0, 8 * D, D)[1:], None)}
    if swap_chains:
        chains = {0: chains[1], 1: chains[0]}
    return curves_df(rays), chains_df(chains, with_load=with_load)


@pytest.mark.parametrize("swap", [False, True])
@pytest.mark.parametrize("with_load", [True, False])
def test_compare_pairs_by_assignment(swap, with_load):
    curves, chains = two_ray_case(swap, with_load)
    res = compare(curves, chains, diameter=D)
    assert res["n_pairs"] == 2 and res["n_unmatched_rays"] == 0
    want = {"+": 1 if not swap else 0, "-": 0 if not swap else 1}
    for p in res["pairs"]:
        assert p["chain"] == want[p["branch"]]
    # the chains start one diameter out; prefixed with the load point (load column) or
    # not, every metric must show a match: chain reach 8 d, cut ray 8.5 d
    assert res["f1"]["1"] == pytest.approx(1.0, abs=1e-12)
    assert res["frechet_d"] <= 1.0
    assert res["direction_error_deg"] == pytest.approx(0.0, abs=1e-9)


def test_compare_unmatched_items_count_as_zero():
    curves, chains = two_ray_case()
    one_chain = chains[chains[S.CHAIN] == 1]
    res = compare(curves, one_chain, diameter=D)
    assert res["n_pairs"] == 1 and res["unmatched_rays"] == [[0, "-"]]
    assert res["f1"]["1"] == pytest.approx(0.5, abs=1e-12)  # (1 + 0) / 2 items
    assert res["recall"]["1"] == pytest.approx(0.5, abs=1e-12)
    one_ray = curves[curves[S.BRANCH] == "+"]
    res = compare(one_ray, chains, diameter=D)
    assert res["unmatched_chains"] == [0] and res["f1"]["1"] == pytest.approx(0.5, abs=1e-12)


def test_compare_chain_of_an_unpredicted_load_is_unmatched():
    curves, chains = two_ray_case()
    extra = chains[chains[S.CHAIN] == 0].assign(**{S.CHAIN: 7, S.LOAD: 3})
    res = compare(curves, pd.concat([chains, extra]), diameter=D)
    assert res["n_pairs"] == 2 and res["unmatched_chains"] == [7]
    assert res["f1"]["1"] == pytest.approx(2.0 / 3.0, abs=1e-12)


def test_long_correct_ray_is_not_punished_but_a_wrong_one_is():
    p = (0.0, 0.0)
    chain = chains_df({0: (0, ray(p, 0.0, 4 * D, D), None)})
    long_ok = curves_df({(0, "+"): ray(p, 0.0, 30 * D, D / 4)})
    cut = compare(long_ok, chain, diameter=D)
    uncut = compare(long_ok, chain, diameter=D, reach=None)
    assert cut["f1"]["0.5"] == pytest.approx(1.0, abs=1e-12)
    # uncut, precision counts the 26 d the chain never reached
    assert uncut["precision"]["1"] == pytest.approx(5.0 / 30.0, abs=1e-12)
    wrong = curves_df({(0, "+"): ray(p, 60.0, 30 * D, D / 4)})
    res = compare(wrong, chain, diameter=D)
    assert res["f1"]["1"] <= 0.3
    assert res["direction_error_deg"] == pytest.approx(60.0, abs=1e-9)


@pytest.mark.parametrize("k", [0.5, 3.0])
def test_compare_is_in_disk_diameters(k):
    curves, chains = two_ray_case()
    base = compare(curves, chains, diameter=D)
    sc = compare(curves.assign(x=curves[S.X] * k, y=curves[S.Y] * k),
                 chains.assign(x=chains[S.X] * k, y=chains[S.Y] * k), diameter=D * k)
    for key in ("f1", "precision", "recall", "coherence_depth_d"):
        for w in ("0.5", "1"):
            assert sc[key][w] == pytest.approx(base[key][w], abs=1e-9)
    assert sc["frechet_d"] == pytest.approx(base["frechet_d"], rel=1e-9)


def test_compare_rejects_bad_input():
    curves, chains = two_ray_case()
    with pytest.raises(ValueError, match="diameter"):
        compare(curves, chains, diameter=0)
    with pytest.raises(ValueError, match="missing column 'step'"):
        compare(curves.drop(columns=[S.STEP]), chains, diameter=D)


def test_width_key():
    assert [width_key(w) for w in (0.5, 1.0, 1.25)] == ["0.5", "1", "1.25"]
    curves, chains = two_ray_case()
    # two widths with one key: one width's scores would overwrite the other's
    with pytest.raises(ValueError, match="share the keys"):
        compare(curves, chains, diameter=D, widths=(0.5, 0.5000001, 1.0))


@pytest.mark.parametrize("angle", [0.0, 90.0, 150.0])
def test_a_single_point_chain_observes_nothing(angle):
    # a chain that is only its load point has zero reach: a ray cut to it scored F1 = 1
    # in any direction; it is listed and counted as unmatched instead
    p = np.array([100.0, 0.0])
    cv = curves_df({(0, "+"): ray(p, angle, 12 * D, D / 2)})
    ch = chains_df({0: (0, np.array([p]), [5])})
    res = compare(cv, ch, diameter=D)
    assert res["pairs"] == [] and res["empty_chains"] == [0]
    assert res["unmatched_chains"] == [0] and res["unmatched_rays"] == [[0, "+"]]
    assert res["f1"] == {"0.5": 0.0, "1": 0.0}


# --------------------------------------------------------------------------------
# nulls
# --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scene():
    return planted_scene()


def test_null_straight_and_fixed30(scene):
    _, _, disks, contacts, loads = scene
    (st,) = null_curves("straight", loads, disks, contacts, diameter=D, length=8 * D)
    assert set(st[S.BRANCH]) == {"+"}
    pts = st[[S.X, S.Y]].to_numpy()
    assert polyline_length(pts) == pytest.approx(8 * D, abs=1e-9)
    assert np.allclose(pts[:, 0], loads[S.X].iloc[0], atol=1e-12)  # load points down (+y)
    # every labelled point lies inside its grain
    xy = disks.set_index(S.ID).loc[st[S.DISK][st[S.DISK] >= 0], [S.X, S.Y]].to_numpy()
    inside = np.hypot(*(pts[st[S.DISK] >= 0] - xy).T)
    assert np.all(inside[1:] <= D / 2 + 1e-9)
    (fx,) = null_curves("fixed30", loads, disks, contacts, diameter=D, length=8 * D)
    for br, sign in (("+", 1), ("-", -1)):
        c = fx[fx[S.BRANCH] == br][[S.X, S.Y]].to_numpy()
        v = c[-1] - c[0]
        # "+" turns (0, 1) by +30 deg with [[c, -s], [s, c]]: towards -x
        assert math.degrees(math.atan2(-v[0], v[1])) == pytest.approx(sign * 30.0, abs=1e-9)


def test_null_random_walk_rules(scene):
    _, _, disks, contacts, loads = scene
    walks = null_curves("random_walk", loads, disks, contacts, diameter=D, length=8 * D,
                        rng=3, n_walks=20, n_grains={(0, "+"): 6, (0, "-"): 9})
    assert len(walks) == 20
    again = null_curves("random_walk", loads, disks, contacts, diameter=D, length=8 * D,
                        rng=3, n_walks=20, n_grains={(0, "+"): 6, (0, "-"): 9})
    assert all(a.equals(b) for a, b in zip(walks, again))
    edges = set(map(tuple, contacts[[S.I, S.J]].to_numpy())) | \
        set(map(tuple, contacts[[S.J, S.I]].to_numpy()))
    p = loads[[S.X, S.Y]].to_numpy()[0]
    centres = disks.set_index(S.ID)[[S.X, S.Y]]
    distinct = set()
    for w in walks:
        for br, n in (("+", 6), ("-", 9)):
            g = w[w[S.BRANCH] == br][S.DISK].to_numpy()[1:]   # after the load point
            # the ray's grain count (the lattice ahead has room), no grain twice
            assert len(g) == n and len(set(g)) == n
            assert all((a, b) in edges for a, b in zip(g[:-1], g[1:]))
            assert g[0] == loads[S.DISK].iloc[0]
            ahead = (centres.loc[g[1:]].to_numpy() - p) @ np.array([0.0, 1.0])
            assert np.all(ahead > 0)
            distinct.add(tuple(g))
    assert len(distinct) > 10  # the walks are random, not one path repeated


def test_null_walk_in_a_small_packing_is_as_long_as_it_can_be():
    disks, contacts = lattice(nx=6, ny=3)
    bottom = int(disks[S.Y].idxmax())
    b = disks.loc[bottom]
    loads = pd.DataFrame({S.LOAD: [0], S.X: [b[S.X]], S.Y: [b[S.Y] + D / 2], S.FX: [0.0],
                          S.FY: [-1.0], S.DISK: [bottom]})
    walks = null_curves("random_walk", loads, disks, contacts, diameter=D, length=30 * D,
                        rng=0, n_walks=5)
    for w in walks:
        for _, br in w.groupby(S.BRANCH):
            g = br[S.DISK].to_numpy()[1:]
            assert len(set(g)) == len(g) <= len(disks)
            # 31 grains asked of 18: backing up out of dead ends, the search finds
            # paths through most of the packing (a plain walk traps itself early)
            assert len(g) >= 15
            assert (br[S.Y].to_numpy()[1:] <= b[S.Y] + 1e-9).all()


def test_null_errors(scene):
    _, _, disks, contacts, loads = scene
    with pytest.raises(ValueError, match="unknown kind"):
        null_curves("zigzag", loads, disks, contacts, diameter=D, length=D)
    with pytest.raises(ValueError, match="no direction"):
        null_curves("straight", loads.assign(fy=0.0), disks, contacts, diameter=D, length=D)
    # two loads of one id would merge into one (load, branch) curve
    with pytest.raises(ValueError, match="load id 0 appears more than once"):
        null_curves("straight", pd.concat([loads, loads.assign(**{S.X: loads[S.X] - 4 * D})]),
                    disks, contacts, diameter=D, length=D)


def test_null_ray_of_no_length_is_its_load_point(scene):
    # it raised IndexError on a load with a disk (an empty ray whose first point was labelled)
    _, _, disks, contacts, loads = scene
    for kind, n in (("straight", 1), ("fixed30", 2)):
        (c,) = null_curves(kind, loads, disks, contacts, diameter=D, length=0.0)
        assert len(c) == n
        np.testing.assert_array_equal(c[[S.X, S.Y]].to_numpy(),
                                      np.repeat(loads[[S.X, S.Y]].to_numpy(float), n, axis=0))
        assert (c[S.DISK] == loads[S.DISK].iloc[0]).all()


def test_a_non_finite_load_point_is_named(scene):
    curves, chains, *_ = scene
    with pytest.raises(ValueError, match=r"load_points: load 0 has non-finite x, y"):
        compare(curves, chains, diameter=D, load_points={0: (float("nan"), 0.0)})


# --------------------------------------------------------------------------------
# score_frame
# --------------------------------------------------------------------------------

def _json(score):
    return json.loads(json.dumps(score, allow_nan=False))


@pytest.mark.parametrize("theta", [50.0, 65.0])
def test_planted_along_characteristics_scores_high(theta):
    score = score_frame(*planted_scene(theta), n_walks=20, load_traces=PLANTED_SPLIT)
    assert score["scored"] and score["reason"] is None
    for w in ("0.5", "1"):
        assert score["f1"][w] >= 0.9
        for kind in ("straight", "fixed30", "random_walk"):
            assert score["skill"][kind][w] >= 0.5
    assert score["direction_error_deg"] <= 5.0   # chain zigzag within 0.45 d
    assert score["frac_hyperbolic"] == 1.0 and score["tension"] is False
    assert _json(score) == score


@pytest.mark.parametrize("chain_theta", [0.0, 10.0, 20.0, 85.0])
def test_planted_elsewhere_scores_low(chain_theta):
    """Rays at +-55 deg; chains at 35-55 deg from them, or 30 deg off and far from straight."""
    score = score_frame(*planted_scene(55.0, chain_theta), n_walks=20)
    for w in ("0.5", "1"):
        assert score["f1"][w] <= 0.3
        assert score["skill_vs_best_null"][w] <= 0.1
        if chain_theta <= 20.0:
            for kind in ("straight", "fixed30", "random_walk"):
                assert score["skill"][kind][w] <= 0.1
    if chain_theta == 85.0:
        # a ray 30 deg off the chains does beat one 85 deg off: skill is graded, not a veto
        assert score["skill"]["straight"]["0.5"] > 0.1


def test_prediction_equal_to_a_null_has_zero_skill(scene):
    _, chains, disks, contacts, loads = scene
    (st,) = null_curves("straight", loads, disks, contacts, diameter=D, length=12 * D)
    score = score_frame(st, chains, disks, contacts, loads, n_walks=5)
    for w in ("0.5", "1"):
        assert score["skill"]["straight"][w] == pytest.approx(0.0, abs=1e-12)


def test_perfect_prediction_has_skill_one(scene):
    curves, _, disks, contacts, loads = scene
    chains = curves.rename(columns={S.STEP: S.ORDER}).assign(
        **{S.CHAIN: (curves[S.BRANCH] == "-").astype(int)})
    score = score_frame(curves, chains, disks, contacts, loads, n_walks=5)
    assert score["frechet_d"] == 0.0
    for w in ("0.5", "1"):
        assert score["f1"][w] == 1.0
        assert all(score["skill"][k][w] == 1.0 for k in score["skill"])


@pytest.mark.parametrize("drop", ["loads", "curves", "chains", "disks"])
def test_not_scored_says_why(scene, drop):
    parts = dict(zip(["curves", "chains", "disks", "contacts", "loads"], scene))
    parts[drop] = parts[drop].iloc[0:0]
    score = score_frame(*parts.values(), n_walks=2)
    assert score["scored"] is False
    assert {"loads": "no load", "curves": "no predicted curve", "chains": "no observed chain",
            "disks": "no disks"}[drop] in score["reason"]
    assert _json(score) == score


def test_regime_fraction_tension_and_dropping(scene):
    curves, chains, disks, contacts, loads = scene
    c = curves.copy()
    grains = c[c[S.DISK] >= 0][S.DISK].unique()
    c.loc[c[S.DISK].isin(grains[:3]), S.REGIME] = S.ELLIPTIC
    split = [{"load": 0, "A+": 1.2, "A-": -0.2, "tension": True}]
    score = score_frame(c, chains, disks, contacts, loads, n_walks=2, load_traces=split)
    assert score["frac_hyperbolic"] == pytest.approx(1 - 3 / len(grains))
    assert score["n_traced_grains"] == len(grains)
    assert score["tension"] is True and score["load_split"][0]["A-"] == -0.2
    # fall back on the fabric's regimes when the curves have none
    fabric = pd.DataFrame({S.ID: disks[S.ID], S.REGIME: S.HYPERBOLIC})
    fabric.loc[fabric[S.ID].isin(grains[:3]), S.REGIME] = S.ELLIPTIC
    fb = score_frame(c.drop(columns=[S.REGIME]), chains, disks, contacts, loads, n_walks=2,
                     fabric=fabric)
    assert fb["frac_hyperbolic"] == score["frac_hyperbolic"]
    dropped = score_frame(c, chains, disks, contacts, loads, n_walks=2, drop_tensile=True,
                          load_traces=split)
    assert dropped["dropped_rays"] == [[0, "-"]] and dropped["n_rays"] == 1
    assert dropped["f1"]["1"] == pytest.approx(0.5, abs=0.01)  # the "-" chain is unmatched
    none = score_frame(c, chains, disks, contacts, loads, n_walks=2)
    assert none["tension"] is None and any("tension" in n for n in none["notes"])


def test_random_walk_null_is_seeded(scene):
    a = score_frame(*scene, n_walks=8, rng=1)
    b = score_frame(*scene, n_walks=8, rng=1)
    c = score_frame(*scene, n_walks=8, rng=2)
    assert a == b
    assert a["nulls"]["random_walk"]["f1"] != c["nulls"]["random_walk"]["f1"]
    assert a["nulls"]["random_walk"]["n_samples"] == 8


def test_aggregate_and_flatten(scene):
    good = score_frame(*scene, n_walks=4)
    bad = score_frame(scene[0], scene[1].iloc[0:0], *scene[2:], n_walks=4)
    row = flatten(good)
    assert row["f1_w0.5"] == good["f1"]["0.5"]
    assert row["skill_random_walk_w1"] == good["skill"]["random_walk"]["1"]
    agg = aggregate([good, good, bad])
    assert agg["n_frames"] == 3 and agg["n_scored"] == 2
    assert agg["not_scored"] == "no observed chain: 1"
    assert agg["f1_w1_mean"] == pytest.approx(good["f1"]["1"])
    assert agg["f1_w1_median"] == pytest.approx(good["f1"]["1"])
    assert agg["skill_pooled_straight_w1"] == pytest.approx(good["skill"]["straight"]["1"])
    # pooled against the null of highest mean F1 (it was looked up under a key that never
    # exists, so always None)
    best = max(good["nulls"][k]["f1"]["1"] for k in good["nulls"])
    assert agg["skill_pooled_best_null_w1"] == pytest.approx(skill(good["f1"]["1"], best))
    pd.DataFrame([agg])  # one summary.csv row


def test_jaccard_without_grain_labels_is_undefined_not_zero():
    curves, chains, disks, contacts, loads = planted_scene()
    score = score_frame(curves.drop(columns=[S.DISK]), chains.drop(columns=[S.DISK]), disks,
                        contacts, loads, n_walks=2)
    assert score["scored"] and score["pairs"]
    assert score["jaccard"] is None
    assert any(n.startswith("jaccard:") for n in score["notes"])


def test_random_walk_budget_of_an_unlabelled_ray(monkeypatch):
    # a ray without grain labels gets its length in grains, not a one-grain walk (which
    # had flipped the sign of skill against the random walk on this scene)
    from photoelastic.score import frame as score_mod

    curves, chains, disks, contacts, loads = planted_scene(theta=40.0, chain_theta=55.0)
    seen = []

    def spy(kind, *a, **k):
        if kind == "random_walk":
            seen.append(k["n_grains"])
        return null_rays(kind, *a, **k)

    monkeypatch.setattr(score_mod, "null_rays", spy)
    bare = curves.drop(columns=[S.DISK])
    score_frame(bare, chains, disks, contacts, loads, n_walks=2, load_traces=PLANTED_SPLIT)
    xy = curves[curves[S.BRANCH] == S.BRANCH_PLUS].sort_values(S.STEP)[[S.X, S.Y]].to_numpy()
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    expect = int(round(length / (2 * disks[S.R].mean()))) + 1
    assert seen[-1][(0, S.BRANCH_PLUS)] == expect and expect > 5


def test_pruned_pairs_agree_with_all_pairs(monkeypatch):
    """Long curves go through the k-d tree pruning; it must not change a single length."""

    rng = np.random.default_rng(7)
    a = np.cumsum(rng.normal(0.0, 1.0, (400, 2)), axis=0)
    b = a[::-1] + rng.normal(0.0, 1.5, a.shape)
    b[150:170] += 40.0  # a long excursion, so the two segment lengths differ a lot
    assert 399 * 399 > score_buffers._DENSE_PAIRS
    pruned = [buffer_scores(a, b, width=w) for w in (0.7, 2.0)] + \
        [coherence_depth(a, b[::-1], width=2.0)]
    monkeypatch.setattr(score_buffers, "_DENSE_PAIRS", 10**9)
    dense = [buffer_scores(a, b, width=w) for w in (0.7, 2.0)] + \
        [coherence_depth(a, b[::-1], width=2.0)]
    for p, q in zip(pruned[:2], dense[:2]):
        for k in ("precision", "recall", "f1"):
            assert p[k] == pytest.approx(q[k], abs=1e-12)  # same intervals, summed in order
    assert pruned[2] == pytest.approx(dense[2], abs=1e-9)
    assert 0.0 < pruned[0]["f1"] < 1.0  # a case with partial coverage, not a trivial one


@pytest.mark.slow
@pytest.mark.parametrize("dense", [False, True])
def test_several_widths_in_one_pass_equal_one_width_at_a_time(monkeypatch, dense):
    # the scorer computes every width of a curve pair in one pass (candidate pairs pruned
    # with the largest width): each must equal the public one-width call exactly

    if dense:
        monkeypatch.setattr(score_buffers, "_DENSE_PAIRS", 10**9)
    rng = np.random.default_rng(11)
    a = np.cumsum(rng.normal(0.0, 1.0, (300, 2)), axis=0)
    b = a[::-1] + rng.normal(0.0, 1.5, a.shape)
    b[100:130] += 30.0
    # and a curve 5 px beside a straight one: only the widest width reaches it, through
    # segment pairs farther apart than the narrower widths would keep
    line = np.column_stack([np.arange(300.0), np.zeros(300)])
    assert dense or 299 * 299 > score_buffers._DENSE_PAIRS
    widths = np.array([0.3, 0.7, 2.0, 6.0])
    for p, q in ((a, b), (line, line + [0.0, 5.0])):
        many = score_buffers._buffers(p, q, widths)
        depth = score_buffers._coherence(p, q[::-1], widths)
        for w, got, dep in zip(widths, many, depth):
            assert got == buffer_scores(p, q, width=w)
            assert dep == coherence_depth(p, q[::-1], width=w)
        f1 = [g["f1"] for g in many]
        assert f1 == sorted(f1) and f1[0] < f1[-1]   # growing with w, not all equal
    assert [g["f1"] for g in many] == [0.0, 0.0, 0.0, 1.0]


def test_score_frame_without_optional_columns(scene):
    """Chains without load, loads without disk, curves without regime still score."""
    curves, chains, disks, contacts, loads = scene
    full = score_frame(*scene, n_walks=4)
    bare = score_frame(curves.drop(columns=[S.REGIME]),
                       chains.drop(columns=[S.LOAD, S.BRANCH], errors="ignore"),
                       disks, contacts.drop(columns=[S.KIND]), loads.drop(columns=[S.DISK]),
                       n_walks=4)
    assert bare["scored"] and bare["frac_hyperbolic"] is None
    # unprefixed chains start at the load grain's centre, half a diameter in
    for w in ("0.5", "1"):
        assert bare["f1"][w] >= 0.9 and full["f1"][w] >= 0.9
    assert bare["nulls"]["random_walk"]["n_samples"] == 4
    assert _json(bare) == bare


def test_single_point_rays_predict_nothing(scene):
    curves, chains, disks, contacts, loads = scene
    # the tracer's "no direction" output: one row per branch at the load point
    stub = curves[curves[S.STEP] == 0]
    res = compare(stub, chains, diameter=D)
    assert res["empty_rays"] == [[0, "+"], [0, "-"]] and res["n_pairs"] == 0
    assert res["f1"] == {"0.5": 0.0, "1": 0.0}  # both chains unmatched, not credited
    score = score_frame(stub, chains, disks, contacts, loads, n_walks=2)
    assert not score["scored"] and "single point" in score["reason"]
    half = pd.concat([curves[curves[S.BRANCH] == "+"], stub[stub[S.BRANCH] == "-"]])
    score = score_frame(half, chains, disks, contacts, loads, n_walks=2)
    assert score["scored"] and score["empty_rays"] == [[0, "-"]] and score["n_rays"] == 1
    assert score["f1"]["1"] == pytest.approx(0.5, abs=0.01)


# --------------------------------------------------------------------------------
# rules the planted scenes cannot tell apart (mutation audit)
# --------------------------------------------------------------------------------

def _edges(contacts):
    ij = contacts[[S.I, S.J]].to_numpy()
    return set(map(tuple, ij)) | set(map(tuple, ij[:, ::-1]))


def test_null_walk_never_steps_behind_the_load_line():
    # a load mid-packing pushing along +x on the left rim of grain 12 of row 7: the load
    # line x = 240 px passes exactly through the centres of the grain's up-left and
    # down-left neighbours (x = 12 d, rows 6 and 8) and half the packing lies behind it.
    # Every step after the load grain must go to a centre strictly ahead: x > 240
    disks, contacts = lattice()
    g = 7 * 24 + 12
    c = disks.loc[g, [S.X, S.Y]].to_numpy(float)
    p = c - [D / 2, 0.0]
    assert p[0] == 240.0
    on_line = disks.index[disks[S.X] == p[0]]
    assert len(set(on_line) & set(contacts.loc[contacts[S.I] == g, S.J]) |
               set(on_line) & set(contacts.loc[contacts[S.J] == g, S.I])) == 2
    loads = pd.DataFrame({S.LOAD: [0], S.X: [p[0]], S.Y: [p[1]], S.FX: [3.0], S.FY: [0.0],
                          S.DISK: [g]})
    walks = null_curves("random_walk", loads, disks, contacts, diameter=D, length=D, rng=5,
                        n_walks=20, n_grains=12)
    x = disks.set_index(S.ID)[S.X]
    for w in walks:
        for _, br in w.groupby(S.BRANCH):
            grains = br.sort_values(S.STEP)[S.DISK].to_numpy()[1:]
            assert grains[0] == g and len(grains) == 12   # room enough ahead for 12
            assert (x.loc[grains[1:]].to_numpy() > p[0]).all()


def test_null_walk_never_uses_an_invalid_contact():
    # every horizontal contact (same lattice row) rejected: the walks must go along the
    # +-60 deg lattice lines only, through the valid contacts
    disks, contacts = lattice()
    y = disks[S.Y].to_numpy()
    flat = np.isclose(y[contacts[S.I]], y[contacts[S.J]], rtol=0.0, atol=1e-9)
    contacts = contacts.assign(**{S.VALID: ~flat})
    assert flat.sum() > 300
    _, _, _, _, loads = planted_scene()
    walks = null_curves("random_walk", loads, disks, contacts, diameter=D, length=D, rng=1,
                        n_walks=20, n_grains=10)
    valid = _edges(contacts[contacts[S.VALID]])
    for w in walks:
        for _, br in w.groupby(S.BRANCH):
            grains = br.sort_values(S.STEP)[S.DISK].to_numpy()[1:]
            assert len(grains) == 10
            assert all((a, b) in valid for a, b in zip(grains[:-1], grains[1:]))


def test_pair_jaccard_counts_only_the_ray_cut_to_the_chain_reach():
    # a correct ray along the top row, 20 d long, past a chain of the row's first 5 grains:
    # cut at the chain's reach (4.5 d from the load point) + 0.5 d, the ray's grains are
    # exactly the chain's (Jaccard 1); the whole ray crosses 20 grains (it would be 1/4).
    # Points every 7 px never land on a contact (multiples of 20 px from the load point),
    # where the grain label would be a tie
    disks, _ = lattice()
    row = disks.index[disks[S.Y] == D / 2][:5].to_numpy()
    p = np.array([-D / 2, D / 2])
    pts = ray(p, 90.0, 20 * D, 7.0)
    cv = curves_df({(0, "+"): pts}, disks)
    assert len(set(cv[S.DISK]) - {-1}) == 20
    ch = chains_df({0: (0, disks.loc[row, [S.X, S.Y]].to_numpy(float), row)})
    res = compare(cv, ch, diameter=D)
    (pair,) = res["pairs"]
    assert pair["length_pred_scored_d"] == pytest.approx(5.0, abs=1e-12)
    assert pair["f1"]["0.5"] == pytest.approx(1.0, abs=1e-12)
    assert pair["jaccard"] == 1.0


@pytest.fixture
def null_spy(monkeypatch):
    """The null curves score_frame draws, by kind (the real ones, recorded as curves)."""
    from photoelastic.score import frame as score_mod
    from photoelastic.score.nulls import _as_curves
    got = {}

    def spy(kind, *a, **k):
        out = null_rays(kind, *a, **k)
        got[kind] = [_as_curves(c) for c in out]
        return out

    monkeypatch.setattr(score_mod, "null_rays", spy)
    return got


def test_straight_and_fixed_null_rays_are_as_long_as_the_longest_ray_of_their_load(
        null_spy):
    # docs/scoring.md: "the straight and fixed rays are as long as the longest predicted ray
    # of the same load". Load 0: rays of 12 d and 7 d; load 1 (a second load on the top
    # row): one ray of 5 d
    curves, chains, disks, contacts, loads = planted_scene()
    p0 = loads[[S.X, S.Y]].to_numpy(float)[0]
    p1 = p0 + [-8 * D, 0.0]
    cv = curves_df({(0, "+"): ray(p0, 55.0, 12 * D, D / 2), (0, "-"): ray(p0, -55.0, 7 * D, D / 2),
                    (1, "+"): ray(p1, 30.0, 5 * D, D / 2)}, disks)
    two = pd.concat([loads, loads.assign(**{S.LOAD: 1, S.X: p1[0], S.DISK: -1})],
                    ignore_index=True)
    got = null_spy
    score = score_frame(cv, chains, disks, contacts, two, n_walks=2)
    assert score["scored"]
    want = {0: 12 * D, 1: 5 * D}
    for kind, n_rays in (("straight", 2), ("fixed30", 4)):
        (null,) = got[kind]
        rays = list(null.groupby([S.LOAD, S.BRANCH]))
        assert len(rays) == n_rays
        for (load, _), r in rays:
            xy = r.sort_values(S.STEP)[[S.X, S.Y]].to_numpy()
            assert polyline_length(xy) == pytest.approx(want[load], abs=1e-9)  # round-off, px


def test_pooled_skill_against_the_best_null_takes_the_null_of_highest_mean_f1():
    from photoelastic.score.aggregate import aggregate_rows

    # two frames of an imperfect prediction (F1 0.6, 0.4: mean 0.5); the nulls' mean F1:
    # straight 0.15, fixed30 0.3, random walk 0.2. The best null is fixed30: skill
    # (0.5 - 0.3) / (1 - 0.3) = 2/7 (against the worst, straight, it would be 0.41)
    rows = [{"scored": True, "f1_w1": f, "straight_f1_w1": s, "fixed30_f1_w1": x,
             "random_walk_f1_w1": r, "skill_straight_w1": skill(f, s),
             "skill_fixed30_w1": skill(f, x), "skill_random_walk_w1": skill(f, r),
             "skill_best_null_w1": skill(f, max(s, x, r))}
            for f, s, x, r in ((0.6, 0.1, 0.4, 0.3), (0.4, 0.2, 0.2, 0.1))]
    agg = aggregate_rows(rows)
    means = {k: np.mean([r[f"{k}_f1_w1"] for r in rows]) for k in ("straight", "fixed30",
                                                                    "random_walk")}
    best = max(means.values())
    assert best == means["fixed30"] and len(set(means.values())) == 3
    assert agg["skill_pooled_best_null_w1"] == pytest.approx((0.5 - best) / (1 - best),
                                                             abs=1e-12)
    assert agg["skill_pooled_best_null_w1"] == pytest.approx(2 / 7, abs=1e-12)
    assert agg["skill_pooled_straight_w1"] == pytest.approx((0.5 - 0.15) / 0.85, abs=1e-12)


def test_pooled_skill_against_the_best_null_on_scored_frames():
    # the same through score_frame and aggregate, on frames with 0 < F1 < 1
    scores = [score_frame(*planted_scene(55.0, ct), n_walks=4) for ct in (45.0, 65.0)]
    agg = aggregate(scores)
    for w in ("0.5", "1"):
        f1 = np.mean([s["f1"][w] for s in scores])
        assert 0.0 < f1 < 1.0
        pooled = {k: np.mean([s["nulls"][k]["f1"][w] for s in scores]) for k in scores[0]["nulls"]}
        assert max(pooled.values()) > min(pooled.values()) + 0.05
        assert agg[f"skill_pooled_best_null_w{w}"] == pytest.approx(
            skill(f1, max(pooled.values())), abs=1e-12)


def test_null_f1_std_is_the_spread_over_the_walks(scene, null_spy):
    got = null_spy
    score = score_frame(*scene, n_walks=8)
    chains, loads = scene[1], scene[4]
    lp = {int(r[S.LOAD]): (r[S.X], r[S.Y]) for _, r in loads.iterrows()}
    for kind in ("straight", "fixed30", "random_walk"):
        f1 = [compare(c, chains, diameter=D, load_points=lp)["f1"] for c in got[kind]]
        for w in ("0.5", "1"):
            vals = [f[w] for f in f1]
            assert score["nulls"][kind]["f1"][w] == pytest.approx(np.mean(vals), abs=1e-12)
            assert score["nulls"][kind]["f1_std"][w] == pytest.approx(np.std(vals), abs=1e-12)
    assert score["nulls"]["straight"]["f1_std"] == {"0.5": 0.0, "1": 0.0}  # one sample
    assert score["nulls"]["random_walk"]["f1_std"]["1"] > 0.01            # walks differ


def test_pairing_of_equal_f1_is_decided_by_direction():
    # chains far from both rays (no load column: not prefixed with the load point), so
    # every pair has F1 = 0; the direction breaks the tie: the +40 deg ray takes the
    # +40 deg chain (id 1), though the ids' order would pair it with chain 0
    p = np.array([100.0, 0.0])
    cv = curves_df({(0, "+"): ray(p, 40.0, 10 * D, D / 4), (0, "-"): ray(p, -40.0, 10 * D, D / 4)})
    far = p + [0.0, 40 * D]
    ch = chains_df({0: (0, ray(far + [-30 * D, 0.0], -40.0, 8 * D, D), None),
                    1: (0, ray(far + [30 * D, 0.0], 40.0, 8 * D, D), None)}, with_load=False)
    res = compare(cv, ch, diameter=D)
    assert res["f1"] == {"0.5": 0.0, "1": 0.0}
    assert {p["branch"]: p["chain"] for p in res["pairs"]} == {"+": 1, "-": 0}
    assert res["direction_error_deg"] == pytest.approx(0.0, abs=1e-9)


def test_dropping_tensile_rays_needs_the_load_split():
    with pytest.raises(ValueError, match="drop_tensile needs load_traces"):
        score_frame(*planted_scene(50.0), n_walks=2, drop_tensile=True)
