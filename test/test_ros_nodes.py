"""Each node alone, over real topics in its own ROS domain: publish its inputs, assert its
outputs."""

import math
import time
from pathlib import Path

import pytest
from conftest import level_descent
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.nodes import convert
from aerial_ftc.nodes.anftsm_controller import ControllerNode
from aerial_ftc.nodes.fault_injector import FaultInjectorNode
from aerial_ftc.nodes.plant_simulator import PlantSimulatorNode

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
HOVER = 1.121 * 9.8 / 4


def hover_state(t, **changes):
    y = [0.0, 0.0, 0.5] + [0.0] * 9
    for i, v in changes.items():
        y[int(i)] = v
    return convert.odometry(convert.stamp(t), y)


def test_controller_answers_a_state_with_lifts_stamped_with_its_time(bench):
    s = load_scenario(CONTROLLER, observer={"type": "none"})
    bench.add(ControllerNode(s, context=bench.context))
    bench.listen(JointState, "rotor_lifts")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    pub.publish(hover_state(0.123))
    assert bench.spin_until(lambda: bench.received["rotor_lifts"])
    msg = bench.received["rotor_lifts"][0]
    assert convert.seconds(msg.header.stamp) == pytest.approx(0.123)
    assert msg.name == ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]
    assert all(0.0 <= v <= 7.0 and math.isfinite(v) for v in msg.effort)


def controller_under_test(bench):
    """A controller (no observer) with a probe on its lifts and /diagnostics; returns the
    probe's state publisher and a function listing the ERROR statuses. Its state timeout is
    off: a loaded machine's 0.2 s stall between two of the probe's states sent it to its
    failsafe, whose lifts the tests then read (the timeout's own tests: test_node_safety.py)."""
    s = load_scenario(CONTROLLER, observer={"type": "none"})
    bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("state_timeout_s", value=0.0)]))
    bench.listen(JointState, "rotor_lifts")
    bench.listen(DiagnosticArray, "/diagnostics")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    return pub, lambda: [st for a in bench.received["/diagnostics"] for st in a.status
                         if st.level == DiagnosticStatus.ERROR]


def test_a_nan_state_is_rejected_the_last_command_held_and_error_reported(bench):
    pub, errors = controller_under_test(bench)
    pub.publish(hover_state(0.0))
    assert bench.spin_until(lambda: len(bench.received["rotor_lifts"]) == 1)
    good = list(bench.received["rotor_lifts"][0].effort)
    pub.publish(hover_state(0.001, **{"2": float("nan")}))
    assert bench.spin_until(lambda: len(bench.received["rotor_lifts"]) == 2)
    held = bench.received["rotor_lifts"][1]
    assert list(held.effort) == good and convert.seconds(held.header.stamp) == pytest.approx(0.001)
    assert bench.spin_until(lambda: errors())
    assert "non-finite state" in errors()[0].message


def test_a_malformed_state_is_dropped_and_reported(bench):
    pub, errors = controller_under_test(bench)
    pub.publish(b"\x00\x01\x00\x00" + b"\x00" * 11)          # a header cut short: no Odometry
    assert bench.spin_until(lambda: errors())
    assert "malformed Odometry on state dropped" in errors()[0].message
    pub.publish(hover_state(0.0))                              # and the node carries on
    assert bench.spin_until(lambda: bench.received["rotor_lifts"])
    assert not bench.received["rotor_lifts"][1:]


def test_injector_services_change_the_injected_fault(bench):
    s = load_scenario(CONTROLLER, faults=[])       # no schedule: ~/inject applies the rho parameter
    node = bench.add(FaultInjectorNode(s, context=bench.context, parameter_overrides=[
        Parameter("rho", value=[0.2, 0.0, 0.4])]))
    bench.listen(Vector3Stamped, "fault/injected")
    pub = bench.publisher(ClockMsg, "/clock")          # it answers every sample of sim time
    bench.connected(pub)

    def answer(t):
        return convert.values_of(bench.answer(pub, ClockMsg(clock=convert.stamp(t)),
                                              "fault/injected"))

    assert answer(0.0) == [0.0, 0.0, 0.0]
    for service, expected in (("inject", [0.2, 0.0, 0.4]), ("clear", [0.0, 0.0, 0.0])):
        client = bench.probe.create_client(Trigger, f"fault_injector/{service}")
        assert bench.spin_until(client.service_is_ready)
        future = client.call_async(Trigger.Request())
        assert bench.spin_until(future.done) and future.result().success
        assert answer(0.5) == expected
    assert node.mode == "healthy"


