"""codesign-bo: combined plant and controller design by batch Bayesian optimization.

>>> from codesign_bo import Space
>>> Space({"x_cm_offset": (-0.03, 0.03, "m")}).dim
1
"""

from __future__ import annotations

from .bo.optimizer import BatchBayesianOptimizer
from .bo.stopping import ConvergenceRule, StopStatus
from .errors import CodesignError, InvalidInputError, ParameterError, StateError
from .space import Parameter, Space

__version__ = "0.1.0"

__all__ = [
    "BatchBayesianOptimizer",
    "ConvergenceRule",
    "StopStatus",
    "CodesignError",
    "InvalidInputError",
    "Parameter",
    "ParameterError",
    "Space",
    "StateError",
    "__version__",
]
