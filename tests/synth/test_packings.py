"""Lattices touch exactly; jammed packings balance force and torque; planted chains."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from photoelastic import schema
from synthetic_images import packings as pk
from synthetic_images.packings import base as pk_base
from synthetic_images.packings import planted as pk_planted

R = 20.0
COORD = {"triangular": 6, "square": 4, "honeycomb": 3}


@pytest.mark.parametrize("kind", ["triangular", "square", "honeycomb"])
def test_lattices_touch_exactly(kind):
    p = getattr(pk, kind)(8, 8, r=R, origin=(50.0, 60.0))
    d, c = p.disks, p.contacts
    assert len(d) == 64 and np.array_equal(d[schema.ID], np.arange(64))
    assert d.at[0, schema.X] == 50.0 and d.at[0, schema.Y] == 60.0
    # touching to round-off of 100-px coordinates
    assert np.abs(c[schema.GAP]).max() < 1e-9 * R
    assert (c[schema.I] < c[schema.J]).all() and (c[schema.KIND] == schema.KIND_DISK).all()
    assert (c[schema.FX] == 0).all() and (c[schema.FY] == 0).all()
    # every pair closer than 2r + 1 % is a contact (none missed), and no pair overlaps
    xy = d[[schema.X, schema.Y]].to_numpy()
    pairs = cKDTree(xy).query_pairs(2 * R * 1.01)
    assert len(pairs) == len(c)
    # the bulk coordination of the lattice
    deg = np.bincount(np.concatenate([c[schema.I], c[schema.J]]), minlength=64)
    assert deg.max() == COORD[kind]
    # contact points at the midpoint, on the line of centres
    i, j = c[schema.I].to_numpy(), c[schema.J].to_numpy()
    mid = 0.5 * (xy[i] + xy[j])
    np.testing.assert_allclose(c[[schema.X, schema.Y]].to_numpy(), mid, atol=1e-9)


@pytest.mark.parametrize("kind", ["triangular", "square", "honeycomb"])
def test_disordered_lattice_keeps_its_contacts(kind):
    exact = getattr(pk, kind)(6, 6, r=R)
    noisy = getattr(pk, kind)(6, 6, r=R, disorder=0.01, rng=3)

    def key(c):
        return set(zip(c[schema.I], c[schema.J]))

    assert key(exact.contacts) <= key(noisy.contacts)
    # gaps stay within the tolerance, 4 sqrt(2) x 0.01 r
    assert np.abs(noisy.contacts[schema.GAP]).max() <= 4 * np.sqrt(2) * 0.01 * R + 1e-12


def _check_contacts(p: pk.Packing):
    c, d = p.contacts, p.disks
    disk = c[schema.J] >= 0
    assert (c.loc[disk, schema.I] < c.loc[disk, schema.J]).all()
    assert (c.loc[disk, schema.KIND] == schema.KIND_DISK).all()
    assert (c.loc[~disk, schema.KIND] == schema.KIND_WALL).all()
    assert set(c.loc[~disk, schema.J]) <= {-1, -2, -3, -4}
    assert not c.duplicated([schema.I, schema.J]).any()
    # every contact is a real overlap (soft disks)
    assert (c[schema.GAP] < 0).all()
    # disk-disk contact points on the line of centres, split in proportion to the radii
    xy = d[[schema.X, schema.Y]].to_numpy()
    r = d[schema.R].to_numpy()
    i, j = c.loc[disk, schema.I].to_numpy(), c.loc[disk, schema.J].to_numpy()
    t = (r[i] / (r[i] + r[j]))[:, None]
    np.testing.assert_allclose(c.loc[disk, [schema.X, schema.Y]].to_numpy(),
                               xy[i] + t * (xy[j] - xy[i]), atol=1e-9)
    # wall contact points lie on the wall
    x0, y0, x1, y1 = p.box
    wc = c[~disk]
    on = np.isclose(wc[schema.X], x0) | np.isclose(wc[schema.X], x1) | \
        np.isclose(wc[schema.Y], y0) | np.isclose(wc[schema.Y], y1)
    assert on.all()


def _normal_tangential(p: pk.Packing):
    ci, cj, nvec, tvec, _, _ = pk.contact_geometry(p)
    f = p.contacts[[schema.FX, schema.FY]].to_numpy()
    return (f * nvec).sum(1), (f * tvec).sum(1)


@pytest.mark.slow
@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize("n,loads", [(20, None),
                                     (120, [{"disk": "top-centre", "fx": 0.0, "fy": 1.0}]),
                                     (80, [{"disk": "top-centre", "fx": 0.3, "fy": 0.5},
                                           {"disk": 0, "fx": -0.2, "fy": 0.1}])])
def test_jammed_balances_force_and_torque(n, loads, friction):
    p = pk.jammed(n, loads=loads, friction=friction, rng=7)
    assert len(p.disks) == n and len(p.walls) == 4
    _check_contacts(p)
    fb = p.force_balance()
    # exact balance after the minimal-norm correction: BALANCE_TOL (1e-8) of each disk's
    # mean force, with wall contacts and loads included
    assert fb["rel_force"].max() < pk.BALANCE_TOL
    assert fb["rel_torque"].max() < pk.BALANCE_TOL
    fn, ft = _normal_tangential(p)
    assert (fn > 0).all(), "contacts must be compressive"
    if friction:
        assert np.all(np.abs(ft) <= 0.5 * fn * (1 + 1e-9))          # Coulomb, mu = 0.5
        assert np.abs(ft).max() > 1e-3 * fn.mean()                  # friction is there
    else:
        assert np.abs(ft).max() < 1e-9 * fn.mean()
    # rattlers are kept as disks, without contacts; the others have >= 2 contacts
    nc = fb["ncontacts"].to_numpy()
    assert ((nc == 0) | (nc >= 2)).all()
    # the force scale suits the renderer: typical disk-disk forces 0.05-1 N
    dd = p.contacts[schema.J] >= 0
    med = float(np.median(fn[dd]))
    assert 0.02 < med < 1.0
    if loads:
        assert len(p.loads) == len(loads)
        for spec, (_, row) in zip(loads, p.loads.iterrows()):
            assert (row[schema.FX], row[schema.FY]) == (spec["fx"], spec["fy"])
            k = int(row[schema.DISK])
            # the load point is on the rim, on the line of the force through the centre
            dx = row[schema.X] - p.disks.at[k, schema.X]
            dy = row[schema.Y] - p.disks.at[k, schema.Y]
            assert np.hypot(dx, dy) == pytest.approx(p.disks.at[k, schema.R], rel=1e-12)
            assert abs(dx * row[schema.FY] - dy * row[schema.FX]) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("friction", [True, False])
@pytest.mark.parametrize("load", [0.5, 3.0])
def test_load_response_keeps_the_geometry(friction, load):
    # loads act through the elastic response of the jammed network: the disks stay where
    # the unloaded packing put them (no flow), only the forces change
    free = pk.jammed(60, rng=4, friction=friction)
    loaded = pk.jammed(60, rng=4, friction=friction,
                       loads=[{"disk": "top-centre", "fx": 0.0, "fy": load}])
    assert free.disks.equals(loaded.disks)
    k = int(loaded.loads.at[0, schema.DISK])
    # the load disk is a top disk near the centre, and it carries the load
    d = loaded.disks
    assert d.at[k, schema.Y] - d.at[k, schema.R] < loaded.box[1] + 2 * d[schema.R].max()
    fb = loaded.force_balance()
    assert fb.at[k, "ncontacts"] >= 3 and fb.at[k, "mean_f"] > 0.1
    assert fb["rel_force"].max() < pk.BALANCE_TOL and fb["rel_torque"].max() < pk.BALANCE_TOL
    # with friction the quasi-static path carries loads 5-30x the mean contact force
    # (0.1 N) without the fallback that raises the pressure; a frictionless (marginal)
    # network cannot without rearranging, so there the pressure is raised (and recorded)
    if friction:
        assert loaded.info["pressure_used"] == 0.1
    else:
        assert loaded.info["pressure_used"] >= 0.1
    # the unloaded contacts either stay or open: the load creates no new contacts

    def key(c):
        return set(zip(c[schema.I], c[schema.J]))

    assert key(loaded.contacts) <= key(free.contacts)


def test_jammed_box_and_options():
    p = pk.jammed(60, radii=(10.0, 14.0), aspect=2.0, margin=15.0, rng=1)
    x0, y0, x1, y1 = p.box
    assert (x0, y0) == (15.0, 15.0)
    assert (x1 - x0) / (y1 - y0) == pytest.approx(2.0)
    assert set(np.round(p.disks[schema.R], 9)) == {10.0, 14.0}
    # soft overlaps: mean 1 % of the mean radius (the target, +-10 %), the largest < 5 %
    d = p.disks
    dd = p.contacts[schema.J] >= 0
    assert -p.contacts.loc[dd, schema.GAP].mean() == pytest.approx(0.01 * 12.0, rel=0.15)
    worst = 0.05 * 12.0
    assert -p.contacts[schema.GAP].min() < worst
    # disks stay inside the box up to that overlap
    assert ((d[schema.X] - d[schema.R]) > x0 - worst).all()
    assert ((d[schema.X] + d[schema.R]) < x1 + worst).all()
    assert ((d[schema.Y] - d[schema.R]) > y0 - worst).all()
    assert ((d[schema.Y] + d[schema.R]) < y1 + worst).all()
    poly = pk.jammed(60, polydispersity=0.2, rng=1)
    rr = poly.disks[schema.R]
    assert rr.min() >= 24 * 0.8 and rr.max() <= 24 * 1.2 and rr.nunique() == 60
    with pytest.raises(ValueError, match="loads\\[0\\].disk"):
        pk.jammed(20, loads=[{"disk": 99, "fx": 0, "fy": 1}], rng=0)


def test_jammed_is_reproducible():
    a = pk.jammed(50, rng=11)
    b = pk.jammed(50, rng=11)
    assert a.disks.equals(b.disks) and a.contacts.equals(b.contacts)


def _ray(x0, y0, angle_deg, length):
    a = np.radians(angle_deg)
    t = np.linspace(0, length, 100)
    return np.column_stack([x0 + t * np.sin(a), y0 + t * np.cos(a)])


@pytest.mark.parametrize("seed", [5, 11])
def test_planted_force_floor_holds_and_keeps_the_balance(seed):
    # straight +-30 deg rays at chain force 1: the floor is active on many contacts here
    pl = pk.jammed(60, rng=seed, loads=[{"disk": "top-centre", "fx": 0.0, "fy": 1.0}])
    k = int(pl.loads[schema.DISK].iloc[0])
    p0 = pk.jammed(60, rng=seed)
    x0, y0 = p0.disks.at[k, schema.X], p0.disks.at[k, schema.Y] - p0.disks.at[k, schema.R]
    length = p0.box[3] - y0
    curves = [_ray(x0, y0, -30, length), _ray(x0, y0, 30, length)]
    free = pk.plant_chains(p0, curves, chain_force=1.0, background=0.2, rng=0)
    held = pk.plant_chains(p0, curves, chain_force=1.0, background=0.2, rng=0, min_force=0.1)
    # the least squares alone leaves contacts near zero or pulling: the floor is needed
    assert free.info["min_fn"] < 0.1
    assert held.info["min_fn"] >= 0.1 * (1 - 1e-6) and held.info["frac_tensile"] == 0.0
    fb = held.force_balance()
    assert fb["rel_force"].max() < pk.BALANCE_TOL and fb["rel_torque"].max() < pk.BALANCE_TOL
    # the chains still carry about the chain force: the bounded optimum moves forces only
    # as far as the floor needs (measured: links 0.73-1.16 and no contact above 1.16, from
    # 0.97-1.01 without the floor; pinning without releasing moved links to 0.46-1.34 and
    # one background contact to 2.2 on seed 5)
    c = held.contacts
    fmag = np.hypot(c[schema.FX], c[schema.FY]).to_numpy()
    pair = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(c[schema.I], c[schema.J]))}
    links = [pair[(min(a, b), max(a, b))] for m in held.info["chain_members"]
             for a, b in zip(m[:-1], m[1:])]
    assert np.all(np.abs(fmag[links] - 1.0) < 0.35), np.round(fmag[links], 2)
    assert fmag.max() < 1.3
    with pytest.raises(ValueError, match="min_force"):
        pk.plant_chains(p0, curves, chain_force=1.0, rng=0, min_force=-0.1)


@pytest.mark.slow
@pytest.mark.parametrize("base", ["jammed", "triangular"])
def test_planted_chains_mark_the_right_disks(base):
    if base == "jammed":
        # the load disk as jammed() picks it: a top disk cradled by two below, so both +-30 deg
        # chains can start; the unloaded packing is what the chains are planted in
        pl = pk.jammed(150, rng=5, loads=[{"disk": "top-centre", "fx": 0.0, "fy": 1.0}])
        k = int(pl.loads[schema.DISK].iloc[0])
        p0 = pk.jammed(150, rng=5)
        x0, y0 = p0.disks.at[k, schema.X], p0.disks.at[k, schema.Y] - p0.disks.at[k, schema.R]
        length = p0.box[3] - y0
    else:
        p0 = pk.triangular(12, 12, r=R, origin=(40.0, 40.0))
        x0, y0, length = 40.0 + 2 * R * 6, 40.0 - R, 12 * np.sqrt(3) * R
    curves = [_ray(x0, y0, -30, length), _ray(x0, y0, 30, length)]
    p = pk.plant_chains(p0, curves, chain_force=1.0, background=0.05, rng=0)
    d = p.disks
    assert pk.CHAIN in d and set(d[pk.CHAIN].unique()) <= {-1, 0, 1}
    fb = p.force_balance()
    assert fb["rel_force"].max() < pk.BALANCE_TOL and fb["rel_torque"].max() < pk.BALANCE_TOL
    xy = d[[schema.X, schema.Y]].to_numpy()
    r = d[schema.R].to_numpy()
    c = p.contacts
    pairs = set(zip(c[schema.I], c[schema.J]))
    fmag = np.hypot(c[schema.FX], c[schema.FY]).to_numpy()
    rm = float(r.mean())
    for ic, curve in enumerate(curves):
        members = np.flatnonzero(d[pk.CHAIN].to_numpy() == ic)
        assert len(members) >= 3, f"chain {ic} too short"
        dist, s, tan = pk_planted._project(xy[members], curve)
        # every chain disk is within r + width (default width = mean r) of its curve
        assert (dist < r[members] + rm).all()
        rank = d[pk.CHAIN_ORDER].to_numpy()[members]
        order = members[np.argsort(rank)]
        if rank.min() == 1:
            # the first disk is shared with (and labelled by) chain 0: it is the load disk
            assert ic == 1
            order = np.concatenate([[p.loads.at[0, schema.DISK]], order])
        assert np.array_equal(np.sort(rank), np.arange(rank.min(), rank.min() + len(rank)))
        # connected through truth contacts, link by link
        links = [(min(a, b), max(a, b)) for a, b in zip(order[:-1], order[1:])]
        assert all(lk in pairs for lk in links)
        # quasi-linear: links turn by at most 1.5 x max_turn (60 deg) from the previous one
        e = np.diff(xy[order], axis=0)
        e /= np.hypot(e[:, 0], e[:, 1])[:, None]
        turn = np.degrees(np.arccos(np.clip((e[1:] * e[:-1]).sum(1), -1, 1)))
        assert (turn <= 90.0 + 1e-9).all()
        # and heads along the curve: net progress of the chain is down the curve
        assert s.max() - s.min() > 2 * rm
    # the load sits on the shared first disk: one vertical load of 2 cos 30 chain_force
    assert p.loads.at[0, schema.FY] == pytest.approx(2 * np.cos(np.radians(30)), rel=1e-12)
    assert p.loads.at[0, schema.FX] == pytest.approx(0.0, abs=1e-12)
    if base == "jammed":
        assert len(p.loads) == 1          # the walls carry the reaction
    else:
        # no walls: a reaction load at each chain's end closes the balance
        assert len(p.loads) == 3
        np.testing.assert_allclose(p.loads[[schema.FX, schema.FY]].sum(), 0, atol=1e-12)
    # chain contacts are strong, far background contacts weak
    on = d[pk.CHAIN].to_numpy() >= 0
    i, j = c[schema.I].to_numpy(), c[schema.J].to_numpy()
    both = on[i] & (j >= 0) & on[np.maximum(j, 0)]
    if base == "jammed":
        dch, _ = cKDTree(xy[on]).query(c[[schema.X, schema.Y]].to_numpy())
        far = dch > 4 * r.mean()
        assert np.median(fmag[both]) > 0.5
        assert np.median(fmag[far]) < 0.15


@pytest.mark.slow
@settings(deadline=None, derandomize=True, max_examples=12)
@given(seed=st.integers(0, 10_000), n=st.integers(8, 40), poly=st.sampled_from([0.0, 0.3]),
       aspect=st.sampled_from([0.5, 1.0, 2.0]), friction=st.booleans(),
       load=st.sampled_from([0.0, 0.2, 2.0]))
def test_jammed_balance_holds_across_parameters(seed, n, poly, aspect, friction, load):
    loads = [{"disk": "top-centre", "fx": 0.1 * load, "fy": load}] if load else None
    p = pk.jammed(n, polydispersity=poly, aspect=aspect, friction=friction, loads=loads,
                  rng=seed)
    fb = p.force_balance()
    assert fb["rel_force"].max() < pk.BALANCE_TOL
    assert fb["rel_torque"].max() < pk.BALANCE_TOL
    fn, ft = _normal_tangential(p)
    assert (fn > 0).all() and np.all(np.abs(ft) <= 0.5 * fn * (1 + 1e-9))


def test_unloaded_frictionless_forces_are_the_harmonic_forces():
    # without loads or friction the forces are k x overlap (one k for the packing) up to
    # the balancing correction, which removes only the minimiser's residual (3e-3 of the
    # target overlap in gradient): the force / overlap ratio is constant to ~1 %
    p = pk.jammed(200, friction=False, rng=2)
    c = p.contacts
    ratio = np.hypot(c[schema.FX], c[schema.FY]) / -c[schema.GAP]
    strong = -c[schema.GAP] > 0.2 * (-c[schema.GAP]).median()   # weak contacts: relative noise
    assert ratio[strong].std() / ratio[strong].mean() < 0.01
    # and the mean disk-disk force is the requested pressure (0.1 N)
    dd = c[schema.J] >= 0
    assert np.hypot(c.loc[dd, schema.FX], c.loc[dd, schema.FY]).mean() == pytest.approx(0.1,
                                                                                         rel=0.02)


TOP_LOAD = [{"disk": "top-centre", "fx": 0.0, "fy": 0.5}]    # 5x the mean contact force


def _assert_jammed(p: pk.Packing, friction: bool, what: str) -> float:
    """Contacts exist, non-rattlers are constrained, every disk balances; the rattler
    fraction (disks without contacts or loads) is returned."""
    assert (p.contacts[schema.J] >= 0).any(), f"{what}: no disk-disk contacts"
    fb = p.force_balance()
    nc = fb["ncontacts"].to_numpy()
    # loads count as contacts, as in the rattler pruning: a frictionless disk needs 3
    # central forces to balance generically, a frictional one 2
    need = 2 if friction else 3
    low = np.flatnonzero((nc > 0) & (nc < need))
    assert not len(low), f"{what}: disks {low.tolist()} have 1..{need - 1} contacts"
    assert fb["rel_force"].max() < pk.BALANCE_TOL, what
    assert fb["rel_torque"].max() < pk.BALANCE_TOL, what
    fn, _ = _normal_tangential(p)
    assert (fn > 0).all(), f"{what}: tensile contacts"
    return float(np.mean(nc == 0))


# friction (the default, what scenes use) on more seeds than the frictionless case, so the
# sweep stays < 15 s on the shared machine; seeds 0-19 of all 12 cases (~50 s) all passed
# these checks once when this test was written
@pytest.mark.slow
@pytest.mark.parametrize("friction,seeds", [(True, range(6)), (False, range(3))])
@pytest.mark.parametrize("loads", [None, TOP_LOAD], ids=["free", "top-load"])
@pytest.mark.parametrize("n", [40, 90, 150])
def test_jammed_packings_are_jammed_across_seeds(n, loads, friction, seeds):
    rattlers = [_assert_jammed(pk.jammed(n, radii=(20, 28), loads=loads, friction=friction,
                                         rng=s), friction, f"n={n} seed={s}")
                for s in seeds]
    # rattler fraction: bidisperse 2-D jammed packings have a few % rattlers in the bulk
    # (4.1-4.5 % on average over seeds 0-19 of these cases); in a 40-disk box a few disks
    # by the walls and corners reach 12.5 % (the measured worst). 20 % per packing and 8 %
    # on average bound that with room for seeds not measured; an unjammed packing has 100 %.
    assert max(rattlers) < 0.20, rattlers
    assert np.mean(rattlers) < 0.08, rattlers


@pytest.mark.slow
@pytest.mark.parametrize("n,seed", [(90, 4), (90, 15), (40, 13)])
def test_reported_unjammed_seeds_are_jammed(n, seed):
    # these seeds returned 0 contacts: the balance correction of a packing minimised only
    # to 3e-3 of its target overlap made weak contacts tensile, and opening them pruned
    # load-bearing disks as rattlers in cascade
    p = pk.jammed(n, radii=(20, 28), rng=np.random.default_rng(seed))
    assert _assert_jammed(p, True, f"n={n} seed={seed}") < 0.20
    loaded = pk.jammed(n, radii=(20, 28), loads=TOP_LOAD, rng=np.random.default_rng(seed))
    assert _assert_jammed(loaded, True, f"n={n} seed={seed} loaded") < 0.20
    assert loaded.info["pressure_used"] == 0.1     # a 5x load needs no pressure raise here


def test_plant_warns_on_a_real_imbalance_only(caplog):
    # min_force=0 without background: the floor leaves some disks with no force at all, and
    # their round-off residuals (~1e-17 N) over their own round-off forces read O(1); on
    # seed 1 the check measured per disk warned "balance residual 1.49". Measured against
    # the chain force it is silent.
    from synthetic_images import scenes
    with caplog.at_level("WARNING", logger="synthetic_images.packings"):
        quiet, _ = scenes.make_packing("planted", n=60, rng=1, min_force=0.0, background=0.0)
    assert quiet.force_balance()["force"].max() < 1e-12
    assert not [r for r in caplog.records if "balance residual" in r.getMessage()]
    # a chain start that cannot be balanced: two disks side by side, a load pushing down
    # on the left one and no other support, so no contact force can carry it
    xs, ys, rs = np.array([100.0, 140.0]), np.array([100.0, 100.0]), np.array([20.0, 20.0])
    pair = pk.Packing(pk_base._disk_frame(xs, ys, rs),
                      pk.geometric_contacts(xs, ys, rs, gap_tol=0.0),
                      [], None)
    caplog.clear()
    with caplog.at_level("WARNING", logger="synthetic_images.packings"):
        pk.plant_chains(pair, [np.array([[100.0, 80.0], [100.0, 300.0]])], rng=0)
    assert [r for r in caplog.records if "balance residual" in r.getMessage()]


@pytest.mark.slow
@pytest.mark.parametrize("n, seed", [(80, 3), (200, 2)])
def test_force_floor_fallback_is_the_bounded_optimum(monkeypatch, n, seed):
    # Scenes where pinning every low force at once leaves a balance that cannot be met:
    # (80, 3) needed scipy's dense BVLS before (328 unknowns), (200, 2) was beyond it and
    # dropped the floor (858 unknowns, min_fn -0.47). The result must satisfy the bounded
    # least squares' optimality conditions, checked here independently by a dense solve
    # for the multipliers: W (f - f0) + B^T y - E_act^T mu = 0 with mu >= 0 on the forces
    # at the floor.
    from synthetic_images import scenes
    seen = []
    floored = pk_planted._floored

    def spy(bmat, f0, winv, rhs, nc, floor):
        f = floored(bmat, f0, winv, rhs, nc, floor)
        seen.append((bmat, f0, winv, rhs, nc, floor, f))
        return f

    monkeypatch.setattr(pk_planted, "_floored", spy)
    out, _ = scenes.make_packing("planted", n=n, rng=seed, min_force=0.1, background=0.2)
    assert out.info["min_fn"] >= 0.1 * (1 - 1e-6)
    bmat, f0, winv, rhs, nc, floor, f = seen[-1]
    assert not pk_planted._pinned_balance(bmat, f0, winv, rhs, nc, floor, np.zeros(nc, bool))[1]
    b = bmat.toarray()
    scale = float(np.abs(f0).max())
    assert np.abs(b @ f + rhs).max() < 1e-9 * scale
    act = np.flatnonzero(f[:nc] < floor * (1 + 1e-7))
    e = np.zeros((len(f), len(act)))
    e[act, np.arange(len(act))] = 1.0
    g = (f - f0) / winv ** 2
    sol, *_ = np.linalg.lstsq(np.hstack([b.T, -e]), -g, rcond=None)
    mu = sol[b.shape[0]:]
    # stationarity to round-off of the weighted gradient, and no multiplier pulling
    assert np.abs(np.hstack([b.T, -e]) @ sol + g).max() < 1e-6 * np.abs(g).max()
    assert mu.min() > -1e-6 * np.abs(mu).max()


def test_force_floor_gives_way_to_the_balance():
    # disk 2 hangs on disk 1 by one contact and carries no load: balance forces that
    # contact to zero, so no floor can hold there; the balance wins and min_fn says so
    xs, ys, rs = np.array([100.0, 140.0, 140.0]), np.array([100.0, 100.0, 140.0]), \
        np.full(3, 20.0)
    p = pk.Packing(pk_base._disk_frame(xs, ys, rs), pk.geometric_contacts(xs, ys, rs, gap_tol=0.0),
                   [], None)
    out = pk.plant_chains(p, [np.array([[80.0, 100.0], [200.0, 100.0]])], rng=0,
                          min_force=0.5, background=0.2)
    assert abs(out.info["min_fn"]) < 1e-9
    assert out.force_balance()["force"].max() < 1e-12


@pytest.mark.slow
def test_a_load_the_network_cannot_carry_is_refused():
    # 100 N on a 0.1 N-pressure packing: eight pressure raises do not make the network
    # carry it; returning that packing left the loaded disk with no contact (rel_force 1.0)
    with pytest.raises(ValueError, match="cannot carry"):
        pk.jammed(100, rng=1, friction=False,
                  loads=[{"disk": "top-centre", "fx": 0.0, "fy": 100.0}])


@pytest.mark.parametrize("wall_ahead", [True, False])
def test_walked_chain_ends_at_a_wall_only_through_a_contact_ahead(wall_ahead):
    # a row of disks (r = 1.5) along a curve; near its end the third touches a wall beside
    # the row (its contact at 90 deg to the last link: it cannot take the chain's force),
    # the fourth touches a wall straight ahead or none, and a fifth lies furthest along
    p = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [6.0, 0.3], [8.0, 0.6]])
    r = np.full(5, 1.5)
    nbrs = [[1], [0, 2], [1, 3], [2, 4], [3]]
    deg = np.array([1, 2, 3, 3, 1])
    curve = np.array([[0.0, 0.0], [6.5, 0.0]])
    dist, s, tan = pk_planted._project(p, curve)
    walls = {2: [np.array([0.0, 1.0])]}
    if wall_ahead:
        walls[3] = [np.array([1.0, 0.0])]
    got = pk_planted._walk_chain(curve, p, r, dist, s, tan, nbrs, deg, width=1.0, walls=walls)
    # the cheapest end, the third disk (the old rule's), is no end: the chain hands its
    # force to the wall ahead from the fourth, or without one goes as far as it can
    assert got.tolist() == ([0, 1, 2, 3] if wall_ahead else [0, 1, 2, 3, 4])
    # a wall within max_turn (45 deg) of the last link is ahead
    walls = {2: [np.array([np.cos(np.radians(40.0)), np.sin(np.radians(40.0))])]}
    got = pk_planted._walk_chain(curve, p, r, dist, s, tan, nbrs, deg, width=1.0, walls=walls)
    assert got.tolist() == [0, 1, 2]
