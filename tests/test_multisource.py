"""The simulator as a second source: the multi-source GP, the warm-started inner loop and the
``sim-informed`` loop on the toy plant (known answers and properties)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from codesign_bo import BatchBayesianOptimizer, Space
from codesign_bo.bo.multisource import fit_multisource
from codesign_bo.bo.surrogate import fit_gp
from codesign_bo.errors import InvalidInputError
from codesign_bo.nested.inner import OnlineTuner
from codesign_bo.nested.protocols import WindowResult
from codesign_bo.nested.windows import WindowSchedule


def _sobol(n: int, d: int, seed: int) -> torch.Tensor:
    return torch.quasirandom.SobolEngine(d, scramble=True, seed=seed).draw(n).to(torch.float64)


def f_sim(X: torch.Tensor) -> torch.Tensor:
    return torch.sin(5 * X[:, 0]) + torch.cos(3 * X[:, 1]) + X[:, 0] * X[:, 1]


@pytest.mark.parametrize("rho", [0.6, 1.5, 2.2])
def test_ar1_recovers_a_known_correlation(rho):
    """rig = rho * sim + a smooth small discrepancy: the AR1 fit finds rho within 0.1."""
    Xs, Xr = _sobol(40, 2, 0), _sobol(12, 2, 1)
    delta = lambda X: 0.2 * X[:, 0] - 0.1 * X[:, 1]  # noqa: E731
    m = fit_multisource(Xs, f_sim(Xs), Xr, rho * f_sim(Xr) + delta(Xr), model="ar1")
    assert abs(m.rho - rho) < 0.1, m.rho
    assert m.info["rho"] == m.rho and m.info["n_rig"] == 12
    Xt = _sobol(50, 2, 2)
    truth = rho * f_sim(Xt) + delta(Xt)
    err = (m.posterior(Xt).mean.reshape(-1) - truth).abs().max()
    assert err < 0.15 * float(truth.std())


@pytest.mark.parametrize("model", ["ar1", "prior-mean"])
def test_identical_sources_reduce_to_the_single_source_gp(model):
    """Simulator and rig the same function at the same points: the rig's posterior mean is the
    single-source GP's (fitted noise-free, as the simulator surface is)."""
    X = _sobol(10, 2, 3)
    R = f_sim(X)
    m = fit_multisource(X, R, X, R, model=model)
    single = fit_gp(X, R, noise_free=True)
    Xt = _sobol(64, 2, 4)
    mine = m.posterior(Xt).mean.reshape(-1)
    theirs = single.posterior(Xt).mean.reshape(-1).detach()
    assert float((mine - theirs).abs().max()) < 1e-3 * float(R.abs().max())
    assert abs(m.rho - 1.0) < 1e-2


def test_without_rig_data_the_model_is_the_simulator_surface():
    Xs = _sobol(12, 2, 5)
    m = fit_multisource(Xs, f_sim(Xs), Xs[:0], f_sim(Xs)[:0], model="ar1")
    Xt = _sobol(8, 2, 6)
    surface = fit_gp(Xs, f_sim(Xs), noise_free=True).posterior(Xt).mean.reshape(-1)
    assert m.rho == 1.0 and m.delta is None
    assert torch.allclose(m.posterior(Xt).mean.reshape(-1), surface.detach())


def test_unknown_model_is_refused_by_name():
    X = _sobol(4, 1, 0)
    with pytest.raises(InvalidInputError, match="source_model"):
        fit_multisource(X, X[:, 0], X, X[:, 0], model="kriging")
    with pytest.raises(InvalidInputError, match=r"simulated\[0\].cost"):
        BatchBayesianOptimizer(
            Space({"x": (0.0, 1.0)}), simulated=[{"design": {"x": 0.5}, "cost": math.nan}]
        )


def _simulated(space_fn, xs):
    return [{"design": {"x": x}, "cost": space_fn(x)} for x in xs]


