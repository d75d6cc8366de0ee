"""Ray refinement of disk edges: radial profiles, edge models and the robust circle fit."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from photoelastic._shared.images import sample_bilinear
from photoelastic.detect.constants import _SMOOTH

# A ray whose edge point lies closer than this to a neighbour's rim (px) sees a blurred,
# biased gap rather than an edge: it is left out of the narrow fit and of the quality.
_CONTACT_GAP = 3.0


# (only where the pixel fit may run: its evidence, not the ray quality, keeps those disks)
# A ray's edge counts when its contrast exceeds this many standard errors of a ray's
# contrast, measured as ~0.45 sigma_n for both edge estimators (robust spread over the rays
# of 20 %-noise synthetic scenes). Two are enough: the quality sums many rays, and a noise
# ray must also land within the inlier tolerance. (Five times an assumed 0.3 sigma_n, i.e.
# ~3.3 real standard errors, rejected half the rim of bright-field disks with a per-ray SNR
# of ~3.5: 15 of 120 disks found on the scene.)
_TAU_SIGMAS = 2.0


_RAY_CONTRAST_SE = 0.45


def _remap(img, mx, my):
    """Bilinear samples of img at (mx, my) (equal shapes (..., S)), NaN outside the image."""
    return sample_bilinear(img, mx, my)


def _n_rays(rmax, cap=128):
    """Rays per disk: about one per 1.5 px of the largest rim, 32..cap, a multiple of 8."""
    return int(np.clip(8 * round(2 * math.pi * rmax / 1.5 / 8), 32, cap))


def _contact_masks(circ, n_rays, gap=_CONTACT_GAP):
    """(N, K) bool: True where ray k of disk i ends within gap px of another rim."""
    n = len(circ)
    masks = np.zeros((n, n_rays), bool)
    if n < 2:
        return masks
    t = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    tree = cKDTree(circ[:, :2])
    pairs = tree.query_pairs(2 * circ[:, 2].max() + gap + 1.0, output_type="ndarray")
    if len(pairs) == 0:
        return masks
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    ex = circ[i, 0, None] + circ[i, 2, None] * c[None]
    ey = circ[i, 1, None] + circ[i, 2, None] * s[None]
    d = np.hypot(ex - circ[j, 0, None], ey - circ[j, 1, None]) - circ[j, 2, None]
    ii, kk = np.nonzero(d < gap)
    masks[i[ii], kk] = True                   # a disk's rows OR-ed (assignment of True)
    return masks


def _neighbour_entry(circ, n_rays, reach):
    """(N, K) offset (px, from each rim along ray k) where the ray enters the nearest other
    disk (+inf when none within ``reach`` px of the rim), and (N, K) the cosine between the
    ray and that rim's normal there (1 where none)."""
    n = len(circ)
    g = np.full((n, n_rays), np.inf)
    if n < 2:
        return g, np.ones((n, n_rays))
    t = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    pairs = cKDTree(circ[:, :2]).query_pairs(2 * circ[:, 2].max() + reach + 1.0,
                                             output_type="ndarray")
    if len(pairs) == 0:
        return g, np.ones((n, n_rays))
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    dx = circ[j, 0] - circ[i, 0]
    dy = circ[j, 1] - circ[i, 1]
    bb = dx[:, None] * c[None] + dy[:, None] * s[None]                  # (P, K)
    cc = (dx * dx + dy * dy - circ[j, 2] ** 2)[:, None]
    disc = bb * bb - cc
    with np.errstate(invalid="ignore"):
        t1 = bb - np.sqrt(disc)                                         # first entry
    off = np.where((disc > 0) & (bb > 0), t1 - circ[i, 2, None], np.inf)
    off = np.where(off <= reach, off, np.inf)
    # cosine between the ray and the neighbour's rim normal at the entry point: a ray
    # crossing the rim obliquely sees its blurred step stretched by 1 / cos
    with np.errstate(invalid="ignore"):
        cos = np.sqrt(np.maximum(disc, 0.0)) / circ[j, 2, None]
    best = np.full((n, n_rays), np.inf)
    # the per-disk minimum over its pairs: sorted by disk, one reduceat (np.minimum.at is
    # several times slower)
    order = np.argsort(i, kind="stable")
    i_s = i[order]
    starts = np.flatnonzero(np.r_[True, i_s[1:] != i_s[:-1]])
    best[i_s[starts]] = np.minimum.reduceat(off[order], starts, axis=0)
    hit = np.isfinite(off) & (off == best[i])
    cosg = np.ones((n, n_rays))
    ii, kk = np.nonzero(hit)
    cosg[i[ii], kk] = cos[ii, kk]
    return best, cosg


