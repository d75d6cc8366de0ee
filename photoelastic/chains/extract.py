"""Observed force chains: the strong network grown from each load (Peters et al. 2005 rules).

Strong network
    A disk is strong when its G^2 exceeds ``mean + k std`` of the frame's finite disk G^2
    (k = 0: above the mean). Strong disks are linked by the (valid) disk-disk contacts.

Chains from a load (``observed_chains``)
    The load disk L (order 0) is the grain the load acts on; d0 is the load direction
    (fx, fy) normalised, pointing into the packing. A candidate next grain is a strong
    contact neighbour not yet used by this load's branches.

    * First links. Candidates n of L with link direction u = unit(x_n - x_L) in the
      half-space of the load, u . d0 > 0, are split by the side of d0 they lie on:
      ``cross(d0, u) = d0x uy - d0y ux >= 0`` is branch "+", < 0 is branch "-". In
      image coordinates (x right, y down) "+" is the positive rotation of the (x, y)
      frame, i.e. it *looks clockwise* on the displayed image; for a load pointing down
      the image (+y), "+" goes towards -x (left) and "-" towards +x (right). The first
      link of each branch is its side's strongest candidate (strength below); a candidate
      within ``straddle_deg`` (10 deg) of d0 counts for both sides (if both would take
      it, its own side does and the other takes its next best).
    * Growth. From the current grain, with the chain direction the last link's
      direction (or, with ``memory`` m > 1, the direction from the grain m links back),
      the candidates are strong neighbours whose link makes at most ``cone_deg``
      (Peters' alpha, 45 deg) with it; the strongest is taken. Once the chain has
      ``min_grains`` grains a candidate must also carry ``min_ratio`` (0.6) x the median
      strength of the chain's grains after L: a chain is a path of comparable forces,
      and the load leaving a chain's end lights its neighbours at a fraction of it. A
      branch stops when no candidate is left. Disks taken by one branch of a load are
      not used by its other branch (the branches of different loads may share disks).
    * Branches that reach ``min_grains`` grains, the load disk included, are kept, but for
      one whose median strength is below ``branch_ratio`` (0.5) x its other branch's: the
      load's spill beside a chain (the load disk lights its side neighbours).
    * Boundary: a chain ends at a grain with a valid wall contact ahead of it (within the
      cone of the chain direction), since the wall takes its force (``stop_at_walls``).

    * Strength (``strength="force"``, default): the calibrated force column (G^2 r^2
      without one), since in a bidisperse packing a large disk shows about half the G^2 of
      a small one under the same load.

    Peters et al.'s rule itself is ``PETERS_RULE``: ``strength="g2", min_ratio=0,
    branch_ratio=0, cone_deg=45, memory=1, tie_ratio=1`` (the
    brightest candidate, no floor, every branch kept). The defaults recover chains planted
    along the characteristics better (docs/photo_and_chains.md: grain Jaccard >= 0.9 on 55
    of 66 planted chains of seeds 1-70 against 34 with Peters' rule). ``select="aligned"``
    takes the highest ``strength x (1 + cos turn) / 2``.

Overview (``network_chains``)
    Without a load: every quasi-linear chain of the strong network, seeded from the
    strongest free disks, grown both ways with the same cone rule.

Ridges (``ridge_chains``)
    An image-level alternative for frames whose contacts are unreliable: the G^2 map is
    smoothed, thresholded and skeletonised, and from the skeleton point nearest the load
    the two longest skeleton paths obeying the same half-space, side and cone rules
    (on segments one disk scale long; the side is read on the chord over the first two
    segments, because the skeleton often leaves the load with a stub along the load
    direction before it forks) are kept.

Output: chains.csv rows ``chain, order, disk, x, y, load, branch`` (schema.CHAIN_COLUMNS
plus LOAD and BRANCH), order 0 at the load disk, chains numbered in load order, "+"
before "-".
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from photoelastic import schema

log = logging.getLogger(__name__)


OUTPUT_COLUMNS = tuple(schema.TABLES["chains"].columns)

#: Peters et al. (2005)'s rule as ``observed_chains`` keywords: the brightest strong
#: neighbour within 45 deg of the last link, no strength floor, every branch kept
PETERS_RULE = {"strength": "g2", "min_ratio": 0.0, "branch_ratio": 0.0, "cone_deg": 45.0,
               "memory": 1, "tie_ratio": 1.0}


def _disk_contacts(contacts: pd.DataFrame | None) -> np.ndarray:
    """(M, 2) int pairs of disk ids joined by a valid disk-disk contact."""
    if contacts is None or len(contacts) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    c = contacts
    keep = np.asarray(c[schema.J], dtype=np.int64) >= 0
    if schema.KIND in c.columns:
        keep &= (c[schema.KIND] == schema.KIND_DISK).to_numpy()
    if schema.VALID in c.columns:
        keep &= c[schema.VALID].fillna(False).astype(bool).to_numpy()
    return np.column_stack([np.asarray(c[schema.I], dtype=np.int64)[keep],
                            np.asarray(c[schema.J], dtype=np.int64)[keep]])


def strong_network(disks_g2, contacts=None, *, k: float = 0.0,
                   isolated: bool = True) -> np.ndarray:
    """Strong disks: G^2 above ``mean + k std`` of the finite disk G^2 of the frame.

    Parameters
    ----------
    disks_g2 : (N,) array of disk G^2 (disk id = position), or the disks DataFrame
        (columns id and g2).
    contacts : contacts DataFrame (i, j, kind[, valid]) or None. Only used when
        ``isolated`` is False.
    k : threshold in standard deviations above the mean.
    isolated : keep strong disks that have no strong contact neighbour (default). With
        False they are dropped, since they cannot be part of a chain.

    Returns
    -------
    (N,) bool array in the order of ``disks_g2``; NaN G^2 is never strong.
    """
    if hasattr(disks_g2, "columns"):
        g = np.asarray(disks_g2[schema.G2], dtype=np.float64)
        ids = np.asarray(disks_g2[schema.ID], dtype=np.int64)
    else:
        g = np.asarray(disks_g2, dtype=np.float64).ravel()
        ids = np.arange(g.size)
    fin = np.isfinite(g)
    if not fin.any():
        return np.zeros(g.size, dtype=bool)
    thr = g[fin].mean() + k * (g[fin].std() if fin.sum() > 1 else 0.0)
    with np.errstate(invalid="ignore"):
        strong = fin & (g > thr)
    if not isolated:
        pairs = _disk_contacts(contacts)
        pos = {int(d): n for n, d in enumerate(ids)}
        has = np.zeros(g.size, dtype=bool)
        for a, b in pairs:
            pa, pb = pos.get(int(a)), pos.get(int(b))
            if pa is not None and pb is not None and strong[pa] and strong[pb]:
                has[pa] = has[pb] = True
        strong &= has
    return strong


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.where(n > 0, n, 1.0)[..., None]


def _load_direction(row, centre_xy) -> np.ndarray:
    f = np.array([row.get(schema.FX, np.nan), row.get(schema.FY, np.nan)], dtype=np.float64)
    if np.all(np.isfinite(f)) and np.hypot(*f) > 0:
        return f / np.hypot(*f)
    # no usable force vector: push from the load point towards the load disk's centre
    d = np.asarray(centre_xy, dtype=np.float64) - np.array([row[schema.X], row[schema.Y]], float)
    if np.hypot(*d) == 0:
        raise ValueError(f"load {row.get(schema.LOAD)}: no force vector and the load point is "
                         "the disk centre, so the load direction is undefined")
    return d / np.hypot(*d)


def _load_disk(row, ids, xy, r) -> int | None:
    d = row.get(schema.DISK, -1)
    if d is not None and np.isfinite(d) and int(d) >= 0 and int(d) in ids:
        return int(d)
    p = np.array([row[schema.X], row[schema.Y]], dtype=np.float64)
    dist = np.hypot(*(xy - p).T) - (r if r is not None else 0.0)
    dist = np.where(np.isfinite(dist), dist, np.inf)   # argmin would take a NaN disk
    if not len(ids) or not np.isfinite(dist).any():
        return None
    return int(ids[int(np.argmin(dist))])


def _wall_points(contacts: pd.DataFrame | None, pos: dict) -> dict[int, list[np.ndarray]]:
    """Per disk position: the points (x, y) px of its valid wall contacts (wall rows: j < 0)."""
    out: dict[int, list[np.ndarray]] = {}
    if contacts is None or len(contacts) == 0 or schema.J not in contacts:
        return out
    c = contacts
    keep = np.asarray(c[schema.J], dtype=np.int64) < 0
    if schema.VALID in c.columns:
        keep &= c[schema.VALID].fillna(False).astype(bool).to_numpy()
    for i, x, y in zip(np.asarray(c[schema.I])[keep], np.asarray(c[schema.X], float)[keep],
                       np.asarray(c[schema.Y], float)[keep]):
        p = pos.get(int(i))
        if p is not None and np.isfinite(x) and np.isfinite(y):
            out.setdefault(p, []).append(np.array([x, y]))
    return out


def _chain_strength(gkey: np.ndarray, path: list[int]) -> float:
    """Median strength of a chain's grains after the load disk (``path[0]``)."""
    return float(np.median(gkey[path[1:]]))


