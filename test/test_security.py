"""Secure flight (docs/security.md): what another participant on the ROS graph sends cannot make
a flying vehicle unsafe."""

from pathlib import Path

import pytest
from conftest import kept_real_time
from rclpy.parameter import Parameter

from aerial_ftc.flight import flight_nodes

ROOT = Path(__file__).resolve().parent.parent
FLY = ROOT / "config" / "fly.yaml"


def test_nothing_is_tunable_in_flight(bench):
    """`fly`'s nodes have no parameter services: a SetParameters from the graph (the attack
    that retuned attitude.lambda x 100 and climbed to 40 m) has nobody to reach."""
    nodes = [bench.add(n) for n in flight_nodes(FLY, bench.context)]
    assert [n.get_name() for n in nodes] == ["mocap_bridge", "fault_observer",
                                             "anftsm_controller", "motor_commands"]
    for node in nodes:
        services = {s.srv_name for s in node.services}
        assert not any("parameter" in name for name in services), (node.get_name(), services)
    # in simulation the same controller stays tunable (docs/ros.md, "Parameters")
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.nodes.anftsm_controller import ControllerNode
    sim = ControllerNode(load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml"),
                         context=bench.context)
    bench.add(sim)
    assert any(s.srv_name.endswith("/set_parameters") for s in sim.services)
    assert sim.set_parameters([Parameter("attitude.lambda", value=[31.0, 30.0, 15.0])])[0]\
        .successful


def _controller(bench, **params):
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.nodes.anftsm_controller import ControllerNode
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml")
    return bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))


def _pose(x, y, z):
    from geometry_msgs.msg import PoseStamped
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    msg.pose.orientation.w = 1.0
    return msg


def _errors(bench):
    from diagnostic_msgs.msg import DiagnosticStatus
    return [st.message for a in bench.received["/diagnostics"] for st in a.status
            if st.level == DiagnosticStatus.ERROR]


def test_a_reference_outside_the_flights_box_or_too_far_a_step_is_refused(bench):
    """The attack: a latched `reference` at (20, 0, 0.3) flew the vehicle towards x = 20."""
    from diagnostic_msgs.msg import DiagnosticArray
    node = _controller(bench, reference_source="topic", reference_min=[-2.0, -2.0, 0.2],
                       reference_max=[2.0, 2.0, 2.0], reference_max_step_m=1.0)
    bench.listen(DiagnosticArray, "/diagnostics")
    start = tuple(node.reference(0.0))
    node.on_reference(_pose(20.0, 0.0, 0.3))
    node.on_reference(_pose(0.0, 0.0, 0.05))          # below the floor
    assert node.setpoint is None and tuple(node.reference(0.0)) == start
    node.on_reference(_pose(-1.5, 1.5, 1.9))           # in the box, 2.2 m from the target
    assert node.setpoint is None
    node.on_reference(_pose(0.5, 0.3, 0.8))            # in the box, a step of 0.6 m
    assert node.setpoint[:3] == (0.5, 0.3, 0.8)
    assert node.refused["reference"] == 3               # each refusal counted, on /diagnostics
    assert bench.spin_until(lambda: len([e for e in _errors(bench) if "reference rejected"
                                         in e]) >= 1, timeout=10.0)
    said = " ".join(_errors(bench))
    assert "outside the flight's box" in said and "x 20 not in [-2, 2]" in said


def test_a_box_with_min_above_max_is_refused_at_start(bench):
    with pytest.raises(ValueError, match="min <= max"):
        _controller(bench, reference_min=[0.0, 0.0, 3.0], reference_max=[1.0, 1.0, 2.0])


def test_a_non_finite_command_never_leaves_the_controller(bench):
    """A control law that gives NaN (whatever made it) sends the failsafe's equal lifts, and
    the law starts again from the next state."""
    import math

    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    from aerial_ftc.nodes import convert
    node = _controller(bench, state_timeout_s=0.0)
    bench.listen(JointState, "rotor_lifts")
    bench.listen(DiagnosticArray, "/diagnostics")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    update, resets = node.controller.update, []
    node.controller.update = lambda *a: [math.nan] * 4
    node.controller.reset = lambda: resets.append(True)
    lifts = bench.answer(pub, convert.odometry(convert.stamp(0.0), [0.0, 0.0, 0.5] + [0.0] * 9),
                         "rotor_lifts")
    assert list(lifts.effort) == pytest.approx(node.failsafe_lifts) and resets   # level: equal
    assert node.ever_failsafe
    node.controller.update = update
    lifts = bench.answer(pub, convert.odometry(convert.stamp(0.001), [0.0, 0.0, 0.5] + [0.0] * 9),
                         "rotor_lifts")
    assert all(math.isfinite(v) for v in lifts.effort)
    assert bench.spin_until(lambda: any("non-finite command" in e for e in _errors(bench)),
                            timeout=10.0)


