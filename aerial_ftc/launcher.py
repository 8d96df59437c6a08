"""The in-process launcher: every node of DESIGN §4 in one process, one executor, lockstep.

``run_ros(scenario)`` composes plant_simulator, anftsm_controller, fault_observer (when the
scenario has one) and fault_injector with a collector that subscribes to the topics, spins
until the plant has run the scenario's duration (or a participant timed out, or Ctrl-C), and
returns a :class:`RunResult` built from what went over the topics, with the core's metrics.
"""

from __future__ import annotations

import gc
import sys
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.task import Future

from .core.metrics import metrics_from_series
from .core.model import wrap_angle
from .core.scenario import Scenario, exogenous
from .core.simulate import RunResult, Status, merge_events, target_pose
from .nodes.anftsm_controller import ControllerNode
from .nodes.fault_injector import FaultInjectorNode
from .nodes.fault_observer import FaultObserverNode
from .nodes.plant_simulator import PlantSimulatorNode

#: series name -> (node, its output, how many values): every message the run sends on these
#: topics is logged as it is published
SERIES = {
    "state": ("plant", "truth_out", 12),            # ground_truth/state
    "measured": ("plant", "state_out", 12),         # state
    "disturbance": ("plant", "dist_out", 6),        # ground_truth/disturbance
    "command": ("controller", "lifts_out", 4),      # rotor_lifts
    "sliding_surface": ("controller", "surface_out", 6),
    "adaptive_gain": ("controller", "gain_out", 6),
    "rho": ("injector", "fault_out", 3),            # fault/injected
    "rho_hat": ("observer", "rho_out", 3),          # fault_estimate
    "d_hat": ("observer", "d_out", 3),              # disturbance_estimate
}


class Collector:
    """The values each topic carried during the run, indexed by the step of their stamp."""

    def __init__(self, nodes: dict, dt: float, steps: int):
        self.dt, self.steps = dt, steps
        self.topics = {}
        for name, (who, out, n) in SERIES.items():
            if who in nodes:
                topic = getattr(nodes[who], out)
                topic.log = []
                self.topics[name] = (topic, n)

    @property
    def count(self) -> dict:
        return {name: len(topic.log) for name, (topic, _) in self.topics.items()}

    def table(self, name: str, steps: int) -> np.ndarray:
        out = np.full((steps, SERIES[name][2]), np.nan)
        if name in self.topics:
            for t, values in self.topics[name][0].log:
                k = int(round(t / self.dt))
                if 0 <= k < steps:
                    out[k] = values
        return out


def _executor(context):
    """The EventsExecutor (about twice the SingleThreadedExecutor's lockstep rate here, see
    docs/ros.md), or the SingleThreadedExecutor where rclpy has none."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:       # older rclpy
        return rclpy.executors.SingleThreadedExecutor(context=context)
    # it enables faulthandler on sys.stderr, which need not be a real file (pytest, notebooks)
    stderr, sys.stderr = sys.stderr, sys.__stderr__
    try:
        return EventsExecutor(context=context)
    finally:
        sys.stderr = stderr


def run_ros(scenario: Scenario, *, progress=None, step_timeout_s: float = 5.0,
            domain_id: int | None = None) -> RunResult:
    """Fly ``scenario`` over ROS topics in lockstep, all nodes in this process (ROS domain
    ``domain_id``, default: ROS_DOMAIN_ID)."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    kw = {"context": context, "parameter_overrides": []}
    try:
        from rclpy.parameter import Parameter
        plant = PlantSimulatorNode(scenario, context=context, parameter_overrides=[
            Parameter("step_timeout_s", value=float(step_timeout_s))])
        controller = ControllerNode(scenario, context=context, parameter_overrides=[
            Parameter("state_timeout_s", value=0.0)])     # lockstep: the plant's timeout applies
        named = {"plant": plant, "controller": controller, "injector": FaultInjectorNode(scenario, **kw)}
        if scenario.observer["type"] != "none":
            named["observer"] = FaultObserverNode(scenario, **kw)
        nodes = list(named.values())
        collector = Collector(named, scenario.dt, scenario.steps)
        executor = _executor(context)
        for n in nodes:
            executor.add_node(n)
        _wait_for_matching(named, executor)
        finished = Future(executor=executor)
        plant.on_done = lambda: finished.done() or finished.set_result(plant.status)
        if progress is not None:
            plant.on_step = lambda k: progress(k / scenario.steps)
        wall0 = time.perf_counter()
        plant.start()
        interrupted = False
        gc.collect()
        gc.disable()      # the run allocates only acyclic data; collections would cost ~30 %
        try:
            # the executor's own loop, not a Python spin_once loop: twice the lockstep rate
            executor.spin_until_future_complete(finished)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            gc.enable()
        wall = time.perf_counter() - wall0
        if progress is not None:
            progress(1.0)
        status = Status.INTERRUPTED if interrupted else Status(plant.status)
        if interrupted:
            plant.reason = f"stopped by the user at t = {plant.k * scenario.dt:.3f} s"
        steps = {Status.OK: scenario.steps, Status.DIVERGED: plant.valid_steps}.get(status, plant.k)
        result = _result(scenario, collector, steps, status, wall, plant.reason)
    finally:
        for n in locals().get("nodes", []):
            n.destroy_node()
        rclpy.try_shutdown(context=context)
    return result


