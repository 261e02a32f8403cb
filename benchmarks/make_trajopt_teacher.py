"""A teacher from a trajectory optimizer: Drake's ``DirectCollocation`` swings the acrobot up.

The acrobot is Drake's ``AcrobotPlant`` with the paper's parameters
(:func:`mosaic_drake.plants.acrobot.acrobot_context`). The problem: start at rest at θ1 = π/12,
end at rest upright (π, 0, 0, 0), |u| ≤ ``torque_limit`` N·m at every knot, a torque-squared running
cost, ``knots`` knots (40 by default: SNOPT solves it in about a second), the total time free within [``min_time``, ``max_time``] s. It is solved with
``pydrake.solvers.Solve`` (SNOPT or IPOPT, whichever Drake picks) from a straight-line initial guess, and
the solution's state trajectory (a cubic Hermite spline) is sampled every ``sample_dt`` s into a teacher
CSV with a column ``t`` and the acrobot's state names, which :func:`mosaic_drake.storage.teacher.load_teacher`
reads like any recorded movement. It has no ``lam`` of its own: the optimizer knows nothing of modules.

Usage: ``python benchmarks/make_trajopt_teacher.py [trajopt_teacher.csv]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.planning import DirectCollocation
from pydrake.solvers import SnoptSolver, SolverOptions, Solve
from pydrake.trajectories import PiecewisePolynomial

from mosaic_drake.storage.teacher import Teacher, load_teacher, save_teacher_csv
from mosaic_drake.plants.acrobot import acrobot_context

START = np.array([np.pi / 12, 0.0, 0.0, 0.0])
GOAL = np.array([np.pi, 0.0, 0.0, 0.0])


def solve_swingup(*, knots: int = 40, min_time: float = 4.0, max_time: float = 8.0,
                  torque_limit: float = 50.0):
    """Solves the swing-up by direct collocation; returns (state trajectory, input trajectory, result).

    Raises:
        RuntimeError: the solver did not report success (the message names the solver and its status).
    """
    plant, context = acrobot_context()
    n = knots
    dircol = DirectCollocation(
        plant, context, num_time_samples=n,
        minimum_time_step=min_time / (n - 1), maximum_time_step=max_time / (n - 1),
        input_port_index=plant.get_input_port(0).get_index(),
    )
    prog = dircol.prog()
    dircol.AddEqualTimeIntervalsConstraints()
    u = dircol.input()
    dircol.AddConstraintToAllKnotPoints(-torque_limit <= u[0])
    dircol.AddConstraintToAllKnotPoints(u[0] <= torque_limit)
    prog.AddBoundingBoxConstraint(START, START, dircol.initial_state())
    prog.AddBoundingBoxConstraint(GOAL, GOAL, dircol.final_state())
    dircol.AddRunningCost(u[0] * u[0])
    guess_time = 0.5 * (min_time + max_time)
    dircol.SetInitialTrajectory(
        PiecewisePolynomial(),
        PiecewisePolynomial.FirstOrderHold([0.0, guess_time], np.column_stack([START, GOAL])),
    )
    options = SolverOptions()  # SNOPT's default major-iteration limit stops short for 50+ knots
    options.SetOption(SnoptSolver.id(), "Major iterations limit", 3000)
    options.SetOption(SnoptSolver.id(), "Iterations limit", 100000)
    result = Solve(prog, solver_options=options)
    if not result.is_success():
        raise RuntimeError(
            f"DirectCollocation swing-up: {result.get_solver_id().name()} did not succeed "
            f"({result.get_solution_result()}).")
    return dircol.ReconstructStateTrajectory(result), dircol.ReconstructInputTrajectory(result), result


def make_trajopt_teacher(path, *, sample_dt: float = 0.01, **problem) -> Teacher:
    """Solves the swing-up (see :func:`solve_swingup` for ``problem``), writes it to ``path`` as a
    teacher CSV sampled every ``sample_dt`` s, and returns the teacher loaded back from that file."""
    x_traj, _, _ = solve_swingup(**problem)
    t0, t1 = x_traj.start_time(), x_traj.end_time()
    count = int(np.floor((t1 - t0) / sample_dt + 1e-9)) + 1
    t = t0 + sample_dt * np.arange(count)
    x = np.column_stack([x_traj.value(tk).ravel() for tk in t]).T
    save_teacher_csv(path, Teacher(t=t, x=x, source=str(path)), plant="acrobot")
    return load_teacher(path, plant="acrobot")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", default="trajopt_teacher.csv", type=Path)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    teacher = make_trajopt_teacher(args.path)
    print(f"wrote {args.path}: {teacher.t.size} samples over {teacher.duration:.2f} s, "
          f"final state {np.round(teacher.x[-1], 3).tolist()} ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