def _bridge(bench, **params):
    """The bridge with a probe's pose stream on mocap/pose (no gyro); returns (node, poses)."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry

    from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS, MocapBridgeNode
    params = {"use_imu": False, **params}
    node = bench.add(MocapBridgeNode(context=bench.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))
    bench.listen(Odometry, "state")
    poses = bench.publisher(PoseStamped, "mocap/pose", SENSOR_QOS)
    bench.connected(poses)
    return node, poses


def _gyro_bridge(bench, **params):
    """The bridge with a probe's pose stream and gyro (imu/data); returns (node, poses, imu)."""
    from sensor_msgs.msg import Imu

    from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS
    node, poses = _bridge(bench, use_imu=True, **params)
    imu = bench.publisher(Imu, "imu/data", SENSOR_QOS)
    bench.connected(imu)
    return node, poses, imu


def _rates(t, roll_rate):
    from sensor_msgs.msg import Imu

    from aerial_ftc.nodes import convert
    msg = Imu()
    msg.header.stamp = convert.stamp(t)
    msg.angular_velocity.x = roll_rate
    msg.orientation.w = 1.0
    return msg


def _gyro_taken(bench, node, pub, msg):
    """Publish a gyro sample and spin until the bridge has handled it (taken or refused)."""
    def handled():
        return node.estimator.gyro_t, sum(v for k, v in node.refused.items() if "imu" in k)
    before = handled()
    pub.publish(msg)
    return bench.spin_until(lambda: handled() != before, timeout=10.0)


def _at(t, x=0.0):
    msg = _pose(x, 0.0, 0.5)
    from aerial_ftc.nodes import convert
    msg.header.stamp = convert.stamp(t)
    return msg


def _feed(bench, pub, msg):
    n = len(bench.received["state"])
    pub.publish(msg)
    return bench.spin_until(lambda: len(bench.received["state"]) > n, timeout=10.0)


def test_poses_stamped_ahead_of_the_clock_are_refused_and_cannot_walk_it_away(bench):
    """The attacks: poses stamped 2.5 s ahead each (the bridge's clock ran to 1006 s and then
    dropped the real poses as out of order), and poses stamped ahead to lead the filter. The
    stream's own stamps follow the wall clock here, as a driver's do; the margin (1 s) is far
    beyond any delivery jitter, so the machine's speed does not matter."""
    import time
    node, poses = _bridge(bench, max_stamp_lead_s=1.0)
    t0 = time.monotonic()
    for _ in range(5):
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    taken = node.estimator.counts
    for k in range(1, 4):           # each 2.5 s further ahead: all refused
        poses.publish(_at(time.monotonic() - t0 + 2.5 * k, x=0.3))
    assert bench.spin_until(lambda: node.refused["ahead"] == 3, timeout=10.0)
    assert node.estimator.counts == taken
    for _ in range(5):              # the real stream goes on, its clock where it was
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    last = bench.received["state"][-1].pose.pose.position
    assert abs(last.x) < 1e-6


def test_poses_that_come_late_do_not_stop_the_prompt_poses_after_them(bench):
    """A busy start delivers the first pose late, a stall of the network a burst of poses late:
    the stream's clock is that of its prompt poses, so the poses after either are taken (with
    the clock at the least (stamp - wall time) seen, one pose 0.2 s late refused every later one
    as 0.2 s ahead, and the controller failed safe on a healthy stream)."""
    import time
    node, poses = _bridge(bench)            # max_stamp_lead_s at its default, 50 ms
    t0 = time.monotonic() - 10.0            # (stamps from t0: all positive)
    assert _feed(bench, poses, _at(time.monotonic() - t0 - 0.3))     # 0.3 s late
    # the first prompt one is 0.3 s ahead of the clock so far: refused, and the clock moves
    # there (the stream's first second); the prompt ones after it are taken
    poses.publish(_at(time.monotonic() - t0))
    assert bench.spin_until(lambda: node.refused["ahead"] == 1, timeout=10.0)
    for _ in range(5):
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    last = time.monotonic() - t0
    time.sleep(0.3)                          # the stall: these poses were captured during it
    for k in range(1, 4):
        assert _feed(bench, poses, _at(last + 0.01 * k))    # at least 0.27 s late each
    for _ in range(5):
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    assert node.refused["ahead"] == 1


def test_stamps_leading_a_little_more_each_cannot_walk_the_stream_clock(bench):
    """Each pose 40 ms further ahead of the stream's clock, within the 50 ms allowed of one: past
    its first CLOCK_LEARN_S the clock moves ahead by at most CLOCK_SLEW per second of wall time,
    so all but those that allowance covers are refused, however slow the machine."""
    import time

    from aerial_ftc.nodes.mocap_bridge import CLOCK_LEARN_S, CLOCK_SLEW
    node, poses = _bridge(bench)
    t0 = time.monotonic()
    for _ in range(5):
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    time.sleep(CLOCK_LEARN_S)                # the stream's first second is over
    assert _feed(bench, poses, _at(time.monotonic() - t0))
    def seen():
        return node.refused["ahead"] + node.estimator.counts["accepted"]
    before, start = seen(), time.monotonic()
    for k in range(1, 11):
        poses.publish(_at(time.monotonic() - t0 + 0.04 * k))
        assert bench.spin_until(lambda k=k: seen() >= before + k, timeout=10.0)
    walked = CLOCK_SLEW * (time.monotonic() - start)
    taken = 10 - node.refused["ahead"]
    assert 1 <= taken <= 1 + int(walked / 0.04)


