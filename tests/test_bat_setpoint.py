"""The flight computer's set-point slew between windows (BATPlant(setpoint_rate=...))."""

from __future__ import annotations

import numpy as np
import pytest

from codesign_bo import InvalidInputError
from codesign_bo.plants.bat import BATPlant

NOMINAL = {"x_cm_offset": 0.0, "area_h": 3.0e-3}


def test_set_point_slews_at_the_rate_then_holds():
    plant = BATPlant(theta_sp_start=6.0, setpoint_rate=2.0)
    s = plant.start(NOMINAL)
    w = s.run_window({"theta_sp": 12.0}, settle_s=10.0, perform_s=5.0)
    th = np.asarray(w.series["theta_sp"])
    assert w.success
    assert th[-1] == pytest.approx(12.0) and th[0] > 6.0
    assert np.all(np.diff(th) >= -1e-12)  # monotone towards the target
    # 6 deg at 2 deg/s: the target is reached after 3 s, in 0.5 s stairs of 1 deg
    t = np.asarray(w.t) - w.t[0]
    assert t[np.argmax(th >= 12.0 - 1e-9)] == pytest.approx(2.5, abs=1e-9)
    assert np.max(np.diff(th)) == pytest.approx(1.0)
    # the next window starts from where this one ended: no slew, the set-point is held
    w2 = s.run_window({"theta_sp": 12.0}, settle_s=1.0, perform_s=1.0)
    assert np.allclose(w2.series["theta_sp"], 12.0)


def test_slew_ends_in_the_same_steady_flight_as_a_step():
    """After a long settle the performance-period cost does not depend on how theta_sp moved."""
    costs = []
    for rate in (None, 2.0):
        s = BATPlant(theta_sp_start=8.0, setpoint_rate=rate, flow=False).start(NOMINAL)
        w = s.run_window({"theta_sp": 11.0}, settle_s=40.0, perform_s=20.0)
        assert w.success
        costs.append(w.cost)
    assert costs[1] == pytest.approx(costs[0], rel=1e-3)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "fast"])
def test_bad_rate_is_refused_by_name(bad):
    with pytest.raises(InvalidInputError, match="setpoint_rate"):
        BATPlant(setpoint_rate=bad)
