"""Modules: linearization, Appendix 2's sign trick, LQR, and the checks Drake's LQR lacks."""

import re

import numpy as np
import pytest
from pydrake.examples import PendulumPlant

from mosaic_drake.plants.acrobot import ACROBOT_EQUILIBRIA, acrobot_context, acrobot_reward_model
from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.core.modules import (HYSTERESIS, ControllerSynthesisError, build_modules, hysteresis_branch,
                                       synthesize_controller, wrap_angles)

from ..paper_equations import paper_dynamics


def _build(**overrides):
    plant, context = acrobot_context()
    kwargs = dict(
        plant=plant,
        operating_points=ACROBOT_EQUILIBRIA,
        reward_models=[acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA],
        R=0.002,
        plant_context=context,
        angle_indices=(0, 1),
    )
    kwargs.update(overrides)
    return build_modules(**kwargs)


def test_linearization_matches_finite_differences_of_appendix_1(paper_modules):
    h = 1e-6
    for m in paper_modules:
        A = np.column_stack([
            (paper_dynamics(m.x + h * e, 0.0) - paper_dynamics(m.x - h * e, 0.0)) / (2 * h)
            for e in np.eye(4)
        ])
        B = (paper_dynamics(m.x, h) - paper_dynamics(m.x, -h)) / (2 * h)
        np.testing.assert_allclose(m.A, A, atol=1e-6)
        np.testing.assert_allclose(m.B[:, 0], B, atol=1e-6)
        np.testing.assert_allclose(m.c, 0.0, atol=1e-12)


def test_each_gain_solves_the_riccati_equation_of_its_q_lqr(paper_modules):
    for m in paper_modules:
        S, A, B, Q, R = m.S, m.A, m.B, m.Q_lqr, m.R
        residual = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T @ S) + Q
        assert np.max(np.abs(residual)) <= 1e-8, f"module {m.index}: Riccati residual {residual}"
        K_lqr = np.linalg.solve(R, B.T @ S)
        flip = np.ones(4)
        for j in m.flipped_joints:
            flip[[j - 1, j + 1]] = -1.0
        np.testing.assert_allclose(m.K, K_lqr * flip, rtol=1e-12)


def test_sign_trick_flips_the_joints_appendix_2_names(paper_modules):
    # Appendix 2 (Eqs. A.11–A.14): θ1 and θ2 for Q1, θ1 for Q2, θ2 for Q3, none for Q4.
    assert [m.flipped_joints for m in paper_modules] == [(1, 2), (1,), (2,), ()]
    for m in paper_modules:
        assert np.min(np.linalg.eigvalsh(m.Q_lqr)) >= -1e-12


def test_module_4_balances_and_modules_1_to_3_pump(paper_modules):
    for m in paper_modules:
        max_real = np.max(np.linalg.eigvals(m.A - m.B @ m.K).real)
        if m.index == 4:
            assert max_real < 0, f"module 4 closed loop must be stable, max Re λ = {max_real}"
        else:
            assert max_real > 0, f"module {m.index} closed loop must be unstable, max Re λ = {max_real}"


def test_an_indefinite_q_lqr_is_refused():
    Q = [acrobot_reward_model(x) for x in ACROBOT_EQUILIBRIA]
    Q[2] = Q[2].copy()
    Q[2][0, 1] = Q[2][1, 0] = 3.0  # |off-diagonal| too large: no diagonal flip makes it PSD
    with pytest.raises(InvalidParameterError, match="stays indefinite after the sign trick") as info:
        _build(reward_models=Q)
    assert info.value.parameter == "reward_models[2]" and "module 3" in str(info.value)


@pytest.mark.parametrize("R, words", [(0.0, "positive definite"), (-1.0, "positive definite"),
                                      (np.nan, "must be finite"), ([[1.0, 0.0], [0.0, 1.0]], "shape (1, 1)")])
def test_bad_R_is_refused(R, words):
    with pytest.raises(InvalidParameterError, match=re.escape(words)) as info:
        _build(R=R)
    assert info.value.parameter == "R"


