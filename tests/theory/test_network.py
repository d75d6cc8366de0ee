"""Contact network: pruning, angular rings, faces (loops), walls."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema as S
from photoelastic.detect.walls import box_walls
from photoelastic.theory.network import build_network, infer_walls
from tests.helpers.planar import lattice_xy, random_planar, touching


# --- lattices ----------------------------------------------------------------------
@pytest.mark.parametrize("kind, nx, ny, loops, order", [
    ("triangular", 6, 5, 2 * 5 * 4, 3),
    ("square", 6, 5, 5 * 4, 4),
])
def test_lattice_loops(kind, nx, ny, loops, order):
    disks, con = touching(lattice_xy(kind, nx, ny), 10.0)
    net = build_network(disks, con)
    assert net.face_bounded.sum() == loops
    assert (~net.face_bounded).sum() == 1
    assert np.all(net.face_size[net.face_bounded] == order)
    assert np.all(net.face_area[net.face_bounded] > 0)
    # Rim grains touch the unbounded face, the others do not.
    rim = (disks[S.X].round(6).isin([disks[S.X].min(), disks[S.X].max()]) |
           disks[S.Y].round(6).isin([disks[S.Y].min(), disks[S.Y].max()]))
    if kind == "square":
        assert np.array_equal(net.boundary, rim.to_numpy())
    assert net.boundary.sum() == (2 * (nx + ny) - 4)


def test_honeycomb_loops_are_hexagons():
    disks, con = touching(lattice_xy("honeycomb", 9, 9), 10.0)
    net = build_network(disks, con)
    assert net.face_bounded.sum() > 5
    assert np.all(net.face_size[net.face_bounded] == 6)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("drop", [0.0, 0.3])
def test_euler_formula(seed, drop):
    # One unbounded face per component: V - E + F = 2 C exactly for a planar embedding.
    disks, con = random_planar(10, drop, seed)
    net = build_network(disks, con)
    v = int(net.active.sum())
    e = len(net.he_src) // 2
    f = len(net.face_area)
    ncomp = int((~net.face_bounded).sum())
    assert v - e + f == 2 * ncomp


def test_neighbours_sorted_by_angle():
    disks, con = random_planar(8, 0.2, 3)
    net = build_network(disks, con)
    xy = net.xy
    for gid in net.ids[net.active][:20]:
        nb = net.neighbours(gid)
        d = xy[nb] - xy[gid]
        ang = np.arctan2(d[:, 1], d[:, 0])
        assert np.all(np.diff(ang) > 0)


def test_pruning_rattlers_and_danglers():
    disks, con = touching(lattice_xy("triangular", 5, 5), 10.0)
    n = len(disks)
    # A chain of three grains hanging from the corner grain 0, and an isolated grain.
    x0, y0 = disks.loc[0, S.X], disks.loc[0, S.Y]
    extra = pd.DataFrame({S.ID: [n, n + 1, n + 2, n + 3],
                          S.X: [x0 - 20, x0 - 40, x0 - 60, x0 + 500],
                          S.Y: [y0, y0, y0, y0], S.R: 10.0})
    d2 = pd.concat([disks, extra], ignore_index=True)
    chain = pd.DataFrame({S.I: [0, n, n + 1], S.J: [n, n + 1, n + 2],
                          S.X: [x0 - 10, x0 - 30, x0 - 50], S.Y: [y0] * 3, S.KIND: S.KIND_DISK})
    c2 = pd.concat([con, chain], ignore_index=True)
    net = build_network(d2, c2)
    assert set(net.danglers.tolist()) == {n, n + 1, n + 2}
    assert net.rattlers.tolist() == [n + 3]
    assert net.active.sum() == n
    # Pruning removed the chain's edges too: same faces as without it.
    ref = build_network(disks, con)
    assert np.allclose(np.sort(net.face_area), np.sort(ref.face_area))


def test_duplicate_and_reversed_contacts_are_merged():
    disks, con = touching(lattice_xy("square", 4, 4), 10.0)
    rev = con.rename(columns={S.I: S.J, S.J: S.I})
    net = build_network(disks, pd.concat([con, rev, con], ignore_index=True))
    ref = build_network(disks, con)
    assert len(net.he_src) == len(ref.he_src)


def test_unknown_disk_id_is_an_error():
    disks, con = touching(lattice_xy("square", 3, 3), 10.0)
    con.loc[0, S.J] = 99
    with pytest.raises(ValueError, match="unknown disk id"):
        build_network(disks, con)


def test_missing_contact_points_go_on_the_line_of_centres():
    disks, con = random_planar(6, 0.2, 5)
    a = build_network(disks, con)
    b = build_network(disks, con.drop(columns=[S.X, S.Y]))
    assert np.allclose(np.sort(a.face_area), np.sort(b.face_area), rtol=0, atol=1e-9)


def test_loops_view_matches_faces():
    disks, con = random_planar(7, 0.3, 4)
    net = build_network(disks, con)
    loops = net.loops()
    assert len(loops) == net.face_bounded.sum()
    for lp in loops:
        p = lp["points"]
        area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - p[:, 1] * np.roll(p[:, 0], -1))
        assert area == pytest.approx(lp["area"], rel=1e-12)


# --- walls -------------------------------------------------------------------------
def boxed_square(nx=5, ny=4, r=10.0):
    xy = lattice_xy("square", nx, ny, r)
    disks, con = touching(xy, r)
    walls = box_walls(left=-r, right=2 * r * (nx - 1) + r, top=-r, bottom=2 * r * (ny - 1) + r)
    rows = []
    for w in walls:
        d = w.distance(xy[:, 0], xy[:, 1])
        for q in np.flatnonzero(np.isclose(d, r)):
            fx, fy = w.foot(*xy[q])
            rows.append({S.I: q, S.J: w.id, S.X: fx, S.Y: fy, S.KIND: S.KIND_WALL})
    return disks, pd.concat([con, pd.DataFrame(rows)], ignore_index=True), walls


def test_walls_close_boundary_loops():
    disks, con, walls = boxed_square()
    net = build_network(disks, con, walls=walls)
    assert not net.boundary.any()
    # Loops: 4 x 3 interior squares, 2 (4 + 3) wall-grain-grain loops, 4 corners.
    assert net.face_bounded.sum() == 12 + 14 + 4
    assert (~net.face_bounded).sum() == 1
    # Without the wall rows the rim grains are boundary grains.
    dd = con[con[S.J] >= 0]
    assert build_network(disks, dd).boundary.sum() == 14


def test_inferred_walls_match_given_walls():
    disks, con, walls = boxed_square()
    given = build_network(disks, con, walls=walls)
    inferred = build_network(disks, con)
    assert len(infer_walls(disks, con)) == 4
    assert np.allclose(np.sort(given.face_area), np.sort(inferred.face_area), atol=1e-9)
    assert not inferred.boundary.any()


def test_grain_with_one_disk_and_one_wall_contact_is_kept():
    disks, con, walls = boxed_square(nx=3, ny=1)
    net = build_network(disks, con, walls=walls)
    assert net.active.all()


@pytest.fixture(scope="module")
def jammed_packing():
    from synthetic_images import packings
    return packings.jammed(60, rng=0)


def test_jammed_packing_network_fabric_and_trace(jammed_packing):
    from photoelastic.theory.fabric import fabric_tensors
    from photoelastic.theory.loads import resolve_loads
    from photoelastic.theory.tracer import trace

    pk = jammed_packing
    net = build_network(pk.disks, pk.contacts, walls=pk.walls)
    v = int(net.active.sum()) + len(np.unique(net.he_src[net.he_src >= net.n_grains]))
    e = len(net.he_src) // 2
    assert v - e + len(net.face_area) == 2 * int((~net.face_bounded).sum())
    assert np.all(net.face_quadron_area[net.face_bounded] > 0)
    # The box walls close every rim loop: no boundary grains; without walls there are.
    assert not net.boundary.any()
    assert build_network(pk.disks, pk.contacts[pk.contacts[S.J] >= 0]).boundary.any()
    fab = fabric_tensors(pk.disks, pk.contacts, walls=pk.walls, network=net)
    assert set(fab[S.REGIME]) <= {S.HYPERBOLIC, S.ELLIPTIC, S.RATTLER}
    assert (fab[S.REGIME] == S.HYPERBOLIC).mean() > 0.5  # disordered: P is far from 0
    x0, y0, x1, y1 = pk.box
    loads = resolve_loads([{"x": 0.5 * (x0 + x1), "y": y0, "along": "inward"}],
                          pk.disks, pk.contacts, walls=pk.walls)
    assert (loads[S.FX].iloc[0], loads[S.FY].iloc[0]) == (0.0, 1.0)  # the top wall's normal
    cur, per_load = trace(pk.disks, pk.contacts, fab, loads, walls=pk.walls, network=net,
                          return_loads=True)
    info = per_load[0]
    assert info["stop_plus"] == "wall" and info["stop_minus"] == "wall"
    assert cur[S.Y].between(y0, y1).all() and cur[S.X].between(x0, x1).all()


def test_face_near_tells_loops_from_the_outside():
    disks, con = touching(lattice_xy("square", 4, 4), 10.0)
    net = build_network(disks, con)
    # Grain 5 sits at (20, 20); the square loop centres are at (10, 10), (30, 30), ...
    for x, y in ((30.0, 30.0), (10.0, 10.0), (30.0, 10.0)):
        f = net.face_near(net.index_of(5), x, y)
        assert net.face_bounded[f]
        assert np.allclose(net.face_mean[f], (x, y))
    # From corner grain 0 at (0, 0), the direction (-1, -1) leads out of the packing.
    assert not net.face_bounded[net.face_near(0, -10.0, -10.0)]
    assert net.face_bounded[net.face_near(0, 10.0, 10.0)]


@pytest.mark.parametrize("tilt", [0.0, 0.2, -0.2, -0.5])
def test_nearly_parallel_side_walls_get_no_far_corner(tilt):
    # an open-topped box whose side walls are a fraction of a degree off parallel: their
    # lines cross ~10^5 px away; a corner edge there closed the free top surface into one
    # loop of ~10^7 px^2 and gave the rim grains a P instead of the boundary flag
    from photoelastic.detect.walls import Wall
    from synthetic_images import packings
    pk = packings.jammed(150, rng=1)
    c = pk.contacts[pk.contacts[S.J] != -3]          # no top wall
    w = {x.id: x for x in pk.walls}
    a = np.radians(tilt)
    walls = [Wall(-1, w[-1].x0, w[-1].y0, np.cos(a), -np.sin(a)),
             Wall(-2, w[-2].x0, w[-2].y0, -np.cos(a), -np.sin(a)), w[-4]]
    net = build_network(pk.disks, c, walls=walls)
    n = net.n_grains
    ww = (net.he_src >= n) & (net.he_dst >= n)
    pairs = {tuple(sorted((int(net.node_ids[s]), int(net.node_ids[d]))))
             for s, d in zip(net.he_src[ww], net.he_dst[ww])}
    assert pairs == {(-4, -2), (-4, -1)}             # the two bottom corners only
    assert net.boundary.sum() > 0
    d = 2 * pk.disks[S.R].mean()
    assert net.face_area[net.face_bounded].max() < 10 * d * d
