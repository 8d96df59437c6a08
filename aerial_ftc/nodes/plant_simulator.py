"""``plant_simulator``: the aerial robot of the scenario, stepped in lockstep or in real time.

Publishes ``state`` (measured: with the scenario's noise), ``ground_truth/state``,
``ground_truth/disturbance`` (true tau + d per channel) and ``/clock``; takes ``rotor_lifts``
and ``fault/injected`` (the attitude-channel faults; rotor faults, the arm motion, the external
disturbance and the noise come from the scenario).

The plant, its exogenous inputs, the noise and the divergence check are the core's
:class:`~aerial_ftc.core.loop.ClosedLoop`, the one the ROS-free simulation flies; this node only
moves its numbers over topics and keeps time.

Lockstep (docs/ros.md): state k goes out; the plant steps to k + 1 only when every configured
participant has answered with its message stamped t_k; a participant that has not answered
within ``step_timeout_s`` (wall clock) ends the run with status ``timeout``, naming it.
``realtime``: the plant steps on a wall timer and holds the last inputs (zero-order hold).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..core.loop import ClosedLoop, Status, ended
from ..core.model import takes_lifts
from ..core.scenario import Scenario
from . import cdr, convert
from .executors import make_executor, spin_while
from .params import declare, declare_choice, run_node, scenario_of, simulation_only
from .recorder import MATCHED_TOPIC

#: participant -> the topic whose message answers a state
PARTICIPANTS = {"controller": "rotor_lifts", "observer": "fault_estimate",
                "fault_injector": "fault/injected"}
#: wall time the participants' answer publishers get to match the plant's readers from their
#: side, which the plant cannot see, before the first state: the plant sees its readers know
#: the writer, and an answer sent before the writer knows them is lost (a step-0 timeout once
#: in three loaded suite runs without it)
PARTICIPANT_SETTLE_S = 1.0
#: steps between two divergence checks (the core's criteria, vectorized, on the states sent)
CHECK = 100
#: real time: the most steps one late tick catches up at once (the rest of a stall slips)
CATCH_UP = 10


class Deadlines:
    """Real time: how well the loop kept its deadlines. Per step, how late the plant's tick came
    against its schedule (wall start + k dt) and how long the controller took to answer the
    state (publish to the arrival of the rotor lifts stamped with it); an answer that had not
    arrived when the next step was integrated is a missed deadline (the plant held the lifts
    before). ``clock``: wall seconds (a test's own clock)."""

    def __init__(self, dt: float, clock: Callable[[], float] = time.perf_counter) -> None:
        self.dt, self.clock = dt, clock
        self.lateness: list[float] = []     # s, per step integrated
        self.latency: list[float] = []      # s, per answered state
        self.missed = 0
        self.start = self.sent = clock()
        self.answered = True
        self.slipped = 0.0                  # s the schedule was moved on by after stalls

    def published(self) -> None:
        self.sent, self.answered = self.clock(), False

    def answer(self) -> None:
        """The controller's answer to the latest state arrived (the first one counts)."""
        if not self.answered:
            self.latency.append(self.clock() - self.sent)
            self.answered = True

    def due(self) -> int:
        """The step the schedule has reached: states up to this one should have been sent. The
        timer ticks on the schedule's boundaries, jittered both ways: a tick up to dt/2 early
        is that step's tick (else every early tick would be followed by two steps at once)."""
        return int((self.clock() - self.start) / self.dt + 0.5)

    def behind(self, k: int) -> int:
        """Steps due now, the state of step k the latest sent. More than :data:`CATCH_UP`: a
        stall (of this process, or the machine), which the plant does not integrate in one
        burst of held inputs -- the schedule slips by the rest, and the run's real-time
        factor shows it."""
        due = self.due() - k
        if due > CATCH_UP:
            self.start += (due - CATCH_UP) * self.dt
            self.slipped += (due - CATCH_UP) * self.dt
            due = CATCH_UP
        return due

    def integrating(self, k: int) -> None:
        """Step k is integrated now (its state was the latest published)."""
        self.lateness.append(self.clock() - (self.start + (k + 1) * self.dt))
        self.missed += not self.answered

    def summary(self) -> dict[str, str]:
        """Percentiles in ms, the counts, for /diagnostics and the log."""
        def ms(values: list[float], q: float) -> str:
            return f"{1e3 * float(np.percentile(values, q)):.3f}" if values else "nan"
        late = sum(v > self.dt for v in self.lateness)
        return {"steps": str(len(self.lateness)), "steps_late_over_dt": str(late),
                "lateness_ms_p50": ms(self.lateness, 50),
                "lateness_ms_p99": ms(self.lateness, 99),
                "lateness_ms_max": ms(self.lateness, 100),
                "answers_missed": str(self.missed),
                "answer_latency_ms_p50": ms(self.latency, 50),
                "answer_latency_ms_p99": ms(self.latency, 99),
                "answer_latency_ms_max": ms(self.latency, 100),
                "slipped_ms": f"{1e3 * self.slipped:.3f}"}


class PlantSimulatorNode(Node):
    def __init__(self, scenario: Scenario | None = None, **kwargs: Any) -> None:
        simulation_only("plant_simulator")
        super().__init__("plant_simulator", **kwargs)
        s = scenario or scenario_of(self)
        if not takes_lifts(s.plant.model):
            raise ValueError(f"plant_simulator flies a plant of rotor lifts; the {s.plant.model} "
                             "plant takes u1..u6: run it with --backend core")
        self.mode = declare_choice(self, "mode", "lockstep", ("lockstep", "realtime"),
                                   "lockstep: step when every participant answered; realtime: step "
                                   "on a wall timer, inputs held")
        default = (["controller", "fault_injector"]
                   + (["observer"] if s.observer.type != "none" else []))
        self.participants = declare(self, "participants", default, "lockstep participants that "
                                    "must answer every state: controller, observer, fault_injector",
                                    read_only=True)
        unknown = sorted(set(self.participants) - set(PARTICIPANTS))
        if unknown:
            raise ValueError(f"plant_simulator: unknown participants {unknown}; "
                             f"known: {sorted(PARTICIPANTS)}")
        self.recorders = declare(self, "recorders", 0, "recorders (ros2 run aerial_ftc recorder) "
                                 "to wait for before the first state, as separate processes: each "
                                 "subscribes to every topic the plant publishes", low=0, high=16,
                                 read_only=True)
        self.step_timeout = declare(self, "step_timeout_s", 5.0, "wall-clock time a participant "
                                    "may take to answer a state, from the first state on, before "
                                    "the run ends with status timeout (s); acts at once",
                                    low=0.001, high=3600.0,
                                    live=lambda v: setattr(self, "step_timeout", v))
        self.wait_timeout = declare(self, "wait_timeout_s", 0.0, "wall-clock time to wait for "
                                    "the participants before the first state, then the run ends "
                                    "with status timeout (s; 0: forever); acts at once",
                                    low=0.0, high=86400.0,
                                    live=lambda v: setattr(self, "wait_timeout", v))
        self.started = False
        #: real time: the deadlines kept and missed (from the first state on)
        self.deadlines: Deadlines | None = None
        self.scenario, self.dt, self.steps = s, s.dt, s.steps
        self.loop = ClosedLoop([s], check_every=CHECK)
        self.lifts = [self.loop.params.hover_lift] * 4
        self.rho = [0.0, 0.0, 0.0]
        self.answered_for: dict[str, bool] = {}
        self.status, self.reason, self.done = "ok", "", False
        # called once when the run ends (the in-process launcher)
        self.on_done: Callable[[], object] | None = None
        # called with k every 500 steps (progress)
        self.on_step: Callable[[int], None] | None = None
        self.waiting_since = time.monotonic()
        self.wall_start, self.wall = time.perf_counter(), 0.0
        self.diag = convert.Diagnostics(self, "simulation")
        self.state_out = convert.Topic(self, Odometry, "state")
        self.truth_out = convert.Topic(self, Odometry, "ground_truth/state")
        self.dist_out = convert.Topic(self, AccelStamped, "ground_truth/disturbance")
        # sim time; reliable and deep as the data topics, since it also paces the fault injector
        self.clock_out = convert.Topic(self, ClockMsg, "/clock")
        self.outputs = convert.outputs(self.state_out, self.truth_out, self.dist_out,
                                       self.clock_out)
        # the arm's joint encoder, where the scenario measures it (sensor.joint_states)
        self.joint_out = None
        if s.measured_arm() is not None:
            self.joint_out = self.create_publisher(JointState, "arm/joint_states",
                                                   convert.DATA_QOS)
            self.joint_msg = JointState(name=[convert.ARM_JOINT])
        # the scenario itself, latched: a bag of the run holds everything needed to report on it
        self.scenario_pub = self.create_publisher(String, "scenario", convert.LATCHED_QOS)
        self.scenario_pub.publish(String(data=yaml.safe_dump(s.raw, sort_keys=False)))
        # the answers, per participant's answer topic (PARTICIPANTS)
        self.answers_in = {
            "rotor_lifts": convert.subscribe(self, JointState, "rotor_lifts", cdr.efforts,
                                             self.on_lifts),
            "fault/injected": convert.subscribe(self, Vector3Stamped, "fault/injected",
                                                cdr.vector, self.on_fault),
            "fault_estimate": convert.subscribe(self, Vector3Stamped, "fault_estimate",
                                                cdr.vector, self.on_estimate)}
        # the separate recorders' matching (recorder.MATCHED_TOPIC): hardware_id -> topic -> n
        self.recorder_reports: dict[str, dict[str, int]] = {}
        if self.recorders:
            self.create_subscription(DiagnosticStatus, MATCHED_TOPIC, self.on_recorder,
                                     convert.LATCHED_QOS)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "lockstep":     # the step timeout, checked 20 times a second
            self.create_timer(0.05, self.check_timeout, clock=self.steady)
        self.get_logger().info(
            f"{s.name}: {self.mode}, dt {s.dt:g} s, {s.duration:g} s; waits for "
            f"{', '.join(self.participants) or 'no participant'}"
            + (f" and {self.recorders} recorder(s)" if self.recorders else ""))

    def missing(self) -> list[str]:
        """The participants (and recorders) not yet there. A participant is a node that reads
        its input (``state``; ``/clock`` for the fault injector; also ``arm/joint_states`` for
        the observer where the plant publishes it) and publishes its answer (:data:`PARTICIPANTS`),
        whatever its name; a ``ros2 topic echo /state`` or rviz reads but answers nothing, and
        does not count. A recorder is a node other than those that reads every topic of the
        plant."""
        def nodes(infos):
            return {(i.node_namespace, i.node_name) for i in infos}

        def readers(topic):
            return nodes(self.get_subscriptions_info_by_topic(topic))
        absent = []
        taken: set = set()
        for p in self.participants:
            inputs = ["/clock"] if p == "fault_injector" else ["state"]
            if p == "observer" and self.joint_out is not None:
                inputs.append("arm/joint_states")
            able = nodes(self.get_publishers_info_by_topic(PARTICIPANTS[p]))
            for topic in inputs:
                able &= readers(topic)
            if not able:
                absent.append(p)
            taken |= able
        if self.recorders:
            topics = self.recorded_topics()
            every = set.intersection(*(readers(t) for t in topics))
            short = self.recorders - len(every - taken)
            if short > 0:
                absent.append(f"{short} recorder(s)")
            elif (unreported := self.recorders - self.recorders_matched(topics)) > 0:
                absent.append(f"{unreported} recorder(s) to report every publisher matched "
                              f"({MATCHED_TOPIC})")
        if not absent and not self._matched():
            absent.append("the matching of their subscriptions to this plant")
        return absent

    def on_recorder(self, msg: DiagnosticStatus) -> None:
        counts = {}
        for kv in msg.values:
            try:
                counts[kv.key] = int(kv.value)
            except ValueError:
                return                      # not a recorder's report: ignored
        self.recorder_reports[msg.hardware_id] = counts

    def recorded_topics(self) -> list[str]:
        """The topics (resolved) a bag of the run needs, which a recorder must read: the
        plant's and the participants' answers (a recorder that took the injector's first
        fault/injected late missed steps of the run: its bag could not be reported)."""
        topics = [t.pub.topic_name for t in (self.state_out, self.truth_out, self.dist_out,
                                             self.clock_out)]
        topics += [self.answers_in[PARTICIPANTS[p]].topic_name for p in self.participants]
        if self.joint_out is not None:
            topics.append(self.joint_out.topic_name)
        return topics

    def recorders_matched(self, topics: list[str]) -> int:
        """How many recorders report a reader matched to every publisher the graph shows on
        each of ``topics``."""
        needed = {t: self.count_publishers(t) for t in topics}
        return sum(all(report.get(t, 0) >= n for t, n in needed.items())
                   for report in self.recorder_reports.values())

    def _matched(self) -> bool:
        """Every participant and recorder seen in the graph is also matched, both ways: the
        plant's publishers to their readers (at least as many matched readers as those need),
        and each participant's answer to the plant's subscription. The graph shows an endpoint
        before DDS has matched it, and a state or an answer sent before would be lost."""
        on_state = sum(p in self.participants for p in ("controller", "observer")) + self.recorders
        on_clock = ("fault_injector" in self.participants) + self.recorders
        joints = (self.joint_out is None or self.joint_out.get_subscription_count()
                  >= ("observer" in self.participants) + self.recorders)
        answers = all(self.answers_in[PARTICIPANTS[p]].get_publisher_count() >= 1
                      for p in self.participants)
        return (joints and answers and self.state_out.pub.get_subscription_count() >= on_state
                and self.clock_out.pub.get_subscription_count() >= on_clock
                and all(t.pub.get_subscription_count() >= self.recorders
                        for t in (self.truth_out, self.dist_out)))

    def interfered(self, topic: str) -> bool:
        """Whether another participant publishes on this answer topic, the controller's, the
        observer's or the injector's: then, from the first state on, the run ends as
        ``interfered`` before that message acts (its numbers would not be the method's). The
        reader's matched publishers: a message comes only from a matched one, so the first of
        a second publisher is caught (docs/security.md)."""
        n = self.answers_in[topic].get_publisher_count()
        if n > 1 and self.started and not self.done:
            self.stop("interfered", f"{n} publishers on {topic} at t = {self.k * self.dt:.3f} s: "
                      "another participant fed the run")
        return n > 1 and self.started

    def participants_listening(self) -> bool:
        """Every participant and recorder is there and matched (:meth:`missing`)."""
        return not self.missing()

    @property
    def finished(self) -> bool:
        """The run has ended (run_node stops spinning)."""
        return self.done

    def interrupt(self) -> None:
        """Ctrl-C: the run ends as interrupted (before the first state too)."""
        self.stop("interrupted", f"stopped by the user (Ctrl-C) at t = {self.k * self.dt:.3f} s"
                  if self.started else "stopped by the user (Ctrl-C) before the first state")

    def exit_code(self) -> int:
        """0: the run completed (ok); 130: interrupted by Ctrl-C; 1: it ended diverged, lost or
        timeout (docs/ros.md, "Exit codes and Ctrl-C")."""
        return {"ok": 0, "interrupted": 130}.get(self.status, 1) if self.done else 130

    def start(self) -> None:
        """Publish the first state. Lockstep: the participants' answers drive the rest; real
        time: a wall timer steps the plant from now on (never before: nothing is integrated
        until the run is started)."""
        self.wall_start = time.perf_counter()
        self.started = True
        if self.mode == "realtime":
            self.deadlines = Deadlines(self.dt)
        for p in self.participants:        # two controllers answering at once: say so
            answering = sorted({i.node_name for i in
                                self.get_publishers_info_by_topic(PARTICIPANTS[p])})
            if len(answering) > 1:
                self.get_logger().warning(f"{len(answering)} nodes publish {PARTICIPANTS[p]} "
                                          f"({', '.join(answering)}): the {p}'s answers may be "
                                          "any of theirs")
        self.publish_state()
        if self.mode == "realtime":
            self.create_timer(self.dt, self.tick, clock=self.steady)

    def publish_state(self) -> None:
        """Publish step k: /clock, the true and the measured state, the true disturbance."""
        truth = self.loop.truth()
        measured = self.loop.measure(truth)
        stamp = convert.stamp_pair(self.loop.time)
        if self.joint_out is not None:      # before the state, which the observer answers
            q, q_dot = self.loop.joint_state()
            msg = self.joint_msg
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
            msg.position, msg.velocity = [q], [q_dot]
            self.joint_out.publish(msg)
        # the state first: the controller's answer to it is the loop's critical path
        self.state_out.send(stamp, measured)
        if self.deadlines is not None:
            self.deadlines.published()
        self.clock_out.send(stamp, ())
        self.truth_out.send(stamp, truth)
        self.dist_out.send(stamp, self.loop.disturbance())
        self.answered_for = {}
        self.waiting_since = time.monotonic()

    @property
    def k(self) -> int:
        """The step whose state was published last."""
        return self.loop.k

    def _answer(self, who: str, stamp):
        if self.done:
            return
        current = convert.step_index(stamp, self.dt) == self.k
        if self.deadlines is not None and who == "controller" and current:
            self.deadlines.answer()
        if self.mode == "lockstep" and current:
            self.answered_for[who] = True
            if all(self.answered_for.get(p) for p in self.participants):
                self.advance()

    def _current(self, stamp) -> bool:
        """In lockstep only the answer to the current state counts (anything else is late or
        stray and must not change the run); in real time the latest message counts."""
        return self.mode != "lockstep" or convert.step_index(stamp, self.dt) == self.k

    def on_lifts(self, stamp: tuple[int, int], effort: tuple[float, ...]) -> None:
        if not self._current(stamp) or self.interfered("rotor_lifts"):
            return
        if len(effort) == 4 and convert.finite(effort):
            self.lifts = list(effort)
        else:
            self.diag.report("error", "rotor_lifts rejected (need 4 finite efforts); "
                             "holding the last", self.k * self.dt)
        self._answer("controller", stamp)

    def on_fault(self, stamp: tuple[int, int], rho: tuple[float, ...]) -> None:
        if not self._current(stamp) or self.interfered("fault/injected"):
            return
        if convert.finite(rho) and all(0.0 <= v <= 1.0 for v in rho):
            self.rho = list(rho)
        else:
            self.diag.report("error", "fault/injected rejected (rho must be finite, in [0, 1]): "
                             f"{list(rho)}", self.k * self.dt)
        self._answer("fault_injector", stamp)

    def on_estimate(self, stamp: tuple[int, int], values: tuple[float, ...]) -> None:
        if not self.interfered("fault_estimate"):
            self._answer("observer", stamp)

    def tick(self) -> None:
        """Real time: step with the inputs last received (zero-order hold) and publish the
        next state, as many steps as the schedule (t = wall time since the start) has reached:
        a late tick catches up, so simulated time keeps to the wall clock, and each step that
        ran late is counted (:class:`Deadlines`); after a longer stall the schedule slips."""
        for _ in range(self.deadlines.behind(self.k)):
            if self.done:
                break
            self.deadlines.integrating(self.k)
            self.advance()

    def advance(self) -> None:
        """Step the plant over [t_k, t_k+1) with the inputs held, then publish state k + 1."""
        if self.done:
            return
        loop = self.loop
        loop.advance(self.lifts, self.rho)
        valid = int(loop.valid_until[0])
        if valid < self.steps:          # diverged, or lost: out of the geofence
            outcome = Status(loop.outcome[0])
            self.stop(outcome.value, ended(outcome, valid * self.dt))
            return
        if loop.k >= self.steps:
            self.stop("ok", "")
            return
        if self.on_step is not None and loop.k % 500 == 0:
            self.on_step(loop.k)
        self.publish_state()

    @property
    def steps_run(self) -> int:
        """Steps whose data the run's metrics cover: all of them, up to the first unhealthy
        state (diverged) or the first outside the geofence (lost), or up to where it stopped."""
        if self.status == "ok":
            return self.steps
        return int(self.loop.valid_until[0]) if self.status in ("diverged", "lost") else self.k

    def check_timeout(self) -> None:
        if self.done or self.mode != "lockstep" or not self.started:
            return                  # the timeout counts from the first state
        waited = time.monotonic() - self.waiting_since
        if waited > self.step_timeout:
            missing = [p for p in self.participants if not self.answered_for.get(p)]
            self.stop("timeout", f"step {self.k} (t = {self.k * self.dt:.3f} s): no answer from "
                         f"{', '.join(missing)} within {self.step_timeout:g} s")

    def stop(self, status: str, reason: str) -> None:
        """End the run with ``status`` (ok, diverged, timeout, interrupted) and its reason: the
        outcome goes to /diagnostics and ``on_done`` is called; nothing is published after."""
        if self.done:
            return
        self.status, self.reason, self.done = status, reason, True
        self.wall = time.perf_counter() - self.wall_start
        t = self.k * self.dt
        # the run's outcome, also for a report built from a bag (docs/recording.md)
        outcome = {"status": status, "reason": reason, "steps": self.steps_run,
                   "wall_time_s": repr(self.wall), "mode": self.mode}
        if self.deadlines is not None:
            kept = self.deadlines.summary()
            outcome.update({f"realtime_{k}": v for k, v in kept.items()})
            self.get_logger().info(
                f"real time: {kept['steps']} steps, {kept['steps_late_over_dt']} integrated more "
                f"than dt late (lateness p50 {kept['lateness_ms_p50']} ms, p99 "
                f"{kept['lateness_ms_p99']} ms, max {kept['lateness_ms_max']} ms); the "
                f"controller's answer came after the next step {kept['answers_missed']} times "
                f"(latency p50 {kept['answer_latency_ms_p50']} ms, p99 "
                f"{kept['answer_latency_ms_p99']} ms, max {kept['answer_latency_ms_max']} ms); "
                f"stalls slipped the schedule by {kept['slipped_ms']} ms")
        if status == "ok":
            self.diag.report("ok", "run complete", t, force=True, **outcome)
            self.get_logger().info(f"run complete: {self.steps} steps, {self.wall:.3f} s wall")
        else:
            self.diag.report("error",
                             f"{'lockstep timeout' if status == 'timeout' else status}: {reason}",
                             t, force=True, **outcome)
            log = self.get_logger().warning if status == "interrupted" else self.get_logger().error
            log(f"run ended ({status}): {reason}")
        if self.on_done is not None:
            self.on_done()


def _run(node: PlantSimulatorNode):
    """As its own process: wait until every participant is there (forever, or
    ``wait_timeout_s``), saying every 5 s who is missing, then run the scenario once."""
    executor = make_executor(node.context)
    executor.add_node(node)
    began = said = time.monotonic()

    def waiting() -> bool:
        nonlocal said
        missing = node.missing()
        if not missing or node.done:
            return False
        now = time.monotonic()
        if node.wait_timeout > 0.0 and now - began > node.wait_timeout:
            node.stop("timeout", f"before the first state: {', '.join(missing)} did not come "
                      f"within wait_timeout_s = {node.wait_timeout:g} s")
        elif now - said > 5.0:
            node.get_logger().info(f"waiting for {', '.join(missing)} (for {now - began:.0f} s)")
            said = now
        return True

    spin_while(executor, node.context, waiting)
    if not node.done:
        # the participants' publishers must know this plant's readers (and the recorders')
        # from their side too, which neither can see: give that discovery the time it takes
        # on one host (docs/ros.md)
        settle = time.monotonic() + PARTICIPANT_SETTLE_S
        spin_while(executor, node.context, lambda: time.monotonic() < settle, period=0.05)
    if not node.done:
        node.start()
    spin_while(executor, node.context, lambda: not node.done)
    executor.remove_node(node)


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimulatorNode, args, spin=_run)
