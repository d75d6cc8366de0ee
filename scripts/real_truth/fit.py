"""Disk truth for the real frames: seeds, radial-ray edge fit, edits, flags, contact candidates.

Independent of photoelastic.detect: seeds come from cv2.HoughCircles only, and every centre and
radius comes from the fit below (docs/real_truth.md describes it).

The edge of a disk is the outermost strong intensity step between the disk material and what lies
outside it, located along radial rays as the sub-pixel maximum of the signed radial derivative of
a lightly smoothed edge image; a circle is fitted to those edge points with iterative outlier
rejection (rays that cross a contact, a fringe or an occluder give no edge or a wrong one).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

# --- per-set description -----------------------------------------------------------------------


@dataclass
class SetSpec:
    """How one frame set is fitted (scripts/real_truth/sets.py gives the values)."""

    name: str
    rmin: float
    rmax: float
    polarity: int              # +1: disk brighter than outside in the edge image, -1: darker
    edge_sigma: float = 1.0    # Gaussian smoothing of the edge image, px
    hough: list = field(default_factory=list)  # (dp, minDist/rmin, param1, param2) settings
    window: float = 0.25       # first pass: search r0 * (1 -/+ window)
    strong: float = 0.5        # an edge is 'strong' when its derivative is >= strong * ray max
    min_inliers: float = 0.5   # fraction of rays that must agree with the circle
    foot: float | None = 0.7  # edge = where the edge derivative has fallen to foot * its peak
    #                            on the outer side (the outer boundary of the blurred step);
    #                            None: the steepest point itself


# --- images -------------------------------------------------------------------------------------


def edge_image(img: np.ndarray, sigma: float) -> np.ndarray:
    f = img.astype(np.float64)
    return ndimage.gaussian_filter(f, sigma) if sigma > 0 else f


def hough_seeds(gray8: np.ndarray, spec: SetSpec) -> list[tuple[float, float, float]]:
    """Candidate circles from cv2.HoughCircles at the set's settings (union, not deduplicated)."""
    out: list[tuple[float, float, float]] = []
    blur = cv2.GaussianBlur(gray8, (0, 0), 1.5)
    for dp, md, p1, p2 in spec.hough:
        c = cv2.HoughCircles(blur, cv2.HOUGH_GRADIENT, dp=dp, minDist=md * spec.rmin,
                             param1=p1, param2=p2, minRadius=int(spec.rmin),
                             maxRadius=int(math.ceil(spec.rmax)))
        if c is not None:
            out.extend((float(x), float(y), float(r)) for x, y, r in c[0])
    return out


# --- the ray fit ------------------------------------------------------------------------------


def _circle_lsq(px: np.ndarray, py: np.ndarray) -> tuple[float, float, float]:
    """Algebraic (Kasa) fit refined by Gauss-Newton on the geometric distance."""
    a = np.column_stack([px, py, np.ones_like(px)])
    b = px * px + py * py
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    cx, cy = sol[0] / 2, sol[1] / 2
    r = math.sqrt(max(sol[2] + cx * cx + cy * cy, 1e-9))
    for _ in range(10):
        dx, dy = px - cx, py - cy
        d = np.hypot(dx, dy) + 1e-12
        res = d - r
        jac = np.column_stack([-dx / d, -dy / d, -np.ones_like(d)])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
        if np.abs(step).max() < 1e-4:
            break
    return float(cx), float(cy), float(r)


@dataclass
class Fit:
    """One fitted circle and the support of its edge."""

    x: float
    y: float
    r: float
    n_rays: int        # usable rays (inside the frame and not occluded)
    n_in: int          # rays whose edge agrees with the circle
    rms: float         # rms residual of the inliers, px
    contrast: float    # median edge strength of the inliers (edge-image units per px)

    @property
    def inlier_frac(self) -> float:
        """Fraction of the usable rays whose edge point lies on the circle."""
        return self.n_in / max(self.n_rays, 1)


