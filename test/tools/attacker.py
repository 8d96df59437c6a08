"""Another participant on the ROS graph, attacking a simulated flight (`sim --mocap`) as the
issue measured: ``python attacker.py ATTACK AT_S FOR_S [LINGER_S]``, in the flight's ROS domain.
It waits until the flight's state (the bridge's, stamped in simulated seconds) reaches AT_S, then
attacks for FOR_S of simulated time, stays on the graph LINGER_S more (0.5 s unless given), and
exits. Used by test/test_security.py."""

import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from aerial_ftc.nodes import convert

SENSOR = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                    depth=10)


def main(attack: str, at: float, duration: float, linger: float = 0.5) -> None:
    rclpy.init()
    node = rclpy.create_node("intruder")
    latest = {}

    def on_state(msg):
        latest["t"] = convert.seconds(msg.header.stamp)
        latest["msg"] = msg

    node.create_subscription(Odometry, "state", on_state, convert.DATA_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    kind, topic, qos = {"estimate_once": (Vector3Stamped, "fault_estimate", convert.DATA_QOS),
                        "estimate_flood": (Vector3Stamped, "fault_estimate", convert.DATA_QOS),
                        "state_offset": (Odometry, "state", convert.DATA_QOS),
                        "pose_ahead": (PoseStamped, "mocap/pose", SENSOR),
                        "pose_runaway": (PoseStamped, "mocap/pose", SENSOR),
                        "lifts_zero": (JointState, "rotor_lifts", convert.DATA_QOS)}[attack]
    print("ready", flush=True)           # the test starts the flight now
    started = time.monotonic()
    while latest.get("t", -1.0) < at:
        executor.spin_once(timeout_sec=0.01)
        if time.monotonic() - started > 120.0:
            sys.exit("the flight's state never reached the attack time")
    pub = node.create_publisher(kind, topic, qos)
    first, x0, k = latest["t"], None, 0
    until = time.monotonic() + duration         # the flight runs in real time
    while time.monotonic() < until:
        t, msg = latest["t"], latest["msg"]
        if attack.startswith("estimate"):
            out = Vector3Stamped()
            out.header.stamp = convert.stamp(t)
            out.vector.x = out.vector.y = out.vector.z = 1.0 if attack == "estimate_once" else 0.9
        elif attack == "state_offset":
            msg.pose.pose.position.z += 0.5
            out = msg
        elif attack.startswith("pose"):
            p = msg.pose.pose
            x0 = p.position.x if x0 is None else x0
            out = PoseStamped()
            out.header.frame_id = "mocap"
            ahead = 0.02 if attack == "pose_ahead" else 2.5 * (k + 1)
            out.header.stamp = convert.stamp(t + ahead)
            out.pose.position.x = x0 + 0.3 * (t - first)
            out.pose.position.y, out.pose.position.z = p.position.y, p.position.z
            out.pose.orientation = p.orientation
        else:
            out = convert.lifts_msg(convert.stamp(t), [0.0] * 4)
        pub.publish(out)
        k += 1
        if attack == "estimate_once":
            break
        executor.spin_once(timeout_sec=0.001)
    time.sleep(linger)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), float(sys.argv[3]),
         *(float(v) for v in sys.argv[4:5]))
