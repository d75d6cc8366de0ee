"""Physical scenes' mechanics (synthetic_images.packings.static, .response): every disk balances
in force and torque with its weight, Coulomb holds, no contact pulls, line loads split by a
rigid bar, gravity with and without a top wall, and the mean coordination of nearly
isostatic and over-constrained packings."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from photoelastic import schema
from synthetic_images import packings as pk
from synthetic_images.packings.response import Bars, respond
from synthetic_images.packings.static import TOP_WALL

MUS = [0.0, 0.1, 0.3, 0.5, 1.0]
N = 80
#: a disk of r = 24 px weighs 9 mN: the bottom of an 80-disk packing carries ~0.1 N
GRAVITY = 5e-6


def _line(p0: pk.Packing, force: float, width: float = 4.0) -> dict:
    """A bar ``width`` mean diameters long across the top centre, at the top of the highest
    disk under it, pushing down (the physical_scene rule)."""
    d = p0.disks
    rm = float(d[schema.R].mean())
    xc = 0.5 * (p0.box[0] + p0.box[2])
    half = width * rm
    under = np.abs(d[schema.X] - xc) <= half
    top = float((d[schema.Y] - d[schema.R])[under].min())
    return {"x0": xc - half, "y0": top, "x1": xc + half, "y1": top, "force": force,
            "reach": 0.25 * rm}


@functools.cache
def _scene(mu: float, load: str, gravity: float = 0.0, free_surface: bool = False,
           overlap: float = 0.01, z_target: float | None = None, seed: int = 3,
           force: float = 0.3):
    kw = {"friction": mu > 0, "mu": mu if mu > 0 else 0.5, "gravity": gravity,
          "free_surface": free_surface, "overlap": overlap, "z_target": z_target}
    # loads as a function of the unloaded packing: the physical path (jammed without its
    # options keeps its own point-load path)
    if load == "point":
        def loads(view):
            return [{"disk": "top-centre", "fx": 0.0, "fy": force}]
    elif load == "line":
        def loads(view):
            return [_line(view, force)]
    else:
        loads = None
    return pk.jammed(N, loads=loads, rng=seed, **kw)


def _fn_ft(p: pk.Packing):
    _, _, nvec, tvec, _, _ = pk.contact_geometry(p)
    f = p.contacts[[schema.FX, schema.FY]].to_numpy()
    return (f * nvec).sum(1), (f * tvec).sum(1)


def _assert_static(p: pk.Packing, mu: float, what: str) -> None:
    fb = p.force_balance()
    # force and torque balance of every disk, weight and loads included, to round-off of
    # its mean contact force: measured 3e-16 - 4e-15 on these scenes (2026-12-22), so
    # 1e-12 leaves a thousandfold margin for other BLAS builds (the generator's own check,
    # pk.BALANCE_TOL, is 1e-8)
    assert fb["rel_force"].max() < 1e-12, what
    assert fb["rel_torque"].max() < 1e-12, what
    fn, ft = _fn_ft(p)
    scale = float(np.abs(fn).mean())
    assert fn.min() >= 0.0, f"{what}: a tensile contact"
    # Coulomb at every contact, disks and walls
    assert (np.abs(ft) - mu * fn).max() <= 1e-9 * scale, f"{what}: outside Coulomb's cone"
    if mu == 0:
        assert np.abs(ft).max() <= 1e-9 * scale
    assert p.info["mu"] == mu


@pytest.mark.parametrize("load", ["point", "line"])
@pytest.mark.parametrize("mu", MUS)
def test_loaded_packings_are_static(mu, load):
    p = _scene(mu, load)
    _assert_static(p, mu, f"mu={mu} {load}")
    assert len(p.walls) == 4 and p.info["load_path"] in ("response", "settled")
    ld = p.loads
    if load == "point":
        assert len(ld) == 1 and pk.SEGMENT not in ld
        assert ld[schema.FY].iloc[0] == 0.3
    else:
        _assert_line(p, 0.3)


def _assert_line(p: pk.Packing, total: float) -> None:
    """One truth load row per pressed disk naming segment 0, the split summing to the total
    to round-off, every force along the bar's push (down), at the rim point facing it."""
    ld = p.loads
    (seg,) = p.info["segments"]
    assert set(ld[pk.SEGMENT]) == {0} and len(ld) >= 2
    assert list(ld[schema.DISK]) == seg["pressed"]
    assert ld[schema.LOAD].tolist() == seg["load_rows"] == list(range(len(ld)))
    assert ld[schema.FY].sum() == pytest.approx(total, rel=1e-12, abs=0)
    assert sum(seg["split"]) == pytest.approx(total, rel=1e-12, abs=0)
    assert (ld[schema.FY] > 0).all() and np.abs(ld[schema.FX]).max() < 1e-15
    d = p.disks.set_index(schema.ID).loc[ld[schema.DISK]]
    np.testing.assert_allclose(ld[schema.Y].to_numpy(), (d[schema.Y] - d[schema.R]).to_numpy(),
                               atol=1e-9)
    # the pressed disks are the candidates near the bar that carry a share
    assert set(seg["pressed"]) <= set(seg["candidates"])


