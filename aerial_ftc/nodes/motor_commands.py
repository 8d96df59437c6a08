"""``motor_commands``: rotor lifts in, normalized motor commands out -- the stage between the
controller and a flight controller's direct-actuator input on a real vehicle (docs/hardware.md).

Subscribes ``rotor_lifts`` (sensor_msgs/JointState, efforts in N) and publishes each as
``motor_commands`` (std_msgs/Float64MultiArray, rotor 1..4 in [idle, 1]) through the rotor's
static thrust curve (:class:`~aerial_ftc.core.motors.ThrustCurve`, PX4's THR_MDL_FAC model).
A stage of its own, so a vehicle whose motors take something else replaces just this node.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.model import TABLE1
from ..core.motors import ThrustCurve
from . import cdr, convert
from .params import declare, run_node


class MotorCommandsNode(Node):
    def __init__(self, *, local: bool = False, **kwargs: Any) -> None:
        """``local``: ``rotor_lifts`` come from the controller of this process (:meth:`on_lifts`
        called directly), not from the graph."""
        super().__init__("motor_commands", **kwargs)
        self.curve = ThrustCurve(
            lift_max=declare(self, "thrust_curve.lift_max", float(TABLE1["lift_max"]),
                             "lift of one rotor at command 1 (N, from a thrust stand)",
                             low=0.01, high=1000.0, read_only=True),
            factor=declare(self, "thrust_curve.factor", ThrustCurve.factor,
                           "L = lift_max (f u^2 + (1 - f) u) (PX4 THR_MDL_FAC)",
                           low=0.0, high=1.0, read_only=True),
            idle=declare(self, "thrust_curve.idle", ThrustCurve.idle,
                         "the least command of an armed rotor", low=0.0, high=0.5, read_only=True))
        self.curve.check()
        self.diag = convert.Diagnostics(self, "motor commands")
        self.motors = self.create_publisher(Float64MultiArray, "motor_commands", convert.DATA_QOS)
        if not local:
            convert.subscribe(self, JointState, "rotor_lifts", cdr.efforts, self.on_lifts)

    def on_lifts(self, stamp: tuple[int, int], effort: tuple[float, ...]) -> None:
        if len(effort) != 4 or not convert.finite(effort):
            self.diag.report("error", "rotor_lifts rejected (need 4 finite efforts); "
                             "no motor command sent", convert.seconds(stamp))
            return
        self.motors.publish(Float64MultiArray(data=[self.curve.command(v) for v in effort]))


def main(args: list[str] | None = None) -> int:
    return run_node(MotorCommandsNode, args)