def test_injector_refuses_an_out_of_range_fault_with_a_reason(bench):
    s = load_scenario(CONTROLLER, faults=[])
    node = bench.add(FaultInjectorNode(s, context=bench.context))
    result = node.set_parameters([Parameter("rho", value=[1.5, 0.0, 0.0])])[0]
    assert not result.successful and "[0, 1]" in result.reason
    assert node.rho == [0.0, 0.0, 0.0]
    assert node.set_parameters([Parameter("rho", value=[0.3, 0.3, 0.3])])[0].successful
    assert node.rho == [0.3, 0.3, 0.3]


def test_a_participant_that_never_answers_ends_the_run_with_timeout_naming_it(bench):
    s = load_scenario(CONTROLLER, duration=1.0, observer={"type": "none"})
    plant = bench.add(PlantSimulatorNode(s, context=bench.context, parameter_overrides=[
        Parameter("participants", value=["controller", "fault_injector"]),
        Parameter("step_timeout_s", value=0.3)]))
    bench.add(FaultInjectorNode(s, context=bench.context))      # the controller never comes
    bench.listen(DiagnosticArray, "/diagnostics")
    bench.connected(plant.clock_out.pub)
    plant.start()
    # a guard against a hang, not a deadline (the timeout itself is 0.3 s of wall clock)
    assert bench.spin_until(lambda: plant.done, timeout=60.0)
    assert plant.status == "timeout" and plant.k == 0
    assert "controller" in plant.reason and "fault_injector" not in plant.reason
    assert bench.spin_until(lambda: any("lockstep timeout" in st.message
                                        for a in bench.received["/diagnostics"]
                                        for st in a.status))


def test_bad_rotor_lifts_are_rejected_and_reported(bench):
    s = load_scenario(CONTROLLER, duration=1.0, observer={"type": "none"})
    plant = bench.add(PlantSimulatorNode(s, context=bench.context, parameter_overrides=[
        Parameter("participants", value=["controller"])]))
    bench.listen(Odometry, "state")
    bench.listen(DiagnosticArray, "/diagnostics")
    lifts = bench.publisher(JointState, "rotor_lifts")
    bench.connected(lifts)
    bench.connected(plant.state_out.pub)
    plant.start()
    assert bench.spin_until(lambda: bench.received["state"])
    lifts.publish(convert.lifts_msg(convert.stamp(0.0), [float("inf"), 1.0, 1.0, 1.0]))
    assert bench.spin_until(lambda: plant.k == 1)
    assert plant.lifts == [HOVER] * 4                       # the bad command was not applied
    assert bench.spin_until(lambda: any("rotor_lifts rejected" in st.message
                                        for a in bench.received["/diagnostics"] for st in a.status))


def test_stale_state_triggers_the_failsafe_descent(bench):
    s = load_scenario(CONTROLLER, observer={"type": "none"})
    node = bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("state_timeout_s", value=0.1)]))
    bench.listen(JointState, "rotor_lifts")
    bench.listen(DiagnosticArray, "/diagnostics")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    pub.publish(hover_state(0.0))
    assert bench.spin_until(lambda: len(bench.received["rotor_lifts"]) >= 1)
    # no more states: within one timeout (plus a timer period) the failsafe takes over
    assert bench.spin_until(lambda: node.failsafe, timeout=30.0)
    assert bench.spin_until(lambda: len(bench.received["rotor_lifts"]) >= 3)
    assert level_descent(bench.received["rotor_lifts"][-1].effort, 0.95)
    assert bench.spin_until(lambda: any("failsafe" in st.message
                                        for a in bench.received["/diagnostics"]
                                        for st in a.status))
    pub.publish(hover_state(0.5))                             # states return: control resumes
    assert bench.spin_until(lambda: not node.failsafe)


