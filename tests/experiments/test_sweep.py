"""The Fig. 8 sweep: the paper's claim at R = 0.01, determinism across workers, surviving failures."""

import csv
import json
import math

import pytest

from mosaic_drake.experiments.sweep import SweepConfig, run_sweep, run_trial, wilson_interval, write_sweep


def _cell(result, R, imitation):
    (cell,) = [c for c in result.cells if c.R == R and c.imitation == imitation]
    return cell


@pytest.mark.slow  # a statistical claim over trials (the paper's Fig. 8 at R = 0.01)
def test_at_R_0_01_only_imitation_swings_up():
    result = run_sweep(SweepConfig(R_values=[0.01], trials=8, workers=2), progress=False)
    plain, imitated = _cell(result, 0.01, False), _cell(result, 0.01, True)
    print("R = 0.01, 8 trials: without", plain, "with", imitated)
    assert plain.successes == 0
    assert imitated.successes >= 1
    assert plain.failures == 0 and imitated.failures == 0


# The per-trial engine's two sweeps of real diagrams are the slow tier's; the batched engine's stay.
@pytest.mark.parametrize("engine", ["batched", pytest.param("per-trial", marks=pytest.mark.slow)])
def test_same_seed_same_numbers_with_one_and_two_workers(engine):
    config = dict(R_values=[0.002, 0.01], trials=3, seed=5, engine=engine)
    one = run_sweep(SweepConfig(workers=1, **config), progress=False)
    two = run_sweep(SweepConfig(workers=2, **config), progress=False)
    assert one.cells == two.cells
    assert one.trials == two.trials
    assert one.teacher_seed == two.teacher_seed


def flaky_trial(runner, seed):
    """A trial function that raises for seed 1 (module level, so worker processes can import it)."""
    if seed == 1:
        raise RuntimeError("this trial broke on purpose")
    return run_trial(runner, seed)


def report_duration(runner, seed):
    """A trial that reports which diagram it ran on (module level, as flaky_trial)."""
    return {"symbols": f"{runner.config.duration}"}


def test_a_second_sweep_in_the_same_process_gets_its_own_diagram():
    from mosaic_drake.experiments.sweep import _run_task

    outcomes = [
        _run_task((SweepConfig(R_values=[0.01], duration=d), 0.01, False, None, [0], report_duration))[0]
        for d in (2.0, 3.0, 2.0)
    ]
    assert [o.symbols for o in outcomes] == ["2.0", "3.0", "2.0"]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_trial_is_recorded_and_the_sweep_completes(workers):
    result = run_sweep(
        SweepConfig(R_values=[0.002], trials=3, workers=workers, engine="per-trial"), progress=False,
        trial=flaky_trial
    )
    failed = [t for t in result.trials if t.error is not None]
    assert {(t.seed, t.imitation) for t in failed} == {(1, False), (1, True)}
    assert all("broke on purpose" in t.error for t in failed)
    for cell in result.cells:
        assert cell.trials == 3 and cell.failures == 1
        assert cell.successes <= 2


def test_written_results_are_complete_files(tmp_path):
    result = run_sweep(SweepConfig(R_values=[0.01], trials=2, workers=1), progress=False)
    paths = write_sweep(result, tmp_path)
    rows = list(csv.DictReader(paths["csv"].open()))
    assert [(r["R"], r["imitation"]) for r in rows] == [("0.01", "False"), ("0.01", "True")]
    data = json.loads(paths["json"].read_text())
    assert data["teacher"]["seed"] == result.teacher_seed and len(data["cells"]) == 2
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize(
    "k, n, low, high",
    # Reference values of the Wilson score interval at 95 % (Newcombe 1998, Table I method 3).
    [(0, 8, 0.0, 0.3244), (8, 8, 0.6756, 1.0), (5, 10, 0.2366, 0.7634), (81, 263, 0.2553, 0.3662)],
)
def test_wilson_interval(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert math.isclose(lo, low, abs_tol=1e-4) and math.isclose(hi, high, abs_tol=1e-4)


@pytest.mark.parametrize("field, value, says", [
    ("R_values", [], "must hold at least one R"), ("R_values", [0.001, -1.0], "must be finite and > 0"),
    ("trials", 0, "must be an integer >= 1"), ("workers", -1, "must be an integer >= 0")])
def test_bad_sweep_config_names_the_field(field, value, says):
    from mosaic_drake.core.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match=f"^{field} {says}") as info:
        run_sweep(SweepConfig(**{field: value}), progress=False)
    assert info.value.parameter == field


def test_trials_files_keep_the_settle_time_and_read_back_old_ones(tmp_path):
    """A row keeps both times; a partial file written before the settle-time column reads back its rows
    with no settle time, and is completed in the new columns."""
    from mosaic_drake.experiments.sweep import TrialOutcome, TrialsFile

    row = TrialOutcome(R=0.01, imitation=False, seed=0, success=True, stays=True, time_to_goal=2.62,
                       settle_time=10.75, peak_torque=1453.8)
    path = tmp_path / "trials.csv"
    with pytest.raises(KeyboardInterrupt):
        with TrialsFile(path, key="k") as rows:
            rows.write([row])
            raise KeyboardInterrupt
    with TrialsFile(path, key="k") as again:
        assert again.done == [row]
    old = tmp_path / "old" / "trials.csv"
    old.parent.mkdir()
    (old.parent / "trials.csv.partial").write_text(
        "R,imitation,seed,success,stays,time_to_goal,peak_torque,error,symbols\n"
        "0.01,False,3,True,True,4.81,656.4,,\n")
    (old.parent / "trials.csv.partial.json").write_text(json.dumps({"key": "k"}))
    with TrialsFile(old, key="k") as rows:
        assert rows.done == [TrialOutcome(R=0.01, imitation=False, seed=3, success=True, stays=True,
                                          time_to_goal=4.81, peak_torque=656.4)]
    with open(old) as f:
        assert next(csv.reader(f))[-1] == "settle_time"


def test_cells_count_and_name_implausible_peak_torques():
    from mosaic_drake.experiments.sweep import SweepResult, TrialOutcome, summarize
    from mosaic_drake.plants import plant_spec

    limit = plant_spec("pendulum").implausible_input
    outcomes = [TrialOutcome(R=0.01, imitation=True, seed=s, success=True, time_to_goal=1.0, peak_torque=p)
                for s, p in enumerate([5.0, 2 * limit, float("inf"), 0.5 * limit])]
    cell = summarize(0.01, True, outcomes, implausible_input=limit)
    assert cell.implausible == 2
    plain = summarize(0.01, False, outcomes[:1], implausible_input=limit)
    result = SweepResult(config=SweepConfig(plant="pendulum", R_values=[0.01]), teacher_seed=0,
                         teacher_symbols="1-2", teacher_time_to_goal=1.0, recognized_symbols={},
                         cells=[plain, cell], trials=outcomes, elapsed=0.0)
    (warning,) = result.warnings
    assert "with imitation: 2 of 4 trials" in warning and "N·m" in warning
    assert result.to_dict()["warnings"] == [warning]
