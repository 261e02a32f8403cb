"""The ``mosaic-drake`` command line: a thin layer over the experiment functions.

Every misuse exits with status 2 and one line on stderr; no traceback.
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
    p.add_argument("--R", type=_finite_float, default=0.002, help="torque cost R (> 0); default 0.002")
    p.add_argument("--theta1", type=_finite_float, default=math.pi / 6,
                   help="initial θ1 [rad]; default π/6")
    p.add_argument("--theta2", type=_finite_float, default=0.0, help="initial θ2 [rad]; default 0")
    p.add_argument("--duration", type=_finite_float, default=30.0, help="simulated time [s]; default 30")
    p.add_argument("--seed", type=int, default=0, help="torque-noise seed; default 0")
    p.add_argument("--no-noise", action="store_true", help="turn the torque noise N(0, dt) off")
    p.add_argument("--torque-limit", type=_finite_float, default=None, help="clip |u| to this [N·m]")
    p.add_argument("--sigma", type=_finite_float, default=1.0, help="responsibility width σ; default 1")
    p.add_argument("--epsilon", type=_finite_float, default=0.0,
                   help="brief-average time constant ε [s]; default 0 (off)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a summary")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mosaic-drake", description="MOSAIC on Drake: swing the acrobot up.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    swing = sub.add_parser("swingup", help="one swing-up trial (the paper's Fig. 5 run by default)")
    _add_swingup_options(swing)
    modules = sub.add_parser("modules", help="the four acrobot modules (A, B, Q, K)")
    modules.add_argument("--R", type=_finite_float, default=0.002, help="torque cost R (> 0)")
    modules.add_argument("--json", action="store_true", help="print JSON")
    return parser


def _swingup_config(args):
    from .swingup import SwingUpConfig

    config = SwingUpConfig(
        R=args.R,
        sigma=args.sigma,
        epsilon=args.epsilon,
        duration=args.duration,
        initial_state=[args.theta1, args.theta2, 0.0, 0.0],
        noise=not args.no_noise,
        seed=args.seed,
        torque_limit=args.torque_limit,
    )
    config.validate()
    return config


def _cmd_swingup(args) -> int:
    from .swingup import simulate_swingup

    result = simulate_swingup(config=_swingup_config(args))
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    goal = f"reached the goal at t = {result.time_to_goal:.2f} s" if result.success else "never reached the goal"
    print(f"Swing-up (R = {args.R:g}, θ1 = {args.theta1:.4f} rad, seed {args.seed}): {goal}; "
          f"{'stays up' if result.stays else 'does not stay up'}.")
    print(f"Symbol sequence: {result.symbols}")
    print(f"Peak torque: {result.peak_torque:.1f} N·m")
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
        return {"swingup": _cmd_swingup, "modules": _cmd_modules}[args.command](args)
    except _UsageError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except MosaicError as exc:
        print(f"mosaic-drake: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
