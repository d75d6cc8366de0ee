"""The faster scorer (issue 23) gives the values of the code it replaced: the Frechet sweep
against the textbook recursion, and a pair's reused coverages and direction against fresh
ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from photoelastic.score.buffers import _buffers, _coherence, _pair_coverage
from photoelastic.score.polylines import _direction, _frechet


def _frechet_textbook(p: np.ndarray, q: np.ndarray) -> float:
    """Eiter and Mannila's recursion, cell by cell."""
    n, m = len(p), len(q)
    ca = np.full((n, m), np.inf)
    for i in range(n):
        for j in range(m):
            d = math.hypot(*(p[i] - q[j]))
            if i == 0 and j == 0:
                ca[i, j] = d
            else:
                best = min(ca[i - 1, j] if i else np.inf, ca[i, j - 1] if j else np.inf,
                           ca[i - 1, j - 1] if i and j else np.inf)
                ca[i, j] = max(d, best)
    return float(ca[-1, -1])


def _walk(rng, n):
    return np.cumsum(rng.normal(0.0, 1.0, (n, 2)), axis=0)


@pytest.mark.parametrize("n, m", [(1, 1), (1, 7), (7, 1), (2, 2), (5, 9), (30, 12), (40, 41)])
def test_frechet_sweep_is_the_textbook_recursion(n, m):
    rng = np.random.default_rng(n * 100 + m)
    for _ in range(5):
        p, q = _walk(rng, n), _walk(rng, m)
        assert _frechet(p, q) == _frechet_textbook(p, q)


def test_reused_coverages_give_the_fresh_buffer_scores_and_depths():
    rng = np.random.default_rng(3)
    widths = np.array([2.0, 5.0, 9.0])
    for n, m in [(2, 2), (12, 30), (40, 8)]:
        p, q = _walk(rng, n), _walk(rng, m) + 1.0
        covs = _pair_coverage(p, q, widths)
        assert _buffers(p, q, widths, covs) == _buffers(p, q, widths)
        np.testing.assert_array_equal(_coherence(p, q, widths, covs), _coherence(p, q, widths))
    one = np.array([[0.5, 0.5]])          # a point curve: no coverage, the same scores
    q = _walk(rng, 6)
    covs = _pair_coverage(one, q, widths)
    assert covs[0] is None and covs[1] is not None
    assert _buffers(one, q, widths, covs) == _buffers(one, q, widths)
    np.testing.assert_array_equal(_coherence(one, q, widths, covs), _coherence(one, q, widths))
    assert math.isfinite(_direction(p, q, 4.0))


def test_batched_frechet_sweeps_give_each_pairs_own_value(monkeypatch):
    from photoelastic.score import polylines
    rng = np.random.default_rng(11)
    pairs = [(_walk(rng, n), _walk(rng, m)) for n, m in
             [(1, 1), (1, 5), (6, 1), (3, 3), (12, 40), (40, 12), (25, 25), (7, 30), (2, 2)]]
    want = [_frechet(p, q) for p, q in pairs]
    assert polylines._frechet_many(pairs) == want
    monkeypatch.setattr(polylines, "FRECHET_BATCH_CELLS", 200)   # many small batches
    assert polylines._frechet_many(pairs) == want
    assert polylines._frechet_many([]) == []


def test_batched_coverage_is_each_pairs_own():
    from photoelastic.score.buffers import _coverage, _coverage_many
    rng = np.random.default_rng(12)
    widths = np.array([1.5, 4.0])
    pairs = [(_walk(rng, n), _walk(rng, m)) for n, m in [(2, 1), (9, 14), (30, 3), (5, 5)]]
    for got, (a, b) in zip(_coverage_many(pairs, widths), pairs):
        for x, y in zip(got, _coverage(a, b, widths)):
            np.testing.assert_array_equal(x, y)
