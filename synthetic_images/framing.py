"""Packings framed as real experiments are: cropped by the camera frame, or open at the top.

:func:`crop` moves a packing so that a window of it is the frame (disks across the window's
edges are then cut by the frame border). :func:`free_surface` takes the top wall away and
the disks above a wavy line with it, and balances what is left again by the least change
of its contact forces (force and torque, friction kept; without gravity an open box holds
no compressive self-stress, so some contacts near the surface turn tensile: kept and
counted, like the planted chains' balance; the load goes in through the new
top-centre disk). The package docstring of :mod:`synthetic_images.packings` has the force
model this starts from.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pandas as pd

from photoelastic import schema
from synthetic_images.packings import LOAD_COLS, Packing, empty_loads
from synthetic_images.packings.base import contact_table
from synthetic_images.packings.mechanics import _arms, _lsqr, _normals, _prune, equilibrium_matrix

log = logging.getLogger(__name__)

TOP_WALL = -3       # photoelastic.detect.box_walls: left -1, right -2, top -3, bottom -4


def crop(packing: Packing, *, origin: tuple[float, float]) -> Packing:
    """The packing in the coordinates of a frame whose top-left pixel centre is ``origin``.

    Parameters
    ----------
    packing : Packing, px.
    origin : (x, y) px of the packing's coordinates that becomes (0, 0).

    Returns
    -------
    Packing with disks, contact points, loads, walls and box moved by ``-origin`` (forces
    unchanged). Render it with ``RenderOptions(shape=(H, W))`` to crop it.
    """
    ox, oy = (float(v) for v in origin)
    d = packing.disks.copy()
    d[schema.X] -= ox
    d[schema.Y] -= oy
    c = packing.contacts.copy()
    c[schema.X] -= ox
    c[schema.Y] -= oy
    ld = packing.loads.copy()
    if len(ld):
        ld[schema.X] -= ox
        ld[schema.Y] -= oy
    walls = [dataclasses.replace(w, x0=w.x0 - ox, y0=w.y0 - oy) for w in packing.walls]
    box = None if packing.box is None else (packing.box[0] - ox, packing.box[1] - oy,
                                            packing.box[2] - ox, packing.box[3] - oy)
    info = {**packing.info, "crop_origin": [ox, oy]}
    return Packing(disks=d, contacts=c, walls=walls, box=box, loads=ld, info=info)


def _balanced(p, r, ci, cj, walls, fnt, weight, load=None, *, tension=False):
    """Frictional balance (force and torque) under per-disk ``weight`` (N, 2) and an optional
    ``load`` (disk, (fx, fy)): the minimal change of the normal and tangential forces
    ``fnt`` (2C,), opening contacts it would make tensile (unless ``tension``); a disk left
    with fewer than 2 contacts, or that the network cannot hold, is a rattler, whose weight
    is dropped. Returns (ci, cj, fnt, weight kept),
    or None without convergence."""
    n = len(p)
    extra = np.arange(n) if load is None else np.append(np.arange(n), load[0])
    alive = _prune(n, ci, cj, extra)
    for _ in range(400):
        nc = len(ci)
        fnt = np.concatenate([fnt[:nc][alive], fnt[nc:][alive]])
        ci, cj = ci[alive], cj[alive]
        nc = len(ci)
        deg = np.bincount(np.concatenate([ci, cj[cj >= 0]]), minlength=n)
        w = weight * (deg > 0)[:, None]
        fext = w.copy()
        if load is not None:
            fext[load[0]] += load[1]
        nvec = _normals(p, ci, cj, walls)
        tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
        _, arm_i, arm_j = _arms(p, r, ci, cj, walls)
        bmat = equilibrium_matrix(n, ci, cj, [nvec, tvec], arm_i, arm_j)
        rhs = np.concatenate([fext[:, 0], fext[:, 1], np.zeros(n)])
        for _ in range(2):
            fnt = fnt - _lsqr(bmat, bmat @ fnt + rhs)
        alive = np.ones(nc, bool) if tension else fnt[:nc] >= 0
        if alive.all():
            # a disk the network cannot hold (the least squares leave it unbalanced)
            # becomes a rattler: the worst first
            res = (bmat @ fnt + rhs).reshape(3, n)
            rn = np.hypot(res[0], res[1]) + np.abs(res[2]) / r
            if rn.max() <= 1e-9 * float(np.abs(fnt[:nc]).mean()):
                return ci, cj, fnt, w
            worst = int(np.argmax(rn))
            if load is not None and worst == load[0]:
                return None
            alive = (ci != worst) & (cj != worst)
        alive = _prune(n, ci, cj, extra, alive=alive)
        log.debug("balance: %d tensile, %d contacts left", int((fnt[:nc] < 0).sum()),
                  int(alive.sum()))
    return None


def free_surface(packing: Packing, *, depth: float = 1.5, waviness: float = 0.5,
                 load=None, mu: float = 0.5, rng=None) -> Packing:
    """The packing without its top wall and the disks above a wavy surface, balanced again.

    Parameters
    ----------
    packing : a boxed packing (``box``, walls with the top wall, id -3), without loads.
    depth : mean depth of the surface below the top wall, in mean disk diameters.
    waviness : relative amplitude of the surface's sine (one period over 1-2 box widths).
    load : optional ``{"fx": N, "fy": N}`` applied through the centre of the new top-centre
        disk (the highest disk within 2 mean radii of the box's centre line), at its rim.
    mu : friction coefficient the Coulomb check of ``info["frac_sliding"]`` uses.
    rng : Generator or seed (the surface's phase and period).

    Returns
    -------
    Packing with disks renumbered 0..N-1 (``info["free_surface"]``: the removed count and
    the surface), the top wall and its contacts gone, and the contact forces (normal and
    tangential: the least change of the packing's) balanced in force and torque to
    round-off (``force_balance()``), the load included. Tensile contacts are kept
    (``info["frac_tensile"]``); Coulomb's bound is not enforced (``info["frac_sliding"]``:
    the share of compressive contacts beyond ``mu``); disks left with fewer than 2
    contacts, or that the network cannot hold, become rattlers.
    The load is in ``loads``.
    """
    if packing.box is None:
        raise ValueError("free_surface needs a boxed packing")
    if len(packing.loads):
        raise ValueError("free_surface: give the load here, not to the packing")
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    x0, y0, x1, _ = packing.box
    d = packing.disks
    x, y, r = (d[k].to_numpy(float) for k in (schema.X, schema.Y, schema.R))
    rm = float(r.mean())
    period = (x1 - x0) * g.uniform(1.0, 2.0)
    phase = g.uniform(0.0, 2 * np.pi)
    surf = y0 + 2 * rm * depth * (1 + waviness * np.sin(2 * np.pi * (x - x0) / period + phase))
    keep = y >= surf
    new_id = np.full(len(x), -1)
    new_id[keep] = np.arange(int(keep.sum()))
    p = np.column_stack([x[keep], y[keep]])
    rk = r[keep]
    n = len(p)
    c = packing.contacts
    ci0 = c[schema.I].to_numpy(int)
    cj0 = c[schema.J].to_numpy(int)
    ok = keep[ci0] & np.where(cj0 >= 0, keep[np.maximum(cj0, 0)], cj0 != TOP_WALL)
    ci = new_id[ci0[ok]]
    cj = np.where(cj0[ok] >= 0, new_id[np.maximum(cj0[ok], 0)], cj0[ok])
    f = c[[schema.FX, schema.FY]].to_numpy(float)[ok]
    walls = [w for w in packing.walls if w.id != TOP_WALL]
    wmap = {w.id: w for w in walls}
    nvec = _normals(p, ci, cj, walls)
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    fnt = np.concatenate([np.einsum("ij,ij->i", f, nvec), np.einsum("ij,ij->i", f, tvec)])
    # the least change of the forces that balances the open packing: without gravity an
    # open box holds no compressive self-stress, so some contacts turn tensile (kept,
    # info["frac_tensile"]); the load goes on the highest disk near the centre line
    weight = np.zeros_like(p)
    fload = None
    if load is not None:
        fload = np.array([float(load.get("fx", 0.0)), float(load.get("fy", 0.0))])
        deg = np.bincount(np.concatenate([ci, cj[cj >= 0]]), minlength=n)
        near = np.flatnonzero((np.abs(p[:, 0] - 0.5 * (x0 + x1)) < 2 * rm) & (deg >= 2))
        for top in near[np.argsort(p[near, 1] - rk[near])][:10]:
            res = _balanced(p, rk, ci, cj, walls, fnt, weight, (int(top), fload),
                            tension=True)
            if res is not None and np.isin(top, np.concatenate([res[0], res[1][res[1] >= 0]])):
                ci, cj, fnt, weight = res
                load_idx = np.array([int(top)])
                break
        else:
            raise ValueError("free_surface: no disk near the centre line carries the load")
    else:
        res = _balanced(p, rk, ci, cj, walls, fnt, weight, tension=True)
        if res is None:
            raise ValueError("free_surface: the balance failed")
        ci, cj, fnt, weight = res
    nc = len(ci)
    nvec = _normals(p, ci, cj, walls)
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    fn, ft = fnt[:nc], fnt[nc:]
    sliding = float(np.mean((np.abs(ft) > mu * fn) & (fn >= 0))) if nc else 0.0
    force = fn[:, None] * nvec + ft[:, None] * tvec
    live = np.hypot(*force.T) > 1e-9 * float(np.median(np.abs(fn))) if nc else fn > 0
    ci, cj, force = ci[live], cj[live], force[live]
    cpt, _, _ = _arms(p, rk, ci, cj, walls)
    contacts = contact_table(p, rk, ci, cj, cpt, force, list(wmap.values()))
    loads = empty_loads()
    if fload is not None:
        k = int(load_idx[0])
        u = fload / np.hypot(*fload)
        pt = p[k] - rk[k] * u
        loads = pd.DataFrame([{schema.LOAD: 0, schema.X: pt[0], schema.Y: pt[1],
                               schema.FX: fload[0], schema.FY: fload[1], schema.DISK: k}],
                             columns=LOAD_COLS).astype({schema.LOAD: np.int64,
                                                        schema.DISK: np.int64})
    disks = pd.DataFrame({schema.ID: np.arange(n, dtype=np.int64), schema.X: p[:, 0],
                          schema.Y: p[:, 1], schema.R: rk})
    info = {**packing.info, "free_surface": {"removed": int((~keep).sum()), "depth": depth,
                                             "waviness": waviness, "period_px": period,
                                             "phase": phase},
            "frac_tensile": float(np.mean(fn < 0)) if nc else 0.0, "frac_sliding": sliding}
    log.info("free_surface: %d disks removed, %d contacts left", int((~keep).sum()), len(ci))
    return Packing(disks=disks, contacts=contacts, walls=walls, box=packing.box, loads=loads,
                   info=info)
