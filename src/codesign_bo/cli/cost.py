"""``codesign-bo cost``: the experiment cost model (paper Eq. 46 to 50) for a batch size and iteration count."""

from __future__ import annotations

import json

import typer

from ..economics import TABLE4 as _T4  # light import; the one home of the defaults
from . import app
from ._common import user_errors


@app.command("cost")
def cost(
    batch_size: int = typer.Option(..., "--batch-size", "-n", help="N, plant designs per batch."),
    iterations: int = typer.Option(
        None,
        "--iterations",
        "-k",
        help="N_convergence, outer iterations. Default: the paper's implied count for N = 1, 3, 4.",
    ),
    as_json: bool = typer.Option(
        False,
        "--json",
        help="Print one JSON object: 'total' in whole dollars (as Table 5), 'total_exact', "
        "the components per iteration and the parameters used.",
    ),
    c_eng_per_hour: float = typer.Option(_T4.c_eng_per_hour, help="Employee cost, $/h."),
    c_recharge_per_day: float = typer.Option(
        _T4.c_recharge_per_day, help="Equipment recharge, $/day."
    ),
    c_wrecharge_per_day: float = typer.Option(
        _T4.c_wrecharge_per_day, help="Water channel recharge, $/day."
    ),
    c_lost_time_per_day: float = typer.Option(
        _T4.c_lost_time_per_day, help="Opportunity cost of lost time, $/day."
    ),
    t_print_h: float = typer.Option(_T4.t_print_h, help="Main body print time, h."),
    t_3dfins_h: float = typer.Option(_T4.t_3dfins_h, help="Fin print time, h."),
    t_lead_days: float = typer.Option(_T4.t_lead_days, help="Lead time, days."),
    t_setup_min: float = typer.Option(_T4.t_setup_min, help="Experiment set-up time, min."),
    t_reconfig_min: float = typer.Option(
        _T4.t_reconfig_min, help="Model reconfiguration time, min."
    ),
    t_exp_s: float = typer.Option(_T4.t_exp_s, help="One inner-loop experiment, s."),
    m: int = typer.Option(_T4.m, help="Employees printing the model and fins."),
    m_prime: int = typer.Option(_T4.m_prime, "--m-prime", help="Employees conducting experiments."),
    hours_per_day: float = typer.Option(
        _T4.hours_per_day, help="Hours in a 'day' of the per-day rates."
    ),
) -> None:
    """Cost of a water-channel campaign (Eq. 50) with its components (Eq. 46 to 49)."""
    from dataclasses import fields

    from ..economics import CostParameters, c_total, paper_iterations

    flags = {f.name: "--" + f.name.replace("_", "-") for f in fields(CostParameters)}
    with user_errors({**flags, "batch_size": "--batch-size", "iterations": "--iterations"}):
        params = CostParameters(
            c_eng_per_hour=c_eng_per_hour,
            c_recharge_per_day=c_recharge_per_day,
            c_wrecharge_per_day=c_wrecharge_per_day,
            c_lost_time_per_day=c_lost_time_per_day,
            t_print_h=t_print_h,
            t_3dfins_h=t_3dfins_h,
            t_lead_days=t_lead_days,
            t_setup_min=t_setup_min,
            t_reconfig_min=t_reconfig_min,
            t_exp_s=t_exp_s,
            m=m,
            m_prime=m_prime,
            hours_per_day=hours_per_day,
        )
        if iterations is None:
            iterations = paper_iterations(batch_size)
        breakdown = c_total(batch_size, iterations, params)

    if as_json:
        typer.echo(json.dumps(breakdown.to_dict()))
        return

    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"Experiment cost, N = {breakdown.batch_size} per batch, "
        f"{breakdown.iterations} iterations"
    )
    table.add_column("component")
    table.add_column("equation")
    table.add_column("per iteration ($)", justify="right")
    table.add_column(f"x {breakdown.iterations} ($)", justify="right")
    rows = [
        ("C_3D (print main bodies)", "46", breakdown.c_3d),
        ("C_3DFins (print fins)", "47", breakdown.c_3d_fins),
        ("C_lead (lead time)", "48", breakdown.c_lead),
        ("C_Wchannel (water channel)", "49", breakdown.c_wchannel),
    ]
    for name, eq, value in rows:
        table.add_row(name, eq, f"{value:,.2f}", f"{value * breakdown.iterations:,.2f}")
    table.add_section()
    table.add_row(
        "C_total",
        "50",
        f"{breakdown.per_iteration:,.2f}",
        f"{breakdown.total:,.2f} (≈ ${breakdown.total_dollars:,})",
    )
    Console().print(table)