def test_a_second_publisher_on_mocap_pose_stops_the_state(bench):
    """Poses from a second participant (the attack fed poses drifting 0.3 m/s inside the jump
    gate): while mocap/pose has two publishers no state goes out, so the controller's stale
    check takes it to its failsafe; the states come back when one is left."""
    import time

    from geometry_msgs.msg import PoseStamped

    from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS
    node, poses = _bridge(bench, max_stamp_lead_s=1e6)
    t0 = time.monotonic()
    assert _feed(bench, poses, _at(time.monotonic() - t0))
    intruder = bench.probe.create_publisher(PoseStamped, "mocap/pose", SENSOR_QOS)
    assert bench.spin_until(lambda: node.pose_sub.get_publisher_count() == 2, timeout=20.0)
    n = len(bench.received["state"])
    intruder.publish(_at(time.monotonic() - t0, x=0.3))     # its very first pose is refused
    poses.publish(_at(time.monotonic() - t0))
    assert bench.spin_until(lambda: node.refused["publishers"] == 2, timeout=10.0)
    assert len(bench.received["state"]) == n and node.sources == 2
    bench.probe.destroy_publisher(intruder)
    assert bench.spin_until(lambda: node.pose_sub.get_publisher_count() == 1, timeout=20.0)
    # the reader may still hold as many of the intruder's poses as its history keeps: that many
    # poses after it left are held back, one by one, and then the states come back
    for k in range(SENSOR_QOS.depth):
        poses.publish(_at(time.monotonic() - t0))
        assert bench.spin_until(lambda k=k: node.refused["publishers"] == 3 + k, timeout=10.0)
    assert len(bench.received["state"]) == n
    assert _feed(bench, poses, _at(time.monotonic() - t0))


def test_a_gyro_sample_stamped_in_the_future_cannot_freeze_the_rates(bench):
    """One imu/data sample stamped 1,000 s ahead, with a roll rate of 20 rad/s: taken, it would
    have had every real sample after it dropped as older, the state's rates frozen at the
    intruder's. It is refused as stamped ahead of the gyro's clock; the real samples go on."""
    import time
    node, poses, imu = _gyro_bridge(bench)
    t0 = time.monotonic()
    for _ in range(3):
        assert _gyro_taken(bench, node, imu, _rates(time.monotonic() - t0, 0.1))
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    assert _gyro_taken(bench, node, imu, _rates(time.monotonic() - t0 + 1000.0, 20.0))
    assert node.refused["imu_ahead"] == 1
    for rate in (0.2, 0.3):
        assert _gyro_taken(bench, node, imu, _rates(time.monotonic() - t0, rate))
        assert _feed(bench, poses, _at(time.monotonic() - t0))
    assert bench.received["state"][-1].twist.twist.angular.x == pytest.approx(0.3, abs=0.05)


def test_a_second_publisher_on_imu_data_stops_the_state(bench):
    """Gyro samples from a second participant: while imu/data has two publishers no gyro
    sample is taken and no state goes out (the controller fails safe, as for mocap/pose); the
    states come back when one is left and its reader's history is through."""
    import time

    from sensor_msgs.msg import Imu

    from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS
    node, poses, imu = _gyro_bridge(bench)
    t0 = time.monotonic()
    assert _gyro_taken(bench, node, imu, _rates(time.monotonic() - t0, 0.1))
    assert _feed(bench, poses, _at(time.monotonic() - t0))
    intruder = bench.probe.create_publisher(Imu, "imu/data", SENSOR_QOS)
    assert bench.spin_until(lambda: node.imu_sub.get_publisher_count() == 2, timeout=20.0)
    taken = node.estimator.gyro_t
    assert _gyro_taken(bench, node, intruder, _rates(time.monotonic() - t0, 20.0))
    assert node.refused["imu_publishers"] == 1 and node.estimator.gyro_t == taken
    n = len(bench.received["state"])
    poses.publish(_at(time.monotonic() - t0))
    assert bench.spin_until(lambda: node.refused["publishers"] == 1, timeout=10.0)
    assert len(bench.received["state"]) == n
    bench.probe.destroy_publisher(intruder)
    assert bench.spin_until(lambda: node.imu_sub.get_publisher_count() == 1, timeout=20.0)
    for _ in range(SENSOR_QOS.depth + 1):     # its reader's history, then a sample taken
        assert _gyro_taken(bench, node, imu, _rates(time.monotonic() - t0, 0.2))
    assert not node.imu_crowded and node.estimator.gyro_t != taken
    assert _feed(bench, poses, _at(time.monotonic() - t0))
    assert bench.received["state"][-1].twist.twist.angular.x == pytest.approx(0.2, abs=0.05)


