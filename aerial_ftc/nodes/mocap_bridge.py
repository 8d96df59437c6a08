"""``mocap_bridge``: a motion-capture pose stream (and a gyro) in, the controller's ``state``
out.

Subscribes ``mocap/pose`` (geometry_msgs/PoseStamped; remap it to what the driver publishes:
``/natnet_ros/<body>/pose`` for natnet_ros2, ``/vrpn_mocap/<body>/pose`` for vrpn_mocap) with
a best-effort QoS, which matches reliable and best-effort drivers alike. ``imu/data``
(sensor_msgs/Imu) gives the body rates when ``use_imu`` is true. Until the first gyro
sample, or always when ``use_imu`` is false, the rates are estimated from the poses. The
estimator is ``core.estimator.PoseEstimator``: a constant-velocity Kalman filter per axis for
velocity, with its measured delay in docs/hardware.md.

Publishes ``state`` (nav_msgs/Odometry, covariance filled from the filter) once per pose, at
the mocap rate, stamped with the pose's capture time plus ``latency_s``, in ``world`` ENU and
``base_link`` FLU (REP 103). ``frame: y_up`` converts OptiTrack Motive's Y-up export first.

Stream health, on /diagnostics:
- **Stale:** no pose for ``timeout_s`` (wall clock): STALE.
- **Out of order:** a stamp at or before the last one: the sample is dropped, WARN.
- **Pose jump:** a tracking swap, or a body lost and re-found. The sample is not
  differentiated: it is held back, no state goes out, ERROR. After ``recover_samples``
  consistent samples at the new place the filter restarts there, WARN.

While the stream is stale or jumping no state is published, so the controller's state
timeout (``state_timeout_s``) takes it to its failsafe descent (docs/ros.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from ..core.estimator import EstimatorConfig, PoseEstimator
from ..core.rotations import qconj, qrotate, z_up
from . import convert
from .params import declare, declare_choice, run_node

#: best effort, shallow: what mocap drivers and IMUs publish (sensor data); it also matches a
#: reliable publisher
SENSOR_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                        depth=10)
#: s per s of wall time: how fast a stream's clock (max_stamp_lead_s) may move ahead with a
#: more prompt sample, once its first CLOCK_LEARN_S are over. A quartz clock drifts 1e-4 at
#: worst; an intruder's stamps walk the clock no faster than this
CLOCK_SLEW = 0.01
#: s of wall time from a stream's first sample in which its clock follows the most prompt sample
#: at once: after a first sample that came late (a busy start) one prompt sample is refused as
#: ahead, not every one while the clock catches up at CLOCK_SLEW
CLOCK_LEARN_S = 1.0


class StreamClock:
    """A sensor stream's clock against the wall clock: stamp - wall time of its most prompt
    samples. Every sample moves it ahead, if more prompt: at once in the stream's first
    CLOCK_LEARN_S, then by at most CLOCK_SLEW per second of wall time, so no sender's stamps
    can walk it away from real time faster. A sample stamped well ahead of it is to be refused
    (no driver stamps the future, max_stamp_lead_s); one that comes late (a stall of the
    network, a burst delivered at once) leaves it where it is, and the prompt ones after pass."""

    def __init__(self) -> None:
        self.offset: float | None = None
        self.start = self.wall = 0.0    # the first sample's wall time, and the last one's

    def see(self, t: float, wall: float) -> float:
        """A sample stamped ``t`` arrives at ``wall``: how far (s) it is ahead of the clock (0
        for the first); the clock then moves ahead with it as far as it may."""
        if self.offset is None:
            self.offset, self.start, self.wall = t - wall, wall, wall
            return 0.0
        lead = (t - wall) - self.offset
        if lead > 0.0:
            learning = wall - self.start < CLOCK_LEARN_S
            self.offset += lead if learning else min(lead, CLOCK_SLEW * (wall - self.wall))
        self.wall = wall
        return lead


class MocapBridgeNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("mocap_bridge", **kwargs)
        d = EstimatorConfig()
        self.frame = declare_choice(self, "frame", "z_up", ("z_up", "y_up"),
                                    "the mocap's world convention: z_up (ENU already) or y_up "
                                    "(Motive's default export: converted by a +90 deg rotation "
                                    "about x)")
        self.use_imu = declare(self, "use_imu", True, "body rates from imu/data (the gyro); "
                               "false: from the poses only", read_only=True)
        cfg = EstimatorConfig(
            accel_psd=declare(self, "accel_psd", d.accel_psd, "velocity filter: white-acceleration "
                              "spectral density ((m/s^2)^2/Hz); larger follows faster, noisier",
                              low=1e-4, high=1e4, read_only=True),
            angular_accel_psd=declare(self, "angular_accel_psd", d.angular_accel_psd,
                                      "pose-only rate filter: ((rad/s^2)^2/Hz)", low=1e-3, high=1e6,
                                      read_only=True),
            position_noise_m=declare(self, "position_noise_m", d.position_noise_m,
                                     "mocap position noise, one sigma (m)", low=1e-5, high=0.1,
                                     read_only=True),
            angle_noise_rad=math.radians(declare(self, "angle_noise_deg",
                                                 math.degrees(d.angle_noise_rad),
                                                 "mocap orientation noise, one sigma (deg)",
                                                 low=1e-3, high=10.0, read_only=True)),
            gyro_noise_rad_s=declare(self, "gyro_noise_rad_s", d.gyro_noise_rad_s,
                                     "gyro noise, one sigma (rad/s; the covariance it reports)",
                                     low=0.0, high=1.0, read_only=True),
            gyro_filter_hz=declare(self, "gyro_filter_hz", d.gyro_filter_hz,
                                   "low-pass of the gyro (Hz; 0: none)", low=0.0, high=500.0,
                                   read_only=True),
            jump_m=declare(self, "jump_m", d.jump_m, "a pose this far from the prediction is a "
                           "jump (m)", low=0.001, high=10.0, read_only=True),
            jump_rad=declare(self, "jump_rad", d.jump_rad, "an orientation this far from the last "
                             "is a jump (rad)", low=0.01, high=math.pi, read_only=True),
            recover_samples=declare(self, "recover_samples", d.recover_samples,
                                    "consistent samples after a jump before the filter restarts "
                                    "there", low=1, high=1000, read_only=True),
            latency_s=declare(self, "latency_s", 0.0, "mocap latency to predict over: the state is "
                              "stamped capture time + latency_s (s)", low=0.0, high=0.5,
                              read_only=True))
        self.gyro_range = declare(self, "gyro_range_rad_s", convert.GYRO_RANGE, "the gyro's "
                                  "full scale (rad/s): a sample with a rate beyond it is refused "
                                  "as no gyro's (35: 2000 deg/s, the largest range of common "
                                  "MEMS gyros)", low=1.0, high=1e3, read_only=True)
        self.timeout = declare(self, "timeout_s", 0.1, "wall time without a pose after which the "
                               "stream is stale (s)", low=0.005, high=10.0)
        self.max_lead = declare(self, "max_stamp_lead_s", 0.05, "a pose stamped this much (s) "
                                "ahead of the stream's clock (stamp - wall time of its most "
                                "prompt poses) is rejected: no driver stamps the future (a "
                                "replay faster than real time needs more)", low=0.0, high=1e6,
                                read_only=True)
        #: the pose stream's and the gyro's clocks: a sample stamped more than
        #: max_stamp_lead_s ahead of its stream's is refused (docs/security.md)
        self.pose_clock, self.imu_clock = StreamClock(), StreamClock()
        #: poses (and gyro samples, imu_*) refused by each check, also on /diagnostics
        self.refused = {"invalid": 0, "ahead": 0, "publishers": 0,
                        "imu_invalid": 0, "imu_ahead": 0, "imu_publishers": 0}
        #: imu/data has (or just had) a second publisher: no gyro sample is taken, and no
        #: state goes out, until one is left (as for mocap/pose)
        self.imu_crowded = False
        self.estimator = PoseEstimator(cfg)
        self.diag = convert.Diagnostics(self, "mocap")
        self.state_pub = self.create_publisher(Odometry, "state", convert.DATA_QOS)
        self.msg = Odometry()
        self.msg.header.frame_id, self.msg.child_frame_id = convert.WORLD, convert.BODY
        self.pose_sub = self.create_subscription(PoseStamped, "mocap/pose", self.on_pose,
                                                 SENSOR_QOS)
        self.imu_sub = (self.create_subscription(Imu, "imu/data", self.on_imu, SENSOR_QOS)
                        if self.use_imu else None)
        # (stamp, Odometry numbers) of every state, when asked
        self.state_log = convert.Tap("state")
        #: called with (stamp, pose, twist) of each state: the nodes of the same process that
        #: take it directly (``fly``: the observer, then the controller; docs/security.md)
        self.state_listeners: list = []
        #: called with (stamp, body rates) of each gyro sample taken: the controller of the
        #: same process levels its failsafe descent on them (core/failsafe.py)
        self.rate_listeners: list = []
        #: called when a pose is refused because mocap/pose has a second source: the
        #: controller of the same process fails safe at once, not after its state timeout
        self.refusal_listeners: list = []
        self.outputs = convert.outputs(self.state_log)
        self.last_wall, self.last_stamp = None, 0.0
        self.stale = False
        self.published = 0
        #: publishers on mocap/pose: one driver, or a second participant feeding poses
        self.pose_sources = convert.Sources(self.pose_sub)
        self.imu_sources = convert.Sources(self.imu_sub) if self.imu_sub is not None else None
        self.create_timer(self.timeout / 4, self.check_stale,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_imu(self, msg: Imu) -> None:
        """A gyro sample, taken under the pose's rules: finite and within the gyro's range, not
        stamped ahead of the gyro's clock (one sample stamped in the future would have had
        every real one after it dropped as older, the rates frozen at the intruder's), and from
        one publisher."""
        w = msg.angular_velocity
        values = (w.x, w.y, w.z)
        t = convert.seconds(msg.header.stamp)
        if not (math.isfinite(t) and convert.plausible_rates(values, self.gyro_range)):
            self.refused["imu_invalid"] += 1
            self.diag.report("error", "gyro sample rejected: non-finite, or a rate beyond the "
                             f"gyro's range (gyro_range_rad_s {self.gyro_range:g})",
                             self.last_stamp, **self.refused)
            return
        if self._ahead(self.imu_clock, t, time.monotonic(), "imu_ahead",
                       "gyro sample", "the gyro's clock"):
            return
        _, held = self._one_source(self.imu_sources, "imu/data", "gyro", "imu_publishers")
        self.imu_crowded = held is not None
        if not self.imu_crowded:
            self.estimator.gyro(t, values)
            for listener in self.rate_listeners:
                listener(t, values)

    def _one_source(self, sources: convert.Sources, topic: str, device: str,
                    key: str) -> tuple[int, bool | None]:
        """On each sample of an input that must have one source: (its publishers, None where
        the sample is taken; else whether it is held back after a second publisher left). A
        sample refused is counted under ``key`` and the controller of this process told at
        once (it fails safe)."""
        before, n, held = sources.arrived()         # a second's first sample is seen
        if n > 1 and before <= 1:
            self.get_logger().error(f"{n} publishers on {topic} (one {device} expected): "
                                    "no state until one is left")
        if n <= 1 and not held:
            return n, None
        self._refuse(key)
        return n, held

    def _refuse(self, key: str) -> None:
        """A sample refused because its input has (or just had) a second source."""
        self.refused[key] += 1
        for listener in self.refusal_listeners:
            listener()

    def _ahead(self, clock: StreamClock, t: float, wall: float, key: str, what: str,
               whose: str) -> bool:
        """Whether a sample stamped ``t`` that arrived at ``wall`` is stamped more than
        max_stamp_lead_s ahead of its stream's ``clock``: then counted under ``key`` and said."""
        lead = clock.see(t, wall)
        if lead <= self.max_lead:
            return False
        self.refused[key] += 1
        self.diag.report("error", f"{what} rejected: stamped {1e3 * lead:.1f} ms ahead of "
                         f"{whose} (max_stamp_lead_s {self.max_lead:g})", self.last_stamp,
                         **self.refused)
        return True

    @property
    def sources(self) -> int:
        """The publishers mocap/pose had at its last pose."""
        return self.pose_sources.count

    def on_pose(self, msg: PoseStamped) -> None:
        t = convert.seconds(msg.header.stamp)
        p, o = msg.pose.position, msg.pose.orientation
        position, quaternion = (p.x, p.y, p.z), (o.x, o.y, o.z, o.w)
        if (not convert.finite(position + quaternion)
                or abs(sum(v * v for v in quaternion) - 1.0) > 0.01):
            self.refused["invalid"] += 1
            self.diag.report("error", "pose rejected: non-finite, or not a unit quaternion", t,
                             **self.refused)
            return
        wall = time.monotonic()
        if self._ahead(self.pose_clock, t, wall, "ahead", "pose", "the stream's clock"):
            return
        sources, held = self._one_source(self.pose_sources, "mocap/pose", "driver", "publishers")
        if held is not None:
            said = ("a pose held back: a second publisher on mocap/pose just left, and the "
                    "reader may still hold its poses" if held else
                    f"{sources} publishers on mocap/pose: no state until one is left")
            self.diag.report("error", f"{said} (the controller fails safe)", self.last_stamp,
                             **self.refused)
            return
        if self.imu_crowded:            # the rates may be an intruder's: no state
            self._refuse("publishers")
            self.diag.report("error", "two publishers on imu/data: no state until one is left "
                             "(the controller fails safe)", self.last_stamp, **self.refused)
            return
        if self.frame == "y_up":
            position, quaternion = z_up(position, quaternion)
        self.last_wall, self.last_stamp = wall, t
        was_stale, self.stale = self.stale, False
        result = self.estimator.pose(t, position, quaternion)
        counts = self.estimator.counts
        if result == "out_of_order":
            self.diag.report("warn", "out-of-order pose dropped (stamp at or before the last)", t,
                             **counts)
            return
        if result == "jump":
            self.diag.report("error", "pose jump held back (tracking swap or lost body?): no state "
                             "until it is consistent again", t, **counts)
            return
        self.publish_state()
        if result == "recovered":
            self.diag.report("warn", "tracking recovered after a pose jump: filter restarted", t,
                             **counts)
        elif was_stale:
            self.diag.report("warn", "mocap stream back", t, **counts)
        else:
            self.diag.report("ok", "tracking", t, **counts)

    def publish_state(self) -> None:
        t, position, q, v_world, rates, pose_var, twist_var = self.estimator.state()
        msg = self.msg
        msg.header.stamp = convert.stamp(t)
        pp, po = msg.pose.pose.position, msg.pose.pose.orientation
        pp.x, pp.y, pp.z = position
        po.x, po.y, po.z, po.w = q
        tw = msg.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = qrotate(qconj(q), v_world)
        tw.angular.x, tw.angular.y, tw.angular.z = rates
        msg.pose.covariance = _diagonal(pose_var)
        msg.twist.covariance = _diagonal(twist_var)
        self.state_pub.publish(msg)
        self.published += 1
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        numbers = (*position, *q, tw.linear.x, tw.linear.y, tw.linear.z, *rates)
        self.state_log.record(stamp, numbers)
        for listener in self.state_listeners:
            listener(stamp, numbers[:7], numbers[7:])

    def check_stale(self) -> None:
        if self.last_wall is None:
            self.diag.report("stale", "no mocap pose received yet on mocap/pose", 0.0)
            return
        age = time.monotonic() - self.last_wall
        if age > self.timeout:
            self.stale = True
            self.diag.report("stale", f"mocap stale: no pose for {age:.3f} s "
                             f"(timeout {self.timeout:g} s); no state is published",
                             self.last_stamp + age)


def _diagonal(values: Sequence[float]) -> list[float]:
    out = [0.0] * 36
    for i, v in enumerate(values):
        out[7 * i] = float(v)
    return out


def main(args: list[str] | None = None) -> int:
    return run_node(MocapBridgeNode, args)
