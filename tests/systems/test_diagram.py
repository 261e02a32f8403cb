"""The swing-up diagram: no algebraic loop, and each tick is Eqs. 4, 14 and 18 on the logged signals."""

import numpy as np
import pytest

from mosaic_drake.experiments.swingup import SwingUpConfig, SwingUpRunner

from ..paper_equations import paper_dynamics
from ..paper_equations import wrap_state as _wrap_state


@pytest.fixture(scope="module")
def run():
    runner = SwingUpRunner(SwingUpConfig(duration=4.0, seed=3))
    return runner, runner.run()


def test_each_tick_is_the_papers_equations_on_the_logged_signals(run):
    runner, result = run
    dt, sigma = result.config.dt, result.config.sigma
    x, u, lam, E = result.x, result.u, result.lam, result.errors
    modules = runner.modules
    # Before tick 0 the hold holds x_0 − dt·f(x_0, 0), f from Appendix 1 written out.
    x_start = x[0] - dt * paper_dynamics(x[0], 0.0)
    for k in range(len(result.t)):
        x_prev = x[k - 1] if k else x_start
        u_prev = u[k - 1] if k else 0.0
        measured = (x[k] - x_prev) / dt  # backward difference over the tick just ended
        midpoint = 0.5 * (x[k] + x_prev)
        e = np.array([
            np.sum((m.A @ _wrap_state(midpoint - m.x) + m.B[:, 0] * u_prev - measured) ** 2)
            for m in modules
        ])
        np.testing.assert_allclose(E[k], e, rtol=1e-9, atol=1e-9, err_msg=f"tick {k}")
        w = np.exp(-(e - e.min()) / (2 * sigma**2))  # Eq. 1
        np.testing.assert_allclose(lam[k], w / w.sum(), rtol=1e-9, atol=1e-12, err_msg=f"tick {k}")
        u_i = np.array([-(m.K[0] @ _wrap_state(x[k] - m.x)) for m in modules])  # Eq. 13
        np.testing.assert_allclose(u[k], lam[k] @ u_i, rtol=1e-9, atol=1e-9, err_msg=f"tick {k}")


def test_lambda_rows_are_probability_vectors(run):
    _, result = run
    assert np.all(result.lam >= 0)
    np.testing.assert_allclose(result.lam.sum(axis=1), 1.0, rtol=1e-12)


def test_each_module_is_one_named_subsystem_with_its_own_gain(run):
    runner, _ = run
    controller = runner.diagram.GetSubsystemByName("mosaic")  # MOSAIC is one System in the diagram
    for m in runner.modules:
        system = controller.GetSubsystemByName(f"module_{m.index}")
        # Its controller rows are Drake's LQR gain of that module: feed it [x; x_prev; u_prev] at a
        # state δ from x_i (no wrap needed) and read u_i = −K_i·δ off its prediction port.
        context = system.CreateDefaultContext()
        delta = np.array([0.1, -0.2, 0.3, -0.1])
        system.get_input_port(0).FixValue(context, np.concatenate([m.x + delta, m.x + delta, [0.0]]))
        u_i = system.get_output_port(0).Eval(context)[-1]
        assert u_i == pytest.approx(-(m.K[0] @ delta), rel=1e-12)


def test_torque_limit_clips_the_commanded_torque():
    result = SwingUpRunner(SwingUpConfig(duration=3.0, torque_limit=20.0)).run()
    assert result.peak_torque <= 20.0 + 1e-12
    assert result.peak_torque == pytest.approx(20.0)
