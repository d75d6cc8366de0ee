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
