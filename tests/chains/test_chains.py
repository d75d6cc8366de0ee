"""Observed chains: strong network, Peters-rule growth from the load, image ridges."""

from __future__ import annotations

import functools
import importlib

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic import chains, schema
from photoelastic.chains import extract as chains_extract

R = 10.0  # disk radius of the lattice fixtures, px
#: Peters et al.'s rule: the brightest admissible neighbour, no strength floor
PETERS = dict(chains.PETERS_RULE)


def lattice(nx=21, ny=14, r=R, x0=30.0, y0=30.0):
    """Triangular lattice of touching disks (rows along x) and its contacts.

    Lattice directions are 0, +-60 deg from x, i.e. +-30 deg from the vertical: a
    vertical load on the top row has two straight lattice lines at +-30 deg below it.
    """
    pts = []
    for j in range(ny):
        for i in range(nx):
            pts.append((x0 + 2 * r * i + (r if j % 2 else 0.0), y0 + np.sqrt(3) * r * j))
    xy = np.array(pts)
    disks = pd.DataFrame({schema.ID: np.arange(len(xy)), schema.X: xy[:, 0],
                          schema.Y: xy[:, 1], schema.R: r})
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    ii, jj = np.nonzero(np.triu(d < 2 * r + 1e-6, 1))
    mid = (xy[ii] + xy[jj]) / 2
    contacts = pd.DataFrame({schema.I: ii, schema.J: jj, schema.X: mid[:, 0],
                             schema.Y: mid[:, 1], schema.KIND: schema.KIND_DISK,
                             schema.VALID: True})
    return disks, contacts


def ray_disks(disks, start, direction, n):
    """Ids of the n disks nearest the points start + m * 2R * direction, m = 1..n."""
    xy = disks[[schema.X, schema.Y]].to_numpy()
    out = []
    for m in range(1, n + 1):
        p = start + m * 2 * R * np.asarray(direction)
        out.append(int(np.argmin(np.hypot(*(xy - p).T))))
    return out


def planted(rng=0, noise=0.02, length=8, turn_deg=0.0):
    """Lattice with two planted chains at +-30 deg from a downward load on the top row."""
    rng = np.random.default_rng(rng)
    disks, contacts = lattice()
    load_disk = 10
    c = disks.loc[load_disk, [schema.X, schema.Y]].to_numpy(float)
    a = np.radians(30.0)
    left = ray_disks(disks, c, (-np.sin(a), np.cos(a)), length)
    right = ray_disks(disks, c, (np.sin(a), np.cos(a)), length)
    g = 0.05 + noise * rng.random(len(disks))
    g[[load_disk, *left, *right]] = 1.0 + noise * rng.random(1 + 2 * length)
    disks[schema.G2] = g
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [c[0]], schema.Y: [c[1] - R],
                          schema.FX: [0.0], schema.FY: [1.0], schema.DISK: [load_disk]})
    return disks, contacts, loads, load_disk, left, right


def jaccard(a, b):
    a, b = set(a), set(b)
    return len(a & b) / len(a | b)


# --------------------------------------------------------------------------------
# strong network
# --------------------------------------------------------------------------------

def test_strong_network_threshold_is_mean_plus_k_std():
    g = np.array([0.0, 1.0, 2.0, 3.0, 10.0, np.nan])
    fin = g[np.isfinite(g)]
    for k in (0.0, 0.5, 1.0):
        want = np.isfinite(g) & (np.nan_to_num(g, nan=-1) > fin.mean() + k * fin.std())
        np.testing.assert_array_equal(chains.strong_network(g, None, k=k), want)
    assert not chains.strong_network(np.full(3, np.nan)).any()


def test_strong_network_drops_isolated_when_asked():
    disks, contacts = lattice(nx=5, ny=1)
    disks[schema.G2] = [1.0, 1.0, 0.0, 0.0, 1.0]  # disk 4 strong but alone
    strong = chains.strong_network(disks, contacts, isolated=False)
    np.testing.assert_array_equal(strong, [True, True, False, False, False])
    np.testing.assert_array_equal(chains.strong_network(disks, contacts),
                                  [True, True, False, False, True])


# --------------------------------------------------------------------------------
# observed chains
# --------------------------------------------------------------------------------

# background G^2 scatters over [0.05, 0.05 + noise]; k = 1 lifts the threshold above the
# scatter at noise 0.2 (mean ~0.2, std ~0.25), k = 0 (the mean) suffices without it
@pytest.mark.parametrize("noise,k", [(0.0, 0.0), (0.02, 0.0), (0.2, 1.0)])
@pytest.mark.parametrize("seed", [0, 1])
def test_planted_straight_chains_recovered(noise, k, seed):
    disks, contacts, loads, ld, left, right = planted(rng=seed, noise=noise)
    out = chains.observed_chains(disks, contacts, loads, k=k)
    assert list(out.columns) == list(chains_extract.OUTPUT_COLUMNS)
    got = {b: out.loc[out[schema.BRANCH] == b].sort_values(schema.ORDER)
           for b in (schema.BRANCH_PLUS, schema.BRANCH_MINUS)}
    # load pointing +y (down the image): "+" = cross(d0, u) >= 0 -> towards -x (left)
    assert got["+"][schema.DISK].tolist() == [ld, *left]
    assert got["-"][schema.DISK].tolist() == [ld, *right]
    for b in got.values():
        assert b[schema.ORDER].tolist() == list(range(len(b)))
        assert (b[schema.LOAD] == 0).all()
    xy = disks.set_index(schema.ID).loc[out[schema.DISK], [schema.X, schema.Y]].to_numpy()
    np.testing.assert_array_equal(out[[schema.X, schema.Y]].to_numpy(), xy)


