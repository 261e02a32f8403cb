"""The command line, run as a user would: a subprocess. Its refusals of bad input (exit status 2, one line
naming the parameter, nothing run) are in tests/test_hostile.py's catalogue."""

import json
import subprocess
import sys
import tempfile

import numpy as np
import pytest


def cli(*args):
    """Runs the CLI in a scratch folder, so that default outputs never land in the checkout."""
    with tempfile.TemporaryDirectory() as cwd:
        return subprocess.run(
            [sys.executable, "-m", "mosaic_drake", *args], capture_output=True, text=True, timeout=300,
            cwd=cwd,
        )


def test_swingup_json_is_one_object_with_the_documented_keys():
    proc = cli("swingup", "--json", "--duration", "8", "--seed", "2")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == {"success", "stays", "time_to_goal", "settle_time", "symbols", "peak_torque",
                        "final_state", "config"}
    assert isinstance(out["success"], bool) and isinstance(out["stays"], bool)
    assert out["time_to_goal"] is None or 0 <= out["time_to_goal"] <= 8
    assert out["settle_time"] is None or out["time_to_goal"] <= out["settle_time"] <= 8
    assert all(s.isdigit() for s in out["symbols"].split("-"))
    assert len(out["final_state"]) == 4
    assert out["config"]["R"] == 0.002 and out["config"]["seed"] == 2 and out["config"]["noise"] is True
    assert out["config"]["initial_state"][0] == pytest.approx(np.pi / 6)


def test_swingup_summary_prints_the_symbol_sequence():
    proc = cli("swingup", "--duration", "3", "--no-noise")
    assert proc.returncode == 0, proc.stderr
    assert "Symbol sequence: 1" in proc.stdout


def test_modules_json():
    proc = cli("modules", "--R", "0.001", "--json")
    assert proc.returncode == 0, proc.stderr
    modules = json.loads(proc.stdout)["modules"]
    assert [m["index"] for m in modules] == [1, 2, 3, 4]
    assert [m["flipped_joints"] for m in modules] == [[1, 2], [1], [2], []]
    for m in modules:
        assert np.array(m["A"]).shape == (4, 4) and np.array(m["B"]).shape == (4,)
        assert np.array(m["Q"]).shape == (4, 4) and np.array(m["Q_lqr"]).shape == (4, 4)
        assert np.array(m["K"]).shape == (4,) and len(m["x"]) == 4
        # Q_lqr is Q with the flipped joints' diagonal entries negated.
        diff = np.array(m["Q_lqr"]) - np.array(m["Q"])
        for j in m["flipped_joints"]:
            assert diff[j - 1, j - 1] == pytest.approx(-2 * m["Q"][j - 1][j - 1])


