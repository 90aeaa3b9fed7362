"""SimulatorSettings.trusted_optimum: the simulator's own optimum of design and setting, searched
once the first prototypes agree with their simulated flights, built first in the next batch
and recommended at the simulator's setting when it flies as the simulator says."""

from __future__ import annotations

import math

import pytest
from _simulators import Counting as _Counting
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo import BatchBayesianOptimizer, ConvergenceRule, NestedCoDesign, Space
from codesign_bo.errors import InvalidInputError
from codesign_bo.nested.codesign import OPTIMUM_FLOWN
from codesign_bo.nested.sim_optimum import OPTIMUM_EVALUATIONS, SimulatorOptimum, joint_window
from codesign_bo.nested.simulation import SIMULATOR_KEYS_ADDED, SimulatorSettings
from codesign_bo.nested.strategies import get_strategy
from codesign_bo.nested.windows import WindowSchedule
from codesign_bo.plants.toy import FirstOrderToyPlant, NoisyToyPlant
from codesign_bo.store import Store

SCHEDULE = (5.0, 5.0)


def _answer(found):
    """An answer without its compute time (which no two runs share)."""
    return None if found is None else {k: v for k, v in found.items() if k != "wall_time_s"}


def _codesign(simulator, store, *, plant=None, name="toy", **options):
    return NestedCoDesign(
        plant if plant is not None else NoisyToyPlant(noise_sd=0.02),
        simulator=simulator,
        strategy=get_strategy("sim-informed", simulator=SimulatorSettings(designs=4, **options)),
        batch_size=2,
        schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=100.0),
        executor="serial",
        convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=4),
        seed=1,
        store=store,
        run_name=name,
    )


def _window_optimum(plant, a, b):
    """The toy's one-window cost minimized over the setting by a fine scan (the reference)."""
    us = [0.3 + 0.0005 * i for i in range(801)]
    return min(us, key=lambda u: joint_window(plant, {"a": a, "b": b}, {"u": u}, *SCHEDULE)["cost"])


def test_the_search_finds_the_simulators_optimum_of_design_and_setting():
    """On the deterministic toy the plant optimum is known (a = 0.3, b = 0.6) and the best
    setting of one window is a scan's: the search lands on both, within its windows."""
    sim = NoisyToyPlant(noise_sd=0.0)
    store = Store.memory()
    start = {"a": 0.5, "b": 0.4, "u": 0.4}
    best = SimulatorOptimum(store, "r").search(
        sim, sim.plant_space, sim.control_space, SCHEDULE, 60, start
    )
    assert abs(best["design"]["a"] - 0.3) < 0.02 and abs(best["design"]["b"] - 0.6) < 0.02
    ref = _window_optimum(sim, best["design"]["a"], best["design"]["b"])
    assert abs(best["control"]["u"] - ref) < 0.01
    windows = store.evaluations("r/simulator-optimum")
    assert best["evaluations"] == 60
    assert len([e for e in windows if e.state.final]) == 60
    # the answer is the lowest window flown (the simulator is deterministic)
    assert best["cost"] == min(e.cost for e in windows if e.cost is not None)
    assert best["cost"] < joint_window(sim, {"a": 0.5, "b": 0.4}, {"u": 0.4}, *SCHEDULE)["cost"]


def test_a_killed_search_resumes_and_flies_only_the_windows_it_had_not():
    """Killed at its 15th window, the search keeps the 14 it flew; resumed, it asks the same
    points again and flies only the rest: the same answer as a search never killed."""
    sim = NoisyToyPlant(noise_sd=0.0)
    start = {"a": 0.5, "b": 0.4, "u": 0.4}
    whole = SimulatorOptimum(Store.memory(), "r").search(
        sim, sim.plant_space, sim.control_space, SCHEDULE, 30, start
    )
    store = Store.memory()
    killed = _Counting(sim, stop=15)
    with pytest.raises(KeyboardInterrupt):
        SimulatorOptimum(store, "r").search(
            killed, sim.plant_space, sim.control_space, SCHEDULE, 30, start
        )
    kept = [e for e in store.evaluations("r/simulator-optimum") if e.state.final]
    assert len(kept) == 14
    again = _Counting(sim)
    resumed = SimulatorOptimum(store, "r").search(
        again, sim.plant_space, sim.control_space, SCHEDULE, 30, start
    )
    assert again.started == 30 - 14
    assert _answer(resumed) == _answer(whole)
    # asked once more, the stored answer: nothing flies
    third = _Counting(sim)
    stored = SimulatorOptimum(store, "r").search(
        third, sim.plant_space, sim.control_space, SCHEDULE, 30, start
    )
    assert _answer(stored) == _answer(whole)
    assert third.started == 0


def test_a_trusted_run_builds_the_optimum_first_and_recommends_it_at_the_simulators_setting():
    """The simulator is the rig without its noise: the first prototypes agree, the optimum is
    searched before the second batch, that batch starts exactly at its design, and the run
    stops after it, recommending that prototype at the simulator's setting."""
    store = Store.memory()
    result = _codesign(NoisyToyPlant(noise_sd=0.0), store, trusted_optimum=24).run()
    optimum = result.simulations["optimum"]
    assert optimum is not None and optimum["recommended"] is True
    assert optimum["evaluations"] == 24
    second = [e for e in store.evaluations("toy") if e.iteration == 1]
    assert second[0].design == optimum["design"]
    assert max(e.iteration for e in store.evaluations("toy")) == 1
    assert result.stop_reason == OPTIMUM_FLOWN and result.converged
    assert result.best_design == optimum["design"]
    assert result.best_control == optimum["control"]
    assert result.best_control != second[0].control_best  # the simulator's, not the flight's
    assert result.best_cost == second[0].cost
    # resumed, the run reads what it stored: the same result, nothing flown again
    again = _codesign(NoisyToyPlant(noise_sd=0.0), store, trusted_optimum=24).run(resume=True)
    assert (again.best_design, again.best_control) == (result.best_design, result.best_control)
    assert len(store.evaluations("toy")) == len(second) + 2


