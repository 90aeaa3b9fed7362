"""Paired comparison of two ``reproduce_seeds.py`` result files, e.g. two failure policies.

    python benchmarks/reproduce_seeds.py --seeds 0-9 --failures worst \\
        --out benchmarks/results/reproduce_seeds_worst.json
    python benchmarks/compare_failure_policies.py \\
        benchmarks/results/reproduce_seeds_2c6c148.json benchmarks/results/reproduce_seeds_worst.json

Runs are paired by (seed, batch size); only pairs present in both files are compared.  Printed
per file: median and worst regret and the failed experiments over the pairs, and in how many
pairs the first file's run has the lower regret and the fewer failed experiments.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def load(path: Path) -> tuple[str, dict[tuple[int, int], dict]]:
    data = json.loads(path.read_text())
    return data.get("command", str(path)), {(r["seed"], r["batch_size"]): r for r in data["runs"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("first", type=Path)
    ap.add_argument("second", type=Path)
    args = ap.parse_args()
    (cmd_a, a), (cmd_b, b) = load(args.first), load(args.second)
    keys = sorted(
        k for k in set(a) & set(b) if a[k]["regret"] is not None and b[k]["regret"] is not None
    )
    if not keys:
        raise SystemExit("no (seed, batch size) run with a regret is in both files")
    seeds = sorted({s for s, _ in keys})
    print(
        f"{len(keys)} paired runs, seeds {seeds[0]}-{seeds[-1]}, batch sizes "
        f"{sorted({n for _, n in keys})}"
    )
    for name, cmd, runs in (("first", cmd_a, a), ("second", cmd_b, b)):
        reg = [runs[k]["regret"] for k in keys]
        print(
            f"{name:6s} ({cmd}): regret median {statistics.median(reg):.3f}, worst {max(reg):.3f};"
            f" failed experiments {sum(runs[k]['failures'] for k in keys)}"
        )
    lower = sum(a[k]["regret"] < b[k]["regret"] for k in keys)
    fewer = sum(a[k]["failures"] < b[k]["failures"] for k in keys)
    more = sum(a[k]["failures"] > b[k]["failures"] for k in keys)
    print(f"first has the lower regret in {lower} of {len(keys)} pairs")
    print(f"first has fewer failed experiments in {fewer}, more in {more} of {len(keys)} pairs")


if __name__ == "__main__":
    main()
