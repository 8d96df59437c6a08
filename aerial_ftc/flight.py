"""Real-time flight with a motion-capture bridge: on a vehicle (``aerial-ftc fly``), or in
closed loop against the simulator through a synthetic mocap (``aerial-ftc sim --mocap``).

On a vehicle: ``fly(config)`` runs mocap_bridge, fault_observer and anftsm_controller in this
process, in real time, with their parameters from one ROS parameters file
(``config/fly.yaml``), until Ctrl-C. There is no plant: the mocap driver and the vehicle's
flight controller are the rest of the loop (docs/hardware.md).

In simulation: ``run_mocap_loop(scenario)`` adds the plant simulator in real-time mode, with
its ``state`` moved to ``sim/state``, and mocap_simulator. That node samples the true state as
a mocap and a gyro would, so the bridge, the observer and the controller fly exactly the loop
they fly on hardware, over topics, on the wall clock.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.parameter import Parameter
from rclpy.task import Future

from .core.loop import Status
from .core.scenario import Scenario
from .core.sensors import StreamConfig
from .core.simulate import RunResult
from .launcher import NO_SIGNALS, Collector, fly_plant
from .nodes.anftsm_controller import ControllerNode
from .nodes.executors import make_executor
from .nodes.fault_injector import FaultInjectorNode
from .nodes.fault_observer import FaultObserverNode
from .nodes.interrupt import first_ctrl_c
from .nodes.mocap_bridge import MocapBridgeNode
from .nodes.mocap_simulator import MocapSimulatorNode
from .nodes.motor_commands import MotorCommandsNode
from .nodes.params import FLIGHT_ENV
from .nodes.plant_simulator import PlantSimulatorNode
from .nodes.recorder import RecorderNode
from .runs import held_start, run_result


def _params(path: Path | None) -> list[str]:
    return ["--ros-args", "--params-file", str(path)] if path else []


#: s, from a state's arrival to its command's at the plant in the one-process mocap flight
#: (the answer latency's median, ``metrics["mocap"]["deadlines"]``: 1.2-1.3 ms measured)
COMMAND_LATENCY_S = 0.001


def run_mocap_loop(scenario: Scenario, *, stream: StreamConfig | None = None, use_imu: bool = True,
                   frame: str = "z_up", domain_id: int | None = None,
                   progress: Callable[[float], None] | None = None, bag: Path | None = None,
                   force: bool = False) -> RunResult:
    """Fly ``scenario`` in real time: plant (real-time mode, 1/dt Hz) -> mocap_simulator ->
    mocap_bridge -> fault_observer + anftsm_controller -> plant, recorded to ``bag`` unless it
    is None. The metrics are those of the true state against the scenario's reference."""

    stream = stream or StreamConfig()
    period = 1.0 / stream.mocap_hz
    context = Context()
    rclpy.init(context=context, domain_id=domain_id, signal_handler_options=NO_SIGNALS)
    nodes = []
    try:
        def make(factory, *args, params=(), remap=()):
            cli = ["--ros-args", *(a for r in remap for a in ("-r", r))] if remap else None
            node = factory(*args, context=context, cli_args=cli,
                           parameter_overrides=[Parameter(k, value=v) for k, v in params])
            nodes.append(node)
            return node
        plant = make(PlantSimulatorNode, scenario, params=[("mode", "realtime")],
                     remap=["state:=sim/state"])
        make(MocapSimulatorNode, params=[
            ("mocap_hz", stream.mocap_hz), ("latency_s", stream.latency_s),
            ("position_noise_m", stream.position_noise_m),
            ("angle_noise_deg", stream.angle_noise_rad * 57.29577951308232),
            ("gyro_hz", stream.gyro_hz if use_imu else 0.0),
            ("gyro_noise_rad_s", stream.gyro_noise_rad_s),
            ("seed", int(scenario.seed)), ("frame", frame)])
        bridge = make(MocapBridgeNode, params=[
            ("use_imu", use_imu), ("latency_s", stream.latency_s), ("frame", frame),
            ("position_noise_m", max(stream.position_noise_m, 1e-5)),
            ("angle_noise_deg", max(stream.angle_noise_rad * 57.29577951308232, 1e-3)),
            ("gyro_noise_rad_s", stream.gyro_noise_rad_s)])
        # the flight's controller: a second source on its inputs fails safe (docs/security.md)
        controller = make(ControllerNode, scenario, params=[("control_period_s", period),
                                                            ("state_timeout_s", 0.2),
                                                            ("single_source_failsafe", True),
                                                            # the bridge hands it its gyro samples
                                                            ("failsafe_gyro", False)])
        bridge.refusal_listeners.append(controller.stream_refused)
        bridge.rate_listeners.append(controller.on_rates)   # the failsafe levels on the gyro
        named = {"plant": plant, "controller": controller,
                 "injector": make(FaultInjectorNode, scenario)}
        if scenario.observer.type != "none":
            # a state's age against the command answering it: the gyro's last sample, half its
            # period old on average, and the command's way to the plant (COMMAND_LATENCY_S)
            told_age = (0.5 / stream.gyro_hz + COMMAND_LATENCY_S
                        if use_imu and stream.gyro_hz > 0 else 0.0)
            named["observer"] = make(FaultObserverNode, scenario,
                                     params=[("control_period_s", period),
                                             ("single_source_hold", True),
                                             ("measurement_delay_s", told_age)])
        recorder = None
        if bag is not None:
            recorder = make(RecorderNode, str(bag), params=[("force", bool(force))])
        # what the controller saw: the bridge's state, not the plant's (on sim/state)
        collector = Collector(named.values(), taps={"measured": bridge.outputs["state"]})
        executor = make_executor(context)
        for n in nodes:
            executor.add_node(n)
        deadline = time.monotonic() + 10.0
        while not (plant.truth_out.pub.get_subscription_count() >= 1
                   and controller.lifts_out.pub.get_subscription_count() >= 1):
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() > deadline:
                raise RuntimeError("ROS discovery did not connect the nodes within 10 s")
        plant.start()
        fly_plant(executor, plant, progress)
        status, reason = Status(plant.status), plant.reason
        # a failsafe for what the flight met is the run's outcome; one for states that came
        # late alone (stale) is this machine not keeping real time, said in "mocap"
        met = sorted(controller.failsafe_causes - {"stale"})
        if met and status is Status.OK:
            status, reason = Status.FAILSAFE, ("the controller's failsafe engaged in the flight "
                                               f"({', '.join(met)})")
        result = run_result(scenario, collector.logs, plant.steps_run, status, plant.wall,
                            reason, collector.count, backend="ros-realtime",
                            hold=held_start(scenario))
        result.recording = recorder.close() if recorder is not None else None
        result.metrics["mocap"] = {"mocap_hz": stream.mocap_hz,
                                   "gyro_hz": stream.gyro_hz if use_imu else 0.0,
                                   "latency_s": stream.latency_s, "frame": frame,
                                   "failsafe": controller.failsafe,
                                   "failsafe_causes": sorted(controller.failsafe_causes)}
        if plant.deadlines is not None:     # how well this machine kept real time
            result.metrics["mocap"]["deadlines"] = plant.deadlines.summary()
        return result
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def flight_nodes(config: Path, context: Context, ros_args: Sequence[str] = ()) -> list:
    """The flight's stages, each with ``config`` and ``ros_args``: mocap_bridge, fault_observer,
    anftsm_controller, and motor_commands where ``config`` has that section, passing their data
    to each other in this process. None has parameter services: nothing on the ROS graph can
    set (or list) a parameter in flight, so nobody can retune the controller of a flying
    vehicle; tuning happens in simulation (docs/security.md)."""
    cli = [*_params(config), *ros_args]
    kw = {"context": context, "cli_args": cli, "start_parameter_services": False}
    bridge = MocapBridgeNode(**kw)
    # bridge -> observer -> controller (-> motor commands) in this process: they still publish
    # state, fault_estimate and rotor_lifts, for recording and monitoring, but read them from
    # no one else; the graph's only inputs are mocap/pose, imu/data and reference
    observer = FaultObserverNode(local=True, **kw)
    controller = ControllerNode(local=True, **kw)
    controller.single_source = True        # in flight, whatever the file says
    nodes = [bridge, observer, controller]
    # the lockstep's order: the observer answers state k with the lifts of k - 1, the
    # controller takes the estimate of k from state k + 1 on
    bridge.state_listeners += [observer.on_state, controller.on_state]
    observer.rho_out.listeners.append(controller.on_estimate)
    bridge.refusal_listeners.append(controller.stream_refused)
    bridge.rate_listeners.append(controller.on_rates)       # the failsafe levels on the gyro
    controller.lifts_out.listeners.append(observer.on_lifts)
    if "motor_commands" in (yaml.safe_load(config.read_text()) or {}):
        nodes.append(MotorCommandsNode(local=True, **kw))
        controller.lifts_out.listeners.append(nodes[-1].on_lifts)
    return nodes


