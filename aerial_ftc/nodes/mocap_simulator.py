"""``mocap_simulator``: a synthetic motion-capture system and gyro looking at the simulated
vehicle.

Samples ``ground_truth/state`` (the plant simulator's) as a mocap would: ``mocap/pose``
(geometry_msgs/PoseStamped, best effort) at ``mocap_hz`` with Gaussian position and
orientation noise, each pose published ``latency_s`` after its capture and stamped with its
capture time. ``imu/data`` (sensor_msgs/Imu, angular velocity only) goes out at ``gyro_hz``
with gyro noise. ``frame: y_up`` publishes the poses as Motive's Y-up export would. With it,
the plant, this node, the mocap bridge, the observer and the controller fly the loop a real
vehicle would (docs/hardware.md).
"""

from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu

from ..core.rotations import y_up
from ..core.sensors import StreamConfig, SyntheticStreams
from . import cdr, convert
from .mocap_bridge import SENSOR_QOS
from .params import declare, declare_choice, run_node


class MocapSimulatorNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("mocap_simulator", **kwargs)
        d = StreamConfig()
        self.cfg = StreamConfig(
            mocap_hz=declare(self, "mocap_hz", d.mocap_hz, "pose rate (Hz)", low=1.0, high=2000.0,
                             read_only=True),
            position_noise_m=declare(self, "position_noise_m", d.position_noise_m,
                                     "position noise, one sigma (m)", low=0.0, high=0.1,
                                     read_only=True),
            angle_noise_rad=math.radians(declare(self, "angle_noise_deg",
                                                 math.degrees(d.angle_noise_rad),
                                                 "orientation noise per axis, one sigma (deg)",
                                                 low=0.0, high=10.0, read_only=True)),
            latency_s=declare(self, "latency_s", d.latency_s, "capture to publication (s)",
                              low=0.0, high=0.5, read_only=True),
            gyro_hz=declare(self, "gyro_hz", d.gyro_hz, "gyro rate (Hz; 0: no imu/data)",
                            low=0.0, high=2000.0, read_only=True),
            gyro_noise_rad_s=declare(self, "gyro_noise_rad_s", d.gyro_noise_rad_s,
                                     "gyro noise, one sigma (rad/s)", low=0.0, high=1.0,
                                     read_only=True))
        self.frame = declare_choice(self, "frame", "z_up", ("z_up", "y_up"),
                                    "publish z_up (ENU) or y_up (as Motive exports)")
        self.streams = SyntheticStreams(self.cfg, declare(self, "seed", 1, "noise seed", low=0,
                                                          high=2 ** 31 - 1, read_only=True))
        self.pose_pub = self.create_publisher(PoseStamped, "mocap/pose", SENSOR_QOS)
        self.imu_pub = self.create_publisher(Imu, "imu/data", SENSOR_QOS)
        self.diag = convert.Diagnostics(self, "mocap simulation")
        self.next_pose = self.next_gyro = None
        self.pending: list = []
        convert.subscribe(self, Odometry, "ground_truth/state", cdr.odometry, self.on_truth)

    def on_truth(self, stamp: tuple[int, int], pose: tuple[float, ...],
                 twist: tuple[float, ...]) -> None:
        t = convert.seconds(stamp)
        y = convert.state_from(pose, twist)
        # each stream samples the first state at or after its next sampling time
        if self.next_pose is None or t + 1e-9 >= self.next_pose:
            self.next_pose = ((t if self.next_pose is None else self.next_pose)
                              + 1.0 / self.cfg.mocap_hz)
            self.pending.append((t, stamp, *self.streams.pose(y)))
        if self.cfg.gyro_hz > 0.0 and (self.next_gyro is None or t + 1e-9 >= self.next_gyro):
            self.next_gyro = ((t if self.next_gyro is None else self.next_gyro)
                              + 1.0 / self.cfg.gyro_hz)
            msg = Imu()
            msg.header.stamp, msg.header.frame_id = convert.stamp(t), convert.BODY
            w = msg.angular_velocity
            w.x, w.y, w.z = self.streams.gyro(y)
            msg.orientation_covariance[0] = -1.0          # no orientation in this message
            msg.linear_acceleration_covariance[0] = -1.0
            msg.angular_velocity_covariance[0::4] = [self.cfg.gyro_noise_rad_s ** 2] * 3
            self.imu_pub.publish(msg)
        while self.pending and self.pending[0][0] + self.cfg.latency_s <= t + 1e-9:
            _, captured, p, q = self.pending.pop(0)
            if self.frame == "y_up":
                p, q = y_up(p, q)
            msg = PoseStamped()
            msg.header.stamp, msg.header.frame_id = convert.time_msg(captured), "mocap"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = q
            self.pose_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(MocapSimulatorNode, args)
