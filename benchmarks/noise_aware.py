"""Noise-aware loops against today's raw-best loops on noisy plants, same seeds, true costs.

    python benchmarks/noise_aware.py [--parts inner,codesign] [--seeds 30] [--quick]
                                     [--plant toy|bat-lab] [--rigs default,...] [--batch-size 3]
                                     [--out benchmarks/results/noise_aware.json]

Two parts, each arm flown on the same seeds (the same plant noise draws and loop seeds):

* ``inner``: the inner loop alone on the 1-D window cost of the noisy-rig measurement,
  J(theta) = 16 + 0.02 (theta - theta*)^2 plus uniform noise of +-0.5 (3 % of J), theta* drawn
  in 6 to 14 deg, the BAT's schedule (20 windows of 60 s in 1200 s).  Arms: ``raw`` (the
  lowest sample is the best; Eq. 24 on it), ``raw-all-windows`` (the same, never stopping
  before the 20th window), ``noise-aware`` (best by posterior mean, Eq. 24
  on that estimate and its standard error), ``noise-aware+confirm`` (the last window re-flies
  the chosen setting).
* ``codesign --plant bat-lab``: the whole nested co-design (the reproduction's settings, batch
  size ``--batch-size``, serial) on the virtual water channel, rig seed = run seed, on each rig
  of ``--rigs``: ``default`` (the default profile), ``no-turbulence``, ``no-build-error`` (the
  default with that switched off), ``mismatch-none``, ``mismatch-large`` (the default
  turbulence, noise and build error on that mismatch level).  Arms ``raw`` and ``noise-aware``
  as below.  The truth is the rig's expected window cost at the recommended (design, setting),
  nominal build, no camera noise, over 16 fixed flows (one without turbulence); J* is the
  shipped J*_rig of the level (without turbulence: a local search, ``lab_optimum``).  Each run
  is appended to the results file as it ends and runs already there are skipped, so a larger
  ``--seeds`` continues.
* ``codesign``: the nested co-design of :class:`~codesign_bo.plants.toy.NoisyToyPlant` (noise
  2 % of the optimum's window cost, comparable to the cost's change within 0.1 of the
  optimum in the design and the setting), batches of 2: ``raw`` against ``noise-aware``
  (both loops noise-aware, with the confirmation window: the plant's default).

Measured on the true (expected) cost: the regret of what each arm recommends at its stop
(true cost there minus the true optimum; sign test of noise-aware against raw, seed by seed,
ties dropped, two-sided), and the bias of the cost it reports (reported minus true cost at
what it recommends; mean and standard error over seeds).  ``--quick``: the co-design part
with 10 windows per design and at most 4 outer iterations (instead of 15 and 5).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import binomtest

from codesign_bo import ConvergenceRule, NestedCoDesign, Space, WindowSchedule
from codesign_bo.nested.codesign import Callbacks
from codesign_bo.nested.inner import OnlineTuner
from codesign_bo.nested.protocols import WindowResult
from codesign_bo.plants.toy import NoisyToyPlant

INNER_ARMS = {
    "raw": {},
    # the raw best with every window flown: what stopping early costs, apart from the choice
    "raw-all-windows": {
        "convergence": ConvergenceRule(epsilon=1e-3, relative=True, min_iterations=20)
    },
    "noise-aware": {"noise_aware": True},
    "noise-aware+confirm": {"noise_aware": True, "confirm_window": True},
}
CODESIGN_ARMS = {
    "raw": {"noise_aware": False, "confirm_window": False},
    "noise-aware": {"noise_aware": True, "confirm_window": True},
}


class NoisyWindows:
    """The 1-D noisy window cost of the inner part."""

    def __init__(self, theta_star: float, rng: np.random.Generator) -> None:
        self.theta_star, self.rng = theta_star, rng

    def true(self, theta: float) -> float:
        return 16.0 + 0.02 * (theta - self.theta_star) ** 2

    def run_window(self, control, settle_s, perform_s):
        return WindowResult(True, self.true(control["theta"]) + self.rng.uniform(-0.5, 0.5))

    def close(self) -> None:
        pass


def inner_seed(seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    rng = np.random.default_rng([16, seed])
    session = NoisyWindows(float(rng.uniform(6.0, 14.0)), rng)
    tuner = OnlineTuner(
        Space({"theta": (0.0, 20.0, "deg")}),
        WindowSchedule(settle_s=20.0, perform_s=40.0, experiment_s=1200.0),
        seed=seed,
        **settings,
    )
    t = time.perf_counter()
    res = tuner.run(session)
    theta = res.best_control["theta"]
    true = session.true(theta)
    return {
        "seed": seed,
        "regret": true - 16.0,
        "bias": res.best_cost - true,
        "distance": abs(theta - session.theta_star),
        "windows": len(res.windows),
        "converged": res.converged,
        "noise_sd": res.noise_sd,
        "wall_s": time.perf_counter() - t,
    }


def inner_seed_bat_lab(seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """The inner loop on the virtual water channel (default profile, rig seed ``seed``) at the
    rig's optimum design, against the shipped J*_rig: the regret is the setting's alone."""
    from codesign_bo.plants.bat import BatLabPlant, RigProfile, true_cost
    from codesign_bo.plants.bat.rig_truth import load_rig_truth

    optimum = load_rig_truth("default")["optimum"]  # type: ignore[index]
    design = {k: optimum[k] for k in ("x_cm_offset", "area_h")}
    plant = BatLabPlant(RigProfile.default(seed=seed), theta_sp_start=10.0)
    schedule = WindowSchedule(settle_s=20.0, perform_s=40.0, experiment_s=1200.0)
    tuner = OnlineTuner(plant.control_space, schedule, seed=seed, **settings)
    t = time.perf_counter()
    res = tuner.run(plant.start(design))
    control = res.best_control
    true = true_cost(design, control, settle_s=schedule.settle_s, perform_s=schedule.perform_s)["J"]
    return {
        "seed": seed,
        "regret": None if true is None else true - optimum["J"],
        "bias": None if true is None else res.best_cost - true,
        "distance": abs(control["theta_sp"] - optimum["theta_sp"]),
        "windows": len(res.windows),
        "converged": res.converged,
        "noise_sd": res.noise_sd,
        "wall_s": time.perf_counter() - t,
    }


def codesign_seed(seed: int, settings: dict[str, Any], quick: bool) -> dict:
    plant = NoisyToyPlant(noise_sd=0.02, offset=1.0, seed=seed)
    schedule = WindowSchedule(settle_s=12.0, perform_s=10.0, experiment_s=220.0 if quick else 330.0)
    codesign = NestedCoDesign(
        plant,
        batch_size=2,
        schedule=schedule,
        executor="serial",
        convergence=ConvergenceRule(epsilon=1e-2, relative=True, max_iterations=4 if quick else 5),
        seed=seed,
        **settings,
    )
    t = time.perf_counter()
    res = codesign.run()
    optimum = plant.true_cost({"a": 0.3, "b": 0.6}, {"u": 0.53}, schedule.perform_s)
    true = plant.true_cost(res.best_design, res.best_control, schedule.perform_s)
    return {
        "seed": seed,
        "regret": true - optimum,
        "bias": res.best_cost - true,
        "iterations": res.iterations,
        "experiments": res.evaluations,
        "converged": res.converged,
        "wall_s": time.perf_counter() - t,
    }


#: The rigs of the co-design part on bat-lab: the default profile, then one thing changed.
LAB_RIGS = ("default", "no-turbulence", "no-build-error", "mismatch-none", "mismatch-large")


def lab_profile(rig: str, seed: int) -> Any:
    """The :class:`~codesign_bo.plants.bat.RigProfile` of ``rig`` (one of LAB_RIGS), seeded."""
    from dataclasses import replace

    from codesign_bo.plants.bat import RigProfile

    if rig.startswith("mismatch-"):
        return RigProfile.for_level(rig.removeprefix("mismatch-"), seed=seed)
    base = RigProfile.default(seed=seed)
    if rig == "no-turbulence":
        return replace(base, turbulence_intensity=0.0, shedding_std=0.0)
    if rig == "no-build-error":
        return replace(base, x_cm_std_m=0.0, area_rel_std=0.0)
    if rig != "default":
        raise ValueError(rig)
    return base


def lab_truth_seeds(profile: Any) -> range:
    """Flow seeds of a true cost: 16 realizations, one when the flow is deterministic."""
    from codesign_bo.plants.bat.rig_truth import TRUTH_SEEDS

    return TRUTH_SEEDS if profile.has_turbulence() else range(TRUTH_SEEDS[0], TRUTH_SEEDS[0] + 1)


def lab_true_cost(profile: Any, design: dict, control: dict, schedule: WindowSchedule) -> Any:
    """The rig's true cost (expected window cost over the flow; nominal build of ``design``,
    no camera noise), or None when a realization fails."""
    from codesign_bo.plants.bat import window_costs

    c = window_costs(
        design,
        float(control["theta_sp"]),
        profile,
        lab_truth_seeds(profile),
        settle_s=schedule.settle_s,
        perform_s=schedule.perform_s,
    )
    return float(np.mean(c)) if np.isfinite(c).all() else None


_J_STAR_CACHE: dict[str, dict[str, Any]] = {}


def lab_optimum(rig: str, schedule: WindowSchedule) -> dict[str, Any]:
    """J* of ``rig``'s truth: the shipped J*_rig of its mismatch level where the rig has the
    default turbulence; without turbulence (a deterministic rig) a bounded Nelder-Mead from
    the shipped ``default`` argmin, confirmed by a scan along x_cm - x_cb and theta_sp."""
    from scipy.optimize import minimize

    from codesign_bo.plants.bat import load_rig_truth

    if rig in _J_STAR_CACHE:
        return _J_STAR_CACHE[rig]
    level = rig.removeprefix("mismatch-") if rig.startswith("mismatch-") else "default"
    gt = load_rig_truth(level)
    assert gt is not None, "no shipped J*_rig"
    opt = gt["optimum"]
    if rig != "no-turbulence":
        out = {"J": opt["J"], "se": opt.get("se"), "method": f"shipped J*_rig ({level})"}
        out.update({k: opt[k] for k in ("x_cm_offset", "area_h", "theta_sp")})
        _J_STAR_CACHE[rig] = out
        return out
    profile = lab_profile(rig, 0).truth()
    from codesign_bo.plants.bat import CONTROL_SPACE, PLANT_SPACE

    assert tuple(PLANT_SPACE.names) == ("x_cm_offset", "area_h")
    lo = np.concatenate([PLANT_SPACE.bounds[0], CONTROL_SPACE.bounds[0]])
    hi = np.concatenate([PLANT_SPACE.bounds[1], CONTROL_SPACE.bounds[1]])
    scale = hi - lo

    def f(u: np.ndarray) -> float:
        x = lo + np.clip(u, 0.0, 1.0) * scale
        j = lab_true_cost(
            profile, {"x_cm_offset": x[0], "area_h": x[1]}, {"theta_sp": x[2]}, schedule
        )
        return 1e6 if j is None else j

    # two starts: the default rig's J*_rig argmin (with turbulence) and the model's optimum
    starts = [(opt["x_cm_offset"], opt["area_h"], opt["theta_sp"]), (1.38e-3, 1.5e-3, 11.97)]
    runs = []
    for start in starts:
        u0 = (np.array(start) - lo) / scale
        runs.append(
            minimize(
                f,
                u0,
                method="Nelder-Mead",
                bounds=[(0, 1)] * 3,
                options={"maxfev": 250, "xatol": 1e-4, "fatol": 1e-5},
            )
        )
    res = min(runs, key=lambda r: r.fun)
    x = lo + np.clip(res.x, 0, 1) * scale
    best = float(res.fun)
    scan = []
    for dx in (-5e-4, -2.5e-4, 2.5e-4, 5e-4):  # the scan's points
        u = res.x.copy()
        u[0] += dx / scale[0]
        scan.append(f(u))
    for dt in (-1.0, -0.5, 0.5, 1.0):
        u = res.x.copy()
        u[2] += dt / scale[2]
        scan.append(f(u))
    out = {
        "J": min(best, *scan),
        "se": 0.0,
        "x_cm_offset": float(x[0]),
        "area_h": float(x[1]),
        "theta_sp": float(x[2]),
        "method": "bounded Nelder-Mead from the default J*_rig argmin and from the model's "
        f"optimum: {runs[0].fun:.4f} ({runs[0].nfev} windows) and {runs[1].fun:.4f} "
        f"({runs[1].nfev}); scan +-0.25, +-0.5 mm and +-0.5, +-1 deg around the best: "
        f"min {min(scan):.4f}",
    }
    _J_STAR_CACHE[rig] = out
    return out


def lab_reference(rig: str, seed: int, schedule: WindowSchedule) -> float | None:
    """The true cost at J*'s argmin on the flows of the rig with seed ``seed``: the same flows as
    the truth of that seed's recommendations (common random numbers), so ``true - j_ref`` is
    free of the flows' common offset (a standard error of about 0.13 per seed)."""
    opt = lab_optimum(rig, schedule)
    return lab_true_cost(
        lab_profile(rig, seed).truth(),
        {"x_cm_offset": opt["x_cm_offset"], "area_h": opt["area_h"]},
        {"theta_sp": opt["theta_sp"]},
        schedule,
    )