def test_first_batch_starts_at_the_simulators_best_and_rows_are_not_evaluations():
    space = Space({"x": (-1.0, 2.0)})
    sim = _simulated(lambda x: (x - 0.4) ** 2, [-1.0, -0.5, 0.0, 0.4, 0.8, 1.5, 2.0])
    opt = BatchBayesianOptimizer(space, batch_size=3, seed=0, simulated=sim)
    first = opt.ask()
    assert len(first) == 2 and first[0] == {"x": 0.4}  # n_initial designs
    assert abs(first[1]["x"] - 0.4) > 0.05  # penalized away from the first
    assert opt.batches[-1]["kind"] == "simulated" and opt.batches[-1]["sources"]["n_rig"] == 0
    assert opt.history == [] or all(h["state"] == "pending" for h in opt.history)
    rig = lambda d: (d["x"] - 0.7) ** 2 + 0.1  # noqa: E731 - the rig's optimum moved
    opt.tell(first, [rig(d) for d in first])
    again = BatchBayesianOptimizer.from_state_dict(opt.state_dict())
    nxt = opt.ask()
    assert again.ask() == nxt  # the simulated rows travel with the state
    assert opt.n_complete == 2 and len(opt.history) == 5
    assert opt.batches[-1]["sources"]["n_rig"] == 2


class _Quadratic:
    """A session whose window cost is ``perform_s * ((u - u0)^2 + c)``."""

    def __init__(self, u0: float, c: float = 0.0) -> None:
        self.u0, self.c, self.controls = u0, c, []

    def run_window(self, control, settle_s, perform_s):
        self.controls.append(control["u"])
        return WindowResult(True, perform_s * ((control["u"] - self.u0) ** 2 + self.c))

    def close(self):
        pass


def test_warm_start_flies_the_simulators_optimum_first():
    space = Space({"u": (0.0, 1.0)})
    schedule = WindowSchedule(settle_s=5.0, perform_s=10.0, experiment_s=300.0)
    tuner = OnlineTuner(space, schedule, seed=3)
    sim_session = _Quadratic(0.42)
    sim = tuner.run(sim_session)
    rows = [{"design": w.control, "cost": w.cost} for w in sim.windows if w.success]
    best = min(rows, key=lambda r: r["cost"])["design"]
    rig = _Quadratic(0.45, 0.01)
    warm = tuner.warm_started(rows).run(rig)
    assert rig.controls[0] == best["u"] == sim.best_control["u"]
    assert warm.windows[0].control == best
    cold_rig = _Quadratic(0.45, 0.01)
    cold = tuner.run(cold_rig)
    assert abs(warm.best_control["u"] - 0.45) < 0.05
    assert len(warm.windows) <= len(cold.windows)
    assert tuner.simulated == [] and tuner.n_initial == 2  # the original is unchanged


def test_nested_codesign_with_a_simulator_on_the_toy_plant():
    """NestedCoDesign(plant=rig, simulator=model): simulated designs first, prototypes told
    apart (their own store runs), each rig flight starting at its simulated flight's best."""
    from codesign_bo import ConvergenceRule, NestedCoDesign
    from codesign_bo.plants.toy import FirstOrderToyPlant
    from codesign_bo.store import Store

    store = Store.memory()
    codesign = NestedCoDesign(
        FirstOrderToyPlant(),
        simulator=FirstOrderToyPlant(),
        batch_size=2,
        schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=100.0),
        executor="serial",
        convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=2),
        seed=0,
        store=store,
        run_name="toy",
    )
    assert codesign.strategy.name == "sim-informed"
    result = codesign.run()
    assert result.evaluations == 4 and result.iterations == 2
    sims = result.simulations
    assert sims["designs"] == 48 and sims["flights"] == 4  # SIMULATED_DESIGNS
    # by default the first prototypes decide whether all 48 or the first 12 hold
    assert isinstance(sims["trusted"], bool)
    assert len(sims["windows_per_flight"]) == 4
    names = {r.name for r in store.runs()}
    assert {"toy", "toy/simulator", "toy/simulator-flights"} <= names
    protos = store.evaluations("toy")
    flights = store.evaluations("toy/simulator-flights")
    for e, f in zip(protos, flights, strict=True):
        assert e.result["source"] == "rig" and f.result["source"] == "simulator"
        assert store.windows(e.id)[0].control == f.control_best  # the warm start
    assert result.best_cost < 0.05


