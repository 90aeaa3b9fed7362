"""Probability that a design can be evaluated at all (crash constraints).

Not in the paper, whose designs all flew; needed as soon as a plant can crash (an unstable
design, a slack tether).  A failed evaluation has no cost, so it cannot enter the GP of R; but
it says where *not* to look.  Following Gelbart, Snoek and Adams (2014, "Bayesian optimization
with unknown constraints"), the acquisition is weighted by the probability of feasibility:

    log a(p) = log EI(p) + log P(feasible | p)

with ``P(feasible | p) = Phi(mu_c(p) / sigma_c(p))`` from a second GP fitted to the labels
``c = +1`` (evaluated) and ``c = -1`` (failed): a least-squares GP classifier (a label GP),
with the same kernel and marginal-likelihood fit as the cost GP.  Local penalization (Eq. 19)
then multiplies the penalizers onto this weighted acquisition, so a batch avoids both the
neighbourhoods of its other points and the regions that fail.

>>> import torch
>>> X = torch.tensor([[0.1], [0.2], [0.8], [0.9]], dtype=torch.float64)
>>> ok = torch.tensor([True, True, False, False])
>>> model = fit_feasibility(X, ok)
>>> p = feasibility_probability(model, torch.tensor([[0.15], [0.85]], dtype=torch.float64))
>>> bool(p[0] > 0.8 and p[1] < 0.2)
True
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from botorch.acquisition import AcquisitionFunction
from botorch.models.model import Model
from torch import Tensor

from .surrogate import Kernel, fit_gp, marginals

__all__ = ["FeasibilityWeighted", "feasibility_probability", "fit_feasibility"]


def fit_feasibility(X: Tensor, feasible: Tensor, kernel: Kernel = "se") -> Model:
    """The label GP: ``+1`` where an evaluation succeeded, ``-1`` where it failed."""
    y = torch.where(feasible.to(torch.bool), 1.0, -1.0).to(torch.float64)
    return fit_gp(X.to(torch.float64), y, kernel=kernel)


def log_feasibility(model: Model, X: Tensor) -> Tensor:
    """``log P(feasible)`` at ``X``: ``n x d`` points give ``n`` values, ``b x 1 x d`` give ``b``."""
    return _log_feasibility(marginals(model), X)


def _log_feasibility(predict: Callable[[Tensor], tuple[Tensor, Tensor]], X: Tensor) -> Tensor:
    mu, var = predict(X.squeeze(-2) if X.dim() == 3 else X)
    return torch.special.log_ndtr(mu / var.clamp_min(1e-12).sqrt())


def feasibility_probability(model: Model, X: Tensor) -> Tensor:
    """``P(feasible)`` at the points ``X`` (``n x d``)."""
    with torch.no_grad():
        return log_feasibility(model, X).exp()


class FeasibilityWeighted(AcquisitionFunction):
    """``log a(p) = base(p) + log P(feasible | p)`` for a log-space base acquisition."""

    def __init__(self, base: AcquisitionFunction, feasibility: Model) -> None:
        super().__init__(model=base.model)
        self.base = base
        self.feasibility = feasibility
        self.marginals = marginals(feasibility)  # the label GP's, factored once
        # optimize_acqf(sequential=True) reads X_pending before its first set_X_pending
        self.X_pending = getattr(base, "X_pending", None)

    def set_X_pending(self, X_pending: Tensor | None = None) -> None:
        """Pending points go to the base acquisition (for the greedy ``optimize_acqf`` loop)."""
        self.base.set_X_pending(X_pending)
        self.X_pending = self.base.X_pending

    def forward(self, X: Tensor) -> Tensor:
        return self.base(X) + _log_feasibility(self.marginals, X)
