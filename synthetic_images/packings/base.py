"""The Packing record and its tables; contacts from geometry; touching lattices."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import schema
from photoelastic.detect.walls import Wall
from synthetic_images.packings.mechanics import force_balance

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


def contact_table(p: np.ndarray, r: np.ndarray, ci: np.ndarray, cj: np.ndarray,
                  cpt: np.ndarray, force: np.ndarray, walls: Sequence[Wall]) -> pd.DataFrame:
    """Contacts table (schema columns, sorted by i, j) of pairs ``ci``-``cj`` (cj < 0: the
    wall of that id) with contact points ``cpt`` (K, 2) and forces on ``ci`` (K, 2), N;
    gaps from the centres ``p`` (N, 2) and radii ``r``, px."""
    d = cj >= 0
    gap = np.empty(len(ci))
    gap[d] = np.hypot(*(p[cj[d]] - p[ci[d]]).T) - r[ci[d]] - r[cj[d]]
    wmap = {w_.id: w_ for w_ in walls}
    for iw in np.flatnonzero(~d):
        gap[iw] = wmap[int(cj[iw])].distance(p[ci[iw], 0], p[ci[iw], 1]) - r[ci[iw]]
    contacts = pd.DataFrame({
        schema.I: ci.astype(np.int64), schema.J: cj.astype(np.int64), schema.X: cpt[:, 0],
        schema.Y: cpt[:, 1], schema.KIND: np.where(d, schema.KIND_DISK, schema.KIND_WALL),
        schema.GAP: gap, schema.FX: force[:, 0], schema.FY: force[:, 1]})
    return contacts.sort_values([schema.I, schema.J], kind="stable").reset_index(drop=True)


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
        """Per-disk residuals of force and torque balance (contacts, walls, loads and, in
        gravity scenes, the disks' ``weight`` column: in the net force only, at the centre).

        Returns
        -------
        DataFrame with one row per disk: ``id``; ``fx, fy`` net force (N); ``force`` = |F|;
        ``torque`` net torque about the centre (N px); ``mean_f`` mean |f| over the disk's
        contacts and loads (N); ``rel_force`` = |F| / mean_f and ``rel_torque`` =
        |torque| / (r mean_f) (0 for a disk without forces); ``ncontacts``.
        """
        return force_balance(self.disks, self.contacts, self.loads)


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
