"""Real time and separate processes: the plant's deadline accounting (on a clock of the test's
own, so nothing here depends on the machine's speed), the controller's use of the estimate
whichever of state and estimate arrives first, and the bench's separate-process harness."""

import math
from pathlib import Path

import pytest

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.nodes import convert
from aerial_ftc.nodes.anftsm_controller import ControllerNode
from aerial_ftc.nodes.plant_simulator import CATCH_UP, Deadlines

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
DT = 0.001


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_deadlines_count_late_steps_and_answers_that_missed_the_next_step():
    clock = Clock()
    d = Deadlines(DT, clock)
    d.published()                       # state 0 at t = 0
    clock.t = 0.0004
    d.answer()                          # answered in 0.4 ms
    d.answer()                          # a second answer to the same state is not counted
    clock.t = 0.001
    assert d.due() == 1
    d.integrating(0)                    # on time, with its answer
    d.published()                       # state 1, never answered
    clock.t = 0.0021
    assert d.due() == 2
    d.integrating(1)                    # 0.1 ms late, the lifts of state 0 held
    d.published()
    clock.t = 0.00255                   # a tick up to dt/2 early is step 2's own
    assert d.due() == 3
    d.integrating(2)
    clock.t = 0.0061                    # 3 steps behind: the next ones run back to back
    assert d.due() == 6 and d.behind(3) == 3
    s = d.summary()
    assert s["steps"] == "3" and s["answers_missed"] == "2"
    assert float(s["answer_latency_ms_p50"]) == pytest.approx(0.4)
    assert float(s["lateness_ms_max"]) == pytest.approx(0.1)
    assert float(s["lateness_ms_p50"]) == pytest.approx(0.0, abs=1e-9)
    assert s["steps_late_over_dt"] == "0"
    d.integrating(3)                    # step 3 was due at 4 ms: 2.1 ms late
    assert d.summary()["steps_late_over_dt"] == "1"
    clock.t = 0.1001                    # a stall: at most CATCH_UP steps, the rest slips
    assert d.behind(4) == CATCH_UP
    assert float(d.summary()["slipped_ms"]) == pytest.approx(1e3 * (0.1 - (4 + CATCH_UP) * DT))
    assert d.due() == 4 + CATCH_UP


def test_deadlines_of_a_run_without_steps_say_nan_not_a_crash():
    s = Deadlines(DT, Clock()).summary()
    assert s["steps"] == "0" and s["answer_latency_ms_p99"] == "nan"


def state_at(k):
    return convert.stamp_pair(k * DT), convert.pose_twist([0.0, 0.0, 0.5] + [0.0] * 9)[:7], \
        convert.pose_twist([0.0, 0.0, 0.5] + [0.0] * 9)[7:]


def test_the_estimate_answering_state_k_acts_from_state_k_plus_1_whichever_arrives_first(bench):
    """Lockstep between processes: the observer's answer to state k may reach the controller
    before state k itself. Either way the controller uses it from state k + 1 on, as the core
    loop does (docs/ros.md, "Lockstep")."""
    node = bench.add(ControllerNode(load_scenario(CONTROLLER), context=bench.context))
    stamp, pose, twist = state_at(0)
    node.on_state(stamp, pose, twist)
    node.on_estimate(convert.stamp_pair(1 * DT), (0.3, 0.0, 0.0))   # before state 1
    node.on_state(*state_at(1))
    assert node.rho_hat == [0.0, 0.0, 0.0]
    node.on_state(*state_at(2))
    assert node.rho_hat == [0.3, 0.0, 0.0]
    node.on_estimate(convert.stamp_pair(2 * DT), (0.2, 0.0, 0.0))   # after state 2, as usual
    node.on_estimate(convert.stamp_pair(3 * DT), (0.1, 0.0, 0.0))   # and the next, early
    node.on_state(*state_at(3))
    assert node.rho_hat == [0.2, 0.0, 0.0]
    node.on_state(*state_at(4))
    assert node.rho_hat == [0.1, 0.0, 0.0]


@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_the_bench_flies_every_node_as_a_process_of_its_own(domain_id, realtime):
    from aerial_ftc.benchmarks import separate_processes
    m = separate_processes(CONTROLLER, duration=0.3, realtime=realtime, domain=domain_id)
    assert m["steps"] == 300 and m["wall_s"] > 0.0
    if realtime:        # every step is accounted for, late or not
        assert m["realtime_steps"] == 300 and 0 <= m["answers_missed"] <= 300
        # where an answer came its latency is a time; a 0.3 s run on a machine whose cores are
        # busy elsewhere can end before the first (no latency: then every step missed its answer)
        latency = m["answer_latency_ms_p50"]
        assert latency > 0.0 if math.isfinite(latency) else m["answers_missed"] == 300


def test_the_bench_measures_one_hop_between_two_processes(domain_id):
    from aerial_ftc.benchmarks import hop_latency
    h = hop_latency("events", count=50, domain=domain_id)
    assert h["hops"] == 45 and 0.0 < h["p50_us"] <= h["p99_us"] <= h["max_us"]
