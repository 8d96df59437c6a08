"""Issue 10 in a ROS user's hands: a parameter that says "set" acts (or is refused as read-only),
the plant waits for its participants whatever starts first and whoever else listens, and the
controller does not trust what arrives. Each node alone over real topics, in its own domain."""

import math
from pathlib import Path

import pytest
from conftest import level_descent
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.nodes import convert
from aerial_ftc.nodes.anftsm_controller import ControllerNode
from aerial_ftc.nodes.plant_simulator import PlantSimulatorNode
from aerial_ftc.nodes.recorder import MATCHED_TOPIC, RecorderNode

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
HOVER = 1.121 * 9.8 / 4


def state(t, quaternion=None, z=0.5):
    msg = convert.odometry(convert.stamp(t), [0.0, 0.0, z] + [0.0] * 9)
    if quaternion is not None:
        o = msg.pose.pose.orientation
        o.x, o.y, o.z, o.w = quaternion
    return msg


@pytest.fixture
def controller(bench):
    s = load_scenario(CONTROLLER)
    node = bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("state_timeout_s", value=0.0)]))
    bench.listen(JointState, "rotor_lifts")
    bench.listen(DiagnosticArray, "/diagnostics")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    return node, pub


def _statuses(bench, level):
    return [st for a in bench.received["/diagnostics"] for st in a.status if st.level == level]


def _answer(bench, pub, msg):
    return list(bench.answer(pub, msg, "rotor_lifts").effort)


def _writable(node):
    return sorted(name for name, p in node._parameters.items()
                  if not node.describe_parameter(name).read_only and name != "use_sim_time")


def test_gains_given_at_start_act_and_bad_ones_are_refused(bench):
    """A gain in a params file or ``-p`` (config/fly.yaml on a vehicle) is the controller's from
    the first state: ``ros2 param get`` and the law agree. Before, the parameter reported it and
    the law ran the scenario's gains."""
    s = load_scenario(CONTROLLER)
    node = bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("position.bias_gain", value=[6.0, 6.0, 6.0]),
        Parameter("attitude.lambda", value=[20, 20, 10])]))        # integers, as -p gives them
    assert node.get_parameter("position.bias_gain").value == [6.0, 6.0, 6.0]
    assert node.config.position.bias_gain == (6.0, 6.0, 6.0)
    assert node.controller.bias_gain[:3] == (6.0, 6.0, 6.0)
    assert node.controller.lam[3:] == (20.0, 20.0, 10.0)
    assert node.config.attitude.mu == s.controller.attitude.mu       # the others as the file
    with pytest.raises(ValueError, match=r"attitude\.xi1\[0\]: must be < 1"):
        ControllerNode(s, context=bench.context,
                       parameter_overrides=[Parameter("attitude.xi1", value=[2.0, 2.0, 2.0])])


def test_every_writable_controller_parameter_is_one_that_acts(controller):
    node, _ = controller
    gains = [n for n in _writable(node) if "." in n]
    assert len(gains) >= 10
    assert [n for n in _writable(node) if "." not in n] == [
        "failsafe_descent_m_s", "failsafe_thrust_ratio", "geofence_m", "state_timeout_s",
        "use_fault_estimate"]
    refused = node.set_parameters([Parameter("control_period_s", value=0.002)])[0]
    assert not refused.successful and "read-only" in refused.reason


def test_the_failsafe_descent_speed_set_live_is_the_speed_the_descent_holds(controller):
    """failsafe_descent_m_s 0.5 -> 0.2 while running: the descent's thrust holds the weight
    at 0.2 m/s down (no more acceleration), and brakes a vehicle falling at 0.5 m/s."""
    node, _ = controller
    weight = 1.121 * 9.8
    assert node.leveler.level_thrust(-0.5) == pytest.approx(weight)
    assert node.set_parameters([Parameter("failsafe_descent_m_s", value=0.2)])[0].successful
    assert node.leveler.level_thrust(-0.2) == pytest.approx(weight)
    assert node.leveler.level_thrust(-0.5) > weight       # faster than asked: it brakes