def _refine(b, circ, *, window, rmin, rmax, sigma_n, masks, n_rays=None, model=False,
            entry=None, width=None, with_contrast=False):
    """Sub-pixel circle fit to the outward intensity drop on rays; rows (x, y, r, quality).

    b is the smoothed bright-disk image; circ (N, 3) starting circles (px); window the half
    width (px) of the radial search around each starting radius; masks (N, K) rays to leave
    out (contacts) or None; n_rays K (default from rmax). model=False takes the edge on each
    ray at the sub-pixel peak of the intensity drop (robust to a far start); model=True fits
    a blurred step (level, contrast, shift) to all samples within +-window by linear least
    squares (for starts already within ~1 px). with_contrast: also return (N,) the mean
    step contrast of each disk's usable rays (0 where none).
    """
    n = len(circ)
    K = _n_rays(rmax) if n_rays is None else n_rays
    if n == 0:
        return np.zeros((0, 4))
    H, W = b.shape
    step = 0.5
    # samples: the search window (+ 2.5 px each side for the peak mode's contrast means)
    nw = int(math.ceil(window / step))
    nc = 0 if model else int(round(2.5 / step))  # the model fit measures its own contrast
    off = (np.arange(-(nw + nc), nw + nc + 1) * step).astype(np.float32)
    t = np.linspace(0, 2 * np.pi, K, endpoint=False)
    c, s = np.cos(t).astype(np.float32), np.sin(t).astype(np.float32)
    cx, cy, r = (circ[:, i].astype(np.float32) for i in range(3))
    rho = r[:, None] + off[None, :]                                   # (N, S)
    mx = cx[:, None, None] + c[None, :, None] * rho[:, None, :]       # (N, K, S)
    my = cy[:, None, None] + s[None, :, None] * rho[:, None, :]
    prof = _remap(b, mx, my)
    del mx, my
    if model:
        rho_e, contrast, ok = _step_model(prof, off, r, window, entry, width=width)
    else:
        rho_e, contrast, ok = _peak_edges(prof, off, r, nc)
    usable = np.isfinite(prof[..., nc])  # the ray starts inside the image
    with np.errstate(invalid="ignore"):
        ok &= np.isfinite(contrast)
    # An edge at the image border is seen with half its blur kernel missing: biased.
    ex = cx[:, None] + r[:, None] * c[None]
    ey = cy[:, None] + r[:, None] * s[None]
    m = _CONTACT_GAP
    usable &= (ex >= m) & (ex <= W - 1 - m) & (ey >= m) & (ey <= H - 1 - m)
    if masks is not None:
        usable &= ~masks
    ok &= usable
    raw_contrast = contrast
    contrast = np.where(ok, contrast, 0.0)
    tau_noise = _TAU_SIGMAS * _RAY_CONTRAST_SE * sigma_n
    cnt = ok.sum(axis=1)
    cmean = contrast.sum(axis=1) / np.maximum(cnt, 1)
    cref = float(np.median(cmean[cmean > 0])) if (cmean > 0).any() else 0.0
    tau = max(tau_noise, 0.2 * cref, 1e-3)
    good = ok & (contrast > tau)
    p = _robust_fit(rho_e, good, t)  # (N, 3): R, dx, dy
    R = p[:, 0]
    nx = circ[:, 0] + p[:, 1]
    ny = circ[:, 1] + p[:, 2]
    resid = rho_e - (R[:, None] + p[:, 1, None] * c[None] + p[:, 2, None] * s[None])
    # Inlier tolerance adapts to how well edges fit in this image (noise, JPEG, lens):
    # 4 robust sigmas of the typical disk's residuals, within [0.5, 1 + 0.015 R] px.
    cntg = good.sum(axis=1)
    absr_sorted = np.sort(np.where(good, np.abs(resid), np.inf), axis=1)
    med = np.take_along_axis(absr_sorted, (np.maximum(cntg - 1, 0) // 2)[:, None], 1)[:, 0]
    med = med[np.isfinite(med) & (cntg >= 8)]
    typical = float(np.median(med)) if len(med) else 1.0
    tol = np.clip(4.0 * 1.4826 * typical, 0.5, 1.0 + 0.015 * R[:, None])
    inl = good & (np.abs(resid) <= tol)
    nuse = usable.sum(axis=1)
    ninl = inl.sum(axis=1)
    # A rim mostly hidden (border, contacts) is weaker evidence: the denominator never
    # drops below 40 % of the rays, so a disk seen on a few rays cannot score high.
    q = ninl / np.maximum(nuse, 0.4 * K)
    # Inliers bunched on one side of the usable rim (a corner, a straight edge, a curved
    # clamp) locate a circle poorly: scale by 1 - |mean direction of inliers - that of the
    # usable rays| (0 for a real rim seen wherever it is visible, ~0.75 for a 40 % arc).
    zi = (inl * (c + 1j * s)[None]).sum(axis=1) / np.maximum(ninl, 1)
    zu = (usable * (c + 1j * s)[None]).sum(axis=1) / np.maximum(nuse, 1)
    q = q * np.clip(1.0 - np.abs(zi - zu), 0.0, 1.0)
    if model:
        # a step of the wrong sign (brighter outside than in) on part of the usable rim is
        # evidence against a disk (a bar or clamp edge), not just missing evidence
        with np.errstate(invalid="ignore"):
            neg = usable & (raw_contrast < -tau)
        q = q * (1.0 - neg.sum(axis=1) / np.maximum(nuse, 0.4 * K))
    bad = (ninl < max(6, 0.08 * K)) | ~np.isfinite(R)
    bad |= (R < 0.8 * rmin - 1.0) | (R > 1.2 * rmax + 1.0)
    bad |= np.hypot(p[:, 1], p[:, 2]) > window + 3.0
    q = np.where(bad, 0.0, q)
    R = np.where(np.isfinite(R), R, circ[:, 2])
    nx = np.where(np.isfinite(nx), nx, circ[:, 0])
    ny = np.where(np.isfinite(ny), ny, circ[:, 1])
    if with_contrast:
        return np.c_[nx, ny, R, q], cmean
    return np.c_[nx, ny, R, q]


def _peak_edges(prof, off, r, nc):
    """Edge radius per ray at the sub-pixel peak of the outward drop; (rho_e, contrast, ok)."""
    S = len(off)
    step = float(off[1] - off[0])
    # outward drop between neighbours of each sample in the search window (index nc..S-nc-1)
    lo, hi = nc - 1, S - nc + 1
    d = prof[..., lo - 1:hi - 1] - prof[..., lo + 1:hi + 1]           # centred on lo..hi-1
    dz = np.where(np.isnan(d), -np.inf, d)
    kk = np.argmax(dz[..., 1:-1], axis=2)[..., None] + 1              # in 1..len-2 of d
    y0 = np.take_along_axis(d, kk - 1, 2)[..., 0]
    y1 = np.take_along_axis(d, kk, 2)[..., 0]
    y2 = np.take_along_axis(d, kk + 1, 2)[..., 0]
    den = y0 - 2 * y1 + y2
    with np.errstate(invalid="ignore"):
        ok = (den < 0) & (y1 > 0)                                     # False on NaN
    sub = np.clip(0.5 * (y0 - y2) / np.where(ok, den, -1.0), -0.5, 0.5)
    k = kk[..., 0] + lo                                               # index into off
    rho_e = r[:, None] + off[k] + np.where(ok, sub, 0.0) * step      # (N, K)
    # contrast: mean of 2 samples 1.5-2 px inside the edge minus 2 samples 1.5-2 px outside
    kin = np.clip(k - nc, 0, S - 2)[..., None]
    kout = np.clip(k + nc - 1, 0, S - 2)[..., None]
    pin = 0.5 * (np.take_along_axis(prof, kin, 2) + np.take_along_axis(prof, kin + 1, 2))[..., 0]
    pout = 0.5 * (np.take_along_axis(prof, kout, 2) + np.take_along_axis(prof, kout + 1, 2))[..., 0]
    contrast = pin - pout
    return rho_e, contrast, ok


# Width (px) of the blurred-step template in the model fit: our smoothing, a typical ~1 px
# optical blur, the pixel's area (variance 1/12) and bilinear sampling (~1/6). On a single
# edge a mismatch only widens the error, but next to a touching neighbour's rim (the two-step
# fit) a template narrower than the edge pulls the edge inward: with the old 1.41 px instead
# of 1.5 px, -0.12 to -0.17 px on contact rays and -0.08 px mean radius bias on touching disks.
_EDGE_SIGMA = math.sqrt(_SMOOTH ** 2 + 1.0 + 1.0 / 12.0 + 1.0 / 6.0)


def _template_width(blur):
    """Step-template width (px) for an optical blur sigma (px): with our smoothing, the
    pixel's area and bilinear sampling."""
    return math.sqrt(_SMOOTH ** 2 + float(blur) ** 2 + 1.0 / 12.0 + 1.0 / 6.0)


def _step_model(prof, off, r, window, entry=None, width=None):
    """Least-squares blurred-step fit on each ray; (rho_e, contrast, ok), all (N, K).

    Model: prof(o) = a + C * T(o - delta), T(o) = Phi(-o / w); linearised in delta,
    prof ~ a + C T(o) - C delta T'(o), a linear fit in (a, C, C delta) whose design matrix
    is the same for every ray, so all rays are solved by one matrix product.
    """
    from scipy.special import ndtr
    sel = np.abs(off) <= window + 1e-6
    o = off[sel].astype(np.float64)
    w = _EDGE_SIGMA if width is None else float(width)
    T = ndtr(-o / w)
    dT = -np.exp(-0.5 * (o / w) ** 2) / (w * math.sqrt(2 * math.pi))
    X = np.stack([np.ones_like(o), T, dT], axis=1)                     # (S', 3)
    P = np.linalg.pinv(X)                                              # (3, S')
    y = prof[..., sel]
    ok = np.isfinite(y).all(axis=2)
    y = np.where(ok[..., None], y, 0.0)
    if entry is None:
        coef = y @ P.T                                                 # (N, K, 3)
    else:
        # A touching neighbour's rim at a known offset g along the ray adds a rising step
        # U(o) = Phi((o - g) / w): fitted jointly (4th column) instead of dropping the ray.
        # The 3x3 block X'X is shared by all rays: solve by its Schur complement.
        g, cosg = entry
        wn = w / np.maximum(cosg, 0.25)
        # rays without a neighbour (g = +inf) have U = Phi(-inf) = 0: computed for the others
        U = np.zeros(g.shape + (len(o),), np.float32)
        near = np.isfinite(g)
        U[near] = ndtr((o[None, :] - g[near][:, None]) / wn[near][:, None])
        Ai = np.linalg.inv(X.T @ X)
        xu = U @ X                                                     # (N, K, 3)
        v1 = y @ X                                                     # (N, K, 3)
        v2 = np.einsum("nks,nks->nk", y, U)
        Aiu = xu @ Ai                                                  # Ai symmetric
        schur = np.einsum("nks,nks->nk", U, U) - np.einsum("nki,nki->nk", xu, Aiu) + 1e-6
        c4 = (v2 - np.einsum("nki,nki->nk", Aiu, v1)) / schur
        coef = (v1 - xu * c4[..., None]) @ Ai
    C = coef[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(C > 0, -coef[..., 2] / C, 0.0)
    # beyond ~1 px the linearisation is poor: such rays wait for the next pass
    ok &= (C > 0) & (np.abs(delta) <= 1.5)
    rho_e = r[:, None] + np.clip(delta, -1.5, 1.5)
    return rho_e, C, ok


def _edge_width(b, circ, *, w0=None, n_disks=300, window=3.0):
    """Edge width (px, the sigma of the blurred step in b) measured on the free rim.

    The profiles of the rays of the first ``n_disks`` circles (N, 3, the best first) that
    meet no other circle within ``window + 3`` px are averaged (noise-free enough to fit even at
    20 % noise; averaging before fitting avoids the bias of per-ray width estimates, which
    are ratios of noisy coefficients), and the step template is fitted to the mean profile
    for each width on a grid (level, contrast and shift linear). Returns ``w0`` (default
    ``_EDGE_SIGMA``) when fewer than 24 rays qualify. A template narrower than the image's
    edges pulls the edges of touching disks inward (see ``_EDGE_SIGMA``).
    """
    from scipy.special import ndtr
    w0 = _EDGE_SIGMA if w0 is None else float(w0)
    if len(circ) == 0:
        return w0
    K = 32
    free_all = np.isinf(_neighbour_entry(circ, K, reach=window + 3.0)[0])[:n_disks]
    circ = circ[:n_disks]  # neighbours were looked up among all of them
    off = np.arange(-window, window + 1e-6, 0.25).astype(np.float32)
    t = np.linspace(0, 2 * np.pi, K, endpoint=False)
    c, s = np.cos(t).astype(np.float32), np.sin(t).astype(np.float32)
    cx, cy, r = (circ[:, i].astype(np.float32) for i in range(3))
    rho = r[:, None] + off[None, :]
    prof = _remap(b, cx[:, None, None] + c[None, :, None] * rho[:, None, :],
                  cy[:, None, None] + s[None, :, None] * rho[:, None, :])
    free = free_all & np.isfinite(prof).all(axis=2)
    if free.sum() < 24:
        return w0
    y = prof[free].mean(axis=0).astype(np.float64)                     # (S,)
    o = off.astype(np.float64)
    grid = np.arange(0.5 * w0, 4.0 * w0, 0.01)
    T = ndtr(-o[None, :] / grid[:, None])                               # (G, S)
    u = o[None, :] / grid[:, None]
    dT = -np.exp(-0.5 * u * u) / (grid[:, None] * math.sqrt(2 * math.pi))
    X = np.stack([np.ones_like(T), T, dT], axis=2)                      # (G, S, 3)
    XtX = np.einsum("gsi,gsj->gij", X, X)
    Xty = np.einsum("gsi,s->gi", X, y)
    beta = np.linalg.solve(XtX, Xty[..., None])[..., 0]
    res = ((np.einsum("gsi,gi->gs", X, beta) - y) ** 2).sum(axis=1)
    if not beta[np.argmin(res), 1] > 0:
        return w0
    return float(grid[np.argmin(res)])


def _robust_fit(rho, w0, t, iters=5):
    """Batched Tukey-IRLS fit of rho = R + dx cos t + dy sin t; returns (N, 3)."""
    c, s = np.cos(t), np.sin(t)
    A = np.stack([np.ones_like(t), c, s], axis=1)                      # (K, 3)
    AA = np.stack([np.ones_like(t), c, s, c * c, c * s, s * s], axis=1)  # (K, 6)
    w = w0.astype(np.float64)
    rho = np.where(w0, rho, 0.0).astype(np.float64)
    cnt = w0.sum(axis=1)
    p = np.zeros((len(rho), 3))
    for it in range(iters):
        m = w @ AA                                                     # (N, 6)
        M = m[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(-1, 3, 3) + 1e-9 * np.eye(3)
        v = (w * rho) @ A                                              # (N, 3)
        p = np.linalg.solve(M, v[..., None])[..., 0]
        if it == iters - 1:
            break
        res = rho - p @ A.T
        # median |residual| over the rays in use (unused rays sort last as +inf)
        absr = np.sort(np.where(w0, np.abs(res), np.inf), axis=1)
        kmed = np.maximum(cnt - 1, 0) // 2
        mad = np.take_along_axis(absr, kmed[:, None], 1)[:, 0]
        scale = np.maximum(np.where(np.isfinite(mad), 1.4826 * mad, 1.0), 0.3)
        u = res / (4.685 * scale[:, None])
        w = np.where(w0 & (np.abs(u) < 1), (1 - u * u) ** 2, 0.0)
    return p
