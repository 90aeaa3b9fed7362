"""One settings object (codesign_bo.settings) and one vocabulary (codesign_bo.vocabulary).

What is checked: the defaults are the same whichever way a run is made (Python keywords, a
space file, the reproduction, the benchmark); the space-file layout round-trips for any valid
settings; a bad value is refused naming its key; the experiment's length is one number; runs
and campaigns stored under the former names still open; and both outer optimizers tell by
the one id lookup with the same checks.
"""

from __future__ import annotations

import json
import math
import sqlite3
from dataclasses import fields, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo import BatchBayesianOptimizer, ConvergenceRule, Space
from codesign_bo.bo.doe import GOptimalDesign
from codesign_bo.campaign import Campaign, CampaignSpec
from codesign_bo.errors import InvalidInputError
from codesign_bo.nested.codesign import NestedCoDesign
from codesign_bo.nested.extremum import ExtremumSeekingTuner, FixedControlTuner
from codesign_bo.nested.protocols import InnerTuner, OuterOptimizer
from codesign_bo.nested.windows import WindowSchedule
from codesign_bo.plants.toy import FirstOrderToyPlant
from codesign_bo.settings import (
    INNER_CONVERGENCE,
    OUTER_CONVERGENCE,
    SCHEDULE,
    CoDesignSettings,
)
from codesign_bo.store import Store
from codesign_bo.vocabulary import EvaluationState

PLANT = Space({"a": (0.0, 1.0), "b": (0.0, 1.0)})
CONTROL = Space({"u": (0.0, 1.0, "V")})
MINIMAL = """
[plant.a]
lower = 0.0
upper = 1.0
[plant.b]
lower = 0.0
upper = 1.0
[control.u]
lower = 0.0
upper = 1.0
unit = "V"
[windows]
settle_s = 20.0
perform_s = 40.0
"""


def test_defaults_are_the_same_whichever_way_a_run_is_made():
    plant = FirstOrderToyPlant()
    nested = NestedCoDesign(plant, executor="serial").settings
    spec = CampaignSpec.from_toml(MINIMAL)
    default = CoDesignSettings(plant.plant_space, plant.control_space)
    assert nested == default
    assert (
        spec.to_mapping() == replace(default, plant_space=PLANT, control_space=CONTROL).to_mapping()
    )
    assert (spec.failures, spec.max_restarts, spec.batch_size, spec.n_initial) == (
        "exclude",
        0,
        1,
        2,
    )
    assert spec.convergence == OUTER_CONVERGENCE and spec.inner_convergence == INNER_CONVERGENCE
    assert spec.schedule == SCHEDULE and spec.cost_parameters.t_exp_s == SCHEDULE.experiment_s
    # the optimizer of a campaign and of the automated loop get the same keywords
    same = NestedCoDesign(plant, settings=spec.with_spaces(plant), executor="serial")
    assert same._optimizer_settings() == spec.optimizer_settings()


def test_the_reproduction_and_the_benchmark_are_built_from_the_settings():
    from codesign_bo.benchmark.problems import load_problem
    from codesign_bo.reproduce.study import StudySettings

    s = StudySettings().codesign(4)
    assert s.batch_size == 4 and (s.failures, s.max_restarts) == ("feasibility", 3)
    assert s.convergence == OUTER_CONVERGENCE and s.inner_convergence == INNER_CONVERGENCE
    assert s.schedule == SCHEDULE
    bat = load_problem("bat", quick=True)
    assert bat.settings == StudySettings.quick().codesign(1)
    task = bat.codesign_settings(3, 7)
    assert (task.batch_size, task.seed) == (3, 7)
    assert bat.cost_parameters(joint=False).t_exp_s == bat.schedule.experiment_s
    assert bat.cost_parameters(joint=True).t_exp_s == bat.schedule.window_s


def test_keywords_replace_settings():
    plant = FirstOrderToyPlant()
    base = CoDesignSettings(batch_size=3, seed=5, max_restarts=2)
    c = NestedCoDesign(plant, settings=base, batch_size=2, executor="serial")
    assert (c.batch_size, c.seed, c.max_restarts) == (2, 5, 2)
    assert c.settings.plant_space == plant.plant_space
    with pytest.raises(InvalidInputError, match="settings: expected CoDesignSettings"):
        NestedCoDesign(plant, settings={"batch_size": 2}, executor="serial")


# --------------------------------------------------------------------- round trip
def rules(budget):
    return st.builds(
        ConvergenceRule,
        epsilon=st.floats(1e-6, 1.0),
        n=st.integers(1, 4),
        relative=st.booleans(),
        max_iterations=budget,
        min_iterations=st.integers(0, 5),
    )


