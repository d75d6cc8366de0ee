"""Hypothesis properties of the scoring geometry: bounds, symmetry, invariance, identities."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from photoelastic import schema as S
from photoelastic.score.buffers import buffer_scores, coherence_depth
from photoelastic.score.matching import compare, skill
from photoelastic.score.polylines import (
    direction_error,
    frechet,
    jaccard,
    polyline_length,
    resample,
)

coord = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)
polyline = st.lists(point, min_size=2, max_size=8).map(lambda p: np.array(p, dtype=float))
# widths are scaled by an irrational-ish factor so they rarely tie exactly with the
# distances of the integer-heavy coordinates hypothesis likes (a tie is a
# measure-zero set that round-off under rotation could flip)
width = st.floats(0.05, 30.0).map(lambda w: w * math.pi / 3)
angle = st.floats(0.0, 2 * math.pi)

SETTINGS = settings(deadline=None, derandomize=True, max_examples=60)


def rigid(p, theta, shift):
    c, s = math.cos(theta), math.sin(theta)
    return p @ np.array([[c, s], [-s, c]]) + np.asarray(shift)


def long_enough(p):
    return polyline_length(p) > 1e-3


@SETTINGS
@given(polyline, polyline, width)
def test_bounds_and_swap_symmetry(a, b, w):
    ab = buffer_scores(a, b, width=w)
    ba = buffer_scores(b, a, width=w)
    for k in ("precision", "recall", "f1"):
        assert 0.0 <= ab[k] <= 1.0
    assert ab["precision"] == ba["recall"] and ab["recall"] == ba["precision"]
    assert ab["f1"] == ba["f1"]
    assert min(ab["precision"], ab["recall"]) - 1e-12 <= ab["f1"] <= max(ab["precision"],
                                                                         ab["recall"]) + 1e-12


@SETTINGS
@given(polyline, width)
def test_identical_curves(a, w):
    assume(long_enough(a))
    r = buffer_scores(a, a, width=w)
    assert r["f1"] == 1.0
    assert frechet(a, a) == 0.0
    assert math.isclose(coherence_depth(a, a, width=w), polyline_length(a), rel_tol=1e-9)
    e = direction_error(a, a, length=w)
    assert e == 0.0 or math.isnan(e)  # NaN only when the chord over the span is zero


@SETTINGS
@given(polyline, polyline, width)
def test_monotone_in_width(a, b, w):
    lo = buffer_scores(a, b, width=w)
    hi = buffer_scores(a, b, width=2 * w)
    assert hi["precision"] >= lo["precision"] - 1e-12
    assert hi["recall"] >= lo["recall"] - 1e-12
    assert coherence_depth(a, b, width=2 * w) >= coherence_depth(a, b, width=w) - 1e-9


@SETTINGS
@given(polyline, polyline, width, angle, point)
def test_rigid_motion_invariance(a, b, w, theta, shift):
    r0 = buffer_scores(a, b, width=w)
    r1 = buffer_scores(rigid(a, theta, shift), rigid(b, theta, shift), width=w)
    for k in ("precision", "recall", "f1"):
        # lengths are continuous in the geometry away from exact ties
        assert math.isclose(r0[k], r1[k], abs_tol=1e-7)
    assert math.isclose(frechet(a, b), frechet(rigid(a, theta, shift), rigid(b, theta, shift)),
                        rel_tol=1e-9, abs_tol=1e-9)
    assert math.isclose(coherence_depth(a, b, width=w),
                        coherence_depth(rigid(a, theta, shift), rigid(b, theta, shift), width=w),
                        rel_tol=1e-6, abs_tol=1e-6)


@SETTINGS
@given(polyline, polyline, width, st.floats(0.05, 20.0))
def test_consistent_scaling(a, b, w, k):
    r0 = buffer_scores(a, b, width=w)
    r1 = buffer_scores(a * k, b * k, width=w * k)
    for key in ("precision", "recall", "f1"):
        assert math.isclose(r0[key], r1[key], abs_tol=1e-7)
    assert math.isclose(frechet(a * k, b * k), k * frechet(a, b), rel_tol=1e-9, abs_tol=1e-9)


@SETTINGS
@given(polyline, polyline)
def test_frechet_symmetric_and_above_hausdorff(a, b):
    f = frechet(a, b)
    assert f == frechet(b, a)
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    hausdorff = max(d.min(axis=1).max(), d.min(axis=0).max())
    assert f >= hausdorff - 1e-12
    # the coupling must pair the two starts and the two ends
    assert f >= max(d[0, 0], d[-1, -1]) - 1e-12


@SETTINGS
@given(st.floats(0.0, 2 * math.pi), st.floats(1.0, 40.0), st.floats(2.0, 60.0), point)
def test_line_shifted_by_three_quarters_d(theta, length_d, d, origin):
    """A straight chain 0.75 d to the side: F1 = 1 at w = 1 d, 0 at w = 0.5 d."""
    u = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-u[1], u[0]])
    a = np.asarray(origin) + np.outer(np.linspace(0.0, length_d * d, 7), u)
    b = a + 0.75 * d * n
    assert buffer_scores(b, a, width=1.0 * d)["f1"] == 1.0
    assert buffer_scores(b, a, width=0.5 * d)["f1"] == 0.0


@SETTINGS
@given(polyline, st.floats(2.0, 60.0), angle)
def test_any_curve_translated_by_three_quarters_d_is_matched_at_1d(a, d, phi):
    # every point of the copy is within 0.75 d of its original: all matched at 1 d
    b = a + 0.75 * d * np.array([math.cos(phi), math.sin(phi)])
    assert buffer_scores(b, a, width=1.0 * d)["f1"] == 1.0
    assert frechet(a, b) <= 0.75 * d * (1 + 1e-12)


@SETTINGS
@given(polyline, polyline, width)
def test_coherence_depth_bounds(a, b, w):
    c = coherence_depth(a, b, width=w)
    assert 0.0 <= c <= min(polyline_length(a), polyline_length(b)) + 1e-9
    assert c == coherence_depth(b, a, width=w)


@SETTINGS
@given(polyline, polyline, st.floats(0.1, 100.0))
def test_direction_error_bounds_and_symmetry(a, b, length):
    e = direction_error(a, b, length=length)
    assume(not math.isnan(e))
    assert 0.0 <= e <= 180.0
    assert math.isclose(e, direction_error(b, a, length=length), abs_tol=1e-9)


@SETTINGS
@given(st.sets(st.integers(-3, 30)), st.sets(st.integers(-3, 30)))
def test_jaccard_bounds_and_symmetry(a, b):
    j = jaccard(a, b)
    assume(not math.isnan(j))
    assert 0.0 <= j <= 1.0 and j == jaccard(b, a)
    assert jaccard(a | {100}, a | {100}) == 1.0


@SETTINGS
@given(polyline, st.floats(0.05, 20.0))
def test_resample_keeps_ends_and_spacing(a, step):
    assume(long_enough(a) and polyline_length(a) / step < 5000)
    r = resample(a, step)
    assert np.array_equal(r[0], a[0])
    # points within 1e-12 of the coordinate scale of their predecessor are dropped
    assert np.allclose(r[-1], a[-1], rtol=0, atol=1e-9)
    gaps = np.hypot(*np.diff(r, axis=0).T)
    assert np.all(gaps <= step * (1 + 1e-9))   # chords never exceed the arc step
    assert len(r) == math.ceil(polyline_length(a) / step * (1 - 1e-12)) + 1 or len(r) == \
        math.floor(polyline_length(a) / step) + 1
    assert polyline_length(r) <= polyline_length(a) * (1 + 1e-9)


@SETTINGS
@given(st.floats(0.0, 0.999), st.floats(0.0, 1.0))
def test_skill_identities(f_null, f):
    assert skill(f_null, f_null) == 0.0
    assert skill(1.0, f_null) == 1.0
    s = skill(f, f_null)
    assert s <= 1.0 + 1e-12
    assert (s > 0) == (f > f_null)


@pytest.mark.slow
@SETTINGS
@given(st.lists(polyline, min_size=1, max_size=3), st.floats(2.0, 40.0),
       st.permutations(range(3)))
def test_compare_of_a_prediction_with_itself(curves, d, perm):
    """Chains equal to the rays, in any order: every item pairs with its twin, F1 = 1."""
    curves = [c for c in curves if long_enough(c)]
    assume(curves)
    rays = pd.concat([pd.DataFrame({S.LOAD: 0, S.BRANCH: str(k), S.STEP: np.arange(len(c)),
                                    S.X: c[:, 0], S.Y: c[:, 1], S.DISK: -1})
                      for k, c in enumerate(curves)], ignore_index=True)
    order = [p for p in perm if p < len(curves)]
    chains = pd.concat([pd.DataFrame({S.CHAIN: n, S.ORDER: np.arange(len(curves[k])),
                                      S.X: curves[k][:, 0], S.Y: curves[k][:, 1],
                                      S.DISK: np.arange(len(curves[k])) + 100 * k})
                        for n, k in enumerate(order)], ignore_index=True)
    res = compare(rays, chains, diameter=d, reach=None)
    assert res["f1"]["0.5"] == 1.0 and res["f1"]["1"] == 1.0
    assert res["n_pairs"] == len(curves)
