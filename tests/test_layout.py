"""The house: layers without import circles, scenarios as YAML, a new plant as one file."""

import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mosaic_drake
from mosaic_drake import PLANTS, SwingUpConfig, SwingUpRunner, load_config, plant_spec
from mosaic_drake.core.errors import InvalidParameterError

PACKAGE = Path(mosaic_drake.__file__).parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, source: str | None = None) -> set[str]:
    """Every mosaic_drake module ``path`` imports (its text, or ``source`` as if it were that file), at
    the top or inside functions: ast.walk sees them all."""
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text() if source is None else source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("mosaic_drake")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("mosaic_drake"):
                found.add(target)
                for alias in node.names:  # `from . import x` imports the submodule x
                    if (PACKAGE.parent / (target + "." + alias.name).replace(".", "/")).with_suffix(".py").exists():
                        found.add(f"{target}.{alias.name}")
    return found - {here}


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def find_circle(graph: dict[str, set[str]]):
    """The first import circle in ``graph`` as a list of modules, or None."""
    state, path = {}, []

    def visit(node):
        state[node] = "open"
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_import_graph_has_no_circle_even_through_lazy_imports():
    graph = _graph()
    assert "mosaic_drake.systems.mixer" in graph and graph["mosaic_drake.experiments.swingup"]
    assert find_circle(graph) is None, " -> ".join(find_circle(graph))
    assert not any("mosaic_drake" in targets for name, targets in graph.items()), "a module imports the top package"


def test_the_import_check_sees_imports_inside_functions():
    # A function-level import in core/ that would close a circle through experiments/.
    probe = PACKAGE / "core" / "probe.py"
    imports = _imports(probe, "def f():\n    from ..experiments import swingup\n")
    assert "mosaic_drake.experiments.swingup" in imports
    graph = {"a": {"b"}, "b": {"a"}}
    assert find_circle(graph) == ["a", "b", "a"]


def test_the_layers_point_one_way():
    order = ["core", "plants", "systems", "storage", "viz", "experiments", "cli"]
    for module, targets in _graph().items():
        layer = module.split(".")[1] if module.count(".") else None
        if layer not in order:
            continue
        for target in targets:
            other = target.split(".")[1] if target.count(".") else None
            if other in order:
                assert order.index(other) <= order.index(layer), f"{module} imports {target}"


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "mosaic_drake", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def test_a_yaml_scenario_gives_the_same_run_as_the_same_flags(tmp_path):
    (tmp_path / "s.yaml").write_text("R: 0.001\nseed: 3\nduration: 6\n")
    by_file = cli("swingup", "--config", "s.yaml", "--json", cwd=tmp_path)
    by_flags = cli("swingup", "--R", "0.001", "--seed", "3", "--duration", "6", "--json", cwd=tmp_path)
    assert by_file.returncode == 0 and by_flags.returncode == 0, by_file.stderr + by_flags.stderr
    assert json.loads(by_file.stdout) == json.loads(by_flags.stdout)
    out = json.loads(by_file.stdout)
    assert out["config"]["R"] == 0.001 and out["config"]["seed"] == 3 and out["config"]["duration"] == 6
    assert out["config"]["simulator"]["integration_scheme"] == "runge_kutta3"
    # A flag given on top overrides the file.
    over = cli("swingup", "--config", "s.yaml", "--seed", "4", "--json", cwd=tmp_path)
    assert json.loads(over.stdout)["config"]["seed"] == 4


def test_yaml_scenarios_load_nested_drake_configs():
    # Their refusals (an unknown key, a bad value, a field changed after loading): tests/experiments/test_scenarios.py.
    config = load_config(SwingUpConfig, data="plant: pendulum\nsuccess: {angle: 0.2}\n"
                                             "simulator: {integration_scheme: runge_kutta5}\n")
    assert config.R == plant_spec("pendulum").default_R  # the plant's default, resolved once
    assert config.success.angle == 0.2 and config.success.velocity == 1.5
    assert config.simulator.integration_scheme == "runge_kutta5" and config.simulator.max_step_size == 0.01


def test_a_plant_is_one_file_declaring_everything():
    assert list(PLANTS)[0] == "acrobot" and {"pendulum", "cartpole"} <= set(PLANTS)
    for spec in PLANTS.values():
        assert len(spec.state_names) == spec.num_states
        modules = spec.modules(spec.default_R)
        assert len(modules) == spec.num_modules
        # Its numpy derivative (for batched runs) is the Drake plant's own.
        rng = np.random.default_rng(0)
        plant, context = spec.plant_context()
        for _ in range(5):
            x, u = rng.normal(size=spec.num_states), rng.normal(size=1) * 20
            context.SetContinuousState(x)
            plant.get_input_port(0).FixValue(context, u)
            truth = plant.EvalTimeDerivatives(context).CopyToVector()
            np.testing.assert_allclose(spec.derivative(x[:, None], u[:, None])[:, 0], truth, rtol=1e-12, atol=1e-12)


def test_the_cartpole_is_a_multibody_plant_whose_cart_position_is_not_an_angle():
    spec = plant_spec("cartpole")
    assert spec.angle_indices == (1,) and spec.state_names[0] == "x"
    plant, _ = spec.plant_context()
    assert plant.GetSubsystemByName("plant").__class__.__name__.startswith("MultibodyPlant")