def add_reference(row: dict[str, Any], rig: str, schedule: WindowSchedule) -> None:
    """Add ``j_ref`` and ``regret_crn`` (true cost minus j_ref) to a row that lacks them."""
    if "j_ref" not in row:
        row["j_ref"] = lab_reference(rig, row["seed"], schedule)
    ok = row.get("true") is not None and row["j_ref"] is not None
    row["regret_crn"] = row["true"] - row["j_ref"] if ok else None


def codesign_seed_bat_lab(
    seed: int, settings: dict[str, Any], rig: str, batch_size: int
) -> dict[str, Any]:
    """The whole nested co-design on the virtual water channel (rig ``rig``, rig seed = run
    seed): the reproduction's settings (``benchmark --plant bat-lab``), serial, one process."""
    from codesign_bo.benchmark.problems import load_problem
    from codesign_bo.plants.bat import BatLabPlant
    from codesign_bo.plants.bat.cost import K1, K2, K3

    problem = load_problem("bat-lab")
    schedule = problem.schedule
    profile = lab_profile(rig, seed)
    plant = BatLabPlant(profile, theta_sp_start=10.0)
    codesign = NestedCoDesign(
        plant,
        settings=problem.codesign_settings(batch_size, seed),
        executor="serial",
        **settings,
    )
    windows = [0]

    def on_evaluation(e: Any, out: Any) -> None:
        windows[0] += len(out.get("windows") or [])

    t = time.perf_counter()
    res = codesign.run(callbacks=Callbacks(on_evaluation=on_evaluation))
    wall = time.perf_counter() - t
    j_star = lab_optimum(rig, schedule)["J"]
    row: dict[str, Any] = {
        "seed": seed,
        "reported": res.best_cost,
        "reported_se": res.best_cost_se,
        "design": res.best_design,
        "control": res.best_control,
        "iterations": res.iterations,
        "experiments": res.evaluations,
        "failures": res.failures,
        "windows": windows[0],
        "converged": res.converged,
        "stop_reason": res.stop_reason,
        "wall_s": wall,
    }
    if res.best_design is None:
        row.update({"true": None, "regret": None, "bias": None})
        return row
    truth = profile.truth()
    true = lab_true_cost(truth, res.best_design, res.best_control, schedule)
    as_built = plant.as_built(res.best_design)
    true_built = lab_true_cost(truth, as_built, res.best_control, schedule)
    # the camera's noise raises every measured window by (K1 + K2 + K3) sigma^2 T on average
    camera = (K1 + K2 + K3) * math.radians(profile.angle_noise_deg) ** 2 * schedule.perform_s
    row.update(
        {
            "true": true,
            "regret": None if true is None else true - j_star,
            "bias": None if true is None else res.best_cost - true,
            "as_built": as_built,
            "true_as_built": true_built,
            "camera_offset": camera,
            # reported minus what the flights of that prototype measure on average
            "bias_as_flown": None if true_built is None else res.best_cost - true_built - camera,
        }
    )
    add_reference(row, rig, schedule)
    return row


