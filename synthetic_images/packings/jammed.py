"""Jammed packings: harmonic soft disks in a walled box, minimised by L-BFGS and compressed to a
target overlap, with balanced contact forces."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import schema
from photoelastic.detect.walls import box_walls
from synthetic_images.packings.base import (
    LOAD_COLS,
    Packing,
    _disk_frame,
    _rng,
    contact_table,
    empty_loads,
)
from synthetic_images.packings.mechanics import (
    _add_friction,
    _arms,
    _balance_normal,
    _contacts_and_forces,
    _normals,
    _prune,
    _resolve_loads,
    _respond,
)
from synthetic_images.packings.static import is_segment, static_packing

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------
# jammed packings
# ----------------------------------------------------------------------------------

class _Energy:
    """Harmonic overlap energy (k = 1, px) of disks in a box, with constant external forces."""

    def __init__(self, r, box, fext):
        self.r = r
        self.box = box
        self.fext = fext
        self.skin = 0.3 * float(r.mean())
        self.cut = 2 * float(r.max()) + self.skin
        self.ref = None
        self.pairs = None

    def _pairs(self, p):
        if self.ref is None or np.max(np.abs(p - self.ref)) > 0.5 * self.skin:
            self.pairs = cKDTree(p).query_pairs(self.cut, output_type="ndarray")
            self.ref = p.copy()
        return self.pairs

    def __call__(self, flat):
        p = flat.reshape(-1, 2)
        r = self.r
        g = np.zeros_like(p)
        e = 0.0
        pr = self._pairs(p)
        if len(pr):
            i, j = pr[:, 0], pr[:, 1]
            dv = p[j] - p[i]
            d = np.sqrt((dv * dv).sum(1))
            ov = r[i] + r[j] - d
            m = ov > 0
            if m.any():
                i, j, dv, d, ov = i[m], j[m], dv[m], d[m], ov[m]
                e += 0.5 * float(ov @ ov)
                gv = (ov / d)[:, None] * dv      # dE/dp_i = +ov dv/d, dE/dp_j = -ov dv/d
                n = len(p)
                g[:, 0] += np.bincount(i, gv[:, 0], n) - np.bincount(j, gv[:, 0], n)
                g[:, 1] += np.bincount(i, gv[:, 1], n) - np.bincount(j, gv[:, 1], n)
        x0, y0, x1, y1 = self.box
        for col, lo, hi in ((0, x0, x1), (1, y0, y1)):
            a = r - (p[:, col] - lo)
            m = a > 0
            e += 0.5 * float(a[m] @ a[m])
            g[m, col] -= a[m]
            b = r - (hi - p[:, col])
            m = b > 0
            e += 0.5 * float(b[m] @ b[m])
            g[m, col] += b[m]
        if self.fext is not None:
            e -= float((self.fext * p).sum())
            g -= self.fext
        return e, g.ravel()


def _lbfgs(fun, x, *, gtol, maxiter, max_step, m=10):
    """Minimise fun(x) -> (f, grad) by L-BFGS with a capped step and Armijo backtracking.

    A small numpy implementation on purpose: scipy's L-BFGS-B spends most of its time in
    multithreaded BLAS calls that stall on a busy machine; elementwise numpy does not.
    Stops when max |grad| <= gtol, after maxiter steps, or when no step lowers f (round-off).
    """
    f, g = fun(x)
    hist: list[tuple[np.ndarray, np.ndarray, float]] = []
    for _ in range(maxiter):
        if np.abs(g).max() <= gtol:
            break
        q = g.copy()
        alphas = []
        for s_, y_, rho in reversed(hist):
            a = rho * float((s_ * q).sum())
            q -= a * y_
            alphas.append(a)
        if hist:
            s_, y_, _ = hist[-1]
            q *= float((s_ * y_).sum()) / float((y_ * y_).sum())
        for (s_, y_, rho), a in zip(hist, reversed(alphas)):
            b = rho * float((y_ * q).sum())
            q += (a - b) * s_
        d = -q
        gd = float((g * d).sum())
        if gd >= 0:
            hist.clear()
            d = -g
            gd = float((g * d).sum())
        big = np.abs(d).max()
        if big > max_step:
            d *= max_step / big
            gd *= max_step / big
        t = 1.0
        while True:
            xn = x + t * d
            fn, gn = fun(xn)
            if fn <= f + 1e-4 * t * gd or t < 1e-8:
                break
            t *= 0.5
        if fn > f and t < 1e-8:
            break       # at the round-off floor of f
        s_ = xn - x
        y_ = gn - g
        sy = float((s_ * y_).sum())
        if sy > 0:
            hist.append((s_, y_, 1.0 / sy))
            if len(hist) > m:
                hist.pop(0)
        x, f, g = xn, fn, gn
    return x


def _minimise(p, r, box, fext=None, *, gtol, maxiter=20000):
    en = _Energy(r, box, fext)
    x = _lbfgs(en, p.ravel().copy(), gtol=gtol, maxiter=maxiter,
               max_step=0.1 * float(r.mean()))
    return x.reshape(-1, 2)


def _overlaps(p, r, box):
    """Mean disk-disk overlap (px) and number of overlapping pairs."""
    pr = cKDTree(p).query_pairs(2 * r.max(), output_type="ndarray")
    if not len(pr):
        return 0.0, 0
    d = np.hypot(*(p[pr[:, 1]] - p[pr[:, 0]]).T)
    ov = r[pr[:, 0]] + r[pr[:, 1]] - d
    ov = ov[ov > 0]
    return (float(ov.mean()) if len(ov) else 0.0), len(ov)


def _radii(n, radii, fractions, polydispersity, g):
    if n < 2:
        raise ValueError(f"jammed: n must be >= 2, got {n}")
    if polydispersity > 0:
        mean = float(np.mean(radii))
        if polydispersity >= 1:
            raise ValueError(f"jammed: polydispersity must be < 1, got {polydispersity}")
        return g.uniform(mean * (1 - polydispersity), mean * (1 + polydispersity), n)
    radii = np.atleast_1d(np.asarray(radii, float))
    if np.any(radii <= 0):
        raise ValueError(f"jammed: radii must be positive, got {radii.tolist()}")
    if fractions is None:
        fractions = np.full(len(radii), 1.0 / len(radii))
    fractions = np.asarray(fractions, float)
    if len(fractions) != len(radii) or np.any(fractions < 0) or fractions.sum() <= 0:
        raise ValueError(f"jammed: fractions {fractions.tolist()} do not match radii")
    counts = np.floor(fractions / fractions.sum() * n).astype(int)
    counts[np.argmax(fractions)] += n - counts.sum()
    out = np.repeat(radii, counts)
    g.shuffle(out)
    return out


def jammed(n: int, *, radii=(20.0, 28.0), fractions=None, polydispersity: float = 0.0,
           aspect: float = 1.0, pressure: float = 0.1, overlap: float = 0.01, loads=None,
           friction: bool = True, mu: float = 0.5, rng=None, margin: float = 30.0,
           gravity: float = 0.0, free_surface: bool = False,
           z_target: float | None = None) -> Packing:
    """Jammed soft-disk packing in a walled box, balanced to round-off.

    Parameters
    ----------
    n : number of disks (2..~5000).
    radii : disk radii, px (bidisperse by default, 20 and 28 px).
    fractions : number fractions of ``radii`` (default equal).
    polydispersity : > 0: radii uniform in mean(radii) (1 +- polydispersity) instead.
    aspect : box width / height.
    pressure : mean disk-disk normal contact force of the unloaded packing, N (sets the
        force scale; 0.1 N across a diametric pair of an r = 25 px disk is fringe order
        4F/(pi R f_sigma) = 0.5 at its centre with the renderer defaults).
    overlap : target mean disk-disk overlap of the unloaded packing, in mean radii (the
        box is compressed or expanded until it is reached to +-10 %).
    loads : list of dicts ``{"disk": id or "top-centre", "fx": N, "fy": N}``. Each load acts
        at the rim point where the line through the centre along the force enters the
        disk (so it exerts no torque); "top-centre" is the disk nearest the top wall within
        2 mean radii of the box's centre line among those resting on two disks that cradle
        the force (one each side of its line of action). See ``friction`` for how
        the packing carries them. A load on a rattler is an error. A line load (a rigid
        bar) is ``{"x0", "y0", "x1", "y1": px, "force": total N}`` with an optional
        direction (``"fx", "fy"`` or ``"angle"``; default normal to the segment, into the
        packing): see :func:`synthetic_images.packings.static.resolve_segments`. With the
        physical options below, ``loads`` may also be a function of the unloaded packing
        (a Packing in N, ids as its disks) returning that list (loads sized or placed on the
        packing the options made; ``info["loads_resolved"]`` records what it returned).
    friction : True: add a random frictional self-stress (tangential forces with zero net
        force and torque per disk), scaled so |f_t| <= mu f_n everywhere (0.9 mu f_n at the
        most constrained contact), and carry loads by the frictional elastic response of
        the jammed network (tangential stiffness 0.5 of the normal; positions unchanged;
        see ``_respond``). If the network cannot carry a load (it would have to
        rearrange), the pressure is doubled until it can, logged and recorded as
        ``info["pressure_used"]``: with friction this was not needed for loads up to
        ~30x the mean contact force in the tests; without friction it often is.
        False: central normal forces only, loads carried by normal springs alone.
    mu : friction coefficient for the Coulomb bound.
    rng : Generator or seed.
    margin : px between the image origin and the box's inner faces (x0 = y0 = margin).
    gravity : weight per unit disk area, N/px^2, along +y (down the image); disk k weighs
        ``gravity * pi r_k^2`` N (truth disks column ``weight``). 0 (default): none.
    free_surface : no top wall: the top is the packing's own boundary (needs ``gravity``;
        ``overlap`` is then the mean overlap the packing settles to under its weight).
    z_target : with friction, open the weakest contacts (re-solving the equilibrium each
        time) until the mean coordination reaches this or the network would fail: nearly
        isostatic frictional packings (see
        :func:`synthetic_images.packings.static.static_packing`). None: no thinning.

    With ``gravity``, ``free_surface``, ``z_target`` or a line load given, the forces are
    the static equilibrium of :func:`synthetic_images.packings.static.static_packing`
    (the packing settled under its weight, friction, then the loads by the elastic
    response of the contact network); without them the packing is what it always was, bit
    for bit.

    Returns
    -------
    Packing with ``walls`` = the 4 box walls (3 with a free surface), rattlers kept as disks
    without contacts (removed under gravity). Every disk balances in force and torque to
    ``BALANCE_TOL`` of its mean force (its weight included).
    """
    g = _rng(rng)
    r = _radii(int(n), radii, fractions, polydispersity, g)
    if not aspect > 0:
        raise ValueError(f"jammed: aspect must be positive, got {aspect}")
    if not pressure > 0 or not overlap > 0:
        raise ValueError("jammed: pressure and overlap must be positive")
    area = float(np.sum(np.pi * r * r))
    rmean = float(r.mean())
    target = overlap * rmean

    def box_for(phi):
        h = np.sqrt(area / phi / aspect)
        return (margin, margin, margin + aspect * h, margin + h)

    phi = 0.87       # start above jamming: over-compressed states minimise fast
    box = box_for(phi)
    w, h = box[2] - box[0], box[3] - box[1]
    p = np.column_stack([g.uniform(box[0] + r, box[2] - r), g.uniform(box[1] + r, box[3] - r)])
    gtol = 3e-3 * target
    history = []
    slope = 0.5 * rmean       # d(mean overlap)/d(phi), refined by secant steps
    for _ in range(40):
        p = _minimise(p, r, box, gtol=gtol)
        ov, npairs = _overlaps(p, r, box)
        jam = npairs >= n and ov > 0.05 * target
        if jam:
            history.append((phi, ov))
            if abs(ov - target) < 0.1 * target:
                break
            if len(history) >= 2:
                (p1, o1), (p2, o2) = history[-2], history[-1]
                if abs(p2 - p1) > 1e-9 and (o2 - o1) / (p2 - p1) > 0:
                    slope = (o2 - o1) / (p2 - p1)
            new = phi + float(np.clip((target - ov) / slope, -0.02, 0.02))
        else:
            new = phi + 0.01
        scale = np.sqrt(phi / new)
        p = box[:2] + (p - box[:2]) * scale
        phi = new
        box = box_for(phi)
    else:
        log.warning("jammed: mean overlap %.3g px did not reach the target %.3g px", ov, target)
    del w, h
    walls = box_walls(left=box[0], right=box[2], top=box[1], bottom=box[3])

    # force scale from the unloaded packing: internal force = k * overlap with k = 1 px^-1
    ci, cj, cov = _contacts_and_forces(p, r, box, walls, np.zeros(0, int), tol=1e-9 * rmean)
    if (_balance_normal(len(p), ci, cj, _normals(p, ci, cj, walls), cov, 0 * p) < 0).any():
        # the balance correction is of the size of the minimiser's residual (gtol, 3e-3 of
        # the target overlap): it turned weak contacts tensile, and opening them left
        # load-bearing disks with too few contacts, whose removal as rattlers unbalanced
        # their neighbours in cascade, down to 0 contacts for some seeds. Polished to 1e-6
        # the weak contacts are resolved. Only then: packings whose correction keeps every
        # contact compressive stay as they were (the ground truth of recorded benchmarks).
        p = _minimise(p, r, box, gtol=1e-6 * target)
        ci, cj, cov = _contacts_and_forces(p, r, box, walls, np.zeros(0, int),
                                           tol=1e-9 * rmean)
    dmask = cj >= 0
    if not dmask.any():
        raise ValueError(f"jammed: n={n} gave no contacts (box did not jam)")
    scale = pressure / float(cov[dmask].mean())      # N per internal force unit
    if (gravity or free_surface or z_target is not None or callable(loads)
            or any(map(is_segment, loads or []))):
        return static_packing(p, r, box, walls, scale=scale, loads=loads, friction=friction,
                              mu=mu, gravity=gravity, free_surface=free_surface,
                              z_target=z_target, overlap=overlap, pressure=pressure, g=g)

    info = {"pressure_used": pressure}
    carrying = np.zeros(len(p), bool)
    carrying[ci] = True
    carrying[cj[cj >= 0]] = True
    specs = _resolve_loads(loads, p, r, box, carrying, ci, cj)
    fext = np.zeros_like(p)
    for disk, f in specs:
        fext[disk] += f / scale
    load_idx = np.array([d for d, _ in specs], int)
    if specs and not carrying[load_idx].all():
        raise ValueError("jammed: a load is on a rattler (a disk without contacts)")
    for _ in range(10):
        nvec = _normals(p, ci, cj, walls)
        fn = _balance_normal(len(p), ci, cj, nvec, cov, 0 * fext)
        neg = fn < 0
        if not neg.any():
            break
        # a contact the correction would make tensile carries ~nothing: open it
        alive = _prune(len(p), ci, cj, load_idx, alive=~neg)
        ci, cj, cov = ci[alive], cj[alive], cov[alive]
    else:
        log.warning("jammed: %d contacts stay tensile after the balance correction (min %.3g)",
                    int(neg.sum()), float(fn.min()))
    if not (cj >= 0).any():
        raise ValueError(f"jammed: n={n} lost every contact in the balance correction "
                         "(the minimised packing is not jammed)")
    cpt, arm_i, arm_j = _arms(p, r, ci, cj, walls)
    ft = np.zeros_like(fn)
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    if friction:
        # a random frictional self-stress of the unloaded packing
        fn, ft, tvec = _add_friction(len(p), ci, cj, nvec, arm_i, arm_j, fn, mu, g)
    if specs:
        # a load far above the pressure can need rearrangements the fixed network cannot
        # make (contacts open in cascade and the balance fails): then raise the force
        # scale of the unloaded packing (the pressure) until the network carries the load
        for attempt in range(8):
            lift = 2.0 ** attempt
            alive, fn1, ft1, ok = _respond(len(p), ci, cj, nvec, arm_i, arm_j, fn * lift,
                                           ft * lift, fext, load_idx,
                                           mu=mu if friction else 0.0, frictional=friction)
            if ok:
                break
        else:
            # an unbalanced packing is no ground truth (a loaded disk left without contacts
            # renders as one lone Flamant load)
            raise ValueError(f"jammed: the contact network cannot carry the loads even at "
                             f"{lift:g} x the pressure; lower the loads or raise the pressure")
        if lift > 1:
            log.warning("jammed: loads far above the pressure: pressure raised %g x to "
                        "%.3g N so the contact network carries them", lift, pressure * lift)
        info["pressure_used"] = pressure * lift
        ci, cj, nvec, tvec, fn, ft = (a[alive] for a in (ci, cj, nvec, tvec, fn1, ft1))
        fn, ft = fn / lift, ft / lift
        fext = fext / lift
        cpt, arm_i, arm_j = _arms(p, r, ci, cj, walls)
        scale = scale * lift
    force = (fn[:, None] * nvec + ft[:, None] * tvec) * scale
    # contacts left with round-off forces (the load response unloaded them) are open
    fmag = np.hypot(force[:, 0], force[:, 1])
    keep = fmag > 1e-9 * float(np.median(fmag)) if len(fmag) else fmag > 0
    ci, cj, cpt, force = ci[keep], cj[keep], cpt[keep], force[keep]

    # gaps from geometry (negative = overlap)
    contacts = contact_table(p, r, ci, cj, cpt, force, walls)
    load_rows = []
    for k, (disk, f) in enumerate(specs):
        u = f / np.hypot(*f)
        pt = p[disk] - r[disk] * u
        load_rows.append({schema.LOAD: k, schema.X: pt[0], schema.Y: pt[1], schema.FX: f[0],
                          schema.FY: f[1], schema.DISK: disk})
    loads_df = pd.DataFrame(load_rows, columns=LOAD_COLS) if load_rows else empty_loads()
    if len(loads_df):
        loads_df = loads_df.astype({schema.LOAD: np.int64, schema.DISK: np.int64})
    pk = Packing(disks=_disk_frame(p[:, 0], p[:, 1], r), contacts=contacts, walls=walls,
                 box=(float(box[0]), float(box[1]), float(box[2]), float(box[3])),
                 loads=loads_df, info=info)
    return pk
