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
#: channels per OpenCV call (OpenCV 5 accepts at most 128)
_CHANNELS = 128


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


def _basis(lx, ly, ang, r, cap):
    """Sxx - syy and 2 sxy per unit normal and tangential force of each contact.

    lx, ly: (D, P) pixel offsets from the centres, px; ang: (D, K) contact angles, rad
    (NaN: padding); r: (D,) radii. Returns (D, P, 2K) float32 arrays A, B (columns
    0..K-1 normal, K..2K-1 tangential; zero for padding).
    """
    d, p = lx.shape
    k = ang.shape[1]
    A = np.zeros((d, p, 2 * k), np.float32)
    B = np.zeros((d, p, 2 * k), np.float32)
    pad = ~np.isfinite(ang)
    angs = np.where(pad, 0.0, ang)
    for q in range(k):
        ux = np.cos(angs[:, q])[:, None]
        uy = np.sin(angs[:, q])[:, None]
        dx = lx - r[:, None] * ux
        dy = ly - r[:, None] * uy
        rho2 = dx * dx + dy * dy + 1e-12
        # Flamant: s = -(2/pi) (F.d) d d / (rho^3 sqrt(rho^2 + cap^2)); F = -n u + t (-uy, ux)
        base = (-2.0 / np.pi) / (rho2 * np.sqrt(rho2 * (rho2 + cap * cap)))
        base[pad[:, q]] = 0.0
        dd = dx * dx - dy * dy
        dxy = 2.0 * dx * dy
        for col, (fx, fy) in ((q, (-ux, -uy)), (k + q, (-uy, ux))):
            w = base * (fx * dx + fy * dy)
            A[:, :, col] = w * dd
            B[:, :, col] = w * dxy
    return A, B


def _project(th, k, mu):
    """Clip (n, t) of every contact onto Coulomb's cone n >= 0, |t| <= mu n."""
    n = th[:, :k]
    t = th[:, k:]
    inside = np.abs(t) <= mu * n
    polar = mu * np.abs(t) <= -n
    s = (n + mu * np.abs(t)) / (1.0 + mu * mu)
    n2 = np.where(inside, n, np.where(polar, 0.0, s))
    t2 = np.where(inside, t, np.where(polar, 0.0, mu * s * np.sign(t)))
    return np.concatenate([n2, t2], axis=1)


