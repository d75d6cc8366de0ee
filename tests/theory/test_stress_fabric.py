"""Numerical-stability stress cases for network, fabric, field, directions and the tracer.

Degenerate inputs must give sane outputs from every stage (empty tables with the right
columns; NaN only where a regime or reason column explains it) and no exception or
numpy warning (pytest runs with warnings as errors). Targeted cases: tiny and huge length
scales, collinear and coincident points, duplicate disks, grains with 1 or 2 contacts,
disconnected networks, rings of 3 to 20 sides, det P -> 0 from both sides, p_xx -> 0,
nearly parallel characteristics, and the tracer near elliptic grains, boundaries and
walls, checked against an independent brute-force ray marcher.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import Delaunay

from photoelastic import schema as S
from photoelastic.detect.walls import Wall, box_walls
from photoelastic.theory.eigenform import directions, split_load
from photoelastic.theory.fabric import classify, fabric_tensors, phase_map
from photoelastic.theory.field import smoothed_field
from photoelastic.theory.loads import resolve_loads
from photoelastic.theory.network import build_network
from photoelastic.theory.tracer import A_MINUS, A_PLUS, FLAG, TENSION, trace
from tests.helpers.planar import contact_points

FABRIC_COLUMNS = [S.ID, S.PXX, S.PXY, S.PYY, S.AREA, S.REGIME, S.DET, S.NLOOPS]
CURVE_COLUMNS = [S.LOAD, S.BRANCH, S.STEP, S.X, S.Y, S.DISK, S.REGIME, FLAG]
LOAD_COLUMNS = [S.LOAD, S.X, S.Y, S.FX, S.FY, S.DISK, S.INWARD_X, S.INWARD_Y, S.SOURCE]
STOPS = {"max_steps", "outside", "wall", "boundary", "elliptic", "no_direction", "cycle",
         "trapped"}


# --- builders --------------------------------------------------------------------------
def frames(xy, r, pairs, *, points=True):
    """Disks and disk-disk contacts (contact points on the line of centres)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(r, float), (len(xy),)).copy()
    pairs = np.asarray(pairs, int).reshape(-1, 2)
    disks = pd.DataFrame({S.ID: np.arange(len(xy)), S.X: xy[:, 0], S.Y: xy[:, 1], S.R: r})
    con = pd.DataFrame({S.I: pairs[:, 0], S.J: pairs[:, 1]})
    if points:
        c = (contact_points(xy[pairs[:, 0]], r[pairs[:, 0]], xy[pairs[:, 1]], r[pairs[:, 1]])
             if len(pairs) else np.zeros((0, 2)))
        con[S.X], con[S.Y] = c[:, 0], c[:, 1]
    con[S.KIND] = S.KIND_DISK
    return disks, con


