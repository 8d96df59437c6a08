"""The mocap bridge over topics: synthetic streams in, state out; stream health; the closed loop."""

import math
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import kept_real_time, level_descent
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from aerial_ftc.core.rotations import quaternion_from_euler, y_up
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import Status
from aerial_ftc.nodes import convert
from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS, MocapBridgeNode

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
V = (0.4, -0.3, 0.1)          # the probe's trajectory: constant velocity, turning slowly in yaw
YAW_RATE = 0.5


def truth(t):
    p = (0.1 + V[0] * t, 0.2 + V[1] * t, 1.0 + V[2] * t)
    return p, quaternion_from_euler(0.0, 0.0, YAW_RATE * t)


def pose_msg(t, p, q):
    msg = PoseStamped()
    msg.header.stamp, msg.header.frame_id = convert.stamp(t), "mocap"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = q
    return msg


def start_bridge(bench, namespace="", **params):
    """The bridge, fed by a probe; the probe's streams run faster than real time (as a replay
    at a higher rate), so the check of stamps ahead of the clock is off unless a test sets it."""
    params = {"max_stamp_lead_s": 1e6, **params}
    node = bench.add(MocapBridgeNode(context=bench.context, namespace=namespace,
                                     parameter_overrides=[Parameter(k, value=v)
                                                          for k, v in params.items()]))
    prefix = f"/{namespace}/" if namespace else ""
    bench.listen(Odometry, f"{prefix}state")
    poses = bench.publisher(PoseStamped, f"{prefix}mocap/pose", SENSOR_QOS)
    imu = bench.publisher(Imu, f"{prefix}imu/data", SENSOR_QOS)
    bench.connected(poses)
    if params.get("use_imu", True):
        bench.connected(imu)
    return node, poses, imu


def feed(bench, pub, msg, topic="state", more=1):
    """Publish one sample and spin until the bridge has answered it (best effort, depth 10:
    a probe that publishes faster than the bridge takes would drop samples)."""
    n = len(bench.received[topic])
    pub.publish(msg)
    return bench.spin_until(lambda: len(bench.received[topic]) >= n + more, timeout=10.0)


def errors(states, t_end):
    """Velocity (world) and yaw-rate errors of the last state."""
    msg = states[-1]
    tw = msg.twist.twist
    q = msg.pose.pose.orientation
    from aerial_ftc.core.rotations import qrotate
    v_world = qrotate((q.x, q.y, q.z, q.w), (tw.linear.x, tw.linear.y, tw.linear.z))
    return np.subtract(v_world, V), tw.angular.z - YAW_RATE


@pytest.mark.parametrize("hz", [100.0, 240.0])
def test_the_bridge_turns_a_noisy_stream_into_state_at_the_mocap_rate(bench, hz):
    rng = np.random.default_rng(7)
    _, poses, imu = start_bridge(bench)
    n, k_gyro = int(2 * hz), 0
    for k in range(n):
        t = k / hz
        while k_gyro / 500.0 <= t:              # the gyro at 500 Hz, 0.01 rad/s
            m = Imu()
            m.header.stamp = convert.stamp(k_gyro / 500.0)
            m.angular_velocity.z = YAW_RATE + 0.01 * rng.standard_normal()
            imu.publish(m)
            bench.executor.spin_once(timeout_sec=0.002)
            k_gyro += 1
        p, q = truth(t)
        assert feed(bench, poses, pose_msg(t, [v + 0.001 * rng.standard_normal() for v in p], q))
    states = bench.received["state"]
    assert len(states) == n                       # one state per pose, at the mocap rate
    dv, dr = errors(states, 2.0)
    assert np.linalg.norm(dv) < 0.05 and abs(dr) < 0.03
    last = states[-1]
    assert last.header.frame_id == "world" and last.child_frame_id == "base_link"
    assert convert.seconds(last.header.stamp) == pytest.approx((n - 1) / hz, abs=1e-6)
    cov = np.array(last.pose.covariance).reshape(6, 6)
    assert (np.diag(cov) > 0).all() and np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    assert (np.diag(np.array(last.twist.covariance).reshape(6, 6)) > 0).all()


def _diagnostics(bench, level):
    return [(time.monotonic(), st.message) for a in bench.received["/diagnostics"]
            for st in a.status if st.level == level and st.name.startswith("mocap_bridge")]


def test_a_dropout_longer_than_the_timeout_is_reported_stale_within_one_timeout(bench):
    timeout = 0.2
    bench.listen(DiagnosticArray, "/diagnostics")
    _, poses, _ = start_bridge(bench, timeout_s=timeout)
    for k in range(20):
        assert feed(bench, poses, pose_msg(k / 100, *truth(k / 100)))
    bench.received["/diagnostics"].clear()
    last_pose = time.monotonic()
    assert bench.spin_until(lambda: _diagnostics(bench, DiagnosticStatus.STALE),
                            timeout=3 * timeout)
    when, message = _diagnostics(bench, DiagnosticStatus.STALE)[0]
    assert timeout <= when - last_pose          # never before the timeout (later when busy)
    assert "mocap stale" in message
    n = len(bench.received["state"])
    bench.spin_until(lambda: False, timeout=0.2)
    # stale: no state, so the controller fails safe
    assert len(bench.received["state"]) == n


