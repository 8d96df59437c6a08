"""Messages <-> the core's numbers, and the QoS and diagnostics every node shares."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState

from ..core.rotations import body_from_world, quaternion_from_euler, world_from_body
from . import cdr

WORLD, BODY = "world", "base_link"
ROTORS = ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]

#: every data topic: reliable and deep enough that lockstep never drops a sample
DATA_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=100)
#: what the controller and the observer read ``state`` with: the newest state only. In lockstep
#: there is never more than one in flight (the plant waits for the answers); in real time a
#: stall must not leave a backlog of stale states to work through (docs/ros.md, QoS)
STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       depth=1)
#: the name of the arm's joint in ``arm/joint_states``
ARM_JOINT = "arm_joint"
#: latched setpoints (the reference): the last one reaches late joiners
LATCHED_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp(t: float) -> Time:
    sec, nanosec = stamp_pair(t)
    return Time(sec=sec, nanosec=nanosec)


def time_msg(stamp: tuple[int, int]) -> Time:
    """A (sec, nanosec) pair as builtin_interfaces/Time."""
    return Time(sec=int(stamp[0]), nanosec=int(stamp[1]))


def stamp_pair(t: float) -> tuple[int, int]:
    """(sec, nanosec) of t, as :func:`stamp` (the form the serialized-message codecs use)."""
    sec = math.floor(t)
    return int(sec), int(round((t - sec) * 1e9)) % 1_000_000_000


def seconds(time: Time | tuple[int, int]) -> float:
    """A builtin_interfaces/Time or a (sec, nanosec) pair in seconds."""
    if isinstance(time, tuple):
        return time[0] + 1e-9 * time[1]
    return time.sec + 1e-9 * time.nanosec


def step_index(time: Time | tuple[int, int], dt: float) -> int:
    """The lockstep step a stamp belongs to."""
    return int(round(seconds(time) / dt))


def pose_twist(y: Sequence[float] | np.ndarray) -> tuple[float, ...]:
    """A paper-convention state (12) as Odometry's numbers: position, quaternion (x y z w),
    body velocity, body rates (REP 103: pose in world, twist in base_link)."""
    v_body, rates = body_from_world(y)
    return (y[0], y[1], y[2], *quaternion_from_euler(y[3], y[4], y[5]), *v_body, *rates)


def state_from(pose: Sequence[float], twist: Sequence[float]) -> list[float]:
    """Odometry's numbers (as :func:`cdr.odometry` returns them) -> the paper-convention state."""
    return world_from_body(pose[:3], pose[3:7], twist[:3], twist[3:6])


def odometry(time: Time, y: Sequence[float] | np.ndarray, msg: Odometry | None = None) -> Odometry:
    """A paper-convention state (12) as nav_msgs/Odometry: pose in world, twist in base_link."""
    msg = msg or Odometry()
    msg.header.stamp = time
    msg.header.frame_id, msg.child_frame_id = WORLD, BODY
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = float(y[0]), float(y[1]), float(y[2])
    o.x, o.y, o.z, o.w = quaternion_from_euler(y[3], y[4], y[5])
    v_body, rates = body_from_world(y)
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = v_body
    tw.angular.x, tw.angular.y, tw.angular.z = rates
    return msg


def finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


#: the gyro's full scale by default (rad/s): 2000 deg/s, the largest range of common MEMS gyros
GYRO_RANGE = 35.0


def plausible_rates(rates: Sequence[float], full_scale: float) -> bool:
    """Whether a gyro sample's body rates are finite and within the gyro's ``full_scale``."""
    return finite(rates) and max(abs(v) for v in rates) <= full_scale


#: how far from 1 the norm of a state's or a pose's orientation quaternion may be (a float32
#: quaternion from a mocap system is unit to about 1e-7; a sum of squares off by 1e-3 is no
#: rotation any source sends on purpose)
QUATERNION_TOLERANCE = 1e-3


def unit_quaternion(q: Sequence[float]) -> bool:
    """Whether ``q`` (x, y, z, w) is finite and of norm 1 within :data:`QUATERNION_TOLERANCE`."""
    return finite(q) and abs(math.sqrt(sum(v * v for v in q)) - 1.0) <= QUATERNION_TOLERANCE


def lifts_msg(time: Time, lifts: Iterable[float], msg: JointState | None = None) -> JointState:
    msg = msg or JointState()
    msg.header.stamp = time
    msg.header.frame_id = BODY
    msg.name = ROTORS
    msg.effort = [float(v) for v in lifts]
    return msg


class Tap:
    """What a node sends on one topic, kept when asked: after :meth:`log_to` every message's
    ``(stamp, numbers)`` goes into the list given."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.log: list | None = None

    def log_to(self, log: list) -> None:
        """Append ``(stamp, numbers)`` of every message sent from now on to ``log``."""
        self.log = log

    def record(self, stamp: tuple[int, int], numbers: Iterable[float]) -> None:
        if self.log is not None:
            self.log.append((stamp, tuple(numbers)))


class Topic(Tap):
    """A publisher of numbers: it packs them into the message's CDR bytes (:mod:`cdr`, a
    seventh of the cost of an rclpy message object) and, once :meth:`log_to` gave it a list,
    appends what it sends: the in-process launcher builds its metrics from exactly the numbers
    that went over the topic, as a report reads them back from a bag, without receiving every
    message a second time. An Odometry takes the paper-convention state (12 values) and
    carries it as REP 103 says (:func:`pose_twist`); its log holds those 13 numbers."""

    def __init__(self, node: Node, kind: type, name: str, qos: QoSProfile | None = None,
                 frame: str = BODY) -> None:
        self.pub = node.create_publisher(kind, name, qos or DATA_QOS)
        # the bytes go straight to rcl: Publisher.publish would only check their type first
        self.publish = self.pub.handle.publish_raw
        frame = WORLD if kind is Odometry else frame
        self.encode = cdr.Encoder(kind, frame, BODY).encode
        self.numbers = pose_twist if kind is Odometry else _same
        #: called with (stamp, the message's numbers) after each publish: a node of the same
        #: process taking this output directly, not from the graph (``fly``, docs/security.md)
        self.listeners: list[Callable[[tuple[int, int], Sequence[float]], None]] = []
        super().__init__(name)

    def send(self, stamp: tuple[int, int], values: Sequence[float] | np.ndarray) -> None:
        """Publish ``values`` stamped (sec, nanosec); the log holds the message's numbers."""
        numbers = self.numbers(values)
        self.publish(self.encode(stamp[0], stamp[1], numbers))
        if self.log is not None:
            self.log.append((stamp, tuple(numbers)))
        for listener in self.listeners:
            listener(stamp, tuple(numbers))


