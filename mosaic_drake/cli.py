"""The ``mosaic-drake`` command line: a thin layer over the experiment functions.

Every misuse (bad flags, bad files, output paths that cannot be written, an output folder another run
holds, a cluster that is not one) exits with status 2 and one line on stderr; no traceback. A sweep or
study whose work was partly lost (a worker killed, the scheduler gone) exits with status 1 and one
line saying how many trials (readings) were not run; what ran is kept, and rerunning the same command
runs only the missing ones. Ctrl-C (SIGTERM) exits with status 130 (143) and one line, from the first
moment of start-up on; further signals while it stops are ignored.

Cluster options: ``--scheduler`` must answer as a Dask scheduler within ``MOSAIC_DRAKE_CLUSTER_TIMEOUT``
seconds (default 30), and have a worker within as long again; lost work is tried again up to
``MOSAIC_DRAKE_RETRIES`` times (default 2).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import MISSING, asdict, fields, replace
from fractions import Fraction
from pathlib import Path
from typing import Optional, Sequence

from pydrake.geometry import Meshcat, MeshcatParams

from .core.errors import IncompleteRunError, MosaicError, check_int
from .experiments.pool import check_scheduler_address, max_workers
from .experiments.config import ObserveConfig, SweepConfig, SwingUpConfig, load_config_and_keys
from .experiments.diagrams import write_diagrams
from .experiments.imitate import imitate
from .experiments.learn import LearnConfig, run_learning
from .experiments.observe import observe
from .experiments.priors import PRIORS
from .experiments.study import StudySettings, figure_study, grid, report_markdown, run_study
from .experiments.sweep import TrialsFile, run_sweep, sweep_key, write_sweep
from .storage.files import LOCK_NAME, atomic_write, check_outputs, output_lock
from .experiments.swingup import SwingUpRunner
from .storage.teacher import Teacher, load_teacher, save_teacher, save_teacher_csv
from .plants import PLANTS, PlantSpec, plant_choices, plant_spec
from .viz.meshcat import legend_html, legend_text, write_recording
from .viz.recording import HtmlRecording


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


def _plant_name(text: str) -> str:
    """A --plant value: a shipped plant's name or MODULE:NAME, resolved now so a bad one is refused
    before anything runs; the string itself is what the configs keep (workers resolve it again)."""
    try:
        plant_spec(text)
    except MosaicError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _plant_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", type=_plant_name, default=None, metavar="PLANT",
                   help=f"the plant: {plant_choices()}, e.g. mypkg.furuta:PLANT; default acrobot (the "
                        "paper's) or the --config file's")


def _config_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--config", metavar="FILE.yaml", default=None,
                   help=f"a YAML scenario with the {what}'s own field names; flags given override it")


def _float_vector(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def _default(schema, name: str):
    """Field ``name``'s default in the dataclass ``schema`` (what a config made without it holds)."""
    for f in fields(schema):
        if f.name == name:
            if f.default is not MISSING:
                return f.default
            if f.default_factory is not MISSING:
                return f.default_factory()
    raise KeyError(name)


def _angle(value: float) -> str:
    """An angle as help text: a simple fraction of π when it is one (π/12, 2π/3), else the number."""
    if value == 0:
        return "0"
    ratio = Fraction(value / math.pi).limit_denominator(48)
    if abs(float(ratio) * math.pi - value) < 1e-12:
        num, den = ratio.numerator, ratio.denominator
        text = ("−" if num < 0 else "") + ("" if abs(num) == 1 else str(abs(num))) + "π"
        return text if den == 1 else f"{text}/{den}"
    return repr(float(value))


def _start_help(learner: bool) -> str:
    """Each shipped plant's start (the learner's for ``imitate``), by its first joint angle."""
    parts = []
    for name, spec in PLANTS.items():
        x0 = spec.learner_initial_state if learner else spec.default_initial_state
        a = spec.angle_indices[0]
        parts.append(f"{name}: {spec.state_symbols[a]} = {_angle(x0[a])}")
    return "; ".join(parts)