def test_a_pose_jump_is_flagged_and_not_differentiated(bench):
    bench.listen(DiagnosticArray, "/diagnostics")
    node, poses, _ = start_bridge(bench, use_imu=False, recover_samples=5)
    for k in range(100):
        assert feed(bench, poses, pose_msg(k / 100, *truth(k / 100)))
    # a tracking swap: the body is suddenly 1 m away
    p, q = truth(1.0)
    poses.publish(pose_msg(1.0, (p[0] + 1.0, p[1], p[2]), q))
    assert bench.spin_until(lambda: _diagnostics(bench, DiagnosticStatus.ERROR))
    assert "pose jump" in _diagnostics(bench, DiagnosticStatus.ERROR)[-1][1]
    assert len(bench.received["state"]) == 100        # the jump made no state
    for k in range(101, 110):                          # the true track goes on
        assert feed(bench, poses, pose_msg(k / 100, *truth(k / 100)))
    speeds = [math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)
              for m in bench.received["state"]]
    assert max(speeds[50:]) < 1.0                      # never 1 m / 10 ms = 100 m/s
    assert node.estimator.counts["jump"] == 1


def test_y_up_poses_give_the_same_state_as_z_up(bench):
    _, z_poses, _ = start_bridge(bench, namespace="enu", use_imu=False)
    _, y_poses, _ = start_bridge(bench, namespace="motive", use_imu=False, frame="y_up")
    for k in range(50):
        t = k / 120
        p, q = truth(t)
        assert feed(bench, z_poses, pose_msg(t, p, q), "/enu/state")
        assert feed(bench, y_poses, pose_msg(t, *y_up(p, q)), "/motive/state")
    for a, b in zip(bench.received["/enu/state"], bench.received["/motive/state"]):
        pa, pb = a.pose.pose, b.pose.pose
        np.testing.assert_allclose([pa.position.x, pa.position.y, pa.position.z,
                                    pa.orientation.z, pa.orientation.w],
                                   [pb.position.x, pb.position.y, pb.position.z,
                                    pb.orientation.z, pb.orientation.w], atol=1e-9)
        np.testing.assert_allclose([a.twist.twist.linear.x, a.twist.twist.angular.z],
                                   [b.twist.twist.linear.x, b.twist.twist.angular.z], atol=1e-9)


def test_the_closed_loop_over_topics_reaches_the_band(domain_id, tmp_path):
    """plant (real time) -> mocap_simulator (120 Hz, 1 mm, 0.5 deg, 5 ms; gyro 500 Hz) ->
    mocap_bridge -> fault_observer + anftsm_controller -> plant, on the wall clock; its bag
    reports the same."""
    from aerial_ftc.flight import run_mocap_loop
    from aerial_ftc.report import read_run
    s = load_scenario(CONTROLLER, duration=2.8)
    r = run_mocap_loop(s, domain_id=domain_id, bag=tmp_path / "bag")
    assert r.status is Status.OK and not r.metrics["mocap"]["failsafe"]
    # how the loop flies depends on this machine keeping real time: once, on a busy fresh
    # clone, 2,433 of 2,800 steps came late (every answer after the next step) and it had not
    # settled at 2.8 s. The band is asserted where real time was kept (nine steps in ten)
    if kept_real_time(r.metrics):
        assert max(r.metrics["settling_time_s"][c] for c in "xyz") <= 2.5, \
            r.metrics["mocap"]["deadlines"]
    assert np.abs(r.series["state"][:, 3:5]).max() < 0.5 * np.pi      # upright whatever the load
    # at the mocap rate (an answer per frame, not per 1 kHz step); on a machine too busy to
    # keep real time some frames go unanswered (301 of 336 once, with both cores busy three
    # times over), so the lower bound is most of the frames, not all
    frames = 120 * 2.8
    assert 0.75 * frames <= r.metrics["messages"]["command"] <= 1.05 * frames
    assert r.recording["messages"]["/mocap/pose"] >= 0.75 * frames
    reported = read_run(tmp_path / "bag").metrics
    assert ({k: v for k, v in reported.items() if k != "mocap"}
            == {k: v for k, v in r.metrics.items() if k != "mocap"})


