"""Kinematics of the tethered body: generalized coordinates Q (paper Eq. 31) to poses.

Q = [Phi, Theta, Psi, L_t, theta', phi'] (zenith, azimuth, twist, average tether length, induced
pitch, induced roll).  Tether direction e_t = [sin Phi cos Theta, sin Phi sin Theta, cos Phi];
the bridle joint sits at L_t e_t; the twist Psi rotates about e_t; the body is then turned by a
constant half-turn (nose upstream), pitched nose-up by theta' and rolled port-up by phi' about
the joint.  With Theta = Psi = 0 the body pitch is Phi + theta'.

All functions work on CasADi SX/MX as well as on numpy-compatible floats where noted.
"""

from __future__ import annotations

import casadi as ca

from ._types import Expr
from .parameters import value

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "tether_direction",
    "body_rotation",
    "induced_angles",
    "average_tether_length",
    "prescribed_coordinates",
    "point_position",
    "attitude",
]


def rot_x(a: Expr) -> Expr:
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def rot_y(a: Expr) -> Expr:
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def rot_z(a: Expr) -> Expr:
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def tether_direction(phi_z: Expr, theta_a: Expr) -> Expr:
    """Unit vector from the anchor to the bridle joint (zenith Phi, azimuth Theta)."""
    return ca.vertcat(
        ca.sin(phi_z) * ca.cos(theta_a), ca.sin(phi_z) * ca.sin(theta_a), ca.cos(phi_z)
    )


def body_rotation(q: Expr) -> Expr:
    """Rotation matrix body -> ground for generalized coordinates ``q`` (Eq. 31)."""
    phi_z, theta_a, psi_t, _lt, th_i, ph_i = (q[i] for i in range(6))
    half_turn = ca.DM([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    return rot_z(theta_a) @ rot_y(phi_z) @ rot_z(psi_t) @ half_turn @ rot_y(-th_i) @ rot_x(ph_i)


def induced_angles(l1: Expr, l2: Expr, l3: Expr) -> tuple[Expr, Expr]:
    """Induced pitch and roll from the tether lengths, paper Eq. 26 and Eq. 25.

    ``l1`` is the center (front) tether, ``l2`` starboard, ``l3`` port (the order of the mixing
    matrix, Eq. 39).  Returns ``(theta', phi')``.
    """
    th_i = ca.atan((l1 - 0.5 * (l2 + l3)) / value("l_sep_long"))
    ph_i = ca.atan((l3 - l2) / value("l_sep_lat"))
    return th_i, ph_i


def average_tether_length(l1: Expr, l2: Expr, l3: Expr) -> Expr:
    """L_t: the mean of the front length and the mean rear length.

    The paper calls L_t the average tether length without a formula; this choice makes the
    altitude output of the mixing matrix (Eq. 39) drive L_t alone: dL_t/dt = v_z.
    """
    return 0.5 * (l1 + 0.5 * (l2 + l3))


def prescribed_coordinates(lengths: Expr) -> Expr:
    """[L_t, theta', phi'] as functions of the three tether lengths (rheonomic coordinates)."""
    l1, l2, l3 = lengths[0], lengths[1], lengths[2]
    th_i, ph_i = induced_angles(l1, l2, l3)
    return ca.vertcat(average_tether_length(l1, l2, l3), th_i, ph_i)


def point_position(q: Expr, r_body: Expr) -> Expr:
    """Ground position of a body point ``r_body`` (body frame, relative to the CB)."""
    joint = ca.DM(value("joint"))
    r = r_body if isinstance(r_body, ca.SX | ca.MX) else ca.DM(r_body)
    return q[3] * tether_direction(q[0], q[1]) + body_rotation(q) @ (r - joint)


def attitude(rot: Expr) -> tuple[Expr, Expr, Expr]:
    """Body pitch (nose up), roll (port up) and heading (0 = nose upstream) from a rotation.

    Heading is the direction of the body's tail axis (-x_body) in the horizontal plane,
    comparable with the flow heading psi_flow = atan2(v_y, v_x).
    """
    pitch = ca.asin(rot[2, 0])
    roll = ca.atan2(rot[2, 1], rot[2, 2])
    heading = ca.atan2(-rot[1, 0], -rot[0, 0])
    return pitch, roll, heading
