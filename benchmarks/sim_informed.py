"""Simulation-informed co-design on the virtual water channel, against lab-only and sim-only.

    python benchmarks/sim_informed.py [--parts codesign,windows] [--seeds 0-2] [--workers 2]
        [--arms sim-informed,ar1,local-penalization,sim-transfer] [--mismatch default]
        [--batch-size 4] [--designs 12] [--out benchmarks/results/sim_informed.json]

``codesign``: each arm runs on ``bat-lab`` (:class:`~codesign_bo.plants.bat.lab.BatLabPlant`
at the mismatch level, rig seed 0, the paper's study settings, noise-aware loops) with the BAT
model (:class:`~codesign_bo.plants.bat.BATPlant`) as the simulator, one task per (arm, seed),
the same batch size for all; the metrics are the benchmark's
(:func:`codesign_bo.benchmark.tasks.metrics_of`: prototypes built, Table 5's priced cost at the
stop, the regret of the recommendation on the rig's true cost against J*_rig of the level).
Arms: ``ar1`` (``sim-informed`` with its default model, autoregressive, rho fitted),
``prior-mean`` (``sim-informed`` with the simulator as the prior mean), ``local-penalization``
(lab only), ``sim-transfer``.

``windows``: windows per rig flight with the warm start against without, on the same designs
(of ``--flights`` scrambled Sobol plant designs, those the simulator flies), the same flight
of each (same turbulence and camera noise), each arm with the run settings' inner loop
(noise-aware, with the confirmation window); also the rig's true cost of the setting each
arm chose.

Results are appended per task to the JSON file as they finish (``--resume`` keeps those there).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

#: arm: (strategy, the SimulatorSettings it changes; None: no simulator).  Every arm with a
#: simulator flies its warm-started rig flights to the study's 0.1 % (``warm_epsilon=None``)
#: and simulates ``--designs`` designs first unless it says otherwise, so that the stored arms
#: keep their meaning whatever the strategy's defaults become.  ``ar1`` is sim-informed as it
#: was before warm_epsilon = 0.01 became its default; the ``-n2`` arms as it stopped before
#: n = 1 did; ``ar1-ms-best`` recommends (and stops) on the multi-source posterior instead of
#: the rig-only GP; ``ar1-opt`` runs the paper's loop in the simulator first (its first
#: prototype is sim-transfer's); ``ar1-eps01`` is the default before 48 designs first (warm
#: rig flights to 1 %); ``ar1-eps01-d48`` also simulates 48 designs first,
#: ``ar1-eps01-d48-untrust`` is the default (48 first, then 12 once the first prototypes
#: disagree), ``ar1-eps01-opt`` also optimizes the simulator first, ``ar1-eps01-n2`` stops by
#: the paper's n = 2, ``ar1-eps01-d48-untrust-opt`` is the default with the simulator's own
#: optimum searched once the first prototypes agree (``trusted_optimum``, 64 windows).  Every
#: arm keeps all its simulated designs unless it says otherwise, and searches no optimum.
ARMS: dict[str, tuple[str, dict[str, Any] | None]] = {
    "ar1": ("sim-informed", {"model": "ar1", "convergence_n": 1}),
    "ar1-ms-best": (
        "sim-informed",
        {"model": "ar1", "convergence_n": 1, "best_on": "multi-source"},
    ),
    "ar1-opt": ("sim-informed", {"model": "ar1", "convergence_n": 1, "phase": "optimize"}),
    "ar1-eps01": ("sim-informed", {"model": "ar1", "convergence_n": 1, "warm_epsilon": 0.01}),
    "ar1-eps01-d48": (
        "sim-informed",
        {"model": "ar1", "convergence_n": 1, "warm_epsilon": 0.01, "designs": 48},
    ),
    "ar1-eps01-opt": (
        "sim-informed",
        {"model": "ar1", "convergence_n": 1, "warm_epsilon": 0.01, "phase": "optimize"},
    ),
    "ar1-eps01-trust": (
        "sim-informed",
        {"model": "ar1", "convergence_n": 1, "warm_epsilon": 0.01, "trusted_designs": 48},
    ),
    "ar1-eps01-d48-untrust": (
        "sim-informed",
        {
            "model": "ar1",
            "convergence_n": 1,
            "warm_epsilon": 0.01,
            "designs": 48,
            "untrusted_designs": 12,
        },
    ),
    "ar1-eps01-d48-untrust-opt": (
        "sim-informed",
        {
            "model": "ar1",
            "convergence_n": 1,
            "warm_epsilon": 0.01,
            "designs": 48,
            "untrusted_designs": 12,
            "trusted_optimum": 64,
        },
    ),
    "ar1-n2": ("sim-informed", {"model": "ar1", "convergence_n": None}),
    "ar1-eps01-n2": (
        "sim-informed",
        {"model": "ar1", "convergence_n": None, "warm_epsilon": 0.01},
    ),
    "prior-mean": ("sim-informed", {"model": "prior-mean", "convergence_n": 1}),
    "prior-mean-n2": ("sim-informed", {"model": "prior-mean", "convergence_n": None}),
    "local-penalization": ("local-penalization", None),
    "sim-transfer": ("sim-transfer", {"model": "prior-mean", "convergence_n": 1}),
}


class LevelProblem:
    """``bat-lab`` at a mismatch level: its plant, J*_rig and the rig's true cost there."""

    def __init__(self, level: str) -> None:
        from codesign_bo.benchmark.problems import load_problem
        from codesign_bo.plants.bat import load_rig_truth

        self.base = load_problem("bat-lab")
        self.level = level
        self.optimum_cost = load_rig_truth(level)["optimum"]["J"]
        self.has_true_cost = True
        self.schedule = self.base.schedule

    def plant(self) -> Any:
        from codesign_bo.plants.bat import BatLabPlant, RigProfile

        return BatLabPlant(RigProfile.for_level(self.level), theta_sp_start=10.0)

    def true_cost(self, design: dict[str, float], control: dict[str, float]) -> float | None:
        from codesign_bo.plants.bat import true_cost

        s = self.schedule
        est = true_cost(
            design, control, level=self.level, settle_s=s.settle_s, perform_s=s.perform_s
        )
        return est["J"]

    def cost_parameters(self, joint: bool) -> Any:
        return self.base.cost_parameters(joint)


