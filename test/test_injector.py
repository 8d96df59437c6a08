"""The fault injector's interface: ``~/inject`` answers every call, a set ``rho`` is the fault
``~/inject`` applies, and ``rho`` takes integers and refuses what it cannot apply, in words."""

import os
from pathlib import Path

import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.nodes import convert
from aerial_ftc.nodes.fault_injector import FaultInjectorNode

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"


@pytest.fixture
def domain_id():
    """Domains 201..210, apart from the rest of the suite's."""
    return 201 + os.getpid() % 10


@pytest.fixture
def injector(bench):
    """The injector of the shipped scenario (a fault schedule), fed /clock by the probe."""
    node = bench.add(FaultInjectorNode(load_scenario(CONTROLLER), context=bench.context))
    bench.listen(Vector3Stamped, "fault/injected")
    pub = bench.publisher(ClockMsg, "/clock")
    bench.connected(pub)

    def answer(t):
        """The injected fault the node answers the sample of sim time ``t`` with."""
        return convert.values_of(bench.answer(pub, ClockMsg(clock=convert.stamp(t)),
                                              "fault/injected"))

    return node, answer


def _call(bench, service):
    client = bench.probe.create_client(Trigger, f"fault_injector/{service}")
    assert bench.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert bench.spin_until(future.done)
    return future.result()


def test_a_hundred_quick_inject_calls_all_get_an_answer(bench, injector):
    client = bench.probe.create_client(Trigger, "fault_injector/inject")
    assert bench.spin_until(client.service_is_ready)
    futures = [client.call_async(Trigger.Request()) for _ in range(100)]
    bench.spin_until(lambda: all(f.done() for f in futures), timeout=30.0)
    answered = [f for f in futures if f.done()]
    assert len(answered) == 100
    assert all(f.result().success for f in answered)


def test_a_set_rho_is_the_fault_inject_applies_from_the_next_step(bench, injector):
    node, answer = injector
    assert node.has_schedule                   # the shipped scenario: inject would run it
    assert answer(0.1) == [0.0, 0.0, 0.0]
    assert node.set_parameters([Parameter("rho", value=[0.2, 0.0, 0.0])])[0].successful
    assert answer(0.2) == [0.0, 0.0, 0.0]      # set, not yet injected
    reply = _call(bench, "inject")
    assert reply.success and "rho = [0.2, 0.0, 0.0]" in reply.message
    assert answer(0.3) == [0.2, 0.0, 0.0]
    assert answer(7.5) == [0.2, 0.0, 0.0]      # the schedule's 7 s step does not come back
    assert _call(bench, "clear").success and answer(7.6) == [0.0, 0.0, 0.0]


def test_inject_runs_the_schedule_while_rho_was_never_set(bench, injector):
    node, answer = injector
    reply = _call(bench, "inject")
    assert reply.success and "schedule" in reply.message
    assert node.mode == "schedule"


def test_integer_rho_is_taken_as_numbers(bench, injector):
    node, answer = injector
    result = node.set_parameters([Parameter("rho", value=[1, 0, 0])])[0]
    assert result.successful, result.reason
    assert node.rho == [1.0, 0.0, 0.0]
    assert node.get_parameter("rho").type_ == Parameter.Type.DOUBLE_ARRAY
    assert _call(bench, "inject").success and answer(0.1) == [1.0, 0.0, 0.0]


@pytest.mark.parametrize("value, reason", [
    ([0.2, 0.0], "3 values (roll, pitch, yaw), got 2"),
    ([0.2, 0.0, 0.0, 0.0], "3 values (roll, pitch, yaw), got 4"),
    ([1.5, 0.0, 0.0], "[0, 1]"),
    ([2, 0, 0], "[0, 1]"),
    (["a", "b", "c"], "type"),          # rclpy's own refusal of another type
    (0.2, "type"),
])
def test_a_rho_that_cannot_be_applied_is_refused_in_words(bench, injector, value, reason):
    node, answer = injector
    result = node.set_parameters([Parameter("rho", value=value)])[0]
    assert not result.successful
    assert reason in result.reason, result.reason
    assert node.rho == [0.0, 0.0, 0.0] and list(node.get_parameter("rho").value) == [0.0] * 3
