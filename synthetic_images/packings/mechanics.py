"""Contact mechanics of a packing: equilibrium matrices, force balance, the linear elastic response
to loads (opening and sliding contacts) and friction."""

from __future__ import annotations

import numpy as np
import pandas as pd
import scipy.sparse
import scipy.sparse.linalg
from scipy.spatial import cKDTree

from photoelastic import schema

#: disks column of gravity scenes: the disk's weight, N, acting at its centre along +y
WEIGHT = "weight"


def force_balance(disks: pd.DataFrame, contacts: pd.DataFrame,
                  loads: pd.DataFrame | None = None) -> pd.DataFrame:
    """See :meth:`Packing.force_balance`."""
    n = len(disks)
    ids = disks[schema.ID].to_numpy()
    if not np.array_equal(ids, np.arange(n)):
        raise ValueError("disks: ids must be 0..N-1 in order")
    cx = disks[schema.X].to_numpy(float)
    cy = disks[schema.Y].to_numpy(float)
    r = disks[schema.R].to_numpy(float)
    net = np.zeros((n, 2))
    tq = np.zeros(n)
    fsum = np.zeros(n)
    cnt = np.zeros(n, dtype=int)

    def add(idx, px, py, fx, fy):
        np.add.at(net[:, 0], idx, fx)
        np.add.at(net[:, 1], idx, fy)
        np.add.at(tq, idx, (px - cx[idx]) * fy - (py - cy[idx]) * fx)
        np.add.at(fsum, idx, np.hypot(fx, fy))
        np.add.at(cnt, idx, 1)

    if len(contacts):
        i = contacts[schema.I].to_numpy(int)
        j = contacts[schema.J].to_numpy(int)
        px = contacts[schema.X].to_numpy(float)
        py = contacts[schema.Y].to_numpy(float)
        fx = contacts[schema.FX].to_numpy(float)
        fy = contacts[schema.FY].to_numpy(float)
        add(i, px, py, fx, fy)
        d = j >= 0
        add(j[d], px[d], py[d], -fx[d], -fy[d])
    if loads is not None and len(loads):
        k = loads[schema.DISK].to_numpy(int)
        add(k, loads[schema.X].to_numpy(float), loads[schema.Y].to_numpy(float),
            loads[schema.FX].to_numpy(float), loads[schema.FY].to_numpy(float))
    if WEIGHT in disks:
        # a body force at the centre: in the net force, not the torque or the mean contact force
        net[:, 1] += disks[WEIGHT].to_numpy(float)
    mean_f = np.where(cnt > 0, fsum / np.maximum(cnt, 1), 0.0)
    force = np.hypot(net[:, 0], net[:, 1])
    safe = np.where(mean_f > 0, mean_f, 1.0)
    return pd.DataFrame({
        schema.ID: ids, schema.FX: net[:, 0], schema.FY: net[:, 1], "force": force,
        "torque": tq, "mean_f": mean_f,
        "rel_force": np.where(mean_f > 0, force / safe, 0.0),
        "rel_torque": np.where(mean_f > 0, np.abs(tq) / (r * safe), 0.0),
        "ncontacts": cnt,
    })


def geometric_contacts(p, r, walls, tol):
    """Overlapping disk pairs (i < j) and disk-wall pairs (j = wall id) beyond ``tol`` px,
    with their overlaps (px); no rattler pruning."""
    pr = cKDTree(p).query_pairs(2 * r.max(), output_type="ndarray") if len(p) > 1 else \
        np.zeros((0, 2), int)
    i = pr[:, 0].astype(int) if len(pr) else np.zeros(0, int)
    j = pr[:, 1].astype(int) if len(pr) else np.zeros(0, int)
    sw = i > j
    i[sw], j[sw] = j[sw].copy(), i[sw].copy()
    ov = r[i] + r[j] - np.hypot(*(p[j] - p[i]).T) if len(i) else np.zeros(0)
    m = ov > tol
    ci, cj, cov = [i[m]], [j[m]], [ov[m]]
    for w in walls:
        o = r - w.distance(p[:, 0], p[:, 1])
        k = np.flatnonzero(o > tol)
        ci.append(k)
        cj.append(np.full(len(k), w.id))
        cov.append(o[k])
    return (np.concatenate(ci).astype(int), np.concatenate(cj).astype(int),
            np.concatenate(cov))