def _add_swingup_options(p: argparse.ArgumentParser, learner: bool = False) -> None:
    """The swing-up's flags; their defaults are read from :class:`SwingUpConfig` and the plants, so the
    help says what a run without the flag does (``learner``: the imitating learner's start)."""
    _plant_option(p)
    _config_option(p, "SwingUpConfig")
    whose = "the learner's start (the plant's imitation start)" if learner else "the plant's start"
    p.add_argument("--R", type=_finite_float, default=None,
                   help="torque cost R (> 0); default the plant's: " + ", ".join(
                       f"{spec.default_R:g} ({name})" for name, spec in PLANTS.items()))
    p.add_argument("--theta1", type=_finite_float, default=None,
                   help=f"initial angle of the plant's first joint [rad]; default {whose} "
                        f"({_start_help(learner)})")
    acrobot = PLANTS["acrobot"]
    theta2 = (acrobot.learner_initial_state if learner else acrobot.default_initial_state)[1]
    p.add_argument("--theta2", type=_finite_float, default=None,
                   help=f"initial θ2 [rad] (acrobot only); default {whose} (θ2 = {_angle(theta2)})")
    p.add_argument("--initial-state", type=_float_vector, default=None, metavar="X1,X2,...",
                   help=f"the whole initial state in the plant's order; default {whose}")
    p.add_argument("--duration", type=_finite_float, default=None,
                   help=f"simulated time [s]; default {_default(SwingUpConfig, 'duration'):g}")
    p.add_argument("--seed", type=int, default=None,
                   help=f"torque-noise seed; default {_default(SwingUpConfig, 'seed')}")
    p.add_argument("--no-noise", action="store_true", help="turn the torque noise N(0, dt) off")
    limit = _default(SwingUpConfig, "torque_limit")
    p.add_argument("--torque-limit", type=_finite_float, default=None,
                   help="clip |u| to this (the plant's unit: N·m, N for the cart-pole); default "
                        + ("none (the paper's)" if limit is None else f"{limit:g}"))
    p.add_argument("--sigma", type=_finite_float, default=None,
                   help=f"responsibility width σ; default {_default(SwingUpConfig, 'sigma'):g}")
    epsilon = _default(SwingUpConfig, "epsilon")
    p.add_argument("--epsilon", type=_finite_float, default=None,
                   help=f"brief-average time constant ε [s]; default {epsilon:g}" + (" (off)" if epsilon == 0 else ""))
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


def _add_view_options(p: argparse.ArgumentParser, name: str) -> None:
    p.add_argument("--plot", metavar="FILE.png", help="write the run's figure (Fig. 6/7 panel, tip, torque)")
    p.add_argument("--html", metavar="FILE.html", help="write a standalone Meshcat recording of the run")
    p.add_argument("--out", metavar="DIR", default=None,
                   help=f"write {name}.png and {name}.html into DIR (default without --json: mosaic-output)")
    p.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat (prints the URL)")
    p.add_argument("--wait", action="store_true", help="with --meshcat: wait for a browser to connect")
    p.add_argument("--meshcat-host", default=None,
                   help="with --meshcat: the interface its server binds to; default localhost (use 0.0.0.0 "
                        "or * to serve other machines)")


def _explicit(flag: str, value):
    """An explicitly given path flag: refused when empty (writing nothing and saying nothing)."""
    if value is not None and not str(value).strip():
        raise _UsageError(f"mosaic-drake: {flag} must name a file or folder, got an empty path.")
    return value


def _view_targets(args, name: str):
    """(plot path, html path): explicit flags win; else --out DIR, or ./mosaic-output without --json."""
    if args.wait and not args.meshcat:
        raise _UsageError("mosaic-drake: --wait waits for a browser on the live view; give --meshcat too.")
    if args.meshcat_host is not None and not args.meshcat:
        raise _UsageError("mosaic-drake: --meshcat-host chooses where the live view serves; give --meshcat "
                          "too (a recording opens no port).")
    out = _explicit("--out", args.out)
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise _UsageError(f"mosaic-drake: --out {out} is a file; give a folder (it is created if new).")
    out = out if out is not None else (None if args.json else "mosaic-output")
    plot = _explicit("--plot", args.plot) or (f"{out}/{name}.png" if out else None)
    html = _explicit("--html", args.html) or (f"{out}/{name}.html" if out else None)
    return plot, html


def _check_outputs(outputs: dict, inputs: dict) -> None:
    """Every output writable, none on an input or another output, before anything runs."""
    check_outputs({flag: path for flag, path in outputs.items() if path is not None},
                  {flag: path for flag, path in inputs.items() if path is not None})


def _open_meshcat(args, spec: PlantSpec):
    """A live Meshcat when ``--meshcat`` asks for one, else None: nothing else opens a port (a
    recording is an :class:`HtmlRecording`). It binds to ``--meshcat-host``, localhost by default."""
    if not args.meshcat:
        return None
    try:
        meshcat = Meshcat(MeshcatParams(host=args.meshcat_host or "localhost"))
    except RuntimeError as exc:
        raise _UsageError(f"mosaic-drake: --meshcat-host {args.meshcat_host}: {exc}") from None
    out = sys.stderr if args.json else sys.stdout
    print(f"Meshcat: {meshcat.web_url()}", file=out, flush=True)
    print(legend_text(spec.num_modules, spec.module_names, spec.name), file=out, flush=True)
    if args.wait:
        print("Waiting for a browser to connect ...", file=sys.stderr, flush=True)
        while meshcat.GetNumActiveConnections() == 0:
            time.sleep(0.2)
    return meshcat


def _plots():
    """The figures' module, imported when a figure is drawn: Matplotlib is most of the start-up time of
    a command that draws none."""
    from .viz import plots

    return plots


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


