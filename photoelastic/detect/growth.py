"""Short circles grown to the lit outline of their disk.

A disk covered in fringes (a loaded disk: bright contact spots, a glowing band across it)
gives the ray and pixel fits strong edges inside itself, and the fit can settle on a circle
inscribed in part of the disk: 3-8 px short, its centre 4-7 px off (incline-flow: the loaded
chain at the base, truth r 19-27 px found at 13-23 px). The disk's contacts then lie beyond
the reach of the contact stage and a loaded disk is drawn as a rattler.

The material of such a disk is lit all over (fringes and all, after a small closing), and
its neighbours cover the rest of the lit area: :func:`grow_short` takes, for each circle,
the largest circle in the lit area no neighbour covers that contains it, refits the disk
from there with the detector's own fit, and keeps the refit only where the fit's quality is
at least the short circle's and its inner disc is lit.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy.spatial import cKDTree

from photoelastic._shared.masks import fill_disks
from photoelastic.detect.suppression import _RANGE_SLACK, _best_first, _suppress

log = logging.getLogger(__name__)

#: a circle is a growth candidate when the largest lit circle containing it is this much
#: larger (px): below it the two are the same disk within the lit mask's pixel steps
MIN_GROWTH = 1.5
#: neighbours' circles are taken this much smaller (px) when they fence the lit area:
#: touching disks overlap by 1-3 px in images whose rims glow (incline-flow: -3.3 px peak)
FENCE_SHRINK = 2.0
#: the grown circle must contain the short one within this slack (px): a fit off by a few
#: px on one side still lies inside its disk
CONTAIN_SLACK = 3.0
#: closing radius (fraction of rmax) of the lit mask: dark fringe lines inside a loaded disk
#: close, the gaps between disks (fenced by the neighbours anyway) do not matter
CLOSE = 0.2
#: a grown disk is lit over at least this fraction of its inner disc (vacancies.MIN_LIT)
MIN_LIT = 0.75
#: a circle is looked at when this share of a ring RING px outside its rim is lit and no
#: circle covers it (a whole disk's ring lies in the gaps or its neighbours: ~0)
RING, RING_FREE = 2.5, 0.2
#: at most this share of the circles is grown: when more are short, the radius range lies
#: below the frame's disks (the radius estimate's trial bands) and growing is no repair
MAX_SHARE = 0.25


def outline_seeds(lit, fit, *, rmax):
    """The largest lit circle containing each circle of ``fit``, among its neighbours.

    Only circles with lit area no circle covers just outside their rim (``RING_FREE`` of
    a ring ``RING`` px out) are looked at: a whole disk's ring lies in the gaps or in its
    neighbours.

    Parameters
    ----------
    lit : (H, W) bool, the lit (disk material) pixels.
    fit : (N, >=3) circles x, y, r (px).
    rmax : largest radius, px.

    Returns
    -------
    (N, 3) x, y, r of each circle's lit seed (px); r is NaN where no lit circle contains it
    or the circle was not looked at.
    """
    fit = np.asarray(fit, float)
    H, W = lit.shape
    out = np.full((len(fit), 3), np.nan)
    if not len(fit):
        return out
    x, y, r = fit[:, 0], fit[:, 1], fit[:, 2]
    lit8 = lit.astype(np.uint8)
    covered = fill_disks(np.zeros((H, W), np.uint8), x, y, r + 1.0)
    t = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    rx = np.rint(x[:, None] + (r[:, None] + RING) * np.cos(t)).astype(int)
    ry = np.rint(y[:, None] + (r[:, None] + RING) * np.sin(t)).astype(int)
    on = (rx >= 0) & (ry >= 0) & (rx < W) & (ry < H)
    rxc, ryc = rx.clip(0, W - 1), ry.clip(0, H - 1)
    free = on & (lit8[ryc, rxc] > 0) & (covered[ryc, rxc] == 0)
    look = np.flatnonzero(free.sum(axis=1) >= RING_FREE * np.maximum(on.sum(axis=1), 1))
    if not len(look):
        return out
    k = max(1, int(round(CLOSE * rmax)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1,) * 2)
    tree = cKDTree(fit[:, :2])
    reach = (1.0 + _RANGE_SLACK) * rmax + 2.0
    for n in look:
        xn, yn, rn = x[n], y[n], r[n]
        x0, y0 = max(0, int(xn - reach) - 2), max(0, int(yn - reach) - 2)
        x1, y1 = min(W, int(xn + reach) + 3), min(H, int(yn + reach) + 3)
        if x1 - x0 < 3 or y1 - y0 < 3:
            continue
        # the closing in a box k px wider, so the box edge does not open it
        bx0, by0, bx1, by1 = max(0, x0 - k), max(0, y0 - k), min(W, x1 + k), min(H, y1 + k)
        closed = cv2.morphologyEx(lit8[by0:by1, bx0:bx1], cv2.MORPH_CLOSE, kernel)
        closed = closed[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0]
        nb = [j for j in tree.query_ball_point((xn, yn), rn + reach + rmax) if j != n]
        fence = fill_disks(np.zeros((y1 - y0, x1 - x0), np.uint8), x[nb] - x0, y[nb] - y0,
                           np.maximum(r[nb] - FENCE_SHRINK, 0.0))
        reg = ((closed > 0) & (fence == 0)).astype(np.uint8)
        # outside the frame is unknown, not background: the box edge fences only inside it
        pad = [(int(y0 > 0), int(y1 < H)), (int(x0 > 0), int(x1 < W))]
        dt = cv2.distanceTransform(np.pad(reg, pad, constant_values=0), cv2.DIST_L2, 5)
        dt = dt[pad[0][0]:dt.shape[0] - pad[0][1], pad[1][0]:dt.shape[1] - pad[1][1]]
        yy, xx = np.mgrid[y0:y1, x0:x1]
        ok = np.hypot(xx - xn, yy - yn) + rn <= dt + CONTAIN_SLACK
        if not ok.any():
            continue
        j = int(np.argmax(np.where(ok, dt, -1.0)))
        out[n] = xx.flat[j], yy.flat[j], dt.flat[j]
    return out


def _batches(pts, dist):
    """Index arrays that split ``pts`` (M, 2) into groups whose points are > ``dist`` apart
    (greedy: each point joins the first group it is far enough from)."""
    groups: list[list[int]] = []
    for k, p in enumerate(pts):
        for g in groups:
            if np.min(np.hypot(*(pts[g] - p).T)) > dist:
                g.append(k)
                break
        else:
            groups.append([k])
    return [np.asarray(g, int) for g in groups]


def grow_short(fit, lit, refit, *, rmin, rmax, lit_fraction, rounds=1):
    """In up to ``rounds`` rounds (a grown disk moves the fence of its short neighbour),
    :func:`_grow_round`."""
    for _ in range(rounds):
        fit, n = _grow_round(fit, lit, refit, rmin=rmin, rmax=rmax, lit_fraction=lit_fraction)
        if not n:
            break
    return fit


def _grow_round(fit, lit, refit, *, rmin, rmax, lit_fraction):
    """``fit`` (N, 4: x, y, r, quality) with its short circles grown to their lit outline,
    and how many grew.

    ``refit(cand)`` is the detector's fit of candidate rows (x, y, r, votes; +inf votes win
    ties); ``lit_fraction(circ)`` the share of each circle's inner disc that is lit. A
    circle whose lit seed (:func:`outline_seeds`) is at least ``MIN_GROWTH`` px larger is
    refitted from the seed among its neighbours; the refit replaces it when it is larger,
    in the radius range, of at least its quality and lit over ``MIN_LIT`` of its inner disc.
    """
    if len(fit) < 3:
        return fit, 0
    seeds = outline_seeds(lit, fit, rmax=rmax)
    grow = np.flatnonzero(np.nan_to_num(seeds[:, 2] - fit[:, 2], nan=-1.0) >= MIN_GROWTH)
    if not len(grow) or len(grow) > MAX_SHARE * len(fit):
        return fit, 0
    seed = np.c_[seeds[grow, :2], np.clip(seeds[grow, 2] + 1.0, rmin, rmax)]
    # seeds refitted in batches of seeds > 4 rmax apart, each among the other circles near
    # it: seeds fitted side by side fence and mask each other's rays (incline-flow: two short
    # neighbours in the loaded chain), far apart ones do not, and a fit call costs ~15 ms
    tree = cKDTree(fit[:, :2])
    got = np.full((len(grow), 4), np.nan)
    for batch in _batches(seed[:, :2], 4.0 * rmax):
        own = set(grow[batch].tolist())
        ctx = sorted({k for n in batch for k in tree.query_ball_point(
            seed[n, :2], seed[n, 2] + 3.0 * rmax)} - own)
        redo = refit(np.r_[np.c_[fit[ctx, :3], np.full(len(ctx), np.inf)],
                           np.c_[seed[batch], np.zeros(len(batch))]])
        if not len(redo):
            continue
        d, j = cKDTree(redo[:, :2]).query(seed[batch, :2])
        ok = d <= 0.5 * seed[batch, 2]
        got[batch[ok]] = redo[j[ok]]
    old = fit[grow]
    lo, hi = (1.0 - _RANGE_SLACK) * rmin, (1.0 + _RANGE_SLACK) * rmax
    take = (np.isfinite(got[:, 3]) & (got[:, 2] > old[:, 2] + 0.5)
            & (got[:, 2] >= lo) & (got[:, 2] <= hi) & (got[:, 3] >= old[:, 3]))
    take[take] = lit_fraction(got[take]) >= MIN_LIT
    for o, g, t in zip(old, got, take):
        log.debug("growth: (%.1f, %.1f, r %.1f, q %.2f) -> (%.1f, %.1f, r %.1f, q %.2f) %s",
                  *o[:4], *g[:4], "taken" if t else "not taken")
    if not take.any():
        return fit, 0
    out = fit.copy()
    out[grow[take]] = got[take]
    # a grown circle that clashes with a neighbour (the suppression's overlap) is not taken:
    # one of the two would be lost, and the short circle is at least a disk
    rows = np.c_[out[:, :3], np.arange(len(out))]
    last = np.zeros(len(out))
    last[grow[take]] = -1.0
    kept = _suppress(rows[_best_first(np.c_[out[:, :3], out[:, 3]], rmin, rmax, last)],
                     overlap=0.4)[:, 3].astype(int)
    back = np.setdiff1d(grow[take], kept)
    out[back] = fit[back]
    log.info("%d short circles grown to their disk's lit outline (%d tried)",
             int(take.sum()) - len(back), len(grow))
    return out, int(take.sum()) - len(back)
