"""Batch Bayesian optimization with local penalization (paper Algorithms 2 and 3).

:class:`BatchBayesianOptimizer` minimizes a cost ``J`` over a :class:`~codesign_bo.space.Space`
by asking for batches of designs and being told their costs.  Inside, it maximizes the reward
``R = -J`` (Eq. 4) in the unit cube: a GP (Eq. 5 to 11, :mod:`.surrogate`), log expected
improvement (Eq. 12 to 15, :mod:`.acquisition`) and local penalization (Eq. 16 to 23,
:mod:`.penalization`) choose each batch greedily; the convergence rule of Eq. 24
(:mod:`.stopping`) says when to stop.

>>> from codesign_bo import Space, BatchBayesianOptimizer
>>> space = Space({"x": (-1.0, 2.0)})
>>> opt = BatchBayesianOptimizer(space, batch_size=2, seed=0)
>>> for _ in range(4):
...     designs = opt.ask()
...     opt.tell(designs, [(d["x"] - 0.5) ** 2 for d in designs])
>>> design, cost = opt.best
>>> abs(design["x"] - 0.5) < 0.1
True
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .._lazy import lazy_module
from ..errors import InvalidInputError, StateError
from ..space import Space
from ..vocabulary import EvaluationState
from .books import Evaluation, OuterBooks
from .stopping import ConvergenceRule, StopStatus

# torch, BoTorch and the GP modules load on the first batch that needs them: a process that
# only keeps the books (tell, state, or ask_on with the fitting on a worker) never pays for
# them, which keeps a campaign's main process light and its start fast.
torch = lazy_module("torch")
_acq = lazy_module("codesign_bo.bo.acquisition")
_feas = lazy_module("codesign_bo.bo.feasibility")
_batch = lazy_module("codesign_bo.bo.batch")
_pen = lazy_module("codesign_bo.bo.penalization")
_lik = lazy_module("codesign_bo.bo.fastpaths.likelihood")
_sur = lazy_module("codesign_bo.bo.surrogate")
_ms = lazy_module("codesign_bo.bo.multisource")


def _FixedNoise() -> type:
    from gpytorch.likelihoods import FixedNoiseGaussianLikelihood

    return FixedNoiseGaussianLikelihood


def _given_noise(model: Any) -> bool:
    """True for a GP whose observations came with their noise variances (``train_Yvar``)."""
    return isinstance(model.likelihood, _FixedNoise())


Kernel = str  # "se" or "matern52" (see surrogate.Kernel)

__all__ = ["BatchBayesianOptimizer", "BatchDiagnostics", "Evaluation", "PosteriorBest"]


#: The most designs one batch may hold (and the most initial designs): each design of a batch
#: is chosen by its own acquisition search, so a larger batch is hours of selection.
MAX_BATCH_SIZE = 256

FAILURE_POLICIES = ("exclude", "worst", "feasibility")
_ASK_LOCK = threading.RLock()

#: The batch rules of :mod:`.batch` (``batch_rule=``); local penalization is the paper's.
BATCH_RULE_NAMES = ("local-penalization", "qlognei", "thompson", "random")

#: The posteriors a best design may be taken on with simulated rows (``best_on=``), the
#: default first.
BEST_ON = ("rig", "multi-source")
#: The multi-source models of :mod:`.multisource` (``source_model=``), the default first.
SOURCE_MODEL_NAMES = ("ar1", "prior-mean")


@dataclass
class BatchDiagnostics:
    """Why a batch was chosen: the estimates of Eq. 22 and 23 and each point's penalizer.

    ``radii[k]`` and ``widths[k]`` are ``r_k = (R_M - mu(p_k)) / L`` (clamped at 0) and
    ``s_k = sigma(p_k) / L`` of batch point ``k`` as a penalization center (unit-cube lengths);
    ``pending_radii`` are those of the points still under evaluation when the batch was built.
    ``gp`` holds the fitted hyperparameters (Eq. 8) and how the fit was started;
    ``p_feasible[k]`` the modelled probability that point ``k`` can be evaluated (with
    ``failures="feasibility"`` once something has failed); ``rule`` the batch rule that chose
    the batch (``L`` to ``widths`` are local penalization's; other rules leave them empty).
    """

    iteration: int
    kind: str
    designs: list[dict[str, float]]
    L: float | None = None
    L_floor: float | None = None
    R_M: float | None = None
    radii: list[float] = field(default_factory=list)
    widths: list[float] = field(default_factory=list)
    pending_radii: list[float] = field(default_factory=list)
    log_acquisition: list[float] = field(default_factory=list)
    n_observations: int = 0
    wall_time_s: float = 0.0
    gp: dict[str, Any] | None = None
    p_feasible: list[float] = field(default_factory=list)
    rule: str | None = None
    #: with simulated data: the multi-source model's fit (``rho``, model, both GPs)
    sources: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: Smallest noise variance given to an estimated cost, relative to the costs' spread (the GP's
#: noise-free level, :data:`~codesign_bo.bo.surrogate.NOISE_FREE_VARIANCE`): an estimate
#: without a variance, or with zero, is then as exact as a noise-free evaluation.
_YVAR_FLOOR = 1e-6

#: Noise-aware with a learned noise level: costs above ``median + OUTLIER_CAP * 1.4826 MAD``
#: are capped there before the GP is fitted (see :func:`capped_costs`).
OUTLIER_CAP = 5.0


def capped_costs(costs: Sequence[float]) -> list[float]:
    """Costs with the far-worse ones capped, for a GP that learns one noise level.

    A homoscedastic GP takes a window far worse than the rest (on the BAT, a trim pitch at
    which the turbine flies at a large zenith angle: J = 423 among windows of 18 to 23) for
    noise: on ``bat-lab`` it learned a noise of 67 and reported J = 6.2 +- 38 at the chosen
    setting, below every window flown.  Capping at ``median + OUTLIER_CAP * 1.4826 MAD`` (the
    MAD at least 0.1 % of the median's size) keeps such a window the worst seen without
    letting it set the noise; with fewer than 3 costs nothing is capped.

    >>> capped_costs([18.0, 19.0, 19.5, 20.0, 423.0])
    [18.0, 19.0, 19.5, 20.0, 23.2065]
    """
    c = [float(x) for x in costs]
    if len(c) < 3:
        return c
    med = float(np.median(c))
    mad = float(np.median([abs(x - med) for x in c]))
    scale = max(1.4826 * mad, 1e-3 * max(abs(med), 1e-12))
    cap = med + OUTLIER_CAP * scale
    return [min(x, cap) for x in c]


@dataclass(frozen=True)
class PosteriorBest:
    """The best design by the GP's posterior mean among the designs evaluated (noise-aware).

    ``cost`` is the posterior mean of J there (Eq. 10, with R = -J) and ``se`` its standard
    error (the posterior standard deviation of the latent J, Eq. 11, at least the standard
    error the mean of all the observations would have: ``noise_sd / sqrt(n)``, or with given
    variances ``1 / sqrt(sum 1 / var_i)``); ``noise_sd`` is the
    observation noise's standard deviation the GP learned (cost units; None when the noise is
    given per observation); ``id`` the evaluation's id.
    """

    design: dict[str, float]
    cost: float
    se: float
    id: int
    noise_sd: float | None = None


def _noise(model: Any, Yvar: Any, n: int) -> tuple[float | None, float]:
    """The observation noise's standard deviation a GP learned (cost units; None when it is
    given per observation, ``Yvar``) and the floor of a posterior best's standard error: the
    standard error the mean of all ``n`` noisy observations would have."""
    if Yvar is None:
        tf = getattr(model, "outcome_transform", None)
        scale = float(tf.stdvs.reshape(())) if tf is not None else 1.0
        noise_sd = math.sqrt(float(model.likelihood.noise.detach().reshape(-1)[0])) * scale
        return noise_sd, noise_sd / math.sqrt(n)
    return None, float(torch.rsqrt((1.0 / Yvar).sum()))


def _lowest_mean(
    complete: Sequence[Evaluation], mean: Any, var: Any, noise_sd: float | None, floor: float
) -> PosteriorBest:
    """The evaluation with the lowest posterior mean of J (highest of R = -J), ties to the
    first told."""
    mu = mean.reshape(-1).tolist()
    k = min(range(len(complete)), key=lambda i: (-mu[i], complete[i].id))
    return PosteriorBest(
        dict(complete[k].design),
        -float(mu[k]),
        # never surer than the mean of all the noisy observations would be: a GP whose
        # fitted output scale went to zero reports a posterior variance of about nothing
        max(math.sqrt(max(float(var.reshape(-1)[k]), 0.0)), floor),
        int(complete[k].id),
        noise_sd,
    )


def _remote_ask(
    state: Mapping[str, Any], n: int | None, pending: list[dict[str, float]]
) -> tuple[list[dict[str, float]], dict[str, Any]]:
    """Worker task of :meth:`BatchBayesianOptimizer.ask_on`."""
    opt = BatchBayesianOptimizer.from_state_dict(state)
    designs = opt.ask(n, pending)
    return designs, opt.batches[-1]


def _seed_for(seed: int, iteration: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(iteration)]).generate_state(1)[0])


class BatchBayesianOptimizer(OuterBooks):
    """Ask/tell batch Bayesian optimization with local penalization; minimizes a cost.

    Parameters
    ----------
    space:
        The design space (named parameters with bounds).
    batch_size:
        Designs per batch (the paper's ``n_b``); ``ask()`` returns this many after initialization.
    seed:
        Fixes every random choice: the same seed and the same results give the same batches.
    n_initial:
        Space-filling (scrambled Sobol) designs of the first call to ``ask()`` (Algorithm 2,
        line 2: two by default).
    kernel:
        ``"se"`` (squared exponential ARD, Eq. 7) or ``"matern52"``.
    noise_free:
        Declare evaluations exact: the GP noise is fixed tiny instead of learned.
    convergence:
        The stopping rule (Eq. 24 and budgets) used by :meth:`status`.
    num_restarts, raw_samples:
        Effort of the acquisition optimizer (``botorch.optim.optimize_acqf``).
    min_distance:
        Unit-cube distance under which a suggestion counts as a duplicate of an observed,
        failed or pending design; duplicates are never suggested.
    failures:
        What a failed evaluation (:meth:`tell_failed`) teaches the GP: ``"exclude"`` (default)
        leaves it out, so only the duplicate guard keeps the optimizer away from it;
        ``"worst"`` adds it with the worst cost observed so far (re-imputed at every fit), so
        expected improvement steers away from regions that fail, a common choice for
        crash constraints (unstable designs, slack tethers); ``"feasibility"`` keeps the cost
        GP on the successes and weights EI by the probability of success from a second GP
        fitted to success/failure labels (:mod:`codesign_bo.bo.feasibility`).
    batch_rule:
        How a batch is chosen after the initial designs (:mod:`codesign_bo.bo.batch`):
        ``"local-penalization"`` (the paper's Algorithm 3, default), ``"qlognei"`` (BoTorch's
        q log noisy expected improvement, greedy), ``"thompson"`` (Thompson sampling on a
        Sobol candidate set) or ``"random"`` (Sobol points; a baseline).
    noise_aware:
        Treat costs as noisy samples or estimates (default False: the paper's rule, best by
        the lowest observed cost).  The best design (:attr:`best`, :meth:`posterior_best`) is
        then the one with the lowest posterior mean among those evaluated, with that mean and
        its standard error; Eq. 24 (:meth:`status`) is applied to that estimate after each
        iteration.  Costs told with ``variances`` (estimates, as the outer loop's) enter the GP
        with those noise variances (heteroscedastic, ``SingleTaskGP(train_Yvar=...)``), and
        EI's incumbent and Eq. 22's ``R_M`` are then the largest posterior mean of R at the
        evaluated designs; raw samples (the inner loop's windows) make the GP learn one noise
        level, and the incumbent stays the best sample (lower regret, measured in
        ``benchmarks/noise_aware.py``).
    simulated:
        Evaluations of a cheap second source (a simulator), as ``{"design": ..., "cost": J}``
        rows; they are never this optimizer's evaluations (not in :attr:`history`, not in
        :attr:`best`, not in Eq. 24).  With them each batch is chosen on the rig's posterior of
        a multi-source model (:mod:`codesign_bo.bo.multisource`): the simulator surface
        corrected by a discrepancy GP fitted to the told costs (failed designs at the worst
        cost told, unless ``failures="exclude"``); the first batch, with nothing
        told, has ``n_initial`` designs, starts at the best simulated design and is penalized
        on the simulator surface (no space-filling designs).
    source_model:
        The multi-source model: ``"ar1"`` (default; ``rho`` fitted) or ``"prior-mean"``
        (the simulator surface as the prior mean, ``rho = 1``).
    best_on:
        With ``simulated`` rows and ``noise_aware``: the posterior the best design (and so
        Eq. 24 and :meth:`predict`) is taken on, ``"rig"`` (default: a GP of the told costs
        alone, as without a simulator) or ``"multi-source"`` (the model the batches are
        chosen on).  On ``bat-lab`` the multi-source best built more prototypes (more in 8 of
        26 seeds, fewer in 1) for no lower regret (lower in 5, higher in 7), and recommended
        designs that do not fly on the rig's truth in 3 against 1: the simulator's optimism
        next to the moved stability ridge (``docs/sim-informed.md``).
    lead:
        With ``simulated`` rows, once costs are told: a design each batch starts with (the
        others penalized around it) until it is taken, exactly as given (the co-design loop's
        simulator optimum once the rig agrees with the simulator,
        ``SimulatorSettings.trusted_optimum``).
    torch_threads:
        Intra-op threads torch (and NumPy's and SciPy's BLAS) may use while a batch is chosen.
        The GP systems here are tiny, so threads only add synchronization; on a loaded 2-core
        machine one thread made the inner loop ten times faster (``benchmarks/bo_synthetic.py`` measures the selection time).

    Examples
    --------
    >>> from codesign_bo import Space
    >>> opt = BatchBayesianOptimizer(Space({"x": (-2.0, 2.0, "m")}), batch_size=2, seed=0)
    >>> cost = lambda d: (d["x"] - 0.5) ** 2
    >>> first = opt.ask()                        # Algorithm 2, line 2: two Sobol designs
    >>> opt.tell(first, [cost(d) for d in first])
    >>> batch = opt.ask()                        # Algorithm 3: a penalized batch of two
    >>> record = opt.batches[-1]                 # why these points: L, R_M and the radii
    >>> record["kind"], len(record["radii"]), record["L"] > 0
    ('penalized', 2, True)
    >>> opt.tell(batch, [cost(d) for d in batch])
    >>> design, value = opt.best                 # lowest cost so far
    >>> value == min(cost(d) for d in first + batch)
    True
    >>> rebuilt = BatchBayesianOptimizer.from_state_dict(opt.state_dict())
    >>> rebuilt.ask() == opt.ask()               # a stored optimizer continues exactly
    True
    >>> opt.tell([{"x": 3.0}], [1.0])            # a design outside the bounds: refused
    Traceback (most recent call last):
    ...
    codesign_bo.errors.ParameterError: x: value 3.0 is above the upper bound 2.0
    """

    _batch_record = BatchDiagnostics
    _default_kind = "penalized"

    def __init__(
        self,
        space: Space,
        batch_size: int = 1,
        *,
        seed: int = 0,
        n_initial: int = 2,
        kernel: Kernel = "se",
        noise_free: bool = False,
        convergence: ConvergenceRule | None = None,
        num_restarts: int = 6,
        raw_samples: int = 256,
        min_distance: float = 1e-6,
        failures: str = "exclude",
        torch_threads: int = 1,
        batch_rule: str = "local-penalization",
        noise_aware: bool = False,
        simulated: Sequence[Mapping[str, Any]] | None = None,
        source_model: str = "ar1",
        best_on: str = "rig",
        lead: Mapping[str, float] | None = None,
    ) -> None:
        if not isinstance(space, Space):
            raise InvalidInputError("space", f"expected a Space, got {type(space).__name__}")
        for name, value, lo, hi in (
            ("batch_size", batch_size, 1, MAX_BATCH_SIZE),
            ("n_initial", n_initial, 1, MAX_BATCH_SIZE),
            ("num_restarts", num_restarts, 1, 1000),
            ("raw_samples", raw_samples, 1, 100_000),
            ("torch_threads", torch_threads, 1, 1024),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo:
                raise InvalidInputError(name, f"must be an integer >= {lo}, got {value!r}")
            if value > hi:
                raise InvalidInputError(name, f"{value} is more than the limit of {hi}")
        if convergence is not None and not isinstance(convergence, ConvergenceRule):
            raise InvalidInputError(
                "convergence", f"expected a ConvergenceRule, got {type(convergence).__name__}"
            )
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise InvalidInputError("seed", f"must be a non-negative integer, got {seed!r}")
        if kernel not in ("se", "matern52"):
            raise InvalidInputError("kernel", f"must be 'se' or 'matern52', got {kernel!r}")
        if failures not in FAILURE_POLICIES:
            raise InvalidInputError(
                "failures", f"must be one of {FAILURE_POLICIES}, got {failures!r}"
            )
        if batch_rule not in BATCH_RULE_NAMES:
            raise InvalidInputError(
                "batch_rule", f"must be one of {BATCH_RULE_NAMES}, got {batch_rule!r}"
            )
        if not isinstance(noise_aware, bool | np.bool_):
            raise InvalidInputError("noise_aware", f"must be True or False, got {noise_aware!r}")
        if not (min_distance >= 0 and math.isfinite(min_distance)):
            raise InvalidInputError(
                "min_distance", f"must be a non-negative number, got {min_distance!r}"
            )
        self.space = space
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.n_initial = int(n_initial)
        self.kernel = kernel
        self.noise_free = bool(noise_free)
        self.convergence = convergence if convergence is not None else ConvergenceRule()
        self.num_restarts = int(num_restarts)
        self.raw_samples = int(raw_samples)
        self.min_distance = float(min_distance)
        self.failures = failures
        self.torch_threads = int(torch_threads)
        self.batch_rule = batch_rule
        self.noise_aware = bool(noise_aware)
        if source_model not in SOURCE_MODEL_NAMES:
            raise InvalidInputError(
                "source_model",
                f"must be one of {', '.join(SOURCE_MODEL_NAMES)}, got {source_model!r}",
            )
        self.source_model = source_model
        if best_on not in BEST_ON:
            raise InvalidInputError(
                "best_on", f"must be one of {', '.join(BEST_ON)}, got {best_on!r}"
            )
        self.best_on = best_on
        self.simulated = self._check_simulated(simulated)
        self.lead = None if lead is None else self.space.validate(lead, field="lead")
        self._exact_first: dict[str, float] | None = None
        self._evals: list[Evaluation] = []
        self._batches: list[BatchDiagnostics] = []
        self.model_ = None
        self._fits: dict[Any, Any] = {}  # noise-aware GP fits by their data (not state)
        self._best: dict[Any, PosteriorBest] = {}  # and the posterior best of each

    def _check_simulated(
        self, simulated: Sequence[Mapping[str, Any]] | None
    ) -> list[dict[str, Any]]:
        """The simulated rows, validated: each a design in the space and a finite cost."""
        out = []
        for i, row in enumerate(simulated or []):
            if not isinstance(row, Mapping) or "design" not in row or "cost" not in row:
                raise InvalidInputError(
                    f"simulated[{i}]", f"expected a mapping with design and cost, got {row!r}"
                )
            design = self.space.validate(row["design"], field=f"simulated[{i}].design")
            cost = row["cost"]
            if (
                isinstance(cost, bool)
                or not isinstance(cost, int | float)
                or not math.isfinite(cost)
            ):
                raise InvalidInputError(
                    f"simulated[{i}].cost", f"must be a finite number, got {cost!r}"
                )
            out.append({"design": design, "cost": float(cost)})
        return out

    def status(self) -> StopStatus:
        """Apply the convergence rule (Eq. 24) and the budgets to the finished iterations.

        Eq. 24 compares R(p_i) over the last n + 1 iterations that measured something: an
        iteration whose evaluations all failed carries no value of R, so it is neither
        evidence of convergence nor a break in it (the iteration budget still counts it).
        """
        n_eval = sum(e.told for e in self._evals)
        finished = self._finished_iterations()
        seq: list[float] = []
        se = None
        if self.noise_aware:
            # Eq. 24 reads the last n + 1 estimates (and how many there are): only those are
            # computed (each is a GP fit, and with best_on="multi-source" every new simulated
            # flight changes the data of all of them)
            groups = self._measured_iterations()
            tail = groups[-(self.convergence.n + 1) :]
            estimates = [self._estimate(evs[0].iteration) for evs in tail]
            seq = [math.nan] * (len(groups) - len(tail)) + [pb.cost for pb in estimates]
            se = estimates[-1].se if estimates else None
        else:
            for costs in finished:
                if costs:
                    seq.append(min([*seq[-1:], *costs]))
        status = self.convergence.check(seq, n_evaluations=n_eval, standard_error=se)
        budget = self.convergence.max_iterations
        if not status.stop and budget is not None and len(finished) >= budget:
            return StopStatus(True, False, f"iteration budget of {budget} reached")
        return status

    def _check_ask(
        self, n: int | None, pending: Sequence[Mapping[str, float]] | None
    ) -> list[dict[str, float]]:
        """Validate ``ask``'s arguments; returns the extra pending designs, validated."""
        if n is not None and (isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1):
            raise InvalidInputError("n", f"must be None or an integer >= 1, got {n!r}")
        return [self.space.validate(p, field="pending") for p in (pending or [])]

    # ------------------------------------------------------------------ ask
    def ask(
        self, n: int | None = None, pending: Sequence[Mapping[str, float]] | None = None
    ) -> list[dict[str, float]]:
        """Return the next batch of ``n`` designs (default ``batch_size``).

        The first call, while nothing has been told, returns the ``n_initial`` space-filling
        designs (unless ``n`` is given).  Later calls fit the GP to the completed evaluations
        and build the batch greedily by local penalization; designs asked earlier and not yet
        told, plus any extra ``pending`` designs given here (for instance being evaluated
        elsewhere), are penalization centers.  Asked designs stay pending until told.
        """
        extra = self._check_ask(n, pending)
        # torch's random state and thread setting are process-wide: optimizers asked from
        # several threads (one study per thread) take turns, so each batch depends only on
        # its own optimizer's history.
        with _ASK_LOCK, warnings.catch_warnings():
            # GPyTorch rounds tiny negative posterior variances (round-off at the data) up to
            # 1e-10 and says so; harmless here, and it would flood a campaign's console.
            warnings.filterwarnings("ignore", message="Negative variance values detected")
            # the same for the jitter linear_operator adds to a near-singular joint posterior
            # covariance (qLogNEI's and Thompson sampling's samples at nearby points)
            warnings.filterwarnings("ignore", message="A not p.d., added jitter")
            threads = torch.get_num_threads()
            torch.set_num_threads(self.torch_threads)
            try:
                # SciPy's L-BFGS-B and LAPACK calls go through OpenBLAS, whose idle threads
                # spin: on a loaded machine they made each tiny BLAS call milliseconds long
                with _lik.blas_threads(self.torch_threads):
                    return self._ask(n, extra)
            finally:
                torch.set_num_threads(threads)

    def _ask(self, n: int | None, extra: list[dict[str, float]]) -> list[dict[str, float]]:
        t0 = time.perf_counter()
        self._exact_first = None
        iteration = self.iteration
        seed = _seed_for(self.seed, iteration)
        complete = [e for e in self._evals if e.state == EvaluationState.COMPLETE]
        if self.simulated and (complete or not self._evals):
            n = (self.batch_size if complete else self.n_initial) if n is None else int(n)
            X_new, record = self._multisource_batch(int(n), complete, extra, seed, iteration)
            kind = record.kind
        elif not complete:
            if n is None:
                n = self.n_initial if not self._evals else self.batch_size
            kind = "initial" if not self._evals else "space-filling"
            X_new = self._space_filling(int(n), extra)
            record = BatchDiagnostics(iteration, kind, [])
        else:
            n = self.batch_size if n is None else int(n)
            kind = "penalized"
            X_new, record = self._chosen_batch(int(n), complete, extra, seed, iteration)
            kind = record.kind
        designs = [self.space.from_unit(x.numpy()) for x in X_new]
        if self._exact_first is not None:
            designs[0] = dict(self._exact_first)  # the given design itself, not rounded
        record.designs = [dict(d) for d in designs]
        record.wall_time_s = time.perf_counter() - t0
        record.n_observations = len(complete)
        self._batches.append(record)
        for k, d in enumerate(designs):
            self._evals.append(Evaluation(len(self._evals), iteration, k, dict(d), kind))
        return [dict(d) for d in designs]

    def ask_on(
        self,
        executor: Any,
        n: int | None = None,
        pending: Sequence[Mapping[str, float]] | None = None,
    ) -> list[dict[str, float]]:
        """:meth:`ask`, computed on ``executor`` (a ``concurrent.futures.Executor``).

        A worker rebuilds this optimizer from :meth:`state_dict` (exactly: same history, same
        fitted-hyperparameter warm starts, same seeds) and chooses the batch; the batch and its
        diagnostics are then adopted here, so the result is identical to ``ask(n, pending)``.
        This keeps the fitting off the calling process, so several optimizers (or a user's
        own loop) can share a pool or a cluster.
        """
        extra = self._check_ask(n, pending)
        designs, record = executor.submit(_remote_ask, self.state_dict(), n, extra).result()
        return self._adopt(designs, record)

    def _unit(self, designs: Sequence[Mapping[str, float]]) -> torch.Tensor:
        if not designs:
            return torch.zeros(0, self.space.dim, dtype=torch.float64)
        return torch.tensor(self.space.to_unit(list(designs)), dtype=torch.float64).reshape(
            -1, self.space.dim
        )

    def _taken(self, extra: Sequence[Mapping[str, float]]) -> torch.Tensor:
        """Every design a suggestion must not duplicate: observed, failed, pending, extra pending."""
        return torch.cat([self._unit([e.design for e in self._evals]), self._unit(extra)])

    def _space_filling(self, n: int, extra: Sequence[Mapping[str, float]]) -> torch.Tensor:
        n_before = sum(e.kind in ("initial", "space-filling") for e in self._evals)
        return _batch.space_filling(
            self.space.dim,
            n,
            self.seed,
            skip=n_before,
            taken=self._taken(extra),
            min_distance=self.min_distance,
        )

    def _training_data(
        self,
        complete: Sequence[Evaluation],
        failed: Sequence[Evaluation],
        impute_failed: bool = False,
    ):
        """The GP's inputs, rewards (Eq. 4) and, noise-aware with estimated costs, their
        noise variances (``None``: the GP learns the noise); failed designs at the worst cost
        with ``failures="worst"`` or ``impute_failed``."""
        costs = [float(e.cost) for e in complete]  # type: ignore[arg-type]
        designs = [e.design for e in complete]
        if self.failures == "worst" or impute_failed:
            designs += [e.design for e in failed]
            costs += [max(costs)] * len(failed)
        given_noise = self.noise_aware and any(e.variance is not None for e in complete)
        if self.noise_aware and not given_noise:  # one learned noise level: cap the far-worse
            costs = capped_costs(costs)
        X = self._unit(designs)
        R = -torch.tensor(costs, dtype=torch.float64)  # Eq. 4
        Yvar = None
        if given_noise:
            # an estimate without a usable variance (a flight too short to estimate its own
            # noise) gets the median variance of the others, not that of an exact value
            known = [float(e.variance) for e in complete if e.variance is not None]
            pooled = float(np.median(known)) if known else 0.0
            given = [pooled if e.variance is None else float(e.variance) for e in complete]
            given += [pooled] * (len(costs) - len(complete))
            spread = float(R.var()) if len(costs) > 1 else 0.0
            floor = _YVAR_FLOOR * (spread if spread > 0 else 1.0)
            Yvar = torch.tensor(given, dtype=torch.float64).clamp_min(floor)
        return X, R, Yvar

    def _noise_aware_fit(self, complete, failed, prev):
        """The GP of a noise-aware optimizer on these evaluations, warm-started from ``prev``
        (deterministic in them; kept, since Eq. 24, :attr:`best` and the next batch all ask
        for the same fit)."""
        X, R, Yvar = self._training_data(complete, failed)
        key = (
            X.numpy().tobytes(),
            R.numpy().tobytes(),
            None if Yvar is None else Yvar.numpy().tobytes(),
            repr(prev),
        )
        if key not in self._fits:
            self._best.pop(key, None)
            with torch.random.fork_rng():
                torch.manual_seed(self.seed)
                model, gp_info = _batch.fit_surrogate(
                    X, R, kernel=self.kernel, noise_free=self.noise_free, previous=prev, Yvar=Yvar
                )
            if len(self._fits) > 64:
                self._fits.pop(next(iter(self._fits)))
            self._fits[key] = (model, gp_info)
        return X, R, *self._fits[key], key

    def _posterior_at(self, model, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and variance of R (Eq. 10, 11) at unit-cube points ``X``."""
        if _sur.GPPredictor.supports(model):
            return _sur.GPPredictor(model)(X)
        with torch.no_grad():
            post = model.posterior(X)
        return post.mean.reshape(-1), post.variance.reshape(-1)

    def _estimate(self, upto: int | None = None) -> PosteriorBest:
        """:meth:`posterior_best` on the evaluations of iterations ``<= upto`` (all: None),
        with the GP the next batch after them is chosen with."""
        evals = [e for e in self._evals if upto is None or e.iteration <= upto]
        complete = [e for e in evals if e.state == EvaluationState.COMPLETE]
        if not complete:
            raise StateError("no cost has been told yet, so there is no best design")
        failed = [e for e in evals if e.state == EvaluationState.FAILED]
        if self.simulated and self.best_on == "multi-source":
            return self._multisource_estimate(complete, failed, upto)
        batches = self._batches if upto is None else self._batches[: upto + 1]
        prev = next((b.gp for b in reversed(batches) if b.gp), None)
        with _ASK_LOCK, _lik.blas_threads(self.torch_threads):
            X, _R, model, _info, key = self._noise_aware_fit(complete, failed, prev)
            if key in self._best:
                return self._best[key]
            mean, var = self._posterior_at(model, X[: len(complete)])
            Yvar = self._training_data(complete, failed)[2] if _given_noise(model) else None
            self._best[key] = _lowest_mean(complete, mean, var, *_noise(model, Yvar, len(_R)))
        return self._best[key]

    def _multisource_fit(self, complete, failed, seed: int):
        """The multi-source model on the simulated rows and these rig evaluations (the one
        the batch after them is chosen on; kept per data set by ``fit_multisource``)."""
        Xs = self._unit([r["design"] for r in self.simulated])
        Rs = -torch.tensor([r["cost"] for r in self.simulated], dtype=torch.float64)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            if complete:
                # a prototype that did not fly: the rig at its worst there, also under the
                # feasibility weight (else the simulator's optimism there is never corrected)
                X, R, Yvar = self._training_data(
                    complete, failed, impute_failed=self.failures != "exclude"
                )
            else:
                X, R, Yvar = Xs[:0], Rs[:0], None
            model = _ms.fit_multisource(
                Xs,
                Rs,
                X,
                R,
                model=self.source_model,
                kernel=self.kernel,
                noise_free=self.noise_free,
                Yvar=Yvar,
            )
        return Xs, Rs, X, R, Yvar, model

    def _multisource_estimate(self, complete, failed, upto: int | None) -> PosteriorBest:
        """The posterior best with a simulator: the built design with the lowest mean of the
        multi-source model's rig posterior (``rho mu_sim + delta``), its standard deviation
        there (at least the rig observations' own floor, as without a simulator)."""
        it = self.iteration if upto is None else upto + 1
        with _ASK_LOCK, _lik.blas_threads(self.torch_threads):
            Xs, Rs, X, R, Yvar, model = self._multisource_fit(
                complete, failed, _seed_for(self.seed, it)
            )
            key = ("multi-source", *(t.numpy().tobytes() for t in (Xs, Rs, X, R)))
            if key in self._best:
                return self._best[key]
            with torch.no_grad():
                mean, var = model.marginals(X[: len(complete)])
            noise = _noise(model.delta, Yvar, len(R))  # the rig's noise: the discrepancy GP's
            self._best[key] = _lowest_mean(complete, mean, var, *noise)
        return self._best[key]

    def posterior_best(self) -> PosteriorBest:
        """The evaluated design with the lowest posterior mean of J, that mean, its standard
        error and the learned noise level (the noise-aware best; see ``noise_aware``).  With
        ``simulated`` rows and ``best_on="multi-source"`` the posterior is the multi-source
        model's rig posterior, the one the batches are chosen on.

        Available whether or not the optimizer is noise-aware (it then fits the GP for it).

        >>> from codesign_bo import Space
        >>> opt = BatchBayesianOptimizer(Space({"x": (0.0, 1.0)}), seed=0, noise_aware=True)
        >>> xs = [0.1, 0.3, 0.5, 0.7, 0.9]
        >>> opt.tell([{"x": x} for x in xs], [(x - 0.5) ** 2 for x in xs], allow_unasked=True)
        >>> best = opt.posterior_best()
        >>> best.design, abs(best.cost) < 0.01, best.se < 0.05
        ({'x': 0.5}, True, True)
        """
        return self._estimate(None)

    def predict(self, designs: Sequence[Mapping[str, float]]) -> tuple[list[float], list[float]]:
        """Posterior mean of J and its standard deviation at ``designs``, from the GP on every
        completed evaluation (the one :meth:`posterior_best` uses: with ``simulated`` rows and
        ``best_on="multi-source"``, the multi-source model's rig posterior)."""
        valid = [self.space.validate(d, field=f"designs[{i}]") for i, d in enumerate(designs)]
        complete = [e for e in self._evals if e.state == EvaluationState.COMPLETE]
        if not complete:
            raise StateError("no cost has been told yet, so there is no posterior")
        failed = [e for e in self._evals if e.state == EvaluationState.FAILED]
        prev = next((b.gp for b in reversed(self._batches) if b.gp), None)
        with _ASK_LOCK, _lik.blas_threads(self.torch_threads):
            if self.simulated and self.best_on == "multi-source":
                seed = _seed_for(self.seed, self.iteration)
                model = self._multisource_fit(complete, failed, seed)[-1]
                with torch.no_grad():
                    mean, var = model.marginals(self._unit(valid))
            else:
                _X, _R, model, _info, _key = self._noise_aware_fit(complete, failed, prev)
                mean, var = self._posterior_at(model, self._unit(valid))
        return [-float(m) for m in mean], [math.sqrt(max(float(v), 0.0)) for v in var]

    @property
    def best(self) -> tuple[dict[str, float], float]:
        """The best design and its cost: the lowest cost observed, or noise-aware the lowest
        posterior mean among the evaluated designs (:meth:`posterior_best`)."""
        if not self.noise_aware:
            return super().best
        pb = self.posterior_best()
        return pb.design, pb.cost

    def best_per_iteration(self) -> list[float]:
        """Best cost up to each finished iteration (the sequence Eq. 24 is applied to);
        noise-aware, the posterior best's cost with the data up to each finished iteration."""
        if not self.noise_aware:
            return super().best_per_iteration()
        return [pb.cost for pb in self._estimates_per_iteration()]

    def _measured_iterations(self) -> list[list[Evaluation]]:
        """The evaluations of each finished iteration with a result."""
        return [
            evs
            for evs in self._finished_evaluations()
            if any(e.state == EvaluationState.COMPLETE for e in evs)
        ]

    def _estimates_per_iteration(self) -> list[PosteriorBest]:
        """The posterior best with the data up to each finished iteration with a result."""
        return [self._estimate(evs[0].iteration) for evs in self._measured_iterations()]

    def _multisource_batch(self, n, complete, extra, seed, iteration):
        """A batch chosen on the rig's posterior of the multi-source model (``simulated``).

        Local penalization (or the batch rule) on ``rho mu_sim + delta``; with nothing told
        yet the first point is the best simulated design and the others are penalized around
        it on the simulator surface (kind ``"simulated"``).
        """
        failed = [e for e in self._evals if e.state == EvaluationState.FAILED]
        gp_info = None
        if self.noise_aware and complete and self.best_on == "rig":
            # the rig-only GP that Eq. 24 and the posterior best then use, fitted here so
            # that their later fits start from it
            prev = next((b.gp for b in reversed(self._batches) if b.gp), None)
            gp_info = self._noise_aware_fit(complete, failed, prev)[3]
        Xs, Rs, X, R, Yvar, model = self._multisource_fit(complete, failed, seed)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.model_ = model
            if not complete:
                M = float(Rs.max())
            elif Yvar is not None:
                M = float(model.marginals(X[: len(complete)])[0].max())
            else:
                M = _pen.estimate_max(R)  # Eq. 22
            base = _acq.log_expected_improvement(model, best_f=M)  # Eq. 14 (log form)
            # the rig's own successes and failures
            base, feas_model = self._feasibility_weighted(base, bool(failed))
            pend = torch.cat(
                [self._unit([e.design for e in self._evals if not e.told]), self._unit(extra)]
            )
            taken = self._taken(extra)
            first: list[torch.Tensor] = []
            if not complete:  # the best simulated design leads
                i0 = int(Rs.argmax())
                x0, lead = Xs[i0], self.simulated[i0]["design"]
            elif self.lead is not None:  # the given design leads, until it is taken
                x0, lead = self._unit([self.lead])[0], self.lead
            else:
                x0 = lead = None
            if x0 is not None and n > 0 and _batch.is_new(x0, taken, self.min_distance):
                first = [x0]
                self._exact_first = dict(lead)
                pend = torch.cat([pend, x0[None]])
                taken = torch.cat([taken, x0[None]])
            kind = "penalized" if complete else "simulated"
            diagnostics: dict[str, Any] = {"log_acquisition": []}
            X_new = torch.stack(first) if first else torch.zeros(0, self.space.dim)
            if n > len(first):
                problem = _batch.BatchProblem(
                    model,
                    X if complete else Xs,
                    R if complete else Rs,
                    base,
                    pending=pend,
                    taken=taken,
                    best_f=M,
                    feasibility=feas_model,
                    num_restarts=self.num_restarts,
                    raw_samples=self.raw_samples,
                    min_distance=self.min_distance,
                )
                choice = _batch.choose_batch(self.batch_rule, problem, n - len(first), seed)
                X_new = torch.cat([X_new.to(torch.float64), choice.X])
                diagnostics = dict(choice.diagnostics)
                diagnostics["log_acquisition"] = [math.nan] * len(first) + list(
                    diagnostics.get("log_acquisition", [])
                )
            else:
                diagnostics["log_acquisition"] = [math.nan] * len(first)
            record = BatchDiagnostics(
                iteration,
                kind,
                [],
                R_M=M,
                gp=gp_info,
                rule=self.batch_rule,
                sources={**model.info, "rho": model.rho},
                **diagnostics,
            )
            if feas_model is not None:
                record.p_feasible = _feas.feasibility_probability(feas_model, X_new).tolist()
        return list(X_new), record

    def _chosen_batch(self, n, complete, extra, seed, iteration):
        """Fit the GP and let the batch rule choose ``n`` points (:mod:`.batch`)."""
        kind = "penalized" if self.batch_rule == "local-penalization" else self.batch_rule
        failed_evals = [e for e in self._evals if e.state == EvaluationState.FAILED]
        prev = next((b.gp for b in reversed(self._batches) if b.gp), None)
        if self.noise_aware:
            X, R, model, gp_info, _key = self._noise_aware_fit(complete, failed_evals, prev)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            if not self.noise_aware:
                X, R, _ = self._training_data(complete, failed_evals)
                model, gp_info = _batch.fit_surrogate(
                    X, R, kernel=self.kernel, noise_free=self.noise_free, previous=prev
                )
                M = _pen.estimate_max(R)  # Eq. 22
            elif _given_noise(model):
                # estimates with their variances (the outer loop): Eq. 22 and EI's incumbent
                # on the posterior mean at the evaluated designs
                M = float(self._posterior_at(model, X[: len(complete)])[0].max())
            else:
                # raw samples, noise learned (the inner loop): the best sample, as the paper;
                # on the noisy 1-D window cost of benchmarks/noise_aware.py it gave lower
                # regret than the posterior mean's maximum in 10 of 11 seeds (1 tie)
                M = _pen.estimate_max(R)  # Eq. 22
            self.model_ = model
            base = _acq.log_expected_improvement(model, best_f=M)  # Eq. 14 (log form)
            any_failed = any(e.state == EvaluationState.FAILED for e in self._evals)
            base, feas_model = self._feasibility_weighted(base, any_failed)
            pend = torch.cat(
                [
                    self._unit([e.design for e in self._evals if not e.told]),
                    self._unit(extra),
                ]
            )
            problem = _batch.BatchProblem(
                model,
                X,
                R,
                base,
                pending=pend,
                taken=self._taken(extra),
                best_f=M,
                feasibility=feas_model,
                num_restarts=self.num_restarts,
                raw_samples=self.raw_samples,
                min_distance=self.min_distance,
            )
            choice = _batch.choose_batch(self.batch_rule, problem, n, seed)
            record = BatchDiagnostics(
                iteration, kind, [], R_M=M, gp=gp_info, rule=self.batch_rule, **choice.diagnostics
            )
            if feas_model is not None:
                record.p_feasible = _feas.feasibility_probability(feas_model, choice.X).tolist()
        return list(choice.X), record

    def _feasibility_weighted(self, base: Any, any_failed: bool) -> tuple[Any, Any]:
        """EI weighted by a GP classifier of success (``failures="feasibility"``, once a
        design failed): the acquisition and the classifier (None: EI as it is)."""
        if self.failures != "feasibility" or not any_failed:
            return base, None
        tried = [e for e in self._evals if e.told]
        feas_model = _feas.fit_feasibility(
            self._unit([e.design for e in tried]),
            torch.tensor([e.state == EvaluationState.COMPLETE for e in tried]),
            kernel=self.kernel,
        )
        return _feas.FeasibilityWeighted(base, feas_model), feas_model

    # ------------------------------------------------------------------ persistence
    def settings(self) -> dict[str, Any]:
        """The keyword arguments that rebuild this optimizer (besides space and convergence)."""
        return {
            "batch_size": self.batch_size,
            "seed": self.seed,
            "n_initial": self.n_initial,
            "kernel": self.kernel,
            "noise_free": self.noise_free,
            "num_restarts": self.num_restarts,
            "raw_samples": self.raw_samples,
            "min_distance": self.min_distance,
            "failures": self.failures,
            "torch_threads": self.torch_threads,
            "batch_rule": self.batch_rule,
            # only when on, so states stored before it rebuild (and compare) as they were
            **({"noise_aware": True} if self.noise_aware else {}),
            **(
                {"simulated": [dict(r) for r in self.simulated], "source_model": self.source_model}
                if self.simulated
                else {}
            ),
            **({"best_on": self.best_on} if self.best_on != BEST_ON[0] else {}),
            **({"lead": dict(self.lead)} if self.lead is not None else {}),
        }