def test_branch_labels_follow_load_direction():
    """Mirroring the load (up instead of down) swaps which side is '+'."""
    disks, contacts, loads, ld, left, right = planted()
    # same lattice, load from below on a bottom-row disk pointing up (-y)
    bottom = int(disks[schema.Y].idxmax()) - 10
    c = disks.loc[bottom, [schema.X, schema.Y]].to_numpy(float)
    a = np.radians(30.0)
    up_left = ray_disks(disks, c, (-np.sin(a), -np.cos(a)), 6)
    up_right = ray_disks(disks, c, (np.sin(a), -np.cos(a)), 6)
    g = np.full(len(disks), 0.05)
    g[[bottom, *up_left, *up_right]] = 1.0
    disks[schema.G2] = g
    loads = pd.DataFrame({schema.LOAD: [3], schema.X: [c[0]], schema.Y: [c[1] + R],
                          schema.FX: [0.0], schema.FY: [-1.0], schema.DISK: [bottom]})
    out = chains.observed_chains(disks, contacts, loads)
    plus = out.loc[out[schema.BRANCH] == "+", schema.DISK].tolist()
    minus = out.loc[out[schema.BRANCH] == "-", schema.DISK].tolist()
    # d0 = (0, -1): cross(d0, u) = ux >= 0 -> "+" goes to +x (right) now
    assert plus == [bottom, *up_right]
    assert minus == [bottom, *up_left]


def test_cone_rule_stops_at_sharp_turn():
    """A chain that turns by 60 deg (> 45) stops at the bend; with cone 60 it goes on."""
    disks, contacts = lattice()
    ld = 10
    c = disks.loc[ld, [schema.X, schema.Y]].to_numpy(float)
    a = np.radians(30.0)
    down = ray_disks(disks, c, (np.sin(a), np.cos(a)), 4)
    bend_start = disks.loc[down[-1], [schema.X, schema.Y]].to_numpy(float)
    turned = ray_disks(disks, bend_start, (-np.sin(a), np.cos(a)), 4)  # 60 deg turn
    g = np.full(len(disks), 0.05)
    g[[ld, *down, *turned]] = 1.0
    disks[schema.G2] = g
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [c[0]], schema.Y: [c[1] - R],
                          schema.FX: [0.0], schema.FY: [1.0], schema.DISK: [ld]})
    out = chains.observed_chains(disks, contacts, loads, cone_deg=45.0)
    assert out[schema.DISK].tolist() == [ld, *down]
    out = chains.observed_chains(disks, contacts, loads, cone_deg=60.0)
    assert out[schema.DISK].tolist() == [ld, *down, *turned]


def test_min_grains_and_missing_side():
    disks, contacts, loads, ld, left, right = planted(length=1)
    # each branch has load disk + 1 grain = 2 grains
    assert len(chains.observed_chains(disks, contacts, loads, min_grains=3)) == 0
    out = chains.observed_chains(disks, contacts, loads, min_grains=2)
    assert sorted(out[schema.CHAIN].unique()) == [0, 1]
    # only one side strong: one chain
    disks.loc[right, schema.G2] = 0.0
    out = chains.observed_chains(disks, contacts, loads, min_grains=2)
    assert out[schema.BRANCH].unique().tolist() == ["+"]


def test_invalid_contacts_do_not_link():
    disks, contacts, loads, ld, left, right = planted()
    # break the "+" chain between its 3rd and 4th grain
    a, b = sorted((left[2], left[3]))
    contacts.loc[(contacts[schema.I] == a) & (contacts[schema.J] == b), schema.VALID] = False
    out = chains.observed_chains(disks, contacts, loads)
    plus = out.loc[out[schema.BRANCH] == "+", schema.DISK].tolist()
    assert plus == [ld, *left[:3]]


def test_load_disk_found_when_missing_and_empty_inputs():
    disks, contacts, loads, ld, left, right = planted()
    loads[schema.DISK] = -1
    out = chains.observed_chains(disks, contacts, loads)
    assert (out.loc[out[schema.ORDER] == 0, schema.DISK] == ld).all()
    # a disk without a position (NaN x, or NaN r) is never the nearest: argmin took it
    for col, k in ((schema.X, 5), (schema.R, 200)):
        bad = disks.copy()
        bad.loc[k, col] = np.nan
        out = chains.observed_chains(bad, contacts, loads)
        assert (out.loc[out[schema.ORDER] == 0, schema.DISK] == ld).all() and len(out)
    empty = chains.observed_chains(disks, contacts, loads.iloc[:0])
    assert list(empty.columns) == list(chains_extract.OUTPUT_COLUMNS) and len(empty) == 0
    with pytest.raises(ValueError, match="g2"):
        chains.observed_chains(disks.drop(columns=[schema.G2]), contacts, loads)


