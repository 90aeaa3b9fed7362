"""How a batch is chosen: the GP fit, the batch rules and space filling, as functions on tensors.

:class:`~codesign_bo.bo.optimizer.BatchBayesianOptimizer` keeps the books (ask, tell, state,
status); everything it does to choose the points of a batch lives here, in the unit cube and
on the reward ``R = -J`` (Eq. 4), so the selection math can be tested and swapped on its own.

* :func:`fit_surrogate` -- the GP of Eq. 5 to 11 with its hyperparameters by Eq. 8 and 9,
  warm-started from the previous batch's fit (plus a cold fit whenever the data doubled).
* A **batch rule** is a function ``rule(problem, n, seed) -> BatchChoice``: it gets a
  :class:`BatchProblem` (the fitted model, the observed data, the base acquisition, the points
  under evaluation and every point a suggestion must not duplicate) and returns ``n`` new
  unit-cube points plus the diagnostics that explain them.  :data:`BATCH_RULES` names them:

  - ``"local-penalization"`` -- the paper's Algorithm 3 (Eq. 16 to 23): greedy maximization
    of log EI plus the log penalizers of :mod:`.penalization` (exact on a grid in 1-D);
  - ``"qlognei"`` -- BoTorch's ``qLogNoisyExpectedImprovement``, built greedily by
    ``optimize_acqf(..., sequential=True)`` with the pending points as ``X_pending``;
  - ``"thompson"`` -- Thompson sampling: joint posterior samples on a scrambled Sobol candidate
    set, one argmax per sample (BoTorch's ``MaxPosteriorSampling``), taken points excluded;
  - ``"random"`` -- scrambled Sobol points in the cube, taken points excluded.

* :func:`space_filling` -- the scrambled Sobol designs of Algorithm 2, line 2.

Every rule returns distinct points inside the cube, none closer than ``min_distance`` to a
taken point (the duplicate guard, :func:`best_new_point`), and is deterministic for a seed.

>>> import torch
>>> from codesign_bo.bo.acquisition import log_expected_improvement
>>> X = torch.tensor([[0.1], [0.4], [0.9]], dtype=torch.float64)
>>> R = -(X.squeeze(-1) - 0.3) ** 2
>>> model, info = fit_surrogate(X, R)
>>> problem = BatchProblem(model, X, R, log_expected_improvement(model, float(R.max())),
...                        pending=X[:0], taken=X)
>>> choice = local_penalization(problem, n=2, seed=0)
>>> choice.X.shape, choice.diagnostics["L"] > 0
(torch.Size([2, 1]), True)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from botorch.exceptions.errors import ModelFittingError
from botorch.models.model import Model
from torch import Tensor

from . import penalization as _pen
from . import surrogate as _sur
from .fastpaths.sobol import sobol_draw, sobol_engine

__all__ = [
    "BATCH_RULES",
    "BatchChoice",
    "BatchProblem",
    "BatchRule",
    "GRID_1D",
    "THOMPSON_CANDIDATES",
    "best_new_point",
    "fit_surrogate",
    "is_new",
    "local_penalization",
    "maximize_from_starts",
    "qlognei",
    "random_batch",
    "space_filling",
    "thompson",
]

#: Grid resolution of the acquisition search in one-dimensional spaces.
GRID_1D = 4096
#: Candidate points of Thompson sampling per dimension (at most :data:`THOMPSON_MAX`).
THOMPSON_CANDIDATES = 500
#: Largest Thompson candidate set (a joint sample costs a Cholesky factor of this size).
THOMPSON_MAX = 2048


@dataclass
class BatchProblem:
    """What a batch rule sees, all in the unit cube and in units of the reward R (maximized).

    ``model`` is the fitted GP of R at ``X`` (``n x d``) with rewards ``R``; ``base`` the
    log-space base acquisition (log EI of Eq. 14, weighted by the probability of feasibility
    when ``feasibility`` is a label GP); ``pending`` the points still under evaluation
    (``m x d``); ``taken`` every point a suggestion must not duplicate (observed, failed,
    pending).  ``best_f`` is R_M of Eq. 22 (default: ``R.max()``).
    """

    model: Model
    X: Tensor
    R: Tensor
    base: AcquisitionFunction
    pending: Tensor
    taken: Tensor
    best_f: float | None = None
    feasibility: Model | None = None
    num_restarts: int = 6
    raw_samples: int = 256
    min_distance: float = 1e-6

    def __post_init__(self) -> None:
        if self.best_f is None:
            self.best_f = _pen.estimate_max(self.R)

    @property
    def dim(self) -> int:
        return int(self.X.shape[-1])


@dataclass
class BatchChoice:
    """A rule's answer: the chosen points (``n x d``) and the diagnostics for the batch record.

    ``diagnostics`` holds :class:`~codesign_bo.bo.optimizer.BatchDiagnostics` fields:
    ``log_acquisition`` (the rule's criterion at each point when it was chosen) always; ``L``,
    ``L_floor``, ``radii``, ``widths`` and ``pending_radii`` for local penalization.
    """

    X: Tensor
    diagnostics: dict[str, Any] = field(default_factory=dict)


#: A batch rule: ``rule(problem, n, seed)`` returns ``n`` new points (see the module docstring).
BatchRule = Callable[[BatchProblem, int, int], BatchChoice]


# ---------------------------------------------------------------------------- the GP fit
def fit_surrogate(
    X: Tensor,
    R: Tensor,
    *,
    kernel: _sur.Kernel = "se",
    noise_free: bool = False,
    previous: Mapping[str, Any] | None = None,
    Yvar: Tensor | None = None,
) -> tuple[Model, dict[str, Any]]:
    """Fit the GP of Eq. 5 to 11 to ``R`` at ``X``, warm-started from ``previous``.

    ``previous`` is the ``gp`` entry of the last batch record (or ``None``).  A cold fit from
    the priors' modes is also made whenever the data have doubled since the last cold fit (so
    at most logarithmically many), and the fit with the higher marginal likelihood (Eq. 9) is
    kept.  Everything depends only on the data and ``previous``, so a rebuilt optimizer fits
    exactly what the original would have.  Returns the model and the record's ``gp`` entry.
    ``Yvar``: known noise variances of the observations (heteroscedastic, :func:`~.surrogate.build_gp`).
    """
    n = int(X.shape[0])
    fits = []
    if previous is not None:
        try:
            warm = _sur.fit_gp(
                X,
                R,
                kernel=kernel,
                noise_free=noise_free,
                init=previous["hyperparameters"],
                Yvar=Yvar,
            )
            fits.append(("warm", warm))
        except ModelFittingError:
            # a start no fit can leave (BoTorch's retries included): the cold fit decides
            # (bat-lab, mismatch none, lab-only seed 22 ended here before)
            pass
    cold_n = previous["cold_fit_n"] if previous is not None else 0
    if previous is None or n >= 2 * cold_n or not fits:
        fits.append(("cold", _sur.fit_gp(X, R, kernel=kernel, noise_free=noise_free, Yvar=Yvar)))
        cold_n = n
    scored = [(_sur.log_marginal_likelihood(m), i, how, m) for i, (how, m) in enumerate(fits)]
    mll, _, how, model = max(scored, key=lambda t: (t[0], -t[1]))
    info = {
        "hyperparameters": _sur.gp_hyperparameters(model),
        "cold_fit_n": cold_n,
        "start": how,
        "log_marginal_likelihood": mll,
    }
    return model, info


# ---------------------------------------------------------------------------- duplicates
def is_new(x: Tensor, taken: Tensor, min_distance: float) -> bool:
    """True if ``x`` is farther than ``min_distance`` from every row of ``taken``."""
    if taken.numel() == 0:
        return True
    return bool((taken - x).norm(dim=-1).min() > min_distance)


def _new_sobol_points(d: int, taken: Tensor, min_distance: float, seed: int, n: int) -> Tensor:
    """Scrambled Sobol points (``n`` per draw, at least one) that are new w.r.t. ``taken``."""
    engine = sobol_engine(d, seed)
    while True:
        cand = torch.from_numpy(sobol_draw(engine, n))
        if taken.numel():
            cand = cand[torch.cdist(cand, taken).min(dim=-1).values > min_distance]
        if len(cand):
            return cand


def best_new_point(
    acq: Callable[[Tensor], Tensor], d: int, taken: Tensor, seed: int, min_distance: float
) -> tuple[Tensor, Tensor]:
    """The duplicate guard's fallback: the best Sobol point (by ``acq``) that is not taken."""
    cand = _new_sobol_points(d, taken, min_distance, seed, max(1024, 64 * d))
    with torch.no_grad():
        vals = acq(cand.unsqueeze(-2))
    i = int(vals.argmax())
    return cand[i], vals[i]


