"""One benchmark task: a (strategy, batch size, seed) co-design run and its metrics.

:func:`run_task` is the worker function: it takes and returns plain data, runs the nested loop
serially inside its worker (an in-memory store, batches chosen in place), so a task's result
depends only on its key and the problem, whatever executor runs it.
"""

from __future__ import annotations

import math
import os
import time
import traceback
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .. import economics
from ..errors import InvalidInputError
from .problems import load_problem

__all__ = ["Task", "metrics_of", "recommendation_of", "run_task", "task_strategy"]


@dataclass(frozen=True, order=True)
class Task:
    """The key of one run."""

    strategy: str
    batch_size: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.strategy}/b{self.batch_size}/s{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return {"strategy": self.strategy, "batch_size": self.batch_size, "seed": self.seed}


def task_strategy(task: Mapping[str, Any], problem: Any) -> Any:
    """The strategy a task runs on ``problem`` (what :func:`run_task` flies and the store
    records of each task)."""
    from ..nested.strategies import get_strategy

    return get_strategy(
        task["strategy"], extremum_seeking=problem.extremum_seeking, doe=task.get("doe")
    )


def run_task(task: Mapping[str, Any], plant: str, quick: bool) -> dict[str, Any]:
    """Worker task: run one strategy to its stopping rule; returns its metrics (never raises)."""
    t0 = time.perf_counter()
    warnings.filterwarnings("ignore", message="The balance properties of Sobol")
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="botorch")
    try:
        from ..nested.codesign import Callbacks, NestedCoDesign

        problem = load_problem(plant, quick=quick)
        strategy = task_strategy(task, problem)
        simulator = problem.simulator() if strategy.simulator is not None else None
        if strategy.simulator is not None and simulator is None:
            raise InvalidInputError(
                "--strategies", f"{strategy.name} needs a simulator: --plant bat-lab"
            )
        codesign = NestedCoDesign(
            problem.plant(),
            settings=problem.codesign_settings(int(task["batch_size"]), int(task["seed"])),
            executor="serial",
            select_on_executor=False,
            strategy=strategy,
            run_name=Task(task["strategy"], int(task["batch_size"]), int(task["seed"])).name,
            simulator=simulator,
        )
        windows = [0]

        def on_evaluation(e: Any, res: Mapping[str, Any]) -> None:
            windows[0] += len(res.get("windows") or [])

        result = codesign.run(callbacks=Callbacks(on_evaluation=on_evaluation))
        out = metrics_of(result, problem, strategy.joint, windows=windows[0])
    except Exception as exc:  # a bug in a strategy must not end the benchmark (nor, raised in
        # a worker, break the pool: some exceptions do not survive pickling)
        out = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=8)}
    out.update(dict(task))
    out["wall_time_s"] = time.perf_counter() - t0
    out["worker_pid"] = os.getpid()
    return out


