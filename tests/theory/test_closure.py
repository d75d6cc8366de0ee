"""Love-Weber grain stresses and the closure residual adj(P):s (THEORY.md sections 2 and 7).

Exact identities to round-off (reference-point freedom, symmetry, diametric compression,
the [0, 1] normalisation), and the closure measured on exactly isostatic networks whose
forces are fixed by balance alone. ``python -m tests.theory.test_closure`` prints the
figures quoted in docs/fabric.md ("Grain stress and the closure relation").
"""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import null_space

from photoelastic import schema as S
from photoelastic.theory.closure import (
    CLOSURE,
    CLOSURE_NULL,
    STRESS_COLUMNS,
    _frob,
    closure_residual,
    closure_summary,
    grain_stress,
)
from photoelastic.theory.fabric import fabric_tensors
from synthetic_images.packings import equilibrium_matrix, force_balance, jammed

EPS = np.finfo(float).eps


# --- builders ---------------------------------------------------------------------------
def one_disk(x, y, r, points, forces):
    """A disk with forces on it, each as a wall-contact row (j = -1 - k) at its point."""
    points, forces = np.asarray(points, float), np.asarray(forces, float)
    disks = pd.DataFrame({S.ID: [7], S.X: [x], S.Y: [y], S.R: [r]})
    con = pd.DataFrame({S.I: 7, S.J: -1 - np.arange(len(points)), S.X: points[:, 0],
                        S.Y: points[:, 1], S.KIND: S.KIND_WALL, S.FX: forces[:, 0],
                        S.FY: forces[:, 1]})
    return disks, con


def balanced(points, raw, centre):
    """``raw`` forces (K, 2) made force- and torque-balanced: their projection on the null
    space of the 3 x 2K balance matrix."""
    d = np.asarray(points, float) - centre
    k = len(d)
    a = np.zeros((3, 2 * k))
    a[0, 0::2] = 1.0
    a[1, 1::2] = 1.0
    a[2, 0::2], a[2, 1::2] = -d[:, 1], d[:, 0]
    ns = null_space(a)
    return (ns @ (ns.T @ np.asarray(raw, float).ravel())).reshape(k, 2)


def tables(p, s, regime=S.HYPERBOLIC):
    """Fabric and stress tables for rows of P (pxx, pxy, pyy) and s (sxx, sxy, syy)."""
    p, s = np.atleast_2d(p), np.atleast_2d(s)
    ids = np.arange(len(p)) + 10
    fab = pd.DataFrame({S.ID: ids, S.PXX: p[:, 0], S.PXY: p[:, 1], S.PYY: p[:, 2],
                        S.AREA: 1.0, S.REGIME: regime})
    stress = pd.DataFrame({S.ID: ids, "sxx": s[:, 0], "sxy": s[:, 1], "syy": s[:, 2]})
    return fab, stress


def adj(p):
    """adj(P) as (xx, xy, yy) rows: [[pyy, -pxy], [-pxy, pxx]]."""
    p = np.atleast_2d(p)
    return np.column_stack([p[:, 2], -p[:, 1], p[:, 0]])


def inner(a, b):
    """Frobenius product of symmetric tensors given as (xx, xy, yy)."""
    return a[..., 0] * b[..., 0] + 2 * a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


