"""The benchmark's statistics: per-cell summaries, the paper's claims tested, Holm's correction.

A *cell* is a (strategy, batch size) pair; its runs are the seeds.  Summaries are medians and
interquartile ranges over the seeds.

**Pairing.** Strategies in :data:`SHARED_START` (the BO loops over the plant space) start a
seed from the same two Sobol designs, so two of their cells are compared *paired* on the seeds
both have: the sign test on the per-seed differences (ties dropped;
``scipy.stats.binomtest``).  The baseline (``doe-es``) and the joint strategy do not share that
start, so a comparison with them is *unpaired*: the Mann-Whitney U test over the two cells'
runs (``scipy.stats.mannwhitneyu``, two-sided), its effect the probability that a run of the
first cell is lower than one of the second (ties counted half).

**Multiplicity.** Every tested comparison of the claims table is one family: its p-values are
corrected by Holm's step-down method (:func:`holm`); the alternatives table is a second family.

**Verdicts**, from the corrected p at ``ALPHA = 0.05``: ``supported`` (significant in the
claimed direction), ``contradicted`` (significant in the opposite direction), or ``undecided``
with the number of seeds that would decide at the observed effect size
(:func:`seeds_to_decide`: 80 % power at the Bonferroni level ``ALPHA / m``, which Holm's first
step uses, so it is an upper bound for the later steps).

The paper's claims:

1. plant and control parameters converge within a few iterations;
2. larger batches need fewer iterations;
3. Bayesian optimization converges faster than the G-optimal DoE with extremum seeking;
4. larger batches cost less (Table 5).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .. import economics
from ..economics import dollars
from ..nested.strategies import STRATEGY_NAMES

__all__ = [
    "ALPHA",
    "METRICS",
    "SHARED_START",
    "alternatives",
    "cells_of",
    "claims",
    "compare",
    "holm",
    "paired",
    "seeds_to_decide",
    "summary_table",
    "unpaired",
    "verdict_table",
]

METRICS = (
    ("iterations", "outer iterations"),
    ("experiments", "plant designs built"),
    ("failures", "failed experiments"),
    ("inner_windows", "inner windows flown"),
    ("lab_hours", "lab hours"),
    ("regret", "regret"),
    ("priced_cost_usd", "priced cost"),
    ("wall_time_s", "wall time [s]"),
)

ALPHA = 0.05
#: power asked of :func:`seeds_to_decide`
POWER = 0.8
#: strategies whose runs with the same seed start from the same designs (paired comparisons)
SHARED_START = ("local-penalization", "qlognei", "thompson", "random")
#: most seeds :func:`seeds_to_decide` looks at
MAX_SEEDS = 100_000


def _order(key: tuple[str, int]) -> tuple[int, int]:
    s, b = key
    return (STRATEGY_NAMES.index(s) if s in STRATEGY_NAMES else 99, b)


def cells_of(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, int], list[Mapping[str, Any]]]:
    """The runs of each (strategy, batch size), sorted by seed, cells in report order."""
    out: dict[tuple[str, int], list[Mapping[str, Any]]] = {}
    for r in rows:
        if "error" in r:
            continue
        out.setdefault((r["strategy"], int(r["batch_size"])), []).append(r)
    return {k: sorted(out[k], key=lambda r: r["seed"]) for k in sorted(out, key=_order)}


def stats(values: Sequence[float | None]) -> dict[str, float | None]:
    """Median, quartiles, mean and count of the values that are not ``None``."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"median": None, "q1": None, "q3": None, "mean": None, "n": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {
        "median": float(med),
        "q1": float(q1),
        "q3": float(q3),
        "mean": float(v.mean()),
        "n": int(v.size),
    }


def summary_table(
    cells: Mapping[tuple[str, int], Sequence[Mapping[str, Any]]],
) -> list[dict[str, Any]]:
    """Median and IQR of every metric per cell, with the converged count."""
    out = []
    for (s, b), runs in cells.items():
        row: dict[str, Any] = {"strategy": s, "batch_size": b, "seeds": len(runs)}
        row["converged"] = sum(bool(r["converged"]) for r in runs)
        for key, _ in METRICS:
            row[key] = stats([r.get(key) for r in runs])
        out.append(row)
    return out