#: The priors for ``--help``, one per file in :mod:`mosaic_drake.experiments.priors`.
_PRIOR_HELP = "; ".join(f"{name}: {spec.help}" for name, spec in PRIORS.items()) + "; default time"


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mosaic-drake", description="MOSAIC on Drake: swing the acrobot up.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    swing = sub.add_parser("swingup", help="one swing-up trial (the paper's Fig. 5 run by default)")
    _add_swingup_options(swing)
    swing.add_argument("--save", metavar="FILE.npz", help="save the run as a teacher file")
    _add_view_options(swing, "swingup")

    obs = sub.add_parser("observe", help="recognize a teacher's movement with one's own modules")
    obs.add_argument("teacher", metavar="FILE",
                     help="a teacher file: .npz (t, x, optional u, lam) or .csv (t and the plant's state names)")
    _plant_option(obs)
    _config_option(obs, "ObserveConfig")
    obs.add_argument("--R", type=_finite_float, default=None,
                     help="the observer's torque cost R; default the plant's: " + ", ".join(
                         f"{spec.default_R:g} ({name})" for name, spec in PLANTS.items()))
    obs.add_argument("--sigma", type=_finite_float, default=None,
                     help=f"σ_obs; default {_default(ObserveConfig, 'sigma'):g}")
    obs.add_argument("--epsilon", type=_finite_float, default=None,
                     help=f"ε [s]; default {_default(ObserveConfig, 'epsilon'):g}")
    obs.add_argument("--json", action="store_true", help="print JSON")
    obs.add_argument("--plot", metavar="FILE.png", help="write the observation's figure")

    lrn = sub.add_parser("learn", help="learn the modules from wrong ones over swing-up episodes")
    _plant_option(lrn)
    _config_option(lrn, "LearnConfig")
    lrn.add_argument("--episodes", type=int, default=None,
                     help=f"swing-up episodes; default {_default(LearnConfig, 'episodes')}")
    lrn.add_argument("--perturb", type=_finite_float, default=None,
                     help=f"relative error of each starting coefficient; default {_default(LearnConfig, 'perturb'):g}")
    lrn.add_argument("--seed", type=int, default=None,
                     help=f"perturbation seed; episode e uses noise seed SEED + e; default {_default(LearnConfig, 'seed')}")
    lrn.add_argument("--duration", type=_finite_float, default=None,
                     help=f"seconds per episode; default {_default(LearnConfig, 'duration'):g}")
    lrn.add_argument("--torque-limit", type=_finite_float, default=None,
                     help=f"|u| limit (N·m; N for the cart-pole) during the episodes; default "
                          f"{_default(LearnConfig, 'torque_limit'):g}")
    lrn.add_argument("--no-torque-limit", action="store_true", help="no torque limit, as in the paper")
    lrn.add_argument("--json", action="store_true",
                     help='print {"config": ..., "initial_model_error": [...], "episodes": [...]} as JSON')

    dia = sub.add_parser("diagrams", help="redraw the package's diagram pictures (needs Graphviz)")
    dia.add_argument("--out", default="diagrams", help="where NAME.dot and NAME.svg go; default diagrams/")

    imi = sub.add_parser("imitate", help="swing up with a teacher's recognized λ as the prior")
    imi.add_argument("--teacher", metavar="FILE", required=True,
                     help="a teacher file: .npz (t, x, optional u, lam) or .csv (t and the plant's state names)")
    imi.add_argument("--prior", choices=list(PRIORS), default="time", help=_PRIOR_HELP)
    _add_swingup_options(imi, learner=True)
    _add_view_options(imi, "imitate")

    sw = sub.add_parser("sweep", help="the Fig. 8 sweep over R, with and without imitation")
    _plant_option(sw)
    _config_option(sw, "SweepConfig")
    sw.add_argument("--R-values", type=_float_list, default=None,
                    help="comma-separated R values; default the paper's seven")
    sw.add_argument("--trials", type=int, default=None,
                    help=f"noisy trials per cell; default {_default(SweepConfig, 'trials')}")
    sw.add_argument("--workers", type=int, default=None,
                    help=f"worker processes; default {_default(SweepConfig, 'workers')} = all cores")
    sw.add_argument("--seed", type=int, default=None,
                    help=f"trial j uses seed SEED + j; default {_default(SweepConfig, 'seed')}")
    sw.add_argument("--engine", choices=["batched", "per-trial"], default=None,
                    help="batched: each batch of trials is one Drake system (default); per-trial: one "
                         "diagram per trial, the reference")
    sw.add_argument("--prior", choices=list(PRIORS), default=None,
                    help="how imitation feeds the observation back; default time (the paper's)")
    sw.add_argument("--batch-size", type=int, default=None,
                    help="the most trials per batch; default 0 = split evenly over the workers (≤ 1000)")
    sw.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run the batches on a dask.distributed cluster (e.g. tcp://host:8786), refused "
                         "unless it answers as a scheduler and has a worker within MOSAIC_DRAKE_CLUSTER_TIMEOUT "
                         "seconds (30) each; default local worker processes")
    sw.add_argument("--out", default="mosaic-output/sweep",
                    help="where sweep.csv/json/png and trials.csv go; default mosaic-output/sweep")
    sw.add_argument("--json", action="store_true", help="print {\"cells\": [...]} as JSON")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    st = sub.add_parser("study", help="the paper's claims scored under readings of its unstated parameters")
    st.add_argument("--grid", choices=["quick", "full"], default="quick",
                    help="quick: the literal reading and one change at a time (11 readings); full: every "
                         "combination (720); default quick")
    st.add_argument("--trials", type=int, default=None,
                    help="trials per cell; default 50 (quick) or 200 (full)")
    st.add_argument("--seed", type=int, default=0, help="trial j uses seed SEED + j; default 0")
    st.add_argument("--duration", type=float, default=None,
                    help=f"each trial's and teacher's run [s]; default {StudySettings.duration:g} (the paper's)")
    st.add_argument("--prior", choices=list(PRIORS), default="time",
                    help="how imitation feeds the observation back; default time (the paper's)")
    st.add_argument("--plant", type=_plant_name, default=None, metavar="PLANT",
                    help=f"the plant whose registered claims are scored: {plant_choices()} or MODULE:NAME "
                         "(its module registers its claims); default acrobot (the paper's claims)")
    st.add_argument("--workers", type=int, default=None, help="worker processes; default 0 = all cores")
    st.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run the readings on a dask.distributed cluster (as sweep's --scheduler); default "
                         "local processes")
    st.add_argument("--out", default="mosaic-output/study",
                    help="where study.json, report.md, study.png and readings/ go; default mosaic-output/study")
    st.add_argument("--json", action="store_true", help='print {"readings": [...], "best": {...}} as JSON')
    st.add_argument("--no-progress", action="store_true", help="no progress lines")
    st.add_argument("--search", type=int, default=None, metavar="N",
                    help="instead of a grid, search N readings with Optuna (TPE; resumes from --out's "
                         "search.db), then re-run the best at --confirm-trials; needs mosaic_drake[search]; default none (the --grid)")
    st.add_argument("--confirm-trials", type=int, default=200,
                    help="trials per cell of the best readings' re-run after --search; default 200")
    st.add_argument("--top", type=int, default=3, help="how many of the best readings --search re-runs; default 3")
    modules = sub.add_parser("modules", help="a plant's modules (x_i, A, B, Q, K)")
    _plant_option(modules)
    modules.add_argument("--R", type=_finite_float, default=None,
                         help="torque cost R (> 0); default the plant's: " + ", ".join(
                             f"{spec.default_R:g} ({name})" for name, spec in PLANTS.items()))
    modules.add_argument("--json", action="store_true", help="print JSON")
    return parser