@pytest.mark.slow  # a statistical claim over seeds
def test_the_cartpole_swings_up_and_stays_for_most_seeds():
    runner = SwingUpRunner(SwingUpConfig(plant="cartpole"))
    results = [runner.run(seed=s) for s in range(5)]
    print([(r.success, r.stays, r.time_to_goal, round(r.peak_torque)) for r in results])
    assert results[0].success and results[0].stays
    assert sum(r.success and r.stays for r in results) >= 4
    # Stays means balanced: the pole upright, slow, for the last 3 s.
    final = results[0].final_state
    assert abs(np.pi - final[1] % (2 * np.pi)) < 0.3


@pytest.mark.parametrize("plant", ["cartpole", "pendulum"])
def test_every_plant_swings_up_saves_a_teacher_and_observes_it(plant, tmp_path):
    run = cli("swingup", "--plant", plant, "--json", "--save", "t.npz", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["success"] and out["stays"], out
    seen = cli("observe", "t.npz", "--plant", plant, "--json", cwd=tmp_path)
    assert seen.returncode == 0, seen.stderr
    observation = json.loads(seen.stdout)
    assert observation["symbols"].startswith("1") and observation["symbols"].endswith(str(len(
        plant_spec(plant).operating_points)))
    assert observation["agreement"] > 0.9
    # The acrobot's modules refuse another plant's teacher, naming the plant it was recorded on.
    wrong = cli("observe", "t.npz", "--json", cwd=tmp_path)
    assert wrong.returncode == 2 and f"recorded on the {plant}" in wrong.stderr, wrong.stderr


@pytest.mark.parametrize("command, text, check", [
    (["sweep", "--trials", "1", "--workers", "1", "--no-progress", "--json", "--out", "out"],
     "R_values: [0.01]\ntrials: 1\nbatch_size: 2\n", lambda out: [c["R"] for c in out["cells"]] == [0.01, 0.01]),
    (["learn", "--json"], "plant: pendulum\nepisodes: 1\nduration: 1.0\n",
     lambda out: out["config"]["plant"] == "pendulum" and len(out["episodes"]) == 1),
    (["swingup", "--json", "--theta1", "0.3"], "initial_state: [0.5, 0.2, 0, 0]\nduration: 0.5\n",
     lambda out: out["config"]["initial_state"] == [0.3, 0.2, 0.0, 0.0]),  # the flag lays over the file
])
def test_every_command_reads_its_config_file(command, text, check, tmp_path):
    (tmp_path / "c.yaml").write_text(text)
    proc = cli(*command, "--config", "c.yaml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert check(json.loads(proc.stdout)), proc.stdout


def test_observe_and_imitate_read_config_files_like_their_flags(tmp_path):
    assert cli("swingup", "--R", "0.001", "--json", "--save", "t.npz", cwd=tmp_path).returncode == 0
    (tmp_path / "o.yaml").write_text("R: 0.001\nsigma: 2.0\n")
    by_file = cli("observe", "t.npz", "--config", "o.yaml", "--json", cwd=tmp_path)
    by_flags = cli("observe", "t.npz", "--R", "0.001", "--json", cwd=tmp_path)
    assert by_file.returncode == 0 and json.loads(by_file.stdout) == json.loads(by_flags.stdout)
    (tmp_path / "i.yaml").write_text("R: 0.002\nduration: 4\nseed: 1\n")
    by_file = cli("imitate", "--teacher", "t.npz", "--config", "i.yaml", "--json", cwd=tmp_path)
    by_flags = cli("imitate", "--teacher", "t.npz", "--R", "0.002", "--duration", "4", "--seed", "1", "--json",
                   cwd=tmp_path)
    assert by_file.returncode == 0, by_file.stderr
    assert json.loads(by_file.stdout) == json.loads(by_flags.stdout)
    assert json.loads(by_file.stdout)["config"]["initial_state"][0] == pytest.approx(np.pi / 12)


def test_a_users_own_plant_registers_by_name():
    from dataclasses import replace

    from mosaic_drake import register_plant

    mine = replace(plant_spec("pendulum"), name="my_pendulum")
    register_plant(mine)
    try:
        result = SwingUpRunner(SwingUpConfig(plant="my_pendulum", duration=10.0)).run()
        assert result.success and result.config.R == plant_spec("pendulum").default_R
        with pytest.raises(InvalidParameterError, match="a plant named 'my_pendulum' is already registered") as info:
            register_plant(replace(mine))
        assert info.value.parameter == "spec"
    finally:
        PLANTS.pop("my_pendulum")


def test_the_star_import_binds_no_standard_library_name_and_every_layer_has_a_face():
    namespace = {}
    exec("from mosaic_drake import *", namespace)
    names = {n for n in namespace if not n.startswith("__")}
    assert not names & set(sys.stdlib_module_names), names & set(sys.stdlib_module_names)
    assert "AddForwardModels" not in names and not any(isinstance(namespace[n], type(sys)) for n in names)
    for layer in ("core", "plants", "systems", "storage", "viz", "experiments"):
        init = PACKAGE / layer / "__init__.py"
        module = importlib.import_module(f"mosaic_drake.{layer}")
        assert init.is_file() and module.__doc__ and len(module.__doc__.split()) >= 10, layer
        for name in getattr(module, "__all__", ()):
            assert (PACKAGE / layer / f"{name}.py").is_file() or hasattr(module, name), (layer, name)