def _fork(g_a, g_b, r_a=R, r_b=R, force=None):
    """Load disk 0 at the origin pushing down (+y) to disk 1; disk 1 touches disk 2 (straight
    on, 0 deg) and disk 3 (turned by 40 deg); both lead on to one more disk each."""
    pts = [(0, 0), (0, 2 * R), (0, 4 * R),
           (2 * R * np.sin(np.radians(40)), 2 * R + 2 * R * np.cos(np.radians(40))),
           (0, 6 * R), (4 * R * np.sin(np.radians(40)), 2 * R + 4 * R * np.cos(np.radians(40)))]
    # six far, faint disks keep the strong threshold (the mean G^2) below the fork's
    pts += [(500.0 + 3 * R * k, 500.0) for k in range(6)]
    xy = np.array(pts, float)
    disks = pd.DataFrame({schema.ID: np.arange(12), schema.X: xy[:, 0], schema.Y: xy[:, 1],
                          schema.R: [R, R, r_a, r_b, R, R] + [R] * 6,
                          schema.G2: [1.0, 1.0, g_a, g_b, 1.0, 1.0] + [0.01] * 6})
    if force is not None:
        disks[schema.FORCE] = list(force) + [0.01] * 6
    pairs = [(0, 1), (1, 2), (1, 3), (2, 4), (3, 5)]
    contacts = pd.DataFrame({schema.I: [p[0] for p in pairs], schema.J: [p[1] for p in pairs],
                             schema.X: 0.0, schema.Y: 0.0, schema.KIND: schema.KIND_DISK})
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [0.0], schema.Y: [-R], schema.FX: [0.0],
                          schema.FY: [1.0], schema.DISK: [0]})
    return disks, contacts, loads


def _path(out):
    return out.sort_values(schema.ORDER)[schema.DISK].tolist()


def test_select_aligned_prefers_the_straighter_of_comparable_grains():
    # disk 3 (40 deg turn) slightly brighter than disk 2 (straight on): Peters takes 3;
    # "aligned" scores 1.0 * 1 vs 1.1 * (1 + cos 40) / 2 = 0.97 and goes straight
    disks, contacts, loads = _fork(1.0, 1.1)
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, tie_ratio=1.0)
    assert _path(out)[:3] == [0, 1, 3]
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, select="aligned",
                                 tie_ratio=1.0)
    assert _path(out)[:3] == [0, 1, 2]
    # a much brighter turned grain still wins: 2.0 * 0.88 > 1.0
    disks, contacts, loads = _fork(1.0, 2.0)
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, select="aligned")
    assert _path(out)[:3] == [0, 1, 3]


@pytest.mark.parametrize(("g_turned", "tie", "expected"), [
    (1.05, 0.9, 2),     # 5 % brighter: a tie, the straight grain continues
    (1.05, 1.0, 3),     # ties off: the brighter
    (1.2, 0.9, 3),      # 20 % brighter is outside the tie
    (0.95, 0.9, 2),     # straight and brighter: straight either way
])
def test_tie_ratio_lets_geometry_decide_between_near_equal_grains(g_turned, tie, expected):
    disks, contacts, loads = _fork(1.0, g_turned)
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, strength="g2",
                                 tie_ratio=tie)
    assert _path(out)[:3] == [0, 1, expected]


def test_strength_force_ranks_by_calibrated_load_not_g2():
    # a large disk carrying the larger load has the smaller G^2 (G^2 ~ F / R^2)
    disks, contacts, loads = _fork(1.0, 0.6, r_a=R, r_b=1.4 * R)
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, **PETERS)
    assert _path(out)[:3] == [0, 1, 2]
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, min_ratio=0.0)
    assert _path(out)[:3] == [0, 1, 3]          # no force column: G^2 r^2, 0.6 x 1.96 > 1
    assert _path(chains.observed_chains(disks, contacts, loads, min_grains=2))[:3] == [0, 1, 3]
    force = [1.0, 1.0, 1.0, 0.9, 1.0, 1.0]       # a calibrated force column overrides it
    disks, contacts, loads = _fork(1.0, 0.6, r_a=R, r_b=1.4 * R, force=force)
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, strength="force")
    assert _path(out)[:3] == [0, 1, 2]


def test_min_ratio_stops_where_the_force_drops():
    disks, contacts, loads, ld, left, right = planted(length=8)
    g = disks[schema.G2].to_numpy().copy()
    g[left[5:]] = 0.3            # still strong (above the mean) but a third of the chain
    disks[schema.G2] = g

    def plus(out):
        return _path(out.loc[out[schema.BRANCH] == "+"])

    assert plus(chains.observed_chains(disks, contacts, loads, min_ratio=0.0)) == [ld, *left]
    # a drop to a third of the chain is its end for the default (0.4) too
    assert plus(chains.observed_chains(disks, contacts, loads)) == [ld, *left[:5]]
    assert plus(chains.observed_chains(disks, contacts, loads, min_ratio=0.6)) == [ld, *left[:5]]
    assert plus(chains.observed_chains(disks, contacts, loads, min_ratio=0.4)) == [ld, *left[:5]]
    assert plus(chains.observed_chains(disks, contacts, loads, min_ratio=0.2)) == [ld, *left]


