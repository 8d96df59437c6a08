"""The mocap bridge's estimator, the synthetic streams and the thrust curve (no ROS)."""

import math
from pathlib import Path

import numpy as np
import pytest

from aerial_ftc.core.estimator import EstimatorConfig, PoseEstimator
from aerial_ftc.core.loop import Status
from aerial_ftc.core.motors import ThrustCurve
from aerial_ftc.core.rotations import qangle, quaternion_from_euler, y_up, z_up
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.sensors import MocapSensor, StreamConfig, stream_errors
from aerial_ftc.core.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"


@pytest.fixture(scope="module")
def manoeuvre():
    """The true states of the paper's manoeuvre (the first 6 s: approach, then the fault)."""
    s = load_scenario(CONTROLLER, duration=6.0)
    return simulate(s).series["state"], s.dt


@pytest.mark.parametrize("hz", [100.0, 240.0])
def test_estimates_on_noisy_streams_are_within_the_stated_errors(manoeuvre, hz):
    """docs/hardware.md: velocity RMSE <= 0.05 m/s (3-D), body rates from the gyro within
    0.03 rad/s, from the poses alone within 0.7 rad/s; velocity delay about 30 ms."""
    truth, dt = manoeuvre
    stream = StreamConfig(mocap_hz=hz)
    est = EstimatorConfig(latency_s=stream.latency_s)
    for seed in (1, 2):
        gyro = stream_errors(truth, dt, stream, est, seed, use_gyro=True)
        pose_only = stream_errors(truth, dt, stream, est, seed, use_gyro=False)
        assert gyro["velocity_rmse"] <= 0.05 and pose_only["velocity_rmse"] <= 0.05
        assert gyro["rate_rmse"] <= 0.03
        assert 0.1 < pose_only["rate_rmse"] <= 0.7          # noisier than a gyro by far, as stated
        assert gyro["position_rmse"] <= 0.002
        assert 0.01 <= gyro["delay_s"] <= 0.04


def _track(e, t0, n, v, dt=1 / 120, start=(0.0, 0.0, 1.0), q=(0.0, 0.0, 0.0, 1.0)):
    """n samples of a constant-velocity track; returns the statuses."""
    return [e.pose(t0 + i * dt, [s + (t0 + i * dt) * vi for s, vi in zip(start, v)], q)
            for i in range(n)]


def test_a_pose_jump_is_flagged_not_differentiated_and_recovered_from():
    e = PoseEstimator(EstimatorConfig(recover_samples=5))
    v = (0.5, 0.0, 0.0)
    _track(e, 0.0, 240, v)
    assert np.allclose(e.x[:, 1], v, atol=0.05)
    # the tracker swaps bodies: the next poses are 0.8 m away
    statuses = _track(e, 2.0, 5, v, start=(0.8, 0.0, 1.0))
    assert statuses[:4] == ["jump"] * 4 and statuses[4] == "recovered"
    assert e.counts["jump"] == 5 and e.counts["recovered"] == 1
    # held back, never differentiated: no 0.8 m / 8 ms = 100 m/s spike at any point
    assert abs(e.x[0, 1] - 0.5) < 0.1
    assert abs(e.x[0, 0] - (0.8 + (2.0 + 4 / 120) * 0.5)) < 1e-9        # restarted at the new place


def test_an_isolated_outlier_is_dropped_and_the_track_continues():
    e = PoseEstimator()
    _track(e, 0.0, 120, (0.2, 0.0, 0.0))
    assert e.pose(1.0, [5.0, 5.0, 5.0], (0.0, 0.0, 0.0, 1.0)) == "jump"
    assert _track(e, 1.0 + 1 / 120, 10, (0.2, 0.0, 0.0)) == ["ok"] * 10
    assert abs(e.x[0, 1] - 0.2) < 0.05


def test_out_of_order_and_repeated_stamps_are_dropped():
    e = PoseEstimator()
    _track(e, 0.0, 10, (0.0, 0.0, 0.0))
    t = e.t
    assert e.pose(t, [0.0, 0.0, 1.0], (0.0, 0.0, 0.0, 1.0)) == "out_of_order"
    assert e.pose(t - 0.01, [0.0, 0.0, 1.0], (0.0, 0.0, 0.0, 1.0)) == "out_of_order"
    assert e.t == t and e.counts["out_of_order"] == 2


def test_y_up_input_gives_the_same_state_as_z_up():
    rng = np.random.default_rng(4)
    a, b = PoseEstimator(), PoseEstimator()
    for i in range(60):
        t = i / 120
        p = (0.3 * t, -0.2 + 0.1 * t, 1.0 + 0.05 * t)
        q = quaternion_from_euler(0.1 * math.sin(t), -0.05, 0.3 + 0.2 * t)
        p = tuple(v + 0.001 * rng.standard_normal() for v in p)
        a.pose(t, p, q)
        b.pose(t, *z_up(*y_up(p, q)))         # what Motive would send, converted back
    sa, sb = a.state(), b.state()
    for x, y in zip(sa[1:5], sb[1:5]):
        np.testing.assert_allclose(x, y, atol=1e-12)


def test_motive_y_up_axes_map_to_enu():
    """Motive Y-up: y is height, z toward the viewer; ENU: z is height, x unchanged."""
    p, q = z_up((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    assert p == (1.0, -3.0, 2.0) and q == (0.0, 0.0, 0.0, 1.0)
    # a yaw of the body about Motive's up axis (y) is a yaw about ENU's up axis (z)
    yaw = 0.4
    _, q = z_up((0.0, 0.0, 0.0), (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)))
    assert qangle(q, quaternion_from_euler(0.0, 0.0, yaw)) < 1e-12


def test_estimator_settings_are_checked():
    with pytest.raises(ValueError, match="accel_psd must be > 0"):
        PoseEstimator(EstimatorConfig(accel_psd=0.0))
    with pytest.raises(ValueError, match="recover_samples must be >= 1"):
        PoseEstimator(EstimatorConfig(recover_samples=0))


def test_the_thrust_curve_inverts_and_clips():
    curve = ThrustCurve(lift_max=7.0, factor=0.8, idle=0.05)
    for u in np.linspace(0.05, 1.0, 20):
        assert curve.command(curve.lift(u)) == pytest.approx(u, abs=1e-12)
    assert curve.command(0.0) == 0.05 and curve.command(100.0) == 1.0
    linear = ThrustCurve(lift_max=10.0, factor=0.0, idle=0.0)
    assert linear.command(2.5) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="factor must be in"):
        ThrustCurve(factor=1.5).check()


def test_the_closed_loop_through_mocap_and_gyro_reaches_the_band():
    """plant -> 120 Hz mocap (1 mm, 0.5 deg, 5 ms) + 500 Hz gyro -> estimator -> observer +
    controller at 120 Hz: the 2 cm band within 2.5 s (the full run is in docs/hardware.md)."""
    s = load_scenario(CONTROLLER, duration=8.0)
    r = simulate(s, sensor=MocapSensor())
    assert r.status is Status.OK
    assert max(r.metrics["settling_time_s"][c] for c in "xyz") <= 2.5
    assert r.metrics["max_deviation_m"][0] < 0.02                # the 7 s fault
    assert r.metrics["mocap"]["estimator"]["accepted"] >= 8 * 120 - 2