def _wait_for_matching(named: dict, executor, timeout: float = 10.0):
    """Discovery: wait until every publisher the lockstep needs reaches its subscribers."""
    observer = "observer" in named
    expected = [(named["plant"].state_out.pub, 1 + observer), (named["plant"].clock_pub, 1),
                (named["controller"].lifts_out.pub, 1 + observer), (named["injector"].fault_out.pub, 1)]
    if observer:
        expected.append((named["observer"].rho_out.pub, 2))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if all(pub.get_subscription_count() >= n for pub, n in expected):
            return
    raise RuntimeError("ROS discovery did not connect the nodes within 10 s "
                       "(check ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE)")


def _result(scenario: Scenario, collector: Collector, steps: int, status: Status, wall: float,
            reason: str) -> RunResult:
    data = {k: collector.table(k, steps) for k in SERIES}
    t = np.arange(steps) * scenario.dt
    exo = exogenous(scenario)
    ref = scenario.reference.block(t)
    reference = np.column_stack([ref["position"], ref["yaw"], ref["velocity"], ref["yaw_rate"]])
    error = data["state"][:, :6] - target_pose(reference[..., None])[..., 0]
    error[:, 3:6] = wrap_angle(error[:, 3:6])
    lift_max = scenario.plant["lift_max"]
    saturated = ((data["command"] <= 1e-9) | (data["command"] >= lift_max - 1e-9)).any(axis=1)
    events = merge_events(exo.events() + scenario.reference.events())
    count = collector.count
    has_observer = count.get("rho_hat", 0) > 0
    metrics = metrics_from_series(scenario.dt, events, error, lifts=data["command"], saturated=saturated,
                                  rho=data["rho"], rho_hat=data["rho_hat"] if has_observer else None)
    head = {"scenario": scenario.name, "backend": "ros", "plant": scenario.plant["model"],
            "controller": scenario.controller["type"], "observer": scenario.observer["type"],
            "seed": scenario.seed, "status": status.value, "status_reason": reason or None,
            "diverged_at_s": steps * scenario.dt if status is Status.DIVERGED else None,
            "duration_s": scenario.duration, "dt_s": scenario.dt,
            "steps": steps, "wall_time_s": wall,
            "real_time_factor": steps * scenario.dt / wall if wall > 0 else None,
            "messages": count}
    head.update(metrics)
    block = exo.block(t)
    series = {"state": data["state"], "measured": data["measured"], "command": data["command"],
              "reference": reference, "rho": data["rho"], "saturated": saturated,
              "arm_disturbance": block["arm"], "external_disturbance": block["external"],
              "arm_angle": block["arm_angle"], "u": np.zeros((steps, 6)), "thrust": data["command"].sum(axis=1)}
    for k in ("rho_hat", "d_hat", "sliding_surface", "adaptive_gain"):
        if count.get(k):
            series[k] = data[k]
    return RunResult(scenario, status, t, series, events, exo.windows(), head)
