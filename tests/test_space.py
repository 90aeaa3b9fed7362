"""Space: round trips, validation and reproducible sampling (hypothesis properties)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo import InvalidInputError, Parameter, ParameterError, Space

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def spaces(draw):
    d = draw(st.integers(1, 5))
    params = {}
    for i in range(d):
        lo = draw(finite)
        width = draw(st.floats(min_value=1e-3, max_value=1e5))
        params[f"p{i}"] = (lo, lo + width)
    return Space(params)


@settings(max_examples=200, deadline=None)
@given(spaces(), st.data())
def test_unit_round_trip(space, data):
    u = np.array(data.draw(st.lists(st.floats(0, 1), min_size=space.dim, max_size=space.dim)))
    design = space.from_unit(u)
    assert set(design) == set(space.names)
    back = space.to_unit(design)
    # round-off of lower + u * width is a few ulps of the bound's magnitude, relative to the width
    scale = np.maximum(np.abs(space.lower), np.abs(space.upper)) / (space.upper - space.lower)
    assert np.all(np.abs(back - u) <= 1e-12 + 8 * np.finfo(float).eps * scale)
    # every decoded design is valid
    assert space.validate(design) == design


@settings(max_examples=200, deadline=None)
@given(spaces(), st.data())
def test_out_of_bounds_names_the_parameter(space, data):
    i = data.draw(st.integers(0, space.dim - 1))
    design = space.from_unit(np.full(space.dim, 0.5))
    p = space.parameters[i]
    over = data.draw(st.floats(min_value=1e-3, max_value=1e3))
    design[p.name] = p.upper + over * max(1.0, abs(p.upper))
    with pytest.raises(ParameterError) as err:
        space.validate(design)
    assert err.value.field == p.name
    assert "upper bound" in str(err.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "abc", None, True])
def test_non_finite_or_non_numeric_rejected(bad):
    space = Space({"a": (0.0, 1.0), "b": (0.0, 2.0)})
    with pytest.raises(ParameterError) as err:
        space.validate({"a": bad, "b": 1.0})
    assert err.value.field == "a"
    assert isinstance(err.value, ValueError)


def test_missing_and_unknown_names():
    space = Space({"a": (0.0, 1.0), "b": (0.0, 2.0)})
    with pytest.raises(ParameterError, match="b: missing"):
        space.validate({"a": 0.5})
    with pytest.raises(ParameterError, match="c: unknown parameter"):
        space.validate({"a": 0.5, "b": 1.0, "c": 3.0})


@pytest.mark.parametrize(
    "spec",
    [{"a": (1.0, 1.0)}, {"a": (2.0, 1.0)}, {"a": (0.0, math.inf)}, {"a": "x"}, {}],
)
def test_bad_space_definitions(spec):
    with pytest.raises(InvalidInputError):
        Space(spec)


def test_units_and_json_round_trip():
    space = Space(
        {"x_cm_offset": (-0.03, 0.03, "m"), "area_h": Parameter("area_h", 1.5e-3, 6e-3, "m^2")}
    )
    assert space["x_cm_offset"].unit == "m"
    assert Space.from_json(space.to_json()) == space


def test_sampling_is_seeded_and_inside():
    space = Space({"x1": (-5.0, 10.0), "x2": (0.0, 15.0)})
    a, b, c = space.sample(8, seed=3), space.sample(8, seed=3), space.sample(8, seed=4)
    assert a == b and a != c
    assert all(space.contains(d) for d in a)
