"""BAT simulator interface: simulate, results, sessions, batches, the protocol, the CLI."""

from __future__ import annotations

import json
import math
import pickle

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from typer.testing import CliRunner

from codesign_bo.cli import app
from codesign_bo.errors import InvalidInputError, ParameterError
from codesign_bo.nested.protocols import Plant, Session, WindowResult
from codesign_bo.plants.bat import BATPlant, simulate, simulate_batch

NOMINAL = {"x_cm_offset": 0.0, "area_h": 3.0e-3}


def test_simulate_result_fields():
    r = simulate(NOMINAL, 12.0, 30.0, settle_s=10.0)
    assert r.success and r.message == "ok"
    assert r.cost > 0 and math.isfinite(r.cost)
    assert sum(r.cost_terms.values()) == pytest.approx(r.cost, rel=2e-2)
    assert r.min_tension > 0
    assert r.t.shape == r.states["zenith"].shape == r.zenith.shape
    assert r.t[-1] == pytest.approx(30.0 - 0.05)
    assert 15.0 < float(np.mean(r.states["zenith"])) < 25.0
    assert float(np.mean(r.states["pitch"][r.t > 10])) == pytest.approx(12.0, abs=0.2)
    df = r.to_pandas()
    assert {"pitch", "roll", "heading_error", "zenith", "tension_center"} <= set(df.columns)
    assert len(df) == r.t.size
    axes = r.plot()
    assert len(axes) == 4


def test_out_of_range_design_raises_parameter_error():
    with pytest.raises(ParameterError, match="area_h"):
        simulate({"x_cm_offset": 0.0, "area_h": 0.1}, 5.0, 10.0)
    with pytest.raises(ParameterError, match="theta_sp"):
        simulate(NOMINAL, 30.0, 10.0)
    with pytest.raises(InvalidInputError, match="duration_s"):
        simulate(NOMINAL, 5.0, -1.0)


def test_physical_failure_is_reported_not_raised():
    r = simulate({"x_cm_offset": 0.03, "area_h": 6.0e-3}, 12.0, 30.0)
    assert not r.success
    assert "slack" in r.message or "diverg" in r.message
    assert math.isnan(r.cost)
    assert r.t.size > 0  # history up to the failure


def test_plant_protocol_and_pickling():
    plant = pickle.loads(pickle.dumps(BATPlant()))
    assert isinstance(plant, Plant)
    assert plant.plant_space.names == ("x_cm_offset", "area_h")
    assert plant.control_space.names == ("theta_sp",)
    session = plant.start(NOMINAL)
    assert isinstance(session, Session)
    with pytest.raises(ParameterError):
        plant.start({"x_cm_offset": 1.0, "area_h": 3e-3})


def test_session_windows_continue_one_flight():
    plant = BATPlant(theta_sp_start=10.0)
    s1 = plant.start(NOMINAL)
    w1 = s1.run_window({"theta_sp": 10.0}, settle_s=5.0, perform_s=10.0)
    w2 = s1.run_window({"theta_sp": 10.0}, settle_s=0.0, perform_s=15.0)
    assert isinstance(w1, WindowResult) and w1.success and w2.success
    # the same flight in one piece: costs over [5, 15] and [15, 30]
    r = simulate(NOMINAL, 10.0, 30.0, settle_s=5.0)
    assert w1.cost + w2.cost == pytest.approx(r.cost, rel=1e-9)
    assert w2.t[0] == pytest.approx(15.0)
    for name in ("theta_sp", "pitch", "roll", "heading_error", "zenith"):
        assert w1.series[name].shape == w1.t.shape
    assert w1.info["min_tension"] > 0
    # the settle part is excluded: a window with a long settle costs less than the whole window
    w3 = s1.run_window({"theta_sp": 14.0}, settle_s=10.0, perform_s=5.0)
    assert w3.success and 0 < w3.cost < w1.cost
    s1.close()


def test_failed_session_stays_failed():
    session = BATPlant().start({"x_cm_offset": 0.03, "area_h": 6.0e-3})
    w = session.run_window({"theta_sp": 12.0}, 5.0, 20.0)
    assert not w.success and w.message
    w2 = session.run_window({"theta_sp": 12.0}, 5.0, 20.0)
    assert not w2.success and "already failed" in w2.message


def test_batch_matches_single_runs():
    designs = [NOMINAL, {"x_cm_offset": -0.01, "area_h": 4.0e-3}]
    batch = simulate_batch(designs, [12.0, 8.0], 20.0, settle_s=5.0)
    for d, th, b in zip(designs, (12.0, 8.0), batch, strict=True):
        single = simulate(d, th, 20.0, settle_s=5.0)
        assert b.success == single.success
        assert b.cost == pytest.approx(single.cost, rel=1e-12)
        np.testing.assert_allclose(b.states["zenith"], single.states["zenith"])


runner = CliRunner()


def test_cli_json():
    res = runner.invoke(
        app,
        [
            "simulate",
            "--x-cm-offset",
            "0",
            "--area-h",
            "0.003",
            "--theta-sp",
            "12",
            "--duration",
            "10",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    obj = json.loads(res.output)
    assert {"success", "message", "cost", "min_tension", "wall_time_s"} <= set(obj)
    assert obj["success"] is True and obj["cost"] > 0


def test_cli_text_and_plot(tmp_path):
    out = tmp_path / "run.png"
    res = runner.invoke(app, ["simulate", "--duration", "5", "--plot", str(out)])
    assert res.exit_code == 0, res.output
    assert "cost J" in res.output and "min tension" in res.output and "wall time" in res.output
    assert out.stat().st_size > 1000


def test_cli_bad_value_names_the_field():
    res = runner.invoke(app, ["simulate", "--area-h", "1", "--duration", "5"])
    assert res.exit_code == 2
    assert "--area-h" in res.output  # the option the user typed
    assert "Traceback" not in res.output


def test_window_result_to_pandas_and_plot():
    import matplotlib

    matplotlib.use("Agg")
    session = BATPlant().start({"x_cm_offset": 0.0, "area_h": 3.0e-3})
    w = session.run_window({"theta_sp": 12.0}, settle_s=2.0, perform_s=3.0)
    df = w.to_pandas()
    assert {"pitch", "roll", "heading_error", "zenith", "theta_sp"} <= set(df.columns)
    assert np.array_equal(df.index.to_numpy(), w.t) and len(df) == round(5.0 / 0.05)
    assert np.allclose(df["roll"].to_numpy(), w.series["roll"])
    ax = w.plot()
    assert len(ax.get_lines()) == len(w.series)
