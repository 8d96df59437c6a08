"""The in-process launcher: every node of the simulation in one process, one executor, lockstep.

``run_ros(scenario)`` composes plant_simulator, anftsm_controller, fault_observer (when the
scenario has one) and fault_injector with a collector that subscribes to the topics, spins
until the plant has run the scenario's duration (or a participant timed out, or Ctrl-C), and
returns a :class:`RunResult` built from what went over the topics, with the core's metrics.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .core.loop import Status
from .core.scenario import Scenario
from .core.simulate import RunResult
from .nodes.anftsm_controller import ControllerNode
from .nodes.convert import Tap
from .nodes.executors import make_executor, spin_until
from .nodes.fault_injector import FaultInjectorNode
from .nodes.fault_observer import FaultObserverNode
from .nodes.interrupt import first_ctrl_c
from .nodes.plant_simulator import PlantSimulatorNode
from .nodes.recorder import RecorderNode
from .runs import SERIES, Sample, run_result

#: rclpy.init's option that installs no signal handler of rclpy's (the nodes handle Ctrl-C)
NO_SIGNALS = SignalHandlerOptions.NO


class Collector:
    """The numbers each topic of :data:`runs.SERIES` carried during the run, as (stamp,
    numbers) per message, tapped from the nodes that publish them (their ``outputs``)."""

    def __init__(self, nodes: Iterable[Node], taps: dict[str, Tap] | None = None) -> None:
        """``taps``: series -> the tap to read it from instead (the mocap loop's measured state
        is the bridge's, not the plant's)."""
        published = {name: tap for node in nodes
                     for name, tap in getattr(node, "outputs", {}).items()}
        published.update({SERIES[series][0]: tap for series, tap in (taps or {}).items()})
        self.logs: dict[str, list[Sample]] = {}
        for series, (topic, _, _) in SERIES.items():
            if topic in published:
                self.logs[series] = []
                published[topic].log_to(self.logs[series])

    @property
    def count(self) -> dict[str, int]:
        return {name: len(log) for name, log in self.logs.items()}


def run_ros(scenario: Scenario, *, progress: Callable[[float], None] | None = None,
            step_timeout_s: float = 5.0, domain_id: int | None = None, bag: Path | None = None,
            force: bool = False, storage: str = "mcap") -> RunResult:
    """Fly ``scenario`` over ROS topics in lockstep, all nodes in this process (ROS domain
    ``domain_id``, default: ROS_DOMAIN_ID); record every topic to ``bag`` (rosbag2, ``storage``
    mcap or sqlite3) unless it is None. ``result.recording`` holds the bag's path and counts."""
    context = Context()
    # no rclpy signal handler: Ctrl-C must not shut the context down under the recorder
    # (fly_plant handles it)
    rclpy.init(context=context, domain_id=domain_id, signal_handler_options=NO_SIGNALS)
    kw = {"context": context, "parameter_overrides": []}
    try:
        plant = PlantSimulatorNode(scenario, context=context, parameter_overrides=[
            Parameter("step_timeout_s", value=float(step_timeout_s))])
        controller = ControllerNode(scenario, context=context, parameter_overrides=[
            Parameter("state_timeout_s", value=0.0)])     # lockstep: the plant's timeout applies
        named = {"plant": plant, "controller": controller,
                 "injector": FaultInjectorNode(scenario, **kw)}
        if scenario.observer.type != "none":
            named["observer"] = FaultObserverNode(scenario, **kw)
        if bag is not None:
            named["recorder"] = RecorderNode(str(bag), context=context, parameter_overrides=[
                Parameter("force", value=bool(force)), Parameter("storage", value=storage)])
        nodes = list(named.values())
        collector = Collector(nodes)
        executor = make_executor(context)
        for n in nodes:
            executor.add_node(n)
        _wait_for_matching(named, executor)
        plant.start()
        gc.collect()
        gc.disable()      # the run allocates only acyclic data; collections would cost ~30 %
        try:
            fly_plant(executor, plant, progress)
        finally:
            gc.enable()
        recorder = named.get("recorder")
        result = run_result(scenario, collector.logs, plant.steps_run, Status(plant.status),
                            plant.wall, plant.reason, collector.count)
        result.recording = recorder.close() if recorder is not None else None
    finally:
        for n in locals().get("nodes", []):
            n.destroy_node()
        rclpy.try_shutdown(context=context)
    return result


def fly_plant(executor: Executor, plant: PlantSimulatorNode,
              progress: Callable[[float], None] | None = None) -> None:
    """Spin until the plant's run ends (the scenario's end, divergence, a timeout) or Ctrl-C,
    which ends it as interrupted; ``progress(fraction)`` as it goes."""
    finished = Future(executor=executor)
    plant.on_done = lambda: finished.done() or finished.set_result(plant.status)
    if progress is not None:
        plant.on_step = lambda k: progress(k / plant.steps)
    # Ctrl-C (to the whole process group, as a terminal sends it) ends the run as interrupted:
    # what ran is reported and the bag closed; a second one abandons the report
    with first_ctrl_c(lambda: plant.stop("interrupted", "stopped by the user (Ctrl-C) at "
                                         f"t = {plant.k * plant.dt:.3f} s"),
                      "the metrics and figures of this run (the bag is still closed)"):
        # the executor's own loop, not a Python spin_once loop: twice the lockstep rate.
        spin_until(executor, finished)
    if progress is not None:
        progress(1.0)


def _wait_for_matching(named: dict, executor, timeout: float = 10.0):
    """Discovery: wait until every publisher the lockstep needs reaches its subscribers."""
    observer = "observer" in named
    expected = [(named["plant"].state_out.pub, 1 + observer), (named["plant"].clock_out.pub, 1),
                (named["controller"].lifts_out.pub, 1 + observer),
                (named["injector"].fault_out.pub, 1)]
    if observer:
        expected.append((named["observer"].rho_out.pub, 2))
    recorder = named.get("recorder")
    if recorder is not None:        # it subscribes to every topic that has a publisher
        expected = [(pub, n + 1) for pub, n in expected]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if recorder is not None:
            recorder.discover()
        if all(pub.get_subscription_count() >= n for pub, n in expected) and (
                recorder is None or recorder.matched()):
            return
    raise RuntimeError("ROS discovery did not connect the nodes within 10 s "
                       "(check ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE)")
