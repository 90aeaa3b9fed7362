"""``codesign-bo benchmark`` and ``codesign-bo recommend``: the strategies compared across seeds."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import typer

from . import app
from ._common import interruptible, resume_command, user_errors

#: batch sizes of each strategy when --batch-sizes is not given
DEFAULT_BATCH_SIZES = {
    "local-penalization": (1, 3, 4, 8),
    "qlognei": (4,),
    "thompson": (4,),
    "joint-qlognei": (4,),
    "random": (4,),
}


#: Most seeds one benchmark may name (each seed is a task per strategy and batch size).
MAX_SEEDS = 10_000


def parse_seeds(text: str) -> list[int]:
    """``"0-19"``, ``"0,3,5"`` or ``"0-4,9"`` as a sorted list of distinct seeds.

    >>> parse_seeds("0-2,7")
    [0, 1, 2, 7]
    >>> parse_seeds("0-100000000")
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: --seeds: '0-100000000' names 100,000,001 seeds, more than the limit of 10,000
    """
    from ..errors import InvalidInputError

    out: set[int] = set()
    try:
        for part in text.replace(" ", "").split(","):
            if not part:
                continue
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a:
                    raise ValueError
                if b - a + 1 + len(out) > MAX_SEEDS:
                    raise InvalidInputError(
                        "--seeds",
                        f"{text!r} names {b - a + 1 + len(out):,} seeds, more than the limit "
                        f"of {MAX_SEEDS:,}",
                    )
                out.update(range(a, b + 1))
            else:
                out.add(int(part))
    except InvalidInputError:
        raise
    except ValueError:
        raise InvalidInputError(
            "--seeds", f"must be non-negative integers or ranges like 0-19, got {text!r}"
        ) from None
    if not out or min(out) < 0:
        raise InvalidInputError("--seeds", f"must be non-negative integers, got {text!r}")
    return sorted(out)


def _parse_list(text: str, field: str) -> list[str]:
    return [s for s in text.replace(" ", "").split(",") if s]


@app.command()
def benchmark(
    strategies: str = typer.Option(
        "local-penalization,doe-es,qlognei,thompson,joint-qlognei,random",
        "--strategies",
        help="Comma-separated strategies.",
    ),
    batch_sizes: str = typer.Option(
        None,
        "--batch-sizes",
        help="Batch sizes of the BO strategies (default: 1,3,4,8 for local-penalization, 4 for "
        "the others); doe-es uses --doe-batch-size.",
    ),
    seeds: str = typer.Option("0-19", "--seeds", help="Seeds, e.g. 0-19 or 0,2,5."),
    plant: str = typer.Option(
        "bat", "--plant", help="bat, bat-lab (the virtual water channel) or spring-mass."
    ),
    workers: int = typer.Option(
        None, "--workers", min=1, help="Worker processes (default: one per core)."
    ),
    executor: str = typer.Option("process", "--executor", help="process, serial or dask."),
    address: str = typer.Option(None, "--address", help="Dask scheduler address HOST:PORT."),
    out: str = typer.Option("benchmark", "--out", help="Output directory (store, report)."),
    resume: bool = typer.Option(
        False, "--resume", help="Keep the stored tasks; run the missing ones."
    ),
    quick: bool = typer.Option(False, "--quick", help="Reduced budgets (tests, smoke runs)."),
    doe_batch_size: int = typer.Option(
        9, "--doe-batch-size", min=1, help="Designs per G-optimal batch."
    ),
) -> None:
    """Run every (strategy, batch size, seed) as an independent task; write results.json, figures, report.html."""
    import statistics

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..benchmark.problems import PLANTS, load_problem
    from ..benchmark.report import write_report
    from ..benchmark.runner import (
        STORE_NAME,
        check_out,
        check_settings,
        invocations,
        load_results,
        record_invocation,
        run_benchmark,
    )
    from ..benchmark.tasks import Task
    from ..errors import InvalidInputError
    from ..execution import MAX_WORKERS
    from ..locking import OutputLock
    from ..nested.strategies import SIM_STRATEGY_NAMES, STRATEGY_NAMES
    from ..reproduce.pipeline import prepare_out
    from .reproduce import _missing_folders, _parse_sizes, _remove_empty

    console = Console(stderr=True)
    with user_errors():
        names = _parse_list(strategies, "--strategies")
        known = STRATEGY_NAMES + SIM_STRATEGY_NAMES
        bad = [n for n in names if n not in known]
        if bad or not names:
            raise InvalidInputError(
                "--strategies",
                f"unknown {', '.join(bad) or '(none)'}; choose from {', '.join(known)}",
            )
        needs = [n for n in names if n in SIM_STRATEGY_NAMES]
        if needs and plant != "bat-lab":
            raise InvalidInputError(
                "--strategies",
                f"{', '.join(needs)} need a simulator beside the plant: --plant bat-lab",
            )
        if plant not in PLANTS:
            raise InvalidInputError("--plant", f"must be one of {', '.join(PLANTS)}, got {plant!r}")
        if executor not in ("process", "serial", "dask"):
            raise InvalidInputError(
                "--executor", f"must be process, serial or dask, got {executor!r}"
            )
        if address and executor != "dask":
            raise InvalidInputError("--address", "needs --executor dask")
        if executor == "serial" and workers not in (None, 1):
            raise InvalidInputError("--workers", "the serial executor has one worker")
        if workers is not None and workers > MAX_WORKERS:
            raise InvalidInputError(
                "--workers", f"{workers} is more than this machine's limit of {MAX_WORKERS}"
            )
        # "1 3" is refused (not read as 13); a size over the optimizer's limit names the limit
        sizes = _parse_sizes(batch_sizes) if batch_sizes is not None else None
        seed_list = parse_seeds(seeds)
        if "doe-es" in names and doe_batch_size < 8:
            raise InvalidInputError(
                "--doe-batch-size",
                "the G-optimal batch of a quadratic in 2 variables needs at least 8 designs",
            )
        load_problem(plant, quick=quick)  # a missing examples/ folder is reported now
        tasks = [
            Task(s, b, seed)
            for s in names
            for b in ((doe_batch_size,) if s == "doe-es" else (sizes or DEFAULT_BATCH_SIZES[s]))
            for seed in seed_list
        ]
        command = "codesign-bo " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        # the folder is made (refusing '' and names the file system cannot hold), locked,
        # and only then its store made or checked; a refused run removes what it created
        created = _missing_folders(Path(out))
        try:
            out = prepare_out(out)
            lock = OutputLock.folder(out, command=command).acquire()
        except InvalidInputError as exc:
            _remove_empty(created)
            raise InvalidInputError("--out", exc.problem) from None
        try:
            check_out(out, plant, quick=quick, resume=resume)
            check_settings(tasks, out, plant, quick=quick)  # a cell never mixes two settings
            record_invocation(out, command)
        except BaseException:
            lock.release()
            _remove_empty(created)
            raise
    store = out / STORE_NAME

    def saved() -> str:
        try:
            n = len(load_results(out)[1])
        except InvalidInputError:
            n = 0
        return f"{n} finished tasks are in {store}; resume with: {resume_command()}"

    try:
        with (
            interruptible(saved) as stop,
            user_errors(),
            Progress(
                TextColumn("[bold]benchmark"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[last]}"),
                TimeElapsedColumn(),
                console=console,
            ) as bars,
        ):
            bar = bars.add_task("tasks", total=None, last="")
            stop.on_interrupt(bars.stop)

            def on_done(task, m, done, total):  # noqa: ANN001
                regret = m.get("regret")
                last = (
                    f"{task.name}: error {m['error'][:60]}"
                    if "error" in m
                    else f"{task.name}: {m['iterations']} it, regret "
                    + ("-" if regret is None else f"{regret:.3g}")
                    + f", {m['wall_time_s']:.1f} s"
                )
                bars.update(bar, total=total, completed=done, last=last)

            results, times = run_benchmark(
                tasks,
                plant,
                out,
                quick=quick,
                executor=executor,
                workers=workers,
                address=address,
                resume=True,  # check_out has made (or checked) the store
                on_done=on_done,
            )
        with user_errors():
            meta, rows = load_results(out)
            task_times = [r["wall_time_s"] for r in rows]
            times.update(
                {
                    "task_median_s": statistics.median(task_times) if task_times else None,
                    "task_max_s": max(task_times) if task_times else None,
                    "task_sum_s": sum(task_times),
                }
            )
            extra = {"command": command, "commands": invocations(out), "wall_time_s": times}
            write_report(rows, meta, out, extra)
    finally:
        lock.release()
    errors = [r for r in results if "error" in r]
    ran = sum(r.get("wall_time_s") or 0.0 for r in results)
    busy = f" (task time {ran:.1f} s, {ran / times['total_s']:.2f}x the wall time)" if ran else ""
    console.print(
        f"benchmark: {len(results)} tasks run ({len(rows)} stored, {len(errors)} failed) in "
        f"{times['total_s']:.1f} s{busy}; per task median {times['task_median_s'] or 0:.1f} s, "
        f"max {times['task_max_s'] or 0:.1f} s; report: {out / 'report.html'}"
    )
    if errors:
        for e in errors[:5]:
            console.print(f"  {e['strategy']}/b{e['batch_size']}/s{e['seed']}: {e['error']}")
        raise typer.Exit(code=1)


@app.command()
def recommend(
    results: Path = typer.Option(..., "--results", help="A benchmark output directory."),
    target_regret: float = typer.Option(
        None, "--target-regret", help="Target regret (default: 1 % of the optimum cost J*)."
    ),
    confidence: float = typer.Option(
        0.8,
        "--confidence",
        help="Recommend the cheapest cell whose campaigns reach the target at least this often.",
    ),
    n_boot: int = typer.Option(2000, "--n-boot", help="Bootstrap resamples over seeds."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """The cheapest strategy and batch size whose campaigns, run to their own stop, recommend a
    design within the target regret with the given confidence."""
    import math

    from ..benchmark.recommend import recommend as rec
    from ..benchmark.recommend import render_text, to_json
    from ..benchmark.runner import load_results
    from ..errors import InvalidInputError

    with user_errors():
        if not math.isfinite(confidence) or not 0.0 < confidence <= 1.0:
            raise InvalidInputError("--confidence", f"must be in (0, 1], got {confidence!r}")
        if n_boot < 10 or n_boot > 1_000_000:
            raise InvalidInputError("--n-boot", f"must be from 10 to 1,000,000, got {n_boot}")
        if target_regret is not None and (not math.isfinite(target_regret) or target_regret < 0):
            raise InvalidInputError(
                "--target-regret", f"must be a non-negative number, got {target_regret!r}"
            )
        meta, rows = load_results(results)
        if not rows:
            raise InvalidInputError("--results", f"{str(results)!r} holds no finished task")
        target = target_regret
        if target is None:
            j = meta["problem"].get("optimum_cost")
            if j is None:
                raise InvalidInputError(
                    "--target-regret", "needed: this benchmark has no ground truth"
                )
            target = 0.01 * abs(j)
        out = rec(rows, target, confidence=confidence, n_boot=n_boot)
    doc = json.dumps(to_json(out), indent=1) + "\n"
    (results / "recommendation.json").write_text(doc)
    typer.echo(doc if as_json else render_text(out), nl=False)