def _file_fields(schema, args) -> dict:
    """The fields ``--config FILE`` gives (typed by ``yaml_load_typed``), or {} without one."""
    if not getattr(args, "config", None):
        return {}
    loaded, keys = load_config_and_keys(schema, filename=args.config)  # one read of the file
    return {k: getattr(loaded, k) for k in keys}


def _config(schema, args, overrides: dict, given: Optional[dict] = None):
    """``schema`` from ``--config FILE`` (when given) with the flags that were given laid over it."""
    fields = dict(_file_fields(schema, args) if given is None else given)
    fields.update({k: v for k, v in overrides.items() if v is not None})
    return schema(**fields)


def _initial_state(args, spec: PlantSpec, base) -> Optional[list]:
    """--initial-state, or --theta1/--theta2 laid over ``base`` (the file's start or the plant's
    default); None when no flag gives one."""
    if args.initial_state is not None:
        if args.theta1 is not None or args.theta2 is not None:
            raise _UsageError("mosaic-drake: give --initial-state or --theta1/--theta2, not both.")
        return args.initial_state
    if args.theta2 is not None and len(spec.angle_indices) < 2:
        raise _UsageError(f"mosaic-drake: --theta2 is the acrobot's; the {spec.name} has one joint angle.")
    if args.theta1 is None and args.theta2 is None:
        return None
    x0 = list(base)
    for value, index in zip((args.theta1, args.theta2), spec.angle_indices):
        if value is not None:
            x0[index] = value
    return x0


def _swingup_config(args, learner: bool = False) -> SwingUpConfig:
    """The swing-up (``learner``: the imitating learner's) config from --config and the flags."""
    given = _file_fields(SwingUpConfig, args)
    spec = plant_spec(args.plant or given.get("plant", "acrobot"))
    if given.get("initial_state") is not None:
        start = given["initial_state"]
    else:
        start = spec.learner_initial_state if learner else spec.default_initial_state
        if learner:
            given["initial_state"] = start
    return _config(SwingUpConfig, args, dict(
        plant=args.plant, R=args.R, sigma=args.sigma, epsilon=args.epsilon, duration=args.duration,
        initial_state=_initial_state(args, spec, start), noise=False if args.no_noise else None,
        seed=args.seed, torque_limit=args.torque_limit), given)