class _Batch:
    """Disk patches of one size, fitted together."""

    def __init__(self, y, w_in, w_fit, A, B, blur):
        self.y, self.w_in, self.w_fit = y, w_in, w_fit   # (D, P)
        self.A, self.B = A, B                            # (D, P, p)
        self.side = int(round(np.sqrt(y.shape[1])))
        self.blur = float(blur)
        self.n = w_fit.sum(axis=1)

    def _blur(self, cols):
        """(D, P, C) -> the same blurred over each disk's S x S patch (zero outside)."""
        if self.blur <= 0:
            return cols
        d, p, c = cols.shape
        s = self.side
        img = np.ascontiguousarray(cols.reshape(d, s, s, c).transpose(1, 2, 0, 3)
                                   .reshape(s, s, d * c))
        out = np.empty_like(img)
        for a in range(0, d * c, _CHANNELS):
            b = min(a + _CHANNELS, d * c)
            out[:, :, a:b] = cv2.GaussianBlur(np.ascontiguousarray(img[:, :, a:b]), (0, 0),
                                              self.blur,
                                              borderType=cv2.BORDER_CONSTANT
                                              ).reshape(s, s, b - a)
        return out.reshape(s, s, d, c).transpose(2, 0, 1, 3).reshape(d, p, c)

    def model(self, th, jac):
        """Blurred sin^2 model (D, P) and, with ``jac``, its Jacobian (D, P, p)."""
        th32 = th.astype(np.float32)[:, :, None]
        a = np.matmul(self.A, th32)[:, :, 0]
        b = np.matmul(self.B, th32)[:, :, 0]
        sd = np.sqrt(a * a + b * b) + np.float32(1e-6)
        s2 = np.sin(np.float32(np.pi) * sd) ** 2 * self.w_in
        if not jac:
            return self._blur(s2[:, :, None])[:, :, 0], None
        g = np.float32(np.pi) * np.sin(np.float32(2 * np.pi) * sd) / sd * self.w_in
        cols = np.empty(self.A.shape[:2] + (self.A.shape[2] + 1,), np.float32)
        cols[:, :, 0] = s2
        np.multiply((g * a)[:, :, None], self.A, out=cols[:, :, 1:])
        cols[:, :, 1:] += (g * b)[:, :, None] * self.B
        out = self._blur(cols)
        return out[:, :, 0], out[:, :, 1:]

    def residual(self, m):
        """Offset and gain profiled out per disk: residuals (D, P), gain (D,), the centred
        model mc (D, P) and its sum of squares var (D,)."""
        w = self.w_fit
        n = np.maximum(self.n, 1.0)
        mm = (w * m).sum(1) / n
        my = (w * self.y).sum(1) / n
        mc = (m - mm[:, None]) * w
        var = (mc * mc).sum(1)
        cov = (mc * (self.y - my[:, None])).sum(1)
        gain = np.where(var > 1e-12, cov / np.maximum(var, 1e-12), 0.0)
        res = w * (my[:, None] + gain[:, None] * (m - mm[:, None]) - self.y)
        return res, gain, mc, var

    def cost(self, th):
        m, _ = self.model(th, jac=False)
        res = self.residual(m)[0]
        return (res * res).sum(1)

    def _normal_equations(self, J, res, gain, mc, var):
        """Gauss-Newton Hessian (D, p, p) and gradient (D, p) of the cost (halved)."""
        # variable projection: the Jacobian of the residual with offset and gain
        # re-fitted is gain x (J minus its projection on 1 and m), inside the mask;
        # the residual is orthogonal to both, so the gradient needs no projection.
        # With the 0/1 mask W, Jc = W (J - 1 Jm^T) gives Jc^T Jc = (WJ)^T (WJ) - n Jm Jm^T,
        # and mc and res are masked and sum to 0, so Jc^T mc = J^T mc, Jc^T res = J^T res:
        # no centred copy of J (the strided mean and the copy were 2/3 of the time)
        n = np.maximum(self.n, 1.0)
        Jw = J * self.w_fit[:, :, None]
        JwT = Jw.transpose(0, 2, 1)
        Jm = np.matmul(self.w_fit[:, None, :], J)[:, 0, :].astype(np.float64) / n[:, None]
        H0 = np.matmul(JwT, Jw).astype(np.float64) - n[:, None, None] * (
            Jm[:, :, None] * Jm[:, None, :])
        v = np.matmul(JwT, mc[:, :, None].astype(np.float32))[:, :, 0].astype(np.float64)
        gain2 = (gain * gain)[:, None, None]
        H = gain2 * (H0 - v[:, :, None] * v[:, None, :] / np.maximum(var, 1e-12)[:, None, None])
        g = gain[:, None] * np.matmul(JwT, res[:, :, None].astype(np.float32))[:, :, 0]
        return H, g

    def covariance(self, th, free, s2):
        """(D, p, p) parameter covariance s2 H^-1 on the ``free`` parameters (NaN where
        H is singular), the Gauss-Newton estimate at the optimum ``th``."""
        m, J = self.model(th, jac=True)
        res, gain, mc, var = self.residual(m)
        H, _ = self._normal_equations(J, res, gain, mc, var)
        fm = free.astype(np.float64)
        H = H * fm[:, :, None] * fm[:, None, :] + (1.0 - fm)[:, :, None] * np.eye(H.shape[1])
        cov = np.full(H.shape, np.nan)
        for q in range(len(H)):
            try:
                cov[q] = np.linalg.inv(H[q]) * s2[q]
            except np.linalg.LinAlgError:
                continue
        cov *= fm[:, :, None] * fm[:, None, :]
        return cov

    def fit(self, th, free, *, iters, mu, k):
        """Levenberg-Marquardt from ``th`` (D, p) on the ``free`` (D, p) parameters."""
        th = _project(th.astype(np.float64), k, mu)
        lam = np.full(len(th), 1e-2)
        m, J = self.model(th, jac=True)
        res, gain, mc, var = self.residual(m)
        cost = (res * res).sum(1)
        fmask = free.astype(np.float64)
        for _ in range(iters):
            H, g = self._normal_equations(J, res, gain, mc, var)
            H *= fmask[:, :, None] * fmask[:, None, :]
            g = g * fmask
            diag = np.diagonal(H, axis1=1, axis2=2)
            top = np.maximum(diag.max(1, keepdims=True), 1e-30)
            reg = H + (lam[:, None] * diag + 1e-9 * top + (1.0 - fmask))[:, :, None] \
                * np.eye(H.shape[1])
            step = -np.linalg.solve(reg, g[:, :, None])[:, :, 0] * fmask
            new = _project(th + step, k, mu)
            c_new = self.cost(new)
            ok = c_new < cost
            th = np.where(ok[:, None], new, th)
            lam = np.where(ok, np.maximum(lam / 3.0, 1e-7), lam * 4.0)
            if not ok.any() and (lam > 1e6).all():
                break
            m, J = self.model(th, jac=True)
            res, gain, mc, var = self.residual(m)
            cost = (res * res).sum(1)
        return th, cost


