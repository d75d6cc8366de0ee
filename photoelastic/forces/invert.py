"""Contact forces from the fringes: every disk's pattern fitted with the forces of its contacts.

Each disk's fringe image is fitted (``contacts.forcefit.fit_disks``: the Flamant superposition
of its contacts' normal and tangential forces under ``I = offset + gain sin^2``, Levenberg-
Marquardt with restarts) with one (normal, tangential) pair per valid contact, wall contact and
load point on it. A disk-disk contact is then seen from both of its disks; the two estimates
are combined by their inverse variances, and both are kept (they should agree: Newton's third
law is a check here, not a constraint). Nothing forces a disk's balance: its net force and
torque are reported per disk.

Units: the fit gives fringe-px, ``q = F px_per_m / f_sigma``; with ``to_newton`` = f_sigma /
px_per_m (N/m over px/m) the tables are in newtons.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from photoelastic import schema as S
from photoelastic.contacts.forcefit import FIT_MU, FIT_RADIUS, FIT_RIM, fit_disks

log = logging.getLogger(__name__)

#: a disk whose fitted forces leave more than this fraction of their summed magnitude as a
#: net force is suspect: on mechanical scenes the median disk is balanced to 0.5-1 %, and a
#: scene whose fits fell into wrong minima of the sin^2 model (heavy loads, many fringes)
#: had a median of 30 % (docs/forces.md)
BALANCE_TOL = 0.25

@dataclass
class ForceFit:
    """What :func:`fit_contact_forces` returns.

    Attributes
    ----------
    forces : DataFrame, one row per fitted contact (``schema.TABLES["forces"]``).
    balance : DataFrame, one row per disk (``schema.TABLES["balance"]``).
    loads : DataFrame, one row per load point on a disk: load, disk, x, y and its fitted
        fn, ft, fx, fy (the force on the disk), in the forces' units. Not written out; it
        completes each disk's model (:func:`photoelastic.forces.residual_image`).
    """

    forces: pd.DataFrame
    balance: pd.DataFrame
    loads: pd.DataFrame


def _slots(disks: pd.DataFrame, contacts: pd.DataFrame, loads: pd.DataFrame | None):
    """Per disk the polar angles of its force points, and where each came from.

    Returns ang (D, K) rad (NaN padded), the contact row and side (0: disk i, 1: disk j) of
    each contact slot, and the load row of each load slot.
    """
    ids = disks[S.ID].to_numpy(np.int64)
    pos = {int(v): n for n, v in enumerate(ids)}
    xy = disks[[S.X, S.Y]].to_numpy(float)
    per: list[list[tuple[float, str, int, int]]] = [[] for _ in ids]
    ci = contacts[S.I].to_numpy(np.int64)
    cj = contacts[S.J].to_numpy(np.int64)
    cx = contacts[S.X].to_numpy(float)
    cy = contacts[S.Y].to_numpy(float)
    for row in range(len(contacts)):
        for side, d in ((0, ci[row]), (1, cj[row])):
            p = pos.get(int(d)) if d >= 0 else None
            if p is not None:
                per[p].append((float(np.arctan2(cy[row] - xy[p, 1], cx[row] - xy[p, 0])), "c",
                               row, side))
    if loads is not None and len(loads) and S.DISK in loads:
        for row, (d, x, y) in enumerate(zip(loads[S.DISK], loads[S.X], loads[S.Y])):
            p = pos.get(int(d)) if np.isfinite(d) else None
            if p is not None:
                per[p].append((float(np.arctan2(y - xy[p, 1], x - xy[p, 0])), "l", row, 0))
    k = max((len(v) for v in per), default=0)
    ang = np.full((len(ids), k), np.nan)
    for p, lst in enumerate(per):
        for q, (a, *_rest) in enumerate(lst):
            ang[p, q] = a
    return ang, per


def _imbalance(ang: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """(D,) |net force| / sum |f| of each disk's own fitted slots (NaN without forces)."""
    u = np.stack([np.cos(ang), np.sin(ang)], -1)
    t = np.stack([-u[..., 1], u[..., 0]], -1)
    fv = -forces[..., :1] * u + forces[..., 1:] * t
    fv = np.where(np.isfinite(fv), fv, 0.0)
    mag = np.hypot(fv[..., 0], fv[..., 1]).sum(1)
    net = np.hypot(*fv.sum(1).T)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mag > 0, net / mag, np.nan)


