"""Where planted chains go: straight or characteristic curves from the loads, chains planted
along the traced characteristics, and the controls planted away from them."""

from __future__ import annotations

import logging
from typing import cast

import numpy as np

from photoelastic import schema
from photoelastic.theory import fabric_tensors, resolve_loads, trace
from synthetic_images import packings as pk

log = logging.getLogger(__name__)


def default_curves(packing: pk.Packing, *, angle_deg: float = 30.0) -> list[np.ndarray]:
    """Two straight rays from the top-centre disk's top, +-angle from the vertical (down)."""
    d = packing.disks
    box = packing.box
    xc = 0.5 * (box[0] + box[2]) if box else float(d[schema.X].mean())
    top = d[schema.Y] - d[schema.R]
    band = (d[schema.X] - xc).abs() < 2 * d[schema.R].mean()
    # disks have an integer index: idxmin's label (typed Hashable) is an int
    k = int(cast(int, top[band].idxmin() if band.any() else top.idxmin()))
    x0, y0 = float(d[schema.X].at[k]), float(d[schema.Y].at[k] - d[schema.R].at[k])
    y1 = box[3] if box else float((d[schema.Y] + d[schema.R]).max())
    length = (y1 - y0) / np.cos(np.radians(angle_deg))
    out = []
    for s in (-1.0, 1.0):
        a = np.radians(angle_deg) * s
        t = np.linspace(0.0, length, 200)
        out.append(np.column_stack([x0 + t * np.sin(a), y0 + t * np.cos(a)]))
    return out


def characteristic_curves(packing: pk.Packing, *, field: str = "grain",
                          smooth_width: float = 2.0) -> list[np.ndarray]:
    """The characteristics predicted from the packing's TRUE geometry, one per ray.

    ``photoelastic.theory.fabric_tensors`` on the truth disks and contacts, then
    ``photoelastic.theory.trace`` from every load of ``packing.loads`` (its point
    and force). Returns the rays as (M, 2) arrays of (x, y) px from the load point, in the
    tracer's order (per load, branch "+" then "-"); rays of a single point are left out.
    """
    ld = packing.loads
    if not len(ld):
        raise ValueError("characteristic_curves: the packing has no load to trace from")
    fab = fabric_tensors(packing.disks, packing.contacts, walls=packing.walls)
    spec = [{"x": float(r[schema.X]), "y": float(r[schema.Y]), "fx": float(r[schema.FX]),
             "fy": float(r[schema.FY])} for _, r in ld.iterrows()]
    loads = resolve_loads(spec, packing.disks, packing.contacts, walls=packing.walls)
    cur = trace(packing.disks, packing.contacts, fab, loads, walls=packing.walls, field=field,
                smooth_width=smooth_width)
    out = []
    for _, g in cur.groupby([schema.LOAD, schema.BRANCH], sort=False):
        xy = g.sort_values(schema.STEP)[[schema.X, schema.Y]].to_numpy(float)
        if len(xy) >= 2:
            out.append(xy)
    return out


