"""``codesign-bo benchmark --strategies sim-informed``: refused without a simulator, run on
``bat-lab`` (end to end, reduced budgets), prototypes and simulations counted apart."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from codesign_bo.cli import app


def test_a_sim_strategy_without_a_simulator_is_refused_in_one_line(tmp_path):
    res = CliRunner().invoke(
        app,
        ["benchmark", "--strategies", "sim-informed", "--plant", "bat", "--quick",
         "--seeds", "0", "--out", str(tmp_path / "b")],
    )  # fmt: skip
    assert res.exit_code == 2, res.output
    assert (
        "error: --strategies: sim-informed need a simulator beside the plant: --plant bat-lab"
        in (res.output)
    )
    assert "Traceback" not in res.output


def test_sim_informed_runs_on_bat_lab(tmp_path):
    out = tmp_path / "b"
    res = CliRunner().invoke(
        app,
        ["benchmark", "--strategies", "sim-informed", "--plant", "bat-lab", "--quick",
         "--seeds", "0", "--batch-sizes", "2", "--workers", "1", "--executor", "serial",
         "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    (run,) = json.loads((out / "results.json").read_text())["runs"]
    assert "error" not in run, run.get("traceback")
    sims = run["simulations"]
    # the prototypes are the run's experiments; every one had its simulated flight first
    assert sims["flights"] == run["experiments"] >= 2
    assert sims["designs"] == 48 and sims["wall_time_s"] > 0  # SIMULATED_DESIGNS
    assert len(sims["windows_per_flight"]) == run["experiments"]
    assert run["priced_cost_usd"] > 0