def test_controller_gains_change_live_and_bad_ones_are_refused_with_a_reason(bench):
    s = load_scenario(CONTROLLER, observer={"type": "none"})
    node = bench.add(ControllerNode(s, context=bench.context))
    assert list(node.get_parameter("attitude.lambda").value) == [30.0, 30.0, 15.0]
    node.controller.d_hat[3] = 12.0                      # state that a retune must keep
    ok = node.set_parameters([Parameter("attitude.lambda", value=[25.0, 25.0, 12.0])])[0]
    assert ok.successful
    assert node.controller.lam[3:] == (25.0, 25.0, 12.0) and node.controller.d_hat[3] == 12.0
    bad = node.set_parameters([Parameter("attitude.xi2", value=[1.0, 2.0, 2.0])])[0]
    assert not bad.successful and "controller.attitude.xi2[0]: must be > 1" in bad.reason
    bad = node.set_parameters([Parameter("position.lambda", value=[-1.0, 3.0, 3.0])])[0]
    assert not bad.successful and "position.lambda[0]: must be > 0" in bad.reason
    assert node.controller.lam[0] == 3.0                  # refused changes change nothing


def test_controller_follows_a_setpoint_on_the_reference_topic(bench):
    from geometry_msgs.msg import PoseStamped

    from aerial_ftc.core.rotations import quaternion_from_euler
    s = load_scenario(CONTROLLER, observer={"type": "none"})
    node = bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("reference_source", value="topic")]))
    ref = bench.probe.create_publisher(PoseStamped, "reference", convert.LATCHED_QOS)
    bench.connected(ref)
    # the scenario's until one arrives
    assert node.reference(0.0)[:3] == pytest.approx([-0.1, 0.5, 0.3])
    msg = PoseStamped()
    msg.header.frame_id = "world"
    # (within reference_max_step_m = 1 m of the scenario's target: docs/security.md)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 0.4, 0.9, 0.8
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_euler(0.0, 0.0, 0.7)
    ref.publish(msg)
    assert bench.spin_until(lambda: node.setpoint is not None)
    assert node.reference(3.0) == pytest.approx((0.4, 0.9, 0.8, 0.7, 0.0, 0.0, 0.0, 0.0))


def test_realtime_mode_steps_on_the_wall_clock_with_the_inputs_held(bench):
    s = load_scenario(CONTROLLER, duration=0.4, observer={"type": "none"})
    plant = bench.add(PlantSimulatorNode(s, context=bench.context, parameter_overrides=[
        Parameter("mode", value="realtime")]))
    bench.add(ControllerNode(s, context=bench.context, parameter_overrides=[
        Parameter("state_timeout_s", value=0.0)]))
    bench.add(FaultInjectorNode(s, context=bench.context))
    bench.listen(Odometry, "state")
    for _ in range(50):                  # spinning before start() integrates nothing
        bench.executor.spin_once(timeout_sec=0.002)
    assert plant.k == 0 and len(bench.received["state"]) == 0
    plant.start()
    t0 = time.monotonic()
    assert bench.spin_until(lambda: plant.done, timeout=10.0)
    wall = time.monotonic() - t0
    assert plant.status == "ok" and plant.k == s.steps
    # a wall timer, not lockstep: it cannot run ahead of real time (400 steps of 1 ms)
    assert wall >= 0.5 * s.duration
    # the states went out in order, on the steps' stamps (how many a probe in this process
    # takes depends on the machine's speed: a late tick sends its steps at once, as a burst)
    steps = [convert.step_index(m.header.stamp, s.dt) for m in bench.received["state"]]
    assert steps and steps == sorted(set(steps)) and steps[-1] <= s.steps
    assert plant.deadlines.summary()["steps"] == str(s.steps)
    # the controller's commands reached the plant and were held
    assert plant.lifts != [HOVER] * 4


def test_the_observer_publishes_how_far_its_estimate_can_be_trusted(bench):
    from aerial_ftc.nodes.fault_observer import FaultObserverNode
    s = load_scenario(CONTROLLER)
    bench.add(FaultObserverNode(s, context=bench.context))
    bench.listen(Vector3Stamped, "fault_estimate/confidence")
    bench.listen(DiagnosticArray, "/diagnostics")
    pub = bench.publisher(Odometry, "state")
    bench.connected(pub)
    for k in range(3):      # one at a time: the observer reads the newest state only
        pub.publish(hover_state(0.001 * k))
        assert bench.spin_until(lambda k=k: len(bench.received["fault_estimate/confidence"]) > k)
    last = bench.received["fault_estimate/confidence"][-1]
    assert (last.vector.x, last.vector.y, last.vector.z) == (0.0, 0.0, 0.0)     # hover: blind
    assert bench.spin_until(lambda: any(st.message.startswith("not identifiable")
                                        for a in bench.received["/diagnostics"] for st in a.status))
    keys = {kv.key for a in bench.received["/diagnostics"] for st in a.status for kv in st.values}
    assert {"confidence_roll", "confidence_pitch", "confidence_yaw"} <= keys


