"""The performance index J, paper Eq. 42.

J = integral over the performance period of k1 Phi^2 + k2 (psi - psi_flow)^2 + k3 (phi - phi_sp)^2
(angles in rad).  It is accumulated as a quadrature state of the ODE, so a window's cost is
exact to the integrator.

Weights (the paper gives none): k1 = 1 sets the scale.  k2 and k3 are chosen so that each of the
three terms contributes about equally at the nominal design (x_cm - x_cb = 0, A_H = 3e-3 m^2),
theta_sp = 12 deg, under the paper's flow: over a 40 s performance period (after 20 s of settling)
this model gives int Phi^2 dt ~ 6.4 rad^2 s (Phi ~ 23 deg), int (psi - psi_flow)^2 dt ~ 0.23
rad^2 s (rms heading error ~ 4.3 deg, about the rms of psi_flow itself: the body does not follow
the 1 Hz heading swings) and int phi^2 dt ~ 2.4e-3 rad^2 s (rms roll ~ 0.45 deg).  With k2 = 25
and k3 = 1700 the three terms are 6.4, 5.6 and 4.1.
"""

from __future__ import annotations

import casadi as ca

from ._types import Expr
from .parameters import value

__all__ = ["K1", "K2", "K3", "wrap_angle", "cost_integrand"]

K1 = 1.0
K2 = 25.0
K3 = 1700.0


def wrap_angle(a: Expr) -> Expr:
    """Angle wrapped to (-pi, pi] (smooth away from the cut)."""
    return ca.atan2(ca.sin(a), ca.cos(a))


def cost_integrand(zenith: Expr, heading: Expr, psi_flow: Expr, roll: Expr) -> tuple[Expr, Expr]:
    """The integrand of Eq. 42, and its three terms (for reporting)."""
    t1 = K1 * zenith**2
    t2 = K2 * wrap_angle(heading - psi_flow) ** 2
    t3 = K3 * (roll - value("phi_sp")) ** 2
    return t1 + t2 + t3, ca.vertcat(t1, t2, t3)
