"""The pipeline on the real frames against the truth tables of tests/data/real (docs/real_truth.md).

Targets: disk recall and precision >= 0.99 (match within half a radius, disks >= 50 % visible),
centre error <= 1 px (95th percentile of the matched disks), and loaded-contact recall and
precision >= 0.95 where contacts are tabled. The scoring is scripts/real_truth/score.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts" / "real_truth"))
import score  # noqa: E402

pytestmark = pytest.mark.real

DATE = "2026-12-22"
CASES = {c[0]: c for c in score.CASES}
_CACHE: dict = {}

# measured on DATE (scripts/bench_real.py); a target not met today is xfail(strict) with its figure
XFAIL = {
    ("incline-flow", "centre"): "centre error p95 2.62 px (median 0.44)",
    ("incline-flow", "contacts"): "loaded-contact recall 1.000 (30 of 30), precision 0.909 "
                                  "(3 false)",
    ("brightfield-box", "disks"): "recall 0.976, precision 1.000 (41 of 42 detected)",
    ("brightfield-box", "centre"): "centre error p95 5.12 px (median 0.51)",
    ("brightfield-box", "contacts"): "loaded-contact recall 0.875 (35 of 40), precision 0.921",
    ("bar-150", "centre"): "centre error p95 2.24 px (median 0.34)",
    ("bar-162", "centre"): "centre error p95 2.67 px (median 0.43)",
    ("bar-174", "centre"): "centre error p95 3.09 px (median 1.65)",
}


def _scores(real_dir, key, tmp_path_factory):
    if key not in _CACHE:
        _CACHE[key] = score.score_case(real_dir, CASES[key], tmp_path_factory.mktemp(key))
    return _CACHE[key]


def _param(key, what):
    marks = []
    if (key, what) in XFAIL:
        marks = [pytest.mark.xfail(strict=True, reason=f"target not met; measured "
                                                      f"{XFAIL[(key, what)]} on {DATE}")]
    return pytest.param(key, marks=marks, id=key)


@pytest.mark.parametrize("key", [_param(k, "disks") for k in CASES])
def test_disk_recall_and_precision(real_dir, tmp_path_factory, key):
    r = _scores(real_dir, key, tmp_path_factory)
    assert r["recall"] >= 0.99 and r["precision"] >= 0.99, r


@pytest.mark.parametrize("key", [_param(k, "centre") for k in CASES])
def test_centre_error(real_dir, tmp_path_factory, key):
    r = _scores(real_dir, key, tmp_path_factory)
    assert r["matched"] > 0 and r["centre_err_p95"] <= 1.0, r


CONTACT_CASES = [k for k, c in CASES.items()
                 if (score.TRUTH / c[1] / "contacts.csv").is_file() and c[3] is None]


@pytest.mark.parametrize("key", [_param(k, "contacts") for k in CONTACT_CASES])
def test_loaded_contacts(real_dir, tmp_path_factory, key):
    r = _scores(real_dir, key, tmp_path_factory)
    if "contact_recall" not in r:
        pytest.skip("no by-eye contact calls tabled for this set yet")
    assert r["contact_recall"] >= 0.95 and r["contact_precision"] >= 0.95, r


def test_truth_tables_are_consistent():
    for key, (_, set_name, _, frame, table) in CASES.items():
        d = score.truth_disks(set_name, table, frame)
        assert len(d) > 0, key
        assert {"x", "y", "r", "cut", "visible"} <= set(d.columns)
        assert ((d.visible >= 0) & (d.visible <= 1)).all()


def test_incline_flow_radii_sit_on_the_outer_edge(real_dir, tmp_path_factory):
    # incline-flow's disks show a bright band 4-5 px wide at the edge: the dark polarity
    # fits its inner boundary. Measured 2026-12-22: 44 % of the matched disks more than
    # 1.5 px off the truth radius before the band repair (detect.bands), 6-7 % after. 1.5 px:
    # the truth's own edge-definition uncertainty there (-0.5/+1.5 px, docs/real_truth.md)
    # plus the band's width would not be told apart below it; 15 % leaves room for the
    # loaded disks whose fringe spot pulls the fit (the ones still off today)
    r = _scores(real_dir, "incline-flow", tmp_path_factory)
    assert r["radius_off_fraction"] <= 0.15, r
    assert abs(r["radius_bias_median"]) <= 0.3, r