def _ray_edges(e: np.ndarray, cx: float, cy: float, lo: np.ndarray, hi: np.ndarray,
               th: np.ndarray, pol: int, strong: float, usable,
               foot: float | None = None) -> tuple[np.ndarray, ...]:
    """Outermost strong edge along each ray between radii lo..hi: (theta, radius, strength)."""
    step = 0.25
    n = int(math.ceil((hi.max() + 12 - lo.min()) / step)) + 3   # room for the foot
    s = lo.min() + step * np.arange(n)
    xs = cx + np.cos(th)[:, None] * s[None, :]
    ys = cy + np.sin(th)[:, None] * s[None, :]
    prof = ndimage.map_coordinates(e, [ys.ravel(), xs.ravel()], order=1, mode="nearest")
    prof = prof.reshape(len(th), n)
    g = -pol * np.gradient(prof, step, axis=1)          # > 0 where disk -> outside
    inwin = (s[None, :] >= lo[:, None]) & (s[None, :] <= hi[:, None])
    g_w = np.where(inwin, g, -np.inf)
    out_t, out_r, out_g = [], [], []
    for k in range(len(th)):
        gk = g_w[k]
        gmax = gk.max()
        if not np.isfinite(gmax) or gmax <= 0:
            continue
        peaks = np.flatnonzero((gk[1:-1] >= gk[:-2]) & (gk[1:-1] > gk[2:])
                               & (gk[1:-1] >= strong * gmax)) + 1
        if len(peaks) == 0:
            continue
        p = peaks[-1]                                     # the outermost strong edge
        y0, y1, y2 = gk[p - 1], gk[p], gk[p + 1]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den < 0 and np.isfinite(den) else 0.0
        rk = s[p] + step * float(np.clip(off, -1, 1))
        if foot is not None:
            lvl = foot * y1
            q = p
            while q + 1 < n and np.isfinite(g[k, q + 1]) and g[k, q + 1] > lvl:
                q += 1
            if q + 1 >= n:
                continue
            # linear interpolation between q (above lvl) and q + 1 (at or below)
            a0, a1 = g[k, q], g[k, q + 1]
            rk = s[q] + step * float((a0 - lvl) / max(a0 - a1, 1e-12))
        ex, ey = cx + rk * math.cos(th[k]), cy + rk * math.sin(th[k])
        if not usable(ex, ey):
            continue
        out_t.append(th[k])
        out_r.append(rk)
        out_g.append(y1)
    return np.array(out_t), np.array(out_r), np.array(out_g)


def _edge_points(e, cx, cy, lo, hi, th, spec, usable):
    """Edge points on rays th between radii lo and hi (t, rho, g, x, y), or None (< 12)."""
    n = len(th)
    t, rr, gg = _ray_edges(e, cx, cy, np.full(n, lo), np.full(n, hi), th, spec.polarity,
                           spec.strong, usable, spec.foot)
    if len(t) < 12:
        return None
    return t, rr, gg, cx + rr * np.cos(t), cy + rr * np.sin(t)


def fit_disk(e: np.ndarray, seed: tuple[float, float, float], spec: SetSpec,
             usable=None, passes: int = 3) -> Fit | None:
    """Refine one seed circle on the edge image e; None when no consistent circle is found."""
    h, w = e.shape
    if usable is None:
        def usable(x, y):
            return -0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5
    cx, cy, r = seed
    nr = int(max(90, min(360, round(2 * math.pi * r / 1.5))))
    th = np.linspace(0, 2 * math.pi, nr, endpoint=False)
    fit = None
    for it in range(passes):
        half = spec.window * r if it == 0 else max(3.0, 0.08 * r)
        edges = _edge_points(e, cx, cy, max(r - half, 2.0), r + half, th, spec, usable)
        if edges is None:
            return None
        t, rr, gg, px, py = edges
        keep = np.ones(len(t), bool)
        for _ in range(6):
            if keep.sum() < 12:
                return None
            fx, fy, fr = _circle_lsq(px[keep], py[keep])
            res = np.hypot(px - fx, py - fy) - fr
            sig = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
            tol = min(max(0.8, 2.5 * sig), 1.5)      # px; capped: a disk's edge is sharp
            new = np.abs(res) <= tol
            if (new == keep).all():
                break
            keep = new
        if keep.sum() < 12:
            return None
        rms = float(np.sqrt(np.mean(res[keep] ** 2)))
        # rays that were usable at all: count the ones whose sample circle lies in the frame
        n_use = sum(1 for a in th if usable(fx + fr * math.cos(a), fy + fr * math.sin(a)))
        fit = Fit(fx, fy, fr, n_use, int(keep.sum()), rms, float(np.median(gg[keep])))
        if not (spec.rmin * 0.9 <= fr <= spec.rmax * 1.1):
            return None
        if math.hypot(fx - seed[0], fy - seed[1]) > 0.5 * seed[2]:
            return None
        cx, cy, r = fx, fy, fr
    return fit