def ring(n, r=10.0):
    """n touching disks on a circle: one loop of n sides."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    R = r / np.sin(np.pi / n)
    return frames(np.column_stack([R * np.cos(a), R * np.sin(a)]), r,
                  [[k, (k + 1) % n] for k in range(n)])


def planar(n=150, drop=0.3, seed=0, r=10.0, jitter=1.5):
    """Jittered triangular lattice with a fraction of the Delaunay edges dropped."""
    g = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    ij = np.array([(i, j) for j in range(side) for i in range(side)], float)[:n]
    xy = 2 * r * np.column_stack([ij[:, 0] + 0.5 * (ij[:, 1] % 2), ij[:, 1] * np.sqrt(3) / 2])
    xy += g.normal(0, jitter, xy.shape)
    tri = Delaunay(xy)
    e = np.unique(np.sort(np.vstack([tri.simplices[:, [0, 1]], tri.simplices[:, [1, 2]],
                                     tri.simplices[:, [0, 2]]]), axis=1), axis=0)
    e = e[g.random(len(e)) >= drop]
    return frames(xy, r, e)


TRI3 = [[0, 0], [20, 0], [10, 10 * math.sqrt(3)]]
TRI3_E = [[0, 1], [1, 2], [0, 2]]
NO_EDGES = np.zeros((0, 2), int)

DEGENERATE = {
    "empty": lambda: frames(np.zeros((0, 2)), 10.0, NO_EDGES),
    "one disk": lambda: frames([[0, 0]], 10.0, NO_EDGES),
    "no contacts": lambda: frames([[0, 0], [20, 0], [40, 0]], 10.0, NO_EDGES),
    "one contact": lambda: frames([[0, 0], [20, 0]], 10.0, [[0, 1]]),
    "chain": lambda: frames([[0, 0], [20, 0], [40, 0], [60, 0]], 10.0, [[0, 1], [1, 2], [2, 3]]),
    "collinear loop": lambda: frames([[0, 0], [20, 0], [40, 0]], 10.0, [[0, 1], [1, 2], [0, 2]]),
    "triangle": lambda: frames(TRI3, 10.0, TRI3_E),
    "no contact points": lambda: frames(TRI3, 10.0, TRI3_E, points=False),
    "coincident centres": lambda: frames([[0, 0], [0, 0], [10, 17.32]], 10.0, TRI3_E),
    "duplicate disk": lambda: frames(TRI3 + [[0, 0]], 10.0, TRI3_E + [[3, 1], [3, 2]]),
    "self and repeated contacts": lambda: frames(TRI3, 10.0, TRI3_E + [[1, 0], [2, 2], [0, 1]]),
    "coincident contact points": lambda: _coincident_points(),
    "disconnected": lambda: frames(TRI3 + [[x + 500, y] for x, y in TRI3], 10.0,
                                   TRI3_E + [[a + 3, b + 3] for a, b in TRI3_E]),
    "far apart clusters": lambda: frames(TRI3 + [[x + 1e6, y + 1e6] for x, y in TRI3], 10.0,
                                         TRI3_E + [[a + 3, b + 3] for a, b in TRI3_E]),
    "walls only": lambda: (frames(TRI3, 10.0, NO_EDGES)[0],
                           pd.DataFrame({S.I: [0, 1, 2], S.J: [-1, -1, -1], S.X: [0, 20, 10.0],
                                         S.Y: [-10, -10, 7.0], S.KIND: S.KIND_WALL})),
    **{f"ring {n}": (lambda n=n: ring(n)) for n in (3, 4, 5, 8, 13, 20)},
    "tiny 1e-6 px": lambda: _scaled(planar(40), 1e-6),
    "huge 1e6 px": lambda: _scaled(planar(40), 1e6),
}


def _coincident_points():
    disks, con = frames(TRI3 + [[30, 17.32]], 10.0, TRI3_E + [[1, 3], [2, 3]])
    con[[S.X, S.Y]] = 10.0  # every contact point on one spot: zero-area loops
    return disks, con


def _scaled(fr, s):
    disks, con = (t.copy() for t in fr)
    for t in (disks, con):
        t[S.X] *= s
        t[S.Y] *= s
    disks[S.R] *= s
    return disks, con


def run_all(disks, con, *, walls=None, field="grain", loads_cfg=None):
    """Every public stage on one frame; returns their outputs."""
    net = build_network(disks, con, walls=walls)
    fab = fabric_tensors(disks, con, walls=walls, network=net)
    summary = phase_map(fab, disks, con)
    sm = smoothed_field(disks, fab, width=1.0)
    if loads_cfg is None:
        top = float(disks[S.Y].min() - disks[S.R].max() * 1.2) if len(disks) else 0.0
        xm = float(disks[S.X].median()) if len(disks) else 0.0
        loads_cfg = [{"x": xm, "y": top, "along": "inward"}, {"x": xm, "y": top, "fx": 0.3,
                                                             "fy": 1.0}]
    loads = resolve_loads(loads_cfg, disks, con, walls=walls)
    cur, per_load = trace(disks, con, fab, loads, walls=walls, network=net, field=field,
                          return_loads=True)
    return net, fab, summary, sm, loads, cur, per_load


def check_sane(disks, fab, summary, sm, loads, cur, per_load):
    """Column contracts, and every NaN explained by a regime or reason."""
    assert list(fab.columns) == FABRIC_COLUMNS and len(fab) == len(disks)
    assert set(fab[S.REGIME]) <= set(S.REGIMES)
    P = fab[[S.PXX, S.PXY, S.PYY, S.AREA, S.DET]].to_numpy(float)
    dead = (fab[S.REGIME] == S.RATTLER).to_numpy()
    # NaN P, area and det are exactly the rattlers (pruned grains); the rest is finite.
    assert np.isnan(P[dead]).all() and np.isfinite(P[~dead]).all()
    for k, v in summary.items():
        if isinstance(v, float) and math.isnan(v):
            reason = {"frac_hyperbolic": "n_classified", "frac_elliptic": "n_classified",
                      "frac_degenerate": "n_classified", "z_mean": "n_network",
                      "dz": "n_network"}[k]
            assert summary[reason] == 0, k
    # The field is NaN exactly where the kernel holds too little weight.
    w = sm["weight"]
    undefined = w < 0.5
    for k in ("pxx", "pxy", "pyy"):
        assert sm[k].shape == w.shape
        assert np.isnan(sm[k][undefined]).all() and np.isfinite(sm[k][~undefined]).all()
    assert np.isfinite(sm["coherence"]).all()
    assert list(loads.columns) == LOAD_COLUMNS
    assert np.isfinite(loads[[S.X, S.Y, S.FX, S.FY, S.INWARD_X, S.INWARD_Y]].to_numpy()).all()
    assert list(cur.columns) == CURVE_COLUMNS
    assert np.isfinite(cur[[S.X, S.Y]].to_numpy(float)).all()
    info = per_load
    assert [d[S.LOAD] for d in info] == loads[S.LOAD].tolist()
    for d in info:
        assert d["stop_plus"] in STOPS and d["stop_minus"] in STOPS
        finite = math.isfinite(d[A_PLUS]) and math.isfinite(d[A_MINUS])
        assert finite == (d["split"] == "ok")
        assert math.isfinite(d["theta_deg"]) == (d["split"] != "no_direction")
    for _, c in cur.groupby([S.LOAD, S.BRANCH]):
        assert c[S.STEP].tolist() == list(range(len(c)))
        assert c[S.DISK].isin(list(disks[S.ID]) + [-1]).all()


@pytest.fixture
def small_field_cap(monkeypatch):
    """A small grid cap, so that the coarsening of huge fields is exercised quickly."""
    from photoelastic.theory import field as ff
    monkeypatch.setattr(ff, "MAX_CELLS", 100_000)
    return ff.MAX_CELLS


@pytest.mark.parametrize("field", ["grain", "smooth"])
@pytest.mark.parametrize("case", list(DEGENERATE))
def test_degenerate_inputs_give_sane_outputs(case, field, small_field_cap):
    disks, con = DEGENERATE[case]()
    out = run_all(disks, con, field=field)
    check_sane(disks, *out[1:])


def test_degenerate_expectations():
    # Pruning: 1-contact grains and chains are danglers, isolated ones rattlers.
    net = build_network(*DEGENERATE["chain"]())
    assert not net.active.any() and len(net.danglers) == 4 and len(net.rattlers) == 0
    assert len(build_network(*DEGENERATE["no contacts"]()).rattlers) == 3
    # A ring of n disks: one loop of n sides, every grain on the outside (boundary).
    for n in (3, 8, 20):
        net = build_network(*ring(n))
        loops = net.loops()
        assert len(loops) == 1 and len(loops[0]["nodes"]) == n
        assert net.boundary.all()
        # Regular n-gon of contact points at radius R cos(pi/n): its shoelace area.
        R = 10.0 / np.sin(np.pi / n) * np.cos(np.pi / n)
        assert loops[0]["area"] == pytest.approx(0.5 * n * R**2 * np.sin(2 * np.pi / n),
                                                 rel=1e-12)
    # Disconnected triangles: two unbounded faces, one loop each (Euler per component).
    net = build_network(*DEGENERATE["disconnected"]())
    assert int(net.face_bounded.sum()) == 2 and int((~net.face_bounded).sum()) == 2
    # A collinear "loop" (non-planar: contact 0-2 runs through disk 1) is flat: zero area,
    # and its grains all touch the outside, so none of their P counts as complete.
    disks, con = DEGENERATE["collinear loop"]()
    net = build_network(disks, con)
    assert np.abs(net.face_area).max() < 1e-12
    fab = fabric_tensors(disks, con)
    assert (fab[S.REGIME] == S.BOUNDARY).all() and np.abs(fab[S.AREA]).max() < 1e-12


def test_two_contact_interior_grain_is_hyperbolic_with_det_minus_area_squared():
    # A grain with exactly two contacts inside a packing sits between two loops; its
    # r^{lg} are opposite, so -det P^g = (A^g)^2 exactly (the pair term vanishes).
    disks, con = planar(120, drop=0.0, seed=4, jitter=0.5)
    fab0 = fabric_tensors(disks, con)
    net = build_network(disks, con)
    interior = np.flatnonzero(net.active & ~net.boundary & (net.degree >= 5))
    g = int(interior[len(interior) // 2])
    nb = net.neighbours(int(disks[S.ID][g]))
    keep = {int(nb[0]), int(nb[len(nb) // 2])}  # two roughly opposite neighbours
    i, j = con[S.I].to_numpy(), con[S.J].to_numpy()
    touches = (i == g) | (j == g)
    other = np.where(i == g, j, i)
    con2 = con[~touches | np.isin(other, list(keep))].reset_index(drop=True)
    fab = fabric_tensors(disks, con2)
    row = fab.iloc[g]
    assert int(row[S.NLOOPS]) == 2 and row[S.REGIME] == S.HYPERBOLIC
    assert fab0.iloc[g][S.REGIME] in S.REGIMES
    assert row[S.DET] == pytest.approx(-row[S.AREA] ** 2, rel=1e-9)


@pytest.mark.parametrize("hole", [1, 7])
def test_large_interior_loops(hole):
    # A triangular lattice with the central grain (or it and its 6 neighbours) removed:
    # a hexagonal (6 sides) or 12-sided hole, a bounded loop; the grains around it keep a
    # complete P, and their quadrons still tile the closed loops.
    xy = np.array([(20.0 * (i + 0.5 * (j % 2)), 20.0 * j * math.sqrt(3) / 2)
                   for j in range(11) for i in range(11)])
    c = xy[60]
    keep = np.argsort(np.hypot(*(xy - c).T))[hole:]
    xy = xy[np.sort(keep)]
    pairs = np.array([(a, b) for a in range(len(xy)) for b in range(a + 1, len(xy))
                      if abs(np.hypot(*(xy[a] - xy[b])) - 20.0) < 1e-6])
    disks, con = frames(xy, 10.0, pairs)
    net = build_network(disks, con)
    sides = {6: 6, 12: 12}[6 if hole == 1 else 12]
    big = np.flatnonzero(net.face_bounded & (net.face_size == sides))
    assert len(big) == 1
    rim = np.unique(net.he_dst[net.he_face == big[0]])
    fab = fabric_tensors(disks, con, network=net)
    assert not net.boundary[rim].any()
    assert fab[S.REGIME].iloc[rim].isin([S.HYPERBOLIC, S.ELLIPTIC, S.DEGENERATE]).all()
    # The quadrons tile the bounded loops, the big one included.
    assert fab[S.AREA].sum() == pytest.approx(net.face_quadron_area[net.face_bounded].sum(),
                                              rel=1e-12)
    # A ray through the hole's centre: straight across it when it fits in 2 d (hole of
    # one grain, 1 d wide), else it ends at the hole's rim (3 d wide).
    fab2 = fab.copy()
    inner = fab2[S.REGIME] != S.BOUNDARY
    fab2.loc[inner, [S.PXX, S.PXY, S.PYY, S.REGIME]] = [-1 / 3, 0.0, 1.0, S.HYPERBOLIC]
    y0 = float(xy[:, 1].min())
    x0 = float(c[0] - (c[1] - y0) * math.tan(math.radians(30)))
    loads = pd.DataFrame({S.LOAD: [0], S.X: [x0], S.Y: [y0], S.FX: [0.0], S.FY: [1.0]})
    cur, per_load = trace(disks, con, fab2, loads, return_loads=True)
    ray = next(g for _, g in cur.groupby(S.BRANCH) if g[S.X].iloc[-1] > x0)
    pts = ray[[S.X, S.Y]].to_numpy()
    dist = np.hypot(*(pts - c).T)
    if hole == 1:
        # Rows are events: the void row where the ray leaves the rim at 10 px from the
        # centre, then the entry into the grain across, 20 px further (through the centre).
        k = np.flatnonzero((ray[S.DISK].to_numpy() == -1) & (np.abs(dist - 10.0) < 1e-6))
        assert len(k) == 1 and ray[S.DISK].iloc[k[0] + 1] >= 0
        assert np.hypot(*(pts[k[0] + 1] - pts[k[0]])) == pytest.approx(20.0, abs=1e-6)
        assert pts[-1, 1] > c[1] + 40.0  # carried on past the hole
    else:
        info = per_load[0]
        name = "plus" if ray[S.BRANCH].iloc[0] == S.BRANCH_PLUS else "minus"
        assert info[f"stop_{name}"] == "outside" and dist[-1] == pytest.approx(30.0, abs=1e-6)


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1.0, 1e3, 1e6])
@pytest.mark.parametrize("field", ["grain", "smooth"])
def test_length_scale_equivariance(scale, field):
    # The whole chain is scale-free: P -> s^2 P, the same regimes, and the traced curves
    # scale exactly (same rows, same flags, positions to round-off relative to the size).
    base = planar(150, seed=2)
    ref = run_all(*base, field=field)
    big = _scaled(base, scale)
    out = run_all(*big, field=field)
    fa, fb = ref[1], out[1]
    assert (fa[S.REGIME] == fb[S.REGIME]).all()
    Pa = fa[[S.PXX, S.PXY, S.PYY]].to_numpy()
    Pb = fb[[S.PXX, S.PXY, S.PYY]].to_numpy() / scale**2
    ok = np.isfinite(Pa).all(axis=1)
    assert np.allclose(Pb[ok], Pa[ok], rtol=0, atol=1e-10 * np.abs(Pa[ok]).max())
    ca, cb = ref[5], out[5]
    assert len(ca) == len(cb) and (ca[FLAG] == cb[FLAG]).all() and (ca[S.DISK] == cb[S.DISK]).all()
    # Round-off: positions ~300 px, relative error of a few hundred operations ~1e-13.
    xa, xb = ca[[S.X, S.Y]].to_numpy(), cb[[S.X, S.Y]].to_numpy() / scale
    assert np.abs(xa - xb).max() < 1e-8
    assert len(ca) > 10


@pytest.mark.parametrize("field", ["grain", "smooth"])
def test_far_from_the_origin(field):
    # A packing 1e6 px from the origin traces the same curves (no cancellation of large
    # coordinates: the geometry is relative to grain centres). Float spacing at 1e6 is
    # 1e-10 px; 1e-6 px allows for its growth over ~100 events.
    base = planar(150, seed=2)
    ref = run_all(*base, field=field)
    moved = tuple(t.copy() for t in base)
    for t in moved:
        t[S.X] += 1e6
        t[S.Y] -= 1e6
    out = run_all(*moved, field=field)
    ca, cb = ref[5], out[5]
    assert len(ca) == len(cb) and (ca[FLAG] == cb[FLAG]).all()
    d = cb[[S.X, S.Y]].to_numpy() - (1e6, -1e6) - ca[[S.X, S.Y]].to_numpy()
    assert np.abs(d).max() < 1e-6


# --- directions and load split near singular P ---------------------------------------
@pytest.mark.parametrize("eps", [1e-2, 1e-8, 1e-16, 1e-100, 1e-300])
@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_det_to_zero_from_both_sides(eps, sign):
    # P = diag(1, sign * eps): hyperbolic with rays at +-atan(sqrt(eps)) for sign < 0,
    # elliptic (NaN rays, explained by hyperbolic = False) for sign > 0.
    tp, tm, hyp = directions(1.0, 0.0, sign * eps)
    assert bool(hyp) == (sign < 0)
    reg = classify(1.0, 0.0, sign * eps, 1.0, degenerate_tol=0.0)
    assert reg[()] == (S.HYPERBOLIC if sign < 0 else S.ELLIPTIC)
    if sign > 0:
        assert np.isnan(tp).all() and np.isnan(tm).all()
        return
    th = math.atan(math.sqrt(eps))
    assert math.atan2(tp[1], tp[0]) == pytest.approx(th, rel=1e-14, abs=0)
    assert math.atan2(tm[1], tm[0]) == pytest.approx(-th, rel=1e-14, abs=0)


@pytest.mark.parametrize("eps", [1e-4, 1e-8, 1e-12])
@pytest.mark.parametrize("phi", [0.3, 1.2, 2.5])
def test_rotated_nearly_singular_P(eps, phi):
    # Q diag(1, -eps) Q^T built in floats: the rays are at phi +- atan(sqrt(eps)) up to the
    # round-off of building P (~1e-16 absolute on an eigenvalue of size eps).
    c, s = math.cos(phi), math.sin(phi)
    pxx, pxy, pyy = c * c - eps * s * s, c * s * (1 + eps), s * s - eps * c * c
    tp, tm, hyp = directions(pxx, pxy, pyy)
    assert bool(hyp)
    half = 0.5 * math.atan2(abs(tp[0] * tm[1] - tp[1] * tm[0]), float(tp @ tm))
    # d(theta)/d(eps) = 1 / (2 sqrt(eps)): an eigenvalue error of 4e-16 moves theta by that.
    assert half == pytest.approx(math.atan(math.sqrt(eps)), abs=4e-16 / (2 * math.sqrt(eps)))
    bis = tp + tm
    assert abs(math.sin(math.atan2(bis[1], bis[0]) - phi)) < 1e-12


@pytest.mark.parametrize("pxx", [0.0, 1e-300, -1e-300, 1e-12, -1e-12, 1e-6, -1e-6])
@pytest.mark.parametrize("pxy, pyy", [(1.0, 0.5), (-1.0, 0.5), (0.2, -1.0), (-0.2, -1.0)])
def test_pxx_to_zero_from_both_sides_is_continuous(pxx, pxy, pyy):
    # The paper's form (p_xx, p_xy +- S) degenerates at p_xx = 0; the eigen-form must be
    # continuous there: the rays at p_xx = +-delta differ from those at 0 by O(delta).
    t0 = directions(0.0, pxy, pyy)
    t1 = directions(pxx, pxy, pyy)
    for a, b in ((t0[0], t1[0]), (t0[1], t1[1])):
        assert np.isfinite(b).all()
        assert np.hypot(*(a - b)) < 10 * abs(pxx) + 1e-15


@pytest.mark.parametrize("theta_deg", [30.0, 1.0, 1e-3, 1e-6])
def test_split_load_nearly_parallel_rays(theta_deg):
    # Rays at +-theta about x: F = A+ t+ + A- t- is recovered to round-off times the
    # condition number 1 / sin(2 theta); a load across the wedge is tension.
    th = math.radians(theta_deg)
    tp, tm = np.array([math.cos(th), math.sin(th)]), np.array([math.cos(th), -math.sin(th)])
    cond = 1.0 / math.sin(2 * th)
    for F in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.7, -0.2])):
        ap, am, tension = split_load(F, tp, tm)
        back = ap * tp + am * tm
        assert np.hypot(*(back - F)) < 1e-15 * cond * 10
        assert tension == (min(ap, am) < 0)
    assert split_load([0.0, 1.0], tp, tm)[2]  # across a thin wedge: tension
    assert split_load([1.0, 0.0], tp, tm)[0] == pytest.approx(0.5 / math.cos(th), rel=1e-12)
    # Exactly parallel rays: NaN, not tension (the trace reports split = "parallel").
    ap, am, tension = split_load([1.0, 0.0], tp, tp)
    assert math.isnan(ap) and math.isnan(am) and not tension


def test_nearly_parallel_characteristics_in_a_trace():
    # Uniform P with det -> 0-: the wedge closes; tracing still works and says why A is NaN.
    disks, con = planar(100, seed=1)
    out = []
    for eps in (1e-2, 1e-30):
        fab = fabric_tensors(disks, con)
        live = fab[S.REGIME] != S.RATTLER
        fab.loc[live, [S.PXX, S.PXY, S.PYY]] = [-eps, 0.0, 1.0]
        fab.loc[live & (fab[S.REGIME] != S.BOUNDARY), S.REGIME] = S.HYPERBOLIC
        loads = resolve_loads([{"x": 100.0, "y": -12.0, "along": "inward"}], disks, con)
        cur, per_load = trace(disks, con, fab, loads, return_loads=True)
        check_sane(disks, fab, phase_map(fab, disks, con), smoothed_field(disks, fab, width=1),
                   loads, cur, per_load)
        out.append(per_load[0])
    assert out[0]["split"] == "ok" and out[0]["theta_deg"] == pytest.approx(
        math.degrees(math.atan(0.1)), rel=1e-9)
    assert out[1]["split"] == "parallel" and math.isnan(out[1][A_PLUS])
    assert out[1]["theta_deg"] == pytest.approx(math.degrees(1e-15), rel=1e-6)


# --- the exact grain tracer ------------------------------------------------------------
def polydisperse(n=160, seed=0, overlap=True):
    """Random jammed-like packing: touching, overlapping and gapped disks of 2 sizes."""
    g = np.random.default_rng(seed)
    disks, con = planar(n, drop=0.0, seed=seed, jitter=2.0)
    r = g.choice([8.5, 11.0], len(disks))
    if overlap:
        r *= g.uniform(0.95, 1.08, len(disks))  # some pairs overlap, others have gaps
    disks[S.R] = r
    xy = disks[[S.X, S.Y]].to_numpy()
    i, j = con[S.I].to_numpy(), con[S.J].to_numpy()
    c = contact_points(xy[i], r[i], xy[j], r[j])
    con[S.X], con[S.Y] = c[:, 0], c[:, 1]
    return disks, con


def random_hyperbolic_fabric(disks, seed=0):
    """Random hyperbolic P per grain; no boundary grains (rays end at the walls)."""
    g = np.random.default_rng(seed)
    n = len(disks)
    ang = g.uniform(0, np.pi, n)
    lam1, lam2 = g.uniform(0.5, 2.0, n), -g.uniform(0.2, 2.0, n)
    c, s = np.cos(ang), np.sin(ang)
    return pd.DataFrame({S.ID: disks[S.ID], S.PXX: lam1 * c * c + lam2 * s * s,
                         S.PXY: (lam1 - lam2) * c * s, S.PYY: lam1 * s * s + lam2 * c * c,
                         S.AREA: 300.0, S.REGIME: S.HYPERBOLIC})


def reference_march(disks, fab, walls, p0, d0, h, n_max=20000, bisect=True):
    """Independent brute-force tracer: small steps, least-power cell of every point
    (all disks, vectorised), crossings located by bisection (or not), straight through
    voids, stop at a wall. Returns the (M, 2) polyline of its bend points."""
    xy = disks[[S.X, S.Y]].to_numpy()
    r = disks[S.R].to_numpy()
    P = fab[[S.PXX, S.PXY, S.PYY]].to_numpy()
    tp, tm, _ = directions(P[:, 0], P[:, 1], P[:, 2])

    def cell(p):
        pw = ((xy - p) ** 2).sum(axis=1) - r**2
        k = int(np.argmin(pw))
        return k if pw[k] <= 0 else -1

    def behind(p):
        return min(float(w.distance(*p)) for w in walls)

    p, d = np.asarray(p0, float), np.asarray(d0, float)
    g = cell(p)
    pts = [p.copy()]
    for _ in range(n_max):
        q = p + h * d
        if behind(q) < 0:
            a, b = behind(p), behind(q)
            pts.append(p + a / (a - b) * (q - p))
            break
        gq = cell(q)
        if gq != g and not bisect:
            if gq >= 0:
                a, b = float(d @ tp[gq]), float(d @ tm[gq])
                t = tp[gq] if abs(a) >= abs(b) else tm[gq]
                d = t if float(d @ t) >= 0 else -t
            pts.append(q.copy())
        elif gq != g:
            lo, hi = 0.0, 1.0
            for _ in range(60):  # the first point of the new cell, to round-off
                mid = 0.5 * (lo + hi)
                if cell(p + mid * h * d) == g:
                    lo = mid
                else:
                    hi = mid
            q = p + hi * h * d
            gq = cell(q)
            if gq >= 0:
                a, b = float(d @ tp[gq]), float(d @ tm[gq])
                t = tp[gq] if abs(a) >= abs(b) else tm[gq]
                d = t if float(d @ t) >= 0 else -t
            pts.append(q.copy())
        p, g = q, gq
    return np.array(pts)


def seg_dist(pts, poly):
    """Distance of each point to a polyline (M, 2)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum((ab**2).sum(axis=1), 1e-300)
    out = []
    for p in pts:
        t = np.clip(((p - a) * ab).sum(axis=1) / L2, 0, 1)
        out.append(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))
    return np.array(out)