def _grow(xy, gkey, strong, nbrs, start, used, cos_cone, memory, *, select="strongest",
          min_ratio=0.0, min_grains=3, walls=None, tie_ratio=1.0):
    """Extend ``start`` (load disk, first link) greedily through free strong neighbours.

    A candidate link must make an angle of at most the cone with the chain direction
    (from the grain ``memory`` links back to the current one) and, with ``min_ratio`` > 0,
    once the path has ``min_grains`` grains, the candidate's strength must be at least
    ``min_ratio`` x the median strength of the path's grains after the load disk.
    ``select = "strongest"`` takes the highest strength (then lowest index; Peters);
    ``"aligned"`` the highest ``strength x (1 + cos turn) / 2``; with ``tie_ratio`` < 1 the
    candidates within that fraction of the best score go first, straightest first. The
    chain stops at a grain
    touching a wall it runs into (``walls``: the grain's wall contact points; the direction
    towards one is within the cone of the chain direction): the wall takes the chain's
    force there. (A
    depth-first search for the longest admissible path was tried and recovered planted
    chains worse: it wanders through the strong neighbours of a chain.)
    """
    def options(path, taken):
        cur, back = path[-1], path[max(len(path) - 1 - memory, 0)]
        dirn = _unit(xy[cur] - xy[back])
        floor = (min_ratio * _chain_strength(gkey, path)
                 if min_ratio > 0 and len(path) >= min_grains else -np.inf)
        out = []
        for n in set(nbrs[cur]):
            if not strong[n] or n in taken or gkey[n] < floor:
                continue
            c = float(_unit(xy[n] - xy[cur]) @ dirn)
            if c >= cos_cone - 1e-12:
                score = gkey[n] * (1.0 + c) / 2.0 if select == "aligned" else gkey[n]
                out.append((-score, -c, n))
        out.sort()
        if tie_ratio < 1.0 and out and -out[0][0] > 0:
            # strengths the image cannot tell apart: the straighter continuation
            tied = [o for o in out if -o[0] >= tie_ratio * -out[0][0]]
            out = sorted(tied, key=lambda o: (o[1], o[0], o[2])) + out[len(tied):]
        return [n for _, _, n in out]

    def at_wall(path):
        if not walls or path[-1] not in walls or len(path) < 2:
            return False
        cur, back = path[-1], path[max(len(path) - 1 - memory, 0)]
        dirn = _unit(xy[cur] - xy[back])
        return any(_unit(w - xy[cur]) @ dirn >= cos_cone - 1e-12 for w in walls[cur])

    path = list(start)
    taken = set(used) | set(path)
    while not at_wall(path):
        opt = options(path, taken)
        if not opt:
            return path
        path.append(opt[0])
        taken.add(opt[0])
    return path


