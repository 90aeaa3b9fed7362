"""How sensitive the baseline's verdicts are to its two main choices: batch size and shrink rule.

``doe-es`` (the G-optimal DoE with a shrinking box and extremum seeking, docs/benchmark.md "The
baseline") rests on two numbers the source papers do not give: the batch size N = 9 and the
shrink rule's ``gamma = 0.5`` (``h_{k+1} = h_k [gamma + (1 - gamma)(1 - R^2_adj)]``).  This
script runs ``doe-es`` on the BAT at other values of each (the same tasks as
``codesign-bo benchmark``, through :func:`codesign_bo.benchmark.tasks.run_task`) and restates
claim 3 of the benchmark (BO against the baseline: outer iterations, plant designs built, regret
at the stop) against the committed local-penalization cells of ``--results``, for every variant.

    python benchmarks/doe_sensitivity.py --seeds 0-19 --workers 2     # runs (resumable)
    python benchmarks/doe_sensitivity.py --table                      # the markdown table

Results: ``benchmarks/results/doe_sensitivity.json`` (every run's metrics, written as each
finishes; a rerun runs only the missing ones).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "doe_sensitivity.json"

#: variant name -> (batch size, gamma)
VARIANTS = {
    "N9-g0.5": (9, 0.5),  # the benchmark's baseline (its cell is read from --results)
    "N8-g0.5": (8, 0.5),
    "N12-g0.5": (12, 0.5),
    "N16-g0.5": (16, 0.5),
    "N9-g0.3": (9, 0.3),
    "N9-g0.7": (9, 0.7),
}


def shown(variant: str) -> str:
    batch, gamma = VARIANTS[variant]
    return f"N = {batch}, gamma = {gamma}" + (" (the benchmark's)" if variant == "N9-g0.5" else "")


def seeds_of(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def one(variant: str, seed: int) -> dict:
    from codesign_bo.benchmark.tasks import run_task

    batch, gamma = VARIANTS[variant]
    task = {"strategy": "doe-es", "batch_size": batch, "seed": seed}
    if gamma != 0.5:
        task["doe"] = {"gamma": gamma}
    m = run_task(task, "bat", False)
    m["variant"] = variant
    return m


def load() -> dict:
    return json.loads(OUT.read_text()) if OUT.exists() else {"rows": []}


def save(data: dict) -> None:
    tmp = OUT.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(OUT)


def run(variants: list[str], seeds: list[int], workers: int, results: Path) -> None:
    data = load()
    data.setdefault("commands", []).append(" ".join(["python", *sys.argv]))
    done = {(r["variant"], r["seed"]) for r in data["rows"]}
    todo = [(v, s) for v in variants for s in seeds if (v, s) not in done]
    if "N9-g0.5" in variants:  # the benchmark's own cell: read, not rerun
        todo = [(v, s) for v, s in todo if v != "N9-g0.5"]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as ex:
        futs = {ex.submit(one, v, s): (v, s) for v, s in todo}
        for k, f in enumerate(as_completed(futs), 1):
            m = f.result()
            data["rows"].append(m)
            save(data)
            print(
                f"[{k}/{len(todo)}] {m['variant']} seed {m['seed']}: "
                + (
                    m["error"]
                    if "error" in m
                    else f"{m['iterations']} it, {m['experiments']} designs, regret {m['regret']:.3g}"
                ),
                flush=True,
            )
    data["wall_time_s"] = data.get("wall_time_s", 0.0) + time.perf_counter() - t0
    data["results"] = str(results)
    save(data)


def table(results: Path) -> str:
    from codesign_bo.benchmark.runner import load_results
    from codesign_bo.benchmark.statistics import cells_of, compare, holm, seeds_to_decide, stats

    data = load()
    _meta, rows = load_results(results)
    cells = cells_of(rows)
    by: dict[str, list[dict]] = {}
    for r in data["rows"]:
        if "error" not in r:
            by.setdefault(r["variant"], []).append(r)
    by["N9-g0.5"] = list(cells[("doe-es", 9)])
    lp = sorted(b for (s, b) in cells if s == "local-penalization")
    lines = [
        "| variant | runs | outer iterations | plant designs built | regret at the stop |"
        " priced cost |",
        "|---|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        runs = by.get(v, [])
        if not runs:
            continue
        cols = []
        for key in ("iterations", "experiments", "regret", "priced_cost_usd"):
            st = stats([r.get(key) for r in runs])
            if key == "priced_cost_usd":
                cols.append(f"${st['median']:,.0f} [${st['q1']:,.0f}–${st['q3']:,.0f}]")
            else:
                cols.append(f"{st['median']:.3g} [{st['q1']:.3g}–{st['q3']:.3g}]")
        lines.append(f"| {shown(v)} | {len(runs)} | " + " | ".join(cols) + " |")
    tests = []
    for v in VARIANTS:
        runs = by.get(v, [])
        if not runs:
            continue
        for b in lp:
            for key, what in (
                ("iterations", "outer iterations"),
                ("experiments", "plant designs built"),
                ("regret", "regret at the stop"),
            ):
                t = compare(("local-penalization", b), cells[("local-penalization", b)],
                            ("doe-es", 9), runs, key)  # fmt: skip
                if t is not None:
                    tests.append((v, b, what, t))
    corrected = holm([t["p"] for *_, t in tests])
    lines += [
        "",
        "| baseline variant | local penalization | metric | P(BO lower) | median difference |"
        " p | Holm p | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (v, b, what, t), ph in zip(tests, corrected, strict=True):
        if ph < 0.05:
            verdict = "BO lower" if t["p_lower"] > 0.5 else "baseline lower"
        else:
            n = seeds_to_decide(t, len(tests))
            verdict = "undecided" + (f" (about {n:,} seeds would decide)" if n else "")
        lines.append(
            f"| {shown(v)} | N={b} | {what} | {t['p_lower']:.2f} | {t['median_difference']:+.3g} |"
            f" {t['p']:.2g} | {ph:.2g} | {verdict} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names")
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--results", type=Path, default=ROOT / "docs" / "benchmark")
    ap.add_argument("--table", action="store_true", help="print the tables from the results")
    a = ap.parse_args()
    if a.table:
        print(table(a.results))
        return
    variants = [v.strip() for v in a.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant {unknown[0]!r}; known: {', '.join(VARIANTS)}")
    run(variants, seeds_of(a.seeds), a.workers, a.results)


if __name__ == "__main__":
    main()
