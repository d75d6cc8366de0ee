"""Force calibration of disk G^2 on synthetic diametrically loaded disks.

A disk of radius R (px) squeezed across a diameter by a force F (N) shows fringes whose
pattern depends only on the dimensionless load ``a = F / (R_m f_sigma)`` (R_m = R /
px_per_m, the radius in metres) and on the pixel radius R (resolution). So the curve
G^2(a) is rendered once per radius class and converted to newtons only when f_sigma and
the pixel scale are known; otherwise forces stay in G^2 units (``force = g2``) while the
linear range and the saturation flag are still available.

Convention stored with every calibration (``Calibration.convention``): the G^2 stencil,
the mean over the disk shrunk by ``max(rim r, 1.5 px)``, intensities in [0, 1], the
polariscope ``I = sin^2(pi (s1 - s2) / f_sigma)`` (dark) or ``cos^2`` (bright), the PSF
blur and the supersampling of the renderer. The centre fringe order of a diametric disk
is ``N_c = 4 a / pi`` (s1 - s2 = 4F / (pi R) at the centre).

Regimes of G^2(a): below about one fringe G^2 grows like a^4 (sub-fringe); over a
middle range G^2 ~ c a, because resolvable fringes are those farther than
~sqrt(a R) px from the contacts; beyond, the whole disk fringes faster than the pixels
and G^2 levels off (saturation). ``linear_min_g2 .. linear_max_g2`` is where the
through-origin fit ``G^2 = c F`` stays within ``tolerance`` (15 %) of the curve.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import cast

import cv2
import numpy as np

from photoelastic.photo.disks import MIN_RIM_PX, disk_g2, disk_wavenumber
from photoelastic.photo.g2 import g2_map

log = logging.getLogger(__name__)

#: Default sweep of centre fringe orders N_c = 4 a / pi rendered by :func:`calibrate`.
DEFAULT_ORDERS = tuple(np.round(np.geomspace(0.02, 16.0, 60), 5))


@dataclass
class Calibration:
    """G^2 -> force for one radius class, with its linear range and saturation.

    Attributes
    ----------
    f_sigma : fringe constant, N/m (None: forces in G^2 units).
    radius_px : disk radius the curve was rendered for, px.
    px_per_m : pixel scale, px/m (None: forces in G^2 units).
    stencil, rim, blur_sigma, polarity, supersample : rendering and G^2 convention.
    slope : N per G^2 unit (1.0 when ``units == "g2"``).
    load_slope : dimensionless load a = F / (R_m f_sigma) per G^2 unit (always known).
    linear_min_g2, linear_max_g2 : G^2 range where the linear fit is within ``tolerance``.
    saturation_g2 : highest disk G^2 reached on the sweep (the plateau).
    tolerance : relative deviation that ends the linear range (0.15).
    units : "N" or "g2".
    convention : the conventions above as one human-readable string.
    orders, g2 : the rendered sweep (centre fringe orders and disk G^2), for provenance.
    intensity : mean dark-field intensity over the disk interior on the sweep.
    wavenumber : fringe wavenumber sqrt(G^2 / var I) of the disk on the sweep, px^-1
        (:func:`photo.disk_wavenumber`); it keeps rising past the G^2 plateau.
    linear_max_wavenumber : the largest wavenumber met up to the end of the linear
        range.
    """

    f_sigma: float | None
    radius_px: float
    px_per_m: float | None
    stencil: str
    rim: float
    blur_sigma: float
    polarity: str
    supersample: int
    slope: float
    load_slope: float
    linear_min_g2: float
    linear_max_g2: float
    saturation_g2: float
    tolerance: float
    units: str
    convention: str
    orders: list[float] = field(default_factory=list)
    g2: list[float] = field(default_factory=list)
    intensity: list[float] = field(default_factory=list)
    wavenumber: list[float] = field(default_factory=list)
    linear_max_wavenumber: float = float("nan")

    # ----------------------------------------------------------------- conversion
    def force(self, g2, *, method: str = "curve") -> np.ndarray:
        """Force (N, or G^2 units when uncalibrated) for disk G^2 values.

        method "curve" (default): inverts the rendered G^2(F) curve on its rising
        branch (G^2 ~ F^4 extrapolation below the first sweep point), so diametric disks
        of this class are recovered to ~1 % over the whole rising branch; at and beyond
        the plateau ``saturation_g2`` it returns the plateau load (a lower bound).
        method "linear": ``slope * g2`` (within ``tolerance`` inside the linear range,
        a lower bound beyond). NaN only for NaN input. :meth:`saturated` flags both.
        For a disk with several contacts either gives the equivalent diametric load,
        about half the sum of its contact force magnitudes.
        """
        v = np.asarray(g2, dtype=np.float64)
        if method == "linear":
            return v * self.slope
        if method != "curve":
            raise ValueError(f"unknown force method {method!r} (use 'linear' or 'curve')")
        o = np.asarray(self.orders) * np.pi / 4.0
        g = np.asarray(self.g2)
        top = int(np.argmax(g))
        o, g = o[: top + 1], g[: top + 1]
        # keep a strictly increasing branch so the inverse is a function
        keep = np.concatenate([[True], np.diff(np.maximum.accumulate(g)) > 0])
        o, g = o[keep], g[keep]
        with np.errstate(invalid="ignore", divide="ignore"):
            a = np.interp(v, g, o)
            a = np.where(v < g[0], o[0] * (np.maximum(v, 0.0) / g[0]) ** 0.25, a)
            a = np.where(np.isfinite(v), a, np.nan)
        return a * self.slope / self.load_slope

    def saturated(self, g2, *, wavenumber=None) -> np.ndarray:
        """True where a disk lies beyond the linear range.

        ``g2 > linear_max_g2`` (G^2 in the calibrated intensity scale). Past the plateau
        G^2 falls again (fringes finer than the pixels average to grey) and re-enters
        the linear range; so when the disks' fringe wavenumbers
        (:func:`photo.disk_wavenumber`) are given, a disk is also flagged when
        ``wavenumber > linear_max_wavenumber`` while ``g2 >= linear_min_g2``. The G^2
        floor keeps fine texture, dust and JPEG blocks on unloaded disks (high
        wavenumber, no signal) from being flagged; the price is that a disk so far past
        saturation that its G^2 fell below the linear range is not flagged. NaN is
        never saturated.
        """
        v = np.asarray(g2, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            out = v > self.linear_max_g2
            if wavenumber is not None and np.isfinite(self.linear_max_wavenumber):
                k = np.asarray(wavenumber, dtype=np.float64)
                out = out | ((k > self.linear_max_wavenumber) & (v >= self.linear_min_g2))
        return out

    def newtons(self, load) -> np.ndarray:
        """Dimensionless load a = F / (R_m f_sigma) to newtons (NaN when uncalibrated)."""
        a = np.asarray(load, dtype=np.float64)
        if self.units != "N":
            return np.full_like(a, np.nan)
        assert self.px_per_m is not None  # units == "N" (a float / None would raise anyway)
        # units == "N" means f_sigma is set (no assert: an empty `a` times None does not raise)
        return a * (self.radius_px / self.px_per_m) * cast(float, self.f_sigma)

    # ----------------------------------------------------------------- provenance
    def to_dict(self) -> dict:
        """Plain JSON-ready dict of every field."""
        d = asdict(self)
        return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, data: dict) -> Calibration:
        """Inverse of :meth:`to_dict`; unknown keys are a ValueError."""
        known = {f for f in cls.__dataclass_fields__}
        bad = sorted(set(data) - known)
        if bad:
            raise ValueError(f"Calibration.from_dict: unknown key {bad[0]!r}")
        return cls(**data)


# --------------------------------------------------------------------------------
# synthetic diametric disk
# --------------------------------------------------------------------------------

def diametric_retardation(x, y, *, radius: float, cap: float | None = None) -> np.ndarray:
    """(s1 - s2) R / F of a disk loaded across its vertical diameter (dimensionless).

    Two Flamant fields for the loads at (0, -R) and (0, R) (pointing into the disk),
    plus the isotropic correction (THEORY.md section 3), which changes no difference
    of principal stresses. Near a load point 1/rho is capped smoothly as
    1/sqrt(rho^2 + cap^2) (finite contact width; default cap 0.03 R, the convention of
    ``synthetic_images.stress``). At the centre this is 4 / pi.

    Parameters
    ----------
    x, y : arrays of points relative to the disk centre, px.
    radius : R, px.
    cap : contact width, px.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    c2 = (0.03 * radius if cap is None else float(cap)) ** 2
    sxx = np.zeros(np.broadcast(x, y).shape)
    sxy = np.zeros_like(sxx)
    syy = np.zeros_like(sxx)
    for sgn in (-1.0, 1.0):
        dx, dy = x, y - sgn * radius
        rho = np.hypot(dx, dy)
        safe = np.where(rho > 0, rho, 1.0)
        ex, ey = dx / safe, dy / safe
        # force on the disk points to the centre, (0, -sgn) F: F . e = -sgn ey F
        amp = (2.0 / np.pi) * sgn * ey / np.sqrt(rho * rho + c2) * radius  # units of F / R
        sxx += amp * ex * ex
        sxy += amp * ex * ey
        syy += amp * ey * ey
    return np.sqrt((sxx - syy) ** 2 + 4.0 * sxy * sxy)