def dedupe(fits: list[Fit], overlap: float = 0.8) -> list[Fit]:
    """Keep one fit per disk: fits whose centres are closer than overlap * (r1 + r2) claim the
    same material; the one whose edge is best supported (inlier fraction, then rms) is kept."""
    order = sorted(fits, key=lambda f: (-round(f.inlier_frac, 2), f.rms))
    kept: list[Fit] = []
    for f in order:
        if all(math.hypot(f.x - k.x, f.y - k.y) > overlap * (f.r + k.r) for k in kept):
            kept.append(f)
    return kept


def refit_until_stable(e, fits: list[Fit], spec, usable, rounds: int = 3) -> list[Fit]:
    """Refit each disk from its own fit until centres move < 0.05 px (fixes seeds far off)."""
    out = []
    for f in fits:
        cur = f
        for _ in range(rounds):
            nf = fit_disk(e, (cur.x, cur.y, cur.r), spec, usable, passes=1)
            if nf is None:
                break
            moved = math.hypot(nf.x - cur.x, nf.y - cur.y) + abs(nf.r - cur.r)
            cur = nf
            if moved < 0.05:
                break
        out.append(cur)
    return out


def refit_fixed_radius(e, f: Fit, r0: float, spec, usable, rounds: int = 4) -> Fit:
    """Centre-only fit with the radius fixed at r0 (monodisperse sets: a disk whose free radius
    is off the set's median because part of its outline is lost against a wall or the floor)."""
    cx, cy = f.x, f.y
    nr = int(max(90, min(360, round(2 * math.pi * r0 / 1.5))))
    th = np.linspace(0, 2 * math.pi, nr, endpoint=False)
    keep_n, rms, gmed = 0, float("nan"), float("nan")
    for _ in range(rounds):
        half = max(3.0, 0.08 * r0)
        edges = _edge_points(e, cx, cy, r0 - half, r0 + half, th, spec, usable)
        if edges is None:
            return f
        t, rr, gg, px, py = edges
        keep = np.ones(len(t), bool)
        for _ in range(6):
            for _ in range(8):                            # Gauss-Newton on the centre
                dx, dy = px[keep] - cx, py[keep] - cy
                d = np.hypot(dx, dy) + 1e-12
                jac = np.column_stack([-dx / d, -dy / d])
                step, *_ = np.linalg.lstsq(jac, -(d - r0), rcond=None)
                cx, cy = cx + step[0], cy + step[1]
            res = np.hypot(px - cx, py - cy) - r0
            new = np.abs(res) <= 1.5
            if (new == keep).all() or new.sum() < 12:
                break
            keep = new
        keep_n = int(keep.sum())
        rms = float(np.sqrt(np.mean(res[keep] ** 2)))
        gmed = float(np.median(gg[keep]))
    return Fit(float(cx), float(cy), float(r0), f.n_rays, keep_n, rms, gmed)


# --- edits ------------------------------------------------------------------------------------


def read_edits(path: Path) -> list[dict]:
    """edits.csv: action,x,y,r,reason. Lines starting with # are comments.

    delete  remove the fitted disk whose centre is nearest (x, y) (must be within its radius / 2)
    add     fit a disk from the seed (x, y, r) (a disk the seeds missed)
    fix     put the disk (x, y, r) in the table as given (hand-measured; used when no ray fit holds)
    adjust  replace the fitted disk nearest (x, y) by the given (x, y, r) (hand-measured)
    """
    rows = []
    if not path.is_file():
        return rows
    with path.open() as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    for row in csv.DictReader(lines):
        rows.append({"action": row["action"].strip(), "x": float(row["x"]), "y": float(row["y"]),
                     "r": float(row["r"]) if row.get("r", "").strip() else float("nan"),
                     "reason": row.get("reason", "").strip()})
    return rows


