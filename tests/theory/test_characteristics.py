"""Characteristic directions, load splitting, load resolution, the tracer, half-plane solution."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from photoelastic import schema as S
from photoelastic.detect.walls import box_walls
from photoelastic.theory import halfplane as hp
from photoelastic.theory.eigenform import INWARD_X, INWARD_Y, directions, split_load
from photoelastic.theory.fabric import fabric_tensors
from photoelastic.theory.loads import inward_normal, resolve_loads
from photoelastic.theory.tracer import A_MINUS, A_PLUS, FLAG, TENSION, trace
from tests.helpers.planar import contact_points


def angle_deg(t):
    return np.degrees(np.arctan2(t[..., 1], t[..., 0]))


def line_angle(t):
    """Orientation of a line, degrees in [0, 180)."""
    return np.mod(angle_deg(t), 180.0)


def adj_form(P, t):
    pxx, pxy, pyy = P
    return pyy * t[..., 0] ** 2 - 2 * pxy * t[..., 0] * t[..., 1] + pxx * t[..., 1] ** 2


# --- directions --------------------------------------------------------------------
@pytest.mark.parametrize("ratio, half", [(1 / 3, 30.0), (1.0, 45.0), (3.0, 60.0)])
def test_anchor_angles(ratio, half):
    tp, tm, hyp = directions(1.0, 0.0, -ratio)
    assert bool(hyp)
    assert angle_deg(tp) == pytest.approx(half, abs=1e-12)
    assert angle_deg(tm) == pytest.approx(-half, abs=1e-12)


def test_diag_1_minus_third_gives_30_degrees_about_the_positive_axis():
    # Positive eigen-axis vertical: rays at +-30 deg about y.
    tp, tm, _ = directions(-1 / 3, 0.0, 1.0)
    assert sorted([line_angle(tp), line_angle(tm)]) == pytest.approx([60.0, 120.0], abs=1e-12)


def test_matches_paper_form_where_well_conditioned():
    g = np.random.default_rng(0)
    pxx, pxy, pyy = g.normal(size=(3, 4000))
    tp, tm, hyp = directions(pxx, pxy, pyy)
    Smat = np.sqrt(np.clip(-(pxx * pyy - pxy**2), 0, None))
    norm = np.sqrt(pxx**2 + 2 * pxy**2 + pyy**2)
    for t, sgn in ((tp, 1), (tm, -1)):
        v = np.stack([pxx, pxy + sgn * Smat], -1)
        # Well-conditioned: the paper's vector is not a small difference of large terms.
        ok = hyp & (np.hypot(*v.T) > 0.1 * norm)
        assert ok.sum() > 1000 and (ok & (pxx < 0)).sum() > 300
        # Same line, same label, on both sides of p_xx = 0 (sign of the vector free).
        assert np.allclose(cross(t[ok], v[ok]) / np.hypot(*v[ok].T), 0, atol=1e-12)
        assert np.allclose(adj_form((pxx, pxy, pyy), t)[hyp] / norm[hyp], 0, atol=1e-12)


def cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


@pytest.mark.parametrize("pxy, pyy", [(1.0, 0.0), (-1.0, 2.0), (0.3, -5.0), (1e-9, 1.0),
                                      (-1e-7, -3.0)])
def test_correct_at_pxx_zero(pxy, pyy):
    tp, tm, hyp = directions(0.0, pxy, pyy)
    assert bool(hyp)
    for t in (tp, tm):
        assert np.isfinite(t).all() and np.hypot(*t) == pytest.approx(1.0)
        assert adj_form((0.0, pxy, pyy), t) == pytest.approx(0.0, abs=1e-12 * (abs(pxy) + abs(pyy)))
    # p_xx = 0: t_x (p_yy t_x - 2 p_xy t_y) = 0, so the y axis is one characteristic.
    assert min(abs(tp[0]), abs(tm[0])) < 1e-12
    other = tp if abs(tp[0]) > abs(tm[0]) else tm
    assert pyy * other[0] == pytest.approx(2 * pxy * other[1], abs=1e-12)


def test_non_hyperbolic_is_nan_and_shapes_broadcast():
    pxx = np.array([[1.0, 1.0, 0.0, np.nan]])
    pyy = np.array([[-1.0], [1.0]])
    tp, tm, hyp = directions(pxx, 0.0, pyy)
    assert tp.shape == (2, 4, 2) and hyp.shape == (2, 4)
    assert hyp[0, 0] and not hyp[1, 0] and not hyp[0, 3]
    assert np.isnan(tp[~hyp]).all() and np.isnan(tm[~hyp]).all()
    assert np.isfinite(tp[hyp]).all()


@pytest.mark.parametrize("alpha", [0.4, 2.2, -1.3])
def test_rotation_and_mirror_equivariance(alpha):
    g = np.random.default_rng(1)
    P = g.normal(size=(200, 3))
    Q = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
    M = np.diag([1.0, -1.0])
    tp, tm, hyp = directions(*P.T)
    Pm = np.zeros((200, 2, 2))
    Pm[:, 0, 0], Pm[:, 0, 1], Pm[:, 1, 0], Pm[:, 1, 1] = P[:, 0], P[:, 1], P[:, 1], P[:, 2]
    for A, swap in ((Q, False), (M, True), (Q @ M, True)):
        Pr = A @ Pm @ A.T
        rp, rm, h2 = directions(Pr[:, 0, 0], Pr[:, 0, 1], Pr[:, 1, 1])
        assert np.array_equal(hyp, h2)
        ap, am = (tm, tp) if swap else (tp, tm)
        # Same line (sign free): |cross| = 0.
        assert np.allclose(cross(rp[hyp], ap[hyp] @ A.T), 0, atol=1e-9)
        assert np.allclose(cross(rm[hyp], am[hyp] @ A.T), 0, atol=1e-9)
    # Scale: c P for c > 0 keeps labels, -P swaps them; the pair of lines is unchanged.
    sp, sm, _ = directions(*(7.5 * P.T))
    assert np.allclose(cross(sp[hyp], tp[hyp]), 0, atol=1e-9)
    np_, nm, _ = directions(*(-P.T))
    assert np.allclose(cross(np_[hyp], tm[hyp]), 0, atol=1e-9)


# --- load split --------------------------------------------------------------------
def test_vertical_unit_load_between_30_degree_rays():
    tp, tm, _ = directions(-1 / 3, 0.0, 1.0)
    down = np.array([0.0, 1.0])
    tp, tm = (t if t @ down > 0 else -t for t in (tp, tm))
    ap, am, tension = split_load(down, tp, tm)
    assert ap == pytest.approx(1 / np.sqrt(3), abs=1e-12)  # 0.5774
    assert am == pytest.approx(1 / np.sqrt(3), abs=1e-12)
    assert not tension
    assert np.allclose(ap * tp + am * tm, down)


def test_load_outside_the_wedge_is_tension():
    t1 = np.array([np.sin(np.radians(30)), np.cos(np.radians(30))])
    t2 = np.array([-t1[0], t1[1]])
    f = np.array([np.sin(np.radians(60)), np.cos(np.radians(60))])
    ap, am, tension = split_load(f, t1, t2)
    assert tension and am < 0 < ap
    assert np.allclose(ap * t1 + am * t2, f)
    # A load exactly along a ray is not tension.
    assert split_load(t1, t1, t2) == pytest.approx((1.0, 0.0, False), abs=1e-12)
    # Parallel rays: undefined.
    ap, am, tension = split_load(f, t1, t1)
    assert np.isnan(ap) and not tension


# --- fixtures for tracing --------------------------------------------------------------
def square_packing(n=20, r=10.0):
    xy = np.array([(2 * r * i, 2 * r * j) for j in range(n) for i in range(n)], float)
    pairs = cKDTree(xy).query_pairs(2 * r * (1 + 1e-6), output_type="ndarray")
    rr = np.full(len(pairs), r)
    c = contact_points(xy[pairs[:, 0]], rr, xy[pairs[:, 1]], rr)
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: r})
    con = pd.DataFrame({S.I: pairs[:, 0], S.J: pairs[:, 1], S.X: c[:, 0], S.Y: c[:, 1],
                        S.KIND: S.KIND_DISK})
    return disks, con


def uniform_fabric(disks, P=(-1 / 3, 0.0, 1.0), rim=True):
    """Every grain the same hyperbolic P; the rim is 'boundary' like a real packing."""
    fab = pd.DataFrame({S.ID: disks[S.ID], S.PXX: P[0], S.PXY: P[1], S.PYY: P[2],
                        S.AREA: 400.0, S.REGIME: S.HYPERBOLIC})
    if rim:
        x, y = disks[S.X], disks[S.Y]
        edge = (x == x.min()) | (x == x.max()) | (y == y.min()) | (y == y.max())
        fab.loc[edge, S.REGIME] = S.BOUNDARY
    return fab


def ray_offsets(curve, p0, t):
    """Distance of every curve point from the straight line through p0 along t."""
    d = curve[[S.X, S.Y]].to_numpy() - p0
    return np.abs(d[:, 0] * t[1] - d[:, 1] * t[0])


# --- resolve_loads ----------------------------------------------------------------
def test_resolve_loads_vector_and_inward():
    disks, con = square_packing(10)
    cfg = [{"x": 90.0, "y": -10.0, "fx": 0.0, "fy": 2.0},
           {"x": 90.0, "y": -10.0, "along": "inward"},
           {"x": -10.0, "y": 90.0, "along": "inward", "f": 3.0}]
    L = resolve_loads(cfg, disks, con)
    assert list(L.columns[:6]) == [S.LOAD, S.X, S.Y, S.FX, S.FY, S.DISK]
    assert L[S.LOAD].tolist() == [0, 1, 2]
    assert (L.loc[0, S.FX], L.loc[0, S.FY]) == (0.0, 2.0)
    # Inward from the top surface points down (+y); from the left edge it points +x.
    assert L.loc[1, S.FY] > 0.95 and np.hypot(L.loc[1, S.FX], L.loc[1, S.FY]) == pytest.approx(1.0)
    assert (L.loc[1, INWARD_X], L.loc[1, INWARD_Y]) == (L.loc[1, S.FX], L.loc[1, S.FY])
    assert L.loc[2, S.FX] > 0.95 * 3.0
    assert L.loc[0, S.DISK] in (4, 5)  # the top-row grain under the point
    assert L.loc[2, S.DISK] in (40, 50)


def test_load_far_from_every_grain_is_dropped():
    disks, con = square_packing(6)
    L = resolve_loads([{"x": 50.0, "y": -10.0, "along": "inward"},
                       {"x": 50.0, "y": -500.0, "along": "inward"}], disks, con)
    assert L[S.LOAD].tolist() == [0]


def test_inward_normal_uses_a_nearby_wall():
    disks, con = square_packing(6)
    walls = box_walls(top=-10.0)
    n = inward_normal(50.0, -10.0, disks, walls=walls)
    assert tuple(n) == (0.0, 1.0)


@pytest.mark.parametrize("bad, match", [
    ({"x": 1.0}, "numeric x and y"),
    ({"x": 1.0, "y": 1.0, "along": "sideways"}, "along"),
    ({"x": 1.0, "y": 1.0, "fx": 0.0, "fy": 0.0}, "not a direction"),
])
def test_resolve_loads_errors(bad, match):
    disks, con = square_packing(4)
    with pytest.raises(ValueError, match=match):
        resolve_loads([bad], disks, con)


# --- tracing ------------------------------------------------------------------------
@pytest.mark.parametrize("field", ["grain", "smooth"])
def test_uniform_P_gives_straight_rays_into_the_packing(field):
    disks, con = square_packing(24)
    fab = uniform_fabric(disks)
    loads = resolve_loads([{"x": 230.0, "y": -10.0, "along": "inward"}], disks, con)
    cur, per_load = trace(disks, con, fab, loads, field=field, smooth_width=1.0, return_loads=True)
    assert list(cur.columns[:6]) == list(S.CURVE_COLUMNS)
    info = per_load[0]
    assert info[A_PLUS] == pytest.approx(1 / np.sqrt(3), rel=1e-6)
    assert info[A_MINUS] == pytest.approx(1 / np.sqrt(3), rel=1e-6)
    assert not info[TENSION] and info["theta_deg"] == pytest.approx(30.0)
    p0 = np.array([230.0, -10.0])
    for b in (S.BRANCH_PLUS, S.BRANCH_MINUS):
        c = cur[cur[S.BRANCH] == b].sort_values(S.STEP)
        assert len(c) > 20
        step = c[[S.X, S.Y]].to_numpy()[-1] - p0
        t = step / np.hypot(*step)
        # Straight to round-off, at 30 deg from the vertical, going down (into the packing).
        assert ray_offsets(c, p0, t).max() < 1e-9
        assert abs(t[0]) == pytest.approx(0.5, abs=1e-9) and t[1] > 0
        assert c[S.STEP].tolist() == list(range(len(c)))
    xs = [cur[cur[S.BRANCH] == b][S.X].iloc[-1] - 230.0 for b in (S.BRANCH_PLUS, S.BRANCH_MINUS)]
    assert xs[0] * xs[1] < 0  # one ray each side
    # The rays end at the packing's boundary, not by running out of steps.
    assert {info["stop_plus"], info["stop_minus"]} <= {"boundary", "outside"}


def test_tilted_load_outside_the_wedge_is_flagged():
    disks, con = square_packing(16)
    fab = uniform_fabric(disks)
    load = pd.DataFrame({S.LOAD: [0], S.X: [150.0], S.Y: [-10.0], S.FX: [np.sin(np.radians(60))],
                         S.FY: [np.cos(np.radians(60))], S.DISK: [7]})
    cur, per_load = trace(disks, con, fab, load, return_loads=True)
    info = per_load[0]
    assert info[TENSION]
    neg = S.BRANCH_PLUS if info[A_PLUS] < 0 else S.BRANCH_MINUS
    assert cur[cur[S.BRANCH] == neg][FLAG].str.contains(TENSION).all()
    assert not cur[cur[S.BRANCH] != neg][FLAG].str.contains(TENSION).any()


def test_branch_follows_the_local_characteristic():
    # Upper half: rays at +-30 deg from vertical; lower half: +-10 deg. The ray bends at
    # the interface and keeps its side (continuity by alignment).
    disks, con = square_packing(24)
    fab = uniform_fabric(disks)
    low = disks[S.Y] > 230
    r10 = np.tan(np.radians(10)) ** 2
    fab.loc[low & (fab[S.REGIME] != S.BOUNDARY), [S.PXX, S.PXY, S.PYY]] = [-r10, 0.0, 1.0]
    loads = resolve_loads([{"x": 230.0, "y": -10.0, "along": "inward"}], disks, con)
    cur = trace(disks, con, fab, loads)
    for b in (S.BRANCH_PLUS, S.BRANCH_MINUS):
        c = cur[cur[S.BRANCH] == b].sort_values(S.STEP)
        xy = c[[S.X, S.Y]].to_numpy()
        d = np.diff(xy, axis=0)
        ang = np.degrees(np.arctan2(np.abs(d[:, 0]), d[:, 1]))
        assert np.allclose(ang[(xy[1:, 1] < 200)], 30.0, atol=1e-9)
        assert np.allclose(ang[(xy[:-1, 1] > 245)], 10.0, atol=1e-9)
        assert np.all(d[:, 1] > 0)  # never turns back
        side = np.sign(xy[1:, 0] - 230.0)
        assert np.all(side == side[0])


@pytest.mark.parametrize("policy", ["straight", "stop"])
def test_elliptic_grain_policy(policy):
    disks, con = square_packing(24)
    fab = uniform_fabric(disks)
    loads = resolve_loads([{"x": 230.0, "y": -10.0, "along": "inward"}], disks, con)
    ref = trace(disks, con, fab, loads)
    plus = ref[ref[S.BRANCH] == S.BRANCH_PLUS]
    g = int(plus[S.DISK].iloc[len(plus) // 2])
    fab.loc[fab[S.ID] == g, [S.PXX, S.PXY, S.PYY, S.REGIME]] = [1.0, 0.0, 1.0, S.ELLIPTIC]
    cur, per_load = trace(disks, con, fab, loads, elliptic=policy, return_loads=True)
    c = cur[cur[S.BRANCH] == S.BRANCH_PLUS]
    info = per_load[0]
    assert info["elliptic_plus"] == [g]
    assert (c[FLAG] == "elliptic").sum() >= 1
    assert (c.loc[c[FLAG] == "elliptic", S.DISK] == g).all()
    if policy == "stop":
        assert info["stop_plus"] == "elliptic" and c[S.DISK].iloc[-1] == g
    else:  # straight through: identical to the uniform trace (same P after the grain)
        assert len(c) == len(plus)
        assert np.allclose(c[[S.X, S.Y]].to_numpy(), plus[[S.X, S.Y]].to_numpy())


def test_rays_stop_at_walls():
    disks, con = square_packing(12)
    fab = uniform_fabric(disks, rim=False)
    walls = box_walls(bottom=150.0)
    loads = resolve_loads([{"x": 110.0, "y": -10.0, "along": "inward"}], disks, con)
    cur, per_load = trace(disks, con, fab, loads, walls=walls, return_loads=True)
    assert cur[S.Y].max() <= 150.0
    assert per_load[0]["stop_plus"] == "wall"
    for b in (S.BRANCH_PLUS, S.BRANCH_MINUS):
        last = cur[cur[S.BRANCH] == b].iloc[-1]
        assert last[FLAG] == "wall" and last[S.Y] == pytest.approx(150.0, abs=1e-9)


def test_no_hyperbolic_grain_gives_a_flagged_stub():
    disks, con = square_packing(8)
    fab = fabric_tensors(disks, con)  # a perfect lattice: all degenerate or boundary
    loads = resolve_loads([{"x": 70.0, "y": -10.0, "along": "inward"}], disks, con)
    cur, per_load = trace(disks, con, fab, loads, return_loads=True)
    assert len(cur) == 2 and (cur[FLAG] == "no_direction").all()
    assert np.isnan(per_load[0][A_PLUS])


def test_trace_option_errors():
    disks, con = square_packing(4)
    fab = uniform_fabric(disks)
    loads = resolve_loads([{"x": 30.0, "y": -10.0, "along": "inward"}], disks, con)
    with pytest.raises(ValueError, match="field"):
        trace(disks, con, fab, loads, field="mean")
    with pytest.raises(ValueError, match="elliptic"):
        trace(disks, con, fab, loads, elliptic="bounce")


def test_random_planar_trace_runs_and_flags(tmp_path):
    g = np.random.default_rng(3)
    xy = np.array([(20.0 * (i + 0.5 * j), 20.0 * j * np.sqrt(3) / 2) for j in range(20)
                   for i in range(20)]) + g.normal(0, 1.5, (400, 2))
    from scipy.spatial import Delaunay
    tri = Delaunay(xy)
    e = np.unique(np.sort(np.vstack([tri.simplices[:, [0, 1]], tri.simplices[:, [1, 2]],
                                     tri.simplices[:, [0, 2]]]), axis=1), axis=0)
    e = e[g.random(len(e)) > 0.35]
    r = np.full(len(xy), 10.0)
    c = contact_points(xy[e[:, 0]], r[e[:, 0]], xy[e[:, 1]], r[e[:, 1]])
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: r})
    con = pd.DataFrame({S.I: e[:, 0], S.J: e[:, 1], S.X: c[:, 0], S.Y: c[:, 1], S.KIND: "disk"})
    fab = fabric_tensors(disks, con)
    loads = resolve_loads([{"x": 200.0, "y": -12.0, "along": "inward"}], disks, con)
    for field in ("grain", "smooth"):
        cur = trace(disks, con, fab, loads, field=field, smooth_width=1.0)
        assert set(cur[S.BRANCH]) == {S.BRANCH_PLUS, S.BRANCH_MINUS}
        assert cur[S.DISK].isin(list(disks[S.ID]) + [-1]).all()
        # Every elliptic step is flagged, and every recorded crossing is an elliptic step.
        ell = cur[S.REGIME] == S.ELLIPTIC
        assert (cur.loc[ell, FLAG].str.contains("elliptic")).all()
        cur.to_csv(tmp_path / S.CURVES_FILE, index=False)
        back = pd.read_csv(tmp_path / S.CURVES_FILE, keep_default_na=False)
        assert len(back) == len(cur)


# --- half-plane solution -------------------------------------------------------------
TENSORS = [(1.0, 0.3, -0.5), (2.0, -0.7, -0.1), (-1.5, 0.4, 0.8)]


def fd_residual(f, x, y, P, h):
    """(p_xx d_xx + 2 p_xy d_xy + p_yy d_yy) f by central differences (error O(h^2))."""
    a, b, c = hp.operator(*P)
    fxx = (f(x + h, y) - 2 * f(x, y) + f(x - h, y)) / h**2
    fyy = (f(x, y + h) - 2 * f(x, y) + f(x, y - h)) / h**2
    fxy = (f(x + h, y + h) - f(x + h, y - h) - f(x - h, y + h) + f(x - h, y - h)) / (4 * h**2)
    return a * fxx + b * fxy + c * fyy, np.abs(fxx) + np.abs(fyy) + np.abs(fxy)


@pytest.mark.parametrize("P", TENSORS)
def test_gaussian_halfplane_solves_pde_and_boundary_data(P):
    d = 1.3
    kw = dict(zip(("pxx", "pxy", "pyy"), P))

    def f(x, y):
        return hp.halfplane_gaussian(x, y, d=d, **kw)

    g = np.random.default_rng(2)
    x, y = g.uniform(0.2, 4.0, 300), g.uniform(-4.0, 4.0, 300)
    res, size = fd_residual(f, x, y, P, 1e-3)
    # FD truncation ~h^2 * 4th derivatives ~1e-6 of the second-derivative scale.
    assert np.max(np.abs(res)) < 1e-4 * max(1.0, size.max())
    yb = np.linspace(-5, 5, 101)
    assert np.allclose(f(0.0, yb), np.exp(-yb**2 / (2 * d**2)), atol=1e-14)
    h = 1e-5
    assert np.allclose((f(h, yb) - f(-h, yb)) / (2 * h), 0.0, atol=1e-8)
    # The general d'Alembert formula agrees with the closed form.
    gen = hp.halfplane_cauchy(x, y, U=lambda t: np.exp(-t**2 / (2 * d**2)), **kw)
    assert np.allclose(gen, f(x, y), atol=1e-13)


@pytest.mark.parametrize("P", TENSORS)
def test_cauchy_solution_with_normal_derivative(P):
    kw = dict(zip(("pxx", "pxy", "pyy"), P))

    def U(t):
        return np.exp(-t**2) * np.cos(t)

    def V(t):
        return t * np.exp(-t**2 / 2)

    def f(x, y):
        return hp.halfplane_cauchy(x, y, U=U, V=V, **kw)

    g = np.random.default_rng(3)
    x, y = g.uniform(0.2, 3.0, 200), g.uniform(-3.0, 3.0, 200)
    res, size = fd_residual(f, x, y, P, 1e-3)
    assert np.max(np.abs(res)) < 1e-4 * max(1.0, size.max())
    yb = np.linspace(-3, 3, 61)
    assert np.allclose(f(0.0, yb), U(yb), atol=1e-13)
    h = 1e-5  # central difference, error ~h^2 f''' ~ 1e-10
    assert np.allclose((f(h, yb) - f(-h, yb)) / (2 * h), V(yb), atol=1e-7)


def test_papers_printed_gaussian_fails_its_boundary_data():
    P = dict(pxx=1.0, pxy=0.3, pyy=-0.5)
    yb = np.linspace(-3, 3, 61)
    paper = hp.halfplane_gaussian_paper(0.0, yb, d=1.0, **P)
    assert np.max(np.abs(paper - np.exp(-yb**2 / 2))) > 0.1


def _gauss_phi(x, y, a, b, w):
    return np.exp(-((x - a) ** 2 + (y - b) ** 2) / (2 * w**2))


def _L_phi(x, y, a, b, w, pxx, pxy, pyy):
    X, Y = (x - a) / w**2, (y - b) / w**2
    phi = _gauss_phi(x, y, a, b, w)
    return phi * (pxx * (X**2 - 1 / w**2) + 2 * pxy * X * Y + pyy * (Y**2 - 1 / w**2))


@pytest.mark.parametrize("P", TENSORS)
def test_green_function_weak_form(P):
    # int G L(phi) dx dy = phi(x0, y0) for a test function phi; L is self-adjoint.
    pxx, pxy, pyy = P
    S_ = np.sqrt(-(pxx * pyy - pxy**2))
    a, b, w = 0.8, -0.3, 0.6
    # Quadrature over the wedge u > |v| (u = x, v = (pxx y - pxy x)/S), Gauss-Legendre.
    tu, wu = np.polynomial.legendre.leggauss(200)
    tv, wv = np.polynomial.legendre.leggauss(200)
    umax = 12.0
    u = 0.5 * umax * (tu + 1)
    U, T = np.meshgrid(u, tv, indexing="ij")
    V = U * T
    W = (0.5 * umax * wu)[:, None] * (U * wv[None, :])
    x = U
    y = (S_ * V + pxy * U) / pxx
    jac = S_ / abs(pxx)  # dx dy = (S / |p_xx|) du dv
    G = hp.green_xy(x, y, pxx=pxx, pxy=pxy, pyy=pyy)
    assert np.allclose(G[:, 1:-1], np.sign(pxx) / (2 * S_))  # constant inside the wedge
    val = np.sum(W * jac * G * _L_phi(x, y, a, b, w, pxx, pxy, pyy))
    assert val == pytest.approx(_gauss_phi(0.0, 0.0, a, b, w), rel=1e-9)
    # Outside the wedge (behind the source, or beside it) G = 0.
    assert hp.green_xy(-1.0, 0.0, pxx=pxx, pxy=pxy, pyy=pyy) == 0.0


def test_papers_green_function_is_a_homogeneous_solution():
    # The paper's G = (H(eta) + H(zeta))/2 gives 0, not phi(0), in the weak form.
    t, wq = np.polynomial.legendre.leggauss(200)
    L = 10.0
    s = L * t
    ws = L * wq
    a, b, w = 0.4, 0.2, 0.7

    def box_phi(u, v):  # (d_uu - d_vv) phi for a Gaussian in (u, v)
        X, Y = (u - a) / w**2, (v - b) / w**2
        return np.exp(-((u - a) ** 2 + (v - b) ** 2) / (2 * w**2)) * (X**2 - Y**2)

    # Integrate over eta > 0 and over zeta > 0 (u = (zeta - eta)/2, v = (zeta + eta)/2,
    # du dv = d eta d zeta / 2) with Gauss-Legendre on [0, 2L] x [-L, L].
    E, Z = np.meshgrid(L * (t + 1), s, indexing="ij")
    W = np.outer(L * wq, ws) / 2
    half1 = np.sum(W * box_phi((Z - E) / 2, (Z + E) / 2))   # eta > 0
    half2 = np.sum(W * box_phi((E - Z) / 2, (E + Z) / 2))   # zeta > 0 (swap roles)
    paper = 0.5 * (half1 + half2)
    assert abs(paper) < 1e-9
    # The causal Green function in (u, v) gives phi(0, 0) on the same test function.
    U, T = np.meshgrid(L * (t + 1) / 2, t, indexing="ij")
    V = U * T
    Wc = (L / 2 * wq)[:, None] * (U * wq[None, :])
    G = hp.green_uv(U, V)
    assert np.allclose(G[:, 1:-1], 0.5)
    causal = np.sum(Wc * 0.5 * box_phi(U, V))
    assert causal == pytest.approx(np.exp(-(a**2 + b**2) / (2 * w**2)), rel=1e-8)
    assert hp.green_uv_paper(np.array([0.3]), np.array([5.0]))[0] == 1.0


def test_halfplane_rejects_bad_tensors():
    with pytest.raises(ValueError, match="hyperbolic"):
        hp.halfplane_gaussian(1.0, 1.0, pxx=1.0, pxy=0.0, pyy=1.0, d=1.0)
    with pytest.raises(ValueError, match="p_xx = 0"):
        hp.halfplane_gaussian(1.0, 1.0, pxx=0.0, pxy=1.0, pyy=1.0, d=1.0)


def test_scalar_directions_used_by_the_tracer_match_the_vectorised_ones():
    from photoelastic.theory.eigenform import _directions1

    g = np.random.default_rng(5)
    P = g.normal(size=(500, 3)) * g.uniform(1e-3, 1e3, (500, 1))
    tp, tm, hyp = directions(*P.T)
    for k in range(len(P)):
        t = _directions1(*P[k])
        assert (t is not None) == bool(hyp[k])
        if t is not None:
            assert np.allclose(t[0], tp[k], atol=1e-12) and np.allclose(t[1], tm[k], atol=1e-12)


@pytest.fixture(scope="module")
def jammed150():
    from synthetic_images import packings
    pk = packings.jammed(150, rng=1)
    return pk, fabric_tensors(pk.disks, pk.contacts, walls=pk.walls)


def test_start_grain_is_the_loaded_one_not_the_nearest_centre(jammed150):
    # a load 0.5 px inside big grain 33 next to its contact with small grain 0, whose
    # centre is nearer (27.01 against 27.50 px): the start, the first segment and the load
    # split were grain 0's
    pk, fab = jammed150
    xy = pk.disks[[S.X, S.Y]].to_numpy()
    r = pk.disks[S.R].to_numpy()
    a, b = 33, 0
    u = (xy[b] - xy[a]) / np.hypot(*(xy[b] - xy[a]))
    c, s = np.cos(0.5), np.sin(0.5)
    v = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])
    p = xy[a] + (r[a] - 0.5) * v
    assert np.hypot(*(p - xy[b])) < np.hypot(*(p - xy[a]))     # the trap: a nearer centre
    assert fab.regime[a] == S.HYPERBOLIC
    ld = pd.DataFrame([{S.LOAD: 0, S.X: p[0], S.Y: p[1], S.FX: -v[0], S.FY: -v[1],
                        INWARD_X: -v[0], INWARD_Y: -v[1]}])
    cur, per_load = trace(pk.disks, pk.contacts, fab, ld, walls=pk.walls, return_loads=True)
    meta = per_load[0]
    assert meta["start_disk"] == a
    tp, tm, _ = directions(fab.pxx[a], fab.pxy[a], fab.pyy[a])
    n = -v
    tp, tm = (t if t @ n >= 0 else -t for t in (tp, tm))
    ap, am, _ = split_load(n, tp, tm)
    assert (meta[A_PLUS], meta[A_MINUS]) == pytest.approx((ap, am), rel=1e-9)
    g = cur[cur[S.BRANCH] == S.BRANCH_PLUS].sort_values(S.STEP)[[S.X, S.Y]].to_numpy()
    seg = (g[1] - g[0]) / np.hypot(*(g[1] - g[0]))
    assert abs(seg @ tp) == pytest.approx(1.0, abs=1e-9)      # along grain 33's "+" line


def test_elliptic_crossings_are_disk_ids(jammed150):
    # with ids that are not row numbers (7 row + 1000) the crossings listed rows
    pk, _ = jammed150
    d, c = pk.disks.copy(), pk.contacts.copy()
    d[S.ID] = d[S.ID] * 7 + 1000
    c[S.I] = c[S.I] * 7 + 1000
    c.loc[c[S.J] >= 0, S.J] = c.loc[c[S.J] >= 0, S.J] * 7 + 1000
    fab = fabric_tensors(d, c, walls=pk.walls)
    x0, y0, x1, _ = pk.box
    loads = resolve_loads([{"x": x, "y": y0 + 1, "along": "inward"}
                           for x in np.linspace(x0 + 60, x1 - 60, 5)], d, c, walls=pk.walls)
    cur, per_load = trace(d, c, fab, loads, walls=pk.walls, return_loads=True)
    ids = set(d[S.ID])
    listed = [g for m in per_load for k in ("elliptic_plus", "elliptic_minus")
              for g in m[k]]
    assert listed and set(listed) <= ids
    ell = cur[cur[FLAG].astype(str).str.contains("elliptic")]
    assert set(listed) == set(ell[S.DISK])


def test_field_mode_reports_the_coherence_along_each_ray(jammed150, caplog):
    # THEORY 1: the smoothed field comes with its coherence; on a jammed packing at the
    # default 2 d width it is ~0.1 along the rays (measured), so the user is warned
    from photoelastic.theory.field import sample_field, smoothed_field
    pk, fab = jammed150
    x0, y0, x1, _ = pk.box
    loads = resolve_loads([{"x": x, "y": y0 + 1, "along": "inward"}
                           for x in np.linspace(x0 + 60, x1 - 60, 3)], pk.disks, pk.contacts,
                          walls=pk.walls)
    with caplog.at_level("WARNING", logger="photoelastic.theory"):
        cur, per_load = trace(pk.disks, pk.contacts, fab, loads, walls=pk.walls, field="smooth",
                              return_loads=True)
    f = smoothed_field(pk.disks, fab, width=2.0)
    for m in per_load:
        for b, name in ((S.BRANCH_PLUS, "plus"), (S.BRANCH_MINUS, "minus")):
            ray = cur[(cur[S.LOAD] == m[S.LOAD]) & (cur[S.BRANCH] == b)]
            coh = sample_field(f, ray[S.X].to_numpy(), ray[S.Y].to_numpy())[3]
            assert m[f"coherence_{name}"] == pytest.approx(np.nanmedian(coh), rel=1e-9)
            assert m[f"coherence_{name}"] < 0.5
    assert any("coherence" in r.getMessage() for r in caplog.records)
    _, grain = trace(pk.disks, pk.contacts, fab, loads, walls=pk.walls, return_loads=True)
    assert "coherence_plus" not in grain[0]     # exact per-grain P: no field


# --- pinned tracer rules and constants -------------------------------------------------
def _first_entry(p0, u, xy, r, rows):
    """Smallest t >= 0 at which the line p0 + t u enters one of the disks ``rows``, and
    that disk (a chord of positive length: tangent lines do not enter)."""
    w = p0 - xy[rows]
    b = w @ u
    disc = b * b - (np.einsum("ij,ij->i", w, w) - r[rows] ** 2)
    t_in = np.where(disc > 0, -b - np.sqrt(np.clip(disc, 0, None)), np.inf)
    t_in = np.where(t_in >= 0, t_in, np.inf)
    k = int(np.argmin(t_in))
    return float(t_in[k]), int(rows[k])


def test_ray_stops_on_entering_the_rim_after_the_interior():
    # module docstring: a boundary grain is crossed straight while the ray has not yet
    # entered an interior grain, and is a stop afterwards. The 24 x 24 square packing with
    # a 'boundary' rim: the load (230, -10) enters a top-rim grain first (crossed), the
    # rays then run straight at 30 deg from the vertical through interior grains and stop
    # at the first rim grain they enter, whose entry point is the last row.
    disks, con = square_packing(24)
    fab = uniform_fabric(disks)
    loads = resolve_loads([{"x": 230.0, "y": -10.0, "along": "inward"}], disks, con)
    cur, per_load = trace(disks, con, fab, loads, return_loads=True)
    info = per_load[0]
    xy, r = disks[[S.X, S.Y]].to_numpy(), disks[S.R].to_numpy()
    rim = np.flatnonzero((fab[S.REGIME] == S.BOUNDARY).to_numpy())
    interior = np.flatnonzero((fab[S.REGIME] == S.HYPERBOLIC).to_numpy())
    p0 = np.array([230.0, -10.0])
    for b, name in ((S.BRANCH_PLUS, "plus"), (S.BRANCH_MINUS, "minus")):
        c = cur[cur[S.BRANCH] == b].sort_values(S.STEP)
        assert info[f"stop_{name}"] == "boundary"
        pts = c[[S.X, S.Y]].to_numpy()
        u = (pts[-1] - p0) / np.hypot(*(pts[-1] - p0))
        # independent geometry: the first interior grain on the line, then the first rim
        # grain entered beyond it (touching disks: every cell is the whole disk)
        t_int, _ = _first_entry(p0, u, xy, r, interior)
        beyond = rim[np.array([_first_entry(p0, u, xy, r, np.array([k]))[0] > t_int
                               for k in rim])]
        t_rim, g_rim = _first_entry(p0, u, xy, r, beyond)
        last = c.iloc[-1]
        assert int(last[S.DISK]) == int(disks[S.ID][g_rim])
        assert last[FLAG] == "boundary" and last[S.REGIME] == S.BOUNDARY
        # the entry point on the rim grain's circle, at round-off of 1e2 px coordinates
        assert np.allclose(pts[-1], p0 + t_rim * u, rtol=0, atol=1e-9)
        assert np.hypot(*(pts[-1] - xy[g_rim])) == pytest.approx(r[g_rim], abs=1e-9)
        # the only other boundary row is the top-rim grain crossed before the interior
        bd = c[c[FLAG] == "boundary"]
        assert len(bd) == 2 and bd[S.Y].iloc[0] < 0.0


def test_cycle_among_five_overlapping_grains_stops_as_cycle():
    # A ray turns by less than 90 deg at each bend (branch continuity), so a closed orbit
    # needs at least five bends: five disks of r = 12 px on a regular pentagon of side 20
    # (neighbours overlap by 4 px, others are apart). Grain k+1 has one characteristic
    # along q_k -> q_{k+1} (q_k: midpoint of centres k, k+1, on their radical line) and
    # the other at 90 deg to the incoming direction (less aligned with it than the 72 deg
    # turn), so the ray from inside grain 1 runs round the pentagon q_1 q_2 q_3 q_4 q_0 and
    # re-enters grain 2 at q_1 in the same direction: stop "cycle", not max_steps.
    n, s, rr = 5, 20.0, 12.0
    R = s / (2 * np.sin(np.pi / n))
    ang = 2 * np.pi * np.arange(n) / n
    c = np.column_stack([200 + R * np.cos(ang), 200 + R * np.sin(ang)])
    q = 0.5 * (c + np.roll(c, -1, axis=0))            # q[k] between grains k and k+1
    dirs = np.roll(q, -1, axis=0) - q                 # dirs[k] = q[k+1] - q[k], in grain k+1
    dirs /= np.hypot(*dirs.T)[:, None]
    P = np.empty((n, 3))
    for k in range(n):
        g = (k + 1) % n
        t1 = dirs[k]                                  # outgoing direction in grain g
        t0 = dirs[k - 1]                              # incoming direction
        t2 = np.array([-t0[1], t0[0]])                # other characteristic: normal to it
        a, b = np.array([-t1[1], t1[0]]), np.array([-t2[1], t2[0]])
        Q = 0.5 * (np.outer(a, b) + np.outer(b, a))   # t^T Q t = (t.a)(t.b) = 0 on t1, t2
        P[g] = (Q[1, 1], -Q[0, 1], Q[0, 0])           # P = adj(Q), so adj(P) = Q
    tp, tm, hyp = directions(*P.T)
    assert hyp.all()
    pair_i = np.arange(n)
    pair_j = (pair_i + 1) % n
    cp = contact_points(c[pair_i], np.full(n, rr), c[pair_j], np.full(n, rr))
    disks = pd.DataFrame({S.ID: np.arange(n), S.X: c[:, 0], S.Y: c[:, 1], S.R: rr})
    con = pd.DataFrame({S.I: pair_i, S.J: pair_j, S.X: cp[:, 0], S.Y: cp[:, 1],
                        S.KIND: S.KIND_DISK})
    fab = pd.DataFrame({S.ID: disks[S.ID], S.PXX: P[:, 0], S.PXY: P[:, 1], S.PYY: P[:, 2],
                        S.AREA: 400.0, S.REGIME: S.HYPERBOLIC})
    p0 = 0.5 * (q[0] + q[1])                          # inside grain 1, on the orbit
    ld = pd.DataFrame([{S.LOAD: 0, S.X: p0[0], S.Y: p0[1], S.FX: dirs[0][0],
                        S.FY: dirs[0][1], INWARD_X: dirs[0][0], INWARD_Y: dirs[0][1]}])
    cur, per_load = trace(disks, con, fab, ld, return_loads=True)
    info = per_load[0]
    assert info["start_disk"] == 1
    on = S.BRANCH_PLUS if abs(tp[1] @ dirs[0]) > 0.999 else S.BRANCH_MINUS
    name = "plus" if on == S.BRANCH_PLUS else "minus"
    assert info[f"stop_{name}"] == "cycle"
    ray = cur[cur[S.BRANCH] == on].sort_values(S.STEP)
    # start, then q_1 (grain 2), q_2, q_3, q_4, q_0 (grain 1), q_1 (grain 2) again
    assert ray[S.DISK].tolist() == [1, 2, 3, 4, 0, 1, 2]
    expect = np.vstack([p0, q[1], q[2], q[3], q[4], q[0], q[1]])
    assert np.allclose(ray[[S.X, S.Y]].to_numpy(), expect, rtol=0, atol=1e-9)


def test_load_a_micro_radian_outside_the_wedge_is_tension():
    # exact split: a load 1e-6 rad past the "+" ray has A- = -sin(1e-6) / sin(60 deg)
    # ~ -1.2e-6 of |F|: tension (only a load on the ray itself, to round-off, is not)
    t1 = np.array([np.sin(np.radians(30)), np.cos(np.radians(30))])
    t2 = np.array([-t1[0], t1[1]])
    for delta, tens in ((1e-6, True), (-1e-6, False)):
        a = np.radians(30) + delta
        f = np.array([np.sin(a), np.cos(a)])
        ap, am, tension = split_load(f, t1, t2)
        assert tension is tens
        assert am == pytest.approx(-np.sin(delta) / np.sin(np.radians(60)), rel=1e-6)
        assert np.allclose(ap * t1 + am * t2, f, rtol=0, atol=1e-15)


def test_field_mode_locates_the_elliptic_edge_by_bisection():
    # the smoothed field of a packing whose lower half is elliptic turns elliptic along
    # the ray; with elliptic="stop" the last row is the crossing, located by bisection on
    # the last straight step: 20 halvings of h = 0.25 d put it within 2^-20 h ~ 1e-6 h past
    # the hyperbolic side. Checked on the field the tracer samples (bilinear).
    from photoelastic.theory.field import sample_field, smoothed_field

    disks, con = square_packing(24)
    fab = uniform_fabric(disks)
    low = (disks[S.Y] > 230).to_numpy()
    fab.loc[low, [S.PXX, S.PXY, S.PYY, S.REGIME]] = [1.0, 0.0, 1.0, S.ELLIPTIC]
    loads = resolve_loads([{"x": 230.0, "y": -10.0, "along": "inward"}], disks, con)
    cur, per_load = trace(disks, con, fab, loads, field="smooth", elliptic="stop", smooth_width=1.0,
                          return_loads=True)
    f = smoothed_field(disks, fab, width=1.0)
    h = 0.25 * 20.0

    def hyperbolic(p):
        pxx, pxy, pyy, _ = sample_field(f, p[0], p[1])
        return bool(directions(pxx, pxy, pyy)[2])

    for b, name in ((S.BRANCH_PLUS, "plus"), (S.BRANCH_MINUS, "minus")):
        assert per_load[0][f"stop_{name}"] == "elliptic"
        c = cur[cur[S.BRANCH] == b].sort_values(S.STEP)
        pts = c[[S.X, S.Y]].to_numpy()
        assert c[S.REGIME].iloc[-1] == S.ELLIPTIC and c[S.REGIME].iloc[-2] == S.HYPERBOLIC
        step = pts[-1] - pts[-2]
        u = step / np.hypot(*step)
        assert 0 < np.hypot(*step) <= h * (1 + 1e-12)
        assert not hyperbolic(pts[-1])
        assert hyperbolic(pts[-1] - 3e-6 * h * u)  # 2^-20 h = 0.95e-6 h, and slack


def test_start_grain_must_lie_within_three_diameters():
    # the tracer starts from a hyperbolic grain within 3 mean diameters (centre distance)
    # of the load, else reports no direction: 2.9 d and 3.1 d above a top grain's centre
    disks, con = square_packing(12)
    fab = uniform_fabric(disks, rim=False)
    d = 20.0
    ld = pd.DataFrame([{S.LOAD: k, S.X: 110.0, S.Y: -dist * d, S.FX: 0.0, S.FY: 1.0,
                        INWARD_X: 0.0, INWARD_Y: 1.0} for k, dist in enumerate((2.9, 3.1))])
    cur, per_load = trace(disks, con, fab, ld, return_loads=True)
    near, far = per_load
    assert near["start_disk"] == 5 and near["split"] == "ok"
    assert far["start_disk"] == -1 and far["split"] == "no_direction"
    assert far["stop_plus"] == far["stop_minus"] == "no_direction"


def test_start_grain_is_searched_over_all_grains_within_three_diameters():
    # the grains within 2.7 d of the load are all 'boundary' (a free surface above a
    # network with gaps, as under bar-descent's bar): the 12 nearest (at
    # 0.71-2.55 d), so the search must reach the hyperbolic ones at 2.92 d, still < 3 d
    disks, con = square_packing(12)
    fab = uniform_fabric(disks, rim=False)
    d, p = 20.0, np.array([110.0, -10.0])
    dist = np.hypot(disks[S.X] - p[0], disks[S.Y] - p[1])
    fab.loc[dist < 2.7 * d, S.REGIME] = S.BOUNDARY
    assert (dist < 2.7 * d).sum() == 12
    ld = pd.DataFrame([{S.LOAD: 0, S.X: p[0], S.Y: p[1], S.FX: 0.0, S.FY: 1.0,
                        INWARD_X: 0.0, INWARD_Y: 1.0}])
    _, (meta,) = trace(disks, con, fab, ld, return_loads=True)
    g = meta["start_disk"]
    assert g >= 0 and meta["split"] == "ok"
    assert fab.loc[g, S.REGIME] == S.HYPERBOLIC and 2.7 * d <= dist[g] <= 3 * d
    # the least-power order still picks the nearest such grain
    hyp = (fab[S.REGIME] == S.HYPERBOLIC) & (disks[S.Y] > p[1])
    assert dist[g] == pytest.approx(dist[hyp].min())


def test_inward_normal_takes_the_nearest_of_two_walls_at_a_corner():
    # corner of the walls x = -10 (left) and y = -10 (top), both within one diameter of
    # the point: the nearer wall's inward normal, exactly
    xy = np.array([(20.0 * i, 20.0 * j) for j in range(4) for i in range(8)])
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: 10.0})
    walls = box_walls(left=-10.0, top=-10.0)
    assert tuple(inward_normal(-7.0, -2.0, disks, walls=walls)) == (1.0, 0.0)  # 3 vs 8 px
    assert tuple(inward_normal(-2.0, -7.0, disks, walls=walls)) == (0.0, 1.0)  # 8 vs 3 px


def test_inward_normal_is_local_on_an_elongated_packing():
    # a 40 x 4 square packing (800 x 80 px), a load on its top edge at x = 100, far from
    # the packing's centre (390, 30): the grains within 3 d = 60 px are symmetric about
    # x = 100, so the normal is straight down to round-off, not towards the centroid
    xy = np.array([(20.0 * i, 20.0 * j) for j in range(4) for i in range(40)])
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: 10.0})
    n = inward_normal(100.0, -10.0, disks)
    assert n == pytest.approx((0.0, 1.0), abs=1e-12)
    # near the corner the local centroid of the grains within 60 px decides
    p = np.array([10.0, -10.0])
    near = xy[np.hypot(*(xy - p).T) <= 60.0]
    v = near.mean(axis=0) - p
    assert inward_normal(*p, disks) == pytest.approx(v / np.hypot(*v), abs=1e-12)


def test_ray_stops_at_a_hole_wider_than_half_a_diameter():
    # a 16 x 16 square packing with grains (100, 60) and (120, 60) removed: a hole inside
    # the contact network (a bounded face), crossed by the "+" ray from (150, -10) along
    # a 24.8 px chord (< the 2 d void reach) whose middle is 12.1 px = 0.60 d from every
    # grain surface (> 0.5 d: the documented test for a void too wide to be in the
    # packing): stop "outside", the last row the exit point from the last grain
    disks, con = square_packing(16)
    xy0 = disks[[S.X, S.Y]].to_numpy()
    keep = ~((xy0[:, 1] == 60.0) & np.isin(xy0[:, 0], [100.0, 120.0]))
    d2 = disks[keep].reset_index(drop=True)
    c2 = con[keep[con[S.I]] & keep[con[S.J]]].reset_index(drop=True)
    fab = uniform_fabric(d2)
    p0 = np.array([150.0, -10.0])
    ld = pd.DataFrame([{S.LOAD: 0, S.X: p0[0], S.Y: p0[1], S.FX: 0.0, S.FY: 1.0,
                        INWARD_X: 0.0, INWARD_Y: 1.0}])
    cur, per_load = trace(d2, c2, fab, ld, return_loads=True)
    assert per_load[0]["stop_plus"] == "outside"
    c = cur[cur[S.BRANCH] == S.BRANCH_PLUS].sort_values(S.STEP)
    last = c[[S.X, S.Y]].to_numpy()[-1]
    assert c[FLAG].iloc[-1] == "outside" and c[S.DISK].iloc[-1] == -1
    u = np.array([-0.5, np.sqrt(3) / 2])               # the ray: 30 deg from the vertical
    assert ray_offsets(c, p0, u).max() < 1e-9
    xy, r = d2[[S.X, S.Y]].to_numpy(), d2[S.R].to_numpy()
    # the exit point lies on the rim of grain (120, 40), the last grain before the hole
    assert np.hypot(*(last - [120.0, 40.0])) == pytest.approx(10.0, abs=1e-9)
    # independent geometry of the void ahead: its chord and the gap at its middle
    t, _ = _first_entry(last + 1e-9 * u, u, xy, r, np.arange(len(xy)))
    mid = last + 0.5 * t * u
    gap = float(np.min(np.hypot(*(xy - mid).T) - r))
    assert t < 2 * 20.0 and 0.55 * 20.0 < gap < 0.65 * 20.0
