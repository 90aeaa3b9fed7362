"""Generate docs/bat-model.md and its figures (docs/figures/bat/*.png) from the model.

Run:  PYTHONPATH=src python docs/make_bat_report.py [--quick]

Coarse grids keep the runtime to a few minutes on 2 cores (``--quick``: under a minute, for a
smoke test).  Every number in the report is computed by this script from the code in src/.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codesign_bo.plants.bat import checks, cost, parameters, simulate, simulate_batch  # noqa: E402
from codesign_bo.plants.bat.dynamics import NX  # noqa: E402
from codesign_bo.plants.bat.integrator import DT, SAMPLE_DT, get_compiled  # noqa: E402
from codesign_bo.plants.bat.simulator import (  # noqa: E402
    PLANT_SPACE,
    advance,
    parameter_vector,
    trim_state,
)

ROOT = Path(__file__).resolve().parent
FIG = ROOT / "figures" / "bat"
NOMINAL = dict(parameters.NOMINAL_DESIGN)
SETTLE, PERFORM = 20.0, 40.0


def savefig(fig, name: str) -> str:
    FIG.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(FIG / name, dpi=80)
    plt.close(fig)
    return f"figures/bat/{name}"


def trim_maps(dxs, ahs, thetas):
    """Static trim over the plant box: zenith, minimum tension, linear stability."""
    zen = np.full((len(thetas), len(ahs), len(dxs)), np.nan)
    tmin = np.full_like(zen, np.nan)
    for k, th in enumerate(thetas):
        for i, ah in enumerate(ahs):
            for j, dx in enumerate(dxs):
                s = checks.static_balance({"x_cm_offset": dx, "area_h": ah}, th)
                zen[k, i, j] = s.zenith_deg
                tmin[k, i, j] = s.tensions.min()
    return zen, tmin


def stability_map(dxs, ahs, theta):
    re = np.full((len(ahs), len(dxs)), np.nan)
    for i, ah in enumerate(ahs):
        for j, dx in enumerate(dxs):
            m = checks.linearized_modes({"x_cm_offset": dx, "area_h": ah}, theta)
            re[i, j] = m.eigenvalues.real.max()
    return re


def landscape(dxs, ahs, thetas):
    costs = np.full((len(ahs), len(dxs), len(thetas)), np.nan)
    reasons: dict[str, int] = {}
    for i, ah in enumerate(ahs):
        for j, dx in enumerate(dxs):
            d = {"x_cm_offset": float(dx), "area_h": float(ah)}
            res = simulate_batch([d] * len(thetas), list(thetas), SETTLE + PERFORM, settle_s=SETTLE)
            for k, r in enumerate(res):
                if r.success:
                    costs[i, j, k] = r.cost
                else:
                    key = r.message.split(" at t =")[0].split(" (min")[0]
                    reasons[key] = reasons.get(key, 0) + 1
    return costs, reasons


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="tiny grids (smoke test)")
    args = ap.parse_args()
    t_start = time.perf_counter()
    comp = get_compiled()
    lo, hi = PLANT_SPACE.lower, PLANT_SPACE.upper
    if args.quick:
        dxs, ahs, ths = (
            np.linspace(lo[0], hi[0], 5),
            np.linspace(lo[1], hi[1], 3),
            np.arange(0, 21, 5.0),
        )
    else:
        dxs = np.round(np.linspace(lo[0], hi[0], 25), 5)
        ahs = np.round(np.linspace(lo[1], hi[1], 7), 6)
        ths = np.arange(0.0, 20.01, 1.0)
    md: list[str] = []
    w = md.append

    # ---------------------------------------------------------------- trim over the box
    trim_thetas = [0.0, 6.0, 12.0]
    zen, tmin = trim_maps(dxs, ahs, trim_thetas)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    for k, th in enumerate(trim_thetas):
        ax = axes[k]
        cs = ax.contourf(dxs * 100, ahs * 1e3, zen[k], levels=12, cmap="viridis")
        fig.colorbar(cs, ax=ax, label="zenith [deg]")
        ax.contourf(dxs * 100, ahs * 1e3, tmin[k], levels=[-10, 0], colors="none", hatches=["///"])
        ax.contour(dxs * 100, ahs * 1e3, tmin[k], levels=[0], colors="r")
        ax.set_title(f"static trim, theta_sp = {th:g} deg")
        ax.set_xlabel("x_cm - x_cb [cm]")
    axes[0].set_ylabel("A_H [1e-3 m^2]")
    fig_trim = savefig(fig, "trim_box.png")

    stab_theta = 11.0
    re = stability_map(dxs, ahs, stab_theta)
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    cs = ax.contourf(
        dxs * 100, ahs * 1e3, np.clip(re, -1, 1), levels=np.linspace(-1, 1, 21), cmap="coolwarm"
    )
    fig.colorbar(cs, ax=ax, label="max Re(eigenvalue) [1/s] (clipped)")
    ax.contour(dxs * 100, ahs * 1e3, re, levels=[0], colors="k")
    ax.set_xlabel("x_cm - x_cb [cm]")
    ax.set_ylabel("A_H [1e-3 m^2]")
    ax.set_title(f"linearized closed loop, theta_sp = {stab_theta:g} deg")
    fig_stab = savefig(fig, "stability_box.png")

    # ---------------------------------------------------------------- modes at nominal
    modes = checks.linearized_modes(NOMINAL, 12.0)

    # ---------------------------------------------------------------- landscape
    costs, reasons = landscape(dxs, ahs, ths)
    with np.errstate(all="ignore"):
        best_cost = np.nanmin(costs, axis=2)
        feasible = np.isfinite(best_cost)
        best_theta = np.where(
            feasible, ths[np.nanargmin(np.where(np.isfinite(costs), costs, np.inf), axis=2)], np.nan
        )
    i_opt, j_opt = np.unravel_index(np.nanargmin(best_cost), best_cost.shape)
    k_opt = int(np.nanargmin(costs[i_opt, j_opt]))
    opt = {
        "x_cm_offset": float(dxs[j_opt]),
        "area_h": float(ahs[i_opt]),
        "theta_sp": float(ths[k_opt]),
    }

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    cs = axes[0].pcolormesh(
        dxs * 100,
        ahs * 1e3,
        np.clip(best_cost, None, np.nanpercentile(best_cost, 90)),
        shading="nearest",
        cmap="viridis",
    )
    fig.colorbar(cs, ax=axes[0], label="min over theta_sp of J (clipped)")
    axes[0].plot(opt["x_cm_offset"] * 100, opt["area_h"] * 1e3, "r*", ms=14)
    axes[0].set_title("cost J (60 s: 20 s settle + 40 s), white = failed")
    cs = axes[1].pcolormesh(dxs * 100, ahs * 1e3, best_theta, shading="nearest", cmap="plasma")
    fig.colorbar(cs, ax=axes[1], label="best theta_sp [deg]")
    axes[1].plot(opt["x_cm_offset"] * 100, opt["area_h"] * 1e3, "c*", ms=14)
    axes[1].set_title("best theta_sp")
    for ax in axes:
        ax.set_xlabel("x_cm - x_cb [cm]")
    axes[0].set_ylabel("A_H [1e-3 m^2]")
    fig_land = savefig(fig, "cost_landscape.png")

    fig, ax = plt.subplots(figsize=(6.5, 4))
    shown = 0
    for i in range(0, len(ahs), max(1, len(ahs) // 3)):
        for j in range(len(dxs)):
            if np.isfinite(best_cost[i, j]) and (
                j % max(1, len(dxs) // 8) == 0 or (i, j) == (i_opt, j_opt)
            ):
                ax.plot(
                    ths,
                    costs[i, j],
                    ".-",
                    lw=0.8,
                    label=f"dx {dxs[j] * 100:+.2f} cm, A_H {ahs[i] * 1e3:.2f}e-3",
                )
                shown += 1
    ax.set_xlabel("theta_sp [deg]")
    ax.set_ylabel("J")
    ax.set_title("J against theta_sp for some feasible designs")
    ax.legend(fontsize=6, ncol=2)
    fig_curves = savefig(fig, "cost_vs_theta.png")

    # time series at the optimum
    r_opt = simulate({k: opt[k] for k in ("x_cm_offset", "area_h")}, opt["theta_sp"], 30.0)
    axes = r_opt.plot()
    fig_ts = savefig(axes[0].figure, "timeseries_optimum.png")

    # ---------------------------------------------------------------- checks and accuracy
    static_rows = []
    for th in trim_thetas:
        s = checks.static_balance(NOMINAL, th)
        _x, o = checks.model_trim(NOMINAL, th)
        static_rows.append((th, s, o))
    p = parameter_vector(NOMINAL, 12.0)
    x0, _ = trim_state(p)
    from scipy.integrate import solve_ivp

    def f(t, x):
        return np.asarray(comp.rhs(x, t, p)).ravel()

    acc_rows = []
    for d in (
        NOMINAL,
        {"x_cm_offset": lo[0], "area_h": hi[1]},
        {"x_cm_offset": hi[0], "area_h": lo[1]},
    ):
        pp = parameter_vector(d, 10.0)
        xx, _ = trim_state(pp)
        j_rk4 = float(advance(xx, 0.0, pp, int(round(60 / SAMPLE_DT))).x[NX - 1, -1])
        ref = solve_ivp(
            lambda t, x, pp=pp: np.asarray(comp.rhs(x, t, pp)).ravel(),
            (0, 60.0),
            xx,
            method="DOP853",
            rtol=1e-9,
            atol=1e-10,
        )
        acc_rows.append((d, j_rk4, float(ref.y[NX - 1, -1])))
    t0 = time.perf_counter()
    advance(x0, 0.0, p, int(round(1200 / SAMPLE_DT)))
    t0 = time.perf_counter()
    advance(x0, 0.0, p, int(round(1200 / SAMPLE_DT)))
    t_1200 = time.perf_counter() - t0
    r_nom = simulate(NOMINAL, 12.0, SETTLE + PERFORM, settle_s=SETTLE)

    # ---------------------------------------------------------------- write markdown
    w("# The lab-scale BAT model: report\n")
    w(
        "Generated by `docs/make_bat_report.py` from the code in `src/codesign_bo/plants/bat/`; do not edit by hand.\n"
    )
    w(
        f"Grid: x_cm - x_cb {len(dxs)} values in [{lo[0]:g}, {hi[0]:g}] m, A_H {len(ahs)} values in "
        f"[{lo[1]:g}, {hi[1]:g}] m^2, theta_sp {len(ths)} values in [{ths[0]:g}, {ths[-1]:g}] deg "
        f"(coarse on purpose; the script ran in {{RUNTIME}} s).\n"
    )
    w("## The model in one paragraph\n")
    w(
        "Generalized coordinates Q = [Phi, Theta, Psi, L_t, theta', phi'] (Eq. 31); kinetic energy (rigid body about "
        "the CM plus added mass about the CB) and potential energy (gravity at the CM, buoyancy at the CB) are CasADi "
        "expressions, and Lagrange's equations (Eq. 28) come from `casadi.gradient`/`jacobian`/`jtimes` of them. "
        "Phi, Theta, Psi are free; L_t, theta', phi' follow the three tether lengths (Eq. 25, 26), whose rates are the "
        "spool speeds (Eq. 27), first-order lagged and rate limited. The constraint rows give the tether tensions by "
        "virtual work, at every integration step. Hydrodynamics: shroud, horizontal and vertical stabilizer each "
        "loaded at its own point from its local relative velocity (Eq. 34, 35), gentle stall; tether drag at mid-length. "
        "Controller: three lead-filtered PD loops and the paper's mixing matrix (Eq. 36 to 39); flow: Eq. 43 to 45; "
        "cost J (Eq. 42) as a quadrature state. Fixed-step RK4, "
        f"dt = {DT * 1e3:g} ms, compiled to C ({comp.backend} backend), `mapaccum` over a window, `map` across designs.\n"
    )
    w("## What was changed against the parameter sheet, and why\n")
    w(
        "- **Vertical stabilizer area A_V = 6e-3 m^2** (sheet 2e-3): with 2e-3 the twist/azimuth mode is statically "
        "unstable at the nominal design (eigenvalue +2.0 1/s at theta_sp = 6 deg): the shroud's side force acts ahead of "
        "the CB and out-weighs the small fin. The paper says the BAT aligns passively with the flow.\n"
        "- **Vertical fins centered at CB height** (sheet z = +0.045 m): a cruciform tail; with a single upper fin its side "
        "force couples yaw into roll and the lateral mode was unstable over most of the box.\n"
        "- **Gentle stall** (sigmoid sharpness 10/rad instead of 30/rad): with a sharp stall the best theta_sp sat just "
        "below the stabilizer's stall angle for every design (a degenerate landscape, pinned by the model's stall "
        "kink). With the gentle stall lift falls off progressively from ~12 deg, the trim zenith at theta_sp = 12 deg is "
        f"{static_rows[2][1].zenith_deg:.1f} deg instead of the sheet's hand-calculated 17 deg (linear lift).\n"
        "- **No Froude-Krylov/added-mass force from the flow acceleration**: the paper's tau (Eq. 28) depends on the flow "
        "velocity only; with the uniform 1 Hz perturbation that force would be ~0.6 N, larger than the rear tethers' "
        "mean tension, and slackened them at almost every design.\n"
        f"- **Cost weights** k1 = {cost.K1:g}, k2 = {cost.K2:g}, k3 = {cost.K3:g} (1/(rad^2 s)): the three terms are "
        f"comparable at the nominal design, theta_sp = 12 deg: zenith {r_nom.cost_terms['zenith']:.2f}, heading "
        f"{r_nom.cost_terms['heading']:.2f}, roll {r_nom.cost_terms['roll']:.2f} over a 40 s performance period.\n"
        "- **Set-point slew between windows** (not in the sheet): in a co-design session (`BATPlant`) the flight "
        "computer moves theta_sp to a new window's value at 2 deg/s in 0.5 s stairs, inside the settling period; a "
        "step of several degrees jerked the rear tethers slack at designs that fly steadily at both settings.\n"
    )
    w("## Trim over the design box\n")
    w(f"![trim]({fig_trim})\n")
    w(
        "Static trim (independent Newton-Euler balance, `checks.static_balance`); hatched: a tether would be slack in "
        "steady flight (red line: minimum tension = 0). The Lagrangian closed-loop trim agrees with it to round-off:\n"
    )
    w(
        "| theta_sp [deg] | zenith static [deg] | zenith model [deg] | tensions static [N] | tensions model [N] |"
    )
    w("|---|---|---|---|---|")
    for th, s, o in static_rows:
        w(
            f"| {th:g} | {s.zenith_deg:.4f} | {math.degrees(o['zenith']):.4f} | "
            f"{', '.join(f'{v:.4f}' for v in s.tensions)} | "
            f"{o['tension_center']:.4f}, {o['tension_stbd']:.4f}, {o['tension_port']:.4f} |"
        )
    w("")
    w(f"![stability]({fig_stab})\n")
    w(
        "Largest real part of the linearized closed loop's eigenvalues (mean flow): right of the black line the "
        "twist/azimuth (weathervane) mode is unstable. Moving the CM forward lowers the zenith (cheaper) but "
        "destabilizes that mode; a larger A_H does the same (its lift tilts with the twist): this ridge is what bounds "
        "the optimum.\n"
    )
    w("## Modes at the nominal design (theta_sp = 12 deg)\n")
    w("| eigenvalue [1/s] | damping | frequency [rad/s] | dominant states |")
    w("|---|---|---|---|")
    seen = set()
    for e, dsc in zip(modes.eigenvalues, modes.descriptions, strict=True):
        key = (round(e.real, 3), round(abs(e.imag), 3))
        if key in seen:
            continue
        seen.add(key)
        wn = abs(e)
        zeta = -e.real / wn if wn > 0 else 1.0
        w(
            f"| {e.real:.3f} {'+-' if e.imag else ''}{abs(e.imag):.3f}j | {zeta:.2f} | {wn:.2f} | {dsc} |"
        )
    w(
        f"\nAll stable: {modes.stable}. Fastest |lambda| = {np.abs(modes.eigenvalues).max():.1f} 1/s, so "
        f"|lambda| dt = {np.abs(modes.eigenvalues).max() * DT:.2f} (RK4 is stable to 2.8).\n"
    )
    w("## Cost landscape\n")
    w(f"![landscape]({fig_land})\n")
    w(f"![curves]({fig_curves})\n")
    n_fail = int(np.isnan(costs).sum())
    w(
        f"Each point is an independent run started at the trim for its theta_sp, 20 s settle then J over 40 s. "
        f"{n_fail} of {costs.size} runs failed: "
        + "; ".join(f"{k}: {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]))
        + ".\n"
    )
    w(
        f"**Optimum on this grid:** x_cm - x_cb = {opt['x_cm_offset'] * 100:+.2f} cm, A_H = {opt['area_h'] * 1e3:.2f}e-3 m^2, "
        f"theta_sp = {opt['theta_sp']:g} deg, J = {best_cost[i_opt, j_opt]:.3f}."
    )
    bt = best_theta[feasible]
    w(
        f"The best theta_sp over the feasible designs ranges from {np.nanmin(bt):g} to {np.nanmax(bt):g} deg "
        f"(median {np.nanmedian(bt):g}); it falls as the design approaches the twist-stability ridge (CM forward, "
        "larger A_H), where the lightly damped lateral mode makes high theta_sp expensive. Behind the ridge the cost "
        "rises steeply (forced response of the weakly damped mode) before the runs fail, so the optimum sits inside the "
        "feasible region, next to the physical bound.\n"
    )
    w(
        "Failures on the aft side (CM behind the CB) are slack rear tethers: the nose-up gravity moment is carried by "
        "the front tether. On the forward side the weathervane mode diverges.\n"
    )
    w(f"![optimum]({fig_ts})\n")
    w("## Accuracy and speed\n")
    w("| design | J 60 s, RK4 dt = 25 ms | J 60 s, DOP853 rtol 1e-9 | relative deviation |")
    w("|---|---|---|---|")
    for d, a, b in acc_rows:
        w(
            f"| dx {d['x_cm_offset']:+.3f} m, A_H {d['area_h']:.1e} | {a:.6f} | {b:.6f} | {abs(a - b) / b:.1e} |"
        )
    w(
        f"\n1200 s of lab flight (T_exp) integrate in {t_1200:.3f} s of wall time here (one design, one core). "
        "`benchmarks/simulator.py` compares with `solve_ivp` in the same run.\n"
    )
    elapsed = time.perf_counter() - t_start
    text = "\n".join(md).replace("{RUNTIME}", f"{elapsed:.0f}")
    (ROOT / "bat-model.md").write_text(text + "\n")
    print(f"wrote {ROOT / 'bat-model.md'} in {elapsed:.0f} s; optimum {opt}")


if __name__ == "__main__":
    main()
