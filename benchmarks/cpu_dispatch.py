"""Which CPU-dependent code paths move the package's numbers: a controlled change, one factor at a time.

Runs the same three computations in fresh processes, once as the machine is and once under each
setting given, and prints a digest of each result plus whether it changed:

- ``swingup``: one per-trial swing-up (Drake's C++ plant and the Python mixer), its final state;
- ``sweep``: the batched engine's Fig. 8 column without imitation (numpy's float64 sin, cos, exp);
- ``learn``: the default learning experiment's ten episodes (numpy's BLAS in the least squares).

Usage: ``python benchmarks/cpu_dispatch.py [--setting NAME=VALUE ...]``; the defaults are numpy's
runtime dispatch switched off (``NPY_DISABLE_CPU_FEATURES``, the group names numpy 2.4 reports in
``numpy.show_runtime()``) and OpenBLAS told to use older kernels (``OPENBLAS_CORETYPE``).
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys

PROBE = r"""
import hashlib, json, sys
import numpy as np
what = sys.argv[1]
if what == "swingup":
    from mosaic_drake import SwingUpConfig, simulate_swingup
    r = simulate_swingup(config=SwingUpConfig())
    out = {"final_state": r.final_state.tolist(), "symbols": r.symbols}
elif what == "sweep":
    from mosaic_drake.experiments.sweep import SweepConfig, run_sweep
    cells = run_sweep(SweepConfig(), progress=False).cells
    out = {"alone": [c.successes for c in cells if not c.imitation],
           "imitating": [c.successes for c in cells if c.imitation]}
else:
    from mosaic_drake.experiments.learn import LearnConfig, run_learning
    r = run_learning(LearnConfig())
    out = {"stays": [bool(e.success and e.stays) for e in r.episodes],
           "final_error": r.episodes[-1].model_error}
from numpy._core._multiarray_umath import __cpu_features__ as features
out["_simd"] = sorted(k for k, v in features.items() if v)
print(json.dumps(out))
"""


def run(what: str, env: dict) -> dict:
    proc = subprocess.run([sys.executable, "-c", PROBE, what], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{what} failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def digest(result: dict) -> str:
    shown = {k: v for k, v in result.items() if not k.startswith("_")}
    return hashlib.sha256(json.dumps(shown, sort_keys=True).encode()).hexdigest()[:12]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setting", action="append", default=None,
                        help="NAME=VALUE of an environment variable to try (repeatable)")
    parser.add_argument("--only", choices=("swingup", "sweep", "learn"), action="append")
    args = parser.parse_args()
    settings = args.setting or ["NPY_DISABLE_CPU_FEATURES=X86_V3", "OPENBLAS_CORETYPE=Sandybridge"]
    base_env = {k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")}
    for what in args.only or ("swingup", "sweep", "learn"):
        reference = run(what, base_env)
        shown = {k: v for k, v in reference.items() if not k.startswith("_")}
        print(f"{what:8s} as the machine is:  {digest(reference)}  {json.dumps(shown)[:160]}")
        for setting in settings:
            name, _, value = setting.partition("=")
            result = run(what, {**base_env, name: value})
            same = "same" if digest(result) == digest(reference) else "CHANGED"
            shown = {k: v for k, v in result.items() if not k.startswith("_")}
            print(f"{what:8s} {setting}: {digest(result)}  {same}  {json.dumps(shown)[:160]}")


if __name__ == "__main__":
    main()
