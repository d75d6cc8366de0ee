"""Property tests: fabric identities on random planar contact graphs, direction algebra."""

from __future__ import annotations

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from photoelastic import schema as S
from photoelastic.theory.eigenform import directions, split_load
from photoelastic.theory.fabric import corner_geometry, fabric_tensors, grain_tensors
from photoelastic.theory.network import build_network
from tests.helpers.planar import contact_points

SETTINGS = settings(deadline=None, derandomize=True, max_examples=30)


def planar(seed: int, n: int, drop: float, jitter: float):
    """Random points with Delaunay edges, a fraction dropped: a planar contact graph."""
    g = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    ij = np.array([(i, j) for j in range(side) for i in range(side)], float)[:n]
    xy = 20.0 * np.column_stack([ij[:, 0] + 0.5 * ij[:, 1], ij[:, 1] * np.sqrt(3) / 2])
    xy += g.normal(0, jitter, xy.shape)
    tri = Delaunay(xy)
    e = np.unique(np.sort(np.vstack([tri.simplices[:, [0, 1]], tri.simplices[:, [1, 2]],
                                     tri.simplices[:, [0, 2]]]), axis=1), axis=0)
    e = e[g.random(len(e)) >= drop]
    r = g.uniform(6.0, 10.0, len(xy))
    c = contact_points(xy[e[:, 0]], r[e[:, 0]], xy[e[:, 1]], r[e[:, 1]])
    # Contact points off the line of centres too: the identities must not care.
    c += g.normal(0, 0.3, c.shape)
    disks = pd.DataFrame({S.ID: np.arange(len(xy)) * 3 + 5, S.X: xy[:, 0], S.Y: xy[:, 1], S.R: r})
    con = pd.DataFrame({S.I: disks[S.ID].to_numpy()[e[:, 0]], S.J: disks[S.ID].to_numpy()[e[:, 1]],
                        S.X: c[:, 0], S.Y: c[:, 1], S.KIND: S.KIND_DISK})
    return disks, con


graphs = st.tuples(st.integers(0, 10_000), st.integers(12, 90), st.floats(0.0, 0.5),
                   st.floats(0.5, 4.0))


@SETTINGS
@given(graphs, st.sampled_from(["vertex", "centroid"]))
def test_closure_identities(args, centre):
    disks, con = planar(*args)
    net = build_network(disks, con)
    # Euler: one unbounded face per component.
    v, e, f = int(net.active.sum()), len(net.he_src) // 2, len(net.face_area)
    assert v - e + f == 2 * int((~net.face_bounded).sum()) or v == 0
    gt = grain_tensors(net, loop_centre=centre, include_exterior=True)
    scale = np.abs(gt["C"]).sum() + 1.0
    assert np.abs(gt["C"].sum(axis=0)).max() < 1e-12 * scale
    # The r^{lg} close around every grain once the exterior is counted.
    cg = corner_geometry(net, loop_centre=centre)
    n = net.n_grains
    rs = np.column_stack([np.bincount(cg["grain"], cg["r"][:, k], minlength=n) for k in (0, 1)])
    assert np.abs(rs).max() < 1e-9


@SETTINGS
@given(graphs, st.floats(-3.0, 3.0), st.floats(0.05, 20.0))
def test_P_invariance_and_equivariance(args, angle, scale):
    disks, con = planar(*args)
    net = build_network(disks, con)
    g = np.random.default_rng(args[0])
    a = grain_tensors(net)
    b = grain_tensors(net, grain_xy=net.xy + g.normal(0, 4.0, net.xy.shape))
    closed = net.active & ~net.boundary
    tol = 1e-9 * (1 + np.abs(a["P"]).max())
    assert np.abs(a["P"][closed] - b["P"][closed]).max(initial=0) < tol
    # Rotated and scaled copy: P -> s^2 Q P Q^T.
    Q = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    d2, c2 = disks.copy(), con.copy()
    for t in (d2, c2):
        xy = t[[S.X, S.Y]].to_numpy() @ Q.T
        t[S.X], t[S.Y] = xy[:, 0], xy[:, 1]
    d2[S.R] *= scale
    fa, fb = fabric_tensors(disks, con), fabric_tensors(d2, c2)
    live = (fa[S.REGIME] != S.RATTLER).to_numpy()
    Pa = np.stack([fa[[S.PXX, S.PXY]].to_numpy(), fa[[S.PXY, S.PYY]].to_numpy()], axis=1)
    Pb = np.stack([fb[[S.PXX, S.PXY]].to_numpy(), fb[[S.PXY, S.PYY]].to_numpy()], axis=1)
    ref = (Q @ Pa @ Q.T)[live]
    assert np.allclose(ref, Pb[live], rtol=0, atol=1e-9 * scale**2 * (1 + np.abs(Pa[live]).max()))
    # Regimes are scale-free (away from the det = 0 and tolerance knife edges).
    det = fa[S.DET].to_numpy()[live]
    P2 = (Pa[live] ** 2).sum(axis=(1, 2))
    clear = np.abs(det) > 1e-6 * P2
    same = fa[S.REGIME].to_numpy()[live] == fb[S.REGIME].to_numpy()[live]
    assert same[clear].all()