def _contacts_and_forces(p, r, box, walls, fext_idx, *, tol):
    """Overlapping pairs/walls and their harmonic normal forces (k = 1); rattlers removed."""
    ci, cj, cov = geometric_contacts(p, r, walls, tol)
    alive = _prune(len(p), ci, cj, fext_idx)
    return ci[alive], cj[alive], cov[alive]


def _prune(n, ci, cj, load_idx, alive=None, *, min_contacts=3):
    """Iterative rattler removal: a frictionless disk needs >= 3 contacts, a frictional one
    >= 2 (loads count as contacts)."""
    alive = np.ones(len(ci), bool) if alive is None else alive.copy()
    extra = np.zeros(n, int)
    np.add.at(extra, load_idx, 1)
    while True:
        deg = extra.copy()
        np.add.at(deg, ci[alive], 1)
        dd = alive & (cj >= 0)
        np.add.at(deg, cj[dd], 1)
        bad = deg < min_contacts
        kill = alive & (bad[ci] | ((cj >= 0) & bad[np.maximum(cj, 0)]))
        if not kill.any():
            return alive
        alive &= ~kill


def _stiffness(n, ci, cj, nvec):
    """Contact-network stiffness (2n x 2n, k = 1, normal springs, dof 2 i + axis)."""
    nn = nvec[:, :, None] * nvec[:, None, :]          # (C, 2, 2)
    rows, cols, vals = [], [], []
    d = cj >= 0
    for a in range(2):
        for b in range(2):
            v = nn[:, a, b]
            rows += [2 * ci + a, 2 * cj[d] + a, 2 * ci[d] + a, 2 * cj[d] + a]
            cols += [2 * ci + b, 2 * cj[d] + b, 2 * cj[d] + b, 2 * ci[d] + b]
            vals += [v, v[d], -v[d], -v[d]]
    k = scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                        np.concatenate(cols))),
                                shape=(2 * n, 2 * n))
    # a tiny spring to the rest position pins rattlers and floppy modes
    return (k + 1e-9 * scipy.sparse.identity(2 * n)).tocsc()


def active_directions(alive, slide, nvec, tvec, mu, frictional):
    """The unknowns of one sliding step: sticking contacts carry a normal (and, frictional,
    a tangential) force, sliding ones a normal force along their friction-cone edge.

    Returns stick (C,) bool, the column indices of the normal, tangential and sliding
    unknowns, their contact index per unknown (dirs_i) and unit direction (dirs, (K, 2)).
    """
    stick = alive & (slide == 0)
    cols_n = np.flatnonzero(stick)
    cols_t = cols_n if frictional else cols_n[:0]
    cols_s = np.flatnonzero(alive & (slide != 0))
    dirs_i = np.concatenate([cols_n, cols_t, cols_s])
    dirs = np.concatenate([nvec[cols_n], tvec[cols_t],
                           nvec[cols_s] + (slide[cols_s] * mu)[:, None] * tvec[cols_s]])
    return stick, cols_n, cols_t, cols_s, dirs_i, dirs


def first_events(fn_open, fn, ft, dn, dt, alive, stick, mu, frictional):
    """Fraction of a force step (dn, dt) at which each contact first opens (fn_open + s dn
    reaches 0) or, sticking, reaches the Coulomb cone |ft + s dt| = mu (fn + s dn); (hits,
    kind) with kind 1: opens, 2/3: slides with +/- sign, 0: neither (hits inf)."""
    c = len(fn)
    hits = np.full(c, np.inf)
    m = alive & (dn < 0)
    hits[m] = fn_open[m] / -dn[m]
    kind = np.zeros(c, int)
    kind[m] = 1
    if frictional:
        for sign, code in ((1.0, 2), (-1.0, 3)):
            slope = sign * dt - mu * dn
            gap_ = mu * fn - sign * ft
            mm = stick & (slope > 0)
            sh = np.where(mm, np.maximum(gap_, 0.0) / np.where(mm, slope, 1.0), np.inf)
            better = sh < hits
            hits[better] = sh[better]
            kind[better] = code
    return hits, kind


