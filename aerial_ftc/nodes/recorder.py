"""``recorder``: the configured topics to a rosbag2 bag (version 9, MCAP or sqlite3), via
rosbags.

The default topics (those of docs/ros.md, Topics, plus ``ground_truth/state``, ``scenario`` and, for
flights, ``mocap/pose``, ``imu/data`` and ``motor_commands``) are
subscribed raw at start, with the QoS the nodes offer, so a run started after the recorder is
recorded from its first message; any other configured topic is subscribed as soon as a
publisher of it appears, with a QoS that matches what its publishers offer. The serialized
bytes are written unchanged. Before a topic's first message the offered QoS of its
publishers, as the ROS graph reports them, goes into the bag's metadata.

The recorder does not take one message per executor callback. Its subscriptions sit on a
helper node the executor never spins, with a KEEP_ALL history, and a timer (``drain_period_s``)
takes everything waiting in one pass: an executor dispatch per message would cost as much as
the message itself (docs/recording.md). In lockstep nothing is lost: a reliable KEEP_ALL
reader keeps every sample until it is taken.

Timestamps (``stamps``): ``header`` (the default) stamps each message with its header's time,
or a Clock with its own time, so a lockstep bag is deterministic and its timeline is sim
time. A message with no header takes the latest stamp recorded before it. ``receive`` uses
the time the middleware received it, as ``ros2 bag record`` does.

Crash safety (MCAP): every ``flush_period_s`` of wall time the open chunk is closed and
written to the file. A recorder killed at any moment leaves a file whose complete records
hold everything up to the last flush (``aerial-ftc report`` reads it; docs/recording.md).
``metadata.yaml`` is written when the recorder stops cleanly (end of run, Ctrl-C, shutdown).
"""

from __future__ import annotations

import importlib
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import bag_writer, cdr, convert
from .params import declare, declare_choice, run_node

#: the topics recorded by default: docs/ros.md, Topics, the true state and the scenario
DEFAULT_TOPICS = ["state", "reference", "rotor_lifts", "fault_estimate", "disturbance_estimate",
                  "fault/injected", "ground_truth/state", "ground_truth/disturbance",
                  "controller/sliding_surface", "controller/adaptive_gain", "/diagnostics",
                  "/clock", "scenario", "mocap/pose", "imu/data", "motor_commands",
                  "arm/joint_states"]

#: the types of the default topics: subscribed at start, before their publishers appear, so a
#: run started after the recorder is recorded from its first message
KNOWN_TYPES = {"state": "nav_msgs/msg/Odometry", "reference": "geometry_msgs/msg/PoseStamped",
               "rotor_lifts": "sensor_msgs/msg/JointState",
               "fault_estimate": "geometry_msgs/msg/Vector3Stamped",
               "disturbance_estimate": "geometry_msgs/msg/Vector3Stamped",
               "fault/injected": "geometry_msgs/msg/Vector3Stamped",
               "ground_truth/state": "nav_msgs/msg/Odometry",
               "ground_truth/disturbance": "geometry_msgs/msg/AccelStamped",
               "controller/sliding_surface": "geometry_msgs/msg/TwistStamped",
               "controller/adaptive_gain": "geometry_msgs/msg/AccelStamped",
               "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
               "/clock": "rosgraph_msgs/msg/Clock",
               "scenario": "std_msgs/msg/String", "mocap/pose": "geometry_msgs/msg/PoseStamped",
               "imu/data": "sensor_msgs/msg/Imu",
               "motor_commands": "std_msgs/msg/Float64MultiArray",
               "arm/joint_states": "sensor_msgs/msg/JointState"}
#: ... and the QoS their publishers offer: the latched ones transient local, the sensor
#: streams (mocap drivers, IMUs) best effort, which a best-effort reader matches either way
LATCHED = {"reference", "scenario"}
SENSORS = {"mocap/pose", "imu/data"}

#: the recorder's matching, latched (a DiagnosticStatus, hardware_id the recorder's name): per
#: subscribed topic, how many publishers its reader has matched. A plant started with
#: ``recorders: N`` waits until N reports cover every publisher of its topics before the first
#: state: a discovery it cannot see otherwise (docs/recording.md)
MATCHED_TOPIC = "recorder/matched"

#: message types that start with a std_msgs/Header (or, for Clock, a time at the same place)
STAMPED = {"nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState",
           "geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/AccelStamped",
           "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/Imu",
           "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock"}