@SETTINGS
@given(graphs)
def test_det_pair_sum_and_quadron_identities(args):
    disks, con = planar(*args)
    net = build_network(disks, con)
    cg = corner_geometry(net)
    gt = grain_tensors(net)
    P = gt["P"]
    det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] ** 2
    m = cg["bounded"]
    g, r, R, a = cg["grain"][m], cg["r"][m], cg["R"][m], cg["a"][m]
    for q in np.unique(g)[:25]:
        k = g == q
        rr, RR = r[k], R[k]
        def cr(u, w):
            return u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
        pair = sum(cr(rr[i], rr[j]) * cr(RR[i], RR[j])
                   for i in range(len(rr)) for j in range(i + 1, len(rr)))
        want = a[k].sum() ** 2 - pair
        size = (np.abs(rr).max() * np.abs(RR).max()) ** 2  # round-off scale of the products
        assert abs(-det[q] - want) <= 1e-9 * (1 + abs(want) + size)
    C = gt["C"]
    assert np.allclose(C[:, 0, 1] - C[:, 1, 0], 2 * gt["area"], atol=1e-8)


tensors = st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))


@SETTINGS
@given(tensors, st.floats(-np.pi, np.pi))
def test_directions_are_characteristic_unit_and_equivariant(P, alpha):
    pxx, pxy, pyy = P
    tp, tm, hyp = directions(pxx, pxy, pyy)
    det = pxx * pyy - pxy**2
    # directions() is scale-free: it also sees the sign where these products underflow
    # to 0 (e.g. pxy = 1e-255), which this float det cannot.
    underflow = det == 0 and (0 < abs(pxy) < 1e-150 or (pxx * pyy == 0 != pxx and pyy != 0))
    assert bool(hyp) == (det < 0) or underflow
    if not hyp:
        assert np.isnan(tp).all() and np.isnan(tm).all()
        return
    norm2 = pxx**2 + 2 * pxy**2 + pyy**2
    c = max(abs(pxx), abs(pxy), abs(pyy))  # residual of P / c: no underflow at 1e-309
    sxx, sxy, syy = pxx / c, pxy / c, pyy / c
    for t in (tp, tm):
        assert abs(np.hypot(*t) - 1) < 1e-12
        q = syy * t[0] ** 2 - 2 * sxy * t[0] * t[1] + sxx * t[1] ** 2
        assert abs(q) <= 1e-12 * np.sqrt(sxx**2 + 2 * sxy**2 + syy**2)
    # Rotating P rotates both rays (same labels), when rounding leaves it hyperbolic.
    Q = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
    Pm = Q @ np.array([[pxx, pxy], [pxy, pyy]]) @ Q.T
    rp, rm, h2 = directions(Pm[0, 0], Pm[0, 1], Pm[1, 1])
    if abs(det) > 1e-9 * norm2 and h2:
        # The angle error of a ray scales as round-off / sin(2 theta) near a parabolic P.
        tol = 1e-9 * norm2 / abs(det)
        for a, b in ((rp, Q @ tp), (rm, Q @ tm)):
            assert abs(a[0] * b[1] - a[1] * b[0]) < tol


@SETTINGS
@given(st.floats(0.05, 1.5), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi),
       st.floats(0.1, 100.0))
def test_split_load_reconstructs_and_flags(theta, phi, fang, mag):
    tp = np.array([np.cos(phi + theta), np.sin(phi + theta)])
    tm = np.array([np.cos(phi - theta), np.sin(phi - theta)])
    F = mag * np.array([np.cos(fang), np.sin(fang)])
    ap, am, tension = split_load(F, tp, tm)
    assert np.allclose(ap * tp + am * tm, F, atol=1e-9 * mag / np.sin(2 * theta))
    # Inside the wedge (angle to the bisector below theta) iff no tension.
    off = np.angle(np.exp(1j * (fang - phi)))
    if abs(abs(off) - theta) > 1e-6:
        assert tension == (abs(off) > theta)
