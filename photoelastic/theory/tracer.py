"""Tracing the characteristic curves of a load through the P field: grain by grain or on the smoothed field."""

from __future__ import annotations

import logging
import math
import numpy as np
import pandas as pd
from scipy.spatial import cKDTree
from photoelastic import schema as S
from photoelastic.theory.field import sample_field, smoothed_field
from photoelastic.theory.network import Network, build_network, infer_walls
from photoelastic.theory.eigenform import INWARD_X, INWARD_Y, _align, _directions1, directions, split_load
from photoelastic.theory.loads import _containing, _inward_or_none

log = logging.getLogger(__name__)


A_PLUS, A_MINUS, TENSION, FLAG = S.A_PLUS, S.A_MINUS, S.TENSION, S.FLAG


#: field mode: a ray whose median coherence of the smoothed field is below this is warned
#: about (the field there is mostly cancelled orientations, THEORY 1)
LOW_COHERENCE = 0.5


class _Tracer:
    """Shared state for tracing one frame (grain mode or smoothed-field mode)."""

    def __init__(self, disks, fabric, walls, network, *, field, elliptic, max_steps, step,
                 smooth_width, degenerate_tol=1e-3):
        self.net = network
        self.active_rows = np.flatnonzero(np.diff(network.ring_ptr[:network.n_grains + 1]) > 0)
        self.active_tree = cKDTree(network.xy[self.active_rows]) if len(self.active_rows) else None
        self.xy = disks[[S.X, S.Y]].to_numpy(float)
        self.r = disks[S.R].to_numpy(float)
        self.ids = disks[S.ID].to_numpy(np.int64)
        self.d = 2.0 * float(self.r.mean())
        self.h = step * self.d
        self.tree = cKDTree(self.xy)
        # Safe radius: points closer to centre g than this lie in g and in no other disk
        # (a lower bound using the k nearest centres, and r_max beyond them).
        k = min(9, len(self.r))
        if k > 1:
            dist, idx = self.tree.query(self.xy, k=k)
            reach = np.min(dist[:, 1:] - self.r[idx[:, 1:]], axis=1)
            reach = np.minimum(reach, dist[:, -1] - self.r.max())
            self.safe = np.minimum(self.r, reach)
        else:
            self.safe = self.r.copy()
        self.rmax = float(self.r.max())
        self.eps = 1e-9 * self.d  # lengths below this are round-off
        self.void_reach = 2.0 * self.d  # longest void crossing inside the packing
        self.start_reach = 1.5 * self.d  # gap allowed between the load point and a grain
        if field == "grain":
            self._overlaps()
        self.regime = fabric[S.REGIME].to_numpy()
        P = fabric[[S.PXX, S.PXY, S.PYY]].to_numpy(float)
        self.tp, self.tm, _ = directions(P[:, 0], P[:, 1], P[:, 2])
        self.walls = walls or []
        self.field_mode = field
        self.elliptic = elliptic
        self.max_steps = max_steps
        self.tol = degenerate_tol
        if field == "smooth":
            self.field = smoothed_field(disks, fabric, width=smooth_width)
            f = self.field
            self.fgrid = np.stack([f["pxx"], f["pxy"], f["pyy"]], axis=-1)
            area = fabric[S.AREA].to_numpy(float)
            self.pscale = float(np.nanmedian(np.abs(area))) if np.isfinite(area).any() else 1.0

    def locate(self, p, hint: int = -1):
        """Grain containing p (-1 if none) and the gap to the nearest surface (px).

        ``hint``: a grain to test first (the previous step's). Within its "safe" radius
        (inside it and inside no other disk) the answer is the same as the tree query's,
        which a quarter-diameter step usually does not leave.
        """
        if hint >= 0:
            dx, dy = p[0] - self.xy[hint, 0], p[1] - self.xy[hint, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            if dist < self.safe[hint]:
                return hint, dist - self.r[hint]
        return _containing(self.tree, self.r, p)

    def open_face(self, p) -> bool:
        """Is a point between grains in an unbounded face (outside the packing)?"""
        if self.active_tree is None:
            return True
        _, k = self.active_tree.query(p)
        f = self.net.face_near(int(self.active_rows[k]), p[0], p[1])
        return f < 0 or not bool(self.net.face_bounded[f])

    def outside(self, p, gap, g=-1, entered=True, travelled=0.0):
        """Why a ray must stop at p (None to go on)."""
        if gap > 0.5 * self.d:
            return "outside"
        if g < 0:
            # Before the ray has entered a grain it may cross the gap at the load point.
            if entered and self.open_face(p):
                return "outside"
            if not entered and travelled > 1.5 * self.d:
                return "outside"
        return None

    def field_dir(self, p):
        """Field characteristics at p: (tp, tm, regime); bilinear like sample_field."""
        f, G = self.field, self.fgrid
        cx = (p[0] - f["x"][0]) / f["step"]
        cy = (p[1] - f["y"][0]) / f["step"]
        ny, nx = G.shape[:2]
        if not (0 <= cx <= nx - 1 and 0 <= cy <= ny - 1):
            return None, None, "outside"
        i, j = min(int(cx), nx - 2), min(int(cy), ny - 2)
        ax, ay = cx - i, cy - j
        v = ((1 - ay) * ((1 - ax) * G[j, i] + ax * G[j, i + 1])
             + ay * ((1 - ax) * G[j + 1, i] + ax * G[j + 1, i + 1]))
        pxx, pxy, pyy = float(v[0]), float(v[1]), float(v[2])
        if not (math.isfinite(pxx) and math.isfinite(pxy) and math.isfinite(pyy)):
            return None, None, "outside"
        if math.sqrt(pxx**2 + 2 * pxy**2 + pyy**2) <= self.tol * self.pscale:
            return None, None, S.DEGENERATE
        t = _directions1(pxx, pxy, pyy)
        return (t[0], t[1], S.HYPERBOLIC) if t is not None else (None, None, S.ELLIPTIC)

    def start(self, p, n_in):
        """Characteristics at the load: the grain holding the load point when it is
        hyperbolic, else the next hyperbolic grain inwards (or field point)."""
        if self.field_mode == "smooth":
            for k in range(int(3 * self.d / self.h) + 1):
                q = p + k * self.h * n_in
                tp, tm, reg = self.field_dir(q)
                if reg == S.HYPERBOLIC:
                    return tp, tm, self.locate(q)[0]
            return None, None, -1
        dist, idx = self.tree.query(p, k=min(12, len(self.r)))
        dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
        # the loaded grain is the one of least power |p - c|^2 - r^2 (the tracer's cells;
        # ~0 on its own rim), not the nearest centre: near a contact with a smaller disk
        # that centre is the neighbour's (17 % of rim points of jammed scenes), whose P
        # then set the first segment and the load split
        power = dist * dist - self.r[idx] ** 2
        first = True
        for k in np.argsort(power, kind="stable"):
            g, dd = int(idx[k]), float(dist[k])
            ok = self.regime[g] == S.HYPERBOLIC and np.isfinite(self.tp[g]).all()
            inward = first or (self.xy[g] - p) @ n_in > 0
            first = False
            if dd <= 3 * self.d and ok and inward:
                return self.tp[g], self.tm[g], g
        return None, None, -1

    def wall_hit(self, p, q):
        """First point where the segment p -> q meets a wall face going out, or None."""
        v = q - p
        n = math.hypot(v[0], v[1])
        if not n > 0:
            return None
        t = self.wall_ahead(p, v / n, n)
        return None if t is None else p + (t / n) * v

    def _row(self, step, p, g, regime, flag):
        return (step, float(p[0]), float(p[1]), int(self.ids[g]) if g >= 0 else -1, regime, flag)

    # --- grain mode: exact, event-driven ----------------------------------------------
    # A point belongs to the grain of least power |p - c|^2 - r^2 when that power is <= 0
    # (the power cell of its disk, clipped to the disk); otherwise it is in a void. Cells
    # are convex, so a straight ray leaves one through its circle or through the radical
    # line of an overlapping neighbour, found in closed form: the direction changes
    # exactly on a cell boundary and the curve does not depend on any step length.

    def _overlaps(self):
        """CSR lists of the disks overlapping each disk (their radical lines bound the cell)."""
        n = len(self.r)
        pairs = (self.tree.query_pairs(2.0 * float(self.r.max()), output_type="ndarray")
                 if n > 1 else np.zeros((0, 2), int))
        if len(pairs):
            dc = np.hypot(*(self.xy[pairs[:, 0]] - self.xy[pairs[:, 1]]).T)
            pairs = pairs[dc < self.r[pairs[:, 0]] + self.r[pairs[:, 1]]]
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        order = np.argsort(a, kind="stable")
        self.nb = b[order]
        self.nb_ptr = np.concatenate([[0], np.cumsum(np.bincount(a, minlength=n))])
        # Relative to the grain's own centre (no cancellation of large coordinates):
        # pow_g - pow_k at c_g + w is nb_c + 2 nb_e . w.
        ga = a[order]
        self.nb_e = self.xy[self.nb] - self.xy[ga]
        self.nb_c = self.r[self.nb] ** 2 - self.r[ga] ** 2 - np.einsum(
            "ij,ij->i", self.nb_e, self.nb_e)

    def power_locate(self, p):
        """(grain row or -1, gap to the nearest surface px): least power, ties to lower rows."""
        k = min(8, len(self.r))
        dist, idx = self.tree.query(p, k=k)
        dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
        pw = dist**2 - self.r[idx] ** 2
        best = np.flatnonzero(pw == pw.min())
        g = int(idx[best].min())
        gap = float(np.min(dist - self.r[idx]))
        return (g if pw.min() <= 0 else -1), gap

    def cell_exit(self, g, p, d, ignore=-1):
        """Where the ray p + t d leaves grain g's cell: (t px, next grain row or -1 = void).

        ``ignore``: a neighbour whose radical line the ray runs along (a slide)."""
        c = self.xy[g]
        wx, wy = p[0] - c[0], p[1] - c[1]
        b = wx * d[0] + wy * d[1]
        disc = b * b - (wx * wx + wy * wy - self.r[g] ** 2)
        t_best, nxt = max(-b + math.sqrt(disc), 0.0) if disc > 0 else 0.0, -1
        lo, hi = self.nb_ptr[g], self.nb_ptr[g + 1]
        if hi > lo:
            nb, e = self.nb[lo:hi], self.nb_e[lo:hi]
            slope = 2.0 * (e @ d)
            # f = pow_g - pow_k at p, linear in t; the ray leaves when it turns positive.
            f0 = self.nb_c[lo:hi] + 2.0 * (e @ np.array([wx, wy]))
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where((slope > 0) & (nb != ignore), -f0 / slope, np.inf)
            k = int(np.argmin(t))
            if t[k] < t_best:
                t_best, nxt = max(float(t[k]), 0.0), int(nb[k])
        return t_best, nxt

    def void_entry(self, p, d, reach, skip=-1):
        """First disk the ray p + t d enters within ``reach`` px: (t px, row) or (inf, -1)."""
        mid = p + 0.5 * reach * d
        cand = np.asarray(self.tree.query_ball_point(mid, 0.5 * reach + self.rmax), int)
        if len(cand) == 0:
            return math.inf, -1
        w = p - self.xy[cand]
        b = w @ d
        disc = b * b - (np.einsum("ij,ij->i", w, w) - self.r[cand] ** 2)
        ok = disc > 0
        if not ok.any():
            return math.inf, -1
        sq = np.sqrt(np.where(ok, disc, 0.0))
        t_in, t_out = -b - sq, -b + sq
        # A real crossing ahead: a chord of non-zero length that ends in front of p
        # (tangent rays and the disk just left are not entries).
        ok &= (t_out - t_in > self.eps) & (t_out > self.eps) & (cand != skip)
        t_in = np.where(ok, np.maximum(t_in, 0.0), np.inf)
        k = int(np.argmin(t_in))
        return (float(t_in[k]), int(cand[k])) if t_in[k] <= reach else (math.inf, -1)

    def wall_ahead(self, p, d, t_max):
        """First wall face the ray meets for t <= t_max: t (px) or None."""
        best = None
        for w in self.walls:
            a = float(w.distance(p[0], p[1]))
            rate = d[0] * w.nx + d[1] * w.ny
            # Behind the face already (a load beyond a wall) the ray may only come in.
            if rate < 0 or (a < -self.eps and rate <= 0):
                t = max(a, 0.0) / -rate if rate < 0 else 0.0
                if t <= t_max and (best is None or t < best):
                    best = t
        return best

    def _cycles(self, a, b, d_b) -> bool:
        """Would the ray, just across the radical line from grain a into b with direction
        d_b, bounce back into a and from there straight back into b (a 2-cycle)?"""
        e = self.xy[b] - self.xy[a]
        tol = 1e-12 * math.hypot(e[0], e[1])
        if not float(e @ d_b) < -tol:
            return False  # b's characteristic leads on, away from a
        if self.regime[a] == S.HYPERBOLIC and np.isfinite(self.tp[a]).all():
            d_a = _align(d_b, self.tp[a], self.tm[a])
            return float(e @ d_a) > tol
        return False  # back into a, straight on (a reflection off the interface)

    def slide(self, a, b, p, d_in, d_out):
        """Sliding along the radical line of grains a -> b when b's characteristic leads
        straight back into a (both sides push into the interface): the limit of a
        zig-zag across it as the step goes to 0. Returns (u, t, next row) or None."""
        e = self.xy[b] - self.xy[a]
        tau = np.array([-e[1], e[0]]) / math.hypot(e[0], e[1])
        s = float(tau @ (d_in + d_out))
        if abs(s) <= 1e-12:
            return None  # head-on: no way along the interface
        u = tau if s > 0 else -tau
        t1, n1 = self.cell_exit(a, p, u, ignore=b)
        t2, n2 = self.cell_exit(b, p, u, ignore=a)
        # The slide ends where the line leaves either cell: into a third grain, or into
        # the void at the end of the lens of the two disks.
        if t1 <= t2:
            return u, t1, (n1 if n1 != b else -1)
        return u, t2, (n2 if n2 != a else -1)

    def run_grain(self, p0, d0):
        rows, inside, crossings, stop = [], False, [], "max_steps"
        p, d = p0.copy(), d0.copy()
        g, _ = self.power_locate(p)
        entered = g >= 0
        reg0 = self.regime[g] if g >= 0 else ""
        flag0 = "start" if reg0 in (S.HYPERBOLIC, "") else f"start|{reg0}"
        rows.append(self._row(0, p, g, reg0, flag0))
        came_from = -1
        pending = None  # a slide decided on entering the current grain
        seen = set()
        k = 0
        while k < self.max_steps:
            if pending is not None:
                d, t, nxt = pending
                pending = None
                reach = t
            elif g >= 0:
                t, nxt = self.cell_exit(g, p, d)
                reach = t
            else:
                reach = self.void_reach if entered else self.start_reach
                t, nxt = self.void_entry(p, d, reach, skip=came_from)
            tw = self.wall_ahead(p, d, t if math.isfinite(t) else reach)
            if tw is not None:
                k += 1
                rows.append(self._row(k, p + tw * d, -1, "", "wall"))
                stop = "wall"
                break
            outside = not math.isfinite(t)  # no grain ahead within reach
            if g < 0 and not outside:
                m = p + 0.5 * t * d  # the void's middle tells the packing from the outside
                outside = (self.power_locate(m)[1] > 0.5 * self.d
                           or (entered and self.open_face(m)))
            if outside:
                stop = "outside"
                if rows[-1][5] == "void":  # the exit point is where the ray left the packing
                    rows[-1] = rows[-1][:5] + ("outside",)
                break
            via_line = g >= 0 and nxt >= 0  # crossing a radical line between two grains
            came_from, g, p = g, nxt, p + t * d
            if g < 0:
                k += 1
                rows.append(self._row(k, p, -1, "", "void"))
                continue
            k += 1
            entered = True
            reg = self.regime[g]
            flag = ""
            if reg == S.HYPERBOLIC and np.isfinite(self.tp[g]).all():
                inside = True
                d_new = _align(d, self.tp[g], self.tm[g])
                if via_line and self._cycles(came_from, g, d_new):
                    pending = self.slide(came_from, g, p, d, d_new)
                    if pending is None:
                        rows.append(self._row(k, p, g, reg, "trapped"))
                        stop = "trapped"
                        break
                    flag = "slide"
                d = d_new
            elif reg == S.ELLIPTIC:
                inside = True
                flag = "elliptic"
                if not crossings or crossings[-1] != int(self.ids[g]):
                    crossings.append(int(self.ids[g]))     # disk ids, as documented
            elif reg == S.BOUNDARY:
                flag = "boundary"
                if inside:
                    rows.append(self._row(k, p, g, reg, flag))
                    stop = "boundary"
                    break
            else:
                flag = reg  # degenerate or rattler: straight on
                inside = inside or reg == S.DEGENERATE
            rows.append(self._row(k, p, g, reg, flag))
            if reg == S.ELLIPTIC and self.elliptic == "stop":
                stop = "elliptic"
                break
            # A closed orbit (the characteristics can circulate among a few grains): the
            # same grain entered at the same point in the same direction again.
            q = 1e-7 * self.d
            key = (g, round(p[0] / q), round(p[1] / q), round(d[0] * 1e7), round(d[1] * 1e7))
            if key in seen:
                stop = "cycle"
                break
            seen.add(key)
        return rows, stop, crossings

    def _rk4(self, p, d):
        """One aligned RK4 step through the field; None if a stage leaves hyperbolic P."""
        h = self.h
        ks = []
        prev = d
        for c, base in ((0.0, None), (0.5, 0), (0.5, 1), (1.0, 2)):
            q = p if base is None else p + c * h * ks[base]
            tp, tm, reg = self.field_dir(q)
            if reg != S.HYPERBOLIC:
                return None
            prev = _align(prev, tp, tm)
            ks.append(prev)
        v = (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3]) / 6.0
        return p + h * v, v / np.hypot(*v)

    def _bisect(self, p, d):
        """Fraction of a straight step from p along d where the field stops being hyperbolic."""
        lo, hi = 0.0, 1.0
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            if self.field_dir(p + mid * self.h * d)[2] == S.HYPERBOLIC:
                lo = mid
            else:
                hi = mid
        return hi

    def run_field(self, p0, d0):
        rows, crossings, stop = [], [], "max_steps"
        p, d = p0.copy(), d0.copy()
        g, _ = self.locate(p)
        entered = g >= 0
        reg0 = self.field_dir(p)[2]
        flag0 = "start" if reg0 == S.HYPERBOLIC else f"start|{reg0}"
        rows.append(self._row(0, p, g, reg0, flag0))
        off = False  # currently in a non-hyperbolic stretch of the field
        for k in range(1, self.max_steps + 1):
            res = self._rk4(p, d)
            if res is not None:
                q, v = res
                reg = S.HYPERBOLIC
            else:
                # Event on this step: stop at the crossing (bisection on the straight step)
                # or, once past it, carry straight on.
                q = p + (self.h if off else self._bisect(p, d) * self.h) * d
                tp, tm, reg = self.field_dir(q)
                v = _align(d, tp, tm) if reg == S.HYPERBOLIC else d
            if reg == "outside":
                stop = "outside"
                break
            hit = self.wall_hit(p, q)
            if hit is not None:
                rows.append(self._row(k, hit, -1, "", "wall"))
                stop = "wall"
                break
            g, gap = self.locate(q, g)
            why = self.outside(q, gap, g, entered, k * self.h)
            if why:
                stop = why
                break
            entered = entered or g >= 0
            if reg == S.ELLIPTIC and not off:
                crossings.append(k)
            off = reg != S.HYPERBOLIC
            p, d = q, v
            rows.append(self._row(k, p, g, reg, "" if reg == S.HYPERBOLIC else reg))
            if reg == S.ELLIPTIC and self.elliptic == "stop":
                stop = "elliptic"
                break
        return rows, stop, crossings