def _same(values):
    return values


def outputs(*topics: Tap) -> dict[str, Tap]:
    """A node's published numbers by topic name (relative, as declared): the surface through
    which the launcher and ``fly`` tap what went over a topic (:meth:`Topic.log_to`)."""
    return {t.name: t for t in topics}


def subscribe(node: Node, kind: type, name: str, decode: Callable[[bytes], tuple],
              callback: Callable[..., None], qos: QoSProfile | None = None) -> Subscription:
    """A raw subscription to ``name`` that calls ``callback(*decode(data))`` with the numbers
    :mod:`cdr` reads from each message; a malformed message is dropped and reported on the
    node's /diagnostics (``node.diag``)."""
    def on_data(data: bytes):
        try:
            args = decode(data)
        except cdr.Malformed as exc:
            node.diag.report("error", f"malformed {kind.__name__} on {name} dropped: {exc}",
                             max(node.diag.last_time, 0.0))
            return
        callback(*args)
    return node.create_subscription(kind, name, on_data, qos or DATA_QOS, raw=True)


class Sources:
    """The publishers an input that must have one source has, counted as each message arrives
    (a message comes only from a matched publisher, so a second one's first message is seen).
    Once a second has left, its reader may still hold what it sent: as many messages as the
    reader's history keeps are held back, counted as from two sources still (an intruder that
    left at once had its last offset state flown otherwise)."""

    def __init__(self, reader: Subscription) -> None:
        self.reader, self.count, self.held_back = reader, 1, 0

    def arrived(self) -> tuple[int, int, bool]:
        """On each message: (the publishers before it, now, whether it is held back)."""
        n, before = self.reader.get_publisher_count(), self.count
        if n <= 1 < before:             # the second left: what it may have left behind
            self.held_back = self.reader.qos_profile.depth
        self.count = n
        held = n <= 1 and self.held_back > 0
        if held:
            self.held_back -= 1
        return before, n, held


def values_of(msg: Vector3Stamped | AccelStamped | TwistStamped) -> list[float]:
    """The numbers of a Vector3Stamped, AccelStamped or TwistStamped."""
    if isinstance(msg, Vector3Stamped):
        return [msg.vector.x, msg.vector.y, msg.vector.z]
    body = msg.accel if isinstance(msg, AccelStamped) else msg.twist
    return [body.linear.x, body.linear.y, body.linear.z,
            body.angular.x, body.angular.y, body.angular.z]


#: the most /diagnostics messages a node sends per second (wall time)
DIAGNOSTICS_HZ = 10.0
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR,
          "stale": DiagnosticStatus.STALE}


class Diagnostics:
    """Publishes a node's health on /diagnostics: at a change of level or message, and at most
    ``period`` s apart otherwise (in the node's clock) -- but never more often than
    :data:`DIAGNOSTICS_HZ` per node in wall time: a change inside that interval waits for its end
    (the latest one is sent then, by a timer). The message text names the condition; the numbers
    go in KeyValue pairs. ``force``: sent at once (a run's outcome)."""

    def __init__(self, node: Node, name: str, period: float = 1.0) -> None:
        self.node, self.name, self.period = node, name, period
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.last = None
        self.last_time = -math.inf
        self.last_wall = -math.inf
        self.pending: DiagnosticArray | None = None
        self.timer = None

    def report(self, level: str, message: str, t: float, force: bool = False, log: bool = True,
               **values: Any) -> None:
        """``log``: an ERROR also goes to the node's log (once per change of message, at most
        once a second), unless the caller logs it itself."""
        key = (level, message)
        if log and not force and level == "error" and key != self.last:
            self.node.get_logger().error(message, throttle_duration_sec=1.0)
        if key == self.last and t - self.last_time < self.period and not force:
            return
        self.last, self.last_time = key, t
        status = DiagnosticStatus(level=LEVELS[level], name=f"{self.node.get_name()}: {self.name}",
                                  message=message, hardware_id=self.node.get_namespace())
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = stamp(t)
        wait = self.last_wall + 1.0 / DIAGNOSTICS_HZ - time.monotonic()
        if wait > 0.0 and not force:
            self.pending = array
            if self.timer is None:
                self.timer = self.node.create_timer(
                    wait, self._flush, clock=Clock(clock_type=ClockType.STEADY_TIME))
            return
        self.pending = None
        self._send(array)

    def _flush(self) -> None:
        self.node.destroy_timer(self.timer)
        self.timer = None
        if self.pending is not None:
            array, self.pending = self.pending, None
            self._send(array)

    def _send(self, array: DiagnosticArray) -> None:
        self.last_wall = time.monotonic()
        self.pub.publish(array)

