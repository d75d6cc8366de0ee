"""Disk packings with exact ground truth: touching lattices, jammed packings, planted chains.

Every generator returns a :class:`Packing`: disks, contacts (with contact points and the
force on disk i by j, newtons), walls, the box and the external point loads, all in
image pixels (x = column, y = row, y down) and in the column names of
``photoelastic.schema``.

Force model of :func:`jammed`: harmonic soft disks (energy k/2 overlap^2) in a walled box,
minimised by L-BFGS (a small numpy implementation) and compressed until the mean overlap
reaches its target. The normal forces k x overlap are then corrected by the minimal-norm
change that balances every disk to round-off (the minimiser leaves ~1e-3 of a typical
force; when that change would make a contact tensile, the packing is first minimised
further, to ~1e-6), and contacts this would still make tensile are opened. With
``friction=True`` (the default) a random self-stress of the frictional network (zero net
force and torque on every disk) adds tangential forces within Coulomb's |f_t| <= mu f_n.
External loads are applied along a quasi-static path of the linear elastic contact
network (positions kept; contacts open, or slide on the Coulomb cone, as the load grows):
relaxing soft disks under a point load far above their pressure would let the loaded disk
sink through the packing. Loads act through the loaded disk's centre, so they exert no torque.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import scipy.sparse
import scipy.sparse.linalg
from scipy.spatial import cKDTree

from photoelastic import schema
from photoelastic.detect.walls import Wall, box_walls

log = logging.getLogger(__name__)

#: tolerance of :meth:`Packing.force_balance` residuals used by the tests: net force and
#: torque below this fraction of the disk's mean contact force (times r for torque).
BALANCE_TOL = 1e-8

CONTACT_COLS = [schema.I, schema.J, schema.X, schema.Y, schema.KIND, schema.GAP,
                schema.FX, schema.FY]
LOAD_COLS = [schema.LOAD, schema.X, schema.Y, schema.FX, schema.FY, schema.DISK]
CHAIN = "chain"                 # disks column: planted chain index, -1 for none
CHAIN_ORDER = "chain_order"     # disks column: position along the planted chain (0 = load)


def _rng(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def empty_contacts() -> pd.DataFrame:
    """An empty contacts table: ``CONTACT_COLS`` with their dtypes (i, j int64; kind object)."""
    return pd.DataFrame({c: pd.Series(dtype="int64" if c in (schema.I, schema.J) else
                                      ("object" if c == schema.KIND else "float64"))
                         for c in CONTACT_COLS})


def empty_loads() -> pd.DataFrame:
    """An empty loads table: ``LOAD_COLS`` with their dtypes (load, disk int64)."""
    return pd.DataFrame({c: pd.Series(dtype="int64" if c in (schema.LOAD, schema.DISK)
                                      else "float64") for c in LOAD_COLS})


@dataclass
class Packing:
    """Disks, contacts, walls, box and loads of a synthetic scene (px, newtons).

    Attributes
    ----------
    disks : DataFrame ``id, x, y, r`` (+ ``chain``), ids 0..N-1.
    contacts : DataFrame ``i, j, x, y, kind, gap, fx, fy``; one row per contact, i < j for
        disk pairs, j = wall id (< 0) for walls; (fx, fy) = force on i by j, N; (x, y) the
        contact point (line of centres, gap split in proportion to the radii; the foot on
        the wall for wall contacts); gap in px (negative = overlap).
    walls : list of :class:`photoelastic.detect.Wall`.
    box : (x0, y0, x1, y1) inner faces of the box, px, or None.
    loads : DataFrame ``load, x, y, fx, fy, disk``: external point loads (N) at rim points.
    info : dict of generator facts (e.g. ``pressure_used``, N).
    """

    disks: pd.DataFrame
    contacts: pd.DataFrame
    walls: list[Wall] = field(default_factory=list)
    box: tuple[float, float, float, float] | None = None
    loads: pd.DataFrame = field(default_factory=empty_loads)
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of disks."""
        return len(self.disks)

    def force_balance(self) -> pd.DataFrame:
        """Per-disk residuals of force and torque balance (contacts, walls and loads).

        Returns
        -------
        DataFrame with one row per disk: ``id``; ``fx, fy`` net force (N); ``force`` = |F|;
        ``torque`` net torque about the centre (N px); ``mean_f`` mean |f| over the disk's
        contacts and loads (N); ``rel_force`` = |F| / mean_f and ``rel_torque`` =
        |torque| / (r mean_f) (0 for a disk without forces); ``ncontacts``.
        """
        return force_balance(self.disks, self.contacts, self.loads)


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


# ----------------------------------------------------------------------------------
# contacts from geometry
# ----------------------------------------------------------------------------------

def _disk_frame(x, y, r, extra: dict | None = None) -> pd.DataFrame:
    df = pd.DataFrame({schema.ID: np.arange(len(x), dtype=np.int64), schema.X: np.asarray(x, float),
                       schema.Y: np.asarray(y, float), schema.R: np.asarray(r, float)})
    for k, v in (extra or {}).items():
        df[k] = v
    return df