def _no_trace_info(load: int) -> dict:
    """Per-load record of a load that was not traced (no characteristic direction)."""
    return {S.LOAD: load, A_PLUS: float("nan"), A_MINUS: float("nan"), TENSION: False,
            "split": "no_direction", "start_disk": -1, "theta_deg": float("nan"),
            "stop_plus": "no_direction", "stop_minus": "no_direction",
            "elliptic_plus": [], "elliptic_minus": []}


def trace(disks: pd.DataFrame, contacts: pd.DataFrame, fabric: pd.DataFrame,
          loads: pd.DataFrame, *, walls=None, field: str = "grain", elliptic: str = "straight",
          max_steps: int = 400, step: float = 0.25, smooth_width: float = 2.0,
          network: Network | None = None, degenerate_tol: float = 1e-3) -> pd.DataFrame:
    """Trace both characteristic branches from every load point.

    Parameters
    ----------
    disks, contacts : the frame's tables (px).
    fabric : DataFrame from :func:`photoelastic.fabric.fabric_tensors` (same disk order).
    loads : DataFrame ``load, x, y, fx, fy`` (+ ``inx, iny`` inward normal, from
        :func:`resolve_loads`; computed with :func:`inward_normal` when absent).
    walls : list of Wall, optional; rays stop at walls (inferred from wall contacts
        when None).
    field : {"grain", "smooth"}
        Per-grain P (default) or the Gaussian-smoothed field of width ``smooth_width``
        mean diameters.
    elliptic : {"straight", "stop"}
        Policy in elliptic grains (see module docstring); every crossing is flagged.
    max_steps : int
        Largest number of rows (events in grain mode, RK4 steps in field mode) per branch.
    step : float
        RK4 step of the smoothed-field mode, mean disk diameters. Grain mode is exact
        (bends on grain boundaries) and does not use it.
    degenerate_tol : float
        Field mode: the smoothed P is degenerate where its Frobenius norm is below this
        fraction of the field's scale (grain mode takes the regimes of ``fabric``, which
        ``fabric_tensors`` classified with its own ``degenerate_tol``).
    network : Network, optional
        The frame's network (built from disks and contacts when None); it tells a void
        inside the packing (a loop) from the outside (an unbounded face).

    Returns
    -------
    DataFrame ``load, branch, step, x, y, disk, regime, flag`` (curves.csv); ``disk`` is
    -1 between grains. Rays are oriented into the packing (t . n_in > 0). The rows of
    a branch whose A < 0 (load outside the wedge) carry the flag ``tension`` too
    (flags joined with "|"). ``DataFrame.attrs["loads"]`` holds one dict per load:
    ``load, A+, A-, tension, split, start_disk, theta_deg`` (half-angle of the wedge;
    ``split`` says why A+- may be NaN: ``"ok"``, ``"parallel"`` rays, ``"no_direction"``),
    ``stop_plus, stop_minus`` (why each branch ended: ``outside, wall, boundary,
    elliptic, cycle, trapped, max_steps, no_direction``) and ``elliptic_plus,
    elliptic_minus`` (elliptic crossings: grain ids, or step numbers in field mode);
    field mode also ``coherence_plus, coherence_minus``: the median coherence of the
    smoothed field along each ray (a warning below ``LOW_COHERENCE``).
    """
    if field not in ("grain", "smooth"):
        raise ValueError(f"field must be 'grain' or 'smooth', got {field!r}")
    if elliptic not in ("straight", "stop"):
        raise ValueError(f"elliptic policy must be 'straight' or 'stop', got {elliptic!r}")
    if not step > 0 or max_steps < 0:
        raise ValueError(f"need step > 0 diameters and max_steps >= 0, got {step}, {max_steps}")
    if len(fabric) != len(disks):
        raise ValueError("fabric and disks tables differ in length")
    if walls is None and len(contacts) and (contacts[S.J].to_numpy() < 0).any():
        walls = infer_walls(disks, contacts)
    net = network if network is not None else build_network(disks, contacts, walls=walls)
    if len(net.ids) != len(disks):
        raise ValueError("network was built from a different disks table")
    for col in (S.LOAD, S.X, S.Y, S.FX, S.FY):
        if col not in loads.columns:
            raise ValueError(f"loads table lacks column {col!r}")
    cols = [S.LOAD, S.BRANCH, S.STEP, S.X, S.Y, S.DISK, S.REGIME, FLAG]
    if len(loads) == 0 or len(disks) == 0:
        if len(loads):
            log.warning("%d loads not traced: the packing is empty", len(loads))
        df = pd.DataFrame({c: pd.Series(dtype=np.int64 if c in (S.LOAD, S.STEP, S.DISK)
                                        else float if c in (S.X, S.Y) else object)
                           for c in cols})
        df.attrs["loads"] = [_no_trace_info(int(k)) for k in loads[S.LOAD]]
        return df
    tr = _Tracer(disks, fabric, walls, net, field=field, elliptic=elliptic, max_steps=max_steps,
                 step=step, smooth_width=smooth_width, degenerate_tol=degenerate_tol)
    out, meta = [], []
    for _, ld in loads.iterrows():
        p0 = np.array([ld[S.X], ld[S.Y]], float)
        F = np.array([ld[S.FX], ld[S.FY]], float)
        if INWARD_X in ld and np.isfinite([ld[INWARD_X], ld[INWARD_Y]]).all():
            n_in = np.array([ld[INWARD_X], ld[INWARD_Y]], float)
        else:
            n_in = _inward_or_none(p0[0], p0[1], disks, walls)
            if n_in is None:  # load at the centroid: orient the rays along the force
                n_in = F / np.hypot(*F) if np.hypot(*F) > 0 else np.array([0.0, 1.0])
        tp, tm, g0 = tr.start(p0, n_in)
        info = _no_trace_info(int(ld[S.LOAD]))
        info["start_disk"] = int(tr.ids[g0]) if g0 >= 0 else -1
        if tp is None:
            log.warning("load %d at (%.1f, %.1f) px: no hyperbolic grain within 3 "
                        "diameters, so no characteristic direction; no trace",
                        int(ld[S.LOAD]), p0[0], p0[1])
            for b in (S.BRANCH_PLUS, S.BRANCH_MINUS):
                g, _ = tr.locate(p0)
                out.append((int(ld[S.LOAD]), b) + tr._row(0, p0, g, "", "no_direction"))
                info[f"stop_{'plus' if b == '+' else 'minus'}"] = "no_direction"
                info[f"elliptic_{'plus' if b == '+' else 'minus'}"] = []
            meta.append(info)
            continue
        tp = tp if tp @ n_in >= 0 else -tp
        tm = tm if tm @ n_in >= 0 else -tm
        ap, am, tension = split_load(F, tp, tm)
        # A+- are NaN only when the two rays are (numerically) parallel: det P -> 0-.
        info.update({A_PLUS: ap, A_MINUS: am, TENSION: tension,
                     "split": "ok" if np.isfinite(ap) else "parallel",
                     "theta_deg": float(np.degrees(0.5 * math.atan2(  # accurate for tiny wedges too
                         abs(tp[0] * tm[1] - tp[1] * tm[0]), float(tp @ tm))))})
        for b, t0, a in ((S.BRANCH_PLUS, tp, ap), (S.BRANCH_MINUS, tm, am)):
            run = tr.run_field if field == "smooth" else tr.run_grain
            rows, stop, cross = run(p0, np.asarray(t0, float))
            tens = a < 0 and tension
            for row in rows:
                flag = row[5]
                if tens:
                    flag = f"{flag}|{TENSION}" if flag else TENSION
                out.append((int(ld[S.LOAD]), b) + row[:5] + (flag,))
            name = "plus" if b == S.BRANCH_PLUS else "minus"
            info[f"stop_{name}"] = stop
            info[f"elliptic_{name}"] = cross
            if field == "smooth":
                # THEORY 1: a smoothed field is only as good as its coherence; a ray through
                # a mostly cancelled field follows noise, and the user must see that
                pts = np.array([row[1:3] for row in rows], float)
                coh = sample_field(tr.field, pts[:, 0], pts[:, 1])[3]
                coh = coh[np.isfinite(coh)]
                med = float(np.median(coh)) if len(coh) else float("nan")
                info[f"coherence_{name}"] = med
                if not med >= LOW_COHERENCE:
                    log.warning("load %d branch %s: the smoothed fabric field's coherence "
                                "along the ray is %.2f (median; below %.1f the field is "
                                "mostly noise)", int(ld[S.LOAD]), b, med, LOW_COHERENCE)
        meta.append(info)
    df = pd.DataFrame(out, columns=cols)
    df = df.astype({S.LOAD: np.int64, S.STEP: np.int64, S.DISK: np.int64})
    df.attrs["loads"] = meta
    return df