@cache
def isostatic(seed: int, frictional: bool, n: int = 80, n_loads: int = 5):
    """An exactly isostatic network: the contacts of a frictionless jammed packing (rattlers
    dropped) thinned until the equilibrium matrix B (fx, fy[, torque] rows of every disk;
    normal[, tangential] force columns) is square and invertible, then forces solved from
    balance alone for ``n_loads`` point loads (unit force, random direction, at the rim
    point through the centre: no torque) on random disks; tensile forces are allowed.

    Thinning drops whole contacts, then (frictional) single tangential columns (a
    frictionless contact), whenever the self-stresses restricted to the dropped columns
    have full rank, which keeps B of full row rank; the self-stress basis is updated.
    Returns disks, contacts (fx, fy), walls, loads, cond(B) and the number of contacts
    left frictionless.
    """
    pk = jammed(n, friction=False, overlap=0.002, rng=seed)
    d, c = pk.disks, pk.contacts
    ci0, cj0 = c[S.I].to_numpy(), c[S.J].to_numpy()
    deg = np.bincount(ci0, minlength=len(d)) + np.bincount(cj0[cj0 >= 0], minlength=len(d))
    new = np.cumsum(deg > 0) - 1
    d = d[deg > 0].reset_index(drop=True)[[S.ID, S.X, S.Y, S.R]]
    d[S.ID] = np.arange(len(d))
    ci, cj = new[ci0], np.where(cj0 >= 0, new[np.maximum(cj0, 0)], cj0)
    nd, nc = len(d), len(ci)
    xy, r = d[[S.X, S.Y]].to_numpy(), d[S.R].to_numpy()
    pt = c[[S.X, S.Y]].to_numpy()
    arm_i = pt - xy[ci]
    arm_j = np.where((cj >= 0)[:, None], pt - xy[np.maximum(cj, 0)], 0.0)
    nv = -arm_i / np.hypot(arm_i[:, 0], arm_i[:, 1])[:, None]
    tv = np.column_stack([-nv[:, 1], nv[:, 0]])
    b = equilibrium_matrix(nd, ci, cj, [nv, tv] if frictional else [nv], arm_i, arm_j,
                           torque=frictional).toarray()
    ns = null_space(b)
    assert b.shape[1] - ns.shape[1] == b.shape[0], "the packing is not rigid to start with"
    g = np.random.default_rng(seed)
    cols = np.ones(b.shape[1], bool)
    row = np.arange(b.shape[1])          # row of each kept column in ns
    whole = [[k, nc + k] for k in range(nc)] if frictional else [[k] for k in range(nc)]
    for cand in (whole, [[nc + k] for k in range(nc)] if frictional else []):
        progress = True
        while ns.shape[1] and progress:
            progress = False
            for q in g.permutation(len(cand)):
                grp = cand[q]
                if not cols[grp].all() or len(grp) > ns.shape[1]:
                    continue
                sub = ns[row[grp]]
                if np.linalg.svd(sub, compute_uv=False).min() > 1e-6:
                    ns = (ns @ null_space(sub))
                    keep_rows = np.ones(len(ns), bool)
                    keep_rows[row[grp]] = False
                    ns = ns[keep_rows]
                    cols[grp] = False
                    row[cols] = np.arange(cols.sum())
                    progress = True
    assert cols.sum() == b.shape[0]
    bk = b[:, cols]
    k = g.choice(nd, n_loads, replace=False)
    ang = g.uniform(0.0, 2 * np.pi, n_loads)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    loads = pd.DataFrame({S.LOAD: np.arange(n_loads), S.X: xy[k, 0] - r[k] * u[:, 0],
                          S.Y: xy[k, 1] - r[k] * u[:, 1], S.FX: u[:, 0], S.FY: u[:, 1],
                          S.DISK: k})
    ext = np.zeros(b.shape[0])
    np.add.at(ext, k, u[:, 0])
    np.add.at(ext, nd + k, u[:, 1])
    x = np.zeros(b.shape[1])
    x[cols] = np.linalg.solve(bk, -ext)
    f = x[:nc, None] * nv + (x[nc:, None] * tv if frictional else 0.0)
    con = pd.DataFrame({S.I: ci, S.J: cj, S.X: pt[:, 0], S.Y: pt[:, 1],
                        S.KIND: c[S.KIND].to_numpy(), S.FX: f[:, 0], S.FY: f[:, 1]})
    n_frictionless = int((cols[:nc] & ~cols[nc:]).sum()) if frictional else 0
    con = con[cols[:nc]].reset_index(drop=True)
    return d, con, pk.walls, loads, float(np.linalg.cond(bk)), n_frictionless


@cache
def measured(seed: int, frictional: bool, n: int = 80):
    """Fabric, stress, closure (20 null draws) and per-grain contact counts of a network."""
    d, con, walls, loads, _, _ = isostatic(seed, frictional, n)
    fab = fabric_tensors(d, con, walls=walls)
    stress = grain_stress(d, con, area="quadron", fabric=fab, loads=loads)
    res = closure_residual(fab, stress, rng=seed, n_null=20)
    n_load = np.bincount(loads[S.DISK], minlength=len(d))
    return fab, stress, res, stress["n_forces"].to_numpy() - n_load, n_load


SEEDS = (1, 2)


# --- Love-Weber stress ----------------------------------------------------------------------
@given(st.integers(3, 7), st.integers(0, 2**32 - 1),
       st.tuples(st.floats(-300, 300), st.floats(-300, 300)))
