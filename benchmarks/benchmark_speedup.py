"""Speed-up of ``codesign-bo benchmark`` with 2 workers over 1 on the same tasks.

Runs the same benchmark (default: BAT, local-penalization at batch sizes 1 and 3 and doe-es,
seeds 0-3: 12 independent tasks, at the paper's settings; ``--quick`` for the short ones) as
fresh ``codesign-bo benchmark`` processes, alternating 1 and 2 workers, ``--repeat`` times
each, into scratch folders; prints the wall times, the best of each, their ratio, the summed
task times, and checks that both gave identical results.

    python benchmarks/benchmark_speedup.py [--repeat 1] [--quick] [--plant bat] [--seeds 0-3] [--dask]

With ``--dask`` each repeat also runs the same command on a Dask cluster (``--executor dask
--address``): a scheduler and two single-thread worker processes started by this script on this
machine (``distributed.LocalCluster``), the way ``DASK_ADDRESS=... sh docs/make_benchmark.sh``
runs on a real one; its wall time against the process pool's with 2 workers is the cluster's
overhead (scheduling, sending each task and its result over TCP).

The wall time includes what does not run in parallel: the CLI's start (imports), starting the
workers (each imports torch and CasADi), and writing the report and figures at the end, some
4 s in all.  With ``--quick`` the 12 tasks take about 8 s of work in all, so that fixed part
caps the ratio near 1.5x; at the paper's settings (about 2 minutes of work) it is a few
percent.

Needs a quiet machine: on a 2-core machine any other load goes straight into the ratio.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-c", "from codesign_bo.cli import main; main()"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="the short settings of --quick")
    ap.add_argument("--plant", default="bat")
    ap.add_argument("--seeds", default="0-3")
    ap.add_argument("--strategies", default="local-penalization,doe-es")
    ap.add_argument("--batch-sizes", default="1,3")
    ap.add_argument("--dask", action="store_true", help="also on a local Dask cluster of 2")
    args = ap.parse_args()
    arms: list[int | str] = [1, 2, *(["dask"] if args.dask else [])]
    times: dict[int | str, list[float]] = {a: [] for a in arms}
    work: dict[int | str, list[float]] = {a: [] for a in arms}  # task wall times, summed
    runs: dict[int | str, list] = {}
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="strategies-speedup-"))
        address = ""
        if args.dask:
            from distributed import LocalCluster

            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
                )
            )
            address = cluster.scheduler_address.removeprefix("tcp://")
        for rep in range(args.repeat):
            for w in arms:
                out = Path(tmp) / f"w{w}-{rep}"
                run = (
                    ["--executor", "dask", "--address", address]
                    if w == "dask"
                    else ["--workers", str(w)]
                )
                cmd = [*CLI, "benchmark", "--plant", args.plant, "--strategies",
                       args.strategies, "--batch-sizes", args.batch_sizes, "--seeds", args.seeds,
                       *run, "--out", str(out)]  # fmt: skip
                if args.quick:
                    cmd.append("--quick")
                t = time.perf_counter()
                proc = subprocess.run(cmd, capture_output=True, text=True)
                dt = time.perf_counter() - t
                if proc.returncode != 0:
                    sys.exit(proc.stderr[-2000:])
                times[w].append(dt)
                res = json.loads((out / "results.json").read_text())["runs"]
                work[w].append(sum(r["wall_time_s"] for r in res))
                runs[w] = [
                    {k: v for k, v in r.items() if k not in ("wall_time_s", "worker_pid")}
                    for r in res
                ]
                print(
                    f"{'dask cluster of 2' if w == 'dask' else f'workers {w}'}, repeat {rep}: "
                    f"{dt:.1f} s ({len(res)} tasks, "
                    f"{work[w][-1]:.1f} s of task time)",
                    flush=True,
                )
    b1, b2 = min(times[1]), min(times[2])
    print(f"best of {args.repeat}: 1 worker {b1:.1f} s, 2 workers {b2:.1f} s: {b1 / b2:.2f}x")
    print(
        f"outside the tasks (start, workers, report): {b1 - min(work[1]):.1f} s with 1 worker; "
        f"task time with 2 workers / with 1: {min(work[2]) / min(work[1]):.2f}"
    )
    print("identical results:", runs[1] == runs[2])
    if args.dask:
        bd = min(times["dask"])
        print(
            f"dask cluster of 2 single-thread workers: {bd:.1f} s, {bd / b2:.2f} times the "
            f"process pool of 2; task time {min(work['dask']) / min(work[2]):.2f} times; "
            f"identical results: {runs['dask'] == runs[1]}"
        )


if __name__ == "__main__":
    main()