@pytest.mark.parametrize(
    "name, value",
    [
        ("operating_points", np.zeros((4, 3))),
        ("operating_points", np.array([[0.0, np.nan, 0.0, 0.0]])),
        ("reward_models", np.zeros((4, 3, 3))),
        ("reward_models", np.zeros((3, 4, 4))),
        ("angle_indices", (0, 7)),
    ],
)
def test_bad_shapes_and_nan_are_refused_without_aborting(name, value):
    with pytest.raises(InvalidParameterError, match=name) as info:
        _build(**{name: value})
    assert info.value.parameter == name


def test_synthesize_controller_checks_shapes_before_drake():
    # Drake's LQR aborts the process on these; we must raise first.
    for args, parameter, words in [
        ((np.eye(4), np.ones((3, 1)), np.eye(4), 1.0), "B", "shape (4, nu)"),
        ((np.eye(4), np.ones((4, 1)), np.eye(3), 1.0), "Q", "shape (4, 4)"),
        ((np.ones((4, 3)), np.ones((4, 1)), np.eye(4), 1.0), "A", "square matrix"),
        ((np.eye(2), np.ones((2, 1)), [[1.0, 0.5], [0.0, 1.0]], 1.0), "Q", "symmetric"),
        ((np.eye(2), np.ones((2, 1)), [[np.nan, 0.0], [0.0, 1.0]], 1.0), "Q", "finite"),
    ]:
        with pytest.raises(InvalidParameterError, match=re.escape(words)) as info:
            synthesize_controller(*args)
        assert info.value.parameter == parameter


def test_unstabilizable_pair_names_the_module():
    with pytest.raises(ControllerSynthesisError, match="my module"):
        synthesize_controller(np.eye(2), np.zeros((2, 1)), np.eye(2), 1.0, module="my module")


def test_a_plant_without_input_or_state_is_refused():
    from pydrake.systems.primitives import ConstantVectorSource

    for plant, words in ((ConstantVectorSource([0.0]), "continuous state"), ("not a system", "Drake System")):
        with pytest.raises(InvalidParameterError, match=words) as info:
            build_modules(plant, [[0.0]], [[[1.0]]], 1.0)
        assert info.value.parameter == "plant"


def test_build_modules_works_for_another_plant():
    # Not acrobot-specific: Drake's pendulum, one module at the top.
    plant = PendulumPlant()
    (m,) = build_modules(plant, [[np.pi, 0.0]], [np.diag([10.0, 1.0])], 1.0, angle_indices=(0,))
    assert np.max(np.linalg.eigvals(m.A - m.B @ m.K).real) < 0
    assert m.flipped_joints == ()


def test_a_hysteresis_branch_follows_its_signal_past_the_antipode_and_does_not_jump_back():
    s = np.array([3.0, 3.3, 3.0, 3.3, 4.0, 3.3, 3.0, -3.0, 0.2])  # x_j − x_ij, tick after tick
    turns, deviation = np.nan, []
    for value in s:
        turns = hysteresis_branch(value, turns)
        deviation.append(float(value - 2 * np.pi * turns))
    plain = wrap_angles(s[:, None], [0])[:, 0]
    assert plain[1] < 0 < plain[0]  # the plain wrap jumps at the antipode, tick 1
    # The branch follows up to π + HYSTERESIS (3.93) and keeps 3.3 on its side, then moves at 4.0,
    # and keeps its new branch when the signal comes back (3.3 − 2π, not 3.3), until it leaves the band.
    np.testing.assert_allclose(deviation[:4], [3.0, 3.3, 3.0, 3.3])
    np.testing.assert_allclose(deviation[4:7], [4.0 - 2 * np.pi, 3.3 - 2 * np.pi, 3.0 - 2 * np.pi])
    assert abs(deviation[7]) <= np.pi and deviation[8] == pytest.approx(0.2)
    assert max(abs(d) for d in deviation) <= np.pi + HYSTERESIS
    assert np.isnan(hysteresis_branch(np.nan, 0.0))


def test_nearly_symmetric_q_does_not_abort_drake():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, *_ = synthesize_controller(A, B, [[1e6, 1e-5], [0.0, 1.0]], 1.0)
    assert np.all(np.isfinite(K))