def _patches(img, x, y, r, side, rim):
    """(D, P) patch pixels, inside and fitted masks, and pixel offsets of D disks."""
    h = side // 2
    oy, ox = np.mgrid[-h:h + 1, -h:h + 1]
    ic = np.rint(x).astype(np.int64)
    ir = np.rint(y).astype(np.int64)
    cols = ic[:, None] + ox.reshape(-1)[None, :]
    rows = ir[:, None] + oy.reshape(-1)[None, :]
    H, W = img.shape
    inframe = (cols >= 0) & (cols < W) & (rows >= 0) & (rows < H)
    vals = img[np.clip(rows, 0, H - 1), np.clip(cols, 0, W - 1)].astype(np.float32)
    lx = (cols - x[:, None]).astype(np.float32)
    ly = (rows - y[:, None]).astype(np.float32)
    dist = np.hypot(lx, ly)
    w_in = (dist <= r[:, None] - 0.5).astype(np.float32)
    fit = (dist <= r[:, None] - rim) & inframe & np.isfinite(vals)
    vals = np.where(fit, vals, 0.0)
    # each patch to zero mean and unit spread over its fitted pixels: the fit is affine-
    # invariant in exact arithmetic, and this keeps its round-off floors relative and
    # float32 far from overflow whatever the image's scale
    n = np.maximum(fit.sum(1), 1)
    mean = vals.sum(1) / n
    spread = np.sqrt((((vals - mean[:, None]) * fit) ** 2).sum(1) / n)
    vals = np.where(fit, (vals - mean[:, None]) / np.where(spread > 0, spread, 1.0)[:, None], 0.0)
    return vals.astype(np.float32), w_in, fit.astype(np.float32), lx, ly


