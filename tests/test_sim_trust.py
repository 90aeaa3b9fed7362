"""SimulatorSettings.trusted_designs: more simulated designs once the first prototypes agree
with their simulated flights."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo import ConvergenceRule, NestedCoDesign
from codesign_bo.errors import InvalidInputError
from codesign_bo.nested.simulation import (
    SIMULATED_DESIGNS,
    TRUST_TOLERANCE,
    UNTRUSTED_DESIGNS,
    SimulatorSettings,
    simulated_designs,
    trusts_simulator,
)
from codesign_bo.nested.strategies import get_strategy
from codesign_bo.nested.windows import WindowSchedule
from codesign_bo.plants.toy import FirstOrderToyPlant, NoisyToyPlant
from codesign_bo.store import Store


def _codesign(simulator, store, *, name="toy", plant=None, **options):
    return NestedCoDesign(
        plant if plant is not None else FirstOrderToyPlant(),
        simulator=simulator,
        strategy=get_strategy("sim-informed", simulator=SimulatorSettings(**options)),
        batch_size=2,
        schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=100.0),
        executor="serial",
        convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=3),
        seed=1,
        store=store,
        run_name=name,
    )


def _rows(store, name="toy"):
    return [
        (e.design, e.cost, e.state.value, e.control_best)
        for e in store.evaluations(f"{name}/simulator")
    ]


def test_an_exact_simulator_is_trusted_after_the_first_prototypes():
    """The simulator is the rig: the first prototypes agree, the designs are brought to
    trusted_designs before the second batch, and they are the designs (and tuned settings)
    that designs=trusted_designs would have simulated first."""
    store = Store.memory()
    result = _codesign(FirstOrderToyPlant(), store, designs=4, trusted_designs=10).run()
    assert result.simulations["designs"] == 10 and result.simulations["trusted"] is True
    batches = store.batches(store.find_run("toy/simulator").id)
    assert len(batches) == 2
    dense = Store.memory()
    _codesign(FirstOrderToyPlant(), dense, designs=10).run()
    assert _rows(store) == _rows(dense)
    assert [e.design for e in store.evaluations("toy/simulator")] == simulated_designs(
        FirstOrderToyPlant().plant_space, 10, 1
    )
    # the first iteration is the default's: the same first prototypes
    plain = Store.memory()
    _codesign(FirstOrderToyPlant(), plain, designs=4).run()
    first = [e for e in store.evaluations("toy") if e.iteration == 0]
    assert [(e.design, e.cost) for e in first] == [
        (e.design, e.cost) for e in plain.evaluations("toy") if e.iteration == 0
    ]


def test_a_simulator_far_from_the_rig_is_not_trusted():
    """A model with another time constant: the first prototypes' costs are far from their
    simulated flights, no design is added and the run is the one without the setting."""
    store = Store.memory()
    result = _codesign(FirstOrderToyPlant(tau=40.0), store, designs=4, trusted_designs=10).run()
    assert result.simulations["trusted"] is False and result.simulations["designs"] == 4
    plain = Store.memory()
    off = _codesign(FirstOrderToyPlant(tau=40.0), plain, designs=4).run()
    assert "trusted" not in off.simulations
    assert [(e.design, e.cost) for e in store.evaluations("toy")] == [
        (e.design, e.cost) for e in plain.evaluations("toy")
    ]


def _killed_after(n: int) -> FirstOrderToyPlant:
    """The exact simulator (the same plant, so the run resumes), killed (KeyboardInterrupt)
    at its ``n``-th start."""
    plant = FirstOrderToyPlant()
    starts = []
    start = plant.start

    def killing_start(design):
        starts.append(design)
        if len(starts) == n:
            raise KeyboardInterrupt
        return start(design)

    plant.start = killing_start
    return plant


def test_a_kill_while_the_trusted_designs_are_simulated_loses_nothing(tmp_path):
    """Killed in the middle of the added designs: the resumed run finishes them and ends as
    the run that was never killed."""
    path = tmp_path / "run.sqlite"
    # 4 designs first, 2 simulated flights (the first prototypes), then the added ones
    killed = _killed_after(4 + 2 + 3)
    with pytest.raises(KeyboardInterrupt):
        _codesign(killed, path, designs=4, trusted_designs=10).run()
    with Store(path) as store:  # the decision and the added designs are stored, not flown
        states = [r[2] for r in _rows(store)]
        assert len(store.batches(store.find_run("toy/simulator").id)) == 2
        assert states.count("complete") == 4 and len(states) == 10
    resumed = _codesign(FirstOrderToyPlant(), path, designs=4, trusted_designs=10).run(resume=True)
    whole = Store.memory()
    once = _codesign(FirstOrderToyPlant(), whole, designs=4, trusted_designs=10).run()
    with Store(path) as store:
        assert _rows(store) == _rows(whole)
        assert [(e.design, e.cost) for e in store.evaluations("toy")] == [
            (e.design, e.cost) for e in whole.evaluations("toy")
        ]
    assert resumed.simulations["designs"] == once.simulations["designs"] == 10
    assert resumed.best_design == once.best_design


def _n_sim(store, name="toy"):
    """How many simulated points each batch of the run was chosen on."""
    return [b.diagnostics["sources"]["n_sim"] for b in store.batches(store.find_run(name).id)]


def _rig():
    """A noisy rig whose costs stay away from zero (a relative gap is then meaningful)."""
    return NoisyToyPlant(noise_sd=0.01, offset=1.0)


def test_untrusted_designs_keeps_the_dense_surface_where_the_first_prototypes_agree():
    """designs=10, untrusted_designs=4, the rig's noise-free model: the run of designs=10."""
    store, dense = Store.memory(), Store.memory()
    model = NoisyToyPlant(noise_sd=0.0, offset=1.0)
    result = _codesign(model, store, plant=_rig(), designs=10, untrusted_designs=4).run()
    _codesign(model, dense, plant=_rig(), designs=10).run()
    assert result.simulations["trusted"] is True
    assert [(e.design, e.cost) for e in store.evaluations("toy")] == [
        (e.design, e.cost) for e in dense.evaluations("toy")
    ]
    assert _n_sim(store) == _n_sim(dense)