def test_the_failsafe_turned_on_in_flight_takes_over(bench, controller):
    """state_timeout_s off at start, set to 0.05 s while running: with no state coming, the
    failsafe's level descent follows -- at the ratio set live."""
    node, pub = controller
    _answer(bench, pub, state(0.0))
    assert node.set_parameters([Parameter("failsafe_thrust_ratio", value=0.8)])[0].successful
    assert node.set_parameters([Parameter("state_timeout_s", value=0.05)])[0].successful
    # from rest it speeds up at (1 - 0.8) g: a thrust near 0.8 m g, below any of 0.95's
    weight = 1.121 * 9.8
    assert bench.spin_until(lambda: any(level_descent(m.effort, 0.8) and sum(m.effort) < 0.9
                                        * weight for m in bench.received["rotor_lifts"]),
                            timeout=30.0)
    assert node.failsafe
    assert node.exit_code() == 1
    # and turned off again: no more failsafe lifts once the states are back
    assert node.set_parameters([Parameter("state_timeout_s", value=0.0)])[0].successful
    assert node.stale_timer is None
    _answer(bench, pub, state(0.001))
    assert not node.failsafe


def test_a_geofence_and_the_estimate_switch_set_live_act_at_the_next_state(bench, controller):
    node, pub = controller
    node.on_estimate((0, 0), (0.5, 0.5, 0.5))           # the answer to state 0: acts from 1 on
    with_estimate = _answer(bench, pub, state(0.001, z=0.2))
    assert node.set_parameters([Parameter("use_fault_estimate", value=False)])[0].successful
    node.controller.reset()
    without = _answer(bench, pub, state(0.001, z=0.2))
    assert with_estimate != pytest.approx(without)
    assert node.set_parameters([Parameter("geofence_m", value=0.1)])[0].successful
    lifts = _answer(bench, pub, state(0.002, z=0.2))        # 0.2 m off the 0.3 m reference z
    assert node.lost and lifts == pytest.approx([0.95 * HOVER] * 4)


def test_array_parameters_take_integers_and_name_a_wrong_length(controller):
    node, _ = controller
    ok = node.set_parameters([Parameter("attitude.xi2", value=[2, 2, 2])])[0]
    assert ok.successful, ok.reason
    assert list(node.get_parameter("attitude.xi2").value) == [2.0, 2.0, 2.0]
    short = node.set_parameters([Parameter("attitude.xi2", value=[2.0, 2.0])])[0]
    assert not short.successful and short.reason == "attitude.xi2 needs 3 values, got 2"


@pytest.mark.parametrize("quaternion", [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 5.0),
                                        (0.0, 0.0, 0.0, math.nan)])
def test_a_state_whose_orientation_is_no_unit_quaternion_is_rejected(bench, controller,
                                                                      quaternion):
    node, pub = controller
    good = _answer(bench, pub, state(0.0))
    held = _answer(bench, pub, state(0.001, quaternion))
    assert held == good                           # the last safe command, held
    errors = _statuses(bench, DiagnosticStatus.ERROR)
    assert bench.spin_until(lambda: any("no unit quaternion" in e.message
                                        for e in _statuses(bench, DiagnosticStatus.ERROR)),
                            timeout=10.0), errors


def test_a_fault_estimate_out_of_range_is_clamped_and_reported(bench, controller):
    node, pub = controller
    node.on_estimate((0, 0), (1.0, 1.2, 0.0))
    lifts = _answer(bench, pub, state(0.001))
    assert all(math.isfinite(v) and 0.0 <= v <= 7.0 for v in lifts)
    node.on_estimate((0, 0), (math.nan, 0.0, 0.0))
    assert node.rho_hat == [1.0, 1.2, 0.0]              # the non-finite one dropped
    assert bench.spin_until(lambda: any("clamped" in w.message for w in
                                        _statuses(bench, DiagnosticStatus.WARN)), timeout=10.0)
    assert bench.spin_until(lambda: any("fault_estimate rejected" in e.message for e in
                                        _statuses(bench, DiagnosticStatus.ERROR)), timeout=10.0)


def plant(bench, **params):
    s = load_scenario(CONTROLLER, duration=0.05)
    return bench.add(PlantSimulatorNode(s, context=bench.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))


def test_a_plant_started_first_waits_and_its_step_timeout_counts_from_the_first_state(bench):
    node = plant(bench, step_timeout_s=0.01)
    assert node.missing() == ["controller", "fault_injector", "observer"]
    # far longer than its step timeout, nobody there: no timeout, no run
    bench.spin_until(lambda: node.done, timeout=0.5)
    assert not node.done and not node.started
    assert node.set_parameters([Parameter("step_timeout_s", value=2.5)])[0].successful
    assert node.step_timeout == 2.5
    assert node.set_parameters([Parameter("mode", value="realtime")])[0].successful is False


