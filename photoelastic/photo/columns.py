"""The photoelastic columns of the disk and contact tables: G^2, force proxy and saturation."""

from __future__ import annotations

import numpy as np

from photoelastic import schema
from photoelastic.photo.disks import _wavenumber, disk_g2, noise_sigma
from photoelastic.photo.g2 import noise_g2, probe_g2


def _pick_calibration(calibration, r: np.ndarray):
    """Index into a list of calibrations: the one whose radius is nearest each disk's."""
    cals = list(calibration) if isinstance(calibration, (list, tuple)) else [calibration]
    radii = np.array([c.radius_px for c in cals], dtype=np.float64)
    which = np.argmin(np.abs(np.log(np.maximum(r[:, None], 1e-9) / radii[None, :])), axis=1)
    return cals, which


def disk_columns(disks, g2: np.ndarray, *, rim: float = 0.1, calibration=None,
                 fringe: np.ndarray | None = None, method: str = "curve", i0: float = 1.0,
                 noise: float | None = 0.0, stencil: str = "central4", smooth: float = 0.0):
    """Copy of ``disks`` with the columns g2, and force and saturated when calibrated.

    Parameters
    ----------
    disks : DataFrame with id, x, y, r (px).
    g2 : (H, W) G^2 map.
    rim : rim fraction for :func:`disk_g2`.
    calibration : a ``calibration.Calibration``, a list of them (one per radius class:
        each disk uses the one with the nearest radius), or None (no force columns).
    fringe : optional (H, W) fringe image: with it the fringe wavenumber
        (:func:`disk_wavenumber`, noise estimated from the image) also flags saturated
        disks, independently of ``i0`` (see ``Calibration.saturated``).
    method : force method of ``Calibration.force`` ("curve" or "linear").
    i0 : fringe intensity of the polariscope, I = i0 sin^2(...) (1 for images scaled so a
        full fringe reaches 1; a dim camera frame has i0 < 1). G^2 is divided by i0^2
        before the calibration is applied; the g2 column keeps the measured value.
    noise : white-noise std of the fringe image; its G^2 (``NOISE_G2``: 3 s^2 / 8 for
        "central4", 3 s^2 / 16 for "sobel") is removed before the calibration (it biases light loads
        up). None: estimated from ``fringe`` with :func:`noise_sigma`.
    stencil, smooth : the stencil and pre-smoothing (px) ``g2`` was made with (for the
        noise term and the wavenumber; :func:`photoelastic.photo.g2.g2_map`).

    Returns
    -------
    DataFrame: the input columns plus g2 (intensity^2/px^2), force (N when the
    calibration has ``units == "N"``, else G^2 units) and saturated (bool).
    """
    out = disks.copy()
    v = disk_g2(g2, disks, rim=rim)
    out[schema.G2] = v
    if calibration is None:
        return out
    if not i0 > 0:
        raise ValueError(f"disk_columns: i0 must be positive, got {i0}")
    r = np.asarray(disks[schema.R], dtype=np.float64)
    if noise is None and fringe is None:
        raise ValueError("disk_columns: noise=None (estimate) needs the fringe image")
    wave = None
    if fringe is not None:
        img = np.asarray(fringe, dtype=np.float32)
        # one noise estimate serves the wavenumber and (noise=None) the G^2 floor
        s_img = noise_sigma(img)
        wave = _wavenumber(img, disks, rim=rim, g2_mean=v, stencil=stencil, noise=s_img,
                           smooth=smooth)
        if noise is None:
            noise = s_img
    assert noise is not None  # noise=None without a fringe image was rejected above
    floor = noise_g2(stencil, smooth) * float(noise) ** 2
    v = np.maximum(v - floor, 0.0) / (i0 * i0)
    cals, which = _pick_calibration(calibration, r)
    force = np.full(len(out), np.nan)
    sat = np.zeros(len(out), dtype=bool)
    for n, cal in enumerate(cals):
        m = which == n
        if m.any():
            force[m] = cal.force(v[m], method=method)
            sat[m] = cal.saturated(v[m], wavenumber=None if wave is None else wave[m])
    out[schema.FORCE] = force
    out[schema.SATURATED] = sat
    return out


