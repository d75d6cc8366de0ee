"""Tracing the characteristic curves of a load through the P field: grain by grain or on the
smoothed field."""

from __future__ import annotations

import logging
import math
from typing import Literal, overload

import numpy as np
import pandas as pd

from photoelastic import schema as S
from photoelastic.theory.eigenform import (
    INWARD_X,
    INWARD_Y,
    split_load,
)
from photoelastic.theory.field import sample_field
from photoelastic.theory.loads import _inward_or_none
from photoelastic.theory.network import Network, build_network, infer_walls
from photoelastic.theory.walker import _Tracer

log = logging.getLogger(__name__)


A_PLUS, A_MINUS, TENSION, FLAG = S.A_PLUS, S.A_MINUS, S.TENSION, S.FLAG


#: field mode: a ray whose median coherence of the smoothed field is below this is warned
#: about (the field there is mostly cancelled orientations, THEORY 1)
LOW_COHERENCE = 0.5



def _no_trace_info(load: int) -> dict:
    """Per-load record of a load that was not traced (no characteristic direction)."""
    return {S.LOAD: load, A_PLUS: float("nan"), A_MINUS: float("nan"), TENSION: False,
            "split": "no_direction", "start_disk": -1, "theta_deg": float("nan"),
            "stop_plus": "no_direction", "stop_minus": "no_direction",
            "elliptic_plus": [], "elliptic_minus": []}


@overload
def trace(disks: pd.DataFrame, contacts: pd.DataFrame, fabric: pd.DataFrame,
          loads: pd.DataFrame, *, walls=..., field: str = ..., elliptic: str = ...,
          max_steps: int = ..., step: float = ..., smooth_width: float = ...,
          network: Network | None = ..., degenerate_tol: float = ...,
          return_loads: Literal[False] = ...) -> pd.DataFrame: ...


@overload
def trace(disks: pd.DataFrame, contacts: pd.DataFrame, fabric: pd.DataFrame,
          loads: pd.DataFrame, *, walls=..., field: str = ..., elliptic: str = ...,
          max_steps: int = ..., step: float = ..., smooth_width: float = ...,
          network: Network | None = ..., degenerate_tol: float = ...,
          return_loads: Literal[True]) -> tuple[pd.DataFrame, list[S.LoadTrace]]: ...


def trace(disks: pd.DataFrame, contacts: pd.DataFrame, fabric: pd.DataFrame,
          loads: pd.DataFrame, *, walls=None, field: str = "grain", elliptic: str = "straight",
          max_steps: int = 400, step: float = 0.25, smooth_width: float = 2.0,
          network: Network | None = None, degenerate_tol: float = 1e-3,
          return_loads: bool = False) -> pd.DataFrame | tuple[pd.DataFrame, list[S.LoadTrace]]:
    """Trace both characteristic branches from every load point.

    Parameters
    ----------
    disks, contacts : the frame's tables (px).
    fabric : DataFrame from :func:`photoelastic.theory.fabric_tensors` (same disk order).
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
    return_loads : bool
        Also return the per-load record (below).

    Returns
    -------
    DataFrame ``load, branch, step, x, y, disk, regime, flag`` (curves.csv); ``disk`` is
    -1 between grains. Rays are oriented into the packing (t . n_in > 0). The rows of
    a branch whose A < 0 (load outside the wedge) carry the flag ``tension`` too
    (flags joined with "|"). With ``return_loads``, also a list with one dict per load
    (``schema.LoadTrace``):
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
        meta = [_no_trace_info(int(k)) for k in loads[S.LOAD]]
        return (df, meta) if return_loads else df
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
    return (df, meta) if return_loads else df
