"""Every strategy end to end on the spring-mass example plant, against its known optimum.

The tolerance: the best cost found within 2 % of the known optimum's (10 % for random search) (the sequential design,
best passive plant then tuned, is 6.2 % above it; the design-space centre 30 %).  One seed, the
example's own budgets (8 outer iterations at most), two designs per nested BO batch; the joint
strategy gets four per batch (each of its evaluations is one window, a tenth of a nested
experiment's, so with two it sees 16 windows in all).
"""

from __future__ import annotations

import pytest

from codesign_bo.benchmark.problems import load_problem
from codesign_bo.benchmark.tasks import run_task
from codesign_bo.nested.strategies import STRATEGY_NAMES, get_strategy

TOLERANCE = 0.02
#: random search is the floor the model-based strategies are measured against: 16 uniform
#: designs in 2-D land within 10 % (better than the centre's 30 %), not within 2 %
TOLERANCES = {"random": 0.10}


def _batch(name: str) -> int:
    return {"doe-es": 9, "joint-qlognei": 4}.get(name, 2)


@pytest.fixture(scope="module")
def problem():
    return load_problem("spring-mass")


@pytest.mark.parametrize("name", STRATEGY_NAMES)
def test_strategy_finds_the_spring_mass_optimum(name, problem):
    m = run_task({"strategy": name, "batch_size": _batch(name), "seed": 0}, "spring-mass", False)
    assert "error" not in m, m.get("traceback")
    assert m["regret"] >= -1e-9
    tol = TOLERANCES.get(name, TOLERANCE)
    assert m["regret"] / problem.optimum_cost < tol, (m["best_design"], m["best_control"])
    s = get_strategy(name)
    if s.joint:  # one window per evaluation, the control chosen outside
        assert m["inner_windows"] == m["experiments"]
        assert set(m["best_design"]) == {"k", "c", "g"}
    else:
        assert set(m["best_design"]) == {"k", "c"}
        assert m["inner_windows"] > m["experiments"]
    if name == "doe-es":
        assert m["experiments"] == 9 * m["iterations"]


@pytest.mark.parametrize("rule", ["qlognei", "thompson", "random"])
def test_batch_rules_with_the_feasibility_weight(rule):
    """The BAT's settings weight the acquisition by P(feasible) once a design has failed;
    qlognei used to fail there (the weighted acquisition had no X_pending before its first
    set_X_pending, which optimize_acqf(sequential=True) reads)."""
    from codesign_bo import BatchBayesianOptimizer, Space

    opt = BatchBayesianOptimizer(
        Space({"a": (0.0, 1.0), "b": (0.0, 1.0)}), 3, seed=1, batch_rule=rule,
        failures="feasibility", n_initial=4,
    )  # fmt: skip
    first = opt.ask()
    opt.tell(first[:3], [(d["a"] - 0.3) ** 2 + d["b"] for d in first[:3]])
    opt.tell_failed(first[3:], "crashed")
    batch = opt.ask()
    assert len(batch) == 3 and opt.batches[-1]["p_feasible"] != []


def test_softplus_of_a_very_negative_raw_hyperparameter_does_not_overflow():
    """Seed 10 of the BAT benchmark (local penalization, one design per batch) drove a GP
    hyperparameter's raw value so low that exp(-raw) overflowed in the fast fit."""
    import numpy as np
    import torch

    from codesign_bo.bo import surrogate
    from codesign_bo.bo.fastpaths import likelihood

    X = torch.rand(6, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    prob = likelihood.problem_of(surrogate.fit_gp(X, torch.sin(3 * X).sum(-1)))
    for raw in (-800.0, -31.0, -25.0):
        values = prob._values(np.full_like(prob.theta(), raw))
        v, s = values["outputscale"]
        ref_v, ref_s = likelihood._softplus(np.array([raw]))
        assert np.isfinite(v).all() and np.isfinite(s).all()
        assert np.allclose(v, ref_v, rtol=1e-12, atol=0) and np.allclose(
            s, ref_s, rtol=1e-9, atol=0
        )


def test_doe_settings_reach_the_g_optimal_loop_and_only_it():
    from codesign_bo import Space
    from codesign_bo.errors import InvalidInputError
    from codesign_bo.journal import Journal
    from codesign_bo.store import Store

    space = Space({"a": (0.0, 1.0), "b": (0.0, 1.0)})
    s = get_strategy("doe-es", doe={"gamma": 0.3, "levels": 7})
    opt = s.make_optimizer(space, {"batch_size": 9, "seed": 0})
    assert (opt.gamma, opt.levels) == (0.3, 7)
    assert s.config()["doe"] == {"gamma": 0.3, "levels": 7}
    assert "doe" not in get_strategy("doe-es").config()  # stored configs stay as they were
    # a rebuilt optimizer (a resumed run) has them too
    store = Store.memory()
    run = store.create_run("r", {})
    settings = s.optimizer_settings({"batch_size": 9, "seed": 0})
    j = Journal(store, run, space, settings, optimizer_class=s.optimizer_class)
    assert j.optimizer.gamma == 0.3
    with pytest.raises(InvalidInputError, match="has no G-optimal outer loop"):
        get_strategy("local-penalization", doe={"gamma": 0.3})
    with pytest.raises(InvalidInputError, match="gamma: must be in"):
        get_strategy("doe-es", doe={"gamma": 1.5}).make_optimizer(space, {"batch_size": 9})


def test_a_benchmark_task_with_doe_settings_runs_and_records_them():
    m = run_task(
        {"strategy": "doe-es", "batch_size": 9, "seed": 0, "doe": {"gamma": 0.3}},
        "spring-mass",
        True,
    )
    assert "error" not in m, m.get("error")
    assert m["doe"] == {"gamma": 0.3} and m["iterations"] >= 1
