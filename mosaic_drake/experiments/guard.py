"""A divergence guard for a Drake ``Simulator``: a run that diverges stops, in bounded time, by name.

A fixed-step run (the paper's: runge_kutta3, one step per tick, error control off) takes a known number
of steps, and a state that blows up just runs on as NaN. An error-controlled or implicit run does not:
a stiff or diverging run shrinks its step without bound, and a NaN derivative makes Drake's
error-controlled integrators retry a step forever (drake#12647: a NaN error estimate shrinks the step
tenfold with no minimum, down to zero). :func:`install_divergence_guard` sets the Simulator's monitor,
which Drake calls at the end of ``Initialize()`` and after every step, to stop the run with
:class:`~mosaic_drake.core.errors.SimulationFailedError` when

* the state is not finite, or an entry lies beyond ``state_bound``;
* the run has taken more than ``max_steps`` steps since ``Initialize()`` (:func:`step_budget` derives
  the limit from the duration: :data:`STEPS_PER_TICK` per tick).

Use::

    simulator = Simulator(diagram)
    ApplySimulatorConfig(config.simulator, simulator)
    install_divergence_guard(simulator, max_steps=step_budget(config.duration, config.dt))
    simulator.Initialize()
    simulator.AdvanceTo(config.duration)  # raises SimulationFailedError when the guard trips

What it cannot stop: a step Drake never finishes. The monitor runs between steps, so a derivative that is
NaN at a finite state from the very first attempt of a step (e.g. a NaN input) loops inside the
integrator with no monitor call; with ``radau3`` and ``implicit_euler`` a NaN derivative even overflows
the stack (the process dies). The guard's bound keeps the state where a plant's derivative is finite —
an error-controlled step is only accepted with a finite error, so the state grows through accepted steps
and meets the bound first — and the package's systems refuse non-finite values where they are made.
"""

import weakref
from typing import Callable, Optional

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from ..core.errors import InvalidParameterError, SimulationFailedError, check_int, check_positive, check_ticks

#: The steps per tick :func:`step_budget` allows: a fixed-step run takes one step per tick (per
#: ``dt / max_step_size``), an error-controlled or implicit one of the package's runs some tens; a run
#: past this is shrinking its step without bound.
STEPS_PER_TICK = 1000

#: |x_j| beyond which the state counts as diverged (the batched engine's ``state_limit`` too).
STATE_BOUND = 1e6


def step_budget(duration: float, dt: float, steps_per_tick: int = STEPS_PER_TICK) -> int:
    """The ``max_steps`` of a run of ``duration`` s at tick ``dt``: ``steps_per_tick`` per tick."""
    duration = check_positive("duration", duration)
    dt = check_positive("dt", dt)
    steps_per_tick = check_int("steps_per_tick", steps_per_tick, minimum=1)
    return max(1, check_ticks("duration", duration, dt)) * steps_per_tick


def _continuous_state(root_context) -> np.ndarray:
    return root_context.get_continuous_state_vector().CopyToVector()


def install_divergence_guard(
    simulator: Simulator,
    *,
    max_steps: int,
    state_bound: float = STATE_BOUND,
    state_of: Optional[Callable] = None,
) -> None:
    """Sets ``simulator``'s monitor to stop a diverging run with ``SimulationFailedError``.

    The monitor raises ``SimulationFailedError`` (the time, the step count and the offending state in
    its message), which ``Simulator.AdvanceTo`` re-raises as it is, when the state is not finite or
    beyond ``state_bound``, or when more than ``max_steps`` steps have been taken since the last
    ``Initialize()`` (the count restarts there, so one guard serves every run of a simulator that is
    re-initialized per run). It replaces any monitor the simulator had (a Simulator has one).

    It raises rather than return ``EventStatus.Failed``: in pydrake 1.51 a ``Failed`` status naming a
    Python ``LeafSystem`` crashes the process when the Simulator reports it.

    It takes its limits as arguments and does not read the integrator's settings back: Drake's
    ``ExtractSimulatorConfig`` aborts the process (``DRAKE_DEMAND(!std::isnan(accuracy_in_use))``, a
    Drake bug) on an error-estimating integrator in fixed-step mode — e.g. ``runge_kutta3`` or
    ``radau3`` applied with ``use_error_control=False``, the paper's configuration — so never call it on
    such a simulator.

    Args:
        simulator: a pydrake ``Simulator`` (its integrator already configured, e.g. by
            ``ApplySimulatorConfig``).
        max_steps: the most steps a run may take (:func:`step_budget`).
        state_bound: the largest |x_j| a run may reach.
        state_of: a function of the root context returning the state to watch (default: the root
            context's whole continuous state).

    Raises:
        InvalidParameterError: a bad argument, named.
    """
    if not isinstance(simulator, Simulator):
        raise InvalidParameterError(
            "simulator", f"simulator must be a pydrake Simulator, got {type(simulator).__name__}.")
    max_steps = check_int("max_steps", max_steps, minimum=1)
    state_bound = check_positive("state_bound", state_bound)
    if state_of is None:
        state_of = _continuous_state
    elif not callable(state_of):
        raise InvalidParameterError("state_of", f"state_of must be callable, got {state_of!r}.")
    # A weak reference: the simulator holds the monitor, which must not hold the simulator (a cycle
    # through C++ that Python's collector cannot see).
    owner = weakref.ref(simulator)

    def monitor(root_context):
        sim = owner()
        steps = sim.get_num_steps_taken() if sim is not None else 0
        t = root_context.get_time()
        if steps > max_steps:
            raise SimulationFailedError(
                f"The simulation took more than {max_steps} steps by t = {t:.6g} s: the integrator is "
                "shrinking its step without bound (a stiff or diverging run, or a NaN derivative).")
        x = np.asarray(state_of(root_context), dtype=float)
        if not np.all(np.isfinite(x)):
            raise SimulationFailedError(
                f"The simulation's state became non-finite at t = {t:.6g} s (step {steps}): {x.tolist()}.")
        peak = float(np.max(np.abs(x))) if x.size else 0.0
        if peak > state_bound:
            raise SimulationFailedError(
                f"The simulation diverged at t = {t:.6g} s (step {steps}): |x| reached {peak:.3g}, beyond "
                f"the bound {state_bound:g}: {x.tolist()}.")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
