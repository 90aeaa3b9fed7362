"""Wall time of the full reproduction (batch sizes 1, 3 and 4, default budgets), 1 vs 2 workers.

Both runs happen in this invocation, one after the other, each in a fresh subprocess (so each
pays its own imports and worker start-up, as a user's ``codesign-bo reproduce`` does) and in a
fresh output directory; the results of the two must be identical (a seed fixes every choice),
which is checked.  Targets: under 60 s with 2 workers on this 2-core machine, and 2 workers at
least 1.7 times faster than 1.

    python benchmarks/reproduce.py [--seed 0] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-c", "from codesign_bo.cli import main; main()"]


def run(workers: int, seed: int, out: Path) -> float:
    t = time.perf_counter()
    subprocess.run(
        [*CLI, "reproduce", "--workers", str(workers), "--seed", str(seed), "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - t


def essence(out: Path) -> dict:
    s = json.loads((out / "summary.json").read_text())
    keys = ("iterations", "evaluations", "failures", "best_design", "best_control", "best_cost")
    return {b: {k: v[k] for k in keys} for b, v in s.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1, help="alternating repeats per setting")
    args = ap.parse_args()
    times: dict[int, list[float]] = {1: [], 2: []}
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for w in (1, 2):
                out = Path(tmp) / f"w{w}_r{r}"
                times[w].append(run(w, args.seed, out))
                results.setdefault(w, essence(out))
                phases = json.loads((out / "meta.json").read_text())["wall_time_s"]
                print(
                    f"workers={w} repeat {r}: {times[w][-1]:.1f} s "
                    f"(studies {phases['studies_s']:.1f} s, figures {phases['figures_s']:.1f} s)"
                )
    same = results[1] == results[2]
    t1, t2 = min(times[1]), min(times[2])
    print(
        f"cores: {os.cpu_count()}; best of {args.repeat}: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s"
    )
    print(f"speed-up 2 vs 1 workers: {t1 / t2:.2f}x; identical results: {same}")
    for b, s in results[2].items():
        print(
            f"  batch size {b}: {s['iterations']} iterations, {s['evaluations']} experiments, "
            f"{s['failures']} failed, best J {s['best_cost']:.4f}"
        )
    print(
        f"targets: 2 workers under 60 s: {'met' if t2 < 60 else 'NOT met'} ({t2:.1f} s); "
        f"speed-up >= 1.7: {'met' if t1 / t2 >= 1.7 else 'NOT met'} ({t1 / t2:.2f}x)"
    )


if __name__ == "__main__":
    main()