def render_diametric(load: float, *, radius_px: float, blur_sigma: float = 1.0,
                     polarity: str = "dark", supersample: int = 4,
                     margin: int = 4) -> np.ndarray:
    """Fringe image of one diametric disk centred in a square frame.

    Parameters
    ----------
    load : dimensionless load a = F / (R_m f_sigma); centre fringe order 4 a / pi.
    radius_px : disk radius, px.
    blur_sigma : Gaussian PSF, px (0 = none).
    polarity : "dark" (sin^2, black background) or "bright" (cos^2, white background).
    supersample : sub-pixels per pixel side averaged into each pixel (camera pixel area).
    margin : background pixels around the disk.

    Returns
    -------
    (S, S) float32 image in [0, 1], disk centre at ((S-1)/2, (S-1)/2) px.
    """
    if polarity not in ("dark", "bright"):
        raise ValueError(f"unknown polarity {polarity!r} (use 'dark' or 'bright')")
    ss = max(int(supersample), 1)
    size = int(np.ceil(2 * radius_px)) + 2 * margin + 1
    c = (size - 1) / 2.0
    sub = (np.arange(size * ss) + 0.5) / ss - 0.5 - c
    yy, xx = np.meshgrid(sub, sub, indexing="ij")
    inside = xx * xx + yy * yy <= radius_px * radius_px
    ret = diametric_retardation(xx, yy, radius=radius_px)
    # pi (s1 - s2) / f_sigma = pi a ret, with ret = (s1 - s2) R / F
    inten = np.where(inside, np.sin(np.pi * load * ret) ** 2, 0.0)
    img = inten.reshape(size, ss, size, ss).mean(axis=(1, 3)).astype(np.float32)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma, borderType=cv2.BORDER_REPLICATE)
    if polarity == "bright":
        img = 1.0 - img
    return img


