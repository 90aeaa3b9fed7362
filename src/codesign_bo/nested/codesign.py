"""Nested co-design: the outer batch loop over plant designs (paper Algorithm 1, Fig. 2).

Each outer iteration asks the batch optimizer (local penalization, Algorithm 3) for a batch of
plant designs ``p_p``; for each, one session of the plant is started and the inner loop
(:class:`~codesign_bo.nested.inner.OnlineTuner`) tunes the control parameters online, giving
``p_c*(p_p)`` and ``J(p_c*(p_p), p_p)``; the outer optimizer is told those costs, and the loop
stops by the convergence rule of Eq. 24 (or a budget).

Batch elements run in parallel through a :class:`concurrent.futures.Executor`
(:func:`~codesign_bo.execution.make_executor`).  Every evaluation is written to the store
when asked (pending) and when finished (complete or failed, with its window trace), so a run
interrupted at any point resumes with ``resume=True`` without losing or repeating a finished
evaluation.  A failed evaluation (unstable design, slack tether, non-finite state, or an
exception in the plant) is recorded with its reason and, by default, excluded from the GP.

What defines the run is one :class:`~codesign_bo.settings.CoDesignSettings`; the store, the
run's lock and the executor are opened and released by
:func:`~codesign_bo.nested.lifecycle.run_resources`; this module is the loop.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from collections.abc import Callable, Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from ..bo.stopping import ConvergenceRule
from ..errors import InvalidInputError
from ..journal import Journal
from ..settings import CoDesignSettings
from ..space import Space
from ..store import Store
from ..store.records import EvaluationRecord, Window
from ..vocabulary import EvaluationState
from .inner import inner_tuner
from .lifecycle import check_stored_run, plant_settings, run_resources
from .protocols import InnerTuner, OuterOptimizer, Plant
from .simulation import SimulatorBooks, check_simulator, rig_convergence
from .strategies import Strategy, get_strategy
from .windows import WindowSchedule

__all__ = ["CoDesignResult", "NestedCoDesign", "evaluate_design", "inner_tuner", "plant_settings"]

#: The settings' field names (a NestedCoDesign reads them through its ``settings``).
_SETTINGS = tuple(f.name for f in fields(CoDesignSettings))


def evaluate_design(
    plant: Plant, plant_design: Mapping[str, float], tuner: InnerTuner
) -> dict[str, Any]:
    """Worker task: one inner loop for one plant design; returns plain data, never raises.

    Runs in a worker process; the plant builds (or reuses) its compiled model there.
    """
    t0 = time.perf_counter()
    try:
        session = plant.start(dict(plant_design))
        res = tuner.run(session, restart=lambda: plant.start(dict(plant_design)))
        out = res.to_dict()
    except Exception as exc:  # a plant's bug or a bad design must not crash the run
        out = {
            "success": False,
            "message": f"{type(exc).__name__}: {exc}",
            "best_control": None,
            "best_cost": None,
            "converged": False,
            "stop_reason": "exception",
            "windows": [],
            "series": {},
            "traceback": traceback.format_exc(limit=5),
        }
    out["wall_time_s"] = time.perf_counter() - t0
    out["worker_pid"] = os.getpid()
    return out


#: The stop reason of a run whose prototype at the simulator's optimum flew as the simulator
#: says (``SimulatorSettings.trusted_optimum``): it is then the recommendation.
OPTIMUM_FLOWN = "the simulator's optimum flew on the rig as the simulator says"


@dataclass
class CoDesignResult:
    """Outcome of a nested co-design run (also what ``summary.json`` reports per batch size)."""

    run_name: str
    batch_size: int
    iterations: int
    evaluations: int
    failures: int
    best_design: dict[str, float] | None
    best_control: dict[str, float] | None
    best_cost: float | None
    converged: bool
    stop_reason: str
    best_per_iteration: list[float]
    history: list[dict[str, Any]] = field(default_factory=list)
    wall_time_s: dict[str, float] = field(default_factory=dict)
    #: noise-aware: the standard error of ``best_cost`` (the outer GP's posterior mean there)
    best_cost_se: float | None = None
    #: with a simulator: the simulated evaluations (``designs``: before the first prototype,
    #: ``flights``: one per prototype, ``wall_time_s``: their compute time) and the rig's
    #: windows per flight (``windows_per_flight``)
    simulations: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for k in ("best_cost_se", "simulations"):  # a plain run's summary stays as it was
            if out[k] is None:
                del out[k]
        return out

    def to_pandas(self) -> Any:
        """One row per evaluation of :attr:`history`: ids, one column per plant parameter,
        state, cost, one ``best_<name>`` column per control parameter, failure reason
        (:func:`codesign_bo.tables.evaluation_frame`).

        >>> r = CoDesignResult("toy", 2, 1, 2, 1, {"a": 0.3}, {"u": 0.5}, 0.1, False,
        ...     "not converged", [0.1], history=[
        ...         {"id": 1, "iteration": 0, "index": 0, "design": {"a": 0.3},
        ...          "state": "complete", "cost": 0.1, "control_best": {"u": 0.5},
        ...          "failure_reason": None},
        ...         {"id": 2, "iteration": 0, "index": 1, "design": {"a": 0.9},
        ...          "state": "failed", "cost": None, "control_best": None,
        ...          "failure_reason": "unstable"}])
        >>> r.to_pandas()[["id", "a", "state", "cost", "best_u"]]
           id    a     state  cost  best_u
        0   1  0.3  complete   0.1     0.5
        1   2  0.9    failed   NaN     NaN
        """
        from ..tables import evaluation_frame

        return evaluation_frame(self.history)

    def plot(self, ax: Any = None) -> Any:
        """Each evaluation's cost per outer iteration, the best so far, failed designs as
        crosses along the top (:func:`codesign_bo.figures.plot_costs`); returns the axes.
        The full Fig. 6 of several runs is :func:`codesign_bo.figures.fig6_convergence`.

        >>> r = CoDesignResult("toy", 1, 2, 2, 0, {"a": 0.3}, {"u": 0.5}, 0.1, False,
        ...     "not converged", [0.4, 0.1], history=[
        ...         {"id": i + 1, "iteration": i, "index": 0, "design": {"a": a},
        ...          "state": "complete", "cost": j, "control_best": {"u": 0.5},
        ...          "failure_reason": None} for i, (a, j) in enumerate([(0.9, 0.4), (0.3, 0.1)])])
        >>> [line.get_label() for line in r.plot().lines]
        ['complete', 'best so far']
        """
        from ..figures import plot_costs

        return plot_costs(self.history, ax, title=f"{self.run_name} (batch size {self.batch_size})")


@dataclass
class Callbacks:
    """Optional progress hooks (the CLI draws its progress bars from these)."""

    on_batch: Callable[[int, list[dict[str, float]]], None] | None = None
    on_evaluation: Callable[[EvaluationRecord, dict[str, Any]], None] | None = None
    on_iteration: Callable[[int, float | None], None] | None = None


class NestedCoDesign:
    """Algorithm 1: outer batch BO over plant designs, inner online BO over control settings.

    On the toy plant (optimum a = 0.3, b = 0.6, u = 0.53, cost 0), two designs per batch:

    >>> from codesign_bo import ConvergenceRule, NestedCoDesign, WindowSchedule
    >>> from codesign_bo.plants.toy import FirstOrderToyPlant
    >>> codesign = NestedCoDesign(
    ...     FirstOrderToyPlant(),
    ...     batch_size=2,
    ...     schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=100.0),
    ...     executor="serial",
    ...     convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=3),
    ...     seed=0,
    ... )
    >>> result = codesign.run()
    >>> result.iterations, result.evaluations, result.failures
    (3, 6, 0)
    >>> result.best_cost < result.best_per_iteration[0]
    True

    The same run from one settings object (the keyword arguments above are a convenience
    that builds it: each one given replaces that setting of ``settings``, or of the defaults):

    >>> from codesign_bo.settings import CoDesignSettings
    >>> settings = CoDesignSettings(
    ...     batch_size=2,
    ...     schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=100.0),
    ...     convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=3),
    ... )
    >>> again = NestedCoDesign(FirstOrderToyPlant(), settings=settings, executor="serial")
    >>> again.run().best_per_iteration == result.best_per_iteration
    True

    Parameters
    ----------
    plant:
        Anything implementing :class:`~codesign_bo.nested.protocols.Plant` (picklable).
    plant_space, control_space:
        Default to the plant's own ``plant_space`` and ``control_space``.
    settings:
        What defines the run (:class:`~codesign_bo.settings.CoDesignSettings`: batch size,
        initial designs, seed, convergence rules, windows, failures, restarts, economics);
        default its defaults.  The keywords ``batch_size``, ``schedule``, ``seed``,
        ``n_initial``, ``convergence``, ``inner_convergence``, ``max_windows``,
        ``failure_cost``, ``failures`` and ``max_restarts`` replace the setting of that name
        (None: keep it); their meaning and defaults are documented there.
    executor:
        ``"process"`` (default, one worker per core), ``"serial"``, ``"dask"``, or any
        :class:`concurrent.futures.Executor` (not shut down here).
    store:
        A :class:`~codesign_bo.store.Store` or a path to an SQLite file; default in memory.
    run_name:
        The run's name in the store (unique); ``resume=True`` continues it.
    keep_series_every:
        Keep every k-th sample of the inner loops' time series in the results (0: none).
    strategy:
        Which outer optimizer, inner tuner and space split
        (:mod:`~codesign_bo.nested.strategies`); default the paper's ``"local-penalization"``.
    noise_aware, confirm_window:
        For noisy plants (each window's cost a sample).  ``noise_aware``: the inner loop
        reports the setting with the lowest posterior mean of J and that mean's standard
        error; the outer GP takes each design's estimate with that variance (heteroscedastic
        noise); both loops' best and Eq. 24 are by posterior mean.  ``confirm_window``: the
        inner loop's last window re-flies the chosen setting.  None (default): the plant's
        ``noisy`` attribute (False when it has none: the deterministic plants, whose results
        are then exactly as without these settings).  They need the BO outer loop and inner
        tuner (strategy ``"local-penalization"``, ``"qlognei"``, ``"thompson"``, ``"random"``).
    simulator:
        A second :class:`~codesign_bo.nested.protocols.Plant` with the same spaces, the cheap
        model of ``plant`` (the rig): strategy ``"sim-informed"`` (the default when a
        simulator is given) or ``"sim-transfer"`` (:mod:`~codesign_bo.nested.simulation`).
        Simulated evaluations are stored apart from the prototypes (runs
        ``<run_name>/simulator`` and ``<run_name>/simulator-flights``) and never counted as
        prototypes.  Noise-aware, the best design (what the run recommends, and Eq. 24) is
        the prototype with the lowest posterior mean of a GP of the prototypes' costs
        (``SimulatorSettings.best_on="multi-source"``: of the multi-source rig posterior).
    select_on_executor:
        Choose each batch on the executor too (True, default): a worker rebuilds the outer
        optimizer from its state and fits the GPs there (identical batches, see
        :meth:`~codesign_bo.bo.optimizer.BatchBayesianOptimizer.ask_on`), so the main process
        stays light and several studies sharing a pool do not queue on it.
    """

    settings: CoDesignSettings

    def __init__(
        self,
        plant: Plant,
        plant_space: Space | None = None,
        control_space: Space | None = None,
        *,
        settings: CoDesignSettings | None = None,
        batch_size: int | None = None,
        schedule: WindowSchedule | None = None,
        executor: str | Executor = "process",
        workers: int | None = None,
        address: str | None = None,
        store: Store | str | os.PathLike[str] | None = None,
        run_name: str = "codesign",
        seed: int | None = None,
        n_initial: int | None = None,
        convergence: ConvergenceRule | None = None,
        inner_convergence: ConvergenceRule | None = None,
        max_windows: int | None = None,
        failure_cost: float | None = None,
        failures: str | None = None,
        max_restarts: int | None = None,
        keep_series_every: int = 0,
        select_on_executor: bool = True,
        strategy: str | Strategy | None = None,
        noise_aware: bool | None = None,
        confirm_window: bool | None = None,
        simulator: Plant | None = None,
    ) -> None:
        if strategy is None:
            strategy = "sim-informed" if simulator is not None else "local-penalization"
        self.strategy = get_strategy(strategy)
        self.simulator = simulator
        if self.strategy.simulator is not None and simulator is None:
            raise InvalidInputError(
                "simulator", f"strategy {self.strategy.name!r} needs a simulator beside the plant"
            )
        if self.strategy.simulator is None and simulator is not None:
            raise InvalidInputError(
                "simulator",
                f"strategy {self.strategy.name!r} does not use one; "
                "choose sim-informed or sim-transfer",
            )
        noisy = bool(getattr(plant, "noisy", False))
        applies = self.strategy.outer == "bo" and self.strategy.inner == "bo"
        for name, flag in (("noise_aware", noise_aware), ("confirm_window", confirm_window)):
            if flag is not None and not isinstance(flag, bool):
                raise InvalidInputError(name, f"must be None, True or False, got {flag!r}")
            if flag and not applies:
                raise InvalidInputError(
                    name, f"needs the BO outer loop and inner tuner, not strategy {strategy!r}"
                )
        self.plant = plant
        if settings is not None and not isinstance(settings, CoDesignSettings):
            raise InvalidInputError(
                "settings", f"expected CoDesignSettings, got {type(settings).__name__}"
            )
        given = {
            "plant_space": plant_space,
            "control_space": control_space,
            "batch_size": batch_size,
            "schedule": schedule,
            "seed": seed,
            "n_initial": n_initial,
            "convergence": convergence,
            "inner_convergence": inner_convergence,
            "max_windows": max_windows,
            "failure_cost": failure_cost,
            "failures": failures,
            "max_restarts": max_restarts,
        }
        base = settings if settings is not None else CoDesignSettings()
        # on a noisy plant both default on (unless switched off here); settings that turn
        # them on keep them on
        given["noise_aware"] = base.noise_aware or (noisy and applies)
        given["confirm_window"] = base.confirm_window or (noisy and applies)
        if noise_aware is not None:
            given["noise_aware"] = noise_aware
        if confirm_window is not None:
            given["confirm_window"] = confirm_window
        self.settings = replace(base, **{k: v for k, v in given.items() if v is not None})
        self.settings = self.settings.with_spaces(plant)
        sim = self.strategy.simulator
        self._phase_settings = self.settings
        if sim is not None:
            self._check_simulator(simulator)
            if sim.transfer:  # one prototype: the simulator's best design
                self.settings = replace(
                    self.settings,
                    batch_size=1,
                    n_initial=1,
                    convergence=replace(self.settings.convergence, max_iterations=1),
                )
            else:  # Eq. 24's n on the rig (SimulatorSettings.convergence_n)
                self.settings = replace(
                    self.settings,
                    convergence=rig_convergence(self.settings.convergence, sim.convergence_n),
                )
        if not callable(getattr(plant, "start", None)):
            raise InvalidInputError(
                "plant", "must have a start(plant_design) method returning a session"
            )
        self.executor = executor
        self.workers = workers
        self.address = address
        self._store_arg = store
        self.run_name = run_name
        self.select_on_executor = bool(select_on_executor)
        self.keep_series_every = keep_series_every
        self.outer_space = self.strategy.outer_space(self.plant_space, self.control_space)
        # what the strategy's optimizer refuses (a G-optimal batch too small) is refused now
        self._new_optimizer()
        if self.strategy.inner != "fixed":
            self._tuner(0, 0)

    def _check_simulator(self, simulator: Any) -> None:
        """The simulator must be a plant over the same parameters as the rig."""
        check_simulator(simulator, self.plant_space, self.control_space, whose="the plant's")

    def __getattr__(self, name: str) -> Any:
        """A setting by its name (``codesign.batch_size`` is ``codesign.settings.batch_size``)."""
        if name in _SETTINGS and "settings" in self.__dict__:
            return getattr(self.settings, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ---------------------------------------------------------------- pieces
    def _optimizer_settings(self) -> dict[str, Any]:
        return self.strategy.optimizer_settings(self.settings.optimizer_settings())

    def _new_optimizer(self) -> OuterOptimizer:
        return self.strategy.optimizer_class(self.outer_space, **self._optimizer_settings())

    def _task(self, e: EvaluationRecord) -> tuple[dict[str, float], Any]:
        """The plant design and inner tuner of one evaluation (the strategy's split)."""
        plant_design, control = self.strategy.split(e.design, self.plant_space, self.control_space)
        return plant_design, self._tuner(e.iteration, e.index, control)

    def _tuner(self, iteration: int, index: int, control: Any = None) -> InnerTuner:
        if self.strategy.inner != "bo":  # extremum seeking, or one window at a fixed setting
            return self.strategy.tuner(
                self.control_space, self.schedule, control, max_restarts=self.max_restarts
            )
        return self.settings.inner_tuner(iteration, index, keep_series_every=self.keep_series_every)

    def config(self) -> dict[str, Any]:
        """What identifies this run; a resumed run must have the same."""
        return {
            "plant": f"{type(self.plant).__module__}.{type(self.plant).__qualname__}",
            "plant_settings": plant_settings(self.plant),
            **self.settings.config(),
            # only a non-default strategy is recorded, so runs stored before strategies resume
            **(
                {}
                if self.strategy.name == "local-penalization"
                else {"strategy": self.strategy.config()}
            ),
            **(
                {
                    "simulator": {
                        "plant": f"{type(self.simulator).__module__}."
                        f"{type(self.simulator).__qualname__}",
                        "plant_settings": plant_settings(self.simulator),
                    }
                }
                if self.simulator is not None
                else {}
            ),
        }

    def check_store(self, store: Store, resume: bool) -> Any:
        """The stored run this co-design would continue (None: a new one), checked without
        writing: it must not exist unless ``resume``, and a resumed run must have this
        :meth:`config`.  Callers that start several runs check them all first with it."""
        return check_stored_run(store, self.run_name, self.config(), resume)

    # ---------------------------------------------------------------- run
    def run(self, *, resume: bool = False, callbacks: Callbacks | None = None) -> CoDesignResult:
        """Run (or, with ``resume=True``, continue) the nested co-design to its stopping rule."""
        cb = callbacks or Callbacks()
        t_start = time.perf_counter()
        times = {"select_s": 0.0, "evaluate_s": 0.0}
        with run_resources(
            self._store_arg, self.run_name, self.executor, self.workers, self.address
        ) as (store, executor):
            run = self.check_store(store, resume)
            if run is None:
                run_id = store.create_run(self.run_name, self.config())
            else:
                run_id = run.id
                store.requeue_running(run_id)
            journal = Journal(
                store,
                run_id,
                self.outer_space,
                self._optimizer_settings(),
                failure_cost=self.failure_cost,
                optimizer_class=self.strategy.optimizer_class,
            )
            if self.simulator is not None:
                t = time.perf_counter()
                self._sim = SimulatorBooks.open(
                    store,
                    self.run_name,
                    self.config(),
                    phase=not self.strategy.simulator.optimizes_first,
                )
                self._simulate(store, executor, resume)
                times["simulate_s"] = time.perf_counter() - t
            while True:
                todo = journal.pending()
                if not todo:
                    if self.simulator is not None:  # the simulated points so far (the
                        # posterior best of Eq. 24 and the next batch are on them)
                        keep = self._trust(store, run_id, executor)
                        settings = self._sim.optimizer_settings(self.strategy, keep)
                        optimum = self._trusted_optimum(store, run_id, search=True)
                        if optimum is not None:  # the next batch starts at it
                            settings["lead"] = optimum["design"]
                        journal.settings.update(settings)
                        journal.reload()
                        if optimum is not None and self._optimum_flown(store, run_id, optimum):
                            break  # it is the recommendation: no prototype can change that
                    if journal.status().stop:
                        break
                    t = time.perf_counter()
                    asked = journal.ask(executor=executor if self.select_on_executor else None)
                    times["select_s"] += time.perf_counter() - t
                    todo = journal.pending()
                    if cb.on_batch:
                        cb.on_batch(asked[0].iteration, [a.design for a in asked])
                t = time.perf_counter()
                self._evaluate(journal, todo, executor, cb)
                times["evaluate_s"] += time.perf_counter() - t
                if cb.on_iteration:
                    opt = journal.optimizer
                    best = opt.best[1] if opt.n_complete else None
                    cb.on_iteration(todo[-1].iteration, best)
            status = journal.status()
            result = self._result(store, run_id, journal.optimizer, status.converged, status.reason)
            times["total_s"] = time.perf_counter() - t_start
            result.wall_time_s = times
            return result

    def _evaluate(
        self,
        journal: Journal,
        todo: list[EvaluationRecord],
        executor: Executor,
        cb: Callbacks,
    ) -> None:
        futures: dict[Future, EvaluationRecord] = {}
        for e in todo:
            journal.start(e.id)
            if self.simulator is not None:
                from .simulation import evaluate_with_simulator

                sim = self.strategy.simulator
                design, tuner = self._task(e)
                fut = executor.submit(
                    evaluate_with_simulator,
                    self.plant,
                    self.simulator,
                    design,
                    tuner,
                    self._simulator_tuner(e.iteration, e.index),
                    warm_start=sim.warm_start,
                    source_model=sim.model,
                    warm_epsilon=sim.warm_epsilon,
                )
                futures[fut] = e
                continue
            futures[executor.submit(evaluate_design, self.plant, *self._task(e))] = e
        remaining = set(futures)
        while remaining:
            done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: futures[f].id):
                e = futures[fut]
                try:
                    out = fut.result()
                except Exception as exc:  # the executor itself failed (worker died, pickling)
                    out = {
                        "success": False,
                        "message": f"{type(exc).__name__}: {exc}",
                        "best_cost": None,
                        "best_control": None,
                        "windows": [],
                        "series": {},
                        "wall_time_s": None,
                    }
                self._record(journal, e, out)
                if cb.on_evaluation:
                    cb.on_evaluation(e, out)

    def _record(self, journal: Journal, e: EvaluationRecord, out: dict[str, Any]) -> None:
        windows = Window.list_from_trace(out)
        simulated = out.pop("simulated_evaluation", None)
        summary = {k: v for k, v in out.items() if k != "windows"}
        cost = out.get("best_cost")
        ok = out.get("success") and cost is not None and math.isfinite(cost)
        if simulated is not None:  # the prototype's simulated flight and its rig flight: one change
            with journal.store.transaction():
                self._sim.record_flight(e.id, simulated)
                self._tell(journal, e, out, summary, windows, ok, cost)
            return
        self._tell(journal, e, out, summary, windows, ok, cost)

    def _tell(self, journal, e, out, summary, windows, ok, cost) -> None:
        if ok:
            journal.complete(
                e.id,
                cost,
                control_best=out["best_control"],
                result=summary,
                wall_time_s=out.get("wall_time_s"),
                windows=windows,
            )
        else:
            reason = out.get("message") or "evaluation failed"
            journal.fail(
                e.id, reason, result=summary, wall_time_s=out.get("wall_time_s"), windows=windows
            )

    def _result(
        self, store: Store, run_id: int, opt: OuterOptimizer, converged: bool, reason: str
    ) -> CoDesignResult:
        evals = store.evaluations(run_id)
        done = [e for e in evals if e.state == EvaluationState.COMPLETE]
        best = min(done, key=lambda e: (e.cost, e.id)) if done else None
        best_cost = best.cost if best else None
        control = best.control_best if best else None
        se = None
        if self.noise_aware and done:  # the best by the outer GP's posterior mean
            pb = opt.posterior_best()
            best = next(e for e in done if e.id == pb.id)
            best_cost, se, control = pb.cost, pb.se, best.control_best
        history = [e.summary("wall_time_s") for e in evals]
        simulations = None
        optimum = self._trusted_optimum(store, run_id, search=False)
        if optimum is not None:
            lead = self._lead_prototype(done, optimum)
            optimum = {**optimum, "recommended": lead is not None}
            if lead is not None:  # the simulator's optimum, built and flown as it says: the
                # recommendation, at the simulator's setting, and the run's stop
                best, best_cost, control = lead, lead.cost, dict(optimum["control"])
                se = (lead.result or {}).get("best_cost_se") if self.noise_aware else None
                converged, reason = True, OPTIMUM_FLOWN
        if self.simulator is not None:
            flown = [
                e.result.get("windows_flown")
                for e in evals
                if isinstance(e.result, dict) and e.result.get("windows_flown") is not None
            ]
            simulations = {
                **self._sim.summary(),
                "windows_per_flight": flown,
                "model": self.strategy.simulator.model,
            }
            sim = self.strategy.simulator
            if sim.trusted_designs is not None:
                simulations["trusted"] = self._sim.trusted()
            elif sim.kept_untrusted is not None:
                simulations["trusted"] = self._trust(store, run_id, None) is None
            if sim.searches_optimum:
                simulations["optimum"] = optimum
                if optimum is not None:  # its windows are simulated compute time too
                    simulations["wall_time_s"] += optimum["wall_time_s"]
        return CoDesignResult(
            run_name=self.run_name,
            batch_size=self.batch_size,
            iterations=opt.iteration,
            evaluations=len(evals),
            failures=sum(e.state == EvaluationState.FAILED for e in evals),
            best_design=best.design if best else None,
            best_control=control,
            best_cost=best_cost,
            converged=converged,
            stop_reason=reason,
            best_per_iteration=opt.best_per_iteration(),
            history=history,
            best_cost_se=se,
            simulations=simulations,
        )

    # ---------------------------------------------------------------- the simulator
    def _simulator_tuner(self, iteration: int, index: int) -> InnerTuner:
        """The inner loop flown in the simulator (deterministic: not noise-aware, no
        confirmation window)."""
        s = replace(self.settings, noise_aware=False, confirm_window=False)
        return s.inner_tuner(iteration, index)

    def _simulate(self, store: Store, executor: Executor, resume: bool) -> None:
        """The simulated designs before the first prototype (``sim-informed``: space-filling
        designs; ``sim-transfer`` and ``phase="optimize"``: the paper's loop in the simulator
        to its own stop)."""
        from .simulation import simulated_designs

        sim = self.strategy.simulator
        books = self._sim
        if sim.optimizes_first:
            phase = NestedCoDesign(
                self.simulator,
                settings=replace(self._phase_settings, noise_aware=False, confirm_window=False),
                executor=executor,
                store=store,
                run_name=books.phase_name,
                strategy="local-penalization",
                select_on_executor=False,
            )
            phase.run(resume=store.find_run(books.phase_name) is not None)
            return
        todo = books.phase_todo(lambda: simulated_designs(self.plant_space, sim.designs, self.seed))
        self._simulate_designs(executor, todo)

    def _trust(self, store: Store, run_id: int, executor: Executor) -> int | None:
        """Whether the first iteration's prototypes say the simulator can be trusted, once
        they have all flown and before the next batch is chosen; returns how many of the
        designs simulated first the simulator surface keeps (None: all).

        ``SimulatorSettings.trusted_designs``: the designs added when they agree with their
        simulated flights (decided once, from the stored prototypes: a resumed run decides the
        same and finishes the designs a kill left).  ``untrusted_designs``: when they do not,
        the designs kept from then on (decided from the same prototypes at every batch)."""
        from .simulation import simulated_designs, trusts_simulator

        sim = self.strategy.simulator
        if not sim.decides_trust:
            return None
        books = self._sim
        evals = store.evaluations(run_id)
        first = min((e.iteration for e in evals), default=None)
        if first is None:
            return None  # nothing flown yet
        if sim.kept_untrusted is not None:
            prototypes = [e for e in evals if e.iteration == first]
            trusted = trusts_simulator(prototypes, sim.trust_tolerance)
            return None if trusted else sim.kept_untrusted
        if not books.trusted():
            if any(e.iteration != first for e in evals):
                return None  # decided (not trusted) before the next batch
            if not trusts_simulator(evals, sim.trust_tolerance):
                return None
        todo = books.trusted_todo(
            lambda: simulated_designs(self.plant_space, sim.trusted_designs, self.seed)[
                sim.designs :
            ]
        )
        # design k of the trusted_designs is tuned as with designs=trusted_designs
        self._simulate_designs(executor, todo, first=sim.designs)
        return None

    def _trusted_optimum(self, store: Store, run_id: int, *, search: bool) -> dict[str, Any] | None:
        """The simulator's optimum of design and setting
        (``SimulatorSettings.trusted_optimum``), once the first iteration's prototypes agree
        with their simulated flights: searched now if ``search`` (kept in the store; a resumed
        run reads it), else only as stored.  None: not asked for, not trusted, not searched."""
        from .sim_optimum import SimulatorOptimum
        from .simulation import trusts_simulator

        sim = self.strategy.simulator
        if sim is None or not sim.searches_optimum:
            return None
        evals = store.evaluations(run_id)
        first = min((e.iteration for e in evals), default=None)
        prototypes = [e for e in evals if e.iteration == first]
        if not prototypes or not all(e.state.final for e in prototypes):
            return None
        if not trusts_simulator(prototypes, sim.trust_tolerance):
            return None
        books = SimulatorOptimum(store, self.run_name)
        if not search:
            return books.result()
        start = self._sim.best()
        if start is None:
            return None
        s = self.schedule
        try:
            return books.search(
                self.simulator,
                self.plant_space,
                self.control_space,
                (s.settle_s, s.perform_s),
                sim.trusted_optimum,
                start,
            )
        except InvalidInputError as exc:  # no simulated window flew: the run goes on without
            if exc.field != "simulator":
                raise
            return None

    def _optimum_flown(self, store: Store, run_id: int, optimum: Mapping[str, Any]) -> bool:
        """Whether the simulator's optimum was built and flew as the simulator says."""
        done = store.evaluations(run_id, state=["complete"])
        return self._lead_prototype(done, optimum) is not None

    def _lead_prototype(self, done: list[Any], optimum: Mapping[str, Any]) -> Any:
        """The prototype built at the simulator's optimum, if it flew within the trust
        tolerance of its simulated flight (None otherwise)."""
        from .simulation import trusts_simulator

        design = dict(optimum["design"])
        lead = next((e for e in done if dict(e.design) == design), None)
        tol = self.strategy.simulator.trust_tolerance
        return lead if lead is not None and trusts_simulator([lead], tol) else None

    def _simulate_designs(self, executor: Executor, todo: list[Any], first: int = 0) -> None:
        """Tune each of the simulated designs ``todo`` in the simulator (into the books);
        ``first``: the index of the batch's first design among all simulated designs."""
        books = self._sim
        futures = {
            executor.submit(
                evaluate_design,
                self.simulator,
                e.design,
                self._simulator_tuner(0, first + e.index),
            ): e
            for e in todo
        }
        for fut in sorted(futures, key=lambda f: futures[f].id):
            books.record_phase(futures[fut].id, fut.result())
