"""BAT model physics: energy, symmetry, trim vs statics, mixing and induced angles, stability."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from codesign_bo.plants.bat import checks, controller, kinematics, parameters
from codesign_bo.plants.bat.dynamics import NX, OUTPUT_NAMES, STATE_NAMES
from codesign_bo.plants.bat.integrator import get_compiled
from codesign_bo.plants.bat.simulator import advance, parameter_vector, trim_state

NOMINAL = {"x_cm_offset": 0.0, "area_h": 3.0e-3}
E_IDX = OUTPUT_NAMES.index("energy")


def _rk4_energy_drift(dt: float, t_end: float = 5.0) -> float:
    """Relative drift of T + U with hydrodynamics, flow and motors off (conservative system)."""
    comp = get_compiled()
    p = parameter_vector(NOMINAL, 8.0, k_long=0.0, k_lat=0.0, k_hydro=0.0, k_ctrl=0.0)
    x = ca.SX.sym("x", NX)
    f = lambda z: comp.rhs(z, 0.0, p)  # noqa: E731
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    step = ca.Function("s", [x], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    n = int(round(t_end / dt))
    x0 = np.zeros(NX)
    x0[0:6] = [math.radians(30), math.radians(10), math.radians(5), 0.3, -0.2, 0.5]
    x0[6:9] = [0.52, 0.50, 0.51]  # lengths fixed (motors off): theta', phi' nonzero
    xs = np.asarray(step.mapaccum(n)(x0))
    e0 = float(comp.outputs(x0, 0.0, p)[E_IDX])
    e = np.array(
        [float(comp.outputs(xs[:, i], 0.0, p)[E_IDX]) for i in range(0, n, max(1, n // 50))]
    )
    swing = abs(
        float(comp.outputs(x0, 0.0, p)[E_IDX])
        - float(comp.outputs(np.r_[x0[:3], 0, 0, 0, x0[6:]], 0.0, p)[E_IDX])
    )
    return float(np.max(np.abs(e - e0))) / swing


def test_energy_conserved_to_rk4_order():
    # drift relative to the initial kinetic energy, over 5 s of free pendulum/twist motion
    coarse, fine = _rk4_energy_drift(0.01), _rk4_energy_drift(0.005)
    assert fine < 1e-4, fine
    assert 12.0 < coarse / fine < 20.0, (coarse, fine)  # fourth order: halving dt gives ~16


def test_lateral_states_stay_zero_without_lateral_flow():
    p = parameter_vector(NOMINAL, 10.0, k_long=1.0, k_lat=0.0)
    x0, ok = trim_state(p)
    assert ok
    x0 = x0.copy()
    x0[0] += math.radians(2.0)  # longitudinal kick
    chunk = advance(x0, 0.0, p, 600)  # 30 s
    lat = [STATE_NAMES.index(n) for n in ("azimuth", "twist", "azimuth_rate", "twist_rate")]
    assert np.max(np.abs(chunk.x[lat])) < 1e-10
    assert np.max(np.abs(chunk.x[7] - chunk.x[8])) < 1e-12  # stbd and port lengths equal
    assert np.max(np.abs(chunk.y[OUTPUT_NAMES.index("roll")])) < 1e-10
    # and the longitudinal motion was really excited
    assert np.ptp(chunk.x[0]) > math.radians(0.5)


@pytest.mark.parametrize("theta_sp", [0.0, 6.0, 12.0])
@pytest.mark.parametrize("design", [NOMINAL, {"x_cm_offset": -0.02, "area_h": 5.0e-3}])
def test_trim_matches_static_balance(design, theta_sp):
    static = checks.static_balance(design, theta_sp)
    _x, out = checks.model_trim(design, theta_sp)
    assert out["converged"]
    assert math.degrees(out["pitch"]) == pytest.approx(theta_sp, abs=1e-8)
    assert math.degrees(out["zenith"]) == pytest.approx(static.zenith_deg, abs=1e-6)
    assert out["tether_length"] == pytest.approx(static.tether_length, abs=1e-9)
    model_t = [out["tension_center"], out["tension_stbd"], out["tension_port"]]
    np.testing.assert_allclose(model_t, static.tensions, atol=1e-8)


def test_nominal_trim_near_sheet_hand_calculation():
    # sheet (hand calculation with linear lift): zenith ~31/21/17 deg at theta_sp 0/6/12 and
    # total tension 1.5 to 2.8 N.  The model's gentle stall (aero.py) already takes lift off at
    # 12 deg, hence the wider tolerance there (documented in docs/bat-model.md).
    zen = []
    for theta, expected, tol in ((0.0, 31.0, 3.0), (6.0, 21.0, 4.0), (12.0, 17.0, 6.0)):
        s = checks.static_balance(NOMINAL, theta)
        zen.append(s.zenith_deg)
        assert abs(s.zenith_deg - expected) < tol, (theta, s.zenith_deg)
        assert 1.3 < s.tensions.sum() < 2.8
        assert np.all(s.tensions > 0)
    assert zen[0] > zen[1] > zen[2]


def test_mixing_matrix_is_the_papers():
    np.testing.assert_array_equal(controller.MIXING_MATRIX, [[1, -1, 0], [1, 1, 1], [1, 1, -1]])
    # v_z moves all three tethers alike; dL_t/dt = v_z
    u = np.asarray(controller.mix(ca.DM([0.02, 0.0, 0.0]))).ravel()
    np.testing.assert_allclose(u, [0.02, 0.02, 0.02])
    # v_theta: front minus mean rear changes at -2 v_theta; v_phi: port minus stbd at -2 v_phi
    u = np.asarray(controller.mix(ca.DM([0.0, 0.01, 0.0]))).ravel()
    assert u[0] - 0.5 * (u[1] + u[2]) == pytest.approx(-0.02)
    u = np.asarray(controller.mix(ca.DM([0.0, 0.0, 0.01]))).ravel()
    assert u[2] - u[1] == pytest.approx(-0.02)
    assert u[0] == 0.0


def test_induced_angle_formulas():
    l_long, l_lat = parameters.value("l_sep_long"), parameters.value("l_sep_lat")
    th, ph = kinematics.induced_angles(0.53, 0.50, 0.50)
    assert float(th) == pytest.approx(math.atan(0.03 / l_long))
    assert float(ph) == 0.0
    th, ph = kinematics.induced_angles(0.50, 0.49, 0.51)
    assert float(th) == pytest.approx(0.0)
    assert float(ph) == pytest.approx(math.atan(0.02 / l_lat))
    # L_t is the mean of the front and the mean rear length
    assert float(kinematics.average_tether_length(0.6, 0.4, 0.5)) == pytest.approx(0.525)


def test_body_pitch_is_zenith_plus_induced_pitch():
    q = ca.DM([0.4, 0.0, 0.0, 0.5, -0.2, 0.0])
    pitch, roll, heading = kinematics.attitude(kinematics.body_rotation(q))
    assert float(pitch) == pytest.approx(0.2)
    assert float(roll) == pytest.approx(0.0)
    assert float(heading) == pytest.approx(0.0)


@pytest.mark.parametrize("theta_sp", [8.0, 12.0])
def test_nominal_closed_loop_is_stable(theta_sp):
    modes = checks.linearized_modes(NOMINAL, theta_sp)
    assert modes.stable, modes.eigenvalues[:3]
    # fastest mode inside RK4's stability region at the production step
    dt = parameters.value("dt")
    assert np.max(np.abs(modes.eigenvalues)) * dt < 1.0


def test_every_sheet_entry_has_unit_and_source():
    for name, q in parameters.SHEET.items():
        assert q.unit, name
        assert len(q.source) > 5, name
    # values the paper fixes (Eq. 43 to 45)
    assert parameters.value("v_base") == 0.606
    assert parameters.value("v_x0") == 0.0866
    assert parameters.value("v_y0") == 0.065
    assert parameters.value("v_z0") == 0.0087
    assert parameters.value("omega_dist") == pytest.approx(2 * math.pi)
    for name, (lo, hi, _unit) in parameters.PLANT_RANGES.items():
        assert lo < parameters.NOMINAL_DESIGN[name] < hi
