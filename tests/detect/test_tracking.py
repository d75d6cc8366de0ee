"""Persistent ids across frames: nearest-neighbour linking."""

from __future__ import annotations

import numpy as np
import pandas as pd

from photoelastic import analyse_frame, schema
from photoelastic.detect.tracking import link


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


def test_a_new_disk_never_takes_a_departed_disks_id():
    assert list(link(_disks(np.array([[0.0, 0.0], [100.0, 0.0]]), track=[0, 1]),
                     _disks(np.array([[0.0, 0.0], [100.0, 0.0], [400.0, 0.0]])),
                     next_id=3)) == [0, 1, 3]
    # after an empty frame the ids go on above the series' ones
    assert list(link(_disks(np.zeros((0, 2)), track=[]), _disks(np.array([[5.0, 5.0]])),
                     next_id=7)) == [7]


def test_series_tracks_through_the_detect_stage(monkeypatch):
    # frame 0 holds disks at x = 0, 100, 200; the one at 200 leaves in frame 1; a disk at
    # 400 appears in frame 2 and must not get the departed disk's id 2 (it did); a disk
    # missed for one frame (an empty frame) keeps its id; after four empty frames (more than
    # tracking.MEMORY) the ids go on from the series' (they restarted at 0)
    from photoelastic import detect
    from photoelastic.pipeline.config import Config

    frames = [[0.0, 100.0, 200.0], [0.0, 100.0], [0.0, 100.0, 400.0], [], [0.0], [], [], [],
              [], [0.0]]
    out = iter(frames)

    def fake(image, **kw):
        xs = next(out)
        return pd.DataFrame({schema.ID: np.arange(len(xs)), schema.X: xs,
                             schema.Y: 50.0, schema.R: 10.0})

    monkeypatch.setattr(detect, "disks", fake)
    cfg = Config()
    cfg.detect.radius_min, cfg.detect.radius_max = 8.0, 12.0
    img = np.zeros((100, 500), np.float32)
    frame = type("F", (), {"particle": img, "fringe": img})()
    prior, tracks = None, []
    for _ in frames:
        data = analyse_frame(frame, cfg, outputs=("disks",), prior=prior)
        tracks.append(data.disks[schema.TRACK].tolist())
        prior = data
    assert tracks == [[0, 1, 2], [0, 1], [0, 1, 3], [], [0], [], [], [], [], [4]]


def test_reach_is_max_displacement_times_the_previous_radius():
    # 0.5 r with r = 10 px (prev) is a 5 px reach: 4.9 px links, 5.1 px starts a new track;
    # the current disk's radius (20 px here) does not widen it
    prev = _disks(np.array([[0.0, 0.0], [100.0, 0.0]]), track=[4, 9])
    cur = _disks(np.array([[4.9, 0.0], [105.1, 0.0]]), r=20.0)
    got = link(prev, cur, max_displacement=0.5)
    assert got[0] == 4 and got[1] not in (4, 9)


def test_links_minimise_the_summed_displacement_not_another_cost():
    # A=(0.2, 0), B=(-2, 0) -> Q=(0, 0), P=(2.2, 0). A->P, B->Q moves 2 + 2 = 4 px; A->Q,
    # B->P moves 0.2 + 4.2 = 4.4 px, but wins under any concave cost (sqrt: 2.50 vs 2.83)
    prev = _disks(np.array([[0.2, 0.0], [-2.0, 0.0]]), track=[0, 1])
    cur = _disks(np.array([[0.0, 0.0], [2.2, 0.0]]))
    got = link(prev, cur, max_displacement=0.5)
    assert got.tolist() == [1, 0]


def test_a_disk_that_jumps_beyond_the_reach_is_said(caplog):
    # a disk moving 1.2 r with a reach of 0.5 r gets a new track id, as before, and a warning
    # naming the reach; a disk that leaves while another appears far away is not a jump
    import logging
    xy = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
    prev = _disks(xy, track=[0, 1, 2])
    with caplog.at_level(logging.WARNING, logger="photoelastic.detect.tracking"):
        got = link(prev, _disks(xy + [[12.0, 0.0], [0.0, 0.0], [0.0, 0.0]]),
                   max_displacement=0.5)
    assert got[0] == 3 and list(got[1:]) == [1, 2]
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert "1 disk(s) moved 1.2-1.2 radii" in msg and "run.max_displacement" in msg
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="photoelastic.detect.tracking"):
        link(prev, _disks(np.array([[100.0, 0.0], [200.0, 0.0], [400.0, 0.0]])),
             max_displacement=0.5)
    assert not caplog.records


def test_a_disk_missed_for_a_few_frames_keeps_its_id(caplog):
    # frame B misses disk 1 of frame A: it is B's "lost"; in frame C it is back and takes
    # its id again (it was given a new one before); missed for more than MEMORY frames it is
    # forgotten, and its return is a new track, a warning when away from the border
    import logging

    from photoelastic.detect.tracking import MEMORY, link_series
    xy = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
    a = _disks(xy, track=[0, 1, 2])
    tb, lost = link_series(a, None, _disks(xy[[0, 2]] + 1.0), max_displacement=0.5)
    assert list(tb) == [0, 2] and list(lost[schema.TRACK]) == [1]
    tc, lost_c = link_series(_disks(xy[[0, 2]] + 1.0, track=tb), lost, _disks(xy + 2.0),
                             max_displacement=0.5, next_id=3)
    assert list(tc) == [0, 1, 2] and len(lost_c) == 0
    for missed, expect in ((MEMORY, 1), (MEMORY + 1, 3)):
        prev, lost = a, None
        for _ in range(missed):
            t, lost = link_series(prev, lost, _disks(xy[[0, 2]]), max_displacement=0.5)
            prev = _disks(xy[[0, 2]], track=t)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="photoelastic.detect.tracking"):
            back, _ = link_series(prev, lost, _disks(xy), max_displacement=0.5, next_id=3)
        assert list(back) == [0, expect, 2], (missed, back)
        assert any("new track" in r.getMessage() for r in caplog.records) == (expect == 3)


def test_a_jumped_disk_is_said_once_in_a_series(caplog):
    # a disk that jumps 1.2 r in a series gets the jump warning and not also the "new track
    # away from the border" one (both said the same disk before); a disk that appears far
    # from any departed one still gets the new-track warning
    import logging

    from photoelastic.detect.tracking import link_series
    xy = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
    prev = _disks(xy, track=[0, 1, 2])
    cur = _disks(np.array([[0.0, 0.0], [112.0, 0.0], [200.0, 0.0]]))
    with caplog.at_level(logging.WARNING, logger="photoelastic.detect.tracking"):
        tracks, _ = link_series(prev, None, cur, max_displacement=0.5)
    msgs = [r.getMessage() for r in caplog.records]
    assert list(tracks) == [0, 3, 2]
    assert sum("moved" in m for m in msgs) == 1
    assert not any("away from the frame" in m for m in msgs)
    caplog.clear()
    far = _disks(np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0], [400.0, 0.0]]))
    with caplog.at_level(logging.WARNING, logger="photoelastic.detect.tracking"):
        link_series(prev, None, far, max_displacement=0.5)
    msgs = [r.getMessage() for r in caplog.records]
    assert any("away from the frame" in m for m in msgs) and not any("moved" in m for m in msgs)
