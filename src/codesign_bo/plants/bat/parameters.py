"""The lab-scale BAT parameter sheet: every physical constant with its unit and its source.

Values fixed by the paper (flow, Eq. 43 to 45; mixing matrix, Eq. 39; the plant and control
parameters, Eq. 40 and 41) are used exactly.  Everything else follows the recipe and defaults of
``shared/design/bat-model.md`` (1/100-scale water-channel model); where a value was refined here
the ``source`` says so and why.

Frames (used everywhere in this package): ground frame with origin at the tether anchor, x
downstream, z up.  Body frame with origin at the center of buoyancy (CB), x forward (upstream),
z up, y to port.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Quantity", "SHEET", "value", "PLANT_RANGES", "CONTROL_RANGES", "NOMINAL_DESIGN"]


@dataclass(frozen=True)
class Quantity:
    """One sheet entry: value (SI), unit and the reasoning behind it."""

    value: float | tuple[float, ...]
    unit: str
    source: str


_A_REF = math.pi * 0.107**2 / 4.0

SHEET: dict[str, Quantity] = {
    # --- environment -----------------------------------------------------------------------
    "rho": Quantity(1000.0, "kg/m^3", "fresh water (bat-model.md)"),
    "g": Quantity(9.81, "m/s^2", "standard gravity"),
    # --- flow, paper Eq. 43 to 45 (fixed by the paper) ---------------------------------------
    "v_base": Quantity(0.606, "m/s", "paper, Eq. 43"),
    "v_x0": Quantity(0.0866, "m/s", "paper, Eq. 43"),
    "v_y0": Quantity(0.065, "m/s", "paper, Eq. 44"),
    "v_z0": Quantity(0.0087, "m/s", "paper, Eq. 45"),
    "omega_dist": Quantity(2.0 * math.pi * 1.0, "rad/s", "paper: omega_dist = 1 Hz"),
    # --- geometry ------------------------------------------------------------------------
    "D": Quantity(0.107, "m", "shroud outer diameter: full-scale BAT ~10.7 m, 1/100 scale"),
    "l_ref": Quantity(0.100, "m", "shroud chord, aspect ~1 (bat-model.md)"),
    "A_ref": Quantity(_A_REF, "m^2", "pi D^2 / 4 (Eq. 34 reference area)"),
    "volume": Quantity(5.0e-4, "m^3", "displaced volume, airfoil-section annulus (buoyancy 4.9 N)"),
    "mass": Quantity(0.37, "kg", "B/W ~ 1.35, lab models of this group fly at 1.1 to 1.35"),
    "inertia_cm": Quantity(
        (5.5e-4, 6.2e-4, 6.2e-4), "kg m^2", "thick annulus plus fins, about the CM, body axes"
    ),
    "added_mass": Quantity(
        (0.075, 0.65, 0.65),
        "kg",
        "axial / lateral: the ring wing carries its duct water sideways (Lamb's spheroid "
        "coefficients for comparison); translational, about the CB, body axes",
    ),
    "added_inertia": Quantity(
        (0.5e-4, 6.0e-4, 6.0e-4), "kg m^2", "added rotational inertia about the CB, body axes"
    ),
    "z_cm": Quantity(-0.010, "m", "CM below CB (body z): pendulum stability (bat-model.md)"),
    # --- hydrodynamics (Eq. 34, 35) ---------------------------------------------------------
    "fus_CLa": Quantity(3.0, "1/rad", "ring-wing lift slope (Jones & DeLaurier; Lambert & Nahon)"),
    "fus_CD0": Quantity(0.40, "-", "shroud zero-lift drag on A_ref (component breakdown)"),
    "fus_k": Quantity(0.125, "-", "shroud induced-drag factor C_Di = k C_L^2"),
    "fus_stall": Quantity(
        math.radians(18.0),
        "rad",
        "shroud stall angle; refined: the sheet asks for stall inside theta_sp in [0, 20] deg; "
        "ring wings stall later than the thin stabilizer, 18 deg chosen",
    ),
    "fus_ac": Quantity(
        (0.025, 0.0, 0.0), "m", "shroud aerodynamic center, 0.025 m ahead of CB (destabilizing)"
    ),
    "H_CLa": Quantity(2.35, "1/rad", "horizontal stabilizer, aspect 3, incl. interference"),
    "H_CD0": Quantity(0.03, "-", "stabilizer profile drag"),
    "H_k": Quantity(1.0 / (math.pi * 0.8 * 3.0), "-", "induced drag 1/(pi e AR), e 0.8, AR 3"),
    "H_stall": Quantity(math.radians(15.0), "rad", "thin low-aspect stabilizer stall ~15 deg"),
    "H_pos": Quantity((-0.085, 0.0, -0.020), "m", "horizontal stabilizer center of pressure"),
    "V_area": Quantity(
        6.0e-3,
        "m^2",
        "vertical stabilizer area A_V (fixed). Refined from the sheet's 2e-3: with 2e-3 the "
        "twist/azimuth mode is statically unstable at the nominal design (linearized eigenvalue "
        "+2.0 1/s at theta_sp = 6 deg) because the shroud's side force acts 0.025 m ahead of the "
        "CB; the paper states the BAT aligns passively with the flow, which needs a fin whose "
        "yaw stiffness beats the shroud's (6e-3: stable at the nominal design for theta_sp 6 to "
        "12 deg)",
    ),
    "V_CLa": Quantity(1.97, "1/rad", "vertical stabilizer (lower effective aspect)"),
    "V_CD0": Quantity(0.03, "-", "vertical stabilizer profile drag"),
    "V_k": Quantity(1.0 / (math.pi * 0.8 * 2.0), "-", "induced drag, effective AR 2"),
    "V_stall": Quantity(math.radians(15.0), "rad", "as the horizontal stabilizer"),
    "V_pos": Quantity(
        (-0.085, 0.0, 0.0),
        "m",
        "vertical fins' center of pressure. Refined from the sheet's z = +0.045 m: upper and lower "
        "fins (cruciform tail), so the side force acts at CB height; with a single upper fin the "
        "side force couples yaw into roll and the twist/azimuth mode was unstable over most of "
        "the design box (see docs/bat-model.md)",
    ),
    "stall_sharpness": Quantity(
        10.0,
        "1/rad",
        "M of the sigmoid blending linear and flat-plate coefficients (Beard & McLain, Small "
        "Unmanned Aircraft, Eq. 4.10). Refined: low-aspect surfaces and ring wings stall gently, "
        "M = 10 spreads the transition over ~6 deg; with a sharp stall (M = 30, ~2 deg) the best "
        "theta_sp sat just below the stabilizer's stall angle for every design (degenerate)",
    ),
    # --- tethers and bridle (Eq. 25 to 27) --------------------------------------------------
    "att_center": Quantity((0.060, 0.0, -0.055), "m", "front (center) tether attachment"),
    "att_stbd": Quantity((-0.030, -0.0375, -0.055), "m", "rear starboard attachment"),
    "att_port": Quantity((-0.030, 0.0375, -0.055), "m", "rear port attachment"),
    "l_sep_long": Quantity(0.090, "m", "longitudinal attachment separation (Eq. 26)"),
    "l_sep_lat": Quantity(0.075, "m", "lateral attachment separation (Eq. 25)"),
    "joint": Quantity(
        (0.0, 0.0, -0.055), "m", "bridle joint at the centroid of the three attachments"
    ),
    "tether_d": Quantity(0.3e-3, "m", "0.3 mm line, three of them side by side"),
    "tether_cd": Quantity(1.2, "-", "cylinder in cross flow, Re ~ 200"),
    "n_tethers": Quantity(3.0, "-", "three lines, lumped into one (single-tether model)"),
    # --- spool motors (Eq. 27) -------------------------------------------------------------
    "u_max": Quantity(0.10, "m/s", "spool speed limit, Froude-scaled"),
    "tau_m": Quantity(0.05, "s", "first-order spool lag"),
    # --- flight controller (Eq. 36 to 38) --------------------------------------------------
    "z_sp": Quantity(0.48, "m", "altitude set-point of the CB, 1 m deep channel"),
    "kp_z": Quantity(0.5, "1/s", "altitude loop, below the pendulum mode (~2 rad/s)"),
    "kd_z": Quantity(1.0, "-", "altitude loop"),
    "tau_z": Quantity(1.0, "s", "altitude loop lead-filter time constant"),
    "kp_theta": Quantity(0.27, "(m/s)/rad", "pitch loop, ~3 rad/s"),
    "kd_theta": Quantity(0.05, "m/rad", "pitch loop"),
    "tau_theta": Quantity(0.08, "s", "pitch loop lead-filter time constant"),
    "kp_phi": Quantity(0.22, "(m/s)/rad", "roll loop, ~3 rad/s"),
    "kd_phi": Quantity(0.04, "m/rad", "roll loop"),
    "tau_phi": Quantity(0.08, "s", "roll loop lead-filter time constant"),
    "phi_sp": Quantity(0.0, "rad", "paper: roll set-point always zero (symmetry)"),
    # (performance-index weights k1, k2, k3 live in cost.py, with their reasoning)
    # --- integration ------------------------------------------------------------------------
    "dt": Quantity(
        0.025,
        "s",
        "RK4 step: the fastest closed-loop mode at the nominal design has |lambda| ~ 25 1/s, so "
        "|lambda| dt ~ 0.6, well inside RK4's stability region (2.8); 40 steps per disturbance "
        "period; the 60 s window cost agrees with solve_ivp (rtol 1e-9) to ~1e-5",
    ),
    "steps_per_sample": Quantity(2.0, "-", "RK4 steps per returned sample (50 ms samples)"),
}

# Ranges of the design spaces (Eq. 40, 41).  See plant.py for the justification.
PLANT_RANGES: dict[str, tuple[float, float, str]] = {
    "x_cm_offset": (-0.03, 0.03, "m"),
    "area_h": (1.5e-3, 6.0e-3, "m^2"),
}
CONTROL_RANGES: dict[str, tuple[float, float, str]] = {"theta_sp": (0.0, 20.0, "deg")}
NOMINAL_DESIGN: dict[str, float] = {"x_cm_offset": 0.0, "area_h": 3.0e-3}


def value(name: str) -> float | tuple[float, ...]:
    """The SI value of one sheet entry."""
    return SHEET[name].value
