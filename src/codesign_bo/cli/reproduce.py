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
from ._common import Interruption, interruptible, resume_command, user_errors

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
    """``"1,3,4"`` -> ``[1, 3, 4]``; spaces only around commas ("1 3" is refused, not 13)."""
    from ..errors import InvalidInputError
    from ..reproduce.study import check_batch_sizes

    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(not p.isdigit() or not p.isascii() for p in parts):
        raise InvalidInputError(
            "--batch-sizes", f"must be comma-separated positive integers, got {text!r}"
        )
    try:
        return check_batch_sizes([int(p) for p in parts])
    except InvalidInputError as exc:
        raise InvalidInputError("--batch-sizes", exc.problem) from None


@app.command()
def reproduce(
    batch_sizes: str = typer.Option("1,3,4", help="Batch sizes to run, comma-separated."),
    seed: int = typer.Option(0, min=0, help="Seed fixing every random choice."),
    out: str = typer.Option("reproduction", help="Output directory (store, figures, report)."),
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
    """Run the BAT co-design for each batch size; write Figs. 6-10, Table 5, summary.json, report.html.

    Ctrl-C or SIGTERM stops at once and says how to resume; a second run on the same --out
    is refused while the first holds it (docs/operations.md).
    """
    from rich.console import Console

    from ..errors import InvalidInputError
    from ..execution import MAX_WORKERS, available_cores, make_executor, warm_up
    from ..locking import OutputLock
    from ..reproduce import report
    from ..reproduce.pipeline import prepare_out
    from ..reproduce.study import STORE_NAME

    console = Console(stderr=True)
    command = "codesign-bo " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    with user_errors():
        # every input is read and checked before anything is written or started
        sizes = _parse_sizes(batch_sizes)
        if executor not in ("process", "serial", "dask"):
            raise InvalidInputError(
                "--executor", f"must be process, serial or dask, got {executor!r}"
            )
        if executor == "serial" and workers not in (None, 1):
            raise InvalidInputError("--workers", "the serial executor has one worker")
        if workers is not None and workers > MAX_WORKERS:
            raise InvalidInputError(
                "--workers", f"{workers} is more than this machine's limit of {MAX_WORKERS}"
            )
        if address is not None and executor != "dask":
            raise InvalidInputError("--address", "only --executor dask takes an address")
        policies = ("feasibility", "worst", "exclude")  # bo.optimizer.FAILURE_POLICIES
        if failures not in policies:
            raise InvalidInputError(
                "--failures", f"must be one of {', '.join(policies)}, got {failures!r}"
            )
        try:
            gt = report.load_ground_truth(ground_truth)
        except InvalidInputError as exc:
            raise InvalidInputError("--ground-truth", exc.problem) from None
        created = _missing_folders(Path(out))  # removed again if refused before any work
        try:
            out_dir = prepare_out(out)  # refuses '' (it would mean the current folder)
        except InvalidInputError as exc:
            raise InvalidInputError("--out", exc.problem) from None
        store = out_dir / STORE_NAME
        try:
            _check_store(store, sizes, resume)  # read-only, before the lock file is made
            lock = OutputLock.folder(out_dir, command=command).acquire()
        except InvalidInputError as exc:  # a store not to be touched, the lock held...
            _remove_empty(created)
            if exc.field == "out":
                raise InvalidInputError("--out", exc.problem) from None
            raise
    if lock.previous:  # the kernel freed it when its holder died
        from ..locking import describe_holder

        console.print(
            f"note: {out_dir} was left locked by {describe_holder(lock.previous)}, which is "
            "no longer running; taken over"
        )
    started = False
    try:
        with interruptible(lambda: _saved(store) + f"; resume with: {resume_command()}") as stop:
            with user_errors({"address": "--address", "executor": "--executor"}):
                # Start the workers first: they import torch and build the BAT model while
                # this process imports the rest.
                pool = make_executor(executor, workers, address, fast_exit=True)  # type: ignore[arg-type]
            started = True
            try:
                if executor == "process":
                    for _ in range(workers or available_cores()):
                        pool.submit(warm_up, *WARM_UP)
                from ..reproduce import StudySettings
                from ..reproduce import reproduce as run

                settings = StudySettings.quick(seed) if quick else StudySettings(seed=seed)
                settings = replace(settings, failures=failures)
                with (
                    user_errors(),
                    _progress_bars(console, sizes, settings.max_iterations, stop) as progress,
                ):
                    summary = run(
                        out_dir,
                        batch_sizes=sizes,
                        settings=settings,
                        workers=workers,
                        executor=pool,
                        resume=resume,
                        ground_truth=ground_truth if gt is not None else None,
                        progress=progress,
                        command=command,
                        lock=False,  # held above
                    )
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
        _print_summary(summary, out_dir, console)
    finally:
        lock.release()
        if not started:  # refused before any work: leave no trace
            _remove_empty(created)


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and its parents that do not exist yet, deepest first."""
    out = []
    with contextlib.suppress(OSError):
        for p in [folder, *folder.parents]:
            if p.exists():
                break
            out.append(p)
    return out


def _remove_empty(folders: list[Path]) -> None:
    """Remove these folders (deepest first) while they hold nothing but a lock file."""
    from ..locking import LOCK_NAME

    for folder in folders:
        try:
            if {p.name for p in folder.iterdir()} - {LOCK_NAME}:
                return
            (folder / LOCK_NAME).unlink(missing_ok=True)
            folder.rmdir()
        except OSError:
            return


def _check_store(store: Path, sizes: list[int], resume: bool) -> None:
    """An existing store is opened and its runs read (refusing a foreign or damaged file, or
    runs that exist without --resume) before anything starts."""
    from ..errors import InvalidInputError
    from ..reproduce.study import _refuse_existing, run_name
    from ..store import Store

    if not store.exists():
        return
    try:
        if not resume:
            _refuse_existing(store, [run_name(b) for b in sizes])
        with Store(store) as s:
            for b in sizes:
                s.find_run(run_name(b))  # reads (checks) its config
    except InvalidInputError as exc:
        raise InvalidInputError("--out", exc.problem if exc.field == "out" else str(exc)) from None


def _saved(store: Path) -> str:
    """``12 finished evaluations are saved in D/runs.sqlite`` (read-only, never waits long)."""
    import sqlite3

    try:
        con = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=0.3)
        try:
            (n,) = con.execute(
                "SELECT COUNT(*) FROM evaluations WHERE state IN ('complete', 'failed')"
            ).fetchone()
        finally:
            con.close()
    except sqlite3.Error:
        return f"every finished evaluation is saved in {store}"
    return f"{n} finished evaluation{'s' * (n != 1)} saved in {store}"


@contextlib.contextmanager
def _progress_bars(
    console: Console, sizes: list[int], max_iterations: int, stop: Interruption | None = None
) -> Iterator[Callable[[StudyProgress], None]]:
    """One rich progress bar per study; yields the callback that updates them.  On an
    interruption the unfinished bars say so (never "done") and the display is stopped."""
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

        finished: set[int] = set()

        def interrupted() -> None:
            for b in sizes:
                if b not in finished:
                    bars.update(tasks[b], flight="interrupted")
            bars.stop()

        if stop is not None:
            stop.on_interrupt(interrupted)

        def update(st: StudyProgress) -> None:
            with st.lock:
                if st.done:
                    finished.add(st.batch_size)
                flight = (
                    "stopped"
                    if st.stopped
                    else "done"
                    if st.done
                    else f"{st.in_flight} designs in flight"
                )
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