def _refit_from_neighbours(fringe, xyr, ang, per, fits, kw) -> bool:
    """Fit the disks out of balance again from their neighbours' estimates of the shared
    contacts; update ``fits`` in place. False when no disk was refitted."""
    bad = np.flatnonzero(_imbalance(ang, fits.forces) > BALANCE_TOL)
    if not len(bad):
        return False
    other: dict[tuple[int, int], tuple[int, int]] = {}    # (contact row, side) -> (disk, slot)
    for p, lst in enumerate(per):
        for q, (_a, kind, row, side) in enumerate(lst):
            if kind == "c":
                other[(row, side)] = (p, q)
    start = fits.forces[bad].copy()
    for n, b in enumerate(bad):
        for q, (_a, kind, row, side) in enumerate(per[int(b)]):
            hit = other.get((row, 1 - side)) if kind == "c" else None
            if hit is not None and np.isfinite(fits.forces[hit[0], hit[1]]).all():
                start[n, q] = fits.forces[hit[0], hit[1]]     # fn, ft read alike from both
    sub = fit_disks(fringe, xyr[0][bad], xyr[1][bad], xyr[2][bad], ang[bad],
                    np.zeros(ang[bad].shape, bool), start=np.nan_to_num(start), balanced=True,
                    **kw)
    better = np.nan_to_num(sub.rss, nan=np.inf) < np.nan_to_num(fits.rss[bad], nan=np.inf)
    idx = bad[better]
    fits.forces[idx] = sub.forces[better]
    fits.rss[idx] = sub.rss[better]
    if fits.errors is not None and sub.errors is not None:
        fits.errors[idx] = sub.errors[better]
    if fits.misfit is not None and sub.misfit is not None:
        fits.misfit[idx] = sub.misfit[better]
    log.debug("forces: %d disks out of balance refitted from their neighbours, %d improved",
              len(bad), int(better.sum()))
    return bool(better.any())


def _combine(a, ea, b, eb):
    """Inverse-variance mean of two estimates (either may be NaN) and its standard error."""
    wa = np.where(np.isfinite(a) & np.isfinite(ea) & (ea > 0), 1.0 / np.maximum(ea, 1e-300) ** 2,
                  0.0)
    wb = np.where(np.isfinite(b) & np.isfinite(eb) & (eb > 0), 1.0 / np.maximum(eb, 1e-300) ** 2,
                  0.0)
    w = wa + wb
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (wa * np.nan_to_num(a) + wb * np.nan_to_num(b)) / w
        err = 1.0 / np.sqrt(w)
    # one usable estimate is the answer itself, not its weighted mean (w a / w is a to
    # round-off only): a wall contact's fn is its disk's fn exactly
    mean = np.where(wb == 0, a, np.where(wa == 0, b, mean))
    # without a usable error: the plain mean of what is finite (NaN where neither is)
    both = np.column_stack([a, b])
    n = np.isfinite(both).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        plain = np.where(n > 0, np.nansum(both, axis=1) / n, np.nan)
    return np.where(w > 0, mean, plain), np.where(w > 0, err, np.nan)