@pytest.mark.parametrize("in_flight", [True, False], ids=["flight", "simulation"])
def test_a_second_publisher_on_state_is_reported_and_in_flight_fails_safe(bench, in_flight):
    """The attack: a second `state` publisher with z off by 0.5 m at 1 kHz flipped the
    vehicle. Two publishers on an input that must have one source: in flight the controller
    commands its failsafe descent while they last; in simulation it says so and goes on."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState

    from aerial_ftc.nodes import convert
    node = _controller(bench, state_timeout_s=0.0, single_source_failsafe=in_flight)
    bench.listen(JointState, "rotor_lifts")
    bench.listen(DiagnosticArray, "/diagnostics")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    hover = [0.0, 0.0, 0.5] + [0.0] * 9
    normal = bench.answer(pub, convert.odometry(convert.stamp(0.0), hover), "rotor_lifts")
    assert list(normal.effort) != pytest.approx(node.failsafe_lifts)
    intruder = bench.publisher(Odometry, "state")
    reader = node.inputs["state"]
    assert bench.spin_until(lambda: reader.get_publisher_count() == 2, timeout=20.0)
    # the intruder's very first state is caught: in flight it never acts
    hovering_off = [0.0, 0.0, 1.0] + [0.0] * 9
    lifts = bench.answer(intruder, convert.odometry(convert.stamp(0.001), hovering_off),
                         "rotor_lifts")
    assert node.failsafe is in_flight        # the level descent (core/failsafe.py), or the law
    assert (sum(lifts.effort) == pytest.approx(sum(node.failsafe_lifts), rel=1e-4)) is in_flight
    assert node.sources["state"] == 2
    assert bench.spin_until(lambda: any("2 publishers on state" in e for e in _errors(bench)),
                            timeout=10.0)
    bench.probe.destroy_publisher(intruder)
    assert bench.spin_until(lambda: reader.get_publisher_count() == 1, timeout=20.0)
    # the first state after it left may be one it left in the reader (its history holds one):
    # in flight it is not trusted; the next one is
    lifts = bench.answer(pub, convert.odometry(convert.stamp(0.002), hover), "rotor_lifts")
    assert (sum(lifts.effort) == pytest.approx(sum(node.failsafe_lifts), rel=1e-4)) is in_flight
    lifts = bench.answer(pub, convert.odometry(convert.stamp(0.003), hover), "rotor_lifts")
    assert list(lifts.effort) != pytest.approx(node.failsafe_lifts)
    assert not node.failsafe


def test_a_state_a_second_publisher_left_behind_is_not_trusted_in_flight(bench):
    """An intruder that leaves as soon as it has sent: its last state can still be in the
    reader (whose history holds one) when the count is back at one. The found attack: its
    offset state flown after it left, and the vehicle diverged 0.5 s later. The counts as each
    state arrives are given here, so the order is exact: one, two, one (the intruder gone, its
    state maybe still there: held back, as many as the reader's history keeps), one."""
    node = _controller(bench, state_timeout_s=0.0, single_source_failsafe=True)
    reader = node.inputs["state"]
    assert reader.qos_profile.depth == 1
    counts = iter([1, 2, 1, 1])
    reader.get_publisher_count = lambda: next(counts)
    pose, twist = (0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0), (0.0,) * 6
    failsafe = []
    for k in range(4):
        node.on_state((0, k * 1_000_000), pose, twist)
        failsafe.append(node.failsafe)
    assert failsafe == [False, True, True, False]
    assert node.failsafe_causes == {"sources"}


def test_fly_fails_safe_on_a_second_source_whatever_its_file_says(bench, tmp_path):
    import yaml
    raw = yaml.safe_load(FLY.read_text())
    raw["anftsm_controller"]["ros__parameters"]["single_source_failsafe"] = False
    config = tmp_path / "fly.yaml"
    config.write_text(yaml.safe_dump(raw))
    nodes = [bench.add(n) for n in flight_nodes(config, bench.context)]
    assert [n for n in nodes if n.get_name() == "anftsm_controller"][0].single_source


def test_a_second_publisher_on_the_plants_inputs_ends_the_run_as_interfered(bench):
    """The attack: zero lifts for 0.5 s from another participant dropped the simulated vehicle
    1.66 m with status ok. The plant counts the publishers of each input from the first state
    on; a second one ends the run as interfered (its numbers are no longer the method's)."""
    from sensor_msgs.msg import JointState

    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.nodes.plant_simulator import PlantSimulatorNode
    plant = bench.add(PlantSimulatorNode(load_scenario(
        ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=0.05),
        context=bench.context))
    from aerial_ftc.nodes import convert
    plant.started = True                        # as from the first state on
    controller = bench.publisher(JointState, "rotor_lifts")
    bench.connected(controller)
    controller.publish(convert.lifts_msg(convert.stamp(0.0), [2.0] * 4))
    assert bench.spin_until(lambda: plant.lifts == [2.0] * 4, timeout=10.0)
    intruder = bench.publisher(JointState, "rotor_lifts")
    reader = plant.answers_in["rotor_lifts"]
    assert bench.spin_until(lambda: reader.get_publisher_count() == 2, timeout=20.0)
    intruder.publish(convert.lifts_msg(convert.stamp(0.0), [0.0] * 4))
    assert bench.spin_until(lambda: plant.done, timeout=20.0)
    assert plant.lifts == [2.0] * 4             # its first message never acted
    assert plant.status == "interfered" and "2 publishers on rotor_lifts" in plant.reason
    assert plant.exit_code() == 1


def _fly_secure(keystore, domain_id):
    import os
    import subprocess
    import sys
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run([sys.executable, "-m", "aerial_ftc", "fly", "--config", str(FLY),
                           "--secure", str(keystore)], env=env, capture_output=True, text=True,
                          timeout=120)


def test_fly_secure_without_the_enclave_refuses_to_start(tmp_path, domain_id):
    out = _fly_secure(tmp_path / "keystore", domain_id)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "the enclave /aerial_ftc/flight is missing" in out.stderr
    assert "ros2 security create_enclave" in out.stderr and "Traceback" not in out.stderr


def test_fly_secure_on_a_middleware_without_security_refuses_to_fly_unsecured(tmp_path,
                                                                             domain_id):
    """The PyPI wheels' Fast DDS has no security: never an unsecured fallback."""
    enclave = tmp_path / "keystore" / "enclaves" / "aerial_ftc" / "flight"
    enclave.mkdir(parents=True)
    for name in ("cert.pem", "key.pem", "governance.p7s", "permissions.p7s",
                 "identity_ca.cert.pem", "permissions_ca.cert.pem"):
        (enclave / name).write_text("")
    out = _fly_secure(tmp_path / "keystore", domain_id)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "middleware has no security" in out.stderr and "Refusing to fly unsecured" in \
        out.stderr
    assert "flying with" not in out.stdout + out.stderr        # no node ever started


#: the attacks replayed against a whole simulated flight, and the statuses the run may end with;
#: the intruder stays on the graph 0.5 s after its attack, but for "leaving at once" (the one
#: that once made the flight diverge after the failsafe: docs/security.md)
ATTACKS = {"estimate_once": {"failsafe", "interfered"},
           "estimate_flood": {"failsafe", "interfered"},
           "state_offset": {"failsafe"}, "state_offset leaving at once": {"failsafe"},
           "pose_ahead": {"failsafe"}, "pose_runaway": {"failsafe"},
           "lifts_zero": {"interfered"}}


@pytest.mark.slow
@pytest.mark.parametrize("attack", sorted(ATTACKS))
def test_an_attack_on_the_simulated_flight_neither_flips_it_nor_is_reported_ok(attack,
                                                                               domain_id):
    """`sim --mocap` (plant in real time -> mocap -> bridge -> observer + controller), and a
    separate process on loopback that attacks from 2 s of simulated time on for 0.5 s: no
    process crashes, the vehicle stays upright and within its geofence, and the run says what
    happened instead of `ok`."""
    import os
    import subprocess
    import sys

    import numpy as np

    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.flight import run_mocap_loop
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    linger = "0.0" if attack.endswith(" leaving at once") else "0.5"
    intruder = subprocess.Popen([sys.executable, str(ROOT / "test" / "tools" / "attacker.py"),
                                 attack.split()[0], "2.0", "0.5", linger], env=env,
                                stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    assert intruder.stdout.readline().strip() == "ready"     # listening before the flight starts
    try:
        s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=4.0)
        r = run_mocap_loop(s, domain_id=domain_id)
    finally:
        try:
            said = intruder.communicate(timeout=120)[0]
        finally:
            if intruder.poll() is None:         # never left behind, whatever failed
                intruder.kill()
                intruder.wait()
    assert intruder.returncode == 0, said
    assert r.status.value in ATTACKS[attack], (r.status, r.metrics.get("status_reason"))
    state = r.series["state"]
    # never flipped (roll and pitch within 90 degrees): the start tilts 0.30 rad
    upright = np.abs(state[:, 3:5]).max()
    assert upright < 0.5 * np.pi, f"roll/pitch reached {upright:.2f} rad: flipped"
    # and from the attack on, level: the failsafe's attitude follows the gyro the bridge takes
    # (largest roll or pitch after 2 s, measured once per attack: <= 0.076 rad quiet, <= 0.115
    # rad with both cores busy; 0.53-1.57 rad before, when its attitude was an open-loop
    # prediction, docs/security.md). Asserted where the loop kept real time, as the rho-hat
    # below: with the suite and two busy processes on two cores the recovery after the
    # failsafe, its answers late, tilted pose_runaway 0.67 rad (2026-12-22), the machine's
    # doing; the core and the bridge's tests hold the leveling itself at any speed
    after = np.abs(state[int(round(2.0 / s.dt)):, 3:5]).max()
    if kept_real_time(r.metrics):
        assert after < 0.35, (f"roll/pitch reached {after:.2f} rad after the attack",
                              r.metrics["mocap"]["deadlines"])
    start = state[0, :3]
    # no fly-away: the level descent keeps the speed it began with, but never leaves the
    # geofence (5 m) in the 2 s after the attack
    assert np.linalg.norm(state[:, :3] - start, axis=1).max() < s.safety.geofence_m
    # and no fault invented at the bound (the scenario's is at 7 s): an intruder's states
    # between the vehicle's once drove the observer's roll estimate to its bound 0.9 at once,
    # and the controller resumed on it after the failsafe. (This healthy flight over 120 Hz
    # mocap reaches 0.14-0.25 by 4 s without any attack, measured twice: not a bound to test.)
    # Asserted where the loop kept real time (nine steps in ten): on a machine that does not,
    # the commands reach the plant and the observer at other instants than they were computed
    # for, and eq. (9) reads that as a loss too (0.9 with three busy processes beside it)
    invented = np.abs(r.series["rho_hat"]).max()
    if kept_real_time(r.metrics):
        assert invented < 0.5, (f"the observer's rho-hat reached {invented:.2f} with no fault",
                                r.metrics["mocap"]["deadlines"])


def test_the_failsafe_levels_a_tilted_vehicle_it_cannot_see():
    """core.failsafe.Leveler flying the core's plant open loop, from a 0.3 / -0.2 rad tilt at
    rest, no noise: level within 0.02 rad after 1.5 s, descending at its speed (0.5 m/s) on
    the weight; four equal lifts (the old failsafe) keep the tilt."""
    from aerial_ftc.core.failsafe import Leveler
    from aerial_ftc.core.loop import ClosedLoop
    from aerial_ftc.core.scenario import load_scenario
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=2.0,
                      initial_state={"position": [0, 0, 1], "attitude": [0.3, -0.2, 0.0],
                                     "velocity": [0, 0, 0], "attitude_rate": [0, 0, 0]},
                      noise={"type": "none"})
    for leveling in (True, False):
        loop = ClosedLoop([s])
        leveler = Leveler(loop.params, 0.95)
        leveler.start(loop.truth())
        lifts = leveler.lifts(0.0) if leveling else [0.95 * loop.params.hover_lift] * 4
        for k in range(1500):
            loop.advance(lifts)
            if leveling and k % 10 == 9:            # at 100 Hz, as the node does
                lifts = leveler.lifts(0.01)
        roll, pitch = loop.truth()[3:5]
        if leveling:
            assert abs(roll) < 0.02 and abs(pitch) < 0.02 and leveler.level
            assert loop.truth()[8] == pytest.approx(-0.5, abs=0.02)
            assert sum(lifts) == pytest.approx(loop.params.mass * loop.params.gravity, rel=0.01)
        else:
            assert abs(roll) > 0.25 and abs(pitch) > 0.15


