"""Gaussian-process surrogate of the reward R (paper Eq. 5 to 11).

A BoTorch :class:`~botorch.models.SingleTaskGP` with

* the squared-exponential ARD kernel of Eq. 7, ``k(p, p') = s0^2 exp(-1/2 (p - p')^T Lambda^-2 (p - p'))``,
  i.e. a :class:`~gpytorch.kernels.ScaleKernel` (the output scale ``s0^2``) around an ARD
  :class:`~gpytorch.kernels.RBFKernel` (``Lambda``); a Matérn 5/2 kernel can be selected instead;
* hyperparameters chosen by maximizing the marginal log likelihood (Eq. 8 and 9) with
  :func:`~botorch.fit.fit_gpytorch_mll`.  BoTorch's dimension-scaled log-normal prior on the
  lengthscales is kept, so the fit is a maximum a posteriori estimate; it keeps fits with two or
  three points (the paper's initialization) from collapsing to degenerate lengthscales;
* inputs in the unit cube and outcomes standardized (:class:`~botorch.models.transforms.Standardize`),
  so the posterior mean and variance of Eq. 10 and 11 come back in the original units of R;
* observation noise learned, or fixed at a tiny value when evaluations are declared noise-free.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Literal

import torch
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms import Standardize
from botorch.models.utils.gpytorch_modules import get_covar_module_with_dim_scaled_prior
from gpytorch.constraints import GreaterThan
from gpytorch.kernels import ScaleKernel
from gpytorch.likelihoods import GaussianLikelihood
from gpytorch.mlls import ExactMarginalLogLikelihood

from ..errors import InvalidInputError

__all__ = [
    "Kernel",
    "NOISE_FREE_VARIANCE",
    "fit_gp",
    "gp_hyperparameters",
    "log_marginal_likelihood",
]

Kernel = Literal["se", "matern52"]

#: Noise variance (in standardized outcome units) used when evaluations are declared noise-free.
NOISE_FREE_VARIANCE = 1e-6


def fit_gp(
    X: torch.Tensor,
    R: torch.Tensor,
    *,
    kernel: Kernel = "se",
    noise_free: bool = False,
    init: Mapping[str, list[float]] | None = None,
) -> SingleTaskGP:
    """Fit the GP of Eq. 5 to 11 to rewards ``R`` (shape ``n``) at unit-cube inputs ``X`` (``n x d``).

    The marginal-likelihood optimizer starts from the priors' modes, or from ``init``
    (hyperparameters of an earlier fit, as returned by :func:`gp_hyperparameters`), which makes
    refits after a few new points an order of magnitude faster.  Deterministic for given data
    and start; call it inside :func:`torch.random.fork_rng` with a seed if a failed fit's random
    restarts should be reproducible too.

    >>> import torch
    >>> X = torch.tensor([[0.1], [0.5], [0.9]], dtype=torch.float64)
    >>> gp = fit_gp(X, torch.sin(6 * X).squeeze(-1))
    >>> gp.posterior(X).mean.shape
    torch.Size([3, 1])
    """
    if kernel not in ("se", "matern52"):
        raise InvalidInputError("kernel", f"must be 'se' or 'matern52', got {kernel!r}")
    if X.ndim != 2 or R.ndim != 1 or X.shape[0] != R.shape[0] or X.shape[0] == 0:
        raise InvalidInputError(
            "X", f"expected n x d inputs and n rewards, got {tuple(X.shape)} and {tuple(R.shape)}"
        )
    X = X.to(torch.float64)
    Y = R.to(torch.float64).unsqueeze(-1)
    d = X.shape[-1]
    covar = ScaleKernel(
        get_covar_module_with_dim_scaled_prior(ard_num_dims=d, use_rbf_kernel=kernel == "se")
    )
    likelihood = None
    if noise_free:
        likelihood = GaussianLikelihood(noise_constraint=GreaterThan(NOISE_FREE_VARIANCE / 10))
        likelihood.noise = NOISE_FREE_VARIANCE
        likelihood.noise_covar.raw_noise.requires_grad_(False)
    # Standardize needs two or more points for a spread; with one point it keeps the scale at 1.
    model = SingleTaskGP(
        X, Y, covar_module=covar, likelihood=likelihood, outcome_transform=Standardize(m=1)
    )
    if init is not None:
        target = model.state_dict()
        start = {
            k: torch.tensor(v, dtype=torch.float64).reshape(target[k].shape)
            for k, v in init.items()
            if k in target and not (noise_free and "noise" in k)
        }
        model.load_state_dict(start, strict=False)
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # optimization warnings are handled by fit_gpytorch_mll's retries
        # ftol 1e-7 (relative change of the MLL between L-BFGS-B steps): cold fits reach the
        # same optimum as SciPy's default 2.2e-9 to the printed digits, while warm-started
        # refits stop ~3x sooner instead of polishing a flat optimum.
        fit_gpytorch_mll(mll, optimizer_kwargs={"options": {"ftol": 1e-7}})
    model.eval()
    return model


#: The learned hyperparameters (raw, unconstrained values) that :func:`gp_hyperparameters` keeps.
_HYPER_KEYS = (
    "likelihood.noise_covar.raw_noise",
    "mean_module.raw_constant",
    "covar_module.raw_outputscale",
    "covar_module.base_kernel.raw_lengthscale",
)


def gp_hyperparameters(model: SingleTaskGP) -> dict[str, list[float]]:
    """The fitted hyperparameters (Eq. 8: output scale, lengthscales, noise, mean) as plain lists.

    Floats survive a JSON round trip exactly, so a stored fit can warm-start the next one.
    """
    state = model.state_dict()
    return {k: state[k].detach().reshape(-1).tolist() for k in _HYPER_KEYS if k in state}


def log_marginal_likelihood(model: SingleTaskGP) -> float:
    """Eq. 9 (plus the lengthscale prior, divided by n as GPyTorch does) at the fitted values."""
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    model.train()
    try:
        with torch.no_grad():
            value = mll(model(*model.train_inputs), model.train_targets).item()
    finally:
        model.eval()
    return value
