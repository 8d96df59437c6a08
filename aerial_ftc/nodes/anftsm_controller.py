"""``anftsm_controller``: state (+ fault estimate) in, rotor lifts out (motor commands for a
flight controller are the next stage's job: ``motor_commands``).

Runs the controller the ``controller`` parameter selects (anftsm, smc or pid) with the gains
of the scenario file. Answers every ``state`` with ``rotor_lifts`` stamped with that state's
time (the lockstep contract), plus ``controller/sliding_surface`` and
``controller/adaptive_gain``. A non-finite state is rejected: the last safe command is held
and ERROR goes to /diagnostics.

Failsafe: when no state has arrived for ``state_timeout_s`` (wall clock; 0 disables it, as the
lockstep launcher does, where the plant's own timeout applies), or the states cannot be trusted
(a second source in flight, a fly-away, a non-finite command), the node commands the level
descent of :class:`.core.failsafe.Leveler` -- down at ``failsafe_descent_m_s``, reached at
(1 - ``failsafe_thrust_ratio``) g, with the torques that bring the attitude predicted from the
last good state level, the law's hover-thrust and fault estimates in the prediction -- at 100 Hz (at
each state while they come), and reports ERROR until states return.
Control resumes from where the vehicle is then: the law's reference path and filters start
again at the first trusted state (``restart`` of the core's controllers), what it learned kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import yaml
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from ..core import config as cfg
from ..core.config import ConfigError
from ..core.controllers import CONTROLLERS, make_controller, parse_controller
from ..core.failsafe import Leveler
from ..core.loop import GridRows, left_geofence
from ..core.model import PlantParams
from ..core.rotations import euler_from_quaternion
from ..core.scenario import Scenario
from . import cdr, convert
from .mocap_bridge import SENSOR_QOS
from .params import declare, declare_choice, run_node, scenario_of


class ControllerNode(Node):
    def __init__(self, scenario: Scenario | None = None, *, local: bool = False,
                 **kwargs: Any) -> None:
        """``local``: ``state`` and ``fault_estimate`` come from nodes of this process (their
        outputs call :meth:`on_state`, :meth:`on_estimate`), not from the graph."""
        super().__init__("anftsm_controller", **kwargs)
        s = scenario or scenario_of(self)
        kind = declare_choice(self, "controller", s.controller.type, CONTROLLERS,
                              "controller: anftsm, smc or pid")
        if kind != s.controller.type:
            s = s.with_overrides(controller={"type": kind})
        self.use_estimate = declare(self, "use_fault_estimate", s.observer.type != "none",
                                    "divide the attitude inputs by 1 - rho_hat from fault_estimate "
                                    "(eq. 23); acts at the next state",
                                    live=lambda v: setattr(self, "use_estimate", v))
        self.scenario, self.dt = s, s.dt
        self.period = declare(self, "control_period_s", s.dt, "the interval between two states, "
                              "which the control law integrates over (s): the scenario's dt in "
                              "simulation, the mocap period on hardware", low=1e-5, high=0.1,
                              read_only=True)
        self.time_origin = declare_choice(self, "time_origin", "stamp", ("stamp", "first_state"),
                                          "stamp: state stamps are scenario time (simulation); "
                                          "first_state: scenario time starts at the first state "
                                          "(hardware, wall-clock stamps)")
        self.t0 = None if self.time_origin == "first_state" else 0.0
        params = PlantParams.of(s.nominal)      # the vehicle as the controller believes it
        # the attitude predicted over the state's age: the scenario's sensor.delay_s, where
        # the controller section tells none (docs/model.md, "Measurement delay")
        self.controller = make_controller([s.controller], params, self.period, s.plant.model,
                                          [s.sensor.delay_s])
        self.config = s.controller
        self._declare_gains()
        self.rho_hat = [0.0, 0.0, 0.0]
        #: estimates received and not yet used, (stamp, values): the answer to state k acts
        #: from state k + 1 on, whichever of the two arrives first (separate processes race)
        self.estimates: list[tuple[tuple[int, int], list[float]]] = []
        self.scenario_reference = GridRows(s.reference.rows, s.dt)
        self.last_lifts = [params.hover_lift] * 4        # safe until a first good state arrives
        self.diag = convert.Diagnostics(self, "control")
        self.lifts_out = convert.Topic(self, JointState, "rotor_lifts")
        self.surface_out = convert.Topic(self, TwistStamped, "controller/sliding_surface")
        self.gain_out = convert.Topic(self, AccelStamped, "controller/adaptive_gain")
        self.outputs = convert.outputs(self.lifts_out, self.surface_out, self.gain_out)
        # the inputs read from the graph (each must have one source: count_sources)
        self.inputs = {}
        if not local:
            self.inputs["state"] = convert.subscribe(self, Odometry, "state", cdr.odometry,
                                                     self.on_state, convert.STATE_QOS)
            self.inputs["fault_estimate"] = convert.subscribe(
                self, Vector3Stamped, "fault_estimate", cdr.vector, self.on_estimate)
        self.reference_source = declare_choice(self, "reference_source", "scenario",
                                               ("scenario", "topic"),
                                               "scenario: fly the scenario's reference (setpoint, "
                                               "waypoints); topic: the latest PoseStamped on "
                                               "`reference` (the scenario's until one arrives)")
        self.setpoint: tuple[float, ...] | None = None
        # where a reference from the graph may put the vehicle (docs/security.md): a box (the
        # room), and how far one reference may move the target at once
        self.reference_min = declare(self, "reference_min", [-5.0, -5.0, 0.1], "the least x, y, "
                                     "z (m, world) a reference on `reference` may ask for; "
                                     "z: the minimum altitude", read_only=True)
        self.reference_max = declare(self, "reference_max", [5.0, 5.0, 3.0], "the largest x, y, "
                                     "z (m, world) a reference on `reference` may ask for",
                                     read_only=True)
        self.reference_step = declare(self, "reference_max_step_m", 1.0, "the farthest (m) a "
                                      "reference on `reference` may move the target from the "
                                      "current one", low=0.0, high=1000.0, read_only=True)
        if any(lo > hi for lo, hi in zip(self.reference_min, self.reference_max)) or \
                len(self.reference_min) != 3 or len(self.reference_max) != 3:
            raise ValueError(f"reference_min {list(self.reference_min)} and reference_max "
                             f"{list(self.reference_max)} must be 3 values each, min <= max")
        if self.reference_source == "topic":
            self.inputs["reference"] = self.create_subscription(
                PoseStamped, "reference", self.on_reference, convert.LATCHED_QOS)
        # the failsafe's attitude follows a gyro's body rates: the samples the bridge of this
        # process takes (on_rates), or where the controller runs alone, imu/data's own
        self.gyro_range = declare(self, "gyro_range_rad_s", convert.GYRO_RANGE, "the gyro's full "
                                  "scale (rad/s): a sample on imu/data with a rate beyond it is "
                                  "not used", low=1.0, high=1e3, read_only=True)
        if not local and declare(self, "failsafe_gyro", True, "while the failsafe descends, its "
                                 "attitude follows the body rates on imu/data (one publisher, "
                                 "finite, within gyro_range_rad_s); false: the model's "
                                 "prediction alone", read_only=True):
            self.inputs["imu/data"] = self.create_subscription(Imu, "imu/data", self.on_imu,
                                                               SENSOR_QOS)
        self.stale_timer = None
        self.state_timeout = declare(self, "state_timeout_s", 0.2, "wall-clock age of the last "
                                     "state after which the failsafe descent takes over "
                                     "(s; 0: off); acts at once", low=0.0, high=60.0,
                                     live=self._set_state_timeout)
        self.leveler = Leveler(params, 0.95)
        self.leveling = False           # the failsafe's prediction runs (since failsafe_wall)
        #: why the failsafe took over after a first state: stale, sources, mocap, geofence,
        #: non-finite (the flight's report says which)
        self.failsafe_causes: set[str] = set()
        self.failsafe_wall = 0.0
        self.last_trusted = [0.0] * 12  # the last state the law flew with, and when
        self.last_trusted_wall = time.monotonic()
        ratio = declare(self, "failsafe_thrust_ratio", 0.95, "the failsafe's least thrust as a "
                        "share of the weight (its most 2 - ratio): it reaches its descent speed at "
                        "(1 - ratio) g; acts at once", low=0.5,
                        high=1.0, live=self._set_failsafe_ratio)
        self._set_failsafe_ratio(ratio)
        self.leveler.descent_speed = declare(
            self, "failsafe_descent_m_s", self.leveler.descent_speed, "the failsafe descent's "
            "speed (m/s), predicted from the last trusted state; acts at once", low=0.05,
            high=3.0, live=lambda v: setattr(self.leveler, "descent_speed", v))
        self.failsafe = False
        self.geofence = declare(self, "geofence_m", s.safety.geofence_m, "a state this far from "
                                "the reference (m) is a fly-away: the failsafe descent takes over, "
                                "latched until the node restarts; acts at the next state",
                                low=0.01, high=1000.0,
                                live=lambda v: setattr(self, "geofence", v))
        self.lost = False               # latched: the vehicle left the geofence
        # inputs that must have one source: a second publisher is another participant feeding
        # the controller (docs/security.md); in flight it sends the controller to its failsafe
        self.single_source = declare(self, "single_source_failsafe", False, "failsafe descent "
                                     "while an input that must have one source (state, "
                                     "fault_estimate, reference) has more than one publisher "
                                     "(true in flight: config/fly.yaml, aerial-ftc fly)",
                                     read_only=True)
        #: per input, its publishers as its last message found them (convert.Sources)
        self.counters = {name: convert.Sources(reader) for name, reader in self.inputs.items()}
        #: inputs refused so far, by input (on /diagnostics with every refusal)
        self.refused = {"state": 0, "fault_estimate": 0, "reference": 0, "imu/data": 0}
        self.ever_failsafe = False      # the exit code says whether the failsafe took over
        self.last_t = -math.inf         # scenario time of the last state (s)
        if declare(self, "publish_scenario", False, "publish the scenario, latched, on `scenario`, "
                   "so a bag of the flight holds it (the plant simulator does this in simulation)",
                   read_only=True):
            self.scenario_pub = self.create_publisher(String, "scenario", convert.LATCHED_QOS)
            self.scenario_pub.publish(String(data=yaml.safe_dump(s.raw, sort_keys=False)))
        self.last_state_wall = time.monotonic()
        self._set_state_timeout(self.state_timeout)
        stale = (f"failsafe after {self.state_timeout:g} s without a state"
                 if self.state_timeout > 0.0 else "no stale-state failsafe")
        self.get_logger().info(f"{kind} on {s.name}: answers each state with rotor_lifts "
                               f"(period {self.period:g} s, fault estimate "
                               f"{'used' if self.use_estimate else 'not used'}, reference from "
                               f"{self.reference_source}); {stale}; geofence {self.geofence:g} m")

    def _declare_gains(self):
        """Every per-axis gain of the controller as a live parameter ``<loop>.<gain>`` (three
        values: x y z or roll pitch yaw); structural options stay in the scenario. Gains given
        at start (a params file, ``-p``) act from the first state, validated as a scenario file
        is: a bad one is refused (ValueError: exit code 2)."""
        section = cfg.as_mapping(self.config)
        for loop, gains in section.items():
            if loop not in ("position", "attitude", "rate"):      # the per-axis gains only
                continue
            for gain, value in gains.items():
                # (a given value of another length is refused by declare's own check)
                gains[gain] = list(declare(
                    self, f"{loop}.{gain}", [float(v) for v in value],
                    f"{self.config.type} {loop} gain {gain}, per axis (docs/method.md, "
                    "docs/baselines.md); changes apply at the next state", read_only=False))
        try:
            self._retune(section)
        except ConfigError as exc:
            raise ValueError(f"{self.get_name()}: a gain given at start: {exc}") from exc
        self.add_on_set_parameters_callback(self.on_parameters)

    def _retune(self, section: dict) -> None:
        """Give the controller the gains of ``section`` (the controller's mapping), validated
        as a scenario file is (a ConfigError), keeping its state; nothing if they are its own."""
        if section == cfg.as_mapping(self.config):
            return
        parsed = parse_controller(section, "controller", self.scenario.plant.model)
        self.controller.retune(parsed)
        self.config = parsed

    def on_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate gain changes exactly as a scenario file is validated; apply them between two
        states, keeping the controller's state (adaptive gains, integrators, filters)."""
        section = cfg.as_mapping(self.config)
        for p in params:
            loop, _, gain = p.name.partition(".")
            if gain and isinstance(section.get(loop), dict) and gain in section[loop]:
                if len(p.value) != len(section[loop][gain]):
                    continue            # the length check of params.declare names it
                section[loop][gain] = list(p.value)
        try:
            self._retune(section)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _set_state_timeout(self, seconds: float) -> None:
        """The stale-state failsafe's timeout (0: off): a 100 Hz wall-clock check while on."""
        self.state_timeout = seconds
        if seconds > 0.0 and self.stale_timer is None:
            self.stale_timer = self.create_timer(0.01, self.check_stale,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))
        elif seconds <= 0.0 and self.stale_timer is not None:
            self.destroy_timer(self.stale_timer)
            self.stale_timer = None
            if self.failsafe and not self.lost:
                self.failsafe = False
                self.get_logger().info("stale-state failsafe turned off: no failsafe lifts "
                                       "until states come")

    def _set_failsafe_ratio(self, ratio: float) -> None:
        self.leveler.set_ratio(ratio)

    @property
    def failsafe_lifts(self) -> list[float]:
        """The failsafe descent's first lifts for a level vehicle at rest: four equal ones,
        ratio x m g in all less the hover-thrust estimate the failsafe began with."""
        return [0.25 * self.leveler.level_thrust()] * 4

    def fail_safe(self, stamp: tuple[int, int], cause: str,
                  trusted: Sequence[float] | None = None) -> None:
        """Send the failsafe descent's lifts (:class:`.core.failsafe.Leveler`: level, ratio x
        m g): predicted from ``trusted`` (a state that may be used now), else on from the last
        trusted state, whatever arrives meanwhile."""
        now = time.monotonic()
        if trusted is not None:
            self.leveler.start(trusted, *self.learned())
            self.failsafe_wall = now
        elif not self.leveling:         # from the last good state, under the lifts held since
            self.leveler.start(self.last_trusted, *self.learned())
            self.leveler.held(self.last_lifts)
            self.failsafe_wall = self.last_trusted_wall
        elapsed = min(max(now - self.failsafe_wall, 0.0), 1.0)
        self.leveling, self.failsafe_wall = True, now
        self.failsafe = self.ever_failsafe = True
        # after a first state: the failsafe took over a flying vehicle, not one waiting
        if self.last_t > -math.inf:
            self.failsafe_causes.add(cause)
        self.send_lifts(stamp, self.leveler.lifts(elapsed))

    def on_rates(self, stamp: float, rates: Sequence[float]) -> None:
        """A gyro sample the bridge of this process took (its checks passed): while the
        failsafe descends, its attitude follows these rates (:meth:`.core.failsafe.Leveler.
        measured`), not only the model's prediction."""
        if self.leveling:
            self.leveler.measured(rates)

    def on_imu(self, msg: Imu) -> None:
        """A gyro sample from the graph (the controller run alone, not in `fly`'s process):
        used as :meth:`on_rates` uses the bridge's, where imu/data has one publisher and its
        rates are finite and within the gyro's range; else refused and reported."""
        if self.count_sources("imu/data") > 1:     # (counted on every sample, so the count
            self.refused["imu/data"] += 1           # is never a stale one's) maybe an
            return                                  # intruder's: the model's prediction alone
        if not self.leveling:
            return
        w = msg.angular_velocity
        rates = (w.x, w.y, w.z)
        if not convert.plausible_rates(rates, self.gyro_range):
            self.refuse("imu/data", "gyro sample on imu/data rejected: non-finite, or beyond "
                        f"gyro_range_rad_s {self.gyro_range:g}", convert.seconds(msg.header.stamp))
            return
        self.on_rates(convert.seconds(msg.header.stamp), rates)

    def learned(self) -> tuple[float, list[float] | None]:
        """What the law had learned, for the failsafe's prediction (:class:`.core.failsafe.
        Leveler`): the z channel's bias estimate (the vertical acceleration the model lacks;
        the sliding-mode laws', 0 for the PID) and the fault estimate as it used it (bounded;
        None where it used none)."""
        bias = getattr(self.controller, "bias", None)
        bounded = getattr(self.controller, "bounded", None)
        rho = ([float(bounded(r)) for r in self.rho_hat]
               if self.use_estimate and bounded is not None else None)
        return (0.0 if bias is None else float(bias[2])), rho

    def send_lifts(self, stamp: tuple[int, int], lifts: Sequence[float]) -> None:
        self.lifts_out.send(stamp, lifts)

    def stream_refused(self) -> None:
        """The bridge of this process refused a pose (a second source on mocap/pose): fail
        safe now, as the state timeout would later (the lifts held meanwhile are the
        law's last, which could roll the vehicle)."""
        if not self.failsafe:
            self.get_logger().error("the mocap bridge refuses the poses (a second source): "
                                    "failsafe descent, level")
        now = self.get_clock().now().seconds_nanoseconds()
        self.fail_safe(now, "mocap")
        self.diag.report("error", "mocap refused (a second source): failsafe descent, level",
                         convert.seconds(now), log=False, failsafe="mocap")

    def refuse(self, name: str, message: str, t: float, **values: Any) -> None:
        """Count a refused ``name`` input and report it, with the counts so far."""
        self.refused[name] += 1
        self.diag.report("error", message, t, **values,
                         **{f"refused_{k}": v for k, v in self.refused.items()})

    @property
    def sources(self) -> dict[str, int]:
        """Per input, the publishers it had at its last message."""
        return {name: c.count for name, c in self.counters.items()}

    def crowded(self) -> list[str]:
        """The inputs with more than one publisher (as of the last check)."""
        return [name for name, n in self.sources.items() if n > 1]

    def count_sources(self, name: str) -> int:
        """The publishers of this input as its message arrives, 2 for one held back after a
        second left (:class:`.convert.Sources`); said when an input gets a second."""
        if name not in self.inputs:         # taken in-process: no graph source to count
            return 1
        before, n, held = self.counters[name].arrived()
        if n > 1 and before <= 1:
            self.get_logger().error(
                f"{n} publishers on {name}, which must have one source"
                + (": failsafe descent until one is left" if self.single_source else ""))
            self.diag.report("error", f"{n} publishers on {name}", max(self.last_t, 0.0),
                             force=True, log=False)
        return 2 if held else n

    def check_stale(self) -> None:
        age = time.monotonic() - self.last_state_wall
        if age <= self.state_timeout:
            return
        if not self.failsafe:
            self.get_logger().error(f"no state for {age:.2f} s (state_timeout_s "
                                    f"{self.state_timeout:g}): failsafe descent, level")
        now = self.get_clock().now().seconds_nanoseconds()
        self.fail_safe(now, "stale")
        self.diag.report("error", "state stale: failsafe descent, level",
                         convert.seconds(now), log=False, failsafe="stale", age_s=f"{age:.2f}",
                         state_timeout_s=self.state_timeout)

    def on_estimate(self, stamp: tuple[int, int], values: tuple[float, ...]) -> None:
        """A fault estimate: used as the controller bounds it (in [0, 1 - 1/fault_gain_max],
        whatever arrives); a non-finite one is dropped, one outside [0, 1) is clamped, and both
        are reported on /diagnostics."""
        t = convert.seconds(stamp)
        if self.count_sources("fault_estimate") > 1 and self.single_source:
            self.refused["fault_estimate"] += 1     # not from the observer alone: the failsafe
            return                                  # is on (on_state says so)
        if not convert.finite(values) or len(values) != 3:
            self.refuse("fault_estimate", "fault_estimate rejected (needs 3 finite values); "
                        "keeping the last", t, received=list(values))
            return
        if not all(0.0 <= v < 1.0 for v in values):
            self.diag.report("warn", "fault_estimate outside [0, 1) clamped by the controller's "
                             "bound", t, received=list(values))
        self.estimates = [*self.estimates[-7:], (stamp, list(values))]     # a few steps' worth

    def exit_code(self) -> int:
        """1 if the failsafe took over at any time (stale states or a fly-away), else 0."""
        return 1 if self.ever_failsafe else 0

    def on_state(self, stamp: tuple[int, int], pose: tuple[float, ...],
                 twist: tuple[float, ...]) -> None:
        self.last_state_wall = time.monotonic()
        t = convert.seconds(stamp)
        two = self.count_sources("state") > 1       # counted in simulation too: it is said
        untrusted = self.single_source and (two or bool(self.crowded()))
        if self.failsafe and not self.lost and not untrusted:
            self.get_logger().info("states are back: failsafe ended, controlling again from "
                                   "where the vehicle is")
            # the path to the target and the law's filters start again from this state: the
            # descent moved the vehicle, and a step from where they were could tip it over
            self.controller.restart()
        self.failsafe = self.lost
        if untrusted:
            self.fail_safe(stamp, "sources")        # none of these states can be trusted
            crowded = self.crowded() or ["state (held back: its second publisher just left)"]
            self.diag.report("error", "more than one publisher on "
                             f"{', '.join(crowded)}: failsafe descent", t, log=False,
                             failsafe="sources", **{k: str(v) for k, v in self.sources.items()})
            return
        if self.t0 is None:
            self.t0 = t
        t -= self.t0
        # a new run (a plant started again): time back at 0 after later states
        if t < self.last_t and t <= 0.5 * self.period:
            self.get_logger().info(f"state time went back ({self.last_t:.3f} s -> {t:.3f} s): "
                                   "a new run, the controller starts again")
            self.controller.reset()
            self.rho_hat = [0.0, 0.0, 0.0]
            self.estimates = [e for e in self.estimates if e[0] <= stamp]
        self.last_t = t
        # the latest estimate of an earlier state (the lockstep's k - 1); later ones wait
        earlier = [e for e in self.estimates if e[0] < stamp]
        if earlier:
            self.rho_hat = max(earlier)[1]
            self.estimates = [e for e in self.estimates if e[0] >= stamp]
        if not convert.unit_quaternion(pose[3:7]):
            self.send_lifts(stamp, self.last_lifts)
            self.refuse("state", "state rejected: its orientation is no unit quaternion "
                        f"(tolerance {convert.QUATERNION_TOLERANCE:g}); holding the last safe "
                        "command", t, quaternion=[round(v, 6) for v in pose[3:7]])
            return
        y = convert.state_from(pose, twist)
        if not convert.finite(y):
            self.send_lifts(stamp, self.last_lifts)
            self.refuse("state", "non-finite state rejected; holding the last safe command", t)
            return
        ref = self.reference(t)
        if self.lost or left_geofence(y, ref, self.geofence, self.scenario.safety.floor):
            if not self.lost:
                where = [round(float(v), 3) for v in y[:3]]
                self.get_logger().error(f"fly-away: {where} is {self.geofence:g} m or more from "
                                        "the reference; failsafe descent, latched")
            self.lost = True
            self.fail_safe(stamp, "geofence", trusted=y)
            self.diag.report("error", "left the geofence: failsafe descent (latched)", t,
                             log=False, failsafe="geofence", geofence_m=self.geofence)
            return
        lifts = self.controller.update(t, y, ref, self.rho_hat if self.use_estimate else None)
        if not convert.finite(lifts):       # never sent: the failsafe's lifts instead, and a
            self.controller.reset()         # law whose state is not poisoned from the next on
            self.fail_safe(stamp, "non-finite", trusted=y)
            self.diag.report("error", "the control law gave a non-finite command: failsafe "
                             "descent", t, failsafe="non-finite", lifts=list(lifts))
            return
        self.last_lifts, self.last_trusted, self.leveling = list(lifts), y, False
        self.last_trusted_wall = time.monotonic()
        self.send_lifts(stamp, lifts)
        surface = getattr(self.controller, "sliding_surface", None)
        if surface is not None:
            self.surface_out.send(stamp, surface)
            self.gain_out.send(stamp, self.controller.adaptive_gain)
        self.diag.report("warn" if self.controller.desaturated else "ok",
                         "mixer saturated" if self.controller.desaturated else "tracking", t)

    def on_reference(self, msg: PoseStamped) -> None:
        if self.count_sources("reference") > 1 and self.single_source:
            self.refused["reference"] += 1          # not from the operator alone: the failsafe
            return                                  # is on (on_state says so)
        p, o = msg.pose.position, msg.pose.orientation
        values = [p.x, p.y, p.z, o.x, o.y, o.z, o.w]
        if not convert.finite(values) or abs(sum(v * v for v in values[3:]) - 1.0) > 1e-3:
            self.refuse("reference", "reference rejected (needs a finite position and a unit "
                        "quaternion)", convert.seconds(msg.header.stamp))
            return
        t = convert.seconds(msg.header.stamp)
        outside = [f"{axis} {v:g} not in [{lo:g}, {hi:g}]" for axis, v, lo, hi in
                   zip("xyz", values[:3], self.reference_min, self.reference_max)
                   if not lo <= v <= hi]
        if outside:
            self.refuse("reference", "reference rejected: outside the flight's box "
                        f"(reference_min/max): {', '.join(outside)}; keeping the last", t)
            return
        now = self.reference(max(self.last_t, 0.0))[:3]
        step = math.dist(values[:3], now)
        if step > self.reference_step:
            self.refuse("reference", f"reference rejected: {step:.2f} m from the current "
                        f"target, more than reference_max_step_m = {self.reference_step:g}; "
                        "keeping the last", t)
            return
        yaw = euler_from_quaternion(*values[3:])[2]
        self.setpoint = (p.x, p.y, p.z, yaw, 0.0, 0.0, 0.0, 0.0)

    def reference(self, t: float) -> Sequence[float]:
        """The setpoint from ``reference`` where one arrived, else the scenario's reference at t."""
        if self.setpoint is not None:
            return self.setpoint
        return self.scenario_reference(t)


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, args)
