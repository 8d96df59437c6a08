"""Scenario files: the shipped ones load; bad input is refused with the field named."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from aerial_ftc.core.config import ConfigError
from aerial_ftc.core.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
OBSERVER = ROOT / "config" / "scenarios" / "paper_observer.yaml"


def raw():
    return yaml.safe_load(CONTROLLER.read_text())


def test_paper_controller_is_section_5_2():
    s = load_scenario(CONTROLLER)
    np.testing.assert_array_equal(s.initial_state[:6], [0.4, 0.0, 0.6, -0.1, -0.2, 0.1])
    ref = s.reference.block(np.array([0.0, 29.0]))
    np.testing.assert_array_equal(ref["position"], [[-0.1, 0.5, 0.3]] * 2)
    assert s.plant.as_mapping() == {"model": "quadrotor", "mass": 1.121, "arm_length": 0.54,
                                    "inertia": [0.010, 0.008, 0.015], "gravity": 9.8,
                                    "yaw_coefficient": 0.016, "lift_max": 7.0,
                                    "motor_tau": 0.0, "drag": [0.0, 0.0, 0.0],
                                    "motor_lag": "lift"}
    noise = s.exogenous.noise
    assert noise.kind == "uniform" and (noise.scale == 0.015).all() and len(noise.scale) == 12
    assert (s.exogenous.arm.start, s.exogenous.arm.stop) == (17.0, 21.0)
    rho = s.exogenous.block(np.array([6.999, 7.0, 20.0]))["rho"]
    np.testing.assert_array_equal(rho, [[0, 0, 0], [0.15] * 3, [0.15] * 3])


def test_paper_observer_loads():
    s = load_scenario(OBSERVER)
    rho = s.exogenous.block(np.array([4.0, 7.0, 12.0, 16.0]))["rho"]
    np.testing.assert_allclose(rho[:, 0], [0.0, 0.5, 0.2, 0.5])
    np.testing.assert_allclose(rho[1:, 2],
                               0.4 + 0.15 * np.cos(0.3 * np.pi * np.array([7.0, 12.0, 16.0])))


def test_waypoints_step_and_linear():
    r = raw()
    r["reference"] = {"waypoints": [{"t": 0, "position": [0, 0, 1]},
                                    {"t": 10, "position": [1, 0, 1], "yaw": 0.5}],
                      "interpolation": "linear"}
    ref = parse_scenario(r).reference.block(np.array([0.0, 5.0, 12.0]))
    np.testing.assert_allclose(ref["position"][:, 0], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ref["velocity"][:, 0], [0.1, 0.1, 0.0])
    np.testing.assert_allclose(ref["yaw"], [0.0, 0.25, 0.5])
    r["reference"]["interpolation"] = "step"
    s = parse_scenario(r)
    np.testing.assert_allclose(s.reference.block(np.array([9.9, 10.0]))["position"][:, 0],
                               [0.0, 1.0])
    assert s.reference.events() == [(10.0, "waypoint 1")]


def _set(r, dotted, value):
    keys = dotted.split(".")
    node = r
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    if isinstance(node, list):
        node[int(keys[-1])] = value
    else:
        node[keys[-1]] = value
    return r


@pytest.mark.parametrize("field, value, message", [
    ("dt", 0.0, r"dt: must be > 0"),
    ("dt", -0.001, r"dt: must be > 0"),
    ("duration", math.nan, r"duration: must be finite"),
    ("duration", 10.0005, r"duration: must be a whole number of steps"),
    ("plant.mass", math.inf, r"plant\.mass: must be finite"),
    ("plant.mass", -1.0, r"plant\.mass: must be > 0 \(kg\)"),
    ("plant.mass", "heavy", r"plant\.mass: must be a number, got str"),
    ("plant.lift_max", 2.0, r"plant\.lift_max: .*cannot lift"),
    ("plant.model", "hexacopter", r"plant\.model: must be one of quadrotor, decoupled"),
    ("plant.colour", "red", r"plant\.colour: unknown key"),
    ("initial_state.position", [0, 0], r"initial_state\.position: must have 3 elements"),
    ("initial_state.attitude", [0, 1.6, 0], r"initial_state\.attitude\[1\]: pitch must be inside"),
    ("reference.position", [0, "a", 0], r"reference\.position\[1\]: must be a number"),
    ("faults.0.schedule", [[7.0, 1.5]], r"faults\[0\]\.schedule\[0\]\[1\]: must be <= 1"),
    ("faults.0.schedule", [[7.0, -0.1]], r"faults\[0\]\.schedule\[0\]\[1\]: must be >= 0"),
    ("faults.0.channel", "thrust", r"faults\[0\]\.channel"),
    ("noise.bound", math.nan, r"noise\.bound: must be finite"),
    ("controller.type", "lqr", r"controller\.type: must be one of"),
    ("controller", {"type": "pid", "position": {"kp": [1, 1, -1]}},
     r"controller\.position\.kp\[2\]: must be >= 0"),
    ("controller", {"type": "pid", "position": {"kq": 1}},
     r"controller\.position\.kq: unknown key"),
    ("controller", {"type": "pid", "rate": {"kp": 0}},
     r"controller\.rate\.kp: must be > 0 on every axis"),
    ("controller", {"type": "anftsm", "attitude": {"xi2": 0.5}},
     r"controller\.attitude\.xi2\[0\]: must be > 1"),
    ("observer", {"type": "adaptive", "rho_max": 1.2}, r"observer\.rho_max: must be < 1"),
    ("seed", 1.5, r"seed: must be an integer"),
    ("speed", 3, r"speed: unknown key"),
])
def test_bad_input_names_the_field(field, value, message):
    with pytest.raises(ConfigError, match=message):
        parse_scenario(_set(raw(), field, value))


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_scenario(bad)
    bad.write_text("dt: 0.001\n")
    with pytest.raises(ConfigError, match="duration: is required"):
        load_scenario(bad)


def test_rotor_fault_on_decoupled_plant_is_refused():
    r = raw()
    r["plant"]["model"] = "decoupled"
    r["faults"] = [{"channel": "rotor_1", "profile": "step", "schedule": [[1.0, 0.3]]}]
    with pytest.raises(ConfigError, match="rotor faults need a plant of rotor lifts"):
        parse_scenario(r)


def test_overrides_revalidate():
    s = load_scenario(CONTROLLER, seed=4, duration=2.0)
    assert (s.seed, s.steps) == (4, 2000)
    with pytest.raises(ConfigError, match="seed"):
        s.with_overrides(seed=-1)
