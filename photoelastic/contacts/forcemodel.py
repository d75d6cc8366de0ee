"""The disk force model and its batched Levenberg-Marquardt fit (for :mod:`.forcefit`).

Numerics only: the Flamant basis of each contact's normal and tangential force over a
disk's pixels, the blurred ``sin^2`` model with its Jacobian, gain and offset profiled out
per disk (variable projection), and the fit of a batch of equal-shaped patches together
in numpy. The model, its units and its fitting strategy are described in
:mod:`photoelastic.contacts.forcefit`.
"""

from __future__ import annotations

import cv2
import numpy as np

#: a Levenberg-Marquardt step that lowers a disk's cost by less than this many residual
#: variances (Delta chi^2) ends its fit: its forces then sit within ~sqrt(this) = 0.03 of
#: their standard errors of the optimum
_CONVERGED = 1e-3


def _basis(lx, ly, ang, r, cap):
    """Sxx - syy and 2 sxy per unit normal and tangential force of each contact.

    lx, ly: (D, P) pixel offsets from the centres, px; ang: (D, K) contact angles, rad
    (NaN: padding); r: (D,) radii. Returns (D, 2K, P) float32 arrays A, B (rows
    0..K-1 normal, K..2K-1 tangential; zero for padding): each parameter's pixels
    contiguous, so the Jacobian blurs as one tall image (_Batch._blur).
    """
    d, p = lx.shape
    k = ang.shape[1]
    A = np.zeros((d, 2 * k, p), np.float32)
    B = np.zeros((d, 2 * k, p), np.float32)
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
        for row, (fx, fy) in ((q, (-ux, -uy)), (k + q, (-uy, ux))):
            w = base * (fx * dx + fy * dy)
            A[:, row, :] = w * dd
            B[:, row, :] = w * dxy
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
    """Disk patches of one shape, fitted together.

    Each patch is ``shape`` = (rows, cols) pixels: the disk's square plus ``pad`` zero rows
    below it, so that D x C patches stacked as one tall single-channel image blur in one
    OpenCV call without one patch's blur reaching another's pixels (the model is zero
    outside each disk, and the pad rows are at least the kernel's half-width).
    """

    def __init__(self, y, w_in, w_fit, A, B, blur, shape):
        self.w_in, self.w_fit = w_in, w_fit             # (D, P)
        self.A, self.B = A, B                           # (D, p, P)
        self.shape = shape
        self.blur = float(blur)
        self.n = w_fit.sum(axis=1)
        # the data's masked and centred copy, fixed through the fit
        n = np.maximum(self.n, 1.0)
        my = (w_fit * y).sum(1) / n
        self.yc = ((y - my[:, None]) * w_fit).astype(np.float32)

    def _blur(self, cols):
        """(D, C, P) -> the same blurred over each patch (zero outside it), in place."""
        if self.blur <= 0:
            return cols
        rows, width = self.shape
        tall = cols.reshape(-1, width)
        cv2.GaussianBlur(tall, (0, 0), self.blur, dst=tall, borderType=cv2.BORDER_CONSTANT)
        return cols

    def _retardation(self, th):
        """(a, b, sd): the two stress combinations and the fringe order, (D, P) each."""
        th32 = th.astype(np.float32)[:, None, :]
        a = np.matmul(th32, self.A)[:, 0, :]
        b = np.matmul(th32, self.B)[:, 0, :]
        sd = np.sqrt(a * a + b * b)
        sd += np.float32(1e-6)
        return a, b, sd

    def model(self, th, jac):
        """Blurred sin^2 model (D, P) and, with ``jac``, its Jacobian (D, p, P)."""
        a, b, sd = self._retardation(th)
        arg = np.float32(np.pi) * sd
        if not jac:
            s2 = np.sin(arg)
            s2 *= s2
            s2 *= self.w_in
            return self._blur(s2[:, None, :])[:, 0, :], None
        d, p, npx = self.A.shape
        cols = np.empty((d, p + 1, npx), np.float32)
        s2 = cols[:, 0, :]
        np.sin(arg, out=s2)
        s2 *= s2
        s2 *= self.w_in
        # d sin^2(pi sd) / d th = pi sin(2 pi sd) / sd (a dA + b dB)
        g = np.sin(arg + arg)
        g *= np.float32(np.pi)
        g /= sd
        g *= self.w_in
        a *= g
        b *= g
        np.multiply(a[:, None, :], self.A, out=cols[:, 1:, :])
        tmp = np.multiply(b[:, None, :], self.B)
        cols[:, 1:, :] += tmp
        out = self._blur(cols)
        return out[:, 0, :], out[:, 1:, :]

    def residual(self, m):
        """Offset and gain profiled out per disk: residuals (D, P), gain (D,), the centred
        model mc (D, P) and its sum of squares var (D,)."""
        w = self.w_fit
        n = np.maximum(self.n, 1.0)
        mm = np.einsum("dp,dp->d", w, m) / n
        mc = (m - mm[:, None].astype(np.float32)) * w
        var = np.einsum("dp,dp->d", mc, mc, dtype=np.float64)
        cov = np.einsum("dp,dp->d", mc, self.yc, dtype=np.float64)
        gain = np.where(var > 1e-12, cov / np.maximum(var, 1e-12), 0.0)
        res = gain[:, None].astype(np.float32) * mc - self.yc
        return res, gain, mc, var

    def cost(self, th):
        m, _ = self.model(th, jac=False)
        res = self.residual(m)[0]
        return np.einsum("dp,dp->d", res, res, dtype=np.float64)

    def _normal_equations(self, J, res, gain, mc, var):
        """Gauss-Newton Hessian (D, p, p) and gradient (D, p) of the cost (halved).

        ``J`` (D, p, P) is masked in place."""
        # variable projection: the Jacobian of the residual with offset and gain
        # re-fitted is gain x (J minus its projection on 1 and m), inside the mask;
        # the residual is orthogonal to both, so the gradient needs no projection.
        # With the 0/1 mask W, Jc = W (J - 1 Jm^T) gives Jc^T Jc = (WJ)^T (WJ) - n Jm Jm^T,
        # and mc and res are masked and sum to 0, so Jc^T mc = J^T mc, Jc^T res = J^T res
        n = np.maximum(self.n, 1.0)
        J *= self.w_fit[:, None, :]
        H0 = np.matmul(J, J.transpose(0, 2, 1)).astype(np.float64)
        # J^T [w, mc, res] in one product: n Jm, v = J^T mc, and J^T res
        rhs = np.stack([self.w_fit, mc, res.astype(np.float32)], -1)
        prod = np.matmul(J, rhs).astype(np.float64)
        Jm = prod[:, :, 0] / n[:, None]
        v = prod[:, :, 1]
        H0 -= n[:, None, None] * (Jm[:, :, None] * Jm[:, None, :])
        gain2 = (gain * gain)[:, None, None]
        H = gain2 * (H0 - v[:, :, None] * v[:, None, :] / np.maximum(var, 1e-12)[:, None, None])
        g = gain[:, None] * prod[:, :, 2]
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

    def subset(self, keep):
        """The batch of the disks ``keep`` (bool or index array)."""
        b = object.__new__(_Batch)
        b.w_in, b.w_fit, b.A, b.B = self.w_in[keep], self.w_fit[keep], self.A[keep], self.B[keep]
        b.shape, b.blur, b.n, b.yc = self.shape, self.blur, self.n[keep], self.yc[keep]
        return b

    def fit(self, th, free, *, iters, mu, k):
        """Levenberg-Marquardt from ``th`` (D, p) on the ``free`` (D, p) parameters.

        A disk stops when an accepted step lowers its cost by less than ``_CONVERGED``
        residual variances (its forces then move by a few hundredths of their standard
        errors at most); the batch is cut to the disks still moving once a quarter of
        them have stopped."""
        th = _project(th.astype(np.float64), k, mu)
        lam = np.full(len(th), 1e-2)
        fmask = free.astype(np.float64)
        dof = np.maximum(self.n - free.sum(1) - 2, 1.0)
        act = np.arange(len(th))          # the disks still iterating: rows of ``cur``
        cur = self
        m, J = cur.model(th, jac=True)
        res, gain, mc, var = cur.residual(m)
        cost = np.einsum("dp,dp->d", res, res, dtype=np.float64)
        cost_a, moving = cost.copy(), np.ones(len(th), bool)
        for it in range(iters):
            fm = fmask[act]
            H, g = cur._normal_equations(J, res, gain, mc, var)
            H *= fm[:, :, None] * fm[:, None, :]
            g = g * fm
            diag = np.diagonal(H, axis1=1, axis2=2)
            top = np.maximum(diag.max(1, keepdims=True), 1e-30)
            reg = H + (lam[act, None] * diag + 1e-9 * top + (1.0 - fm))[:, :, None] \
                * np.eye(H.shape[1])
            step = -np.linalg.solve(reg, g[:, :, None])[:, :, 0] * fm
            new = _project(th[act] + step, k, mu)
            c_new = cur.cost(new)
            ok = (c_new < cost_a) & moving
            th[act] = np.where(ok[:, None], new, th[act])
            lam[act] = np.where(ok, np.maximum(lam[act] / 3.0, 1e-7), lam[act] * 4.0)
            moving &= ~(ok & (cost_a - c_new < _CONVERGED * cost_a / dof[act]))
            cost_a = np.where(ok, c_new, cost_a)
            cost[act] = cost_a
            if not moving.any() or it == iters - 1 or (not ok.any() and (lam[act] > 1e6).all()):
                break
            if moving.sum() <= 0.75 * len(act):
                act, cur, cost_a = act[moving], cur.subset(moving), cost_a[moving]
                moving = np.ones(len(act), bool)
            m, J = cur.model(th[act], jac=True)
            res, gain, mc, var = cur.residual(m)
        return th, cost


