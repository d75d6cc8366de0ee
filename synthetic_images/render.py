"""Render a packing as photoelastic images: particle image, fringe image, realism knobs.

The fringe intensity inside each disk comes from the Flamant stress of its contact and
load forces (:mod:`synthetic_images.stress`), evaluated in metres (px / px_per_m) so
stresses are 2-D (N/m) and ``I = sin^2(pi (s1 - s2) / f_sigma)`` (dark field) or cos^2
(bright field). Disks are drawn with an anti-aliased edge (coverage = clip(r - d + 0.5,
0, 1)). Work is vectorised over batches of disks: the pixels within r + 1.5 px of each
centre are gathered into (B, P) float32 blocks, evaluated, and scattered back with
``np.bincount``.

Image model, in order: ideal signals (with extinction / background, optical rims and
halos, disk texture and scratches, opaque occluders) -> PSF blur (uniform, or growing toward
the corners: ``defocus``) -> illumination (gradient, vignette) -> noise (gaussian read
noise, optional Poisson shot noise) -> gamma -> clip to [0, 1] -> quantisation -> optional
JPEG. Layouts: "single" (one grey frame: faint disks + fringes), "channels" (RGB: particle
in red, fringes in green, blue = 0.15 x particle; or, with ``whitelight``, the colour frame of
a white-light polariscope, :mod:`synthetic_images.whitelight`), "paired" (two grey frames).
Every realism option defaults to off, and off it leaves the render bit-identical to the
renderer without it (``synthetic_images.realism`` has the rungs that turn them on).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from photoelastic import schema
from synthetic_images import camera
from synthetic_images.optics import surface_map
from synthetic_images.packings import Packing
from synthetic_images.stress import flamant_sum
from synthetic_images.visibility import check_occluders, occluder_mask, visibility
from synthetic_images.whitelight import compose_rgb

log = logging.getLogger(__name__)

LAYOUTS = ("single", "channels", "paired")
POLARITIES = ("dark", "bright")
_BLOCK = 1 << 16           # float32 elements per evaluation block (cache-sized)


@dataclass
class RenderOptions:
    """Rendering parameters (units in the comments; defaults give a clean dark-field scene)."""

    shape: tuple[int, int] | None = None   # (H, W) px; None = fit the packing/box + margin
    margin: float = 10.0         # px beyond the box/disks when shape is None
    f_sigma: float = 100.0       # N/m, material fringe constant
    px_per_m: float = 10000.0    # image scale (R_m = R_px / px_per_m)
    polarity: str = "dark"       # "dark": I = sin^2(pi (s1-s2)/f_sigma); "bright": cos^2
    layout: str = "channels"     # "single", "channels" (RGB) or "paired"
    particle_level: float = 0.6  # disk brightness in the particle image
    particle_background: float | None = None  # None: 0.05 (dark field) / 0.9 (bright field)
    single_disk_level: float = 0.15  # base disk brightness in the "single" layout
    edge_dark: float = 0.0       # rim darkening of the particle image (0..1; < 0 = bright rim)
    #                              inside the edge (and of the white-light frame); 0.5 = 50 %
    edge_width: float = 1.5      # px, e-folding width of the rim effect
    rim_fringe: float = 0.0      # the rim in the fringe image and the single frame, fraction
    #                              of full scale: dark field a faint bright rim (light the edge
    #                              depolarises), bright field a dark one (light refracted away)
    halo: float = 0.0            # bright halo outside the edge, fraction of the disk contrast
    halo_width: float = 2.0      # px, e-folding width of the halo
    texture: float = 0.0         # relative std of the in-disk transmission texture
    texture_scale: float = 3.0   # px, correlation length of the texture
    scratches: float = 0.0       # mean scratches per disk (straight chords, 1 px wide)
    scratch_depth: float = 0.3   # relative transmission loss on a scratch
    whitelight: bool = False     # white-light polariscope: Michel-Levy colours ("channels")
    backlight: tuple[float, float, float] = (0.95, 0.90, 0.78)  # RGB of the back-light
    disk_tint: tuple[float, float, float] = (0.50, 0.85, 0.45)  # RGB transmission of the dye
    wavelength_nm: float = 550.0  # reference wavelength of f_sigma (white light), nm
    crosstalk: float = 0.0       # fraction of the particle signal added to the fringe channel
    #                              ("channels" layout: separate files have no crosstalk)
    blur_sigma: float = 1.0      # PSF gaussian sigma, px (0 = none)
    noise: float = 0.02          # gaussian noise std, fraction of full scale
    shot_noise: bool = False     # add Poisson-like noise, variance I / shot_photons
    shot_photons: float = 1000.0  # photo-electrons at full scale for shot noise
    gamma: float = 1.0           # output = signal ** gamma
    gradient: float = 0.0        # illumination gradient across the frame (fraction, along x)
    gradient_angle_deg: float = 0.0  # direction of the gradient (0 = +x, 90 = +y, down)
    vignette: float = 0.0        # radial illumination loss at the corners (fraction)
    defocus: float = 0.0         # px, extra PSF sigma at the corners (sigma + defocus rho^2)
    jpeg_quality: int = 0        # 1..100: the frame is a JPEG of this quality; 0 = PNG
    occluders: tuple = ()        # opaque convex polygons in front: ({"polygon": [[x, y], ...],
    #                              "level": grey or [r, g, b]}, ...), px
    extinction: float = 0.03     # background leak of the polarisers (dark field)
    fsigma_scatter: float = 0.0  # per-disk relative f_sigma scatter (gaussian std)
    contact_width: float = 1.5   # px, cap length of the 1/rho stress singularity
    bit_depth: int = 8           # 8 or 16 (quantisation); 0 = keep float32

    def validate(self) -> None:
        """Raise ValueError if an option is out of range (layout, polarity, bit depth, ...)."""
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout: {self.layout!r} is not one of {LAYOUTS}")
        if self.polarity not in POLARITIES:
            raise ValueError(f"polarity: {self.polarity!r} is not one of {POLARITIES}")
        if self.bit_depth not in (0, 8, 16):
            raise ValueError(f"bit_depth: {self.bit_depth} is not 0, 8 or 16")
        if not self.f_sigma > 0 or not self.px_per_m > 0:
            raise ValueError("f_sigma and px_per_m must be positive")
        if self.noise < 0 or self.blur_sigma < 0:
            raise ValueError("noise and blur_sigma must be >= 0")
        if self.shape is not None and (len(self.shape) != 2 or min(self.shape) < 1):
            raise ValueError(f"shape: {self.shape} is not (H, W) with H, W >= 1")
        if min(self.edge_width, self.halo_width, self.texture_scale) <= 0:
            raise ValueError("edge_width, halo_width and texture_scale must be positive")
        if min(self.halo, self.texture, self.scratches, self.vignette, self.defocus) < 0:
            raise ValueError("halo, texture, scratches, vignette and defocus must be >= 0")
        if self.whitelight and self.layout != "channels":
            raise ValueError("whitelight needs the 'channels' layout (a colour frame)")
        if self.jpeg_quality and not (1 <= self.jpeg_quality <= 100 and self.bit_depth == 8):
            raise ValueError(f"jpeg_quality: {self.jpeg_quality} must be 1..100, with bit_depth 8")
        check_occluders(self.occluders)


#: options added with the realism ladder: scene.json leaves them out at their defaults, so
#: the files of a scene that does not use them are what they were before
REALISM_OPTIONS = ("rim_fringe", "halo", "halo_width", "texture", "texture_scale", "scratches",
                   "scratch_depth", "whitelight", "backlight", "disk_tint", "wavelength_nm",
                   "gradient_angle_deg", "vignette", "defocus", "jpeg_quality", "occluders")


def options_dict(options: RenderOptions) -> dict:
    """The options as a JSON-ready dict; realism options at their defaults left out."""
    d = dataclasses.asdict(options)
    default = RenderOptions()
    for k in REALISM_OPTIONS:
        if d[k] == getattr(default, k):
            del d[k]
    return d


@dataclass
class Rendered:
    """Rendered signals, (H, W) float32 in [0, 1] unless stated.

    fringe_clean : ideal photoelastic intensity (sin^2 or cos^2 times disk coverage; 0
        outside disks), no background, blur or noise.
    particle_clean : disk coverage (0..1), anti-aliased.
    s_diff : s1 - s2, N/m (0 outside disks; at an edge pixel two disks share, their
        coverage-weighted mean).
    fringe, particle : the signals after blur, background, gradient, noise and gamma
        (before quantisation).
    images : what goes to disk, quantised: {"frame": (H, W) or (H, W, 3) RGB} for the single
        and channels layouts, {"particle": ..., "fringe": ...} for paired. dtype uint8,
        uint16 or float32 (bit_depth 0); with ``jpeg_quality`` the decoded JPEG pixels.
    f_sigma : (N,) per-disk f_sigma used, N/m.
    rgb : white light: the (H, W, 3) float32 colour frame before quantisation (then
        ``particle`` is its chroma max - min and ``fringe`` its luma); else None.
    encoded : with ``jpeg_quality``: {key of ``images``: the JPEG file's bytes}.
    border, visible : (N,) bool and float64: each disk cut by the frame border, and its
        visible area fraction (inside the frame, outside the occluders;
        :mod:`synthetic_images.visibility`).
    """

    fringe: np.ndarray
    particle: np.ndarray
    fringe_clean: np.ndarray
    particle_clean: np.ndarray
    s_diff: np.ndarray
    images: dict[str, np.ndarray] = field(default_factory=dict)
    f_sigma: np.ndarray | None = None
    rgb: np.ndarray | None = None
    encoded: dict[str, bytes] = field(default_factory=dict)
    border: np.ndarray | None = None
    visible: np.ndarray | None = None


def image_shape(packing: Packing, margin: float) -> tuple[int, int]:
    """(H, W) covering every disk and the box, plus ``margin`` px."""
    d = packing.disks
    xs = [float((d[schema.X] + d[schema.R]).max())] if len(d) else [1.0]
    ys = [float((d[schema.Y] + d[schema.R]).max())] if len(d) else [1.0]
    if packing.box is not None:
        xs.append(packing.box[2])
        ys.append(packing.box[3])
    return int(np.ceil(max(ys) + margin)) + 1, int(np.ceil(max(xs) + margin)) + 1


def disk_loads(packing: Packing):
    """Per-disk rim loads: list of (angles (K,), forces (K, 2)) from contacts and loads."""
    n = packing.n
    d = packing.disks
    cx = d[schema.X].to_numpy(float)
    cy = d[schema.Y].to_numpy(float)
    ent_i, ent_a, ent_f = [], [], []
    c = packing.contacts
    if len(c):
        i = c[schema.I].to_numpy(int)
        j = c[schema.J].to_numpy(int)
        px = c[schema.X].to_numpy(float)
        py = c[schema.Y].to_numpy(float)
        f = c[[schema.FX, schema.FY]].to_numpy(float)
        ent_i.append(i)
        ent_a.append(np.arctan2(py - cy[i], px - cx[i]))
        ent_f.append(f)
        m = j >= 0
        ent_i.append(j[m])
        ent_a.append(np.arctan2(py[m] - cy[j[m]], px[m] - cx[j[m]]))
        ent_f.append(-f[m])
    ld = packing.loads
    if ld is not None and len(ld):
        k = ld[schema.DISK].to_numpy(int)
        ent_i.append(k)
        ent_a.append(np.arctan2(ld[schema.Y].to_numpy(float) - cy[k],
                                ld[schema.X].to_numpy(float) - cx[k]))
        ent_f.append(ld[[schema.FX, schema.FY]].to_numpy(float))
    if not ent_i:
        return [(np.zeros(0), np.zeros((0, 2))) for _ in range(n)]
    ii = np.concatenate(ent_i)
    aa = np.concatenate(ent_a)
    ff = np.concatenate(ent_f)
    keep = np.hypot(ff[:, 0], ff[:, 1]) > 0
    ii, aa, ff = ii[keep], aa[keep], ff[keep]
    order = np.argsort(ii, kind="stable")
    ii, aa, ff = ii[order], aa[order], ff[order]
    bounds = np.searchsorted(ii, np.arange(n + 1))
    return [(aa[bounds[k]:bounds[k + 1]], ff[bounds[k]:bounds[k + 1]]) for k in range(n)]


def _rasterise(packing: Packing, shape, options: RenderOptions, fsig: np.ndarray) -> dict:
    """Ideal maps (H, W) float32: ``cov`` (coverage), ``sdiff`` (s1 - s2, N/m), ``inten``
    (photoelastic intensity), and when asked for ``rim`` (inside the edge, 1 at it),
    ``halo`` (outside every disk, 1 at an edge) and ``order`` (fringe order s_diff / f_sigma,
    white light); maps not asked for are None."""
    h, w = shape
    cov = np.zeros(h * w, np.float32)
    sdiff = np.zeros(h * w, np.float32)
    inten = np.zeros(h * w, np.float32)
    rim = np.zeros(h * w, np.float32) if (options.edge_dark or options.rim_fringe) else None
    halo = np.zeros(h * w, np.float32) if options.halo else None
    order = np.zeros(h * w, np.float32) if options.whitelight else None
    d = packing.disks
    if not len(d):
        z = np.zeros((h, w), np.float32)
        return {"cov": z, "sdiff": z.copy(), "inten": z.copy(),
                "rim": None if rim is None else z.copy(),
                "halo": None if halo is None else z.copy(),
                "order": None if order is None else z.copy()}
    cx = d[schema.X].to_numpy(float)
    cy = d[schema.Y].to_numpy(float)
    r = d[schema.R].to_numpy(float)
    loads = disk_loads(packing)
    nk = np.array([len(a) for a, _ in loads])
    reach = 1.5 + (4.0 * options.halo_width if halo is not None else 0.0)
    half = np.ceil(r + reach).astype(int)
    inv = np.float32(1.0 / options.px_per_m)
    bright = options.polarity == "bright"
    for hh in np.unique(half):
        # pixel offsets of a disk of this size class around its rounded centre
        oy, ox = np.mgrid[-hh:hh + 1, -hh:hh + 1]
        inside = ox * ox + oy * oy <= (hh + 0.5) ** 2
        ox = ox[inside].astype(np.int64)
        oy = oy[inside].astype(np.int64)
        npx = len(ox)
        # disks wholly outside the frame add nothing
        members = np.flatnonzero((half == hh) & (cx + half >= 0) & (cx - half < w)
                                 & (cy + half >= 0) & (cy - half < h))
        # batch disks with similar load counts so zero padding stays small
        members = members[np.argsort(nk[members], kind="stable")]
        bsize = max(1, _BLOCK // npx)
        for s in range(0, len(members), bsize):
            idx = members[s:s + bsize]
            b = len(idx)
            icx = np.rint(cx[idx]).astype(np.int64)
            icy = np.rint(cy[idx]).astype(np.int64)
            col = icx[:, None] + ox[None, :]
            row = icy[:, None] + oy[None, :]
            valid = (col >= 0) & (col < w) & (row >= 0) & (row < h)
            lx = (col - cx[idx, None]).astype(np.float32)
            ly = (row - cy[idx, None]).astype(np.float32)
            dist = np.sqrt(lx * lx + ly * ly)
            rr = r[idx, None].astype(np.float32)
            c = np.clip(rr - dist + np.float32(0.5), 0, 1)
            kmax = int(nk[idx].max())
            if kmax:
                ang = np.zeros((b, kmax), np.float32)
                frc = np.zeros((b, kmax, 2), np.float32)
                for q, k in enumerate(idx):
                    a, f = loads[k]
                    ang[q, :len(a)] = a
                    frc[q, :len(a)] = f
                sxx, sxy, syy = flamant_sum(lx * inv, ly * inv, radius=rr * inv, angles=ang,
                                            forces=frc, cap=np.float32(options.contact_width) * inv,
                                            dtype=np.float32)
                a_ = sxx - syy
                sd = np.sqrt(a_ * a_ + 4.0 * sxy * sxy)
            else:
                sd = np.zeros_like(lx)
            phase = np.sin(np.float32(np.pi) * sd / fsig[idx, None].astype(np.float32))
            ii = phase * phase
            if bright:
                ii = 1.0 - ii
            flat = row * w + col
            if order is not None:
                nord = sd / fsig[idx, None].astype(np.float32) * c
            sd *= c      # coverage-weighted: a pixel two disks share holds their weighted mean
            ii *= c
            if rim is not None:
                prof = np.exp(-np.maximum(rr - dist, 0) / np.float32(options.edge_width)) * c
            if halo is not None:
                hprof = np.exp(-np.maximum(dist - rr, 0) / np.float32(options.halo_width)) * (1 - c)
            # scatter disk by disk: indices are unique within one disk, so fancy-index +=
            # is exact there (touching disks share edge pixels, which then add up)
            for q in range(b):
                m = valid[q]
                sel = m if not m.all() else slice(None)
                fq = flat[q][sel]
                cov[fq] += c[q][sel]
                sdiff[fq] += sd[q][sel]
                inten[fq] += ii[q][sel]
                if rim is not None:
                    rim[fq] += prof[q][sel]
                if halo is not None:
                    halo[fq] += hprof[q][sel]
                if order is not None:
                    order[fq] += nord[q][sel]
    # s1 - s2 is a value per disk, not an amount: its coverage-weighted mean (the sum at an
    # edge two disks share was twice either disk's)
    inside = cov > 0
    sdiff[inside] /= cov[inside]
    if order is not None:
        order[inside] /= cov[inside]
    over = cov > 1
    if over.any():
        # where two anti-aliased edges overlap (touching disks), keep the total at 1
        scale = np.where(over, 1.0 / np.maximum(cov, 1e-12), 1.0).astype(np.float32)
        inten *= scale
        if rim is not None:
            rim *= scale
        cov = np.minimum(cov, 1)
    if halo is not None:
        # the halo is light outside the disks: none on a disk, and neighbours' do not add up
        halo = np.minimum(halo, 1) * (1 - cov)
    maps = {"cov": cov, "sdiff": sdiff, "inten": inten, "rim": rim, "halo": halo,
            "order": order}
    return {k: (None if v is None else v.reshape(h, w)) for k, v in maps.items()}


def _finish(img, options: RenderOptions, g: np.random.Generator, illum, rho2=None):
    """Blur, illumination, noise, gamma and clipping of one ideal signal (float32)."""
    src = np.asarray(img, dtype=np.float32)
    if options.defocus:
        out = camera.defocus_blur(src, options.blur_sigma, options.defocus, r2=rho2)
    else:
        out = camera.gaussian(src, options.blur_sigma)
    if options.gradient or options.vignette:
        out = out * illum
    if options.shot_noise:
        lam = np.clip(out, 0, None) * options.shot_photons
        out = (g.poisson(lam).astype(np.float32) / np.float32(options.shot_photons))
    if out is img:
        out = out.copy()
    if options.noise > 0:
        noise = g.standard_normal(out.shape, dtype=np.float32)
        noise *= np.float32(options.noise)
        out += noise
    np.clip(out, 0, 1, out=out)
    if options.gamma != 1.0:
        out = out ** np.float32(options.gamma)
    return out.astype(np.float32, copy=False)


def quantise(img: np.ndarray, bit_depth: int) -> np.ndarray:
    """[0, 1] float -> uint8 (8), uint16 (16) or float32 (0), rounding to nearest."""
    if bit_depth == 0:
        return np.clip(img, 0, 1).astype(np.float32)
    top = 255 if bit_depth == 8 else 65535
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    x = np.clip(img, 0, 1) * np.float32(top)
    x += np.float32(0.5)            # non-negative: truncation of x + 0.5 rounds to nearest
    return x.astype(dtype)


_LUMA = (0.299, 0.587, 0.114)


def _occlude(img, masks, levels, channel=None):
    """``img`` with each occluder's coverage replaced by its level (its RGB ``channel``, or
    its luma with channel None)."""
    for m, lev in zip(masks, levels):
        v = lev[0] if len(lev) == 1 else (lev[channel] if channel is not None
                                          else float(np.dot(lev, _LUMA)))
        img = img * (1 - m) + np.float32(v) * m
    return img


def render(packing: Packing, options: RenderOptions | None = None, *, rng=None) -> Rendered:
    """Render a packing into photoelastic images.

    Parameters
    ----------
    packing : Packing (px, N).
    options : RenderOptions (default: ``RenderOptions()``).
    rng : Generator or seed, for the noise, f_sigma scatter, texture and scratches.

    Returns
    -------
    Rendered: float32 (H, W) signals and the quantised images written to disk.
    """
    options = RenderOptions() if options is None else options
    options.validate()
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    hw = tuple(int(v) for v in options.shape) if options.shape is not None else \
        image_shape(packing, options.margin)
    shape: tuple[int, int] = (hw[0], hw[1])
    n = packing.n
    fsig = np.full(n, float(options.f_sigma))
    if options.fsigma_scatter > 0:
        fsig = fsig * np.clip(1.0 + options.fsigma_scatter * g.normal(size=n), 0.2, None)
    maps = _rasterise(packing, shape, options, fsig)
    cov, inten, rim, halo = maps["cov"], maps["inten"], maps["rim"], maps["halo"]
    h, w = shape
    illum: np.ndarray = np.ones((1, w), np.float32)
    if options.gradient or options.vignette:
        illum = camera.illumination(shape, gradient=options.gradient,
                                    angle_deg=options.gradient_angle_deg,
                                    vignette=options.vignette)
    rho2 = camera.rho2(shape) if options.defocus else None
    d = packing.disks
    surf = None
    if options.texture or options.scratches:
        raw = surface_map(shape, d[schema.X], d[schema.Y], d[schema.R], texture=options.texture,
                          texture_scale=options.texture_scale, scratches=options.scratches,
                          scratch_depth=options.scratch_depth, rng=g)
        surf = 1 + cov * (raw - 1)
    occ = check_occluders(options.occluders)
    masks = occluder_mask(shape, occ)
    levels = [o["level"] for o in occ]
    border, visible = visibility(d[schema.X], d[schema.Y], d[schema.R], shape, occ)
    dark = options.polarity == "dark"
    bg = options.particle_background
    if bg is None:
        bg = 0.05 if dark else 0.9
    ext = options.extinction
    images: dict[str, np.ndarray] = {}
    rgb = None
    if options.whitelight:
        ideal = compose_rgb(cov, maps["order"], polarity=options.polarity,
                            backlight=options.backlight, tint=options.disk_tint,
                            extinction=ext, wavelength_nm=options.wavelength_nm)
        if rim is not None:
            ideal *= (1 - options.edge_dark * rim)[..., None]
        if halo is not None:
            ideal += (options.halo * halo)[..., None] * (1 - ideal)
        if surf is not None:
            ideal *= surf[..., None]
        chans = [_finish(_occlude(ideal[..., c], masks, levels, c), options, g, illum, rho2)
                 for c in range(3)]
        rgb = np.stack(chans, axis=-1)
        particle = (rgb.max(axis=2) - rgb.min(axis=2)).astype(np.float32)
        fringe = (rgb @ np.array(_LUMA, np.float32)).astype(np.float32)
        first = quantise(chans[0], options.bit_depth)
        frame = np.empty(particle.shape + (3,), dtype=first.dtype)
        frame[..., 0] = first
        frame[..., 1] = quantise(chans[1], options.bit_depth)
        frame[..., 2] = quantise(chans[2], options.bit_depth)
        images["frame"] = frame
    else:
        part = bg + (options.particle_level - bg) * cov
        if rim is not None and options.edge_dark:
            part = part - options.edge_dark * options.particle_level * rim
        if halo is not None:
            part = part + options.halo * abs(options.particle_level - bg) * halo
        if dark:
            fr = ext + (1.0 - ext) * inten
        else:
            # bright field: light background, fringes dark inside the disks
            fr = (1.0 - ext) * (1.0 - cov + inten)
        if rim is not None and options.rim_fringe:
            fr = fr + (options.rim_fringe if dark else -options.rim_fringe) * rim
        if options.crosstalk and options.layout == "channels":
            # colour channels of one sensor leak into each other; separate files do not
            fr = fr + options.crosstalk * part
        if options.layout == "single":
            lvl = options.single_disk_level
            if dark:
                single = ext + cov * lvl + (1.0 - ext - lvl) * inten
            else:
                single = (1.0 - ext) * (1.0 - cov + (1.0 - lvl) * inten)
            if rim is not None:
                single = single - options.edge_dark * lvl * rim
                if options.rim_fringe:
                    single = single + (options.rim_fringe if dark else -options.rim_fringe) * rim
            if halo is not None:
                single = single + options.halo * lvl * halo
        blue_ideal = 0.15 * part if options.layout == "channels" else None
        if surf is not None:
            part, fr = part * surf, fr * surf
            if options.layout == "single":
                single = single * surf
            if blue_ideal is not None:
                blue_ideal = blue_ideal * surf
        grey = None if options.layout == "channels" else "luma"
        fringe = _finish(_occlude(fr, masks, levels, None if grey else 1), options, g, illum,
                         rho2)
        particle = _finish(_occlude(part, masks, levels, None if grey else 0), options, g,
                           illum, rho2)
        if options.layout == "single":
            images["frame"] = quantise(_finish(_occlude(single, masks, levels), options, g,
                                               illum, rho2), options.bit_depth)
        elif options.layout == "channels":
            blue = _finish(_occlude(blue_ideal, masks, levels, 2), options, g, illum, rho2)
            first = quantise(particle, options.bit_depth)
            frame = np.empty(particle.shape + (3,), dtype=first.dtype)
            frame[..., 0] = first
            frame[..., 1] = quantise(fringe, options.bit_depth)
            frame[..., 2] = quantise(blue, options.bit_depth)
            images["frame"] = frame
        else:
            images["particle"] = quantise(particle, options.bit_depth)
            images["fringe"] = quantise(fringe, options.bit_depth)
    encoded: dict[str, bytes] = {}
    if options.jpeg_quality:
        for key in list(images):
            images[key], encoded[key] = camera.jpeg_roundtrip(images[key], options.jpeg_quality)
    return Rendered(fringe=fringe, particle=particle, fringe_clean=inten.astype(np.float32),
                    particle_clean=cov.astype(np.float32), s_diff=maps["sdiff"].astype(np.float32),
                    images=images, f_sigma=fsig, rgb=rgb, encoded=encoded, border=border,
                    visible=visible)
