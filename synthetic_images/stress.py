"""Stress inside a disk loaded at rim points: Flamant superposition (THEORY.md section 3).

Each rim load F_k at a_k = R u_k adds the Flamant (half-plane point load) field
``s_k = -(2/pi) (F_k . e_k / rho_k) e_k e_k`` with ``e_k = (x - a_k) / rho_k``; the
isotropic term ``-(1/(2 pi R)) sum_k (F_k . u_k) I`` then makes the rim traction-free
whenever the loads balance in force and torque (the inscribed-angle property of a
chord gives each Flamant field a rim traction that sums, over balanced loads, to
the opposite of the isotropic term). Sign convention: tension positive; a load
pressing into the disk has F_k . u_k < 0.
"""

from __future__ import annotations

import numpy as np

_TWO_OVER_PI = 2.0 / np.pi

#: default cap of 1/rho near a load point, as a fraction of the radius (a contact
#: width of ~1.5 px on a 50 px disk).
DEFAULT_CAP = 0.03


def flamant_sum(x, y, *, radius, angles, forces, cap, dtype=np.float64):
    """Flamant superposition with the isotropic term, broadcast over leading axes.

    Parameters
    ----------
    x, y : arrays, broadcastable to a common shape ``(..., P)``
        Points relative to the disk centre (any length unit; the same as ``radius``).
    radius : float or array broadcastable to ``(..., 1)``
    angles : array ``(..., K)``
        Polar angles (rad, in the x-right, y-down frame: ``a = R (cos, sin)``) of the
        load points.
    forces : array ``(..., K, 2)``
        Force on the disk at each load point, newtons. Zero rows add nothing, so
        ragged load lists can be padded with zeros.
    cap : float or array broadcastable to ``(..., 1)``
        Length below which 1/rho is capped smoothly: 1/rho -> 1/sqrt(rho^2 + cap^2).
    dtype : numpy dtype of the accumulation.

    Returns
    -------
    sxx, sxy, syy : arrays of the broadcast shape, force per unit length (N/m when
        the lengths are in metres).
    """
    x = np.asarray(x, dtype=dtype)
    y = np.asarray(y, dtype=dtype)
    angles = np.asarray(angles, dtype=dtype)
    forces = np.asarray(forces, dtype=dtype)
    radius = np.asarray(radius, dtype=dtype)
    cap2 = np.asarray(cap, dtype=dtype) ** 2
    # a tiny floor keeps 0/0 out exactly at a load point (the direction there is arbitrary);
    # small enough to be invisible at round-off, large enough not to underflow in float32
    floor = 1e-12 if np.dtype(dtype) == np.float32 else 1e-24
    tiny = np.asarray(floor, dtype=dtype) * radius * radius
    shape = np.broadcast_shapes(x.shape, y.shape)
    sxx = np.zeros(shape, dtype=dtype)
    sxy = np.zeros(shape, dtype=dtype)
    syy = np.zeros(shape, dtype=dtype)
    ux_all = np.cos(angles)
    uy_all = np.sin(angles)
    iso = np.zeros(angles.shape[:-1] + (1,), dtype=dtype)
    for k in range(angles.shape[-1]):
        ux = ux_all[..., k:k + 1]
        uy = uy_all[..., k:k + 1]
        fx = forces[..., k, 0][..., None]
        fy = forces[..., k, 1][..., None]
        dx = x - radius * ux
        dy = y - radius * uy
        rho2 = dx * dx + dy * dy
        q = rho2 + tiny
        # (F.e) e e / rho = (F.d) d d / rho^4, with the last 1/rho capped
        w = (fx * dx + fy * dy) / (q * np.sqrt(q * (rho2 + cap2)))
        w *= -_TWO_OVER_PI
        sxx += w * dx * dx
        sxy += w * dx * dy
        syy += w * dy * dy
        iso += fx * ux + fy * uy
    iso *= -1.0 / (2.0 * np.pi * radius)
    sxx += iso
    syy += iso
    return sxx, sxy, syy


def disk_stress(x, y, *, radius, angles, forces, cap=None):
    """Stress at points of a disk loaded at rim points (Flamant superposition).

    Parameters
    ----------
    x, y : array_like, same shape
        Points relative to the disk centre (px or m; the same unit as ``radius``).
        Image convention: x right, y down.
    radius : float
        Disk radius R.
    angles : (K,) array_like
        Polar angles of the load points a_k = R (cos a_k, sin a_k), rad.
    forces : (K, 2) array_like
        Force F_k on the disk at each load point, N (compressive: pointing inwards).
    cap : float, optional
        Length scale of the smooth 1/rho cap near load points (the contact width);
        default ``DEFAULT_CAP * radius``.

    Returns
    -------
    sxx, sxy, syy : arrays shaped like ``x``, force per unit length of the inputs
        (N/m when x, y and radius are in metres: the 2-D stress).

    Notes
    -----
    Vertical diametric load F (top and bottom, pressing in): centre
    ``sxx = +F/(pi R)``, ``syy = -3F/(pi R)``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"disk_stress: x shape {x.shape} differs from y shape {y.shape}")
    angles = np.asarray(angles, dtype=float).reshape(-1)
    forces = np.asarray(forces, dtype=float).reshape(-1, 2)
    if len(angles) != len(forces):
        raise ValueError(f"disk_stress: {len(angles)} angles but {len(forces)} forces")
    if not radius > 0:
        raise ValueError(f"disk_stress: radius must be positive, got {radius}")
    if cap is None:
        cap = DEFAULT_CAP * radius
    shape = x.shape
    out = flamant_sum(x.reshape(-1), y.reshape(-1), radius=float(radius), angles=angles,
                      forces=forces, cap=float(cap))
    return tuple(s.reshape(shape) for s in out)


def principal_difference(sxx, sxy, syy):
    """s1 - s2 >= 0 from the stress components (same unit)."""
    return np.sqrt((sxx - syy) ** 2 + 4.0 * sxy * sxy)


def dark_field(s_diff, f_sigma):
    """Dark-field circular polariscope intensity sin^2(pi (s1 - s2) / f_sigma)."""
    return np.sin(np.pi * np.asarray(s_diff) / f_sigma) ** 2