def test_a_topic_echo_is_no_participant_and_the_participants_are_found_by_what_they_do(bench):
    node = plant(bench)
    bench.probe.create_subscription(Odometry, "state", lambda _: None, QoSProfile(depth=10))
    bench.spin_until(lambda: node.state_out.pub.get_subscription_count() >= 1)
    assert "controller" in node.missing() and "observer" in node.missing()
    s = load_scenario(CONTROLLER)
    bench.add(ControllerNode(s, context=bench.context))
    assert bench.spin_until(lambda: "controller" not in node.missing(), timeout=20.0)
    assert "observer" in node.missing()


def test_the_plant_waits_for_a_recorder_that_reads_every_topic(bench, tmp_path):
    node = plant(bench, recorders=1, participants=["controller"])
    s = load_scenario(CONTROLLER)
    bench.add(ControllerNode(s, context=bench.context))
    assert bench.spin_until(lambda: node.missing() == ["1 recorder(s)"], timeout=20.0)
    bench.add(RecorderNode(str(tmp_path / "bag"), context=bench.context))
    assert bench.spin_until(lambda: not node.missing(), timeout=20.0)


def test_a_reader_of_every_topic_counts_as_the_recorder_only_once_it_reports_them_matched(bench):
    """A separate recorder is waited for until its own report (recorder/matched) shows a reader
    matched to every publisher of the run's topics: the plant cannot see that side of the
    discovery, and a fixed wait once lost the controller's first 168 rotor_lifts."""
    node = plant(bench, recorders=1, participants=["controller"])
    bench.add(ControllerNode(load_scenario(CONTROLLER), context=bench.context))
    for kind, topic in ((Odometry, "state"), (ClockMsg, "/clock"), (Odometry, "ground_truth/state"),
                        (AccelStamped, "ground_truth/disturbance"), (JointState, "rotor_lifts")):
        bench.probe.create_subscription(kind, topic, lambda _: None, QoSProfile(depth=10))
    waiting = [f"1 recorder(s) to report every publisher matched ({MATCHED_TOPIC})"]
    assert bench.spin_until(lambda: node.missing() == waiting, timeout=20.0)
    report = bench.publisher(DiagnosticStatus, MATCHED_TOPIC, convert.LATCHED_QOS)

    def send(unmatched=None):
        report.publish(DiagnosticStatus(name="recorder", hardware_id="/probe", values=[
            KeyValue(key=t, value="0" if t == unmatched else "1")
            for t in ("/state", "/clock", "/ground_truth/state", "/ground_truth/disturbance",
                      "/rotor_lifts")]))
    send(unmatched="/rotor_lifts")      # not yet matched to the controller's publisher
    assert bench.spin_until(lambda: "/probe" in node.recorder_reports, timeout=20.0)
    assert node.missing() == waiting
    send()
    assert bench.spin_until(lambda: not node.missing(), timeout=20.0)


def test_the_recorder_reports_the_publishers_its_readers_matched(bench, tmp_path):
    reports = []
    bench.probe.create_subscription(DiagnosticStatus, MATCHED_TOPIC, reports.append,
                                    convert.LATCHED_QOS)
    recorder = bench.add(RecorderNode(str(tmp_path / "bag"), context=bench.context))
    assert bench.spin_until(lambda: reports, timeout=20.0)
    assert reports[-1].hardware_id == recorder.get_fully_qualified_name()
    assert dict((kv.key, kv.value) for kv in reports[-1].values)["/rotor_lifts"] == "0"
    lifts = bench.publisher(JointState, "rotor_lifts")
    assert bench.spin_until(lambda: reports and dict(
        (kv.key, kv.value) for kv in reports[-1].values)["/rotor_lifts"] == "1", timeout=20.0)
    del lifts


def test_the_plant_exit_code_says_how_the_run_ended(bench):
    node = plant(bench)
    assert node.exit_code() == 130             # nothing ran yet
    node.interrupt()
    assert node.done and node.status == "interrupted" and node.exit_code() == 130
    other = plant(bench)
    other.stop("timeout", "test")
    assert other.exit_code() == 1
    done = plant(bench)
    done.stop("ok", "")
    assert done.exit_code() == 0


def test_diagnostics_come_at_most_ten_times_a_second_whatever_changes(bench, controller):
    """States alternating between two conditions (tracking, rejected) at every step: the node's
    /diagnostics stay within 10 per second of wall time (the last change still sent)."""
    import time
    node, pub = controller
    start = time.monotonic()
    for k in range(200):
        _answer(bench, pub, state(0.001 * k, (0.0, 0.0, 0.0, 5.0) if k % 2 else None))
    assert bench.spin_until(lambda: bench.received["/diagnostics"]
                            and "no unit quaternion"
                            in bench.received["/diagnostics"][-1].status[0].message, timeout=10.0)
    elapsed = time.monotonic() - start
    assert 2 <= len(bench.received["/diagnostics"]) <= 10.0 * elapsed + 2