def test_untrusted_designs_falls_back_to_the_sparse_surface_where_they_disagree():
    """A model with twice the rig's cost offset: the first batch is chosen on all 10
    designs (as designs=10 chooses it), every later one on the first 4 and the prototypes'
    simulated flights."""
    store, dense = Store.memory(), Store.memory()
    far = NoisyToyPlant(noise_sd=0.0, offset=2.0)
    result = _codesign(far, store, plant=_rig(), designs=10, untrusted_designs=4).run()
    _codesign(far, dense, plant=_rig(), designs=10).run()
    assert result.simulations["trusted"] is False
    first = [(e.design, e.cost) for e in store.evaluations("toy") if e.iteration == 0]
    assert first == [(e.design, e.cost) for e in dense.evaluations("toy") if e.iteration == 0]
    n_sim = _n_sim(store)
    assert len(n_sim) >= 2 and n_sim[0] == 10
    # batch k > 0 is chosen after the flights of the 2 + 2 (k - 1) prototypes before it
    assert n_sim[1:] == [4 + 2 + 2 * (k - 1) for k in range(1, len(n_sim))]


def test_trusted_designs_is_checked_by_name():
    with pytest.raises(InvalidInputError, match=r"simulator\.trusted_designs: must be None or"):
        SimulatorSettings(designs=12, trusted_designs=12)
    for bad in (True, 30.0, "48"):
        with pytest.raises(InvalidInputError, match=r"simulator\.trusted_designs"):
            SimulatorSettings(trusted_designs=bad)
    with pytest.raises(InvalidInputError, match=r"above designs \(48\), got 48"):
        SimulatorSettings(trusted_designs=48)  # designs is 48 by default
    with pytest.raises(InvalidInputError, match=r"needs phase='space-filling'"):
        SimulatorSettings(phase="optimize", trusted_designs=96)
    with pytest.raises(InvalidInputError, match=r"simulator\.trusted_designs"):
        get_strategy("sim-transfer", simulator=SimulatorSettings(trusted_designs=96))
    for bad in (12, 0, True, 4.0):
        with pytest.raises(InvalidInputError, match=r"simulator\.untrusted_designs"):
            SimulatorSettings(designs=12, untrusted_designs=bad)
    with pytest.raises(InvalidInputError, match=r"not both"):
        SimulatorSettings(designs=12, trusted_designs=48, untrusted_designs=4)
    with pytest.raises(InvalidInputError, match=r"simulator\.untrusted_designs: drops"):
        SimulatorSettings(phase="optimize", untrusted_designs=4)
    for bad in (0, -0.1, float("nan"), True):
        with pytest.raises(InvalidInputError, match=r"simulator\.trust_tolerance"):
            SimulatorSettings(trust_tolerance=bad)
    assert SimulatorSettings().trusted_designs is None
    assert SimulatorSettings().trust_tolerance == TRUST_TOLERANCE


