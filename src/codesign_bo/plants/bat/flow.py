"""The vortex-shedding flow perturbation, paper Eq. 43 to 45."""

from __future__ import annotations

import casadi as ca

from ._types import Expr
from .parameters import value

__all__ = ["flow_velocity", "flow_heading"]


def flow_velocity(t: Expr, k_long: Expr = 1.0, k_lat: Expr = 1.0) -> Expr:
    """Ground-frame water velocity [v_x, v_y, v_z] (Eq. 43 to 45).

    ``k_long`` scales the streamwise and vertical perturbations, ``k_lat`` the lateral one (1 is
    the paper's flow; 0 switches a perturbation off, used by the physics checks).
    """
    s = ca.sin(value("omega_dist") * t)
    return ca.vertcat(
        value("v_base") + k_long * value("v_x0") * s,
        k_lat * value("v_y0") * s,
        k_long * value("v_z0") * s,
    )


def flow_heading(v: Expr) -> Expr:
    """psi_flow = atan2(v_y, v_x), the flow direction used in the cost (Eq. 42)."""
    return ca.atan2(v[1], v[0])
