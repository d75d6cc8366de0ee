"""Per-frame overlay picture: disks by regime, contacts, P glyphs, loads, curves, chains.

Drawn with OpenCV on the frame itself (fringe signal, with the particle signal
blended in when the layout has one), downscaled so the longest side is at most
``max_side`` px; a scale bar in a corner, and a legend of what is drawn in a panel to the
right of the picture (never over it).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import pandas as pd

from photoelastic import schema
from photoelastic.forces import residual_picture

# RGB colours; looked up with regime labels read from the fabric table (or None when a
# disk has none), hence the loose key type
REGIME_COLOURS: dict[Any, tuple[int, int, int]] = {
    schema.HYPERBOLIC: (60, 140, 255),
    schema.ELLIPTIC: (255, 150, 30),
    schema.DEGENERATE: (170, 170, 170),
    schema.BOUNDARY: (190, 90, 220),
    schema.RATTLER: (255, 255, 255),
}
DISK_COLOUR = (80, 200, 255)         # disks when there is no fabric
CONTACT_COLOUR = (60, 230, 60)
REJECTED_COLOUR = (120, 120, 120)    # contact candidates the validation rejected (rings)
WALL_COLOUR = (205, 133, 63)        # brown: apart from the yellow '-' branch
LOAD_COLOUR = (255, 0, 255)
CURVE_COLOURS = {schema.BRANCH_PLUS: (0, 255, 255), schema.BRANCH_MINUS: (255, 255, 0)}
CHAIN_COLOUR = (255, 40, 40)
GLYPH_COLOUR = (255, 255, 255)        # P's axis of its positive eigenvalue
FORCE_COLOUR = (0, 0, 0)               # fitted contact forces: black, apart from every hue
GLYPH_NEG_COLOUR = (255, 120, 120)    # ... and of its negative one (thin; chains are thick)


BACKGROUNDS = ("mix", "particle", "fringe")


#: opacity of the residual picture over the fitted disks
RESIDUAL_ALPHA = 0.6


def _base_image(frame, scale: float, background: str = "mix") -> np.ndarray:
    """The frame as a grey RGB picture, already downscaled (so big frames stay cheap):
    the mean of the particle and fringe signals (``"mix"``), or one of them alone."""
    def prep(a):
        a = np.asarray(a, dtype=np.float32)
        if not np.isfinite(a).all():    # (a copy of a 4K frame costs more than the scan)
            a = np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=0.0)
        if scale < 1.0:
            h, w = a.shape
            a = cv2.resize(a, (max(1, round(w * scale)), max(1, round(h * scale))),
                           interpolation=cv2.INTER_AREA)
        return a

    if background not in BACKGROUNDS:
        raise ValueError(f"overlay background must be one of {BACKGROUNDS}, got {background!r}")
    same = frame.particle is frame.fringe or np.shares_memory(frame.particle, frame.fringe)
    if background == "particle" and not same:
        grey = prep(frame.particle)
    else:
        fr = prep(frame.fringe)
        grey = fr if same or background == "fringe" else 0.5 * fr + 0.5 * prep(frame.particle)
    lo, hi = np.percentile(grey, [0.5, 99.5]) if grey.size else (0.0, 1.0)
    k = 1.0 / (hi - lo) if hi > lo else 1.0
    g8 = (np.clip((grey - lo) * k, 0, 1) * 200).astype(np.uint8)  # headroom for drawn colours
    return np.dstack([g8, g8, g8])


def _pts(xy: npt.ArrayLike, s: float) -> np.ndarray:
    # pixel centres are at integer coordinates; cv2 draws with `shift` for sub-pixel accuracy.
    # A shrunk base image maps source x to (x + 0.5) s - 0.5 (cv2.resize's pixel areas)
    return np.round(((np.asarray(xy, float) + 0.5) * s - 0.5) * 16).astype(np.int32)


def draw_overlay(frame, *, disks: pd.DataFrame | None = None, contacts: pd.DataFrame | None = None,
                 fabric: pd.DataFrame | None = None, loads: pd.DataFrame | None = None,
                 curves: pd.DataFrame | None = None, chains: pd.DataFrame | None = None,
                 walls: list | None = None, max_side: int = 1600,
                 px_per_mm: float | None = None, background: str = "fringe",
                 forces: pd.DataFrame | None = None,
                 residual: np.ndarray | None = None) -> np.ndarray:
    """Render the overlay; returns an (H', W', 3) uint8 RGB image. ``background``: the
    picture under the drawing, ``"mix"`` (mean of particle and fringe signals),
    ``"particle"`` or ``"fringe"`` (to check chains against the fringes themselves).
    ``forces`` (the forces stage's table): each contact's force as a segment through its
    contact point along (fx, fy), a mean disk radius long at the frame's largest force.
    ``residual`` ((H, W) float, NaN off the fitted disks; ``forces.residual_image``): its
    picture (``forces.residual_picture``) blended over the fitted disks, so a disk whose
    forces do not explain its fringes shows red and blue."""
    h, w = np.asarray(frame.fringe).shape[:2]
    s = min(1.0, max_side / max(h, w, 1))
    img = np.ascontiguousarray(_base_image(frame, s, background))
    H, W = img.shape[:2]
    if residual is not None and np.shape(residual) == (h, w):
        pic = residual_picture(residual)
        on = np.isfinite(residual).astype(np.uint8)
        if (H, W) != (h, w):
            pic = cv2.resize(pic, (W, H), interpolation=cv2.INTER_AREA)
            on = cv2.resize(on, (W, H), interpolation=cv2.INTER_NEAREST)
        on = on.astype(bool)
        img[on] = (RESIDUAL_ALPHA * pic[on] + (1.0 - RESIDUAL_ALPHA) * img[on]).astype(np.uint8)
    lw = max(1, round(max(H, W) / 800))
    sh = 4  # 4 fractional bits -> coordinates * 16

    regimes = {}
    if fabric is not None and len(fabric) and schema.REGIME in fabric:
        regimes = dict(zip(fabric[schema.ID].to_numpy(), fabric[schema.REGIME].to_numpy()))
    drawn: list[tuple[str, tuple[int, int, int]]] = []   # legend entries, as drawn
    have_disks = disks is not None and len(disks)
    if have_disks:
        assert disks is not None  # have_disks implies it
        xy = _pts(disks[[schema.X, schema.Y]].to_numpy(), s)
        rr = np.round(disks[schema.R].to_numpy(float) * s * 16).astype(np.int32)
        seen = set()
        for k, did in enumerate(disks[schema.ID].to_numpy()):
            reg = regimes.get(did) if regimes else None
            col = REGIME_COLOURS.get(reg, DISK_COLOUR)
            seen.add(reg if reg in REGIME_COLOURS else None)
            cv2.circle(img, (int(xy[k, 0]), int(xy[k, 1])), int(max(rr[k], 16)), col, lw,
                       cv2.LINE_AA, sh)
        # the fabric's "rattler": pruned from the network with fewer than two contacts left
        # (a disk with one valid contact, or one hanging on such a disk), not only a caged one
        names = {schema.RATTLER: "rattler (< 2 contacts in the network)"}
        drawn += [(names.get(name, name), col) for name, col in REGIME_COLOURS.items()
                  if name in seen]
        if None in seen:
            drawn.append(("disk" if not regimes else "disk, no regime", DISK_COLOUR))
    if walls:
        for wall in walls:
            tx, ty = -wall.ny, wall.nx
            L = 4 * max(h, w)
            p0 = _pts([[wall.x0 - L * tx, wall.y0 - L * ty]], s)[0]
            p1 = _pts([[wall.x0 + L * tx, wall.y0 + L * ty]], s)[0]
            cv2.line(img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), WALL_COLOUR,
                     lw, cv2.LINE_AA, sh)
        drawn.append(("wall", WALL_COLOUR))
    if contacts is not None and len(contacts) and have_disks:
        valid = contacts[schema.VALID].astype(bool).to_numpy() if schema.VALID in contacts \
            else np.ones(len(contacts), bool)
        cxy = _pts(contacts[[schema.X, schema.Y]].to_numpy(), s)
        rad = max(2, lw + 1) * 16
        for k in range(len(contacts)):
            if valid[k]:
                cv2.circle(img, (int(cxy[k, 0]), int(cxy[k, 1])), rad, CONTACT_COLOUR, -1,
                           cv2.LINE_AA, sh)
            else:
                cv2.circle(img, (int(cxy[k, 0]), int(cxy[k, 1])), rad, REJECTED_COLOUR, 1,
                           cv2.LINE_AA, sh)
        if valid.any():
            drawn.append(("contact", CONTACT_COLOUR))
        if (~valid).any():
            drawn.append(("rejected contact candidate", REJECTED_COLOUR))
    if fabric is not None and len(fabric) and have_disks:
        signs = _draw_glyphs(img, disks, fabric, s, lw)
        drawn += [(f"P axis, eigenvalue {'>' if sg > 0 else '<'} 0",
                   GLYPH_COLOUR if sg > 0 else GLYPH_NEG_COLOUR) for sg in (1, -1) if sg in signs]
    if forces is not None and len(forces) and disks is not None and len(disks):
        if _draw_forces(img, forces, float(np.median(disks[schema.R])), s, lw, sh):
            drawn.append(("contact force (length ~ |f|)", FORCE_COLOUR))
    if chains is not None and len(chains):
        for _, ch in chains.sort_values([schema.CHAIN, schema.ORDER]).groupby(schema.CHAIN):
            p = _pts(ch[[schema.X, schema.Y]].to_numpy(), s).reshape(-1, 1, 2)
            cv2.polylines(img, [p], False, CHAIN_COLOUR, 3 * lw, cv2.LINE_AA, sh)
        drawn.append(("observed chain", CHAIN_COLOUR))
    if curves is not None and len(curves):
        branches = set()
        for (_, br), cu in curves.sort_values([schema.LOAD, schema.BRANCH, schema.STEP]).groupby(
                [schema.LOAD, schema.BRANCH]):
            p = _pts(cu[[schema.X, schema.Y]].to_numpy(), s).reshape(-1, 1, 2)
            cv2.polylines(img, [p], False, CURVE_COLOURS.get(br, (0, 255, 255)), lw + 1,
                          cv2.LINE_AA, sh)
            branches.add(br)
        drawn += [(f"predicted {'+' if br == schema.BRANCH_PLUS else '-'}", col)
                  for br, col in CURVE_COLOURS.items() if br in branches]
    if loads is not None and len(loads):
        drawn.append(("load", LOAD_COLOUR))
        for _, ld in loads.iterrows():
            f = np.array([ld[schema.FX], ld[schema.FY]], float)
            n = np.hypot(*f)
            u = f / n if n > 0 else np.array([0.0, 1.0])
            tip = np.array([ld[schema.X], ld[schema.Y]])
            L = 60.0 / max(s, 1e-9)
            tail = tip - u * L
            cv2.arrowedLine(img, tuple(int(v) for v in _pts([tail], s)[0]),
                            tuple(int(v) for v in _pts([tip], s)[0]), LOAD_COLOUR, 2 * lw,
                            cv2.LINE_AA, sh, 0.25)
    _scale_bar(img, s, lw, px_per_mm)
    return _legend(img, lw, drawn)


def _draw_forces(img, forces: pd.DataFrame, r: float, s: float, lw: int, sh: int) -> bool:
    """Force segments centred on the contact points, length proportional to |f|."""
    f = forces[[schema.FX, schema.FY]].to_numpy(float)
    mag = np.hypot(f[:, 0], f[:, 1])
    ok = np.isfinite(mag) & (mag > 0)
    if not ok.any():
        return False
    half = 0.5 * r * mag / mag[ok].max()
    u = f / np.where(ok, mag, 1.0)[:, None]
    c = forces[[schema.X, schema.Y]].to_numpy(float)
    a = _pts(c - u * half[:, None], s)
    b = _pts(c + u * half[:, None], s)
    for k in np.flatnonzero(ok):
        cv2.line(img, (int(a[k, 0]), int(a[k, 1])), (int(b[k, 0]), int(b[k, 1])),
                 FORCE_COLOUR, lw + 1, cv2.LINE_AA, sh)
    return True


def _draw_glyphs(img, disks, fabric, s, lw) -> set:
    """P's principal axes on each grain; returns the signs (+1, -1) of the axes drawn."""
    f = fabric.merge(disks[[schema.ID, schema.X, schema.Y, schema.R]], on=schema.ID)
    f = f[np.isfinite(f[schema.PXX]) & np.isfinite(f[schema.PXY]) & np.isfinite(f[schema.PYY])]
    signs: set = set()
    if not len(f):
        return signs
    P = np.stack([np.stack([f[schema.PXX], f[schema.PXY]], -1),
                  np.stack([f[schema.PXY], f[schema.PYY]], -1)], -2)
    vals, vecs = np.linalg.eigh(P)
    scale = np.nanmax(np.abs(vals)) if np.isfinite(vals).any() else 0.0
    if not scale > 0:
        return signs
    # every axis's end points in one pass (the same float arithmetic as one at a time), then
    # drawn grain by grain as before: a per-grain .iloc loop took 0.6 s on 1000 disks
    c = f[[schema.X, schema.Y]].to_numpy(float)
    r = f[schema.R].to_numpy(float) * 0.6
    L = r[:, None] * np.sqrt(np.abs(vals) / scale)                   # (N, 2): per axis
    ends = [np.concatenate([_pts(c - L[:, m, None] * vecs[:, :, m], s),
                            _pts(c + L[:, m, None] * vecs[:, :, m], s)], axis=1).tolist()
            for m in range(2)]
    draw = ~(L * s < 1)
    for k, m in zip(*np.nonzero(draw)):
        col = GLYPH_COLOUR if vals[k, m] > 0 else GLYPH_NEG_COLOUR
        signs.add(1 if vals[k, m] > 0 else -1)
        x0, y0, x1, y1 = ends[m][k]
        cv2.line(img, (x0, y0), (x1, y1), col, max(1, lw), cv2.LINE_AA, 4)
    return signs


def _legend(img, lw, items) -> np.ndarray:
    """The picture with a panel to its right listing ``items`` (label, colour): only what
    was drawn, and never over the picture (a corner box covered its disks). Too short a
    picture for the list keeps no legend."""
    if not items:
        return img
    fs = 0.4 * lw
    lh = int(16 * lw)
    text_w = max(cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)[0][0]
                 for name, _ in items)
    wbox, hbox = 16 + 12 * lw + text_w + 10, lh * len(items) + 8
    H, W = img.shape[:2]
    if H < hbox + 10:
        return img
    panel = np.full((H, wbox, 3), 32, np.uint8)
    for k, (name, col) in enumerate(items):
        y = 5 + 4 + lh * k + lh // 2
        cv2.rectangle(panel, (6, y - 4 * lw), (6 + 12 * lw, y + 4 * lw), col, -1)
        # a light outline keeps a dark swatch (the black force segments) visible on the box
        cv2.rectangle(panel, (6, y - 4 * lw), (6 + 12 * lw, y + 4 * lw), (200, 200, 200), 1)
        cv2.putText(panel, name, (12 + 12 * lw, y + 4 * lw), cv2.FONT_HERSHEY_SIMPLEX, fs,
                    (255, 255, 255), 1, cv2.LINE_AA)
    return np.ascontiguousarray(np.concatenate([img, panel], axis=1))


def _round_length(target: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``target`` (> 0): a scale bar's length."""
    k = np.floor(np.log10(max(target, 1e-12)))
    for m in (5.0, 2.0, 1.0):
        if m * 10 ** k <= target:
            return float(m * 10 ** k)
    return float(10 ** k)


def _scale_bar(img, s, lw, px_per_mm) -> None:
    H, W = img.shape[:2]
    target = W / 6 / s  # source px: a bar of about a sixth of the picture
    if px_per_mm:
        mm = _round_length(target / px_per_mm)
        length, label = mm * px_per_mm, f"{mm:g} mm"
    else:
        length = _round_length(max(target, 1.0))
        label = f"{length:g} px"
    L = int(round(length * s))
    if L < 4 or W < L + 20 or H < 30:
        return
    y = H - 10 - 4 * lw
    cv2.line(img, (W - 10 - L, y), (W - 10, y), (255, 255, 255), 2 * lw)
    (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * lw, 1)
    cv2.putText(img, label, (W - 10 - max(L, tw), y - 6 * lw), cv2.FONT_HERSHEY_SIMPLEX,
                0.4 * lw, (255, 255, 255), 1, cv2.LINE_AA)
