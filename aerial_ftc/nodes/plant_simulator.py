"""``plant_simulator``: the aerial robot of the scenario, stepped in lockstep or in real time.

Publishes ``state`` (measured: with the scenario's noise), ``ground_truth/state``,
``ground_truth/disturbance`` (true tau + d per channel) and ``/clock``; takes ``rotor_lifts``
and ``fault/injected`` (the attitude-channel faults; rotor faults, the arm motion, the external
disturbance and the noise come from the scenario).

Lockstep (DESIGN §4): state k goes out; the plant steps to k + 1 only when every configured
participant has answered with its message stamped t_k; a participant that has not answered
within ``step_timeout_s`` (wall clock) ends the run with status ``timeout``, naming it.
``realtime``: the plant steps on a wall timer and holds the last inputs (zero-order hold).
"""

from __future__ import annotations

import time

import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..core.backend import SCALAR
from ..core.model import PlantParams, QuadrotorPlant
from ..core.scenario import exogenous
from ..core.simulate import healthy
from . import cdr, convert
from .params import declare, declare_choice, run_node, scenario_of

#: participant -> the topic whose message answers a state
PARTICIPANTS = {"controller": "rotor_lifts", "observer": "fault_estimate", "fault_injector": "fault/injected"}
CHUNK = 1000
#: steps between two divergence checks (the core's criteria, vectorized, on the states sent)
CHECK = 100


