"""Line loads: a segment resolved to the disks a rigid bar presses, and the bar's energy.

A line load ``{"x0", "y0", "x1", "y1", "force"}`` is a rigid bar: it presses the disks of
:func:`resolve_segments` and its total force is split among them by the equilibrium of
:mod:`.static` (the bar a body with one displacement, equal for every pressed disk). The bar
itself is not a disk.
"""

from __future__ import annotations

import numpy as np

#: truth loads column: index (in the scene's load list) of the line load a row belongs to,
#: -1 for a point load (written when the scene has a line load)
SEGMENT = "segment"

#: default reach of a bar, in mean radii: disks whose rim comes within this of the bar
#: line are pressed (the bar's own compliance, or the indentation it makes)
BAR_REACH = 0.1


def is_segment(spec) -> bool:
    """Whether a load spec is a line load (has x0, y0, x1, y1)."""
    return isinstance(spec, dict) and any(k in spec for k in ("x0", "y0", "x1", "y1"))


def resolve_segments(specs, p, r, carrying, *, reach=None):
    """Line loads -> the disks each bar presses.

    A segment spec is ``{"x0", "y0", "x1", "y1" (px), "force" (total, N), optional
    direction "fx", "fy" (any length: normalised) or "angle" (deg, image frame: 0 = +x,
    90 = +y, down), optional "reach" (px)}``. Without a direction the bar pushes normal to
    the segment, towards the side where the disks near it lie (into the packing). The bar
    presses a disk with contacts (``carrying``) whose centre lies on the pushed side, whose
    foot on the segment's line falls within the segment, and whose rim comes within
    ``reach`` of the line (default ``BAR_REACH`` mean radii); it touches the disk at the rim
    point facing the bar (centre - r n, n the pushed normal), so a push along n passes
    through the centre. Initial gaps within ``reach`` are ignored: the bar is brought onto
    every pressed disk, then pushed (its compliance takes up the difference).

    Returns
    -------
    list of dicts per segment: ``disks`` (int array), ``points`` ((K, 2) contact points),
    ``dir`` (unit push direction), ``normal`` (unit normal into the packing), ``force``
    (N), and the spec's geometry.
    """
    rmean = float(r.mean())
    out = []
    for k, spec in enumerate(specs):
        try:
            a = np.array([float(spec["x0"]), float(spec["y0"])])
            b = np.array([float(spec["x1"]), float(spec["y1"])])
            force = float(spec["force"])
        except KeyError as exc:
            raise ValueError(f"segment load {k}: needs x0, y0, x1, y1 and force "
                             f"(missing {exc.args[0]!r})") from None
        if not force > 0:
            raise ValueError(f"segment load {k}: force must be positive, got {force}")
        seg = b - a
        length = float(np.hypot(*seg))
        if not length > 0:
            raise ValueError(f"segment load {k}: the segment has zero length")
        t_hat = seg / length
        nrm = np.array([-t_hat[1], t_hat[0]]) + 0.0       # + 0.0: no -0.0 in the tables
        rch = float(spec.get("reach", BAR_REACH * rmean if reach is None else reach))
        s = (p - a) @ nrm                     # signed distance of the centres from the line
        t = (p - a) @ t_hat / length
        along = (t >= 0) & (t <= 1) & carrying
        near = along & (np.abs(s) <= r + rch)
        if not near.any():
            raise ValueError(f"segment load {k}: no disk with contacts within {rch:.3g} px "
                             "of the segment")
        side = float(np.sum(np.sign(s[near]) * (r[near] + rch - np.abs(s[near]))))
        if side < 0 or (side == 0 and float((p.mean(0) - a) @ nrm) < 0):
            nrm = -nrm + 0.0
            s = -s
        if "angle" in spec:
            ang = np.radians(float(spec["angle"]))
            d = np.array([np.cos(ang), np.sin(ang)]) + 0.0
        elif "fx" in spec or "fy" in spec:
            d = np.array([float(spec.get("fx", 0.0)), float(spec.get("fy", 0.0))])
            if not np.hypot(*d) > 0:
                raise ValueError(f"segment load {k}: fx and fy are both zero")
            d = d / np.hypot(*d)
        else:
            d = nrm.copy()
        if not d @ nrm > 1e-9:
            raise ValueError(f"segment load {k}: the direction {d.tolist()} does not push "
                             "into the packing")
        pressed = np.flatnonzero(along & (s > 0) & (s <= r + rch))
        if not len(pressed):
            raise ValueError(f"segment load {k}: the segment presses no disk")
        pts = p[pressed] - r[pressed, None] * nrm[None, :]
        out.append({"disks": pressed, "points": pts, "dir": d, "normal": nrm, "force": force,
                    "reach": rch, "x0": float(a[0]), "y0": float(a[1]), "x1": float(b[0]),
                    "y1": float(b[1])})
    return out


def _bar_geometry(p, s):
    """Signed distance of the centres from a segment's line (along its normal into the
    packing) and whether their foot falls within the segment."""
    a = np.array([s["x0"], s["y0"]])
    seg = np.array([s["x1"], s["y1"]]) - a
    t = (p - a) @ seg / float(seg @ seg)
    return (p - a) @ s["normal"], (t >= 0) & (t <= 1)


def _indentation(p, r, segs, delta):
    """(B, N) indentation of each disk by each bar moved by ``delta`` along its normal (0
    where it does not press; only disks whose centre lies on the packing side of the
    segment's line and whose foot falls within it)."""
    out = np.zeros((len(segs), len(p)))
    for b, s in enumerate(segs):
        dist, along = _bar_geometry(p, s)
        out[b] = np.where(along & (dist > 0), np.maximum(r - (dist - delta[b]), 0.0), 0.0)
    return out


class _BarEnergy:
    """Harmonic disk energy (``jammed._Energy``) plus rigid bars: bar b sits at
    ``a_b + delta_b n_b`` (its line moved by delta along its normal), presses the disks whose
    foot falls within it with springs ``k_bar h^2 / 2`` (h = indentation) and is pushed by
    ``F_b``: x = disk positions, then the deltas."""

    def __init__(self, base, segs, force_int, k_bar):
        self.base = base
        self.segs = segs
        self.force = force_int
        self.k_bar = k_bar

    def __call__(self, x):
        nb = len(self.segs)
        p = x[:len(x) - nb].reshape(-1, 2)
        delta = x[len(x) - nb:]
        e, g = self.base(x[:len(x) - nb])
        g = g.reshape(-1, 2).copy()
        gd = np.zeros(nb)
        h = _indentation(p, self.base.r, self.segs, delta)
        for b, s in enumerate(self.segs):
            e += 0.5 * self.k_bar * float(h[b] @ h[b]) - self.force[b] * delta[b]
            g -= self.k_bar * h[b][:, None] * s["normal"][None, :]
            gd[b] = self.k_bar * h[b].sum() - self.force[b]
        return e, np.concatenate([g.ravel(), gd])
