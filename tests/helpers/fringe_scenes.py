"""The contact tests' own fringe renderer: Flamant fields of normal contact loads.

A small renderer independent of synthetic_images, and the force-chain lattice scenes the
contact validation and force-fit tests draw with it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.contacts import contact_points


def render_fringe(disks, loads, shape, *, noise=0.05, blur=1.0, polarity="dark",
                  extinction=0.03, rng=0):
    """Fringe image of disks loaded by normal contact forces.

    loads: list of (disk row, contact x, contact y, force) with force in fringe-order px
    (force / f_sigma, so the fringe order at distance rho from a lone contact is
    ~ (2/pi) force / rho). Returns an (H, W) float32 image quantised to 8 bits.
    """
    import cv2

    rng = np.random.default_rng(rng)
    order, inside = fringe_order(disks, loads, shape)
    img = extinction + (1 - extinction) * np.sin(np.pi * order) ** 2
    img = np.where(inside, img, extinction)
    if polarity == "bright":
        img = 1.0 - img
    if blur > 0:
        img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur)
    img = img + noise * rng.standard_normal(shape)
    return (np.round(np.clip(img, 0, 1) * 255) / 255).astype(np.float32)


def fringe_order(disks, loads, shape):
    """Fringe order (H, W) of render_fringe's Flamant fields, and the (H, W) disk mask."""
    h, w = shape
    order = np.zeros(shape, np.float64)
    inside = np.zeros(shape, bool)
    by_disk: dict[int, list] = {}
    for k, cx, cy, f in loads:
        by_disk.setdefault(int(k), []).append((cx, cy, f))
    for k, (x0, y0, r0) in enumerate(disks[[schema.X, schema.Y, schema.R]].to_numpy()):
        r0i = int(np.ceil(r0)) + 1
        ys = slice(max(int(y0) - r0i, 0), min(int(y0) + r0i + 1, h))
        xs = slice(max(int(x0) - r0i, 0), min(int(x0) + r0i + 1, w))
        yy, xx = np.mgrid[ys, xs].astype(np.float64)
        m = (xx - x0) ** 2 + (yy - y0) ** 2 <= r0 * r0
        sxx = np.zeros_like(xx)
        sxy = np.zeros_like(xx)
        syy = np.zeros_like(xx)
        for cx, cy, f in by_disk.get(k, []):
            # the contact presses along the inward normal: F = f * (centre - contact) / r
            ux, uy = (x0 - cx) / r0, (y0 - cy) / r0
            ex, ey = xx - cx, yy - cy
            rho = np.sqrt(ex * ex + ey * ey + 1.5 ** 2)  # contact width ~1.5 px
            ex, ey = ex / rho, ey / rho
            s = -(2 / np.pi) * f * (ux * ex + uy * ey) / rho
            sxx += s * ex * ex
            sxy += s * ex * ey
            syy += s * ey * ey
        dev = np.sqrt(((sxx - syy) / 2) ** 2 + sxy ** 2) * 2
        order[ys, xs] = np.where(m, dev, order[ys, xs])
        inside[ys, xs] |= m
    return order, inside


def lattice_scene(*, nx=8, ny=7, r=20.0, fmin=4.0, fmax=40.0, rattlers=(), rng=0):
    """Touching triangular lattice with horizontal force chains along the even rows.

    Every touching pair inside an even row carries a normal force (uniform in
    [fmin, fmax] fringe-order px); the pairs between rows touch but carry nothing, and
    odd-row disks are unloaded spectators. Rattlers (rows in ``rattlers``) are shrunk by
    3 px so they touch nothing. Returns (disks, truth (i, j) set, loads for
    render_fringe, image shape).
    """
    rng = np.random.default_rng(rng)
    xs, ys, row_of = [], [], []
    for row in range(ny):
        for col in range(nx):
            xs.append(r + 8 + 2 * r * col + (r if row % 2 else 0.0))
            ys.append(r + 8 + np.sqrt(3) * r * row)
            row_of.append(row)
    n = len(xs)
    rr = np.full(n, r)
    rr[list(rattlers)] -= 3.0
    disks = pd.DataFrame({schema.ID: np.arange(n), schema.X: xs, schema.Y: ys, schema.R: rr})
    x, y = np.asarray(xs), np.asarray(ys)
    truth, loads = set(), []
    for i in range(n):
        for j in range(i + 1, n):
            d = np.hypot(x[j] - x[i], y[j] - y[i])
            if abs(d - rr[i] - rr[j]) > 1e-6 or row_of[i] != row_of[j] or row_of[i] % 2:
                continue
            f = rng.uniform(fmin, fmax)
            cx, cy = contact_points(x[i], y[i], rr[i], x[j], y[j], rr[j])
            loads += [(i, cx, cy, f), (j, cx, cy, f)]
            truth.add((i, j))
    shape = (int(y.max() + r + 9), int(x.max() + r + 9))
    return disks, truth, loads, shape


def faint_lattice(f_row: float, f_cross: float, r: float = 20.0, f_chain=(4.0, 40.0)):
    """The force-chain lattice (disk radius ``r`` px, chain forces uniform in ``f_chain``)
    with the chain pair (19, 20) carrying only ``f_row`` and the between-row pair (19, 26)
    (26: an odd-row spectator) carrying ``f_cross``, fringe-order px. Returns (disks,
    loads, shape)."""
    disks, _, loads, shape = lattice_scene(r=r, fmin=f_chain[0], fmax=f_chain[1], rng=1)
    x, y, r = (disks[c].to_numpy() for c in (schema.X, schema.Y, schema.R))
    c_row = contact_points(x[19], y[19], r[19], x[20], y[20], r[20])
    c_cross = contact_points(x[19], y[19], r[19], x[26], y[26], r[26])
    assert abs(np.hypot(x[26] - x[19], y[26] - y[19]) - 2 * r[19]) < 1e-9  # 26 touches 19
    loads = [ld for ld in loads if not (ld[0] in (19, 20) and abs(ld[1] - c_row[0]) < 1e-6)]
    loads += [(k, *c_row, f_row) for k in (19, 20)] + [(k, *c_cross, f_cross) for k in (19, 26)]
    return disks, loads, shape


# the weak-chain lattice of 50 px disks: 2-3 fringe-px chains, 2.5 on (19, 20), so no
# other contact's fringes reach the (19, 26) point (on the 20 px lattice with 4-40 fringe-px
# chains they do, and a force-free pressed pair there passes like a force-free touch:
# the documented hard case, docs/contacts.md)
WEAK = dict(r=50.0, f_chain=(2.0, 3.0))