def _strength(disks: pd.DataFrame, g: np.ndarray, strength: str) -> np.ndarray:
    """Per-disk key that ranks candidates: G^2, or the calibrated force (``force`` column;
    G^2 r^2 where it is missing, the scaling G^2 ~ F / R^2 of docs/photo_and_chains.md)."""
    if strength == "g2":
        return g
    r = np.asarray(disks[schema.R], float) if schema.R in disks.columns else np.ones(len(g))
    proxy = g * r * r
    if schema.FORCE in disks.columns:
        f = np.asarray(disks[schema.FORCE], dtype=np.float64)
        if np.isfinite(f).any():
            # the proxy in the force's units, matched on the disks that have both
            both = np.isfinite(f) & np.isfinite(proxy) & (proxy > 0)
            scale = float(np.median(f[both] / proxy[both])) if both.any() else 1.0
            return np.where(np.isfinite(f), f, proxy * scale)
    return proxy


def observed_chains(disks: pd.DataFrame, contacts: pd.DataFrame | None, loads: pd.DataFrame,
                    *, k: float = 0.0, cone_deg: float = 60.0, min_grains: int = 3,
                    memory: int = 3, strength: str = "force", select: str = "strongest",
                    min_ratio: float = 0.4, stop_at_walls: bool = True,
                    straddle_deg: float = 10.0, branch_ratio: float = 0.5,
                    tie_ratio: float = 0.9) -> pd.DataFrame:
    """Force chains grown through the strong network from each load disk.

    Parameters
    ----------
    disks : DataFrame with id, x, y (px), g2 (and optionally r, used to find the load
        disk when ``loads.disk`` is missing or -1, and force, see ``strength``).
    contacts : DataFrame i, j, x, y, kind (+ valid): only valid disk-disk rows link grains;
        valid wall rows (j < 0, x, y the contact point) end chains that run into a wall.
    loads : DataFrame load, x, y, fx, fy, disk (px; any force units, only the direction
        is used).
    k : strong-network threshold, ``g2 > mean + k std``.
    cone_deg : largest angle between a new link and the chain direction, degrees.
    min_grains : shortest chain kept, load disk included.
    memory : links that define the chain direction: from the grain ``memory`` links
        back (or the load disk) to the current grain. 1 is Peters' rule (the last
        link). Chains planted along straight rays in jammed bidisperse packings zigzag
        at the grain scale (successive links turn by up to ~80 deg), which Peters'
        45 deg rule cannot follow; ``cone_deg=90, memory=3`` (only forward progress
        along the chain's 3-link direction) follows them (docs/photo_and_chains.md).
    strength : what ranks the admissible strong neighbours: ``"force"`` (default): the
        calibrated ``force`` column when present (else G^2 r^2): in a bidisperse packing a
        large disk carries the same load with about half the G^2 of a small one, so G^2
        favours small side disks over large chain disks; or ``"g2"`` (Peters: the
        brightest). The strong network itself is always defined by G^2.
    select : ``"strongest"`` (default): the admissible neighbour of highest strength;
        ``"aligned"``: the highest ``strength x (1 + cos turn) / 2`` (turn = angle of the
        link to the chain direction), which prefers the straighter of comparable grains.
    min_ratio : > 0 (default 0.4): once a chain has ``min_grains`` grains, a neighbour
        qualifies only when its strength is at least this fraction of the median strength
        of the chain's grains after the load disk (a chain is a path of comparable
        forces; the load that leaves a chain's end lights its neighbours at a fraction of
        it). A shorter chain is not judged yet: its median is its first link's, lit by
        the point load itself, while a chain's last grain, which spreads the force over
        several contacts, shows about half that. 0 is Peters' rule (with
        ``strength="g2", branch_ratio=0``).
    stop_at_walls : a chain ends at a grain with a valid wall contact that lies within
        the cone ahead (the wall takes the force); default True.
    straddle_deg : a first-link candidate within this angle of the load direction may
        start either branch (when both branches want it, the side it lies on takes it
        and the other branch its next best): a chain running straight on from the load
        would otherwise compete with every brighter grain on its side, by a fraction of a
        degree, and be lost (bar-descent frame_174: the column under the bar).
    branch_ratio : a load's branch whose median strength (grains after the load disk) is
        below this fraction of its other branch's is dropped: it is the load's spill
        beside a chain (the load disk lights its side neighbours), not a second chain
        (default 0.5; 0 keeps every branch of ``min_grains``).
    tie_ratio : candidates whose strength is at least this fraction of the strongest's are
        told apart by geometry, not by strength: the one that turns least from the chain
        direction continues it (default 0.9). A noisy image ranks near-equal grains at
        random (5 % noise: ~3 % force error per disk on physical scenes, so a 4 % lead
        flips), and one flipped fork loses the rest of a long chain; 1 is strongest only.

    Returns
    -------
    DataFrame with columns chain, order, disk, x, y, load, branch (see the module
    docstring for the rules); x, y are the disk centres, px.
    """
    if not 0.0 <= cone_deg <= 180.0:
        raise ValueError(f"observed_chains: cone_deg must be in [0, 180], got {cone_deg}")
    if min_grains < 1:
        raise ValueError(f"observed_chains: min_grains must be >= 1, got {min_grains}")
    if memory < 1:
        raise ValueError(f"observed_chains: memory must be >= 1, got {memory}")
    if strength not in ("g2", "force"):
        raise ValueError(f"observed_chains: strength must be 'g2' or 'force', got {strength!r}")
    if select not in ("strongest", "aligned"):
        raise ValueError(f"observed_chains: select must be 'strongest' or 'aligned', got "
                         f"{select!r}")
    if not 0.0 <= min_ratio <= 1.0:
        raise ValueError(f"observed_chains: min_ratio must be in [0, 1], got {min_ratio}")
    if not 0.0 <= tie_ratio <= 1.0:
        raise ValueError(f"observed_chains: tie_ratio must be in [0, 1], got {tie_ratio}")
    if not 0.0 <= branch_ratio <= 1.0:
        raise ValueError(f"observed_chains: branch_ratio must be in [0, 1], got {branch_ratio}")
    if not 0.0 <= straddle_deg < 90.0:
        raise ValueError(f"observed_chains: straddle_deg must be in [0, 90), got "
                         f"{straddle_deg}")
    if schema.G2 not in disks.columns:
        raise ValueError("observed_chains: disks has no 'g2' column (run photo.disk_g2 first)")
    if len(disks) == 0 or loads is None or len(loads) == 0:
        return schema.empty("chains")
    ids = np.asarray(disks[schema.ID], dtype=np.int64)
    xy = np.column_stack([np.asarray(disks[schema.X], float), np.asarray(disks[schema.Y], float)])
    g = np.asarray(disks[schema.G2], dtype=np.float64)
    r = np.asarray(disks[schema.R], float) if schema.R in disks.columns else None
    pos = {int(d): n for n, d in enumerate(ids)}
    strong = strong_network(g, None, k=k)
    nbrs: list[list[int]] = [[] for _ in ids]
    for a, b in _disk_contacts(contacts):
        pa, pb = pos.get(int(a)), pos.get(int(b))
        if pa is None or pb is None or pa == pb:
            continue
        nbrs[pa].append(pb)
        nbrs[pb].append(pa)
    walls = _wall_points(contacts, pos) if stop_at_walls else None
    cos_cone = np.cos(np.radians(cone_deg))
    key = _strength(disks, g, strength)
    gkey = np.where(np.isfinite(key), key, -np.inf)

    rows = []
    chain_id = 0
    for _, ld in loads.iterrows():
        ld = ld.to_dict()
        start = _load_disk(ld, ids, xy, r)
        if start is None:
            continue
        p0 = pos[start]
        d0 = _load_direction(ld, xy[p0])
        used = {p0}
        cand = [n for n in set(nbrs[p0]) if strong[n]]
        firsts: dict[str, int] = {}
        if cand:
            u = _unit(xy[cand] - xy[p0])
            ahead = u @ d0 > 0
            side = d0[0] * u[:, 1] - d0[1] * u[:, 0]
            eps = np.sin(np.radians(straddle_deg))
            P, M = schema.BRANCH_PLUS, schema.BRANCH_MINUS
            ranked = {name: sorted((c for c, a, o in zip(cand, ahead, on) if a and o),
                                   key=lambda n: (-gkey[n], n))
                      for name, on in ((P, side >= -eps), (M, side < eps))}
            if ranked[P] and ranked[M] and ranked[P][0] == ranked[M][0]:
                c0 = ranked[P][0]          # a straddling grain both want: its own side's
                own = P if side[cand.index(c0)] >= 0 else M
                firsts[own] = c0
                other = M if own == P else P
                rest = [n for n in ranked[other] if n != c0]
                if rest:
                    firsts[other] = rest[0]
            else:
                firsts.update({name: r[0] for name, r in ranked.items() if r})
        used.update(firsts.values())
        kept = []
        for name in (schema.BRANCH_PLUS, schema.BRANCH_MINUS):
            if name not in firsts:
                continue
            path = _grow(xy, gkey, strong, nbrs, [p0, firsts[name]], used, cos_cone, memory,
                         select=select, min_ratio=min_ratio, min_grains=min_grains,
                         walls=walls, tie_ratio=tie_ratio)
            used.update(path)
            if len(path) >= min_grains:
                kept.append((name, path))
        if branch_ratio > 0 and len(kept) > 1:
            med = [_chain_strength(gkey, path) for _, path in kept]
            kept = [b for b, m in zip(kept, med) if m >= branch_ratio * max(med)]
        for name, path in kept:
            for order, p in enumerate(path):
                rows.append((chain_id, order, int(ids[p]), float(xy[p, 0]), float(xy[p, 1]),
                             int(ld[schema.LOAD]), name))
            chain_id += 1
    if not rows:
        return schema.empty("chains")
    out = pd.DataFrame(rows, columns=list(OUTPUT_COLUMNS))
    log.debug("observed_chains: %d chains, %d rows", chain_id, len(out))
    return out


