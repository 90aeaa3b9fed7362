"""Where a run's regret comes from on the noisy rig: each prototype's flight against the rig's
truth, and which of the built prototypes a recommendation picks.

    python benchmarks/picking.py --arms ar1-eps01 --mismatch none,large,default --seeds 0-29 \
        --workers 2 --out benchmarks/results/picking.jsonl --resume
    python benchmarks/picking.py --table --out benchmarks/results/picking.jsonl \
        --against docs/benchmark-lab:sim-transfer:default \
        --against benchmarks/results/sim_informed_none_crash_rows.json:sim-transfer:none \
        --against benchmarks/results/sim_informed_large_crash_rows.json:sim-transfer:large
    python benchmarks/picking.py --table --rules gp-scaled-se,ms-scaled-se ...   # these only

Each (arm, level, seed) is the run of ``benchmarks/sim_informed.py`` (the same task: the same
prototypes, the same recommendation), flown with a store so that every prototype is kept: its
design, its as-built design (the rig's build error: its simulated flight is flown there), the
setting its rig flight chose, the flight's reported cost and standard error, and the rig's
true cost (16 fixed flow realizations) of that setting at the nominal design, at the as-built
design and, for the simulator's setting of its simulated flight, at the nominal design.

``--table`` prints, per level:

* a flight's error against the truth, in two parts: the build (the true cost as built minus
  as designed) and the flight (the reported cost minus the true cost as built), against the
  standard error the flight reported;
* the regret on the rig's truth of what each rule would recommend from the same prototypes:
  the run's own (the lowest posterior mean of the prototypes' GP with the flights' standard
  errors as their noise), the lowest reported cost, the prototypes' GP with a learned noise
  level, the same GP fitted at the as-built designs and asked at the nominal ones, the multi-source posterior (AR1) with learned and with the given rig noise, the
  run's design with the simulator's setting, the prototypes' GP and the multi-source
  posterior with the flights' variances times a fitted factor (and the GP with a fitted noise
  added to them; each fit the most likely over a grid), the prototype whose true cost as built is the
  lowest (what flights without error, or endlessly repeated, would pick: the build error
  remains), and the best prototype built (an oracle: what no rule can beat without building
  more); each paired by seed with the run's own and with
  the ``--against`` arms (sign test, as the benchmark's).

The rules are applied after the run: the prototypes and the stop are the run's, only the
final pick differs.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import sim_informed as si  # noqa: E402

RULES = (
    ("run", "the run's own (prototypes' GP, flights' standard errors)"),
    ("lowest-reported", "the lowest reported cost"),
    ("gp-learned-noise", "prototypes' GP, one learned noise level"),
    ("gp-as-built", "prototypes' GP at their as-built designs, learned noise"),
    ("ms-learned-noise", "multi-source posterior, learned rig noise"),
    ("ms-given-noise", "multi-source posterior, the flights' standard errors"),
    ("run-sim-setting", "the run's design, the simulator's setting"),
    ("gp-scaled-se", "prototypes' GP, the flights' standard errors times a fitted factor"),
    ("gp-extra-noise", "prototypes' GP, the flights' standard errors plus a fitted noise"),
    ("ms-scaled-se", "multi-source posterior, the flights' standard errors times a fitted factor"),
    (
        "sim-flight-trusted",
        "once the first prototypes agree with the simulator, the lowest simulated flight",
    ),
    ("best-as-built", "the best prototype as built (oracle of the flights: endless re-flights)"),
    ("best-built", "the best prototype built (oracle)"),
)


def capture(arm: str, seed: int, level: str) -> dict[str, Any]:
    """One run of ``arm`` at ``level`` and ``seed`` with every prototype and simulated row."""
    warnings.filterwarnings("ignore")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.sqlite"
        problem, codesign = si.arm_codesign(arm, seed, level, 4, 12, store=path)
        result = codesign.run()
        recommended = {"design": result.best_design, "control": result.best_control}
        out = record(problem, path, codesign.run_name, recommended)
    return {
        "arm": arm,
        "level": level,
        "seed": seed,
        **out,
        "code": si.code_version(),
        "wall_time_s": time.perf_counter() - t0,
    }


def record(problem: Any, path: Path, run_name: str, recommended: dict[str, Any]) -> dict[str, Any]:
    """The stored run ``run_name`` of ``path``: its prototypes with their truths, its
    simulated rows and its recommendation."""
    from codesign_bo.store import Store

    with Store(path) as store:
        rows = {r.name: store.evaluations(r.id) for r in store.runs()}
    flights = rows.get(f"{run_name}/simulator-flights", [])
    prototypes = []
    for i, e in enumerate(rows[run_name]):
        res = e.result if isinstance(e.result, dict) else {}
        flight = flights[i] if i < len(flights) else None
        built = dict(flight.design) if flight is not None else None
        sim_control = flight.control_best if flight is not None else None
        control = e.control_best
        prototypes.append(
            {
                "design": e.design,
                "built": built,
                "control": control,
                "sim_control": sim_control,
                "cost": e.cost,
                "se": res.get("best_cost_se"),
                "state": e.state.value,
                "truth": problem.true_cost(e.design, control) if control else None,
                "truth_built": problem.true_cost(built, control) if control and built else None,
                "truth_sim_control": problem.true_cost(e.design, sim_control)
                if sim_control
                else None,
            }
        )
    simulated = [
        {"design": e.design, "cost": e.cost, "state": e.state.value}
        for key in (f"{run_name}/simulator", f"{run_name}/simulator-flights")
        for e in rows.get(key, [])
    ]
    return {
        "J*": problem.optimum_cost,
        "recommended": recommended,
        "prototypes": prototypes,
        "simulated": simulated,
    }


# ------------------------------------------------------------------------------ the rules
def _unit(designs: list[dict[str, float]]) -> Any:
    import torch

    from codesign_bo.plants.bat import BatLabPlant

    return torch.from_numpy(BatLabPlant().plant_space.to_unit(designs))


#: the factors a flight's noise variance is multiplied by (``*-scaled-se``) or the multiples of
#: the median variance added to it (``gp-extra-noise``), the one of the highest marginal
#: likelihood taken
VARIANCE_FACTORS = (1.0, 2.0, 4.0, 8.0, 16.0)
EXTRA_VARIANCES = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


def _most_likely(fits: list[tuple[float, Any]]) -> Any:
    return max(fits, key=lambda f: f[0])[1]


def pick(run: dict[str, Any], rule: str) -> tuple[dict[str, Any], float | None]:
    """The prototype ``rule`` recommends from ``run`` and the truth of its recommendation."""
    import torch

    from codesign_bo.bo.multisource import fit_multisource
    from codesign_bo.bo.surrogate import fit_gp

    protos = run["prototypes"]
    done = [p for p in protos if p["state"] == "complete" and p["control"]]
    if rule == "run":
        rec = run["recommended"]
        p = next(p for p in done if p["design"] == rec["design"])
        return p, p["truth"]
    if rule == "lowest-reported":
        p = min(done, key=lambda p: p["cost"])
        return p, p["truth"]
    if rule == "best-built":
        p = min(done, key=lambda p: math.inf if p["truth"] is None else p["truth"])
        return p, p["truth"]
    if rule == "best-as-built":
        built = [p for p in done if p["truth_built"] is not None]
        p = min(built, key=lambda p: p["truth_built"])
        return p, p["truth"]
    if rule == "run-sim-setting":
        p, _ = pick(run, "run")
        return p, p["truth_sim_control"]
    if rule == "sim-flight-trusted":
        return _pick_by_simulated_flight(run, done)
    failed = [p for p in protos if p["state"] == "failed"]
    costs = [p["cost"] for p in done] + [max(p["cost"] for p in done)] * len(failed)
    X = _unit([p["design"] for p in done + failed])
    R = -torch.tensor(costs, dtype=torch.float64)
    ses = [p["se"] for p in done if p["se"]]
    pooled = statistics.median(ses) if ses else 0.0
    Yvar = torch.tensor(
        [(p["se"] or pooled) ** 2 for p in done] + [pooled**2] * len(failed), dtype=torch.float64
    ).clamp_min(1e-6)
    if len(costs) < 2:
        return done[0], done[0]["truth"]
    with torch.random.fork_rng():
        torch.manual_seed(0)
        if rule in ("gp-scaled-se", "gp-extra-noise"):
            from codesign_bo.bo.surrogate import log_marginal_likelihood

            n = len(costs)
            variances = (
                [Yvar * c for c in VARIANCE_FACTORS]
                if rule == "gp-scaled-se"
                else [Yvar + a * float(Yvar.median()) for a in EXTRA_VARIANCES]
            )
            # the same outcomes in every fit: their per-point likelihoods compare
            models = [fit_gp(X, R, Yvar=v) for v in variances]
            model = _most_likely([(n * log_marginal_likelihood(m), m) for m in models])
            with torch.no_grad():
                mean = model.posterior(X[: len(done)]).mean.reshape(-1)
        elif rule == "ms-scaled-se":
            Xs, Rs = _simulated(run)
            models = [
                fit_multisource(Xs, Rs, X, R, model="ar1", Yvar=Yvar * c) for c in VARIANCE_FACTORS
            ]
            model = _most_likely([(m.info["log_likelihood"], m) for m in models])
            with torch.no_grad():
                mean = model.marginals(X[: len(done)])[0].reshape(-1)
        elif rule in ("gp-learned-noise", "gp-as-built"):
            if rule == "gp-as-built":  # measured as built, asked as designed
                X = _unit([p["built"] or p["design"] for p in done + failed])
            model = fit_gp(X, R)
            with torch.no_grad():
                mean = model.posterior(_unit([p["design"] for p in done])).mean.reshape(-1)
        else:
            Xs, Rs = _simulated(run)
            given = Yvar if rule == "ms-given-noise" else None
            model = fit_multisource(Xs, Rs, X, R, model="ar1", Yvar=given)
            with torch.no_grad():
                mean = model.marginals(X[: len(done)])[0].reshape(-1)
    p = done[int(mean.argmax())]
    return p, p["truth"]


def _pick_by_simulated_flight(
    run: dict[str, Any], done: list[dict[str, Any]]
) -> tuple[dict[str, Any], float | None]:
    """Where the first iteration's prototypes (the first two) each flew within
    ``TRUST_TOLERANCE`` of their simulated flights, the prototype whose simulated flight (as
    built: noise-free) is the lowest; elsewhere the run's own pick."""
    from codesign_bo.nested.simulation import TRUST_TOLERANCE

    protos = run["prototypes"]
    flights = run["simulated"][-len(protos) :]  # one simulated flight per prototype, in order

    def agrees(p: dict[str, Any], f: dict[str, Any]) -> bool:
        ok = p["state"] == "complete" and f["state"] == "complete" and p["cost"] is not None
        return ok and abs(p["cost"] - f["cost"]) <= TRUST_TOLERANCE * abs(f["cost"])

    pairs = list(zip(protos, flights, strict=True))
    if len(pairs) < 2 or not all(agrees(p, f) for p, f in pairs[:2]):
        return pick(run, "run")
    flown = [(f["cost"], p) for p, f in pairs if p in done and f["state"] == "complete"]
    if not flown:
        return pick(run, "run")
    p = min(flown, key=lambda c: c[0])[1]
    return p, p["truth"]


