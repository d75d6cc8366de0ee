"""Contacts: candidate pairs from geometry, confirmed by the photoelastic signal.

Candidates are disk pairs (from a KD-tree) and disk-wall pairs whose surface gap is within
the frame's touching gap plus a margin (:mod:`photoelastic.contacts.tolerance`; with
``calibrate=False`` at most ``gap_tol`` mean diameters; overlaps always qualify). The
contact point lies on the line of centres, splitting the gap or overlap in proportion to
the radii; for a wall it is the foot of the perpendicular from the centre on the wall.

Validation. A loaded contact is a stress singularity: the fringe order grows like 1/rho
towards the contact point (capped only by the contact width), so the fringe image is
never at its unloaded level there: a weak contact shows a bright spot, a strong one
fringes too dense to resolve, which blur into grey (half the fringe range). The
statistic is the brightness of a small *spot* in each disk (a disc of radius
1 px + ``spot`` x the smaller radius, on the line of centres, its near edge
``SPOT_CLEARANCE`` px from the contact point so the two spots of a pair do not see each
other through the blur) above the frame's unloaded level,

    contrast = min over the disks of the contact of (m - I_unloaded) / (SPOT_UNIT * range)

with ``range`` = the frame's dark-to-bright fringe range (2nd and 98th percentiles of
spot means inside the disks, floored at ``NOISE_FLOOR`` pixel-noise sigmas so a frame
without fringes has no range to speak of), and ``I_unloaded`` = the dark level in dark
field, the bright one in bright field (``polarity``). A candidate is valid when
``contrast > threshold`` (default 1: a fifth of the range; an unresolved contact
averages 2.5). Percentiles and ratios of one image: the statistic does not change with the
image's gain or offset, and dark and bright field give the same value. A gap between
two disks (or a disk and a wall) shows the unloaded background; a touching pair without
force shows the disks' own fringe level there, so it is rejected where its disks are
unloaded but not where a fringe of other contacts happens to pass through the point.

Second level (``touch_threshold``): a contact below ~0.01 N barely lifts its spots
above the unloaded level, like a force-free near miss. A candidate below ``threshold``
is still valid when it is a touch (gap <= ``touch_gap``), both its disks carry another
contact above ``threshold``, and its contrast exceeds ``touch_threshold`` noise sigmas
of the contrast (pixel noise over the spot's pixel count, in contrast units: scale-free).

Pressed pairs (``press_gap``, with the second level): a disk pair whose detected overlap
exceeds ``press_gap`` mean diameters (default 0.02, ~1 px on 20-28 px disks: ten times
the detector's gap error at 5 % noise, twice it at 20 %) has deformed disks, so it is
valid when its contrast exceeds ``touch_threshold`` noise sigmas (without ``TOUCH_FLOOR``:
the overlap is the evidence, the signal must only not deny it) and without the "loaded"
condition (a disk whose contacts are all faint has none above ``threshold``). Like the
faint touches, it cannot tell a force-free pressed pair from a loaded one where another
contact's fringes light the contact point.

Rims (``inset``): an optical rim that shows the same with or without load (real frames,
not the synthetic ones) fills the default spot at a touching contact. With ``inset`` > 0
px the spot moves ``inset`` px past each disk's detected rim and grows by ``inset``.

G^2 in a probe disc just inside each disk at the contact point (``probe``, as in
:func:`photoelastic.photo.contact_g2`) is reported in column g2 but does not decide:
G^2 falls as fringes become unresolved near strong contacts, so it does not separate
loaded from unloaded candidates in realistic jammed scenes (docs/contacts.md).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic._shared.geometry import contact_points
from photoelastic.contacts.candidates import (
    _warn_if_few_candidates,
    disk_candidates,
    wall_candidates,
)
from photoelastic.contacts.forcefit import FIT_MAX_FORCE, FIT_RADIUS, FIT_THRESHOLD
from photoelastic.contacts.gaps import DIP_MAX, dip_applies, gap_dips
from photoelastic.contacts.tolerance import GapCalibration, calibrate_gap, fixed_gap
from photoelastic.contacts.validation import (
    _faint_touches,
    _fit_evidence,
    _probe_g2,
    _spot_contrast,
)
from photoelastic.detect.walls import Wall

log = logging.getLogger(__name__)


#: column of the validation statistic (the spot brightness at the contact point above the
#: unloaded level, in units of a fifth of the frame's fringe range; see the module
#: docstring and docs/contacts.md).
CONTRAST = schema.CONTRAST


#: column of the force-fit evidence (third level, ``force_fit``; docs/contacts.md)
FIT_EVIDENCE = schema.FIT_EVIDENCE


#: column of the force fit's normal force of a tested candidate, fringe-px (the larger over
#: its disks; F = fit_force x f_sigma / px_per_m)
FIT_FORCE = schema.FIT_FORCE


#: columns of :func:`find_contacts` output, in order (plus FIT_EVIDENCE and FIT_FORCE
#: with force_fit).
OUTPUT_COLUMNS = tuple(schema.TABLES["contacts"].columns)


def _fit_columns(out: pd.DataFrame, force_fit: bool) -> pd.DataFrame:
    """With ``force_fit`` every table has the fit columns (NaN where nothing was fitted:
    no candidates, ``validate=False``, candidates the other levels took), so every frame
    of a run writes the same columns."""
    if force_fit:
        for col in (FIT_EVIDENCE, FIT_FORCE):
            if col not in out.columns:
                out[col] = np.full(len(out), np.nan)
    return out


def _disk_arrays(disks: pd.DataFrame):
    missing = [c for c in (schema.ID, schema.X, schema.Y, schema.R) if c not in disks.columns]
    if missing:
        raise ValueError(f"disks table lacks column(s) {', '.join(missing)}")
    ids = disks[schema.ID].to_numpy(dtype=np.int64)
    x = disks[schema.X].to_numpy(dtype=np.float64)
    y = disks[schema.Y].to_numpy(dtype=np.float64)
    r = disks[schema.R].to_numpy(dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(r) & (r > 0)
    if not ok.all():
        log.warning("ignoring %d disk(s) with a non-finite centre or a non-positive radius",
                    int((~ok).sum()))
    # ids name the rows of contacts.csv: a repeat gave i == j rows, a negative one a wall's
    u, cnt = np.unique(ids, return_counts=True)
    if (cnt > 1).any() or (len(ids) and ids.min() < 0):
        bad = u[cnt > 1].tolist()[:5] or sorted(i for i in ids.tolist() if i < 0)[:5]
        raise ValueError(f"disks: ids must be unique and >= 0 (wall ids are negative), got "
                         f"{bad}")
    return ids[ok], x[ok], y[ok], r[ok]


#: default ``touch_threshold`` of :func:`find_contacts`, in noise sigmas of contrast
TOUCH_THRESHOLD = 1.0


#: default ``touch_gap`` of :func:`find_contacts`, mean disk diameters. scripts/bench_contacts.py,
#: detected disks, 5-20 % noise (bright field at 20 % aside), measured before the detector's
#: touching-disk radius fix: F1 0.952-0.970 at 0, 0.960-0.979 at 0.005, 0.960-0.981 at 0.01,
#: with 1-2 false contacts in 428 from truth disks at 0.005 and 3 at 0.01 (near misses
#: < 0.5 px between loaded disks); after the fix, at 0.005: 0.956-0.981
TOUCH_GAP = 0.005


#: default ``press_gap`` of :func:`find_contacts`, mean disk diameters
PRESS_GAP = 0.02


def find_contacts(disks: pd.DataFrame, fringe: np.ndarray | None = None, *,
                  gap_tol: float | GapCalibration = 0.03, calibrate: bool = True,
                  validate: bool = True, threshold: float = 1.0,
                  walls: Sequence[Wall] | None = None, probe: float = 0.2,
                  g2: np.ndarray | None = None, spot: float = 0.05,
                  polarity: str = "auto", touch_threshold: float | None = TOUCH_THRESHOLD,
                  touch_gap: float = TOUCH_GAP, inset: float = 0.0,
                  press_gap: float | None = PRESS_GAP, force_fit: bool = False,
                  fit_threshold: float = FIT_THRESHOLD, fit_blur: float = 1.0,
                  fit_cap: float = 1.5, fit_radius: float = FIT_RADIUS,
                  particle: np.ndarray | None = None, gap_dip: float | None = DIP_MAX,
                  rng=0) -> pd.DataFrame:
    """Contact candidates between disks (and walls), validated by the photoelastic signal.

    Parameters
    ----------
    disks : DataFrame with columns id, x, y, r (px).
    fringe : (H, W) float image of the fringe signal (intensities nominally in [0, 1]);
        needed when ``validate``. Non-finite pixels are replaced by the image median.
    gap_tol : reach of the candidates beyond the touching gap, in mean disk diameters
        (overlaps beyond it are candidates too); or a :class:`GapCalibration` to use as is.
    calibrate : measure the touching gap of the frame from its neighbour-gap distribution
        (:func:`photoelastic.contacts.calibrate_gap`): candidates are then the pairs within
        ``offset + max(4 widths, gap_tol diameters)``, and the touch and pressed-pair rules
        read gaps relative to the offset (disk-wall gaps to half of it), so a radius bias
        common to the frame's disks (optical rims) does not cost contacts. False: the
        candidates are the pairs within ``gap_tol`` diameters of 0 (the rules read gaps as
        they are).
    validate : mark candidates valid by the photoelastic statistic; when False every
        candidate is marked valid (the signal columns are still filled when a fringe
        image is given, else NaN).
    threshold : a candidate is valid when ``contrast > threshold``. contrast is the
        fringe brightness of the contact spot above the frame's unloaded level, in units
        of ``SPOT_UNIT`` (a fifth) of the frame's unloaded-to-brightest-fringe range,
        the smaller over the disks of the contact (module docstring). Scale-free: the
        same for any gain and offset of the image and for either polarity.
    walls : walls (:class:`photoelastic.detect.Wall`) to find disk-wall contacts with.
    probe : radius of the G^2 probe disc (column g2) as a fraction of the smaller radius
        of the pair (of the disk for a wall contact); the probe sits just inside each
        disk at the contact point, as in :func:`photoelastic.photo.contact_g2`.
    g2 : (H, W) precomputed G^2 map (:func:`photoelastic.photo.g2_map`) of the fringe
        image for the g2 column, probed as :func:`photoelastic.photo.contact_columns`
        does (else G^2 is computed at the probe pixels only, centres rounded to whole
        pixels: within a few per cent on most contacts, not the same number).
    spot : contact spot radius = 1 px + ``spot`` x the smaller radius of the pair (the
        1 px covers the blur, the term follows the contact width and fringe scale).
    polarity : "dark" (unloaded = dark, dark-field polariscope), "bright" (bright field)
        or "auto": the unloaded level is the fringe level nearer to the background
        between the disks (dark if there is no background in view).
    touch_threshold : second, lower level for faint contacts (None: off). A candidate
        below ``threshold`` is still valid when its geometry is a touch (gap <=
        ``touch_gap``), each of its disks has another contact above ``threshold``
        (it is loaded), and ``contrast > touch_threshold x`` the noise sigma of
        ``contrast`` (both spots above the unloaded level by that many noise sigmas).
    touch_gap : largest surface gap of a touch for ``touch_threshold``, in mean disk
        diameters (0: overlapping or exactly touching), beyond the touching gap (the
        calibration's offset; disk-wall gaps beyond half of it). The default :data:`TOUCH_GAP`
        (0.005, 0.25 px on 20-28 px disks) absorbs part of the detector's errors on
        touching disks (radius bias ~-0.1 px, centre errors 0.05-0.3 px).
    press_gap : mean disk diameters (None or 0: off; only with ``touch_threshold``). A
        disk pair overlapping by at least this beyond the touching gap (gap - offset <=
        -press_gap) is valid when its
        contrast exceeds ``touch_threshold`` noise sigmas, whatever its disks' other
        contacts (module docstring). Wall candidates are left to the other rules.
    inset : px (0: off). Real disks often show an optical rim (a refraction ring a few
        px wide, dark in bright field, bright in colour-distance images) that looks the
        same whether the disk is loaded or not, and detected radii may run short of it.
        With ``inset`` > 0 each spot's near edge lies at least ``inset`` px inside its
        disk's detected rim (as well as ``SPOT_CLEARANCE`` from the contact point), and
        the spot radius grows by ``inset`` so that, away from the singularity, it still
        averages over a fringe period. Set it to the rim width plus the detector's radius
        shortfall (brightfield-box: 3 px; docs/contacts.md).
    force_fit : third level (:mod:`photoelastic.forcefit`): fit the normal and tangential
        forces of every candidate of each disk that has a candidate still not valid to
        the disk's whole fringe pattern; such a candidate becomes valid when its
        evidence (the drop of the residual when its force is freed, in the disk's
        residual variance) exceeds ``fit_threshold`` on each of its disks and its fitted
        normal force is faint (at most ``forcefit.FIT_MAX_FORCE`` fringe-px on both).
        Never removes a contact. Costs about 0.1 s per fitted disk (docs/contacts.md);
        off by default.
    fit_threshold : evidence level of the third level (default 9: "3 sigma").
    fit_blur : Gaussian PSF sigma of the fit's model, px (the rig's blur).
    fit_cap : contact width of the fit's model (the length capping the 1/rho stress
        singularity), px.
    fit_radius : px; disks larger than this are force-fitted on a block-averaged image
        (speed against evidence: 14 instead of 32 on 20-28 px disks is ~4.6x faster, mean
        F1 at 20 % noise 0.976 instead of 0.979; docs/contacts.md).
    particle : (H, W) image in which the disks stand out from the background (the
        detection image), for the visible-gap test (None: no test; a fringe image is no
        such image: its fringes, not the disks' outlines, make its light and dark).
    gap_dip : a disk pair whose light between the rims falls more than this fraction of
        the way to the background shows a gap and is not valid, whatever its spots
        (:mod:`photoelastic.contacts.gaps`; None: off). Column gap_dip.
    rng : seed or Generator of the force fit's random restarts (default 0: reproducible).

    Returns
    -------
    DataFrame with columns i, j, x, y, kind, gap, valid, g2, contrast, gap_dip: one row per
    candidate (every candidate, not only the valid ones: use :func:`valid_only`). Disk
    rows have i < j (disk ids), kind "disk", and come first, sorted by (i, j); wall rows
    have j = the wall id (< 0), kind "wall". x, y: contact point, px; gap: surface gap,
    px (negative = overlap); g2: the smaller of the probe G^2 of the contact
    (intensity^2 / px^2); contrast: the validation statistic (NaN without a fringe
    image or where the spot leaves the image: such a candidate is not valid when
    ``validate``); with ``force_fit``, also fit_evidence: the smaller evidence over the
    contact's disks (NaN where not tested: candidates valid by the other levels);
    gap_dip: the visible-gap statistic of disk pairs (NaN for walls, without ``particle``
    and where the disks do not stand out from the background).
    """
    if not isinstance(gap_tol, GapCalibration) and (not np.isfinite(gap_tol)
                                                     or gap_tol <= -1.0):
        raise ValueError(f"gap_tol must be a finite number of diameters > -1, got {gap_tol}")
    if not 0 < probe < 0.5:
        raise ValueError(f"probe must be a fraction of the radius in (0, 0.5), got {probe}")
    if not 0 <= spot < 0.5:
        raise ValueError(f"spot must be a fraction of the radius in [0, 0.5), got {spot}")
    if touch_threshold is not None and not (np.isfinite(touch_threshold)
                                            and touch_threshold >= 0):
        raise ValueError(f"touch_threshold must be None or a finite number of noise sigmas "
                         f">= 0, got {touch_threshold}")
    if not np.isfinite(touch_gap):
        raise ValueError(f"touch_gap must be a finite number of diameters, got {touch_gap}")
    if not (np.isfinite(inset) and inset >= 0):
        raise ValueError(f"inset must be a finite number of px >= 0, got {inset}")
    if press_gap is not None and not (np.isfinite(press_gap) and press_gap >= 0):
        raise ValueError(f"press_gap must be None or a number of diameters >= 0, got {press_gap}")
    if not np.isfinite(fit_threshold):
        raise ValueError(f"fit_threshold must be a finite number, got {fit_threshold}")
    if not (np.isfinite(fit_blur) and fit_blur >= 0):
        raise ValueError(f"fit_blur must be a finite number of px >= 0, got {fit_blur}")
    if not (np.isfinite(fit_cap) and fit_cap > 0):
        raise ValueError(f"fit_cap must be a finite number of px > 0, got {fit_cap}")
    if not (isinstance(fit_radius, (int, float, np.integer, np.floating))
            and np.isfinite(fit_radius) and fit_radius >= 4):
        raise ValueError(f"fit_radius must be a finite number of px >= 4, got {fit_radius}")
    ids, x, y, r = _disk_arrays(disks)
    if validate and fringe is None:
        raise ValueError("find_contacts: validate=True needs the fringe image")
    walls = list(walls or [])
    wid = [w.id for w in walls]
    if len(set(wid)) < len(wid):
        raise ValueError(f"walls: ids must be unique, got {wid}")
    if len(ids) == 0:
        return _fit_columns(schema.empty("contacts"), force_fit)
    if isinstance(gap_tol, GapCalibration):
        cal = gap_tol   # used as is (``calibrate`` does not apply)
        if not (np.isfinite(cal.tol) and np.isfinite(cal.offset)):
            raise ValueError(f"gap_tol: a GapCalibration with a finite tol and offset, got {cal}")
    elif calibrate:
        cal = calibrate_gap(x, y, r, margin=float(gap_tol))
    else:
        cal = fixed_gap(r, float(gap_tol))
    tol_px = cal.tol
    a, b, gap = disk_candidates(x, y, r, tol_px=tol_px)
    if cal.mode == "fixed":
        _warn_if_few_candidates(x, y, r, len(a), tol_px / (2.0 * float(r.mean())), tol_px)
    xc, yc = contact_points(x[a], y[a], r[a], x[b], y[b], r[b])
    # a wall contact has one disk's radius bias: half the pair's offset
    wa, wid, wgap, wxf, wyf = wall_candidates(x, y, r, walls,
                                              tol_px=tol_px - 0.5 * cal.offset)
    # gaps as the touch and pressed-pair rules read them: relative to touching
    rel = np.concatenate([gap - cal.offset, wgap - 0.5 * cal.offset])
    nd, nw = len(a), len(wa)
    if nd + nw == 0:
        return _fit_columns(schema.empty("contacts"), force_fit)

    g2c = np.full(nd + nw, np.nan)
    contrast = np.full(nd + nw, np.nan)
    c_sigma = np.nan
    if fringe is not None:
        img = np.asarray(fringe, dtype=np.float32)
        if img.ndim != 2:
            raise ValueError(f"fringe must be a 2-D image, got shape {img.shape}")
        if g2 is not None and np.shape(g2) != img.shape:
            raise ValueError(f"g2 map shape {np.shape(g2)} differs from the fringe image "
                             f"{img.shape}")
        fin = np.isfinite(img)
        if not fin.all():
            img = np.where(fin, img, np.float32(np.median(img[fin]) if fin.any() else 0.0))
        contrast, c_sigma = _spot_contrast(img, x, y, r, a, b, xc, yc, wa, wxf, wyf,
                                           spot=spot, polarity=polarity, inset=inset)
        g2c = _probe_g2(img if g2 is None else np.asarray(g2), g2 is None, x, y, r, a, b,
                        xc, yc, wa, wxf, wyf, probe=probe)
    if validate:
        valid = np.nan_to_num(contrast, nan=-np.inf) > threshold
        if touch_threshold is not None:
            valid |= _faint_touches(valid, contrast, c_sigma, a, b, wa, rel, len(x),
                                    touch_threshold=touch_threshold,
                                    touch_px=float(touch_gap) * 2.0 * float(r.mean()))
            if press_gap:
                # pressed pairs: an overlap far beyond the detector's errors is a contact
                # whatever its neighbours carry, so the signal must only stand above the
                # noise (no TOUCH_FLOOR: the overlap, not the spot, is the evidence).
                # Disk pairs only: a wall's position is not known to a detector's accuracy
                pressed = np.concatenate([rel[:nd] <= -float(press_gap) * 2.0 * float(r.mean()),
                                          np.zeros(nw, bool)])
                c = np.nan_to_num(contrast, nan=-np.inf)
                level = touch_threshold * c_sigma if np.isfinite(c_sigma) else np.inf
                valid |= pressed & (c > level)
    else:
        valid = np.ones(nd + nw, dtype=bool)
    evidence = None
    if force_fit and validate:
        evidence, fit_force = _fit_evidence(img, x, y, r, a, b, wa, np.concatenate([xc, wxf]),
                                            np.concatenate([yc, wyf]), valid, blur=fit_blur,
                                            cap=fit_cap, radius=fit_radius, rng=rng)
        # the fit may only add faint contacts: a stronger force would have lit the spot
        # (first level), so a large fitted force on a dark spot is the model's mismatch
        faint = np.nan_to_num(fit_force, nan=np.inf) <= FIT_MAX_FORCE
        valid = valid | ((np.nan_to_num(evidence, nan=-np.inf) > fit_threshold) & faint)

    dips = np.full(nd + nw, np.nan)
    if particle is not None and nd:
        dips[:nd] = gap_dips(particle, x, y, r, a, b)
        if validate and gap_dip is not None and dip_applies(dips[:nd], rel[:nd], cal.width):
            gaps_seen = np.nan_to_num(dips, nan=-np.inf) > float(gap_dip)
            log.info("contacts: %d candidates show a gap between their rims (not valid)",
                     int((gaps_seen & valid).sum()))
            valid &= ~gaps_seen

    ii = np.concatenate([ids[a], ids[wa]])
    jj = np.concatenate([ids[b], wid])
    # ids can be in any order in the disks table: restore i < j for disk pairs
    swap = (np.arange(nd + nw) < nd) & (ii > jj)
    ii[swap], jj[swap] = jj[swap], ii[swap]
    out = pd.DataFrame({
        schema.I: ii, schema.J: jj,
        schema.X: np.concatenate([xc, wxf]), schema.Y: np.concatenate([yc, wyf]),
        schema.KIND: [schema.KIND_DISK] * nd + [schema.KIND_WALL] * nw,
        schema.GAP: np.concatenate([gap, wgap]),
        schema.VALID: valid, schema.G2: g2c, CONTRAST: contrast, schema.GAP_DIP: dips,
    })
    if evidence is not None:
        out[FIT_EVIDENCE] = evidence
        out[FIT_FORCE] = fit_force
    out["_w"] = np.arange(nd + nw) >= nd
    out = out.sort_values(["_w", schema.I, schema.J], kind="stable").drop(columns="_w")
    return _fit_columns(out.reset_index(drop=True), force_fit)


def valid_only(contacts: pd.DataFrame) -> pd.DataFrame:
    """The rows of a :func:`find_contacts` table marked valid (index reset)."""
    if schema.VALID not in contacts.columns:
        raise ValueError("contacts table has no 'valid' column")
    return contacts[contacts[schema.VALID].to_numpy(dtype=bool)].reset_index(drop=True)
