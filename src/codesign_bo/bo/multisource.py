"""Two sources of one reward: a cheap simulator and the dear rig (multi-source surrogate).

The outer (or inner) loop sees the rig's reward ``R_rig = -J_rig`` at a few points and the
simulator's ``R_sim = -J_sim`` at many.  Both models here write the rig as the simulator
corrected,

    R_rig(p) = rho * R_sim(p) + delta(p),                                   (AR1)

with ``R_sim`` known through a GP fitted to the simulated points (the *simulator surface*,
the GP of Eq. 5 to 11 on the simulator's data, :func:`~.surrogate.fit_gp`) and the
discrepancy ``delta`` a second GP of Eq. 5 to 11 fitted to the rig's residuals
``R_rig - rho * mu_sim`` at the rig's points (Kennedy and O'Hagan's autoregressive model,
fitted recursively as Le Gratiet's co-kriging: first the simulator, then the rig):

* ``"ar1"`` (the default: on ``bat-lab`` it built fewer prototypes at a lower regret than
  ``"prior-mean"``, ``docs/sim-informed.md``): ``rho`` is fitted, by maximizing the discrepancy GP's marginal likelihood (Eq. 9)
  of the rig's data over ``rho`` (the profile likelihood, on the original scale of R), and the
  posterior variance is ``rho^2 sigma_sim^2(p) + sigma_delta^2(p)`` (the simulator surface's
  own uncertainty counts);
* ``"prior-mean"``: ``rho = 1`` and the simulator surface is the rig GP's prior mean; it is
  taken as exact (the simulator is cheap enough to be evaluated wherever it matters), so the
  posterior variance is ``sigma_delta^2(p)`` alone.

With no rig data the model's mean is the simulator surface itself (``rho = 1``, ``delta = 0``)
and its variance the surface's plus a prior discrepancy variance, ``(DELTA_PRIOR_SD *
std(R_sim))^2`` (how far the rig may be from the simulator before anything was built: it sets
how far apart local penalization spreads the first batch of prototypes); with fewer than
:data:`MIN_RIG_FOR_RHO` rig points ``rho`` is not identifiable and is 1.

>>> import torch
>>> Xs = torch.linspace(0, 1, 15, dtype=torch.float64).reshape(-1, 1)
>>> Xr = torch.tensor([[0.1], [0.35], [0.6], [0.85]], dtype=torch.float64)
>>> f = lambda X: torch.sin(6 * X).squeeze(-1)
>>> m = fit_multisource(Xs, f(Xs), Xr, 2.0 * f(Xr) + 0.3, model="ar1")
>>> round(m.rho, 1)
2.0
>>> m.posterior(Xr).mean.shape
torch.Size([4, 1])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import torch
from botorch.models.model import Model
from botorch.posteriors.gpytorch import GPyTorchPosterior
from gpytorch.distributions import MultivariateNormal
from scipy.optimize import minimize_scalar
from torch import Tensor

from ..errors import InvalidInputError
from .optimizer import SOURCE_MODEL_NAMES
from .surrogate import Kernel, fit_gp, gp_hyperparameters, log_marginal_likelihood, marginals

__all__ = [
    "DELTA_PRIOR_SD",
    "MIN_RIG_FOR_RHO",
    "RHO_BOUNDS",
    "SOURCE_MODELS",
    "MultiSourceGP",
    "SourceModel",
    "fit_multisource",
    "profile_log_likelihood",
]

SourceModel = Literal["prior-mean", "ar1"]
#: The multi-source models, the default first.
SOURCE_MODELS: tuple[str, ...] = SOURCE_MODEL_NAMES
#: Fewest rig points with which ``rho`` is fitted (below: ``rho = 1``).
MIN_RIG_FOR_RHO = 3
#: The interval ``rho`` is searched in.
RHO_BOUNDS = (-1.0, 3.0)
#: With no rig data: the discrepancy's prior standard deviation, relative to the simulated
#: rewards' spread.
DELTA_PRIOR_SD = 0.2


class MultiSourceGP(Model):
    """The rig's reward as ``rho * mu_sim(p) + delta(p)`` (a BoTorch ``Model``, one output).

    ``sim`` is the simulator surface (a fitted GP of R_sim), ``delta`` the discrepancy GP (None
    with no rig data), ``sim_variance`` whether the surface's own variance enters the
    posterior (``"ar1"``) or not (``"prior-mean"``).  The posterior is Gaussian with a diagonal
    covariance (the marginals are what EI, local penalization and Eq. 23 use); the mean is
    differentiable in the inputs.
    """

    num_outputs = 1

    def __init__(
        self,
        sim: Model,
        delta: Model | None,
        rho: float,
        *,
        kind: str,
        sim_variance: bool,
        info: dict[str, Any] | None = None,
        prior_variance: float = 0.0,
    ) -> None:
        super().__init__()
        self.sim = sim
        self.delta = delta
        self.rho = float(rho)
        self.kind = kind
        self.sim_variance = bool(sim_variance)
        self.info = dict(info or {})
        self.prior_variance = float(prior_variance)
        self._sim_m = marginals(sim)
        self._delta_m = marginals(delta) if delta is not None else None

    # ------------------------------------------------------------ marginals
    # (the interface of surrogate.GPPredictor, which marginals() returns for this model: the
    # acquisition optimizer then uses the closed-form gradients of both GPs)
    def mean(self, X: Tensor) -> Tensor:
        """Posterior mean of R_rig at ``X`` (``... x d``), differentiable in ``X``."""
        mu = self.rho * self._sim_m.mean(X)
        if self._delta_m is not None:
            mu = mu + self._delta_m.mean(X)
        return mu

    def __call__(self, X: Tensor) -> tuple[Tensor, Tensor]:  # type: ignore[override]
        return self.marginals(X)

    @property
    def has_gradients(self) -> bool:
        """True when both GPs have closed-form gradients (the SE and Matérn 5/2 kernels)."""
        parts = [self._sim_m] + ([self._delta_m] if self._delta_m is not None else [])
        return all(getattr(m, "has_gradients", False) for m in parts)

    def with_gradients(self, X: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Mean, variance and their gradients in ``X`` (``n x d``), in closed form."""
        ms, vs, dms, dvs = self._sim_m.with_gradients(X)
        own = self.sim_variance or self._delta_m is None
        mean, dmean = self.rho * ms, self.rho * dms
        var = (self.rho**2) * vs if own else torch.zeros_like(vs)
        dvar = (self.rho**2) * dvs if own else torch.zeros_like(dvs)
        if self._delta_m is not None:
            md, vd, dmd, dvd = self._delta_m.with_gradients(X)
            mean, var, dmean, dvar = mean + md, var + vd, dmean + dmd, dvar + dvd
        else:
            var = var + self.prior_variance
        return mean, var, dmean, dvar

    def marginals(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and variance of R_rig at ``X`` (``... x d``), each of shape ``...``."""
        ms, vs = self._sim_m(X)
        mean = self.rho * ms
        var = (self.rho**2) * vs if (self.sim_variance or self._delta_m is None) else 0.0 * vs
        if self._delta_m is not None:
            md, vd = self._delta_m(X)
            mean = mean + md
            var = var + vd
        else:
            var = var + self.prior_variance
        return mean, var

    def posterior(
        self,
        X: Tensor,
        output_indices: Sequence[int] | None = None,
        observation_noise: bool | Tensor = False,
        posterior_transform: Any = None,
        **kwargs: Any,
    ) -> GPyTorchPosterior:
        """Gaussian marginals at ``X`` (``batch x q x d``) as a BoTorch posterior."""
        mean, var = self.marginals(X)
        var = var.clamp_min(1e-12)
        mvn = MultivariateNormal(mean, torch.diag_embed(var))
        post = GPyTorchPosterior(mvn)
        if posterior_transform is not None:
            return posterior_transform(post)
        return post

    def condition_on_observations(self, X: Tensor, Y: Tensor, **kwargs: Any) -> Model:
        raise NotImplementedError("MultiSourceGP is refitted, not conditioned")


_SURFACES: dict[bytes, Model] = {}


def _simulator_surface(X: Tensor, R: Tensor, kernel: Kernel, noise_free: bool) -> Model:
    """The simulator surface's GP, kept per data set (every window of a warm-started flight
    and every batch between simulated points fit the same one; deterministic in the data)."""
    key = b"|".join(
        [X.numpy().tobytes(), R.numpy().tobytes(), kernel.encode(), bytes([noise_free])]
    )
    return _kept(_SURFACES, key, lambda: fit_gp(X, R, kernel=kernel, noise_free=noise_free))


def _kept(cache: dict[bytes, Any], key: bytes, fit: Any) -> Any:
    """``cache[key]``, fitted by ``fit()`` when missing; the least recently used of
    :data:`_FITS_KEPT` dropped first (a run's earlier fits, asked again, outlive the many
    fits of its inner flights)."""
    if key in cache:
        cache[key] = cache.pop(key)
    else:
        if len(cache) >= _FITS_KEPT:
            cache.pop(next(iter(cache)))
        cache[key] = fit()
    return cache[key]


def _standardized_scale(model: Model) -> float:
    tf = getattr(model, "outcome_transform", None)
    return float(tf.stdvs.reshape(())) if tf is not None else 1.0


def _delta_fit(
    X: Tensor,
    resid: Tensor,
    kernel: Kernel,
    noise_free: bool,
    Yvar: Tensor | None,
    init: dict[str, list[float]] | None = None,
) -> tuple[Model, float]:
    """The discrepancy GP on ``resid`` and its log marginal likelihood on R's own scale.

    ``log_marginal_likelihood`` is GPyTorch's (per point, of the standardized outcomes, plus
    the priors); ``n * value - n * log(scale)`` is the log density of the residuals themselves,
    so fits with different ``rho`` compare.  ``init``: start the hyperparameter fit there
    (an earlier fit's :func:`gp_hyperparameters`) instead of at the priors' modes.
    """
    n = int(X.shape[0])
    model = fit_gp(X, resid, kernel=kernel, noise_free=noise_free, Yvar=Yvar, init=init)
    value = n * log_marginal_likelihood(model) - n * math.log(_standardized_scale(model))
    return model, value


def profile_log_likelihood(
    rho: float,
    sim: Model,
    X_rig: Tensor,
    R_rig: Tensor,
    *,
    kernel: Kernel = "se",
    noise_free: bool = False,
    Yvar: Tensor | None = None,
) -> float:
    """log p(R_rig - rho * mu_sim(X_rig)) under the fitted discrepancy GP (the AR1 fit's
    criterion for ``rho``)."""
    with torch.no_grad():
        ms = marginals(sim).mean(X_rig)
    return _delta_fit(X_rig, R_rig - rho * ms, kernel, noise_free, Yvar)[1]


#: points of the profile likelihood's grid over :data:`RHO_BOUNDS` (spacing 0.25)
RHO_GRID_POINTS = 17
#: the Brent refinement's tolerance in ``rho``
RHO_XTOL = 1e-2


def _fit_rho(sim, X_rig, R_rig, kernel, noise_free, Yvar) -> tuple[float, float]:
    """``rho`` maximizing the profile likelihood: a grid of :data:`RHO_GRID_POINTS` over
    :data:`RHO_BOUNDS`, each fitted from the priors' modes (the profile is multimodal: a fit
    started from a neighbour's optimum can stay in a worse one), then a bounded Brent
    refinement between the best grid point's neighbours, each fit started from the best grid
    point's hyperparameters.

    Measured on 174 profile fits of a ``sim-informed`` run on ``bat-lab`` (seed 2) against
    a cold refinement to 1e-3: about 1.5 times fewer seconds; the profile likelihood reached
    is higher by up to 0.65 in 18 fits, lower by more than 0.01 in one (by 0.44).  A 9-point
    grid is 2.4 times faster but lower by more than 0.01 in 11 of the 174 (up to 2.6).
    """
    with torch.no_grad():
        ms = marginals(sim).mean(X_rig)
    cache: dict[float, float] = {}
    fits: dict[float, dict[str, list[float]]] = {}

    def nll(rho: float, init: dict[str, list[float]] | None = None) -> float:
        rho = float(rho)
        if rho not in cache:
            try:
                model, value = _delta_fit(X_rig, R_rig - rho * ms, kernel, noise_free, Yvar, init)
                cache[rho], fits[rho] = -value, gp_hyperparameters(model)
            except Exception:  # a residual the fit cannot factor: not this rho
                cache[rho] = math.inf
        return cache[rho]

    lo, hi = RHO_BOUNDS
    grid = np.linspace(lo, hi, RHO_GRID_POINTS)
    vals = [nll(r) for r in grid]
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    start = fits.get(float(grid[i]))
    res = minimize_scalar(
        lambda r: nll(r, start), bounds=(a, b), method="bounded", options={"xatol": RHO_XTOL}
    )
    best = float(res.x) if res.fun <= vals[i] else float(grid[i])
    return best, -nll(best)


def fit_multisource(
    X_sim: Tensor,
    R_sim: Tensor,
    X_rig: Tensor,
    R_rig: Tensor,
    *,
    model: str = "ar1",
    kernel: Kernel = "se",
    noise_free: bool = False,
    Yvar: Tensor | None = None,
    sim_noise_free: bool = True,
) -> MultiSourceGP:
    """Fit the multi-source model ``model`` (see the module docstring) on unit-cube data.

    ``X_sim``, ``R_sim``: the simulator's points and rewards; ``X_rig``, ``R_rig``: the rig's
    (may be empty); ``Yvar``: the rig's known noise variances (or None: learned, or
    ``noise_free``).  The simulator surface is fitted noise-free by default (a deterministic
    simulator).  Returns a :class:`MultiSourceGP` whose ``info`` holds ``rho``, the model's
    name, the two fits' hyperparameters and the AR1 profile likelihood.  The same data give
    the same (kept) model: the fit is deterministic in them (a fit that fails is restarted at
    random points; call it inside :func:`torch.random.fork_rng` with a seed for those).
    """
    if model not in SOURCE_MODELS:
        raise InvalidInputError(
            "source_model", f"must be one of {', '.join(SOURCE_MODELS)}, got {model!r}"
        )
    if X_sim.ndim != 2 or X_sim.shape[0] == 0:
        raise InvalidInputError("simulated", "needs at least one simulated point")
    # the next batch and the posterior best after an iteration ask for the same fit (and a
    # rebuilt optimizer asks again): kept per data set, as the simulator surface is
    key = b"|".join(
        [
            t.numpy().tobytes()
            for t in (X_sim, R_sim, X_rig, R_rig) + (() if Yvar is None else (Yvar,))
        ]
        + [model.encode(), kernel.encode(), bytes([noise_free, sim_noise_free, Yvar is None])]
    )
    return _kept(
        _FITS,
        key,
        lambda: _fit_multisource(
            X_sim, R_sim, X_rig, R_rig, model, kernel, noise_free, Yvar, sim_noise_free
        ),
    )


_FITS: dict[bytes, MultiSourceGP] = {}
#: fits kept per cache (simulator surfaces, multi-source models)
_FITS_KEPT = 64


def _fit_multisource(
    X_sim: Tensor,
    R_sim: Tensor,
    X_rig: Tensor,
    R_rig: Tensor,
    model: str,
    kernel: Kernel,
    noise_free: bool,
    Yvar: Tensor | None,
    sim_noise_free: bool,
) -> MultiSourceGP:
    sim = _simulator_surface(X_sim, R_sim, kernel, sim_noise_free)
    info: dict[str, Any] = {
        "model": model,
        "n_sim": int(X_sim.shape[0]),
        "n_rig": int(X_rig.shape[0]),
        "sim_gp": gp_hyperparameters(sim),
    }
    n = int(X_rig.shape[0])
    if n == 0:
        spread = float(R_sim.std()) if R_sim.numel() > 1 else 0.0
        prior = (DELTA_PRIOR_SD * (spread if spread > 0 else 1.0)) ** 2
        info.update(rho=1.0, prior_variance=prior)
        return MultiSourceGP(
            sim, None, 1.0, kind=model, sim_variance=True, info=info, prior_variance=prior
        )
    rho, ll = 1.0, None
    if model == "ar1" and n >= MIN_RIG_FOR_RHO:
        rho, ll = _fit_rho(sim, X_rig, R_rig, kernel, noise_free, Yvar)
    with torch.no_grad():
        ms = marginals(sim).mean(X_rig)
    delta, value = _delta_fit(X_rig, R_rig - rho * ms, kernel, noise_free, Yvar)
    info.update(
        rho=rho,
        log_likelihood=value if ll is None else ll,
        delta_gp=gp_hyperparameters(delta),
    )
    return MultiSourceGP(sim, delta, rho, kind=model, sim_variance=model == "ar1", info=info)