def _respond(n, ci, cj, nvec, arm_i, arm_j, fn0, ft0, fext, load_idx, *, mu, kt_ratio=0.5,
             frictional=True, max_steps=600, batch=1.5):
    """Quasi-static linear elastic response of the contact network to the loads.

    Starting from the balanced unloaded forces (fn0, ft0), the load is applied along its
    quasi-static path: each step takes the elastic (minimum compliance-weighted norm)
    force increment that removes the remaining imbalance, with normal stiffness 1 and
    tangential ``kt_ratio``, and advances until the first contact opens (fn = 0) or, with
    friction, reaches Coulomb's cone (|ft| = mu fn, after which it slides on the cone's
    edge); those contacts change state and the next step carries the rest. Disks left
    with too few contacts (2 frictional, 3 frictionless; loads count) drop out as
    rattlers. Positions are not moved (small strain), so the network cannot flow: relaxing
    soft disks under a point load far above their pressure would let the loaded disk sink
    through the packing, which frictional experiments do not show.

    Returns
    -------
    alive : (C,) bool; fn, ft : (C,) normal and tangential forces (internal units);
    ok : bool, whether the loads were carried to round-off within ``max_steps``.
    """
    c = len(ci)
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    bfull = equilibrium_matrix(n, ci, cj, [nvec, tvec], arm_i, arm_j)
    load = np.concatenate([fext[:, 0], fext[:, 1], np.zeros(n)])
    alive = np.ones(c, bool)
    slide = np.zeros(c)                 # 0: sticking, +-1: sliding with ft = +-mu fn
    fn = fn0.astype(float).copy()
    ft = (ft0 if frictional else np.zeros(c)).astype(float).copy()
    scale = float(np.abs(fn0).mean()) if c else 1.0
    ok = False
    for _ in range(max_steps):
        resid = bfull @ np.concatenate([fn, ft]) + load
        if np.abs(resid).max() < 1e-11 * scale:
            ok = True
            break
        stick, cols_n, cols_t, cols_s, dirs_i, dirs = active_directions(
            alive, slide, nvec, tvec, mu, frictional)
        wts = np.concatenate([np.ones(len(cols_n)), np.full(len(cols_t), kt_ratio),
                              np.ones(len(cols_s))])
        a = equilibrium_matrix(n, ci[dirs_i], cj[dirs_i], [dirs], arm_i[dirs_i],
                               arm_j[dirs_i])
        sq = np.sqrt(wts)
        dx = -sq * _lsqr(a @ scipy.sparse.diags(sq), resid)
        dn = np.zeros(c)
        dt = np.zeros(c)
        k1, k2 = len(cols_n), len(cols_n) + len(cols_t)
        dn[cols_n] = dx[:k1]
        dt[cols_t] = dx[k1:k2]
        dn[cols_s] = dx[k2:]
        dt[cols_s] = slide[cols_s] * mu * dx[k2:]
        # first event along the step: a contact opens, or a sticking one reaches the cone
        hits, kind = first_events(fn, fn, ft, dn, dt, alive, stick, mu, frictional)
        step = min(1.0, float(hits.min())) if c else 1.0
        fn = fn + step * dn
        ft = ft + step * dt
        if step >= 1.0:
            continue
        # events close behind the first are taken together (their small remaining forces
        # go back into the imbalance the next step removes): far fewer steps, same end
        event = alive & (hits <= step * batch + 1e-15)
        opened = event & (kind == 1)
        slide[event & (kind == 2)] = 1.0
        slide[event & (kind == 3)] = -1.0
        ft[event & (kind >= 2)] = slide[event & (kind >= 2)] * mu * fn[event & (kind >= 2)]
        if opened.any():
            alive = _prune(n, ci, cj, load_idx, alive=alive & ~opened,
                           min_contacts=2 if frictional else 3)
            fn[~alive] = 0.0
            ft[~alive] = 0.0
            slide[~alive] = 0
    fn = np.where(alive, np.maximum(fn, 0.0), 0.0)
    ft = np.where(alive, ft, 0.0)
    return alive, fn, ft, ok


