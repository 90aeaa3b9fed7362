"""Expected improvement (paper Eq. 12 to 15).

The engine uses BoTorch's :class:`~botorch.acquisition.analytic.LogExpectedImprovement`, the
numerically stable logarithm of the closed form of Eq. 14, so that improvement probabilities far
below machine precision still have a useful gradient.  :func:`expected_improvement` is the plain
closed form, kept as the reference the tests compare against.

:func:`log_expected_improvement` returns BoTorch's class with one change: the posterior
marginals come from :func:`~codesign_bo.bo.surrogate.marginals`, which for our GPs is a
:class:`~codesign_bo.bo.surrogate.GPPredictor` (the same numbers as ``model.posterior``,
several times faster), since the acquisition optimizer evaluates it hundreds of times per batch.
"""

from __future__ import annotations

import numpy as np
import torch
from botorch.acquisition.analytic import (
    LogExpectedImprovement,
    _log_ei_helper,
    _scaled_improvement,
)
from botorch.models.model import Model
from scipy.special import ndtr

from .surrogate import GPPredictor, marginals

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
        # Phi and phi as scipy.stats.norm computes them (scipy.stats costs 0.3 s to import)
        ei = gap * ndtr(z) + sigma * np.exp(-0.5 * z**2) / np.sqrt(2.0 * np.pi)
    return np.where(sigma > 0, ei, np.maximum(gap, 0.0))


class _MarginalsLogEI(LogExpectedImprovement):
    """BoTorch's log EI with the posterior marginals of :func:`~.surrogate.marginals`."""

    def __init__(self, model: Model, best_f: float) -> None:
        super().__init__(model=model, best_f=best_f, maximize=True)
        self.predictor = marginals(model)

    @property
    def has_gradients(self) -> bool:
        """True if :meth:`value_and_grad` is available (a :class:`GPPredictor` with its kernel)."""
        return isinstance(self.predictor, GPPredictor) and self.predictor.has_gradients

    def value_and_grad(
        self, X: torch.Tensor, min_var: float = 1e-12
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """log EI at ``X`` (``n x d``) and its gradient, in closed form (no autograd).

        ``d log EI / du = Phi(u) / h(u)`` for ``h(u) = phi(u) + u Phi(u)`` (``log EI = log h(u)
        + log sigma``, ``u = (mu - best) / sigma``), computed as ``exp(log Phi(u) - log h(u))``.
        """
        mean, var, dmean, dvar = self.predictor.with_gradients(X)
        small = var < min_var
        var = var.clamp_min(min_var)
        dvar = torch.where(small.unsqueeze(-1), torch.zeros_like(dvar), dvar)
        sigma = var.sqrt()
        dsigma = dvar / (2.0 * sigma).unsqueeze(-1)
        u = _scaled_improvement(mean, sigma, self.best_f, self.maximize)
        log_h = _log_ei_helper(u)
        du = (dmean - u.unsqueeze(-1) * dsigma) / sigma.unsqueeze(-1)
        dlogh = torch.exp(torch.special.log_ndtr(u) - log_h)
        value = log_h + sigma.log()
        return value, dlogh.unsqueeze(-1) * du + dsigma / sigma.unsqueeze(-1)

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        """BoTorch's ``LogExpectedImprovement.forward`` (``b x 1 x d`` -> ``b``), without its
        per-call shape decorators: the same log EI, computed the same way."""
        mean, sigma = self._mean_and_sigma(X)
        u = _scaled_improvement(mean, sigma, self.best_f, self.maximize)
        return (_log_ei_helper(u) + sigma.log()).squeeze(-1)

    def _mean_and_sigma(
        self, X: torch.Tensor, compute_sigma: bool = True, min_var: float = 1e-12
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        mean, var = self.predictor(X.squeeze(-2))  # b x 1 x d -> b
        if not compute_sigma:
            return mean.unsqueeze(-1), None
        return mean.unsqueeze(-1), var.clamp_min(min_var).sqrt().unsqueeze(-1)


def log_expected_improvement(model: Model, best_f: float) -> LogExpectedImprovement:
    """log EI (Eq. 14) of a model of R, improving on ``best_f`` = R(p)^max (maximization).

    For the GPs of :func:`~codesign_bo.bo.surrogate.fit_gp` the posterior comes from a
    :class:`~codesign_bo.bo.surrogate.GPPredictor`; any other BoTorch model through its own
    ``posterior``.

    >>> import torch
    >>> from codesign_bo.bo.surrogate import fit_gp
    >>> X = torch.tensor([[0.1], [0.5], [0.9]], dtype=torch.float64)
    >>> gp = fit_gp(X, torch.sin(6 * X).squeeze(-1))
    >>> Z = torch.rand(5, 1, 1, dtype=torch.float64)
    >>> plain = LogExpectedImprovement(gp, best_f=0.5)(Z)
    >>> bool(torch.allclose(log_expected_improvement(gp, best_f=0.5)(Z), plain))
    True
    """
    return _MarginalsLogEI(model, best_f)
