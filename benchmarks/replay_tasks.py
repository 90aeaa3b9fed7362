"""Re-run a sample of a benchmark store's tasks on today's engine and compare with what it holds.

The committed benchmark (``docs/benchmark``) is the evidence ``docs/benchmark.md`` quotes; this
script checks that it still is what today's code computes: it draws ``--tasks`` of its finished
tasks (seeded, spread over the strategies), runs each again exactly as ``codesign-bo benchmark``
runs it (:func:`codesign_bo.benchmark.tasks.run_task` in a worker process with one BLAS thread,
as the benchmark's pool runs it), and compares the
outer iterations, experiments, best design, best cost and regret.  A task matches when the counts
are equal and the numbers agree to ``--rtol`` (default 1e-6: the last digits of a GP fit may move
with the BLAS, a design may not).

    python benchmarks/replay_tasks.py --results docs/benchmark --tasks 10

writes ``benchmarks/results/replay_tasks.json`` and prints one line per task and a summary.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from pathlib import Path
from typing import Any

from codesign_bo.benchmark.runner import load_results
from codesign_bo.benchmark.tasks import run_task

FIELDS = ("iterations", "experiments")
NUMBERS = ("best_cost", "regret")


def sample(rows: list[dict[str, Any]], n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` rows, round-robin over the strategies (each strategy's rows shuffled by ``seed``)."""
    rng = random.Random(seed)
    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if "error" not in r:
            by.setdefault(r["strategy"], []).append(r)
    for v in by.values():
        rng.shuffle(v)
    out: list[dict[str, Any]] = []
    names = sorted(by)
    while len(out) < n and any(by.values()):
        for s in names:
            if by[s] and len(out) < n:
                out.append(by[s].pop())
    return out


def close(a: Any, b: Any, rtol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(float(a), float(b), rel_tol=rtol, abs_tol=rtol)


def compare(stored: dict[str, Any], now: dict[str, Any], rtol: float) -> list[str]:
    """The differences between a stored task's metrics and today's (empty: the same)."""
    if "error" in now:
        return [f"error now: {now['error']}"]
    diffs = [f"{k} {stored[k]} -> {now[k]}" for k in FIELDS if stored.get(k) != now.get(k)]
    diffs += [
        f"{k} {stored[k]:.9g} -> {now[k]:.9g}"
        for k in NUMBERS
        if not close(stored.get(k), now.get(k), rtol)
    ]
    d0, d1 = stored.get("best_design") or {}, now.get("best_design") or {}
    if set(d0) != set(d1) or any(not close(d0[k], d1[k], rtol) for k in d0):
        diffs.append(f"best_design {d0} -> {d1}")
    return diffs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default="docs/benchmark", help="a benchmark's output folder")
    ap.add_argument("--tasks", type=int, default=10, help="how many stored tasks to re-run")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--out", default="benchmarks/results/replay_tasks.json")
    args = ap.parse_args(argv)
    meta, rows = load_results(args.results)
    chosen = sample(rows, args.tasks, args.seed)
    report = []
    t0 = time.perf_counter()
    # in a worker process as the benchmark runs them: one BLAS/OpenMP thread (a GP fit with
    # two threads differs in its last digits, and a run's path through the designs with it)
    from codesign_bo.execution import make_executor

    with make_executor("process", 1) as ex:
        results = [
            ex.submit(
                run_task,
                {k: stored[k] for k in ("strategy", "batch_size", "seed")},
                meta["plant"],
                bool(meta.get("quick")),
            )
            for stored in chosen
        ]
        outcomes = [f.result() for f in results]
    for i, (stored, now) in enumerate(zip(chosen, outcomes, strict=True), 1):
        task = {k: stored[k] for k in ("strategy", "batch_size", "seed")}
        diffs = compare(stored, now, args.rtol)
        name = f"{task['strategy']}/b{task['batch_size']}/s{task['seed']}"
        print(
            f"[{i}/{len(chosen)}] {name}: {'same' if not diffs else '; '.join(diffs)}", flush=True
        )
        report.append({"task": task, "same": not diffs, "differences": diffs})
    same = sum(r["same"] for r in report)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "command": "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]),
                "results": args.results,
                "rtol": args.rtol,
                "same": same,
                "tasks": report,
            },
            indent=1,
        )
        + "\n"
    )
    print(f"{same} of {len(report)} stored tasks reproduced ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