def _cmd_swingup(args) -> int:
    config = _swingup_config(args)
    save = _explicit("--save", args.save)
    if save is not None and Path(save).suffix.lower() not in (".npz", ".csv"):
        raise _UsageError(f"mosaic-drake: --save {save}: a teacher file ends in .npz or .csv.")
    plot, html = _view_targets(args, "swingup")
    if not config.plant_spec().drawn:
        if args.meshcat or args.html:
            raise _UsageError(f"mosaic-drake swingup: --meshcat and --html cannot draw the {config.plant}.")
        html = None
    _check_outputs({"--save": save, "--plot": plot, "--html": html}, {"--config": args.config})
    meshcat = _open_meshcat(args, config.plant_spec())
    recording = HtmlRecording() if html else None
    runner = SwingUpRunner(config, meshcat=meshcat, recording=recording)
    result = runner.run(realtime_rate=1.0 if args.meshcat else 0.0)
    _warn(result)
    if args.json:
        print(json.dumps(result.summary()))
    else:
        spec = config.plant_spec()
        print(f"Swing-up of the {config.plant} (R = {config.R:g}, x0 = "
              f"{_state_text(result.config.initial_state)}, seed {config.seed}): {_outcome(result)}.")
        print(f"Symbol sequence: {result.symbols}")
        print(f"Peak {spec.input_name}: {result.peak_torque:.1f} {spec.input_unit}")
    if args.save:
        teacher = Teacher.from_result(result)
        written = (save_teacher_csv(save, teacher, config.plant) if save.lower().endswith(".csv")
                   else save_teacher(save, teacher))
        _say(args, f"Saved the run as a teacher: {written}")
    _write_views(args, plot, html, recording, lambda: _plots().figure_swingup(result), "MOSAIC swing-up",
                 config.plant_spec())
    return 0


def _state_text(x0) -> str:
    """A start as a list of Python floats at full precision: pasted back into --initial-state (as
    X1,X2,...) or a config, it gives the same run."""
    return "[" + ", ".join(repr(float(v)) for v in x0) + "]"


def _outcome(run) -> str:
    """Both times of a swing-up in words: "first reached the goal at t = 2.62 s, settled there from
    t = 10.75 s; stays up" and the like."""
    if not run.success:
        goal = "never reached the goal"
    elif run.settle_time is None:
        goal = f"first reached the goal at t = {run.time_to_goal:.2f} s, but was outside it at the end"
    elif run.settle_time == run.time_to_goal:
        goal = f"reached the goal at t = {run.time_to_goal:.2f} s and never left it"
    else:
        goal = (f"first reached the goal at t = {run.time_to_goal:.2f} s, settled there from "
                f"t = {run.settle_time:.2f} s")
    return f"{goal}; {'stays up' if run.stays else 'does not stay up'}"


def _warn(run) -> None:
    """A line on stderr per thing the plant declares physically absurd about the run."""
    for warning in run.warnings:
        print(f"mosaic-drake: warning: {warning}; the numbers are not physically meaningful.",
              file=sys.stderr, flush=True)


def _write_views(args, plot, html, recording, make_figure, title, spec: PlantSpec) -> None:
    if plot:
        _say(args, f"Wrote the plot: {_plots().save_figure(make_figure(), plot)}")
    if html:
        legend = legend_html(spec.num_modules, title, spec.module_names)
        _say(args, f"Wrote the Meshcat recording: {write_recording(recording, html, legend=legend)}")


def _cmd_observe(args) -> int:
    config = _config(ObserveConfig, args, dict(plant=args.plant, R=args.R, sigma=args.sigma,
                                               epsilon=args.epsilon))
    teacher = load_teacher(args.teacher, plant=config.plant)
    _check_outputs({"--plot": _explicit("--plot", args.plot)}, {"FILE": args.teacher, "--config": args.config})
    observation = observe(teacher, config=config)
    if args.plot:
        plots = _plots()
        _say(args, f"Wrote the plot: {plots.save_figure(plots.figure_observation(teacher, observation), args.plot)}")
    if args.json:
        print(json.dumps(observation.summary()))
        return 0
    print(f"Observed {teacher.source} ({observation.duration:.2f} s) with the {config.plant}'s "
          f"R = {config.R:g} modules.")
    print(f"Recognized symbol sequence: {observation.symbols}")
    if observation.agreement is not None:
        print(f"Agreement with the teacher's own λ: {100 * observation.agreement:.1f} % of ticks")
    return 0