def test_chain_stops_at_a_wall_it_runs_into():
    disks, contacts, loads, ld, left, right = planted(length=8)
    # a wall contact on the 4th "+" grain, ahead of the chain (on its far side)
    xy = disks[[schema.X, schema.Y]].to_numpy(float)
    u = (xy[left[3]] - xy[left[2]]) / np.hypot(*(xy[left[3]] - xy[left[2]]))
    wx, wy = xy[left[3]] + R * u
    wall = pd.DataFrame({schema.I: [left[3]], schema.J: [-1], schema.X: [wx], schema.Y: [wy],
                         schema.KIND: [schema.KIND_WALL], schema.VALID: [True]})
    with_wall = pd.concat([contacts, wall], ignore_index=True)
    out = chains.observed_chains(disks, with_wall, loads)
    assert _path(out.loc[out[schema.BRANCH] == "+"]) == [ld, *left[:4]]
    out = chains.observed_chains(disks, with_wall, loads, stop_at_walls=False)
    assert _path(out.loc[out[schema.BRANCH] == "+"]) == [ld, *left]
    # a wall beside the chain (behind the cone) does not stop it
    side = wall.assign(**{schema.X: [xy[left[3], 0] + R * u[1]],
                          schema.Y: [xy[left[3], 1] - R * u[0]]})
    out = chains.observed_chains(disks, pd.concat([contacts, side], ignore_index=True), loads)
    assert _path(out.loc[out[schema.BRANCH] == "+"]) == [ld, *left]


@pytest.mark.parametrize("kw,match", [({"strength": "area"}, "strength"),
                                      ({"select": "first"}, "select"),
                                      ({"min_ratio": 1.5}, "min_ratio"),
                                      ({"branch_ratio": -0.1}, "branch_ratio"),
                                     ({"tie_ratio": 1.5}, "tie_ratio")])
def test_bad_extractor_options_name_the_option(kw, match):
    disks, contacts, loads, *_ = planted()
    with pytest.raises(ValueError, match=match):
        chains.observed_chains(disks, contacts, loads, **kw)


@settings(deadline=None, derandomize=True, max_examples=25)
@given(angle=st.floats(-180, 180), seed=st.integers(0, 1000))
def test_chain_rules_hold_for_any_load_direction(angle, seed):
    """Whatever the load direction: links within the cone, first links ahead, sides right."""
    disks, contacts = lattice(nx=15, ny=15)
    rng = np.random.default_rng(seed)
    disks[schema.G2] = rng.random(len(disks))
    ld = int(np.argmin(np.hypot(disks[schema.X] - 170, disks[schema.Y] - 150)))
    a = np.radians(angle)
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [0.0], schema.Y: [0.0],
                          schema.FX: [np.cos(a)], schema.FY: [np.sin(a)], schema.DISK: [ld]})
    out = chains.observed_chains(disks, contacts, loads, cone_deg=45.0)
    strong = chains.strong_network(disks[schema.G2].to_numpy())
    d0 = np.array([np.cos(a), np.sin(a)])
    pairs = set(map(tuple, contacts[[schema.I, schema.J]].to_numpy()))
    seen = set()
    for (_, br), grp in out.groupby([schema.CHAIN, schema.BRANCH]):
        ids = grp.sort_values(schema.ORDER)[schema.DISK].to_numpy()
        assert len(ids) >= 3 and ids[0] == ld
        assert strong[ids[1:]].all()
        assert not (set(ids[1:]) & seen)  # branches of one load share only the load disk
        seen |= set(ids[1:])
        xy = disks.loc[ids, [schema.X, schema.Y]].to_numpy()
        u = np.diff(xy, axis=0)
        u /= np.hypot(*u.T)[:, None]
        assert all(tuple(sorted(p)) in pairs for p in zip(ids[:-1], ids[1:]))
        assert u[0] @ d0 > 0
        # its own side, unless it lies within straddle_deg (10) of the load direction
        side = d0[0] * u[0, 1] - d0[1] * u[0, 0]
        assert (np.sign(side) >= 0) == (br == "+") or abs(side) <= np.sin(np.radians(10))
        assert np.all(np.sum(u[1:] * u[:-1], axis=1) >= np.cos(np.radians(45)) - 1e-9)


# --------------------------------------------------------------------------------
# ridges
# --------------------------------------------------------------------------------

def paint_g2(disks, shape, rng, noise=0.0):
    """A G^2-like map: each disk's interior filled with its g2 value."""
    h, w = shape
    yy, xx = np.mgrid[:h, :w]
    img = np.zeros(shape, np.float32)
    for _, d in disks.iterrows():
        m = (xx - d[schema.X]) ** 2 + (yy - d[schema.Y]) ** 2 <= (0.9 * d[schema.R]) ** 2
        img[m] = d[schema.G2]
    if noise:
        img += noise * rng.random(shape).astype(np.float32)
    return img


