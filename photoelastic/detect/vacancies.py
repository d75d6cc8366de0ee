"""Disks the coarse vote missed, seeded from the lit area no detected disk covers.

A disk covered in fringes (a loaded disk: bright contact spots, a glowing interior) sends
its strong gradients to wrong centres, so the coarse vote often has no candidate for it,
though its material is plainly there: a disk-sized patch at the disks' brightness that no
circle covers (incline-flow: the loaded disks of the force chain at the base; "the lit area
no circle covers has room for 10-16 more disk cores", docs/detection.md).
:func:`vacancy_seeds` finds such patches: the detection image (disks bright), smoothed at a
quarter of the smallest radius so fringes inside a disk merge, thresholded half-way between
the background and the disks' median interior level, minus the detected disks; the maxima
of its distance transform that hold a disk core (>= 0.7 rmin) are seeds.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np
from scipy.ndimage import maximum_filter
from scipy.spatial import cKDTree

from photoelastic._shared.masks import fill_disks
from photoelastic.detect.holes import _interior_median
from photoelastic.detect.suppression import _RANGE_SLACK, _best_first, _suppress

log = logging.getLogger(__name__)

#: a vacancy must hold a disk core of this fraction of the smallest radius
CORE = 0.7
#: "lit": above this fraction of the way from the background to the disks' median interior
LIT = 0.5
#: the disks must stand this many noise sigmas above the background for "lit" to mean much
MIN_CONTRAST = 5.0
#: a vacancy's room for disk cores is at most this many of the largest disks' areas (two
#: missed neighbours make one vacancy; a larger lit region is not missed disks)
MAX_AREA = 3.0
#: a disk found from a seed is lit over at least this fraction of its inner disc
MIN_LIT = 0.75
#: the vacancy masks are built on a copy shrunk so that rmin is at least this many px
_SHRUNK_RMIN = 8
#: at most this many vacancies per detected disk (a frame of mostly missed disks is not a
#: vacancy problem: its detection failed, and seeding the whole frame would be slow)
MAX_SEEDS = 0.5


def vacancy_seeds(b, fit, *, rmin, rmax, sigma_n):
    """Seed circles in lit, disk-sized areas no circle of ``fit`` covers.

    Parameters
    ----------
    b : (H, W) float32 detection image, disks bright (normalised, smoothed).
    fit : (N, >=3) detected circles x, y, r (px).
    rmin, rmax : radius range, px. sigma_n : pixel noise (normalised units).

    Returns
    -------
    seeds : (M, 3) x, y, r px; lit : (H, W) bool, the pixels of ``b`` above the lit level
    (covered or not), or None when the disks do not stand out from the background.
    """
    none = (np.zeros((0, 3)), None)
    if len(fit) < 3:
        return none
    H, W = b.shape
    x, y, r = (np.asarray(fit[:, k], float) for k in range(3))
    level = float(np.nanmedian(_interior_median(b, fit)))
    if not np.isfinite(level):
        return none
    # on a copy shrunk so that rmin is >= 8 px: a vacancy is disk-sized, and the blur, the
    # distance transform and the maximum filter cost ~f^2 less (4 MP, 426 disks: +0.2 s
    # at full resolution for a frame without a vacancy)
    f = max(1, int(rmin // _SHRUNK_RMIN))
    bs = b if f == 1 else cv2.resize(b, (max(1, W // f), max(1, H // f)),
                                     interpolation=cv2.INTER_AREA)
    hs, ws = bs.shape
    covered = fill_disks(np.zeros((hs, ws), np.uint8), (x + 0.5) / f - 0.5,
                         (y + 0.5) / f - 0.5, (r + 1.0) / f)
    # the background is read in a ring just outside the disks (3 px to 3 px + rmin / 2):
    # the gaps between disks, not a far, differently lit part of the frame (brightfield-
    # box's chroma: its white top read as the background made the beige gaps "lit")
    k1 = 2 * int(np.ceil(3.0 / f)) + 1
    k2 = 2 * int(np.ceil((3.0 + 0.5 * rmin) / f)) + 1
    near = cv2.dilate(covered, np.ones((k1, k1), np.uint8))
    ring = cv2.dilate(covered, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k2, k2)))
    out = bs[(near == 0) & (ring > 0)]
    if out.size < 0.002 * bs.size:
        return none
    bg = float(np.median(out[::max(1, out.size // 250_000)]))
    if not level - bg > MIN_CONTRAST * sigma_n:
        return none
    # the check of a found disk (lit_fraction) reads the image itself, not the smoothed
    # mask: smoothing at rmin / 4 lights the gaps between disks (brightfield-box's chroma
    # channel: two circles in such gaps passed on the smoothed mask)
    fine = b > bg + LIT * (level - bg)
    none = (np.zeros((0, 3)), fine)
    soft = cv2.GaussianBlur(bs, (0, 0), max(1.0, 0.25 * rmin / f))
    lit = soft > bg + LIT * (level - bg)
    vac = (lit & (covered == 0)).astype(np.uint8)
    dt = cv2.distanceTransform(vac, cv2.DIST_L2, 5) * f       # px of the frame
    core = CORE * rmin
    if not dt.max() >= core:
        return none
    peak = (dt >= core) & (dt >= maximum_filter(dt, size=max(3, int(rmin / f))))
    # a vacancy far larger than a few disks is not a missed disk but a lit region that is
    # no disk at all (in bright field read as dark disks: the dark frame border, a bar);
    # its size is that of the room for disk cores, so a thin lit strip (a back-lit border
    # along brightfield-box's bottom row) does not join missed disks into one large region
    _, lab, stats, _ = cv2.connectedComponentsWithStats((dt >= core).astype(np.uint8), 8)
    small = stats[:, cv2.CC_STAT_AREA] * f * f <= MAX_AREA * np.pi * rmax * rmax
    small[0] = False
    peak &= small[lab]
    # a plateau of the distance transform (a vacancy whose lit edge runs parallel to a
    # neighbour's rim) holds many equal maxima: the guard below counts vacancies (plateaus),
    # not maxima (brightfield-box: 24 maxima for 7 vacancies read as "a frame of missed
    # disks"), and a plateau is seeded every rmin / 4 along it (its fits differ)
    n_vac = cv2.connectedComponents(peak.astype(np.uint8), connectivity=8)[0] - 1
    ys, xs = np.nonzero(peak)
    if not len(xs):
        return none
    if n_vac > MAX_SEEDS * len(fit):
        log.debug("vacancies: %d vacancies for %d disks, not seeded", n_vac, len(fit))
        return none
    keep = _thin(np.c_[xs, ys] * f, 0.25 * rmin)
    ys, xs = ys[keep], xs[keep]
    rs = np.clip(dt[ys, xs] + 1.0, rmin, rmax)
    log.debug("vacancies: %d seeds", len(xs))
    return np.c_[(xs + 0.5) * f - 0.5, (ys + 0.5) * f - 0.5, rs], fine


def _thin(pts, dist):
    """Indices of ``pts`` (M, 2) kept greedily in order, none within ``dist`` of another."""
    keep = []
    tree = cKDTree(pts)
    taken = np.zeros(len(pts), bool)
    for k in range(len(pts)):
        if not taken[k]:
            keep.append(k)
            taken[tree.query_ball_point(pts[k], dist)] = True
    return np.asarray(keep, int)


def lit_fraction(lit, circ, *, inner=0.8):
    """(M,) fraction of each circle's inner disc (``inner`` x r) that is lit: a disk found
    from a seed must be material all over (a circle in the lit sliver of a disk half hidden
    by an occluder or the frame's edge reaches into the dark)."""
    out = np.zeros(len(circ))
    H, W = lit.shape
    for k, (x, y, r) in enumerate(np.asarray(circ, float)[:, :3]):
        # drawn in the circle's own box, not on a frame-sized canvas per circle
        x0, y0 = max(0, int(x - r) - 1), max(0, int(y - r) - 1)
        x1, y1 = min(W, int(x + r) + 2), min(H, int(y + r) + 2)
        if x1 <= x0 or y1 <= y0:
            continue
        m = fill_disks(np.zeros((y1 - y0, x1 - x0), np.uint8), [x - x0], [y - y0], [inner * r])
        n = int(m.sum())
        out[k] = float(lit[y0:y1, x0:x1][m > 0].sum()) / n if n else 0.0
    return out


def fill_vacancies(b, fit, refit, *, rmin, rmax, sigma_n, rounds=1):
    """Disks found from :func:`vacancy_seeds`, added to ``fit`` (N, 4: x, y, r, quality),
    in up to ``rounds`` rounds; returns (fit, lit), lit the last round's lit mask or None.

    ``refit(cand)`` is the detector's fit of candidate rows (x, y, r, votes; +inf votes for
    rows that win ties). The seeds are fitted among their neighbours (the disks of ``fit``
    within 3 rmax, as tie-winning candidates); the rows of ``fit`` stay as they are and only
    the fitted rows that are new disks are taken -- whole disks of the range: the centre in
    the frame, the radius in the range (+-10 %), the inner disc lit (a circle in the lit
    sliver of a disk behind an occluder or the frame's edge is not one).
    """
    lit, seeds, added = None, np.zeros((0, 3)), True
    for _ in range(rounds):
        n0 = len(fit)
        fit, lit, seeds = _fill_round(b, fit, refit, rmin=rmin, rmax=rmax, sigma_n=sigma_n)
        added = len(fit) > n0
        if not added:
            break
    if added:       # the last round's seeds are those of the disks before it
        seeds, _ = vacancy_seeds(b, fit, rmin=rmin, rmax=rmax, sigma_n=sigma_n)
    _warn_unfilled(seeds, fit, rmin=rmin, shape=b.shape)
    return fit, lit


def _warn_unfilled(seeds, fit, *, rmin, shape):
    """Warn about the disk-sized lit areas no disk covers after the rounds: material the
    detector could not fit (two disks overlapping in the image, a disk it missed)."""
    # a whole disk's room: a core of 0.9 rmin inside the frame (a lit strip along the
    # frame's edge is no disk), its centre in no detected circle
    c = 0.9 * rmin
    H, W = shape
    big = seeds[(seeds[:, 2] >= c + 1.0) & (seeds[:, 0] >= c) & (seeds[:, 1] >= c)
                & (seeds[:, 0] <= W - 1 - c) & (seeds[:, 1] <= H - 1 - c)]
    if len(big) and len(fit):
        d, k = cKDTree(fit[:, :2]).query(big[:, :2])
        big = big[d > fit[k, 2]]
    if len(big):
        big = big[_thin(big[:, :2], rmin)]
        log.warning("detect: %d lit disk-sized area(s) no detected disk covers (e.g. at (%.0f, "
                    "%.0f)): a disk missed, or disks overlapping in the image (rigid disks do "
                    "not; only one of an overlapping pair is kept)", len(big), big[0, 0],
                    big[0, 1])


def _fill_round(b, fit, refit, *, rmin, rmax, sigma_n):
    seeds, lit = vacancy_seeds(b, fit, rmin=rmin, rmax=rmax, sigma_n=sigma_n)
    if not len(seeds) or lit is None:
        return fit, lit, seeds
    near = np.isfinite(cKDTree(seeds[:, :2]).query(fit[:, :2],
                                                   distance_upper_bound=3.0 * rmax)[0])
    ctx = fit[near]
    redo = refit(np.r_[np.c_[ctx[:, :3], np.full(len(ctx), np.inf)],
                       np.c_[seeds, np.zeros(len(seeds))]])
    if not len(redo):
        return fit, lit, seeds
    d, _ = cKDTree(fit[:, :2]).query(redo[:, :2])
    new = redo[d > 0.5 * np.minimum(redo[:, 2], rmin)]
    H, W = b.shape
    inside = (new[:, 0] >= 0) & (new[:, 1] >= 0) & (new[:, 0] <= W - 1) & (new[:, 1] <= H - 1)
    lo, hi = (1.0 - _RANGE_SLACK) * rmin, (1.0 + _RANGE_SLACK) * rmax
    new = new[inside & (new[:, 2] >= lo) & (new[:, 2] <= hi)]
    new = new[lit_fraction(lit, new) >= MIN_LIT]
    if not len(new):
        return fit, lit, seeds
    both = np.r_[fit, new]
    bonus = np.r_[np.ones(len(fit)), np.zeros(len(new))]
    out = _suppress(both[_best_first(both, rmin, rmax, bonus)], overlap=0.4)
    log.info("%d disks found in lit areas no disk covered (%d seeds)", len(out) - len(fit),
             len(seeds))
    return out, lit, seeds