def rotated(curve: np.ndarray, deg: float) -> np.ndarray:
    """The curve turned by ``deg`` about its first point ([[c, -s], [s, c]] on (x, y): in
    image coordinates, y down, positive angles look clockwise)."""
    a = np.radians(deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = np.asarray(curve, float)
    return c[0] + (c - c[0]) @ rot.T


#: background force of chains planted on characteristics, fraction of the chain force
#: (scripts/bench_planted.py: all but 0-4 of ~245 contacts validated at 0.2, ~half at 0.05)
PLANTED_BACKGROUND = 0.2


# Floor of every contact's normal force on scenes planted along the characteristics, in
# units of the chain force (0.015 N at the default chain force, 1.5 fringe-px at the
# renderer's defaults): without it the least-squares balance left 9-13 of ~245 contacts
# below 0.01 N and 2-5 % pulling (seeds 11, 24, 27), the pipeline could not validate 1-3
# of them, and it traced through another network than the prediction's (docs/
# photo_and_chains.md).
PLANTED_MIN_FORCE = 0.1


#: fixed-point iterations (plant, trace from the planted load) of _planted_on_characteristics
LOAD_ITERATIONS = 4


#: degrees: the planted load's direction has converged
LOAD_TURN_TOL = 0.05


def _ray_to_box(start: np.ndarray, direction: np.ndarray, box) -> np.ndarray:
    """(2, 2) straight segment from ``start`` along ``direction`` to the box's inner face
    (px; a 1 px margin keeps the end inside)."""
    u = np.asarray(direction, float) / np.hypot(*direction)
    x0, y0, x1, y1 = box
    ts = []
    for k, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
        if u[k] > 0:
            ts.append((hi - 1.0 - start[k]) / u[k])
        elif u[k] < 0:
            ts.append((lo + 1.0 - start[k]) / u[k])
    t = max(min(ts), 1.0)
    return np.array([start, start + t * u])


def _planted_on_characteristics(packing: pk.Packing, rotate_deg: float, g, pkw: dict, *,
                                field: str = "grain", straight: bool = False):
    """Chains along the truth-geometry characteristics of the packing's loads.

    The jammed packing's loads only place the prediction: its forces are replaced by the
    planted ones, on its geometric contact network (all pairs and walls with gap <= 0).
    The planted load (the sum of the chains' pushes on the load disk) has its own
    direction, which moves the load point on the rim; the prediction is traced again from
    that load, and the chains planted along it, so the scene's load and its predicted
    characteristics agree. ``rotate_deg``: each branch of the final prediction is turned
    by rotate_deg about the load point, towards the planted load's direction (away from it
    there is usually no packing: the branches leave a boundary load at 50-75 deg from it),
    before planting: a control, chains planted elsewhere. ``straight`` (with rotate_deg):
    the control is instead two straight rays from the load point to the box, one on each
    side of the load direction, each in the direction farthest from every predicted
    branch (``_away_rays``; the separation reached is ``info["control_sep_deg"]``, a
    warning when below rotate_deg). A turned curve keeps the branch's wiggles and usually
    ends after 2-3 grains, and a branch turned towards the load can land on the other
    branch: too short or too close for a chain elsewhere to be told from one along the
    prediction (two rays 50 deg apart stay within 1 d of each other for the first 1.3 d).
    ``straight="load"`` (with rotate_deg): one straight chain from the load point along the
    load direction, carrying the whole load (the straight null made true; its separation
    from the prediction, ``info["control_sep_deg"]``, is the branches' angle to the load).
    """
    # a background a detector can see: at plant_chains' default 0.05 of the chain force
    # (0.004-0.011 N) half the contacts stay below the validation threshold, the pipeline
    # traces through another network, and its prediction is not the scene's; and a floor,
    # so the balance leaves no contact of that network near zero or pulling
    pkw = {"background": PLANTED_BACKGROUND, "min_force": PLANTED_MIN_FORCE, **pkw}
    d = packing.disks
    # the geometric contact network (every touching or overlapping pair, what a detector
    # sees): the jammed packing's own list omits pairs its load opened at fixed positions
    geo = pk.geometric_contacts(d[schema.X], d[schema.Y], d[schema.R], gap_tol=0.0,
                                walls=packing.walls)
    bare = pk.Packing(d, geo, packing.walls, packing.box)
    curves = characteristic_curves(pk.Packing(d, geo, packing.walls, packing.box,
                                              packing.loads), field=field)
    # the planted load (the sum of the chains' pushes on the load disk) has its own
    # direction, which moves the load point on the rim and so the prediction: plant, trace
    # again from the planted load, until the load stops turning (a fixed point; the
    # chains keep equal forces, so both are as bright as each other)
    turn = np.inf
    planted = pk.plant_chains(bare, curves, rng=np.random.default_rng(0), **pkw)
    for _ in range(LOAD_ITERATIONS):
        traced_from = planted.loads[[schema.FX, schema.FY]].to_numpy(float).sum(axis=0)
        curves = characteristic_curves(planted, field=field)
        planted = pk.plant_chains(bare, curves, rng=np.random.default_rng(0), **pkw)
        load_dir = planted.loads[[schema.FX, schema.FY]].to_numpy(float).sum(axis=0)
        turn = abs(np.degrees(np.arctan2(
            traced_from[0] * load_dir[1] - traced_from[1] * load_dir[0],
            traced_from @ load_dir)))
        if turn < LOAD_TURN_TOL:
            break
    sep = None
    kw = dict(pkw)
    if rotate_deg and straight == "load" and packing.box is not None:
        # one chain along the load: the straight null made true, as far from the predicted
        # branches as the load is (7-66 deg on seeds 1-30 of the e2e scenes, >= 40 on 21)
        start = np.asarray(curves[0], float)[0]
        sep = float(min(_branch_angles(curves, load_dir, abs_=True)))
        curves = [_ray_to_box(start, load_dir, packing.box)]
        kw["chain_force"] = float(pkw.get("chain_force", pk.CHAIN_FORCE))
        if sep < rotate_deg:
            log.warning("planted control: the load direction is only %.0f deg from the "
                        "prediction (asked %.0f)", sep, rotate_deg)
    elif rotate_deg and straight and packing.box is not None:
        curves, sep = _away_rays(curves, load_dir, packing.box)
        # chain forces whose pushes add up along the prediction's load, so the control
        # scene has the load (and the prediction) of the scene along the prediction
        t = np.column_stack([c[1] - c[0] for c in curves])
        t /= np.hypot(*t)
        f = np.linalg.solve(t, load_dir / np.hypot(*load_dir))
        kw["chain_force"] = float(pkw.get("chain_force", pk.CHAIN_FORCE)) * f / f.max()
        if sep < rotate_deg:
            log.warning("planted control: the straight rays are only %.0f deg from the "
                        "prediction (asked %.0f)", sep, rotate_deg)
    elif rotate_deg:
        out = []
        for c in curves:
            v = c[min(len(c) - 1, 2)] - c[0]
            side = load_dir[0] * v[1] - load_dir[1] * v[0]
            # turning by +a raises cross(u, v): turn by -sign(cross) a, towards u
            out.append(rotated(c, -np.sign(side if side != 0 else 1.0) * rotate_deg))
        curves = out
    out_p = pk.plant_chains(bare, curves, rng=g, **kw)
    # degrees between the load the prediction was traced from and the scene's load
    # (along the prediction; the control's load is the sum of its own chains' pushes)
    out_p.info["load_turn_deg"] = float(turn)
    if sep is not None:
        out_p.info["control_sep_deg"] = float(sep)
    return out_p, curves


#: degrees from the load direction a straight control ray may make (beyond ~75 deg it
#: runs along the loaded boundary)
CONTROL_CONE = (5.0, 75.0)


#: degrees, least angle between the two straight control rays
CONTROL_SPREAD = 30.0


def _branch_angles(curves, load_dir, abs_: bool = False) -> np.ndarray:
    """Signed degrees from the load direction to each curve's initial direction (its chord
    over the first two events), positive towards cross(u, v) > 0; ``abs_``: magnitudes."""
    u = np.asarray(load_dir, float) / np.hypot(*load_dir)
    phis = []
    for c in curves:
        v = np.asarray(c, float)[min(len(c) - 1, 2)] - np.asarray(c, float)[0]
        phis.append(np.degrees(np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v)))
    return np.abs(phis) if abs_ else np.array(phis)


