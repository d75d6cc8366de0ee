"""Contact forces fitted to a disk's fringe pattern, and the evidence each contact adds.

Why. A contact below ~0.01 N lifts the fringe image at its contact point only to second
order in its force where the disk is otherwise unloaded (``I = sin^2(pi N)``, ``N`` ~ 0),
so the spot statistic of :mod:`photoelastic.contacts` cannot see it through 20 % noise.
But in a disk loaded at its other contacts the fringe order ``N_0`` is not zero, and the
faint contact's stress adds to it linearly (Flamant superposition): the image changes to
*first* order, ``dI = pi sin(2 pi N_0) dN``, over the whole region where its 1/rho field
reaches. A fit of every candidate's force to the whole disk collects that signal.

Model (the project's THEORY.md, section 3: ``../shared/THEORY.md``). Inside a disk of radius R,
loaded at candidate contact k (polar
angle ``a_k``) by a normal force ``n_k >= 0`` (pressing in) and a tangential force ``t_k``
with ``|t_k| <= mu n_k`` (Coulomb), the principal-stress difference ``sd(x)`` is the
Flamant superposition (the isotropic rim correction changes no difference of principal
stresses), and

    I(x) = offset + gain * (G * sin^2(pi sd))(x),

with ``G`` the Gaussian PSF (``blur`` px) and the 1/rho singularity capped at ``cap`` px.
Forces are in **fringe-px**, ``q = F px_per_m / f_sigma`` (the force whose Flamant field has
fringe order ``2 q / (pi rho)`` at ``rho`` px): the image alone fixes q, not F. ``offset``
and ``gain`` are fitted per disk (any sign: dark and bright field alike, and any gain and
offset of the image). Pixels within ``rim`` px of the detected edge are left out.

Evidence of contact k: the fit with ``q_k`` free against the fit with ``q_k = 0``,

    evidence = (RSS_0 - RSS_1) / s^2,   s^2 = RSS_1 / (pixels - parameters),

a nested likelihood-ratio statistic (the free fit starts from the held-out optimum, so both
costs come from one basin) in units of the disk's own residual variance, divided by the
residuals' correlation factor (so a disk the model fits badly, a real frame's optics, gives
weaker evidence, not stronger). It is scale-free like the spot contrast. Without force it
stayed at 0.0-0.8 in the tests' 10 noise draws; :mod:`photoelastic.contacts` takes a contact
as valid above ``FIT_THRESHOLD`` (9, "3 sigma") on each of its disks.

Fitting: Levenberg-Marquardt on all fitted disks at once (numpy batches of equal patch
size), started from the best of a grid of equal loads on the contacts the spot statistic
already confirmed, then from random perturbations of it (``rng``). The sin^2 model has
local minima; a disk caught in a worse one has a larger ``s^2`` and gives weaker evidence.
Speed (docs/contacts.md): 80-130 ms per fitted disk on one core.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from photoelastic.contacts.forcemodel import _basis, _Batch, _correlation, _patch_noise, _patches

log = logging.getLogger(__name__)

#: evidence above which a candidate counts as a contact (on each of its disks)
FIT_THRESHOLD = 9.0
#: largest fitted normal force (fringe-px) of a contact the fit may add: the accepted faint
#: contacts of the jammed benchmark scenes fit at 0.3-1.2, and a contact above ~2 lights its
#: spot above the first validation level, so a larger force on a dark spot is the model's
#: mismatch, not a contact
FIT_MAX_FORCE = 2.0
#: Coulomb bound of the fitted tangential forces, |t| <= FIT_MU n (loose: real disks ~0.3-1)
FIT_MU = 1.0
#: px left out inside each detected rim (the blur and anti-aliasing of the edge)
FIT_RIM = 2.0
#: largest radius fitted at full resolution, px: larger disks are fitted on an image
#: block-averaged by ceil(r / FIT_RADIUS)
FIT_RADIUS = 32.0
#: elements of one numpy batch (entries x pixels x parameters): ~16 MB in float32
_BATCH = 1 << 22
#: equal-load starting scales, fringe-px of the working (block-averaged) image: a geometric
#: ladder for light loads, then (:func:`_start_scales`) steps of ``_N_STEP`` fringe at the
#: disk's centre (the diametric equivalent N = 4 q / (pi r)) up to the densest fringes the
#: working image resolves (``_N_SPACING`` px apart over the radius, at most ``_N_MAX``). The
#: ladder alone stopped at 40 fringe-px, 1.8 fringes at the centre of a 28 px disk: a
#: diametric load of 2.3 fringes came out at a third of its value, balanced and unflagged
#: (tests/forces/test_single_disk_roundtrip.py)
_SCALES = np.geomspace(0.5, 40.0, 12)
_N_STEP, _N_SPACING, _N_MAX = 0.25, 3.0, 12.0
#: residual variance floor (patches have unit spread, _patches): an exactly fitted,
#: noiseless patch gives zero evidence, not 0 / 0
_VAR_FLOOR = 1e-12
@dataclass
class DiskFits:
    """Result of :func:`fit_disks` for D disks with up to K candidate contacts each.

    Attributes
    ----------
    forces : (D, K, 2) fitted (normal, tangential) force per contact, fringe-px; NaN rows
        pad disks with fewer than K contacts, and disks that were not fitted.
    evidence : (D, K) evidence of each tested contact (NaN: not tested).
    rss : (D,) residual sum of squares of the full fit, in units of the patch's spread
        squared (each patch is normalised to zero mean and unit spread).
    pixels : (D,) number of pixels fitted (of the block-averaged image for disks larger
        than ``FIT_RADIUS``).
    correlation : (D,) residual correlation factor of the full fit, >= 1: the pixels per
        independent residual, ``(1 + rho_x)(1 + rho_y) / ((1 - rho_x)(1 - rho_y))`` from
        the residuals' lag-1 autocorrelations (1 for white residuals; the evidence is
        divided by it).
    errors : (D, K, 2) standard errors of ``forces``, fringe-px: the Gauss-Newton
        covariance at the optimum, residual variance x correlation factor x H^-1 (local:
        it does not see a fit caught in another minimum of the sin^2 model).
    misfit : (D,) residual variance of the fit over the patch's pixel-noise variance
        (:func:`_patch_noise`): ~1 where the model explains the disk to the noise; a fit
        caught in another minimum of the sin^2 model leaves tens (single disks: 1.1-1.8
        right, 41-54 wrong; tests/forces/test_single_disk_roundtrip.py).
    """

    forces: np.ndarray
    evidence: np.ndarray
    rss: np.ndarray
    pixels: np.ndarray
    correlation: np.ndarray
    errors: np.ndarray | None = None
    misfit: np.ndarray | None = None


def fit_disks(image: np.ndarray, x, y, r, angles, test, *, known=None, blur: float = 1.0,
              cap: float = 1.5, mu: float = FIT_MU, rim: float = FIT_RIM, restarts: int = 2,
              iters: int = 12, radius: float = FIT_RADIUS, rng=None,
              start=None, balanced: bool = False) -> DiskFits:
    """Fit the contact forces of D disks to their fringe pattern; test chosen contacts.

    Parameters
    ----------
    image : (H, W) fringe image (any dtype, gain and offset; either polarity).
    x, y, r : (D,) disk centres and radii, px.
    angles : (D, K) polar angle (rad, x right, y down) of each disk's candidate contact
        points, NaN-padded.
    test : (D, K) bool, contacts whose evidence is wanted.
    known : (D, K) bool or None, contacts already believed loaded (they carry the load of
        the starting guesses; default all candidates).
    blur : Gaussian PSF sigma of the model, px.
    cap : length capping the 1/rho singularity (contact width), px.
    mu : Coulomb bound |t| <= mu n of the fitted tangential forces.
    rim : px left out inside each detected rim.
    restarts : random restarts of the fit after the best starting scale.
    iters : Levenberg-Marquardt iterations per stage (twice that for the fit with a
        tested force held at zero).
    radius : px; disks larger than this are fitted on the image block-averaged by
        ceil(r / radius) (default ``FIT_RADIUS``). Smaller is faster and loses evidence:
        14 fits 20-28 px disks at half resolution, ~4.6x faster (docs/contacts.md).
    rng : seed or Generator of the restarts.
    balanced : start the ladder of load scales from equal loads on the known contacts made
        to balance the disk in force and torque (the least change, tangential forces
        weighted ``_FT_WEIGHT`` times, :func:`_balanced_shape`) rather than from equal
        normal loads (the forces stage; the contact validation keeps equal loads, with
        which its thresholds were measured).
    start : (D, K, 2) starting (normal, tangential) forces, fringe-px of the image, or None:
        a disk's fit from it replaces the blind one (equal-load grid and restarts) where
        it reaches a lower cost.

    Returns
    -------
    DiskFits (forces in fringe-px; evidence in residual-variance units).
    """
    if not (np.isfinite(radius) and float(radius) >= 4.0):
        raise ValueError(f"radius: expected a finite number of px >= 4, got {radius!r}")
    img = np.asarray(image, dtype=np.float32)
    x, y, r = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, y, r))
    ang = np.asarray(angles, dtype=np.float64)
    d = len(x)
    if ang.ndim != 2 or ang.shape[0] != d:
        raise ValueError(f"angles must be (D, K) with D = {d}, got shape {ang.shape}")
    k = ang.shape[1]
    test = np.asarray(test, dtype=bool) & np.isfinite(ang)
    known = np.isfinite(ang) if known is None else (np.asarray(known, bool) & np.isfinite(ang))
    # a disk with no known contact starts from equal loads on all its candidates (at zero
    # load the model's Jacobian vanishes and the fit could not move)
    none = ~known.any(1)
    known[none] = np.isfinite(ang[none])
    g = np.random.default_rng(rng)
    if start is not None:
        start = np.asarray(start, dtype=np.float64)
        if start.shape != (d, k, 2):
            raise ValueError(f"start must be (D, K, 2) = ({d}, {k}, 2), got {start.shape}")
    forces = np.full((d, k, 2), np.nan)
    evidence = np.full((d, k), np.nan)
    rss = np.full(d, np.nan)
    pixels = np.zeros(d)
    corr = np.full(d, np.nan)
    errors = np.full((d, k, 2), np.nan)
    misfit = np.full(d, np.nan)
    if d == 0 or k == 0:
        return DiskFits(forces, evidence, rss, pixels, corr, errors, misfit)
    # large disks are fitted on a block-averaged image (FIT_RADIUS px per radius at most):
    # the fringes a fit needs are resolved there, and the cost falls with the pixel count
    factor = np.maximum(1, np.ceil(r / float(radius))).astype(int)
    im: np.ndarray  # the image itself, or its block average from cv2.resize
    for f in np.unique(factor):
        on = np.flatnonzero(factor == f)
        if f == 1:
            im, xs, ys, rs, bl, cp, rm = img, x, y, r, blur, cap, rim
        else:
            hh, ww = (img.shape[0] // f) * f, (img.shape[1] // f) * f
            im = cv2.resize(img[:hh, :ww], (ww // f, hh // f), interpolation=cv2.INTER_AREA)
            # pixel-centre convention: block i covers pixels f i .. f i + f - 1
            xs, ys, rs = (x - (f - 1) / 2.0) / f, (y - (f - 1) / 2.0) / f, r / f
            # a block average is close to a Gaussian of variance (f^2 - 1) / 12 px^2
            bl = np.sqrt(blur * blur + (f * f - 1) / 12.0) / f
            cp, rm = cap / f, rim / f
        # patch half-side per disk: the disk alone (the model is zero outside it, and the
        # blur's zero border stands for the pixels beyond), up to half a px off-centre;
        # pad rows of at least the blur kernel's half-width below each patch
        half = np.ceil(rs[on] + 0.5).astype(int)
        pad = int(np.ceil(4.0 * max(bl, 0.0))) + 1
        # and batched by their number of contacts: a batch fits as many force slots as its
        # disks have (the padding of a disk with fewer slots than the frame's most would
        # cost as much as a real contact)
        count = np.isfinite(ang[on]).sum(1)
        for h, kc in sorted(set(zip(half.tolist(), count.tolist()))):
            members = on[(half == h) & (count == kc)]
            shape = (2 * int(h) + 1 + pad, 2 * int(h) + 1)
            kg = max(int(kc), 1)
            per = max(1, _BATCH // (shape[0] * shape[1] * 2 * kg))
            for s0 in range(0, len(members), per):
                idx = members[s0:s0 + per]
                # each disk's finite slots first, the group's kg of them
                slots = np.argsort(~np.isfinite(ang[idx]), axis=1, kind="stable")[:, :kg]
                out = _Outputs.empty(len(idx), kg)
                _fit_group(im, xs[idx], ys[idx], rs[idx], _take(ang, idx, slots),
                           _take(test, idx, slots), _take(known, idx, slots), shape, out,
                           blur=bl, cap=cp, mu=mu, rim=rm, restarts=restarts, iters=iters, g=g,
                           unit=float(f), balanced=balanced,
                           start=None if start is None else _take(start, idx, slots))
                rows = idx[:, None]
                forces[rows, slots], evidence[rows, slots] = out.forces, out.evidence
                errors[rows, slots] = out.errors
                rss[idx], pixels[idx], corr[idx], misfit[idx] = (out.rss, out.pixels, out.corr,
                                                                 out.misfit)
    return DiskFits(forces, evidence, rss, pixels, corr, errors, misfit)


def _take(a, idx, slots):
    """Rows ``idx`` of a (D, K, ...) array, their columns ``slots`` (len(idx), kg)."""
    return a[idx[:, None], slots]


@dataclass
class _Outputs:
    """One batch's results (the fields of DiskFits, for its disks and slots)."""

    forces: np.ndarray
    evidence: np.ndarray
    errors: np.ndarray
    rss: np.ndarray
    pixels: np.ndarray
    corr: np.ndarray
    misfit: np.ndarray

    @classmethod
    def empty(cls, d, k):
        return cls(np.full((d, k, 2), np.nan), np.full((d, k), np.nan),
                   np.full((d, k, 2), np.nan), np.full(d, np.nan), np.zeros(d),
                   np.full(d, np.nan), np.full(d, np.nan))