def _patches(img, x, y, r, h, pad, rim):
    """(D, P) patch pixels, inside and fitted masks, and pixel offsets of D disks: rows
    -h .. h + pad, columns -h .. h around each rounded centre (the pad rows lie outside
    the disk: masked, zero model)."""
    oy, ox = np.mgrid[-h:h + 1 + pad, -h:h + 1]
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


def _correlation(res, w, shape):
    """Residual correlation factor (DiskFits.correlation) of (D, P) masked residuals on
    patches of ``shape`` (rows, cols)."""
    d = len(res)
    r = res.reshape(d, *shape)
    m = w.reshape(d, *shape) > 0
    rhos = []
    for ax in (1, 2):
        n = shape[ax - 1]
        a = np.take(r, np.arange(n - 1), axis=ax)
        b = np.take(r, np.arange(1, n), axis=ax)
        both = np.take(m, np.arange(n - 1), axis=ax) & np.take(m, np.arange(1, n), axis=ax)
        num = (a * b * both).sum((1, 2))
        den = np.sqrt((a * a * both).sum((1, 2)) * (b * b * both).sum((1, 2)))
        rhos.append(np.clip(np.where(den > 0, num / np.maximum(den, 1e-30), 0.0), 0.0, 0.95))
    rx, ry = rhos
    return (1 + rx) * (1 + ry) / ((1 - rx) * (1 - ry))