def network_chains(disks: pd.DataFrame, contacts: pd.DataFrame | None, *, k: float = 0.0,
                   cone_deg: float = 45.0, min_grains: int = 3, memory: int = 1) -> pd.DataFrame:
    """All quasi-linear chains of the strong network, without a load (for overview pictures).

    Seeds are strong disks in decreasing G^2; from a seed s not yet in a chain, the link
    to its strongest free strong neighbour n fixes a direction, and the chain is grown
    forwards from n and backwards from s with the cone rule of :func:`observed_chains`
    (highest G^2 within ``cone_deg`` of the current direction, the direction from the
    grain ``memory`` links back). The defaults are Peters' geometry (45 deg from the last
    link), not the load chains' (60 deg over 3 links): without a load to start from, a
    wider cone joins neighbouring chains (pegs-step09: the central column is lost). A disk
    belongs to at
    most one chain; chains with fewer than ``min_grains`` grains are dropped (their
    disks stay free for later seeds).

    Returns
    -------
    DataFrame chain, order, disk, x, y, load, branch with load = -1 and branch "" (order
    runs from one end of the chain to the other).
    """
    if schema.G2 not in disks.columns:
        raise ValueError("network_chains: disks has no 'g2' column (run photo.disk_g2 first)")
    if len(disks) == 0:
        return schema.empty("chains")
    ids = np.asarray(disks[schema.ID], dtype=np.int64)
    xy = np.column_stack([np.asarray(disks[schema.X], float), np.asarray(disks[schema.Y], float)])
    g = np.asarray(disks[schema.G2], dtype=np.float64)
    gkey = np.where(np.isfinite(g), g, -np.inf)
    strong = strong_network(g, None, k=k)
    pos = {int(d): n for n, d in enumerate(ids)}
    nbrs: list[set[int]] = [set() for _ in ids]
    for a, b in _disk_contacts(contacts):
        pa, pb = pos.get(int(a)), pos.get(int(b))
        if pa is not None and pb is not None and pa != pb and strong[pa] and strong[pb]:
            nbrs[pa].add(pb)
            nbrs[pb].add(pa)
    cos_cone = np.cos(np.radians(cone_deg))
    taken = np.zeros(len(ids), dtype=bool)

    def grow(path: list[int], busy: set[int]) -> list[int]:
        while True:
            cur, prev = path[-1], path[max(len(path) - 1 - memory, 0)]
            dirn = _unit(xy[cur] - xy[prev])
            best = None
            for n in nbrs[cur]:
                if taken[n] or n in busy:
                    continue
                if _unit(xy[n] - xy[cur]) @ dirn >= cos_cone - 1e-12:
                    if best is None or (gkey[n], -n) > (gkey[best], -best):
                        best = n
            if best is None:
                return path
            path.append(best)
            busy.add(best)

    rows, chain_id = [], 0
    for s in np.argsort(-gkey, kind="stable"):
        if not strong[s] or taken[s]:
            continue
        free = [n for n in nbrs[s] if not taken[n]]
        if not free:
            continue
        n = max(free, key=lambda m: (gkey[m], -m))
        busy = {s, n}
        fwd = grow([s, n], busy)
        back = grow([n, s], busy)
        path = back[::-1][:-2] + fwd  # back = [n, s, ...]: reversed it ends with s, n
        if len(path) < min_grains:
            continue
        taken[path] = True
        for order, p in enumerate(path):
            rows.append((chain_id, order, int(ids[p]), float(xy[p, 0]), float(xy[p, 1]), -1, ""))
        chain_id += 1
    if not rows:
        return schema.empty("chains")
    return pd.DataFrame(rows, columns=list(OUTPUT_COLUMNS))
