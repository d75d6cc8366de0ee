"""Null predictors: curves a theory must beat, in the tracer's curves schema.

- ``straight``: one ray from the load point along the load direction.
- ``fixed30``: two rays at +-30 deg about the load direction, whatever the fabric.
  Branch "+" is the load direction turned by +30 deg with the rotation matrix
  [[c, -s], [s, c]] applied to (x, y) in image coordinates (y down, so "+" turns
  clockwise on screen), "-" by -30 deg.
- ``random_walk``: two walks on the contact network from the load grain, each
  step to a uniformly chosen neighbour that the walk has not visited and whose
  centre lies strictly ahead of the load line (the line through the load point
  perpendicular to the load direction). That is the only forward bias: the walk
  may turn sideways or back towards the load line, but never crosses it back out
  of the packing. A walk has as many grains as the predicted ray of the same
  load and branch visited: at a dead end it backs up and tries another neighbour
  (a randomised depth-first search for a self-avoiding path), so the null is not
  weakened by walks that trap themselves; it is shorter only when the network
  ahead of the load has no such path. The two branches' walks are independent;
  ``n_walks`` seeded samples are returned.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from photoelastic import schema as S

log = logging.getLogger(__name__)

NULL_KINDS = ("straight", "fixed30", "random_walk")


def _load_rows(loads: pd.DataFrame) -> list[dict]:
    if loads is None or len(loads) == 0:
        return []
    for c in (S.X, S.Y, S.FX, S.FY):
        if c not in loads.columns:
            raise ValueError(f"loads: missing column {c!r}")
    rows: list[dict] = []
    for n, row in enumerate(loads.itertuples(index=False)):
        r = row._asdict()
        load = int(r.get(S.LOAD, n))
        f = np.array([r[S.FX], r[S.FY]], dtype=float)
        nf = float(np.hypot(*f)) if np.all(np.isfinite(f)) else 0.0
        if nf == 0:
            raise ValueError(f"loads: load {load} has no direction (fx, fy = {f[0]}, {f[1]})")
        disk = r.get(S.DISK, -1)
        disk = int(disk) if disk is not None and np.isfinite(disk) else -1
        if any(ld["load"] == load for ld in rows):
            # the curves of one load are one (load, branch) key: a second would be merged in
            raise ValueError(f"loads: load id {load} appears more than once")
        rows.append({"load": load, "p": np.array([r[S.X], r[S.Y]], float), "u": f / nf,
                     "disk": disk})
    return rows


def _per_load(value: Any, loads: list[dict], name: str) -> dict[int, float]:
    if isinstance(value, Mapping):
        out = {}
        for ld in loads:
            if ld["load"] not in value:
                raise ValueError(f"{name}: no value for load {ld['load']}")
            out[ld["load"]] = float(value[ld["load"]])
        return out
    if np.ndim(value) == 0:
        return {ld["load"]: float(value) for ld in loads}
    vals = list(value)
    if len(vals) != len(loads):
        raise ValueError(f"{name}: {len(vals)} values for {len(loads)} loads")
    return {ld["load"]: float(v) for ld, v in zip(loads, vals)}


class _Grains:
    """Disk lookup: which grain holds a point; centres by id."""

    def __init__(self, disks: pd.DataFrame | None):
        if disks is None or len(disks) == 0:
            self.ids = np.zeros(0, int)
            self.xy = np.zeros((0, 2))
            self.r = np.zeros(0)
            self.tree = None
        else:
            self.ids = disks[S.ID].to_numpy(int) if S.ID in disks.columns else np.arange(len(disks))
            self.xy = disks[[S.X, S.Y]].to_numpy(float)
            self.r = disks[S.R].to_numpy(float)
            self.tree = cKDTree(self.xy)
        self.index = {int(g): k for k, g in enumerate(self.ids)}

    def of(self, pts: np.ndarray) -> np.ndarray:
        """(K,) id of the grain containing each point (K, 2), -1 outside every grain."""
        if self.tree is None:
            return np.full(len(pts), -1, int)
        k = min(4, len(self.ids))
        dist, idx = self.tree.query(pts, k=k)
        dist, idx = dist.reshape(len(pts), k), idx.reshape(len(pts), k)
        inside = dist <= self.r[idx]
        # of the (few) grains containing the point, the one whose centre is nearest in radii
        rel = np.where(inside, dist / self.r[idx], np.inf)
        best = np.argmin(rel, axis=1)
        got = np.isfinite(rel[np.arange(len(pts)), best])
        return np.where(got, self.ids[idx[np.arange(len(pts)), best]], -1)


def _ray(ld: dict, direction: np.ndarray, length: float, spacing: float,
         grains: _Grains) -> tuple[np.ndarray, np.ndarray]:
    """(xy (M, 2) px, disk (M,)) of a straight ray from the load point."""
    # a ray of no length is its load point (the tracer's one-point ray)
    s = np.append(np.arange(0.0, length, spacing), length) if length > 0 else np.zeros(1)
    pts = ld["p"][None, :] + s[:, None] * direction[None, :]
    disk = grains.of(pts)
    if ld["disk"] >= 0:
        disk[0] = ld["disk"]
    return pts, disk


def _rot(u: np.ndarray, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])


def _adjacency(contacts: pd.DataFrame | None, grains: _Grains) -> dict[int, list[int]]:
    adj: dict[int, set[int]] = {int(g): set() for g in grains.ids}
    if contacts is None or len(contacts) == 0:
        return {g: [] for g in adj}
    c = contacts
    keep = c[S.J].to_numpy() >= 0
    if S.KIND in c.columns:
        keep &= (c[S.KIND] == S.KIND_DISK).to_numpy()
    if S.VALID in c.columns:
        keep &= c[S.VALID].fillna(False).to_numpy(bool)
    for i, j in zip(c[S.I].to_numpy(int)[keep], c[S.J].to_numpy(int)[keep]):
        if i in adj and j in adj and i != j:
            adj[i].add(j)
            adj[j].add(i)
    # sorted so a seed gives the same walk whatever the contacts' row order
    return {g: sorted(v) for g, v in adj.items()}


def _start_grain(ld: dict, grains: _Grains) -> int:
    if ld["disk"] >= 0 and ld["disk"] in grains.index:
        return ld["disk"]
    if grains.tree is None:
        return -1
    g = int(grains.of(ld["p"][None, :])[0])
    if g >= 0:
        return g
    _, k = grains.tree.query(ld["p"])
    return int(grains.ids[int(k)])


def _walk(ld: dict, start: int, n_grains: int, adj: dict, grains: _Grains,
          rng: np.random.Generator, budget: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """A random self-avoiding path of ``n_grains`` grains ahead of the load line.

    Each step goes to a uniformly chosen unvisited neighbour ahead of the line; at
    a dead end the walk backs up and tries another neighbour (a randomised
    depth-first search, at most ``budget * n_grains`` moves), so the walk has the
    ray's grain count whenever the network allows. Dead ends are not drawn; if
    no long enough path is found, the longest one seen is returned: (xy (M, 2) px, disk
    (M,)), from the load point through the grains' centres.
    """

    def options(g: int) -> list[int]:
        ok = [h for h in adj.get(g, ())
              if h not in seen
              and float(np.dot(grains.xy[grains.index[h]] - ld["p"], ld["u"])) > 0]
        return [ok[k] for k in rng.permutation(len(ok))]

    path = [start]
    seen = {start}
    stack = [options(start)]
    best = list(path)
    moves = budget * n_grains
    while len(path) < n_grains and moves > 0:
        moves -= 1
        if stack[-1]:
            g = stack[-1].pop()
            if g in seen:
                continue
            path.append(g)
            seen.add(g)
            stack.append(options(g))
            if len(path) > len(best):
                best = list(path)
        elif len(path) > 1:
            seen.discard(path.pop())
            stack.pop()
        else:
            break
    path = path if len(path) >= n_grains else best
    centres = grains.xy[[grains.index[g] for g in path]]
    pts = np.vstack([ld["p"][None, :], centres])
    return pts, np.array([start] + path, dtype=np.int64)


def null_curves(kind: str, loads: pd.DataFrame, disks: pd.DataFrame | None,
                contacts: pd.DataFrame | None, *, diameter: float, length: Any,
                rng: Any = None, n_walks: int = 50, n_grains: Any = None,
                spacing: float = 0.25, angle_deg: float = 30.0) -> list[pd.DataFrame]:
    """Null-predictor curves in the tracer's schema (load, branch, step, x, y, disk).

    Parameters
    ----------
    kind : {"straight", "fixed30", "random_walk"}
        See the module docstring.
    loads : DataFrame
        load, x, y, fx, fy (px; force in any unit, only its direction is used)
        and optionally disk (the loaded grain).
    disks : DataFrame
        id, x, y, r (px): used to label points with the grain holding them and,
        for the random walk, as the walk's nodes.
    contacts : DataFrame
        i, j (+ kind, valid): the random walk's edges (disk-disk rows; only valid
        ones when a ``valid`` column is present).
    diameter : float
        Mean disk diameter d, px.
    length : float, sequence or mapping load -> float
        Ray length, px (straight, fixed30), per load or for all.
    rng : numpy Generator or int seed
        Random walks only.
    n_walks : int
        Number of random-walk samples returned.
    n_grains : None, int or mapping (load, branch) -> int
        Grains per walk (including the load grain), normally those of the
        predicted ray of the same load and branch; None: round(length / d) + 1.
    spacing : float
        Point spacing along straight rays, disk diameters.
    angle_deg : float
        Half-angle of the fixed rays, degrees (30 for the ``fixed30`` null).

    Returns
    -------
    list of DataFrames: one for "straight" and "fixed30", ``n_walks`` for
    "random_walk", each holding the curves of every load.
    """
    return [_as_curves(sample) for sample in null_rays(
        kind, loads, disks, contacts, diameter=diameter, length=length, rng=rng,
        n_walks=n_walks, n_grains=n_grains, spacing=spacing, angle_deg=angle_deg)]


def _as_curves(sample: dict) -> pd.DataFrame:
    """One :func:`null_rays` sample as a curves DataFrame (load, branch, step, x, y, disk)."""
    cols = list(S.CURVE_COLUMNS)
    parts = [pd.DataFrame({S.LOAD: load, S.BRANCH: branch, S.STEP: np.arange(len(xy)),
                           S.X: xy[:, 0], S.Y: xy[:, 1], S.DISK: disk})
             for (load, branch), (xy, disk) in sample.items()]
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=object if c == S.BRANCH else float)
                             for c in cols})
    return pd.concat(parts, ignore_index=True)[cols]


def null_rays(kind: str, loads: pd.DataFrame, disks: pd.DataFrame | None,
              contacts: pd.DataFrame | None, *, diameter: float, length: Any,
              rng: Any = None, n_walks: int = 50, n_grains: Any = None,
              spacing: float = 0.25, angle_deg: float = 30.0) -> list[dict]:
    """The curves of :func:`null_curves` (same parameters, same draws) as arrays.

    Returns
    -------
    list (one per sample) of dicts ``{(load, branch): (xy (M, 2) px, disk (M,))}`` in
    the loads' order, "+" before "-", points in step order. The scorer takes them as
    they are: building and parsing a DataFrame per random walk cost it more than
    scoring the walk.
    """
    if kind not in NULL_KINDS:
        raise ValueError(f"null_curves: unknown kind {kind!r} (use one of {', '.join(NULL_KINDS)})")
    if not diameter > 0:
        raise ValueError(f"null_curves: diameter must be positive, got {diameter!r}")
    rows = _load_rows(loads)
    grains = _Grains(disks)
    if not rows:
        return [{}] if kind != "random_walk" else [{} for _ in range(int(n_walks))]
    lengths = _per_load(length, rows, "length")
    if kind in ("straight", "fixed30"):
        rays = {}
        for ld in rows:
            ell = max(lengths[ld["load"]], 0.0)
            if kind == "straight":
                rays[ld["load"], S.BRANCH_PLUS] = _ray(ld, ld["u"], ell, spacing * diameter,
                                                        grains)
            else:
                for br, sign in ((S.BRANCH_PLUS, 1.0), (S.BRANCH_MINUS, -1.0)):
                    rays[ld["load"], br] = _ray(ld, _rot(ld["u"], sign * angle_deg), ell,
                                                spacing * diameter, grains)
        return [rays]

    if grains.tree is None:
        raise ValueError("null_curves: the random walk needs disks")
    gen = np.random.default_rng(rng)
    adj = _adjacency(contacts, grains)
    starts = {ld["load"]: _start_grain(ld, grains) for ld in rows}

    def count(load: int, branch: str) -> int:
        if n_grains is None:
            return int(round(lengths[load] / diameter)) + 1
        if isinstance(n_grains, Mapping):
            return int(n_grains.get((load, branch), round(lengths[load] / diameter) + 1))
        return int(n_grains)

    return [{(ld["load"], br): _walk(ld, starts[ld["load"]], max(count(ld["load"], br), 1),
                                     adj, grains, gen)
             for ld in rows for br in (S.BRANCH_PLUS, S.BRANCH_MINUS)}
            for _ in range(int(n_walks))]