def _simulated(run: dict[str, Any]) -> tuple[Any, Any]:
    """The run's simulated rows as unit-cube inputs and rewards (failed: the worst cost)."""
    import torch

    sims = run["simulated"]
    worst = max(r["cost"] for r in sims if r["state"] == "complete")
    rows = [r for r in sims if r["state"] in ("complete", "failed")]
    Xs = _unit([r["design"] for r in rows])
    Rs = -torch.tensor(
        [r["cost"] if r["state"] == "complete" else worst for r in rows], dtype=torch.float64
    )
    return Xs, Rs


def table(
    runs: list[dict[str, Any]],
    against: list[tuple[str, str, list[dict[str, Any]]]],
    rules: list[str] | None = None,
) -> str:
    """The markdown tables of ``--table`` (``rules``: these rules only, beside the run's own)."""
    from codesign_bo.benchmark.statistics import ALPHA, seeds_to_decide
    from codesign_bo.benchmark.statistics import paired as sign_test

    chosen = [(r, w) for r, w in RULES if rules is None or r == "run" or r in rules]
    lines = []
    for level in ("default", "none", "large"):
        mine = sorted((r for r in runs if r["level"] == level), key=lambda r: r["seed"])
        if not mine:
            continue
        j_star = mine[0]["J*"]
        others = [(name, theirs) for name, lv, theirs in against if lv == level]
        protos = [p for r in mine for p in r["prototypes"] if p["truth"] is not None]
        both = [p for p in protos if p["truth_built"] is not None]
        build = [p["truth_built"] - p["truth"] for p in both]
        flight = [p["cost"] - p["truth_built"] for p in both]
        ratio = [abs(p["cost"] - p["truth_built"]) / p["se"] for p in both if p["se"]]
        lines += [
            f"\n### mismatch {level}: {len(mine)} seeds, {len(protos)} prototypes that flew "
            f"(1 % of J*_rig = {0.01 * j_star:.3f})\n",
            "| part of a flight's error | mean | standard deviation | median of the absolute |",
            "|---|---|---|---|",
            *(
                f"| {what} | {statistics.mean(xs):+.3f} | {statistics.pstdev(xs):.3f} | "
                f"{statistics.median(abs(x) for x in xs):.3f} |"
                for what, xs in (
                    ("build: true cost as built minus as designed", build),
                    ("flight: reported cost minus true cost as built", flight),
                    (
                        "both: reported cost minus true cost as designed",
                        [p["cost"] - p["truth"] for p in both],
                    ),
                )
            ),
            f"\nThe flights' reported standard error: median {statistics.median(p['se'] for p in both if p['se']):.3f}; "
            f"the flight part is {statistics.median(ratio):.1f} standard errors (median of the "
            f"absolute), and more than 2 in {sum(x > 2 for x in ratio)} of {len(ratio)}.\n",
            "| rule | regret (median; does not fly = worst) | within 1 % | does not fly | "
            "against the run's own: lower / higher (p) | "
            + " | ".join(f"against {a}: lower / higher (p), seeds to decide" for a, _ in others)
            + " |",
            "|---|---|---|---|---|" + "---|" * len(others),
        ]
        regrets: dict[str, list[dict[str, Any]]] = {}
        for rule, _ in chosen:
            regrets[rule] = []
            for r in mine:
                _, truth = pick(r, rule)
                regret = None if truth is None else truth - j_star
                regrets[rule].append({"seed": r["seed"], "regret": regret})
        for rule, what in chosen:
            xs = [math.inf if x["regret"] is None else x["regret"] for x in regrets[rule]]
            t = sign_test(regrets[rule], regrets["run"], "regret")
            cells = [
                f"{what}",
                f"{statistics.median(xs):.3f}"
                if math.isfinite(statistics.median(xs))
                else "does not fly",
                f"{sum(x < 0.01 * j_star for x in xs)} of {len(xs)}",
                f"{sum(math.isinf(x) for x in xs)}",
                "" if rule == "run" else f"{t['lower']} / {t['higher']} ({t['p']:.2g})",
            ]
            for _, theirs in others:
                u = sign_test(regrets[rule], theirs, "regret")
                n = seeds_to_decide(u)
                decide = "decided" if u["p"] < ALPHA else (f"about {n}" if n else "none would")
                cells.append(f"{u['lower']} / {u['higher']} ({u['p']:.2g}), {decide}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _against(spec: str) -> tuple[str, str, list[dict[str, Any]]]:
    path, arm, level = spec.rsplit(":", 2)
    if Path(path).is_dir():  # a bat-lab benchmark directory: its default-mismatch cells
        runs = si.benchmark_runs(Path(path), 4)
    else:
        runs = json.loads(Path(path).read_text())["runs"]
    mine = [r for r in runs if r["arm"] == arm and r.get("level", "default") == level]
    if not mine:
        raise SystemExit(f"error: --against: no runs of {arm} at {level} in {path}")
    return f"{arm} ({level})", level, [{"seed": r["seed"], "regret": r["regret"]} for r in mine]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arms", default="ar1-eps01")
    ap.add_argument("--mismatch", default="none")
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/picking.jsonl")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--table", action="store_true", help="print the stored results as markdown")
    ap.add_argument(
        "--against",
        action="append",
        default=[],
        metavar="PATH:ARM:LEVEL",
        help="--table: pair each rule with this arm's runs at LEVEL of a sim_informed.py "
        "results file or of a bat-lab benchmark directory (default mismatch); repeatable",
    )
    ap.add_argument(
        "--rules", default=None, help="--table: these rules only (comma-separated), and the run's"
    )
    a = ap.parse_args()
    path = Path(a.out)
    stored = [json.loads(x) for x in path.read_text().splitlines()] if path.is_file() else []
    if a.table:
        warnings.filterwarnings("ignore")
        rules = None if a.rules is None else [x for x in a.rules.split(",") if x]
        unknown = sorted(set(rules or ()) - {r for r, _ in RULES})
        if unknown:
            raise SystemExit(f"error: --rules: {', '.join(unknown)}: not a rule")
        print(table(stored, [_against(s) for s in a.against], rules))
        return
    if not 1 <= a.workers <= 2:
        raise SystemExit("error: --workers: at most 2 on this machine")
    arms = [x for x in a.arms.split(",") if x]
    bad = [x for x in arms if x not in si.ARMS or si.ARMS[x][1] is None]
    if bad:
        raise SystemExit(f"error: --arms: {', '.join(bad)}: not an arm with a simulator")
    if not a.resume and stored:
        raise SystemExit(f"error: --out: {path} has runs; give --resume to add to them")
    done = {(r["arm"], r["level"], r["seed"]) for r in stored}
    tasks = [
        (arm, seed, level)
        for level in a.mismatch.split(",")
        for arm in arms
        for seed in si._seeds(a.seeds)
        if (arm, level, seed) not in done
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as pool:
        futures = [pool.submit(capture, *t) for t in tasks]
        for i, f in enumerate(as_completed(futures), 1):
            r = f.result()
            with path.open("a") as fh:  # one line per run as it finishes: a kill loses none
                fh.write(json.dumps(r) + "\n")
            print(
                f"{i}/{len(tasks)} {r['arm']} {r['level']} seed {r['seed']} ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    print(f"{len(tasks)} runs in {time.perf_counter() - t0:.0f} s into {path}")


if __name__ == "__main__":
    main()