def _normals(p, ci, cj, walls):
    """Unit vectors along which a positive normal force acts on disk i (pointing away from j)."""
    nvec = np.zeros((len(ci), 2))
    d = cj >= 0
    dv = p[ci[d]] - p[cj[d]]
    nvec[d] = dv / np.hypot(*dv.T)[:, None]
    wmap = {w.id: w for w in walls}
    for k in np.flatnonzero(~d):
        w = wmap[int(cj[k])]
        nvec[k] = (w.nx, w.ny)
    return nvec


def _arms(p, r, ci, cj, walls):
    """Contact points and lever arms (contact point - centre) on i and on j."""
    cpt = np.zeros((len(ci), 2))
    d = cj >= 0
    t = (r[ci[d]] / (r[ci[d]] + r[cj[d]]))[:, None]
    cpt[d] = p[ci[d]] + t * (p[cj[d]] - p[ci[d]])
    wmap = {w.id: w for w in walls}
    for k in np.flatnonzero(~d):
        w = wmap[int(cj[k])]
        fx_, fy_ = w.foot(p[ci[k], 0], p[ci[k], 1])
        cpt[k] = (fx_, fy_)
    arm_i = cpt - p[ci]
    arm_j = np.zeros_like(arm_i)
    arm_j[d] = cpt[d] - p[cj[d]]
    return cpt, arm_i, arm_j


def equilibrium_matrix(n, ci, cj, dirs, arm_i, arm_j, *, torque=True):
    """Sparse matrix B mapping per-contact force magnitudes along ``dirs`` to net loads.

    Parameters
    ----------
    n : number of disks.
    ci, cj : (C,) contact ends (cj < 0: wall).
    dirs : list of (C, 2) unit vectors; one block of C unknowns per entry (e.g. normal
        and tangential). Unknown a_c in block b adds a_c dirs[b][c] to disk ci and minus
        that to disk cj.
    arm_i, arm_j : (C, 2) lever arms on ci and cj.
    torque : include the n torque rows.

    Returns
    -------
    csr matrix of shape (2n [+ n], C len(dirs)): rows fx of all disks, then fy, then torque.
    """
    c = len(ci)
    rows, cols, vals = [], [], []
    d = cj >= 0
    for b, u in enumerate(dirs):
        col = np.arange(c) + b * c
        tq_i = arm_i[:, 0] * u[:, 1] - arm_i[:, 1] * u[:, 0]
        tq_j = -(arm_j[:, 0] * u[:, 1] - arm_j[:, 1] * u[:, 0])
        rows += [ci, n + ci, cj[d], n + cj[d]]
        cols += [col, col, col[d], col[d]]
        vals += [u[:, 0], u[:, 1], -u[d, 0], -u[d, 1]]
        if torque:
            rows += [2 * n + ci, 2 * n + cj[d]]
            cols += [col, col[d]]
            vals += [tq_i, tq_j[d]]
    nrows = 3 * n if torque else 2 * n
    return scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                           np.concatenate(cols))),
                                   shape=(nrows, c * len(dirs)))


def _lsqr(a, b):
    """Minimal-norm x with a x = b (least squares when inconsistent), to round-off.

    Solves the normal equations (a a^T + eps I) y = b by sparse LU, x = a^T y, then two
    steps of iterative refinement. eps (1e-12 of the largest diagonal) only regularises
    dependent rows (floppy modes, disks without contacts), where b has no component.
    """
    return _lsqr_y(a, b)[0]


def _lsqr_y(a, b):
    """:func:`_lsqr`'s x and the y of x = a^T y (the balance's Lagrange multipliers when
    a is the weighted equilibrium matrix)."""
    a = scipy.sparse.csr_matrix(a)
    m = (a @ a.T).tocsc()
    if m.nnz == 0:
        return np.zeros(a.shape[1]), np.zeros(a.shape[0])
    eps = 1e-12 * float(m.diagonal().max())
    lu = scipy.sparse.linalg.splu((m + eps * scipy.sparse.identity(m.shape[0])).tocsc())
    y = lu.solve(np.asarray(b, float))
    x = a.T @ y
    for _ in range(2):
        dy = lu.solve(b - a @ x)
        y = y + dy
        x = x + a.T @ dy
    return x, y


