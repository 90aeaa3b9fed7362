"""The case study over several seeds: iterations to converge, experiments, regret, priced cost.

One seed is one reproduction (``codesign-bo reproduce --seed S``, default budgets, batch sizes
1, 3 and 4).  Prints per batch size the median and range over the seeds, and writes every run
to ``benchmarks/results/reproduce_seeds.json``.

    python benchmarks/reproduce_seeds.py [--seeds 0-9] [--workers 2] [--failures feasibility]

The same studies are the benchmark's local-penalization cells at 1, 3 and 4 designs per batch
(``codesign-bo benchmark``: one task per batch size and seed, the same settings and seeds);
``--from-benchmark DIR`` writes this script's table and JSON from a benchmark's results
instead of running them again, so the reproduction's seed table and the benchmark are one
set of runs:

    python benchmarks/reproduce_seeds.py --from-benchmark docs/benchmark --seeds 0-49
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

OUT = Path(__file__).parent / "results" / "reproduce_seeds.json"


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--failures", default="feasibility")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--from-benchmark",
        type=Path,
        default=None,
        help="read the runs from a benchmark results directory instead of running them",
    )
    args = ap.parse_args()

    from codesign_bo import economics
    from codesign_bo.reproduce.report import load_ground_truth
    from codesign_bo.reproduce.study import StudySettings, run_studies

    gt = load_ground_truth()
    j_star = gt["optimum"]["J"] if gt else None
    rows = []
    seeds = _seeds(args.seeds)
    command = (
        f"python benchmarks/reproduce_seeds.py --seeds {args.seeds} --failures {args.failures}"
    )
    if args.from_benchmark is not None:
        from codesign_bo.benchmark.runner import load_results

        _meta, runs = load_results(args.from_benchmark)
        found = {
            (r["seed"], r["batch_size"]): r
            for r in runs
            if r["strategy"] == "local-penalization" and "error" not in r
        }
        missing = [(s, b) for s in seeds for b in (1, 3, 4) if (s, b) not in found]
        if missing:
            raise SystemExit(f"error: --from-benchmark: no run for seed {missing[0][0]}, "
                             f"batch size {missing[0][1]}")  # fmt: skip
        for seed in seeds:
            for b in (1, 3, 4):
                r = found[seed, b]
                rows.append(
                    {
                        "seed": seed,
                        "batch_size": b,
                        "iterations": r["iterations"],
                        "evaluations": r["experiments"],
                        "failures": r["failures"],
                        "converged": r["converged"],
                        "best_cost": r["best_cost"],
                        "best_design": r["best_design"],
                        "best_control": r["best_control"],
                        "regret": r["regret"],
                        "priced_cost_usd": r["priced_cost_usd"],
                    }
                )
        command = (
            f"python benchmarks/reproduce_seeds.py --from-benchmark {args.from_benchmark} "
            f"--seeds {args.seeds}"
        )
        seeds = []  # nothing to run
    for seed in seeds:
        settings = replace(StudySettings(seed=seed), failures=args.failures)
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            results, _ = run_studies([1, 3, 4], settings, tmp, workers=args.workers)
        wall = time.perf_counter() - t
        for b, r in results.items():
            rows.append(
                {
                    "seed": seed,
                    "batch_size": b,
                    "iterations": r.iterations,
                    "evaluations": r.evaluations,
                    "failures": r.failures,
                    "converged": r.converged,
                    "best_cost": r.best_cost,
                    "best_design": r.best_design,
                    "best_control": r.best_control,
                    "regret": None
                    if (j_star is None or r.best_cost is None)
                    else r.best_cost - j_star,
                    "priced_cost_usd": economics.c_total(b, max(r.iterations, 1)).total,
                }
            )
        print(f"seed {seed}: {wall:.1f} s", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "command": command,
                "ground_truth_J": j_star,
                "runs": rows,
            },
            indent=1,
        )
        + "\n"
    )
    print(f"ground truth J* = {j_star}")
    print(
        "batch  iterations                  experiments       failed   converged  regret (median, max)   priced $ (median)"
    )
    for b in (1, 3, 4):
        mine = [r for r in rows if r["batch_size"] == b]
        it = np.array([r["iterations"] for r in mine])
        ev = np.array([r["evaluations"] for r in mine])
        fa = np.array([r["failures"] for r in mine])
        rg = np.array([r["regret"] for r in mine if r["regret"] is not None], float)
        pc = np.array([r["priced_cost_usd"] for r in mine])
        conv = sum(r["converged"] for r in mine)
        print(
            f"{b:>5}  {np.median(it):4.1f} [{it.min()}-{it.max()}] mean {it.mean():4.2f}   {np.median(ev):5.1f} "
            f"[{ev.min()}-{ev.max()}]   {np.median(fa):4.1f}   {conv}/{len(mine)}      "
            f"{np.median(rg) if rg.size else float('nan'):.3f}, {rg.max() if rg.size else float('nan'):.3f}"
            f"          {np.median(pc):8.0f}"
        )
    # paired by seed (the studies of one seed share their two initial designs)
    by = {(r["seed"], r["batch_size"]): r for r in rows}
    seeds = sorted({r["seed"] for r in rows})
    for b in (3, 4):
        for key, what in (("iterations", "outer iterations"), ("priced_cost_usd", "priced cost")):
            d = [by[s, b][key] - by[s, 1][key] for s in seeds]
            print(
                f"N={b} against N=1, {what}: lower in {sum(x < 0 for x in d)}, equal in "
                f"{sum(x == 0 for x in d)}, higher in {sum(x > 0 for x in d)} of {len(d)} seeds"
                f" (mean difference {np.mean(d):+.2f})"
            )
    paper = economics.paper_table5()
    print(
        "paper (Table 5 implied): "
        + ", ".join(
            f"N={n}: {p['iterations']} iterations, ${p['paper_total']}" for n, p in paper.items()
        )
    )


if __name__ == "__main__":
    main()
