"""The package's structure (docs/architecture.md): no import circles, imports at the top of
modules, one closed-loop step (the nodes carry no dynamics of their own), and the documented
plant interface working from the CLI, the core and the ROS nodes alike."""

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "aerial_ftc"
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"

#: imports that stay inside a function, each for the reason given
LAZY_IMPORTS = {
    # rclpy only when a ROS backend runs or a bag is read: the core CLI works without ROS 2
    ("aerial_ftc.cli", "aerial_ftc.flight"), ("aerial_ftc.cli", "aerial_ftc.launcher"),
    ("aerial_ftc.cli", "aerial_ftc.report"), ("aerial_ftc.compare", "aerial_ftc.launcher"),
    ("aerial_ftc.cli", "aerial_ftc.benchmarks"),
    # matplotlib (half a second) only where figures are drawn: bench, campaign, --no-figures and
    # the launcher until its run ends start without it
    ("aerial_ftc.runs", "aerial_ftc.figures"), ("aerial_ftc.compare", "aerial_ftc.figures"),
    # optional: only some rclpy versions have it; only a colcon install has the ament index
    ("aerial_ftc.nodes.executors", "rclpy.experimental"),
    ("aerial_ftc.paths", "ament_index_python.packages"),
    # optional: RotorPy only where plant.model: rotorpy is built; the core imports without it
    ("aerial_ftc.core.rotorpy_plant", "rotorpy.vehicles"),
    # Dask, pyarrow and pandas only when a campaign runs: the other commands start without them
    ("aerial_ftc.cli", "aerial_ftc.campaign.run"), ("aerial_ftc.cli", "aerial_ftc.campaign.spec"),
    ("aerial_ftc.cli", "aerial_ftc.campaign.report"),
    # a task reports progress where it runs on a Dask worker; a worker imports no pyarrow (the
    # campaign's process writes the parts)
    ("aerial_ftc.campaign.task", "distributed"), ("aerial_ftc.campaign.table", "pyarrow"),
    ("aerial_ftc.campaign.table", "pyarrow.parquet"),
    # Cython only when the core is compiled (scripts/setup.sh); the core runs without it
    ("aerial_ftc.core.native", "Cython"),
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(name: str, path: Path):
    """(imported module, at module level?) of every import in the module ``name``."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    top = set(map(id, tree.body))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [base]
            # `from . import cdr` imports the submodule cdr
            targets += [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in _modules()]
        else:
            continue
        for target in targets:
            yield target, id(node) in top


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: {t for t, _ in _imports(name, path) if t in modules and t != name}
            for name, path in modules.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_package_has_no_import_circle():
    graph = _graph()
    assert len(graph) > 30
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))
    # the layers: the core imports no other part of the package, the nodes no launcher or CLI
    for name, targets in graph.items():
        if name.startswith("aerial_ftc.core"):
            assert all(t.startswith("aerial_ftc.core") for t in targets), (name, targets)
        if name.startswith("aerial_ftc.nodes"):
            assert all(t.startswith(("aerial_ftc.core", "aerial_ftc.nodes", "aerial_ftc.paths"))
                       for t in targets), (name, targets)


def test_the_cycle_finder_finds_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_imports_are_at_the_top_of_modules_except_the_documented_ones():
    lazy = {(name, target) for name, path in _modules().items()
            for target, at_top in _imports(name, path) if not at_top}
    assert lazy == LAZY_IMPORTS


#: what only the core's closed loop may do: step a plant, hold its inputs, check divergence,
#: draw noise, evaluate the reference and the exogenous inputs
DYNAMICS = {"step", "held_inputs", "derivative", "healthy", "rk4", "sample", "stream", "rows"}


def test_the_nodes_carry_no_dynamics_of_their_own():
    """One implementation of the step: the plant node drives the core's ClosedLoop and nothing
    else steps a plant, draws noise or evaluates the reference outside the core."""
    for path in sorted((PACKAGE / "nodes").glob("*.py")):
        tree = ast.parse(path.read_text())
        called = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", "")
                  for n in ast.walk(tree) if isinstance(n, ast.Call)}
        assert not called & DYNAMICS, (path.name, called & DYNAMICS)
        imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                    and (n.module or "").endswith("core.model") for a in n.names}
        assert imported <= {"PlantParams", "TABLE1", "takes_lifts"}, (path.name, imported)
    plant = (PACKAGE / "nodes" / "plant_simulator.py").read_text()
    assert "ClosedLoop(" in plant


def _example_plant(tmp_path: Path) -> Path:
    """The example plant of docs/architecture.md, as the module my_plants in ``tmp_path``."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text[text.index("## Adding a plant"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    (tmp_path / "my_plants.py").write_text(code)
    return tmp_path


@pytest.fixture
def example_plant(tmp_path, monkeypatch):
    path = _example_plant(tmp_path)
    monkeypatch.syspath_prepend(str(path))
    yield "my_plants:DraggedQuadrotor"
    sys.modules.pop("my_plants", None)


@pytest.mark.slow
def test_the_documented_example_plant_flies_in_the_core(example_plant, tmp_path):
    from aerial_ftc.core.backend import SCALAR
    from aerial_ftc.core.model import PlantParams, QuadrotorPlant, plant_factory
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate, simulate_batch
    from aerial_ftc.runs import write_run

    s = load_scenario(CONTROLLER, duration=4.0, plant={"model": example_plant})
    dragged = plant_factory(example_plant)
    # the drag by hand: at hover lifts, level, moving at 1 m/s in x, x'' = -k * 1
    params = PlantParams.of(s.plant)
    plant, plain = dragged(params, s.dt, SCALAR), QuadrotorPlant(params, s.dt, SCALAR)
    x = plant.from_output([0.0] * 6 + [1.0, 0.0, 0.0] + [0.0] * 3)
    held = plant.held_inputs([params.hover_lift] * 4, [0.0] * 3, [0.0] * 6)
    extra = np.subtract(plant.derivative(x, held), plain.derivative(x, held))
    np.testing.assert_allclose(extra[6:9], [-dragged.drag, 0.0, 0.0], atol=1e-15)
    run = simulate(s)
    assert run.status.value == "ok" and run.metrics["plant"] == example_plant
    assert max(run.metrics["settling_time_s"][c] for c in "xyz") < 3.0
    plain_run = simulate(load_scenario(CONTROLLER, duration=1.0))
    assert not np.array_equal(run.series["state"][:plain_run.t.size], plain_run.series["state"])
    # a batch of the same plant equals the single run (over the approach, most of the work)
    short = s.with_overrides(duration=1.5)
    batch = simulate_batch([short, short.with_overrides(seed=3)], workers=1, vectorize=True)
    alone = simulate(short).metrics
    assert batch[0]["settling_time_s"] == alone["settling_time_s"]
    for channel, rmse in alone["rmse"].items():
        assert batch[0]["rmse"][channel] == pytest.approx(rmse, rel=1e-12, abs=1e-15), channel
    write_run(run, tmp_path / "out")
    assert (tmp_path / "out" / "figures" / "lifts.png").exists()
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["config"]["plant"]["model"] == example_plant


def test_the_documented_example_plant_flies_from_the_cli(tmp_path):
    path = _example_plant(tmp_path)
    scenario = tmp_path / "my_drag.yaml"
    text = CONTROLLER.read_text().replace("duration: 30.0", "duration: 3.0")
    scenario.write_text(text.replace("model: quadrotor", "model: my_plants:DraggedQuadrotor"))
    assert "my_plants:DraggedQuadrotor" in scenario.read_text()
    env = {**os.environ, "PYTHONPATH": str(path)}
    out = subprocess.run([sys.executable, "-m", "aerial_ftc", "sim", "--scenario", str(scenario),
                          "--backend", "core", "--out", str(tmp_path / "run"), "--no-figures"],
                         capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["plant"] == "my_plants:DraggedQuadrotor"
    env.pop("PYTHONPATH")                       # my_plants no longer on the path
    bad = subprocess.run([sys.executable, "-m", "aerial_ftc", "check", str(scenario)],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    assert bad.returncode == 2          # bad input
    assert "plant.model: cannot load the plant 'my_plants:DraggedQuadrotor'" in bad.stderr


def test_the_documented_example_plant_flies_over_ros_as_in_the_core(example_plant, domain_id):
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    from aerial_ftc.launcher import run_ros

    s = load_scenario(CONTROLLER, duration=1.0, plant={"model": example_plant})
    ros, core = run_ros(s, domain_id=domain_id), simulate(s)
    assert ros.status.value == "ok" and ros.metrics["plant"] == example_plant
    np.testing.assert_allclose(ros.series["state"], core.series["state"], rtol=0, atol=1e-9)


def test_a_plant_without_the_interface_is_refused_with_the_reason():
    from aerial_ftc.core.config import ConfigError
    from aerial_ftc.core.model import register_plant
    from aerial_ftc.core.scenario import load_scenario

    with pytest.raises(ConfigError, match=r"plant\.model: plant 'math:pi': n_inputs must be 4"):
        load_scenario(CONTROLLER, plant={"model": "math:pi"})
    with pytest.raises(ConfigError, match="must be one of quadrotor, decoupled"):
        load_scenario(CONTROLLER, plant={"model": "gazebo"})

    class Half:
        n_inputs = 4

        def step(self, x, held):
            return x
    with pytest.raises(ValueError, match="lacks from_output, output, held_inputs"):
        register_plant("half", Half)


def test_a_bug_in_a_plant_is_raised_not_reported_as_a_divergence(example_plant):
    from aerial_ftc.core.model import QuadrotorPlant, register_plant
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate

    class Buggy(QuadrotorPlant):
        def held_inputs(self, lifts, rho, disturbance, rotor_gain=None, rotor_stuck=None):
            a, b = disturbance              # a bug: six values
            return super().held_inputs(lifts, rho, disturbance)
    register_plant("buggy", Buggy)
    with pytest.raises(ValueError, match="too many values to unpack"):
        simulate(load_scenario(CONTROLLER, duration=0.1, plant={"model": "buggy"}))


def test_the_arm_joint_state_flies_over_ros_as_in_the_core(domain_id):
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    from aerial_ftc.launcher import run_ros

    s = load_scenario(CONTROLLER, duration=2.0, faults=[], sensor={"joint_states": True},
                      arm={"model": "swinging_link", "start": 0.5, "stop": 1.5},
                      observer={"type": "adaptive", "calibration_s": 0.0})
    ros, core = run_ros(s, domain_id=domain_id), simulate(s)
    assert ros.status.value == "ok"
    np.testing.assert_allclose(ros.series["rho_hat"], core.series["rho_hat"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ros.series["state"], core.series["state"], rtol=0, atol=1e-9)
    # the observer used the joint state: without it the estimate is another
    blind = simulate(s.with_overrides(sensor={}))
    assert np.abs(blind.series["rho_hat"] - core.series["rho_hat"]).max() > 1e-3
