"""Flamant disk stress and the photoelastic intensity against closed forms (THEORY.md s. 3)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from photoelastic import schema
from synthetic_images import packings as pk
from synthetic_images.render import RenderOptions, render
from synthetic_images.stress import dark_field, disk_stress, principal_difference


def _flamant_only(x, y, radius, angles, forces):
    """Independent plain-loop Flamant sum without the isotropic term."""
    sxx = np.zeros_like(x)
    sxy = np.zeros_like(x)
    syy = np.zeros_like(x)
    for a, f in zip(angles, forces):
        dx = x - radius * np.cos(a)
        dy = y - radius * np.sin(a)
        rho = np.hypot(dx, dy)
        ex, ey = dx / rho, dy / rho
        amp = -(2 / np.pi) * (f[0] * ex + f[1] * ey) / rho
        sxx += amp * ex * ex
        sxy += amp * ex * ey
        syy += amp * ey * ey
    return sxx, sxy, syy


def _balanced_loads(k, seed):
    """K rim loads (angles, forces) with zero net force and torque: random then projected."""
    g = np.random.default_rng(seed)
    ang = np.sort(g.uniform(0, 2 * np.pi, k))
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    f = -u * g.uniform(0.5, 1.5, (k, 1)) + g.normal(0, 0.3, (k, 2))   # mostly compressive
    # constraint rows: sum fx, sum fy, sum (u x f); remove the minimal-norm violation
    a = np.zeros((3, 2 * k))
    a[0, 0::2] = 1
    a[1, 1::2] = 1
    a[2, 0::2] = -u[:, 1]
    a[2, 1::2] = u[:, 0]
    v = f.ravel()
    v = v - a.T @ np.linalg.solve(a @ a.T, a @ v)
    return ang, v.reshape(k, 2)


@pytest.mark.parametrize("radius", [1.0, 50.0, 0.005])
@pytest.mark.parametrize("force", [0.1, 2.0])
def test_diametric_centre_stress(radius, force):
    # vertical diametric load: F pressing down at the top (angle -pi/2 in y-down axes) and
    # up at the bottom; with cap = 0 the closed form must hold to round-off
    sxx, sxy, syy = disk_stress(np.array([0.0]), np.array([0.0]), radius=radius,
                                angles=[-np.pi / 2, np.pi / 2],
                                forces=[[0.0, force], [0.0, -force]], cap=0.0)
    scale = force / (np.pi * radius)
    assert sxx[0] == pytest.approx(scale, rel=1e-12)
    assert syy[0] == pytest.approx(-3 * scale, rel=1e-12)
    assert abs(sxy[0]) < 1e-12 * scale


def test_diametric_horizontal_is_the_rotation():
    # the same load along x swaps the components
    sxx, _, syy = disk_stress(np.array([0.0]), np.array([0.0]), radius=2.0, angles=[0, np.pi],
                              forces=[[-1.0, 0.0], [1.0, 0.0]], cap=0.0)
    assert sxx[0] == pytest.approx(-3 / (2 * np.pi), rel=1e-12)
    assert syy[0] == pytest.approx(1 / (2 * np.pi), rel=1e-12)


def test_cap_only_matters_near_the_load():
    # default cap 0.03 R changes the centre stress by ~ (0.03)^2 / 2 relative
    args = dict(radius=1.0, angles=[-np.pi / 2, np.pi / 2], forces=[[0, 1.0], [0, -1.0]])
    s0 = disk_stress(np.array([0.0]), np.array([0.0]), cap=0.0, **args)
    s1 = disk_stress(np.array([0.0]), np.array([0.0]), **args)
    assert abs(s1[2][0] - s0[2][0]) < 1e-3 * abs(s0[2][0])
    # and bounds it at the load point instead of diverging
    near = disk_stress(np.array([0.0]), np.array([-0.999]), **args)
    assert np.all(np.isfinite(near)) and abs(near[2][0]) < 100


@settings(deadline=None, derandomize=True, max_examples=25)
@given(k=st.integers(2, 7), seed=st.integers(0, 10_000))
def test_rim_is_traction_free_for_balanced_loads(k, seed):
    ang, f = _balanced_loads(k, seed)
    radius = 1.7
    th = np.linspace(0, 2 * np.pi, 721)[:-1]
    # away from the loads: angular distance > 0.05 rad
    dmin = np.min(np.abs(np.angle(np.exp(1j * (th[:, None] - ang[None, :])))), axis=1)
    th = th[dmin > 0.05]
    nx, ny = np.cos(th), np.sin(th)
    sxx, sxy, syy = disk_stress(radius * nx, radius * ny, radius=radius, angles=ang, forces=f,
                                cap=0.0)
    tx = sxx * nx + sxy * ny
    ty = sxy * nx + syy * ny
    # the traction scale of a load |F| at angular distance 0.05 is |F| / (R 0.05); round-off
    # of the cancelling terms is ~1e-12 of that
    scale = np.abs(f).max() / (radius * 0.05)
    assert np.max(np.hypot(tx, ty)) < 1e-9 * scale


@settings(deadline=None, derandomize=True, max_examples=25)
@given(k=st.integers(2, 6), seed=st.integers(0, 10_000))
def test_isotropic_term_leaves_the_fringes_unchanged(k, seed):
    ang, f = _balanced_loads(k, seed)
    g = np.random.default_rng(seed + 1)
    rad = 1.0
    rr = np.sqrt(g.uniform(0, 0.9, 200))
    th = g.uniform(0, 2 * np.pi, 200)
    x, y = rad * rr * np.cos(th), rad * rr * np.sin(th)
    full = disk_stress(x, y, radius=rad, angles=ang, forces=f, cap=0.0)
    bare = _flamant_only(x, y, rad, ang, f)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    iso = -(1 / (2 * np.pi * rad)) * np.sum(np.sum(f * u, axis=1))
    np.testing.assert_allclose(full[0] - bare[0], iso, atol=1e-9)
    np.testing.assert_allclose(full[2] - bare[2], iso, atol=1e-9)
    np.testing.assert_allclose(full[1], bare[1], atol=1e-9)
    d_full = principal_difference(*full)
    d_bare = principal_difference(*bare)
    np.testing.assert_allclose(d_full, d_bare, atol=1e-9)
    np.testing.assert_allclose(dark_field(d_full, 3.0), dark_field(d_bare, 3.0), atol=1e-9)


def _single_disk(radius, force, *, axis="y"):
    c = 4 * radius
    if axis == "y":
        pts = [(c, c - radius, 0.0, force), (c, c + radius, 0.0, -force)]
    else:
        pts = [(c - radius, c, force, 0.0), (c + radius, c, -force, 0.0)]
    disks = pd.DataFrame({schema.ID: [0], schema.X: [c], schema.Y: [c], schema.R: [radius]})
    contacts = pd.DataFrame({schema.I: [0, 0], schema.J: [-3, -4],
                             schema.X: [p[0] for p in pts], schema.Y: [p[1] for p in pts],
                             schema.KIND: [schema.KIND_WALL] * 2, schema.GAP: [0.0, 0.0],
                             schema.FX: [p[2] for p in pts], schema.FY: [p[3] for p in pts]})
    return pk.Packing(disks=disks, contacts=contacts), int(c)


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("force", [0.05, 0.3, 1.0])
@pytest.mark.parametrize("axis", ["x", "y"])
def test_rendered_centre_intensity(polarity, force, axis):
    radius, f_sigma, px_per_m = 50.0, 100.0, 10000.0
    packing, c = _single_disk(radius, force, axis=axis)
    opts = RenderOptions(f_sigma=f_sigma, px_per_m=px_per_m, polarity=polarity, noise=0.0,
                         blur_sigma=0.0, bit_depth=0)
    out = render(packing, opts, rng=0)
    r_m = radius / px_per_m
    expect = np.sin(4 * force / (r_m * f_sigma)) ** 2
    if polarity == "bright":
        expect = 1 - expect
    # float32 evaluation and the 1.5 px contact cap (relative 4.5e-4 on the phase, which is
    # at most 16 rad here) bound the error by ~1e-2 in intensity; 2e-3 of s1 - s2 below
    assert out.fringe_clean[c, c] == pytest.approx(expect, abs=1e-2)
    assert out.s_diff[c, c] == pytest.approx(4 * force / (np.pi * r_m), rel=2e-3)


@settings(max_examples=60, deadline=None)
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_principal_difference_is_the_eigenvalue_gap(sxx, sxy, syy):
    # s1 - s2 of the symmetric stress tensor: an identity, to round-off of its largest entry
    # (+1e-100: squares of stresses below ~1e-154 underflow to 0, far below any physical one)
    ev = np.linalg.eigvalsh(np.array([[sxx, sxy], [sxy, syy]]))
    scale = max(abs(sxx), abs(sxy), abs(syy))
    assert principal_difference(sxx, sxy, syy) == pytest.approx(ev[1] - ev[0],
                                                                abs=1e-12 * scale + 1e-100)


def test_quantise_rounds_each_level_to_itself():
    # k / top must come back as k (truncation without the half-step maps half of them to k-1)
    from synthetic_images.render import quantise
    for bits, top in ((8, 255), (16, 65535)):
        k = np.arange(top + 1)
        assert np.array_equal(quantise((k / top).astype(np.float32), bits), k)
        # and just below a half-level rounds down, just above rounds up
        lo = quantise(np.float32((k[:-1] + 0.49) / top), bits)
        hi = quantise(np.float32((k[:-1] + 0.51) / top), bits)
        assert np.array_equal(lo, k[:-1]) and np.array_equal(hi, k[1:])