#: weight of the tangential forces in the balanced start's least-squares change (a change
#: of ft costs this many times one of fn): the normals alone balance the disk where they can
#: (uneven three-point loads), tangential forces enter where they must (two contacts not
#: diametric: the force along their chord)
_FT_WEIGHT = 10.0


def _balanced_shape(ang, kn):
    """(D, 2K) starting (fn, ft) on the known contacts (mean fn 1 over them): the least
    change of equal normal loads (tangential changes weighted by ``_FT_WEIGHT``) that
    balances the disk in force and torque; equal loads where that pulls a contact or the
    disk has one known contact."""
    a = np.where(np.isfinite(ang), ang, 0.0)
    ux, uy = np.cos(a) * kn, np.sin(a) * kn
    w = 1.0 / _FT_WEIGHT
    # force on the disk -fn u + ft (-uy, ux); torque ~ sum ft; columns (fn, w ft)
    e = np.concatenate([np.stack([-ux, -uy, np.zeros_like(ux)], 1),
                        w * np.stack([-uy, ux, kn], 1)], 2)                    # (D, 3, 2K)
    z0 = np.concatenate([kn, np.zeros_like(kn)], 1)
    m = np.matmul(e, e.transpose(0, 2, 1))
    z = z0 - np.matmul(e.transpose(0, 2, 1),
                       np.matmul(np.linalg.pinv(m), np.matmul(e, z0[:, :, None])))[:, :, 0]
    k = kn.shape[1]
    fn, ft = z[:, :k] * kn, z[:, k:] * w * kn
    n = kn.sum(1)
    # the shape only: the ladder scales it (two contacts keep their chord's direction
    # however little of the equal loads that leaves)
    good = (fn >= -1e-9).all(1) & (fn.sum(1) > 1e-6 * n) & (n >= 2)
    norm = (n / np.maximum(fn.sum(1), 1e-12))[:, None]
    return np.where(good[:, None], np.concatenate([fn * norm, ft * norm], 1), z0)