def test_balanced_stress_is_symmetric_and_reference_free(k, seed, shift):
    g = np.random.default_rng(seed)
    centre, r = np.array([400.0, 250.0]), 25.0
    ang = g.uniform(0, 2 * np.pi, k)
    pts = centre + r * np.column_stack([np.cos(ang), np.sin(ang)])
    f = balanced(pts, g.normal(0.0, 1.0, (k, 2)), centre)
    disks, con = one_disk(*centre, r, pts, f)
    s0 = grain_stress(disks, con, area="disk")
    moved = disks.assign(x=disks[S.X] + shift[0], y=disks[S.Y] + shift[1])
    s1 = grain_stress(moved, con, area="disk")
    fmax = np.abs(f).max()
    # round-off of sum (x_c - rho) f_c: a few ulps of the largest term (|x_c - rho| <=
    # r + |shift| px) per contact, per area
    tol = 16 * k * EPS * fmax * (r + np.hypot(*shift) + np.abs(centre).max()) / (np.pi * r * r)
    for c in ("sxx", "sxy", "syy"):
        assert abs(s1[c][0] - s0[c][0]) <= tol
    assert s0["asym"][0] <= tol and s1["asym"][0] <= tol
    assert int(s0["n_forces"][0]) == k


@given(st.floats(0.1, 10.0), st.floats(-np.pi, np.pi))
def test_torque_imbalance_is_reported(f_t, phi):
    # two equal and opposite tangential forces: force balance, net torque 2 r f_t
    centre, r = np.array([100.0, 80.0]), 20.0
    n = np.array([np.cos(phi), np.sin(phi)])
    t = np.array([-n[1], n[0]])
    pts = [centre + r * n, centre - r * n]
    disks, con = one_disk(*centre, r, pts, [f_t * t, -f_t * t])
    s = grain_stress(disks, con, area="disk")
    a = np.pi * r * r
    assert s["asym"][0] == pytest.approx(2 * r * f_t / a, rel=1e-12)
    assert s["asym"][0] > 0


@given(st.floats(0.01, 100.0), st.floats(-np.pi, np.pi), st.floats(5.0, 60.0))
def test_diametric_compression_is_negative(force, phi, r):
    # forces F pointing into the grain at both ends of a diameter along n:
    # s = (1/A) sum (x_c - rho) (x) f_c = -(2 r F / A) n (x) n
    centre = np.array([321.0, 123.0])
    n = np.array([np.cos(phi), np.sin(phi)])
    disks, con = one_disk(*centre, r, [centre + r * n, centre - r * n],
                          [-force * n, force * n])
    s = grain_stress(disks, con, area="disk")
    a = np.pi * r * r
    want = -(2 * r * force / a) * np.array([n[0] ** 2, n[0] * n[1], n[1] ** 2])
    tol = 16 * EPS * force * (r + np.abs(centre).max()) / a  # force/px, round-off of x_c - rho
    got = s[["sxx", "sxy", "syy"]].to_numpy()[0]
    assert np.abs(got - want).max() <= tol
    assert got[0] + got[2] < 0   # compression negative


def test_disk_pair_between_walls_gets_opposite_forces_on_j():
    # wall -1 | disk 0 | disk 1 | wall -2 along x, squeezed by F: the row (0, 1) carries
    # the force on 0 by 1 (-F, 0); disk 1 gets (+F, 0) at the same point
    r, force = 10.0, 3.0
    disks = pd.DataFrame({S.ID: [0, 1], S.X: [10.0, 30.0], S.Y: [5.0, 5.0], S.R: [r, r]})
    con = pd.DataFrame({S.I: [0, 0, 1], S.J: [-1, 1, -2], S.X: [0.0, 20.0, 40.0],
                        S.Y: [5.0, 5.0, 5.0], S.KIND: ["wall", "disk", "wall"],
                        S.FX: [force, -force, -force], S.FY: [0.0, 0.0, 0.0]})
    s = grain_stress(disks, con, area="disk")
    assert list(s.columns) == list(STRESS_COLUMNS)
    assert s[S.ID].dtype == np.int64 and s["n_forces"].dtype == np.int64
    assert all(s[c].dtype == np.float64 for c in ("sxx", "sxy", "syy", "area", "asym"))
    want = -2 * r * force / (np.pi * r * r)
    np.testing.assert_allclose(s["sxx"], [want, want], rtol=1e-14)
    np.testing.assert_array_equal(s["sxy"], [0.0, 0.0])
    np.testing.assert_array_equal(s["n_forces"], [2, 2])


