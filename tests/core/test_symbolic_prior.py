"""The symbolic prior (README, "Imitation by symbols"): a hand-computed three-tick example against
the numpy rule and the Drake system, the ordering within a tick, the 1e-300 floor, the clock fallback,
the schedule, and bad parameters."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from mosaic_drake.core.errors import InvalidParameterError
from mosaic_drake.core.symbolic import SymbolicBelief, advance_probabilities, symbolic_schedule
from mosaic_drake.core.symbols import runs_of_dominant
from mosaic_drake.systems.mixer import ResponsibilityMixer
from mosaic_drake.systems.symbolic_prior import SymbolicPrior

# The example: sequence 1-3-4 over n = 4 modules (module 2 never appears), D = 20, 30, 100 ms,
# dt = 10 ms, so a = (0.5, 1/3, 0); σ = 1, so the update multiplies by exp(−E/2).
SYMBOLS, DURATIONS, N, DT, SIGMA = [1, 3, 4], [0.02, 0.03, 0.1], 4, 0.01, 1.0
ERRORS = np.array([
    [1.0, 5.0, 3.0, 7.0],  # E_0
    [4.0, 0.0, 1.0, 2.0],  # E_1
    [2.0, 2.0, 0.0, 6.0],  # E_2
])


def _by_hand():
    """log λ̂_0..2 written out in probabilities, without the implementation's helpers."""
    priors = []
    b = np.array([1.0, 0.0, 0.0])  # belief over positions 1..3, one-hot at 1
    for E in ERRORS:
        # (1) predict: stay with 1 − a_j, move on with a_j; a = (1/2, 1/3, 0).
        p = np.array([b[0] * 0.5, b[1] * (2 / 3) + b[0] * 0.5, b[2] * 1.0 + b[1] * (1 / 3)])
        p = p / p.sum()
        # (2) prior over the modules: position 1 → module 1, 2 → module 3, 3 → module 4; module 2 floored.
        lam = np.array([max(p[0], 1e-300), 1e-300, max(p[1], 1e-300), max(p[2], 1e-300)])
        priors.append(np.log(lam / lam.sum()))
        # (3) update with this tick's errors of each position's module (E_1, E_3, E_4), after the prior.
        b = p * np.exp(-np.array([E[0], E[2], E[3]]) / 2.0)
        b = b / b.sum()
    return np.array(priors)


EXPECTED = _by_hand()


def test_the_hand_computed_numbers_are_what_they_say():
    # Tick 0: the prediction from one-hot at 1 is (1/2, 1/2, 0).
    np.testing.assert_allclose(np.exp(EXPECTED[0]), [0.5, 1e-300, 0.5, 1e-300], rtol=1e-12)
    # Tick 1: after E_0 the belief is ∝ (e^−0.5, e^−1.5, 0)/2, then predicted.
    q = np.array([np.exp(-0.5), np.exp(-1.5)]) / (np.exp(-0.5) + np.exp(-1.5))
    np.testing.assert_allclose(np.exp(EXPECTED[1]), [q[0] / 2, 1e-300, q[0] / 2 + 2 * q[1] / 3, q[1] / 3],
                               rtol=1e-12)
    assert np.all(np.isfinite(EXPECTED))


def _wrong_orderings():
    """What a prior taken after E_k, or with E_k counted twice, would give (they must differ)."""
    after, twice = [], []
    for scale, out in ((1.0, after), (2.0, twice)):
        b = np.array([1.0, 0.0, 0.0])
        for E in ERRORS:
            p = np.array([b[0] * 0.5, b[1] * (2 / 3) + b[0] * 0.5, b[2] + b[1] / 3])
            b = p * np.exp(-scale * np.array([E[0], E[2], E[3]]) / 2.0)
            b = b / b.sum()
            out.append(np.log(np.maximum([b[0], 1e-300, b[1], b[2]], 1e-300)))
    return np.array(after), np.array(twice)


