"""`ros2 run aerial_ftc <node> --ros-args --params-file config/sim.yaml`: every node as its
own process, talking over DDS, runs a (short) scenario to its end."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
NODES = ("anftsm_controller", "fault_observer", "fault_injector")


def _short_run(tmp_path, domain_id, duration):
    """(environment, ros args) of ``ros2 run aerial_ftc <node>`` with config/sim.yaml flying
    paper_controller.yaml shortened to ``duration`` s, in the test's own ROS domain."""
    raw = yaml.safe_load((ROOT / "config" / "scenarios" / "paper_controller.yaml").read_text())
    raw["duration"] = duration
    scenario = tmp_path / "short.yaml"
    scenario.write_text(yaml.safe_dump(raw))
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return env, ["--ros-args", "--params-file", str(ROOT / "config" / "sim.yaml"),
                 "-p", f"scenario:={scenario}"]


def test_every_node_runs_as_its_own_process_with_the_params_file(tmp_path, domain_id):
    env, args = _short_run(tmp_path, domain_id, 0.3)
    bag = tmp_path / "bag"
    recorder = subprocess.Popen([str(BIN / "recorder"), "--ros-args", "-p", f"bag:={bag}"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    others = [subprocess.Popen([str(BIN / n), *args], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True) for n in NODES] + [recorder]
    try:
        plant = subprocess.run([str(BIN / "plant_simulator"), *args, "-p", "recorders:=1"],
                               env=env, capture_output=True, text=True, timeout=120)
        assert plant.returncode == 0, plant.stdout + plant.stderr
        said = plant.stdout + plant.stderr
        assert "run complete: 300 steps" in said
        # the outcome is logged once, and not as an error
        assert said.count("run complete") == 1 and "run ended" not in said and "ERROR" not in said
        assert "waits for controller, observer, fault_injector and 1 recorder(s)" in said
        # the recorder closes its bag and exits by itself when the plant reports the end
        recorded = recorder.communicate(timeout=60)[0]
    finally:
        for p in others:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        outputs = [p.communicate(timeout=30)[0] for p in others[:-1]]
    outputs.append(recorded)
    assert "the run ended (ok): closing the bag" in recorded
    for name, p, out in zip(NODES + ("recorder",), others, outputs):
        assert p.returncode == 0, f"{name} exited with {p.returncode}:\n{out}"
        assert "Traceback" not in out, out
    # the recorder as its own process: a closed bag that reports the run (what it caught of it)
    from aerial_ftc.report import read_run
    run = read_run(bag)
    print(run.metrics["status"], run.metrics["steps"], run.metrics["messages"])
    assert run.metrics["status"] == "ok" and run.metrics["steps"] == 300


def test_the_plant_started_first_waits_for_the_others_and_then_flies(tmp_path, domain_id):
    """Start-up order does not matter: the plant alone first, for longer than its step timeout
    (it has said whom it waits for after 5 s), the participants later."""
    env, args = _short_run(tmp_path, domain_id, 0.2)
    # wait_timeout_s: a guard against a hang (the default waits forever), not a deadline
    plant = subprocess.Popen([str(BIN / "plant_simulator"), *args, "-p", "step_timeout_s:=4.0",
                              "-p", "wait_timeout_s:=120.0"],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    others = []
    try:
        seen = []
        for line in plant.stdout:       # until it says it waits, and then once more, 5 s later
            seen.append(line)
            if "waiting for controller, observer, fault_injector (for 5 s)" in line:
                break
        else:
            raise AssertionError("".join(seen))
        others = [subprocess.Popen([str(BIN / n), *args], env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True) for n in NODES]
        out = "".join(seen) + plant.communicate(timeout=120)[0]
    finally:
        for p in others + [plant]:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            p.communicate(timeout=30)
    assert plant.returncode == 0, out
    assert "run complete: 200 steps" in out and "timeout" not in out, out


def test_a_node_without_its_scenario_says_what_to_do(domain_id):
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    out = subprocess.run([str(BIN / "anftsm_controller"), "--ros-args", "-p",
                          "scenario:=/nonexistent.yaml"], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    assert "error: scenario file /nonexistent.yaml does not exist" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_parameter_of_the_wrong_type_at_start_says_so_without_a_traceback(domain_id):
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    out = subprocess.run([str(BIN / "anftsm_controller"), "--ros-args", "-p",
                          "scenario:=paper_controller", "-p", "state_timeout_s:=abc"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "error: Trying to set parameter 'state_timeout_s' to 'abc'" in out.stderr
    assert "Traceback" not in out.stderr