def boxed(disks, pad=0.0):
    x, y, r = disks[S.X], disks[S.Y], disks[S.R]
    return box_walls(left=float((x - r).min() - pad), right=float((x + r).max() + pad),
                     top=float((y - r).min() - pad), bottom=float((y + r).max() + pad))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grain_tracer_matches_a_brute_force_marcher(seed):
    # The exact tracer bends on the power-cell boundaries; a brute-force marcher with
    # steps of 0.01 d and bisection must trace the same polyline. A gapless box keeps the
    # rays inside (they end at a wall).
    disks, con = polydisperse(seed=seed)
    fab = random_hyperbolic_fabric(disks, seed)
    walls = boxed(disks)
    g = np.random.default_rng(seed)
    xy = disks[[S.X, S.Y]].to_numpy()
    c = xy.mean(axis=0)
    for _ in range(3):
        p0 = c + g.normal(0, 20, 2)
        F = g.normal(size=2)
        loads = pd.DataFrame({S.LOAD: [0], S.X: [p0[0]], S.Y: [p0[1]], S.FX: [F[0]],
                              S.FY: [F[1]], S.INWARD_X: [F[0]], S.INWARD_Y: [F[1]]})
        cur, per_load = trace(disks, con, fab, loads, walls=walls, max_steps=2000,
                              return_loads=True)
        info = per_load[0]
        for b in (S.BRANCH_PLUS, S.BRANCH_MINUS):
            c_b = cur[cur[S.BRANCH] == b]
            poly = c_b[[S.X, S.Y]].to_numpy()
            d0 = poly[1] - poly[0]
            d0 /= np.hypot(*d0)
            h = 0.01 * 2.0 * float(disks[S.R].mean())
            # March as far as the exact ray went (it may end in a closed orbit at
            # max_steps), then compare both ways.
            stop = info[f"stop_{'plus' if b == '+' else 'minus'}"]
            slides = np.flatnonzero(c_b[FLAG].str.split("|").map(lambda f: "slide" in f))
            if len(slides):
                # The marcher cannot follow a slide along an interface (its bisection
                # stalls there: a zig-zag of vanishing step); compare up to it.
                poly = poly[:slides[0] + 1]
                stop = "slide"
            length = np.hypot(*np.diff(poly, axis=0).T).sum()
            assert stop in ("wall", "max_steps", "cycle", "slide")
            if stop == "cycle":  # the last entry repeats an earlier one exactly
                last = c_b.iloc[-1]
                same = (c_b[S.DISK] == last[S.DISK]) & np.isclose(c_b[S.X], last[S.X], 0, 1e-9) \
                    & np.isclose(c_b[S.Y], last[S.Y], 0, 1e-9)
                assert same.sum() >= 2
            n_max = int(length / h) + (50 if stop in ("wall", "slide") else -2)
            ref = reference_march(disks, fab, walls, poly[0], d0, h, n_max=n_max)
            # Bisection to round-off: the bends agree to ~1e-10 px even after 2000 bends.
            if stop != "slide":
                assert seg_dist(ref, poly).max() < 1e-8
            if stop in ("wall", "slide"):  # both reach the same end point
                assert seg_dist(poly, ref).max() < 1e-8