def test_optimize_phase_builds_sim_transfers_design_first():
    """``phase="optimize"``: the paper's loop runs in the simulator to its own stop before the
    first prototype (as sim-transfer's does), its evaluations are the simulator source, and
    the first prototype is the simulator's optimum, sim-transfer's one design."""
    from codesign_bo import ConvergenceRule, NestedCoDesign
    from codesign_bo.nested.simulation import SimulatorSettings
    from codesign_bo.nested.strategies import get_strategy
    from codesign_bo.plants.toy import FirstOrderToyPlant
    from codesign_bo.store import Store

    def run(strategy):
        store = Store.memory()
        result = NestedCoDesign(
            FirstOrderToyPlant(),
            simulator=FirstOrderToyPlant(),
            strategy=strategy,
            batch_size=2,
            schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=100.0),
            executor="serial",
            convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=2),
            seed=3,
            store=store,
            run_name="toy",
        ).run()
        return result, store

    optimize = get_strategy("sim-informed", simulator=SimulatorSettings(phase="optimize"))
    assert optimize.simulator.optimizes_first and not optimize.simulator.transfer
    result, store = run(optimize)
    transfer, transfer_store = run("sim-transfer")
    phase = store.evaluations("toy/simulator")
    assert len(phase) == len(transfer_store.evaluations("toy/simulator"))
    assert [e.design for e in phase] == [
        e.design for e in transfer_store.evaluations("toy/simulator")
    ]
    assert result.simulations["designs"] == len(phase) != 12  # not the 12 space-filling ones
    assert store.evaluations("toy")[0].design == transfer_store.evaluations("toy")[0].design
    assert result.evaluations > transfer.evaluations == 1
    with pytest.raises(InvalidInputError, match=r"simulator\.phase: must be one of space-filling"):
        SimulatorSettings(phase="grid")


def test_a_run_stored_before_a_simulator_setting_existed_resumes_at_its_default():
    from codesign_bo import NestedCoDesign
    from codesign_bo.nested.simulation import SimulatorSettings
    from codesign_bo.nested.strategies import get_strategy
    from codesign_bo.plants.toy import FirstOrderToyPlant
    from codesign_bo.store import Store

    def codesign(name="old", **simulator):
        strategy = get_strategy("sim-informed", simulator=SimulatorSettings(**simulator))
        return NestedCoDesign(
            FirstOrderToyPlant(),
            simulator=FirstOrderToyPlant(),
            strategy=strategy,
            executor="serial",
            run_name=name,
        )

    old = codesign().config()
    for key in ("phase", "best_on"):  # as a run stored before these settings
        del old["strategy"]["simulator"][key]
    store = Store.memory()
    stored = store.create_run("old", old)
    assert codesign().check_store(store, resume=True).id == stored
    # optimizing first also keeps every design (untrusted_designs "auto" is then None)
    with pytest.raises(InvalidInputError, match=r"other settings \(strategy\.simulator\.phase,"):
        codesign(phase="optimize").check_store(store, resume=True)
    # stored before warm_epsilon: its warm flights flew the settings' own tolerance, which is
    # not today's default, so only that resumes it
    del old["strategy"]["simulator"]["warm_epsilon"]
    store.create_run("older", old)
    assert codesign("older", warm_epsilon=None).check_store(store, resume=True) is not None
    with pytest.raises(InvalidInputError, match=r"\(strategy\.simulator\.warm_epsilon\)"):
        codesign("older").check_store(store, resume=True)
    # stored before untrusted_designs: it kept every simulated design, not today's 12 of 48
    del old["strategy"]["simulator"]["untrusted_designs"]
    store.create_run("oldest", old)
    assert (
        codesign("oldest", warm_epsilon=None, untrusted_designs=None).check_store(
            store, resume=True
        )
        is not None
    )
    with pytest.raises(InvalidInputError, match=r"\(strategy\.simulator\.untrusted_designs\)"):
        codesign("oldest", warm_epsilon=None).check_store(store, resume=True)
    # "auto" is stored as what it stands for, so the same settings written out match
    again = store.create_run("explicit", codesign("explicit").config())
    same = codesign("explicit", designs=48, untrusted_designs=12)
    assert same.check_store(store, resume=True).id == again