def _disk_values(load, *, radius_px, stencil, rim, blur_sigma, polarity, supersample):
    """(disk G^2, dark-field mean interior intensity, fringe wavenumber) of one disk."""
    img = render_diametric(load, radius_px=radius_px, blur_sigma=blur_sigma,
                           polarity=polarity, supersample=supersample)
    c = (img.shape[0] - 1) / 2.0
    where = np.array([[c, c, radius_px]])
    g2 = g2_map(img, stencil=stencil)
    g = float(disk_g2(g2, where, rim=rim)[0])
    dark = img if polarity == "dark" else 1.0 - img
    k = float(disk_wavenumber(img, where, rim=rim, g2=g2, stencil=stencil, noise=0.0)[0])
    return g, float(disk_g2(dark, where, rim=rim)[0]), k


# --------------------------------------------------------------------------------
# calibration
# --------------------------------------------------------------------------------

def _linear_range(a: np.ndarray, g: np.ndarray, tol: float):
    """Through-origin slope and the longest run of sweep points within ``tol`` of it.

    Iterates: fit ``g = c a`` on the current run (least squares through the origin),
    take the longest contiguous run of points with |g - c a| <= tol c a, refit; a few
    rounds converge. The run must start below the curve's maximum.
    """
    top = int(np.argmax(g))
    a, g = a[: top + 1], g[: top + 1]
    # seed: the point where g / a peaks is in the linear regime (sub-fringe g ~ a^4
    # rises, saturated g falls in g / a)
    ratio = g / a
    c = float(ratio[np.argmax(ratio)])
    run = (0, 0)     # none yet: a first round without two points within tol raises below
    for _ in range(20):
        ok = np.abs(g - c * a) <= tol * c * a
        best, start = (0, 0), None
        for i, v in enumerate(np.append(ok, False)):
            if v and start is None:
                start = i
            elif not v and start is not None:
                if i - start > best[1] - best[0]:
                    best = (start, i)
                start = None
        if best[1] - best[0] < 2:
            break
        aa, gg = a[best[0]:best[1]], g[best[0]:best[1]]
        c_new = float((aa @ gg) / (aa @ aa))
        if best == run and abs(c_new - c) <= 1e-12 * c:
            break
        run, c = best, c_new
    if run[1] - run[0] < 2:
        raise ValueError("calibration sweep has no linear range: widen or refine the loads")
    return c, run


