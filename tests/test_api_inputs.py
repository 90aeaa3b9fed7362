"""The Python API refuses bad input at the call, with the field and the problem, and a refused
call changes nothing (no wedged optimizer, no NaN passed through)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo import InvalidInputError, Space
from codesign_bo.bo.books import MAX_ABS_COST
from codesign_bo.bo.optimizer import BatchBayesianOptimizer

SPACE = Space({"x": (0.0, 1.0), "y": (-1.0, 1.0)})


def test_a_huge_cost_is_refused_and_later_asks_work():
    opt = BatchBayesianOptimizer(SPACE, batch_size=2, seed=0)
    designs = opt.ask()
    with pytest.raises(InvalidInputError, match=r"costs\[0\]: 1e\+154 is beyond the limit"):
        opt.tell(designs, [1e154, 0.0])
    assert opt.n_complete == 0  # nothing recorded
    opt.tell(designs, [MAX_ABS_COST, 0.0])  # the limit itself is accepted
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(2):
            batch = opt.ask()
            assert len(batch) == 2 and all(SPACE.contains(d) for d in batch)
            opt.tell(batch, [d["x"] + d["y"] for d in batch])
    assert np.isfinite(opt.best[1])


def test_the_same_design_twice_in_one_tell_names_both_positions():
    opt = BatchBayesianOptimizer(SPACE, batch_size=2, seed=0)
    d = opt.ask()
    with pytest.raises(InvalidInputError, match=r"designs\[1\].*given twice.*designs\[0\]"):
        opt.tell([d[0], d[0]], [1.0, 2.0])
    opt.tell(d, [1.0, 2.0])  # unchanged: the right call still works
    assert opt.n_complete == 2


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"torch_threads": 0}, "torch_threads"),
        ({"torch_threads": 10**6}, "torch_threads"),
        ({"convergence": "x"}, "convergence"),
        ({"batch_size": 10**6}, "batch_size"),
        ({"batch_size": True}, "batch_size"),
    ],
)
def test_optimizer_settings_are_checked_at_construction(kwargs, field):
    with pytest.raises(InvalidInputError) as info:
        BatchBayesianOptimizer(SPACE, **kwargs)
    assert info.value.field == field


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Space(None), "expected a mapping"),
        (lambda: Space("ab"), "expected a mapping"),
        (lambda: Space({1: (0, 1)}), "parameter names must be strings, got 1"),
        (lambda: Space.from_json("{not json"), "space: not JSON"),
        (lambda: Space.from_json("[1]"), "expected a JSON list of parameter objects"),
        (lambda: Space.from_json('[{"name": "x"}]'), "expected the keys name, lower, upper"),
        (lambda: SPACE.from_unit([np.nan, 0.5]), "values must be finite"),
        (lambda: SPACE.from_unit([[0.5, np.inf]]), "values must be finite"),
        (lambda: SPACE.from_unit(["a", "b"]), "expected numbers"),
    ],
)
def test_space_refuses_bad_input(make, message):
    with pytest.raises(InvalidInputError, match=message):
        make()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=2, max_size=2))
def test_from_unit_never_passes_a_non_finite_value_through(u):
    try:
        d = SPACE.from_unit(u)
    except InvalidInputError:
        assert not all(np.isfinite(u))
    else:
        assert SPACE.contains(d)  # finite, clipped into the bounds


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duration_s": True}, "duration_s: must be a number of seconds, got True"),
        ({"duration_s": 1e9}, "duration_s: 1e\\+09 s is more than the limit of 21600 s"),
        ({"duration_s": 5.0, "x0": np.zeros(3)}, "x0: must be the 16-element state"),
        ({"duration_s": 5.0, "x0": [np.nan] * 16}, "x0: must be finite"),
    ],
)
def test_bat_simulate_refuses_bad_arguments_before_simulating(kwargs, message):
    from codesign_bo.plants.bat import simulate

    with pytest.raises(InvalidInputError, match=message):
        simulate({"x_cm_offset": 0.0, "area_h": 3e-3}, 12.0, **kwargs)


def test_economics_refuse_overflowing_figures():
    from codesign_bo.economics import CostParameters, c_total

    with pytest.raises(InvalidInputError, match="t_exp_s: 1e\\+308 is more than the limit"):
        CostParameters(t_exp_s=1e308)
    with pytest.raises(InvalidInputError, match="iterations: .* is more than the limit"):
        c_total(3, 10**20)
    worst = CostParameters(**{k: 1e12 for k in ("c_eng_per_hour", "t_exp_s", "t_lead_days")})
    assert np.isfinite(c_total(10**9, 10**9, worst).total)  # the limits cannot overflow