def test_a_simulator_over_other_parameters_is_refused():
    from codesign_bo import NestedCoDesign
    from codesign_bo.plants.spring_mass import SpringMassPlant
    from codesign_bo.plants.toy import FirstOrderToyPlant

    with pytest.raises(InvalidInputError, match="simulator: its plant_space"):
        NestedCoDesign(FirstOrderToyPlant(), simulator=SpringMassPlant(), executor="serial")
    with pytest.raises(InvalidInputError, match="needs a simulator"):
        NestedCoDesign(FirstOrderToyPlant(), strategy="sim-informed", executor="serial")


def test_sim_strategies_and_their_settings():
    from codesign_bo.nested.simulation import SimulatorSettings
    from codesign_bo.nested.strategies import SIM_STRATEGY_NAMES, STRATEGY_NAMES, get_strategy

    assert SIM_STRATEGY_NAMES == ("sim-informed", "sim-transfer")
    assert not set(SIM_STRATEGY_NAMES) & set(STRATEGY_NAMES)
    s = get_strategy("sim-informed", simulator=SimulatorSettings(designs=5, model="ar1"))
    assert s.simulator == SimulatorSettings(designs=5, model="ar1")
    assert s.config()["simulator"]["model"] == "ar1"
    assert "simulator" not in get_strategy("local-penalization").config()
    t = get_strategy("sim-transfer", simulator=SimulatorSettings(designs=5))
    assert t.simulator.transfer and t.simulator.designs == 5
    with pytest.raises(InvalidInputError, match="simulator.model"):
        SimulatorSettings(model="cokriging")
    with pytest.raises(InvalidInputError, match="simulator.designs"):
        SimulatorSettings(designs=0)
    for bad in (0, True, 1.5):
        with pytest.raises(InvalidInputError, match="simulator.convergence_n"):
            SimulatorSettings(convergence_n=bad)


def test_sim_informed_stops_by_eq24_with_its_own_n():
    """Eq. 24's n on the rig: 1 by default with a simulator, the settings' own with None;
    sim-transfer keeps its one-prototype budget; a lab-only run keeps the paper's 2."""
    from codesign_bo import NestedCoDesign
    from codesign_bo.nested.simulation import SimulatorSettings
    from codesign_bo.nested.strategies import get_strategy
    from codesign_bo.plants.toy import FirstOrderToyPlant

    def rule(strategy, simulator=True):
        return NestedCoDesign(
            FirstOrderToyPlant(),
            strategy=strategy,
            simulator=FirstOrderToyPlant() if simulator else None,
            executor="serial",
        ).settings.convergence

    assert rule("sim-informed").n == 1
    assert rule("local-penalization", simulator=False).n == 2
    assert rule(get_strategy("sim-informed", simulator=SimulatorSettings(convergence_n=3))).n == 3
    keep = get_strategy("sim-informed", simulator=SimulatorSettings(convergence_n=None))
    assert rule(keep).n == 2
    transfer = rule("sim-transfer")
    assert transfer.max_iterations == 1 and transfer.n == 2


def test_a_lab_only_strategy_refuses_a_simulator():
    from codesign_bo import NestedCoDesign
    from codesign_bo.plants.toy import FirstOrderToyPlant

    with pytest.raises(InvalidInputError, match="does not use one"):
        NestedCoDesign(
            FirstOrderToyPlant(),
            simulator=FirstOrderToyPlant(),
            strategy="qlognei",
            executor="serial",
        )