# ------------------------------------------------------------------------ tests
def _sign_test_n(pi: float, alpha: float, power: float) -> int | None:
    """Fewest non-tied pairs for which the two-sided sign test at ``alpha`` has ``power``
    when each pair favours one side with probability ``pi``; ``None`` beyond MAX_SEEDS."""
    from scipy.stats import binom

    if pi == 0.5:
        return None
    n = np.arange(1, MAX_SEEDS + 1)
    c = binom.ppf(alpha / 2, n, 0.5)
    c = np.where(binom.cdf(c, n, 0.5) > alpha / 2, c - 1, c)  # largest c with P(K<=c) <= a/2
    pw = binom.cdf(c, n, pi) + binom.sf(n - c - 1, n, pi)
    ok = np.flatnonzero((c >= 0) & (pw >= power))
    return int(n[ok[0]]) if ok.size else None


def seeds_to_decide(test: Mapping[str, Any], m: int = 1) -> int | None:
    """Seeds per cell that would give the test ``power`` 0.8 at level ``ALPHA / m`` if the
    effect were what was observed; ``None`` when the observed effect is nil (no number of
    seeds decides it) or more than ``MAX_SEEDS`` would be needed.

    Paired (sign test): the observed share of seeds favouring one side among those that differ,
    and the observed share of ties (which the test drops).  Unpaired (Mann-Whitney): Noether's
    formula ``n = (z_{1-a/2} + z_{power})^2 / (6 (P - 1/2)^2)`` per cell, ``P`` the observed
    probability that a run of the first cell is lower.

    >>> seeds_to_decide({"kind": "paired", "n": 20, "lower": 12, "equal": 5, "higher": 3})
    27
    >>> seeds_to_decide({"kind": "paired", "n": 20, "lower": 8, "equal": 4, "higher": 8}) is None
    True
    """
    alpha = ALPHA / max(int(m), 1)
    if test["kind"] == "paired":
        moved = test["lower"] + test["higher"]
        if moved == 0:
            return None
        n_pairs = _sign_test_n(test["lower"] / moved, alpha, POWER)
        if n_pairs is None:
            return None
        share_moved = moved / test["n"]
        need = math.ceil(n_pairs / share_moved)
        return need if need <= MAX_SEEDS else None
    from scipy.stats import norm

    p = test["p_lower"]
    if abs(p - 0.5) < 1e-12:
        return None
    z = norm.ppf(1 - alpha / 2) + norm.ppf(POWER)
    need = math.ceil(z**2 / (6 * (p - 0.5) ** 2))
    return need if need <= MAX_SEEDS else None


#: metrics where a run without a value did worst: a regret is missing when the run's
#: recommendation does not fly on the true cost (``bat-lab``), so it counts as the higher
WORST_WHEN_MISSING = ("regret",)


def _getter(
    a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], key: str
) -> Callable[[Mapping[str, Any]], float | None]:
    """A run's ``key`` as a float; a missing one is ``inf`` where it is the worst
    (:data:`WORST_WHEN_MISSING`, and only where some run has a value), else ``None``."""
    worst = key in WORST_WHEN_MISSING and any(r.get(key) is not None for r in [*a, *b])
    missing = math.inf if worst else None
    return lambda r: missing if r.get(key) is None else float(r[key])


def paired(
    a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], key: str
) -> dict[str, Any] | None:
    """Runs of cell ``a`` against cell ``b`` on metric ``key``, paired by seed (sign test).

    A missing regret (a recommendation that does not fly on the truth) is the higher of its
    pair (:data:`WORST_WHEN_MISSING`); the mean and median differences are over the pairs
    where both are finite."""
    from scipy.stats import binomtest

    get = _getter(a, b, key)
    bb = {r["seed"]: get(r) for r in b}
    pairs = [
        (x, bb[r["seed"]])
        for r in a
        if r["seed"] in bb and (x := get(r)) is not None and bb[r["seed"]] is not None
    ]
    if not pairs:
        return None
    lower = sum(x < y for x, y in pairs)
    higher = sum(x > y for x, y in pairs)
    equal = len(pairs) - lower - higher
    d = [x - y for x, y in pairs if math.isfinite(x) and math.isfinite(y)]
    p = binomtest(lower, lower + higher).pvalue if lower + higher else 1.0
    return {
        "kind": "paired",
        "n": len(pairs),
        "lower": lower,
        "equal": equal,
        "higher": higher,
        "mean_difference": float(np.mean(d)) if d else math.nan,
        "median_difference": float(np.median(d)) if d else math.nan,
        "p": float(p),
    }