def summarize_lab(rows: dict[str, list[dict]]) -> dict[str, Any]:
    """Per arm: regret and bias (mean, SE, median); noise-aware against raw seed by seed (a
    recommendation that fails on the truth counts as the higher regret; sign test, ties
    dropped, two-sided)."""
    out: dict[str, Any] = {}
    by_seed = {arm: {r["seed"]: r for r in rs} for arm, rs in rows.items()}
    for arm, rs in rows.items():
        ok = [r for r in rs if r["regret"] is not None]
        s: dict[str, Any] = {"n": len(rs), "truth_failed": len(rs) - len(ok)}
        if len(ok) >= 2:
            s["regret"] = mean_se([r["regret"] for r in ok])
            s["regret_median"] = statistics.median(r["regret"] for r in ok)
            s["bias"] = mean_se([r["bias"] for r in ok])
            crn = [r["regret_crn"] for r in ok if r.get("regret_crn") is not None]
            if len(crn) >= 2:
                s["regret_crn"] = mean_se(crn)
                s["regret_crn_median"] = statistics.median(crn)
            fl = [r["bias_as_flown"] for r in ok if r.get("bias_as_flown") is not None]
            if len(fl) >= 2:
                s["bias_as_flown"] = mean_se(fl)
            ses = [r["reported_se"] for r in ok if r.get("reported_se") is not None]
            if ses:
                s["reported_se_mean"] = float(np.mean(ses))
        for key in ("experiments", "iterations", "windows", "wall_s"):
            vals = [r[key] for r in rs if r.get(key) is not None]
            if vals:
                s[f"{key}_median"] = statistics.median(vals)
        out[arm] = s
    if "raw" in by_seed and "noise-aware" in by_seed:
        common = sorted(set(by_seed["raw"]) & set(by_seed["noise-aware"]))
        inf = math.inf

        def reg(arm: str, k: int) -> float:
            # the true cost itself: both arms' truths of one seed are on the same flows, while
            # a stored "regret" may hold an earlier J* (rows written before J*_rig moved to
            # the truth's own flows), which would offset one arm against the other
            r = by_seed[arm][k]["true"]
            return inf if r is None else r

        lower = sum(reg("noise-aware", k) < reg("raw", k) for k in common)
        higher = sum(reg("noise-aware", k) > reg("raw", k) for k in common)
        diffs = [
            reg("noise-aware", k) - reg("raw", k)
            for k in common
            if math.isfinite(reg("noise-aware", k) - reg("raw", k))
        ]
        out["paired"] = {
            "seeds": len(common),
            "lower": lower,
            "equal": len(common) - lower - higher,
            "higher": higher,
            "sign_test_p": binomtest(lower, lower + higher).pvalue if lower + higher else 1.0,
            "regret_difference": mean_se(diffs) if len(diffs) >= 2 else None,
        }
    return out