def apply_edits(e, fits: list[Fit], edits: list[dict], spec, usable) -> tuple[list[Fit], list[str]]:
    fits = list(fits)
    log = []
    for ed in edits:
        a, x, y, r = ed["action"], ed["x"], ed["y"], ed["r"]
        if a in ("delete", "adjust"):
            if not fits:
                raise ValueError(f"edit {ed}: no disk to {a}")
            d = [math.hypot(f.x - x, f.y - y) for f in fits]
            k = int(np.argmin(d))
            if d[k] > 0.5 * fits[k].r:
                raise ValueError(f"edit {ed}: no fitted disk within r/2 (nearest {d[k]:.1f} px)")
            old = fits.pop(k)
            if a == "adjust":
                fits.append(Fit(x, y, r, 0, 0, float("nan"), float("nan")))
            log.append(f"{a} ({old.x:.1f},{old.y:.1f},{old.r:.1f}): {ed['reason']}")
        elif a == "add":
            f = fit_disk(e, (x, y, r), spec, usable)
            if f is None:
                log.append(f"add FAILED, skipped ({x:.1f},{y:.1f},{r:.1f}): no ray fit; "
                           f"use 'fix' if the disk is real")
                continue
            f = refit_until_stable(e, [f], spec, usable)[0]
            if any(math.hypot(f.x - k.x, f.y - k.y) < 0.5 * k.r for k in fits):
                log.append(f"add DUPLICATE, skipped ({x:.1f},{y:.1f},{r:.1f}): the fit converged "
                           f"on a disk already in the table")
                continue
            fits.append(f)
            log.append(f"add ({f.x:.1f},{f.y:.1f},{f.r:.1f}): {ed['reason']}")
        elif a == "fix":
            fits.append(Fit(x, y, r, 0, 0, float("nan"), float("nan")))
            log.append(f"fix ({x:.1f},{y:.1f},{r:.1f}): {ed['reason']}")
        else:
            raise ValueError(f"edit {ed}: unknown action {a!r}")
    return fits, log


# --- flags ------------------------------------------------------------------------------------


def flags(x: float, y: float, r: float, shape: tuple[int, int],
          occluded: np.ndarray | None) -> tuple[bool, float]:
    """cut: the circle extends beyond the frame; visible: fraction of the disk's area inside the
    frame and not occluded, from a 0.5 px sample grid over the disk."""
    h, w = shape
    cut = bool(x - r < -0.5 or y - r < -0.5 or x + r > w - 0.5 or y + r > h - 0.5)
    g = np.arange(-r, r + 0.25, 0.5)
    gx, gy = np.meshgrid(x + g, y + g)
    inside = (gx - x) ** 2 + (gy - y) ** 2 <= r * r
    sx, sy = gx[inside], gy[inside]
    ix, iy = np.rint(sx).astype(int), np.rint(sy).astype(int)
    inf = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
    vis = inf.copy()
    if occluded is not None:
        vis[inf] &= ~occluded[iy[inf], ix[inf]]
    return cut, float(vis.mean())


def sort_disks(rows: list[dict]) -> list[dict]:
    """Stable disk order: by row band of one mean radius, then by x (ids are the order)."""
    if not rows:
        return rows
    band = float(np.mean([d["r"] for d in rows]))
    return sorted(rows, key=lambda d: (round(d["y"] / band), d["x"]))


# --- contacts ---------------------------------------------------------------------------------


def pair_candidates(disks, gap_frac: float = 0.1, region=None) -> list[tuple[int, int, float]]:
    """Pairs (i, j, gap) of disks whose surface gap is below gap_frac * the smaller radius."""
    out = []
    for i in range(len(disks)):
        for j in range(i + 1, len(disks)):
            a, b = disks[i], disks[j]
            if region is not None and not (region(a) and region(b)):
                continue
            d = math.hypot(a["x"] - b["x"], a["y"] - b["y"])
            gap = d - a["r"] - b["r"]
            if gap < gap_frac * min(a["r"], b["r"]):
                out.append((i, j, gap))
    return out


def wall_candidates(disks, walls: dict[int, float], gap_frac: float = 0.1,
                    region=None) -> list[tuple[int, int, float]]:
    """Disk-wall pairs (i, wall id, gap) with gap below gap_frac * r. walls: id -> inner face
    (x for -1/-2, y for -3/-4)."""
    out = []
    for i, a in enumerate(disks):
        if region is not None and not region(a):
            continue
        for wid, pos in walls.items():
            gap = {-1: a["x"] - a["r"] - pos, -2: pos - a["x"] - a["r"],
                   -3: a["y"] - a["r"] - pos, -4: pos - a["y"] - a["r"]}[wid]
            if gap < gap_frac * a["r"]:
                out.append((i, wid, gap))
    return out
