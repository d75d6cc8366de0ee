"""Scenes: a packing plus its rendering, written as a folder with images and ground truth.

Folder layout written by :func:`write_scene`::

    folder/frame_0000.png                 (single/channels; RGB PNG for channels)
    folder/frame_0000_unpol.png, frame_0000_pol.png   (paired: particle, fringe)
    (.jpg instead of .png with RenderOptions.jpeg_quality)
    folder/truth/disks.csv               id,x,y,r[,chain,chain_order][,border,visible] (px)
    folder/truth/contacts.csv            i,j,x,y,kind,gap,fx,fy   (px, N; force on i by j)
    folder/truth/loads.csv               load,x,y,fx,fy,disk[,segment]   (px, N)
    folder/truth/<name>.csv              Scene.truth_tables (physical scenes: chains, photo)
    folder/scene.json                    every parameter, seed, generator version, units
    folder/config.toml                   a photoelastic run config matching the scene

PNG files are 8-bit or 16-bit (``bit_depth``); bit_depth 0 writes 16-bit PNGs as well
(float images cannot be PNG) and says so in scene.json. With ``jpeg_quality`` the frames are
the JPEG files the render encoded (they decode to ``Rendered.images``).

``border`` (cut by the frame border) and ``visible`` (visible area fraction, inside the
frame and outside the occluders) are written when some disk is cut or hidden; without them
every disk is whole and fully visible (``border`` False, ``visible`` 1:
:func:`synthetic_images.truth.truth_disks` reads either). Counting rule:
:mod:`synthetic_images.visibility`.
"""

from __future__ import annotations

import dataclasses
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from photoelastic import schema
from synthetic_images import packings as pk
from synthetic_images.planting import (
    PLANTED_BACKGROUND,
    PLANTED_MIN_FORCE,
    _planted_on_characteristics,
    default_curves,
)
from synthetic_images.render import Rendered, RenderOptions, image_shape, options_dict, quantise
from synthetic_images.render import render as render_packing

GENERATOR_VERSION = "0.1.0"


KINDS = ("jammed", "triangular", "square", "honeycomb", "planted")


FRAME_STEM = "frame_{:04d}"


#: truth disks column: visible area fraction (synthetic_images.visibility)
VISIBLE = "visible"


UNITS = {"x": "px", "y": "px", "r": "px", "gap": "px", "fx": "N", "fy": "N",
         "f_sigma": "N/m", "px_per_m": "px/m", "stress": "N/m (2-D: force per thickness)"}


@dataclass
class Scene:
    """A packing, its rendering, the options, the generator parameters and the seed;
    ``truth_tables`` are extra truth tables ({name: DataFrame}, written as truth/name.csv,
    e.g. the truth chains of :func:`synthetic_images.physical.physical_scene`)."""

    packing: pk.Packing
    rendered: Rendered
    options: RenderOptions
    params: dict = field(default_factory=dict)
    seed: int = 0
    truth_tables: dict = field(default_factory=dict)


def _seed(rng) -> int:
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(0, 2**31 - 1))
    if rng is None:
        return int(np.random.default_rng().integers(0, 2**31 - 1))
    return int(rng)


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
                                   "overlap", "friction", "mu", "margin", "gravity",
                                   "free_surface", "z_target") if k in kw}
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
        margin, gravity, free_surface, z_target (the physical scenes of
        :mod:`synthetic_images.packings.static`); planted: also curves (list of (M, 2)
        arrays, or "characteristics": the predicted characteristics of ``loads`` from the
        truth geometry, see ``_planted_on_characteristics``), rotate_deg (with
        "characteristics": turn each branch by rotate_deg towards the load direction
        before planting, a control),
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


def _write_image(rendered: Rendered, key: str, path: Path) -> Path:
    if rendered.encoded.get(key) is not None:
        path = path.with_suffix(".jpg")
        path.write_bytes(rendered.encoded[key])
    else:
        _png(path, rendered.images[key])
    return path


def write_images(rendered: Rendered, options: RenderOptions, folder: Path, stem: str) -> list[Path]:
    """Write the rendered images as PNG: stem.png, or stem_unpol.png + stem_pol.png (.jpg
    with ``jpeg_quality``: the encoded bytes of the render)."""
    out = []
    if options.layout == "paired":
        for key, token in (("particle", "_unpol"), ("fringe", "_pol")):
            out.append(_write_image(rendered, key, folder / f"{stem}{token}.png"))
    else:
        out.append(_write_image(rendered, "frame", folder / f"{stem}.png"))
    return out


