"""Each disk's residual image: the fringe image minus the force model of its fitted forces.

Where the model explains a disk its residual is the pixel noise; a fit caught in a wrong
minimum of the ``sin^2`` model, a contact missed, or optics the model does not have
(real frames) leave fringes in it. :func:`residual_image` rebuilds every disk's model from
the forces table (each disk's own estimate of its contacts, ``fn_i, ft_i`` or ``fn_j,
ft_j``) and the fitted load forces (``ForceFit.loads``), with the offset and gain refitted
per disk as the fit profiles them; :func:`residual_picture` colours it for ``residual.png``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import schema as S
from photoelastic.contacts.forcefit import FIT_RIM, model_residuals

#: the picture's colour scale: +-this many robust sigmas of the residual (the median
#: absolute residual / 0.6745 over all disk pixels) saturate at full red / blue
PICTURE_SIGMAS = 4.0


def residual_image(fringe: np.ndarray, disks: pd.DataFrame, forces: pd.DataFrame | None, *,
                   loads: pd.DataFrame | None = None, blur: float = 1.0, cap: float = 1.5,
                   rim: float = FIT_RIM, to_newton: float | None = None) -> np.ndarray:
    """Data minus the fitted force model of every fitted disk, as one image.

    Parameters
    ----------
    fringe : (H, W) the fringe image the forces were fitted to.
    disks : DataFrame id, x, y, r (px).
    forces : the forces table of :func:`photoelastic.forces.contact_forces` (i, j, x, y and
        each disk's own estimates fn_i, ft_i, fn_j, ft_j), or None.
    loads : the fitted load forces (``ForceFit.loads``: disk, x, y, fn, ft) or None: a
        loaded disk modelled without its load shows the load's fringes.
    blur, cap, rim : the fit's PSF sigma, contact half-width and rim margin, px.
    to_newton : N per fringe-px when the tables are in newtons (as given to the fit), or
        None for fringe-px.

    Returns
    -------
    (H, W) float32, in the fringe image's intensity units: on each disk's fitted pixels
    (within ``r - rim`` of its centre) the image minus ``offset + gain * model`` (offset
    and gain refitted per disk, given the forces); **NaN** off the disks, at non-finite
    pixels and on disks with force points but no fitted force (a disk without any force
    point is modelled unloaded: its fringes stay in the residual). Disks the fit works on a
    block-averaged image are modelled at full resolution here.
    """
    img = np.asarray(fringe, dtype=np.float32)
    if disks is None or not len(disks):
        return np.full(img.shape, np.nan, np.float32)
    ids = disks[S.ID].to_numpy(np.int64)
    pos = {int(v): n for n, v in enumerate(ids)}
    xy = disks[[S.X, S.Y]].to_numpy(float)
    unit = 1.0 if to_newton is None else float(to_newton)
    per: list[list[tuple[float, float, float]]] = [[] for _ in ids]

    def add(d: int, px: float, py: float, fn: float, ft: float) -> None:
        p = pos.get(int(d))
        if p is not None:
            per[p].append((float(np.arctan2(py - xy[p, 1], px - xy[p, 0])), fn / unit,
                           ft / unit))

    if forces is not None and len(forces):
        for row in forces[[S.I, S.J, S.X, S.Y, S.FN_I, S.FT_I, S.FN_J, S.FT_J]].itertuples(
                index=False):
            i, j, px, py, fni, fti, fnj, ftj = row
            add(i, px, py, fni, fti)
            if j >= 0:
                add(j, px, py, fnj, ftj)
    if loads is not None and len(loads):
        for d, px, py, fn, ft in zip(loads[S.DISK], loads[S.X], loads[S.Y], loads[S.FN],
                                     loads[S.FT]):
            if np.isfinite(d):
                add(int(d), px, py, fn, ft)
    k = max((len(v) for v in per), default=0)
    ang = np.full((len(ids), max(k, 1)), np.nan)
    f = np.full((len(ids), max(k, 1), 2), np.nan)
    for p, lst in enumerate(per):
        for q, (a, fn, ft) in enumerate(lst):
            ang[p, q], f[p, q] = a, (fn, ft)
    # force points without any fitted force: the disk was not fitted
    fitted = np.isfinite(f).all(-1).any(1) | ~np.isfinite(ang).any(1)
    keep = np.flatnonzero(fitted)
    r = disks[S.R].to_numpy(float)
    return model_residuals(img, xy[keep, 0], xy[keep, 1], r[keep], ang[keep], f[keep],
                           blur=blur, cap=cap, rim=rim)


def residual_picture(residual: np.ndarray, *, sigmas: float = PICTURE_SIGMAS) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a residual image: white at 0, red where the data lies above
    the model, blue below, saturated at ``sigmas`` robust sigmas of the finite residuals;
    black where the residual is NaN (off the disks)."""
    res = np.asarray(residual, dtype=np.float32)
    out = np.zeros(res.shape + (3,), np.uint8)
    ok = np.isfinite(res)
    if not ok.any():
        return out
    scale = float(np.median(np.abs(res[ok]))) / 0.6745 * sigmas
    v = np.clip(res[ok] / scale, -1.0, 1.0) if scale > 0 else np.zeros(int(ok.sum()))
    fade = (255.0 * (1.0 - np.abs(v))).astype(np.uint8)
    full = np.full(fade.shape, 255, np.uint8)
    out[ok] = np.column_stack([np.where(v > 0, full, fade), fade,
                               np.where(v < 0, full, fade)])
    return out