def write_atomic(path: Path, report: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(report, indent=1))
    os.replace(tmp, path)


def mean_se(values: list[float]) -> dict[str, float]:
    x = np.asarray(values, dtype=float)
    se = float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else math.nan
    return {"mean": float(x.mean()), "se": se}


def summarize(rows: dict[str, list[dict]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    raw = {r["seed"]: r for r in rows["raw"] if r["regret"] is not None}
    for arm, all_rs in rows.items():
        rs = [r for r in all_rs if r["regret"] is not None]  # the truth failed: left out
        s: dict[str, Any] = {
            "n": len(rs),
            "truth_failed": len(all_rs) - len(rs),
            "regret_median": statistics.median(r["regret"] for r in rs),
            "regret": mean_se([r["regret"] for r in rs]),
            "bias": mean_se([r["bias"] for r in rs]),
        }
        for key in ("windows", "experiments", "distance"):
            if rs and key in rs[0]:
                s[f"{key}_median"] = statistics.median(r[key] for r in rs)
        if arm != "raw":
            pairs = [(r["regret"], raw[r["seed"]]["regret"]) for r in rs if r["seed"] in raw]
            lower = sum(a < b for a, b in pairs)
            higher = sum(a > b for a, b in pairs)
            s["regret_vs_raw"] = {
                "lower": lower,
                "equal": len(pairs) - lower - higher,
                "higher": higher,
                "sign_test_p": binomtest(lower, lower + higher).pvalue if lower + higher else 1.0,
            }
        out[arm] = s
    return out


def codesign_bat_lab(
    args: argparse.Namespace, seeds: range, report: dict[str, Any], command: str
) -> None:
    """The co-design part on bat-lab: per seed and rig, raw then noise-aware; each finished run
    is appended to ``args.out`` at once, and runs already there are skipped (resumable)."""
    rigs = [r.strip() for r in args.rigs.split(",") if r.strip()]
    for r in rigs:
        if r not in LAB_RIGS:
            sys.exit(f"error: --rigs: unknown rig {r!r} ({', '.join(LAB_RIGS)})")
    if args.batch_size < 1:
        sys.exit("error: --batch-size: must be at least 1")
    from codesign_bo.benchmark.problems import load_problem

    schedule = load_problem("bat-lab").schedule
    part = report.setdefault("codesign_bat-lab", {})
    for rig, entry in part.items():  # rows written before j_ref existed
        missing = [r for rs in entry["rows"].values() for r in rs if "regret_crn" not in r]
        for row in missing:
            add_reference(row, rig, schedule)
        if missing:
            entry["summary"] = summarize_lab(entry["rows"])
            write_atomic(args.out, report)
    for seed in seeds:
        for rig in rigs:
            entry = part.setdefault(
                rig, {"batch_size": args.batch_size, "rows": {a: [] for a in CODESIGN_ARMS}}
            )
            if entry["batch_size"] != args.batch_size:
                sys.exit(
                    f"error: --batch-size: {args.out} holds rig {rig!r} with batch size "
                    f"{entry['batch_size']}, not {args.batch_size}"
                )
            for arm, settings in CODESIGN_ARMS.items():
                done = {r["seed"] for r in entry["rows"][arm]}
                if seed in done:
                    continue
                row = codesign_seed_bat_lab(seed, settings, rig, args.batch_size)
                entry["rows"][arm].append(row)
                entry["rows"][arm].sort(key=lambda r: r["seed"])
                entry["commands"] = sorted({*entry.get("commands", []), command})
                entry["j_star"] = lab_optimum(rig, schedule)
                entry["summary"] = summarize_lab(entry["rows"])
                write_atomic(args.out, report)
                reg = "fails" if row["regret"] is None else f"{row['regret']:+.3f}"
                bias = "-" if row["bias"] is None else f"{row['bias']:+.3f}"
                print(
                    f"{rig} seed {seed} {arm}: regret {reg}, bias {bias}, "
                    f"{row['experiments']} experiments, {row['wall_s']:.0f} s",
                    flush=True,
                )
    for rig in rigs:
        print(json.dumps({rig: part[rig].get("summary")}, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="inner,codesign")
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="shorter co-design budgets")
    ap.add_argument(
        "--plant",
        default="toy",
        choices=["toy", "bat-lab"],
        help="bat-lab: the inner part on the virtual water channel (raw against noise-aware "
        "with the confirmation window, the rig's default)",
    )
    ap.add_argument(
        "--rigs",
        default="default",
        help="bat-lab co-design part: comma-separated rigs, of " + ", ".join(LAB_RIGS),
    )
    ap.add_argument("--batch-size", type=int, default=3, help="bat-lab co-design part")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/noise_aware.json"))
    args = ap.parse_args()
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    for p in parts:
        if p not in ("inner", "codesign"):
            sys.exit(f"error: --parts: unknown part {p!r} (inner, codesign)")
    if args.seeds < (1 if parts == ["codesign"] and args.plant == "bat-lab" else 2):
        sys.exit("error: --seeds: at least 2 seeds are needed for a standard error")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    # the parts can run in separate invocations: each replaces only its own entry
    report: dict[str, Any] = json.loads(args.out.read_text()) if args.out.exists() else {}
    command = " ".join(["python", "benchmarks/noise_aware.py", *sys.argv[1:]])
    if "inner" in parts:
        lab = args.plant == "bat-lab"
        arms = {a: INNER_ARMS[a] for a in ("raw", "noise-aware+confirm")} if lab else INNER_ARMS
        key = "inner_bat-lab" if lab else "inner"
        rows: dict[str, list[dict]] = {a: [] for a in arms}
        for seed in seeds:
            for arm, settings in arms.items():
                rows[arm].append((inner_seed_bat_lab if lab else inner_seed)(seed, settings))
            report[key] = {"command": command, "rows": rows, "summary": summarize(rows)}
            write_atomic(args.out, report)
        print(json.dumps({key: report[key]["summary"]}, indent=1))
    if "codesign" in parts and args.plant == "bat-lab":
        codesign_bat_lab(args, seeds, report, command)
    elif "codesign" in parts:
        key = "codesign_toy"
        rows = {a: [] for a in CODESIGN_ARMS}
        for seed in seeds:
            for arm, settings in CODESIGN_ARMS.items():
                rows[arm].append(codesign_seed(seed, settings, args.quick))
            report[key] = {
                "command": command,
                "quick": args.quick,
                "rows": rows,
                "summary": summarize(rows),
            }
            write_atomic(args.out, report)
            print(
                f"seed {seed}: " + ", ".join(f"{a} {r[-1]['regret']:.4f}" for a, r in rows.items()),
                flush=True,
            )
        print(json.dumps({key: report[key]["summary"]}, indent=1))


if __name__ == "__main__":
    main()