def contact_forces(fringe: np.ndarray, disks: pd.DataFrame, contacts: pd.DataFrame | None, *,
                   loads: pd.DataFrame | None = None, blur: float = 1.0, cap: float = 1.5,
                   mu: float = FIT_MU, rim: float = FIT_RIM, radius: float = FIT_RADIUS,
                   restarts: int = 2, iters: int = 12, to_newton: float | None = None,
                   consistency: int = 0, rng=0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ``forces`` and ``balance`` tables of :func:`fit_contact_forces` (same options)."""
    fit = fit_contact_forces(fringe, disks, contacts, loads=loads, blur=blur, cap=cap, mu=mu,
                             rim=rim, radius=radius, restarts=restarts, iters=iters,
                             to_newton=to_newton, consistency=consistency, rng=rng)
    return fit.forces, fit.balance


def _load_table(loads: pd.DataFrame | None, disks: pd.DataFrame, load_f: dict) -> pd.DataFrame:
    """The fitted force at each load point on a disk (ForceFit.loads)."""
    cols = [S.LOAD, S.DISK, S.X, S.Y, S.FN, S.FT, S.FX, S.FY]
    if loads is None or not load_f:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in cols})
    rows = sorted(load_f)
    ids = disks[S.ID].to_numpy(np.int64)
    p = np.array([load_f[k][0] for k in rows], np.int64)
    a = np.array([load_f[k][1] for k in rows], float)
    fn = np.array([load_f[k][2] for k in rows], float)
    ft = np.array([load_f[k][3] for k in rows], float)
    u = np.column_stack([np.cos(a), np.sin(a)])
    lr = loads.iloc[rows]
    return pd.DataFrame({
        S.LOAD: lr[S.LOAD].to_numpy() if S.LOAD in lr else np.asarray(rows),
        S.DISK: ids[p], S.X: lr[S.X].to_numpy(float), S.Y: lr[S.Y].to_numpy(float),
        S.FN: fn, S.FT: ft, S.FX: -fn * u[:, 0] - ft * u[:, 1], S.FY: -fn * u[:, 1] + ft * u[:, 0]})


def fit_contact_forces(fringe: np.ndarray, disks: pd.DataFrame, contacts: pd.DataFrame | None,
                       *, loads: pd.DataFrame | None = None, blur: float = 1.0,
                       cap: float = 1.5, mu: float = FIT_MU, rim: float = FIT_RIM,
                       radius: float = FIT_RADIUS, restarts: int = 2, iters: int = 12,
                       to_newton: float | None = None, consistency: int = 0,
                       rng=0) -> ForceFit:
    """Normal and tangential force of every contact, fitted to the fringes of its disks.

    Parameters
    ----------
    fringe : (H, W) fringe image (any gain, offset and polarity).
    disks : DataFrame id, x, y, r (px); a ``saturated`` column (photo stage) flags the
        contacts of disks with more fringes than G^2 resolves.
    contacts : DataFrame i, j, x, y, kind (+ valid): the valid rows are fitted (all rows
        without a ``valid`` column); wall rows (j < 0) count as force points of disk i.
    loads : DataFrame load, x, y, disk or None: load points are force points of their disk
        (fitted like a contact; they explain its fringes and enter its balance).
    blur : Gaussian PSF sigma of the model, px.
    cap : contact half-width capping the Flamant 1/rho singularity, px.
    mu : Coulomb bound of the fitted tangential forces, ``|ft| <= mu fn``.
    rim : px left out inside each disk's edge.
    radius : disks larger than this (px) are fitted on a block-averaged image.
    restarts, iters : random restarts and Levenberg-Marquardt iterations per stage.
    to_newton : N per fringe-px (``f_sigma / px_per_m``), or None to stay in fringe-px.
    consistency : passes in which every disk out of balance by more than ``BALANCE_TOL`` is
        fitted again, started from its neighbours' estimates of the contacts it shares with
        them (the lower minimum of that fit and its own is kept); 0 (default): none. On the
        truth geometry of one mechanical scene one pass took the 90th percentile of the fn
        error from 43 % to 36 % (+7 % time); on a heavily loaded scene whose neighbours are
        wrong too it changed nothing (+70 % time, docs/forces.md).
    rng : seed or Generator of the restarts.

    Returns
    -------
    ForceFit with the tables ``forces``, ``balance`` and ``loads``:

    forces : DataFrame, one row per fitted contact (columns: ``schema.TABLES["forces"]``):
        fn (>= 0, pressing) and ft (positive along the tangent (-uy, ux) of disk i, u the
        unit vector from i's centre to the contact), their standard errors, fx, fy the
        force on i by j (or by the wall), the per-disk estimates fn_i, ft_i, fn_j, ft_j
        (NaN for a wall or an unfitted disk), saturated, suspect (a disk of the contact
        is out of balance by more than ``BALANCE_TOL``: its fit is not to be trusted).
    balance : DataFrame, one row per disk (columns: ``schema.TABLES["balance"]``): the
        net force (fx_net, fy_net) of its fitted contacts and loads, the force imbalance
        |net| / sum |f| and torque imbalance |sum r ft| / (r sum |f|) (0 balanced, NaN
        without forces), the fit's residual RMS in units of the disk patch's spread, its
        misfit (residual variance / pixel-noise variance: ~1 for a fit to the noise at full
        resolution, ~10-14 on block-averaged disks, whose averaging the model approximates;
        33-44 for single disks caught in a wrong minimum; reported, not a flag), and the
        number of forces.
    loads : DataFrame, the fitted force at each load point on a disk (ForceFit.loads).
    """
    if contacts is None or not len(contacts) or not len(disks):
        return ForceFit(S.empty("forces"), _balance(disks, None, None, None),
                        _load_table(None, disks, {}))
    c = contacts
    if S.VALID in c:
        c = c[c[S.VALID].astype(bool)]
    c = c.reset_index(drop=True)
    ang, per = _slots(disks, c, loads)
    xyr = [disks[k].to_numpy(float) for k in (S.X, S.Y, S.R)]
    kw: dict[str, Any] = dict(blur=blur, cap=cap, mu=mu, rim=rim, radius=radius,
                              restarts=restarts, iters=iters, rng=rng)
    fits = fit_disks(fringe, xyr[0], xyr[1], xyr[2], ang, np.zeros(ang.shape, bool),
                     balanced=True, **kw)
    for _ in range(consistency):
        if not _refit_from_neighbours(fringe, xyr, ang, per, fits, kw):
            break
    unit = 1.0 if to_newton is None else float(to_newton)
    f = fits.forces * unit
    e = (fits.errors if fits.errors is not None else np.full(f.shape, np.nan)) * unit
    n = len(c)
    est = np.full((n, 2, 2), np.nan)     # contact, side, (fn, ft)
    err = np.full((n, 2, 2), np.nan)
    load_f = {}
    for p, lst in enumerate(per):
        for q, (a, kind, row, side) in enumerate(lst):
            if kind == "c":
                est[row, side] = f[p, q]
                err[row, side] = e[p, q]
            else:
                load_f[row] = (p, a, f[p, q, 0], f[p, q, 1])
    fn, fn_err = _combine(est[:, 0, 0], err[:, 0, 0], est[:, 1, 0], err[:, 1, 0])
    ft, ft_err = _combine(est[:, 0, 1], err[:, 0, 1], est[:, 1, 1], err[:, 1, 1])
    pos = {int(v): k for k, v in enumerate(disks[S.ID].to_numpy(np.int64))}
    pi = np.array([pos[int(v)] for v in c[S.I]], np.int64)
    xy = disks[[S.X, S.Y]].to_numpy(float)
    u = np.column_stack([c[S.X].to_numpy(float) - xy[pi, 0], c[S.Y].to_numpy(float) - xy[pi, 1]])
    u /= np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-12)[:, None]
    t = np.column_stack([-u[:, 1], u[:, 0]])
    fvec = -fn[:, None] * u + ft[:, None] * t
    sat = np.zeros(n, bool)
    if S.SATURATED in disks:
        s = disks[S.SATURATED].fillna(False).to_numpy(bool)
        sat = s[pi] | np.array([s[pos[int(j)]] if j >= 0 and int(j) in pos else False
                                for j in c[S.J]], bool)
    out = pd.DataFrame({
        S.I: c[S.I].to_numpy(np.int64), S.J: c[S.J].to_numpy(np.int64),
        S.X: c[S.X].to_numpy(float), S.Y: c[S.Y].to_numpy(float),
        S.KIND: c[S.KIND].astype(str).to_numpy() if S.KIND in c else S.KIND_DISK,
        S.FN: fn, S.FT: ft, S.FN_ERR: fn_err, S.FT_ERR: ft_err,
        S.FX: fvec[:, 0], S.FY: fvec[:, 1],
        S.FN_I: est[:, 0, 0], S.FT_I: est[:, 0, 1], S.FN_J: est[:, 1, 0], S.FT_J: est[:, 1, 1],
        S.SATURATED: sat})
    bal = _balance(disks, out, load_f, fits.rss / np.maximum(fits.pixels, 1), fits.misfit)
    bad = (bal[S.FORCE_IMBALANCE] > BALANCE_TOL).to_numpy()
    pj = np.array([pos.get(int(j), -1) if j >= 0 else -1 for j in c[S.J]], np.int64)
    out[S.SUSPECT] = bad[pi] | np.where(pj >= 0, bad[np.maximum(pj, 0)], False)
    if out[S.SUSPECT].any():
        log.warning("forces: %d of %d disks out of balance by more than %d %% (their %d "
                    "contacts flagged suspect: a fit in a wrong minimum, or a contact missed)",
                    int(bad.sum()), len(disks), round(100 * BALANCE_TOL),
                    int(out[S.SUSPECT].sum()))
    log.debug("contact_forces: %d contacts on %d disks", n, len(disks))
    return ForceFit(out, bal, _load_table(loads, disks, load_f))


def _balance(disks: pd.DataFrame, forces: pd.DataFrame | None, load_f: dict | None,
             ms: np.ndarray | None, misfit: np.ndarray | None = None) -> pd.DataFrame:
    """Net force and torque of each disk from its fitted contact (and load) forces."""
    nd = len(disks)
    ids = disks[S.ID].to_numpy(np.int64)
    r = disks[S.R].to_numpy(float)
    net = np.zeros((nd, 2))
    mag = np.zeros(nd)
    torque = np.zeros(nd)
    count = np.zeros(nd, np.int64)
    if forces is not None and len(forces):
        pos = {int(v): k for k, v in enumerate(ids)}
        fv = forces[[S.FX, S.FY]].to_numpy(float)
        ok = np.isfinite(fv).all(1)
        fm = np.hypot(fv[:, 0], fv[:, 1])
        ft = forces[S.FT].to_numpy(float)
        for col, sign in ((S.I, 1.0), (S.J, -1.0)):
            p = np.array([pos.get(int(v), -1) for v in forces[col]], np.int64)
            m = ok & (p >= 0)
            np.add.at(net, p[m], sign * fv[m])
            np.add.at(mag, p[m], fm[m])
            # ft turns both disks of a contact the same way (its sign is the same in both
            # disks' frames), by r ft each
            np.add.at(torque, p[m], r[p[m]] * ft[m])
            np.add.at(count, p[m], 1)
    for p, a, fn, ft in (load_f or {}).values():
        if np.isfinite(fn) and np.isfinite(ft):
            u = np.array([np.cos(a), np.sin(a)])
            fv = -fn * u + ft * np.array([-u[1], u[0]])
            net[p] += fv
            mag[p] += float(np.hypot(*fv))
            torque[p] += r[p] * ft
            count[p] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        fimb = np.where(mag > 0, np.hypot(net[:, 0], net[:, 1]) / mag, np.nan)
        timb = np.where(mag > 0, np.abs(torque) / (r * mag), np.nan)
    return pd.DataFrame({S.ID: ids, S.FX_NET: net[:, 0], S.FY_NET: net[:, 1],
                         S.FORCE_IMBALANCE: fimb, S.TORQUE_IMBALANCE: timb,
                         S.FIT_RMS: np.sqrt(ms) if ms is not None else np.full(nd, np.nan),
                         S.MISFIT: misfit if misfit is not None else np.full(nd, np.nan),
                         S.N_FORCES: count})