def unpaired(
    a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], key: str
) -> dict[str, Any] | None:
    """Runs of cell ``a`` against cell ``b`` on metric ``key``, not paired (Mann-Whitney U;
    a missing regret is the worst, as in :func:`paired`)."""
    from scipy.stats import mannwhitneyu

    get = _getter(a, b, key)
    x = np.array([v for v in map(get, a) if v is not None], dtype=float)
    y = np.array([v for v in map(get, b) if v is not None], dtype=float)
    if x.size == 0 or y.size == 0:
        return None
    less = float(np.mean(x[:, None] < y[None, :]))
    ties = float(np.mean(x[:, None] == y[None, :]))
    p = 1.0 if np.all(x == x[0]) and np.all(y == x[0]) else mannwhitneyu(x, y).pvalue
    return {
        "kind": "unpaired",
        "n_a": int(x.size),
        "n_b": int(y.size),
        "p_lower": less + ties / 2,
        "median_a": float(np.median(x)),
        "median_b": float(np.median(y)),
        "median_difference": float(np.median(x) - np.median(y)),
        "p": float(p),
    }


def compare(
    cell_a: tuple[str, int],
    a: Sequence[Mapping[str, Any]],
    cell_b: tuple[str, int],
    b: Sequence[Mapping[str, Any]],
    key: str,
) -> dict[str, Any] | None:
    """:func:`paired` when both strategies share their start (:data:`SHARED_START`), else
    :func:`unpaired`."""
    if cell_a[0] in SHARED_START and cell_b[0] in SHARED_START:
        return paired(a, b, key)
    return unpaired(a, b, key)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given.

    The ``i``-th smallest of ``m`` p-values is multiplied by ``m - i + 1``, the running maximum
    taken so the order is kept, and capped at 1.  A hypothesis is rejected at level ``a`` when
    its adjusted p is below ``a`` (Holm, 1979).

    >>> holm([0.01, 0.04, 0.03, 0.005])
    [0.03, 0.06, 0.06, 0.02]
    """
    p = np.asarray(pvalues, dtype=float)
    m = len(p)
    out = np.empty(m)
    running = 0.0
    for rank, i in enumerate(np.argsort(p, kind="stable")):
        running = max(running, min(1.0, (m - rank) * float(p[i])))
        out[i] = running
    return [float(f"{float(x):.12g}") for x in out]  # 12 digits: 4e-17 stays 4e-17


def _lower(test: Mapping[str, Any]) -> bool:
    """Does the first cell come out lower?"""
    if test["kind"] == "paired":
        return test["lower"] > test["higher"]
    return test["p_lower"] > 0.5


def _decide(entries: list[dict[str, Any]]) -> None:
    """Holm-correct the tested entries (in place) and give each its verdict."""
    tested = [e for e in entries if e.get("test") is not None]
    for e, pa in zip(tested, holm([e["test"]["p"] for e in tested]), strict=True):
        t = e["test"]
        e["p_raw"], e["p_holm"] = t["p"], pa
        if pa < ALPHA:
            e["verdict"] = "supported" if _lower(t) == e["claimed_lower"] else "contradicted"
        else:
            n = seeds_to_decide(t, len(tested))
            e["seeds_to_decide"] = n
            e["verdict"] = (
                "undecided — the observed effect is nil: no number of seeds would decide"
                if n is None
                else f"undecided — about {n:,} seeds would decide at the observed effect size"
            )
    for e in entries:
        if e.get("test") is None and "verdict" not in e:
            e["verdict"] = "no data"


def _label(cell: tuple[str, int]) -> str:
    return f"{cell[0]} N={cell[1]}"


def _evidence(t: Mapping[str, Any] | None, what: str, a: str, b: str, money: bool) -> str:
    if t is None:
        return f"{what}: no common seeds"

    def num(x: float) -> str:
        return dollars(x, sign=True) if money else f"{x:+.3g}"

    if t["kind"] == "paired":
        return (
            f"{what}, {a} against {b}, paired by seed: lower in {t['lower']}, equal in "
            f"{t['equal']}, higher in {t['higher']} of {t['n']} seeds (mean difference "
            f"{num(t['mean_difference'])}; sign test)"
        )
    med = dollars if money else (lambda x: f"{x:.3g}")
    return (
        f"{what}, {a} ({t['n_a']} runs, median {med(t['median_a'])}) against {b} ({t['n_b']} "
        f"runs, median {med(t['median_b'])}), unpaired: a run of {a} is lower with probability "
        f"{t['p_lower']:.2f} (Mann-Whitney U)"
    )


def _effect(t: Mapping[str, Any] | None, money: bool) -> str:
    if t is None:
        return "-"
    if t["kind"] == "paired":
        d = dollars(t["mean_difference"], sign=True) if money else f"{t['mean_difference']:+.2g}"
        return f"lower in {t['lower']}, higher in {t['higher']} of {t['n']} (mean {d})"
    d = dollars(t["median_difference"], sign=True) if money else f"{t['median_difference']:+.2g}"
    return f"P(lower) = {t['p_lower']:.2f} (median {d})"


def claims(cells: Mapping[tuple[str, int], Sequence[Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """The paper's claims 1 to 4, each comparison with its test, Holm-corrected p and verdict."""
    out: list[dict[str, Any]] = []
    lp = {b: runs for (s, b), runs in cells.items() if s == "local-penalization"}
    # 1. convergence within a few iterations (a description, not a test)
    for b, runs in sorted(lp.items()):
        it = stats([r["iterations"] for r in runs])
        conv = sum(bool(r["converged"]) for r in runs)
        ok = conv >= 0.8 * len(runs) and it["median"] is not None and it["median"] <= 8
        out.append(
            {
                "claim": 1,
                "text": "plant and control parameters converge within a few iterations",
                "comparison": f"local-penalization N={b}",
                "test": None,
                "seeds": str(len(runs)),
                "verdict": "supported" if ok else "contradicted",
                "effect": f"{conv} of {len(runs)} converged; median {it['median']:g} iterations",
                "evidence": f"{conv} of {len(runs)} runs stopped by Eq. 24; outer iterations "
                f"median {it['median']:g} [IQR {it['q1']:g}-{it['q3']:g}] (the paper: 5 to 8)",
            }
        )

    def add(claim: int, text: str, ca: tuple[str, int], cb: tuple[str, int], key: str, what: str):
        t = compare(ca, cells[ca], cb, cells[cb], key)
        money = key == "priced_cost_usd"
        a, b = _label(ca), _label(cb)
        out.append(
            {
                "claim": claim,
                "text": text,
                "comparison": f"{a} against {b}: {what}",
                "metric": key,
                "test": t,
                "claimed_lower": True,
                "seeds": None
                if t is None
                else (str(t["n"]) if t["kind"] == "paired" else f"{t['n_a']} and {t['n_b']}"),
                "effect": _effect(t, money),
                "evidence": _evidence(t, what, a, b, money),
            }
        )

    lp1 = ("local-penalization", 1)
    if lp1 in cells:
        for b in sorted(x for x in lp if x > 1):
            add(2, "larger batches need fewer outer iterations", ("local-penalization", b), lp1,
                "iterations", "outer iterations")  # fmt: skip
        for b in sorted(x for x in lp if x > 1):
            add(4, "larger batches cost less (Table 5)", ("local-penalization", b), lp1,
                "priced_cost_usd", "priced cost")  # fmt: skip
            paper = economics.PAPER_TABLE5.get(b)
            if paper:
                out[-1]["evidence"] += (
                    f"; Table 5: ${paper:,} against ${economics.PAPER_TABLE5[1]:,}"
                )
    doe = sorted(b for (s, b) in cells if s == "doe-es")
    for bd in doe:
        for b in sorted(lp):
            for key, what in (
                ("iterations", "outer iterations"),
                ("experiments", "plant designs built"),
                ("regret", "regret at the stop"),
            ):
                add(3, "BO converges faster than the G-optimal DoE with extremum seeking",
                    ("local-penalization", b), ("doe-es", bd), key, what)  # fmt: skip
    _decide(out)
    return out


