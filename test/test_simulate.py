"""The closed loop: batch equals single run, the PID baseline meets its numbers, divergence
is reported, and the core never needs ROS."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import Status, simulate, simulate_batch

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
CHANNELS = ("x", "y", "z")


@pytest.fixture(scope="module")
def paper_pid():
    """The paper's controller scenario, 30 s with noise, cascaded PID, seed 1."""
    return simulate(load_scenario(CONTROLLER, controller={"type": "pid"},
                                  observer={"type": "none"}))


def test_pid_reaches_the_target_within_2cm_in_3s(paper_pid):
    m = paper_pid.metrics
    assert paper_pid.status is Status.OK and m["status"] == "ok"
    for ch in CHANNELS:
        assert m["settling_time_s"][ch] is not None and m["settling_time_s"][ch] <= 3.0, \
            m["settling_time_s"]
    # and stays there until the fault: checked on the raw series, not only the metric
    t, err = paper_pid.t, paper_pid.series["state"][:, :3] - paper_pid.series["reference"][:, :3]
    assert np.abs(err[(t >= 3.0) & (t < 7.0)]).max() < 0.02


def test_pid_survives_the_fault_and_the_arm(paper_pid):
    m = paper_pid.metrics
    assert [e["t"] for e in m["events"]] == [7.0, 17.0]
    assert m["max_deviation_m"][0] < 0.02 and m["max_deviation_m"][1] < 0.03
    for ch in CHANNELS:
        assert all(r is not None and r <= 1.0 for r in m["fault_recovery_time_s"][ch])
    assert 0.0 <= m["saturation_fraction"] < 0.02
    assert m["chattering_N_per_s"] > 0.0
    # the fault really is in the plant: true rho is 0.15 on all three channels after 7 s
    np.testing.assert_array_equal(paper_pid.series["rho"][paper_pid.t >= 7.0], 0.15)


def test_metrics_have_the_design_keys(paper_pid):
    keys = {"status", "duration_s", "steps", "wall_time_s", "real_time_factor", "settling_time_s",
            "fault_recovery_time_s", "max_deviation_m", "rmse", "chattering_N_per_s",
            "saturation_fraction", "fault_estimation"}
    assert keys <= set(paper_pid.metrics)
    assert paper_pid.metrics["steps"] == 30000 and len(paper_pid.t) == 30000


def test_batch_of_identical_scenarios_equals_the_single_run():
    s = load_scenario(CONTROLLER, duration=3.0)
    single = simulate(s)
    batch = simulate_batch([s] * 4, workers=1, vectorize=True)
    for m in batch:
        for key in ("settling_time_s", "fault_recovery_time_s", "max_deviation_m",
                    "saturation_fraction", "status", "steps"):
            assert m[key] == single.metrics[key], key
        np.testing.assert_allclose(m["chattering_N_per_s"], single.metrics["chattering_N_per_s"],
                                   rtol=1e-12)
        for ch in m["rmse"]:
            np.testing.assert_allclose(m["rmse"][ch], single.metrics["rmse"][ch], rtol=1e-12)


def test_batch_trajectories_equal_the_single_run_bit_for_bit():
    from aerial_ftc.core.simulate import _run
    s = load_scenario(CONTROLLER, duration=1.0)
    single = simulate(s)
    batch = _run([s, s, s], batch=True, record=True, chunk=100)
    for r in batch:
        for key in ("state", "measured", "command", "u", "thrust", "saturated"):
            np.testing.assert_array_equal(r.series[key], single.series[key], err_msg=key)


def test_batch_of_different_runs_equals_each_run_alone_and_splits_over_workers():
    base = load_scenario(CONTROLLER, duration=2.0)
    runs = [base.with_overrides(seed=k) for k in (1, 2, 3)]
    runs.append(base.with_overrides(plant={"model": "quadrotor", "mass": 1.3}))
    alone = [simulate(s).metrics for s in runs]
    one_process = simulate_batch(runs, workers=1, vectorize=True)
    two_processes = simulate_batch(runs, workers=2, vectorize=True)
    for a, b, c in zip(alone, one_process, two_processes):
        assert a["settling_time_s"] == b["settling_time_s"] == c["settling_time_s"]
        assert b["rmse"] == c["rmse"]
        np.testing.assert_allclose(list(a["rmse"].values()), list(b["rmse"].values()), rtol=1e-12)
    assert one_process[0]["rmse"] != one_process[1]["rmse"]     # seeds really differ