@pytest.mark.parametrize("noise", [0.0, 0.1])
def test_ridge_chains_follow_planted_chains(noise):
    disks, contacts, loads, ld, left, right = planted(noise=0.0)
    img = paint_g2(disks, (300, 480), np.random.default_rng(0), noise=noise)
    out = chains.ridge_chains(img, loads, disk_scale=2 * R, disks=disks)
    plus = out.loc[out[schema.BRANCH] == "+", schema.DISK].tolist()
    minus = out.loc[out[schema.BRANCH] == "-", schema.DISK].tolist()
    assert plus[0] == ld and minus[0] == ld
    assert jaccard(plus, [ld, *left]) >= 0.9
    assert jaccard(minus, [ld, *right]) >= 0.9
    # without disks: points every half disk scale along the ridge, disk = -1
    pts = chains.ridge_chains(img, loads, disk_scale=2 * R)
    assert (pts[schema.DISK] == -1).all()
    end = pts.loc[pts[schema.BRANCH] == "+"].sort_values(schema.ORDER).iloc[-1]
    tip = disks.loc[left[-1], [schema.X, schema.Y]].to_numpy(float)
    assert np.hypot(end[schema.X] - tip[0], end[schema.Y] - tip[1]) <= 2 * R  # within a disk


def test_ridge_chains_fork_after_a_stem():
    # a Y: one disk straight below the load disk, then two +-30 deg lines; the skeleton runs
    # along the load for two segments before it forks, and read on that fixed chord both
    # forks looked like "+" (the "-" branch was lost)
    r = 10.0
    a = np.radians(30.0)
    cent = [(240.0, 20.0), (240.0, 40.0)] + [
        (240.0 + s * 2 * r * t * np.sin(a), 40.0 + 2 * r * t * np.cos(a))
        for t in range(1, 7) for s in (-1, 1)]
    cent = np.array(cent)
    disks = pd.DataFrame({schema.ID: np.arange(len(cent)), schema.X: cent[:, 0],
                          schema.Y: cent[:, 1], schema.R: r})
    yy, xx = np.mgrid[:220, :480]
    img = np.zeros((220, 480), np.float32)
    for x, y in cent:
        img[(xx - x) ** 2 + (yy - y) ** 2 <= (0.9 * r) ** 2] = 1.0
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [240.0], schema.Y: [10.0],
                          schema.FX: [0.0], schema.FY: [1.0], schema.DISK: [0]})
    out = chains.ridge_chains(img, loads, disk_scale=2 * r, disks=disks)
    got = {b: g.sort_values(schema.ORDER)[schema.DISK].tolist()
           for b, g in out.groupby(schema.BRANCH)}
    # "+" takes the x < 240 line here, "-" the x > 240 one
    assert got["+"] == [0, 1, 2, 4, 6, 8, 10, 12]
    assert got["-"] == [0, 1, 3, 5, 7, 9, 11, 13]


def test_ridge_chains_nothing_near_load():
    disks, contacts, loads, *_ = planted()
    img = paint_g2(disks, (300, 480), np.random.default_rng(0))
    far = loads.assign(**{schema.X: [470.0], schema.Y: [290.0]})
    assert len(chains.ridge_chains(img, far, disk_scale=2 * R, search=0.5)) == 0
    assert len(chains.ridge_chains(np.zeros((50, 50)), loads, disk_scale=20.0)) == 0


def test_network_chains_cover_planted_lines():
    disks, contacts, loads, ld, left, right = planted()
    out = chains.network_chains(disks, contacts, cone_deg=45.0)
    assert (out[schema.LOAD] == -1).all() and (out[schema.BRANCH] == "").all()
    # the V's apex turns by 60 deg (> a 45 deg cone): two straight chains, one with
    # the apex disk
    got = sorted(sorted(g[schema.DISK].tolist()) for _, g in out.groupby(schema.CHAIN))
    want = sorted([sorted([ld, *left]), sorted(right)])
    want_alt = sorted([sorted(left), sorted([ld, *right])])
    assert got in (want, want_alt)
    for _, g in out.groupby(schema.CHAIN):  # straight: every link along one direction
        xy = g.sort_values(schema.ORDER)[[schema.X, schema.Y]].to_numpy()
        u = np.diff(xy, axis=0) / (2 * R)
        np.testing.assert_allclose(u, np.repeat(u[:1], len(u), axis=0), atol=1e-9)
    assert len(chains.network_chains(disks.iloc[:0], contacts)) == 0


# --------------------------------------------------------------------------------
# end to end on planted synthetic scenes (synthetic_images)
# --------------------------------------------------------------------------------

@functools.cache
def _planted_scene(seed):
    scenes = importlib.import_module("synthetic_images.scenes")
    render = importlib.import_module("synthetic_images.render")
    from photoelastic import photo

    packing, _ = scenes.make_packing("planted", n=90, radii=(20.0, 28.0), rng=seed)
    # renderer defaults (f_sigma 100 N/m): the default chain force (packings.CHAIN_FORCE,
    # 0.15 N) puts chain disks at ~0.7-1 centre fringe orders, inside the linear G^2 range
    opts = render.RenderOptions(layout="paired", noise=0.02)
    img = render.render(packing, opts, rng=seed)
    disks = photo.disk_columns(packing.disks[[schema.ID, schema.X, schema.Y, schema.R]],
                               photo.g2_map(img.fringe))
    return packing, disks