def _balance_normal(n, ci, cj, nvec, fn0, fext):
    """Minimal-norm change of the normal forces that balances every disk exactly."""
    zero = np.zeros_like(nvec)
    a = equilibrium_matrix(n, ci, cj, [nvec], zero, zero, torque=False)
    resid = a @ fn0 + np.concatenate([fext[:, 0], fext[:, 1]])
    fn = fn0 - _lsqr(a, resid)
    # the second pass removes what lsqr's finite precision left
    resid = a @ fn + np.concatenate([fext[:, 0], fext[:, 1]])
    return fn - _lsqr(a, resid)


def _add_friction(n, ci, cj, nvec, arm_i, arm_j, fn, mu, g):
    """Add a random frictional self-stress: zero net force/torque, |f_t| <= mu f_n."""
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    bmat = equilibrium_matrix(n, ci, cj, [nvec, tvec], arm_i, arm_j)
    c = len(ci)
    z = np.concatenate([np.zeros(c), g.normal(0.0, 1.0, c) * fn])
    s = z - _lsqr(bmat, bmat @ z)
    s -= _lsqr(bmat, bmat @ s)
    sn, st = s[:c], s[c:]
    den = np.abs(st) - mu * sn
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = np.where(den > 0, mu * fn / den, np.inf)
    alpha = 0.9 * float(np.min(lim)) if len(lim) else 0.0
    if not np.isfinite(alpha):
        alpha = 0.0
    return fn + alpha * sn, alpha * st, tvec


def _cradled(p, ci, cj, f):
    """Disks whose disk-disk contacts cradle a force f: the line of f through the centre
    passes between two of its contacts on the far side (one each side of the line)."""
    u = f / np.hypot(*f)
    ok = np.zeros(len(p), bool)
    left = np.zeros(len(p), bool)
    right = np.zeros(len(p), bool)
    d = cj >= 0
    for a, b in ((ci[d], cj[d]), (cj[d], ci[d])):
        v = p[b] - p[a]                       # towards the neighbour
        ahead = v @ u > 0
        side = v[:, 0] * u[1] - v[:, 1] * u[0]
        np.logical_or.at(left, a[ahead & (side > 0)], True)
        np.logical_or.at(right, a[ahead & (side < 0)], True)
    ok[:] = left & right
    return ok


def _resolve_loads(loads, p, r, box, carrying=None, ci=None, cj=None):
    """External loads -> list of (disk index, force (N)). "top-centre": the disk nearest
    the top wall within 2 mean radii of the centre line, among the disks with contacts
    (``carrying``) whose contacts cradle the force (see ``_cradled``), when given."""
    out = []
    for k, spec in enumerate(loads or []):
        spec = dict(spec)
        disk = spec.get("disk", "top-centre")
        fx, fy = float(spec.get("fx", 0.0)), float(spec.get("fy", 0.0))
        if fx == 0 and fy == 0:
            raise ValueError(f"loads[{k}]: fx and fy are both zero")
        if isinstance(disk, str):
            if disk not in ("top-centre", "top-center"):
                raise ValueError(f"loads[{k}].disk: {disk!r} is not a disk id or 'top-centre'")
            xc = 0.5 * (box[0] + box[2])
            top = p[:, 1] - r
            ok = np.ones(len(p), bool) if carrying is None else carrying.copy()
            if ci is not None and (ok & _cradled(p, ci, cj, np.array([fx, fy]))).any():
                ok &= _cradled(p, ci, cj, np.array([fx, fy]))
            band = (np.abs(p[:, 0] - xc) < 2.0 * r.mean()) & ok
            cand = np.flatnonzero(band) if band.any() else np.flatnonzero(ok)
            disk = int(cand[np.argmin(top[cand] + 0.25 * np.abs(p[cand, 0] - xc))])
        disk = int(disk)
        if not 0 <= disk < len(p):
            raise ValueError(f"loads[{k}].disk: {disk} is not a disk id (0..{len(p) - 1})")
        out.append((disk, np.array([fx, fy])))
    return out
