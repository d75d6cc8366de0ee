"""Smoothed fabric field P(x) on a grid, with its coherence.

The sum of P^g over a region is only a boundary term (it vanishes when the outside is
one loop), so a smoothed P wider than a grain or two is mostly cancellation noise. Every
field therefore comes with its coherence ``|sum w P| / sum w |P|`` (Frobenius norms,
Gaussian weights ``w``): 1 where neighbouring grains agree, near 0 where the smoothed
value is a small remainder of large, cancelling tensors.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pandas as pd
from scipy import ndimage

from photoelastic import schema as S

__all__ = ["smoothed_field", "sample_field", "COMPLETE_REGIMES"]

log = logging.getLogger(__name__)

#: Largest grid (cells) of a smoothed field; beyond it the grid step is enlarged.
MAX_CELLS = 2_000_000

#: Regimes whose P is complete (all loops around the grain are closed).
COMPLETE_REGIMES = (S.HYPERBOLIC, S.ELLIPTIC, S.DEGENERATE)


def _splat(shape, fx, fy, values):
    """Bilinear deposit of ``values`` (K, m) at fractional grid positions (fx, fy)."""
    ny, nx = shape
    x0 = np.clip(np.floor(fx).astype(int), 0, nx - 2)
    y0 = np.clip(np.floor(fy).astype(int), 0, ny - 2)
    ax, ay = fx - x0, fy - y0
    flat = np.concatenate([(y0 + dy) * nx + (x0 + dx) for dy in (0, 1) for dx in (0, 1)])
    w = np.concatenate([wy * wx for wy in (1 - ay, ay) for wx in (1 - ax, ax)])
    vals = np.tile(values, (4, 1))
    out = np.empty((values.shape[1], ny, nx))
    for k in range(values.shape[1]):
        out[k] = np.bincount(flat, w * vals[:, k], minlength=ny * nx).reshape(ny, nx)
    return out


def smoothed_field(disks: pd.DataFrame, fabric: pd.DataFrame, *, width: float,
                   grid_step: float | None = None, min_weight: float = 0.5) -> dict:
    """Gaussian-smoothed fabric field on a regular grid.

    Parameters
    ----------
    disks : DataFrame with ``id, x, y, r`` (px).
    fabric : DataFrame from :func:`photoelastic.theory.fabric_tensors`, same order.
    width : float
        Kernel standard deviation in mean disk diameters.
    grid_step : float, optional
        Grid spacing in px (default: a quarter of the mean diameter). Grains are
        deposited bilinearly on the grid before smoothing, which moves the kernel centre
        by less than one grid step.
    min_weight : float
        Where the kernel holds less than this many grains' weight, P is NaN.

    Returns
    -------
    dict: ``x`` (nx,) and ``y`` (ny,) px grid coordinates; ``pxx, pxy, pyy`` (ny, nx)
    weighted mean P, px^2; ``coherence`` (ny, nx) in [0, 1]; ``weight`` (ny, nx) grains
    within the kernel (sum of weights normalised to 1 at the kernel peak area
    2 pi sigma^2); ``sigma`` px; ``step`` px. Only grains with complete P contribute.
    """
    if not width > 0:
        raise ValueError(f"smoothing width must be > 0 diameters, got {width}")
    if len(fabric) != len(disks):
        raise ValueError("fabric and disks tables differ in length")
    if grid_step is not None and not grid_step > 0:
        raise ValueError(f"grid_step must be > 0 px, got {grid_step}")
    xy = disks[[S.X, S.Y]].to_numpy(float)
    r = disks[S.R].to_numpy(float)
    if len(xy) == 0:  # nothing to smooth: an empty grid, weight 0 everywhere
        e = np.zeros((0, 0))
        return {"x": np.zeros(0), "y": np.zeros(0), "pxx": e, "pxy": e.copy(),
                "pyy": e.copy(), "coherence": e.copy(), "weight": e.copy(), "sigma": np.nan,
                "step": np.nan}
    d = 2.0 * float(r.mean())
    step = d / 4.0 if grid_step is None else float(grid_step)
    sigma = width * d
    pad = r.max() + 2 * step
    # Far-apart grains (or a huge smoothing width) would make a huge grid and kernel: the
    # grid is coarsened to MAX_CELLS, and the kernel is capped at the grid's size.
    def n_cells(h):
        return float(np.prod((np.ptp(xy, axis=0) + 2 * (r.max() + 2 * h)) / h + 2))

    cells, new = n_cells(step), step
    while n_cells(new) > MAX_CELLS:
        new *= 1.01 * math.sqrt(n_cells(new) / MAX_CELLS)
    if new != step:
        log.warning("smoothed field: grid of %.3g cells at step %.3g px; coarsened to step "
                    "%.3g px", cells, step, new)
        step = new
        pad = r.max() + 2 * step
    x = np.arange(xy[:, 0].min() - pad, xy[:, 0].max() + pad + step, step)
    y = np.arange(xy[:, 1].min() - pad, xy[:, 1].max() + pad + step, step)
    use = np.isin(fabric[S.REGIME].to_numpy(), COMPLETE_REGIMES)
    P = fabric[[S.PXX, S.PXY, S.PYY]].to_numpy(float)[use]
    norm = np.sqrt(P[:, 0]**2 + 2 * P[:, 1]**2 + P[:, 2]**2)
    vals = np.column_stack([P, norm, np.ones(len(P))])
    fx = (xy[use, 0] - x[0]) / step
    fy = (xy[use, 1] - y[0]) / step
    grid = _splat((len(y), len(x)), fx, fy, vals)
    s_cells = sigma / step
    # truncate * sigma need not exceed the grid: beyond it the kernel only sees zeros.
    trunc = min(4.0, (max(grid.shape[1:]) + 1) / s_cells)
    sm = np.stack([ndimage.gaussian_filter(g, s_cells, mode="constant", truncate=trunc)
                   for g in grid])
    wsum = sm[4] * 2 * np.pi * s_cells**2  # grains' weight, 1 for a grain at the point
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sm[:3] / sm[4]
        top = np.sqrt(sm[0]**2 + 2 * sm[1]**2 + sm[2]**2)
        coh = np.where(sm[3] > 0, top / sm[3], 0.0)
    empty = wsum < min_weight
    mean[:, empty] = np.nan
    coh = np.clip(coh, 0.0, 1.0)
    return {"x": x, "y": y, "pxx": mean[0], "pxy": mean[1], "pyy": mean[2],
            "coherence": coh, "weight": wsum, "sigma": sigma, "step": step}


def sample_field(field: dict, xq, yq) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear samples of a smoothed field at points (px): pxx, pxy, pyy, coherence.

    Points outside the grid or where the field is undefined give NaN.
    """
    xq, yq = np.broadcast_arrays(np.asarray(xq, float), np.asarray(yq, float))
    cx = (xq - field["x"][0]) / field["step"]
    cy = (yq - field["y"][0]) / field["step"]
    coords = np.stack([cy.ravel(), cx.ravel()])
    out = []
    for k in ("pxx", "pxy", "pyy", "coherence"):
        v = ndimage.map_coordinates(field[k], coords, order=1, mode="constant", cval=np.nan)
        out.append(v.reshape(xq.shape))
    return tuple(out)