def test_a_state_outside_the_geofence_sends_the_controller_to_its_latched_failsafe(bench):
    pub, errors = controller_under_test(bench)
    pub.publish(hover_state(0.001, **{"0": 10.0}))            # 10 m from the reference
    assert bench.spin_until(lambda: len(bench.received["rotor_lifts"]) >= 1)
    assert bench.received["rotor_lifts"][-1].effort == pytest.approx([0.95 * HOVER] * 4)
    pub.publish(hover_state(0.002))                             # back near the target: latched
    assert bench.spin_until(lambda: len(bench.received["rotor_lifts"]) >= 2)
    assert bench.received["rotor_lifts"][-1].effort == pytest.approx([0.95 * HOVER] * 4)
    assert bench.spin_until(lambda: any("left the geofence" in st.message for st in errors()))


def test_the_observer_takes_the_arm_joint_state_and_drops_a_bad_one(bench):
    from aerial_ftc.nodes.fault_observer import FaultObserverNode
    s = load_scenario(CONTROLLER, sensor={"joint_states": True})
    node = FaultObserverNode(s, context=bench.context)
    bench.add(node)
    bench.listen(DiagnosticArray, "/diagnostics")
    joints = bench.publisher(JointState, "arm/joint_states")
    bench.connected(joints)

    def joint(t, position, velocity, names=("arm_joint",)):
        return JointState(header=hover_state(t).header, name=list(names), position=position,
                          velocity=velocity)
    joints.publish(joint(0.001, [0.2], [1.5]))
    assert bench.spin_until(lambda: node.joint_at(convert.stamp_pair(0.001)) is not None)
    assert node.joint_at(convert.stamp_pair(0.001)) == (0.2, 1.5)
    assert node.joint_at(convert.stamp_pair(0.0005)) is None        # none stamped before it

    def reported(words):
        return bench.spin_until(lambda: any(words in st.message
                                            for a in bench.received["/diagnostics"]
                                            for st in a.status))
    joints.publish(joint(0.002, [float("nan")], [0.0]))
    assert reported("without a finite position and velocity")
    joints.publish(joint(0.004, [0.3, 0.0], [0.1, 0.0], names=("gripper", "wrist")))
    assert reported("names ['gripper', 'wrist'] but not 'arm_joint'")   # which one is the arm?
    joints.publish(joint(0.003, [0.3], []))          # no velocity: reported again
    assert bench.spin_until(lambda: sum("without a finite" in st.message
                                        for a in bench.received["/diagnostics"]
                                        for st in a.status) >= 2)
    assert node.joint_at(convert.stamp_pair(0.01)) == (0.2, 1.5)    # the bad ones were dropped


def test_the_observer_is_told_the_measurement_delay_by_default_and_by_parameter(bench):
    """measurement_delay_s: the scenario's (observer.measurement_delay_s, else sensor.delay_s)
    unless the parameter says otherwise; read only, and what the core observer steps with."""
    from rclpy.parameter import Parameter

    from aerial_ftc.nodes.fault_observer import FaultObserverNode
    s = load_scenario(CONTROLLER, sensor={"delay_s": 0.003})
    node = bench.add(FaultObserverNode(s, context=bench.context))
    assert node.get_parameter("measurement_delay_s").value == pytest.approx(0.003)
    assert (node.observer.delay_steps, node.observer.delayed) == (3, True)
    told = bench.add(FaultObserverNode(s, context=bench.context, parameter_overrides=[
        Parameter("measurement_delay_s", value=0.0015)]))
    assert (told.observer.delay_steps, told.observer.delay_share) == (1, pytest.approx(0.5))
    assert not told.set_parameters([Parameter("measurement_delay_s", value=0.0)])[0].successful