def rotated_P(axis_deg, half_deg=30.0):
    """P with characteristics at axis +- half (degrees, image coordinates)."""
    a = math.radians(axis_deg)
    c, s = math.cos(a), math.sin(a)
    l2 = -math.tan(math.radians(half_deg)) ** 2
    return c * c + l2 * s * s, (1 - l2) * c * s, s * s + l2 * c * c


def lens_pair(P_a, P_b):
    """Two overlapping grains, A at (-8, 0) and B at (8, 0), r = 10: their radical line is
    x = 0, the lens between them spans y in [-6, 6]."""
    disks, con = frames([[-8.0, 0.0], [8.0, 0.0]], 10.0, [[0, 1]])
    fab = pd.DataFrame({S.ID: [0, 1], S.PXX: [P_a[0], P_b[0]], S.PXY: [P_a[1], P_b[1]],
                        S.PYY: [P_a[2], P_b[2]], S.AREA: 100.0, S.REGIME: S.HYPERBOLIC})
    load = pd.DataFrame({S.LOAD: [0], S.X: [-4.0], S.Y: [-5.0], S.FX: [0.5],
                         S.FY: [math.sqrt(3) / 2], S.INWARD_X: [0.5],
                         S.INWARD_Y: [math.sqrt(3) / 2]})
    return disks, con, fab, load


