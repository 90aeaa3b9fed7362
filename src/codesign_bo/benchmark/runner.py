"""Run benchmark tasks on a process pool or a Dask cluster; keep every result in a store.

Every (strategy, batch size, seed) is an independent task (:func:`~.tasks.run_task`), submitted
at once, largest batches first, to the executor of :func:`~codesign_bo.execution.make_executor`.  Each finished task is
written to ``DIR/benchmark.sqlite`` (:class:`~codesign_bo.store.Store`: one run per task, named
``strategy/bN/sS``, its config holding the task and its metrics) as soon as it ends, so an
interrupted benchmark loses at most the tasks in flight and ``resume=True`` runs only the
missing ones.  A run named ``benchmark`` records the problem; a resumed benchmark must match.
Each task also records its strategy's settings (``Strategy.config``); a resumed benchmark whose
strategy has other settings today (a default changed since) is refused, naming them, rather
than mixing the two in one cell (tasks stored before settings were recorded are taken as
today's).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError
from ..execution import make_executor
from ..settings import differences, upgrade_config
from ..store import Store
from .problems import load_problem
from .tasks import Task, run_task, task_strategy

__all__ = [
    "STORE_NAME",
    "check_settings",
    "invocations",
    "load_results",
    "record_invocation",
    "run_benchmark",
    "strategy_config",
]

STORE_NAME = "benchmark.sqlite"
_META = "benchmark"
_INVOCATION = "invocation/"


def _problem_meta(plant: str, quick: bool) -> dict[str, Any]:
    return {
        "plant": plant,
        "quick": bool(quick),
        "problem": load_problem(plant, quick=quick).to_dict(),
    }


def load_results(out: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The problem and every finished task's metrics stored in ``out``."""
    path = Path(out) / STORE_NAME
    if not path.is_file():
        raise InvalidInputError("--results", f"no benchmark store {str(path)!r}")
    with Store(path) as store:
        runs = store.runs()
    meta = next((r.config for r in runs if r.name == _META), None)
    if meta is None:
        raise InvalidInputError("--results", f"{str(path)!r} holds no benchmark")
    rows = [r.config["metrics"] for r in runs if r.name != _META and "metrics" in r.config]
    return meta, sorted(rows, key=lambda m: (m["strategy"], m["batch_size"], m["seed"]))


def record_invocation(out: str | Path, command: str) -> None:
    """Remember that ``command`` added to the benchmark in ``out`` (the report lists them all)."""
    with Store(Path(out) / STORE_NAME) as store:
        n = sum(r.name.startswith(_INVOCATION) for r in store.runs())
        store.create_run(f"{_INVOCATION}{n:04d}", {"command": command})


def invocations(out: str | Path) -> list[str]:
    """Every command recorded by :func:`record_invocation` in ``out``, in order."""
    with Store(Path(out) / STORE_NAME) as store:
        runs = sorted(
            (r for r in store.runs() if r.name.startswith(_INVOCATION)), key=lambda r: r.name
        )
    return [r.config["command"] for r in runs]


