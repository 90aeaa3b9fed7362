"""Figures of the reproduction: the paper's Figs. 6 to 10 from our runs.

* Fig. 6: plant parameters, control parameter and integral cost per outer iteration, one line
  per batch element, one panel set per batch size (:func:`fig6_convergence`).
* Fig. 7: trim pitch set-point and actual pitch over the inner loop of one design, replayed
  from the stored window trace (:func:`replay_inner_loop`, :func:`fig7_inner_loop`).
* Figs. 8 to 10: roll error, heading error and zenith angle before and after optimization,
  re-simulated independently at the initial and at the final design (:func:`fig8_to_10`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "fig6_convergence",
    "fig7_inner_loop",
    "fig7_windows",
    "fig8_to_10",
    "render_fig7",
    "render_fig8_to_10",
    "replay_inner_loop",
]

_PLANT = (("x_cm_offset", "x_cm - x_cb [cm]", 100.0), ("area_h", "A_H [1e-3 m^2]", 1e3))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:  # noqa: ANN001
    """Write the figure beside ``path``, then rename: never a half-written figure."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        fig.tight_layout()
        fig.savefig(tmp, dpi=110, format=path.suffix[1:] or "png")
        tmp.replace(path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path


def fig6_convergence(
    histories: Mapping[int, Sequence[Mapping[str, Any]]],
    path: Path,
    plant: Sequence[tuple[str, str, float]] = _PLANT,
    control: tuple[str, str] = ("theta_sp", "theta_sp* [deg]"),
) -> Path:
    """Fig. 6: one column per batch size; rows x_cm - x_cb, A_H, theta_sp*, J per iteration.

    ``histories[b]`` are the evaluation rows of :attr:`CoDesignResult.history`.  Each line is
    one batch element (its index in the batch); failed evaluations are crosses on the plant
    rows and absent from the others.  ``plant`` (name, axis label, scale) and ``control``
    (name, axis label) choose the rows for another plant (a lab campaign's own parameters).
    """
    plt = _plt()
    sizes = sorted(histories)
    n_rows = len(plant) + 2
    fig, axes = plt.subplots(
        n_rows, len(sizes), figsize=(max(4.2 * len(sizes), 7.0), 2.25 * n_rows), squeeze=False
    )
    for col, b in enumerate(sizes):
        rows = histories[b]
        n_idx = max((r["index"] for r in rows), default=0) + 1
        for k in range(n_idx):
            mine = [r for r in rows if r["index"] == k]
            it = np.array([r["iteration"] + 1 for r in mine])
            ok = np.array([r["state"] == "complete" for r in mine], dtype=bool)
            color = f"C{k}"
            for row, (name, label, scale) in enumerate(plant):
                v = np.array([r["design"][name] * scale for r in mine])
                ax = axes[row][col]
                ax.plot(it, v, "-", color=color, alpha=0.5, lw=1)
                ax.plot(it[ok], v[ok], "o", color=color, ms=4, label=f"element {k + 1}")
                ax.plot(it[~ok], v[~ok], "x", color=color, ms=6)
                ax.set_ylabel(label)
            th = np.array(
                [
                    (r.get("control_best") or {}).get(control[0], np.nan)
                    if r["state"] == "complete"
                    else np.nan
                    for r in mine
                ],
                dtype=float,
            )
            J = np.array([r["cost"] if r["state"] == "complete" else np.nan for r in mine], float)
            axes[-2][col].plot(it, th, "o-", color=color, ms=4)
            axes[-2][col].set_ylabel(control[1])
            axes[-1][col].plot(it, J, "o-", color=color, ms=4)
            axes[-1][col].set_ylabel(f"J at {control[0]}*")
        axes[0][col].set_title(f"batch size {b}")
        axes[0][col].legend(fontsize=7, loc="best")
        axes[-1][col].set_xlabel("outer iteration")
        finite = [r["cost"] for r in rows if r["state"] == "complete"]
        if finite:
            lo, hi = min(finite), np.percentile(finite, 90)
            axes[-1][col].set_ylim(lo - 0.05 * (hi - lo + 1e-9), hi + 0.3 * (hi - lo + 1e-9))
    fig.suptitle("Fig. 6: plant parameters, control parameter and cost per iteration (x: failed)")
    return _save(plt, fig, path)


def replay_inner_loop(
    design: Mapping[str, float],
    windows: Sequence[Mapping[str, Any]],
    settle_s: float,
    perform_s: float,
    theta_sp_start: float = 10.0,
) -> dict[str, np.ndarray]:
    """Fly the recorded window sequence again (same settings, same crashes and relaunches).

    The simulator is deterministic, so this reproduces the inner loop's flight exactly;
    returns time (s), theta_sp (deg, the set-point as slewed) and pitch (deg).
    """
    from ..plants.bat import BATPlant

    plant = BATPlant(theta_sp_start=theta_sp_start)
    session = plant.start(design)
    t: list[np.ndarray] = []
    th: list[np.ndarray] = []
    pitch: list[np.ndarray] = []
    t0 = 0.0
    for w in windows:
        res = session.run_window(w["control"], settle_s, perform_s)
        if res.t.size:
            t.append(t0 + np.asarray(res.t) - res.t[0])
            th.append(np.asarray(res.series["theta_sp"]))
            pitch.append(np.asarray(res.series["pitch"]))
        t0 += settle_s + perform_s
        if not res.success:
            session = plant.start(design)

    def cat(xs: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(xs) if xs else np.zeros(0)

    return {"t": cat(t), "theta_sp": cat(th), "pitch": cat(pitch)}


def fig7_inner_loop(trace: Mapping[str, np.ndarray], title: str, path: Path) -> Path:
    """Fig. 7: the trim pitch set-point and the actual pitch over one inner loop."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.plot(trace["t"], trace["pitch"], lw=0.6, label="actual pitch")
    ax.plot(trace["t"], trace["theta_sp"], lw=1.6, label="trim pitch set-point theta_sp")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle [deg]")
    ax.set_title(f"Fig. 7: inner loop, {title}")
    ax.legend(fontsize=8)
    return _save(plt, fig, path)


def fig7_windows(
    windows: Sequence[Mapping[str, Any]],
    window_s: float,
    control: tuple[str, str],
    title: str,
    path: Path,
) -> Path:
    """Fig. 7 from a recorded window trace alone (a lab flight, no simulator to replay):
    the setting held in each window (stairs) above the window's measured cost (x: failed)."""
    plt = _plt()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    k = np.array([w["k"] for w in windows], dtype=float)
    u = np.array([w["control"][control[0]] for w in windows], dtype=float)
    if k.size:
        top.step(np.append(k, k[-1] + 1) * window_s, np.append(u, u[-1]), where="post", lw=1.6)
    top.set_ylabel(control[1])
    top.set_title(f"Fig. 7: inner loop, {title}")
    ok = np.array([bool(w["success"]) for w in windows], dtype=bool)
    J = np.array([w["cost"] if w["success"] else np.nan for w in windows], dtype=float)
    bottom.plot((k[ok] + 0.5) * window_s, J[ok], "o-", ms=4, label="window cost J")
    if (~ok).any():
        bottom.plot((k[~ok] + 0.5) * window_s, np.zeros((~ok).sum()), "x", ms=7, label="failed")
    bottom.set_xlabel("time [s]")
    bottom.set_ylabel("J (performance period)")
    bottom.legend(fontsize=8)
    return _save(plt, fig, path)


def fig8_to_10(
    before: Any, after: Any, labels: tuple[str, str], out_dir: Path, zoom_s: float = 30.0
) -> list[Path]:
    """Figs. 8, 9, 10: roll error, heading error and zenith angle, before vs after.

    ``before``/``after`` are :class:`~codesign_bo.plants.bat.SimulationResult` runs.  Roll and
    heading errors are zoomed to the last ``zoom_s`` seconds, as in the paper.
    """
    plt = _plt()
    paths = []
    spec = (
        ("fig8_roll_error.png", "roll", "roll error phi - phi_sp [deg]", True, "Fig. 8"),
        (
            "fig9_heading_error.png",
            "heading_error",
            "heading error psi - psi_flow [deg]",
            True,
            "Fig. 9",
        ),
        ("fig10_zenith.png", "zenith", "zenith angle Phi [deg]", False, "Fig. 10"),
    )
    for fname, key, ylabel, zoom, tag in spec:
        fig, ax = plt.subplots(figsize=(6, 3.4))
        for res, label, style in ((before, labels[0], "-"), (after, labels[1], "-")):
            t = np.asarray(res.t)
            y = np.asarray(res.states[key])
            if zoom and t.size:
                m = t >= t[-1] - zoom_s
                t, y = t[m], y[m]
            ax.plot(t, y, style, lw=1.0, label=label + ("" if res.success else f" ({res.message})"))
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(
            f"{tag}: {'(zoomed) ' if zoom else ''}{ylabel.split(' [')[0]}, before and after"
        )
        ax.legend(fontsize=7)
        paths.append(_save(plt, fig, out_dir / fname))
    return paths


def render_fig7(
    design: Mapping[str, float],
    windows: Sequence[Mapping[str, Any]],
    settle_s: float,
    perform_s: float,
    theta_sp_start: float,
    title: str,
    path: Path,
) -> Path:
    """Worker task: replay one inner loop and draw Fig. 7."""
    trace = replay_inner_loop(design, windows, settle_s, perform_s, theta_sp_start)
    return fig7_inner_loop(trace, title, path)


def flight_statistics(res: Any, settle_s: float) -> dict[str, float]:
    """RMS roll and heading errors and mean zenith angle (deg) after the settling period."""
    t = np.asarray(res.t)
    m = t >= settle_s
    if not res.success or not m.any():
        return {}

    def rms(key: str) -> float:
        return float(np.sqrt(np.mean(np.asarray(res.states[key])[m] ** 2)))

    return {
        "rms_roll_error_deg": rms("roll"),
        "rms_heading_error_deg": rms("heading_error"),
        "mean_zenith_deg": float(np.mean(np.asarray(res.states["zenith"])[m])),
    }


def render_fig8_to_10(
    before: Mapping[str, Any],
    after: Mapping[str, Any],
    settle_s: float,
    duration_s: float,
    out_dir: Path,
) -> dict[str, Any]:
    """Worker task: simulate the initial and the final design independently, draw Figs. 8-10.

    ``before``/``after`` hold ``design`` and ``theta_sp``; returns what was simulated, with
    the :func:`flight_statistics` of each run.
    """
    from ..plants.bat import simulate

    sims = [
        simulate(x["design"], x["theta_sp"], duration_s, settle_s=settle_s) for x in (before, after)
    ]
    labels = (
        f"before: initial design, theta_sp = {before['theta_sp']:.1f} deg (J = {sims[0].cost:.3g})",
        f"after: best design, theta_sp* = {after['theta_sp']:.1f} deg (J = {sims[1].cost:.3g})",
    )
    paths = fig8_to_10(sims[0], sims[1], labels, out_dir)
    return {
        "duration_s": duration_s,
        "settle_s": settle_s,
        "before": {
            **before,
            "cost": sims[0].cost,
            "success": sims[0].success,
            "message": sims[0].message,
            **flight_statistics(sims[0], settle_s),
        },
        "after": {
            **after,
            "cost": sims[1].cost,
            "success": sims[1].success,
            "message": sims[1].message,
            **flight_statistics(sims[1], settle_s),
        },
        "figures": [p.name for p in paths],
    }