def test_quadron_area_from_fabric_by_id_and_loads_as_forces():
    r, force = 10.0, 2.0
    disks = pd.DataFrame({S.ID: [4, 9], S.X: [0.0, 50.0], S.Y: [0.0, 0.0], S.R: [r, r]})
    con = pd.DataFrame({S.I: [4, 9], S.J: [-1, -1], S.X: [0.0, 50.0], S.Y: [r, r],
                        S.FX: [0.0, 0.0], S.FY: [-force, -force]})
    # disk 9 is pressed from the top by a load instead of a second wall row
    con2 = pd.concat([con, pd.DataFrame({S.I: [4], S.J: [-2], S.X: [0.0], S.Y: [-r],
                                         S.FX: [0.0], S.FY: [force]})], ignore_index=True)
    loads = pd.DataFrame({S.LOAD: [0], S.X: [50.0], S.Y: [-r], S.FX: [0.0], S.FY: [force],
                          S.DISK: [9]})
    fabric = pd.DataFrame({S.ID: [9, 4], S.AREA: [300.0, 200.0]})  # other order than disks
    s = grain_stress(disks, con2, area="quadron", fabric=fabric, loads=loads)
    np.testing.assert_array_equal(s["area"], [200.0, 300.0])
    np.testing.assert_allclose(s["syy"], [-2 * r * force / 200.0, -2 * r * force / 300.0],
                               rtol=1e-14)
    np.testing.assert_array_equal(s["n_forces"], [2, 2])
    with pytest.raises(ValueError, match="fabric"):
        grain_stress(disks, con2)
    with pytest.raises(ValueError, match="area"):
        grain_stress(disks, con2, area="voronoi")


def test_grains_without_force_get_nan():
    disks = pd.DataFrame({S.ID: [0, 1, 2], S.X: [0.0, 20.0, 90.0], S.Y: 0.0, S.R: 10.0})
    con = pd.DataFrame({S.I: [0], S.J: [1], S.X: [10.0], S.Y: [0.0], S.FX: [np.nan],
                        S.FY: [np.nan]})
    s = grain_stress(disks, con, area="disk")
    assert s[["sxx", "sxy", "syy", "asym"]].isna().all().all()
    np.testing.assert_array_equal(s["n_forces"], [0, 0, 0])
    np.testing.assert_allclose(s["area"], np.pi * 100.0)
    s = grain_stress(disks, con.drop(columns=[S.FX, S.FY]), area="disk")
    assert s["sxx"].isna().all() and len(s) == 3
    with pytest.raises(ValueError, match="unknown disk"):
        grain_stress(disks, con.assign(j=5, fx=1.0, fy=0.0), area="disk")
    none = grain_stress(disks.iloc[:0], con.iloc[:0], area="disk")
    assert list(none.columns) == list(STRESS_COLUMNS) and none["n_forces"].dtype == np.int64
    fab = fabric_tensors(disks.iloc[:0], con.iloc[:0])
    res = closure_residual(fab, grain_stress(disks.iloc[:0], con.iloc[:0], fabric=fab))
    assert list(res.columns) == [S.ID, CLOSURE, CLOSURE_NULL] and res.empty


# --- the normalised residual ----------------------------------------------------------------
comp = st.floats(-1e3, 1e3, allow_subnormal=False)
tensor = st.tuples(comp, comp, comp).filter(lambda t: max(map(abs, t)) > 1e-3)


@given(tensor, tensor)
def test_residual_lies_in_unit_interval(p, s):
    fab, stress = tables(p, s)
    c = closure_residual(fab, stress)[CLOSURE][0]
    assert 0.0 <= c <= 1.0
    # |adj P|_F = |P|_F for symmetric 2x2 (the normalisation's premise), exactly
    assert _frob(*adj(p)[0]) == pytest.approx(_frob(*np.array(p, float)), rel=4 * EPS)


@given(tensor, st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(1e-3, 1e3))
def test_residual_zero_orthogonal_one_parallel(p, a, b, scale):
    u = adj(p)[0] / _frob(*adj(p)[0])
    # orthonormal basis of the complement of adj(P) (Frobenius product, weight 2 on xy)
    w = np.diag([1.0, np.sqrt(2), 1.0])
    q = np.linalg.qr(np.column_stack([w @ u, np.eye(3)]))[0]
    e1, e2 = np.linalg.solve(w, q[:, 1]), np.linalg.solve(w, q[:, 2])
    perp = scale * (a * e1 + b * e2)
    fab, stress = tables([p, p, p], [perp, scale * u, -scale * u])
    c = closure_residual(fab, stress)[CLOSURE].to_numpy()
    if _frob(*perp) > 1e-6 * scale:
        # a few ulps of products of unit tensors, relative to |s_perp| (hence the filter)
        assert c[0] <= 1e-12 * scale / _frob(*perp)
        assert abs(inner(adj(p)[0], perp)) <= 1e-12 * _frob(*np.array(p)) * scale
    np.testing.assert_allclose(c[1:], 1.0, atol=1e-14)