def _start_scales(r):
    """(D, S) equal-load starting scales (fringe-px) for disks of radius r (D,) working px;
    NaN where a disk's image cannot resolve that many fringes."""
    r = np.asarray(r, np.float64)
    n = np.arange(_N_STEP, _N_MAX + 1e-9, _N_STEP)
    q = np.pi * r[:, None] * n[None, :] / 4.0
    q = np.where(n[None, :] <= np.minimum(_N_MAX, r / _N_SPACING)[:, None], q, np.nan)
    return np.concatenate([np.broadcast_to(_SCALES, (len(r), len(_SCALES))), q], axis=1)


def _fit_group(img, x, y, r, ang, test, known, shape, out, *, blur, cap, mu, rim, restarts,
               iters, g, unit, start=None, balanced=False):
    """Fit one batch of disks (x, y, r: (D,); ang, test, known: (D, K); start: (D, K, 2)
    or None) on patches of ``shape``; results into ``out`` (_Outputs)."""
    k = ang.shape[1]
    h = (shape[1] - 1) // 2
    vals, w_in, w_fit, lx, ly = _patches(img, x, y, r, h, shape[0] - shape[1], rim)
    A, B = _basis(lx, ly, ang, r, cap)
    nd = len(x)
    free = np.concatenate([np.isfinite(ang)] * 2, axis=1)
    # 1. equal loads on the known contacts, on a grid of scales (cost only)
    kn = known.astype(np.float64)
    scales = _start_scales(r)
    batch = _Batch(vals, w_in, w_fit, A, B, blur, shape)
    # the loads' shape: equal loads, or made to balance the disk (the ladder of equal loads
    # missed uneven three-point loads on a 28 px disk by 0.29 of the largest force, and two
    # contacts off the diameter by their chord's tangential force; docs/forces.md)
    sh = _balanced_shape(ang, kn) if balanced else np.concatenate([kn, 0.0 * kn], 1)
    c = np.full(scales.shape, np.inf)
    for j in range(scales.shape[1]):
        col = scales[:, j]
        on = np.isfinite(col)
        if on.any():
            c[:, j] = np.where(on, batch.cost(sh * np.nan_to_num(col)[:, None]), np.inf)
    pick = scales[np.arange(nd), c.argmin(1)]
    best = sh * pick[:, None]
    th, cost = batch.fit(best, free, iters=iters, mu=mu, k=k)
    # 2. random restarts around the best fit
    for _ in range(restarts):
        init = th.copy()
        init[:, :k] = (init[:, :k] + 0.3 * kn) * np.exp(0.5 * g.standard_normal((nd, k)))
        init[:, k:] = 0.0
        t2, c2 = batch.fit(init, free, iters=iters, mu=mu, k=k)
        better = c2 < cost
        th[better], cost[better] = t2[better], c2[better]
    if start is not None:
        # a given start (a previous frame's forces, another estimate): kept where it ends
        # in a lower minimum than the blind one
        st0 = np.nan_to_num(start / unit)
        init = np.concatenate([st0[:, :, 0], st0[:, :, 1]], 1)
        t2, c2 = batch.fit(init, free, iters=iters, mu=mu, k=k)
        better = c2 < cost
        th[better], cost[better] = t2[better], c2[better]
    th, cost = batch.fit(th, free, iters=iters, mu=mu, k=k)
    n_free = free.sum(1)
    npx = w_fit.sum(1)
    # a disk with fewer fitted pixels than a few per parameter is not fitted
    ok = npx >= 4 * (n_free + 2)
    s2 = cost / np.maximum(npx - n_free - 2, 1)
    # forces in fringe-px of the working image; ``unit`` original px per working px
    out.forces[:] = np.where(free[:, :k, None] & ok[:, None, None],
                             np.stack([th[:, :k], th[:, k:]], -1) * unit, np.nan)
    out.rss[:] = np.where(ok, cost, np.nan)
    out.pixels[:] = npx
    noise = _patch_noise(vals, w_fit, shape)
    out.misfit[:] = np.where(ok & (noise > 0), s2 / np.maximum(noise, 1e-30) ** 2, np.nan)
    m, _ = batch.model(th, jac=False)
    f_corr = _correlation(batch.residual(m)[0], w_fit, shape)
    out.corr[:] = np.where(ok, f_corr, np.nan)
    var = np.diagonal(batch.covariance(th, free, s2 * f_corr), axis1=1, axis2=2)
    se = np.sqrt(np.where(var >= 0, var, np.nan)) * unit
    out.errors[:] = np.where(free[:, :k, None] & ok[:, None, None],
                             np.stack([se[:, :k], se[:, k:]], -1), np.nan)
    # 3. each tested contact: the nested likelihood ratio. Refit with its force held at
    # zero (longer: an under-converged restricted fit would inflate the evidence), then
    # free it again from that optimum, so both costs come from the same basin
    dq, kq = np.nonzero(test & ok[:, None])
    if not len(dq):
        return
    per = max(1, _BATCH // (shape[0] * shape[1] * 2 * k))
    for s0 in range(0, len(dq), per):
        d_, k_ = dq[s0:s0 + per], kq[s0:s0 + per]
        e = np.arange(len(d_))
        sub = _Batch(vals[d_], w_in[d_], w_fit[d_], A[d_], B[d_], blur, shape)
        fr = free[d_].copy()
        fr[e, k_] = False
        fr[e, k + k_] = False
        init = th[d_].copy()
        init[~fr] = 0.0
        t0, c0 = sub.fit(init, fr, iters=2 * iters, mu=mu, k=k)
        _, c1 = sub.fit(t0, free[d_], iters=iters, mu=mu, k=k)
        den = np.maximum(s2[d_] * f_corr[d_], _VAR_FLOOR)
        out.evidence[d_, k_] = (c0 - np.minimum(c1, c0)) / den


def model_residuals(image: np.ndarray, x, y, r, angles, forces, *, blur: float = 1.0,
                    cap: float = 1.5, rim: float = FIT_RIM) -> np.ndarray:
    """The fringe image minus the force model of each disk, on the pixels a fit uses.

    Parameters
    ----------
    image : (H, W) fringe image (any dtype, gain and offset; either polarity).
    x, y, r : (D,) disk centres and radii, px.
    angles : (D, K) polar angle (rad, x right, y down) of each disk's force points,
        NaN-padded.
    forces : (D, K, 2) (normal, tangential) force per point, fringe-px of ``image``
        (NaN: no force there).
    blur, cap, rim : the model's PSF sigma, contact half-width and the px left out inside
        each rim, px (as in :func:`fit_disks`).

    Returns
    -------
    (H, W) float32 array in the image's intensity units: ``image - (offset + gain *
    model)`` with offset and gain fitted per disk by least squares given the forces (the
    fit's own profile), on each disk's pixels within ``r - rim`` of its centre; NaN
    elsewhere (off the disks, at non-finite pixels). Every disk is modelled at the
    image's own resolution, including those :func:`fit_disks` fits on a block-averaged
    image (there the residual is slightly above the fit's own).
    """
    img = np.asarray(image, dtype=np.float32)
    x, y, r = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, y, r))
    ang = np.asarray(angles, dtype=np.float64)
    f = np.asarray(forces, dtype=np.float64)
    out = np.full(img.shape, np.nan, np.float32)
    if not len(x) or ang.ndim != 2 or ang.shape[1] == 0:
        return out
    k = ang.shape[1]
    ok = np.isfinite(ang) & np.isfinite(f).all(-1)
    ang = np.where(ok, ang, np.nan)
    th_all = np.concatenate([np.where(ok, f[..., 0], 0.0), np.where(ok, f[..., 1], 0.0)], 1)
    half = np.ceil(r + 0.5).astype(int)
    pad = int(np.ceil(4.0 * max(blur, 0.0))) + 1
    H, W = img.shape
    for h in np.unique(half):
        members = np.flatnonzero(half == h)
        shape = (2 * int(h) + 1 + pad, 2 * int(h) + 1)
        per = max(1, _BATCH // (shape[0] * shape[1] * 2 * k))
        for s0 in range(0, len(members), per):
            idx = members[s0:s0 + per]
            vals, w_in, w_fit, lx, ly = _patches(img, x[idx], y[idx], r[idx], int(h), pad, rim)
            A, B = _basis(lx, ly, ang[idx], r[idx], cap)
            batch = _Batch(vals, w_in, w_fit, A, B, blur, shape)
            m, _ = batch.model(th_all[idx], jac=False)
            res = -batch.residual(m)[0]        # data minus model, in patch units
            # back to the image's units: the patches were scaled to unit spread
            cols = np.rint(lx + x[idx, None]).astype(np.int64)    # the patches' pixels
            rows = np.rint(ly + y[idx, None]).astype(np.int64)
            fit = w_fit > 0
            raw = img[np.clip(rows, 0, H - 1), np.clip(cols, 0, W - 1)]
            n = np.maximum(fit.sum(1), 1)
            mean = np.where(fit, raw, 0.0).sum(1) / n
            spread = np.sqrt((np.where(fit, raw - mean[:, None], 0.0) ** 2).sum(1) / n)
            res = res * np.where(spread > 0, spread, 1.0)[:, None]
            out[rows[fit], cols[fit]] = res[fit].astype(np.float32)
    return out
