"""Gaussian-process surrogate of the reward R (paper Eq. 5 to 11).

A BoTorch :class:`~botorch.models.SingleTaskGP` with

* the squared-exponential ARD kernel of Eq. 7, ``k(p, p') = s0^2 exp(-1/2 (p - p')^T Lambda^-2 (p - p'))``,
  i.e. a :class:`~gpytorch.kernels.ScaleKernel` (the output scale ``s0^2``) around an ARD
  :class:`~gpytorch.kernels.RBFKernel` (``Lambda``); a Matérn 5/2 kernel can be selected instead;
* hyperparameters chosen by maximizing the marginal log likelihood (Eq. 8 and 9), in closed
  form by L-BFGS-B (:mod:`.fastpaths.likelihood`) or with :func:`~botorch.fit.fit_gpytorch_mll`.  BoTorch's dimension-scaled log-normal prior on the
  lengthscales is kept, so the fit is a maximum a posteriori estimate; it keeps fits with two or
  three points (the paper's initialization) from collapsing to degenerate lengthscales;
* inputs in the unit cube and outcomes standardized (:class:`~botorch.models.transforms.Standardize`),
  so the posterior mean and variance of Eq. 10 and 11 come back in the original units of R;
* observation noise learned, or fixed at a tiny value when evaluations are declared noise-free.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Literal

import torch
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.model import Model
from botorch.models.transforms import Standardize
from botorch.models.utils.gpytorch_modules import get_covar_module_with_dim_scaled_prior
from gpytorch.constraints import GreaterThan
from gpytorch.kernels import ScaleKernel
from gpytorch.likelihoods import GaussianLikelihood
from gpytorch.mlls import ExactMarginalLogLikelihood
from linear_operator.utils.cholesky import psd_safe_cholesky

from ..errors import InvalidInputError
from .fastpaths import reference_path
from .fastpaths.kernel import OutputScaleKernel, scale_kernel
from .fastpaths.likelihood import NotPositiveDefinite, cached_problem, fit_fast, one_blas_thread

__all__ = [
    "FitMethod",
    "GPPredictor",
    "Kernel",
    "NOISE_FREE_VARIANCE",
    "OutputScaleKernel",
    "build_gp",
    "fit_gp",
    "gp_hyperparameters",
    "log_marginal_likelihood",
    "marginals",
]

Kernel = Literal["se", "matern52"]

#: Noise variance (in standardized outcome units) used when evaluations are declared noise-free.
NOISE_FREE_VARIANCE = 1e-6


def build_gp(
    X: torch.Tensor,
    R: torch.Tensor,
    *,
    kernel: Kernel = "se",
    noise_free: bool = False,
    init: Mapping[str, list[float]] | None = None,
    Yvar: torch.Tensor | None = None,
) -> SingleTaskGP:
    """The GP of Eq. 5 to 11 on rewards ``R`` at unit-cube inputs ``X``, before its fit.

    Hyperparameters at the priors' modes, or at ``init`` (see :func:`fit_gp`).  ``Yvar``
    (shape ``n``, units of ``R`` squared) gives each observation its own known noise variance
    (heteroscedastic, BoTorch's ``SingleTaskGP(train_Yvar=...)``, a
    ``FixedNoiseGaussianLikelihood``); ``noise_free`` is then ignored.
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
    covar = scale_kernel(
        get_covar_module_with_dim_scaled_prior(ard_num_dims=d, use_rbf_kernel=kernel == "se")
    )
    likelihood = None
    train_Yvar = None
    if Yvar is not None:
        if Yvar.shape != R.shape:
            raise InvalidInputError(
                "Yvar", f"expected shape {tuple(R.shape)}, got {tuple(Yvar.shape)}"
            )
        train_Yvar = Yvar.to(torch.float64).unsqueeze(-1)
    elif noise_free:
        likelihood = GaussianLikelihood(noise_constraint=GreaterThan(NOISE_FREE_VARIANCE / 10))
        likelihood.noise = NOISE_FREE_VARIANCE
        likelihood.noise_covar.raw_noise.requires_grad_(False)
    # Standardize needs two or more points for a spread; with one point it keeps the scale at 1.
    with warnings.catch_warnings():
        # GPyTorch rounds a known noise variance under its floor (1e-6 in standardized units,
        # e.g. a long flight's nearly exact cost) up to that floor and says so at every fit:
        # the rounding stays, the message would flood a benchmark's or a campaign's console.
        warnings.filterwarnings("ignore", message="Very small noise values detected")
        model = SingleTaskGP(
            X,
            Y,
            train_Yvar=train_Yvar,
            covar_module=covar,
            likelihood=likelihood,
            outcome_transform=Standardize(m=1),
        )
    if init is not None:
        target = model.state_dict()
        start = {
            k: torch.tensor(v, dtype=torch.float64).reshape(target[k].shape)
            for k, v in init.items()
            if k in target and not (noise_free and "noise" in k)
        }
        model.load_state_dict(start, strict=False)
    return model