def test_the_core_step_follows_the_hand_computed_example():
    belief = SymbolicBelief(SYMBOLS, DURATIONS, N, dt=DT, sigma=SIGMA)
    np.testing.assert_allclose(belief.advance, [0.5, 1 / 3, 0.0])
    priors, states = belief.run(ERRORS)
    np.testing.assert_allclose(priors, EXPECTED, rtol=1e-12, atol=1e-12)
    after, twice = _wrong_orderings()
    assert not np.allclose(priors[1:], after[1:]) and not np.allclose(priors[1:], twice[1:])
    assert [s.position for s in states] == [0, 1, 1]  # argmax after E_0, E_1, E_2


class FakeMixer(LeafSystem):
    """Stands in for the mixer: at tick k it reads log_prior (as the mixer forms λ_k) and holds E_k on a
    state output, as the mixer's ``prediction_errors``."""

    def __init__(self, errors, dt):
        super().__init__()
        self.errors, self.dt = errors, dt
        n = errors.shape[1]
        self.prior_in = self.DeclareVectorInputPort("log_prior", n)
        self.E = self.DeclareDiscreteState(n)
        self.seen = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("prediction_errors", self.E)
        self.DeclarePeriodicDiscreteUpdateEvent(dt, 0.0, self._update)

    def _update(self, context, state):
        k = int(round(context.get_time() / self.dt))
        state.set_value(self.seen, self.prior_in.Eval(context))
        state.set_value(self.E, self.errors[min(k, len(self.errors) - 1)])


def test_the_drake_system_takes_each_prior_before_its_ticks_errors_and_uses_each_error_once():
    builder = DiagramBuilder()
    prior = builder.AddNamedSystem("symbolic_prior", SymbolicPrior(SYMBOLS, DURATIONS, N, dt=DT, sigma=SIGMA))
    mixer = builder.AddNamedSystem("mixer", FakeMixer(ERRORS, DT))
    builder.Connect(mixer.GetOutputPort("prediction_errors"), prior.GetInputPort("prediction_errors"))
    builder.Connect(prior.GetOutputPort("log_prior"), mixer.GetInputPort("log_prior"))
    diagram = builder.Build()  # no algebraic loop: the errors come from a state output
    assert prior.HasDirectFeedthrough(0, 0)  # log_prior reads the mixer's held errors, E_{k−1}
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    seen = []
    for k in range(3):
        simulator.AdvanceTo((k + 0.5) * DT)  # past tick k's updates
        fake = mixer.GetMyContextFromRoot(context)
        seen.append(fake.get_discrete_state(mixer.seen).value().copy())
    np.testing.assert_allclose(seen, EXPECTED, rtol=1e-12, atol=1e-12)


def test_the_drake_system_tick_by_tick_on_its_own_context():
    system = SymbolicPrior(SYMBOLS, DURATIONS, N, dt=DT, sigma=SIGMA)
    context = system.CreateDefaultContext()
    port = system.GetInputPort("prediction_errors")
    held = np.zeros(N)  # the mixer's E before tick 0
    for k in range(3):
        port.FixValue(context, held)
        np.testing.assert_allclose(system.GetOutputPort("log_prior").Eval(context), EXPECTED[k], atol=1e-12)
        update = system.EvalUniquePeriodicDiscreteUpdate(context)
        # Evaluating the output changed nothing: only the update moves the belief, once per tick.
        np.testing.assert_array_equal(system.GetOutputPort("log_prior").Eval(context),
                                      system.GetOutputPort("log_prior").Eval(context))
        context.SetDiscreteState(update.get_vector(0).value())
        held = ERRORS[k]


