"""Persistent ids across frames: nearest-neighbour linking."""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import schema
from photoelastic.tracking import link


def _disks(xy, r=10.0, track=None):
    d = pd.DataFrame({schema.X: xy[:, 0], schema.Y: xy[:, 1], schema.R: r})
    if track is not None:
        d[schema.TRACK] = track
    return d


def test_shuffled_and_moved_disks_keep_their_ids():
    rng = np.random.default_rng(0)
    xy = np.stack(np.meshgrid(np.arange(5) * 25.0, np.arange(4) * 25.0), -1).reshape(-1, 2)
    prev = _disks(xy, track=np.arange(100, 100 + len(xy)))
    perm = rng.permutation(len(xy))
    moved = xy[perm] + rng.normal(0, 1.0, (len(xy), 2))  # 1 px moves, well inside 0.5 r = 5 px
    got = link(prev, _disks(moved), max_displacement=0.5)
    assert np.array_equal(got, 100 + perm)


def test_new_disk_gets_a_fresh_id_and_far_disk_is_not_linked():
    prev = _disks(np.array([[0.0, 0.0], [50.0, 0.0]]), track=[3, 7])
    cur = _disks(np.array([[1.0, 0.0], [80.0, 0.0], [200.0, 0.0]]))
    got = link(prev, cur, max_displacement=0.5)
    assert got[0] == 3
    assert got[1] not in (3, 7) and got[2] not in (3, 7) and got[1] != got[2]
    assert min(got[1], got[2]) == 8  # new ids continue above every id seen


def test_one_to_one_when_two_candidates_compete():
    prev = _disks(np.array([[0.0, 0.0], [6.0, 0.0]]), track=[0, 1])
    cur = _disks(np.array([[3.5, 0.0], [8.0, 0.0]]))
    got = link(prev, cur, max_displacement=1.0)
    assert sorted(got) == [0, 1] and got[1] == 1  # minimal total displacement: 3.5 + 2


def test_empty_inputs():
    assert link(_disks(np.zeros((0, 2)), track=[]), _disks(np.zeros((0, 2)))).size == 0
    assert link(_disks(np.zeros((0, 2)), track=[]), _disks(np.ones((2, 2)))).tolist() == [0, 1]
