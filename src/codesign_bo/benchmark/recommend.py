"""Which strategy and batch size reach a target regret at the lowest expected priced cost.

For one cell (strategy, batch size) each seed is one campaign: it *reaches* the target when its
best-so-far regret falls to ``target`` or below, at the priced cost (Eq. 46 to 50) of the
iterations run until then; otherwise it costs its whole priced cost and a new campaign must be
started.  With ``p`` the fraction of campaigns that reach the target, ``c_hit`` the mean cost of
those that do and ``c_miss`` the mean cost of those that do not, a lab that repeats independent
campaigns until one reaches the target pays on average (the number of misses before the first
hit is geometric with mean ``(1 - p) / p``)::

    E[cost] = c_hit + c_miss (1 - p) / p          (infinite when p = 0).

The uncertainty is a bootstrap over seeds: each cell's seeds are resampled with replacement
``n_boot`` times; for each resample the cheapest cell is found.  The recommendation is the cell
with the lowest point estimate, with a 95 % percentile interval of its expected cost and the
fraction of resamples in which each cell is the cheapest.

>>> runs = [
...     {"strategy": "a", "batch_size": 1, "seed": s, "priced_cost_usd": 9.0,
...      "trace": [{"usd": 4.0, "regret": 1.0}, {"usd": 9.0, "regret": 0.05}]}
...     for s in range(5)
... ]
>>> expected_cost(runs, 0.1)
9.0
>>> expected_cost(runs, 0.01)
inf
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["cost_to_target", "expected_cost", "recommend"]


def cost_to_target(run: Mapping[str, Any], target: float) -> tuple[bool, float]:
    """(reached, dollars): the cost when the run first reached ``target``, else its whole cost."""
    for t in run.get("trace", []):
        if t.get("regret") is not None and t["regret"] <= target:
            return True, float(t["usd"])
    return False, float(run["priced_cost_usd"])


def _expected(hits: np.ndarray, costs: np.ndarray) -> float:
    p = float(hits.mean()) if hits.size else 0.0
    if p == 0.0:
        return math.inf
    c_hit = float(costs[hits].mean())
    c_miss = float(costs[~hits].mean()) if (~hits).any() else 0.0
    return c_hit + c_miss * (1.0 - p) / p


def expected_cost(runs: Sequence[Mapping[str, Any]], target: float) -> float:
    """Expected priced cost of reaching ``target`` by repeating campaigns (module docstring)."""
    pairs = [cost_to_target(r, target) for r in runs]
    hits = np.array([h for h, _ in pairs], dtype=bool)
    costs = np.array([c for _, c in pairs], dtype=float)
    return _expected(hits, costs)


def recommend(
    rows: Sequence[Mapping[str, Any]], target: float, *, n_boot: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """The cheapest cell to reach ``target``, with bootstrap uncertainty (module docstring)."""
    cells: dict[tuple[str, int], list[Mapping[str, Any]]] = {}
    for r in rows:
        if "error" not in r:
            cells.setdefault((r["strategy"], int(r["batch_size"])), []).append(r)
    keys = sorted(cells)
    data = {}
    for k in keys:
        pairs = [cost_to_target(r, target) for r in cells[k]]
        data[k] = (
            np.array([h for h, _ in pairs], dtype=bool),
            np.array([c for _, c in pairs], dtype=float),
        )
    point = {k: _expected(*data[k]) for k in keys}
    rng = np.random.default_rng(seed)
    boot = np.empty((n_boot, len(keys)))
    for i in range(n_boot):
        for j, k in enumerate(keys):
            hits, costs = data[k]
            idx = rng.integers(0, len(hits), len(hits))
            boot[i, j] = _expected(hits[idx], costs[idx])
    wins = np.zeros(len(keys))
    for i in range(n_boot):
        row = boot[i]
        if np.isfinite(row).any():
            wins[int(np.argmin(row))] += 1
    best = min(keys, key=lambda k: (point[k], k)) if keys else None
    table = []
    for j, k in enumerate(keys):
        hits, costs = data[k]
        finite = boot[:, j][np.isfinite(boot[:, j])]
        table.append(
            {
                "strategy": k[0],
                "batch_size": k[1],
                "seeds": int(hits.size),
                "reached": int(hits.sum()),
                "expected_cost_usd": point[k],
                "ci95_usd": [float(np.percentile(finite, 2.5)), float(np.percentile(finite, 97.5))]
                if finite.size
                else None,
                "p_finite": float(finite.size / n_boot),
                "p_best": float(wins[j] / n_boot),
            }
        )
    table.sort(key=lambda r: (r["expected_cost_usd"], r["strategy"], r["batch_size"]))
    return {
        "target_regret": float(target),
        "best": None
        if best is None or not math.isfinite(point[best])
        else {
            "strategy": best[0],
            "batch_size": best[1],
            "expected_cost_usd": point[best],
        },
        "cells": table,
        "n_boot": n_boot,
    }
