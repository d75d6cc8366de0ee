"""The stage graph runs only what the requested outputs need."""

from __future__ import annotations

import pytest

from photoelastic.pipeline import ALL_OUTPUTS, STAGES, plan


def test_disks_and_contacts_never_compute_g2_fabric_or_scores():
    assert plan(["disks", "contacts"]) == ["detect", "walls", "contacts"]


def test_disks_only():
    assert plan(["disks"]) == ["detect"]


def test_score_pulls_in_both_branches():
    assert plan(["score"]) == ["detect", "walls", "contacts", "photo", "fabric", "loads",
                               "trace", "chains", "score"]


def test_all_is_every_stage_in_order():
    assert plan(["all"]) == list(STAGES)
    assert plan(list(ALL_OUTPUTS)) == list(STAGES)


@pytest.mark.parametrize("out", ALL_OUTPUTS)
def test_dependencies_come_first(out):
    p = plan([out])
    for k, stage in enumerate(p):
        for dep in STAGES[stage]:
            assert dep in p[:k]