def check_out(out: str | Path, plant: str, *, quick: bool, resume: bool) -> Path:
    """Create ``out`` with its store, or check that its benchmark may be resumed; returns it."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InvalidInputError("--out", f"{str(out)!r} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInputError("--out", f"cannot create {str(out)!r}: {exc.strerror}") from None
    meta = _problem_meta(plant, quick)
    with Store(out / STORE_NAME) as store:
        old = store.find_run(_META)
        if old is None:
            store.create_run(_META, meta)
        else:
            if not resume:
                raise InvalidInputError(
                    "--out",
                    f"{str(out)!r} already holds a benchmark; pass --resume to add to it or "
                    "choose another --out directory",
                )
            stored = dict(old.config)  # a benchmark stored before the schedule's rename
            stored["problem"] = upgrade_config(stored.get("problem", {}))
            if stored != meta:
                raise InvalidInputError(
                    "--resume",
                    f"the benchmark in {str(out)!r} was made for --plant {old.config['plant']}"
                    f"{' --quick' if old.config['quick'] else ''}, not this one",
                )
    return out


def run_benchmark(
    tasks: Sequence[Task],
    plant: str,
    out: str | Path,
    *,
    quick: bool = False,
    executor: str | Executor = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    on_done: Callable[[Task, dict[str, Any], int, int], None] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Run the ``tasks`` not yet in the store of ``out``; returns this call's results and times.

    ``on_done(task, metrics, done, total)`` is called in this process as each task finishes.
    """
    out = check_out(out, plant, quick=quick, resume=resume)
    t0 = time.perf_counter()
    wanted = _unique(tasks)
    settings = check_settings(wanted, out, plant, quick=quick)
    with Store(out / STORE_NAME) as store:
        done = {r.name for r in store.runs()}
        todo = [t for t in wanted if t.name not in done]
        results: list[dict[str, Any]] = []
        own = not isinstance(executor, Executor)
        pool = (
            make_executor(executor, workers, address, fast_exit=True)  # type: ignore[arg-type]
            if own
            else executor
        )
        try:
            # largest batches first: they build the most designs and take the longest, so
            # the pool does not end waiting on one long task started last
            order = sorted(todo, key=lambda t: (-t.batch_size, t))
            futures = {pool.submit(run_task, t.to_dict(), plant, quick): t for t in order}
            remaining = set(futures)
            while remaining:
                finished, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: futures[f]):
                    task = futures[fut]
                    try:
                        m = fut.result()
                    except InvalidInputError:
                        raise
                    except Exception as exc:  # the executor failed (a worker died)
                        m = {**task.to_dict(), "error": f"{type(exc).__name__}: {exc}"}
                    if "error" not in m:
                        record = {"task": task.to_dict(), "metrics": m}
                        store.create_run(task.name, record | {"strategy": settings[task.strategy]})
                    results.append(m)
                    if on_done:
                        on_done(task, m, len(results), len(todo))
        finally:
            if own:
                pool.shutdown(wait=True, cancel_futures=True)
    return results, {"total_s": time.perf_counter() - t0, "tasks": len(todo)}


def strategy_config(name: str, problem: Any) -> dict[str, Any]:
    """The settings the strategy ``name`` runs with on ``problem`` (what a task records)."""
    return task_strategy({"strategy": name}, problem).config()


def check_settings(
    tasks: Sequence[Task], out: str | Path, plant: str, *, quick: bool
) -> dict[str, dict[str, Any]]:
    """Refuse to resume a cell of ``out`` whose stored tasks ran with other strategy settings
    than today's (naming them); returns each strategy's settings today, by name."""
    problem = load_problem(plant, quick=quick)
    settings = {name: strategy_config(name, problem) for name in {t.strategy for t in tasks}}
    path = Path(out) / STORE_NAME
    if not path.is_file():
        return settings
    with Store(path) as store:
        stored = {r.name: r.config for r in store.runs()}
    for t in tasks:
        config = stored.get(t.name)
        if not isinstance(config, dict) or "strategy" not in config:
            continue  # not stored, or stored before tasks recorded their settings
        diff = differences(_as_today(config["strategy"]), settings[t.strategy])
        if diff:
            raise InvalidInputError(
                "--resume",
                f"the {t.strategy} tasks in {str(out)!r} ran with other settings than "
                f"{t.strategy}'s today ({', '.join(diff)}, e.g. {t.name}); benchmark it into "
                "another --out directory",
            )
    return settings


def _as_today(strategy: Mapping[str, Any]) -> dict[str, Any]:
    """A stored task's strategy settings with the simulator keys added since at what it flew
    (:data:`~codesign_bo.nested.simulation.SIMULATOR_KEYS_ADDED`)."""
    from ..nested.simulation import SIMULATOR_KEYS_ADDED

    out = dict(strategy)
    if isinstance(out.get("simulator"), Mapping):
        out["simulator"] = SIMULATOR_KEYS_ADDED | dict(out["simulator"])
    return out


def _unique(tasks: Iterable[Task]) -> list[Task]:
    seen: dict[str, Task] = {}
    for t in tasks:
        seen.setdefault(t.name, t)
    return sorted(seen.values())
