"""Physical scenes of a jammed packing: gravity, a free surface and line loads (rigid bars).

:func:`static_packing` takes the geometry :func:`synthetic_images.packings.jammed` made and
solves the static equilibrium of its contact network under the disks' weights, the walls
(or a free surface) and point or line loads (normal and tangential contact springs, Coulomb
friction with sliding contacts iterated, contacts that would pull open removed, scipy sparse
LU: :func:`.response.respond`).

Conventions
    - Gravity points down the image (+y). ``gravity`` is the weight per unit disk area,
      N/px^2: disk k weighs ``gravity * pi r_k^2`` N at its centre (truth disks column
      ``weight``, which ``force_balance`` includes in the net force).
    - Free surface: the box has no top wall (the truth walls have no id -3); the packing
      settles under its weight with the top face gone, so its top is its own boundary.
    - Rattlers: with gravity a disk left without a contact cannot hold its weight and is
      removed (``info["rattlers_removed"]``); without gravity rattlers stay, contactless.
    - Line loads (``{"x0", "y0", "x1", "y1", "force"}``): :func:`resolve_segments`.
    - Friction acts at disk-disk and disk-wall contacts alike (one mu); bars push along
      their direction only.

Mean coordination (:func:`coordination`): over the disks with at least one contact, each
wall contact counted twice, as if the wall were a disk (``z``): then the isostatic values are
exactly 3 (frictional: 2 unknowns per contact, 3 equations per disk) and 4 (frictionless:
1 and 2); ``z_walls_once`` counts a wall contact once (the neighbours a disk sees).
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.detect.walls import Wall
from synthetic_images.packings.bars import (
    SEGMENT,
    _bar_geometry,
    _BarEnergy,
    _indentation,
    is_segment,
    resolve_segments,
)
from synthetic_images.packings.base import LOAD_COLS, Packing, _disk_frame, contact_table
from synthetic_images.packings.mechanics import (
    WEIGHT,
    _add_friction,
    _arms,
    _normals,
    _resolve_loads,
    geometric_contacts,
)
from synthetic_images.packings.response import Bars, respond

log = logging.getLogger(__name__)

#: top wall id (photoelastic.detect.box_walls)
TOP_WALL = -3

#: L-BFGS steps allowed for settling (a marginal packing under gravity can flow for long)
SETTLE_MAXITER = 8000


def coordination(contacts: pd.DataFrame, n: int) -> dict:
    """Mean coordination of a packing's force-carrying contacts.

    Parameters
    ----------
    contacts : contacts table (i, j; j < 0 a wall).
    n : number of disks.

    Returns
    -------
    dict: ``z`` (walls counted twice: isostatic 3 frictional, 4 frictionless),
    ``z_walls_once``, ``n_carrying`` (disks with a contact), ``n_disk_contacts``,
    ``n_wall_contacts``.
    """
    i = contacts[schema.I].to_numpy(int)
    j = contacts[schema.J].to_numpy(int)
    d = j >= 0
    has = np.zeros(n, bool)
    has[i] = True
    has[j[d]] = True
    nc = int(has.sum())
    ndd, nw = int(d.sum()), int((~d).sum())
    return {"z": 2.0 * (ndd + nw) / nc if nc else 0.0,
            "z_walls_once": (2.0 * ndd + nw) / nc if nc else 0.0,
            "n_carrying": nc, "n_disk_contacts": ndd, "n_wall_contacts": nw}


def _drop_disks(p, r, keep):
    """Positions and radii of the kept disks, and the old -> new index map (-1: dropped)."""
    new = np.full(len(p), -1, int)
    new[keep] = np.arange(int(keep.sum()))
    return p[keep], r[keep], new


class _Sinks(Exception):
    """A disk moved farther than allowed while the packing settled."""


def _settle(p, r, box, walls, c_int, *, gtol, fpoint=None, segs=(), bar_force=None,
            k_bar=1.0, max_move=None):
    """Soft disks (k = 1) minimised under weights ``c_int pi r^2`` (internal units), point
    loads ``fpoint`` and bars, in the box (without its top face when the walls have no top
    wall). Returns positions and the bars' displacements; raises ``_Sinks`` as soon as a disk
    is ``max_move`` px from its start (a sinking intruder takes long to come to rest)."""
    from synthetic_images.packings.jammed import _Energy, _lbfgs  # jammed calls this module

    x0, y0, x1, y1 = box
    top = y0 if any(w.id == TOP_WALL for w in walls) else -np.inf
    fext = np.column_stack([np.zeros(len(p)), c_int * np.pi * r * r])
    if fpoint is not None:
        fext = fext + fpoint
    base = _Energy(r, (x0, top, x1, y1), fext)
    x = p.ravel().copy()
    fun = base
    if segs:
        fun = _BarEnergy(base, list(segs), np.asarray(bar_force, float), k_bar)
        gaps = []
        for s in segs:
            dist, along = _bar_geometry(p, s)
            gaps.append(float(np.min(np.where(along & (dist > 0), dist - r, np.inf))))
        x = np.concatenate([x, gaps])
    start = p.copy()

    def watched(v):
        if max_move is not None:
            d = v[:2 * len(p)].reshape(-1, 2) - start
            if float(np.max(d[:, 0] ** 2 + d[:, 1] ** 2)) > max_move ** 2:
                raise _Sinks
        return fun(v)

    x = _lbfgs(watched, x, gtol=gtol, maxiter=SETTLE_MAXITER,
               max_step=0.1 * float(r.mean()))
    resid = float(np.abs(fun(x)[1]).max())
    if resid > 1e3 * gtol:
        # a marginal packing that flows under its weight (or the loads) for longer than the
        # budget: no settled state to balance
        raise ValueError(f"jammed: the packing did not settle within {SETTLE_MAXITER} "
                         f"steps (largest residual force {resid:.3g}, internal units); try "
                         "another seed or a larger overlap")
    return x[:2 * len(p)].reshape(-1, 2), x[2 * len(p):]


def _mean_overlap(p, r):
    _, _, ov = geometric_contacts(p, r, [], 0.0)
    return float(ov.mean()) if len(ov) else 0.0


class _State:
    """A contact network and its forces (internal units), bars included."""

    def __init__(self, p, r, walls, tol):
        self.ci, self.cj, self.cov = geometric_contacts(p, r, walls, tol)
        self.nvec = _normals(p, self.ci, self.cj, walls)
        self.cpt, self.arm_i, self.arm_j = _arms(p, r, self.ci, self.cj, walls)
        c = len(self.ci)
        self.fn = self.cov.copy()
        self.ft = np.zeros(c)
        self.alive = np.ones(c, bool)
        self.sliding = np.zeros(c, bool)
        self.bars: Bars | None = None
        self.a = np.zeros(0)
        self.bar_alive = np.zeros(0, bool)

    def solve(self, n, keep, *, fpoint, fbody, load_idx, mu, frictional):
        """:func:`respond` on the contacts ``keep`` (and the alive bar contacts) from the
        current forces; the state is updated when it succeeds. Returns the Response."""
        idx = np.flatnonzero(keep)
        bars = None
        bidx = np.flatnonzero(self.bar_alive)
        if self.bars is not None:
            bars = self.bars.subset(self.bar_alive)
        res = respond(n, self.ci[idx], self.cj[idx], self.nvec[idx], self.arm_i[idx],
                      self.arm_j[idx], self.fn[idx], self.ft[idx], fpoint=fpoint,
                      fbody=fbody, load_idx=load_idx, bars=bars,
                      a0=self.a[bidx] if bars is not None else None, mu=mu,
                      frictional=frictional)
        if res.ok:
            c = len(self.ci)
            self.fn, self.ft = np.zeros(c), np.zeros(c)
            self.fn[idx], self.ft[idx] = res.fn, res.ft
            self.alive = np.zeros(c, bool)
            self.alive[idx] = res.alive
            self.sliding = np.zeros(c, bool)
            self.sliding[idx] = res.sliding
            if bars is not None:
                self.a = np.zeros(len(self.a))
                self.a[bidx] = res.bar_force
                alive = np.zeros(len(self.a), bool)
                alive[bidx] = res.bar_alive
                self.bar_alive = alive
        return res


def _thin(n, st: _State, *, z_target, solve_kw):
    """Open the weakest disk-disk contacts in small batches (2 % of them, halved when a batch
    fails), re-solving the equilibrium each time, until the mean coordination reaches
    ``z_target`` or 20 contacts have each failed to open alone (the network could not carry
    its loads without them; the weakest others are tried first): the last state that
    carried its loads is kept."""
    frac = 0.02
    failed: set[int] = set()     # contacts that could not open alone
    for _ in range(400):
        a = st.alive
        has = np.zeros(n, bool)
        has[st.ci[a]] = True
        has[st.cj[a & (st.cj >= 0)]] = True
        nc = int(has.sum())
        excess = int(np.floor((2.0 * int(a.sum()) / max(nc, 1) - z_target) * nc / 2.0))
        if excess <= 0:
            return
        dd = np.flatnonzero(a & (st.cj >= 0))
        dd = dd[np.argsort(st.fn[dd], kind="stable")]
        dd = dd[~np.isin(dd, list(failed))]
        k = max(1, min(excess, int(np.ceil(frac * len(dd)))))
        if not len(dd) or len(failed) >= 20:
            return
        keep = a.copy()
        keep[dd[:k]] = False
        before = (st.fn.copy(), st.ft.copy(), st.alive.copy(), st.sliding.copy(),
                  st.a.copy(), st.bar_alive.copy())
        res = st.solve(n, keep, **solve_kw)
        # a cascade of openings (more than the batch again) or a collapsing prestress (a
        # closed box without gravity balances trivially once every contact is open) is no
        # thinning of the packing: undone, as a failure
        ok = res.ok and int(keep.sum() - st.alive.sum()) <= k \
            and float(st.fn.sum()) >= 0.5 * float(before[0].sum())
        if not ok:
            if res.ok:
                st.fn, st.ft, st.alive, st.sliding, st.a, st.bar_alive = before
            if k == 1:
                failed.add(int(dd[0]))
            frac /= 2.0


def _bars(segs, p, force_scale):
    """Bars of the resolved segments, totals in internal units (N / force_scale)."""
    if not segs:
        return None
    return Bars(disk=np.concatenate([s["disks"] for s in segs]),
                bar=np.concatenate([np.full(len(s["disks"]), b) for b, s in enumerate(segs)]),
                dirs=np.concatenate([np.tile(s["dir"], (len(s["disks"]), 1)) for s in segs]),
                arms=np.concatenate([s["points"] - p[s["disks"]] for s in segs]),
                total=np.array([s["force"] for s in segs]) / force_scale)


def _settled_with_loads(p, r, box, walls, c_int, *, points, segs, scale, tol, gtol, n):
    """Path 'settled': the soft disks minimised under weights, point loads and bars (the
    rearrangement a fixed network cannot make), then balanced exactly by the frictionless
    response from the overlap forces. Returns positions, the state and the segments (as
    pressed at the minimum)."""
    fpoint = np.zeros((n, 2))
    for disk, f in points:
        fpoint[disk] += f / scale
    forces = np.array([s["force"] for s in segs]) / scale
    for s in segs:
        if not np.allclose(s["dir"], s["normal"], atol=1e-9):
            raise ValueError("jammed: an oblique line load needs the frictional response; "
                             "the settled path pushes bars along their normal")
    limit = 0.5 * float(r.mean())
    try:
        p, delta = _settle(p, r, box, walls, c_int, gtol=gtol, fpoint=fpoint, segs=segs,
                           bar_force=forces, max_move=limit)
    except _Sinks:
        # a load above the packing's bearing capacity: the loaded disks or the bar sink
        # into it (an intruder penetrating a bed), no static scene
        raise ValueError(f"jammed: the packing does not bear the loads (a disk moved more "
                         f"than {limit:.3g} px, half a mean radius, settling under them); "
                         "lower the loads") from None
    st = _State(p, r, walls, tol)
    if segs:
        h = _indentation(p, r, segs, delta)
        new = []
        for b, s in enumerate(segs):
            k = np.flatnonzero(h[b] > tol)
            new.append({**s, "disks": k, "points": p[k] - r[k, None] * s["normal"][None, :]})
        segs = new
        st.bars = _bars(segs, p, scale)
        st.a = np.concatenate([h[b][s["disks"]] for b, s in enumerate(segs)])
        st.bar_alive = np.ones(len(st.a), bool)
    return p, st, segs, fpoint


def static_packing(p: np.ndarray, r: np.ndarray, box, walls: list[Wall], *, scale: float,
                   loads, friction: bool, mu: float, gravity: float, free_surface: bool,
                   z_target: float | None, overlap: float, pressure: float,
                   g: np.random.Generator) -> Packing:
    """Static equilibrium of a jammed geometry under gravity, walls and point/line loads.

    Steps: (1) with gravity the soft disks settle under their weight (the energy minimised
    again, harmonic k = 1 overlaps, in the closed box or, with a free surface, without its
    top face; there ``overlap`` is the mean overlap the settled packing reaches, which sets
    the force unit: forces scale with ``gravity``, overlaps with gravity / stiffness). (2)
    The normal forces k x overlap are balanced exactly, weights included, by the
    frictionless response from them (contacts that would turn tensile open). (3) With
    friction a random frictional self-stress within Coulomb (as ``jammed``). (4) With
    ``z_target`` the weakest contacts open (:func:`_thin`). (5) The loads:

    - "response" path: the quasi-static (frictional) elastic response of the network
      (:func:`.response.respond`), weights in every balance; without gravity (closed box) a
      load the network cannot carry raises the prestress (``pressure``) as ``jammed`` does;
    - "settled" path, when the network cannot carry the loads without rearranging: the
      soft disks minimised under weights and loads (bars as rigid bodies pushed with their
      force), the overlap forces balanced exactly, then (2)-(4) on that network; a load that
      makes a disk move more than half a mean radius (it sinks in: above the packing's
      bearing capacity) is an error. ``info["load_path"]`` says which.

    Parameters
    ----------
    p, r : (N, 2) centres and (N,) radii of the jammed packing, px.
    box : (x0, y0, x1, y1) inner faces of the box it was compressed in.
    walls : the box's 4 walls.
    scale : N per internal force unit of the jammed packing (internal force = overlap, px).
    loads : point load specs (``jammed``) and segment specs (:func:`resolve_segments`) in
        one list: the truth load rows are numbered in that order, a segment giving one row
        per pressed disk.
    friction, mu : frictional contacts (walls too) with Coulomb coefficient mu, or
        frictionless normal springs.
    gravity : weight per unit disk area, N/px^2 (0: none).
    free_surface : no top wall (needs gravity).
    z_target : mean coordination to thin to (None: no thinning).
    overlap : with a free surface, the settled mean overlap, mean radii.
    pressure : mean disk-disk force of the jammed packing, N.
    g : random generator (the frictional self-stress).

    Returns
    -------
    Packing; ``info`` holds the physics (gravity, free_surface, mu, friction, mean
    coordination, sliding fraction, load path, segments with their pressed disks and split).
    """
    if gravity < 0:
        raise ValueError(f"jammed: gravity must be >= 0, got {gravity}")
    if free_surface and not gravity > 0:
        raise ValueError("jammed: a free surface needs gravity (an open box without it holds "
                         "no force)")
    rmean = float(r.mean())
    tol = 1e-9 * rmean
    info: dict = {"pressure_used": pressure}
    if free_surface:
        walls = [w for w in walls if w.id != TOP_WALL]
    n = len(p)
    target = overlap * rmean
    gtol = 1e-5 * target          # the exact balance comes after, from the response
    c_int = gravity / scale
    if gravity > 0:
        if free_surface:
            c_int = target / (0.5 * np.pi * rmean ** 2 * np.sqrt(n))
            for _ in range(12):
                p, _ = _settle(p, r, box, walls, c_int, gtol=gtol)
                ov = _mean_overlap(p, r)
                if abs(ov - target) < 0.05 * target:
                    break
                c_int *= target / max(ov, 1e-3 * target)
            else:
                log.warning("static: settled mean overlap %.3g px, target %.3g px", ov, target)
            scale = gravity / c_int
            info["pressure_used"] = 0.0
        else:
            p, _ = _settle(p, r, box, walls, c_int, gtol=gtol)
    fbody = np.column_stack([np.zeros(n), c_int * np.pi * r * r])
    mu_eff = mu if friction else 0.0

    def prepare(st, fpoint, load_idx):
        """Steps (2)-(4) on a state whose forces are the overlaps."""
        ok = st.solve(n, st.alive, fpoint=fpoint, fbody=fbody, load_idx=load_idx, mu=0.0,
                      frictional=False).ok
        if not ok:
            raise ValueError("jammed: the settled packing does not balance (its contact "
                             "network cannot hold the weights and loads)")
        if friction:
            a = st.alive
            fn, ft, _ = _add_friction(n, st.ci[a], st.cj[a], st.nvec[a], st.arm_i[a],
                                      st.arm_j[a], st.fn[a], mu, g)
            st.fn[a], st.ft[a] = fn, ft
        if z_target is not None:
            _thin(n, st, z_target=z_target,
                  solve_kw={"fpoint": fpoint, "fbody": fbody, "load_idx": load_idx, "mu": mu_eff,
                            "frictional": friction})

    st = _State(p, r, walls, tol)
    prepare(st, np.zeros((n, 2)), np.zeros(0, int))
    carrying = np.zeros(n, bool)
    carrying[st.ci[st.alive]] = True
    carrying[st.cj[st.alive & (st.cj >= 0)]] = True
    if callable(loads):
        specs = [dict(q) for q in loads(_view(p, r, box, walls, st, scale))]
        info["loads_resolved"] = [{k: v.item() if isinstance(v, np.generic) else v
                                   for k, v in q.items()} for q in specs]
    else:
        specs = list(loads or [])
    point_specs = [s for s in specs if not is_segment(s)]
    seg_specs = [s for s in specs if is_segment(s)]
    points = _resolve_loads(point_specs, p, r, box, carrying, st.ci[st.alive],
                            st.cj[st.alive])
    segs = resolve_segments(seg_specs, p, r, carrying)
    load_idx = np.array([d for d, _ in points], int)
    if points and not carrying[load_idx].all():
        raise ValueError("jammed: a load is on a rattler (a disk without contacts)")
    path = "none"
    if points or segs:
        path = "response"
        fpoint = np.zeros((n, 2))
        for disk, f in points:
            fpoint[disk] += f / scale
        base = (st.fn.copy(), st.ft.copy(), st.alive.copy())
        # without gravity (a closed box) a load the network cannot carry raises the
        # prestress, as jammed does; with gravity the prestress is the weights: no lift
        for attempt in range(1 if gravity > 0 else 8):
            lift = 2.0 ** attempt
            st.fn, st.ft, st.alive = base[0] * lift, base[1] * lift, base[2].copy()
            st.bars = _bars(segs, p, scale)
            st.a = np.zeros(0 if st.bars is None else len(st.bars.disk))
            st.bar_alive = np.ones(len(st.a), bool)
            res = st.solve(n, st.alive, fpoint=fpoint, fbody=fbody, load_idx=load_idx,
                           mu=mu_eff, frictional=friction)
            if res.ok:
                break
        if res.ok and lift > 1:
            log.warning("jammed: loads far above the pressure: pressure raised %g x to "
                        "%.3g N so the contact network carries them", lift, pressure * lift)
            info["pressure_used"] = pressure * lift
        if not res.ok:
            path = "settled"
            log.info("jammed: the contact network cannot carry the loads without rearranging: "
                     "the packing settles under them")
            p, st, segs, fpoint = _settled_with_loads(p, r, box, walls, c_int, points=points,
                                                      segs=segs, scale=scale, tol=tol,
                                                      gtol=gtol, n=n)
            prepare(st, fpoint, load_idx)
    info["load_path"] = path
    return _packing(p, r, box, walls, st, fbody, scale, specs, points, segs, info,
                    gravity=gravity, free_surface=free_surface, friction=friction, mu=mu_eff,
                    z_target=z_target)


def _view(p, r, box, walls, st: _State, scale) -> Packing:
    """The unloaded state as a Packing in N (every disk kept, ids = positions)."""
    a = st.alive
    tvec = np.column_stack([-st.nvec[a, 1], st.nvec[a, 0]])
    force = (st.fn[a, None] * st.nvec[a] + st.ft[a, None] * tvec) * scale
    return Packing(disks=_disk_frame(p[:, 0], p[:, 1], r),
                   contacts=contact_table(p, r, st.ci[a], st.cj[a], st.cpt[a], force, walls),
                   walls=list(walls), box=(float(box[0]), float(box[1]), float(box[2]),
                                           float(box[3])))


def _packing(p, r, box, walls, st: _State, fbody, scale, specs, points, segs, info, *,
             gravity, free_surface, friction, mu, z_target) -> Packing:
    """The Packing of a solved state (N), rattlers removed under gravity."""
    alive = st.alive
    tvec = np.column_stack([-st.nvec[:, 1], st.nvec[:, 0]])
    force = (st.fn[:, None] * st.nvec + st.ft[:, None] * tvec) * scale
    fmag = np.hypot(force[:, 0], force[:, 1])
    # contacts left with round-off forces are open (as in jammed)
    keep_c = alive & (fmag > 1e-9 * float(np.median(fmag[alive]))) if alive.any() else alive
    ci, cj, cpt, force = st.ci[keep_c], st.cj[keep_c], st.cpt[keep_c], force[keep_c]
    n_slide = int(st.sliding[keep_c].sum())
    loads_df, seg_info = _load_rows(specs, points, segs, st.a * scale, st.bar_alive, p, r)
    weight = fbody[:, 1] * scale
    extra = {}
    if gravity > 0:
        # a disk without a contact cannot hold its weight: it is no part of the static scene
        has = np.zeros(len(p), bool)
        has[ci] = True
        has[cj[cj >= 0]] = True
        info["rattlers_removed"] = int((~has).sum())
        if not has.all():
            p, r, new = _drop_disks(p, r, has)
            ci, cj = new[ci], np.where(cj >= 0, new[np.maximum(cj, 0)], cj)
            weight = weight[has]
            if len(loads_df):
                loads_df[schema.DISK] = new[loads_df[schema.DISK].to_numpy(int)]
            for s in seg_info:
                s["candidates"] = [int(new[d]) for d in s["candidates"] if new[d] >= 0]
                s["pressed"] = [int(new[d]) for d in s["pressed"]]
        extra[WEIGHT] = weight
    contacts = contact_table(p, r, ci, cj, cpt, force, walls)
    info.update({"gravity": float(gravity), "free_surface": bool(free_surface),
                 "friction": bool(friction), "mu": float(mu), **coordination(contacts, len(p)),
                 "z_isostatic": 3.0 if friction else 4.0,
                 "z_counting": "disks with a contact; a wall contact counts twice (as if the "
                               "wall were a disk), so isostatic is 3 frictional, 4 frictionless",
                 "z_target": z_target, "frac_sliding": n_slide / max(len(contacts), 1),
                 "force_unit_N": float(scale)})
    if seg_info:
        info["segments"] = seg_info
    return Packing(disks=_disk_frame(p[:, 0], p[:, 1], r, extra), contacts=contacts,
                   walls=walls, box=(float(box[0]), float(box[1]), float(box[2]),
                                     float(box[3])), loads=loads_df, info=info)


def _load_rows(specs, points, segs, bar_force, bar_alive, p, r):
    """The truth loads table (rows in spec order, a segment one row per pressed disk, N) and
    the segments' records for ``info``."""
    rows: list[dict] = []
    seg_info = []
    pi = si = lo = 0
    for k, spec in enumerate(specs):
        if is_segment(spec):
            s = segs[si]
            m = len(s["disks"])
            a_k = bar_force[lo:lo + m]
            on = bar_alive[lo:lo + m] & (a_k > 0)
            ids = []
            for disk, pt, f in zip(s["disks"][on], s["points"][on], a_k[on]):
                ids.append(len(rows))
                rows.append({schema.LOAD: len(rows), schema.X: pt[0], schema.Y: pt[1],
                             schema.FX: f * s["dir"][0], schema.FY: f * s["dir"][1],
                             schema.DISK: int(disk), SEGMENT: k})
            seg_info.append({"spec": k, **{q: s[q] for q in ("x0", "y0", "x1", "y1", "force",
                                                            "reach")},
                             "dir": s["dir"].tolist(), "normal": s["normal"].tolist(),
                             "candidates": s["disks"].tolist(), "load_rows": ids,
                             "pressed": s["disks"][on].tolist(), "split": a_k[on].tolist()})
            si += 1
            lo += m
        else:
            disk, f = points[pi]
            u = f / np.hypot(*f)
            pt = p[disk] - r[disk] * u
            rows.append({schema.LOAD: len(rows), schema.X: pt[0], schema.Y: pt[1],
                         schema.FX: f[0], schema.FY: f[1], schema.DISK: disk, SEGMENT: -1})
            pi += 1
    cols = LOAD_COLS + ([SEGMENT] if segs else [])
    df = pd.DataFrame(rows, columns=cols)
    df = df.astype({schema.LOAD: np.int64, schema.DISK: np.int64,
                    **({SEGMENT: np.int64} if segs else {})})
    return df, seg_info