def test_a_small_batch_flies_its_runs_alone_with_the_vectorized_batchs_numbers():
    from aerial_ftc.core.simulate import VECTORIZE_MIN_RUNS
    base = load_scenario(CONTROLLER, duration=1.5)
    runs = [base.with_overrides(seed=k) for k in (1, 2)]
    runs.append(base.with_overrides(faults=[{"channel": "rotor_1", "profile": "stuck",
                                             "start": 0.5, "lift": 0.0}]))
    done = []
    small = simulate_batch(runs, workers=1, progress=done.append)
    vectorized = simulate_batch(runs, workers=1, vectorize=True)
    assert [m["batch_size"] for m in small] == [1, 1, 1]             # each run alone
    assert [m["batch_size"] for m in vectorized] == [3, 3, 3]
    assert [m["status"] for m in small] == [m["status"] for m in vectorized] == [
        "ok", "ok", "diverged"]
    for a, b in zip(small, vectorized):
        assert a["diverged_at_s"] == b["diverged_at_s"]
        assert a["settling_time_s"] == b["settling_time_s"]
        for key in ("rmse", "iae"):
            np.testing.assert_allclose(list(a[key].values()), list(b[key].values()), rtol=1e-12)
    # the progress of the runs one after another: rising to the whole batch
    assert done == sorted(done) and done[-1] == 1.0 and len(done) >= 3
    # vectorized, where every run ended early (both lose the rotor and diverge): all done
    lost = [runs[2].with_overrides(duration=1.0)] * 2
    done.clear()
    assert [m["status"] for m in simulate_batch(lost, workers=1, vectorize=True,
                                                progress=done.append)] == ["diverged"] * 2
    assert done == sorted(done) and done[-1] == 1.0
    # more processes than runs: a process a run
    assert len(simulate_batch(runs[:2], workers=4)) == 2
    # from VECTORIZE_MIN_RUNS runs a share on, vectorized by default; never when told not to
    enough = [base.with_overrides(duration=0.2, seed=k) for k in range(VECTORIZE_MIN_RUNS)]
    assert {m["batch_size"] for m in simulate_batch(enough, workers=1)} == {VECTORIZE_MIN_RUNS}
    assert {m["batch_size"] for m in simulate_batch(enough, workers=1, vectorize=False)} == {1}


def test_a_dead_rotor_is_reported_as_diverged_not_raised():
    s = load_scenario(CONTROLLER, duration=4.0).with_overrides(
        faults=[{"channel": "rotor_1", "profile": "stuck", "start": 2.0, "lift": 0.0}])
    r = simulate(s)
    assert r.status is Status.DIVERGED
    assert r.metrics["status"] == "diverged"
    assert 2.0 < r.metrics["diverged_at_s"] < 4.0
    assert len(r.t) < s.steps               # the run stopped
    batch = simulate_batch([s, load_scenario(CONTROLLER, duration=4.0)], workers=1,
                           vectorize=True)
    assert [m["status"] for m in batch] == ["diverged", "ok"]
    assert batch[0]["diverged_at_s"] == r.metrics["diverged_at_s"]


def test_decoupled_plant_runs_the_pid():
    s = load_scenario(CONTROLLER, duration=5.0, controller={"type": "pid"}).with_overrides(
        plant={"model": "decoupled"})
    r = simulate(s)
    assert r.status is Status.OK
    assert r.series["command"].shape == (5000, 6)
    assert all(r.metrics["settling_time_s"][ch] < 3.0 for ch in CHANNELS)
    assert r.metrics["chattering_N_per_s"] is None


def test_core_imports_without_ros():
    code = """
import importlib.abc, pkgutil, sys
class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if (name.split('.')[0] in ('rclpy', 'rosbags', 'rosidl_runtime_py')
                or name.split('.')[0].endswith('_msgs')):
            raise ImportError('ROS is unimportable in this test: ' + name)
sys.meta_path.insert(0, NoRos())
import aerial_ftc.core
for mod in pkgutil.walk_packages(aerial_ftc.core.__path__, 'aerial_ftc.core.'):
    importlib.import_module(mod.name)
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate
print(simulate(load_scenario(sys.argv[1], duration=0.5)).status.value)
"""
    out = subprocess.run([sys.executable, "-c", code, str(CONTROLLER)], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_a_diverged_run_keeps_its_series_up_to_the_divergence_whatever_the_chunk():
    from aerial_ftc.core.simulate import _run
    s = load_scenario(CONTROLLER, duration=4.0, faults=[
        {"channel": "rotor_1", "profile": "stuck", "start": 1.0, "lift": 0.0}])
    runs = [_run([s], batch=False, record=True, chunk=c)[0] for c in (1, 50, 1000)]
    at = runs[0].metrics["diverged_at_s"]
    assert runs[0].status in (Status.DIVERGED, Status.LOST) and 1.0 < at < 4.0
    for r in runs:
        assert r.metrics["diverged_at_s"] == at
        assert len(r.t) == len(r.series["state"]) == round(at / s.dt)
        np.testing.assert_array_equal(r.series["state"], runs[0].series["state"])