def _cmd_imitate(args) -> int:
    config = _swingup_config(args, learner=True)
    teacher = load_teacher(args.teacher, plant=config.plant)
    plot, html = _view_targets(args, "imitate")
    if not config.plant_spec().drawn:
        if args.meshcat or args.html:
            raise _UsageError(f"mosaic-drake imitate: --meshcat and --html cannot draw the {config.plant}.")
        html = None
    _check_outputs({"--plot": plot, "--html": html}, {"--teacher": args.teacher, "--config": args.config})
    meshcat = _open_meshcat(args, config.plant_spec())
    recording = HtmlRecording() if html else None
    result = imitate(teacher, config=config, prior=args.prior, meshcat=meshcat, recording=recording,
                     realtime_rate=1.0 if args.meshcat else 0.0)
    run = result.swingup
    _warn(run)
    if args.json:
        print(json.dumps(result.summary()))
    else:
        print(f"Imitating {teacher.source} (R = {config.R:g}, x0 = "
              f"{_state_text(run.config.initial_state)}): {_outcome(run)}.")
        print(f"Teacher's symbols:    {result.teacher_symbols}")
        print(f"Recognized symbols:   {result.recognized_symbols}")
        print(f"Learner's symbols:    {run.symbols}")
    _write_views(args, plot, html, recording, lambda: _plots().figure_imitation(result),
                 "Imitation (left: the teacher)", config.plant_spec())
    return 0


def _check_scheduler(args, command: str) -> None:
    """--scheduler's form, and that dask.distributed is there, before any work."""
    if args.scheduler is None:
        return
    check_scheduler_address(args.scheduler, "--scheduler")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise _UsageError(f"mosaic-drake {command}: --scheduler needs dask.distributed: "
                          "pip install -e '.[distributed]'") from None
    import logging

    # The client logs a lost scheduler with a traceback; the command says what was lost in one line.
    names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
    for logger in map(logging.getLogger, names):
        _RESTORE.append(lambda logger=logger, level=logger.level: logger.setLevel(level))
        logger.setLevel(logging.CRITICAL)


def _incomplete(exc: IncompleteRunError, kept, done: int) -> int:
    print(f"mosaic-drake: error: {exc}; the {done} that ran are kept in {kept}: rerun the same command "
          f"to run the {exc.missing} missing.", file=sys.stderr)
    return 1


