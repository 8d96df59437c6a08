"""``fault_observer``: state and rotor lifts in, fault and disturbance estimates out.

Answers every ``state`` with ``fault_estimate`` (rho_hat of roll, pitch, yaw) and
``disturbance_estimate`` (d_hat, rad/s^2), stamped with that state's time, and
``fault_estimate/confidence``: per channel, the share of the last second in which the channel
was excited enough to identify rho (below 0.5 the estimate is "not identifiable", also on
/diagnostics with the values under ``confidence_roll`` ...). The input u of
eq. (7) is the angular acceleration the last ``rotor_lifts`` asked for (eq. 1), as the core's
observer computes it from the command.

Where the scenario measures the arm's joint (``sensor.joint_states``), the observer takes
``arm/joint_states`` (sensor_msgs/JointState: the joint named ``arm_joint``, or the only one;
position q and velocity q-dot) and answers each state with the latest joint state stamped at or
before it: the arm model turns it into the arm's torque, a measured disturbance (the core's
``FaultObserver.update(y, command, joint)``). A joint state without a finite position and
velocity is dropped and reported on /diagnostics.

Eq. (7) steps one period (``control_period_s``) from a state to the next. A state stamped less
than half a period after the last (a copy, a late one, one too soon) is answered with the
estimates as they are, and so is every state while ``state`` or ``rotor_lifts`` has a second
publisher, when ``single_source_hold`` is set (their samples are not the vehicle's alone; the
controller fails safe meanwhile). After states were left out so, or missed (one stamped more
than 1.5 periods after the last), the prediction starts again from the next state
(``FaultObserver.restart``), the estimates kept: one step across the gap would read its motion
as a fault. docs/security.md measures what that prevents.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..core.model import PlantParams
from ..core.observer import make_observer
from ..core.scenario import Scenario
from . import cdr, convert
from .params import declare, declare_choice, run_node, scenario_of

#: eq. (7) steps one period from a state to the next: a state stamped more than this share of
#: a period early is no sample (a copy, one too soon: held), and one more than this late starts
#: the prediction again (FaultObserver.restart: a missed state, a stall), the estimates kept
PERIOD_TOLERANCE = 0.5
#: /diagnostics keys of the estimate's confidence, per channel
CONFIDENCE_KEYS = ("confidence_roll", "confidence_pitch", "confidence_yaw")


class FaultObserverNode(Node):
    def __init__(self, scenario: Scenario | None = None, *, local: bool = False,
                 **kwargs: Any) -> None:
        """``local``: ``state`` and ``rotor_lifts`` come from nodes of this process (their
        :meth:`on_state`, :meth:`on_lifts` called directly), not from the graph."""
        super().__init__("fault_observer", **kwargs)
        s = scenario or scenario_of(self)
        kind = declare_choice(self, "observer",
                              s.observer.type if s.observer.type != "none" else "adaptive",
                              ("adaptive", "baseline"),
                              "observer: adaptive (eq. 7-10) or baseline ([40])")
        if kind != s.observer.type:
            s = s.with_overrides(observer={"type": kind})
        params = PlantParams.of(s.nominal)      # the vehicle as the observer believes it
        period = declare(self, "control_period_s", s.dt, "the interval between two states (s): "
                         "the scenario's dt in simulation, the mocap period on hardware",
                         low=1e-5, high=0.1, read_only=True)
        self.period = period
        told = s.observer.measurement_delay_s
        delay = declare(self, "measurement_delay_s",
                        told if told is not None else s.sensor.delay_s,
                        "how old a state is against the command that reaches the plant with it "
                        "(s): eq. (7) steps to it with the commands that acted that much earlier "
                        "(the gyro's mean age on hardware, about half its period, with the "
                        "command link's latency; default: the scenario's)",
                        low=0.0, high=1.0, read_only=True)
        arm = s.measured_arm()
        self.observer = make_observer([replace(s.observer, measurement_delay_s=delay)], params,
                                      period, s.plant.model, [arm] if arm is not None else None)
        # the latest arm joint state: (stamp in ns, (q, q-dot))
        self.joints: list[tuple[int, tuple[float, float]]] = []
        # the last rotor_lifts: the command acting since the last state
        self.command: list[float] | None = None
        self.last_t = -math.inf         # the stamp of the last state (s)
        self.diag = convert.Diagnostics(self, "fault estimation")
        self.rho_out = convert.Topic(self, Vector3Stamped, "fault_estimate")
        self.d_out = convert.Topic(self, Vector3Stamped, "disturbance_estimate")
        # how much rho_hat can be trusted, per channel in [0, 1] (FaultObserver.confidence)
        self.confidence_out = convert.Topic(self, Vector3Stamped, "fault_estimate/confidence")
        self.outputs = convert.outputs(self.rho_out, self.d_out, self.confidence_out)
        self.inputs = {}
        if not local:
            self.inputs["state"] = convert.subscribe(self, Odometry, "state", cdr.odometry,
                                                     self.on_state, convert.STATE_QOS)
            self.inputs["rotor_lifts"] = convert.subscribe(self, JointState, "rotor_lifts",
                                                           cdr.efforts, self.on_lifts)
        # a second publisher on state or rotor_lifts is another participant feeding the
        # observer (docs/security.md): its samples would be read as a fault
        self.single_source = declare(self, "single_source_hold", False, "hold the estimates "
                                     "while state or rotor_lifts has more than one publisher, "
                                     "and start the prediction again from the first state after "
                                     "(true in the simulated mocap flight, as the controller's "
                                     "single_source_failsafe)", read_only=True)
        #: per input, its publishers as its last message found them (convert.Sources)
        self.counters = {name: convert.Sources(reader) for name, reader in self.inputs.items()}
        self.lifts_crowded = False      # the last rotor_lifts came with a second source
        self.gap = False                # samples were left out: the next one restarts eq. (7)
        #: states left out so far: not newer than the last, or not from one source
        self.held = 0
        if arm is not None:
            self.create_subscription(JointState, "arm/joint_states", self.on_joint,
                                     convert.DATA_QOS)
        self.get_logger().info(f"{kind} observer on {s.name}: answers each state with "
                               f"fault_estimate (period {period:g} s"
                               + (", the arm's joint state measured" if arm is not None else "")
                               + ")")

    def on_joint(self, msg: JointState) -> None:
        t = convert.seconds((msg.header.stamp.sec, msg.header.stamp.nanosec))
        names, joint = list(msg.name), convert.ARM_JOINT
        i = names.index(joint) if joint in names else 0 if len(names) <= 1 else None
        if i is None:
            self.diag.report("error", f"arm/joint_states names {names} but not {joint!r}; "
                             "dropped", t)
            return
        if len(msg.position) <= i or len(msg.velocity) <= i \
                or not convert.finite((msg.position[i], msg.velocity[i])):
            self.diag.report("error", "arm/joint_states without a finite position and velocity "
                             f"of {names[i] if names else 'its joint'}; dropped", t)
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.joints = [j for j in self.joints[-4:] if j[0] < stamp]
        self.joints.append((stamp, (float(msg.position[i]), float(msg.velocity[i]))))

    def joint_at(self, stamp: tuple[int, int]) -> tuple[float, float] | None:
        """(q, q-dot) of the latest joint state stamped at or before ``stamp`` (None: none)."""
        latest = self._latest_joint(stamp)
        return latest[1] if latest is not None else None

    def _latest_joint(self, stamp: tuple[int, int]) -> tuple[int, tuple[float, float]] | None:
        ns = stamp[0] * 1_000_000_000 + stamp[1]
        older = [j for j in self.joints if j[0] <= ns]
        return older[-1] if older else None

    def crowded(self, name: str) -> bool:
        """This input's message came with more than one publisher, or is one a second left
        behind (:class:`.convert.Sources`), and the node holds on that."""
        if not self.single_source or name not in self.counters:
            return False
        _, n, held = self.counters[name].arrived()
        return n > 1 or held

    def on_lifts(self, stamp: tuple[int, int], effort: tuple[float, ...]) -> None:
        self.lifts_crowded = self.crowded("rotor_lifts")
        if self.lifts_crowded:
            return                      # not what the controller alone sent
        if len(effort) == 4 and convert.finite(effort):
            self.command = list(effort)

    def answer(self, stamp: tuple[int, int]) -> None:
        """The estimates as they are, stamped with this state's time."""
        self.rho_out.send(stamp, self.observer.rho_hat)
        self.d_out.send(stamp, self.observer.d_hat)
        self.confidence_out.send(stamp, self.observer.confidence)

    def hold(self, stamp: tuple[int, int], message: str, t: float) -> None:
        """Answer this state with the estimates as they are, without a step of eq. (7)-(10)."""
        self.held += 1
        self.gap = True
        self.answer(stamp)
        self.diag.report("warn", message, t, held=self.held)

    def on_state(self, stamp: tuple[int, int], pose: tuple[float, ...],
                 twist: tuple[float, ...]) -> None:
        t = convert.seconds(stamp)
        if self.crowded("state") or self.lifts_crowded:
            self.hold(stamp, "more than one publisher on "
                      f"{'state' if not self.lifts_crowded else 'rotor_lifts'}: estimates held",
                      t)
            return
        # a new run (a plant started again): time back at 0 after later states
        if t < self.last_t and t <= 0.5 * self.period:
            self.get_logger().info(f"state time went back ({self.last_t:.3f} s -> {t:.3f} s): "
                                   "a new run, the estimates start again")
            self.observer.reset()
            self.command, self.joints, self.gap = None, [], False
        elif t - self.last_t < (1.0 - PERIOD_TOLERANCE) * self.period:
            # a copy, a late one or one too soon: not the next sample of eq. (7)
            self.hold(stamp, f"a state stamped {t:.4f} s, not a period after the last "
                      f"({self.last_t:.4f} s): estimates held", t)
            return
        if t - self.last_t > (1.0 + PERIOD_TOLERANCE) * self.period:
            self.gap = True             # states missed (a dropout, a stall): eq. (7) steps one
        self.last_t = t
        if self.gap:                    # states were left out: eq. (7) starts again here
            self.observer.restart()
            self.gap = False
        y = convert.state_from(pose, twist)
        if not convert.finite(y):
            self.diag.report("error", "non-finite state rejected; estimates held", t)
        else:
            joint = None
            if self.observer.arm is not None:       # (q, q-dot, its stamp in s)
                latest = self._latest_joint(stamp)
                joint = None if latest is None else (*latest[1], latest[0] * 1e-9)
            self.observer.update(y, self.command, joint)
        self.answer(stamp)
        confidence = self.observer.confidence
        at_bound = max(self.observer.rho_hat) >= self.observer.rho_max
        blind = [ch for ch, c in zip(("roll", "pitch", "yaw"), confidence) if c < 0.5]
        level = "warn" if at_bound else "ok"
        message = ("rho_hat at its projection bound" if at_bound
                   else "estimating" if not blind else "not identifiable: " + ", ".join(blind))
        self.diag.report(level, message, t, **dict(zip(CONFIDENCE_KEYS, confidence)))


def main(args: list[str] | None = None) -> int:
    return run_node(FaultObserverNode, args)
