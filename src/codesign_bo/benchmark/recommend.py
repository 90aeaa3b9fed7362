"""What a lab should order: the cheapest strategy and batch size that reaches a target regret.

A lab does not know the optimum J*: it runs a campaign to the strategy's own stop rule, pays all
of it, and builds the design (and control setting) the strategy *recommends* at the stop.  So
for one cell (strategy, batch size), each seed is one campaign with two outcomes:

* its **priced cost at the stop** (Eq. 46 to 50 over every iteration it ran,
  ``priced_cost_usd``);
* the **true regret of its recommendation** (:func:`recommended_regret`): the cost of the
  recommended design minus J*; infinite when the campaign recommends nothing (no design flew).

Per cell: the expected cost at the stop (mean over seeds), ``P(reach)`` = the fraction of
campaigns whose recommendation is within ``target`` of J*, and the median and 90th percentile
of the regret, each with a 95 % bootstrap percentile interval (seeds resampled with replacement,
``n_boot`` times, each cell on its own).  An interval reaching an infinite regret is
*unbounded* (printed so; ``null`` in JSON).  The recommendation is the cheapest cell (expected
cost at the stop) whose ``P(reach)`` is at least ``confidence``; none when no cell is.

The cost of the first iteration whose best-so-far regret reached the target is shown only as a
*hindsight* column (``hindsight_first_reach_usd``): it needs J*, which a lab does not have.

>>> runs = [{"strategy": "a", "batch_size": 1, "seed": s, "priced_cost_usd": 9.0,
...          "regret": 0.05 if s < 4 else 0.5} for s in range(5)]
>>> cell = cell_summary(runs, 0.1, n_boot=200)
>>> cell["p_reach"], cell["expected_cost_usd"], cell["regret_median"]
(0.8, 9.0, 0.05)
>>> recommend(runs, 0.1, confidence=0.8, n_boot=200)["best"]["strategy"]
'a'
>>> recommend(runs, 0.1, confidence=0.9, n_boot=200)["best"] is None
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "CONFIDENCE",
    "cell_summary",
    "first_reach_cost",
    "format_interval",
    "recommend",
    "recommended_regret",
    "render_text",
]

#: default confidence: a cell is recommended when at least this fraction of its campaigns reach
CONFIDENCE = 0.8


def recommended_regret(run: Mapping[str, Any]) -> float:
    """The true regret of what the run recommends at its stop (``inf`` when it recommends nothing).

    A run's ``recommended`` record (``{"design", "control", "cost", "regret", "rule"}``, made by
    :func:`codesign_bo.benchmark.tasks.recommendation_of`) is used when present; older stored
    runs have only ``regret``, the regret of their best reported design, which is what every
    strategy recommends today.
    """
    rec = run.get("recommended")
    regret = rec.get("regret") if isinstance(rec, Mapping) else run.get("regret")
    return math.inf if regret is None else float(regret)


def first_reach_cost(run: Mapping[str, Any], target: float) -> float | None:
    """Hindsight: the priced cost up to the first iteration whose best-so-far regret was within
    ``target`` (``None`` if none was).  Needs J*, so no lab could stop there."""
    for t in run.get("trace", []):
        if t.get("regret") is not None and t["regret"] <= target:
            return float(t["usd"])
    return None


def _quantiles(v: np.ndarray, q: float) -> np.ndarray:
    """The ``q`` quantile along the last axis, interpolated linearly between order statistics
    (numpy's default), where a value may be ``inf``: between a finite value and ``inf`` the
    quantile is ``inf`` unless it falls exactly on the finite one."""
    s = np.sort(np.asarray(v, dtype=float), axis=-1)
    n = s.shape[-1]
    h = (n - 1) * q
    lo = int(math.floor(h))
    hi = min(lo + 1, n - 1)
    t = h - lo
    a, b = s[..., lo], s[..., hi]
    with np.errstate(invalid="ignore"):
        mid = np.where(np.isinf(b), np.inf, a + (b - a) * t)
    return a if t == 0 else mid


def _quantile(v: np.ndarray, q: float) -> float:
    return float(_quantiles(v, q))


def _interval(samples: np.ndarray) -> list[float]:
    return [_quantile(samples, 0.025), _quantile(samples, 0.975)]


def cell_summary(
    runs: Sequence[Mapping[str, Any]], target: float, *, n_boot: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """The statistics of one cell's campaigns at their stops (module docstring)."""
    cost = np.array([float(r["priced_cost_usd"]) for r in runs], dtype=float)
    regret = np.array([recommended_regret(r) for r in runs], dtype=float)
    reach = regret <= target
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(runs), size=(int(n_boot), len(runs)))
    boot_cost = cost[idx].mean(axis=1)
    boot_reach = reach[idx].mean(axis=1)
    boot_med = _quantiles(regret[idx], 0.5)
    boot_p90 = _quantiles(regret[idx], 0.9)
    hits = [c for c in (first_reach_cost(r, target) for r in runs) if c is not None]
    return {
        "seeds": len(runs),
        "reached": int(reach.sum()),
        "expected_cost_usd": float(cost.mean()),
        "expected_cost_ci95_usd": _interval(boot_cost),
        "p_reach": float(reach.mean()),
        "p_reach_ci95": _interval(boot_reach),
        "regret_median": _quantile(regret, 0.5),
        "regret_median_ci95": _interval(boot_med),
        "regret_p90": _quantile(regret, 0.9),
        "regret_p90_ci95": _interval(boot_p90),
        "hindsight_first_reach_usd": float(np.mean(hits)) if hits else None,
    }