def write_truth(packing: pk.Packing, folder: Path, *, f_sigma=None, border=None,
                visible=None) -> None:
    """Truth CSVs (disks, contacts, loads) in the photoelastic schema.

    ``border`` (N,) bool and ``visible`` (N,) fractions (``Rendered.border``/``visible``) are
    written as columns when some disk is cut by the frame border or not fully visible.
    """
    folder.mkdir(parents=True, exist_ok=True)
    cols = [schema.ID, schema.X, schema.Y, schema.R]
    for extra in (pk.CHAIN, pk.CHAIN_ORDER, schema.TRACK, pk.WEIGHT):
        if extra in packing.disks:
            cols.append(extra)
    disks = packing.disks[cols].copy()
    if f_sigma is not None and np.ptp(f_sigma) > 0:
        disks["f_sigma"] = f_sigma
    if border is not None and visible is not None and (np.any(border) or np.any(visible < 1)):
        disks[schema.BORDER] = np.asarray(border, bool)
        disks[VISIBLE] = np.round(np.asarray(visible, float), 6)
    if pk.WEIGHT in disks:
        # weights (N) at the contacts' precision, not the 1e-6 of positions
        disks[pk.WEIGHT] = disks[pk.WEIGHT].map(lambda v: f"{v:.9g}")
    disks.to_csv(folder / schema.DISKS_FILE, index=False, float_format="%.6f")
    packing.contacts[pk.CONTACT_COLS].to_csv(folder / schema.CONTACTS_FILE, index=False,
                                             float_format="%.9g")
    # a line load's rows name it (the index of the segment in the scene's loads)
    lcols = pk.LOAD_COLS + ([pk.SEGMENT] if pk.SEGMENT in packing.loads else [])
    packing.loads[lcols].to_csv(folder / schema.LOADS_FILE, index=False, float_format="%.9g")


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
    if options.whitelight:
        # disks by their colour distance from the back-light (plain or fringed alike),
        # white-light fringes by the colour distance from the frame's unstressed colours
        # (docs/examples/brightfield-box.toml)
        pc, fc = "backlight", "colourdev"
    r = packing.disks[schema.R]
    sections: dict[str, dict[str, Any]] = {
        "input": {"layout": lay, "polarity": options.polarity, "particle_channel": pc,
                  "fringe_channel": fc,
                  "crosstalk": float(min(max(options.crosstalk, 0), 1))
                  if lay == "channels" and not options.whitelight else 0.0,
                  "px_per_mm": options.px_per_m / 1000.0},
        "detect": {"radius_min": max(2.0, float(np.floor(r.min() * 0.9))),
                   "radius_max": max(2.0, float(np.ceil(r.max() * 1.1)))},
        "walls": {"mode": "none"},
        "photo": {"f_sigma": float(options.f_sigma), "blur_sigma": float(options.blur_sigma)},
    }
    if packing.box is not None:
        # the box's walls a user would set: those the packing has (a free surface has no top
        # wall) and, in a frame that crops the packing, those inside the frame
        x0, y0, x1, y1 = packing.box
        have = {w.id for w in packing.walls}
        h, w = options.shape if options.shape is not None else (np.inf, np.inf)
        sides = {k: v for k, v, wid, lim in (("left", x0, -1, w), ("right", x1, -2, w),
                                             ("top", y0, -3, h), ("bottom", y1, -4, h))
                 if wid in have and -0.5 <= v <= lim - 0.5}
        if sides:
            sections["walls"] = {"mode": "config", **sides}
    lines = ["# photoelastic run config written by synthetic_images (matches scene.json)"]
    for name, body in sections.items():
        lines.append(f"\n[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
    segments = {s["spec"]: s for s in packing.info.get("segments", [])}
    for _, row in packing.loads.iterrows():
        seg = int(row[pk.SEGMENT]) if pk.SEGMENT in row else -1
        if seg >= 0 and seg in segments:
            # a line load as one point load per pressed disk (the split of the truth), and
            # the segment itself for a reader that takes segments
            s = segments.pop(seg)
            lines.append(f"\n# segment: {s['x0']!r} {s['y0']!r} {s['x1']!r} {s['y1']!r} "
                         f"{s['force']!r}")
        lines.append("\n[[loads]]")
        for k in (schema.X, schema.Y, schema.FX, schema.FY):
            lines.append(f"{k} = {_toml_value(float(row[k]))}")
    return "\n".join(lines) + "\n"


def scene_metadata(scene: Scene, *, frames: list[str], extra: dict | None = None) -> dict:
    """The scene.json content: generator, seed, parameters, render options, units, frame
    names, image shape, box, walls and conventions; ``extra`` entries are merged in."""
    d = {
        "generator": "synthetic_images", "version": GENERATOR_VERSION, "seed": scene.seed,
        "params": scene.params, "render": options_dict(scene.options),
        "units": UNITS, "frames": frames,
        "image": {"shape": list(scene.rendered.particle.shape),
                  "png_bits": 8 if scene.options.bit_depth == 8 else 16,
                  **({"jpeg_quality": scene.options.jpeg_quality}
                     if scene.options.jpeg_quality else {})},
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
    write_truth(scene.packing, folder / schema.TRUTH_DIR, f_sigma=scene.rendered.f_sigma,
                border=scene.rendered.border, visible=scene.rendered.visible)
    for name, table in scene.truth_tables.items():
        table.to_csv(folder / schema.TRUTH_DIR / f"{name}.csv", index=False,
                     float_format="%.9g")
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
        write_truth(p, folder / schema.TRUTH_DIR / stem, f_sigma=rend.f_sigma,
                    border=rend.border, visible=rend.visible)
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