# TOML has no null: a space file's rule without max_iterations takes the default's budget (the
# outer loop's 15 batches, none for the inner loop), so only those budgets round-trip

schedules = st.builds(
    lambda settle, perform, k: WindowSchedule(settle, perform, experiment_s=(settle + perform) * k),
    st.floats(0.0, 100.0),
    st.floats(0.5, 100.0),
    st.integers(2, 40),
)
all_settings = st.builds(
    CoDesignSettings,
    plant_space=st.just(PLANT),
    control_space=st.just(CONTROL),
    batch_size=st.integers(1, 256),
    n_initial=st.integers(1, 256),
    seed=st.integers(0, 2**40),
    failures=st.sampled_from(["exclude", "worst", "feasibility"]),
    failure_cost=st.one_of(st.none(), st.floats(-1e6, 1e6)),
    convergence=rules(st.integers(1, 50)),
    inner_convergence=rules(st.one_of(st.none(), st.integers(1, 50))),
    schedule=schedules,
    max_windows=st.one_of(st.none(), st.integers(2, 50)),
    max_restarts=st.integers(0, 10),
)


@settings(max_examples=40, deadline=None)
@given(s=all_settings)
def test_the_space_file_layout_round_trips(s):
    back = CampaignSpec.from_mapping(s.to_mapping())
    assert back.to_mapping() == s.to_mapping()
    assert back.config() == s.config()
    assert back.optimizer_settings() == s.optimizer_settings()
    assert back.cost_parameters == s.cost_parameters


# a wrong value of each setting, as a space file would give it, and the key it is refused under
BAD = [
    ({"batch_size": 0}, "batch_size"),
    ({"batch_size": 257}, "batch_size"),
    ({"n_initial": True}, "n_initial"),
    ({"seed": -1}, "seed"),
    ({"failures": "ignore"}, "failures"),
    ({"failure_cost": math.inf}, "failure_cost"),
    ({"outer": {"epsilon": 0.0}}, "outer.epsilon"),
    ({"outer": {"n": 0}}, "outer.n"),
    ({"inner": {"relative": "yes"}}, "inner.relative"),
    ({"inner": {"max_windows": 0}}, "inner.max_windows"),
    ({"inner": {"max_restarts": -1}}, "inner.max_restarts"),
    ({"inner": {"restarts": 1}}, "inner.restarts"),
    ({"windows": {"settle_s": 5.0, "perform_s": 0.0}}, "windows.perform_s"),
    ({"windows": {"settle_s": 5.0, "perform_s": 5.0, "experiment_s": 6.0}}, "windows.experiment_s"),
    ({"economics": {"m": -1}}, "economics.m"),
    (
        {
            "economics": {"t_exp_s": 100.0},
            "windows": {"settle_s": 5.0, "perform_s": 5.0, "experiment_s": 50.0},
        },
        "economics.t_exp_s",
    ),
    ({"plant": {"a": {"lower": 1.0, "upper": 0.0}}}, "plant.a"),
    ({"speed": 1}, "speed"),
]


@pytest.mark.parametrize(("change", "key"), BAD)
def test_a_bad_value_is_refused_naming_its_key(change, key):
    data = CampaignSpec.from_toml(MINIMAL).to_mapping()
    for k, v in change.items():
        data[k] = (data.get(k, {}) | v) if isinstance(v, dict) and k != "plant" else v
    with pytest.raises(InvalidInputError) as err:
        CampaignSpec.from_mapping(data, where="s.toml")
    assert err.value.field == f"s.toml: {key}"


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("batch_size", 0),
        ("seed", 1.5),
        ("failures", "x"),
        ("max_restarts", -1),
        ("convergence", {"epsilon": 0}),
        ("schedule", 3),
        ("failure_cost", math.nan),
    ],
)
def test_python_values_are_checked_by_the_same_rules(name, value):
    with pytest.raises(InvalidInputError) as err:
        CoDesignSettings(**{name: value})
    assert err.value.field.split(".")[0] == name