def test_converging_characteristics_slide_along_the_interface():
    # A's rays at 0 and 60 deg, B's at 105 and 165 deg: a ray from A at 60 deg enters B,
    # whose aligned characteristic (105 deg) leads back into A, whose aligned one (60 deg)
    # leads into B again. The step tracer zig-zags across x = 0; its limit as the step
    # goes to 0 is a slide down the interface to the end of the lens, (0, 6).
    disks, con, fab, load = lens_pair(rotated_P(30.0), rotated_P(135.0))
    cur = trace(disks, con, fab, load)
    plus = cur[cur[S.BRANCH] == S.BRANCH_PLUS]
    assert list(plus[FLAG]) == ["start", "slide", "outside"]
    entry = -5.0 + 4.0 * math.sqrt(3)  # 60 deg from (-4, -5) to x = 0
    assert np.allclose(plus[[S.X, S.Y]].to_numpy()[1:], [[0.0, entry], [0.0, 6.0]],
                       rtol=0, atol=1e-12)
    # Brute force without bisection: a zig-zag within O(step) of the slide.
    worst = []
    for h in (0.4, 0.2, 0.1):
        ref = reference_march(disks, fab, [Wall(-1, 0.0, 40.0, 0.0, -1.0)],
                              np.array([-4.0, -5.0]), np.array([0.5, math.sqrt(3) / 2]), h,
                              n_max=int(14 / h), bisect=False)
        ref = ref[ref[:, 1] < 6.0 - h]
        worst.append(seg_dist(ref, plus[[S.X, S.Y]].to_numpy()).max())
    assert worst[0] < 0.4 and worst[1] < 0.6 * worst[0] and worst[2] < 0.6 * worst[1], worst