def alternatives(
    cells: Mapping[tuple[str, int], Sequence[Mapping[str, Any]]],
) -> list[dict[str, Any]]:
    """Local penalization against every other strategy at the same batch size (one family)."""
    out = []
    for (s, b), runs in cells.items():
        if s == "local-penalization" or ("local-penalization", b) not in cells:
            continue
        base = cells[("local-penalization", b)]
        for key in ("regret", "priced_cost_usd", "experiments", "failures"):
            t = compare(("local-penalization", b), base, (s, b), runs, key)
            money = key == "priced_cost_usd"
            out.append(
                {
                    "comparison": f"local-penalization N={b} against {s} N={b}",
                    "other": s,
                    "metric": key,
                    "test": t,
                    "claimed_lower": True,
                    "effect": _effect(t, money),
                    "evidence": _evidence(t, dict(METRICS)[key], "LP", s, money),
                }
            )
    _decide(out)
    for e in out:
        v = e["verdict"]
        e["verdict"] = (
            "local penalization lower"
            if v == "supported"
            else f"{e['other']} lower"
            if v == "contradicted"
            else v
        )
    return out


def verdict_table(claims_: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per claim comparison: claim, comparison, verdict, effect, seeds (the report's
    opening table)."""
    return [
        {
            "claim": f"{c['claim']}. {c['text']}",
            "comparison": c["comparison"],
            "verdict": c["verdict"],
            "effect": c["effect"],
            "seeds": c["seeds"],
            "p_raw": c.get("p_raw"),
            "p_holm": c.get("p_holm"),
        }
        for c in claims_
    ]
