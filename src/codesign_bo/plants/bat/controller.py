"""The closed-loop flight controller of Fig. 5: three lead-filtered PD loops and the mixing matrix.

Each loop is (k_d s + k_p)/(tau s + 1) acting on its tracking error (Eq. 36 to 38), realised with
one filter state w: tau dw/dt = e - w, output v = (k_d/tau) e + (k_p - k_d/tau) w.  The outputs
(v_z, v_theta, v_phi) are mixed into the three tether release speeds by Eq. 39.

Sign conventions (the paper gives none): altitude error z_e = z_sp - z (release tether when too
low); pitch and roll errors are measured minus set-point, theta_e = theta - theta_sp and
phi_e = phi - phi_sp, because with the paper's mixing matrix a positive v_theta shortens the
front tether relative to the rear ones (nose down) and a positive v_phi lowers the port side.
With these signs and the sheet's positive gains all three loops are negative feedback.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ._types import Expr
from .parameters import value

__all__ = ["MIXING_MATRIX", "lead_filter", "mix", "loop_gains"]

#: Eq. 39: [u_center, u_stbd, u_port] = MIXING_MATRIX @ [v_z, v_theta, v_phi].
MIXING_MATRIX = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 1.0], [1.0, 1.0, -1.0]])


def loop_gains(loop: str) -> tuple[float, float, float]:
    """(k_p, k_d, tau) of the ``"z"``, ``"theta"`` or ``"phi"`` loop (Eq. 36 to 38)."""
    return value(f"kp_{loop}"), value(f"kd_{loop}"), value(f"tau_{loop}")


def lead_filter(error: Expr, w: Expr, loop: str) -> tuple[Expr, Expr]:
    """Output and filter-state derivative of one lead-filtered PD loop (Eq. 36 to 38)."""
    kp, kd, tau = loop_gains(loop)
    out = (kd / tau) * error + (kp - kd / tau) * w
    dw = (error - w) / tau
    return out, dw


def mix(v: Expr) -> Expr:
    """Tether release speeds [u_center, u_stbd, u_port] from [v_z, v_theta, v_phi] (Eq. 39)."""
    return ca.DM(MIXING_MATRIX) @ v
