"""The overlay's legend lists what is drawn, beside the picture; its scale bar is a round
length (photoelastic.output.overlay)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema
from photoelastic.io.frames import Frame
from photoelastic.output import overlay as ov


def _frame(h=400, w=500):
    rng = np.random.default_rng(0)
    img = rng.uniform(0.2, 0.8, (h, w)).astype(np.float32)
    return Frame(ref=None, particle=img, fringe=img, polarity="dark")


def _disks():
    return pd.DataFrame({schema.ID: [0, 1], schema.X: [100.0, 141.0], schema.Y: [100.0, 100.0],
                         schema.R: [20.0, 20.0]})


def test_the_picture_is_left_untouched_by_the_legend():
    fr = _frame()
    plain = ov.draw_overlay(fr)                                  # nothing drawn: no legend
    assert plain.shape[:2] == (400, 500)
    img = ov.draw_overlay(fr, disks=_disks())
    # the legend is a panel to the right; the picture's top-left corner (where the legend
    # box sat) is the frame itself away from the disks
    assert img.shape[0] == 400 and img.shape[1] > 500
    np.testing.assert_array_equal(img[:60, :60], plain[:60, :60])


def test_only_what_is_drawn_is_listed(monkeypatch):
    seen = {}
    real = ov._legend

    def spy(img, lw, items):
        seen["items"] = [name for name, _ in items]
        return real(img, lw, items)

    monkeypatch.setattr(ov, "_legend", spy)
    c = pd.DataFrame({schema.I: [0], schema.J: [1], schema.X: [120.5], schema.Y: [100.0],
                      schema.VALID: [False]})
    ov.draw_overlay(_frame(), disks=_disks(), contacts=c)
    assert seen["items"] == ["disk", "rejected contact candidate"]
    c[schema.VALID] = True
    ov.draw_overlay(_frame(), disks=_disks(), contacts=c)
    assert seen["items"] == ["disk", "contact"]


@pytest.mark.parametrize("target, want", [(7.3, 5.0), (19.9, 10.0), (20.0, 20.0),
                                          (0.37, 0.2), (999.0, 500.0), (1.0, 1.0)])
def test_scale_bar_lengths_are_1_2_5(target, want):
    # the old bar rounded down to a power of ten: a "1 mm" bar 10 px long on a wide frame
    assert ov._round_length(target) == pytest.approx(want)


@pytest.mark.parametrize("max_side", [1600, 200])
def test_residual_is_blended_over_the_fitted_disks_only(max_side):
    # forces.residual: the residual picture (red above the model, blue below) over the
    # fitted disks; elsewhere (NaN) the overlay is the same as without it
    fr = _frame()
    res = np.full((400, 500), np.nan, np.float32)
    res[80:120, 80:120] = 0.5                                  # data above the model
    res[80:120, 300:340] = -0.5                                # below
    res[200:210, 200:210] = 0.0                                # explained: white
    plain = ov.draw_overlay(fr, max_side=max_side)
    with_res = ov.draw_overlay(fr, residual=res, max_side=max_side)
    k = plain.shape[0] / 400
    a, b = with_res.astype(int), plain.astype(int)
    assert (b[..., 0] == b[..., 2]).all()                     # the background is grey
    i, j = int(100 * k), int(100 * k)
    assert a[i, j, 0] - a[i, j, 2] > 20                        # reddish
    i, j = int(100 * k), int(320 * k)
    assert a[i, j, 2] - a[i, j, 0] > 20                        # bluish
    i, j = int(205 * k), int(205 * k)
    assert a[i, j, 0] == a[i, j, 2] and a[i, j, 0] >= b[i, j, 0]   # white: lighter, grey
    far = np.zeros(plain.shape[:2], bool)
    far[int(300 * k):, :] = True                               # no residual there
    assert (with_res[far] == plain[far]).all()
    # a residual of another shape (not this frame's) is not drawn
    assert (ov.draw_overlay(fr, residual=res[:10], max_side=max_side) == plain).all()
