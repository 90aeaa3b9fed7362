"""Physical checks of the model: static force and moment balance, linearized modes, energy.

:func:`static_balance` is an independent Newton-Euler statics solution (vector force and moment
balance of the body and the lumped tether, with the paper's tether-length formulas, Eq. 25, 26),
to compare with the Lagrangian closed-loop trim of :func:`simulator.trim_state`.  It reuses only
the force models of aero.py and the parameter sheet, none of the Lagrangian machinery.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import aero
from .dynamics import NX, OUTPUT_NAMES, STATE_NAMES
from .integrator import get_compiled
from .parameters import value
from .simulator import PLANT_SPACE, parameter_vector, trim_state

__all__ = ["StaticTrim", "static_balance", "linearized_modes", "model_trim", "Modes"]


@dataclass
class StaticTrim:
    zenith_deg: float
    tether_length: float
    tensions: np.ndarray  # [center, stbd, port] (N)


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _static_loads(design: Mapping[str, float], theta_sp: float, zenith: float):
    rho, g = value("rho"), value("g")
    rot = np.diag([-1.0, -1.0, 1.0]) @ _ry(-theta_sp)  # nose upstream, pitched up theta_sp
    r_j = np.array(value("joint"))
    e_t = np.array([math.sin(zenith), 0.0, math.cos(zenith)])
    lt = (value("z_sp") - (rot @ (-r_j))[2]) / math.cos(zenith)
    v_flow = np.array([value("v_base"), 0.0, 0.0])
    a_body = rot.T @ (-v_flow)  # body at rest: velocity relative to the water
    a_dm = ca.DM(a_body)
    loads = [
        (value("fus_ac"), np.asarray(aero.fuselage_force(a_dm)).ravel()),
        (
            value("H_pos"),
            np.asarray(aero.horizontal_stabilizer_force(a_dm, design["area_h"])).ravel(),
        ),
        (value("V_pos"), np.asarray(aero.vertical_stabilizer_force(a_dm)).ravel()),
    ]
    force = np.zeros(3)
    moment = np.zeros(3)  # about the bridle joint, ground frame
    for r, f_body in loads:
        f = rot @ f_body
        force += f
        moment += np.cross(rot @ (np.array(r) - r_j), f)
    r_cm = np.array([design["x_cm_offset"], 0.0, value("z_cm")])
    w = np.array([0.0, 0.0, -value("mass") * g])
    b = np.array([0.0, 0.0, rho * value("volume") * g])
    force += w + b
    moment += np.cross(rot @ (r_cm - r_j), w) + np.cross(rot @ (-r_j), b)
    v_n = v_flow - np.dot(v_flow, e_t) * e_t
    diam = value("n_tethers") * value("tether_d")
    f_tether = 0.5 * rho * value("tether_cd") * diam * lt * np.linalg.norm(v_n) * v_n
    return rot, e_t, lt, force, moment, f_tether


def static_balance(design: Mapping[str, float], theta_sp_deg: float) -> StaticTrim:
    """Zenith, tether length and the three tensions of the steady flight at pitch theta_sp.

    Moment balance about the anchor of body plus tether (all three tethers run to the anchor, so
    they exert no moment about it; tether drag acts at mid-length) gives Phi.  The component of
    F_body + F_tether/2 along the tether is the total tension; the pitch moment about the bridle joint splits it between the
    front and the rear tethers by virtual work on the paper's length formulas (Eq. 25, 26).
    """
    from scipy.optimize import brentq

    design = PLANT_SPACE.validate(design)
    th = math.radians(theta_sp_deg)

    def residual(z: float) -> float:
        _rot, _e_t, lt, force, moment, f_t = _static_loads(design, th, z)
        g_vec = force + 0.5 * f_t
        # pitch moment about the anchor: the three tethers all run to the anchor
        return lt * (math.cos(z) * g_vec[0] - math.sin(z) * g_vec[2]) + moment[1]

    zen = brentq(residual, math.radians(1.0), math.radians(85.0), xtol=1e-14)
    _rot, e_t, lt, force, moment, f_t = _static_loads(design, th, zen)
    pull = float(np.dot(e_t, force + 0.5 * f_t))
    th_i = th - zen
    q_theta = float(moment[1])  # theta' rotates the body about +y_ground (nose up)
    q_phi = float(np.dot(moment, _rot @ np.array([1.0, 0.0, 0.0])))
    l_long, l_lat = value("l_sep_long"), value("l_sep_lat")
    # Jacobian of [L_t, theta', phi'] w.r.t. [l1, l2, l3] (phi' = 0 here)
    jac = np.array(
        [
            [0.5, 0.25, 0.25],
            [math.cos(th_i) ** 2 / l_long * c for c in (1.0, -0.5, -0.5)],
            [0.0, -1.0 / l_lat, 1.0 / l_lat],
        ]
    )
    tensions = jac.T @ np.array([pull, q_theta, q_phi])
    return StaticTrim(math.degrees(zen), lt, tensions)


def model_trim(design: Mapping[str, float], theta_sp_deg: float) -> tuple[np.ndarray, dict]:
    """The Lagrangian closed-loop trim: state and outputs (zenith, tensions, ...) by name."""
    p = parameter_vector(design, theta_sp_deg, k_long=0.0, k_lat=0.0)
    x, ok = trim_state(p)
    y = np.asarray(get_compiled().outputs(x, 0.0, p)).ravel()
    out = dict(zip(OUTPUT_NAMES, y.tolist(), strict=True))
    out["converged"] = ok
    return x, out


@dataclass
class Modes:
    eigenvalues: np.ndarray
    descriptions: list[str]

    @property
    def stable(self) -> bool:
        return bool(np.all(self.eigenvalues.real < 0))


def linearized_modes(design: Mapping[str, float], theta_sp_deg: float) -> Modes:
    """Eigenvalues of the closed loop linearized at its trim (mean flow), with the dominant states."""
    p = parameter_vector(design, theta_sp_deg, k_long=0.0, k_lat=0.0)
    x, _ok = trim_state(p)
    comp = get_compiled()
    xs = ca.SX.sym("x", NX - 1)
    f = comp.rhs(ca.vertcat(xs, 0.0), 0.0, p)[: NX - 1]
    a = np.asarray(ca.Function("A", [xs], [ca.jacobian(f, xs)])(x[: NX - 1]))
    ev, vec = np.linalg.eig(a)
    order = np.argsort(-ev.real)
    ev, vec = ev[order], vec[:, order]
    desc = []
    for k in range(ev.size):
        v = np.abs(vec[:, k])
        top = np.argsort(-v)[:2]
        desc.append("+".join(STATE_NAMES[i] for i in top))
    return Modes(ev, desc)