# --------------------------------------------------------------------- experiment length
def test_the_experiment_length_is_one_number():
    def spec(windows: str, economics: str = "") -> CampaignSpec:
        text = MINIMAL.replace("[windows]\nsettle_s = 20.0\nperform_s = 40.0\n", windows)
        return CampaignSpec.from_toml(text + economics)

    w = "[windows]\nsettle_s = 20.0\nperform_s = 40.0\n"
    derived = spec(w + "experiment_s = 600.0\n")
    assert derived.cost_parameters.t_exp_s == 600.0
    partial = spec(w + "experiment_s = 600.0\n", "[economics]\nc_eng_per_hour = 50.0\n")
    assert (
        partial.cost_parameters.t_exp_s == 600.0 and partial.cost_parameters.c_eng_per_hour == 50.0
    )
    given_alone = spec(w, "[economics]\nt_exp_s = 300.0\n")
    assert given_alone.schedule.experiment_s == 300.0 and given_alone.schedule.n_windows == 5
    agree = spec(w + "experiment_s = 300.0\n", "[economics]\nt_exp_s = 300.0\n")
    assert agree.differences(given_alone) == []
    with pytest.raises(InvalidInputError, match="economics.t_exp_s: 1200 s disagrees"):
        spec(w + "experiment_s = 300.0\n", "[economics]\nt_exp_s = 1200.0\n")
    from codesign_bo.economics import CostParameters

    with pytest.raises(InvalidInputError, match="disagrees"):
        CoDesignSettings(
            schedule=WindowSchedule(20, 40, experiment_s=600), economics=CostParameters()
        )
    moved = replace(CoDesignSettings(), schedule=WindowSchedule(20, 40, experiment_s=600))
    assert moved.cost_parameters.t_exp_s == 600.0


def test_window_schedule_former_name():
    assert WindowSchedule(5, 5, total_s=50) == WindowSchedule(5, 5, experiment_s=50)
    assert WindowSchedule(5, 5, experiment_s=50).total_s == 50.0
    with pytest.raises(InvalidInputError, match="total_s"):
        WindowSchedule(5, 5, experiment_s=50, total_s=50)


# --------------------------------------------------------------------- stored before
def _rewrite_config(path, name, config):
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE runs SET config = ? WHERE name = ?", (json.dumps(config), name))
    conn.close()


def test_a_run_stored_under_the_former_names_resumes(tmp_path):
    plant = FirstOrderToyPlant()
    sched = WindowSchedule(5.0, 5.0, experiment_s=50.0)
    rule = ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=2)

    def make(**kw):
        return NestedCoDesign(
            plant,
            schedule=sched,
            convergence=rule,
            executor="serial",
            store=tmp_path / "r.sqlite",
            **kw,
        )

    first = make().run()
    with Store(tmp_path / "r.sqlite") as store:
        old = dict(store.find_run("codesign").config)
    # the config as the former version wrote it
    old["schedule"] = {
        ("total_s" if k == "experiment_s" else k): v for k, v in old["schedule"].items()
    }
    old.pop("failure_cost")  # a setting the stored run predates: at its default
    _rewrite_config(tmp_path / "r.sqlite", "codesign", old)
    again = make().run(resume=True)
    assert again.best_per_iteration == first.best_per_iteration
    with pytest.raises(InvalidInputError, match=r"other settings \(max_restarts\)"):
        make(max_restarts=1).run(resume=True)


def test_a_campaign_stored_with_disagreeing_lengths_opens(tmp_path):
    db = tmp_path / "c.sqlite"
    spec = CampaignSpec.from_toml(
        MINIMAL.replace("perform_s = 40.0", "perform_s = 40.0\nexperiment_s = 120.0")
    )
    with Campaign.init("c", spec, db=db):
        pass
    with Store(db) as store:
        cfg = dict(store.find_run("c").config)
    # as an earlier version stored it: Table 4's 1200 s beside the windows' 120 s
    cfg["spec"] = dict(cfg["spec"]) | {
        "economics": dict(cfg["spec"]["economics"]) | {"t_exp_s": 1200.0}
    }
    _rewrite_config(db, "c", cfg)
    with Campaign.load("c", db=db) as c:
        assert c.spec.cost_parameters.t_exp_s == 120.0
    with Campaign.init("c", spec, db=db) as c:  # the same file again: the same campaign
        assert c.spec.differences(spec) == []


