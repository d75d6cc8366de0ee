"""Static equilibrium of a contact network under body forces, point loads and rigid bars.

The generalisation of :func:`synthetic_images.packings.mechanics._respond` used by the
physical scenes (gravity, a free surface, line loads): the same quasi-static linear elastic
path, plus

- body forces (a disk's weight): they act at the centre and are dropped for a disk that
  ends with no contact (a rattler the caller removes from the packing);
- rigid bars (line loads): a bar is a body with one degree of freedom, its displacement
  along its push direction d; it touches the disks it presses through springs of stiffness
  ``k_bar`` along d (force a_k d on disk k, a_k >= 0), and its total force F is applied to it
  (bar equilibrium: sum_k a_k = F). The bar's displacement is the Lagrange multiplier of
  that row, the same for every pressed disk, so the split among the disks is the elastic
  response's, not a chosen one; a bar contact that would pull (a_k < 0) opens.

Why the force formulation is the elastic solution: among the force fields that balance
every body, the linear elastic one minimises the complementary energy sum f^2 / (2 k), whose
Lagrange multipliers are the body displacements (normal stiffness 1, tangential
``kt_ratio``). Each step solves that minimum-norm problem with scipy's sparse LU
(``mechanics._lsqr``) on the contacts in their current state (sticking, sliding on
Coulomb's cone, open) and advances to the first state change.

What it does not do (as ``_respond``): positions stay fixed (small strain), so no contact
closes that was not in the initial set; an open contact never recloses and a sliding one
never sticks again (the path is monotone, so this matters only for loads that reverse); the
slip direction of a sliding contact is the sign of its tangential force when it reached the
cone, not checked against the slip it makes afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from synthetic_images.packings.mechanics import (
    _lsqr,
    active_directions,
    equilibrium_matrix,
    first_events,
)


@dataclass
class Bars:
    """Rigid bars of line loads, one row per bar contact (pressed disk candidate).

    Attributes
    ----------
    disk : (K,) int, the disk each bar contact presses.
    bar : (K,) int in 0..B-1, the bar it belongs to.
    dirs : (K, 2) unit push direction of its bar (force on the disk = a d).
    arms : (K, 2) contact point - disk centre, px.
    total : (B,) total force of each bar, internal units (along its direction).
    """

    disk: np.ndarray
    bar: np.ndarray
    dirs: np.ndarray
    arms: np.ndarray
    total: np.ndarray

    @property
    def n_bars(self) -> int:
        """Number of bars B."""
        return len(self.total)

    def subset(self, keep: np.ndarray) -> Bars:
        """The bars with only the bar contacts ``keep`` (bool, (K,)); totals unchanged."""
        return Bars(self.disk[keep], self.bar[keep], self.dirs[keep], self.arms[keep],
                    self.total)


@dataclass
class Response:
    """Result of :func:`respond`: contact states and forces (internal units).

    Attributes
    ----------
    alive : (C,) bool, contacts still closed.
    fn, ft : (C,) normal and tangential forces (0 on open contacts).
    sliding : (C,) bool, contacts on Coulomb's cone.
    bar_alive : (K,) bool; bar_force : (K,) a_k (0 on open bar contacts).
    ok : the residual reached round-off within ``max_steps``.
    steps : steps taken.
    residual : largest residual of a disk or bar row at the end.
    """

    alive: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    sliding: np.ndarray
    bar_alive: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    bar_force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ok: bool = False
    steps: int = 0
    residual: float = np.inf


def prune(n: int, ci: np.ndarray, cj: np.ndarray, alive: np.ndarray, bar_disk: np.ndarray,
          bar_alive: np.ndarray, extra: np.ndarray, *, min_contacts: int):
    """Iterative rattler removal with bar contacts: a disk needs ``min_contacts`` among its
    closed contacts, bar contacts and ``extra`` (per-disk count of point loads and, for
    frictionless disks, its weight); contacts of a removed disk open in cascade.

    Returns
    -------
    alive, bar_alive : updated copies.
    """
    alive = alive.copy()
    bar_alive = bar_alive.copy()
    while True:
        deg = extra.copy()
        np.add.at(deg, ci[alive], 1)
        dd = alive & (cj >= 0)
        np.add.at(deg, cj[dd], 1)
        np.add.at(deg, bar_disk[bar_alive], 1)
        bad = deg < min_contacts
        kill = alive & (bad[ci] | ((cj >= 0) & bad[np.maximum(cj, 0)]))
        kill_bar = bar_alive & bad[bar_disk]
        if not kill.any() and not kill_bar.any():
            return alive, bar_alive
        alive &= ~kill
        bar_alive &= ~kill_bar


def _bar_matrix(n: int, bars: Bars, cols: np.ndarray) -> scipy.sparse.csr_matrix:
    """Rows 3n disk rows + B bar rows for the bar contacts ``cols`` (one unknown each)."""
    k = len(cols)
    d = bars.disk[cols]
    u = bars.dirs[cols]
    arm = bars.arms[cols]
    tq = arm[:, 0] * u[:, 1] - arm[:, 1] * u[:, 0]
    col = np.arange(k)
    rows = np.concatenate([d, n + d, 2 * n + d, 3 * n + bars.bar[cols]])
    vals = np.concatenate([u[:, 0], u[:, 1], tq, -np.ones(k)])
    return scipy.sparse.csr_matrix((vals, (rows, np.tile(col, 4))),
                                   shape=(3 * n + bars.n_bars, k))


def respond(n: int, ci: np.ndarray, cj: np.ndarray, nvec: np.ndarray, arm_i: np.ndarray,
            arm_j: np.ndarray, fn0: np.ndarray, ft0: np.ndarray, *, fpoint: np.ndarray,
            fbody: np.ndarray, load_idx: np.ndarray, bars: Bars | None = None,
            a0: np.ndarray | None = None, mu: float,
            frictional: bool = True, kt_ratio: float = 0.5, k_bar: float = 1.0,
            max_steps: int = 4000, batch: float = 1.5) -> Response:
    """Quasi-static linear elastic response to point loads, body forces and bars.

    Parameters
    ----------
    n : number of disks.
    ci, cj : (C,) contact ends (cj < 0: a wall).
    nvec : (C, 2) unit normals (direction of a positive normal force on ci).
    arm_i, arm_j : (C, 2) lever arms of the contact point on ci and cj, px.
    fn0, ft0 : (C,) forces of the starting state (the prestress; zeros for none).
    fpoint : (n, 2) point loads through the disk centres (internal units).
    fbody : (n, 2) body forces at the centres (weights; dropped for a disk without contact).
    load_idx : disks with point loads (they count as a contact in the rattler rule).
    bars : rigid bars (line loads), or None.
    a0 : (K,) starting forces of the bar contacts (default zeros).
    mu : Coulomb friction coefficient (contacts and walls alike).
    frictional : False: normal forces only (frictionless disks).
    kt_ratio : tangential / normal contact stiffness.
    k_bar : stiffness of a bar contact / normal contact stiffness.
    max_steps : largest number of state changes.
    batch : events within ``batch`` x the first event's step length are taken together
        (their small remaining forces go back into the imbalance the next step removes).

    Returns
    -------
    Response. The loads are the full loads at the end of the path; the path scales the
    imbalance of the starting state (loads included) from 0 to 1, piecewise linearly.
    """
    c = len(ci)
    if bars is None:
        bars = Bars(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)),
                    np.zeros(0))
    kb = len(bars.disk)
    nb = bars.n_bars
    tvec = np.column_stack([-nvec[:, 1], nvec[:, 0]])
    bfull = scipy.sparse.hstack(
        [scipy.sparse.vstack([equilibrium_matrix(n, ci, cj, [nvec, tvec], arm_i, arm_j),
                              scipy.sparse.csr_matrix((nb, 2 * c))]),
         _bar_matrix(n, bars, np.arange(kb))]).tocsr()
    extra = np.zeros(n, int)
    np.add.at(extra, load_idx, 1)
    has_body = np.hypot(fbody[:, 0], fbody[:, 1]) > 0
    if not frictional:
        extra = extra + has_body      # a weight balances on two central forces
    min_c = 2 if frictional else 3
    alive, bar_alive = prune(n, ci, cj, np.ones(c, bool), bars.disk, np.ones(kb, bool), extra,
                             min_contacts=min_c)
    touched0 = np.zeros(n, bool)
    touched0[ci[alive]] = True
    touched0[cj[alive & (cj >= 0)]] = True
    touched0[bars.disk[bar_alive]] = True
    slide = np.zeros(c)                 # 0: sticking, +-1: sliding with ft = +-mu fn
    fn = np.where(alive, fn0, 0.0).astype(float)
    ft = np.where(alive, ft0 if frictional else 0.0, 0.0).astype(float)
    a = np.where(bar_alive, 0.0 if a0 is None else a0, 0.0).astype(float)
    scale = max(float(np.abs(fn0).mean()) if c else 0.0,
                float(np.hypot(*fpoint.T).max()) if n else 0.0,
                float(np.hypot(*fbody.T).max()) if n else 0.0,
                float(np.abs(bars.total).max()) if nb else 0.0)
    scale = scale if scale > 0 else 1.0
    ok = False
    resid = np.zeros(3 * n + nb)
    step_no = 0
    full = 0
    for step_no in range(max_steps):  # noqa: B007 (read after the loop)
        touched = np.zeros(n, bool)
        touched[ci[alive]] = True
        touched[cj[alive & (cj >= 0)]] = True
        touched[bars.disk[bar_alive]] = True
        body = np.where(touched[:, None], fbody, 0.0)
        load = np.concatenate([fpoint[:, 0] + body[:, 0], fpoint[:, 1] + body[:, 1],
                               np.zeros(n), bars.total])
        resid = bfull @ np.concatenate([fn, ft, a]) + load
        if np.abs(resid).max() < 1e-11 * scale:
            ok = True
            break
        stick, cols_n, cols_t, cols_s, dirs_i, dirs = active_directions(
            alive, slide, nvec, tvec, mu, frictional)
        cols_b = np.flatnonzero(bar_alive)
        wts = np.concatenate([np.ones(len(cols_n)), np.full(len(cols_t), kt_ratio),
                              np.ones(len(cols_s)), np.full(len(cols_b), k_bar)])
        amat = equilibrium_matrix(n, ci[dirs_i], cj[dirs_i], [dirs], arm_i[dirs_i],
                                  arm_j[dirs_i])
        amat = scipy.sparse.hstack([scipy.sparse.vstack(
            [amat, scipy.sparse.csr_matrix((nb, len(dirs_i)))]),
            _bar_matrix(n, bars, cols_b)]).tocsr()
        sq = np.sqrt(wts)
        dx = -sq * _lsqr(amat @ scipy.sparse.diags(sq), resid)
        dn = np.zeros(c)
        dt = np.zeros(c)
        da = np.zeros(kb)
        k1, k2, k3 = len(cols_n), len(cols_n) + len(cols_t), len(dirs_i)
        dn[cols_n] = dx[:k1]
        dt[cols_t] = dx[k1:k2]
        dn[cols_s] = dx[k2:k3]
        dt[cols_s] = slide[cols_s] * mu * dx[k2:k3]
        da[cols_b] = dx[k3:]
        # first event along the step: a contact or bar contact opens, or a sticking
        # contact reaches the cone
        hits, kind = first_events(np.maximum(fn, 0.0), fn, ft, dn, dt, alive, stick, mu,
                                  frictional)
        bhits = np.full(kb, np.inf)
        mb = bar_alive & (da < 0)
        bhits[mb] = np.maximum(a[mb], 0.0) / -da[mb]
        first = min(float(hits.min()) if c else np.inf, float(bhits.min()) if kb else np.inf)
        step = min(1.0, first)
        fn = fn + step * dn
        ft = ft + step * dt
        a = a + step * da
        if step >= 1.0:
            full += 1
            if full >= 3:
                # full steps that leave an imbalance: the active set is a mechanism for the
                # load (the packing would have to rearrange), no further event can help
                break
            continue
        full = 0
        event = alive & (hits <= step * batch + 1e-15)
        opened = event & (kind == 1)
        to_slide = event & (kind >= 2)
        slide[event & (kind == 2)] = 1.0
        slide[event & (kind == 3)] = -1.0
        ft[to_slide] = slide[to_slide] * mu * fn[to_slide]
        bar_open = bar_alive & (bhits <= step * batch + 1e-15)
        if opened.any() or bar_open.any():
            alive, bar_alive = prune(n, ci, cj, alive & ~opened, bars.disk,
                                     bar_alive & ~bar_open, extra, min_contacts=min_c)
            fn[~alive] = 0.0
            ft[~alive] = 0.0
            slide[~alive] = 0
            a[~bar_alive] = 0.0
    fn = np.where(alive, np.maximum(fn, 0.0), 0.0)
    ft = np.where(alive, ft, 0.0)
    a = np.where(bar_alive, np.maximum(a, 0.0), 0.0)
    touched = np.zeros(n, bool)
    touched[ci[alive]] = True
    touched[cj[alive & (cj >= 0)]] = True
    touched[bars.disk[bar_alive]] = True
    if ok and (has_body & touched0 & ~touched).any():
        # a disk that stood on contacts lost them all: its weight would have nothing to
        # act on (it falls), which is no static equilibrium
        ok = False
    return Response(alive=alive, fn=fn, ft=ft, sliding=alive & (slide != 0),
                    bar_alive=bar_alive, bar_force=a, ok=ok, steps=step_no + 1,
                    residual=float(np.abs(resid).max()) if len(resid) else 0.0)