def _best_jaccards(packing, out):
    """Best grain Jaccard of each planted chain of >= 3 grains (load disk included)."""
    res = []
    for truth in packing.info["chain_members"]:
        if len(truth) < 3:
            continue
        res.append(max((jaccard(truth, g[schema.DISK]) for _, g in out.groupby(schema.CHAIN)),
                       default=0.0))
    return res


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_planted_chain_disks_are_strong(seed):
    packing, disks = _planted_scene(seed)
    strong = chains.strong_network(disks[schema.G2].to_numpy())
    planted = (packing.disks["chain"] >= 0).to_numpy()
    # the G^2 of the rendered image singles out the planted grains (measured: all of them)
    assert strong[planted].mean() >= 0.95
    # chain grains carry the chain force, the background ~0.1 of it: the medians differ
    # by 24-29x on these seeds
    g = disks[schema.G2].to_numpy()
    assert np.median(g[planted]) > 10 * np.median(g[~planted])


# straight +-30 deg rays (default_curves) through jammed packings: the chain follows the
# ray only as far as a contact path turning <= 45 deg can, and the load that leaves its end
# lights its neighbours, which Peters' rule then follows (best Jaccard 0.86, 0.83 / 1.00,
# 0.83 / 0.86 on seeds 1, 2, 7); the strength floor stops there. The defaults are chosen on
# mechanical scenes, where a chain's force decays (docs/photo_and_chains.md, "Physical
# chains"): their floor (0.4 of the chain's median, cone 60 deg over 3 links) lets a
# planted chain run one grain on at seed 2 (the old 0.6 floor, 45 deg cone: 1.00, 0.83)
@pytest.mark.parametrize("seed", [1, pytest.param(2, marks=pytest.mark.xfail(
    strict=True, reason="target not met with the mechanics-chosen defaults, measured: best "
                        "Jaccard 0.83, 0.75")), pytest.param(7, marks=pytest.mark.xfail(
    strict=True, reason="target not met, measured: best Jaccard 0.83, 0.86 (0.6 floor, 45 deg: "
                        "0.83, 1.00)"))])
def test_planted_chains_recovered_with_jaccard_09(seed):
    packing, disks = _planted_scene(seed)
    out = chains.observed_chains(disks, packing.contacts, packing.loads)
    js = _best_jaccards(packing, out)
    assert js and min(js) >= 0.9


@pytest.mark.parametrize("seed", [1, 2])
def test_peters_rule_runs_past_the_planted_end(seed):
    # the same scenes with Peters' rule: the chain runs on into the lit neighbours
    packing, disks = _planted_scene(seed)
    out = chains.observed_chains(disks, packing.contacts, packing.loads, **PETERS)
    assert min(_best_jaccards(packing, out)) < 0.9


@pytest.mark.real
def test_pegs_frame_network_chain_follows_the_central_column(real_dir):
    import cv2

    from photoelastic import photo

    base = real_dir / "pegs-step09"
    im = cv2.imread(str(base / "pegs2-Step09-0001.tif"))
    assert im is not None, "pegs2-Step09-0001.tif must be readable"
    cen = np.loadtxt(base / "pegs2-Step09-0001_centers.txt", delimiter=",")
    disks = pd.DataFrame({schema.ID: np.arange(len(cen)), schema.X: cen[:, 0] - 1,
                          schema.Y: cen[:, 1] - 1, schema.R: cen[:, 2]})
    disks[schema.G2] = photo.disk_g2(photo.g2_map(im[:, :, 1] / 255.0), disks)
    xy = disks[[schema.X, schema.Y]].to_numpy()
    r = disks[schema.R].to_numpy()
    gap = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
    i, j = np.nonzero(np.triu(gap < 7.0, 1))  # PeGS radii are rounded to whole px
    contacts = pd.DataFrame({schema.I: i, schema.J: j, schema.X: 0.0, schema.Y: 0.0,
                             schema.KIND: schema.KIND_DISK})
    out = chains.network_chains(disks, contacts)
    # by eye the central column 27-8-18-9 (top to middle) carries the strongest fringes
    assert any({27, 8, 18, 9} <= set(g[schema.DISK]) for _, g in out.groupby(schema.CHAIN))


# --------------------------------------------------------------------------------
# rules the planted lattices cannot tell apart (mutation audit)
# --------------------------------------------------------------------------------

