"""Ctrl-C as a terminal sends it: SIGINT to the whole process group (``os.killpg``), reaching
the parent and the bag writer child alike, in the middle of a run. Nothing recorded is lost: the
bag is closed and readable by rosbags and mcap, the metrics and figures of what ran are written
with status ``interrupted``, the exit code is the documented one (130), no traceback.

The run is interrupted once its bag holds data (an event, polled), never after a fixed time."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
#: a guard against a hang, not a deadline: how long anything below may take at most
GUARD_S = 120.0


def _env(domain_id):
    return {**os.environ, "ROS_DOMAIN_ID": str(domain_id),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _wait_for_data(bag: Path, procs, size: int = 100_000) -> None:
    """Until the bag's MCAP file has ``size`` bytes flushed (the run is under way)."""
    deadline = time.monotonic() + GUARD_S
    while time.monotonic() < deadline:
        files = list(bag.glob("*.mcap"))
        if files and files[0].stat().st_size >= size:
            return
        for p in procs:
            assert p.poll() is None, f"{p.args[0]} ended before the interrupt: {p.communicate()}"
        time.sleep(0.05)
    raise AssertionError(f"{bag} never reached {size} bytes")


def _readable(bag: Path) -> int:
    """The bag is closed (metadata.yaml, an MCAP summary): read it with rosbags and with mcap;
    returns the messages rosbags reads."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    assert (bag / "metadata.yaml").is_file()
    with AnyReader([bag]) as reader:
        count = sum(1 for _ in reader.messages())
    with open(next(bag.glob("*.mcap")), "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count == count
    return count


def _interrupt(proc) -> str:
    os.killpg(proc.pid, signal.SIGINT)          # the whole group, as a terminal's Ctrl-C
    try:
        return proc.communicate(timeout=GUARD_S)[0]
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        text = proc.communicate()[0]
        raise AssertionError(f"{proc.args} did not end after Ctrl-C: {text}") from None


def _start(cmd, env, **kw):
    # a process group of its own (the test's is not interrupted), SIGINT at its default as in
    # a terminal (a suite started in the background ignores it, and children inherit that)
    return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **kw)


def test_ctrl_c_during_sim_over_ros_keeps_the_bag_metrics_and_figures(tmp_path, domain_id):
    out = tmp_path / "run"
    proc = _start([str(BIN / "aerial-ftc"), "sim", "--backend", "ros", "--duration", "60",
                   "--out", str(out)], _env(domain_id), process_group=0)
    _wait_for_data(out / "bag", [proc])
    text = _interrupt(proc)
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "FATAL" not in text, text
    assert "Ctrl-C: stopping, keeping what ran" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert 0 < metrics["steps"] < 60_000
    assert (out / "figures" / "position.png").is_file()
    assert _readable(out / "bag") > 1000
    from aerial_ftc.report import read_run
    assert read_run(out / "bag").metrics["status"] == "interrupted"


def test_ctrl_c_to_the_nodes_as_separate_processes_closes_the_bag(tmp_path, domain_id):
    """``ros2 run`` of each node in one terminal (one process group): the plant ends the run as
    interrupted (exit code 130), the recorder closes its bag (0), the others exit 0."""
    raw = yaml.safe_load((ROOT / "config" / "scenarios" / "paper_controller.yaml").read_text())
    raw["duration"] = 600.0
    scenario = tmp_path / "long.yaml"
    scenario.write_text(yaml.safe_dump(raw))
    env = _env(domain_id)
    args = ["--ros-args", "--params-file", str(ROOT / "config" / "sim.yaml"),
            "-p", f"scenario:={scenario}"]
    bag = tmp_path / "bag"
    recorder = _start([str(BIN / "recorder"), "--ros-args", "-p", f"bag:={bag}"], env,
                      process_group=0)
    group = {"process_group": recorder.pid}
    procs = [recorder]
    try:
        plant = _start([str(BIN / "plant_simulator"), *args, "-p", "recorders:=1"], env, **group)
        procs.append(plant)
        for n in ("anftsm_controller", "fault_observer", "fault_injector"):
            procs.append(_start([str(BIN / n), *args], env, **group))
        others = procs[2:]
        stalled = None
        try:
            _wait_for_data(bag, procs)
        except AssertionError as e:       # say why with what each node logged (who it waited for)
            stalled = str(e)
    finally:
        os.killpg(recorder.pid, signal.SIGINT)
        outs = {}
        for p in procs:
            try:
                outs[p] = p.communicate(timeout=GUARD_S)[0]
            except subprocess.TimeoutExpired:
                os.killpg(recorder.pid, signal.SIGKILL)
                pytest.fail(f"{p.args[0]} did not end after Ctrl-C")
    if stalled:
        pytest.fail(stalled + "".join(f"\n--- {p.args[0]}:\n{outs[p][-2000:]}" for p in procs))
    for p in procs:
        assert "Traceback" not in outs[p], outs[p]
    assert plant.returncode == 130, outs[plant]
    assert "run ended (interrupted)" in outs[plant]
    assert recorder.returncode == 0, outs[recorder]
    failed = {Path(p.args[0]).name: p.returncode for p in others if p.returncode != 0}
    assert not failed, (failed, "".join(f"\n--- {p.args[0]} ({p.returncode}):\n{outs[p][-2000:]}"
                                        for p in others))
    assert _readable(bag) > 1000
    from aerial_ftc.report import read_run
    run = read_run(bag)
    assert run.metrics["status"] == "interrupted" and run.metrics["steps"] > 0


_HUNG_TEARDOWN = """
import ctypes, sys
from aerial_ftc.nodes.exit_guard import exit_unless_done_by
cancel = exit_unless_done_by(0.5, int(sys.argv[1]))
if sys.argv[2] == "cancel":
    cancel()
ctypes.PyDLL(None).sleep(int(sys.argv[3]))    # blocked in C with the GIL held, as a hung teardown
print("woke", flush=True)
"""


@pytest.mark.parametrize("code", [0, 130, 1])
def test_a_hung_teardown_ends_with_the_nodes_own_exit_code(code):
    """The teardown guard (params.SHUTDOWN_GUARD_S) fires in a thread that needs no GIL, and the
    process ends with the code the node decided, not with a code of the guard's."""
    proc = subprocess.run([sys.executable, "-c", _HUNG_TEARDOWN, str(code), "keep", "600"],
                          capture_output=True, text=True, timeout=GUARD_S, cwd=ROOT)
    assert proc.returncode == code, proc.stderr
    assert "woke" not in proc.stdout


def test_a_teardown_that_ends_cancels_the_guard():
    proc = subprocess.run([sys.executable, "-c", _HUNG_TEARDOWN, "7", "cancel", "1"],
                          capture_output=True, text=True, timeout=GUARD_S, cwd=ROOT)
    assert (proc.returncode, proc.stdout) == (0, "woke\n"), proc.stderr
