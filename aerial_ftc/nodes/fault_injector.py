"""``fault_injector``: the true loss of effectiveness rho of the roll, pitch and yaw channels.

Publishes ``fault/injected`` (ground truth, what the plant applies), answering every sample
of sim time (``/clock``, published with each state) with the value at that time. The fault is
either the scenario's schedule (eq. 32/33, the 15 % step at 7 s, ...) or the constant ``rho``
parameter. Services: ``~/inject`` starts the
schedule now (or applies ``rho`` when the scenario has none), ``~/clear`` makes every channel
healthy. ``rho`` is refused outside [0, 1], with the reason.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from ..core.loop import GridRows
from ..core.scenario import Scenario
from . import cdr, convert
from .params import declare, run_node, scenario_of


class FaultInjectorNode(Node):
    def __init__(self, scenario: Scenario | None = None, **kwargs: Any) -> None:
        super().__init__("fault_injector", **kwargs)
        s = scenario or scenario_of(self)
        self.profiles = s.exogenous
        self.schedule = GridRows(lambda t: self.profiles.block(t)["rho"], s.dt)
        self.has_schedule = any(np.any(
            self.profiles.block(np.linspace(0, s.duration, 2001))["rho"] > 0, axis=0))
        self.rho = declare(self, "rho", [0.0, 0.0, 0.0], "constant loss of effectiveness of roll, "
                           "pitch, yaw applied by ~/inject when the scenario has no fault schedule "
                           "(each in [0, 1])", low=0.0, high=1.0)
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
        self.create_service(Trigger, "~/inject", self.on_inject)
        self.create_service(Trigger, "~/clear", self.on_clear)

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
                self.rho = values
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
        if self.has_schedule:
            self.mode, self.t0 = "schedule", self.now
            response.message = f"fault schedule started at t = {self.now:.3f} s"
        else:
            self.mode = "constant"
            response.message = f"constant fault rho = {self.rho} applied at t = {self.now:.3f} s"
        response.success, self._reported = True, None
        return response

    def on_clear(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.mode, self._reported = "healthy", None
        response.success, response.message = True, f"all channels healthy from t = {self.now:.3f} s"
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(FaultInjectorNode, args)
