"""Scenes: a packing plus its rendering, written as a folder with images and ground truth.

Folder layout written by :func:`write_scene`::

    folder/frame_0000.png                 (single/channels; RGB PNG for channels)
    folder/frame_0000_unpol.png, frame_0000_pol.png   (paired: particle, fringe)
    folder/truth/disks.csv               id,x,y,r[,chain,chain_order]   (px)
    folder/truth/contacts.csv            i,j,x,y,kind,gap,fx,fy   (px, N; force on i by j)
    folder/truth/loads.csv               load,x,y,fx,fy,disk   (px, N)
    folder/scene.json                    every parameter, seed, generator version, units
    folder/config.toml                   a photoelastic run config matching the scene

PNG files are 8-bit or 16-bit (``bit_depth``); bit_depth 0 writes 16-bit PNGs as well
(float images cannot be PNG) and says so in scene.json.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from photoelastic import schema
from photoelastic.theory import fabric_tensors, resolve_loads, trace
from synthetic_images import packings as pk
from synthetic_images.render import Rendered, RenderOptions, image_shape, quantise
from synthetic_images.render import render as render_packing

log = logging.getLogger(__name__)

GENERATOR_VERSION = "0.1.0"
KINDS = ("jammed", "triangular", "square", "honeycomb", "planted")
FRAME_STEM = "frame_{:04d}"
UNITS = {"x": "px", "y": "px", "r": "px", "gap": "px", "fx": "N", "fy": "N",
         "f_sigma": "N/m", "px_per_m": "px/m", "stress": "N/m (2-D: force per thickness)"}


@dataclass
class Scene:
    """A packing, its rendering, the options, the generator parameters and the seed."""

    packing: pk.Packing
    rendered: Rendered
    options: RenderOptions
    params: dict = field(default_factory=dict)
    seed: int = 0


def _seed(rng) -> int:
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(0, 2**31 - 1))
    if rng is None:
        return int(np.random.default_rng().integers(0, 2**31 - 1))
    return int(rng)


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


def make_packing(kind: str = "jammed", *, n: int = 200, radii=(20.0, 28.0), loads=None,
                 rng=0, **kw) -> tuple[pk.Packing, dict]:
    """The packing of a scene and the parameters that made it (see :func:`make_scene`)."""
    if kind not in KINDS:
        raise ValueError(f"kind: {kind!r} is not one of {KINDS}")
    g = np.random.default_rng(rng)
    params: dict[str, Any] = {"kind": kind}
    if kind in ("jammed", "planted"):
        jkw: dict[str, Any] = {
            k: kw.pop(k) for k in ("fractions", "polydispersity", "aspect", "pressure",
                                   "overlap", "friction", "mu", "margin") if k in kw}
        curves = kw.pop("curves", None)
        pkw: dict[str, Any] = {
            k: kw.pop(k) for k in ("chain_force", "background", "width", "max_turn",
                                   "min_force") if k in kw}
        angle = kw.pop("angle_deg", 30.0)
        rotate = float(kw.pop("rotate_deg", 0.0))
        field = kw.pop("field", "grain")
        straight = kw.pop("straight", False)
        if straight not in (False, True, "load"):
            raise ValueError(f"make_scene('planted'): straight must be False, True or 'load', "
                             f"got {straight!r}")
        if kw:
            raise ValueError(f"make_scene({kind!r}): unknown options {sorted(kw)}")
        on_char = isinstance(curves, str)
        if on_char and curves != "characteristics":
            raise ValueError(f"make_scene('planted'): curves {curves!r} is not a list of "
                             "arrays or 'characteristics'")
        if kind == "planted" and loads and not on_char:
            raise ValueError("make_scene('planted'): loads come from the curves; give curves "
                             "(or curves='characteristics' to plant along the loads' "
                             "predicted characteristics)")
        if on_char and not loads:
            raise ValueError("make_scene('planted', curves='characteristics') needs loads")
        packing = pk.jammed(n, radii=radii, loads=loads, rng=g, **jkw)
        params.update({"n": n, "radii": list(np.atleast_1d(radii).astype(float)),
                       "loads": loads or [], **jkw, **packing.info})
        if kind == "planted" and on_char:
            packing, curves = _planted_on_characteristics(packing, rotate, g, pkw, field=field,
                                                          straight=straight)
            params.update({"curves_from": "characteristics", "rotate_deg": rotate,
                           "field": field, "straight": straight,
                           "curves": [c.tolist() for c in curves],
                           **{"background": PLANTED_BACKGROUND,
                              "min_force": PLANTED_MIN_FORCE, **pkw}})
        elif kind == "planted":
            if curves is None:
                curves = default_curves(packing, angle_deg=angle)
                params["angle_deg"] = angle
            curves = [np.asarray(c, float) for c in curves]
            packing = pk.plant_chains(packing, curves, rng=g, **pkw)
            params.update({"curves": [c.tolist() for c in curves], **pkw})
    else:
        r = kw.pop("r", float(np.mean(radii)))
        nx = kw.pop("nx", 10)
        ny = kw.pop("ny", 10)
        disorder = kw.pop("disorder", 0.0)
        origin = kw.pop("origin", (2 * r, 2 * r))
        if kw:
            raise ValueError(f"make_scene({kind!r}): unknown options {sorted(kw)}")
        if loads:
            raise ValueError(f"make_scene({kind!r}): lattices carry no loads")
        packing = getattr(pk, kind)(nx, ny, r=r, disorder=disorder, origin=origin, rng=g)
        params.update({"nx": nx, "ny": ny, "r": r, "disorder": disorder,
                       "origin": list(origin)})
    return packing, params


def make_scene(kind: str = "jammed", *, n: int = 200, radii=(20.0, 28.0), loads=None,
               render: RenderOptions | None = None, rng=0, **kw) -> Scene:
    """Build a scene: packing (``kind``) plus rendering.

    Parameters
    ----------
    kind : "jammed", "triangular", "square", "honeycomb" or "planted".
    n, radii, loads : for jammed/planted (see :func:`packings.jammed`).
    render : RenderOptions (default ``RenderOptions()``).
    rng : int seed (or Generator: a seed is drawn from it). The packing and the render
        use independent child streams, so changing render options keeps the packing.
    **kw : jammed: fractions, polydispersity, aspect, pressure, overlap, friction, mu,
        margin; planted: also curves (list of (M, 2) arrays, or "characteristics": the
        predicted characteristics of ``loads`` from the truth geometry, see
        ``_planted_on_characteristics``), rotate_deg (with "characteristics": turn each
        branch by rotate_deg towards the load direction before planting, a control),
        straight (with rotate_deg: True, straight control rays as far from the
        prediction as the packing allows; "load", one straight chain along the load
        direction; see ``_planted_on_characteristics``), field
        (the tracer's field for "characteristics": "grain" or "smooth"), chain_force,
        background, width, max_turn, angle_deg;
        lattices: nx, ny, r, disorder, origin.
    """
    seed = _seed(rng)
    ss = np.random.SeedSequence(seed)
    s_pack, s_render = ss.spawn(2)
    packing, params = make_packing(kind, n=n, radii=radii, loads=loads,
                                   rng=np.random.default_rng(s_pack), **kw)
    options = RenderOptions() if render is None else render
    rendered = render_packing(packing, options, rng=np.random.default_rng(s_render))
    return Scene(packing=packing, rendered=rendered, options=options, params=params, seed=seed)


# ----------------------------------------------------------------------------------
# writing
# ----------------------------------------------------------------------------------

def _png(path: Path, img: np.ndarray) -> None:
    if img.dtype == np.float32:
        img = quantise(img, 16)
    if img.ndim == 3:
        img = np.ascontiguousarray(img[..., ::-1])      # cv2 writes BGR
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: cv2 could not write the image")


def write_images(rendered: Rendered, options: RenderOptions, folder: Path, stem: str) -> list[Path]:
    """Write the rendered images as PNG: stem.png, or stem_unpol.png + stem_pol.png."""
    out = []
    if options.layout == "paired":
        for key, token in (("particle", "_unpol"), ("fringe", "_pol")):
            p = folder / f"{stem}{token}.png"
            _png(p, rendered.images[key])
            out.append(p)
    else:
        p = folder / f"{stem}.png"
        _png(p, rendered.images["frame"])
        out.append(p)
    return out


def write_truth(packing: pk.Packing, folder: Path, *, f_sigma=None) -> None:
    """Truth CSVs (disks, contacts, loads) in the photoelastic schema."""
    folder.mkdir(parents=True, exist_ok=True)
    cols = [schema.ID, schema.X, schema.Y, schema.R]
    for extra in (pk.CHAIN, pk.CHAIN_ORDER, schema.TRACK):
        if extra in packing.disks:
            cols.append(extra)
    disks = packing.disks[cols].copy()
    if f_sigma is not None and np.ptp(f_sigma) > 0:
        disks["f_sigma"] = f_sigma
    disks.to_csv(folder / schema.DISKS_FILE, index=False, float_format="%.6f")
    packing.contacts[pk.CONTACT_COLS].to_csv(folder / schema.CONTACTS_FILE, index=False,
                                             float_format="%.9g")
    packing.loads[pk.LOAD_COLS].to_csv(folder / schema.LOADS_FILE, index=False,
                                       float_format="%.9g")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"cannot write {v!r} to TOML")


def config_toml(packing: pk.Packing, options: RenderOptions) -> str:
    """A photoelastic run config (TOML) matching the scene: input, detect, walls, loads."""
    lay = options.layout
    pc, fc = {"channels": ("red", "green")}.get(lay, ("grey", "grey"))
    r = packing.disks[schema.R]
    sections: dict[str, dict[str, Any]] = {
        "input": {"layout": lay, "polarity": options.polarity, "particle_channel": pc,
                  "fringe_channel": fc,
                  "crosstalk": float(min(max(options.crosstalk, 0), 1)) if lay == "channels"
                  else 0.0,
                  "px_per_mm": options.px_per_m / 1000.0},
        "detect": {"radius_min": max(2.0, float(np.floor(r.min() * 0.9))),
                   "radius_max": max(2.0, float(np.ceil(r.max() * 1.1)))},
        "walls": {"mode": "none"},
        "photo": {"f_sigma": float(options.f_sigma), "blur_sigma": float(options.blur_sigma)},
    }
    if packing.box is not None:
        x0, y0, x1, y1 = packing.box
        sections["walls"] = {"mode": "config", "left": x0, "right": x1, "top": y0, "bottom": y1}
    lines = ["# photoelastic run config written by synthetic_images (matches scene.json)"]
    for name, body in sections.items():
        lines.append(f"\n[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
    for _, row in packing.loads.iterrows():
        lines.append("\n[[loads]]")
        for k in (schema.X, schema.Y, schema.FX, schema.FY):
            lines.append(f"{k} = {_toml_value(float(row[k]))}")
    return "\n".join(lines) + "\n"


def scene_metadata(scene: Scene, *, frames: list[str], extra: dict | None = None) -> dict:
    """The scene.json content: generator, seed, parameters, render options, units, frame
    names, image shape, box, walls and conventions; ``extra`` entries are merged in."""
    d = {
        "generator": "synthetic_images", "version": GENERATOR_VERSION, "seed": scene.seed,
        "params": scene.params, "render": dataclasses.asdict(scene.options),
        "units": UNITS, "frames": frames,
        "image": {"shape": list(scene.rendered.particle.shape),
                  "png_bits": 8 if scene.options.bit_depth == 8 else 16},
        "box": list(scene.packing.box) if scene.packing.box else None,
        "walls": [dataclasses.asdict(w) for w in scene.packing.walls],
        "n_disks": scene.packing.n, "n_contacts": int(len(scene.packing.contacts)),
        "python": platform.python_version(), "numpy": np.__version__,
        "conventions": {"coordinates": "px, x = column, y = row, origin at the centre of the "
                                       "top-left pixel, y down",
                        "force": "contacts (fx, fy) = force on disk i by j (or the wall), N",
                        "fringes": "dark: sin^2(pi (s1-s2)/f_sigma); bright: cos^2"},
    }
    if extra:
        d.update(extra)
    return d


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_scene(scene: Scene, folder) -> Path:
    """Write a scene folder (images, truth CSVs, scene.json, config.toml); returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stem = FRAME_STEM.format(0)
    files = write_images(scene.rendered, scene.options, folder, stem)
    write_truth(scene.packing, folder / schema.TRUTH_DIR, f_sigma=scene.rendered.f_sigma)
    meta = scene_metadata(scene, frames=[f.name for f in files])
    (folder / schema.SCENE_FILE).write_text(json.dumps(meta, indent=1, default=_json_default),
                                            encoding="utf-8")
    (folder / "config.toml").write_text(config_toml(scene.packing, scene.options),
                                        encoding="utf-8")
    return folder


def displaced(packing: pk.Packing, dxy: np.ndarray) -> pk.Packing:
    """The packing with disks moved by dxy (N, 2) px; forces kept, contact points moved.

    Disk-disk contact points go back on the new line of centres (radius-proportional split),
    wall contact points to the feet of the new centres, loads move with their disk.
    """
    d = packing.disks.copy()
    d[schema.X] = d[schema.X] + dxy[:, 0]
    d[schema.Y] = d[schema.Y] + dxy[:, 1]
    x = d[schema.X].to_numpy()
    y = d[schema.Y].to_numpy()
    r = d[schema.R].to_numpy()
    c = packing.contacts.copy()
    if len(c):
        i = c[schema.I].to_numpy(int)
        j = c[schema.J].to_numpy(int)
        m = j >= 0
        t = r[i[m]] / (r[i[m]] + r[j[m]])
        cx = c[schema.X].to_numpy(float).copy()
        cy = c[schema.Y].to_numpy(float).copy()
        gap = c[schema.GAP].to_numpy(float).copy()
        cx[m] = x[i[m]] + t * (x[j[m]] - x[i[m]])
        cy[m] = y[i[m]] + t * (y[j[m]] - y[i[m]])
        gap[m] = np.hypot(x[j[m]] - x[i[m]], y[j[m]] - y[i[m]]) - r[i[m]] - r[j[m]]
        wmap = {w.id: w for w in packing.walls}
        for k in np.flatnonzero(~m):
            w = wmap.get(int(j[k]))
            if w is not None:
                cx[k], cy[k] = w.foot(x[i[k]], y[i[k]])
                gap[k] = float(w.distance(x[i[k]], y[i[k]])) - r[i[k]]
        c[schema.X], c[schema.Y], c[schema.GAP] = cx, cy, gap
    ld = packing.loads.copy()
    if len(ld):
        ld_disk = ld[schema.DISK].to_numpy(int)
        ld[schema.X] = ld[schema.X] + dxy[ld_disk, 0]
        ld[schema.Y] = ld[schema.Y] + dxy[ld_disk, 1]
    return pk.Packing(disks=d, contacts=c, walls=list(packing.walls), box=packing.box, loads=ld)


def write_series(folder, *, frames: int = 5, drift: float = 0.3, rng=0, **scene_kw) -> Path:
    """A time series: one packing, small random displacements per frame (tracking tests).

    Frame k's disks are frame 0's moved by a gaussian random walk of ``drift`` px std per
    frame and axis (forces kept from frame 0: the truth is kinematic, not re-balanced).
    Writes frame_0000..frame_{frames-1} images, truth/frame_XXXX/{disks,contacts,loads}.csv
    (disks with a ``track`` column = the frame-0 id), scene.json and config.toml.
    """
    if frames < 1:
        raise ValueError(f"write_series: frames must be >= 1, got {frames}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene = make_scene(rng=rng, **scene_kw)
    g = np.random.default_rng(np.random.SeedSequence(scene.seed).spawn(3)[2])
    base = scene.packing
    if scene.options.shape is None:
        shape = image_shape(base, scene.options.margin + 3 * drift * np.sqrt(frames))
    else:
        shape = scene.options.shape
    h, w = shape
    opts = dataclasses.replace(scene.options, shape=(h, w))
    walk = np.zeros((base.n, 2))
    names = []
    for f in range(frames):
        if f:
            walk = walk + g.normal(0.0, drift, size=walk.shape)
        p = displaced(base, walk)
        p.disks[schema.TRACK] = p.disks[schema.ID]
        rend = render_packing(p, opts, rng=g)
        stem = FRAME_STEM.format(f)
        names += [q.name for q in write_images(rend, opts, folder, stem)]
        write_truth(p, folder / schema.TRUTH_DIR / stem, f_sigma=rend.f_sigma)
    scene = dataclasses.replace(scene, options=opts)
    meta = scene_metadata(scene, frames=names, extra={"series": {"frames": frames,
                                                                  "drift_px": drift}})
    (folder / schema.SCENE_FILE).write_text(json.dumps(meta, indent=1, default=_json_default),
                                            encoding="utf-8")
    (folder / "config.toml").write_text(config_toml(base, opts), encoding="utf-8")
    return folder


def demo(folder) -> Path:
    """The bundled demo: 3 frames of a 120-disk bidisperse packing (channels layout) with a
    0.5 N point load on the top-centre disk, drifting slightly between frames."""
    return write_series(folder, frames=3, drift=0.3, rng=1, kind="jammed", n=120,
                        radii=(20.0, 28.0), loads=[{"disk": "top-centre", "fx": 0.0, "fy": 0.5}],
                        render=RenderOptions(layout="channels", noise=0.02))
