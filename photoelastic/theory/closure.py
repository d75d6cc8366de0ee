"""Love-Weber grain stresses and the per-grain closure residual adj(P):s (THEORY.md 2, 7).

Grain stress of grain g with reference point rho_g (its disk centre) and area A^g:

    s^g = (1/A^g) sum_c (x_c - rho_g) (x) f_c,

summed over every force f_c acting on g at point x_c (its contacts and external loads).
Compressive contact forces point into the grain, so compression is negative (a disk
squeezed along x by two opposite forces F has s_xx = -2 r F / A). With force and torque
balance s^g is symmetric and does not depend on rho_g; its antisymmetric part is reported
(``asym``) rather than forced to zero.

Closure residual: c^g = adj(P^g):s^g = p_yy s_xx + p_xx s_yy - 2 p_xy s_xy, normalised by
|P|_F |s|_F (|adj P|_F = |P|_F for a symmetric 2x2 tensor, so Cauchy-Schwarz puts it in
[0, 1]); the null takes P from a random other grain.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from photoelastic import schema as S
from photoelastic._shared.geometry import contact_points

log = logging.getLogger(__name__)

__all__ = ["grain_stress", "closure_residual", "closure_summary", "STRESS_COLUMNS",
           "CLOSURE_COLUMNS", "CLOSURE_REGIMES"]

SXX, SXY, SYY = S.SXX, S.SXY, S.SYY    # force units / px (Love-Weber, compression < 0)
ASYM = "asym"        # |s_xy - s_yx| = |net torque| / A, force units / px
N_FORCES = S.N_FORCES
CLOSURE, CLOSURE_NULL = S.CLOSURE, S.CLOSURE_NULL

STRESS_COLUMNS = (S.ID, SXX, SXY, SYY, S.AREA, N_FORCES, ASYM)
CLOSURE_COLUMNS = (S.ID, CLOSURE, CLOSURE_NULL)
AREAS = ("quadron", "disk")
#: regimes whose P is complete and not round-off: the closure is defined there only
CLOSURE_REGIMES = (S.HYPERBOLIC, S.ELLIPTIC)


def _rows(ids: np.ndarray, values: np.ndarray, what: str) -> np.ndarray:
    """Row indices of disk ids ``values`` in ``ids``; ValueError naming unknown ids."""
    values = np.asarray(values, dtype=np.int64)
    if not len(values):
        return np.zeros(0, dtype=np.int64)
    if not len(ids):
        raise ValueError(f"{what} refer to disk ids but the disks table is empty")
    order = np.argsort(ids, kind="stable")
    k = order[np.clip(np.searchsorted(ids, values, sorter=order), 0, len(ids) - 1)]
    bad = ids[k] != values
    if bad.any():
        raise ValueError(f"{what} refer to unknown disk id(s) "
                         f"{np.unique(values[bad])[:5].tolist()}")
    return k


def _contact_forces(contacts: pd.DataFrame, ids, xy, r) -> tuple:
    """(grain row, point (K, 2), force (K, 2)) of every contact force: (fx, fy) on i and,
    for disk-disk rows, (-fx, -fy) on j at the same point."""
    none = (np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    if not len(contacts) or S.FX not in contacts.columns or S.FY not in contacts.columns:
        if len(contacts):
            log.debug("contacts carry no fx, fy: no contact forces")
        return none
    f = contacts[[S.FX, S.FY]].to_numpy(dtype=float)
    use = np.isfinite(f).all(axis=1)
    if not use.any():
        return none
    c = contacts[use]
    f = f[use]
    gi = _rows(ids, c[S.I].to_numpy(dtype=np.int64), "contacts (column i)")
    j = c[S.J].to_numpy(dtype=np.int64)
    dd = j >= 0
    gj = np.full(len(j), -1, dtype=np.int64)
    gj[dd] = _rows(ids, j[dd], "contacts (column j)")
    has_pt = S.X in c.columns and S.Y in c.columns
    pt = c[[S.X, S.Y]].to_numpy(dtype=float) if has_pt else np.full((len(c), 2), np.nan)
    # a disk-disk point missing is put on the line of centres, as build_network does
    miss = ~np.isfinite(pt).all(axis=1) & dd
    if miss.any():
        a, b = gi[miss], gj[miss]
        pt[miss] = np.column_stack(contact_points(xy[a, 0], xy[a, 1], r[a],
                                                  xy[b, 0], xy[b, 1], r[b]))
    lost = ~np.isfinite(pt).all(axis=1)
    if lost.any():
        log.warning("grain_stress: %d wall contacts with a force but no contact point ignored",
                    int(lost.sum()))
        gi, gj, pt, f, dd = gi[~lost], gj[~lost], pt[~lost], f[~lost], dd[~lost]
    pair = np.minimum(gi[dd], gj[dd]) * (len(ids) + 1) + np.maximum(gi[dd], gj[dd])
    if len(np.unique(pair)) < len(pair):
        log.warning("grain_stress: a disk pair is listed more than once; each row's force "
                    "is counted")
    return (np.concatenate([gi, gj[dd]]), np.vstack([pt, pt[dd]]), np.vstack([f, -f[dd]]))


def _load_forces(loads: pd.DataFrame | None, ids) -> tuple:
    """(grain row, point, force) of the external loads with a disk, a point and a force."""
    if loads is None or not len(loads):
        return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2))
    for col in (S.X, S.Y, S.FX, S.FY, S.DISK):
        if col not in loads.columns:
            raise ValueError(f"loads table lacks column {col!r}")
    pt = loads[[S.X, S.Y]].to_numpy(dtype=float)
    f = loads[[S.FX, S.FY]].to_numpy(dtype=float)
    disk = loads[S.DISK].to_numpy(dtype=float)
    ok = np.isfinite(pt).all(axis=1) & np.isfinite(f).all(axis=1) & np.isfinite(disk)
    ok &= np.isin(np.where(np.isfinite(disk), disk, -1).astype(np.int64), ids)
    if (~ok).any():
        log.warning("grain_stress: %d loads without a known disk, point or force ignored",
                    int((~ok).sum()))
    return _rows(ids, disk[ok].astype(np.int64), "loads"), pt[ok], f[ok]


def grain_stress(disks: pd.DataFrame, contacts: pd.DataFrame, *, area: str = "quadron",
                 fabric: pd.DataFrame | None = None,
                 loads: pd.DataFrame | None = None) -> pd.DataFrame:
    """Love-Weber stress of every grain from its contact forces (and external loads).

    ``s^g = (1/A^g) sum_c (x_c - rho_g) (x) f_c`` over the forces on grain g, with rho_g
    the disk centre; reported symmetrised, ``(s + s^T)/2``, with the torque imbalance
    ``asym`` beside it. Compressive contact forces point into the grain, so compression
    is negative: two opposite forces F squeezing a disk along x give s_xx = -2 r F / A.

    Parameters
    ----------
    disks : DataFrame with ``id, x, y, r`` (px), N rows.
    contacts : DataFrame with ``i, j, x, y`` and ``fx, fy``, K rows: the force on disk i by
        disk j (or by the wall when j < 0) at the contact point (x, y) px; a disk-disk row
        also puts ``(-fx, -fy)`` on j at the same point. Rows with a non-finite force are
        skipped (no force known); a missing disk-disk point goes on the line of centres.
        Each contact is listed once.
    area : {"quadron", "disk"}
        A^g: the grain's quadron area from ``fabric`` (px^2), or the disk area pi r^2.
        A boundary grain's quadron area misses its open side (its stress comes out too
        large); rattlers have none (NaN stress).
    fabric : DataFrame from :func:`photoelastic.theory.fabric.fabric_tensors`, optional
        Needed with ``area="quadron"``; matched by ``id``.
    loads : DataFrame with ``x, y, fx, fy, disk``, optional
        External point loads, each a force on its disk at its point (same force units).

    Returns
    -------
    DataFrame, N rows in ``disks`` order: ``id`` (int64); ``sxx, sxy, syy`` (float64, force
    units per px: the units of fx, fy divided by px, i.e. a 2-D stress); ``area`` (A^g,
    px^2); ``n_forces`` (int64, forces acting on the grain, loads included); ``asym``
    (``|s_xy - s_yx|`` = |net torque| / A^g, force units per px: 0 to round-off for a grain
    in torque balance). Grains without a force, or with a non-positive or unknown area,
    have NaN stress and ``asym``.
    """
    if area not in AREAS:
        raise ValueError(f"area must be one of {AREAS}, got {area!r}")
    for col in (S.ID, S.X, S.Y, S.R):
        if col not in disks.columns:
            raise ValueError(f"disks table lacks column {col!r}")
    for col in (S.I, S.J):
        if len(contacts) and col not in contacts.columns:
            raise ValueError(f"contacts table lacks column {col!r}")
    ids = disks[S.ID].to_numpy(dtype=np.int64)
    xy = disks[[S.X, S.Y]].to_numpy(dtype=float)
    r = disks[S.R].to_numpy(dtype=float)
    n = len(ids)
    if area == "quadron":
        if fabric is None:
            raise ValueError('area="quadron" needs the fabric table (fabric_tensors)')
        amap = pd.Series(fabric[S.AREA].to_numpy(dtype=float),
                         index=fabric[S.ID].to_numpy(dtype=np.int64))
        if not amap.index.is_unique:
            raise ValueError("fabric table has duplicate ids")
        a = amap.reindex(ids).to_numpy(dtype=float)
    else:
        a = np.pi * r * r
    g_c, p_c, f_c = _contact_forces(contacts, ids, xy, r)
    g_l, p_l, f_l = _load_forces(loads, ids)
    g = np.concatenate([g_c, g_l])
    d = np.vstack([p_c, p_l]) - xy[g]      # lever arms from the centre, px
    f = np.vstack([f_c, f_l])
    m = {(p, q): np.bincount(g, d[:, p] * f[:, q], minlength=n) for p in (0, 1) for q in (0, 1)}
    count = np.bincount(g, minlength=n).astype(np.int64)
    ok = (count > 0) & np.isfinite(a) & (a > 0)
    if ((count > 0) & ~ok).any():
        log.debug("grain_stress: %d grains with forces but no positive area",
                  int(((count > 0) & ~ok).sum()))
    safe = np.where(ok, a, 1.0)

    def per_area(v):
        return np.where(ok, v / safe, np.nan)

    return pd.DataFrame({
        S.ID: ids, SXX: per_area(m[0, 0]), SXY: per_area(0.5 * (m[0, 1] + m[1, 0])),
        SYY: per_area(m[1, 1]), S.AREA: a, N_FORCES: count,
        ASYM: per_area(np.abs(m[0, 1] - m[1, 0]))})


def _frob(xx, xy, yy) -> np.ndarray:
    """Frobenius norm of symmetric 2x2 tensors, without overflow from squaring."""
    big = np.maximum(np.maximum(np.abs(xx), np.abs(xy)), np.abs(yy))
    safe = np.where(big > 0, big, 1.0)
    return big * np.sqrt((xx / safe) ** 2 + 2 * (xy / safe) ** 2 + (yy / safe) ** 2)


def _normalised(p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """|adj(P):s| / (|P|_F |s|_F) for (..., 3) rows (xx, xy, yy); NaN where a norm is 0
    or not finite."""
    with np.errstate(invalid="ignore", over="ignore"):
        npf = _frob(p[..., 0], p[..., 1], p[..., 2])
        nsf = _frob(s[..., 0], s[..., 1], s[..., 2])
        ok = (npf > 0) & (nsf > 0) & np.isfinite(npf) & np.isfinite(nsf)
        pu = p / np.where(ok, npf, 1.0)[..., None]  # unit tensors first: no overflow
        su = s / np.where(ok, nsf, 1.0)[..., None]
        c = np.abs(pu[..., 2] * su[..., 0] + pu[..., 0] * su[..., 2]
                   - 2 * pu[..., 1] * su[..., 1])
    return np.where(ok, np.minimum(c, 1.0), np.nan)


def closure_residual(fabric: pd.DataFrame, stress: pd.DataFrame, *, rng=None,
                     n_null: int = 1, stress_tol: float = 1e-9) -> pd.DataFrame:
    """Normalised closure residual of every grain and its null (P of another grain).

    ``closure = |p_yy s_xx + p_xx s_yy - 2 p_xy s_xy| / (|P|_F |s|_F)``, in [0, 1]: 0 where
    adj(P):s = 0 holds, 1 where s is parallel to adj(P). ``closure_null`` is the same with
    P taken from a uniformly drawn other grain with a defined P, averaged over ``n_null``
    draws: what the residual is when P and s are unrelated.

    Parameters
    ----------
    fabric : DataFrame from :func:`photoelastic.theory.fabric.fabric_tensors` (``id, pxx,
        pxy, pyy, regime``; P in px^2, N rows).
    stress : DataFrame from :func:`grain_stress` (``id, sxx, sxy, syy``), matched by id.
    rng : numpy.random.Generator or int, optional
        Draws of the null; default seed 0, so the result is reproducible.
    n_null : int
        Null draws per grain (>= 1).
    stress_tol : float
        A grain whose |s|_F is at most ``stress_tol`` times the median |s|_F of the grains
        is unloaded: its s is round-off (an isostatic network leaves grains off the load
        paths with forces ~1e-16 of the others) and its direction noise, so its closure is
        NaN. 0 keeps every non-zero s.

    Returns
    -------
    DataFrame, N rows in ``fabric`` order: ``id`` (int64), ``closure`` and
    ``closure_null`` (float64, dimensionless, in [0, 1]). NaN where P or s is undefined:
    P is defined for ``hyperbolic`` and ``elliptic`` grains only (rattlers have none,
    boundary grains an incomplete one missing the open side's loop, degenerate grains a P
    of round-off size whose direction is noise), and with a finite non-zero norm; s where
    it is finite and above ``stress_tol``. The null pool is every grain with a defined P; with fewer
    than two, ``closure_null`` is NaN.
    """
    if int(n_null) != n_null or n_null < 1:
        raise ValueError(f"n_null must be a positive integer, got {n_null}")
    n_null = int(n_null)
    if not 0 <= stress_tol < 1:
        raise ValueError(f"stress_tol must be in [0, 1), got {stress_tol}")
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    ids = fabric[S.ID].to_numpy(dtype=np.int64)
    p = fabric[[S.PXX, S.PXY, S.PYY]].to_numpy(dtype=float)
    sidx = stress.set_index(stress[S.ID].to_numpy(dtype=np.int64))
    if not sidx.index.is_unique:
        raise ValueError("stress table has duplicate ids")
    s = sidx[[SXX, SXY, SYY]].reindex(ids).to_numpy(dtype=float)
    has_p = np.isin(fabric[S.REGIME].to_numpy(dtype=object), CLOSURE_REGIMES)
    with np.errstate(invalid="ignore", over="ignore"):
        npf = _frob(p[:, 0], p[:, 1], p[:, 2])
    has_p &= np.isfinite(npf) & (npf > 0)
    p_def = np.where(has_p[:, None], p, np.nan)
    with np.errstate(invalid="ignore", over="ignore"):
        nsf = _frob(s[:, 0], s[:, 1], s[:, 2])
    live = np.isfinite(nsf) & (nsf > 0)
    if live.any():
        quiet = live & (nsf <= stress_tol * np.median(nsf[live]))
        if quiet.any():
            log.debug("closure_residual: %d grains with round-off stress left out",
                      int(quiet.sum()))
        s = np.where(quiet[:, None], np.nan, s)
    closure = _normalised(p_def, s)
    null = np.full(len(ids), np.nan)
    pool = np.flatnonzero(has_p)
    todo = np.flatnonzero(np.isfinite(closure))
    if len(pool) >= 2 and len(todo):
        # uniform over the pool without grain g itself: skip past g's own pool slot
        k = np.searchsorted(pool, todo)
        u = g.integers(0, len(pool) - 1, size=(len(todo), n_null))
        u += u >= k[:, None]
        null[todo] = _normalised(p[pool[u]], s[todo][:, None, :]).mean(axis=1)
    return pd.DataFrame({S.ID: ids, CLOSURE: closure, CLOSURE_NULL: null})


def _stat(v: np.ndarray, fn) -> float | None:
    return float(fn(v)) if len(v) else None


def closure_summary(res: pd.DataFrame) -> dict:
    """Summary of :func:`closure_residual`'s table, JSON-safe (None where undefined).

    Returns
    -------
    dict: ``n_grains`` (grains with a defined closure), ``closure_median``,
    ``closure_mean``, ``null_median``, ``null_mean`` (over the grains where each is
    defined) and ``frac_below_null`` (fraction of the grains with both defined whose
    closure is below their null).
    """
    c = res[CLOSURE].to_numpy(dtype=float)
    z = res[CLOSURE_NULL].to_numpy(dtype=float)
    cf, zf = c[np.isfinite(c)], z[np.isfinite(z)]
    both = np.isfinite(c) & np.isfinite(z)
    return {"n_grains": int(len(cf)),
            "closure_median": _stat(cf, np.median), "closure_mean": _stat(cf, np.mean),
            "null_median": _stat(zf, np.median), "null_mean": _stat(zf, np.mean),
            "frac_below_null": float(np.mean(c[both] < z[both])) if both.any() else None}