def test_the_real_mixer_fed_by_the_prior_forms_the_filtered_posterior():
    nx, nu = 4, 1
    width = nx + nu
    # Module predictions whose residuals give e_i = E_k[i] at tick k (first residual entry √E).
    breaks = (np.arange(len(ERRORS) + 1) - 0.5) * DT
    samples = np.zeros((N * width, len(ERRORS) + 1))
    for k, E in enumerate(np.vstack([ERRORS, ERRORS[-1:]])):
        samples[np.arange(N) * width, k] = np.sqrt(E)
    builder = DiagramBuilder()
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, samples)))
    mixer = builder.AddNamedSystem("mixer", ResponsibilityMixer(N, nx, nu, dt=DT, sigma=SIGMA, use_prior=True))
    prior = builder.AddNamedSystem("symbolic_prior", SymbolicPrior(SYMBOLS, DURATIONS, N, dt=DT, sigma=SIGMA))
    builder.Connect(source.get_output_port(), mixer.GetInputPort("module_predictions"))
    builder.Connect(mixer.GetOutputPort("prediction_errors"), prior.GetInputPort("prediction_errors"))
    builder.Connect(prior.GetOutputPort("log_prior"), mixer.GetInputPort("log_prior"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    context = simulator.get_mutable_context()
    for k, E in enumerate(ERRORS):
        simulator.AdvanceTo((k + 0.5) * DT)
        lam = mixer.GetOutputPort("responsibility").Eval(mixer.GetMyContextFromRoot(context))
        logits = EXPECTED[k] - E / (2 * SIGMA**2)
        want = np.exp(logits - logits.max())
        np.testing.assert_allclose(lam, want / want.sum(), rtol=1e-9, atol=1e-300)
        # The mixer holds the prior it used (what a run's log records), the hand-computed one.
        used = mixer.GetOutputPort("log_prior_used").Eval(mixer.GetMyContextFromRoot(context))
        np.testing.assert_allclose(used, EXPECTED[k], rtol=1e-12, atol=1e-9)


def test_a_swing_up_logs_the_prior_each_tick_used_and_its_log_lambda_is_lambdas():
    # Imitation by symbols for 3 s: the result's log λ comes from the logged errors and the logged
    # prior, and exp of it is the λ the mixer held, tick by tick.
    from mosaic_drake import SwingUpConfig, SwingUpRunner

    belief = SymbolicBelief([1, 3, 4], [0.5, 0.5, 2.0], 4, dt=0.01, sigma=1.0)
    result = SwingUpRunner(SwingUpConfig(R=0.002, duration=3.0), prior=belief).run(seed=0)
    np.testing.assert_allclose(np.exp(result.log_lam), result.lam, rtol=1e-9, atol=1e-12)
    assert np.all(np.isfinite(result.log_lam))


def test_a_module_never_in_the_sequence_gets_the_1e300_floor_not_minus_infinity():
    belief = SymbolicBelief(SYMBOLS, DURATIONS, N, dt=DT, sigma=SIGMA)
    priors, _ = belief.run(ERRORS)
    assert np.all(np.isfinite(priors))
    np.testing.assert_allclose(priors[:, 1], np.log(1e-300) - np.log(np.exp(priors).sum(axis=1)), rtol=1e-12)
    np.testing.assert_allclose(priors[:, 1], np.log(1e-300), rtol=1e-12)
    # Not a soft floor: 690 nats below the sequence's modules, more than any likelihood gap can close.
    assert priors[0, 0] - priors[0, 1] > 680


def test_the_clock_fallback_moves_on_after_four_durations_stuck_on_a_position():
    # 1-2, D_1 = 20 ms (a_1 = 0.5): errors that damn module 2 keep argmax ℓ on position 1 ...
    belief = SymbolicBelief([1, 2], [0.02, 1.0], 2, dt=DT, sigma=SIGMA)
    stuck = np.tile([0.0, 100.0], (12, 1))
    priors, states = belief.run(stuck)
    # ... for 4·D_1 = 80 ms = 8 ticks; on the 9th (tick 8) ℓ is shifted one position forward.
    assert [s.position for s in states[:8]] == [0] * 8 and [s.ticks for s in states[:8]] == list(range(1, 9))
    assert states[8].position == 1 and states[8].ticks == 0
    assert states[8].log_belief[0] == -np.inf
    assert priors[8][0] > np.log(0.5) - 1e-9  # still on module 1 at tick 8 (prior before the shift)
    np.testing.assert_allclose(priors[9], [np.log(1e-300), 0.0], atol=1e-9)  # now on module 2
    # The last position absorbs: no fallback fires there however long it stays.
    assert all(s.position == 1 for s in states[8:])
    # The same in the Drake system.
    system = SymbolicPrior([1, 2], [0.02, 1.0], 2, dt=DT, sigma=SIGMA)
    context = system.CreateDefaultContext()
    for k in range(10):
        system.GetInputPort("prediction_errors").FixValue(context, stuck[k - 1] if k else np.zeros(2))
        np.testing.assert_allclose(system.GetOutputPort("log_prior").Eval(context), priors[k], atol=1e-9)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value())
    assert system.belief_state(context).position == 1


def _log_lam(dominant, n=4):
    log_lam = np.full((len(dominant), n), -50.0)
    log_lam[np.arange(len(dominant)), np.asarray(dominant) - 1] = 0.0
    return log_lam


def test_the_schedule_merges_short_runs_into_the_previous_run_and_collapses_repeats():
    dominant = [1] * 20 + [2] * 3 + [3] * 30 + [1] * 4 + [3] * 15 + [4] * 40
    symbols, durations = symbolic_schedule(_log_lam(dominant), DT)
    np.testing.assert_array_equal(symbols, [1, 3, 4])
    np.testing.assert_allclose(durations, [0.23, 0.49, 0.40])
    # core/symbols.py's neighbour rule gives the short 2 to the longer neighbour (the 3s) instead.
    runs = runs_of_dominant(dominant, DT)
    assert [r.module for r in runs] == [1, 3, 4] and runs[0].duration == pytest.approx(0.20)
    # A short first run has no previous run: it is kept (the module of the teacher's start).
    symbols, durations = symbolic_schedule(_log_lam([2] * 3 + [1] * 20 + [4] * 12), DT)
    np.testing.assert_array_equal(symbols, [2, 1, 4])
    np.testing.assert_allclose(durations, [0.03, 0.20, 0.12])
    np.testing.assert_allclose(advance_probabilities([0.01, 0.05, 0.3], DT), [0.5, 0.2, 0.0])
    belief = SymbolicBelief.from_observation(_log_lam(dominant), dt=DT)
    np.testing.assert_array_equal(belief.symbols, [1, 3, 4])
    assert SymbolicPrior.from_observation(_log_lam(dominant), dt=DT).get_input_port(0).size() == 4


@pytest.mark.parametrize("kwargs, name", [
    (dict(symbols=[0, 1]), "symbols"),
    (dict(symbols=[1, 5]), "symbols"),
    (dict(symbols=[1.5, 2]), "symbols"),
    (dict(symbols=[]), "symbols"),
    (dict(durations=[0.02, 0.0, 0.1]), "durations"),
    (dict(durations=[0.02, 0.1]), "durations"),
    (dict(durations=[0.02, np.nan, 0.1]), "durations"),
    (dict(sigma=0.0), "sigma"),
    (dict(dt=-0.01), "dt"),
    (dict(num_modules=0), "num_modules"),
])
def test_bad_parameters_are_refused_by_name(kwargs, name):
    args = dict(symbols=SYMBOLS, durations=DURATIONS, num_modules=N, dt=DT, sigma=SIGMA) | kwargs
    for make in (SymbolicBelief, SymbolicPrior):
        with pytest.raises(InvalidParameterError) as info:
            make(args["symbols"], args["durations"], args["num_modules"], dt=args["dt"], sigma=args["sigma"])
        assert info.value.parameter == name and name in str(info.value)
