"""The whole ROS system in one process: lockstep over real topics."""

from pathlib import Path

import numpy as np

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import Status, simulate
from aerial_ftc.launcher import run_ros

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
OBSERVER = ROOT / "config" / "scenarios" / "paper_observer.yaml"


def test_short_run_reaches_the_target_and_equals_the_core(domain_id):
    s = load_scenario(CONTROLLER, duration=2.5)
    ros = run_ros(s, domain_id=domain_id)
    core = simulate(s)
    assert ros.status is Status.OK
    assert all(ros.metrics["settling_time_s"][c] <= 2.0 for c in "xyz")
    assert (ros.metrics["messages"]["command"] == s.steps
            and ros.metrics["messages"]["state"] == s.steps)
    # the same trajectory: the Odometry round trip rounds the last bits, nothing more
    np.testing.assert_allclose(ros.series["state"], core.series["state"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ros.series["rho_hat"], core.series["rho_hat"], rtol=0, atol=1e-9)
    assert ros.metrics["settling_time_s"] == core.metrics["settling_time_s"]


def test_lockstep_runs_are_identical(domain_id):
    s = load_scenario(CONTROLLER, duration=0.5)
    a = run_ros(s, domain_id=domain_id)
    b = run_ros(s, domain_id=domain_id)
    for key in ("state", "measured", "command", "rho", "rho_hat", "d_hat", "sliding_surface"):
        np.testing.assert_array_equal(a.series[key], b.series[key], err_msg=key)


def test_observer_rho_hat_rises_after_the_fault_appears_in_the_plant(domain_id):
    s = load_scenario(OBSERVER, duration=6.5)
    r = run_ros(s, domain_id=domain_id)
    rho_hat, t = r.series["rho_hat"], r.t
    assert rho_hat[t < 5.0, 0].max() < 0.05
    assert abs(rho_hat[(t > 5.6) & (t < 6.5), 0].mean() - 0.5) < 0.05     # eq. (32): 0.5 from 5 s


def test_divergence_over_ros_is_reported_where_the_core_reports_it(domain_id):
    """One divergence check for both backends (core.simulate.healthy): a dead rotor."""
    s = load_scenario(CONTROLLER, duration=6.0).with_overrides(
        faults=[{"channel": "rotor_1", "profile": "stuck", "start": 3.0, "lift": 0.0}])
    ros, core = run_ros(s, domain_id=domain_id), simulate(s)
    assert ros.status is core.status and core.status in (Status.DIVERGED, Status.LOST)
    assert ros.metrics["diverged_at_s"] == core.metrics["diverged_at_s"]
    assert f"at t = {core.metrics['diverged_at_s']:.3f} s" in ros.metrics["status_reason"]
    assert len(ros.t) == round(core.metrics["diverged_at_s"] / s.dt)


def test_a_participant_that_never_answers_ends_the_launcher_run_with_timeout(domain_id,
                                                                             monkeypatch):
    """The plant's step timeout is a timer: the launcher's executor must run it."""
    from aerial_ftc.nodes.fault_injector import FaultInjectorNode
    monkeypatch.setattr(FaultInjectorNode, "on_clock", lambda self, stamp: None)
    s = load_scenario(CONTROLLER, duration=0.5)
    # generous: the others answer in time even on a busy machine; only the injector never does
    r = run_ros(s, domain_id=domain_id, step_timeout_s=3.0)
    assert r.status is Status.TIMEOUT
    assert "no answer from fault_injector within 3 s" in r.metrics["status_reason"]
