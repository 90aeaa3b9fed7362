"""Production RK4 against a tight-tolerance reference on the same right-hand side (60 s window)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from codesign_bo.plants.bat.dynamics import NX
from codesign_bo.plants.bat.integrator import SAMPLE_DT, get_compiled
from codesign_bo.plants.bat.simulator import advance, parameter_vector, trim_state

WINDOW_S = 60.0


def window_costs(design, theta_sp):
    p = parameter_vector(design, theta_sp)
    x0, _ = trim_state(p)
    chunk = advance(x0, 0.0, p, int(round(WINDOW_S / SAMPLE_DT)))
    j_rk4 = float(chunk.x[NX - 1, -1])
    rhs = get_compiled().rhs

    def f(t, x):
        return np.asarray(rhs(x, t, p)).ravel()

    ref = solve_ivp(f, (0.0, WINDOW_S), x0, method="DOP853", rtol=1e-9, atol=1e-10)
    assert ref.success, ref.message
    return j_rk4, float(ref.y[NX - 1, -1])


@pytest.mark.parametrize(
    "design",
    [
        {"x_cm_offset": 0.0, "area_h": 3.0e-3},  # nominal
        {"x_cm_offset": -0.03, "area_h": 6.0e-3},  # corner
        {"x_cm_offset": 0.03, "area_h": 1.5e-3},  # corner
    ],
    ids=["nominal", "corner-aft-large", "corner-fwd-small"],
)
def test_window_cost_matches_reference(design):
    # the corners go slack (the run would be flagged as failed), but the ODE is the same and the
    # integrator's accuracy is what is checked here
    j_rk4, j_ref = window_costs(design, 10.0)
    assert j_ref > 0
    assert abs(j_rk4 - j_ref) / j_ref < 5e-3, (j_rk4, j_ref)