def _cmd_sweep(args) -> int:
    config = _config(SweepConfig, args, dict(
        plant=args.plant, R_values=args.R_values, trials=args.trials, workers=args.workers, seed=args.seed,
        engine=args.engine, batch_size=args.batch_size, prior=args.prior))
    _explicit("--out", args.out)
    _check_outputs({f"--out ({name})": f"{args.out}/{name}" for name in
                    ("sweep.csv", "sweep.json", "sweep.png", "trials.csv", "trials.csv.partial",
                     "trials.csv.partial.json", LOCK_NAME)},
                   {"--config": args.config})
    _check_scheduler(args, "sweep")
    total = config.trials * len(config.R_values) * 2
    with output_lock(args.out, "--out"):  # held until the results are written
        try:
            with TrialsFile(f"{args.out}/trials.csv", key=sweep_key(config), name="--out") as rows:
                if rows.done:
                    print(f"sweep: {len(rows.done)} of {total} trials already ran ({rows.partial}); running "
                          f"the {total - len(rows.done)} missing", file=sys.stderr, flush=True)
                # Counted from the file's own count when a stop is reported (a signal may come at any point).
                _INTERRUPT.update(done=lambda: len(rows.done) + rows.written, total=total, what="trials",
                                  kept=rows.partial)

                def stream(outcomes):
                    rows.write(outcomes)

                result = run_sweep(config, progress=not args.no_progress, scheduler=args.scheduler,
                                   on_trials=stream, done=rows.done)
        except IncompleteRunError as exc:  # the rows that ran stay in the partial file
            return _incomplete(exc, rows.partial, exc.total - exc.missing)
        paths = write_sweep(result, args.out)
    paths["trials"] = rows.path
    for warning in result.warnings:
        print(f"mosaic-drake: warning: {warning}; those numbers are not physically meaningful.",
              file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({"cells": [asdict(c) for c in result.cells],
                          "teacher_seed": result.teacher_seed, "config": config.to_dict(),
                          "warnings": result.warnings}))
        return 0
    unit = config.plant_spec().input_unit
    print(f"Teacher: R = {config.teacher().R:g}, seed {result.teacher_seed}, symbols {result.teacher_symbols}")
    print("first: mean time of the successes' first entry into the goal region (Fig. 8(b)); settled: mean "
          "time from which the trials that settled stayed inside to the end [s]")
    print(f"{'R':>8} {'imitation':>9} {'success':>9} {'95% CI':>13} {'first':>7} {'settled':>7} {'stay %':>6} "
          f"{'peak u':>7} {'failed':>6}   (peak u: median, {unit})")
    for c in result.cells:
        mean = f"{c.mean_time:7.2f}" if c.mean_time is not None else "      -"
        settled = f"{c.mean_settle_time:7.2f}" if c.mean_settle_time is not None else "      -"
        peak = f"{c.peak_torque_median:7.0f}" if c.peak_torque_median is not None else "      -"
        print(f"{c.R:8g} {str(c.imitation):>9} {c.successes:4d}/{c.trials:<4d} "
              f"[{c.ci_low:4.2f}, {c.ci_high:4.2f}] {mean} {settled} {100 * c.stays_rate:6.0f} {peak} "
              f"{c.failures:6d}")
    print(f"{len(result.trials)} trials in {result.elapsed:.1f} s; wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _cmd_learn(args) -> int:
    if args.no_torque_limit and args.torque_limit is not None:
        raise _UsageError("mosaic-drake learn: give --torque-limit or --no-torque-limit, not both.")
    config = _config(LearnConfig, args, dict(
        plant=args.plant, episodes=args.episodes, perturb=args.perturb, seed=args.seed,
        duration=args.duration, torque_limit=args.torque_limit))
    if args.no_torque_limit:
        config = replace(config, torque_limit=None)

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
    _explicit("--out", args.out)
    _check_outputs({f"--out ({name}.{ext})": f"{args.out}/{name}.{ext}" for name in ("swingup", "observer",
                    "imitation") for ext in ("dot", "svg")}, {})
    for path in write_diagrams(args.out):
        print(f"Wrote {path}")
    return 0


def _cmd_modules(args) -> int:
    spec = plant_spec(args.plant or "acrobot")
    modules = spec.modules(spec.default_R if args.R is None else args.R)
    if args.json:
        print(json.dumps({"modules": [m.to_dict() for m in modules]}))
        return 0
    for m in modules:
        print(f"module {m.index}: x = {m.x.round(4).tolist()}, flipped joints {list(m.flipped_joints)}, "
              f"K = {m.K[0].round(3).tolist()}")
    return 0


#: What a long command has done so far, for the one line an interruption prints.
_INTERRUPT: dict = {}


#: Things to put back when ``main`` returns (e.g. a logger's level).
_RESTORE: list = []
#: The status of the signal that stopped the command (130: SIGINT, 143: SIGTERM), once one has.
_FIRED: list = []


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread like KeyboardInterrupt for Ctrl-C."""


def _on_signal(signum, frame):
    """The first Ctrl-C or SIGTERM stops the command; any after it, while it stops, is ignored. It is
    recorded, so whatever exception surfaces after it (one raised inside a library's own conversion
    code, say) ends the command as interrupted, with its status and one line."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    _FIRED.append(130 if signum == signal.SIGINT else 143)
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise _Terminated()


def _interrupted(status: int) -> int:
    note = ""
    if _INTERRUPT:
        done = _INTERRUPT["done"]() if callable(_INTERRUPT["done"]) else _INTERRUPT["done"]
        note = f"; {done} of {_INTERRUPT['total']} {_INTERRUPT['what']} done"
        if done and Path(_INTERRUPT["kept"]).exists():
            note += f", results kept in {_INTERRUPT['kept']}"
    print(f"mosaic-drake: interrupted{note}", file=sys.stderr)
    return status


def _cmd_search(args, settings: StudySettings, out: Path) -> int:
    from .experiments.mechanisms import figure_paths, write_mechanism_figures
    from .experiments.paper_claims import PLANT
    from .experiments.search import STORAGE_NAME, run_search, search_report

    _check_outputs({f"--out ({name})": str(out / name) for name in ("search.json", "report.md", STORAGE_NAME,
                                                                   "readings/x.json", LOCK_NAME)}, {})
    if settings.plant == PLANT:  # the top readings' figures: new paths, or figures of a search (rewritten)
        figure_paths(out, args.top, "--out")
    _INTERRUPT.update(done=0, total=args.search, what="readings", kept=out / STORAGE_NAME)

    def progress(done, total):
        _INTERRUPT["done"] = done
        if not args.no_progress:
            print(f"reading {done} of {total} searched", file=sys.stderr, flush=True)

    with output_lock(out, "--out"):
        try:
            search = run_search(args.search, settings, out, top=args.top, confirm_trials=args.confirm_trials,
                                workers=args.workers or 0, scheduler=args.scheduler, progress=progress,
                                notice=lambda text: print(f"mosaic-drake: {text}", file=sys.stderr, flush=True))
        except IncompleteRunError as exc:
            return _incomplete(exc, out / "readings", exc.total - exc.missing)
        atomic_write(out / "search.json", json.dumps(search, indent=1))
        figures = write_mechanism_figures(search, out)
        atomic_write(out / "report.md", search_report(search, figures=figures))
    if args.json:
        print(json.dumps({"top": search["top"]}))
        return 0
    best = search["top"][0]
    print(f"{search['searched']} readings searched; the best, {best['params']}, reproduces {best['score']} "
          f"claims at {args.confirm_trials} trials per cell.")
    print(f"Wrote {', '.join(str(path) for path in [out / 'search.json', out / 'report.md', *figures])}")
    return 0


def _cmd_study(args) -> int:
    readings = grid(args.grid)
    trials = args.trials if args.trials is not None else (50 if args.grid == "quick" else 200)
    settings = StudySettings(trials=trials, seed=args.seed, prior=args.prior,
                             **({"plant": args.plant} if args.plant else {}),
                             **({"duration": args.duration} if args.duration is not None else {}))
    out = Path(_explicit("--out", args.out))
    if args.search is not None:
        check_int("--search", args.search, minimum=1, maximum=100_000)
        check_int("--top", args.top, minimum=1, maximum=100)
        check_int("--confirm-trials", args.confirm_trials, minimum=1, maximum=100_000)
        if args.workers is not None:
            check_int("--workers", args.workers, minimum=0, maximum=max_workers())
        _check_scheduler(args, "study")
        return _cmd_search(args, settings, out)
    _check_outputs({f"--out ({name})": str(out / name) for name in ("study.json", "report.md", "study.png",
                                                                   "readings/x.json", LOCK_NAME)}, {})
    if args.workers is not None:
        check_int("--workers", args.workers, minimum=0, maximum=max_workers())
    _check_scheduler(args, "study")
    _INTERRUPT.update(done=0, total=len(readings), what="readings", kept=out / "readings")

    def progress(done, total):
        _INTERRUPT["done"] = done
        if not args.no_progress:
            print(f"reading {done} of {total} done", file=sys.stderr, flush=True)

    with output_lock(out, "--out"):  # held until the results are written
        try:
            study = run_study(readings, settings, out, workers=args.workers or 0, scheduler=args.scheduler,
                              progress=progress,
                              notice=lambda text: print(f"mosaic-drake: {text}", file=sys.stderr, flush=True))
        except IncompleteRunError as exc:
            return _incomplete(exc, out / "readings", exc.total - exc.missing)
        atomic_write(out / "study.json", json.dumps(study, indent=1))
        atomic_write(out / "report.md", report_markdown(study))
        _plots().save_figure(figure_study(study), out / "study.png")
    if args.json:
        print(json.dumps({"readings": study["readings"], "best": study["best"]}))
        return 0
    best = study["best"]
    print(f"{len(readings)} readings, {trials} trials per cell; best reading {best['params']} "
          f"scores {best['score']} of {sum(c.get('scored', True) for c in best['claims'])}.")
    print(f"Wrote {out / 'study.json'}, {out / 'report.md'}, {out / 'study.png'}")
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``mosaic-drake``; returns the exit status.

    Ctrl-C and SIGTERM are handled from its first line (and, in the command's own process, from the
    first import: see :mod:`mosaic_drake.core.errors`); a signal the process was started ignoring stays
    ignored. Called with ``argv`` (from Python), it puts the previous handlers back when it returns;
    called without (the command itself, whose process then exits), it leaves both signals ignored, so
    a late signal cannot interrupt the exit.
    """
    in_main_thread = threading.current_thread() is threading.main_thread()  # where signals can be set
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)} if in_main_thread else {}
    try:
        for sig, handler in handlers.items():
            if handler != signal.SIG_IGN:
                signal.signal(sig, _on_signal)
        return _main(argv)
    except KeyboardInterrupt:  # before _main's own handling began
        return _interrupted(130)
    except _Terminated:
        return _interrupted(143)
    finally:
        while _RESTORE:
            _RESTORE.pop()()
        if argv is not None:
            for sig, handler in handlers.items():
                signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        else:
            for sig in handlers:
                signal.signal(sig, signal.SIG_IGN)


def _main(argv: Optional[Sequence[str]]) -> int:
    _INTERRUPT.clear()
    _FIRED.clear()
    try:
        for stream in (sys.stdout, sys.stderr):  # a terminal that is not UTF-8 gets θ and · replaced
            if stream is not None and hasattr(stream, "reconfigure"):
                stream.reconfigure(errors="replace")
        if sys.stdout is None:  # started with its standard output closed: nothing it prints would arrive
            print("mosaic-drake: error: standard output is closed; nothing could be reported.", file=sys.stderr)
            return 2
        parser = _build_parser()
        args = parser.parse_args(argv)
        commands = {"swingup": _cmd_swingup, "modules": _cmd_modules, "observe": _cmd_observe,
                    "imitate": _cmd_imitate, "sweep": _cmd_sweep, "diagrams": _cmd_diagrams,
                    "learn": _cmd_learn, "study": _cmd_study}
        status = commands[args.command](args)
        sys.stdout.flush()
        return status
    except BrokenPipeError:  # the reader went away: what was printed did not arrive
        sys.stderr.write("mosaic-drake: error: standard output was closed before the output was written.\n")
        # Python flushes stdout again at exit; point it at /dev/null so that flush has nowhere to fail.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 2
    except KeyboardInterrupt:
        return _interrupted(130)
    except _Terminated:
        return _interrupted(143)
    except _UsageError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except MosaicError as exc:
        if _FIRED:
            return _interrupted(_FIRED[0])
        print(f"mosaic-drake: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a disk that filled up while writing
        if _FIRED:
            return _interrupted(_FIRED[0])
        print(f"mosaic-drake: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception:
        if _FIRED:  # the signal's exception was turned into another on its way up
            return _interrupted(_FIRED[0])
        raise


if __name__ == "__main__":
    sys.exit(main())