def _away_rays(curves, load_dir, box):
    """Straight control rays from the load point, one on each side of the load direction
    (each within CONTROL_CONE of it and within its upper bound of the inward normal of the
    nearest box face, CONTROL_SPREAD apart, 1 deg grid), placed to make the
    smallest angle between a ray and a predicted branch's initial direction (its chord
    over the first two events) as large as possible. Returns the rays and that angle."""
    u = np.asarray(load_dir, float) / np.hypot(*load_dir)
    start = np.asarray(curves[0], float)[0]
    phis = _branch_angles(curves, load_dir)
    grid = np.arange(CONTROL_CONE[0], CONTROL_CONE[1] + 0.5, 1.0)
    # inward normal of the box face nearest to the load point: a ray must enter the packing
    x0, y0, x1, y1 = box
    faces = [(start[0] - x0, (1.0, 0.0)), (x1 - start[0], (-1.0, 0.0)),
             (start[1] - y0, (0.0, 1.0)), (y1 - start[1], (0.0, -1.0))]
    inward = np.array(min(faces)[1])

    def direction(a):
        t = np.radians(a)
        # u turned by t towards cross(u, v) > 0 (image axes: y down)
        return np.stack([u[0] * np.cos(t) - u[1] * np.sin(t),
                         u[0] * np.sin(t) + u[1] * np.cos(t)], axis=-1)

    def far(a):
        sep = np.abs((a[:, None] - phis[None, :] + 180.0) % 360.0 - 180.0).min(axis=1)
        enters = direction(a) @ inward >= np.cos(np.radians(CONTROL_CONE[1]))
        return np.where(enters, sep, -np.inf)

    fp, fm = far(grid), far(-grid)
    # the two rays at least CONTROL_SPREAD apart, or one chain blocks the other
    ok = (grid[:, None] + grid[None, :]) >= CONTROL_SPREAD
    score = np.where(ok, np.minimum(fp[:, None], fm[None, :]), -np.inf)
    kp, km = np.unravel_index(int(np.argmax(score)), score.shape)
    rays, seps = [], [float(fp[kp]), float(fm[km])]
    for a in (grid[kp], -grid[km]):
        rays.append(_ray_to_box(start, direction(a), box))
    return rays, min(seps)