#: the flight process's SROS2 enclave (docs/security.md has the others)
ENCLAVE = "/aerial_ftc/flight"


class InsecureError(ValueError):
    """``fly --secure`` cannot be secured here: it refuses to start (exit code 2)."""


def secure(keystore: Path) -> list[str]:
    """SROS2 for this process: the environment (security on, strategy Enforce: no unsecured
    fallback) and the ``--enclave`` argument of its context's init. Refuses a keystore without
    the flight's enclave."""
    enclave = Path(keystore) / "enclaves" / ENCLAVE.strip("/")
    missing = [f for f in ("cert.pem", "key.pem", "governance.p7s", "permissions.p7s",
                           "identity_ca.cert.pem", "permissions_ca.cert.pem")
               if not (enclave / f).is_file()]
    if not enclave.is_dir() or missing:
        raise InsecureError(f"--secure {keystore}: the enclave {ENCLAVE} is "
                            f"{'missing' if not enclave.is_dir() else 'incomplete'} (need "
                            f"{enclave}/ with {', '.join(missing)}); make it with `ros2 security "
                            f"create_enclave {keystore} {ENCLAVE}` (docs/security.md)")
    os.environ.update(ROS_SECURITY_KEYSTORE=str(Path(keystore).resolve()),
                      ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce")
    return ["--ros-args", "--enclave", ENCLAVE]


def fly(config: Path, *, ros_args: Sequence[str] = (), bag: Path | None = None,
        domain_id: int | None = None, keystore: Path | None = None) -> int:
    """The bridge, the observer and the controller on a real vehicle, until Ctrl-C, and the
    motor-command stage where ``config`` has a ``motor_commands`` section; every node takes
    ``config`` and ``ros_args`` (remaps, e.g. ``-r mocap/pose:=/vrpn_mocap/qd/pose``);
    ``bag``: record the flight there; ``keystore``: SROS2, enforced (:func:`secure`)."""
    os.environ[FLIGHT_ENV] = "1"      # no simulation node in this process (docs/security.md)
    context = Context()
    init_args = secure(keystore) if keystore is not None else None
    rclpy.init(args=init_args, context=context, domain_id=domain_id,
               signal_handler_options=NO_SIGNALS)
    nodes = []
    try:
        try:
            nodes = flight_nodes(config, context, ros_args)
        except rclpy_implementation.RCLError as exc:
            if keystore is None or "security" not in str(exc):
                raise
            raise InsecureError(f"--secure {keystore}: this ROS 2 middleware has no security "
                                f"({str(exc).splitlines()[0]}); the PyPI wheels are built "
                                "without it: fly --secure on a system ROS 2 (docs/security.md). "
                                "Refusing to fly unsecured.") from None
        if bag is not None:
            nodes.append(RecorderNode(str(bag), context=context, cli_args=list(ros_args),
                                      start_parameter_services=False))
        executor = make_executor(context)
        for n in nodes:
            executor.add_node(n)
        nodes[0].get_logger().info(f"flying with {config}: "
                                   f"{', '.join(n.get_name() for n in nodes)} in real time; "
                                   "Ctrl-C stops")
        never = Future(executor=executor)
        stopped = []
        try:
            # Ctrl-C (to the process group, as a terminal sends it): the nodes are destroyed
            # cleanly, the recorder closes the flight's bag; a second one abandons that
            with first_ctrl_c(lambda: stopped.append(True), "the clean shutdown (the bag writer "
                              "still closes the bag with what it received)"):
                while context.ok() and not stopped:   # (EventsExecutor.spin() runs no timers)
                    executor.spin_until_future_complete(never, timeout_sec=0.2)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        # 1 if the controller's failsafe took over during the flight (docs/hardware.md)
        return max(int(getattr(n, "exit_code", lambda: 0)()) for n in nodes)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)