def calibrate(*, f_sigma: float | None, radius_px: float, px_per_m: float | None,
              stencil: str = "central4", rim: float = 0.1, blur_sigma: float = 1.0,
              polarity: str = "dark", forces=None, supersample: int = 4,
              tolerance: float = 0.15) -> Calibration:
    """Calibrate disk G^2 against the diametric load for one radius class.

    Renders synthetic diametric disks (:func:`render_diametric`) over a sweep of loads,
    measures their disk G^2 with the same stencil and rim as the pipeline, fits
    ``G^2 = c F`` through the origin on the range where the fit stays within
    ``tolerance`` of the curve, and reports that range and the plateau.

    Parameters
    ----------
    f_sigma : fringe constant, N/m, or None.
    radius_px : disk radius, px (calibrate each radius class of a bidisperse packing).
    px_per_m : pixel scale, px/m, or None. Without both f_sigma and px_per_m, forces
        are in G^2 units (slope 1) but the linear range and saturation still hold.
    stencil, rim : G^2 convention, as in :func:`photo.g2_map` and :func:`photo.disk_g2`.
    blur_sigma : PSF of the camera, px.
    polarity : "dark" or "bright" (G^2 is the same for both: cos^2 = 1 - sin^2).
    forces : (K,) loads to sweep, N (needs f_sigma and px_per_m); default: centre
        fringe orders ``DEFAULT_ORDERS`` (0.02 to 16).
    supersample : renderer sub-pixels per pixel side.
    tolerance : relative deviation from the linear fit that ends the linear range.

    Returns
    -------
    Calibration
    """
    if radius_px <= MIN_RIM_PX + 1:
        raise ValueError(f"calibrate: radius_px {radius_px} is too small for a disk G^2")
    scaled = f_sigma is not None and px_per_m is not None
    if (f_sigma is not None and f_sigma <= 0) or (px_per_m is not None and px_per_m <= 0):
        raise ValueError("calibrate: f_sigma and px_per_m must be positive")
    r_m = radius_px / cast(float, px_per_m) if scaled else None  # scaled: not None
    if forces is not None:
        if not scaled:
            raise ValueError("calibrate: forces in newtons need f_sigma and px_per_m")
        assert r_m is not None and f_sigma is not None  # scaled
        loads = np.sort(np.asarray(forces, dtype=np.float64)) / (r_m * f_sigma)
    else:
        loads = np.asarray(DEFAULT_ORDERS) * np.pi / 4.0
    if loads.size < 3 or not np.all(loads > 0):
        raise ValueError("calibrate: need at least 3 positive loads")
    gi = np.array([_disk_values(a, radius_px=radius_px, stencil=stencil, rim=rim,
                                blur_sigma=blur_sigma, polarity=polarity,
                                supersample=supersample) for a in loads])
    g, inten, wave = gi[:, 0], gi[:, 1], gi[:, 2]
    c, (i0, i1) = _linear_range(loads, g, tolerance)
    load_slope = 1.0 / c
    slope = load_slope * r_m * f_sigma if scaled else 1.0
    conv = (f"g2 stencil={stencil} (mean of squared directional differences / spacing, "
            f"intensity in [0,1], per px^2); disk g2 = mean over r - max({rim} r, "
            f"{MIN_RIM_PX} px); {polarity} field I = "
            f"{'sin' if polarity == 'dark' else 'cos'}^2(pi (s1-s2)/f_sigma); "
            f"blur_sigma={blur_sigma} px; supersample={supersample}; diametric load F, "
            f"load a = F/(R_m f_sigma), centre order 4a/pi")
    cal = Calibration(
        f_sigma=f_sigma, radius_px=float(radius_px), px_per_m=px_per_m, stencil=stencil,
        rim=float(rim), blur_sigma=float(blur_sigma), polarity=polarity,
        supersample=int(supersample), slope=float(slope), load_slope=float(load_slope),
        linear_min_g2=float(g[i0]), linear_max_g2=float(g[i1 - 1]),
        saturation_g2=float(g.max()), tolerance=float(tolerance),
        units="N" if scaled else "g2", convention=conv,
        orders=[float(v) for v in loads * 4.0 / np.pi], g2=[float(v) for v in g],
        intensity=[float(v) for v in inten], wavenumber=[float(v) for v in wave],
        linear_max_wavenumber=float(np.nanmax(wave[:i1])))
    log.info("calibration R=%.1f px: linear for centre orders %.2f..%.2f, plateau G^2 %.3g",
             radius_px, cal.orders[i0], cal.orders[i1 - 1], cal.saturation_g2)
    return cal
