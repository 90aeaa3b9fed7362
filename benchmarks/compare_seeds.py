"""Two runs of ``reproduce_seeds.py`` compared seed by seed: iterations, experiments, regret.

    python benchmarks/compare_seeds.py OLD.json NEW.json

For each batch size: the medians and means of both runs, and in how many seeds the new run is
lower (better), equal or higher (worse) than the old one on the same seed.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    args = ap.parse_args()
    old = {(r["seed"], r["batch_size"]): r for r in json.loads(args.old.read_text())["runs"]}
    new = {(r["seed"], r["batch_size"]): r for r in json.loads(args.new.read_text())["runs"]}
    keys = sorted(set(old) & set(new))
    print("batch  quantity     old median / mean    new median / mean   new lower / equal / higher")
    for b in sorted({k[1] for k in keys}):
        mine = [k for k in keys if k[1] == b]
        for q in ("iterations", "evaluations", "regret"):
            a = [old[k][q] for k in mine if old[k][q] is not None and new[k][q] is not None]
            c = [new[k][q] for k in mine if old[k][q] is not None and new[k][q] is not None]
            diff = [y - x for x, y in zip(a, c, strict=True)]
            tol = 1e-9
            print(
                f"{b:>5}  {q:<11} {statistics.median(a):9.4g} / {statistics.mean(a):<9.4g}"
                f"  {statistics.median(c):9.4g} / {statistics.mean(c):<9.4g}"
                f"   {sum(x < -tol for x in diff):2d} / {sum(abs(x) <= tol for x in diff):2d} / "
                f"{sum(x > tol for x in diff):2d}  of {len(diff)} seeds"
            )


if __name__ == "__main__":
    main()