def fit_disks(image: np.ndarray, x, y, r, angles, test, *, known=None, blur: float = 1.0,
              cap: float = 1.5, mu: float = FIT_MU, rim: float = FIT_RIM, restarts: int = 2,
              iters: int = 12, radius: float = FIT_RADIUS, rng=None,
              start=None) -> DiskFits:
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
        # patch half-side per disk, rounded up to a multiple of 8 to keep the batches few
        half = (np.ceil(np.ceil(rs[on] + 3.0 * max(bl, 0.5) + 1.0) / 8.0) * 8).astype(int)
        for h in np.unique(half):
            members = on[half == h]
            side = 2 * int(h) + 1
            per = max(1, _BATCH // (side * side * 2 * k))
            for s0 in range(0, len(members), per):
                idx = members[s0:s0 + per]
                _fit_group(im, idx, xs, ys, rs, ang, test, known, side, forces, evidence, rss,
                           pixels, corr, blur=bl, cap=cp, mu=mu, rim=rm, restarts=restarts,
                           iters=iters, g=g, unit=float(f), errors=errors, start=start,
                           misfit=misfit)
    return DiskFits(forces, evidence, rss, pixels, corr, errors, misfit)


def _correlation(res, w, side):
    """Residual correlation factor (DiskFits.correlation) of (D, P) masked residuals."""
    d = len(res)
    r = res.reshape(d, side, side)
    m = w.reshape(d, side, side) > 0
    rhos = []
    for ax in (1, 2):
        a = np.take(r, np.arange(side - 1), axis=ax)
        b = np.take(r, np.arange(1, side), axis=ax)
        both = np.take(m, np.arange(side - 1), axis=ax) & np.take(m, np.arange(1, side), axis=ax)
        num = (a * b * both).sum((1, 2))
        den = np.sqrt((a * a * both).sum((1, 2)) * (b * b * both).sum((1, 2)))
        rhos.append(np.clip(np.where(den > 0, num / np.maximum(den, 1e-30), 0.0), 0.0, 0.95))
    rx, ry = rhos
    return (1 + rx) * (1 + ry) / ((1 - rx) * (1 - ry))


def _patch_noise(vals, w, side):
    """(D,) pixel-noise std of (D, P) patches inside their masks ``w``: the median absolute
    response to the 3x3 kernel [[1,-2,1],[-2,4,-2],[1,-2,1]] (std 6 s for white noise of std
    s; it cancels locally linear signal, and fringes raise it only through the median) over
    the pixels whose 3x3 neighbourhood is all in the mask, / (0.6745 * 6)."""
    d = len(vals)
    v = vals.reshape(d, side, side).astype(np.float32)
    m = np.asarray(w).reshape(d, side, side) > 0
    lap = (v[:, :-2, :-2] - 2 * v[:, :-2, 1:-1] + v[:, :-2, 2:]
           - 2 * v[:, 1:-1, :-2] + 4 * v[:, 1:-1, 1:-1] - 2 * v[:, 1:-1, 2:]
           + v[:, 2:, :-2] - 2 * v[:, 2:, 1:-1] + v[:, 2:, 2:])
    inner = m[:, 1:-1, 1:-1].copy()
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            inner &= m[:, dy:dy + side - 2, dx:dx + side - 2]
    out = np.full(d, np.nan)
    for q in range(d):
        a = np.abs(lap[q][inner[q]])
        if a.size >= 16:
            out[q] = float(np.median(a)) / (0.6745 * 6.0)
    return out


def _start_scales(r):
    """(D, S) equal-load starting scales (fringe-px) for disks of radius r (D,) working px;
    NaN where a disk's image cannot resolve that many fringes."""
    r = np.asarray(r, np.float64)
    n = np.arange(_N_STEP, _N_MAX + 1e-9, _N_STEP)
    q = np.pi * r[:, None] * n[None, :] / 4.0
    q = np.where(n[None, :] <= np.minimum(_N_MAX, r / _N_SPACING)[:, None], q, np.nan)
    return np.concatenate([np.broadcast_to(_SCALES, (len(r), len(_SCALES))), q], axis=1)


def _fit_group(img, idx, x, y, r, ang, test, known, side, forces, evidence, rss, pixels, corr, *,
               blur, cap, mu, rim, restarts, iters, g, unit, errors=None, start=None,
               misfit=None):
    k = ang.shape[1]
    vals, w_in, w_fit, lx, ly = _patches(img, x[idx], y[idx], r[idx], side, rim)
    A, B = _basis(lx, ly, ang[idx], r[idx], cap)
    nd = len(idx)
    free = np.concatenate([np.isfinite(ang[idx])] * 2, axis=1)
    # 1. equal loads on the known contacts, on a grid of scales (cost only)
    kn = known[idx].astype(np.float64)
    scales = _start_scales(r[idx])
    batch = _Batch(vals, w_in, w_fit, A, B, blur)
    c = np.full(scales.shape, np.inf)
    for j in range(scales.shape[1]):
        col = scales[:, j]
        on = np.isfinite(col)
        if on.any():
            cj = batch.cost(np.concatenate([kn * np.nan_to_num(col)[:, None],
                                            np.zeros((nd, k))], 1))
            c[:, j] = np.where(on, cj, np.inf)
    pick = scales[np.arange(nd), c.argmin(1)]
    best = np.concatenate([kn * pick[:, None], np.zeros((nd, k))], 1)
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
        st0 = np.nan_to_num(start[idx] / unit)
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
    forces[idx] = np.where(free[:, :k, None] & ok[:, None, None],
                           np.stack([th[:, :k], th[:, k:]], -1) * unit, np.nan)
    rss[idx] = np.where(ok, cost, np.nan)
    pixels[idx] = npx
    if misfit is not None:
        noise = _patch_noise(vals, w_fit, side)
        misfit[idx] = np.where(ok & (noise > 0), s2 / np.maximum(noise, 1e-30) ** 2, np.nan)
    m, _ = batch.model(th, jac=False)
    f_corr = _correlation(batch.residual(m)[0], w_fit, side)
    corr[idx] = np.where(ok, f_corr, np.nan)
    if errors is not None:
        var = np.diagonal(batch.covariance(th, free, s2 * f_corr), axis1=1, axis2=2)
        se = np.sqrt(np.where(var >= 0, var, np.nan)) * unit
        errors[idx] = np.where(free[:, :k, None] & ok[:, None, None],
                               np.stack([se[:, :k], se[:, k:]], -1), np.nan)
    # 3. each tested contact: the nested likelihood ratio. Refit with its force held at
    # zero (longer: an under-converged restricted fit would inflate the evidence), then
    # free it again from that optimum, so both costs come from the same basin
    dq, kq = np.nonzero(test[idx] & ok[:, None])
    if not len(dq):
        return
    per = max(1, _BATCH // (side * side * 2 * k))
    for s0 in range(0, len(dq), per):
        d_, k_ = dq[s0:s0 + per], kq[s0:s0 + per]
        e = np.arange(len(d_))
        sub = _Batch(vals[d_], w_in[d_], w_fit[d_], A[d_], B[d_], blur)
        fr = free[d_].copy()
        fr[e, k_] = False
        fr[e, k + k_] = False
        init = th[d_].copy()
        init[~fr] = 0.0
        t0, c0 = sub.fit(init, fr, iters=2 * iters, mu=mu, k=k)
        _, c1 = sub.fit(t0, free[d_], iters=iters, mu=mu, k=k)
        den = np.maximum(s2[d_] * f_corr[d_], _VAR_FLOOR)
        evidence[idx[d_], k_] = (c0 - np.minimum(c1, c0)) / den
