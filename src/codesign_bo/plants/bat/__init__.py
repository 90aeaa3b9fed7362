"""The lab-scale Altaeros BAT case-study plant (paper section "Plant and controller design
optimization of Altaeros BAT", Eq. 25 to 45): Euler-Lagrange model on CasADi, flight controller,
vortex-shedding flow and performance index.

>>> from codesign_bo.plants.bat import simulate, BATPlant  # doctest: +SKIP
"""

from __future__ import annotations

from .plant import BATPlant, BATSession
from .simulator import (
    CONTROL_SPACE,
    PLANT_SPACE,
    SimulationResult,
    simulate,
    simulate_batch,
    trim_state,
)

__all__ = [
    "BATPlant",
    "BATSession",
    "CONTROL_SPACE",
    "PLANT_SPACE",
    "SimulationResult",
    "simulate",
    "simulate_batch",
    "trim_state",
]
