"""The angle at which observed chains leave a load, beside the predicted rays' (score.json)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from photoelastic import schema as S
from photoelastic.score.frame import departures

D = 40.0   # disk diameter, px


def ray(load, branch, angle_deg, n=8):
    """A straight ray from (0, 0) at angle_deg from +y (the load direction), positive
    towards cross(f, u) > 0, i.e. towards -x for f = +y."""
    a = np.radians(angle_deg)
    u = np.array([-np.sin(a), np.cos(a)])
    t = np.arange(n) * D / 2
    return pd.DataFrame({S.LOAD: load, S.BRANCH: branch, S.STEP: np.arange(n),
                         S.X: t * u[0], S.Y: t * u[1], S.DISK: -1})


def chain(cid, load, angle_deg, n=6):
    a = np.radians(angle_deg)
    u = np.array([-np.sin(a), np.cos(a)])
    t = D / 2 + np.arange(n) * D        # the load disk's centre is half a diameter in
    return pd.DataFrame({S.CHAIN: cid, S.ORDER: np.arange(n), S.DISK: np.arange(n) + 10 * cid,
                         S.X: t * u[0], S.Y: t * u[1], S.LOAD: load, S.BRANCH: "?"})


LOADS = pd.DataFrame({S.LOAD: [0], S.X: [0.0], S.Y: [0.0], S.FX: [0.0], S.FY: [1.0]})


@pytest.mark.parametrize("pred,obs", [((30.0, -25.0), (35.0, -20.0)),
                                      ((10.0, -60.0), (5.0, -70.0))])
def test_straight_rays_and_chains_give_their_angles(pred, obs):
    curves = pd.concat([ray(0, "+", pred[0]), ray(0, "-", pred[1])], ignore_index=True)
    chains = pd.concat([chain(0, 0, obs[0]), chain(1, 0, obs[1])], ignore_index=True)
    dep = departures(curves, chains, LOADS, d=D)
    by = {r["side"]: r for r in dep}
    # straight lines through the load point: the chord angle is the line's, to round-off
    assert by["+"]["predicted_deg"] == pytest.approx(pred[0], abs=1e-9)
    assert by["+"]["observed_deg"] == pytest.approx(obs[0], abs=1e-9)
    assert by["-"]["predicted_deg"] == pytest.approx(pred[1], abs=1e-9)
    assert by["-"]["observed_deg"] == pytest.approx(obs[1], abs=1e-9)


def test_a_side_without_a_chain_has_none_and_a_rotated_load_is_its_own_frame():
    curves = pd.concat([ray(0, "+", 30.0), ray(0, "-", -30.0)], ignore_index=True)
    dep = departures(curves, chain(0, 0, -40.0), LOADS, d=D)
    assert {(r["side"], r["observed_deg"] is None) for r in dep} == {("+", True), ("-", False)}
    # the whole scene turned by 90 deg (load along +x): the same angles
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])     # (x, y) -> (y, -x): +y goes to +x
    cu = curves.copy()
    cu[[S.X, S.Y]] = curves[[S.X, S.Y]].to_numpy() @ rot.T
    ch = chain(0, 0, -40.0)
    ch[[S.X, S.Y]] = ch[[S.X, S.Y]].to_numpy() @ rot.T
    ld = LOADS.assign(**{S.FX: [1.0], S.FY: [0.0]})
    dep2 = departures(cu, ch, ld, d=D)
    for a, b in zip(dep, dep2):
        assert a["side"] == b["side"]
        for k in ("predicted_deg", "observed_deg"):
            assert (a[k] is None and b[k] is None) or a[k] == pytest.approx(b[k], abs=1e-9)


def test_departure_agreement_folds_the_sides_before_correlating():
    from photoelastic.score import departure_agreement
    # signed pairs matched by side: +-40 against +-35 correlate perfectly signed, but the
    # magnitudes carry no information (constant prediction): r is NaN, not 1
    ag = departure_agreement([40.0, -40.0, 40.0, -40.0], [35.0, -30.0, 20.0, -45.0])
    assert ag["n"] == 4 and np.isnan(ag["r"])
    assert ag["median_abs_diff_deg"] == pytest.approx(7.5)       # |d| = 5, 10, 20, 5
    ag = departure_agreement([10.0, -20.0, 30.0], [12.0, -22.0, 32.0])
    assert ag["r"] == pytest.approx(1.0)
    assert np.isnan(departure_agreement([], [])["median_abs_diff_deg"])