def _scene(pts, radii, g2, pairs, n_faint=8, force=None):
    """Disks at ``pts`` (+ ``n_faint`` far faint disks that keep the mean G^2, the strong
    threshold, below every listed disk) and valid disk-disk contacts ``pairs``."""
    xy = np.vstack([np.asarray(pts, float),
                    [(900.0 + 30.0 * k, 900.0) for k in range(n_faint)]])
    disks = pd.DataFrame({schema.ID: np.arange(len(xy)), schema.X: xy[:, 0], schema.Y: xy[:, 1],
                          schema.R: list(radii) + [R] * n_faint,
                          schema.G2: list(g2) + [0.01] * n_faint})
    if force is not None:
        disks[schema.FORCE] = list(force) + [np.nan] * n_faint
    contacts = pd.DataFrame({schema.I: [p[0] for p in pairs], schema.J: [p[1] for p in pairs],
                             schema.X: 0.0, schema.Y: 0.0, schema.KIND: schema.KIND_DISK,
                             schema.VALID: True})
    return disks, contacts


def test_branches_of_one_load_do_not_share_grains():
    # load disk 0 pushes down (+y); first links A = 1 (left, "+") and B = 2 (right, "-");
    # both turn by 2 atan(0.3) = 33 deg (< 45) into the column C = 3, 4, 5 below the load
    # disk, the brightest grains. "+" grows first and takes the column; "-" must then take
    # its own, fainter way on (B2 = 6, straight on from B), not the column again
    h = 2 * R
    pts = [(0, 0), (-0.3 * h, h), (0.3 * h, h), (0, 2 * h), (0, 3 * h), (0, 4 * h),
           (0.6 * h, 2 * h)]
    g2 = [1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 0.8]
    disks, contacts = _scene(pts, [R] * 7, g2,
                             [(0, 1), (0, 2), (1, 3), (2, 3), (3, 4), (4, 5), (2, 6)])
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [0.0], schema.Y: [-R], schema.FX: [0.0],
                          schema.FY: [1.0], schema.DISK: [0]})
    # (branch_ratio 0: the "-" branch, median 0.9 against 2, would be dropped as spill)
    out = chains.observed_chains(disks, contacts, loads, branch_ratio=0.0)
    got = {b: _path(g) for b, g in out.groupby(schema.BRANCH)}
    assert got == {"+": [0, 1, 3, 4, 5], "-": [0, 2, 6]}
    assert not set(got["+"][1:]) & set(got["-"][1:])


@pytest.mark.parametrize("side,kept", [(0.45, False), (0.55, True), (1.0, True)])
def test_a_branch_far_fainter_than_its_sibling_is_the_loads_spill(side, kept):
    # planted control seeds 10, 29, 66: one chain carries the whole load and the load disk
    # lights its side neighbours at ~1/3 of it, which grow a 3-grain "branch"; below
    # branch_ratio (0.5) x the other branch's median strength it is dropped
    disks, contacts, loads, ld, left, right = planted(length=8, noise=0.0)
    g = disks[schema.G2].to_numpy().copy()
    g[right] = side               # the "+" (left) chain stays at 1
    disks[schema.G2] = g
    out = chains.observed_chains(disks, contacts, loads)
    assert set(out[schema.BRANCH]) == ({"+", "-"} if kept else {"+"})
    out = chains.observed_chains(disks, contacts, loads, branch_ratio=0.0)
    assert set(out[schema.BRANCH]) == {"+", "-"}


def test_min_ratio_floor_is_the_median_not_the_minimum():
    # a chain fading gradually: 1, 1, 1, 0.5, then 0.3 on. With min_ratio 0.4 the floor is
    # 0.4 x median(1, 1, 1, 0.5) = 0.4, so the 0.3 grains are refused; a floor on the
    # chain's weakest grain (0.4 x 0.5 = 0.2) would let the chain fade on through them
    disks, contacts, loads, ld, left, right = planted(length=8, noise=0.0)
    g = disks[schema.G2].to_numpy().copy()
    g[left[3]] = 0.5
    g[left[4:]] = 0.3            # strong still: the mean G^2 of the frame is ~0.1
    disks[schema.G2] = g
    assert chains.strong_network(g)[left].all()
    out = chains.observed_chains(disks, contacts, loads, min_ratio=0.4)
    assert _path(out.loc[out[schema.BRANCH] == "+"]) == [ld, *left[:4]]
    assert _path(out.loc[out[schema.BRANCH] == "-"]) == [ld, *right]


def test_min_ratio_judges_a_chain_once_it_has_min_grains():
    # the first link, lit by the point load, at 1; the next grain at half that (a chain's
    # last grain spreads the force over several contacts); then 0.25. A floor from the
    # first link would refuse the second grain (0.5 < 0.6 x 1) and drop the chain; judged
    # from min_grains (3) on, the chain keeps it and stops at 0.25 < 0.6 x median(1, 0.5)
    disks, contacts, loads, ld, left, right = planted(length=8, noise=0.0)
    g = disks[schema.G2].to_numpy().copy()
    g[left[0]], g[left[1]] = 1.0, 0.5
    g[left[2:]] = 0.25           # strong still: the mean G^2 of the frame is ~0.1
    disks[schema.G2] = g
    assert chains.strong_network(g)[left].all()
    out = chains.observed_chains(disks, contacts, loads, min_ratio=0.6)
    assert _path(out.loc[out[schema.BRANCH] == "+"]) == [ld, left[0], left[1]]
    # with min_grains 4 the fourth grain is admitted unjudged; the fifth meets the floor
    # 0.6 x median(1, 0.5, 0.25) = 0.3 and is refused
    out = chains.observed_chains(disks, contacts, loads, min_grains=4, min_ratio=0.6)
    assert _path(out.loc[out[schema.BRANCH] == "+"]) == [ld, *left[:3]]


