"""The walkers of the tracer: one ray from a load point, grain by grain through the per-grain
P (exact bends on grain boundaries) or by RK4 on the smoothed field."""

from __future__ import annotations

import logging
import math

import numpy as np
from scipy.spatial import cKDTree

from photoelastic import schema as S
from photoelastic.theory.eigenform import _align, _directions1, directions
from photoelastic.theory.field import smoothed_field
from photoelastic.theory.loads import _containing

log = logging.getLogger(__name__)

FLAG = S.FLAG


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
        # every grain within 3 diameters, as documented: the 12 nearest reach only ~2.5 d
        # at a packing's edge, and a free surface can leave all of them non-hyperbolic
        idx = np.asarray(self.tree.query_ball_point(p, 3 * self.d), dtype=np.int64)
        if not len(idx):
            idx = np.atleast_1d(self.tree.query(p, k=1)[1]).astype(np.int64)
        dist = np.hypot(*(self.xy[idx] - p).T)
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