def test_the_posterior_best_on_the_multi_source_posterior():
    """Noise-aware with simulated rows and ``best_on="multi-source"``: the best design (and
    Eq. 24's estimate, and predict) is the built design with the lowest mean of the
    multi-source model's rig posterior, the model the batches are chosen on; here a lucky
    sample at x = 0.55 (true J 0.0625) is the lowest observed cost, and that posterior best is
    the truly best built design, x = 0.3.  The default (``"rig"``) is the GP of the told costs
    alone, as without a simulator."""
    space = Space({"x": (0.0, 1.0)})
    J = lambda x: (x - 0.3) ** 2  # noqa: E731 - simulator and rig alike
    sim = _simulated(J, [k / 10 for k in range(11)])
    built = [0.05, 0.3, 0.55, 0.8, 1.0]
    observed = [J(x) + e for x, e in zip(built, [0.0, 0.02, -0.05, 0.0, 0.0], strict=True)]
    assert min(zip(observed, built, strict=True))[1] == 0.55  # the luckiest sample
    variances = [0.02**2] * 5

    def told(**kw):
        opt = BatchBayesianOptimizer(space, batch_size=2, seed=0, noise_aware=True, **kw)
        opt.tell([{"x": x} for x in built], observed, variances=variances, allow_unasked=True)
        return opt

    opt = told(simulated=sim, best_on="multi-source")
    pb = opt.posterior_best()
    assert pb.design == {"x": 0.3}
    # the same model, fitted apart: its rig posterior mean is lowest there, and is the cost
    Xs = torch.tensor([[r["design"]["x"]] for r in sim], dtype=torch.float64)
    Rs = -torch.tensor([r["cost"] for r in sim], dtype=torch.float64)
    Xr = torch.tensor([[x] for x in built], dtype=torch.float64)
    Rr = -torch.tensor(observed, dtype=torch.float64)
    m = fit_multisource(Xs, Rs, Xr, Rr, model="ar1", Yvar=torch.tensor(variances).double())
    mean, var = m.marginals(Xr)
    assert int(mean.argmax()) == 1 and math.isclose(pb.cost, -float(mean[1]), rel_tol=1e-4)
    floor = 0.02 / math.sqrt(5)  # never surer than the mean of the five observations
    assert math.isclose(pb.se, max(math.sqrt(float(var[1])), floor), rel_tol=1e-4)
    assert opt.best_per_iteration()[-1] == pb.cost  # Eq. 24 is applied to it
    mu, sd = opt.predict([{"x": 0.3}])
    assert math.isclose(mu[0], pb.cost, rel_tol=1e-9) and sd[0] > 0
    again = BatchBayesianOptimizer.from_state_dict(opt.state_dict())  # another process
    assert again.best_on == "multi-source" and again.posterior_best() == pb
    # the default: the rig's own GP, exactly as without the simulated rows
    rig, alone = told(simulated=sim), told()
    assert rig.best_on == "rig" and rig.posterior_best() == alone.posterior_best()
    assert rig.predict([{"x": 0.3}]) == alone.predict([{"x": 0.3}])
    assert rig.posterior_best().cost != pb.cost
    with pytest.raises(InvalidInputError, match="best_on"):
        BatchBayesianOptimizer(space, best_on="sim")


def test_simulator_settings_name_the_recommendations_posterior():
    from codesign_bo.nested.simulation import SimulatorBooks, SimulatorSettings
    from codesign_bo.nested.strategies import get_strategy

    assert SimulatorSettings().best_on == "rig"
    with pytest.raises(InvalidInputError, match=r"simulator\.best_on: must be one of rig"):
        SimulatorSettings(best_on="simulator")
    strategy = get_strategy("sim-informed", simulator=SimulatorSettings(best_on="multi-source"))
    books = SimulatorBooks.__new__(SimulatorBooks)
    books.rows = lambda keep=None: []  # no simulated rows yet
    assert books.optimizer_settings(strategy) == {
        "simulated": [],
        "source_model": "ar1",
        "best_on": "multi-source",
    }
    assert "best_on" not in books.optimizer_settings(get_strategy("sim-informed"))