FitMethod = Literal["auto", "gpytorch"]


def fit_gp(
    X: torch.Tensor,
    R: torch.Tensor,
    *,
    kernel: Kernel = "se",
    noise_free: bool = False,
    init: Mapping[str, list[float]] | None = None,
    method: FitMethod = "auto",
    Yvar: torch.Tensor | None = None,
) -> SingleTaskGP:
    """Fit the GP of Eq. 5 to 11 to rewards ``R`` (shape ``n``) at unit-cube inputs ``X`` (``n x d``).

    The marginal-likelihood optimizer starts from the priors' modes, or from ``init``
    (hyperparameters of an earlier fit, as returned by :func:`gp_hyperparameters`), which makes
    refits after a few new points an order of magnitude faster.  Deterministic for given data
    and start; call it inside :func:`torch.random.fork_rng` with a seed if a failed fit's random
    restarts should be reproducible too.

    ``method="auto"`` maximizes the closed-form MLL of :mod:`.fastpaths.likelihood` by L-BFGS-B (the same
    optimizer, start, bounds and options as BoTorch's ``fit_gpytorch_mll``, an order of
    magnitude faster for small data sets) and falls back to ``fit_gpytorch_mll`` (with BoTorch's
    retries) where that does not apply or fails; ``"gpytorch"`` always uses
    ``fit_gpytorch_mll``, and so does the reference path
    (:func:`~codesign_bo.bo.fastpaths.use_reference_path`).  ``model.fit_path`` says which fit was used (``"fast"`` or
    ``"gpytorch"``).  ``Yvar``: known per-observation noise variances (see :func:`build_gp`).

    >>> import torch
    >>> X = torch.tensor([[0.1], [0.5], [0.9]], dtype=torch.float64)
    >>> gp = fit_gp(X, torch.sin(6 * X).squeeze(-1))
    >>> gp.posterior(X).mean.shape, gp.fit_path
    (torch.Size([3, 1]), 'fast')
    """
    if method not in ("auto", "gpytorch"):
        raise InvalidInputError("method", f"must be 'auto' or 'gpytorch', got {method!r}")
    model = build_gp(X, R, kernel=kernel, noise_free=noise_free, init=init, Yvar=Yvar)
    # ftol 1e-7 (relative change of the MLL between L-BFGS-B steps): cold fits reach the
    # same optimum as SciPy's default 2.2e-9 to the printed digits, while warm-started
    # refits stop ~3x sooner instead of polishing a flat optimum.
    options = {"ftol": 1e-7}
    fast = method == "auto" and not reference_path() and fit_fast(model, options)
    model.fit_path = "fast" if fast else "gpytorch"
    if not fast:
        mll = ExactMarginalLogLikelihood(model.likelihood, model)
        with warnings.catch_warnings():
            warnings.simplefilter(
                "ignore"
            )  # optimization warnings are handled by fit_gpytorch_mll's retries
            fit_gpytorch_mll(mll, optimizer_kwargs={"options": options})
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


def log_marginal_likelihood(model: SingleTaskGP, *, exact_gpytorch: bool = False) -> float:
    """Eq. 9 (plus the priors, divided by n as GPyTorch does) at the fitted values.

    Computed in closed form (:mod:`.fastpaths.likelihood`) where it applies, else (or with
    ``exact_gpytorch=True``, or on the reference path) by GPyTorch's
    ``ExactMarginalLogLikelihood``; the two agree to
    about 1e-12 (``tests/test_likelihood.py``).
    """
    problem = None if exact_gpytorch or reference_path() else cached_problem(model)
    if problem is not None:
        try:
            with one_blas_thread():
                return float(problem.value_and_grad(problem.theta())[0])
        except NotPositiveDefinite:  # not factorable without jitter: GPyTorch adds it
            pass
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    model.train()
    try:
        with torch.no_grad():
            value = mll(model(*model.train_inputs), model.train_targets).item()
    finally:
        model.eval()
    return value


