"""Two runs of ``reproduce_seeds.py`` compared seed by seed: iterations, experiments, regret.

    python benchmarks/compare_seeds.py OLD.json [OLD2.json ...] --new NEW.json [NEW2.json ...]
    python benchmarks/compare_seeds.py OLD.json NEW.json

For each batch size, and all batch sizes pooled: the medians and means of both runs, in how many
seeds the new run is lower (better), equal or higher (worse) than the old one on the same seed,
and the two-sided sign test's p-value of those counts (ties dropped).  Several files on a side
are joined (for example seeds 0-29 and 30-59 run separately).
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from scipy.stats import binomtest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, nargs="+")
    ap.add_argument("--new", type=Path, nargs="+")
    args = ap.parse_args()
    if args.new is None:  # the two-file form: OLD NEW
        if len(args.old) != 2:
            ap.error("give OLD.json NEW.json, or OLD.json ... --new NEW.json ...")
        args.old, args.new = args.old[:1], args.old[1:]
    old, new = _runs(args.old), _runs(args.new)
    keys = sorted(set(old) & set(new))
    print(
        "batch  quantity     old median / mean    new median / mean   new lower / equal / higher"
        "   sign test p"
    )
    for b in [*sorted({k[1] for k in keys}), "all"]:
        mine = [k for k in keys if b == "all" or k[1] == b]
        for q in ("iterations", "evaluations", "regret"):
            a = [old[k][q] for k in mine if old[k][q] is not None and new[k][q] is not None]
            c = [new[k][q] for k in mine if old[k][q] is not None and new[k][q] is not None]
            diff = [y - x for x, y in zip(a, c, strict=True)]
            tol = 1e-9
            print(
                f"{b!s:>5}  {q:<11} {statistics.median(a):9.4g} / {statistics.mean(a):<9.4g}"
                f"  {statistics.median(c):9.4g} / {statistics.mean(c):<9.4g}"
                f"   {sum(x < -tol for x in diff):2d} / {sum(abs(x) <= tol for x in diff):2d} / "
                f"{sum(x > tol for x in diff):2d}  of {len(diff)} {'runs' if b == 'all' else 'seeds'}"
                f"   {_sign_test(sum(x < -tol for x in diff), sum(x > tol for x in diff)):.2g}"
            )


def _runs(paths: list[Path]) -> dict[tuple[int, int], dict]:
    out: dict[tuple[int, int], dict] = {}
    for path in paths:
        for r in json.loads(path.read_text())["runs"]:
            out[(r["seed"], r["batch_size"])] = r
    return out


def _sign_test(lower: int, higher: int) -> float:
    """Two-sided sign test of ``lower`` against ``higher`` (ties dropped), as the benchmark
    report computes it."""
    return binomtest(lower, lower + higher).pvalue if lower + higher else 1.0


if __name__ == "__main__":
    main()