def test_multi_source_fits_are_kept_least_recently_used_last(monkeypatch):
    """A fit asked for again (Eq. 24's estimates after each iteration) outlives fits asked for
    once (an inner flight's windows), so a long run does not refit its earlier iterations."""
    from codesign_bo.bo import multisource as ms

    calls = []
    monkeypatch.setattr(ms, "_FITS", {})
    monkeypatch.setattr(ms, "_FITS_KEPT", 3)
    monkeypatch.setattr(ms, "_fit_multisource", lambda *a: calls.append(a) or object())
    Xs = torch.zeros(2, 1, dtype=torch.float64)
    fit = lambda v: ms.fit_multisource(Xs, torch.tensor([0.0, v]).double(), Xs[:0], Xs[:0, 0])  # noqa: E731
    first = fit(1.0)
    for v in (2.0, 3.0, 4.0, 5.0):
        assert fit(1.0) is first  # asked again at every check: kept
        fit(v)  # asked once
    assert len(calls) == 5 and fit(1.0) is first and len(ms._FITS) == 3
    fit(2.0)  # dropped long ago: fitted anew
    assert len(calls) == 6


@pytest.mark.parametrize("simulated", [False, True])
def test_noise_aware_eq24_from_its_last_estimates_equals_it_from_all(simulated):
    """status() computes only the last n + 1 posterior bests Eq. 24 reads; its verdict is the
    rule's on the whole sequence (best_per_iteration), with and without simulated rows."""
    import numpy as np

    from codesign_bo.bo.stopping import ConvergenceRule

    space = Space({"x": (0.0, 1.0)})
    rng = np.random.default_rng(3)
    J = lambda x: (x - 0.3) ** 2  # noqa: E731
    kw = {"simulated": _simulated(J, [0.0, 0.25, 0.5, 0.75, 1.0]), "best_on": "multi-source"}
    rule = ConvergenceRule(epsilon=0.5, n=1, relative=True, max_iterations=30)
    opt = BatchBayesianOptimizer(
        space, batch_size=2, seed=1, noise_aware=True, convergence=rule, **(kw if simulated else {})
    )
    for _ in range(4):
        batch = opt.ask()
        opt.tell(
            batch,
            [J(d["x"]) + 0.01 * rng.standard_normal() for d in batch],
            variances=[1e-4] * len(batch),
        )
        full = opt.best_per_iteration()
        se = opt.posterior_best().se
        assert opt.status() == rule.check(full, n_evaluations=opt.n_complete, standard_error=se)


_window = st.builds(
    lambda u, ok, c: {"control": {"u": u}, "success": ok, "cost": c if ok else math.nan},
    st.sampled_from([0.0, 0.1, 0.25, 0.5, 0.75, 1.0]),
    st.booleans(),
    st.floats(0.0, 50.0),
)


@given(st.lists(_window, max_size=12))
def test_a_simulated_flights_rows_hold_its_crashes_at_its_worst_cost(windows):
    """The warm start's rows: every window that flew at its cost, in order; every setting
    that only crashed once, at the worst cost that flew; nothing when nothing flew."""
    from codesign_bo.nested.simulation import window_rows

    rows = window_rows(windows)
    flew = [w for w in windows if w["success"]]
    assert rows[: len(flew)] == [{"design": w["control"], "cost": w["cost"]} for w in flew]
    crashed = rows[len(flew) :]
    if not flew:
        assert rows == []
        return
    worst = max(w["cost"] for w in flew)
    assert all(r["cost"] == worst for r in crashed)
    flown = [w["control"] for w in flew]
    expected = []
    for w in windows:
        if not w["success"] and w["control"] not in flown and w["control"] not in expected:
            expected.append(w["control"])
    assert [r["design"] for r in crashed] == expected


class _Crashes(_Quadratic):
    """The quadratic session that crashes below ``u_crash`` (a slack tether)."""

    def __init__(self, u0: float, u_crash: float) -> None:
        super().__init__(u0)
        self.u_crash = u_crash

    def run_window(self, control, settle_s, perform_s):
        if control["u"] < self.u_crash:
            self.controls.append(control["u"])
            return WindowResult(False, math.nan, "crashed")
        return super().run_window(control, settle_s, perform_s)


