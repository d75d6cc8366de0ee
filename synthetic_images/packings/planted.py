"""Planted chains: contact paths along given curves carrying a chosen force, the rest of the
packing rebalanced around them."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import scipy.sparse
import scipy.sparse.linalg
from scipy.spatial import cKDTree

from photoelastic import schema
from synthetic_images.packings.base import CHAIN, CHAIN_ORDER, LOAD_COLS, Packing, _rng, empty_loads
from synthetic_images.packings.mechanics import _lsqr_y, equilibrium_matrix

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------
# planted chains
# ----------------------------------------------------------------------------------

def _project(points: np.ndarray, curve: np.ndarray):
    """Distance of points to a polyline, arc length of the foot, unit tangent there."""
    a = curve[:-1]
    seg = curve[1:] - curve[:-1]
    ln = np.hypot(seg[:, 0], seg[:, 1])
    ok = ln > 0
    a, seg, ln = a[ok], seg[ok], ln[ok]
    if not len(a):
        raise ValueError("plant_chains: a curve needs two distinct points")
    s0 = np.concatenate([[0.0], np.cumsum(ln)[:-1]])
    rel = points[:, None, :] - a[None, :, :]
    t = np.clip((rel * seg[None]).sum(-1) / (ln * ln)[None], 0.0, 1.0)
    foot = a[None] + t[..., None] * seg[None]
    dist = np.hypot(*(points[:, None, :] - foot).transpose(2, 0, 1))
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(points))
    tan = seg[k] / ln[k][:, None]
    return dist[rows, k], s0[k] + t[rows, k] * ln[k], tan


def _walk_chain(curve, p, r, dist, s, tan, nbrs, deg, *, width, max_turn=45.0,
                walls=None, avoid=frozenset(), ahead=None) -> np.ndarray:
    """Disks along a curve, contiguous through contacts, ordered from the curve's start.

    A path through the contact network from the disk nearest the curve's first point:
    every next disk lies further along the curve (larger arc length ``s`` of its foot),
    has its centre within r + ``width`` of the curve and is not in ``avoid`` (other
    chains' disks); successive links turn by at most ``max_turn`` degrees (Peters et
    al.'s quasi-linear rule) and make at most 90 deg with the curve's local direction.
    Each link costs ``(1 - cos(link, curve)) + dist / (2 r)`` (alignment with the curve's
    direction at the foot of the link's midpoint, then closeness of the new centre to
    the curve). Among the admissible paths it takes the cheapest one that ends within 2 r
    of the curve's end at a disk touching a wall ahead of its last link (``walls``: per
    disk, the unit vectors from its centre to its wall contacts; one within ``max_turn``
    of the link), so the chain hands its force to the wall the curve runs into; when no
    admissible path gets there, the one that gets furthest along the curve (then the
    cheapest). A wall contact beside the last link (49-101 deg off it on the planted
    scenes of seeds 1-70) cannot take the chain's force: the balance sends it on through
    the disk's neighbours, which the image then shows as the chain going on. Since ``s``
    grows along a path, paths are found exactly by dynamic programming over directed
    links in order of ``s``. With ``ahead`` (the load direction at the start disk) the
    first link must point into the load's half-space (link . ahead > 0). Returns disk
    indices (the start alone when no link qualifies).
    """
    has = np.flatnonzero(deg > 0)
    if not len(has):
        return np.zeros(0, int)
    d0 = np.hypot(p[has, 0] - curve[0, 0], p[has, 1] - curve[0, 1]) - r[has]
    start = int(has[np.argmin(d0)])
    cmin = np.cos(np.radians(max_turn)) - 1e-12
    s_end = float(np.sum(np.hypot(*np.diff(curve, axis=0).T)))
    ok_disk = dist < r + width
    ok_disk[list(avoid)] = False
    # directed links a -> b that may be part of a chain
    links = [(a, b) for a in range(len(p)) for b in nbrs[a]
             if ok_disk[b] and s[b] > s[a] and (a == start or ok_disk[a])]
    if not links:
        return np.array([start], dtype=int)
    la = np.array([a for a, _ in links])
    lb = np.array([b for _, b in links])
    e = p[lb] - p[la]
    e = e / np.hypot(e[:, 0], e[:, 1])[:, None]
    _, _, tt = _project(0.5 * (p[la] + p[lb]), curve)
    ct = np.sum(e * tt, axis=1)
    keep = ct > 0.0
    if ahead is not None:   # a chain fed by a load leaves its first disk into the load's half-space
        keep &= (la != start) | (e @ np.asarray(ahead, float) > 0.0)
    la, lb, e, ct = la[keep], lb[keep], e[keep], ct[keep]
    cost = (1.0 - ct) + dist[lb] / (2.0 * r[lb])
    out_of: dict[int, list[int]] = {}
    for q, a in enumerate(la):
        out_of.setdefault(int(a), []).append(q)
    best = np.full(len(la), np.inf)
    back = np.full(len(la), -1)
    for q in out_of.get(start, []):
        best[q] = cost[q]
    # process links in order of their end's s: a link's successors end further along
    order = np.argsort(s[lb], kind="stable")
    for q in order:
        if not np.isfinite(best[q]):
            continue
        for q2 in out_of.get(int(lb[q]), []):
            if e[q] @ e[q2] < cmin:
                continue
            c2 = best[q] + cost[q2]
            if c2 < best[q2]:
                best[q2], back[q2] = c2, q
    reached = np.flatnonzero(np.isfinite(best))
    if not len(reached):
        return np.array([start], dtype=int)
    goal = reached[s_end - s[lb[reached]] < 2.0 * r[lb[reached]]]
    if walls:
        goal = goal[[any(u @ e[q] >= cmin for u in walls.get(int(lb[q]), ())) for q in goal]]
    else:
        goal = goal[:0]
    if len(goal):
        q = int(goal[np.argmin(best[goal])])
    else:
        far = s[lb[reached]]
        top = reached[far >= far.max() - 1e-9]
        q = int(top[np.argmin(best[top])])
    path = []
    while q >= 0:
        path.append(int(lb[q]))
        q = int(back[q])
    return np.array([start] + path[::-1], dtype=int)


def contact_geometry(packing: Packing):
    """Unit normals (force direction of a positive normal force on i), tangents, arms."""
    d = packing.disks
    p = d[[schema.X, schema.Y]].to_numpy(float)
    c = packing.contacts
    ci = c[schema.I].to_numpy(int)
    cj = c[schema.J].to_numpy(int)
    cpt = c[[schema.X, schema.Y]].to_numpy(float)
    nvec = np.zeros((len(c), 2))
    m = cj >= 0
    dv = p[ci[m]] - p[cj[m]]
    nvec[m] = dv / np.hypot(*dv.T)[:, None]
    wmap = {w.id: w for w in packing.walls}
    for k in np.flatnonzero(~m):
        w = wmap.get(int(cj[k]))
        if w is not None:
            nvec[k] = (w.nx, w.ny)
        else:
            # a wall contact without a Wall object: the normal points from the contact to i
            v = p[ci[k]] - cpt[k]
            nvec[k] = v / max(np.hypot(*v), 1e-12)
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    arm_i = cpt - p[ci]
    arm_j = np.zeros_like(arm_i)
    arm_j[m] = cpt[m] - p[cj[m]]
    return ci, cj, nvec, tvec, arm_i, arm_j


#: default chain force, N: with the renderer defaults (f_sigma = 100 N/m, 10^4 px/m) a
#: diametric load of 0.15 N puts the centre fringe order 4F/(pi R f_sigma) of an r = 20 px
#: disk at 0.95 and of an r = 28 px disk at 0.68, inside the linear G^2 range of
#: photoelastic.calibration (0.17-1.32 and 0.19-1.86 orders, blur 1 px) and well below the
#: G^2 peak (1.9 and 2.3 orders), so G^2 ranks chain disks by their load.
CHAIN_FORCE = 0.15


# plant_chains' min_force: rounds of the active set (each pins the normal forces still
# below the floor and releases those whose multiplier says the floor no longer holds them)
_FLOOR_ROUNDS = 30


# Largest number of contacts (normal forces) the dual fallback takes on: it is dense in
# them (an (unknowns x contacts) matrix, a Cholesky and an NNLS of the contacts' size);
# measured 0.13 s at 429 contacts and 0.7 s at 849 (jammed 200 / 400 disks). Beyond it the
# floor is dropped with a warning.
_FLOOR_DUAL_MAX = 2500


def _balanced(bmat, f0, winv, rhs_ext, multipliers=False):
    """The f closest to f0 in the norm weighted by 1 / winv^2 with bmat f + rhs_ext = 0 (and,
    with ``multipliers``, y with (f - f0) / winv^2 + bmat^T y = 0 where winv > 0)."""
    f = f0
    ytot = 0.0
    for _ in range(2):          # the second pass removes lsqr's leftover residual
        resid = bmat @ f + rhs_ext
        x, y = _lsqr_y(bmat @ scipy.sparse.diags(winv), resid)
        f = f - winv * x
        ytot = ytot + y
    return (f, ytot) if multipliers else f


def _pinned_balance(bmat, f0, winv, rhs_ext, nc, floor, pinned):
    """Active set from ``pinned`` (bool (nc,)): pin normal forces below the floor at it,
    release a pinned one whose Lagrange multiplier w (f - f0) + B^T y turns negative (the
    cost falls if it rises), re-balance the rest; until neither happens. Returns (f, held):
    held when f balances and holds the floor."""
    w = 1.0 / (winv[:nc] * winv[:nc])
    f = None
    for _ in range(_FLOOR_ROUNDS):
        fp = f0.copy()
        fp[:nc][pinned] = floor
        wp = winv.copy()
        wp[:nc][pinned] = 0.0
        f, y = _balanced(bmat, fp, wp, rhs_ext, multipliers=True)
        low = (f[:nc] < floor * (1.0 - 1e-9)) & ~pinned
        mu = w * (f[:nc] - f0[:nc]) + (bmat.T @ y)[:nc]
        free_up = pinned & (mu < -1e-12 * max(float(np.abs(mu).max()), 1e-300))
        if not low.any() and not free_up.any():
            break
        pinned = (pinned | low) & ~free_up
    resid = np.abs(bmat @ f + rhs_ext).max()
    scale = max(float(np.abs(rhs_ext).max()), float(np.abs(f0).max()), 1e-300)
    return f, bool(resid <= 1e-9 * scale and (f[:nc] >= floor * (1.0 - 1e-6)).all())


def _floor_multipliers(bmat, plain, winv, nc, floor):
    """The floor's Lagrange multipliers mu >= 0, exactly, from the dual problem.

    In the whitened unknowns u = f / winv the balanced forces are u_p + N z, N = I - Pi the
    projector onto the null space of bmat diag(winv); the floor's columns there are
    M = N diag(winv) E^T (E: the first nc unknowns). The optimum is f = plain + winv M mu
    with mu >= 0, w = c + M^T M mu >= 0 and mu . w = 0 (c = plain's normals - floor): the
    optimality conditions of min_{mu >= 0} 1/2 |M mu|^2 + c . mu, solved as an NNLS through
    a Cholesky factor of M^T M (a 1e-12 ridge where the balance fixes a normal force).
    """
    from scipy.optimize import nnls

    a = scipy.sparse.csr_matrix(bmat @ scipy.sparse.diags(winv))
    m = (a @ a.T).tocsc()
    ridge = 1e-12 * float(m.diagonal().max())
    lu = scipy.sparse.linalg.splu((m + ridge * scipy.sparse.identity(m.shape[0])).tocsc())
    v = scipy.sparse.diags(winv[:nc], shape=(len(plain), nc)).tocsc()
    mm = v.toarray() - a.T @ lu.solve((a @ v).toarray())
    mm -= a.T @ lu.solve(a @ mm)        # one refinement: the columns' leftover residual
    h = mm.T @ mm
    h += (1e-12 * np.trace(h) / nc) * np.eye(nc)
    chol = np.linalg.cholesky(h)
    mu, _ = nnls(chol.T, -np.linalg.solve(chol, plain[:nc] - floor), maxiter=50 * nc)
    return mu


def _floored(bmat, f0, winv, rhs_ext, nc, floor):
    """The balanced f nearest f0 (weighted) with every normal force (the first nc) >= floor.

    First an active set from no pinned force (``_pinned_balance``; on the planted scenes it
    is the bounded least squares' optimum). Pinning every low force at once can leave a
    pinned set the balance cannot meet (2 of 4 jammed 200-disk scenes with +-30 deg rays):
    then the exact multipliers from the dual (``_floor_multipliers``) give the active set,
    which the same rounds confirm (on 24 planted scenes the cost equals the active set's, and
    the one that had needed scipy's BVLS, BVLS's, to 8 digits). Where the floor cannot be
    held the balance wins (info["min_fn"] says by how much); above _FLOOR_DUAL_MAX contacts
    the floor is dropped with a warning.
    """
    f, held = _pinned_balance(bmat, f0, winv, rhs_ext, nc, floor, np.zeros(nc, bool))
    if held:
        return f
    plain = _balanced(bmat, f0, winv, rhs_ext)
    if nc > _FLOOR_DUAL_MAX:
        log.warning("plant_chains: min_force not held (%d contacts; the dual fallback "
                    "handles up to %d)", nc, _FLOOR_DUAL_MAX)
        return plain
    mu = _floor_multipliers(bmat, plain, winv, nc, floor)
    f, held = _pinned_balance(bmat, f0, winv, rhs_ext, nc, floor, mu > 0)
    if held:
        return f
    # no balanced forces hold the floor: the balance wins
    return _balanced(bmat, np.where(np.arange(len(f0)) < nc, np.maximum(f, floor), f), winv,
                     rhs_ext)


def plant_chains(packing: Packing, curves, *, chain_force=CHAIN_FORCE,
                 background: float = 0.05, width: float | None = None, rng=None,
                 chain_weight: float = 100.0, max_turn: float = 45.0,
                 link_forces: bool = True, min_force: float | None = None) -> Packing:
    """Plant force chains along curves: strong forces on a contact path that follows each.

    Parameters
    ----------
    packing : a packing with contacts (jammed or lattice).
    curves : list of (M, 2) arrays of (x, y) px; the first point is at the load.
    chain_force : N, force carried along each chain (and its load at the first disk); a
        float, or one value per curve. Default :data:`CHAIN_FORCE` (linear G^2 range of the
        renderer defaults).
    background : weak random compressive forces on all other contacts, in units of the
        mean chain force (normal component uniform in [0.5, 1.5] x that, tangential
        gaussian 0.2 x that).
    width : px; each chain is a contact path from the disk nearest the curve's start
        through disks further along the curve with their centres within r + ``width`` of
        it (default the mean r), the cheapest in alignment with the curve's local direction
        and closeness to it, preferably ending at a wall the curve runs into, through a
        wall contact within ``max_turn`` of its last link (see ``_walk_chain``); its first
        link points into the half-space of its load.
    max_turn : degrees; largest turn between successive links (Peters et al.'s
        quasi-linear chain rule; 45 deg); links also make < 90 deg with the curve.
    chain_weight : weight of the chain contacts' normal forces in the balancing least
        squares (how much more it costs to change a chain force than a background force
        next to a chain; background weights grow as 1 + (distance to the nearest chain
        disk / 2 r)^4, so the balancing stays near the chains and far contacts keep their
        weak forces). The chain contacts' tangential forces cost as much as a background
        force: a chain disk whose links turn takes up most of the turn by friction on its
        own chain contacts instead of loading its neighbours.
    link_forces : chain contacts start with ``chain_force`` along the link (a normal force
        between the two centres; default). False: along the curve's local direction (the
        earlier behaviour; tangential components up to chain_force sin(max_turn)).
    min_force : a floor on every contact's normal force after balancing, in units of the
        mean chain force (None: no floor, the least squares' result; see ``_floored``):
        every contact of the network then carries a compressive force, as a contact a
        detector is to see must. Where the geometry makes the floor infeasible the balance
        wins (``info["min_fn"]``, in the same units, says by how much).

    Returns
    -------
    A new Packing: disks with ``chain`` (curve index, -1 for none) and ``chain_order``
    (position along that chain, 0 at the load; -1 for none) columns; contacts with
    the new forces; loads = the packing's loads plus one load per chain at its first disk
    (along the curve, acting through the centre; chains starting at one disk share one
    load, the sum). The ``chain`` label of a disk on several curves is the first curve's.
    Every disk is balanced in force and torque by the weighted minimal change of all
    contact forces (normal and tangential) from their starting values. Without walls a
    reaction load at each chain's last disk closes the balance (along the curve, adjusted
    by the least change that balances all loads in force and torque). ``info`` holds
    ``chain_members`` (disk ids per curve), ``frac_tensile`` (contacts pulling, fn < 0)
    and ``frac_sliding`` (|ft| > 0.5 fn) of the result: the least squares enforces neither
    compression nor Coulomb's cone (docs/photo_and_chains.md gives measured fractions).
    """
    g = _rng(rng)
    d = packing.disks
    n = len(d)
    p = d[[schema.X, schema.Y]].to_numpy(float)
    r = d[schema.R].to_numpy(float)
    if width is None:
        width = float(r.mean())
    curves = list(curves)
    forces = np.broadcast_to(np.asarray(chain_force, float), (len(curves),)) if curves else \
        np.zeros(0)
    if np.any(~(forces > 0)):
        raise ValueError(f"plant_chains: chain_force must be > 0, got {chain_force}")
    f_scale = float(forces.mean()) if len(forces) else 1.0
    c = packing.contacts.reset_index(drop=True)
    ci, cj, nvec, tvec, arm_i, arm_j = contact_geometry(Packing(d, c, packing.walls,
                                                                packing.box, packing.loads))
    nc = len(c)
    deg = np.bincount(ci, minlength=n) + np.bincount(cj[cj >= 0], minlength=n)
    wall_dirs: dict[int, list[np.ndarray]] = {}
    cxy = c[[schema.X, schema.Y]].to_numpy(float)
    for iw in np.flatnonzero(cj < 0):
        u = cxy[iw] - p[ci[iw]]
        wall_dirs.setdefault(int(ci[iw]), []).append(u / np.hypot(*u))
    pair_row = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(ci, cj)) if b >= 0}
    nbrs: list[list[int]] = [[] for _ in range(n)]
    for a, b in pair_row:
        nbrs[a].append(b)
        nbrs[b].append(a)
    bg = background * f_scale
    mag = g.uniform(0.5, 1.5, nc) * bg
    fn0 = mag.copy()
    ft0 = g.normal(0.0, 0.2, nc) * bg
    w_n = np.ones(nc)
    is_chain = np.zeros(nc, bool)
    chain = np.full(n, -1, dtype=np.int64)
    chain_order = np.full(n, -1, dtype=np.int64)
    loads = [packing.loads] if len(packing.loads) else []
    new_loads = []
    has_walls = bool((cj < 0).any())
    ends: set[int] = set()
    members_out: list[list[int]] = []
    proj: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]] = []
    feed: dict[int, np.ndarray] = {}
    for ic, curve in enumerate(curves):
        curve = np.asarray(curve, float)
        if curve.ndim != 2 or curve.shape[1] != 2 or len(curve) < 2:
            raise ValueError(f"plant_chains: curves[{ic}] must be an (M, 2) array, M >= 2")
        dist, s, tan = _project(p, curve)
        has = np.flatnonzero(deg > 0)
        first = int(has[np.argmin(np.hypot(*(p[has] - curve[0]).T) - r[has])]) if len(has) \
            else -1
        proj.append((curve, dist, s, tan, first))
        if first >= 0:   # the load on a start disk: the sum of its chains' initial pushes
            feed[first] = feed.get(first, np.zeros(2)) + float(forces[ic]) * tan[first]
    for ic, (curve, dist, s, tan, first) in enumerate(proj):
        fc = float(forces[ic])
        avoid = frozenset(int(m) for ms in members_out for m in ms[1:])
        ahead = feed.get(first)
        members = _walk_chain(curve, p, r, dist, s, tan, nbrs, deg, width=width,
                              max_turn=max_turn, walls=wall_dirs,
                              avoid=avoid, ahead=ahead if ahead is not None and
                              np.hypot(*ahead) > 0 else None)
        members_out.append([int(m) for m in members])
        if not len(members):
            log.warning("plant_chains: curve %d crosses no disk with contacts", ic)
            continue
        free = chain[members] < 0
        chain[members[free]] = ic
        chain_order[members[free]] = np.flatnonzero(free)
        first = members[0]
        new_loads.append((first, fc * tan[first]))
        for a, b in zip(members[:-1], members[1:]):
            k = pair_row[(min(a, b), max(a, b))]
            if link_forces:
                e = (p[b] - p[a]) / np.hypot(*(p[b] - p[a]))
            else:
                _, _, tt = _project(0.5 * (p[a] + p[b])[None], curve)
                e = tt[0]
            f_i = fc * e if ci[k] == b else -fc * e      # force on b (further along) by a
            fn0[k] = f_i @ nvec[k]
            ft0[k] = f_i @ tvec[k]
            w_n[k] = chain_weight
            is_chain[k] = True
        if not has_walls and len(members) > 1:
            last = members[-1]
            new_loads.append((last, -fc * tan[last]))
            ends.add(int(last))
    # chains sharing their first disk share one load (an indenter feeding several chains)
    merged: dict[int, np.ndarray] = {}
    for disk, f in new_loads:
        merged[int(disk)] = merged.get(int(disk), np.zeros(2)) + f
    reactions = [k for k in merged if k in ends]
    if reactions:
        # without walls the loads must balance as a whole (force and torque about the
        # origin; every load acts through its disk's centre): adjust the reactions by the
        # smallest change that does it
        keys = list(merged)
        fsum = sum((merged[k] for k in keys), np.zeros(2))
        tsum = sum(p[k, 0] * merged[k][1] - p[k, 1] * merged[k][0] for k in keys)
        for k in range(len(packing.loads)):
            row = packing.loads.iloc[k]
            fsum = fsum + np.array([row[schema.FX], row[schema.FY]])
            tsum += row[schema.X] * row[schema.FY] - row[schema.Y] * row[schema.FX]
        amat = np.zeros((3, 2 * len(reactions)))
        for q, k in enumerate(reactions):
            amat[0, 2 * q] = 1.0
            amat[1, 2 * q + 1] = 1.0
            amat[2, 2 * q] = -p[k, 1]
            amat[2, 2 * q + 1] = p[k, 0]
        corr = -amat.T @ np.linalg.lstsq(amat @ amat.T, np.array([fsum[0], fsum[1], tsum]),
                                         rcond=None)[0]
        for q, k in enumerate(reactions):
            merged[k] = merged[k] + corr[2 * q:2 * q + 2]
    on_chain = np.flatnonzero(chain >= 0)
    w_t = np.ones(nc)
    if len(on_chain):
        # corrections cost more far from the chains, so the balancing stays local to them
        dch, _ = cKDTree(p[on_chain]).query(c[[schema.X, schema.Y]].to_numpy(float))
        far = ~is_chain
        w_n[far] = 1.0 + (dch[far] / (2.0 * float(r.mean()))) ** 4
        w_t[far] = w_n[far]
    fext = np.zeros((n, 2))
    ld_rows = []
    base = int(packing.loads[schema.LOAD].max()) + 1 if len(packing.loads) else 0
    for q, (disk, f) in enumerate(merged.items()):
        pt = p[disk] - r[disk] * f / max(np.hypot(*f), 1e-300)
        fext[disk] += f
        ld_rows.append({schema.LOAD: base + q, schema.X: pt[0], schema.Y: pt[1],
                        schema.FX: f[0], schema.FY: f[1], schema.DISK: int(disk)})
    for _, row in packing.loads.iterrows():
        fext[int(row[schema.DISK])] += (row[schema.FX], row[schema.FY])
    text = np.zeros(n)
    if len(packing.loads):
        ld_disk = packing.loads[schema.DISK].to_numpy(int)
        lx = packing.loads[schema.X].to_numpy(float) - p[ld_disk, 0]
        ly = packing.loads[schema.Y].to_numpy(float) - p[ld_disk, 1]
        np.add.at(text, ld_disk, lx * packing.loads[schema.FY].to_numpy(float)
                  - ly * packing.loads[schema.FX].to_numpy(float))
    bmat = equilibrium_matrix(n, ci, cj, [nvec, tvec], arm_i, arm_j)
    f0 = np.concatenate([fn0, ft0])
    winv = 1.0 / np.sqrt(np.concatenate([w_n, w_t]))
    rhs_ext = np.concatenate([fext[:, 0], fext[:, 1], text])
    f = _balanced(bmat, f0, winv, rhs_ext)
    if min_force is not None and nc:
        if not (np.isfinite(min_force) and float(min_force) >= 0):
            raise ValueError(f"plant_chains: min_force must be >= 0, got {min_force}")
        f = _floored(bmat, f0, winv, rhs_ext, nc, float(min_force) * f_scale)
    fn, ft = f[:nc], f[nc:]
    force = fn[:, None] * nvec + ft[:, None] * tvec
    out_c = c.copy()
    out_c[schema.FX] = force[:, 0]
    out_c[schema.FY] = force[:, 1]
    out_d = d.copy()
    out_d[CHAIN] = chain
    out_d[CHAIN_ORDER] = chain_order
    if ld_rows:
        loads.append(pd.DataFrame(ld_rows, columns=LOAD_COLS))
    out_l = pd.concat(loads, ignore_index=True) if loads else empty_loads()
    if len(out_l):
        out_l = out_l.astype({schema.LOAD: np.int64, schema.DISK: np.int64})
    info = {"chain_members": members_out,
            "frac_tensile": float(np.mean(fn < 0)) if nc else 0.0,
            "min_fn": float(fn.min() / f_scale) if nc else 0.0,
            "frac_sliding": float(np.mean(np.abs(ft) > 0.5 * np.maximum(fn, 0))) if nc else 0.0}
    out = Packing(disks=out_d, contacts=out_c, walls=list(packing.walls), box=packing.box,
                  loads=out_l, info=info)
    # residuals against the chain force, not each disk's own forces: a disk whose forces
    # the floor left at zero (min_force=0, no background) has round-off over round-off
    fb = out.force_balance()
    worst = float(max(fb["force"].max(), (fb["torque"].abs() / r).max())) / f_scale if n \
        else 0.0
    if worst > 1e-6:
        log.warning("plant_chains: balance residual %.3g of the mean chain force (a chain "
                    "disk may lack the contacts to carry its load)", worst)
    return out
