"""Forward model and inversion round trip on single disks: the fringes of one disk under
known rim forces (synthetic_images' Flamant superposition, rendered with noise) fitted back
by photoelastic.forces.contact_forces -- diametric, three-point, and loads with tangential
components, each balanced in force and torque."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema as S
from photoelastic.forces import contact_forces
from synthetic_images import RenderOptions
from synthetic_images.packings.base import Packing
from synthetic_images.render import render
from synthetic_images.truth import normal_tangential

F = 0.5   # N: a few fringes on these disks at the generator's default f_sigma


def _balanced(angles_deg, fn, ft):
    """(angles, fn, ft) with fn adjusted (least norm) so that the disk is in force balance;
    the torque balance is sum(ft) = 0, which the caller's ft satisfy."""
    a = np.radians(np.asarray(angles_deg, float))
    fn, ft = np.asarray(fn, float), np.asarray(ft, float)
    assert abs(ft.sum()) < 1e-12
    u = np.column_stack([np.cos(a), np.sin(a)])
    t = np.column_stack([-u[:, 1], u[:, 0]])
    # force on the disk: sum(-fn u + ft t) = 0  ->  U' dfn = residual, least-norm dfn
    res = (-fn[:, None] * u + ft[:, None] * t).sum(0)
    dfn, *_ = np.linalg.lstsq(u.T, res, rcond=None)
    return a, fn + dfn, ft


CASES = {
    # name: (angles deg, fn N, ft N) before balancing
    "diametric": ([90.0, 270.0], [F, F], [0.0, 0.0]),
    "diametric_oblique": ([30.0, 210.0], [F, F], [0.0, 0.0]),
    "three_point": ([90.0, 210.0, 330.0], [F, F, F], [0.0, 0.0, 0.0]),
    "three_point_uneven": ([90.0, 230.0, 320.0], [F, 0.7 * F, 0.8 * F], [0.0, 0.0, 0.0]),
    "tangential": ([90.0, 210.0, 330.0], [F, F, F], [0.15 * F, -0.15 * F, 0.0]),
    "tangential_four": ([0.0, 80.0, 180.0, 260.0], [F, 0.8 * F, F, 0.8 * F],
                        [0.1 * F, -0.1 * F, 0.1 * F, -0.1 * F]),
}


def _scene(case, radius, noise, seed=0):
    a, fn, ft = _balanced(*CASES[case])
    u = np.column_stack([np.cos(a), np.sin(a)])
    t = np.column_stack([-u[:, 1], u[:, 0]])
    f = -fn[:, None] * u + ft[:, None] * t
    m = 2.5 * radius
    x0 = y0 = m
    k = len(a)
    disks = pd.DataFrame({S.ID: [0], S.X: [x0], S.Y: [y0], S.R: [radius]})
    contacts = pd.DataFrame({
        S.I: np.zeros(k, np.int64), S.J: -np.arange(1, k + 1, dtype=np.int64),
        S.X: x0 + radius * u[:, 0], S.Y: y0 + radius * u[:, 1],
        S.KIND: S.KIND_WALL, S.GAP: 0.0, S.FX: f[:, 0], S.FY: f[:, 1]})
    pk = Packing(disks=disks, contacts=contacts, box=(0.0, 0.0, 2 * m, 2 * m))
    opts = RenderOptions(noise=noise, polarity="dark")
    return pk, render(pk, opts, rng=seed), opts


# measured 2026-12-22: a fit from the truth reaches a residual 37-60x smaller, so the search,
# not the model, fails: the sin^2 cost of a disk with ~2.3 fringes at its centre (28 px
# disk, 0.5 N) has basins of +-10-15 % in each force, and the ladder's best point lies in
# another when the tangential forces are uneven (the ladder has none; LM from it takes the
# wrong sign). The start from equal loads made to balance the disk in force and torque
# (fit_disks(balanced=True), the stage's) fixed three_point_uneven (fn off by 0.29 of the
# largest force with equal loads); here the normals balance already and the torque is nil,
# so it changes nothing. Tried and not adopted: Levenberg-Marquardt from the ladder's 2-3
# lowest local minima (fixes tangential_four only, +20-35 % time), random restarts around
# the ladder's best, 24-48 random force- and torque-balanced perturbations of the ladder's
# best or of the fit screened by their cost (fixed neither), a coordinate search over each
# force, a blurred coarse-to-fine pass, a start matched to the image's gradient energy. The
# wrong fits balance the disk (imbalance 0.01-0.10), so they are not flagged.
WRONG_BASIN = {("tangential", 28.0): "fn off by 0.30 of the largest force",
               ("tangential_four", 28.0): "fn off by 0.21 of the largest force"}


def _cases():
    for case in CASES:
        for radius in (28.0, 48.0):   # the direct and the block-averaged fit
            why = WRONG_BASIN.get((case, radius))
            marks = [pytest.mark.xfail(strict=True, reason=f"wrong basin: {why}")] if why else []
            yield pytest.param(case, radius, marks=marks, id=f"{case}-{radius:g}")


@pytest.mark.parametrize("case, radius", list(_cases()))
def test_single_disk_round_trip(case, radius):
    pk, rd, o = _scene(case, radius, noise=0.02)
    # the truth in the stage's convention, from the rendered packing itself
    fn_true, ft_true = normal_tangential(pk)
    c = pk.contacts.assign(**{S.VALID: True})
    forces, bal = contact_forces(rd.fringe, pk.disks, c, blur=o.blur_sigma,
                                 to_newton=o.f_sigma / o.px_per_m)
    assert len(forces) == len(c)
    # 5 % of the largest force on fn and tangential (the accuracy targets are 5 % fn
    # and 10 % of fn for ft on mechanical scenes; one clean disk must do at least as well)
    scale = float(fn_true.max())
    np.testing.assert_allclose(forces[S.FN].to_numpy(), fn_true, atol=0.05 * scale)
    np.testing.assert_allclose(forces[S.FT].to_numpy(), ft_true, atol=0.05 * scale)
    # the fitted forces balance the disk as the true ones do (a check reported, not forced)
    assert float(bal[S.FORCE_IMBALANCE].iloc[0]) < 0.1
    assert not forces[S.SUSPECT].any()
    # the fit explains the disk to its pixel noise (measured 0.86-0.93 at full resolution;
    # 10-14 on block-averaged disks, whose averaging the model approximates by a Gaussian)
    assert float(bal[S.MISFIT].iloc[0]) < (2.0 if radius <= 32 else 20.0)


@pytest.mark.parametrize("case, radius", list(WRONG_BASIN))
def test_a_wrong_basin_shows_in_the_misfit(case, radius):
    # the fits of the xfails above balance their disk but leave tens of times the pixel
    # noise (measured 33-44): the signal a flag could use, reported in balance.csv
    pk, rd, o = _scene(case, radius, noise=0.02)
    c = pk.contacts.assign(**{S.VALID: True})
    _, bal = contact_forces(rd.fringe, pk.disks, c, blur=o.blur_sigma,
                            to_newton=o.f_sigma / o.px_per_m)
    assert float(bal[S.FORCE_IMBALANCE].iloc[0]) < 0.25
    assert float(bal[S.MISFIT].iloc[0]) > 20.0