def test_an_untrusted_run_is_the_run_without_the_setting():
    """A model with another time constant: the first prototypes disagree, nothing is searched
    and every prototype, cost and recommendation is the run's without trusted_optimum."""
    store, plain = Store.memory(), Store.memory()
    far = FirstOrderToyPlant(tau=40.0)
    result = _codesign(far, store, trusted_optimum=24).run()
    base = _codesign(far, plain, trusted_optimum=None).run()
    assert result.simulations["optimum"] is None
    assert store.find_run("toy/simulator-optimum") is None

    def rows(s):
        return [(e.design, e.cost, e.control_best) for e in s.evaluations("toy")]

    assert rows(store) == rows(plain)
    assert (result.best_design, result.best_control) == (base.best_design, base.best_control)


def test_the_setting_is_checked_by_name():
    for bad in (3, 2.5, True, "64"):
        with pytest.raises(InvalidInputError, match="simulator.trusted_optimum"):
            SimulatorSettings(trusted_optimum=bad)
    assert SimulatorSettings(trusted_optimum=False).trusted_optimum is None
    # on by default, never for sim-transfer (one prototype: no later batch to lead)
    assert SimulatorSettings().searches_optimum is True
    assert SimulatorSettings().resolved()["trusted_optimum"] == OPTIMUM_EVALUATIONS
    assert SimulatorSettings(transfer=True).searches_optimum is False
    assert get_strategy("sim-transfer").config()["simulator"]["trusted_optimum"] is None
    # a run stored before the key existed searched no optimum
    assert SIMULATOR_KEYS_ADDED["trusted_optimum"] is None


def test_a_resumed_run_with_another_trusted_optimum_is_refused_by_name(tmp_path):
    path = tmp_path / "runs.sqlite"
    _codesign(FirstOrderToyPlant(tau=40.0), path, trusted_optimum=24).run()
    with pytest.raises(InvalidInputError, match="trusted_optimum"):
        _codesign(FirstOrderToyPlant(tau=40.0), path, trusted_optimum=32).run(resume=True)


@settings(max_examples=20, deadline=None)
@given(a=st.floats(-1.0, 1.0), b=st.floats(-1.0, 1.0))
def test_a_batch_starts_exactly_at_its_lead_until_it_is_taken(a, b):
    """Any lead in the space starts the next batch, exactly as given (not rounded through the
    unit cube); once it has been asked it leads no more."""
    space = Space({"a": (-1.0, 1.0), "b": (-1.0, 1.0)})
    simulated = [{"design": {"a": x / 4, "b": -x / 4}, "cost": (x / 4) ** 2} for x in range(-4, 5)]
    lead = {"a": a, "b": b}
    opt = BatchBayesianOptimizer(space, batch_size=3, seed=0, simulated=simulated, lead=lead)
    first = opt.ask()
    opt.tell(first, [d["a"] ** 2 + d["b"] ** 2 for d in first])
    batch = opt.ask()
    if any(math.dist((d["a"], d["b"]), (a, b)) < 1e-9 for d in first):
        assert batch[0] != lead  # already taken: it does not lead
    else:
        assert batch[0] == lead and len(batch) == 3
    opt.tell(batch, [d["a"] ** 2 + d["b"] ** 2 for d in batch])
    assert lead not in opt.ask()
    assert opt.settings()["lead"] == lead


class _NeverFlies:
    """A simulator whose windows from a fresh start never fly (its tuned flights do)."""

    def __init__(self, plant):
        self.plant = plant
        self.plant_space, self.control_space = plant.plant_space, plant.control_space
        self.fresh = False

    def start(self, design):
        session = self.plant.start(design)
        if not self.fresh:
            return session

        class Failing:
            def run_window(self, control, settle_s, perform_s):
                w = session.run_window(control, settle_s, perform_s)
                w.success = False
                return w

            def close(self):
                session.close()

        return Failing()


def test_a_search_in_which_no_window_flies_leaves_the_run_as_without_it(monkeypatch):
    """Every window of the search fails: no optimum, the run goes on and ends as a run
    without trusted_optimum would (no lead, its own recommendation)."""
    import codesign_bo.nested.sim_optimum as so

    sim = _NeverFlies(NoisyToyPlant(noise_sd=0.0))
    real = so.joint_window

    def window(simulator, *args):
        sim.fresh = True
        try:
            return real(simulator, *args)
        finally:
            sim.fresh = False

    monkeypatch.setattr(so, "joint_window", window)
    store, plain = Store.memory(), Store.memory()
    result = _codesign(sim, store, trusted_optimum=8).run()
    base = _codesign(NoisyToyPlant(noise_sd=0.0), plain, trusted_optimum=None).run()
    assert result.simulations["optimum"] is None
    assert [e.state.value for e in store.evaluations("toy/simulator-optimum")] == ["failed"] * 8
    assert [(e.design, e.cost) for e in store.evaluations("toy")] == [
        (e.design, e.cost) for e in plain.evaluations("toy")
    ]
    assert (result.best_design, result.best_control) == (base.best_design, base.best_control)