def test_a_new_run_from_t_0_starts_the_controller_afresh(bench, controller):
    """A plant started again against running participants: the controller's state (D-hat,
    filters) from the last run does not carry over."""
    node, pub = controller
    first = _answer(bench, pub, state(0.0, z=0.2))
    for k in range(1, 50):
        _answer(bench, pub, state(0.001 * k, z=0.2))
    again = _answer(bench, pub, state(0.0, z=0.2))
    assert again == first


def test_after_a_stall_the_controller_answers_the_newest_state_not_a_backlog(bench, controller):
    """states keep coming while the controller is not spun (a stall): it then answers the
    newest, and does not work through the stale ones (QoS keep last 1 on ``state``)."""
    node, pub = controller
    _answer(bench, pub, state(0.0))
    n = len(bench.received["rotor_lifts"])
    for k in range(1, 51):
        pub.publish(state(0.001 * k))
    newest = convert.stamp(0.05)
    assert bench.spin_until(lambda: bench.received["rotor_lifts"][-1].header.stamp == newest,
                            timeout=30.0)
    bench.spin_until(lambda: False, timeout=0.2)            # nothing more is on its way
    assert len(bench.received["rotor_lifts"]) - n < 10


def test_integers_given_at_start_for_doubles_are_taken_as_doubles(bench):
    """``-p state_timeout_s:=1`` or ``rho:=[1, 0, 0]`` on the command line (integers in YAML or
    on the command line are the common case): taken, not a traceback at start."""
    from aerial_ftc.nodes.fault_injector import FaultInjectorNode
    s = load_scenario(CONTROLLER)
    node = bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("state_timeout_s", value=1), Parameter("attitude.xi2", value=[2, 2, 2])]))
    assert node.state_timeout == 1.0 and isinstance(node.state_timeout, float)
    assert list(node.get_parameter("attitude.xi2").value) == [2.0, 2.0, 2.0]
    injector = bench.add(FaultInjectorNode(s, context=bench.context, parameter_overrides=[
        Parameter("rho", value=[1, 0, 0])]))
    assert list(injector.get_parameter("rho").value) == [1.0, 0.0, 0.0]


def test_the_controller_alone_levels_its_failsafe_on_imu_data(bench, controller):
    """The controller as its own process (``ros2 run``, no bridge beside it): with the states
    gone it descends in its failsafe, whose attitude follows the body rates on imu/data -- a
    roll rate there is braked by the next lifts' roll torque. A sample beyond the gyro's range,
    or one while imu/data has a second publisher, is not used."""
    from sensor_msgs.msg import Imu

    from aerial_ftc.nodes.mocap_bridge import SENSOR_QOS
    node, pub = controller
    imu = bench.publisher(Imu, "imu/data", SENSOR_QOS)
    bench.connected(imu)
    _answer(bench, pub, state(0.0))
    assert node.set_parameters([Parameter("state_timeout_s", value=0.05)])[0].successful
    assert bench.spin_until(lambda: node.leveling, timeout=30.0)

    def gyro(rate, via=imu, used=True):
        """Send a roll rate; spin until the failsafe took it (used) or refused it."""
        msg = Imu()
        msg.angular_velocity.x = rate
        refused = sum(node.refused.values())
        via.publish(msg)
        if used:
            return bench.spin_until(lambda: node.leveler.rates[0] == rate, timeout=10.0)
        return bench.spin_until(lambda: sum(node.refused.values()) > refused, timeout=10.0)

    torques = {}
    for rate in (1.0, -1.0):
        assert gyro(rate)
        # the next failsafe lifts (100 Hz) move the prediction on from the rate measured
        assert bench.spin_until(lambda rate=rate: node.leveler.rates[0] != rate, timeout=10.0)
        torques[rate] = node.leveler.applied[1]
    assert torques[1.0] < 0.0 < torques[-1.0]
    assert gyro(50.0, used=False) and node.refused["imu/data"] == 1
    assert abs(node.leveler.rates[0]) < 2.0
    intruder = bench.probe.create_publisher(Imu, "imu/data", SENSOR_QOS)
    assert bench.spin_until(lambda: node.inputs["imu/data"].get_publisher_count() == 2,
                            timeout=20.0)
    assert gyro(5.0, via=intruder, used=False) and node.refused["imu/data"] == 2
    assert abs(node.leveler.rates[0]) < 2.0
    bench.probe.destroy_publisher(intruder)
