"""Where a recommendation's regret on the rig's truth comes from: its design or its setting.

    python benchmarks/regret_parts.py --seeds 0-29 --workers 2 \
        --out benchmarks/results/regret_parts_none.jsonl

For each seed at mismatch ``none``: the recommendation of the default before the simulator's
optimum (arm ``ar1-eps01-d48-untrust``, as kept in ``benchmarks/results/picking_default_none.jsonl``)
and sim-only transfer's (``benchmarks/results/sim_informed_none_*.json``), each scored on the
rig's truth (16 flows, nominal build) at its own setting and at the best setting of a grid
(8 to 14 deg in steps of 0.5): the regret at the best setting is the design's part, the rest
the setting's.  ``--table`` prints the medians and the sign counts.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import sim_informed as si  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
GRID = [8.0 + 0.5 * i for i in range(13)]
TRANSFER_FILES = (
    "sim_informed_none_crash_rows.json",
    "sim_informed_none_seeds30_59.json",
    "sim_informed_none_seeds60_164.json",
)


def _recommendations(seed: int) -> dict[str, tuple[dict[str, float], dict[str, float]]]:
    out = {}
    for line in (RESULTS / "picking_default_none.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["seed"] == seed:
            out["sim-informed"] = (r["recommended"]["design"], r["recommended"]["control"])
    for name in TRANSFER_FILES:
        for r in json.loads((RESULTS / name).read_text())["runs"]:
            if r["arm"] == "sim-transfer" and r["seed"] == seed and "sim-transfer" not in out:
                out["sim-transfer"] = (r["best_design"], r["best_control"])
    return out


def parts(seed: int) -> dict[str, Any]:
    """The regret of each recommendation of ``seed`` at its setting and at the grid's best."""
    import warnings

    warnings.filterwarnings("ignore")
    problem = si.LevelProblem("none")
    out: dict[str, Any] = {"seed": seed}
    for who, (design, control) in _recommendations(seed).items():
        at = problem.true_cost(design, control)
        grid = [problem.true_cost(design, {"theta_sp": t}) for t in GRID]
        flown = [g for g in grid if g is not None]
        out[who] = {
            "at_setting": None if at is None else at - problem.optimum_cost,
            "best_setting": min(flown) - problem.optimum_cost if flown else None,
        }
    return out


def table(rows: list[dict[str, Any]]) -> str:
    def get(r: dict[str, Any], who: str, key: str) -> float:
        v = r.get(who, {}).get(key)
        return math.inf if v is None else v

    both = [r for r in rows if "sim-informed" in r and "sim-transfer" in r]
    lines = [
        f"{len(both)} seeds at mismatch none",
        "| | sim-informed | sim-transfer |",
        "|---|---|---|",
    ]
    for key, what in (
        ("at_setting", "regret at its setting"),
        ("best_setting", "at the best setting (the design's part)"),
    ):
        a = [get(r, "sim-informed", key) for r in both]
        b = [get(r, "sim-transfer", key) for r in both]
        lines.append(f"| median {what} | {statistics.median(a):.4f} | {statistics.median(b):.4f} |")
    share = [
        statistics.median(get(r, w, "at_setting") - get(r, w, "best_setting") for r in both)
        for w in ("sim-informed", "sim-transfer")
    ]
    lines.append(f"| median setting's part | {share[0]:.4f} | {share[1]:.4f} |")
    for key in ("at_setting", "best_setting"):
        lo = sum(get(r, "sim-informed", key) < get(r, "sim-transfer", key) for r in both)
        hi = sum(get(r, "sim-informed", key) > get(r, "sim-transfer", key) for r in both)
        lines.append(f"| sim-informed lower / higher, {key.replace('_', ' ')} | {lo} / {hi} | |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0-29")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/regret_parts_none.jsonl")
    ap.add_argument("--table", action="store_true")
    a = ap.parse_args()
    path = Path(a.out)
    if a.table:
        print(table([json.loads(x) for x in path.read_text().splitlines()]))
        return
    seeds = si._seeds(a.seeds)
    with ProcessPoolExecutor(a.workers) as pool, path.open("w") as fh:
        for row in pool.map(parts, seeds):
            fh.write(json.dumps(row) + "\n")
            fh.flush()
    print(f"{len(seeds)} seeds into {path}")


if __name__ == "__main__":
    main()