def metrics_of(result: Any, problem: Any, joint: bool, *, windows: int = 0) -> dict[str, Any]:
    """The metrics of one run (see the module docstring of :mod:`codesign_bo.benchmark`).

    On a plant whose flights are not its truth (``problem.has_true_cost``: ``bat-lab``),
    ``regret`` is the true cost of what the run recommends (its best reported design and
    setting) minus the true optimum, at the stop and after each iteration (None where that
    recommendation fails on the truth); ``reported_regret`` is the reported best cost minus the
    optimum, as ``regret`` is on the other plants.
    """
    j_star = problem.optimum_cost
    true_costs: dict[str, float | None] = {}

    # a joint run's design carries its setting: the truth takes it apart from the plant's
    plant_names = problem.plant().plant_space.names if joint and problem.has_true_cost else ()

    def truth_of(design: Any, control: Any) -> float | None:
        if design is None:
            return None
        design, control = dict(design), dict(control or {})
        if plant_names:
            control.update({k: design.pop(k) for k in list(design) if k not in plant_names})
        if not control:
            return None
        key = repr((sorted(design.items()), sorted(control.items())))
        if key not in true_costs:
            true_costs[key] = problem.true_cost(design, control)
        return true_costs[key]

    params = problem.cost_parameters(joint)
    b = int(result.batch_size)
    per_iteration = economics.c_total(b, 1, params).total
    rows = sorted(result.history, key=lambda h: (h["iteration"], h["index"]))
    trace = []
    best = math.inf
    best_row: dict[str, Any] | None = None
    n_exp = 0
    for it in range(result.iterations):
        mine = [h for h in rows if h["iteration"] == it]
        if not mine:
            continue
        n_exp += len(mine)
        for h in mine:
            if h["state"] == "complete" and h["cost"] is not None and float(h["cost"]) < best:
                best, best_row = float(h["cost"]), h
        regret = (best - j_star) if (j_star is not None and math.isfinite(best)) else None
        point: dict[str, Any] = {}
        if best_row is not None and problem.has_true_cost:
            truth = truth_of(best_row["design"], best_row.get("control_best"))
            point = {"true_cost": truth, "reported_regret": regret}
            regret = (truth - j_star) if (truth is not None and j_star is not None) else None
        trace.append(
            {
                "iteration": it + 1,
                "experiments": n_exp,
                "usd": per_iteration * (it + 1),
                "best_cost": best if math.isfinite(best) else None,
                "regret": regret,
                **point,
            }
        )
    r = params.rates()
    lab_hours = sum(
        r["t_setup_h"] + n * (r["t_exp_h"] + r["t_reconfig_h"])
        for n in _per_iteration_counts(rows, result.iterations)
    )
    reported_regret = (
        (result.best_cost - j_star)
        if (j_star is not None and result.best_cost is not None)
        else None
    )
    regret, extra, rec_cost = reported_regret, {}, result.best_cost
    if problem.has_true_cost:
        true_cost = truth_of(result.best_design, result.best_control)
        regret = (true_cost - j_star) if (true_cost is not None and j_star is not None) else None
        extra = {"true_cost": true_cost, "reported_regret": reported_regret}
        rec_cost = true_cost
    return {
        **extra,
        "iterations": result.iterations,
        "converged": bool(result.converged),
        "stop_reason": result.stop_reason,
        "experiments": result.evaluations,
        "failures": result.failures,
        "inner_windows": windows,
        "lab_hours": lab_hours,
        "best_cost": result.best_cost,
        "best_design": result.best_design,
        "best_control": result.best_control,
        "regret": regret,
        "priced_cost_usd": economics.c_total(b, max(result.iterations, 1), params).total,
        "t_exp_s": params.t_exp_s,
        "recommended": recommendation_of(result, cost=rec_cost, regret=regret),
        "trace": trace,
        # with a simulator: simulations are free in the prices above (their compute time here)
        **({"simulations": sims} if (sims := getattr(result, "simulations", None)) else {}),
    }


def recommendation_of(result: Any, *, cost: float | None, regret: float | None) -> dict[str, Any]:
    """What the campaign recommends a lab build at its stop, with its true cost and regret.

    Today every strategy recommends its best reported design and control setting (rule
    ``best-observed``).  ``cost`` is that recommendation's true cost (on a noise-free plant its
    reported cost; on ``bat-lab`` the rig's true cost) and ``regret`` that cost minus J*
    (``None`` where the recommendation fails or there is no ground truth).  A noise-aware
    strategy that recommends another design (a posterior best) supplies it here, with its true
    cost.
    """
    return {
        "rule": "best-observed",
        "design": result.best_design,
        "control": result.best_control,
        "cost": cost,
        "regret": regret,
    }


def _per_iteration_counts(rows: list[dict[str, Any]], iterations: int) -> list[int]:
    return [sum(h["iteration"] == it for h in rows) for it in range(iterations)]
