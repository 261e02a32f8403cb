"""What a plant declares about its input and what is physically absurd for it."""

from dataclasses import replace

import numpy as np
import pytest

from mosaic_drake import plant_spec
from mosaic_drake.core.errors import InvalidParameterError


def test_the_plants_name_their_input_and_its_unit():
    assert (plant_spec("cartpole").input_name, plant_spec("cartpole").input_unit) == ("force", "N")
    for name in ("acrobot", "pendulum"):
        assert (plant_spec(name).input_name, plant_spec(name).input_unit) == ("torque", "N·m")


def test_implausible_names_what_is_beyond_the_declared_limits():
    spec = plant_spec("cartpole")
    x = np.zeros((3, 4))
    assert spec.implausible(0.5 * spec.implausible_input, x) == ()
    (finding,) = spec.implausible(2 * spec.implausible_input, x)
    assert finding.startswith("peak force") and " N " in finding
    x[1, 0] = 2 * spec.implausible_state  # the cart's position is not an angle: checked
    x[2, 1] = 1e9                         # the pole's angle is: a run may wind it round
    (finding,) = spec.implausible(1.0, x)
    assert finding.startswith(f"|{spec.state_names[0]}| reaches")
    assert spec.implausible(float("nan")) != ()  # a non-finite peak is never plausible


@pytest.mark.parametrize("field, value", [("implausible_input", 0.0), ("implausible_state", -1.0),
                                          ("implausible_input", "big"), ("input_unit", ""),
                                          ("input_name", None)])
def test_bad_limits_are_refused_by_name(field, value):
    with pytest.raises(InvalidParameterError) as info:
        replace(plant_spec("pendulum"), **{field: value})
    assert info.value.parameter == field
