"""Physical scenes for the chain benchmark, with truth chains from the true contact forces.

:func:`physical_scene` builds a jammed packing whose forces are a static equilibrium
(:mod:`synthetic_images.packings.static`: gravity, walls or a free surface, point or line
loads, friction mu, nearly isostatic or over-constrained), renders it and adds two truth
tables:

``truth/photo.csv`` (``id, g2, force``)
    The noiseless value of what the pipeline measures per disk: the scene rendered again
    with the same options and seed but no noise (``noise = 0``, no shot noise, no JPEG, float
    output: the camera blur and everything else kept), its fringe signal read as the
    pipeline reads the frame (channels: green; single: the frame; paired: the fringe image),
    ``photoelastic.g2_map`` with the pipeline's stencil, ``photoelastic.photo.disk_g2`` over
    each disk shrunk by the pipeline's rim; ``force`` is that G^2 through the pipeline's own
    force calibration (``photoelastic.calibrate`` per radius class of the truth radii, the
    fringe amplitude ``photoelastic.photo.fringe_amplitude`` of the noiseless fringe, a noise
    floor of 0), as the pipeline's photo stage computes it with the scene's config.toml. So
    the G^2 is the disk's G^2 from its true forces with no noise.
``truth/chains.csv`` (``rule, chain, load, branch, order, disk, x, y``)
    ``photoelastic.observed_chains`` on the truth disks (with those g2 and force columns),
    every truth contact (all carry force: valid) and the truth loads, by two rules:
    ``rule = "extractor"``: the options the pipeline runs with by default (the defaults of
    ``photoelastic.pipeline.config.ChainOptions``, so a change of the rule's defaults
    changes the truth); ``rule = "peters"``: Peters et al. (2005),
    ``photoelastic.chains.PETERS_RULE`` (strong = above the mean G^2, 45 deg from the last
    link, the brightest candidate, no floor), the other options as the extractor's.

Loads: a point load on the top-centre disk, or a bar (line load) across the top centre;
their size is ``load_ratio`` x the mean disk-disk contact force of the unloaded packing
unless ``force`` (N) is given. config.toml lists the loads as the pipeline reads them today:
one ``[[loads]]`` point load per pressed disk of a bar, preceded by a comment line
``# segment: x0 y0 x1 y1 force``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import logging

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.chains.extract import PETERS_RULE, observed_chains
from photoelastic.photo import calibrate, disk_columns, fringe_amplitude, g2_map
from photoelastic.pipeline.config import ChainOptions, PhotoOptions
from photoelastic.pipeline.stages import radius_classes
from synthetic_images import packings as pk
from synthetic_images.render import RenderOptions, render
from synthetic_images.scenes import Scene, _seed

log = logging.getLogger(__name__)

__all__ = ["CHAINS_TABLE", "PHOTO_TABLE", "RULES", "chain_rules", "physical_scene",
           "truth_chains", "truth_photo"]

#: Scene.truth_tables names (truth/<name>.csv)
CHAINS_TABLE = "chains"
PHOTO_TABLE = "photo"

#: the two chain rules of the truth
RULES = ("extractor", "peters")

#: Peters et al.'s rule (photoelastic.chains.PETERS_RULE: 45 deg from the last link, the
#: brightest candidate, no floor, every branch kept)
PETERS = dict(PETERS_RULE)


def chain_rules() -> dict[str, dict]:
    """Keyword arguments of ``observed_chains`` for each rule in :data:`RULES`.

    "extractor": the fields of ``ChainOptions()`` that ``observed_chains`` takes (what the
    pipeline passes it with a config without a [chains] section); "peters": those with
    :data:`PETERS` over them.
    """
    names = set(inspect.signature(observed_chains).parameters)
    ext = {k: v for k, v in dataclasses.asdict(ChainOptions()).items() if k in names}
    return {"extractor": ext, "peters": {**ext, **PETERS}}


@functools.lru_cache(maxsize=32)
def _calibration(f_sigma, radius_px, px_per_m, stencil, rim, blur_sigma, polarity):
    # the pipeline's own call (photoelastic.pipeline.stages._calibration)
    return calibrate(f_sigma=f_sigma, radius_px=radius_px, px_per_m=px_per_m, stencil=stencil,
                     rim=rim, blur_sigma=blur_sigma, polarity=polarity, supersample=2)


def _fringe(images: dict, layout: str) -> np.ndarray:
    """The fringe signal the pipeline reads from float images (no crosstalk correction:
    config.toml sets it to the render's, 0 by default)."""
    if layout == "paired":
        return np.asarray(images["fringe"], np.float32)
    frame = np.asarray(images["frame"], np.float32)
    return frame[..., 1] if layout == "channels" else frame


def truth_photo(packing: pk.Packing, options: RenderOptions, *, rng) -> pd.DataFrame:
    """Per-disk noiseless G^2 and calibrated force of a scene (see the module docstring).

    Parameters
    ----------
    packing : the scene's packing.
    options : its render options (``whitelight`` is not supported).
    rng : the render's seed or SeedSequence (the same as the scene's render, so per-disk
        f_sigma scatter and textures are the scene's).

    Returns
    -------
    DataFrame ``id, g2, force`` (g2 in intensity^2 / px^2, force in N).
    """
    if options.whitelight:
        raise ValueError("truth_photo: white-light scenes are not supported")
    quiet = dataclasses.replace(options, noise=0.0, shot_noise=False, jpeg_quality=0,
                                bit_depth=0)
    rend = render(packing, quiet, rng=np.random.default_rng(rng))
    fringe = _fringe(rend.images, options.layout)
    po = PhotoOptions()
    g2 = g2_map(fringe, stencil=po.stencil)
    d = packing.disks[[schema.ID, schema.X, schema.Y, schema.R]]
    cals = [_calibration(float(options.f_sigma), round(2 * rc) / 2, float(options.px_per_m),
                         po.stencil, po.rim, float(options.blur_sigma), options.polarity)
            for rc in radius_classes(d[schema.R].to_numpy())]
    out = disk_columns(d, g2, rim=po.rim, calibration=cals, fringe=None,
                       i0=fringe_amplitude(fringe, d), noise=0.0, stencil=po.stencil)
    return out[[schema.ID, schema.G2, schema.FORCE]].reset_index(drop=True)


def truth_chains(packing: pk.Packing, photo: pd.DataFrame) -> pd.DataFrame:
    """Chains from the true forces by each rule of :func:`chain_rules`.

    Parameters
    ----------
    packing : the scene's packing (disks, contacts, loads).
    photo : :func:`truth_photo`'s table.

    Returns
    -------
    DataFrame ``rule, chain, load, branch, order, disk, x, y`` (truth disk ids; chain ids
    as ``observed_chains`` numbers them, per rule).
    """
    disks = packing.disks[[schema.ID, schema.X, schema.Y, schema.R]].merge(
        photo[[schema.ID, schema.G2, schema.FORCE]], on=schema.ID, how="left")
    contacts = packing.contacts.assign(**{schema.VALID: True})
    cols = ["rule", schema.CHAIN, schema.LOAD, schema.BRANCH, schema.ORDER, schema.DISK,
            schema.X, schema.Y]
    parts = []
    for rule, kw in chain_rules().items():
        ch = observed_chains(disks, contacts, packing.loads, **kw)
        parts.append(ch.assign(rule=rule)[cols])
    out = pd.concat(parts, ignore_index=True)
    return out.astype({schema.CHAIN: np.int64, schema.LOAD: np.int64, schema.ORDER: np.int64,
                       schema.DISK: np.int64})


def _top_load(kind: str, *, force, load_ratio, bar_width, bar_reach):
    """The load function of the unloaded packing (``jammed(loads=...)``)."""

    def loads(view: pk.Packing) -> list[dict]:
        c = view.contacts
        dd = c[c[schema.J] >= 0]
        mean_f = float(np.hypot(dd[schema.FX], dd[schema.FY]).mean())
        f = float(force) if force is not None else load_ratio * mean_f
        if kind == "point":
            return [{"disk": "top-centre", "fx": 0.0, "fy": f}]
        d = view.disks
        r = d[schema.R].to_numpy(float)
        rm = float(r.mean())
        assert view.box is not None       # jammed packings have their box
        x0, _, x1, _ = view.box
        xc = 0.5 * (x0 + x1)
        half = 0.5 * bar_width * 2.0 * rm
        has = np.zeros(len(d), bool)
        has[c[schema.I].to_numpy(int)] = True
        has[dd[schema.J].to_numpy(int)] = True
        x = d[schema.X].to_numpy(float)
        under = has & (np.abs(x - xc) <= half)
        top = float(np.min(d[schema.Y].to_numpy(float)[under] - r[under]))
        return [{"x0": xc - half, "y0": top, "x1": xc + half, "y1": top, "force": f,
                 "reach": bar_reach * rm}]

    return loads


def physical_scene(seed, *, n: int = 200, mu: float = 0.5, overlap: float = 0.01,
                   z_target: float | None = None, gravity: float = 0.0,
                   free_surface: bool = False, load: str = "point", load_ratio: float = 5.0,
                   force: float | None = None, bar_width: float = 4.0, bar_reach: float = 0.25,
                   noise: float = 0.05, radii=(20.0, 28.0), pressure: float = 0.03,
                   aspect: float = 1.0, render_options: RenderOptions | None = None) -> Scene:
    """A physical scene (static equilibrium) with truth chains, ready for ``write_scene``.

    Parameters
    ----------
    seed : int seed, or a Generator (a seed is drawn from it); the packing and the render
        use independent child streams as in ``make_scene``.
    n : disks.
    mu : friction coefficient; 0: frictionless disks.
    overlap : mean overlap, mean radii: of the compressed packing (closed box), or the one it
        settles to under its weight (free surface). Low (1e-3) is nearly isostatic for
        frictionless disks, high (0.05) over-constrained.
    z_target : thin the frictional network towards this mean z (e.g. 3.0: as near
        isostatic as the network allows, see ``packings.static._thin``); None: no thinning.
    gravity : weight per unit disk area, N/px^2 (e.g. 5e-6: a 24 px disk weighs 9 mN).
    free_surface : no top wall (needs gravity).
    load : "point" (top-centre disk, pushed down) or "line" (a bar across the top centre,
        ``bar_width`` mean diameters long, at the top of the highest disk under it, pressing
        the disks within ``bar_reach`` mean radii of it, pushed down).
    load_ratio : load = this x the mean disk-disk force of the unloaded packing ...
    force : ... unless given here, N (a bar's total).
    bar_width, bar_reach : see ``load``.
    noise : gaussian image noise (fraction of full scale).
    radii : disk radii, px (bidisperse by default).
    pressure : closed box: mean disk-disk force of the compressed packing, N.
    aspect : box width / height.
    render_options : RenderOptions (default ``RenderOptions(noise=noise)``).

    Returns
    -------
    Scene with ``truth_tables`` "photo" and "chains" (module docstring); ``params`` hold the
    options and the packing's physics (``z``, ``mu``, ``load_path``, ``segments``, ...).
    Raises ValueError when the packing cannot carry the load (see ``packings.jammed``).
    """
    if load not in ("point", "line"):
        raise ValueError(f"physical_scene: load must be 'point' or 'line', got {load!r}")
    seed = _seed(seed)
    s_pack, s_render = np.random.SeedSequence(seed).spawn(2)
    friction = mu > 0
    packing = pk.jammed(n, radii=radii, pressure=pressure, overlap=overlap, aspect=aspect,
                        friction=friction, mu=mu if friction else 0.5, gravity=gravity,
                        free_surface=free_surface, z_target=z_target,
                        loads=_top_load(load, force=force, load_ratio=load_ratio,
                                        bar_width=bar_width, bar_reach=bar_reach),
                        rng=np.random.default_rng(s_pack))
    options = render_options if render_options is not None else RenderOptions(noise=noise)
    rendered = render(packing, options, rng=np.random.default_rng(s_render))
    photo = truth_photo(packing, options, rng=s_render)
    chains = truth_chains(packing, photo)
    params = {"kind": "physical", "n": n, "radii": list(np.atleast_1d(radii).astype(float)),
              "overlap": overlap, "z_target": z_target, "load": load,
              "load_ratio": load_ratio, "force": force, "bar_width": bar_width,
              "bar_reach": bar_reach, "pressure": pressure, "aspect": aspect,
              "chain_rules": chain_rules(),
              "truth_g2": "noiseless render of the true forces (synthetic_images.physical)",
              **packing.info}
    log.info("physical_scene %d: z %.3f, mu %g, %s load, %d truth chain rows", seed,
             packing.info["z"], packing.info["mu"], load, len(chains))
    return Scene(packing=packing, rendered=rendered, options=options, params=params, seed=seed,
                 truth_tables={PHOTO_TABLE: photo, CHAINS_TABLE: chains})