@pytest.fixture(scope="module")
def teacher_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("teacher") / "teacher.npz"
    proc = cli("swingup", "--R", "0.001", "--duration", "6", "--save", str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    run = json.loads(proc.stdout)  # still exactly one JSON object on stdout
    return path, run["symbols"]


def test_observe_json(teacher_file):
    path, own_symbols = teacher_file
    proc = cli("observe", str(path), "--R", "0.001", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["symbols"] == own_symbols  # observation recovers the teacher's own sequence
    assert len(out["dominant"]) == 600 and set(out["dominant"]) <= {1, 2, 3, 4}
    assert out["duration"] == pytest.approx(5.99)
    assert out["agreement"] >= 0.95


def test_imitate_json(teacher_file):
    path, own_symbols = teacher_file
    proc = cli("imitate", "--teacher", str(path), "--duration", "8", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {"success", "stays", "time_to_goal", "symbols", "peak_torque", "final_state", "config",
            "teacher_symbols", "recognized_symbols"} <= set(out)
    assert out["teacher_symbols"] == own_symbols  # what the teacher's own run reported
    assert out["config"]["initial_state"][0] == pytest.approx(np.pi / 12)


def test_sweep_json(tmp_path):
    proc = cli("sweep", "--R-values", "0.01", "--trials", "2", "--workers", "1", "--out", str(tmp_path),
               "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    cells = json.loads(proc.stdout)["cells"]
    assert len(cells) == 2
    for cell in cells:
        assert set(cell) == {"R", "imitation", "trials", "successes", "success_rate", "ci_low", "ci_high",
                             "mean_time", "median_time", "stays_rate", "peak_torque_median", "failures",
                             "mean_settle_time", "median_settle_time", "settled", "implausible"}
    assert (tmp_path / "sweep.csv").exists() and (tmp_path / "sweep.png").exists()


def test_swingup_reports_both_times_in_the_json_and_the_sentence():
    """The run that is inside the goal region for one tick long before it enters for good: the JSON has
    both times, first entry before settling, and the sentence names both as the JSON has them."""
    as_json = cli("swingup", "--R", "0.0009", "--json")
    assert as_json.returncode == 0, as_json.stderr
    out = json.loads(as_json.stdout)
    first, settle = out["time_to_goal"], out["settle_time"]
    assert out["success"] and out["stays"] and first is not None and settle is not None
    assert first < settle <= 30.0
    text = cli("swingup", "--R", "0.0009", "--out", "out")
    assert text.returncode == 0, text.stderr
    assert f"first reached the goal at t = {first:.2f} s, settled there from t = {settle:.2f} s" in text.stdout


def test_printed_start_pastes_back_to_the_same_run():
    """The start printed in the sentence carries full precision: given back as --initial-state it is
    the same start and the same run (the JSON's final state to the bit)."""
    proc = cli("swingup", "--duration", "2", "--out", "out")
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.split("x0 = [", 1)[1].split("]", 1)[0]
    assert [float(v) for v in printed.split(",")] == [np.pi / 6, 0.0, 0.0, 0.0]
    again = cli("swingup", "--duration", "2", "--json", "--initial-state", printed.replace(" ", ""))
    default = cli("swingup", "--duration", "2", "--json")
    assert json.loads(again.stdout)["final_state"] == json.loads(default.stdout)["final_state"]


def test_help_shows_the_configs_defaults():
    """imitate starts from the learner's start (π/12 for the acrobot), swingup from the plant's (π/6);
    the numeric defaults are the configs' own."""
    from mosaic_drake.experiments.config import ObserveConfig, SweepConfig, SwingUpConfig

    imitate = " ".join(cli("imitate", "--help").stdout.split())
    swingup = " ".join(cli("swingup", "--help").stdout.split())
    assert "acrobot: θ1 = π/12" in imitate and "π/6" not in imitate.split("--theta1", 1)[1].split("--theta2")[0]
    assert "acrobot: θ1 = π/6" in swingup
    assert f"simulated time [s]; default {SwingUpConfig().duration:g}" in swingup
    assert f"responsibility width σ; default {SwingUpConfig().sigma:g}" in swingup
    observe = " ".join(cli("observe", "--help").stdout.split())
    assert f"σ_obs; default {ObserveConfig().sigma:g}" in observe
    assert f"ε [s]; default {ObserveConfig().epsilon:g}" in observe
    sweep = " ".join(cli("sweep", "--help").stdout.split())
    assert f"noisy trials per cell; default {SweepConfig().trials}" in sweep


def test_cartpole_input_is_a_force_in_newtons():
    proc = cli("swingup", "--plant", "cartpole", "--duration", "3", "--out", "out")
    assert proc.returncode == 0, proc.stderr
    line = [l for l in proc.stdout.splitlines() if l.startswith("Peak")][0]
    assert line.startswith("Peak force: ") and line.endswith(" N"), line
    acrobot = cli("swingup", "--duration", "1", "--out", "out")
    assert [l for l in acrobot.stdout.splitlines() if l.startswith("Peak")][0].endswith(" N·m")


def test_an_absurd_peak_torque_is_warned_of():
    """A pendulum whose torque cost is next to nothing commands torques far beyond the plant's declared
    plausible input: the JSON carries the warning, and so does stderr; a plain run has none."""
    from mosaic_drake import plant_spec

    proc = cli("swingup", "--plant", "pendulum", "--R", "1e-9", "--duration", "5", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["peak_torque"] > plant_spec("pendulum").implausible_input
    assert any("peak torque" in w for w in out["warnings"])
    assert "warning: peak torque" in proc.stderr
    plain = cli("swingup", "--plant", "pendulum", "--duration", "5", "--json")
    assert "warnings" not in json.loads(plain.stdout) and "warning" not in plain.stderr
