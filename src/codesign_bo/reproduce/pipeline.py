"""The reproduction pipeline: studies, re-simulation, figures, reports."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..nested.codesign import CoDesignResult
from .study import STORE_NAME, StudyProgress, StudySettings, run_name, run_studies

__all__ = ["reproduce", "initial_and_final"]


def initial_and_final(result: CoDesignResult) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """The "before" and "after" of Figs. 8 to 10 for one study.

    Before: the first design of the first (space-filling) batch that flew, at the trim pitch
    set-point of its first window (what the plant flew before any tuning).  After: the best
    design at its tuned theta_sp*.  None when nothing flew.
    """
    done = [h for h in result.history if h["state"] == "complete"]
    if not done or result.best_design is None:
        return None
    first = min(done, key=lambda h: (h["iteration"], h["index"]))
    return (
        {"design": first["design"], "id": first["id"]},
        {"design": result.best_design, "theta_sp": result.best_control["theta_sp"]},
    )


def reproduce(
    out_dir: str | Path,
    *,
    batch_sizes: Sequence[int] = (1, 3, 4),
    settings: StudySettings | None = None,
    workers: int | None = None,
    executor: str = "process",
    address: str | None = None,
    resume: bool = False,
    ground_truth: str | Path | None = None,
    progress: Callable[[StudyProgress], None] | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Run the case study for each batch size and write every output into ``out_dir``.

    Returns the summary (as written to ``summary.json``).  Outputs: ``runs.sqlite`` (every
    evaluation and window), ``summary.json``, ``table5.json``, ``meta.json``, ``report.html``
    and the figures ``fig6_convergence.png``, ``fig7_inner_loop.png``, ``fig8_roll_error.png``,
    ``fig9_heading_error.png``, ``fig10_zenith.png``.
    """
    from ..plants.bat import simulate
    from ..store import Store
    from . import figures, report

    settings = settings if settings is not None else StudySettings()
    out = Path(out_dir)
    t0 = time.perf_counter()
    results, times = run_studies(
        batch_sizes,
        settings,
        out,
        workers=workers,
        executor=executor,
        address=address,
        resume=resume,
        progress=progress,
    )
    # window traces from the store (for Fig. 7 and the window counts)
    t1 = time.perf_counter()
    with Store(out / STORE_NAME) as store:
        for b, r in results.items():
            by_id = {e.id: e for e in store.evaluations(run_name(b))}
            for h in r.history:
                h["windows"] = [
                    {"k": w.k, "control": w.control, "cost": w.cost, "success": w.success}
                    for w in store.windows(h["id"])
                ]
                h["result_wall_time_s"] = by_id[h["id"]].wall_time_s
    figs: list[str] = []
    figures.fig6_convergence(
        {b: r.history for b, r in results.items()}, out / "fig6_convergence.png"
    )
    figs.append("fig6_convergence.png")
    # Fig. 7 and Figs. 8-10 from the largest batch size that found something
    chosen = next(
        (b for b in sorted(results, reverse=True) if initial_and_final(results[b]) is not None),
        None,
    )
    resim: dict[str, Any] = {}
    if chosen is not None:
        r = results[chosen]
        best = next(h for h in r.history if h["state"] == "complete" and h["cost"] == r.best_cost)
        trace = figures.replay_inner_loop(
            best["design"],
            best["windows"],
            settings.settle_s,
            settings.perform_s,
            settings.theta_sp_start,
        )
        figures.fig7_inner_loop(
            trace,
            f"best design of batch size {chosen} (evaluation {best['id']})",
            out / "fig7_inner_loop.png",
        )
        figs.append("fig7_inner_loop.png")
        before, after = initial_and_final(r)
        first = next(h for h in r.history if h["id"] == before["id"])
        before["theta_sp"] = (
            first["windows"][0]["control"]["theta_sp"]
            if first["windows"]
            else settings.theta_sp_start
        )
        duration = max(120.0, 3 * (settings.settle_s + settings.perform_s))
        sims = [
            simulate(x["design"], x["theta_sp"], duration, settle_s=settings.settle_s)
            for x in (before, after)
        ]
        labels = (
            f"before: initial design, theta_sp = {before['theta_sp']:.1f} deg (J = {sims[0].cost:.3g})",
            f"after: best design, theta_sp* = {after['theta_sp']:.1f} deg (J = {sims[1].cost:.3g})",
        )
        figs += [p.name for p in figures.fig8_to_10(sims[0], sims[1], labels, out)]
        resim = {
            "batch_size": chosen,
            "duration_s": duration,
            "before": {
                **before,
                "cost": sims[0].cost,
                "success": sims[0].success,
                "message": sims[0].message,
            },
            "after": {
                **after,
                "cost": sims[1].cost,
                "success": sims[1].success,
                "message": sims[1].message,
            },
        }
    t_fig = time.perf_counter() - t1
    gt = report.load_ground_truth(ground_truth)
    summary = report.summarize(results, gt)
    table = report.table5(summary)
    times.update({"figures_s": t_fig, "total_s": time.perf_counter() - t0})
    meta = {
        "command": command,
        "settings": settings.to_dict(),
        "batch_sizes": list(results),
        "workers": workers,
        "executor": executor,
        "ground_truth": gt and {k: gt[k] for k in ("optimum", "command", "grid_shape") if k in gt},
        "resimulation": resim,
        "wall_time_s": times,
        "figures": figs,
    }
    _dump(out / "summary.json", summary)
    _dump(out / "table5.json", table)
    _dump(out / "meta.json", meta)
    report.write_html(out / "report.html", summary, table, figs, meta)
    return summary


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Mapping):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def _dump(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(obj), indent=1) + "\n")
    tmp.replace(path)