def test_bar_split_is_the_elastic_response():
    # two columns on the bottom wall under one rigid bar: one disk (bar and wall
    # springs in series, compliance 2) and two stacked disks (compliance 3); equal bar
    # displacement splits the total 3 : 2
    n = 3
    r = 10.0
    # centres (0, 90), (50, 90) on the bottom wall and (50, 70) on top of disk 1
    ci = np.array([0, 1, 1])           # disk 0 - wall, disk 1 - wall, disk 1 - disk 2
    cj = np.array([-4, -4, 2])
    nvec = np.array([[0.0, -1.0], [0.0, -1.0], [0.0, 1.0]])
    arm_i = np.array([[0.0, r], [0.0, r], [0.0, -r]])
    arm_j = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, r]])
    bars = Bars(disk=np.array([0, 2]), bar=np.array([0, 0]), dirs=np.array([[0.0, 1.0]] * 2),
                arms=np.array([[0.0, -r], [0.0, -r]]), total=np.array([5.0]))
    res = respond(n, ci, cj, nvec, arm_i, arm_j, np.zeros(3), np.zeros(3),
                  fpoint=np.zeros((n, 2)), fbody=np.zeros((n, 2)), load_idx=np.zeros(0, int),
                  bars=bars, mu=0.5, frictional=True)
    assert res.ok
    np.testing.assert_allclose(res.bar_force, [3.0, 2.0], rtol=1e-9)
    np.testing.assert_allclose(res.fn, [3.0, 2.0, 2.0], rtol=1e-9)


@pytest.mark.parametrize("free_surface", [False, True], ids=["top-wall", "free-surface"])
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_gravity_scenes_are_static(mu, free_surface):
    p = _scene(mu, "none", gravity=GRAVITY, free_surface=free_surface, overlap=0.01)
    _assert_static(p, mu, f"gravity mu={mu} free_surface={free_surface}")
    w = p.disks[pk.WEIGHT].to_numpy()
    r = p.disks[schema.R].to_numpy()
    np.testing.assert_allclose(w, GRAVITY * np.pi * r * r, rtol=1e-12)
    ids = {wall.id for wall in p.walls}
    assert (TOP_WALL in ids) is not free_surface
    assert p.info["free_surface"] is free_surface and p.info["gravity"] == GRAVITY
    # no disk floats: a disk without a contact cannot hold its weight
    assert (p.force_balance()["ncontacts"] > 0).all()
    # the walls carry the whole weight (globally: the disks' internal forces cancel)
    c = p.contacts
    wall_fy = -c.loc[c[schema.J] < 0, schema.FY].sum()      # force on the walls, +y down
    assert wall_fy == pytest.approx(w.sum(), rel=1e-9)
    if free_surface:
        # the settled packing reaches the overlap asked for (5 %)
        dd = c[c[schema.J] >= 0]
        assert float(-dd[schema.GAP].mean()) == pytest.approx(0.01 * r.mean(), rel=0.06)


@pytest.mark.parametrize("load", ["point", "line"])
@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_gravity_with_a_load_and_a_free_surface(mu, load):
    # 50 mN: ~6 disk weights (the top of an open packing bears a few; 0.1 N sinks the
    # loaded disk in for half of seeds 1-6, an error rather than a scene)
    p = _scene(mu, load, gravity=GRAVITY, free_surface=True, overlap=0.01, seed=3, force=0.05)
    _assert_static(p, mu, f"free surface, {load}")
    assert TOP_WALL not in {w.id for w in p.walls}
    if load == "line":
        _assert_line(p, 0.05)


def test_a_load_the_open_packing_cannot_bear_is_an_error():
    with pytest.raises(ValueError, match="does not bear the loads"):
        _scene(0.5, "point", gravity=GRAVITY, free_surface=True, seed=2, force=0.1)


def test_a_free_surface_needs_gravity():
    with pytest.raises(ValueError, match="needs gravity"):
        pk.jammed(20, free_surface=True, rng=0)


@pytest.mark.parametrize("case,band", [
    # frictionless disks at low overlap are nearly isostatic (z -> 4), at high overlap
    # over-constrained; frictional networks thinned towards 3 stop near it and unthinned
    # ones keep the frictionless contacts (seeds 1-4 here: 4.03-4.06, 4.80-5.03, 3.22-3.35,
    # 4.88-5.03)
    ({"mu": 0.0, "overlap": 0.002}, (3.85, 4.3)),
    ({"mu": 0.0, "overlap": 0.06}, (4.6, 6.0)),
    ({"mu": 1.0, "overlap": 0.005, "z_target": 3.0}, (3.0, 3.75)),
    ({"mu": 0.5, "overlap": 0.06}, (4.6, 6.0)),
], ids=["frictionless-iso", "frictionless-over", "frictional-iso", "frictional-over"])
def test_mean_coordination_bands(case, band):
    p = _scene(case["mu"], "point", overlap=case["overlap"], z_target=case.get("z_target"))
    _assert_static(p, case["mu"], str(case))
    z = p.info["z"]
    assert band[0] <= z <= band[1], f"{case}: z = {z:.3f}"
    # z counts each wall contact twice, over the disks with a contact
    assert z == pytest.approx(pk.coordination(p.contacts, p.n)["z"])
    assert p.info["z_isostatic"] == (3.0 if case["mu"] > 0 else 4.0)


def test_new_options_off_leave_jammed_as_it_was():
    # the physical path only runs with one of its options; without, the same call
    # gives the same packing (bit-identical outputs: the fingerprint check in the report)
    a = pk.jammed(30, rng=2, loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}])
    b = pk.jammed(30, rng=2, loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.3}],
                  gravity=0.0, free_surface=False, z_target=None)
    assert a.contacts.equals(b.contacts) and a.loads.equals(b.loads)
    assert "load_path" not in a.info and pk.WEIGHT not in a.disks