def test_characteristic_reflected_at_an_interface_goes_back():
    # A's rays at +-30 deg about the vertical: B's 105 deg ray leads back into A, where
    # the aligned characteristic is A's other one (120 deg): no cycle, the ray turns back.
    disks, con, fab, load = lens_pair(rotated_P(90.0), rotated_P(135.0))
    cur = trace(disks, con, fab, load)
    assert "slide" not in set(cur[FLAG])
    for _, plus in cur.groupby(S.BRANCH):  # the branch starting at 60 deg, towards B
        pts = plus[[S.X, S.Y]].to_numpy()
        if pts[1, 0] > pts[0, 0]:
            break
    assert list(plus[S.DISK])[:3] == [0, 1, 0]
    d = pts[3] - pts[2]
    assert math.degrees(math.atan2(d[1], d[0])) == pytest.approx(120.0, abs=1e-9)


@pytest.mark.parametrize("field", ["grain", "smooth"])
def test_step_halving_converges(field):
    # Grain mode does not depend on the step at all (exact bends); field mode's RK4
    # converges: the distance between successive refinements shrinks.
    disks, con = polydisperse(200, seed=5)
    x, y = disks[S.X].to_numpy(), disks[S.Y].to_numpy()
    # A smooth fabric: rays +-30 deg about an axis that turns slowly with x.
    ang = 0.5 * np.pi + 0.6 * np.sin(x / 80.0)
    c, s = np.cos(ang), np.sin(ang)
    lam1, lam2 = 1.0, -1 / 3
    fab = pd.DataFrame({S.ID: disks[S.ID], S.PXX: lam1 * c * c + lam2 * s * s,
                        S.PXY: (lam1 - lam2) * c * s, S.PYY: lam1 * s * s + lam2 * c * c,
                        S.AREA: 300.0, S.REGIME: S.HYPERBOLIC})
    walls = boxed(disks)
    loads = pd.DataFrame({S.LOAD: [0], S.X: [float(np.median(x))], S.Y: [float(y.min())],
                          S.FX: [0.0], S.FY: [1.0]})
    curves = [trace(disks, con, fab, loads, walls=walls, field=field, step=h, smooth_width=1.5,
                    max_steps=4000) for h in (0.4, 0.2, 0.1, 0.05)]
    if field == "grain":
        for c in curves[1:]:
            pd.testing.assert_frame_equal(c, curves[0])
        return
    dist = []
    for a, b, h in zip(curves[:-1], curves[1:], (0.4, 0.2, 0.1)):
        worst = 0.0
        for br in (S.BRANCH_PLUS, S.BRANCH_MINUS):
            pa = a[a[S.BRANCH] == br][[S.X, S.Y]].to_numpy()
            pb = b[b[S.BRANCH] == br][[S.X, S.Y]].to_numpy()
            assert len(pa) > 5
            # A ray ends at its first step outside, so its end is known to one step:
            # compare the common part, the last coarse step left out.
            sa, sb = arclen(pa), arclen(pb)
            common = sa <= min(sa[-1], sb[-1]) - h * 20.0
            assert sa[common][-1] > 150.0  # most of the ray (~230 px)
            worst = max(worst, seg_dist(pa[common], pb).max())
        dist.append(worst)
    # Measured 7e-4, 3e-4, 7e-5 px (ratios 0.43, 0.23): converging faster than first order
    # (the event location by bisection, not RK4's own error, sets the rate), well below a pixel.
    assert dist[1] < 0.5 * dist[0] and dist[2] < 0.3 * dist[1], dist
    assert dist[-1] < 1e-3