def test_on_the_gyro_the_failsafe_stays_level_through_a_loss_its_model_lacks():
    """core.failsafe.Leveler on the core's plant, from a 0.1 / -0.1 rad tilt moving at 0.5 m/s,
    with a 30 % loss of roll effectiveness it is not told about. Open loop (its prediction
    only) the loss tilts the vehicle 0.03 rad and it gathers speed sideways; given the body
    rates (a gyro at 500 Hz, :meth:`measured`) it stays level within 0.005 rad from 1 s on and
    keeps the horizontal speed it had then (within 0.05 m/s)."""
    from aerial_ftc.core.backend import SCALAR
    from aerial_ftc.core.failsafe import Leveler
    from aerial_ftc.core.loop import ClosedLoop
    from aerial_ftc.core.rotations import body_rates
    from aerial_ftc.core.scenario import load_scenario
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=3.0,
                      initial_state={"position": [0, 0, 1], "attitude": [0.1, -0.1, 0.0],
                                     "velocity": [0.5, 0, 0], "attitude_rate": [0, 0, 0]},
                      noise={"type": "none"},
                      faults=[{"channel": "roll", "profile": "step", "schedule": [[0.0, 0.3]]}])
    for gyro in (True, False):
        loop = ClosedLoop([s])
        leveler = Leveler(loop.params, 0.95)
        leveler.start(loop.truth())
        lifts, tilt = leveler.lifts(0.0), []
        for k in range(3000):
            loop.advance(lifts)
            y = loop.truth()
            if gyro and k % 2 == 1:
                leveler.measured(body_rates(SCALAR, *y[3:5], *y[9:12]))
            if k % 10 == 9:                         # at 100 Hz, as the node does
                lifts = leveler.lifts(0.01)
            tilt.append(max(abs(y[3]), abs(y[4])))
            if k == 1000:
                level = y[6:8]
        gained = max(abs(a - b) for a, b in zip(loop.truth()[6:8], level))
        if gyro:
            assert max(tilt[1000:]) < 0.005 and gained < 0.05
        else:
            assert max(tilt[1000:]) > 0.02 and gained > 0.5