def _message_class(type_name: str):
    """``pkg/msg/Name`` -> the Python message class."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _qos_row(profile) -> list:
    """An offered rclpy QoSProfile as the writer process takes it (bag_writer.TOPIC)."""
    return [int(profile.history), int(profile.depth), int(profile.reliability),
            int(profile.durability), profile.deadline.nanoseconds, profile.lifespan.nanoseconds,
            int(profile.liveliness), profile.liveliness_lease_duration.nanoseconds,
            bool(profile.avoid_ros_namespace_conventions)]


class _Topic:
    def __init__(self, name, type_name, sub, index, stamped):
        self.name, self.type_name, self.sub, self.index = name, type_name, sub, index
        self.take, self.kind, self.stamped = sub.handle.take_message, sub.msg_type, stamped
        self.count = 0
        self.announced = False      # its connection (type, offered QoS) sent to the writer


class RecorderNode(Node):
    def __init__(self, bag: str | None = None, topics: list[str] | None = None, *,
                 force: bool | None = None, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        path = declare(self, "bag", bag or time.strftime("bags/aerial_ftc_%Y%m%d_%H%M%S"),
                       "directory of the bag to write (must not exist, unless force)",
                       read_only=True)
        self.topic_names = declare(self, "topics", list(topics or DEFAULT_TOPICS),
                                   "topics to record (relative names resolve in the node's "
                                   "namespace)", read_only=True)
        storage = declare_choice(self, "storage", "mcap", ("mcap", "sqlite3"),
                                 "bag storage: mcap or sqlite3")
        self.stamps = declare_choice(self, "stamps", "header", ("header", "receive"),
                                     "message timestamps: header (the message's own stamp; sim "
                                     "time in simulation) or receive (the middleware's receive "
                                     "time)")
        overwrite = declare(self, "force", bool(force), "replace an existing bag directory",
                            read_only=True)
        compress = declare(self, "compress", True,
                           "zstd-compress the MCAP chunks (as ros2 bag does)", read_only=True)
        self.flush_period = declare(self, "flush_period_s", 1.0, "wall time between two flushes "
                                    "to the file; a crash loses at most this much (s); acts at "
                                    "once", low=0.01, high=600.0, live=self._set_flush_period)
        drain = declare(self, "drain_period_s", 0.02, "wall time between two passes that take the "
                        "waiting messages (s)", low=0.001, high=1.0, read_only=True)
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise FileExistsError(f"recorder: {self.path} exists; choose another bag path or "
                                      "set force (--force) to replace it")
            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.storage = storage
        self.writer = subprocess.Popen([sys.executable, "-m", "aerial_ftc.nodes.bag_writer"],
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._send(bag_writer.OPEN, json.dumps({"path": str(self.path), "storage": storage,
                                                "compress": compress}).encode())
        # the subscriptions live on a node no executor spins: the drain timer takes their
        # messages
        self.holder = Node("recorder_subscriptions", context=self.context,
                           namespace=self.get_namespace(), start_parameter_services=False)
        self.topics: dict[str, _Topic] = {}
        self.last_ns = 0
        self.closed = False
        self.matched_out = self.create_publisher(DiagnosticStatus, MATCHED_TOPIC,
                                                 convert.LATCHED_QOS)
        self.reported: tuple | None = None
        self.discover()
        self.create_timer(0.1, self.discover)
        self.create_timer(drain, self.drain)
        self.flush_timer = self.create_timer(self.flush_period, self.flush)
        #: the bag is complete: run_node stops spinning and closes it (Ctrl-C, or the run's end)
        self.finished = False
        if declare(self, "stop_on_run_end", True, "close the bag and exit when the plant "
                   "simulator reports the run ended (its outcome on /diagnostics)"):
            self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)
        self.get_logger().info(f"recording {len(self.topic_names)} topics to {self.path} "
                               f"({storage})")

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """The plant's outcome (a status of the plant_simulator with the key ``status``): the
        run is over; what is still in flight arrives within half a second, then the bag closes."""
        for status in msg.status:
            if status.name.startswith("plant_simulator") and any(
                    kv.key == "status" for kv in status.values):
                outcome = next(kv.value for kv in status.values if kv.key == "status")
                self.get_logger().info(f"the run ended ({outcome}): closing the bag")
                self.create_timer(0.5, lambda: setattr(self, "finished", True))
                return

    def _set_flush_period(self, seconds: float) -> None:
        self.flush_period = seconds
        if getattr(self, "flush_timer", None) is not None:
            self.destroy_timer(self.flush_timer)
            self.flush_timer = self.create_timer(seconds, self.flush)

    # --- topics
    def discover(self) -> int:
        """Subscribe to every configured topic of a known type (the defaults) and to every other
        one that has a publisher now, and report the matching where it changed (:meth:`report`);
        returns how many are subscribed."""
        for name in self.topic_names:
            if name in self.topics:
                continue
            resolved = self.resolve_topic_name(name)      # with the recorder's remaps
            if name in KNOWN_TYPES:
                self._subscribe(name, resolved, KNOWN_TYPES[name], reliable=name not in SENSORS,
                                latched=name in LATCHED)
                continue
            infos = self.holder.get_publishers_info_by_topic(resolved)
            if not infos:
                continue
            types = sorted({i.topic_type for i in infos})
            if len(types) > 1:
                self.get_logger().error(f"{resolved} is published with several types {types}; "
                                        "not recorded")
                continue
            offered = [i.qos_profile for i in infos]
            self._subscribe(name, resolved, types[0],
                            reliable=all(q.reliability == ReliabilityPolicy.RELIABLE
                                         for q in offered),
                            latched=all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                        for q in offered))
        self.report()
        return len(self.topics)

    def report(self) -> None:
        """Publish on :data:`MATCHED_TOPIC`, when it changed, each topic's matched publishers."""
        counts = tuple(sorted((t.name, t.sub.get_publisher_count()) for t in self.topics.values()))
        if counts != self.reported:
            self.reported = counts
            self.matched_out.publish(DiagnosticStatus(
                name="recorder", hardware_id=self.get_fully_qualified_name(),
                values=[KeyValue(key=name, value=str(n)) for name, n in counts]))

    def _subscribe(self, name, resolved, type_name, *, reliable: bool, latched: bool):
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                         reliability=(ReliabilityPolicy.RELIABLE if reliable
                                      else ReliabilityPolicy.BEST_EFFORT),
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
        sub = self.holder.create_subscription(_message_class(type_name), resolved, lambda _: None,
                                              qos, raw=True)
        self.topics[name] = _Topic(resolved, type_name, sub, len(self.topics) + 1,
                                   type_name in STAMPED)

    def _announce(self, topic: _Topic):
        """The topic's connection, with its publishers' offered QoS, goes to the writer before
        its first message (a message has arrived, so its publishers are known)."""
        offered = [i.qos_profile for i in self.holder.get_publishers_info_by_topic(topic.name)]
        if not offered:               # gone again: what the recorder's subscription accepts
            offered = [topic.sub.qos_profile]
        self._send(bag_writer.TOPIC, json.dumps({"id": topic.index, "topic": topic.name,
                                                 "type": topic.type_name,
                                                 "qos": [_qos_row(q) for q in offered]}).encode())
        topic.announced = True

    def matched(self) -> bool:
        """Every subscribed topic is connected to all of its publishers (the launcher waits for
        this before the first step, so nothing is lost)."""
        return all(t.sub.get_publisher_count() >= 1 for t in self.topics.values()
                   if self.holder.get_publishers_info_by_topic(t.name))

    # --- data
    def drain(self) -> None:
        """Take every waiting message of every topic and write it."""
        if self.closed:
            return
        batch, pack, header = bytearray(), bag_writer.RECORD.pack, self.stamps == "header"
        for topic in self.topics.values():
            take, kind, index = topic.take, topic.kind, topic.index
            while True:
                got = take(kind, True)
                if got is None:
                    break
                if not topic.announced:
                    if batch:                # the writer must know the topic before its data
                        self._send(bag_writer.DATA, batch)
                        batch = bytearray()
                    self._announce(topic)
                data, info = got
                if not header:
                    ns = info["received_timestamp"]
                elif topic.stamped:
                    ns = self.last_ns = cdr.stamp_ns(data, self.last_ns)
                else:
                    ns = self.last_ns
                batch += pack(index, ns, len(data))
                batch += data
                topic.count += 1
        if batch:
            self._send(bag_writer.DATA, batch)

    def flush(self) -> None:
        """Have the writer put what it holds into the file: a killed recorder keeps
        everything up to here."""
        if not self.closed:
            self._send(bag_writer.FLUSH)

    def _send(self, op: int, payload: bytes = b""):
        # a Ctrl-C that lands inside the write would leave half a frame in the pipe, after
        # which the writer never answers the close: the signal waits until the frame is out
        data = bag_writer.frame(op, bytes(payload))
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self.writer.stdin.write(data)
            self.writer.stdin.flush()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (resolved name), for the topics that had any."""
        return {t.name: t.count for t in self.topics.values() if t.count}

    def close(self) -> dict[str, Any]:
        """Take what is left, write the index and metadata.yaml; returns the bag's path,
        storage, messages per topic and size in bytes."""
        if not hasattr(self, "closed"):     # refused in __init__ (an existing bag): nothing open
            return {}
        if self.closed:
            return self.summary
        self.drain()
        self.closed = True
        self._send(bag_writer.CLOSE)
        answer = self.writer.stdout.readline().decode().strip()
        self.writer.stdin.close()
        self.writer.wait(timeout=60)
        self.holder.destroy_node()
        written = int(answer.split()[1]) if answer.startswith("closed") else None
        if written != sum(self.counts.values()):
            raise RuntimeError(f"recorder: the bag writer wrote {written} of "
                               f"{sum(self.counts.values())} messages to {self.path} "
                               f"(exit code {self.writer.returncode})")
        self.get_logger().info(f"bag {self.path}: {written} messages")
        self.summary = {"bag": str(self.path), "storage": self.storage, "messages": self.counts,
                        "size_bytes": sum(f.stat().st_size for f in self.path.iterdir())}
        return self.summary

    def destroy_node(self) -> None:
        self.close()
        return super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)