def arclen(p):
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


def test_uniform_P_rays_are_exact_in_both_modes_at_any_step():
    disks, con = polydisperse(160, seed=3)
    fab = random_hyperbolic_fabric(disks)
    fab[[S.PXX, S.PXY, S.PYY]] = [-1 / 3, 0.0, 1.0]
    walls = boxed(disks)
    x0, y0 = float(disks[S.X].median()), float(disks[S.Y].min())
    loads = pd.DataFrame({S.LOAD: [0], S.X: [x0], S.Y: [y0], S.FX: [0.0], S.FY: [1.0]})
    for field in ("grain", "smooth"):
        for h in (0.5, 0.25, 0.1):
            cur = trace(disks, con, fab, loads, walls=walls, field=field, step=h,
                        smooth_width=1.0)
            for br in (S.BRANCH_PLUS, S.BRANCH_MINUS):
                pts = cur[cur[S.BRANCH] == br][[S.X, S.Y]].to_numpy()
                t = pts[-1] - pts[0]
                t /= np.hypot(*t)
                off = np.abs((pts - pts[0]) @ np.array([-t[1], t[0]]))
                assert off.max() < 1e-9 and abs(abs(t[0]) - 0.5) < 1e-9 and t[1] > 0


# --- tracer near elliptic grains, boundaries and walls ---------------------------------
@pytest.mark.parametrize("policy", ["straight", "stop"])
def test_tracer_through_an_elliptic_cluster(policy):
    disks, con = polydisperse(200, seed=7)
    fab = random_hyperbolic_fabric(disks, 7)
    fab[[S.PXX, S.PXY, S.PYY]] = [-1 / 3, 0.0, 1.0]
    xy = disks[[S.X, S.Y]].to_numpy()
    centre = xy.mean(axis=0)
    blob = np.hypot(*(xy - centre).T) < 45.0
    fab.loc[blob, [S.PXX, S.PXY, S.PYY, S.REGIME]] = [1.0, 0.2, 1.0, S.ELLIPTIC]
    walls = boxed(disks)
    loads = pd.DataFrame({S.LOAD: [0], S.X: [centre[0] - 60 * 0.5], S.Y: [centre[1] - 60],
                          S.FX: [0.0], S.FY: [1.0]})
    cur, per_load = trace(disks, con, fab, loads, walls=walls, elliptic=policy, return_loads=True)
    info = per_load[0]
    ids = set(disks[S.ID][blob])
    crossed = info["elliptic_plus"] + info["elliptic_minus"]
    assert crossed and set(crossed) <= ids
    ell = cur[cur[S.REGIME] == S.ELLIPTIC]
    assert (ell[FLAG] == "elliptic").all() and set(ell[S.DISK]) <= ids
    if policy == "stop":
        assert "elliptic" in (info["stop_plus"], info["stop_minus"])
        for br, name in ((S.BRANCH_PLUS, "plus"), (S.BRANCH_MINUS, "minus")):
            c = cur[cur[S.BRANCH] == br]
            if info[f"stop_{name}"] == "elliptic":
                assert c[S.REGIME].iloc[-1] == S.ELLIPTIC
                assert (c[S.REGIME].iloc[:-1] != S.ELLIPTIC).all()
    else:
        assert {info["stop_plus"], info["stop_minus"]} <= {"wall", "outside"}


@pytest.mark.parametrize("where", ["grazing the rim", "on a grain surface", "inside a grain",
                                   "in a box corner", "behind a wall", "on a contact point"])