def test_fly_runs_bridge_observer_and_controller_and_commands_the_motors(bench, domain_id,
                                                                          tmp_path):
    """`aerial-ftc fly --config config/fly.yaml`, no plant: mocap poses and a gyro in, rotor
    lifts and normalized motor commands out; stale mocap takes it to the failsafe; Ctrl-C."""
    import os
    import signal
    import subprocess
    import sys

    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    bag = tmp_path / "flight"
    proc = subprocess.Popen([sys.executable, "-m", "aerial_ftc", "fly",
                             "--config", str(ROOT / "config" / "fly.yaml"), "--bag", str(bag),
                             "--ros-args", "-r", "mocap/pose:=/vrpn_mocap/qdrone/pose"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            # as from a terminal: a suite started in the background (nohup, &)
                            # ignores SIGINT, and a child inherits that
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            process_group=0)        # its own group: Ctrl-C reaches all of it
    try:
        bench.listen(Float64MultiArray, "motor_commands")
        bench.listen(JointState, "rotor_lifts")
        poses = bench.publisher(PoseStamped, "/vrpn_mocap/qdrone/pose", SENSOR_QOS)     # remapped
        imu = bench.publisher(Imu, "imu/data", SENSOR_QOS)
        assert bench.spin_until(lambda: (poses.get_subscription_count() >= 2
                                         and imu.get_subscription_count() >= 2),
                                timeout=20.0), "the bridge and the recorder never subscribed"
        # both of the probe's readers matched before the first pose, so it hears every message
        # of both (one matched later on a busy machine missed the first answers of the other)
        readers = [sub for sub in bench.probe.subscriptions
                   if sub.topic_name in ("/motor_commands", "/rotor_lifts")]
        assert len(readers) == 2
        assert bench.spin_until(lambda: all(r.get_publisher_count() >= 1 for r in readers),
                                timeout=15.0)
        t0 = 1_700_000_000.0                  # wall-clock stamps, as a real mocap sends them
        for k in range(120):
            m = Imu()
            m.header.stamp = convert.stamp(t0 + k / 120)
            imu.publish(m)
            poses.publish(pose_msg(t0 + k / 120, (0.0, 0.0, 0.3 + 0.001 * k), (0.0, 0.0, 0.0, 1.0)))
            bench.spin_until(lambda: False, timeout=1 / 120)
        assert bench.spin_until(lambda: len(bench.received["motor_commands"]) >= 60, timeout=30.0)
        # one motor command per rotor_lifts: the two reach the probe from two nodes, so at any
        # instant one can be a message ahead (114 against 115 once on a quiet fresh clone), and
        # the failsafe keeps both flowing: they are compared at an instant they agree, which a
        # dropped or doubled command would never give
        assert bench.spin_until(lambda: len(bench.received["rotor_lifts"])
                                == len(bench.received["motor_commands"]), timeout=30.0)
        commands = [list(m.data) for m in bench.received["motor_commands"]]
        assert all(len(c) == 4 and all(0.05 <= u <= 1.0 for u in c) for c in commands)
        # the mocap stops: within the state timeout, the failsafe's level descent (its thrust
        # within 0.95-1.05 m g; the torques bring the attitude predicted from the last state
        # level: core/failsafe.py)
        # The failsafe's lifts are stamped with the controller's clock (now), past every pose's
        # stamp; those that answer a pose carry its stamp (a busy machine may still be answering
        # poses queued before the mocap stopped: they are not the failsafe's)
        last_pose = t0 + 119 / 120

        def failsafe_lifts():
            return [m for m in bench.received["rotor_lifts"]
                    if convert.seconds(m.header.stamp) > last_pose + 0.5]
        assert bench.spin_until(lambda: len(failsafe_lifts()) > 5, timeout=30.0)
        assert all(level_descent(m.effort, 0.95, spread=math.inf) for m in failsafe_lifts())
    finally:
        os.killpg(proc.pid, signal.SIGINT)        # as a terminal: the bag writer gets it too
        try:
            # a guard against a hang, not a deadline: a loaded 2-core machine took over 30 s
            out = proc.communicate(timeout=120)[0]
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGUSR1)            # its stacks, for the report below
            time.sleep(2.0)
            proc.kill()                     # never leave it running
            out = proc.communicate()[0]
            raise AssertionError("aerial-ftc fly did not exit within 120 s of SIGINT; its "
                                 "stacks:\n" + out[-6000:]) from None
    assert proc.returncode == 1, out        # the failsafe took over during the flight
    assert "Traceback" not in out, out
    # the flight's bag reports on the bridge's state: it ended in the failsafe
    from aerial_ftc.report import read_run
    run = read_run(bag)
    assert run.status is Status.FAILSAFE and "state stale" in run.metrics["status_reason"]
    # best effort: a pose may drop (more of them on a busy machine), and the flight spans the
    # poses it measured: the 1 s of stamps sent, less those dropped at its ends (0.79 s once, on a
    # fresh clone's suite beside other work on both cores)
    measured = run.metrics["messages"]["measured"]
    assert run.metrics["backend"] == "flight" and 60 <= measured <= 120
    assert (measured - 1) / 120 - 0.02 <= run.metrics["steps"] * run.scenario.dt <= 1.1
