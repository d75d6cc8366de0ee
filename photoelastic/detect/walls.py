"""Straight walls of the cell: representation and geometry.

A wall is a half-plane boundary: a point on its inner face and the unit normal that
points into the packing. Wall ids are negative so they can share the ``j`` column of
``contacts.csv`` with disk ids (-1, -2, ...). :func:`detect_walls` finds axis-aligned
walls from the packing's aligned extreme disks or from long straight steps in the image;
:func:`walls_from_options` turns the ``[walls]`` config section into a list of walls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from photoelastic._shared.images import diff_sigma


@dataclass(frozen=True)
class Wall:
    """A straight wall: ``id`` < 0, point (x0, y0) on its inner face, inward unit normal."""

    id: int
    x0: float
    y0: float
    nx: float
    ny: float
    name: str = ""

    def __post_init__(self) -> None:
        if self.id >= 0:
            raise ValueError(f"wall id must be negative, got {self.id}")
        n = float(np.hypot(self.nx, self.ny))
        if not np.isfinite(n) or n == 0:
            raise ValueError(f"wall {self.id}: normal ({self.nx}, {self.ny}) is not a direction")
        object.__setattr__(self, "nx", self.nx / n)
        object.__setattr__(self, "ny", self.ny / n)

    def distance(self, x, y):
        """Signed distance (px) of points from the inner face, positive inside the packing."""
        return (np.asarray(x) - self.x0) * self.nx + (np.asarray(y) - self.y0) * self.ny

    def foot(self, x, y):
        """Closest points on the wall line to (x, y): arrays (xf, yf)."""
        d = self.distance(x, y)
        return np.asarray(x) - d * self.nx, np.asarray(y) - d * self.ny


def box_walls(*, left: float | None = None, right: float | None = None,
              top: float | None = None, bottom: float | None = None) -> list[Wall]:
    """Axis-aligned walls of a box (inner faces, px). Ids: left -1, right -2, top -3, bottom -4."""
    out = []
    if left is not None:
        out.append(Wall(-1, float(left), 0.0, 1.0, 0.0, "left"))
    if right is not None:
        out.append(Wall(-2, float(right), 0.0, -1.0, 0.0, "right"))
    if top is not None:
        out.append(Wall(-3, 0.0, float(top), 0.0, 1.0, "top"))
    if bottom is not None:
        out.append(Wall(-4, 0.0, float(bottom), 0.0, -1.0, "bottom"))
    return out


# --------------------------------------------------------------------------------------
# walls found in the image
# --------------------------------------------------------------------------------------

_SIDES = {  # id, name, axis of the wall coordinate (0 = x, 1 = y), +1/-1: packing side
    "left": (-1, 0, +1), "right": (-2, 0, -1), "top": (-3, 1, +1), "bottom": (-4, 1, -1)}


def _aligned_rims(pos, r, inward, *, align_tol, min_disks):
    """Face coordinate where several extreme disks line up, or None.

    Disks pressed against a straight wall have their rims on one line: when at least
    ``min_disks`` rims lie within ``align_tol`` px of the most extreme one, their median
    is the face (a packing's free surface is not that flat).
    """
    rim = pos - r if inward > 0 else -(pos + r)
    ext = float(np.min(rim))
    near = rim[rim <= ext + align_tol]
    if len(near) < min_disks:
        return None
    face = float(np.median(near))
    return face if inward > 0 else -face


def _image_step(img, axis, inward, lo, hi, o0, o1, sigma, *, min_step, min_support):
    """The straight step nearest the packing with its peak in lo..hi (px), or None.

    Returns (coordinate, step) with the coordinate to sub-pixel.
    """
    h, w = img.shape
    n_pos = w if axis == 0 else h
    pad = 4  # the profile extends past the window so a peak at its edge is a peak
    a0 = int(np.floor(max(lo - pad, 2)))
    a1 = int(np.ceil(min(hi + pad, n_pos - 3)))
    if a1 - a0 < 4 or o1 - o0 < 8:
        return None
    band = img[o0:o1 + 1, a0 - 2:a1 + 3] if axis == 0 else img[a0 - 2:a1 + 3, o0:o1 + 1].T
    n = a1 - a0 + 1
    # band column b is coordinate a0 - 2 + b; profile column k is coordinate a0 + k. The
    # step I(c - 2) - I(c + 2) is taken on every line, oriented towards the packing
    step = (band[:, 0:n] - band[:, 4:4 + n]) * (-inward)
    med = np.median(step, axis=0)
    amp = np.abs(med)
    rng_band = float(np.subtract(*np.quantile(band, [0.98, 0.02])))
    if not rng_band > 0 or not amp.any():
        return None
    coord = a0 + np.arange(n)
    peaks = np.flatnonzero((amp[1:-1] >= amp[:-2]) & (amp[1:-1] >= amp[2:])) + 1
    peaks = peaks[(coord[peaks] >= lo - 0.5) & (coord[peaks] <= hi + 0.5)]
    if peaks.size == 0:
        return None
    strong = peaks[amp[peaks] >= 0.5 * amp[peaks].max()]
    # the inner face is the strong step nearest the packing
    k = int(strong.max() if inward > 0 else strong.min())
    hstep = float(med[k])
    if abs(hstep) < min_step * rng_band:
        return None
    # a wall runs the whole length: the step must show, with its sign and at least half
    # its size, in most of 8 stretches along it (disks and texture only in a few)
    seg = np.array_split(step[:, k], 8)
    ok = [np.median(q) * np.sign(hstep) >= 0.5 * abs(hstep) for q in seg if q.size]
    noise = 5.0 * sigma * np.sqrt(2.0) / np.sqrt(step.shape[0])
    if np.mean(ok) < min_support or abs(hstep) < noise:
        return None
    a, b, c = amp[k - 1], amp[k], amp[k + 1]
    den = a - 2 * b + c
    frac = float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0
    return a0 + k + frac, hstep


def _side_wall(img, disks_xyr, side, *, search, min_step, min_support, sigma, align_tol,
               min_disks):
    """One axis-aligned wall near the packing's extreme disks, or None."""
    wid, axis, inward = _SIDES[side]
    x, y, r = disks_xyr
    h, w = img.shape
    rbar = float(np.mean(r))
    pos = x if axis == 0 else y
    other = y if axis == 0 else x
    n_other = h if axis == 0 else w
    o0 = int(max(np.floor(np.min(other - r)), 0))
    o1 = int(min(np.ceil(np.max(other + r)), n_other - 1))
    geo = _aligned_rims(pos, r, inward, align_tol=align_tol * rbar, min_disks=min_disks)
    if geo is not None:
        # the rims of the disks pressed on the wall locate its face better than any
        # step in the image near them (the packing's own edge makes one there too)
        face = geo
    else:
        ext = float(np.min(pos - r)) if inward > 0 else float(np.max(pos + r))
        lo, hi = ((ext - search * rbar, ext + 0.1 * rbar) if inward > 0
                  else (ext - 0.1 * rbar, ext + search * rbar))
        found = _image_step(img, axis, inward, lo, hi, o0, o1, sigma, min_step=min_step,
                            min_support=min_support)
        face = found[0] if found is not None else None
    if face is None:
        return None
    if axis == 0:
        return Wall(wid, float(face), 0.0, float(inward), 0.0, side)
    return Wall(wid, 0.0, float(face), 0.0, float(inward), side)


def detect_walls(image: np.ndarray, disks, *, sides=("left", "right", "top", "bottom"),
                 search: float = 0.6, min_step: float = 0.08, min_support: float = 0.75,
                 align_tol: float = 0.1, min_disks: int = 3) -> list[Wall]:
    """Axis-aligned cell walls: long straight steps in the image just outside the packing.

    Per side, two kinds of evidence. *Disks*: when at least ``min_disks`` of the
    extreme disks have their rims within ``align_tol`` mean radii of the most extreme
    rim, they are pressed against a straight wall, and the median of those rims is its
    face (the disks' fitted edges locate the face better than any image step next to
    them, where the packing's own edge makes a step too). *Image*, otherwise: across a
    band running along the packing's extreme disks, from ``search`` mean radii outside
    their rims to 0.1 inside, the step ``I(c - 2) - I(c + 2)`` is taken on every line
    and its median over the lines (robust to the disks, which cover only part of the
    wall's length) is the wall profile; the wall is the strong step (a local peak at
    least half the largest) nearest the packing, to sub-pixel by a parabola, kept when
    the step is at least ``min_step`` of the band's intensity range (2nd-98th
    percentiles) and shows (same sign, at least half its size, as the median of a
    stretch) in at least ``min_support`` of 8 stretches along the wall. Either sign of
    step is a wall, and the test is a ratio of intensities of one image: polarity, gain
    and offset do not matter.

    Parameters
    ----------
    image : (H, W) float image in which the walls show (the particle image usually);
        (H, W, C) is averaged over C.
    disks : DataFrame with columns x, y, r (px) of the packing.
    sides : which walls to look for.
    search : how far outside the extreme disks' rims to look without aligned disks,
        in mean radii.
    min_step, min_support : acceptance of an image step (see above).
    align_tol, min_disks : the aligned-rims test (see above).

    Returns
    -------
    list of :class:`Wall`, ids -1 left, -2 right, -3 top, -4 bottom, with a point
    (x0, y0) on the inner face (px) and the normal into the packing; empty when none
    is found.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    if img.ndim != 2:
        raise ValueError(f"detect_walls expects a 2-D image, got shape {img.shape}")
    unknown = set(sides) - set(_SIDES)
    if unknown:
        raise ValueError(f"detect_walls: unknown side(s) {sorted(unknown)} "
                         f"(use {', '.join(_SIDES)})")
    if len(disks) == 0:
        return []
    fin = np.isfinite(img)
    if not fin.all():
        img = np.where(fin, img, np.median(img[fin]) if fin.any() else 0.0)
    x = disks["x"].to_numpy(dtype=np.float64)
    y = disks["y"].to_numpy(dtype=np.float64)
    r = disks["r"].to_numpy(dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)   # as find_contacts
    x, y, r = x[ok], y[ok], r[ok]
    if not len(x):
        return []
    # pixel noise from horizontal differences (MAD), for the support test
    d = np.diff(img[::4], axis=1).ravel()
    sigma = diff_sigma(d)
    out = []
    for side in _SIDES:
        if side in sides:
            wall = _side_wall(img, (x, y, r), side, search=search, min_step=min_step,
                              min_support=min_support, sigma=sigma, align_tol=align_tol,
                              min_disks=min_disks)
            if wall is not None:
                out.append(wall)
    return out


def walls_from_options(*, mode: str, left: float | None = None, right: float | None = None,
                       top: float | None = None, bottom: float | None = None,
                       image: np.ndarray | None = None, disks=None) -> list[Wall]:
    """The walls of a run, from the ``[walls]`` options.

    mode "none": no walls. "config": the sides given (inner faces, px). "detect":
    :func:`detect_walls` on ``image`` around ``disks``; a side given explicitly replaces
    the detected one.
    """
    given = box_walls(left=left, right=right, top=top, bottom=bottom)
    if mode == "none":
        return []
    if mode == "config":
        if not given:
            raise ValueError("walls.mode = 'config' needs at least one of walls.left, "
                             "walls.right, walls.top, walls.bottom")
        return given
    if mode == "detect":
        if image is None or disks is None:
            raise ValueError("walls.mode = 'detect' needs the image and the disks")
        found = {w.id: w for w in detect_walls(image, disks)}
        found.update({w.id: w for w in given})
        return [found[k] for k in sorted(found, reverse=True)]
    raise ValueError(f"walls.mode must be 'none', 'config' or 'detect', got {mode!r}")