class GPPredictor:
    """The posterior mean and variance of Eq. 10 and 11 of a fitted :func:`fit_gp` model, fast.

    ``mu(p) = m + k(p, P) (K + s_n^2 I)^-1 (y - m)`` and
    ``sigma^2(p) = k(p, p) - k(p, P) (K + s_n^2 I)^-1 k(P, p)``, in standardized units, then
    back in the units of R through the model's :class:`~botorch.models.transforms.Standardize`.

    This is what ``model.posterior(X)`` returns for the marginals (the tests check agreement to
    rounding), with the Cholesky factor and ``(K + s_n^2 I)^-1 (y - m)`` computed once, and the
    kernel evaluated by the model's own GPyTorch kernel.  It exists for speed: an acquisition
    optimizer asks for a handful of marginals hundreds of times per batch, and for the small
    data sets of co-design GPyTorch's per-call overhead (about 2 ms) is most of the cost of a
    batch.  Differentiable in ``X`` (twice, for the SE kernel).

    >>> import torch
    >>> X = torch.tensor([[0.1], [0.5], [0.9]], dtype=torch.float64)
    >>> gp = fit_gp(X, torch.sin(6 * X).squeeze(-1))
    >>> mean, var = GPPredictor(gp)(X)
    >>> bool(torch.allclose(mean, gp.posterior(X).mean.squeeze(-1)))
    True
    """

    @staticmethod
    def supports(model: object) -> bool:
        """True for the models :func:`fit_gp` makes: an exact single-output ``SingleTaskGP``
        with a :class:`~botorch.models.transforms.Standardize` outcome transform and no input
        transform (other models go through ``model.posterior``)."""
        return (
            isinstance(model, SingleTaskGP)
            and isinstance(getattr(model, "outcome_transform", None), Standardize)
            and getattr(model, "input_transform", None) is None
            and model.num_outputs == 1
            and len(model.train_inputs[0].shape) == 2
        )

    def __init__(self, model: SingleTaskGP) -> None:
        if not self.supports(model):
            raise InvalidInputError(
                "model",
                "GPPredictor needs a single-output SingleTaskGP with a Standardize outcome "
                "transform and no input transform, as fit_gp makes",
            )
        self.kernel = model.covar_module
        self._direct = _direct_kernel(model.covar_module)
        with torch.no_grad():
            self.train_X = model.train_inputs[0].detach()
            y = model.train_targets.detach()
            self.constant = model.mean_module.constant.detach().reshape(())
            noise = model.likelihood.noise.detach().reshape(-1)
            K = self._k(self.train_X, self.train_X)
            K = K + torch.diag_embed(noise.expand(K.shape[-1]))
            self.chol = psd_safe_cholesky(K)
            self.alpha = torch.cholesky_solve((y - self.constant).unsqueeze(-1), self.chol)
            tf = model.outcome_transform
            self.scale = tf.stdvs.detach().reshape(())
            self.shift = tf.means.detach().reshape(())

    def _k(self, a: torch.Tensor, b: torch.Tensor, diag: bool = False) -> torch.Tensor:
        if self._direct is not None:
            return self._direct(a, b, diag)
        k = self.kernel.forward(a, b, diag=diag)
        return k.to_dense() if hasattr(k, "to_dense") else k

    def mean(self, X: torch.Tensor) -> torch.Tensor:
        """Posterior mean of R at ``X`` (``... x d``), shape ``...``."""
        flat = X.reshape(-1, X.shape[-1])
        mu = self.constant + (self._k(flat, self.train_X) @ self.alpha).squeeze(-1)
        return (mu * self.scale + self.shift).reshape(X.shape[:-1])

    def __call__(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and variance of R at ``X`` (``... x d``), each of shape ``...``."""
        flat = X.reshape(-1, X.shape[-1])
        cross = self._k(flat, self.train_X)
        mu = self.constant + (cross @ self.alpha).squeeze(-1)
        v = torch.linalg.solve_triangular(self.chol, cross.mT, upper=False)
        prior = self._k(flat, flat, diag=True).reshape(-1)
        var = (prior - v.pow(2).sum(0)).clamp_min(0.0)
        shape = X.shape[:-1]
        return (mu * self.scale + self.shift).reshape(shape), (var * self.scale**2).reshape(shape)

    @property
    def has_gradients(self) -> bool:
        """True if :meth:`with_gradients` is available (the SE and Matérn 5/2 kernels)."""
        return self._direct is not None

    def with_gradients(
        self, X: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Mean, variance and their gradients in ``X`` (``n x d``), in closed form (no autograd).

        ``grad mu = sum_i alpha_i grad k(p, p_i)`` and ``grad sigma^2 = -2 sum_i
        (K^-1 k(P, p))_i grad k(p, p_i)``, with ``grad k = -k'(r) (p - p_i) / Lambda^2``; the
        same numbers as autograd through :meth:`__call__`, several times cheaper.
        """
        kern = self._direct
        os_, ls = kern.outputscale, kern.lengthscale
        with torch.no_grad():
            diff = X.unsqueeze(-2) - self.train_X  # n x m x d
            scaled = diff / (ls * ls)
            d2 = (diff * scaled).sum(-1)
            if kern.matern:
                r = d2.clamp_min(1e-30).sqrt()
                e = torch.exp(-math.sqrt(5.0) * r)
                k = os_ * (1.0 + math.sqrt(5.0) * r + (5.0 / 3.0) * d2) * e
                slope = os_ * (5.0 / 3.0) * (1.0 + math.sqrt(5.0) * r) * e
            else:
                k = os_ * torch.exp(-0.5 * d2)
                slope = k
            dk = -slope.unsqueeze(-1) * scaled  # n x m x d
            mu = self.constant + (k @ self.alpha).squeeze(-1)
            dmu = (dk * self.alpha.reshape(1, -1, 1)).sum(-2)
            v = torch.linalg.solve_triangular(self.chol, k.mT, upper=False)
            w = torch.linalg.solve_triangular(self.chol.mT, v, upper=True)  # K^-1 k, m x n
            var = os_ - v.pow(2).sum(0)
            dvar = -2.0 * (dk * w.mT.unsqueeze(-1)).sum(-2)
            negative = var < 0
            var = var.clamp_min(0.0)
            dvar = torch.where(negative.unsqueeze(-1), torch.zeros_like(dvar), dvar)
            s2 = self.scale**2
            return mu * self.scale + self.shift, var * s2, dmu * self.scale, dvar * s2


def _direct_kernel(covar: object):
    """The scaled SE / Matérn 5/2 ARD kernel of :func:`fit_gp` as plain torch arithmetic.

    The same function GPyTorch's kernel modules evaluate (``s0^2 exp(-r^2 / 2)`` and
    ``s0^2 (1 + sqrt5 r + 5/3 r^2) exp(-sqrt5 r)`` with ``r`` the lengthscale-scaled distance),
    without their per-call module and lazy-tensor machinery, which dominates the cost of an
    acquisition evaluation on tens of points; differentiable in the inputs (twice for SE).
    ``None`` for any other kernel (then GPyTorch's is used).
    """
    from gpytorch.kernels import MaternKernel, RBFKernel

    if type(covar) not in (ScaleKernel, OutputScaleKernel):
        return None
    base = covar.base_kernel
    if type(base) not in (RBFKernel, MaternKernel) or base.active_dims is not None:
        return None
    if type(base) is MaternKernel and base.nu != 2.5:
        return None
    if base.lengthscale.ndim != 2 or base.lengthscale.shape[0] != 1:
        return None
    return _DirectKernel(
        covar.outputscale.detach().reshape(()),
        base.lengthscale.detach().reshape(-1),
        type(base) is MaternKernel,
    )


class _DirectKernel:
    """``k(a, b)`` of a scaled SE (``matern=False``) or Matérn 5/2 ARD kernel, plain torch."""

    def __init__(self, outputscale: torch.Tensor, lengthscale: torch.Tensor, matern: bool):
        self.outputscale, self.lengthscale, self.matern = outputscale, lengthscale, matern

    def __call__(self, a: torch.Tensor, b: torch.Tensor, diag: bool = False) -> torch.Tensor:
        if diag:
            return self.outputscale.expand(a.shape[:-1])
        za, zb = a / self.lengthscale, b / self.lengthscale
        d2 = (za.unsqueeze(-2) - zb.unsqueeze(-3)).pow(2).sum(-1)
        if not self.matern:
            return self.outputscale * torch.exp(-0.5 * d2)
        r = d2.clamp_min(1e-30).sqrt()
        return (
            self.outputscale
            * (1.0 + math.sqrt(5.0) * r + (5.0 / 3.0) * d2)
            * torch.exp(-math.sqrt(5.0) * r)
        )


class _PosteriorMarginals:
    """The :class:`GPPredictor` interface on any BoTorch model, through ``model.posterior``."""

    def __init__(self, model: Model) -> None:
        self.model = model

    def mean(self, X: torch.Tensor) -> torch.Tensor:
        return self.model.posterior(X.unsqueeze(-2)).mean.reshape(X.shape[:-1])

    def __call__(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        post = self.model.posterior(X.unsqueeze(-2))
        return post.mean.reshape(X.shape[:-1]), post.variance.reshape(X.shape[:-1])


def marginals(model: Model) -> GPPredictor | _PosteriorMarginals:
    """Posterior marginals of ``model``: ``m.mean(X)`` and ``m(X) -> (mean, variance)``.

    A :class:`GPPredictor` for the models :func:`fit_gp` makes, the model's own posterior
    for any other, and for every model on the reference path
    (:func:`~codesign_bo.bo.fastpaths.use_reference_path`); this is how log EI, the L-hat
    search and the feasibility weight see a GP.
    """
    if GPPredictor.supports(model) and not reference_path():
        return GPPredictor(model)
    if callable(getattr(model, "with_gradients", None)) and not reference_path():
        return model  # a model that is its own marginals (bo.multisource.MultiSourceGP)
    return _PosteriorMarginals(model)