def test_in_flight_the_failsafe_levels_on_the_gyro_the_bridge_takes(bench):
    """`fly`'s nodes: a second publisher on mocap/pose sends the controller to its failsafe;
    the gyro, still one publisher's, is taken by the bridge and reaches the failsafe's
    attitude (a roll rate measured there is braked by the next lifts' roll torque); a rate
    beyond the gyro's range (35 rad/s) is refused by the bridge and reaches no one."""
    import time

    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Imu

    from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS
    nodes = [bench.add(n) for n in flight_nodes(FLY, bench.context)]
    bridge, controller = nodes[0], nodes[2]
    seen = []
    bridge.rate_listeners.append(lambda t, rates: seen.append(rates))
    poses = bench.publisher(PoseStamped, "mocap/pose", SENSOR_QOS)
    imu = bench.publisher(Imu, "imu/data", SENSOR_QOS)
    bench.connected(poses)
    bench.connected(imu)
    t0 = time.monotonic()
    for _ in range(3):
        assert _gyro_taken(bench, bridge, imu, _rates(time.monotonic() - t0, 0.0))
        poses.publish(_at(time.monotonic() - t0))
        assert bench.spin_until(lambda: bridge.published > 0 and controller.last_t > -1e9,
                                timeout=10.0)
    intruder = bench.probe.create_publisher(PoseStamped, "mocap/pose", SENSOR_QOS)
    assert bench.spin_until(lambda: bridge.pose_sub.get_publisher_count() == 2, timeout=20.0)
    poses.publish(_at(time.monotonic() - t0))
    assert bench.spin_until(lambda: controller.leveling, timeout=10.0)
    torques = {}
    for rate in (1.0, -1.0):
        assert _gyro_taken(bench, bridge, imu, _rates(time.monotonic() - t0, rate))
        assert controller.leveler.rates[0] == pytest.approx(rate, abs=1e-6)
        n = bridge.refused["publishers"]
        poses.publish(_at(time.monotonic() - t0))             # refused: failsafe lifts again
        assert bench.spin_until(lambda n=n: bridge.refused["publishers"] > n, timeout=10.0)
        torques[rate] = controller.leveler.applied[1]
    assert torques[1.0] < 0.0 < torques[-1.0]
    taken = len(seen)
    assert _gyro_taken(bench, bridge, imu, _rates(time.monotonic() - t0, 50.0))
    assert bridge.refused["imu_invalid"] == 1 and len(seen) == taken
    assert controller.leveler.rates[0] != pytest.approx(50.0, abs=1.0)
    bench.probe.destroy_publisher(intruder)


