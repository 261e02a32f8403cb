"""The plant and the reward models against the paper's Appendix 1 and 2, written out here."""

import numpy as np
import pytest

from mosaic_drake.plants.acrobot import (
    ACROBOT_EQUILIBRIA,
    AcrobotParameters,
    acrobot_context,
    acrobot_reward_model,
)
from mosaic_drake.core.errors import InvalidParameterError

from ..paper_equations import paper_dynamics


def test_drake_plant_matches_appendix_1():
    plant, context = acrobot_context()
    rng = np.random.default_rng(20061)
    for _ in range(200):
        x = np.concatenate([rng.uniform(-2 * np.pi, 2 * np.pi, 2), rng.uniform(-10, 10, 2)])
        T = rng.uniform(-50, 50)
        context.SetContinuousState(x)
        plant.get_input_port().FixValue(context, [T])
        drake = plant.EvalTimeDerivatives(context).CopyToVector()
        np.testing.assert_allclose(drake, paper_dynamics(x, T), rtol=0, atol=1e-9)


APPENDIX_2 = [
    [[-1, -1 / 4], [-1 / 4, -1 / 4]],
    [[-1 / 2, 1 / 4], [1 / 4, 1 / 4]],
    [[1 / 2, -1 / 4], [-1 / 4, -1 / 4]],
    [[1, 1 / 4], [1 / 4, 1 / 4]],
]


@pytest.mark.parametrize("i", range(4))
def test_reward_models_equal_appendix_2_exactly(i):
    expected = np.zeros((4, 4))
    expected[:2, :2] = APPENDIX_2[i]
    np.testing.assert_array_equal(acrobot_reward_model(ACROBOT_EQUILIBRIA[i]), expected)


def test_reward_model_is_minus_hessian_of_eq_19_off_equilibrium():
    x = np.array([0.7, -1.9, 0.0, 0.0])
    a, b = 1.0 * 0.5 + 1.0 * 1.0, 1.0 * 0.5  # m1 r1 + m2 l1, m2 r2 (Table 1)
    c1, c12 = np.cos(x[0]), np.cos(x[0] + x[1])
    expected = np.zeros((4, 4))
    expected[:2, :2] = [[-0.5 * (a * c1 + b * c12), -0.5 * b * c12], [-0.5 * b * c12, -0.5 * b * c12]]
    np.testing.assert_allclose(acrobot_reward_model(x), expected, atol=1e-14)


def test_equilibria_are_equilibria():
    # Drake's plant, with the paper's parameters set by the package, rests at each of Fig. 4's points.
    plant, context = acrobot_context()
    plant.get_input_port().FixValue(context, [0.0])
    for x in ACROBOT_EQUILIBRIA:
        context.SetContinuousState(x)
        np.testing.assert_allclose(plant.EvalTimeDerivatives(context).CopyToVector(), 0.0, atol=1e-12)
    context.SetContinuousState([0.3, 0.0, 0.0, 0.0])  # and not elsewhere
    assert abs(plant.EvalTimeDerivatives(context).CopyToVector()[2]) > 0.1


@pytest.mark.parametrize("field", ["m1", "l1", "Ic2", "gravity"])
def test_non_positive_parameters_are_refused(field):
    with pytest.raises(InvalidParameterError, match=f"^{field} must be finite and > 0") as info:
        AcrobotParameters(**{field: 0.0})
    assert info.value.parameter == field