def _proto(state, cost, sim_cost):
    result = {} if sim_cost is False else {"simulated": {"best_cost": sim_cost}}
    return SimpleNamespace(state=SimpleNamespace(value=state), cost=cost, result=result)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(1.0, 100.0), st.floats(-0.5, 0.5)), min_size=1, max_size=6),
    st.floats(0.01, 0.3),
)
def test_trust_is_every_first_prototype_within_the_tolerance(pairs, tol):
    """Trusted exactly when every prototype's relative gap is within the tolerance; one
    that failed, or whose simulated flight has no cost, withdraws it."""
    protos = [_proto("complete", sim * (1 + gap), sim) for sim, gap in pairs]
    within = all(
        abs(p.cost - p.result["simulated"]["best_cost"]) <= tol * p.result["simulated"]["best_cost"]
        for p in protos
    )
    assert trusts_simulator(protos, tol) is within
    assert trusts_simulator(protos + [_proto("failed", None, 1.0)], tol) is False
    assert trusts_simulator(protos + [_proto("complete", 1.0, None)], tol) is False
    assert trusts_simulator(protos + [_proto("complete", 1.0, False)], tol) is False
    # a gap scaled under the tolerance is always trusted
    scaled = [_proto("complete", sim * (1 + 0.99 * tol * (gap / 0.5)), sim) for sim, gap in pairs]
    assert trusts_simulator(scaled, tol) is True


def test_the_default_is_48_designs_first_then_12_once_distrusted():
    s = SimulatorSettings()
    assert (s.designs, s.kept_untrusted) == (SIMULATED_DESIGNS, UNTRUSTED_DESIGNS) == (48, 12)
    assert s.decides_trust and s.resolved()["untrusted_designs"] == 12
    assert get_strategy("sim-informed").simulator.kept_untrusted == 12
    # where there is nothing to drop, "auto" keeps every design; so does "off"
    assert SimulatorSettings(designs=12).kept_untrusted is None
    assert SimulatorSettings(phase="optimize").kept_untrusted is None
    assert SimulatorSettings(designs=12, trusted_designs=48).kept_untrusted is None
    assert SimulatorSettings(untrusted_designs=False).kept_untrusted is None
    assert not SimulatorSettings(designs=12).decides_trust
    # "auto" survives dataclasses.replace and get_strategy (no stale resolved value)
    from dataclasses import replace

    assert replace(s, designs=12).kept_untrusted is None
    assert replace(s, designs=30).kept_untrusted == 12
    transfer = get_strategy("sim-transfer", simulator=SimulatorSettings())
    assert transfer.simulator.transfer and transfer.simulator.kept_untrusted is None
    assert get_strategy("sim-transfer").simulator.kept_untrusted is None
    with pytest.raises(
        InvalidInputError, match=r"simulator\.untrusted_designs: must be None, 'auto'"
    ):
        SimulatorSettings(untrusted_designs="some")


@settings(max_examples=60, deadline=None)
@given(
    designs=st.integers(1, 200),
    phase=st.sampled_from(["space-filling", "optimize"]),
    extra=st.one_of(st.none(), st.integers(1, 50)),
)
def test_auto_keeps_fewer_designs_than_simulated_and_only_where_they_can_be_dropped(
    designs, phase, extra
):
    trusted = None if extra is None or phase == "optimize" else designs + extra
    s = SimulatorSettings(designs=designs, phase=phase, trusted_designs=trusted)
    kept = s.kept_untrusted
    dense = phase == "space-filling" and trusted is None and designs > UNTRUSTED_DESIGNS
    assert kept == (UNTRUSTED_DESIGNS if dense else None)
    assert kept is None or 1 <= kept < designs
    # written out, the resolved value is the same settings and passes the same checks
    assert SimulatorSettings(**s.resolved()).kept_untrusted == kept
