"""The parameter sheet against shared/design/bat-model.md, and the failure detector."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from codesign_bo.plants.bat import parameters
from codesign_bo.plants.bat.dynamics import NX, NY, OUTPUT_NAMES
from codesign_bo.plants.bat.simulator import check_failure

# the defaults table of bat-model.md, transcribed
SHEET_DEFAULTS = {
    "rho": 1000.0,
    "g": 9.81,
    "D": 0.107,
    "l_ref": 0.100,
    "volume": 5.0e-4,
    "mass": 0.37,
    "inertia_cm": (5.5e-4, 6.2e-4, 6.2e-4),
    "added_mass": (0.075, 0.65, 0.65),
    "added_inertia": (0.5e-4, 6e-4, 6e-4),
    "z_cm": -0.010,
    "fus_CLa": 3.0,
    "fus_CD0": 0.40,
    "fus_k": 0.125,
    "fus_ac": (0.025, 0.0, 0.0),
    "H_CLa": 2.35,
    "H_CD0": 0.03,
    "H_stall": math.radians(15.0),
    "H_pos": (-0.085, 0.0, -0.020),
    "V_area": 2.0e-3,
    "V_CLa": 1.97,
    "V_pos": (-0.085, 0.0, 0.045),
    "att_center": (0.060, 0.0, -0.055),
    "att_stbd": (-0.030, -0.0375, -0.055),
    "att_port": (-0.030, 0.0375, -0.055),
    "l_sep_long": 0.090,
    "l_sep_lat": 0.075,
    "tether_d": 0.3e-3,
    "tether_cd": 1.2,
    "u_max": 0.10,
    "tau_m": 0.05,
    "z_sp": 0.48,
    "kp_z": 0.5,
    "kd_z": 1.0,
    "tau_z": 1.0,
    "kp_theta": 0.27,
    "kd_theta": 0.05,
    "tau_theta": 0.08,
    "kp_phi": 0.22,
    "kd_phi": 0.04,
    "tau_phi": 0.08,
}


@pytest.mark.parametrize("name", sorted(SHEET_DEFAULTS))
def test_sheet_value_used_or_refinement_documented(name):
    q = parameters.SHEET[name]
    if np.allclose(q.value, SHEET_DEFAULTS[name], rtol=1e-12, atol=0.0):
        return
    assert "Refined" in q.source, f"{name} differs from bat-model.md without a documented reason"


def test_a_ref_and_ranges_follow_the_sheet():
    assert parameters.value("A_ref") == pytest.approx(8.99e-3, rel=1e-3)
    assert parameters.PLANT_RANGES["x_cm_offset"][:2] == (-0.03, 0.03)
    assert parameters.PLANT_RANGES["area_h"][:2] == (1.5e-3, 6.0e-3)
    assert parameters.CONTROL_RANGES["theta_sp"][:2] == (0.0, 20.0)
    # the stabilizer and shroud stall inside the theta_sp range
    assert math.degrees(parameters.value("H_stall")) < 20.0
    assert math.degrees(parameters.value("fus_stall")) < 20.0


def _healthy(n=10):
    t = np.arange(n) * 0.05
    y = np.zeros((NY, n))
    y[OUTPUT_NAMES.index("zenith")] = math.radians(20)
    x = np.zeros((NX, n))
    tmin = np.full(n, 0.3)
    return t, y, x, tmin


def test_check_failure_flags_each_reason_with_its_time():
    assert check_failure(*_healthy()) == (None, "")
    t, y, x, tmin = _healthy()
    tmin[4] = -0.01
    i, msg = check_failure(t, y, x, tmin)
    assert i == 4 and "slack" in msg and "t = 0.20 s" in msg
    t, y, x, tmin = _healthy()
    x[3, 6] = np.nan
    i, msg = check_failure(t, y, x, tmin)
    assert i == 6 and "non-finite" in msg
    t, y, x, tmin = _healthy()
    y[OUTPUT_NAMES.index("zenith"), 2:] = math.radians(1.0)
    i, msg = check_failure(t, y, x, tmin)
    assert i == 2 and "singularity" in msg
    t, y, x, tmin = _healthy()
    y[OUTPUT_NAMES.index("heading"), 7] = math.radians(120)
    i, msg = check_failure(t, y, x, tmin)
    assert i == 7 and "heading" in msg


def test_virtual_machine_fallback_gives_the_same_numbers():
    """Without the C compiler path (CODESIGN_BO_JIT=0) the SX virtual machine runs the same model."""
    code = (
        "from codesign_bo.plants.bat import simulate;"
        "from codesign_bo.plants.bat.integrator import get_compiled;"
        "r = simulate({'x_cm_offset': 0.0, 'area_h': 3e-3}, 10.0, 5.0);"
        "print(get_compiled().backend, repr(r.cost))"
    )
    env = dict(os.environ, CODESIGN_BO_JIT="0")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    from codesign_bo.plants.bat import simulate

    assert out[0] == "sx-vm"
    assert float(out[1]) == pytest.approx(
        simulate({"x_cm_offset": 0.0, "area_h": 3e-3}, 10.0, 5.0).cost, rel=1e-10
    )