class PlantSimulatorNode(Node):
    def __init__(self, scenario=None, **kwargs):
        super().__init__("plant_simulator", **kwargs)
        s = scenario or scenario_of(self)
        if s.plant["model"] != "quadrotor":
            raise ValueError("plant_simulator flies the quadrotor plant (rotor lifts in); "
                             "run the decoupled plant with --backend core")
        self.mode = declare_choice(self, "mode", "lockstep", ("lockstep", "realtime"), "lockstep: step when "
                                   "every participant answered; realtime: step on a wall timer, inputs held")
        default = ["controller", "fault_injector"] + (["observer"] if s.observer["type"] != "none" else [])
        self.participants = declare(self, "participants", default, "lockstep participants that must "
                                    "answer every state: controller, observer, fault_injector", read_only=True)
        unknown = sorted(set(self.participants) - set(PARTICIPANTS))
        if unknown:
            raise ValueError(f"plant_simulator: unknown participants {unknown}; known: {sorted(PARTICIPANTS)}")
        self.recorders = declare(self, "recorders", 0, "recorders (ros2 run aerial_ftc recorder) to wait "
                                 "for before the first state, as separate processes: each subscribes to "
                                 "every topic the plant publishes", low=0, high=16, read_only=True)
        self.step_timeout = declare(self, "step_timeout_s", 5.0, "wall-clock time a participant may take "
                                    "to answer a state before the run ends with status timeout (s)",
                                    low=0.001, high=3600.0)
        self.scenario, self.dt, self.steps = s, s.dt, s.steps
        params = PlantParams.from_runs([s.plant], SCALAR)
        self.plant = QuadrotorPlant(params, s.dt, SCALAR)
        self.exo = exogenous(s)
        self.x = self.plant.from_output(s.initial_state.tolist())
        self.k = 0
        self.lifts = [params.hover_lift] * 4
        self.rho = [0.0, 0.0, 0.0]
        self.answered_for: dict[str, bool] = {}
        self.status, self.reason, self.done = "ok", "", False
        self.sent: list = []       # the true states sent since the last divergence check
        self.valid_steps = 0       # states sent and found healthy (the first unchecked one)
        self.on_done = None        # called once when the run ends (the in-process launcher)
        self.on_step = None        # called with k every 500 steps (progress)
        self.waiting_since = time.monotonic()
        self.wall_start, self.wall = time.perf_counter(), 0.0
        self.diag = convert.Diagnostics(self, "simulation")
        self.state_out = convert.Topic(self, Odometry, "state")
        self.state_pub = self.state_out.pub
        self.truth_out = convert.Topic(self, Odometry, "ground_truth/state")
        self.dist_out = convert.Topic(self, AccelStamped, "ground_truth/disturbance")
        # sim time; reliable and deep as the data topics, since it also paces the fault injector
        self.clock_out = convert.Topic(self, ClockMsg, "/clock")
        self.clock_pub = self.clock_out.pub
        # the scenario itself, latched: a bag of the run holds everything needed to report on it
        self.scenario_pub = self.create_publisher(String, "scenario", convert.LATCHED_QOS)
        self.scenario_pub.publish(String(data=yaml.safe_dump(s.raw, sort_keys=False)))
        convert.subscribe(self, JointState, "rotor_lifts", cdr.efforts, self.on_lifts)
        convert.subscribe(self, Vector3Stamped, "fault/injected", cdr.vector, self.on_fault)
        convert.subscribe(self, Vector3Stamped, "fault_estimate", cdr.vector, self.on_estimate)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "lockstep":
            self.create_timer(min(0.5, self.step_timeout / 4), self.check_timeout, clock=steady)
        else:
            self.started = False
            self.create_timer(self.dt, self.tick, clock=steady)
        self._chunk(0)

    # --- time-only signals, a chunk of steps at a time (as the core loop does)
    def _chunk(self, k0: int):
        t = (k0 + np.arange(CHUNK)) * self.dt
        block = self.exo.block(t)
        self.c0 = k0
        self.dist = (block["arm"] + block["external"]).tolist()
        self.ref_position = self.scenario.reference.block(t)["position"]
        self.gain = block["rotor_gain"].tolist() if self.exo.has_rotor_faults else None
        self.stuck = block["rotor_stuck"].tolist() if self.exo.has_rotor_faults else None
        self.noise = self.exo.noise.sample(CHUNK).tolist()

    def participants_listening(self) -> bool:
        """The controller and the observer read ``state``, the fault injector ``/clock``, and
        each recorder every topic of the plant."""
        on_state = sum(p in self.participants for p in ("controller", "observer")) + self.recorders
        on_clock = ("fault_injector" in self.participants) + self.recorders
        return (self.state_pub.get_subscription_count() >= on_state
                and self.clock_pub.get_subscription_count() >= on_clock
                and all(t.pub.get_subscription_count() >= self.recorders for t in (self.truth_out, self.dist_out)))

    def start(self):
        """Publish the first state (lockstep: the participants' answers drive the rest)."""
        self.wall_start = time.perf_counter()
        self.publish_state()

    def publish_state(self):
        i = self.k - self.c0
        t = self.k * self.dt
        truth = self.plant.output(self.x)
        self.sent.append(truth)
        measured = SCALAR.axpy(truth, 1.0, self.noise[i])
        stamp = convert.stamp_pair(t)
        self.clock_out.send(stamp, ())
        self.truth_out.send(stamp, truth)
        self.dist_out.send(stamp, self.dist[i])
        self.state_out.send(stamp, measured)
        self.answered_for = {}
        self.waiting_since = time.monotonic()

    def _answer(self, who: str, stamp):
        if self.mode != "lockstep" or self.done:
            return
        if convert.step_index(stamp, self.dt) == self.k:
            self.answered_for[who] = True
            if all(self.answered_for.get(p) for p in self.participants):
                self.advance()

    def _current(self, stamp) -> bool:
        """In lockstep only the answer to the current state counts (anything else is late or
        stray and must not change the run); in real time the latest message counts."""
        return self.mode != "lockstep" or convert.step_index(stamp, self.dt) == self.k

    def on_lifts(self, stamp, effort):
        if not self._current(stamp):
            return
        if len(effort) == 4 and convert.finite(effort):
            self.lifts = list(effort)
        else:
            self.diag.report("error", "rotor_lifts rejected (need 4 finite efforts); holding the last",
                             self.k * self.dt)
        self._answer("controller", stamp)

    def on_fault(self, stamp, rho):
        if not self._current(stamp):
            return
        if convert.finite(rho) and all(0.0 <= v <= 1.0 for v in rho):
            self.rho = list(rho)
        else:
            self.diag.report("error", f"fault/injected rejected (rho must be finite, in [0, 1]): {list(rho)}",
                             self.k * self.dt)
        self._answer("fault_injector", stamp)

    def on_estimate(self, stamp, values):
        self._answer("observer", stamp)

    def tick(self):
        """Real time: the first tick publishes state 0, every later one steps with the inputs
        last received (zero-order hold) and publishes the next state."""
        if not self.started:
            self.started = True
            self.wall_start = time.perf_counter()
            self.publish_state()
        else:
            self.advance()

    def advance(self):
        """Step the plant over [t_k, t_k+1) with the inputs held, then publish state k + 1."""
        if self.done:
            return
        i = self.k - self.c0
        rows = (self.gain[i], self.stuck[i]) if self.gain is not None else ()
        held = self.plant.held_inputs(self.lifts, self.rho, self.dist[i], *rows)
        try:
            self.x = self.plant.step(self.x, held)
        except (ValueError, OverflowError, ZeroDivisionError):     # float math out of range
            if self._check():
                self._diverged(self.k)
            return
        self.k += 1
        if (self.k % CHECK == 0 or self.k >= self.steps) and not self._check():
            return
        if self.k >= self.steps:
            self._finish("ok", "")
            return
        if self.on_step is not None and self.k % 500 == 0:
            self.on_step(self.k)
        if self.k - self.c0 >= CHUNK:
            self._chunk(self.k)
        self.publish_state()

    def _check(self) -> bool:
        """The core's divergence criteria (``core.simulate.healthy``) on the states sent since
        the last check; on the first unhealthy one the run ends as diverged."""
        k0, n = self.valid_steps, len(self.sent)
        ok = healthy(np.array(self.sent), self.ref_position[k0 - self.c0:k0 + n - self.c0])
        self.sent = []
        if ok.all():
            self.valid_steps = k0 + n
            return True
        self._diverged(k0 + int(ok.argmin()))
        return False

    def _diverged(self, k: int):
        self.valid_steps = k
        self._finish("diverged", f"the vehicle diverged at t = {k * self.dt:.3f} s (docs/model.md)")

    @property
    def steps_run(self) -> int:
        """Steps whose data the run's metrics cover: all of them, up to the first unhealthy
        state (diverged), or up to where it stopped."""
        if self.status == "ok":
            return self.steps
        return self.valid_steps if self.status == "diverged" else self.k

    def check_timeout(self):
        if self.done or self.mode != "lockstep":
            return
        waited = time.monotonic() - self.waiting_since
        if waited > self.step_timeout:
            missing = [p for p in self.participants if not self.answered_for.get(p)]
            self._finish("timeout", f"step {self.k} (t = {self.k * self.dt:.3f} s): no answer from "
                         f"{', '.join(missing)} within {self.step_timeout:g} s")

    def _finish(self, status: str, reason: str):
        self.status, self.reason, self.done = status, reason, True
        self.wall = time.perf_counter() - self.wall_start
        t = self.k * self.dt
        # the run's outcome, also for a report built from a bag (docs/recording.md)
        outcome = {"status": status, "reason": reason, "steps": self.steps_run, "wall_time_s": repr(self.wall),
                   "mode": self.mode}
        if status == "ok":
            self.diag.report("ok", "run complete", t, **outcome)
        else:
            self.diag.report("error", f"{'lockstep timeout' if status == 'timeout' else status}: {reason}", t,
                             **outcome)
            self.get_logger().error(f"run ended ({status}): {reason}")
        if self.on_done is not None:
            self.on_done()


def _run(node: PlantSimulatorNode):
    """As its own process: wait until every participant listens, then run the scenario once."""
    waited = time.monotonic()
    while rclpy.ok() and not node.participants_listening():
        rclpy.spin_once(node, timeout_sec=0.1)
        if time.monotonic() - waited > 5.0:
            node.get_logger().info(f"waiting for the participants {node.participants} to subscribe to state")
            waited = time.monotonic()
    if node.recorders:
        # the participants' publishers must reach the recorders too, which the plant cannot
        # see: give that discovery the time it takes on one host (docs/recording.md)
        settle = time.monotonic() + 1.0
        while rclpy.ok() and time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
    node.start()
    while rclpy.ok() and not node.done:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.get_logger().info(f"run ended: {node.status} {node.reason}".strip())


def main(args=None):
    return run_node(PlantSimulatorNode, args, spin=_run)