def arm_codesign(
    arm: str,
    seed: int,
    level: str,
    batch_size: int,
    designs: int,
    *,
    store: Any = None,
) -> tuple[LevelProblem, Any]:
    """The task of one (arm, seed) at ``level``: its problem and its ``NestedCoDesign`` (run
    ``<arm>/s<seed>``, in ``store`` if given)."""
    from codesign_bo.nested.codesign import NestedCoDesign
    from codesign_bo.nested.simulation import SimulatorSettings
    from codesign_bo.nested.strategies import get_strategy

    problem = LevelProblem(level)
    name, changes = ARMS[arm]
    sim = None
    if changes is not None:  # an arm's warm flights: the study's, unless it says otherwise
        base = {
            "designs": designs,
            "warm_epsilon": None,
            "untrusted_designs": None,
            "trusted_optimum": None,
        }
        sim = SimulatorSettings(**(base | changes))
    codesign = NestedCoDesign(
        problem.plant(),
        settings=problem.base.codesign_settings(batch_size, seed),
        executor="serial",
        select_on_executor=False,
        strategy=get_strategy(name, simulator=sim),
        run_name=f"{arm}/s{seed}",
        simulator=problem.base.simulator() if sim else None,
        store=store,
    )
    return problem, codesign


def run_arm(arm: str, seed: int, level: str, batch_size: int, designs: int) -> dict[str, Any]:
    """One (arm, seed) run to its stop; its metrics."""
    import warnings

    warnings.filterwarnings("ignore")
    from codesign_bo.benchmark.tasks import metrics_of
    from codesign_bo.nested.codesign import Callbacks

    t0 = time.perf_counter()
    problem, codesign = arm_codesign(arm, seed, level, batch_size, designs)
    windows = [0]

    def on_evaluation(e: Any, res: dict[str, Any]) -> None:
        windows[0] += len(res.get("windows") or [])

    result = codesign.run(callbacks=Callbacks(on_evaluation=on_evaluation))
    out = metrics_of(result, problem, False, windows=windows[0])
    out.update(arm=arm, seed=seed, level=level, batch_size=batch_size)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def fly_pair(
    index: int,
    design: dict[str, float],
    level: str,
    inner_epsilon: float | None = None,
    max_windows: int | None = None,
) -> dict[str, Any]:
    """One design flown on the rig cold and warm-started (same flight: same turbulence);
    ``inner_epsilon``: the inner loop's relative Eq. 24 tolerance instead of the study's;
    ``max_windows``: the rig flights' budget of windows (the experiment cut short; the
    simulated flight keeps the study's)."""
    import warnings

    warnings.filterwarnings("ignore")
    from dataclasses import replace

    from codesign_bo.benchmark.problems import load_problem
    from codesign_bo.nested.codesign import evaluate_design
    from codesign_bo.nested.simulation import evaluate_with_simulator

    problem = load_problem("bat-lab")
    lp = LevelProblem(level)
    settings = problem.codesign_settings(4, index).with_spaces(lp.plant())
    rig = settings  # the rig flights' inner loop (the simulated flight keeps the study's)
    if inner_epsilon is not None:
        rig = replace(
            settings, inner_convergence=replace(settings.inner_convergence, epsilon=inner_epsilon)
        )

    if max_windows is not None:
        rig = replace(rig, max_windows=max_windows)
    tuner = replace(rig, noise_aware=True, confirm_window=True).inner_tuner(0, index)
    sim_tuner = replace(settings, noise_aware=False, confirm_window=False).inner_tuner(0, index)

    class Flight:  # the same flight of the prototype for both arms
        def __init__(self) -> None:
            self.rig = lp.plant()
            self.plant_space, self.control_space = self.rig.plant_space, self.rig.control_space

        def as_built(self, d: dict[str, float]) -> dict[str, float]:
            return self.rig.as_built(d)

        def start(self, d: dict[str, float]) -> Any:
            return self.rig.start(d, flight=0)

    warm = evaluate_with_simulator(Flight(), problem.simulator(), design, tuner, sim_tuner)
    if not warm["simulated"]["warm_start"]:  # the simulator does not fly it: nothing to compare
        return {"index": index, "design": design, "skipped": "the simulator does not fly it"}
    cold = evaluate_design(Flight(), design, tuner)

    def summary(out: dict[str, Any]) -> dict[str, Any]:
        truth = None
        if out.get("best_control"):
            truth = lp.true_cost(design, out["best_control"])
        return {
            "windows": len(out.get("windows") or []),
            # windows the rig crashed in (slack tether, divergence): each a relaunch
            "crashes": sum(not w.get("success") for w in out.get("windows") or []),
            "success": bool(out.get("success")),
            "best_control": out.get("best_control"),
            "best_cost": out.get("best_cost"),
            "true_cost": truth,
            "stop_reason": out.get("stop_reason"),
        }

    return {
        "index": index,
        "design": design,
        "cold": summary(cold),
        "warm": summary(warm),
        "simulated": warm.get("simulated"),
    }


