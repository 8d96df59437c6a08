"""``fault_injector``: the true loss of effectiveness rho of the roll, pitch and yaw channels.

Publishes ``fault/injected`` (ground truth, what the plant applies), answering every sample
of sim time (``/clock``, published with each state) with the value at that time. The fault is
either the scenario's schedule (eq. 32/33, the 15 % step at 7 s, ...) or the constant ``rho``
parameter. Services: ``~/inject`` applies ``rho`` from the next step when it is set (any
channel above 0), replacing the schedule, and otherwise starts the schedule now; ``~/clear``
makes every channel healthy. ``rho`` takes integers too ([1, 0, 0]); it is refused outside
[0, 1] or without exactly 3 values, with the reason.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from ..core.loop import GridRows
from ..core.scenario import Scenario
from . import cdr, convert
from .params import declare, run_node, scenario_of, simulation_only

#: the services keep every request: with the default depth of 10, a burst of calls (a script
#: calling ~/inject in a loop) lost all but the 10 newest before the executor took them
SERVICE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


class FaultInjectorNode(Node):
    def __init__(self, scenario: Scenario | None = None, **kwargs: Any) -> None:
        simulation_only("fault_injector")
        super().__init__("fault_injector", **kwargs)
        s = scenario or scenario_of(self)
        self.profiles = s.exogenous
        self.schedule = GridRows(lambda t: self.profiles.block(t)["rho"], s.dt)
        self.has_schedule = any(np.any(
            self.profiles.block(np.linspace(0, s.duration, 2001))["rho"] > 0, axis=0))
        self.rho = declare(self, "rho", [0.0, 0.0, 0.0], "constant loss of effectiveness of roll, "
                           "pitch, yaw (each in [0, 1]): when any is above 0, ~/inject applies it "
                           "from the next step in place of the scenario's schedule; all 0: "
                           "~/inject starts the schedule", low=0.0, high=1.0, read_only=False)
        autostart = declare(self, "autostart", True, "run the scenario's fault schedule from t = 0 "
                            "(its times absolute, as in the scenario file)", read_only=True)
        self.add_on_set_parameters_callback(self.on_parameters)
        self.mode = "schedule" if (autostart and self.has_schedule) else "healthy"
        self.t0 = 0.0
        self.now = 0.0
        self._reported, self._status = None, ("ok", "")
        self.diag = convert.Diagnostics(self, "fault injection")
        self.fault_out = convert.Topic(self, Vector3Stamped, "fault/injected")
        self.outputs = convert.outputs(self.fault_out)
        # it answers every sample of sim time: /clock, which the plant publishes with each state
        convert.subscribe(self, ClockMsg, "/clock", lambda data: (cdr.clock(data),), self.on_clock)
        self.create_service(Trigger, "~/inject", self.on_inject, qos_profile=SERVICE_QOS)
        self.create_service(Trigger, "~/clear", self.on_clear, qos_profile=SERVICE_QOS)
        self.get_logger().info(f"fault injection on {s.name}: "
                               + ("the scenario's schedule from t = 0" if self.mode == "schedule"
                                  else "healthy until ~/inject")
                               + "; answers each /clock sample with fault/injected")

    def on_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "rho":
                values = list(p.value)
                if len(values) != 3:
                    return SetParametersResult(successful=False, reason=f"rho needs 3 values "
                                               f"(roll, pitch, yaw), got {len(values)}")
                bad = [v for v in values if not 0.0 <= v <= 1.0]
                if bad:
                    return SetParametersResult(successful=False, reason=f"rho must be in [0, 1] "
                                               f"(0 healthy, 1 channel lost), got {values}")
                self.rho = [float(v) for v in values]
        return SetParametersResult(successful=True)

    def value(self, t: float) -> list[float]:
        if self.mode == "schedule":
            return self.schedule(t - self.t0)
        if self.mode == "constant":
            return list(self.rho)
        return [0.0, 0.0, 0.0]

    def on_clock(self, stamp: tuple[int, int]) -> None:
        self.now = convert.seconds(stamp)
        rho = self.value(self.now)
        self.fault_out.send(stamp, rho)
        if rho != self._reported:            # the status text only changes with the fault
            self._reported = rho
            self._status = ("warn" if any(rho) else "ok",
                            f"{self.mode}: rho = {np.round(rho, 3).tolist()}")
        self.diag.report(*self._status, self.now)

    def on_inject(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.has_schedule and not any(self.rho):
            self.mode, self.t0 = "schedule", self.now
            response.message = f"fault schedule started at t = {self.now:.3f} s"
        else:
            self.mode = "constant"
            response.message = (f"constant fault rho = {self.rho} applied from the step after "
                                f"t = {self.now:.3f} s")
        response.success, self._reported = True, None
        return response

    def on_clear(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.mode, self._reported = "healthy", None
        response.success, response.message = True, f"all channels healthy from t = {self.now:.3f} s"
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(FaultInjectorNode, args)
