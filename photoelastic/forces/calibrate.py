"""The material fringe constant f_sigma from frames of one disk under known diametric loads.

Each frame's disk is fitted with two opposite contacts along the load direction
(``contacts.forcefit.fit_disks``: the same model the forces stage inverts), which gives the
load in fringe-px, ``q = F px_per_m / f_sigma``. Over the frames, ``q_k = b F_k`` is fitted
through the origin: ``f_sigma = px_per_m / b``, its standard error from the scatter of the
points about the line (with one frame: from the fit's own standard error).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from photoelastic.contacts.forcefit import FIT_RIM, fit_disks

log = logging.getLogger(__name__)


@dataclass
class FringeCalibration:
    """Result of :func:`fringe_constant`.

    Attributes
    ----------
    f_sigma : fringe constant, N/m (the ``photo.f_sigma`` of a config).
    f_sigma_err : its standard error, N/m.
    slope : b of q = b F, fringe-px per N.
    loads : (K,) known loads, N.
    q : (K,) fitted loads, fringe-px (mean of the two contacts' normal forces).
    q_err : (K,) their standard errors, fringe-px.
    residual : (K,) relative deviation of each frame from the line, (q - b F) / (b F).
    """

    f_sigma: float
    f_sigma_err: float
    slope: float
    loads: list[float]
    q: list[float]
    q_err: list[float]
    residual: list[float]

    def as_dict(self) -> dict:
        """JSON-ready fields."""
        return asdict(self)


def fringe_constant(images, loads, disks, *, px_per_mm: float, angle_deg: float = 90.0,
                    blur: float = 1.0, cap: float = 1.5, rim: float = FIT_RIM,
                    rng=0) -> FringeCalibration:
    """Fit f_sigma to frames of one disk under known diametric loads.

    Parameters
    ----------
    images : sequence of K (H, W) fringe images (any gain, offset and polarity).
    loads : (K,) known loads, N, > 0.
    disks : (K, 3) the loaded disk's x, y, r in each image, px.
    px_per_mm : image scale, px/mm.
    angle_deg : direction of the load through the disk, degrees from the x axis (image
        y down: 90 = vertical, the contacts at the top and the bottom).
    blur, cap, rim : the force model's PSF sigma, contact half-width and edge margin, px.
    rng : seed of the fit's restarts.

    Returns
    -------
    FringeCalibration
    """
    f = np.asarray(loads, dtype=float).reshape(-1)
    d = np.asarray(disks, dtype=float).reshape(-1, 3)
    if len(images) != len(f) or len(d) != len(f):
        raise ValueError(f"fringe_constant: {len(images)} images, {len(f)} loads and {len(d)} "
                         "disks: one of each per frame")
    if not len(f) or not (np.isfinite(f) & (f > 0)).all():
        raise ValueError("fringe_constant: loads must be positive numbers of newtons")
    if not (px_per_mm and px_per_mm > 0):
        raise ValueError("fringe_constant: px_per_mm must be positive")
    a = np.radians(angle_deg)
    ang = np.array([[a, a + np.pi]])
    q = np.full(len(f), np.nan)
    qe = np.full(len(f), np.nan)
    for k, (img, (x, y, r)) in enumerate(zip(images, d)):
        fit = fit_disks(np.asarray(img, dtype=np.float32), [x], [y], [r], ang,
                        np.zeros((1, 2), bool), blur=blur, cap=cap, rim=rim, rng=rng)
        q[k] = float(np.mean(fit.forces[0, :, 0]))
        if fit.errors is not None:
            # the two contacts' errors are nearly fully correlated (one load): their mean's
            # error is the mean of the errors, not smaller
            qe[k] = float(np.mean(fit.errors[0, :, 0]))
    ok = np.isfinite(q)
    if not ok.any():
        raise ValueError("fringe_constant: no frame's disk could be fitted")
    b = float((f[ok] * q[ok]).sum() / (f[ok] ** 2).sum())
    res = q - b * f
    if ok.sum() >= 2:
        se_b = float(np.sqrt((res[ok] ** 2).sum() / (ok.sum() - 1) / (f[ok] ** 2).sum()))
    else:
        se_b = float(qe[ok][0] / f[ok][0]) if np.isfinite(qe[ok][0]) else float("nan")
    px_per_m = px_per_mm * 1000.0
    fs = px_per_m / b
    log.info("fringe_constant: f_sigma %.4g +- %.2g N/m from %d frames", fs, fs * se_b / b,
             int(ok.sum()))
    return FringeCalibration(f_sigma=fs, f_sigma_err=fs * se_b / b, slope=b,
                             loads=f.tolist(), q=q.tolist(), q_err=qe.tolist(),
                             residual=(res / (b * f)).tolist())