def _finite_mean(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise mean of the finite values of a and b (NaN where neither is)."""
    both = np.column_stack([a, b])
    fin = np.isfinite(both)
    tot = np.where(fin, both, 0.0).sum(axis=1)
    cnt = fin.sum(axis=1)
    return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)


def contact_columns(contacts, disks, g2: np.ndarray, *, probe: float = 0.2):
    """Copy of ``contacts`` with g2 per contact, and force split from the disk forces.

    Contact G^2 follows ``contacts.find_contacts``: a :func:`contact_g2` probe of radius
    ``probe`` times the smaller radius of the pair (the disk's radius for a wall
    contact) just inside each disk at the contact point, and the smaller of the two
    probe values. When ``disks`` has a force column (see :func:`disk_columns`), each
    disk's equivalent diametric load F is split over its contacts as
    ``2 F w_k / sum(w)``, with w_k the disk's own probe G^2 at contact k (a diametric
    disk gives F to each of its two contacts); a contact's force is the mean of its
    disks' shares (equal shares ``2 F / n`` when all of a disk's probes read zero, e.g. a
    clipped frame). This is a magnitude estimate, not a vector force; it is NaN only where
    the disk forces are.

    Parameters
    ----------
    contacts : DataFrame i, j, x, y, kind (px; wall rows have j < 0).
    disks : DataFrame id, x, y, r (+ force).
    g2 : (H, W) G^2 map.
    probe : probe radius as a fraction of the smaller radius (0 < probe < 0.5).

    Returns
    -------
    DataFrame: the input columns plus g2 (intensity^2/px^2) and, when available, force.
    """
    out = contacts.copy()
    n = len(out)
    if n == 0:
        out[schema.G2] = np.zeros(0)
        if schema.FORCE in disks.columns:
            out[schema.FORCE] = np.zeros(0)
        return out
    d = disks.set_index(schema.ID)
    i = np.asarray(out[schema.I], dtype=np.int64)
    j = np.asarray(out[schema.J], dtype=np.int64)
    missing = np.setdiff1d(np.concatenate([i, j[j >= 0]]), d.index.to_numpy())
    if len(missing):
        raise ValueError(f"contact_columns: contacts name disks the disks table does not "
                         f"hold (ids {missing[:5].tolist()}{' ...' if len(missing) > 5 else ''})")
    xc = np.asarray(out[schema.X], dtype=np.float64)
    yc = np.asarray(out[schema.Y], dtype=np.float64)
    is_disk = j >= 0
    ri = d.loc[i, schema.R].to_numpy(float)
    rj = np.where(is_disk, d.reindex(np.where(is_disk, j, i))[schema.R].to_numpy(float), ri)
    if not 0.0 < probe < 0.5:
        raise ValueError(f"contact_columns: probe must be in (0, 0.5) radii, got {probe}")
    pr = probe * np.minimum(ri, rj)
    gi = np.full(n, np.nan)
    gj = np.full(n, np.nan)
    xi_, yi_ = d.loc[i, schema.X].to_numpy(float), d.loc[i, schema.Y].to_numpy(float)
    jj = np.where(is_disk, j, i)
    xj_, yj_ = d.loc[jj, schema.X].to_numpy(float), d.loc[jj, schema.Y].to_numpy(float)
    gi[:] = probe_g2(g2, xi_, yi_, xc, yc, pr)
    gj[is_disk] = probe_g2(g2, xj_[is_disk], yj_[is_disk], xc[is_disk], yc[is_disk],
                           pr[is_disk])
    out[schema.G2] = np.where(is_disk, np.fmin(gi, gj), gi)
    if schema.FORCE in disks.columns:
        ends = np.concatenate([i, j[is_disk]])
        w = np.concatenate([gi, gj[is_disk]])
        w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
        uniq, inv = np.unique(ends, return_inverse=True)
        tot = np.bincount(inv, w, minlength=uniq.size)
        cnt = np.bincount(inv, minlength=uniq.size)
        fdisk = d.loc[uniq, schema.FORCE].to_numpy(float)
        # a disk whose probes all read G^2 = 0 (flat: unloaded or clipped) carries no
        # information on the split: equal shares, the limit of equal weights
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(tot[inv] > 0, 2.0 * fdisk[inv] * w / tot[inv],
                             2.0 * fdisk[inv] / cnt[inv])
        si = share[:n]
        sj = np.full(n, np.nan)
        sj[is_disk] = share[n:]
        out[schema.FORCE] = _finite_mean(si, np.where(is_disk, sj, si))
    return out
