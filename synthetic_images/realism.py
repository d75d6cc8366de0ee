"""The realism ladder: named rungs of what real frames have and ideal renders lack.

Each rung is a set of :class:`~synthetic_images.render.RenderOptions` overrides plus scene
settings (packing, framing); :func:`rung_scene` builds one in a line::

    from synthetic_images.realism import rung_scene
    scene = rung_scene("lab", n=200, seed=1, loads=[{"disk": "top-centre", "fx": 0, "fy": 0.5}])

``"ideal"`` is today's defaults: ``rung_scene("ideal", ...)`` is ``make_scene("jammed",
...)`` exactly (same seeds, same files). Rungs (values in :data:`RUNGS`):

- ``rim_dark``: a dark band inside the edge (40 %, e-folding 2 px) in the particle image,
  and a faint one (bright in dark field) in the fringe image (``rim_fringe``).
- ``rim_halo``: a dark band inside the edge and a bright halo outside it (30 %, 2.5 px).
- ``texture``: in-disk transmission texture (6 %, 3 px) and ~1 scratch per disk.
- ``whitelight``: a bright-field white-light polariscope: Michel-Levy colours, green-dyed
  disks on a beige back-light (config: chroma / colourdev / bright).
- ``darkfield_rim``: single-wavelength dark field, "single" layout, unloaded disks show
  only a faint bright rim (``single_disk_level`` 0).
- ``vignette``: a 15 % gradient at 30 deg and 30 % radial vignetting.
- ``noise_poisson_read``: Poisson shot noise (300 photo-electrons at full scale: 5.8 %) plus
  1 % gaussian read noise.
- ``jpeg``: the frame is a JPEG of quality 80.
- ``defocus``: the PSF std grows from 1 px at the centre to 3 px at the corners.
- ``polydisperse``: radii uniform over 12..36 px (a factor 3).
- ``border_cut``: the frame crops the packing on the left, right and bottom, 0.9 mean
  radii inside the box walls (border-cut disks; their walls are outside the frame).
- ``free_surface``: no top wall, the top 1.5 diameters of a wavy surface removed.
- ``occluder``: an opaque dark bar across the frame (disks under it partly or fully hidden).
- ``lab``: rim_dark + vignette + noise_poisson_read + jpeg + defocus.
- ``whitelight_lab``: whitelight + its rim + vignette + noise_poisson_read + jpeg + defocus.
- ``lab_full``: lab + texture + polydisperse + border_cut + free_surface + occluder.

The truth radius is the physical edge whatever the rim; ``Rendered.border``/``visible`` and
the truth columns ``border``/``visible`` say which disks the frame cuts or hides
(:mod:`synthetic_images.visibility` has the counting rule).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from synthetic_images.framing import crop, free_surface
from synthetic_images.render import RenderOptions, image_shape
from synthetic_images.render import render as render_packing
from synthetic_images.scenes import Scene, make_packing


@dataclass(frozen=True)
class Rung:
    """One rung: RenderOptions overrides, scene settings and what it shows.

    ``scene`` keys: ``radii``/``polydispersity`` (packing), ``border_cut`` (inset of the
    frame's left, right and bottom edges inside the box walls, mean radii),
    ``free_surface`` (depth in mean diameters), ``occluders`` (like
    ``RenderOptions.occluders`` with polygons in fractions of the frame's width and height).
    """

    options: dict[str, Any] = field(default_factory=dict)
    scene: dict[str, Any] = field(default_factory=dict)
    doc: str = ""


_BAR = [{"polygon": [[0.08, 0.60], [0.92, 0.50], [0.92, 0.58], [0.08, 0.68]],
         "level": [0.10, 0.09, 0.08]}]

_BASE: dict[str, Rung] = {
    "ideal": Rung(doc="today's defaults"),
    "rim_dark": Rung({"edge_dark": 0.4, "edge_width": 2.0, "rim_fringe": 0.05},
                     doc="dark band inside the edge (40 %, 2 px), faint rim in the fringes"),
    "rim_halo": Rung({"edge_dark": 0.3, "edge_width": 1.5, "halo": 0.3, "halo_width": 2.5,
                      "rim_fringe": 0.05},
                     doc="dark band inside the edge and a bright halo outside it"),
    "texture": Rung({"texture": 0.06, "texture_scale": 3.0, "scratches": 1.0,
                     "scratch_depth": 0.3}, doc="in-disk texture (6 %) and scratches"),
    "whitelight": Rung({"whitelight": True, "polarity": "bright", "layout": "channels"},
                       doc="white-light bright field: Michel-Levy colours, dyed disks"),
    "darkfield_rim": Rung({"layout": "single", "polarity": "dark", "single_disk_level": 0.0,
                           "rim_fringe": 0.10, "edge_width": 1.5},
                          doc="monochrome dark field: unloaded disks only a faint rim"),
    "vignette": Rung({"gradient": 0.15, "gradient_angle_deg": 30.0, "vignette": 0.3},
                     doc="illumination gradient (15 %) and radial vignetting (30 %)"),
    "noise_poisson_read": Rung({"shot_noise": True, "shot_photons": 300.0, "noise": 0.01},
                               doc="Poisson shot noise (300 e- full scale) + 1 % read noise"),
    "jpeg": Rung({"jpeg_quality": 80, "bit_depth": 8}, doc="JPEG quality 80"),
    "defocus": Rung({"blur_sigma": 1.0, "defocus": 2.0},
                    doc="PSF std 1 px at the centre, 3 px at the corners"),
    "polydisperse": Rung(scene={"radii": (24.0,), "polydispersity": 0.5},
                         doc="radii uniform in 12..36 px (factor 3)"),
    "border_cut": Rung(scene={"border_cut": 0.9}, doc="the frame crops the packing"),
    "free_surface": Rung(scene={"free_surface": 1.5}, doc="no top wall, wavy free surface"),
    "occluder": Rung(scene={"occluders": _BAR}, doc="an opaque dark bar hides disks"),
}


def _combine(*names: str, doc: str, **extra) -> Rung:
    opts: dict[str, Any] = {}
    scene: dict[str, Any] = {}
    for nm in names:
        opts.update(_BASE[nm].options)
        scene.update(_BASE[nm].scene)
    opts.update(extra)
    return Rung(opts, scene, doc)


_LAB = ("rim_dark", "vignette", "noise_poisson_read", "jpeg", "defocus")

#: rung name -> Rung
RUNGS: dict[str, Rung] = {
    **_BASE,
    "lab": _combine(*_LAB, doc="rim + vignette + Poisson/read noise + JPEG + defocus"),
    "whitelight_lab": _combine("whitelight", *_LAB[1:], edge_dark=0.3, edge_width=2.0,
                               doc="white light + rim + vignette + noise + JPEG + defocus"),
    "lab_full": _combine(*_LAB, "texture", "polydisperse", "border_cut", "free_surface",
                         "occluder", doc="lab + texture + polydisperse + border cut + free "
                                         "surface + occluder"),
}


def rung_options(name: str, *, base: dict | None = None) -> RenderOptions:
    """The RenderOptions of a rung: defaults, then ``base`` overrides, then the rung's."""
    if name not in RUNGS:
        raise ValueError(f"realism: {name!r} is not one of {', '.join(RUNGS)}")
    return RenderOptions(**{**(base or {}), **RUNGS[name].options})


def rung_scene(name: str, *, n: int = 200, seed=0, loads=None, radii=(20.0, 28.0),
               base: dict | None = None, **packing_kw) -> Scene:
    """A jammed scene on one rung of the realism ladder.

    Parameters
    ----------
    name : a key of :data:`RUNGS`.
    n, radii, loads : as :func:`synthetic_images.make_scene` ("jammed"); a rung's own radii
        win. With ``free_surface`` the first load's (fx, fy) goes on the new top-centre disk.
    seed : int seed; the packing and the render use the child streams of
        :func:`~synthetic_images.make_scene` (a third one frames the packing), so the
        "ideal" rung is ``make_scene("jammed", ...)`` exactly.
    base : RenderOptions overrides under the rung's (e.g. ``{"noise": 0.05}``: the noise of
        rungs that set none).
    **packing_kw : further :func:`synthetic_images.packings.jammed` options.

    Returns
    -------
    Scene; ``params["realism"]`` holds the rung name and its settings.
    """
    options = rung_options(name, base=base)
    rung = RUNGS[name]
    sc = dict(rung.scene)
    seed = int(seed)
    s_pack, s_render, s_frame = np.random.SeedSequence(seed).spawn(3)
    kw = dict(packing_kw)
    for k in ("radii", "polydispersity"):
        if k in sc:
            kw[k] = sc[k]
    kw.setdefault("radii", radii)
    free = sc.get("free_surface")
    packing, params = make_packing("jammed", n=n, loads=None if free else loads,
                                   rng=np.random.default_rng(s_pack), **kw)
    g = np.random.default_rng(s_frame)
    if free:
        packing = free_surface(packing, depth=float(free), rng=g,
                               load=loads[0] if loads else None)
        params["free_surface"] = packing.info["free_surface"]
        params["loads"] = loads or []
    if sc.get("border_cut") is not None:
        inset = float(sc["border_cut"]) * float(packing.disks["r"].mean())
        assert packing.box is not None    # jammed packings are made in a box
        x0, y0, x1, y1 = packing.box
        top = 0.0
        packing = crop(packing, origin=(x0 + inset, top))
        shape = (int(np.floor(y1 - inset - top)), int(np.floor(x1 - x0 - 2 * inset)))
        options = dataclasses.replace(options, shape=shape)
        params["crop"] = {"origin": [x0 + inset, top], "shape": list(shape)}
    if sc.get("occluders"):
        h, w = options.shape if options.shape is not None else image_shape(packing,
                                                                           options.margin)
        occ = [{"polygon": [[fx * (w - 1), fy * (h - 1)] for fx, fy in o["polygon"]],
                "level": list(o["level"])} for o in sc["occluders"]]
        options = dataclasses.replace(options, occluders=tuple(occ))
    params["realism"] = {"rung": name, "options": rung.options,
                         "scene": {k: v for k, v in sc.items() if k != "occluders"}}
    rendered = render_packing(packing, options, rng=np.random.default_rng(s_render))
    return Scene(packing=packing, rendered=rendered, options=options, params=params, seed=seed)