def test_the_rig_flight_is_warm_started_from_the_simulated_crashes_too():
    """evaluate_with_simulator hands the rig's tuner the simulated flight's crashed settings
    (at its worst cost), not only the windows that flew."""
    from codesign_bo.nested.simulation import evaluate_with_simulator

    space = Space({"u": (0.0, 1.0)})
    schedule = WindowSchedule(settle_s=5.0, perform_s=10.0, experiment_s=300.0)
    seen: list[list[dict]] = []

    class Recording(OnlineTuner):
        def warm_started(self, simulated, source_model="ar1", epsilon=None):
            seen.append(simulated)
            return super().warm_started(simulated, source_model)

    class Model:
        plant_space = Space({"p": (0.0, 1.0)})
        control_space = space

        def start(self, design):
            return _Crashes(0.42, 0.3)

    tuner = Recording(space, schedule, seed=0, max_restarts=5)
    out = evaluate_with_simulator(Model(), Model(), {"p": 0.5}, tuner, tuner)
    sim = out["simulated_evaluation"]
    crashed = [w["control"] for w in sim["windows"] if not w["success"]]
    assert crashed, "the simulated flight should have crashed at least once (seed 0)"
    (rows,) = seen
    worst = max(w["cost"] for w in sim["windows"] if w["success"])
    assert all({"design": c, "cost": worst} in rows for c in crashed)
    assert out["simulated"]["warm_start"]


def test_warm_epsilon_sets_the_warm_rig_flights_tolerance_only():
    """SimulatorSettings.warm_epsilon: a warm-started rig flight stops at that relative
    tolerance; the simulated flight and the tuner handed in keep their own."""
    from codesign_bo.nested.simulation import SimulatorSettings, evaluate_with_simulator

    space = Space({"u": (0.0, 1.0)})
    schedule = WindowSchedule(settle_s=5.0, perform_s=10.0, experiment_s=300.0)
    rules = []

    class Recording(OnlineTuner):
        def run(self, session, on_window=None, restart=None):
            rules.append((bool(self.simulated), self.convergence))
            return super().run(session, on_window, restart)

    class Model:
        plant_space = Space({"p": (0.0, 1.0)})
        control_space = space

        def start(self, design):
            return _Quadratic(0.42)

    tuner = Recording(space, schedule, seed=0)
    own = tuner.convergence
    evaluate_with_simulator(Model(), Model(), {"p": 0.5}, tuner, tuner, warm_epsilon=0.01)
    (sim_warm, sim_rule), (rig_warm, rig_rule) = rules
    assert not sim_warm and sim_rule == own
    assert rig_warm and rig_rule.epsilon == 0.01 and rig_rule.relative
    assert rig_rule.n == own.n and tuner.convergence == own
    for bad in (0, 1.5, float("nan"), True, "0.01"):
        with pytest.raises(InvalidInputError, match="simulator.warm_epsilon"):
            SimulatorSettings(warm_epsilon=bad)


def test_warm_flights_default_to_one_percent_and_sim_transfer_keeps_the_studys():
    """sim-informed's warm rig flights stop at WARM_EPSILON (1 %) unless told otherwise
    (None, or False as a space file writes it: the settings' own tolerance); sim-transfer's
    one rig flight keeps the settings' own."""
    from codesign_bo.nested.simulation import WARM_EPSILON, SimulatorSettings
    from codesign_bo.nested.strategies import get_strategy

    assert SimulatorSettings().warm_epsilon == WARM_EPSILON == 0.01
    assert get_strategy("sim-informed").simulator.warm_epsilon == WARM_EPSILON
    assert get_strategy("sim-transfer").simulator.warm_epsilon is None
    assert SimulatorSettings(warm_epsilon=None).warm_epsilon is None
    assert SimulatorSettings(warm_epsilon=False).warm_epsilon is None
