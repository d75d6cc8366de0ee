"""The paper's analytic pieces for a constant fabric tensor, derived afresh.

Operator: ``L s = (p_xx d_xx + 2 p_xy d_xy + p_yy d_yy) s``, hyperbolic when
``det P < 0``; ``S = sqrt(-det P)``. With ``u = x`` and ``v = (p_xx y - p_xy x) / S``,
``d_x = d_u - (p_xy/S) d_v`` and ``d_y = (p_xx/S) d_v``, so
``L = p_xx (d_uu - d_vv)`` (the ``d_uv`` terms cancel and ``d_vv`` collects
``p_xx det(P) / S^2 = -p_xx``).

Half-plane x > 0 with Cauchy data ``s(0, y) = U(y)``, ``d_x s(0, y) = V(y)``: on
``u = 0``, ``y = S v / p_xx`` and ``d_u s = V + (p_xy / p_xx) U'``; d'Alembert in (u, v)
with ``eta = v - u``, ``zeta = v + u`` and the substitution ``t = S w / p_xx`` gives

    s = 1/2 [U(S eta/p_xx) + U(S zeta/p_xx)]
        + 1/2 int_{S eta/p_xx}^{S zeta/p_xx} [(p_xx/S) V(t) + (p_xy/S) U'(t)] dt.

The paper omits the ``p_xx/S`` on V. For ``U = exp(-y^2 / 2 d^2)`` and ``V = 0`` this is

    s = 1/2 [(1 + p_xy/S) U(S zeta/p_xx) + (1 - p_xy/S) U(S eta/p_xx)],

so the exponents are ``-S^2 zeta^2 / (2 d^2 p_xx^2)`` and ``-S^2 eta^2 / (2 d^2 p_xx^2)``
(the paper prints ``S`` for ``S^2`` and ``p_xy`` for ``p_xx`` in the first one). The
peaks travel along ``y - (p_xy -+ S) x / p_xx = const``, i.e. along ``(p_xx, p_xy -+ S)``.

Green function: the paper's ``G = 1/2 [H(v - v0 - (u - u0)) + H(v - v0 + (u - u0))]`` is
a sum of a function of ``eta`` and one of ``zeta``, which ``d_uu - d_vv = -4 d_eta d_zeta``
annihilates: it solves the homogeneous equation. The causal Green function (u plays
time, pointing into the medium) is ``G = 1/2 H(u - u0 - |v - v0|)``; for ``L`` in (x, y)
it is ``sign(p_xx) / S`` times that, as ``delta(u) delta(v) = delta(x) delta(y) S / |p_xx|``.
The tests check both statements numerically (weak form against a test function).
"""

from __future__ import annotations

import numpy as np

__all__ = ["uv_coordinates", "halfplane_cauchy", "halfplane_gaussian",
           "halfplane_gaussian_paper", "green_uv", "green_xy", "green_uv_paper", "operator"]


def _check(pxx: float, pxy: float, pyy: float) -> float:
    det = pxx * pyy - pxy**2
    if not det < 0:
        raise ValueError(f"fabric tensor is not hyperbolic (det P = {det:g} >= 0)")
    if pxx == 0:
        raise ValueError("p_xx = 0: the line x = 0 is characteristic; Cauchy data there is "
                         "ill-posed")
    return float(np.sqrt(-det))


def operator(pxx: float, pxy: float, pyy: float):
    """The coefficients (p_xx, 2 p_xy, p_yy) of L, for finite-difference checks."""
    return float(pxx), 2.0 * float(pxy), float(pyy)


def uv_coordinates(x, y, *, pxx: float, pxy: float, pyy: float):
    """Characteristic coordinates (u, v) = (x, (p_xx y - p_xy x) / S), px."""
    s = _check(pxx, pxy, pyy)
    x, y = np.asarray(x, float), np.asarray(y, float)
    return x, (pxx * y - pxy * x) / s


def halfplane_cauchy(x, y, *, pxx: float, pxy: float, pyy: float, U, V=None, nodes: int = 64):
    """Solution of L s = 0 in x > 0 with s(0, y) = U(y), d_x s(0, y) = V(y).

    Parameters
    ----------
    x, y : array_like, px (broadcastable).
    pxx, pxy, pyy : float, constant fabric tensor (hyperbolic, p_xx != 0).
    U : callable, vectorised boundary values.
    V : callable, optional, vectorised normal derivative (0 when None); its integral is
        evaluated by Gauss-Legendre quadrature with ``nodes`` points per point.

    Returns
    -------
    ndarray, s at (x, y).
    """
    s_ = _check(pxx, pxy, pyy)
    u, v = uv_coordinates(x, y, pxx=pxx, pxy=pxy, pyy=pyy)
    a = s_ * (v - u) / pxx
    b = s_ * (v + u) / pxx
    out = 0.5 * (U(a) + U(b)) + 0.5 * (pxy / s_) * (U(b) - U(a))  # U' integrates exactly
    if V is not None:
        t, w = np.polynomial.legendre.leggauss(nodes)
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        pts = mid[..., None] + half[..., None] * t
        out = out + 0.5 * (pxx / s_) * half * (V(pts) * w).sum(axis=-1)
    return out


def halfplane_gaussian(x, y, *, pxx: float, pxy: float, pyy: float, d: float):
    """Closed form for U = exp(-y^2 / 2 d^2), V = 0 (corrected from the paper)."""
    s_ = _check(pxx, pxy, pyy)
    u, v = uv_coordinates(x, y, pxx=pxx, pxy=pxy, pyy=pyy)
    eta, zeta = v - u, v + u
    k = s_**2 / (2 * d**2 * pxx**2)
    return 0.5 * ((1 + pxy / s_) * np.exp(-k * zeta**2) + (1 - pxy / s_) * np.exp(-k * eta**2))


def halfplane_gaussian_paper(x, y, *, pxx: float, pxy: float, pyy: float, d: float):
    """The paper's printed Eq. (12), kept only to show that it fails its boundary data."""
    s_ = _check(pxx, pxy, pyy)
    u, v = uv_coordinates(x, y, pxx=pxx, pxy=pxy, pyy=pyy)
    eta, zeta = v - u, v + u
    return 0.5 * ((1 + pxy / s_) * np.exp(-s_ * zeta**2 / (2 * d**2 * pxy**2))
                  + (1 - pxy / s_) * np.exp(-s_ * eta**2 / (2 * d**2 * pxx**2)))


def green_uv(u, v, u0: float = 0.0, v0: float = 0.0):
    """Causal Green function of d_uu - d_vv: 1/2 H(u - u0 - |v - v0|)."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    return 0.5 * ((u - u0) - np.abs(v - v0) > 0).astype(float)


def green_uv_paper(u, v, u0: float = 0.0, v0: float = 0.0):
    """The paper's Eq. (10): a homogeneous solution, not a Green function."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    return 0.5 * ((v - v0 - (u - u0) > 0).astype(float) + (v - v0 + (u - u0) > 0).astype(float))


def green_xy(x, y, x0: float = 0.0, y0: float = 0.0, *, pxx: float, pxy: float, pyy: float):
    """Causal Green function of L in (x, y): L G = delta(x - x0) delta(y - y0), x > x0 side."""
    s_ = _check(pxx, pxy, pyy)
    u, v = uv_coordinates(x, y, pxx=pxx, pxy=pxy, pyy=pyy)
    u0, v0 = uv_coordinates(x0, y0, pxx=pxx, pxy=pxy, pyy=pyy)
    return np.sign(pxx) / s_ * green_uv(u, v, u0, v0)