# --------------------------------------------------------------------- vocabulary
@pytest.mark.parametrize(
    "make",
    [
        lambda: BatchBayesianOptimizer(PLANT, batch_size=8, seed=0, n_initial=8),
        lambda: GOptimalDesign(PLANT, batch_size=8, seed=0),
    ],
)
def test_both_outer_optimizers_tell_by_the_one_lookup(make):
    opt = make()
    assert isinstance(opt, OuterOptimizer)
    batch = opt.ask()
    cost = [(d["a"] - 0.3) ** 2 for d in batch]
    with pytest.raises(InvalidInputError, match=r"designs\[0\]: design .* was never asked"):
        opt.tell([{"a": 0.123456, "b": 0.5}], [1.0])
    with pytest.raises(InvalidInputError, match=r"given twice"):
        opt.tell([batch[0], batch[0]], [1.0, 1.0])
    with pytest.raises(InvalidInputError, match=r"costs\[0\]: must be finite"):
        opt.tell(batch[:1], [math.nan])
    opt.tell(batch[1:], cost[1:])
    opt.tell_failed(batch[:1], "crashed")
    with pytest.raises(InvalidInputError, match="was already told"):
        opt.tell(batch[:1], [1.0])
    rows = opt.history
    assert set(rows[0]) >= {"id", "iteration", "index", "design", "state", "cost", "failure_reason"}
    assert rows[0]["state"] == EvaluationState.FAILED and rows[0]["failure_reason"] == "crashed"
    assert all(r["state"] == "complete" for r in rows[1:])
    if isinstance(opt, GOptimalDesign):  # fits its boxes to its own batches only
        with pytest.raises(InvalidInputError, match="allow_unasked"):
            opt.tell([{"a": 0.3, "b": 0.1}], [0.0], allow_unasked=True)
    else:
        opt.tell([{"a": 0.3, "b": 0.1}], [0.0], allow_unasked=True)
        assert opt.best == ({"a": 0.3, "b": 0.1}, 0.0)
    rebuilt = type(opt).from_state_dict(opt.state_dict())
    assert rebuilt.history == opt.history


def test_rows_of_the_former_names_load():
    old = [
        {
            "iteration": 0,
            "index": 0,
            "design": {"a": 0.1, "b": 0.2},
            "status": "complete",
            "cost": 1.0,
        },
        {
            "iteration": 0,
            "index": 1,
            "design": {"a": 0.5, "b": 0.2},
            "status": "failed",
            "reason": "x",
        },
    ]
    opt = BatchBayesianOptimizer.from_history(PLANT, old)
    assert [(r["state"], r["failure_reason"]) for r in opt.history] == [
        ("complete", None),
        ("failed", "x"),
    ]
    with pytest.raises(InvalidInputError, match=r"history\[0\].state"):
        BatchBayesianOptimizer.from_history(PLANT, [old[0] | {"status": "done"}])


def test_the_journal_keeps_the_stores_states():
    from codesign_bo.journal import Journal

    store = Store.memory()
    run = store.create_run("r", {})
    j = Journal(store, run, PLANT, {"batch_size": 2, "seed": 0})
    a, b = j.ask()
    j.start(a.id)
    again = Journal(store, run, PLANT, {"batch_size": 2, "seed": 0})
    assert [r["state"] for r in again.optimizer.history] == ["running", "pending"]
    assert again.optimizer.pending == [a.design, b.design]  # both are penalization centres
    again.fail(a.id, "slack tether")
    assert again.optimizer.history[0]["failure_reason"] == "slack tether"
    assert store.evaluations(run)[0].failure_reason == "slack tether"


def test_inner_tuners_satisfy_the_protocol():
    from codesign_bo.nested.extremum import ExtremumSeekingSettings

    sched = WindowSchedule(5.0, 10.0, experiment_s=600.0)
    c = CoDesignSettings(PLANT, CONTROL, schedule=sched)
    assert isinstance(c.inner_tuner(0, 0), InnerTuner)
    assert isinstance(
        ExtremumSeekingTuner(CONTROL, sched, ExtremumSeekingSettings.for_bat()), InnerTuner
    )
    assert isinstance(FixedControlTuner(sched, {"u": 0.5}), InnerTuner)
    # a tuner's seed follows from the run's seed, iteration and index
    assert c.inner_tuner(1, 2).seed == c.inner_tuner(1, 2).seed != c.inner_tuner(1, 3).seed


def test_every_field_has_a_key_and_a_check():
    keys = [f.metadata["key"] for f in fields(CoDesignSettings)]
    assert len(keys) == len(set(keys))
    assert all(callable(f.metadata["check"]) for f in fields(CoDesignSettings))


_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.sampled_from(["a", "b"]))
_TABLES = st.recursive(
    st.dictionaries(st.sampled_from("xyz"), _LEAVES, max_size=3),
    lambda inner: st.dictionaries(st.sampled_from("xyz"), st.one_of(_LEAVES, inner), max_size=3),
    max_leaves=8,
)


@settings(max_examples=300, deadline=None)
@given(_TABLES, _TABLES)
def test_differences_names_a_key_exactly_when_two_configs_differ(a, b):
    from codesign_bo.settings import differences

    named = differences(a, b)
    assert (named == []) == (a == b)
    assert named == differences(b, a)
    for key in named:  # each named key leads to a place where the two differ
        x, y = a, b
        for part in key.split("."):
            x = x.get(part, "missing") if isinstance(x, dict) else "missing"
            y = y.get(part, "missing") if isinstance(y, dict) else "missing"
        assert x != y
