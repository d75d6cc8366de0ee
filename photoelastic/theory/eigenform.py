"""Characteristic directions of the fabric tensor, load splitting, and the tracer.

Directions: the characteristics satisfy ``t^T adj(P) t = 0``. With the eigen-form
``P = p1 e1 e1 + p2 e2 e2``, ``p1 > 0 > p2`` (hyperbolic), they make angles
``+-theta`` with ``e1``, ``tan(theta) = sqrt(|p2| / p1)``; ``t+`` is ``e1`` turned by
``+theta`` (towards increasing ``atan2`` angle of the coordinates as given). This form
is rotation-equivariant and never divides by ``p_xx`` or ``S = sqrt(-det P)``. As lines
and labels it equals the paper's ``(p_xx, p_xy +- S)`` form wherever that vector is not
a small difference of large terms (which it is near ``p_xx = 0`` with ``p_xy < 0``,
where it vanishes). A mirror image or ``P -> -P`` swaps the labels; the pair of lines is
invariant.

Tracing (grain by grain, the default) is exact and event-driven: a ray starts at the
load point along ``t+`` or ``t-`` of the first hyperbolic grain next to the load,
oriented into the packing, and runs straight to the next cell boundary, found in closed
form. A point belongs to the disk of least power ``|p - c|^2 - r^2`` when that is <= 0
(the power cell clipped to the disk; for touching or separate disks simply the disk),
else to a void. Entering a hyperbolic grain, the direction becomes that grain's
characteristic most aligned with the previous direction (branch continuity), so the
curve is a polyline with its bends exactly on grain boundaries and does not depend on
any step length (``step`` is for the smoothed field only). One row per event: the point
where the ray enters a grain (``disk``) or a void (``disk = -1``, flag ``void``).
Elsewhere:

* elliptic grain: ``elliptic="straight"`` carries on straight and flags the row
  ``elliptic``; ``elliptic="stop"`` records the entry and stops;
* degenerate grain, rattler, void between grains: straight on, flagged;
* boundary grain: straight on while the ray has not yet entered an interior grain (the
  load grain is usually a boundary grain), a stop afterwards (packing boundary);
* converging characteristics: when the characteristic across the radical line of two
  overlapping grains leads straight back, and the first grain's leads straight across
  again (a 2-cycle), the ray slides along the line to the end of the lens (flag
  ``slide``; the limit of the zig-zag of a stepping tracer as its step goes to 0);
  head-on, it stops (``trapped``);
* a wall (the last row is the point on the wall, flagged ``wall``; a ray starting
  behind a wall may only come in), a void that belongs to an unbounded face of the
  contact network, a void more than half a diameter from any grain at its middle, or
  no grain within 2 diameters (1.5 before the first grain): stop ``outside``, the last
  row (the exit point from the last grain) flagged ``outside``;
* the same grain entered at the same point in the same direction again (a closed orbit:
  characteristics can circulate among a few grains): stop ``cycle``; else ``max_steps``
  events.

With ``field="smooth"`` the ray integrates ``dx/ds = t(P(x))`` through the Gaussian
smoothed field (RK4 with every stage aligned to the previous direction), with events
where the field turns elliptic (located by bisection) or the ray leaves the packing.
"""

from __future__ import annotations

import math

import numpy as np

from photoelastic import schema as S
from photoelastic.theory.fabric import scaled_det

INWARD_X, INWARD_Y = S.INWARD_X, S.INWARD_Y