def space_filling(
    d: int, n: int, seed: int, *, skip: int = 0, taken: Tensor | None = None, min_distance: float
) -> Tensor:
    """Algorithm 2, line 2: the next ``n`` scrambled Sobol points after ``skip`` (``n x d``).

    Points within ``min_distance`` of ``taken`` or of each other are skipped.
    """
    engine = sobol_engine(d, seed)
    if skip:
        engine.fast_forward(skip)
    taken = torch.zeros(0, d, dtype=torch.float64) if taken is None else taken
    out: list[Tensor] = []
    while len(out) < n:
        x = torch.from_numpy(sobol_draw(engine, 1))[0]
        if is_new(x, taken, min_distance):
            out.append(x)
            taken = torch.cat([taken, x[None]])
    return torch.stack(out) if out else torch.zeros(0, d, dtype=torch.float64)


def _guard(
    chosen: list[Tensor], x: Tensor, val: Tensor, taken: Tensor, problem: BatchProblem, acq, seed
) -> tuple[Tensor, Tensor, Tensor]:
    """Replace a duplicate ``x`` by the best new point; returns ``x``, its value, new ``taken``."""
    if not is_new(x, taken, problem.min_distance):
        x, val = best_new_point(acq, problem.dim, taken, seed, problem.min_distance)
    chosen.append(x)
    return x, val, torch.cat([taken, x[None]])