def test_in_flight_the_only_inputs_from_the_graph_are_the_mocap_the_gyro_and_the_reference(bench):
    """bridge -> observer -> controller -> motor commands pass their data in `fly`'s process:
    a second `state`, `fault_estimate` or `rotor_lifts` on the graph reaches none of them."""
    nodes = [bench.add(n) for n in flight_nodes(FLY, bench.context)]
    read = {s.topic_name for n in nodes for s in n.subscriptions}
    assert read == {"/mocap/pose", "/imu/data", "/reference"}, read
    written = {p.topic_name for n in nodes for p in n.publishers}
    assert {"/state", "/fault_estimate", "/rotor_lifts", "/motor_commands"} <= written


@pytest.mark.parametrize("node", ["plant_simulator", "fault_injector"])
def test_the_simulation_nodes_refuse_to_start_in_flight_mode(node, domain_id):
    import os
    import subprocess
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "AERIAL_FTC_FLIGHT": "1"}
    out = subprocess.run([str(ROOT / ".venv" / "bin" / node), "--ros-args", "-p",
                          "scenario:=paper_controller"], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"{node} is a simulation node and AERIAL_FTC_FLIGHT is set" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_run_on_the_rotors_limits_is_not_ok():
    """A run that ended but saturated the mixer on most of its steps is `saturated`; the same
    run under a laxer `safety.max_saturation` is `ok`; a run that flies on its law is `ok`."""
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    base = ROOT / "config" / "scenarios" / "paper_controller.yaml"
    clean = simulate(load_scenario(base, duration=2.0))
    assert clean.status.value == "ok" and clean.metrics["saturation_fraction"] < 0.5
    # rotors that give 2.8 N at most: hover takes 2.75 N, so any torque saturates them
    weak = {"plant": {"lift_max": 2.8}, "nominal": {"lift_max": 2.8}}
    run = simulate(load_scenario(base, duration=2.0, **weak))
    assert run.metrics["saturation_fraction"] > 0.5, run.metrics["saturation_fraction"]
    assert run.status.value == "saturated" and "safety.max_saturation" in \
        run.metrics["status_reason"]
    lax = simulate(load_scenario(base, duration=2.0, safety={"max_saturation": 1.0}, **weak))
    assert lax.status.value == "ok" and lax.metrics["saturation_fraction"] == \
        run.metrics["saturation_fraction"]


def test_a_run_below_the_floor_is_lost_and_the_controller_fails_safe_there(bench):
    """`safety.floor_m`: a vehicle below it has hit the ground (or is about to), the run is
    lost as a fly-away is, and the controller takes the failsafe there; no floor by default."""
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.core.simulate import simulate
    base = ROOT / "config" / "scenarios" / "paper_controller.yaml"
    # the paper's start is 0.6 m up and its target 0.3 m: a floor at 0.45 m is crossed
    low = simulate(load_scenario(base, duration=3.0, safety={"floor_m": 0.45}))
    assert low.status.value == "lost" and 0.0 < low.metrics["diverged_at_s"] < 3.0
    assert simulate(load_scenario(base, duration=3.0)).status.value == "ok"
    from aerial_ftc.nodes.anftsm_controller import ControllerNode
    node = bench.add(ControllerNode(load_scenario(base, safety={"floor_m": 0.1}),
                                    context=bench.context))
    node.on_state(*_state_at(0.0, z=0.5))
    assert not node.failsafe
    node.on_state(*_state_at(0.001, z=0.05))
    assert node.failsafe and node.lost


def _state_at(t, z):
    from aerial_ftc.nodes import convert
    numbers = convert.pose_twist([0.0, 0.0, z] + [0.0] * 9)
    return convert.stamp_pair(t), numbers[:7], numbers[7:]


@pytest.mark.parametrize("climb", [0.0, -1.2, 0.8])
def test_the_failsafe_descent_settles_at_its_speed_from_any_vertical_speed(climb):
    """The Leveler on the core's plant, level, from climbing, hovering or falling fast: the
    vertical speed goes to the descent's 0.5 m/s, accelerating at no more than (1 - ratio) g
    (0.49 m/s^2), and stays there (the old failsafe, a fixed 0.95 m g, sped up without end)."""
    import numpy as np

    from aerial_ftc.core.failsafe import Leveler
    from aerial_ftc.core.loop import ClosedLoop
    from aerial_ftc.core.scenario import load_scenario
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=4.0,
                      initial_state={"position": [0, 0, 5], "attitude": [0, 0, 0],
                                     "velocity": [0, 0, climb], "attitude_rate": [0, 0, 0]},
                      noise={"type": "none"})
    loop = ClosedLoop([s])
    leveler = Leveler(loop.params, 0.95)
    leveler.start(loop.truth())
    lifts, speeds = leveler.lifts(0.0), []
    for k in range(4000):
        loop.advance(lifts)
        speeds.append(loop.truth()[8])
        if k % 10 == 9:
            lifts = leveler.lifts(0.01)
    accel = np.diff(speeds) / s.dt
    assert np.abs(accel).max() < 0.05 * 9.81 * 1.05
    assert speeds[-1] == pytest.approx(-0.5, abs=0.01)
    assert max(abs(v + 0.5) for v in speeds[-1000:]) < 0.02