def geometric_contacts(x, y, r, *, gap_tol: float, walls: Sequence[Wall] = ()) -> pd.DataFrame:
    """All disk pairs (and disk-wall pairs) with surface gap <= gap_tol px; forces zero.

    Contact points lie on the line of centres at r_i / (r_i + r_j) of the centre distance
    from i (the gap or overlap split in proportion to the radii); for walls, the foot of
    the centre on the wall.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    r = np.asarray(r, float)
    rows = []
    if len(x) > 1:
        tree = cKDTree(np.column_stack([x, y]))
        pairs = tree.query_pairs(2 * r.max() + gap_tol, output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            sw = i > j
            i[sw], j[sw] = j[sw].copy(), i[sw].copy()
            d = np.hypot(x[j] - x[i], y[j] - y[i])
            gap = d - r[i] - r[j]
            keep = gap <= gap_tol
            i, j, d, gap = i[keep], j[keep], d[keep], gap[keep]
            t = r[i] / (r[i] + r[j])
            order = np.lexsort((j, i))
            i, j, d, gap, t = i[order], j[order], d[order], gap[order], t[order]
            rows.append(pd.DataFrame({
                schema.I: i, schema.J: j, schema.X: x[i] + t * (x[j] - x[i]),
                schema.Y: y[i] + t * (y[j] - y[i]), schema.KIND: schema.KIND_DISK,
                schema.GAP: gap, schema.FX: 0.0, schema.FY: 0.0}))
    for w in walls:
        dist = w.distance(x, y)
        gap = dist - r
        k = np.flatnonzero(gap <= gap_tol)
        if len(k):
            fx_, fy_ = w.foot(x[k], y[k])
            rows.append(pd.DataFrame({
                schema.I: k, schema.J: w.id, schema.X: fx_, schema.Y: fy_,
                schema.KIND: schema.KIND_WALL, schema.GAP: gap[k], schema.FX: 0.0,
                schema.FY: 0.0}))
    if not rows:
        return empty_contacts()
    out = pd.concat(rows, ignore_index=True)
    out[schema.I] = out[schema.I].astype(np.int64)
    out[schema.J] = out[schema.J].astype(np.int64)
    return out[CONTACT_COLS]


# ----------------------------------------------------------------------------------
# lattices
# ----------------------------------------------------------------------------------

def _lattice(xy: np.ndarray, *, r: float, disorder: float, rng, gap_tol: float | None,
             kind: str) -> Packing:
    if not r > 0:
        raise ValueError(f"{kind}: r must be positive, got {r}")
    if disorder < 0:
        raise ValueError(f"{kind}: disorder must be >= 0, got {disorder}")
    g = _rng(rng)
    if disorder > 0:
        xy = xy + g.normal(0.0, disorder * r, size=xy.shape)
    if gap_tol is None:
        # exact lattices touch to round-off; noisy ones keep the pairs that touched
        # before the noise with high probability (gap std = sqrt(2) disorder r)
        gap_tol = 1e-9 * r if disorder == 0 else 4.0 * np.sqrt(2.0) * disorder * r
    rr = np.full(len(xy), float(r))
    contacts = geometric_contacts(xy[:, 0], xy[:, 1], rr, gap_tol=gap_tol)
    return Packing(disks=_disk_frame(xy[:, 0], xy[:, 1], rr), contacts=contacts)


def _origin(origin, r):
    return (float(r), float(r)) if origin is None else (float(origin[0]), float(origin[1]))


def triangular(nx: int, ny: int, *, r: float, disorder: float = 0.0, origin=None, rng=None,
               gap_tol: float | None = None) -> Packing:
    """Touching triangular lattice: ``ny`` rows of ``nx`` disks, odd rows shifted by r.

    Parameters
    ----------
    nx, ny : disks per row, rows.
    r : radius, px. Neighbour distance 2r, row spacing sqrt(3) r.
    disorder : std of gaussian positional noise, in units of r.
    origin : (x, y) of disk 0's centre, px; default (r, r).
    gap_tol : contact tolerance, px; default 1e-9 r without disorder, else 4 sqrt(2)
        disorder r (pairs that touched before the noise).
    """
    ox, oy = _origin(origin, r)
    j, i = np.mgrid[0:ny, 0:nx]
    x = ox + 2 * r * i + r * (j % 2)
    y = oy + np.sqrt(3.0) * r * j
    return _lattice(np.column_stack([x.ravel(), y.ravel()]), r=r, disorder=disorder, rng=rng,
                    gap_tol=gap_tol, kind="triangular")


def square(nx: int, ny: int, *, r: float, disorder: float = 0.0, origin=None, rng=None,
           gap_tol: float | None = None) -> Packing:
    """Touching square lattice, spacing 2r (see :func:`triangular` for the options)."""
    ox, oy = _origin(origin, r)
    j, i = np.mgrid[0:ny, 0:nx]
    return _lattice(np.column_stack([(ox + 2 * r * i).ravel(), (oy + 2 * r * j).ravel()]), r=r,
                    disorder=disorder, rng=rng, gap_tol=gap_tol, kind="square")


def honeycomb(nx: int, ny: int, *, r: float, disorder: float = 0.0, origin=None, rng=None,
              gap_tol: float | None = None) -> Packing:
    """Touching honeycomb lattice (bond 2r, coordination 3): ``ny`` rows of ``nx`` disks.

    Rows repeat every 4 with heights 0, b, 1.5b, 2.5b (b = 2r) and period 3b; rows 2, 3 of
    each period are shifted by sqrt(3) b / 2. See :func:`triangular` for the options.
    """
    ox, oy = _origin(origin, r)
    b = 2.0 * r
    j, i = np.mgrid[0:ny, 0:nx]
    m, q = np.divmod(j, 4)
    yoff = np.array([0.0, 1.0, 1.5, 2.5])[q]
    xoff = np.array([0.0, 0.0, 0.5, 0.5])[q]
    x = ox + np.sqrt(3.0) * b * (i + xoff)
    y = oy + b * (3.0 * m + yoff)
    return _lattice(np.column_stack([x.ravel(), y.ravel()]), r=r, disorder=disorder, rng=rng,
                    gap_tol=gap_tol, kind="honeycomb")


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


def _contacts_and_forces(p, r, box, walls, fext_idx, *, tol):
    """Overlapping pairs/walls and their harmonic normal forces (k = 1); rattlers removed."""
    n = len(p)
    pr = cKDTree(p).query_pairs(2 * r.max(), output_type="ndarray")
    if len(pr):
        i, j = pr[:, 0].copy(), pr[:, 1].copy()
        d = np.hypot(*(p[j] - p[i]).T)
        ov = r[i] + r[j] - d
        m = ov > tol
        i, j, ov = i[m], j[m], ov[m]
    else:
        i = j = np.zeros(0, int)
        ov = np.zeros(0)
    wi, wj, wov = [], [], []
    for w in walls:
        o = r - w.distance(p[:, 0], p[:, 1])
        k = np.flatnonzero(o > tol)
        wi.append(k)
        wj.append(np.full(len(k), w.id))
        wov.append(o[k])
    ci = np.concatenate([i] + wi).astype(int)
    cj = np.concatenate([j] + wj).astype(int)
    cov = np.concatenate([ov] + wov)
    alive = _prune(n, ci, cj, fext_idx)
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
        stick = alive & (slide == 0)
        sl = alive & (slide != 0)
        cols_n = np.flatnonzero(stick)
        cols_t = cols_n if frictional else cols_n[:0]
        cols_s = np.flatnonzero(sl)
        dirs_i = np.concatenate([cols_n, cols_t, cols_s])
        dirs = np.concatenate([nvec[cols_n], tvec[cols_t],
                               nvec[cols_s] + (slide[cols_s] * mu)[:, None] * tvec[cols_s]])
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
        hits = np.full(c, np.inf)
        m = alive & (dn < 0)
        hits[m] = fn[m] / -dn[m]
        kind = np.zeros(c, int)         # 1: opens, 2/3: slides with +/- sign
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


def jammed(n: int, *, radii=(20.0, 28.0), fractions=None, polydispersity: float = 0.0,
           aspect: float = 1.0, pressure: float = 0.1, overlap: float = 0.01, loads=None,
           friction: bool = True, mu: float = 0.5, rng=None, margin: float = 30.0) -> Packing:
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
        the packing carries them. A load on a rattler is an error.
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

    Returns
    -------
    Packing with ``walls`` = the 4 box walls, rattlers kept as disks without contacts.
    Every disk balances in force and torque to ``BALANCE_TOL`` of its mean force.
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
    gap = np.empty(len(ci))
    d = cj >= 0
    gap[d] = np.hypot(*(p[cj[d]] - p[ci[d]]).T) - r[ci[d]] - r[cj[d]]
    wmap = {w_.id: w_ for w_ in walls}
    for iw in np.flatnonzero(~d):
        gap[iw] = wmap[int(cj[iw])].distance(p[ci[iw], 0], p[ci[iw], 1]) - r[ci[iw]]
    contacts = pd.DataFrame({
        schema.I: ci.astype(np.int64), schema.J: cj.astype(np.int64), schema.X: cpt[:, 0],
        schema.Y: cpt[:, 1], schema.KIND: np.where(d, schema.KIND_DISK, schema.KIND_WALL),
        schema.GAP: gap, schema.FX: force[:, 0], schema.FY: force[:, 1]})
    contacts = contacts.sort_values([schema.I, schema.J], kind="stable").reset_index(drop=True)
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
