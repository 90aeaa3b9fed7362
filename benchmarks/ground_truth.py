"""Ground truth of the BAT case study: the global optimum of J over the 3-D design space.

J(p_p, theta_sp) is measured exactly as the co-design's inner loop measures a window: the BAT
flies trimmed at ``theta_sp`` in the vortex-shedding flow, settles for ``SETTLE_S`` and the cost
of Eq. 42 is integrated over the next ``PERFORM_S`` (the reproduction's window schedule).  The
search is a dense grid over (x_cm - x_cb, A_H, theta_sp), then bounded Nelder-Mead from the best
grid points; runs that fail (slack tether, divergence) count as infeasible.  The result is cached
in ``src/codesign_bo/data/ground_truth.json`` (package data), which ``codesign-bo reproduce`` reads to give the
regret of what the co-design found.

    python benchmarks/ground_truth.py [--workers 2] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

SETTLE_S = 20.0
PERFORM_S = 40.0
OUT = Path(__file__).resolve().parents[1] / "src" / "codesign_bo" / "data" / "ground_truth.json"


def window_cost(point: tuple[float, float, float]) -> float:
    """J of one window at (x_cm_offset [m], area_h [m^2], theta_sp [deg]); inf if it fails."""
    from codesign_bo.plants.bat import BATPlant

    x, a, th = point
    session = BATPlant(theta_sp_start=th).start({"x_cm_offset": x, "area_h": a})
    res = session.run_window({"theta_sp": th}, SETTLE_S, PERFORM_S)
    return float(res.cost) if res.success and math.isfinite(res.cost) else math.inf


def _costs(points: list[tuple[float, float, float]], pool: ProcessPoolExecutor) -> np.ndarray:
    return np.array(list(pool.map(window_cost, points, chunksize=64)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="coarse grid (a smoke test)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    from codesign_bo.plants.bat import CONTROL_SPACE, PLANT_SPACE

    lo = np.concatenate([PLANT_SPACE.lower, CONTROL_SPACE.lower])
    hi = np.concatenate([PLANT_SPACE.upper, CONTROL_SPACE.upper])
    shape = (7, 4, 5) if args.quick else (49, 19, 21)
    axes = [np.linspace(lo[i], hi[i], shape[i]) for i in range(3)]
    grid = [(float(x), float(a), float(t)) for x in axes[0] for a in axes[1] for t in axes[2]]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        J = _costs(grid, pool).reshape(shape)
        t_grid = time.perf_counter() - t0
        feasible = np.isfinite(J)
        order = np.argsort(np.where(feasible, J, np.inf), axis=None)
        starts = [np.unravel_index(i, shape) for i in order[:5]]

        def scaled(u: np.ndarray) -> tuple[float, float, float]:
            z = lo + np.clip(u, 0, 1) * (hi - lo)
            return float(z[0]), float(z[1]), float(z[2])

        refined = []
        n_refine = 0
        for idx in starts:
            u0 = np.array([idx[i] / (shape[i] - 1) for i in range(3)])

            def f(u: np.ndarray) -> float:
                return window_cost(scaled(u))

            res = minimize(
                f,
                u0,
                method="Nelder-Mead",
                bounds=[(0, 1)] * 3,
                options={
                    "xatol": 1e-3,
                    "fatol": 1e-4,
                    "maxfev": 40 if args.quick else 150,
                    "initial_simplex": np.vstack(
                        [u0] + [u0 + 0.02 * np.eye(3)[i] for i in range(3)]
                    ).clip(0, 1),
                },
            )
            n_refine += res.nfev
            refined.append((float(res.fun), scaled(res.x)))
    best_J, best = min(refined)
    grid_best = np.unravel_index(int(order[0]), shape)
    # best theta_sp per plant design on the grid (the coupling co-design exploits)
    best_theta = np.where(
        feasible.any(axis=2), axes[2][np.argmin(np.where(feasible, J, np.inf), axis=2)], np.nan
    )
    out = {
        "what": "global minimum of the BAT window cost J over (x_cm_offset, area_h, theta_sp)",
        "settle_s": SETTLE_S,
        "perform_s": PERFORM_S,
        "command": "python benchmarks/ground_truth.py" + (" --quick" if args.quick else ""),
        "grid_shape": list(shape),
        "grid_axes": {
            "x_cm_offset": axes[0].tolist(),
            "area_h": axes[1].tolist(),
            "theta_sp": axes[2].tolist(),
        },
        "grid_feasible_fraction": float(feasible.mean()),
        "grid_best": {
            "x_cm_offset": float(axes[0][grid_best[0]]),
            "area_h": float(axes[1][grid_best[1]]),
            "theta_sp": float(axes[2][grid_best[2]]),
            "J": float(J[grid_best]),
        },
        "optimum": {"x_cm_offset": best[0], "area_h": best[1], "theta_sp": best[2], "J": best_J},
        "min_J_over_theta": np.where(
            feasible.any(axis=2), np.min(np.where(feasible, J, np.inf), axis=2), np.nan
        ).tolist(),
        "best_theta_sp": best_theta.tolist(),
        "evaluations": {"grid": int(J.size), "refine": int(n_refine)},
        "wall_time_s": {"grid": t_grid, "total": time.perf_counter() - t0},
    }
    out = json.loads(json.dumps(out).replace("NaN", "null"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    o = out["optimum"]
    print(
        f"grid {shape} ({out['grid_feasible_fraction']:.0%} feasible) in {t_grid:.0f} s; optimum "
        f"x_cm_offset={o['x_cm_offset']:+.5f} m, area_h={o['area_h']:.3e} m^2, "
        f"theta_sp={o['theta_sp']:.2f} deg, J={o['J']:.4f}; written to {args.out}"
    )


if __name__ == "__main__":
    main()