def test_tracer_at_awkward_load_points(where):
    disks, con = polydisperse(160, seed=9)
    walls = boxed(disks)
    fab = fabric_tensors(disks, con, walls=walls)
    xy, r = disks[[S.X, S.Y]].to_numpy(), disks[S.R].to_numpy()
    top = int(np.argmin(xy[:, 1]))
    pts = {"grazing the rim": (xy[:, 0].min() - r.max(), xy[:, 1].mean()),
           "on a grain surface": (xy[top, 0], xy[top, 1] - r[top]),
           "inside a grain": tuple(xy[len(xy) // 2]),
           "in a box corner": (walls[0].x0, walls[2].y0),
           "behind a wall": (walls[0].x0 - 5.0, xy[:, 1].mean()),
           "on a contact point": tuple(con[[S.X, S.Y]].to_numpy()[len(con) // 2])}
    x, y = pts[where]
    loads = resolve_loads([{"x": float(x), "y": float(y), "along": "inward"},
                           {"x": float(x), "y": float(y), "fx": 1.0, "fy": 1.0}],
                          disks, con, walls=walls)
    for field in ("grain", "smooth"):
        cur, per_load = trace(disks, con, fab, loads, walls=walls, field=field,
                              return_loads=True)
        check_sane(disks, fab, phase_map(fab, disks, con), smoothed_field(disks, fab, width=1),
                   loads, cur, per_load)
        # A ray never crosses a wall outwards (a load behind a wall may come in).
        for _, c in cur.groupby([S.LOAD, S.BRANCH]):
            for w in walls:
                a = w.distance(c[S.X].to_numpy(), c[S.Y].to_numpy())
                assert not np.any((a[:-1] >= 0) & (a[1:] < -1e-9))
                assert np.all(np.diff(a)[a[:-1] < 0] >= 0)  # behind it: only coming in


def test_ray_leaves_an_open_packing_at_its_rim():
    # No walls: a ray ends where it leaves the last grain, flagged outside.
    disks, con = polydisperse(160, seed=11)
    fab = random_hyperbolic_fabric(disks, 11)
    fab[[S.PXX, S.PXY, S.PYY]] = [-1 / 3, 0.0, 1.0]
    x0, y0 = float(disks[S.X].median()), float(disks[S.Y].min())
    loads = pd.DataFrame({S.LOAD: [0], S.X: [x0], S.Y: [y0], S.FX: [0.0], S.FY: [1.0]})
    cur, per_load = trace(disks, con, fab, loads, return_loads=True)
    info = per_load[0]
    xy, r = disks[[S.X, S.Y]].to_numpy(), disks[S.R].to_numpy()
    for br, name in ((S.BRANCH_PLUS, "plus"), (S.BRANCH_MINUS, "minus")):
        last = cur[cur[S.BRANCH] == br].iloc[-1]
        assert info[f"stop_{name}"] == "outside" and last[FLAG] == "outside"
        # The end point lies on a grain's circle (the exit point), to round-off.
        gap = np.hypot(xy[:, 0] - last[S.X], xy[:, 1] - last[S.Y]) - r
        assert np.abs(gap).min() < 1e-9


def test_invalid_options_raise_value_errors_naming_them():
    disks, con = planar(30)
    fab = fabric_tensors(disks, con)
    loads = resolve_loads([{"x": 30.0, "y": -12.0, "along": "inward"}], disks, con)
    for kw, name in (({"field": "x"}, "field"), ({"elliptic": "x"}, "elliptic"),
                     ({"step": 0.0}, "step"), ({"max_steps": -1}, "max_steps")):
        with pytest.raises(ValueError, match=name):
            trace(disks, con, fab, loads, **kw)
    with pytest.raises(ValueError, match="loads table lacks"):
        trace(disks, con, fab, loads.drop(columns=[S.FX]))
    with pytest.raises(ValueError, match="finite"):
        resolve_loads([{"x": float("nan"), "y": 0.0}], disks, con)
    with pytest.raises(ValueError, match="width"):
        smoothed_field(disks, fab, width=0.0)
    with pytest.raises(ValueError, match="grid_step"):
        smoothed_field(disks, fab, width=1.0, grid_step=-1.0)
    with pytest.raises(ValueError, match="degenerate_tol"):
        fabric_tensors(disks, con, degenerate_tol=2.0)
    with pytest.raises(ValueError, match="loop_centre"):
        fabric_tensors(disks, con, loop_centre="middle")
    bad = disks.copy()
    bad.loc[3, S.R] = 0.0  # a point is not a disk: invalid data, named
    with pytest.raises(ValueError, match="radii <= 0"):
        build_network(bad, con)


def test_load_at_the_centroid_and_on_an_empty_packing():
    disks, con = frames([[0, 0]], 10.0, NO_EDGES)
    fab = fabric_tensors(disks, con)
    # Inward is undefined at the centroid: that load is dropped; a vector load is kept
    # (its rays are oriented along the force).
    L = resolve_loads([{"x": 0.0, "y": 0.0, "along": "inward"},
                       {"x": 0.0, "y": 0.0, "fx": 0.0, "fy": 1.0}], disks, con)
    # rows are numbered 0..n-1; source names the [[loads]] entry each comes from
    assert L[S.LOAD].tolist() == [0] and L[S.SOURCE].tolist() == [1]
    cur, per_load = trace(disks, con, fab, L, return_loads=True)
    assert (cur[FLAG] == "no_direction").all() and per_load[0]["split"] == "no_direction"
    e, ec = frames(np.zeros((0, 2)), 10.0, NO_EDGES)
    L = resolve_loads([{"x": 0.0, "y": 0.0, "along": "inward"}], e, ec)
    assert list(L.columns) == LOAD_COLUMNS and len(L) == 0
    cur, per_load = trace(e, ec, fabric_tensors(e, ec), L, return_loads=True)
    assert list(cur.columns) == CURVE_COLUMNS and len(cur) == 0 and per_load == []


def test_far_apart_clusters_keep_the_field_grid_bounded(small_field_cap):
    disks, con = DEGENERATE["far apart clusters"]()
    fab = fabric_tensors(disks, con)
    sm = smoothed_field(disks, fab, width=1.0)
    # The grid is coarsened to the cap (instead of 4e10 cells); a kernel much narrower
    # than the coarse step holds too little weight, and P is NaN there, as the weight says.
    assert sm["pxx"].size <= small_field_cap and sm["step"] > 1000.0
    assert np.isfinite(sm["weight"]).all()
    assert np.isnan(sm["pxx"][sm["weight"] < 0.5]).all()
    huge = smoothed_field(*planar(40)[:1], fabric_tensors(*planar(40)), width=1e6)
    assert np.isfinite(huge["weight"]).all()


def test_tension_flag_is_consistent_with_the_split():
    disks, con = planar(100, seed=3)
    fab = fabric_tensors(disks, con)
    fab.loc[fab[S.REGIME] != S.RATTLER, [S.PXX, S.PXY, S.PYY]] = [-1 / 3, 0.0, 1.0]
    fab.loc[fab[S.REGIME].isin([S.ELLIPTIC, S.DEGENERATE]), S.REGIME] = S.HYPERBOLIC
    for ang in (0.0, 20.0, 29.9, 30.1, 60.0, 89.0):
        a = math.radians(ang)
        loads = pd.DataFrame({S.LOAD: [0], S.X: [90.0], S.Y: [-12.0], S.FX: [math.sin(a)],
                              S.FY: [math.cos(a)]})
        cur, per_load = trace(disks, con, fab, loads, return_loads=True)
        info = per_load[0]
        assert info[TENSION] == (ang > 30.0)
        assert info[A_PLUS] * 0 == 0 and info[A_MINUS] * 0 == 0