@given(tensor, tensor, st.floats(-np.pi, np.pi))
def test_residual_is_rotation_invariant(p, s, th):
    def rot(t):
        m = np.array([[t[0], t[1]], [t[1], t[2]]])
        q = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        m = q @ m @ q.T
        return (m[0, 0], 0.5 * (m[0, 1] + m[1, 0]), m[1, 1])

    fab, stress = tables([p, rot(p)], [s, rot(s)])
    c = closure_residual(fab, stress)[CLOSURE].to_numpy()
    # scale-free: ulps of unit tensors, and of the rotation's own round-off
    assert abs(c[0] - c[1]) <= 1e-12


def test_regimes_and_null_pool():
    p = [(1.0, 2.0, -1.0), (3.0, 0.5, -2.0), (1.0, 0.0, 1.0), (2.0, 1.0, 0.0),
         (1.0, 1.0, 1.0), (np.nan, np.nan, np.nan)]
    s = [(-1.0, 0.2, -3.0), (-2.0, -0.7, -0.5), (-1.0, 0.0, -1.5)] * 2
    fab, stress = tables(p, s)
    fab[S.REGIME] = [S.HYPERBOLIC, S.HYPERBOLIC, S.ELLIPTIC, S.BOUNDARY, S.DEGENERATE,
                     S.RATTLER]
    res = closure_residual(fab, stress, n_null=3)
    assert list(res.columns) == [S.ID, CLOSURE, CLOSURE_NULL]
    np.testing.assert_array_equal(np.isfinite(res[CLOSURE]), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(np.isfinite(res[CLOSURE_NULL]), [1, 1, 1, 0, 0, 0])
    # two grains with a defined P: each one's null is the other's P (4 equal draws)
    two = closure_residual(fab.iloc[:2], stress.iloc[:2], n_null=4).set_index(S.ID)
    swap = closure_residual(fab.iloc[:2].assign(id=[11, 10]), stress.iloc[:2]).set_index(S.ID)
    np.testing.assert_allclose(two[CLOSURE_NULL], swap[CLOSURE].reindex(two.index),
                               rtol=4 * EPS)
    one = closure_residual(fab.iloc[:1], stress.iloc[:1])
    assert np.isfinite(one[CLOSURE][0]) and np.isnan(one[CLOSURE_NULL][0])
    # a round-off stress is unloaded, not a direction
    tiny = stress.iloc[:3].copy()
    tiny.loc[1, ["sxx", "sxy", "syy"]] = [1e-17, -2e-17, 3e-18]
    res = closure_residual(fab.iloc[:3], tiny)
    np.testing.assert_array_equal(np.isfinite(res[CLOSURE]), [1, 0, 1])
    res0 = closure_residual(fab.iloc[:3], tiny, stress_tol=0.0)
    assert np.isfinite(res0[CLOSURE]).all()
    with pytest.raises(ValueError, match="n_null"):
        closure_residual(fab, stress, n_null=0)


def test_summary_is_json_safe():
    res = pd.DataFrame({S.ID: [1, 2, 3, 4], CLOSURE: [0.1, 0.4, np.nan, 0.2],
                        CLOSURE_NULL: [0.3, 0.2, 0.5, np.nan]})
    sm = closure_summary(res)
    assert sm["n_grains"] == 3
    assert sm["closure_median"] == pytest.approx(0.2) and sm["null_median"] == pytest.approx(0.3)
    assert sm["frac_below_null"] == pytest.approx(0.5)
    json.dumps(sm, allow_nan=False)
    empty = closure_summary(res.iloc[:0])
    assert empty["n_grains"] == 0 and empty["closure_median"] is None
    assert empty["frac_below_null"] is None
    json.dumps(empty, allow_nan=False)


# --- the isostatic networks ---------------------------------------------------------------------
@pytest.mark.parametrize("frictional", [True, False])
@pytest.mark.parametrize("seed", SEEDS)
def test_network_is_isostatic_and_balanced(seed, frictional):
    d, con, _, loads, cond, n_fl = isostatic(seed, frictional)
    # unknowns = equations (the builder checked B square and invertible): 2 per frictional
    # contact, 1 per frictionless one; 3 per disk frictional, 2 frictionless (z = 3, 4
    # counting wall contacts twice, as synthetic_images does)
    if frictional:
        assert 2 * len(con) - n_fl == 3 * len(d) and n_fl <= 4
    else:
        assert len(con) == 2 * len(d)
    assert cond < 1e7
    fb = force_balance(d, con, loads)
    scale = np.hypot(con[S.FX], con[S.FY]).max()
    # a backward-stable solve: residual ~ eps |B| |x| summed over a disk's <= 8 forces (N;
    # torque per px of radius)
    assert fb["force"].max() <= 64 * EPS * scale
    assert (fb["torque"].abs() / d[S.R]).max() <= 64 * EPS * scale
    _, stress, _, _, _ = measured(seed, frictional)
    live = stress["sxx"].notna()
    norm = np.hypot(np.hypot(stress["sxx"], stress["syy"]), np.sqrt(2) * stress["sxy"])[live]
    # torque balance: asym = |torque| / A, at that residual per area (largest s ~ r F / A)
    assert stress["asym"][live].max() <= 64 * EPS * norm.max()
    # and s does not depend on the reference point (disk areas, centres moved 7 px)
    s0 = grain_stress(d, con, area="disk", loads=loads)
    s1 = grain_stress(d.assign(x=d[S.X] + 7.0, y=d[S.Y] - 5.0), con, area="disk", loads=loads)
    big = np.nanmax(np.abs(s0[["sxx", "sxy", "syy"]].to_numpy()))
    # <= 8 forces per grain, each lever arm x_c - rho off by eps |x| px (relative to r)
    tol = 8 * EPS * big * np.abs(con[[S.X, S.Y]].to_numpy()).max() / d[S.R].min()
    for c in ("sxx", "sxy", "syy"):
        assert np.nanmax(np.abs(s1[c] - s0[c])) <= tol


@pytest.mark.parametrize("seed", SEEDS)
def test_two_contact_grains_close_exactly(seed):
    # An unloaded frictional grain with two contacts is a two-force member: f1 = -f2 along
    # r = x2 - x1, so s ~ r (x) r; its P = sym(r (x) q) with q = rho_l1 - rho_l2, and
    # r^T adj(P) r = tr(P) |r|^2 - r^T P r = 0 exactly. The identity, to round-off.
    d, con, _, _, cond, _ = isostatic(seed, True)
    _, _, res, deg, n_load = measured(seed, True)
    fm = np.hypot(con[S.FX], con[S.FY]).to_numpy()
    fg = np.zeros(len(d))
    np.maximum.at(fg, con[S.I].to_numpy(), fm)
    dd = con[S.J].to_numpy() >= 0
    np.maximum.at(fg, con[S.J].to_numpy()[dd], fm[dd])
    m = (deg == 2) & (n_load == 0) & res[CLOSURE].notna().to_numpy()
    assert m.sum() >= 10
    # first-order error of the solve relative to the grain's own force: cond eps Fmax / Fg
    bound = cond * EPS * fm.max() / fg[m]
    assert (res[CLOSURE].to_numpy()[m] <= bound).all()
    assert np.median(res[CLOSURE].to_numpy()[m]) <= 1e-14


def test_closure_does_not_hold_grain_by_grain():
    # Measured (docs/fabric.md): grains with 3+ contacts, or a load, sit at the null's
    # level on the frictional networks, and all grains do on the frictionless ones
    # (degree-3 frictionless grains are lower, not at round-off). The relation is not a
    # per-grain identity of isostatic statics: pin that (a future change making it one
    # must revisit the docs).
    c3, n3, cf, nf = [], [], [], []
    for seed in SEEDS:
        _, _, res, deg, n_load = measured(seed, True)
        m = ((deg >= 3) | (n_load > 0)) & res[CLOSURE].notna().to_numpy()
        c3 += list(res[CLOSURE][m])
        n3 += list(res[CLOSURE_NULL][m])
        _, _, res, _, _ = measured(seed, False)
        cf += list(res[CLOSURE].dropna())
        nf += list(res[CLOSURE_NULL].dropna())
    assert len(c3) >= 40 and len(cf) >= 80
    assert np.median(c3) > 0.75 * np.median(n3)
    assert np.quantile(c3, 0.1) > 1e-3 and np.quantile(cf, 0.1) > 1e-3
    assert np.median(cf) > 0.4 * np.median(nf)


@pytest.mark.parametrize("frictional", [True, False])
@pytest.mark.parametrize("seed", SEEDS)
def test_null_exceeds_residual_and_is_deterministic(seed, frictional):
    fab, stress, res, _, _ = measured(seed, frictional)
    sm = closure_summary(res)
    assert sm["n_grains"] >= 30
    assert sm["closure_median"] < sm["null_median"]
    again = closure_residual(fab, stress, rng=np.random.default_rng(seed), n_null=20)
    pd.testing.assert_frame_equal(res, again)
    other = closure_residual(fab, stress, rng=seed + 1, n_null=20)
    np.testing.assert_array_equal(other[CLOSURE], res[CLOSURE])
    assert not np.allclose(other[CLOSURE_NULL].dropna(), res[CLOSURE_NULL].dropna())


def _windowed(xy, fab, stress, res, keep, radius, rng):
    """Median over window centres (radius px) of |sum_w A c| / sum_w A |P| |s|, c signed,
    over the grains ``keep`` with a defined closure; then the same with P permuted among
    them (the null)."""
    from scipy.spatial import cKDTree

    k = np.flatnonzero(keep & res[CLOSURE].notna().to_numpy())
    p = fab[[S.PXX, S.PXY, S.PYY]].to_numpy()[k]
    s = stress[["sxx", "sxy", "syy"]].to_numpy()[k]
    a = fab[S.AREA].to_numpy()[k]
    nb = cKDTree(xy[k]).query_ball_point(xy[k], radius)
    out = []
    for pk in (p, p[rng.permutation(len(k))]):
        c = a * inner(adj(pk), s)
        w = a * _frob(*pk.T) * _frob(*s.T)
        out.append(float(np.median([abs(c[q].sum()) / w[q].sum() for q in nb])))
    return out


def _report(n: int = 80) -> None:  # pragma: no cover - the figures of docs/fabric.md
    rng = np.random.default_rng(0)
    for frictional in (True, False):
        rows, win = [], {}
        for seed in (1, 2, 3, 4, 5):
            d, con = isostatic(seed, frictional, n)[:2]
            fab, stress, res, deg, n_load = measured(seed, frictional, n)
            sm = closure_summary(res)
            print(f"{'frictional' if frictional else 'frictionless'} seed {seed}: N {len(d)} "
                  f"C {len(con)} defined {sm['n_grains']} closure median "
                  f"{sm['closure_median']:.3f} null median {sm['null_median']:.3f} "
                  f"below null {sm['frac_below_null']:.2f}")
            ok = res[CLOSURE].notna().to_numpy()
            key = np.where(n_load > 0, -1, deg)
            rows += [(k, c, z) for k, c, z in zip(key[ok], res[CLOSURE][ok],
                                                  res[CLOSURE_NULL][ok])]
            xy, dm = d[[S.X, S.Y]].to_numpy(), 2 * float(d[S.R].mean())
            for rad in (1.5, 2.5, 4.0):
                for name, keep in (("all", key != 0), ("3+/loaded", (key >= 3) | (key < 0))):
                    win.setdefault((rad, name), []).append(
                        _windowed(xy, fab, stress, res, keep, rad * dm, rng))
        t = pd.DataFrame(rows, columns=["contacts (-1: loaded)", "closure", "null"])
        print(t.groupby("contacts (-1: loaded)").agg(
            n=("closure", "size"), closure_median=("closure", "median"),
            null_median=("null", "median")).to_string())
        print(f"pooled: n {len(t)} closure median {t.closure.median():.3f} "
              f"null median {t.null.median():.3f}")
        for (rad, name), v in win.items():
            v = np.array(v)
            print(f"  window {rad} d, {name}: windowed residual median over seeds "
                  f"{np.median(v[:, 0]):.3f}, null {np.median(v[:, 1]):.3f}")


if __name__ == "__main__":  # pragma: no cover
    import sys

    _report(int(sys.argv[1]) if len(sys.argv) > 1 else 80)


# --- through the image fit ----------------------------------------------------------------
def _own_forces(d, forces, grains):
    """Each grain's forces as its own fit reads them (fn_i, ft_i on disk i; fn_j, ft_j on
    disk j), as wall-like rows of ``grains`` only: the grain's stress from its own fringes."""
    xy = d.set_index(S.ID)[[S.X, S.Y]]
    rows = []
    for i, j, x, y, fni, fti, fnj, ftj in forces[[S.I, S.J, S.X, S.Y, S.FN_I, S.FT_I, S.FN_J,
                                                 S.FT_J]].itertuples(index=False):
        u = np.array([x - xy.at[i, S.X], y - xy.at[i, S.Y]])
        u /= np.hypot(*u)
        t = np.array([-u[1], u[0]])
        for g, f in ((i, -fni * u + fti * t), (j, fnj * u - ftj * t)):
            if g in grains:
                rows.append((g, -1 - len(rows), x, y, S.KIND_WALL, f[0], f[1]))
    return pd.DataFrame(rows, columns=[S.I, S.J, S.X, S.Y, S.KIND, S.FX, S.FY])


#: the fit's Coulomb bound here: the isostatic networks' forces are not Coulomb's (a
#: two-force grain's force runs along the chord between its contacts, |ft| / fn up to ~3)
MU_FIT = 3.0


@cache
def image_fit(seed: int, noise: float = 0.02):
    """The frictional isostatic network rendered with its forces (scaled so the median force
    on the exactly closing grains is 0.3 N, a few fringes at the renderer's f_sigma; 2 %
    noise), its forces fitted from the image on the true geometry (Coulomb bound
    ``MU_FIT``), and per exactly closing grain (unloaded, two contacts: closure 0 to
    round-off) whose force the fit can represent (|ft| <= 2/3 MU_FIT |fn|, 0.1-1 N: 1/3 to
    3 of the median; a two-force grain in tension looks as if compressed) the closure of
    the stress its own fit gives, the null, and the stress's relative error."""
    from photoelastic.forces import contact_forces
    from synthetic_images import RenderOptions
    from synthetic_images.packings.base import Packing
    from synthetic_images.render import render

    d, con, walls, loads, _, _ = isostatic(seed, True)
    fab, stress, res, deg, n_load = measured(seed, True)
    exact = (deg == 2) & (n_load == 0) & res[CLOSURE].notna().to_numpy()
    grains = set(d[S.ID].to_numpy()[exact].tolist())
    fm = np.hypot(con[S.FX], con[S.FY]).to_numpy()
    touch = con[S.I].isin(grains).to_numpy() | con[S.J].isin(grains).to_numpy()
    k = 0.3 / float(np.median(fm[touch]))
    ci = con[S.I].to_numpy()
    arm = con[[S.X, S.Y]].to_numpy() - d.set_index(S.ID).loc[ci, [S.X, S.Y]].to_numpy()
    u = arm / np.hypot(arm[:, 0], arm[:, 1])[:, None]
    fn_ = np.abs((con[[S.FX, S.FY]].to_numpy() * u).sum(1))
    ft_ = np.abs(con[S.FX].to_numpy() * -u[:, 1] + con[S.FY].to_numpy() * u[:, 0])
    fits = (ft_ <= MU_FIT * 2 / 3 * fn_) & (fm * k >= 0.1) & (fm * k <= 1.0)
    for g in list(grains):
        if not fits[(con[S.I].to_numpy() == g) | (con[S.J].to_numpy() == g)].all():
            grains.discard(g)
    exact &= d[S.ID].isin(grains).to_numpy()
    con_n = con.assign(**{S.FX: con[S.FX] * k, S.FY: con[S.FY] * k, S.GAP: 0.0})
    loads_n = loads.assign(**{S.FX: loads[S.FX] * k, S.FY: loads[S.FY] * k})
    box = jammed(80, friction=False, overlap=0.002, rng=seed).box
    pk = Packing(disks=d, contacts=con_n, walls=walls, box=box, loads=loads_n)
    o = RenderOptions(noise=noise)
    fringe = render(pk, o, rng=seed).fringe
    forces, _ = contact_forces(fringe, d, con_n.assign(**{S.VALID: True}), loads=loads_n,
                               blur=o.blur_sigma, to_newton=o.f_sigma / o.px_per_m, mu=MU_FIT)
    fit = grain_stress(d, _own_forces(d, forces, grains), area="quadron", fabric=fab)
    got = closure_residual(fab, fit, rng=seed, n_null=20)
    keep = exact & got[CLOSURE].notna().to_numpy()
    sf = fit[["sxx", "sxy", "syy"]].to_numpy()[keep]
    st_ = stress[["sxx", "sxy", "syy"]].to_numpy()[keep] * k
    sign = np.sign(inner(sf, st_))[:, None]      # a tensile two-force grain fits as compressed
    err = _frob(*(sf - sign * st_).T) / _frob(*st_.T)
    return got[CLOSURE].to_numpy()[keep], got[CLOSURE_NULL].to_numpy()[keep], err


def test_the_closure_holds_through_the_image_fit_to_the_fitting_error():
    # The grains on which the relation holds exactly (two-force members of the isostatic
    # networks: closure 0 to round-off, test_two_contact_grains_close_exactly), rendered and
    # fitted from the image: their measured closure must sit at the level of the fit's
    # stress error, far below the null (P and s unrelated). Measured 2026-12-22 (seeds 1-2,
    # 17 grains): stress error median 0.05-0.11 %, closure median 3-4e-4 (0.4-0.5 of the
    # stress error: |adj P : s_fit| <= |P| |s_fit - s_true| projects the error on one
    # direction), null median 0.45-0.49
    c, z, err = (np.concatenate(v) for v in zip(*(image_fit(seed) for seed in SEEDS)))
    assert len(c) >= 12
    # the fit's stress within 2 % (single disks at 2 % noise fit within ~1 % of fn)
    assert np.median(err) <= 0.02, np.median(err)
    # the relation seen through the image: 100 x below the null in the median, and no
    # grain's closure above 5 % of it
    assert np.median(c) <= 0.01 * np.median(z), (np.median(c), np.median(z))
    assert np.quantile(c, 0.9) <= 0.05 * np.median(z)
