"""Type of the symbolic or numeric expressions the model functions accept and return."""

from __future__ import annotations

from typing import Any, TypeAlias

import casadi as ca

#: A CasADi SX/MX/DM expression or a plain number (the model functions accept all of them).
Expr: TypeAlias = ca.SX | ca.MX | ca.DM | float | Any