def test_the_observer_holds_its_estimates_while_a_second_source_feeds_it_then_starts_again(bench):
    """The found attack: an intruder's states between the vehicle's made the observer step eq.
    (7) twice a period on two vehicles' motion, rho-hat of roll went to its bound 0.9 at once,
    and the controller resumed on it after the failsafe. With single_source_hold, the states
    that come with two publishers on `state` (and the one its reader may still hold after the
    second left) are answered with the estimates as they were; the next starts eq. (7) again
    from its measurement. A copy of a state (its stamp not after the last) is no sample either."""
    from aerial_ftc.core.rotations import quaternion_from_euler
    from aerial_ftc.core.scenario import load_scenario
    from aerial_ftc.nodes.fault_observer import FaultObserverNode
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml")
    node = bench.add(FaultObserverNode(s, context=bench.context, parameter_overrides=[
        Parameter("single_source_hold", value=True)]))
    reader = node.inputs["state"]
    assert reader.qos_profile.depth == 1
    counts = iter([1] * 20 + [2] * 5 + [1] * 21)
    reader.get_publisher_count = lambda: next(counts)
    node.on_lifts((0, 0), (2.0, 3.5, 2.0, 3.5))          # a roll torque: the state moves
    estimates, predicted = [], []
    for k in range(45):
        roll = 0.001 * k * k if k < 20 or k > 25 else 0.5       # the intruder's: 0.5 rad off
        pose = (0.0, 0.0, 0.5, *quaternion_from_euler(roll, 0.0, 0.0))
        node.on_state((0, (k + 1) * 1_000_000), pose, (0.0, 0.0, 0.0, 0.002 * k, 0.0, 0.0))
        estimates.append((list(node.observer.rho_hat), list(node.observer.d_hat)))
        predicted.append(float(node.observer.x_hat[0][0]))
    before = estimates[19]
    assert all(e == before for e in estimates[20:26])       # 5 with two, 1 held back
    assert node.held == 6
    assert predicted[26] == pytest.approx(0.001 * 26 * 26)  # eq. (7) from state 26 again
    assert predicted[27] != pytest.approx(0.001 * 27 * 27)  # and stepping on from it
    assert estimates[-1] != before
    node.on_state((0, 45 * 1_000_000), (0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0), (0.0,) * 6)
    assert node.held == 7                                   # a copy of the last stamp
    assert (list(node.observer.rho_hat), list(node.observer.d_hat)) == estimates[-1]
