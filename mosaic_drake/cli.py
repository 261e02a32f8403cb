"""The ``mosaic-drake`` command line: a thin layer over the experiment functions.

Every misuse (bad flags, bad files, output paths that cannot be written) exits with status 2 and one
line on stderr; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Optional, Sequence

from .errors import MosaicError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block
        raise _UsageError(f"{self.prog}: {message}")


class _UsageError(Exception):
    pass


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _add_swingup_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", choices=["acrobot", "pendulum"], default="acrobot",
                   help="the paper's acrobot (default) or Drake's pendulum (two modules)")
    p.add_argument("--R", type=_finite_float, default=None,
                   help="torque cost R (> 0); default 0.002 (acrobot), 0.01 (pendulum)")
    p.add_argument("--theta1", type=_finite_float, default=math.pi / 6,
                   help="initial θ1 [rad] (the pendulum's θ); default π/6")
    p.add_argument("--theta2", type=_finite_float, default=None, help="initial θ2 [rad] (acrobot); default 0")
    p.add_argument("--duration", type=_finite_float, default=30.0, help="simulated time [s]; default 30")
    p.add_argument("--seed", type=int, default=0, help="torque-noise seed; default 0")
    p.add_argument("--no-noise", action="store_true", help="turn the torque noise N(0, dt) off")
    p.add_argument("--torque-limit", type=_finite_float, default=None, help="clip |u| to this [N·m]")
    p.add_argument("--sigma", type=_finite_float, default=1.0, help="responsibility width σ; default 1")
    p.add_argument("--epsilon", type=_finite_float, default=0.0,
                   help="brief-average time constant ε [s]; default 0 (off)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


def _add_view_options(p: argparse.ArgumentParser, name: str) -> None:
    p.add_argument("--plot", metavar="FILE.png", help="write the run's figure (Fig. 6/7 panel, tip, torque)")
    p.add_argument("--html", metavar="FILE.html", help="write a standalone Meshcat recording of the run")
    p.add_argument("--out", metavar="DIR", default=None,
                   help=f"write {name}.png and {name}.html into DIR (default without --json: mosaic-output)")
    p.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat (prints the URL)")
    p.add_argument("--wait", action="store_true", help="with --meshcat: wait for a browser to connect")


def _view_targets(args, name: str):
    """(plot path, html path): explicit flags win; else --out DIR, or ./mosaic-output without --json.

    Both are checked before anything runs, so a bad path fails at once, not after the simulation.
    """
    out = args.out if args.out is not None else (None if args.json else "mosaic-output")
    plot = args.plot or (f"{out}/{name}.png" if out else None)
    html = args.html or (f"{out}/{name}.html" if out else None)
    for flag, path in (("--plot", plot), ("--html", html)):
        _check_writable(flag, path)
    return plot, html


def _check_writable(flag: str, path) -> None:
    """Raises a usage error unless ``path`` could be written as a file."""
    if not path:
        return
    import os
    from pathlib import Path

    target = Path(path)
    if target.is_dir():
        raise _UsageError(f"mosaic-drake: {flag} {path} is a folder; give a file name.")
    parent = target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise _UsageError(f"mosaic-drake: {flag} {path}: cannot create files under {parent}.")


def _open_meshcat(args, html):
    """A Meshcat when one is needed (live view or a recording), else None."""
    if not (args.meshcat or html):
        return None
    from pydrake.geometry import Meshcat

    meshcat = Meshcat()
    if args.meshcat:
        from .visualization import legend_text

        out = sys.stderr if args.json else sys.stdout
        print(f"Meshcat: {meshcat.web_url()}", file=out, flush=True)
        print(legend_text(4), file=out, flush=True)
        if args.wait:
            import time

            print("Waiting for a browser to connect ...", file=sys.stderr, flush=True)
            while meshcat.GetNumActiveConnections() == 0:
                time.sleep(0.2)
    return meshcat


def _say(args, text: str) -> None:
    print(text, file=sys.stderr if args.json else sys.stdout)


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive finite numbers, got {text!r}")
    return values


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mosaic-drake", description="MOSAIC on Drake: swing the acrobot up.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    swing = sub.add_parser("swingup", help="one swing-up trial (the paper's Fig. 5 run by default)")
    _add_swingup_options(swing)
    swing.add_argument("--save", metavar="FILE.npz", help="save the run as a teacher file")
    _add_view_options(swing, "swingup")

    obs = sub.add_parser("observe", help="recognize a teacher's movement with one's own modules")
    obs.add_argument("teacher", metavar="FILE.npz", help="a teacher file (t, x, optional u, lam)")
    obs.add_argument("--R", type=_finite_float, default=0.002, help="the observer's torque cost R")
    obs.add_argument("--sigma", type=_finite_float, default=2.0, help="σ_obs; default 2")
    obs.add_argument("--epsilon", type=_finite_float, default=0.02, help="ε [s]; default 0.02")
    obs.add_argument("--json", action="store_true", help="print JSON")
    obs.add_argument("--plot", metavar="FILE.png", help="write the observation's figure")

    lrn = sub.add_parser("learn", help="learn the modules from wrong ones over swing-up episodes")
    lrn.add_argument("--plant", choices=["acrobot", "pendulum"], default="acrobot", help="default acrobot")
    lrn.add_argument("--episodes", type=int, default=10, help="swing-up episodes; default 10")
    lrn.add_argument("--perturb", type=_finite_float, default=0.3,
                     help="relative error of each starting coefficient; default 0.3")
    lrn.add_argument("--seed", type=int, default=0, help="perturbation seed; episode e uses noise seed SEED + e")
    lrn.add_argument("--duration", type=_finite_float, default=30.0, help="seconds per episode; default 30")
    lrn.add_argument("--torque-limit", type=_finite_float, default=300.0,
                     help="|u| limit [N·m] during the episodes; default 300")
    lrn.add_argument("--no-torque-limit", action="store_true", help="no torque limit, as in the paper")
    lrn.add_argument("--json", action="store_true",
                     help='print {"config": ..., "initial_model_error": [...], "episodes": [...]} as JSON')

    dia = sub.add_parser("diagrams", help="redraw the package's diagram pictures (needs Graphviz)")
    dia.add_argument("--out", default="diagrams", help="where NAME.dot and NAME.svg go; default diagrams/")

    imi = sub.add_parser("imitate", help="swing up with a teacher's recognized λ as the prior")
    imi.add_argument("--teacher", metavar="FILE.npz", required=True, help="a teacher file")
    imi.add_argument("--R", type=_finite_float, default=0.002, help="the learner's torque cost R")
    imi.add_argument("--theta1", type=_finite_float, default=math.pi / 12,
                     help="initial θ1 [rad]; default π/12")
    imi.add_argument("--seed", type=int, default=0, help="torque-noise seed; default 0")
    imi.add_argument("--duration", type=_finite_float, default=30.0, help="simulated time [s]")
    imi.add_argument("--json", action="store_true", help="print JSON")
    _add_view_options(imi, "imitate")

    sw = sub.add_parser("sweep", help="the Fig. 8 sweep over R, with and without imitation")
    sw.add_argument("--R-values", type=_float_list, default=None,
                    help="comma-separated R values; default the paper's seven")
    sw.add_argument("--trials", type=int, default=50, help="noisy trials per cell; default 50")
    sw.add_argument("--workers", type=int, default=0, help="worker processes; default all cores")
    sw.add_argument("--seed", type=int, default=0, help="trial j uses seed SEED + j; default 0")
    sw.add_argument("--out", default="mosaic-output/sweep", help="where sweep.csv/json/png go")
    sw.add_argument("--json", action="store_true", help="print {\"cells\": [...]} as JSON")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    modules = sub.add_parser("modules", help="the four acrobot modules (A, B, Q, K)")
    modules.add_argument("--R", type=_finite_float, default=0.002, help="torque cost R (> 0)")
    modules.add_argument("--json", action="store_true", help="print JSON")
    return parser


def _swingup_config(args):
    from .swingup import SwingUpConfig

    if args.plant != "acrobot" and args.theta2 is not None:
        raise _UsageError(f"mosaic-drake swingup: --theta2 is the acrobot's; the {args.plant} has one joint.")
    theta2 = 0.0 if args.theta2 is None else args.theta2
    initial = [args.theta1, theta2, 0.0, 0.0] if args.plant == "acrobot" else [args.theta1, 0.0]
    config = SwingUpConfig(
        plant=args.plant,
        R=args.R,  # None: the plant's default
        sigma=args.sigma,
        epsilon=args.epsilon,
        duration=args.duration,
        initial_state=initial,
        noise=not args.no_noise,
        seed=args.seed,
        torque_limit=args.torque_limit,
    )
    config.validate()
    return config


def _cmd_swingup(args) -> int:
    from .swingup import SwingUpRunner

    config = _swingup_config(args)
    _check_writable("--save", args.save)
    plot, html = _view_targets(args, "swingup")
    if config.plant != "acrobot":
        if args.meshcat or args.html:
            raise _UsageError("mosaic-drake swingup: --meshcat and --html draw the acrobot only.")
        html = None
    meshcat = _open_meshcat(args, html)
    runner = SwingUpRunner(config, meshcat=meshcat)
    result = runner.run(record=bool(html), realtime_rate=1.0 if args.meshcat else 0.0)
    if args.json:
        print(json.dumps(result.summary()))
    else:
        print(f"Swing-up of the {config.plant} (R = {config.R:g}, θ1 = {args.theta1:.4f} rad, "
              f"seed {args.seed}): {_outcome(result)}.")
        print(f"Symbol sequence: {result.symbols}")
        print(f"Peak torque: {result.peak_torque:.1f} N·m")
    if args.save:
        from .teacher import Teacher, save_teacher

        _say(args, f"Saved the run as a teacher: {save_teacher(args.save, Teacher.from_result(result))}")
    from .plots import figure_swingup

    _write_views(args, plot, html, meshcat, lambda: figure_swingup(result), "MOSAIC swing-up",
                 len(runner.modules))
    return 0


def _outcome(run) -> str:
    """"reached the goal at t = … s; stays up" and the like, for a swing-up result."""
    goal = f"reached the goal at t = {run.time_to_goal:.2f} s" if run.success else "never reached the goal"
    return f"{goal}; {'stays up' if run.stays else 'does not stay up'}"


def _write_views(args, plot, html, meshcat, make_figure, title, num_modules) -> None:
    if plot:
        from .plots import save_figure

        _say(args, f"Wrote the plot: {save_figure(make_figure(), plot)}")
    if html:
        from .visualization import legend_html, write_recording

        _say(args, f"Wrote the Meshcat recording: {write_recording(meshcat, html, legend=legend_html(num_modules, title))}")


def _cmd_observe(args) -> int:
    from .observer import ObserveConfig, observe
    from .teacher import load_teacher

    teacher = load_teacher(args.teacher)
    _check_writable("--plot", args.plot)
    observation = observe(teacher, config=ObserveConfig(R=args.R, sigma=args.sigma, epsilon=args.epsilon))
    if args.plot:
        from .plots import figure_observation, save_figure

        _say(args, f"Wrote the plot: {save_figure(figure_observation(teacher, observation), args.plot)}")
    if args.json:
        print(json.dumps(observation.summary()))
        return 0
    print(f"Observed {teacher.source} ({observation.duration:.2f} s) with the R = {args.R:g} modules.")
    print(f"Recognized symbol sequence: {observation.symbols}")
    if observation.agreement is not None:
        print(f"Agreement with the teacher's own λ: {100 * observation.agreement:.1f} % of ticks")
    return 0


def _cmd_imitate(args) -> int:
    from .imitation import imitate, learner_config
    from .teacher import load_teacher

    teacher = load_teacher(args.teacher)
    config = learner_config(R=args.R, seed=args.seed, duration=args.duration,
                            initial_state=[args.theta1, 0.0, 0.0, 0.0])
    plot, html = _view_targets(args, "imitate")
    meshcat = _open_meshcat(args, html)
    result = imitate(teacher, config=config, meshcat=meshcat, record=bool(html),
                     realtime_rate=1.0 if args.meshcat else 0.0)
    run = result.swingup
    if args.json:
        print(json.dumps(result.summary()))
    else:
        print(f"Imitating {teacher.source} (R = {args.R:g}, θ1 = {args.theta1:.4f} rad): {_outcome(run)}.")
        print(f"Teacher's symbols:    {result.teacher_symbols}")
        print(f"Recognized symbols:   {result.recognized_symbols}")
        print(f"Learner's symbols:    {run.symbols}")
    from .plots import figure_imitation

    _write_views(args, plot, html, meshcat, lambda: figure_imitation(result),
                 "Imitation (left: the teacher)", run.lam.shape[1])
    return 0


def _cmd_sweep(args) -> int:
    from .sweep import PAPER_R_VALUES, SweepConfig, run_sweep, write_sweep

    config = SweepConfig(
        R_values=args.R_values or list(PAPER_R_VALUES), trials=args.trials, workers=args.workers,
        seed=args.seed,
    )
    config.validate()
    for name in ("sweep.csv", "sweep.json", "sweep.png"):
        _check_writable("--out", f"{args.out}/{name}")
    result = run_sweep(config, progress=not args.no_progress)
    paths = write_sweep(result, args.out)
    if args.json:
        from dataclasses import asdict

        print(json.dumps({"cells": [asdict(c) for c in result.cells],
                          "teacher_seed": result.teacher_seed}))
        return 0
    print(f"Teacher: R = {config.teacher_R:g}, seed {result.teacher_seed}, symbols {result.teacher_symbols}")
    print(f"{'R':>8} {'imitation':>9} {'success':>9} {'95% CI':>13} {'mean t':>7} {'stays':>6} "
          f"{'peak u':>7} {'failed':>6}")
    for c in result.cells:
        mean = f"{c.mean_time:7.2f}" if c.mean_time is not None else "      -"
        peak = f"{c.peak_torque_median:7.0f}" if c.peak_torque_median is not None else "      -"
        print(f"{c.R:8g} {str(c.imitation):>9} {c.successes:4d}/{c.trials:<4d} "
              f"[{c.ci_low:4.2f}, {c.ci_high:4.2f}] {mean} {c.stays_rate:6.2f} {peak} {c.failures:6d}")
    print(f"{len(result.trials)} trials in {result.elapsed:.1f} s; wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _cmd_learn(args) -> int:
    from .learn_experiment import LearnConfig, run_learning

    config = LearnConfig(plant=args.plant, episodes=args.episodes, perturb=args.perturb, seed=args.seed,
                         duration=args.duration,
                         torque_limit=None if args.no_torque_limit else args.torque_limit)
    config.validate()

    def show(e):
        errors = ", ".join(f"{v:.3f}" for v in e.model_error)
        outcome = (f"goal at {e.time_to_goal:.2f} s, {'stays' if e.stays else 'does not stay'}"
                   if e.success else (e.error or "goal not reached"))
        print(f"episode {e.episode:2d}: model error [{errors}]; {outcome}",
              file=sys.stderr if args.json else sys.stdout, flush=True)

    result = run_learning(config, progress=show)
    if args.json:
        print(json.dumps(result.summary()))
    else:
        start = ", ".join(f"{v:.3f}" for v in result.initial_model_error)
        stayed = sum(e.stays for e in result.episodes)
        print(f"Started from model error [{start}]; {stayed} of {len(result.episodes)} episodes "
              "swung up and stayed.")
    return 0


def _cmd_diagrams(args) -> int:
    from .diagrams import write_diagrams

    _check_writable("--out", f"{args.out}/swingup.dot")
    for path in write_diagrams(args.out):
        print(f"Wrote {path}")
    return 0


def _cmd_modules(args) -> int:
    from .acrobot import acrobot_modules

    modules = acrobot_modules(args.R)
    if args.json:
        print(json.dumps({"modules": [m.to_dict() for m in modules]}))
        return 0
    for m in modules:
        print(f"module {m.index}: x = {m.x.round(4).tolist()}, flipped joints {list(m.flipped_joints)}, "
              f"K = {m.K[0].round(3).tolist()}")
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``mosaic-drake``; returns the exit status."""
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        commands = {"swingup": _cmd_swingup, "modules": _cmd_modules, "observe": _cmd_observe,
                    "imitate": _cmd_imitate, "sweep": _cmd_sweep, "diagrams": _cmd_diagrams,
                    "learn": _cmd_learn}
        return commands[args.command](args)
    except _UsageError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except MosaicError as exc:
        print(f"mosaic-drake: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a disk that filled up while writing
        print(f"mosaic-drake: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