def code_version() -> str:
    """The checkout's commit, with ``+dirty`` when ``src/`` has uncommitted changes: each
    stored run says which code made it (``unknown`` outside a git checkout)."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src"], cwd=root, capture_output=True, text=True
        )
    except OSError:
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def _median(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def _mean_known(xs: list[float | None]) -> float | None:
    known = [x for x in xs if x is not None]
    return statistics.fmean(known) if known else None


def summarize(results: dict[str, Any]) -> dict[str, Any]:
    """Per arm: prototypes, priced cost, regret, windows per flight (medians and counts)."""
    out: dict[str, Any] = {}
    runs = results.get("runs", [])
    for arm in dict.fromkeys(r["arm"] for r in runs):
        rs = [r for r in runs if r["arm"] == arm and "error" not in r]
        regrets = [r["regret"] for r in rs if r["regret"] is not None]
        wpf = [w for r in rs for w in (r.get("simulations") or {}).get("windows_per_flight", [])]
        if not any(r.get("simulations") for r in rs):  # lab-only: the windows over prototypes
            wpf = [r["inner_windows"] / r["experiments"] for r in rs if r["experiments"]]
        j_star = LevelProblem(rs[0].get("level", "default")).optimum_cost if rs else None
        out[arm] = {
            "seeds": len(rs),
            "prototypes_median": _median([r["experiments"] for r in rs]),
            "failed_median": _median([r["failures"] for r in rs]),
            "priced_cost_median": _median([r["priced_cost_usd"] for r in rs]),
            # a recommendation that does not fly is the worst (as codesign-bo recommend has it)
            "regret_median": _median(
                [math.inf if r["regret"] is None else r["regret"] for r in rs]
            ),
            "regret_median_flown": _median(regrets),
            "regret_mean": statistics.fmean(regrets) if regrets else None,
            "does_not_fly": sum(r["regret"] is None for r in rs),
            "within_1pct": sum(
                r["regret"] is not None and j_star and r["regret"] <= 0.01 * j_star for r in rs
            ),
            "windows_per_flight_mean": statistics.fmean(wpf) if wpf else None,
            "inner_windows_median": _median([r["inner_windows"] for r in rs]),
            "wall_time_s_mean": statistics.fmean([r["wall_time_s"] for r in rs]) if rs else None,
        }
    pairs = [p for p in results.get("flights", []) if "skipped" not in p]
    if pairs:
        cold = [p["cold"]["windows"] for p in pairs]
        warm = [p["warm"]["windows"] for p in pairs]
        out["windows"] = {
            "designs": len(pairs),
            "cold_mean": statistics.fmean(cold),
            "warm_mean": statistics.fmean(warm),
            "ratio": statistics.fmean(warm) / statistics.fmean(cold),
            "fewer": sum(w < c for w, c in zip(warm, cold, strict=True)),
            "more": sum(w > c for w, c in zip(warm, cold, strict=True)),
            "crashes_cold_mean": _mean_known([p["cold"].get("crashes") for p in pairs]),
            "crashes_warm_mean": _mean_known([p["warm"].get("crashes") for p in pairs]),
            "sessions_ended_by_crashes_cold": sum(
                str(p["cold"].get("stop_reason")).startswith("session failed") for p in pairs
            ),
            "sessions_ended_by_crashes_warm": sum(
                str(p["warm"].get("stop_reason")).startswith("session failed") for p in pairs
            ),
            "true_cost_cold_mean": _mean_known([p["cold"]["true_cost"] for p in pairs]),
            "true_cost_warm_mean": _mean_known([p["warm"]["true_cost"] for p in pairs]),
            "warm_better_true_cost": sum(
                (p["warm"]["true_cost"] or math.inf) < (p["cold"]["true_cost"] or math.inf)
                for p in pairs
            ),
            "cold_better_true_cost": sum(
                (p["cold"]["true_cost"] or math.inf) < (p["warm"]["true_cost"] or math.inf)
                for p in pairs
            ),
        }
    return out


def windows_against(results: dict[str, Any], baseline: dict[str, Any]) -> str:
    """The warm-started flights of ``results`` (a windows part, e.g. at a smaller
    ``--max-windows``) against the cold and warm flights of ``baseline`` (the study's), design
    by design (the same designs and the same flights: ``simulated_designs(..., 101)``): windows
    flown and the rig's true cost of the chosen setting, with the sign test on the true cost
    (a setting that does not fly on the truth is the higher)."""
    from codesign_bo.benchmark.statistics import paired as sign_test
    from codesign_bo.benchmark.statistics import seeds_to_decide

    def flights(res: dict[str, Any], which: str) -> list[dict[str, Any]]:
        return [
            {"seed": p["index"], "windows": p[which]["windows"], "regret": p[which]["true_cost"]}
            for p in res.get("flights", [])
            if "skipped" not in p
        ]

    mine = flights(results, "warm")
    common = {f["seed"] for f in mine}
    lines = [
        "| the warm-started flights here against | designs | windows, this / that (mean) | ratio "
        "| true cost, this / that (mean of those both fly) | lower / higher (sign test p) "
        "| designs to decide |",
        "|---|---|---|---|---|---|---|",
    ]
    for other in ("cold", "warm"):
        theirs = [f for f in flights(baseline, other) if f["seed"] in common]
        test = sign_test(mine, theirs, "regret")
        if test is None:
            continue
        both = {f["seed"] for f in theirs}
        a = [f for f in mine if f["seed"] in both]
        b = sorted(theirs, key=lambda f: f["seed"])
        a = sorted(a, key=lambda f: f["seed"])
        flown = [
            (x, y) for x, y in zip(a, b, strict=True) if None not in (x["regret"], y["regret"])
        ]
        wa = statistics.fmean(x["windows"] for x in a)
        wb = statistics.fmean(y["windows"] for y in b)
        need = seeds_to_decide(test)
        lines.append(
            f"| the study's {other} flight | {len(a)} | {wa:.1f} / {wb:.1f} | {wa / wb:.0%} | "
            f"{statistics.fmean(x['regret'] for x, _ in flown):.3f} / "
            f"{statistics.fmean(y['regret'] for _, y in flown):.3f} | "
            f"{test['lower']} / {test['higher']} ({test['p']:.3g}) | "
            f"{'decided' if test['p'] < 0.05 else ('none would' if need is None else f'about {need}')} |"
        )
    return "\n".join(lines)


def paired(results: dict[str, Any], arm: str, other: str) -> dict[str, Any] | None:
    """``arm`` against ``other`` seed by seed, with the benchmark's sign test
    (:func:`codesign_bo.benchmark.statistics.paired`): regret at the stop on the rig's true
    cost (a recommendation that does not fly counts as the higher) and prototypes built."""
    from codesign_bo.benchmark.statistics import ALPHA, seeds_to_decide
    from codesign_bo.benchmark.statistics import paired as sign_test

    runs = [r for r in results.get("runs", []) if "error" not in r]
    mine = [r for r in runs if r["arm"] == arm]
    theirs = [r for r in runs if r["arm"] == other]
    regret = sign_test(mine, theirs, "regret")
    built = sign_test(mine, theirs, "experiments")
    if regret is None or built is None:
        return None
    common = {r["seed"] for r in mine} & {r["seed"] for r in theirs}

    def median_built(rs: list[dict[str, Any]]) -> float:
        return statistics.median(r["experiments"] for r in rs if r["seed"] in common)

    return {
        "arm": arm,
        "other": other,
        "seeds": regret["n"],
        "regret_lower": regret["lower"],
        "regret_higher": regret["higher"],
        "regret_sign_test_p": regret["p"],
        "regret_decided": regret["p"] < ALPHA,
        # seeds for power 0.8 at p < ALPHA if the observed share held (None: no number would)
        "regret_seeds_to_decide": seeds_to_decide(regret),
        "prototypes_fewer": built["lower"],
        "prototypes_more": built["higher"],
        "prototypes_sign_test_p": built["p"],
        "prototypes_median_ratio": median_built(mine) / median_built(theirs),
    }


def table(results: dict[str, Any]) -> str:
    """The per-seed and per-arm results as markdown (what docs/sim-informed.md quotes)."""
    runs = [r for r in results.get("runs", []) if "error" not in r]
    seeds = sorted({r["seed"] for r in runs})
    arms = list(dict.fromkeys(r["arm"] for r in runs))
    fmt = lambda x, f="{:.3f}": "does not fly" if x is None else f.format(x)  # noqa: E731

    def fmt_regret(x: float | None) -> str:  # a median that does not fly is infinite
        return "-" if x is None else fmt(None if math.isinf(x) else x)

    lines = [
        "| seed | " + " | ".join(arms) + " |",
        "|---|" + "---|" * len(arms),
    ]
    for s in seeds:
        cells = []
        for arm in arms:
            r = next((r for r in runs if r["arm"] == arm and r["seed"] == s), None)
            cells.append(
                "-"
                if r is None
                else f"{r['experiments']} / ${r['priced_cost_usd']:,.0f} / {fmt(r['regret'])}"
            )
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    summ = summarize(results)
    lines += [
        "",
        "| arm | seeds | prototypes (median) | failed (median) | priced cost (median) "
        "| regret (median; does not fly = worst) | does not fly | within 1 % of J*_rig | windows per rig flight "
        "(mean) | wall time per run (mean) |",
        "|---|" + "---|" * 9,
    ]
    for arm in arms:
        m = summ[arm]
        lines.append(
            f"| {arm} | {m['seeds']} | {m['prototypes_median']} | {m['failed_median']} | "
            f"${m['priced_cost_median']:,.0f} | {fmt_regret(m['regret_median'])} | {m['does_not_fly']} | "
            f"{m['within_1pct']} | {fmt(m['windows_per_flight_mean'], '{:.1f}')} | "
            f"{m['wall_time_s_mean']:.0f} s |"
        )
    pairs = [
        paired(results, mine, o)
        for mine, others in (
            (
                "ar1",
                ("local-penalization", "sim-transfer", "ar1-n2", "ar1-ms-best", "ar1-opt"),
            ),
            ("ar1-opt", ("local-penalization", "sim-transfer")),
            ("ar1-eps01", ("local-penalization", "sim-transfer", "ar1")),
            ("ar1-eps01-d48", ("local-penalization", "sim-transfer", "ar1-eps01")),
            ("ar1-eps01-opt", ("local-penalization", "sim-transfer", "ar1-eps01", "ar1-eps01-d48")),
            (
                "ar1-eps01-trust",
                ("local-penalization", "sim-transfer", "ar1-eps01", "ar1-eps01-d48"),
            ),
            (
                "ar1-eps01-d48-untrust",
                ("local-penalization", "sim-transfer", "ar1-eps01", "ar1-eps01-d48"),
            ),
        )
        for o in others
    ]
    pairs = [p for p in pairs if p]
    if pairs:
        lines += [
            "",
            "| arm | against | seeds | regret lower / higher (sign test p) | seeds to decide "
            "| prototypes fewer / more (p) | prototypes, median ratio |",
            "|---|---|---|---|---|---|---|",
        ]
        for p in pairs:
            need = p["regret_seeds_to_decide"]
            if p["regret_decided"]:
                need = "decided"
            else:
                need = "none would" if need is None else f"about {need}"
            lines.append(
                f"| {p['arm']} | {p['other']} | {p['seeds']} | {p['regret_lower']} / {p['regret_higher']} "
                f"({p['regret_sign_test_p']:.3g}) | {need} | {p['prototypes_fewer']} / "
                f"{p['prototypes_more']} ({p['prototypes_sign_test_p']:.3g}) | "
                f"{p['prototypes_median_ratio']:.2f} |"
            )
    return "\n".join(lines)


#: the benchmark's strategy names of this script's arms
BENCHMARK_ARMS = {
    "local-penalization": "local-penalization",
    # its default: 48 designs first, 12 once distrusted, the simulator's optimum once trusted
    # (before: ar1-eps01-d48-untrust, ar1-eps01, ar1); a benchmark store refuses to resume a
    # cell run with other settings
    "sim-informed": "ar1-eps01-d48-untrust-opt",
    "sim-transfer": "sim-transfer",
}


def benchmark_runs(directory: Path, batch_size: int) -> list[dict[str, Any]]:
    """The arms' runs stored by ``codesign-bo benchmark --plant bat-lab`` (the same tasks as
    :func:`run_arm` at the default mismatch: same plant, simulator, settings and seeds)."""
    from codesign_bo.benchmark.runner import load_results

    meta, rows = load_results(directory)
    if meta.get("plant") != "bat-lab":
        raise SystemExit(f"error: --from-benchmark: {directory} is not a bat-lab benchmark")
    return [
        {**r, "arm": BENCHMARK_ARMS[r["strategy"]], "level": "default"}
        for r in rows
        if r["strategy"] in BENCHMARK_ARMS
        and int(r["batch_size"]) == batch_size
        and "error" not in r
    ]


def also_runs(
    runs: list[dict[str, Any]], spec: str, level: str, batch_size: int
) -> list[dict[str, Any]]:
    """``--also PATH:ARM[+ARM]``: those arms' runs of another results file (or benchmark
    directory) at ``level`` and at the seeds of ``runs``, each seed and arm not already there."""
    path, sep, names = spec.rpartition(":")
    if not sep or not path or not names:
        raise SystemExit(f"error: --also: expected PATH:ARM[+ARM], got {spec!r}")
    source = Path(path)
    if source.is_dir():
        found = benchmark_runs(source, batch_size)
    elif source.is_file():
        found = json.loads(source.read_text()).get("runs", [])
    else:
        raise SystemExit(f"error: --also: {path} is neither a results file nor a directory")
    arms = set(names.split("+"))
    seeds = {r["seed"] for r in runs}
    have = {(r["arm"], r["seed"]) for r in runs}
    return [
        {**r, "from": str(source)}
        for r in found
        if r["arm"] in arms
        and r["seed"] in seeds
        and r.get("level", "default") == level
        and (r["arm"], r["seed"]) not in have
        and "error" not in r
    ]


def pool_runs(runs: list[dict[str, Any]], path: str, level: str) -> list[dict[str, Any]]:
    """``--pool PATH``: the runs of another results file at ``level``, of the arms of ``runs``
    and at seeds ``runs`` does not have (e.g. seeds 0 to 29 beside a file of seeds 30 to 59),
    so the table and its sign tests are over both sets of seeds."""
    source = Path(path)
    if not source.is_file():
        raise SystemExit(f"error: --pool: {path} is not a results file")
    arms = {r["arm"] for r in runs}
    seeds = {(r["arm"], r["seed"]) for r in runs}
    return [
        {**r, "from": str(source)}
        for r in json.loads(source.read_text()).get("runs", [])
        if r["arm"] in arms
        and r.get("level", "default") == level
        and (r["arm"], r["seed"]) not in seeds
        and "error" not in r
    ]


def lab_recommendation(results: dict[str, Any], level: str = "default") -> dict[str, Any]:
    """``codesign-bo recommend``'s computation on these runs (each arm one cell): expected priced
    cost at the stop, P(the recommendation within 1 % of J*_rig), regret median and 90th
    percentile, bootstrap intervals (:func:`codesign_bo.benchmark.recommend.recommend`)."""
    from codesign_bo.benchmark.recommend import recommend
    from codesign_bo.plants.bat import load_rig_truth

    rows = [
        {**r, "strategy": r["arm"]}
        for r in results.get("runs", [])
        if "error" not in r and r.get("level", "default") == level
    ]
    target = 0.01 * abs(load_rig_truth(level)["optimum"]["J"])
    return recommend(rows, target)


#: The arms of the figure unless ``--figure-arms`` says otherwise: lab-only, the default, sim-only.
FIGURE_ARMS = ("local-penalization", "ar1-eps01-d48-untrust-opt", "sim-transfer")


def plot(
    results: dict[str, Any],
    path: Path,
    level: str = "default",
    arms: tuple[str, ...] = FIGURE_ARMS,
) -> None:
    """Rig regret against prototypes built: each run's trace (thin) and its stop (dot), per arm
    of ``arms``; a recommendation that does not fly on the rig's truth is a cross at the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [r for r in results.get("runs", []) if "error" not in r and r["arm"] in arms]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colors = {
        "local-penalization": "C0",
        "prior-mean": "C1",
        "ar1": "C7",
        "sim-transfer": "C3",
        "ar1-n2": "C4",
        "ar1-ms-best": "C5",
        "ar1-opt": "C6",
        "ar1-eps01": "C1",
        "ar1-eps01-d48": "C8",
        "ar1-eps01-opt": "C9",
        "ar1-eps01-d48-untrust": "C2",
    }
    labels = {
        "local-penalization": "lab-only",
        "ar1": "sim-informed, warm rig flights to the study's 0.1 %",
        "prior-mean": "sim-informed, prior-mean",
        "ar1-n2": "sim-informed, the paper's n = 2 (stops only)",
        "ar1-ms-best": "sim-informed, best on the multi-source posterior",
        "ar1-opt": "sim-informed, the simulator optimized first",
        "ar1-eps01": "sim-informed, 12 simulated designs first (the default before)",
        "ar1-eps01-d48-untrust": "sim-informed (default: 48 first, then 12 once distrusted)",
        "ar1-eps01-d48": "sim-informed, 48 simulated designs first",
        "ar1-eps01-opt": "sim-informed, the simulator optimized first",
    }
    known = [r["regret"] for r in runs if r["regret"] is not None]
    top = max(known) * 1.15 if known else 1.0
    for arm in dict.fromkeys(r["arm"] for r in runs):
        c = colors.get(arm, "k")
        mine = [r for r in runs if r["arm"] == arm]
        for r in mine if not arm.endswith("-n2") else ():  # n = 2 runs on the n = 1 traces
            pts = [(t["experiments"], t["regret"]) for t in r["trace"] if t["regret"] is not None]
            if pts:
                ax.plot(*zip(*pts, strict=True), color=c, alpha=0.25, lw=0.8)
        xs = [r["experiments"] for r in mine if r["regret"] is not None]
        ys = [r["regret"] for r in mine if r["regret"] is not None]
        ax.scatter(xs, ys, color=c, s=18, label=f"{labels.get(arm, arm)} ({len(mine)} seeds)")
        nf = [r["experiments"] for r in mine if r["regret"] is None]
        ax.scatter(nf, [top] * len(nf), color=c, marker="x", s=30)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.axhline(0.01 * LevelProblem(level).optimum_cost, color="0.4", lw=0.8, ls="--")
    ax.set_yscale("symlog", linthresh=0.1)  # the many small regrets apart, the few large ones in
    ax.set_ylim(bottom=min(0.0, min(known, default=0.0)), top=top * 1.3)
    ax.set_xlabel("prototypes built")
    ax.set_ylabel("regret at the stop on the rig's true cost")
    ax.set_title(f"bat-lab, mismatch {level} (x: does not fly; dashed: 1 % of J*_rig)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--parts", default="codesign,windows")
    ap.add_argument("--arms", default="ar1,prior-mean,local-penalization,sim-transfer")
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mismatch", default="default")
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--designs", type=int, default=12)
    ap.add_argument("--flights", type=int, default=12)
    ap.add_argument(
        "--inner-epsilon",
        type=float,
        default=None,
        help="windows part: the inner loop's relative Eq. 24 tolerance (default: the study's 0.001)",
    )
    ap.add_argument(
        "--max-windows",
        type=int,
        default=None,
        help="windows part: the rig flights' budget of windows (default: the study's 20)",
    )
    ap.add_argument("--out", default="benchmarks/results/sim_informed.json")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--figure", default="", help="write the regret/prototypes figure here")
    ap.add_argument(
        "--figure-arms",
        default=",".join(FIGURE_ARMS),
        help="the arms the figure shows (default: lab-only, sim-informed, sim-transfer)",
    )
    ap.add_argument("--table", action="store_true", help="print the stored results as markdown")
    ap.add_argument(
        "--from-benchmark",
        default="",
        help="--table: add the runs of a `codesign-bo benchmark --plant bat-lab` output "
        "directory (its local-penalization, sim-informed and sim-transfer cells at --batch-size; "
        "the same tasks as this script's at the default mismatch)",
    )
    ap.add_argument(
        "--windows-baseline",
        default="",
        help="--table: compare this file's warm-started flights with the cold and warm flights "
        "of another windows part (the same designs), e.g. a smaller --max-windows against the "
        "study's",
    )
    ap.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="PATH:ARM[+ARM]",
        help="--table: add these arms' runs from another results file or a bat-lab benchmark "
        "directory, at this file's seeds and --mismatch (e.g. lab-only runs, which do not use "
        "the simulator, beside a rerun of the simulator's arms); repeatable",
    )
    ap.add_argument(
        "--pool",
        action="append",
        default=[],
        metavar="PATH",
        help="--table: add the runs of another results file at the seeds this file lacks, for "
        "this file's arms at --mismatch (e.g. seeds 0-29 beside seeds 30-59); repeatable",
    )
    a = ap.parse_args()
    if not 1 <= a.workers <= 2:
        raise SystemExit("error: --workers: at most 2 on this machine")
    arms = [x for x in a.arms.split(",") if x]
    bad = [x for x in arms if x not in ARMS]
    if bad:
        raise SystemExit(f"error: --arms: unknown {', '.join(bad)}; choose from {', '.join(ARMS)}")
    path = Path(a.out)
    if a.table:
        stored = json.loads(path.read_text()) if path.is_file() else {"runs": [], "flights": []}
        if a.from_benchmark:
            from_bench = benchmark_runs(Path(a.from_benchmark), a.batch_size)
            given = {r["arm"] for r in from_bench}  # the benchmark's runs replace those arms'
            stored["runs"] = [
                r
                for r in stored["runs"]
                if not (r.get("level", "default") == "default" and r["arm"] in given)
            ] + from_bench
        for spec in a.also:
            stored["runs"] += also_runs(stored["runs"], spec, a.mismatch, a.batch_size)
        for extra in a.pool:
            stored["runs"] += pool_runs(stored["runs"], extra, a.mismatch)
        if stored["runs"]:
            from codesign_bo.benchmark.recommend import render_text

            print(table(stored))
            codes = Counter(str(r.get("code", "not recorded")) for r in stored["runs"])
            print(
                "\nruns by the code that made them: "
                + ", ".join(f"{c} ({n})" for c, n in codes.items())
            )
            print("\n" + render_text(lab_recommendation(stored, a.mismatch)))
        if stored.get("flights"):
            print("\nwindows part: " + json.dumps(summarize(stored).get("windows")))
        if a.windows_baseline:
            print("\n" + windows_against(stored, json.loads(Path(a.windows_baseline).read_text())))
        if a.figure:
            plot(stored, Path(a.figure), a.mismatch, tuple(a.figure_arms.split(",")))
        return
    results: dict[str, Any] = {"runs": [], "flights": []}
    if a.resume and path.is_file():
        results = json.loads(path.read_text())
    results["command"] = "python benchmarks/sim_informed.py " + " ".join(
        f"--{k.replace('_', '-')} {v}" for k, v in vars(a).items() if k not in ("resume", "figure")
    )
    done = {(r["arm"], r["seed"], r["level"]) for r in results["runs"]}
    code = code_version()
    t0 = time.perf_counter()

    def save() -> None:
        results["summary"] = summarize(results)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=1, default=str))

    with ProcessPoolExecutor(a.workers) as pool:
        futs = {}
        if "windows" in a.parts.split(",") and not results["flights"]:
            from codesign_bo.nested.simulation import simulated_designs
            from codesign_bo.plants.bat.simulator import PLANT_SPACE

            for i, d in enumerate(simulated_designs(PLANT_SPACE, a.flights, 101)):
                futs[pool.submit(fly_pair, i, d, a.mismatch, a.inner_epsilon, a.max_windows)] = (
                    "flight",
                    i,
                )
        if "codesign" in a.parts.split(","):
            for seed in _seeds(a.seeds):
                for arm in arms:
                    if (arm, seed, a.mismatch) not in done:
                        futs[
                            pool.submit(run_arm, arm, seed, a.mismatch, a.batch_size, a.designs)
                        ] = (arm, seed)
        for n, fut in enumerate(as_completed(futs), 1):
            key = futs[fut]
            try:
                res = fut.result()
            except Exception as exc:  # one failed task must not lose the others
                res = {"error": f"{type(exc).__name__}: {exc}"}
                if key[0] != "flight":
                    res.update(arm=key[0], seed=key[1], level=a.mismatch)
            if key[0] == "flight":
                if "error" not in res:
                    res["code"] = code
                    results["flights"].append(res)
                print(
                    f"[{n}/{len(futs)}] flight {key[1]}: {res.get('skipped', '')} "
                    f"{res.get('cold', {}).get('windows')} "
                    f"cold, {res.get('warm', {}).get('windows')} warm",
                    flush=True,
                )
            else:
                res["code"] = code
                results["runs"].append(res)
                print(
                    f"[{n}/{len(futs)}] {key[0]} s{key[1]}: {res.get('experiments')} prototypes, "
                    f"regret {res.get('regret')}, {res.get('wall_time_s', math.nan):.0f} s",
                    flush=True,
                )
            save()
    save()
    if a.figure:
        plot(results, Path(a.figure), a.mismatch, tuple(a.figure_arms.split(",")))
    print(json.dumps(results["summary"], indent=1))
    print(f"sim_informed: {len(futs)} tasks in {time.perf_counter() - t0:.0f} s; {path}")


if __name__ == "__main__":
    main()
