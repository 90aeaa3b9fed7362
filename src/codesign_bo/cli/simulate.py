"""``codesign-bo simulate``: one closed-loop BAT run for a plant design and a trim pitch."""

from __future__ import annotations

import json
import math
import time

import typer

from ..errors import InvalidInputError
from . import app
from ._common import check_figure_file, user_errors, write_atomically


def _num(x: float) -> float | None:
    return x if isinstance(x, float) and math.isfinite(x) else None


@app.command()
def simulate(
    x_cm_offset: float = typer.Option(
        0.0, "--x-cm-offset", help="x_cm - x_cb [m], in [-0.03, 0.03]."
    ),
    area_h: float = typer.Option(
        3.0e-3, "--area-h", help="Horizontal stabilizer area A_H [m^2], in [1.5e-3, 6e-3]."
    ),
    theta_sp: float = typer.Option(
        12.0, "--theta-sp", help="Trim pitch set-point [deg], in [0, 20]."
    ),
    duration: float = typer.Option(60.0, "--duration", help="Simulated lab time [s]."),
    settle: float = typer.Option(
        0.0, "--settle", help="Seconds excluded from the cost at the start."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of text."),
    plot: str | None = typer.Option(None, "--plot", help="Save the time-series plot to this file."),
) -> None:
    """Simulate the lab-scale BAT under the paper's vortex-shedding flow; print cost, trim, tension."""
    flags = {
        "duration_s": "--duration",
        "settle_s": "--settle",
        "x_cm_offset": "--x-cm-offset",
        "area_h": "--area-h",
        "theta_sp": "--theta-sp",
    }
    with user_errors(flags):
        from ..plants.bat import simulate as run

        # every input and output checked before the simulation
        for name, v in (
            ("--x-cm-offset", x_cm_offset),
            ("--area-h", area_h),
            ("--theta-sp", theta_sp),
            ("--duration", duration),
            ("--settle", settle),
        ):
            if not math.isfinite(v):
                raise InvalidInputError(name, f"must be a finite number, got {v!r}")
        plot_path = check_figure_file(plot, "--plot") if plot is not None else None
        start = time.perf_counter()
        result = run(
            {"x_cm_offset": x_cm_offset, "area_h": area_h}, theta_sp, duration, settle_s=settle
        )
        wall = time.perf_counter() - start
        trim = result.trim()
        if plot_path is not None:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            axes = result.plot()
            fig = axes[0].figure
            fig.tight_layout()
            try:
                write_atomically(
                    plot_path, lambda tmp: fig.savefig(tmp, dpi=110, format=plot_path.suffix[1:])
                )
            except OSError as exc:
                raise InvalidInputError("--plot", f"cannot write {plot}: {exc.strerror}") from None
            finally:
                plt.close(fig)
        if as_json:
            typer.echo(
                json.dumps(
                    {
                        "success": result.success,
                        "message": result.message,
                        "cost": _num(result.cost),
                        "min_tension": _num(result.min_tension),
                        "wall_time_s": wall,
                        "cost_terms": result.cost_terms,
                        "trim": trim,
                        "design": result.design,
                        "theta_sp": result.theta_sp,
                        "duration_s": result.duration,
                        "settle_s": result.settle_s,
                        "plot": plot,
                    }
                )
            )
        else:
            status = "ok" if result.success else f"FAILED: {result.message}"
            typer.echo(f"status        : {status}")
            typer.echo(
                f"cost J        : {result.cost:.6g} (Eq. 42, over t >= {result.settle_s:g} s)"
            )
            if result.cost_terms:
                terms = ", ".join(f"{k} {v:.4g}" for k, v in result.cost_terms.items())
                typer.echo(f"  terms       : {terms}")
            if trim:
                typer.echo(
                    f"trim          : pitch {trim['pitch_end']:.2f} deg (mean {trim['pitch_mean']:.2f}), "
                    f"zenith {trim['zenith_end']:.2f} deg (mean {trim['zenith_mean']:.2f}) at the end "
                    "(mean over the last half)"
                )
            typer.echo(f"min tension   : {result.min_tension:.4g} N")
            typer.echo(f"wall time     : {wall:.3f} s for {result.duration:g} s of lab time")
            if plot:
                typer.echo(f"plot          : {plot}")
        if not result.success:
            raise typer.Exit(code=1)
