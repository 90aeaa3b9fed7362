"""``codesign-bo reproduce``: the paper's case study end to end, for several batch sizes."""

from __future__ import annotations

import contextlib
import shlex
import sys
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from . import app
from ._common import user_errors

if TYPE_CHECKING:
    from rich.console import Console

    from ..reproduce.study import StudyProgress

#: What each worker imports and builds while the main process imports its own modules.
WARM_UP = (
    "codesign_bo.nested.codesign",
    "codesign_bo.plants.bat.integrator:get_compiled",
    "matplotlib.pyplot",
)


def _parse_sizes(text: str) -> list[int]:
    from ..errors import InvalidInputError

    try:
        sizes = [int(s) for s in text.replace(" ", "").split(",") if s]
    except ValueError:
        raise InvalidInputError(
            "--batch-sizes", f"must be comma-separated positive integers, got {text!r}"
        ) from None
    if not sizes or any(s < 1 for s in sizes):
        raise InvalidInputError(
            "--batch-sizes", f"must be comma-separated positive integers, got {text!r}"
        )
    return sizes


@app.command()
def reproduce(
    batch_sizes: str = typer.Option("1,3,4", help="Batch sizes to run, comma-separated."),
    seed: int = typer.Option(0, min=0, help="Seed fixing every random choice."),
    out: Path = typer.Option(
        Path("reproduction"), help="Output directory (store, figures, report)."
    ),
    workers: int = typer.Option(None, min=1, help="Worker processes (default: one per core)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the runs stored in --out."),
    quick: bool = typer.Option(False, "--quick", help="Reduced budget (tests, smoke runs)."),
    executor: str = typer.Option("process", help="process, serial or dask."),
    address: str = typer.Option(None, help="Dask scheduler address (with --executor dask)."),
    ground_truth: Path = typer.Option(None, help="Ground-truth JSON (default: the cached one)."),
    failures: str = typer.Option(
        "feasibility",
        help="Failed designs in the outer GP: feasibility (weight EI by P(success)), worst, exclude.",
    ),
) -> None:
    """Run the BAT co-design for each batch size; write Figs. 6-10, Table 5, summary.json, report.html."""
    from rich.console import Console

    from ..errors import InvalidInputError
    from ..execution import available_cores, make_executor, warm_up

    console = Console(stderr=True)
    with user_errors():
        sizes = _parse_sizes(batch_sizes)
        if executor == "serial" and workers not in (None, 1):
            raise InvalidInputError("--workers", "the serial executor has one worker")
        policies = ("feasibility", "worst", "exclude")  # bo.optimizer.FAILURE_POLICIES
        if failures not in policies:
            raise InvalidInputError(
                "--failures", f"must be one of {', '.join(policies)}, got {failures!r}"
            )
        # Start the workers first: they import torch and build the BAT model while this
        # process imports the rest.
        pool = make_executor(executor, workers, address, fast_exit=True)  # type: ignore[arg-type]
    try:
        if executor == "process":
            for _ in range(workers or available_cores()):
                pool.submit(warm_up, *WARM_UP)
        from ..reproduce import StudySettings
        from ..reproduce import reproduce as run

        settings = StudySettings.quick(seed) if quick else StudySettings(seed=seed)
        settings = replace(settings, failures=failures)
        with user_errors(), _progress_bars(console, sizes, settings.max_iterations) as progress:
            summary = run(
                out,
                batch_sizes=sizes,
                settings=settings,
                workers=workers,
                executor=pool,
                resume=resume,
                ground_truth=ground_truth,
                progress=progress,
                command="codesign-bo " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
            )
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    _print_summary(summary, out, console)


@contextlib.contextmanager
def _progress_bars(
    console: Console, sizes: list[int], max_iterations: int
) -> Iterator[Callable[[StudyProgress], None]]:
    """One rich progress bar per study; yields the callback that updates them."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("iteration {task.completed}/{task.total}"),
        TextColumn("{task.fields[flight]}"),
        TextColumn("windows {task.fields[windows]}"),
        TextColumn("best J {task.fields[best]}"),
        TimeElapsedColumn(),
        console=console,
    ) as bars:
        tasks = {
            b: bars.add_task(
                f"batch size {b}", total=max_iterations, flight="", windows=0, best="-"
            )
            for b in sizes
        }

        def update(st: StudyProgress) -> None:
            with st.lock:
                flight = "done" if st.done else f"{st.in_flight} designs in flight"
                bars.update(
                    tasks[st.batch_size],
                    completed=min(st.iteration, max_iterations),
                    flight=f"{flight}, {st.failures} failed",
                    windows=st.windows,
                    best="-" if st.best is None else f"{st.best:.4g}",
                )

        yield update


def _print_summary(summary: dict[str, dict[str, Any]], out: Path, console: Console) -> None:
    for key, s in summary.items():
        d = s["best_design"] or {}
        regret = "-" if s["regret"] is None else f"{s['regret']:.4g}"
        best = "-" if s["best_cost"] is None else f"{s['best_cost']:.5g}"
        design = ", ".join(f"{k}={v:.4g}" for k, v in d.items()) or "-"
        theta = (s["best_control"] or {}).get("theta_sp")
        console.print(
            f"batch size {key}: {s['iterations']} iterations, {s['evaluations']} experiments "
            f"({s['failures']} failed), converged={s['converged']}; best J {best} at {design}"
            + (f", theta_sp={theta:.2f} deg" if theta is not None else "")
            + f"; regret {regret}; priced ${s['priced_cost_usd']:,.0f}"
        )
    console.print(f"report: {out / 'report.html'}")
