"""Property tests of numerical stability: directions, load split, every stage on random
degenerate packings (coincident and collinear points, duplicates, non-planar contacts,
1e-6 to 1e6 px), and the geometry of the exact grain tracer."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic import schema as S
from photoelastic.detect.walls import box_walls
from photoelastic.theory.eigenform import directions, split_load
from photoelastic.theory.fabric import classify, fabric_tensors, phase_map
from photoelastic.theory.field import smoothed_field
from photoelastic.theory.loads import resolve_loads
from photoelastic.theory.network import build_network
from photoelastic.theory.tracer import FLAG, trace
from tests.helpers.planar import contact_points

SETTINGS = settings(deadline=None, derandomize=True, max_examples=40)

# Components spanning many decades, both signs, and exact zeros.
component = st.one_of(st.just(0.0),
                      st.builds(lambda m, e: m * 10.0**e, st.floats(-1.0, 1.0),
                                st.integers(-150, 150)))


@SETTINGS
@given(component, component, component)
def test_directions_are_scale_free_and_exactly_classified(pxx, pxy, pyy):
    tp, tm, hyp = directions(pxx, pxy, pyy)
    exact = Fraction(pxx) * Fraction(pyy) - Fraction(pxy) ** 2
    size = abs(Fraction(pxx) * Fraction(pyy)) + Fraction(pxy) ** 2
    # Hyperbolic is det P < 0: it matches the exact rational sign wherever det is not
    # within round-off of 0 (the scaling by a power of two is exact).
    if abs(exact) > Fraction(1, 10**14) * size:
        assert bool(hyp) == (exact < 0)
    if not hyp:
        assert np.isnan(tp).all() and np.isnan(tm).all()
        return
    for t in (tp, tm):
        assert abs(math.hypot(*t) - 1.0) < 1e-14
        # t^T adj(P) t = 0 relative to |P| (scaled to avoid overflow in the check).
        c = max(abs(pxx), abs(pxy), abs(pyy))
        a, b, d = pxx / c, pxy / c, pyy / c
        assert abs(d * t[0] ** 2 - 2 * b * t[0] * t[1] + a * t[1] ** 2) < 1e-12
    # Same regime as the fabric table wherever det P is representable.
    if 1e-140 < max(abs(pxx), abs(pyy), abs(pxy)) < 1e140:
        assert classify(pxx, pxy, pyy, 0.0, degenerate_tol=0.0)[()] == S.HYPERBOLIC


@SETTINGS
@given(st.floats(-math.pi, math.pi), st.floats(1e-9, math.pi / 2 - 1e-9),
       st.floats(-math.pi, math.pi), st.floats(1e-6, 1e6))
def test_split_load_round_trip(axis, half, fdir, fmag):
    tp = np.array([math.cos(axis + half), math.sin(axis + half)])
    tm = np.array([math.cos(axis - half), math.sin(axis - half)])
    F = fmag * np.array([math.cos(fdir), math.sin(fdir)])
    ap, am, tension = split_load(F, tp, tm)
    det = tp[0] * tm[1] - tp[1] * tm[0]
    if abs(det) < 1e-12:
        assert math.isnan(ap) and not tension
        return
    # Backward stable: residual ~ eps |F| / |det| (condition number of the 2x2 solve).
    err = np.hypot(*(ap * tp + am * tm - F))
    assert err <= 1e-14 * fmag / abs(det) * 20
    assert tension == (min(ap, am) < -1e-12 * fmag)


@st.composite
def messy_packings(draw):
    """Small packings with coincident and collinear centres, duplicate and self contacts,
    crossing (non-planar) contacts, 1e-6 to 1e6 px, with or without walls."""
    n = draw(st.integers(0, 14))
    # Centres on a coarse lattice: collinear triples and coincident pairs are common.
    cells = draw(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=n,
                          max_size=n))
    xy = 20.0 * np.array(cells, float).reshape(-1, 2)
    r = np.array(draw(st.lists(st.sampled_from([6.0, 10.0, 12.0]), min_size=n, max_size=n)))
    pairs = draw(st.lists(st.tuples(st.integers(0, max(n - 1, 0)), st.integers(0, max(n - 1, 0))),
                          max_size=3 * n)) if n else []
    pairs = np.array(pairs, int).reshape(-1, 2)
    scale = 10.0 ** draw(st.integers(-6, 6))
    disks = pd.DataFrame({S.ID: np.arange(n), S.X: xy[:, 0] * scale, S.Y: xy[:, 1] * scale,
                          S.R: r * scale})
    con = pd.DataFrame({S.I: pairs[:, 0], S.J: pairs[:, 1], S.KIND: S.KIND_DISK})
    if len(pairs) and draw(st.booleans()):
        c = contact_points(xy[pairs[:, 0]], r[pairs[:, 0]], xy[pairs[:, 1]], r[pairs[:, 1]])
        con[S.X], con[S.Y] = c[:, 0] * scale, c[:, 1] * scale
    walls = None
    if n and draw(st.booleans()):
        lo, hi = (xy - r[:, None]).min(axis=0) * scale, (xy + r[:, None]).max(axis=0) * scale
        walls = box_walls(left=lo[0], right=hi[0], top=lo[1], bottom=hi[1])
    return disks, con, walls, scale


@SETTINGS
@given(messy_packings(), st.sampled_from(["grain", "smooth"]))
def test_no_stage_raises_or_warns_on_messy_packings(pk, field):
    disks, con, walls, scale = pk
    net = build_network(disks, con, walls=walls)
    fab = fabric_tensors(disks, con, walls=walls, network=net)
    dead = (fab[S.REGIME] == S.RATTLER).to_numpy()
    vals = fab[[S.PXX, S.PXY, S.PYY, S.AREA, S.DET]].to_numpy(float)
    assert np.isnan(vals[dead]).all() and np.isfinite(vals[~dead]).all()
    summary = phase_map(fab, disks, con)
    if summary["n_classified"]:
        assert math.isfinite(summary["frac_hyperbolic"])
    sm = smoothed_field(disks, fab, width=1.0)
    assert np.isnan(sm["pxx"][sm["weight"] < 0.5]).all()
    assert np.isfinite(sm["pxx"][sm["weight"] >= 0.5]).all()
    y0 = float(disks[S.Y].min() - 1.5 * disks[S.R].max()) if len(disks) else 0.0
    x0 = float(disks[S.X].mean()) if len(disks) else 0.0
    loads = resolve_loads([{"x": x0, "y": y0, "along": "inward"},
                           {"x": x0 + 3 * scale, "y": y0, "fx": 1.0, "fy": 2.0}],
                          disks, con, walls=walls)
    cur, per_load = trace(disks, con, fab, loads, walls=walls, network=net, field=field,
                          return_loads=True)
    assert np.isfinite(cur[[S.X, S.Y]].to_numpy(float)).all()
    for info in per_load:
        assert math.isfinite(info["A+"]) == (info["split"] == "ok")


def hyperbolic_packing(seed, n, scale):
    """Jittered lattice with random polydisperse radii (gaps and overlaps) and random
    hyperbolic P in every grain."""
    g = np.random.default_rng(seed)
    side = int(math.ceil(math.sqrt(n)))
    ij = np.array([(i, j) for j in range(side) for i in range(side)], float)[:n]
    xy = 20.0 * np.column_stack([ij[:, 0] + 0.5 * (ij[:, 1] % 2), ij[:, 1] * math.sqrt(3) / 2])
    xy += g.normal(0, 1.5, xy.shape)
    r = g.uniform(8.0, 11.5, n)
    ang = g.uniform(0, math.pi, n)
    l1, l2 = g.uniform(0.5, 2, n), -g.uniform(0.1, 2, n)
    c, s = np.cos(ang), np.sin(ang)
    disks = pd.DataFrame({S.ID: np.arange(n) + 100, S.X: xy[:, 0] * scale,
                          S.Y: xy[:, 1] * scale, S.R: r * scale})
    fab = pd.DataFrame({S.ID: disks[S.ID], S.PXX: l1 * c * c + l2 * s * s,
                        S.PXY: (l1 - l2) * c * s, S.PYY: l1 * s * s + l2 * c * c,
                        S.AREA: 300.0 * scale**2, S.REGIME: S.HYPERBOLIC})
    con = pd.DataFrame({S.I: pd.Series(dtype=int), S.J: pd.Series(dtype=int)})
    return disks, con, fab


@SETTINGS
@given(st.integers(0, 10_000), st.integers(30, 120), st.integers(-6, 6),
       st.floats(0.0, 2 * math.pi), st.floats(0.05, 0.8))
def test_grain_tracer_bends_exactly_on_cell_boundaries(seed, n, expo, fdir, where):
    scale = 10.0**expo
    disks, con, fab = hyperbolic_packing(seed, n, scale)
    xy, r = disks[[S.X, S.Y]].to_numpy(), disks[S.R].to_numpy()
    walls = box_walls(left=(xy[:, 0] - r).min(), right=(xy[:, 0] + r).max(),
                      top=(xy[:, 1] - r).min(), bottom=(xy[:, 1] + r).max())
    p0 = xy.min(axis=0) + where * np.ptp(xy, axis=0)
    F = np.array([math.cos(fdir), math.sin(fdir)])
    loads = pd.DataFrame({S.LOAD: [0], S.X: [p0[0]], S.Y: [p0[1]], S.FX: [F[0]], S.FY: [F[1]],
                          S.INWARD_X: [F[0]], S.INWARD_Y: [F[1]]})
    cur = trace(disks, con, fab, loads, walls=walls)
    # The step option does not matter in grain mode.
    again = trace(disks, con, fab, loads, walls=walls, step=0.1)
    pd.testing.assert_frame_equal(cur, again)
    P = fab[[S.PXX, S.PXY, S.PYY]].to_numpy()
    tp, tm, _ = directions(P[:, 0], P[:, 1], P[:, 2])
    row_of = {int(k): i for i, k in enumerate(disks[S.ID])}
    d = 2.0 * r.mean()
    for _, c in cur.groupby(S.BRANCH):
        pts = c[[S.X, S.Y]].to_numpy()
        for k in range(1, len(c)):
            disk = int(c[S.DISK].iloc[k])
            if disk < 0:
                continue
            g = row_of[disk]
            p = pts[k]
            # Every grain row is on its cell's boundary: least power, and <= 0.
            pw = np.sum((xy - p) ** 2, axis=1) - r**2
            tol = 1e-9 * d * d
            assert pw[g] <= tol and pw[g] <= pw.min() + tol
            if k + 1 < len(c) and c[S.REGIME].iloc[k] == S.HYPERBOLIC:
                seg = pts[k + 1] - p
                if np.hypot(*seg) > 1e-6 * d and "slide" in c[FLAG].iloc[k].split("|"):
                    # A slide runs along the radical line with the grain it came from:
                    # equal power of the two disks at both ends.
                    a = row_of[int(c[S.DISK].iloc[k - 1])]
                    for q in (p, pts[k + 1]):
                        dp = (np.sum((q - xy[g]) ** 2) - r[g] ** 2
                              - np.sum((q - xy[a]) ** 2) + r[a] ** 2)
                        assert abs(dp) < 1e-9 * d * d
                elif np.hypot(*seg) > 1e-6 * d:
                    u = seg / np.hypot(*seg)
                    # The outgoing segment runs along one of that grain's characteristics.
                    off = min(abs(u[0] * t[1] - u[1] * t[0]) for t in (tp[g], tm[g]))
                    assert off < 1e-9
        assert c[FLAG].iloc[0].startswith("start")