@pytest.mark.parametrize("r_b,want", [(R, 2), (1.4 * R, 3)])
def test_force_proxy_of_a_disk_without_force_is_in_the_force_units(r_b, want):
    # forces in N (1e-3 x G^2 r^2 on every disk that has one), disk 3 (the 40 deg turn)
    # without: its proxy G^2 r^2 is put in N with the median force / proxy ratio (1e-3).
    # r_b = R: 0.6 x 100 px^2 x 1e-3 = 0.06 N < disk 2's 0.1 N: straight on; unscaled, its
    # 60 px^2 would beat any force in N. r_b = 1.4 R: 0.6 x 196 x 1e-3 = 0.118 N > 0.1 N
    disks, contacts, loads = _fork(1.0, 0.6, r_b=r_b)
    g, r = disks[schema.G2].to_numpy(), disks[schema.R].to_numpy()
    force = 1e-3 * g * r * r
    force[3] = np.nan
    disks[schema.FORCE] = force
    out = chains.observed_chains(disks, contacts, loads, min_grains=2, strength="force")
    assert _path(out)[:3] == [0, 1, want]


def test_load_disk_is_the_nearest_surface_not_the_nearest_centre():
    # bidisperse: the load point is on the top rim of a large disk L (r = 2R, id 0); a
    # small disk S (r = R/2, id 1) beside it has its centre nearer the point (12.6 px
    # against 20 px) but its surface farther (7.6 px against 0). The load acts on L
    big, small = 2 * R, R / 2
    a = np.radians(30.0)
    s = (big + small) * np.array([np.sin(a), -np.cos(a)])
    v = np.array([-np.sin(a), np.cos(a)])   # 30 deg left of down
    w = np.array([np.sin(a), np.cos(a)])    # 30 deg right of down
    pts = [(0, 0), s, (big + R) * v, (big + 3 * R) * v, (big + R) * w, (big + 3 * R) * w]
    disks, contacts = _scene(pts, [big, small, R, R, R, R], [1.0] * 6,
                             [(0, 1), (0, 2), (2, 3), (0, 4), (4, 5)])
    p = np.array([0.0, -big])
    assert np.hypot(*(s - p)) < big and np.hypot(*(s - p)) - small > 0
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [p[0]], schema.Y: [p[1]],
                          schema.FX: [0.0], schema.FY: [1.0], schema.DISK: [-1]})
    out = chains.observed_chains(disks, contacts, loads)
    got = {b: _path(g) for b, g in out.groupby(schema.BRANCH)}
    assert got == {"+": [0, 2, 3], "-": [0, 4, 5]}


def test_a_chain_straight_on_from_the_load_is_not_lost_to_a_brighter_side_grain():
    # bar-descent frame_174: the column under the bar leaves the load disk 1 deg to the
    # "-" side, where a brighter grain at 50 deg (a dead end) took the "-" first link, and
    # the column was extracted nowhere. Within straddle_deg of the load direction a
    # first link may start either branch.
    h = 2 * R
    a = np.radians(1.0)
    pts = [(0, 0), (h * np.sin(a), h * np.cos(a)), (h * np.sin(a), 2 * h * np.cos(a)),
           (h * np.sin(a), 3 * h * np.cos(a)),
           (h * np.sin(np.radians(50)), h * np.cos(np.radians(50)))]
    disks, contacts = _scene(pts, [R] * 5, [1.0, 1.0, 1.0, 1.0, 1.5],
                             [(0, 1), (1, 2), (2, 3), (0, 4)])
    loads = pd.DataFrame({schema.LOAD: [0], schema.X: [0.0], schema.Y: [-R], schema.FX: [0.0],
                          schema.FY: [1.0], schema.DISK: [0]})
    out = chains.observed_chains(disks, contacts, loads)
    assert {b: _path(g) for b, g in out.groupby(schema.BRANCH)} == {"+": [0, 1, 2, 3]}
    # without the straddle the column competes with the side grain on its own side and loses
    none = chains.observed_chains(disks, contacts, loads, straddle_deg=0.0)
    assert len(none) == 0
    # a grain both branches want goes to its own side; the other takes its next best
    pts2 = pts + [(-h * np.sin(np.radians(30)), h * np.cos(np.radians(30))),
                  (-h * np.sin(np.radians(30)) * 2, 2 * h * np.cos(np.radians(30)))]
    disks2, contacts2 = _scene(pts2, [R] * 7, [1.0, 2.0, 1.0, 1.0, 1.5, 1.2, 1.2],
                               [(0, 1), (1, 2), (2, 3), (0, 4), (0, 5), (5, 6)])
    out2 = chains.observed_chains(disks2, contacts2, loads)
    got = {b: _path(g) for b, g in out2.groupby(schema.BRANCH)}
    assert got == {"-": [0, 1, 2, 3], "+": [0, 5, 6]}
