"""Fabric tensors: exact identities, lattices, equivariance, regimes, phase map, field."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import ConvexHull, cKDTree

from photoelastic import schema as S
from photoelastic.detect.walls import box_walls
from photoelastic.theory.fabric import corner_geometry, fabric_tensors, grain_tensors, phase_map
from photoelastic.theory.field import sample_field, smoothed_field
from photoelastic.theory.network import build_network
from tests.helpers.planar import frames, lattice_xy, random_planar, touching

# Round-off scale: coordinates ~1e2 px, tensors ~1e2-1e4 px^2.
EPS = 1e-9


def transform(disks, con, A, b=(0.0, 0.0)):
    """Apply x -> A x + b to centres, contact points and (by |det A|^1/2) radii."""
    A = np.asarray(A, float)
    d2, c2 = disks.copy(), con.copy()
    for t in (d2, c2):
        xy = t[[S.X, S.Y]].to_numpy() @ A.T + b
        t[S.X], t[S.Y] = xy[:, 0], xy[:, 1]
    d2[S.R] = disks[S.R] * np.sqrt(abs(np.linalg.det(A)))
    return d2, c2


def ptensor(fab):
    P = np.empty((len(fab), 2, 2))
    P[:, 0, 0], P[:, 0, 1], P[:, 1, 0], P[:, 1, 1] = (fab[S.PXX], fab[S.PXY], fab[S.PXY],
                                                      fab[S.PYY])
    return P


def cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


# --- lattices ----------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["triangular", "square", "honeycomb"])
@pytest.mark.parametrize("centre", ["vertex", "centroid"])
def test_lattices_are_degenerate(kind, centre):
    disks, con = touching(lattice_xy(kind, 9, 9))
    fab = fabric_tensors(disks, con, loop_centre=centre)
    inner = fab[fab[S.REGIME] != S.BOUNDARY]
    assert len(inner) > 10
    assert (inner[S.REGIME] == S.DEGENERATE).all()
    # P = 0 to round-off of px^2-sized products.
    assert np.abs(inner[[S.PXX, S.PXY, S.PYY]].to_numpy()).max() < EPS
    # Quadron area of a lattice grain = its Voronoi cell: 2 sqrt(3) r^2, 4 r^2, 3 sqrt(3) r^2.
    cell = {"triangular": 2 * np.sqrt(3), "square": 4.0, "honeycomb": 3 * np.sqrt(3)}[kind]
    assert np.allclose(inner[S.AREA], cell * 100.0, rtol=1e-12)
    assert (inner[S.NLOOPS] == {"triangular": 6, "square": 4, "honeycomb": 3}[kind]).all()


# --- exact identities --------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("drop", [0.0, 0.35])
@pytest.mark.parametrize("centre", ["vertex", "centroid"])
def test_sum_of_C_with_exterior_vanishes(seed, drop, centre):
    disks, con = random_planar(12, drop, seed)
    net = build_network(disks, con)
    gt = grain_tensors(net, loop_centre=centre, include_exterior=True)
    total = gt["C"].sum(axis=0)
    scale = np.abs(gt["C"]).sum()
    assert np.abs(total).max() < 1e-12 * scale
    # Without the exterior it does not vanish (a boundary term remains).
    part = grain_tensors(net, loop_centre=centre)["C"].sum(axis=0)
    assert np.abs(part).max() > 1e-3 * np.abs(total).max() + 1e-6


@pytest.mark.parametrize("seed", [0, 3])
def test_P_independent_of_grain_centres(seed):
    disks, con = random_planar(10, 0.3, seed)
    net = build_network(disks, con)
    g = np.random.default_rng(seed)
    moved = net.xy + g.normal(0, 5.0, net.xy.shape)
    a = grain_tensors(net)
    b = grain_tensors(net, grain_xy=moved)
    closed = net.active & ~net.boundary
    assert closed.sum() > 20
    assert np.allclose(a["P"][closed], b["P"][closed], rtol=0, atol=EPS)
    assert np.allclose(a["area"][closed], b["area"][closed], rtol=0, atol=EPS)
    # The boundary grains' (incomplete) P does move: the test can fail.
    bd = net.boundary
    assert not np.allclose(a["P"][bd], b["P"][bd], atol=1e-3)


@pytest.mark.parametrize("drop", [0.0, 0.3])
def test_quadron_areas_tile_the_closed_loops(drop):
    disks, con = random_planar(11, drop, 7)
    net = build_network(disks, con)
    area = grain_tensors(net)["area"].sum()
    # Independent: each loop's polygon through contact points and grain centres.
    tot = 0.0
    for lp in net.loops():
        pts, nodes = lp["points"], lp["nodes"]
        poly = np.empty((2 * len(pts), 2))
        poly[0::2], poly[1::2] = pts, net.xy[nodes]
        tot += 0.5 * np.sum(cross(poly, np.roll(poly, -1, axis=0)))
    assert area == pytest.approx(tot, rel=1e-12)
    if drop == 0.0:  # the full triangulation tiles the convex hull of the centres
        assert area == pytest.approx(ConvexHull(net.xy).volume, rel=1e-12)


@pytest.mark.parametrize("centre", ["vertex", "centroid"])
def test_det_pair_sum_formula(centre):
    disks, con = random_planar(10, 0.35, 11)
    net = build_network(disks, con)
    cg = corner_geometry(net, loop_centre=centre)
    gt = grain_tensors(net, loop_centre=centre)
    P = gt["P"]
    det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] ** 2
    b = cg["bounded"]
    checked = 0
    for gidx in np.flatnonzero(net.active)[:60]:
        m = b & (cg["grain"] == gidx)
        r, R, a = cg["r"][m], cg["R"][m], cg["a"][m]
        pair = sum(cross(r[i], r[j]) * cross(R[i], R[j])
                   for i in range(len(r)) for j in range(i + 1, len(r)))
        assert -det[gidx] == pytest.approx(a.sum() ** 2 - pair, rel=1e-10, abs=1e-8)
        # One loop alone: -det P^{lg} = (a^{lg})^2.
        pl = 0.5 * (np.einsum("ki,kj->kij", r, R) + np.einsum("ki,kj->kij", R, r))
        dl = pl[:, 0, 0] * pl[:, 1, 1] - pl[:, 0, 1] ** 2
        assert np.allclose(-dl, a ** 2, rtol=1e-12, atol=1e-10)
        checked += 1
    assert checked > 30


def test_antisymmetric_part_is_twice_the_area():
    disks, con = random_planar(9, 0.2, 2)
    gt = grain_tensors(build_network(disks, con))
    C = gt["C"]
    assert np.allclose(C[:, 0, 1] - C[:, 1, 0], 2 * gt["area"], rtol=1e-12, atol=EPS)
    assert np.all(gt["area"] <= gt["area_abs"] + EPS)


def test_loop_centre_option_matters_for_large_loops():
    disks, con = random_planar(10, 0.35, 1)
    a = fabric_tensors(disks, con, loop_centre="vertex")
    b = fabric_tensors(disks, con, loop_centre="centroid")
    assert not np.allclose(a[S.PXX], b[S.PXX], equal_nan=True)
    with pytest.raises(ValueError, match="loop_centre"):
        fabric_tensors(disks, con, loop_centre="circumcentre")


# --- equivariance -----------------------------------------------------------------
@pytest.mark.parametrize("angle", [0.3, 1.9, -2.5])
def test_rotation_equivariance(angle):
    disks, con = random_planar(9, 0.3, 5)
    Q = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    a = fabric_tensors(disks, con)
    b = fabric_tensors(*transform(disks, con, Q, b=(400.0, -37.0)))
    ok = a[S.REGIME] != S.RATTLER
    Pa, Pb = ptensor(a)[ok], ptensor(b)[ok]
    assert np.allclose(Q @ Pa @ Q.T, Pb, atol=1e-8)
    assert (a[S.REGIME] == b[S.REGIME]).all()


def test_mirror_maps_P_to_minus_its_mirror_image():
    disks, con = random_planar(9, 0.3, 6)
    M = np.diag([1.0, -1.0])  # image y-down vs math y-up
    a = fabric_tensors(disks, con)
    b = fabric_tensors(*transform(disks, con, M))
    ok = a[S.REGIME] != S.RATTLER
    assert np.allclose(-(M @ ptensor(a)[ok] @ M), ptensor(b)[ok], atol=1e-8)
    assert np.allclose(a[S.AREA][ok], b[S.AREA][ok])  # areas stay positive


@pytest.mark.parametrize("scale", [0.01, 7.0, 1e3])
def test_scale_equivariance_and_scale_free_regimes(scale):
    disks, con = random_planar(9, 0.3, 8)
    a = fabric_tensors(disks, con)
    b = fabric_tensors(*transform(disks, con, scale * np.eye(2)))
    ok = a[S.REGIME] != S.RATTLER
    assert np.allclose(scale**2 * ptensor(a)[ok], ptensor(b)[ok], rtol=1e-9, atol=1e-9 * scale**2)
    assert (a[S.REGIME] == b[S.REGIME]).all()


# --- output table -----------------------------------------------------------------
def test_fabric_table_contract(tmp_path):
    disks, con = random_planar(8, 0.3, 9)
    isolated = pd.DataFrame({S.ID: [1000], S.X: [-500.0], S.Y: [-500.0], S.R: [9.0]})
    disks = pd.concat([disks, isolated], ignore_index=True)
    fab = fabric_tensors(disks, con)
    assert list(fab.columns[:6]) == list(S.FABRIC_COLUMNS)
    assert {S.DET, S.NLOOPS} <= set(fab.columns)
    assert np.array_equal(fab[S.ID], disks[S.ID])
    assert set(fab[S.REGIME]) <= set(S.REGIMES)
    ratt = fab[fab[S.ID] == 1000].iloc[0]
    assert ratt[S.REGIME] == S.RATTLER and np.isnan(ratt[S.PXX])
    bd = fab[fab[S.REGIME] == S.BOUNDARY]
    assert len(bd) > 0 and np.isfinite(bd[S.PXX]).all()
    hyp = fab[S.REGIME] == S.HYPERBOLIC
    assert hyp.any() and (fab.loc[hyp, S.DET] < 0).all()
    assert (fab.loc[fab[S.REGIME] == S.ELLIPTIC, S.DET] >= 0).all()
    assert np.allclose(fab[S.DET], fab[S.PXX] * fab[S.PYY] - fab[S.PXY] ** 2, equal_nan=True)
    fab.to_csv(tmp_path / S.FABRIC_FILE, index=False)
    back = pd.read_csv(tmp_path / S.FABRIC_FILE)
    assert list(back.columns) == list(fab.columns)
    assert np.allclose(back[S.PXX], fab[S.PXX], equal_nan=True, rtol=1e-15)
    assert (back[S.REGIME] == fab[S.REGIME]).all()


def test_walls_complete_the_rim_grains():
    r = 10.0
    g = np.random.default_rng(4)
    xy = lattice_xy("square", 6, 5, r)
    disks, con = touching(xy, r)
    con = con.sample(frac=0.8, random_state=1)  # disorder: drop contacts (loops merge)
    walls = box_walls(left=-r, right=10 * r + r, top=-r, bottom=8 * r + r)
    rows = []
    for w in walls:
        for q in np.flatnonzero(np.isclose(w.distance(xy[:, 0], xy[:, 1]), r)):
            if g.random() < 0.9:
                fx, fy = w.foot(*xy[q])
                rows.append({S.I: q, S.J: w.id, S.X: fx, S.Y: fy, S.KIND: S.KIND_WALL})
    con = pd.concat([con, pd.DataFrame(rows)], ignore_index=True)
    fab_w = fabric_tensors(disks, con, walls=walls)
    fab_n = fabric_tensors(disks, con[con[S.J] >= 0])
    assert (fab_w[S.REGIME] == S.BOUNDARY).sum() < (fab_n[S.REGIME] == S.BOUNDARY).sum()
    # Interior grains untouched by the walls keep the same P either way.
    inner = (fab_n[S.REGIME] != S.BOUNDARY) & (fab_n[S.REGIME] != S.RATTLER)
    assert np.allclose(ptensor(fab_w)[inner], ptensor(fab_n)[inner], atol=EPS)


# --- phase map --------------------------------------------------------------------
def test_phase_map_clusters_and_coordination():
    disks, con = touching(lattice_xy("square", 6, 6))
    fab = fabric_tensors(disks, con)
    fab[S.REGIME] = S.HYPERBOLIC
    # Two elliptic clusters: an L of three grains and a single grain, not in contact.
    ids = {(0, 0): 0, (1, 0): 1, (0, 1): 6, (4, 4): 28}
    fab.loc[list(ids.values()), S.REGIME] = S.ELLIPTIC
    fab.loc[35, S.REGIME] = S.RATTLER
    pm = phase_map(fab, disks, con)
    assert pm["n_elliptic_clusters"] == 2
    assert pm["elliptic_cluster_sizes"] == [3, 1]
    assert pm["elliptic_cluster_max"] == 3
    # Extent of the L: diagonal sqrt(2) d between centres + one diameter.
    assert pm["elliptic_cluster_max_d"] == pytest.approx(np.sqrt(2) + 1)
    assert pm["n_rattlers"] == 1 and pm["n_network"] == 35
    # Coordination among the 35 live grains of a 6 x 6 square lattice less one corner.
    assert pm["z_mean"] == pytest.approx(2 * (60 - 2) / 35)
    assert pm["frac_hyperbolic"] == pytest.approx(31 / 35)
    assert pm["dz"] == pytest.approx(pm["z_mean"] - 3)
    scalars = {k: v for k, v in pm.items() if not isinstance(v, list)}
    assert all(np.isscalar(v) for v in scalars.values())
    # the same contacts listed again reversed (j, i) are the same contacts: z unchanged
    rev = con.rename(columns={S.I: S.J, S.J: S.I})
    twice = pd.concat([con, rev, con.iloc[:3]], ignore_index=True)
    assert phase_map(fab, disks, twice)["z_mean"] == pytest.approx(pm["z_mean"])


# --- smoothed field ---------------------------------------------------------------
def test_smoothed_field_uniform_and_cancelling():
    disks, con = touching(lattice_xy("square", 20, 20))
    fab = fabric_tensors(disks, con)
    fab[S.REGIME] = S.HYPERBOLIC
    fab[S.PXX], fab[S.PXY], fab[S.PYY] = 3.0, 1.0, -2.0
    f = smoothed_field(disks, fab, width=1.5)
    ny, nx = len(f["y"]), len(f["x"])
    mid = (slice(ny // 3, 2 * ny // 3), slice(nx // 3, 2 * nx // 3))
    assert np.allclose(f["pxx"][mid], 3.0) and np.allclose(f["pyy"][mid], -2.0)
    assert np.allclose(f["coherence"][mid], 1.0)
    pxx, pxy, pyy, coh = sample_field(f, 190.0, 190.0)
    assert (float(pxx), float(pxy), float(pyy)) == pytest.approx((3.0, 1.0, -2.0))
    assert np.isnan(sample_field(f, -1e4, 0.0)[0])
    # Alternating signs cancel: coherence near 0 when the kernel spans many grains.
    sign = np.where((disks[S.X] // 20 + disks[S.Y] // 20) % 2 == 0, 1.0, -1.0)
    for k in (S.PXX, S.PXY, S.PYY):
        fab[k] = fab[k] * sign
    g = smoothed_field(disks, fab, width=2.0)
    assert g["coherence"][mid].max() < 0.05


def test_real_fabric_field_is_mostly_noise_when_wide():
    disks, con = random_planar(24, 0.3, 12)
    fab = fabric_tensors(disks, con)
    narrow = smoothed_field(disks, fab, width=0.2)
    wide = smoothed_field(disks, fab, width=3.0)
    inside = wide["weight"] > 0.5 * np.nanmax(wide["weight"])
    # Sum of P is a boundary term: a wide window keeps only a small coherent part.
    assert np.nanmedian(wide["coherence"][inside]) < 0.5 * np.nanmedian(narrow["coherence"][inside])


# --- a real frame's detections (PeGS2 output for the classic Step09 frame) ----------
@pytest.mark.real
def test_pegs2_detections_make_a_closed_walled_network(real_dir):
    a = np.loadtxt(real_dir / "pegs-step09" / "pegs2-Step09-0001_centers.txt", delimiter=",")
    xy, r = a[:, :2] - 1.0, a[:, 2]  # MATLAB 1-based -> 0-based pixel centres
    # PeGS2 radii are whole pixels and biased small: surface gaps of true contacts are
    # 2-9 px here (d ~ 100-140 px), so contacts are taken below a 9 px gap.
    tol = 9.0
    pr = cKDTree(xy).query_pairs(300.0, output_type="ndarray")
    gap = np.hypot(*(xy[pr[:, 0]] - xy[pr[:, 1]]).T) - r[pr[:, 0]] - r[pr[:, 1]]
    pr = pr[gap < tol]
    disks, con = frames(xy, r, pr[:, 0], pr[:, 1])
    walls = box_walls(left=(xy[:, 0] - r).min(), right=(xy[:, 0] + r).max(),
                      top=(xy[:, 1] - r).min(), bottom=(xy[:, 1] + r).max())
    rows = []
    for w in walls:
        for q in np.flatnonzero(w.distance(xy[:, 0], xy[:, 1]) - r < tol):
            fx, fy = w.foot(*xy[q])
            rows.append({S.I: q, S.J: w.id, S.X: fx, S.Y: fy, S.KIND: S.KIND_WALL})
    con = pd.concat([con, pd.DataFrame(rows)], ignore_index=True)
    net = build_network(disks, con, walls=walls)
    assert np.all(net.face_quadron_area[net.face_bounded] > 0)
    assert not net.boundary.any() and net.active.all()
    fab = fabric_tensors(disks, con, walls=walls, network=net)
    assert (fab[S.REGIME] == S.HYPERBOLIC).sum() >= 25
    # Every grain is closed by the walls, so P does not depend on where centres are put.
    moved = grain_tensors(net, grain_xy=net.xy + 3.0)["P"]
    assert np.allclose(moved, grain_tensors(net)["P"], atol=1e-6)
    pm = phase_map(fab, disks, con)
    assert 3.0 < pm["z_mean"] < 4.5


def _walled_square(nx=6, ny=5, r=10.0):
    """A touching nx x ny square lattice in a box whose four walls touch the rim grains:
    every rim grain has one wall contact, the four corner grains two."""
    xy = lattice_xy("square", nx, ny, r)
    disks, con = touching(xy, r)
    walls = box_walls(left=-r, right=2 * r * (nx - 1) + r, top=-r, bottom=2 * r * (ny - 1) + r)
    rows = []
    for w in walls:
        for q in np.flatnonzero(np.isclose(w.distance(xy[:, 0], xy[:, 1]), r)):
            fx, fy = w.foot(*xy[q])
            rows.append({S.I: q, S.J: w.id, S.X: fx, S.Y: fy, S.KIND: S.KIND_WALL})
    return disks, con, pd.DataFrame(rows), walls


def test_phase_map_counts_wall_contacts_once_in_the_coordination():
    # 6 x 5 lattice: 6*4 + 5*5 = 49 disk contacts and 2*6 + 2*5 = 22 wall contacts, so
    # z = (2 * 49 + 22) / 30 = 4 exactly (98 / 30 without the walls)
    disks, con, wrows, walls = _walled_square()
    assert len(con) == 49 and len(wrows) == 22
    full = pd.concat([con, wrows], ignore_index=True)
    fab = fabric_tensors(disks, full, walls=walls)
    assert (fab[S.REGIME] != S.RATTLER).all()
    pm = phase_map(fab, disks, full)
    assert pm["z_mean"] == pytest.approx(4.0, abs=1e-12)
    assert pm["dz"] == pytest.approx(1.0, abs=1e-12)
    assert phase_map(fab, disks, con)["z_mean"] == pytest.approx(98 / 30, abs=1e-12)
    # a wall contact listed twice is one contact; the corner grains' two walls are two
    twice = pd.concat([con, wrows, wrows, wrows.iloc[::-1]], ignore_index=True)
    assert phase_map(fab, disks, twice)["z_mean"] == pytest.approx(4.0, abs=1e-12)


def test_degenerate_tolerance_is_relative_to_the_quadron_area():
    # classify: degenerate iff ||P||_F <= tol * |A|; a tensor 10 % above and 10 % below
    # the bound falls on either side (the pinned constant is the tolerance itself)
    from photoelastic.theory.fabric import classify

    tol, area = 1e-3, 400.0
    P = np.array([3.0, 1.0, -2.0])
    P = P / np.sqrt(P[0] ** 2 + 2 * P[1] ** 2 + P[2] ** 2)  # unit Frobenius norm
    above, below = 1.1 * tol * area * P, 0.9 * tol * area * P
    assert classify(*above[:, None], [area], degenerate_tol=tol)[0] == S.HYPERBOLIC
    assert classify(*below[:, None], [area], degenerate_tol=tol)[0] == S.DEGENERATE
    # through fabric_tensors: the tolerance set at 1/1.1 and 1/0.9 of a grain's own
    # ||P|| / |A| classifies it hyperbolic-or-elliptic, then degenerate
    disks, con = random_planar(10, 0.3, 0)
    net = build_network(disks, con)
    gt = grain_tensors(net)
    ref = fabric_tensors(disks, con, network=net)
    Pg = gt["P"]
    norm = np.sqrt(Pg[:, 0, 0] ** 2 + 2 * Pg[:, 0, 1] ** 2 + Pg[:, 1, 1] ** 2)
    a = gt["area_abs"]
    q = np.divide(norm, a, out=np.full(len(a), np.inf), where=a > 0)
    inner = np.flatnonzero(ref[S.REGIME].isin([S.HYPERBOLIC, S.ELLIPTIC]).to_numpy()
                           & (q < 0.8))
    assert len(inner) > 5
    g = int(inner[0])
    hi = fabric_tensors(disks, con, network=net, degenerate_tol=q[g] / 1.1)
    lo = fabric_tensors(disks, con, network=net, degenerate_tol=q[g] / 0.9)
    assert hi[S.REGIME][g] == ref[S.REGIME][g]
    assert lo[S.REGIME][g] == S.DEGENERATE


@pytest.mark.parametrize("shape", ["rectangle", "line"])
def test_extent_of_a_large_elliptic_cluster(shape):
    # clusters of more than 64 grains take the convex hull (or, collinear, the two
    # extremes) before the pairwise distances: a 10 x 8 block of an 14 x 12 square
    # lattice spans hypot(9, 7) spacings of one diameter; a straight chain of 70, 69
    disks, con = touching(lattice_xy("square", 14, 12) if shape == "rectangle"
                          else lattice_xy("square", 80, 1))
    fab = fabric_tensors(disks, con)
    fab[S.REGIME] = S.HYPERBOLIC
    ix, iy = (disks[S.X] / 20.0).round(), (disks[S.Y] / 20.0).round()
    if shape == "rectangle":
        sel = ix.between(2, 11) & iy.between(2, 9)
        size, span = 80, np.hypot(9, 7)
    else:
        sel = ix.between(5, 74)
        size, span = 70, 69.0
    fab.loc[sel, S.REGIME] = S.ELLIPTIC
    pm = phase_map(fab, disks, con)
    assert pm["elliptic_cluster_sizes"] == [size]
    # max centre distance / d + 1, with d the mean diameter (20 px): exact to round-off
    assert pm["elliptic_cluster_max_d"] == pytest.approx(span + 1.0, abs=1e-12)
