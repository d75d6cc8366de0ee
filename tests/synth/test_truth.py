"""synthetic_images.truth: matching detections to the ground truth by nearest neighbour."""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import schema
from synthetic_images.truth import match_disks, planted_jaccards


def _det(xy, ids=None):
    xy = np.asarray(xy, float)
    return pd.DataFrame({schema.ID: np.arange(len(xy)) if ids is None else ids,
                         schema.X: xy[:, 0], schema.Y: xy[:, 1]})


def test_match_is_one_to_one_nearest_first_and_within_half_a_radius():
    xs, ys, rs = np.array([0.0, 10.0, 50.0]), np.zeros(3), np.full(3, 4.0)
    # detection 0 is nearest to truth 0 (0.5 px) and to truth 1 (9.5 px, too far);
    # detection 1 sits 1.5 px from truth 1; detection 2 is 3 px from truth 2 (> 0.5 r = 2)
    det = _det([[0.5, 0.0], [11.5, 0.0], [53.0, 0.0]])
    ti, di = match_disks(det, xs, ys, rs)
    assert dict(zip(ti.tolist(), di.tolist())) == {0: 0, 1: 1}
    # two truths nearest the same detection: only the closer one gets it
    ti, di = match_disks(_det([[5.4, 0.0]]), [4.0, 6.0], [0.0, 0.0], [3.0, 3.0])
    assert ti.tolist() == [1] and di.tolist() == [0]
    ti, di = match_disks(_det(np.zeros((0, 2))), xs, ys, rs)
    assert len(ti) == len(di) == 0


def test_planted_jaccards_maps_truth_ids_to_detected_ids():
    truth = pd.DataFrame({schema.X: [0.0, 10.0, 20.0, 30.0], schema.Y: [0.0] * 4,
                          schema.R: [5.0] * 4})
    packing = type("P", (), {"disks": truth,
                             "info": {"chain_members": [[0, 1, 2, 3], [0, 1]]}})()
    # detected in another order with other ids; truth disk 3 not detected
    det = _det([[20.1, 0.0], [0.2, 0.0], [9.9, 0.0]], ids=[7, 8, 9])
    chains = pd.DataFrame({schema.CHAIN: [0, 0, 0], schema.DISK: [8, 9, 7]})
    # the 2-grain chain is left out; 3 of the 4 planted grains are in the chain
    assert planted_jaccards(packing, det, chains) == [0.75]
    assert planted_jaccards(packing, det, chains.iloc[:0]) == [0.0]


def test_match_disks_pairs_closest_first_over_all_pairs():
    # truths A (0, 0) and B (8, 0), r = 10; detections (3.5, 0) and (8, 4.7): B's nearest
    # detection is A's too; its other one, 4.7 px < 5 px away, was left unused
    from synthetic_images.truth import match_disks
    det = pd.DataFrame({schema.X: [3.5, 8.0], schema.Y: [0.0, 4.7]})
    ti, di = match_disks(det, [0.0, 8.0], [0.0, 0.0], [10.0, 10.0])
    assert sorted(zip(ti.tolist(), di.tolist())) == [(0, 0), (1, 1)]
    # nothing within half a radius: no pair
    ti, _ = match_disks(det, [100.0], [100.0], [10.0])
    assert len(ti) == 0