def directions(pxx, pxy, pyy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit characteristic directions of fabric tensors.

    Parameters
    ----------
    pxx, pxy, pyy : array_like, broadcastable, px^2 (any scale: only ratios matter).

    Returns
    -------
    t_plus, t_minus : (..., 2) arrays of unit vectors (NaN where not hyperbolic).
    hyperbolic : (...,) bool array, det P < 0.
    """
    pxx, pxy, pyy = np.broadcast_arrays(*(np.asarray(v, float) for v in (pxx, pxy, pyy)))
    # Only ratios matter: scaled by a power of two, with the det sign that decides the
    # regimes in fabric.classify (no overflow or underflow at any scale).
    pxx, pxy, pyy, det = scaled_det(pxx, pxy, pyy)
    hyp = (det < 0) & np.isfinite(det) & np.isfinite(pxx + pxy + pyy)
    m = 0.5 * (pxx + pyy)
    rad = np.hypot(0.5 * (pxx - pyy), pxy)
    # Eigenvalues p1 = m + rad > 0 > p2 = m - rad; with sq = sqrt(-det) = sqrt(p1 |p2|),
    # tan(theta) = sqrt(|p2| / p1) = sq / p1 = |p2| / sq: use the eigenvalue that does not
    # cancel (p1 when m >= 0, p2 otherwise), and atan2 instead of any division.
    sq = np.sqrt(np.where(hyp, -det, 0.0)).astype(float)
    with np.errstate(invalid="ignore"):
        theta = np.where(m >= 0, np.arctan2(sq, m + rad), np.arctan2(rad - m, sq))
    theta = np.where(hyp, theta, np.nan)
    phi = 0.5 * np.arctan2(2.0 * pxy, pxx - pyy)  # angle of e1, the p1 eigenvector
    tp = np.stack([np.cos(phi + theta), np.sin(phi + theta)], axis=-1)
    tm = np.stack([np.cos(phi - theta), np.sin(phi - theta)], axis=-1)
    return tp, tm, hyp


def _directions1(pxx: float, pxy: float, pyy: float):
    """Scalar :func:`directions` (same formulas, math module): (t+, t-) or None."""
    c = max(abs(pxx), abs(pxy), abs(pyy))
    if not (0 < c < math.inf):
        return None
    e = -math.frexp(c)[1]  # exact power-of-two scaling, as in directions()
    raw = (pxx, pxy, pyy)
    pxx, pxy, pyy = math.ldexp(pxx, e), math.ldexp(pxy, e), math.ldexp(pyy, e)
    det = pxx * pyy - pxy * pxy
    if abs(det) < 1e-280:  # may have underflowed: redo in extended precision, unscaled
        a, b, d = (np.longdouble(v) for v in raw)
        det = np.ldexp(a * d - b * b, 2 * e)
    if not det < 0:
        return None
    m = 0.5 * (pxx + pyy)
    rad = math.hypot(0.5 * (pxx - pyy), pxy)
    sq = float(np.sqrt(-det)) if isinstance(det, np.longdouble) else math.sqrt(-det)
    th = math.atan2(sq, m + rad) if m >= 0 else math.atan2(rad - m, sq)
    phi = 0.5 * math.atan2(2.0 * pxy, pxx - pyy)
    return (np.array([math.cos(phi + th), math.sin(phi + th)]),
            np.array([math.cos(phi - th), math.sin(phi - th)]))


def split_load(force, t_plus, t_minus) -> tuple[float, float, bool]:
    """Decompose a load along the two characteristics: F = A+ t+ + A- t-.

    Parameters
    ----------
    force, t_plus, t_minus : (2,) arrays; the rays as oriented (into the medium).

    Returns
    -------
    a_plus, a_minus : float, in the units of ``force``.
    tension : bool, one A < 0: the load lies outside the wedge of the two rays.
    NaN and False when the rays are parallel or undefined.
    """
    F = np.asarray(force, float)
    M = np.column_stack([np.asarray(t_plus, float), np.asarray(t_minus, float)])
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    if not np.isfinite(det) or abs(det) < 1e-12 or not np.isfinite(F).all():
        return float("nan"), float("nan"), False
    ap = (F[0] * M[1, 1] - F[1] * M[0, 1]) / det
    am = (M[0, 0] * F[1] - M[1, 0] * F[0]) / det
    tol = 1e-12 * float(np.hypot(*F))  # a load exactly on a ray is not tension
    return float(ap), float(am), bool(min(ap, am) < -tol)


def _align(d: np.ndarray, tp: np.ndarray, tm: np.ndarray) -> np.ndarray:
    """The characteristic (with sign) most aligned with direction d."""
    a, b = float(d @ tp), float(d @ tm)
    t = tp if abs(a) >= abs(b) else tm
    return t if float(d @ t) >= 0 else -t