def maximize_from_starts(
    value_and_grad: Callable[[Tensor], tuple[Tensor, Tensor]],
    starts: Tensor,
    maxiter: int = 100,
    factr: float = 1e8,
) -> tuple[Tensor, Tensor]:
    """Maximize an acquisition over the unit cube by L-BFGS-B from ``starts`` (``k x d``).

    ``value_and_grad(X)`` returns the values (``k``) and gradients (``k x d``) at ``k`` points.
    Each start is its own L-BFGS-B problem with its own convergence test, all evaluated
    together: BoTorch's batched L-BFGS-B (``fmin_l_bfgs_b_batched``), which is what
    ``optimize_acqf`` runs from ``batch_initial_conditions``, here with the gradient in closed
    form instead of by autograd (:mod:`.fastpaths.lbfgs`; SciPy's L-BFGS-B start by start
    where BoTorch does not offer it).  Returns the best point and its value.
    """
    from .fastpaths.lbfgs import minimize_from_starts

    d = starts.shape[-1]

    def neg(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v, g = value_and_grad(torch.from_numpy(np.ascontiguousarray(x).reshape(-1, d)))
        return -v.numpy().astype(np.float64), -g.numpy().astype(np.float64)

    xs = minimize_from_starts(
        neg, starts.numpy().astype(np.float64), [(0.0, 1.0)] * d, factr=factr, maxiter=maxiter
    )
    X = torch.from_numpy(np.clip(xs, 0.0, 1.0).reshape(-1, d))
    values, _ = value_and_grad(X)
    i = int(values.argmax())
    return X[i].clone(), values[i]


def _bounds(d: int) -> Tensor:
    return torch.stack([torch.zeros(d), torch.ones(d)]).to(torch.float64)


# ---------------------------------------------------------------------------- the rules
def local_penalization(problem: BatchProblem, n: int, seed: int) -> BatchChoice:
    """Algorithm 3: the batch by local penalization (Eq. 16 to 23), greedily, point by point.

    ``L`` (Eq. 23) and ``M`` (Eq. 22) are estimated once; point ``k`` maximizes log EI plus the
    log penalizers around the pending points and points ``0..k-1``.  In one dimension the
    maximum is taken exactly on a grid of spacing ``1/GRID_1D``; otherwise L-BFGS-B
    (``optimize_acqf``) starts from the best of the raw samples, whose base acquisition is
    computed once per batch (each step only adds the cheap penalties).
    """
    from botorch.optim import optimize_acqf

    model, base, pend, d = problem.model, problem.base, problem.pending, problem.dim
    M = float(problem.best_f)  # type: ignore[arg-type]
    diag: dict[str, Any] = {"log_acquisition": []}
    if n > 1 or len(pend):
        lip = _pen.estimate_lipschitz(model, problem.X, problem.R, seed=seed % (2**31))  # Eq. 23
        diag["L"], diag["L_floor"] = lip.L, lip.floor
        acq = _pen.LocalPenalization(model, base, L=lip.L, M=M, X_pending=pend)
        diag["pending_radii"] = acq.radii.tolist()
    else:
        acq = _pen.LocalPenalization(model, base, L=1.0, M=M)  # no centers: plain log EI
    grid = grid_base = raw = raw_base = None
    if d == 1:
        grid = torch.linspace(0.0, 1.0, GRID_1D + 1, dtype=torch.float64).reshape(-1, 1, 1)
        with torch.no_grad():
            grid_base = base(grid)
    else:
        raw = _pen.sobol(d, problem.raw_samples, seed).unsqueeze(-2)
        with torch.no_grad():
            raw_base = base(raw)
    taken = problem.taken
    chosen: list[Tensor] = []
    for k in range(n):
        centers = torch.cat([pend, torch.stack(chosen)]) if chosen else pend
        acq.set_X_pending(centers)
        if grid is not None:
            with torch.no_grad():
                vals = grid_base + acq.log_penalty(grid)
            i = int(vals.argmax())
            x, val = grid[i].reshape(-1), vals[i]
        else:
            with torch.no_grad():
                raw_vals = raw_base + acq.log_penalty(raw)
            starts = raw[torch.topk(raw_vals, k=min(problem.num_restarts, len(raw))).indices]
            if acq.has_gradients:
                x, val = maximize_from_starts(acq.value_and_grad, starts.squeeze(-2))
            else:
                cand, val = optimize_acqf(
                    acq,
                    bounds=_bounds(d),
                    q=1,
                    num_restarts=len(starts),
                    batch_initial_conditions=starts,
                    options={"maxiter": 100, "factr": 1e8},
                    retry_on_optimization_warning=False,
                )
                x = cand.detach().reshape(-1).clamp(0.0, 1.0)
        x, val, taken = _guard(chosen, x, val, taken, problem, acq, seed + k)
        diag["log_acquisition"].append(float(val))
    X_new = torch.stack(chosen)
    if "L" in diag:
        acq.set_X_pending(X_new)
        diag["radii"] = acq.radii.tolist()
        diag["widths"] = acq.widths.tolist()
    return BatchChoice(X_new, diag)


def qlognei(problem: BatchProblem, n: int, seed: int) -> BatchChoice:
    """BoTorch's ``qLogNoisyExpectedImprovement`` of the GP, built greedily.

    ``optimize_acqf(..., q=n, sequential=True)`` with the pending points as ``X_pending``
    (integrated over by the acquisition's joint posterior samples); with a label GP the
    acquisition is weighted by the probability of feasibility, as log EI is.  ``seed`` fixes
    the QMC samples and the raw samples.
    """
    from botorch.acquisition.logei import qLogNoisyExpectedImprovement
    from botorch.optim import optimize_acqf
    from botorch.sampling import SobolQMCNormalSampler

    from . import feasibility as _feas

    d = problem.dim
    pend = problem.pending if len(problem.pending) else None
    with torch.random.fork_rng():
        torch.manual_seed(seed % (2**31))  # baseline pruning and the raw samples draw from it
        acq: AcquisitionFunction = qLogNoisyExpectedImprovement(
            problem.model,
            X_baseline=problem.X,
            sampler=SobolQMCNormalSampler(torch.Size([128]), seed=seed % (2**31)),
            X_pending=pend,
            prune_baseline=True,
        )
        if problem.feasibility is not None:
            acq = _feas.FeasibilityWeighted(acq, problem.feasibility)
        cand, vals = optimize_acqf(
            acq,
            bounds=_bounds(d),
            q=n,
            num_restarts=problem.num_restarts,
            raw_samples=problem.raw_samples,
            sequential=True,
            options={"maxiter": 100, "factr": 1e8},
            retry_on_optimization_warning=False,
        )
    cand = cand.detach().reshape(n, d).clamp(0.0, 1.0)
    vals = vals.detach().reshape(-1)
    taken = problem.taken
    chosen: list[Tensor] = []
    out_vals = []
    for k in range(n):
        centers = [t for t in (problem.pending, *[c[None] for c in chosen]) if len(t)]
        acq.set_X_pending(torch.cat(centers) if centers else None)
        x, val, taken = _guard(chosen, cand[k], vals[k], taken, problem, acq, seed + k)
        out_vals.append(float(val))
    return BatchChoice(torch.stack(chosen), {"log_acquisition": out_vals})


def thompson(problem: BatchProblem, n: int, seed: int) -> BatchChoice:
    """Thompson sampling: ``n`` joint posterior samples of R on a Sobol candidate set, one argmax each.

    The candidates are ``min(THOMPSON_CANDIDATES * d, THOMPSON_MAX)`` scrambled Sobol points
    that are not taken (observed, failed or pending); BoTorch's ``MaxPosteriorSampling``
    without replacement picks the batch, so its points are distinct.  There is no acquisition
    value to record (``log_acquisition`` stays empty).
    """
    from botorch.generation import MaxPosteriorSampling

    d = problem.dim
    n_cand = max(min(THOMPSON_CANDIDATES * d, THOMPSON_MAX), 2 * n)
    cand = _new_sobol_points(d, problem.taken, problem.min_distance, seed, n_cand)
    while len(cand) < n:  # pragma: no cover - only with an absurd min_distance
        taken = torch.cat([problem.taken, cand])
        more = _new_sobol_points(d, taken, problem.min_distance, seed + 1, n_cand)
        cand = torch.cat([cand, more])
    with torch.random.fork_rng(), torch.no_grad():
        torch.manual_seed(seed % (2**31))
        X_new = MaxPosteriorSampling(problem.model, replacement=False)(cand, num_samples=n)
    return BatchChoice(X_new.reshape(n, d).to(torch.float64), {"log_acquisition": []})


def random_batch(problem: BatchProblem, n: int, seed: int) -> BatchChoice:
    """``n`` scrambled Sobol points in the cube, none taken (a baseline that ignores the GP)."""
    d = problem.dim
    X_new = space_filling(d, n, seed, taken=problem.taken, min_distance=problem.min_distance)
    return BatchChoice(X_new, {"log_acquisition": []})


#: The batch rules by name (``BatchBayesianOptimizer(batch_rule=...)``).
BATCH_RULES: dict[str, BatchRule] = {
    "local-penalization": local_penalization,
    "qlognei": qlognei,
    "thompson": thompson,
    "random": random_batch,
}


def choose_batch(rule: str | BatchRule, problem: BatchProblem, n: int, seed: int) -> BatchChoice:
    """Run a batch rule (by name or as a function) and check what it returned."""
    fn = BATCH_RULES[rule] if isinstance(rule, str) else rule
    choice = fn(problem, n, seed)
    X = choice.X
    if X.shape != (n, problem.dim) or not bool(((X >= 0) & (X <= 1)).all()):
        raise RuntimeError(f"batch rule returned points of shape {tuple(X.shape)} outside the cube")
    return choice
