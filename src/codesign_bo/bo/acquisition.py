"""Expected improvement (paper Eq. 12 to 15).

The engine uses BoTorch's :class:`~botorch.acquisition.analytic.LogExpectedImprovement`, the
numerically stable logarithm of the closed form of Eq. 14, so that improvement probabilities far
below machine precision still have a useful gradient.  :func:`expected_improvement` is the plain
closed form, kept as the reference the tests compare against.
"""

from __future__ import annotations

import numpy as np
from botorch.acquisition.analytic import LogExpectedImprovement
from botorch.models.model import Model
from scipy.stats import norm

__all__ = ["expected_improvement", "log_expected_improvement"]


def expected_improvement(mu: np.ndarray, sigma: np.ndarray, best: float) -> np.ndarray:
    """Closed-form EI of Eq. 14 and 15 for maximization of R.

    ``EI = (mu - R_max) Phi(Z) + sigma phi(Z)`` with ``Z = (mu - R_max) / sigma`` where
    ``sigma > 0``, and ``max(mu - R_max, 0)`` where ``sigma = 0``.

    >>> float(expected_improvement(np.array([0.0]), np.array([1.0]), 0.0)[0])  # = phi(0)
    0.3989422804014327
    """
    mu = np.asarray(mu, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    gap = mu - best
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(sigma > 0, gap / np.where(sigma > 0, sigma, 1.0), 0.0)
        ei = gap * norm.cdf(z) + sigma * norm.pdf(z)
    return np.where(sigma > 0, ei, np.maximum(gap, 0.0))


def log_expected_improvement(model: Model, best_f: float) -> LogExpectedImprovement:
    """log EI (Eq. 14) of a model of R, improving on ``best_f`` = R(p)^max (maximization)."""
    return LogExpectedImprovement(model=model, best_f=best_f, maximize=True)