def _patch_noise(vals, w, shape):
    """(D,) pixel-noise std of (D, P) patches inside their masks ``w``: the median absolute
    response to the 3x3 kernel [[1,-2,1],[-2,4,-2],[1,-2,1]] (std 6 s for white noise of std
    s; it cancels locally linear signal, and fringes raise it only through the median) over
    the pixels whose 3x3 neighbourhood is all in the mask, / (0.6745 * 6)."""
    d = len(vals)
    rows, cols = shape
    v = vals.reshape(d, rows, cols).astype(np.float32)
    m = np.asarray(w).reshape(d, rows, cols) > 0
    lap = (v[:, :-2, :-2] - 2 * v[:, :-2, 1:-1] + v[:, :-2, 2:]
           - 2 * v[:, 1:-1, :-2] + 4 * v[:, 1:-1, 1:-1] - 2 * v[:, 1:-1, 2:]
           + v[:, 2:, :-2] - 2 * v[:, 2:, 1:-1] + v[:, 2:, 2:])
    inner = m[:, 1:-1, 1:-1].copy()
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            inner &= m[:, dy:dy + rows - 2, dx:dx + cols - 2]
    out = np.full(d, np.nan)
    for q in range(d):
        a = np.abs(lap[q][inner[q]])
        if a.size >= 16:
            out[q] = float(np.median(a)) / (0.6745 * 6.0)
    return out