def recommend(
    rows: Sequence[Mapping[str, Any]],
    target: float,
    *,
    confidence: float = CONFIDENCE,
    n_boot: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """Every cell's :func:`cell_summary` and the cheapest cell with ``P(reach) >= confidence``.

    Cells are listed cheapest first.  Infinite values (an unbounded interval, a regret when no
    design flew) stay ``inf`` here; :func:`to_json` writes them as ``null``.
    """
    cells: dict[tuple[str, int], list[Mapping[str, Any]]] = {}
    for r in rows:
        if "error" not in r:
            cells.setdefault((r["strategy"], int(r["batch_size"])), []).append(r)
    table = []
    for j, (s, b) in enumerate(sorted(cells)):
        runs = sorted(cells[(s, b)], key=lambda r: r["seed"])
        table.append(
            {
                "strategy": s,
                "batch_size": b,
                **cell_summary(runs, target, n_boot=n_boot, seed=seed + j),
            }
        )
    table.sort(key=lambda c: (c["expected_cost_usd"], c["strategy"], c["batch_size"]))
    ok = [c for c in table if c["p_reach"] >= confidence]
    best = ok[0] if ok else None
    return {
        "target_regret": float(target),
        "confidence": float(confidence),
        "n_boot": int(n_boot),
        "best": None
        if best is None
        else {
            "strategy": best["strategy"],
            "batch_size": best["batch_size"],
            "expected_cost_usd": best["expected_cost_usd"],
            "p_reach": best["p_reach"],
        },
        "cells": table,
    }


def to_json(obj: Any) -> Any:
    """``obj`` with every infinite float replaced by ``None`` (JSON has no infinity)."""
    if isinstance(obj, float):
        return None if math.isinf(obj) else obj
    if isinstance(obj, Mapping):
        return {k: to_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_json(v) for v in obj]
    return obj


def _fmt(x: float, kind: str) -> str:
    if math.isinf(x):
        return "unbounded"
    if kind == "usd":
        return f"${x:,.0f}"
    if kind == "p":
        return f"{x:.2f}"
    return f"{x:.3g}"


def format_interval(ci: Sequence[float], kind: str = "") -> str:
    """``[a, b]`` in the unit of ``kind`` (``usd``, ``p`` or a regret); an infinite bound is
    printed as ``unbounded``.

    >>> format_interval([1010.0, float("inf")], "usd")
    '[$1,010, unbounded]'
    """
    return f"[{_fmt(ci[0], kind)}, {_fmt(ci[1], kind)}]"


def render_text(out: Mapping[str, Any]) -> str:
    """The recommendation as a plain-text table (what ``codesign-bo recommend`` prints)."""
    lines = [
        f"target regret {out['target_regret']:.4g}; confidence {out['confidence']:g}; "
        f"{out['n_boot']} bootstrap resamples over seeds; 95 % intervals in brackets",
        "each campaign runs to its own stop and pays all of it; regret is that of the design "
        "it recommends at the stop",
        "",
    ]
    table = [
        ["strategy", "N", "seeds", "cost at the stop", "P(reach)", "median regret",
         "90th pct regret", "hindsight $"]
    ]  # fmt: skip
    for c in out["cells"]:
        hind = c["hindsight_first_reach_usd"]
        table.append(
            [
                c["strategy"],
                str(c["batch_size"]),
                str(c["seeds"]),
                _fmt(c["expected_cost_usd"], "usd")
                + " "
                + format_interval(c["expected_cost_ci95_usd"], "usd"),
                _fmt(c["p_reach"], "p") + " " + format_interval(c["p_reach_ci95"], "p"),
                _fmt(c["regret_median"], "") + " " + format_interval(c["regret_median_ci95"]),
                _fmt(c["regret_p90"], "") + " " + format_interval(c["regret_p90_ci95"]),
                "-" if hind is None else _fmt(hind, "usd"),
            ]
        )
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    right = {1, 2, 7}  # numbers alone: right-aligned
    for row in table:
        cells = [
            v.rjust(w) if i in right else v.ljust(w)
            for i, (v, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
    lines.append("")
    lines.append(
        "hindsight $: mean priced cost up to the first iteration within the target, over the "
        "campaigns that got there (needs J*: no lab can stop there)"
    )
    b = out["best"]
    lines.append(
        f"recommendation: none of the cells reaches regret {out['target_regret']:.4g} in at "
        f"least {out['confidence']:.0%} of its campaigns"
        if b is None
        else f"recommendation: {b['strategy']} with batch size {b['batch_size']}: "
        f"{_fmt(b['expected_cost_usd'], 'usd')} expected per campaign, its recommendation "
        f"within regret {out['target_regret']:.4g} in {b['p_reach']:.0%} of campaigns"
    )
    return "\n".join(lines) + "\n"
