"""Declaring parameters with descriptors, and reading a scenario for a node."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from ..core.config import ConfigError
from ..core.scenario import Scenario, load_scenario
from ..paths import scenario_path
from .executors import make_executor, spin_while
from .exit_guard import exit_unless_done_by
from .interrupt import first_ctrl_c

_TYPES = {str: ParameterType.PARAMETER_STRING, float: ParameterType.PARAMETER_DOUBLE,
          bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER}


def declare(node: Node, name: str, default: Any, description: str, *,
            read_only: bool | None = None, live: Callable[[Any], None] | None = None,
            low: float | None = None, high: float | None = None) -> Any:
    """Declare one parameter with its descriptor (description, range, read_only); returns its
    value.

    A parameter is read-only (``ros2 param set`` is refused with that reason) unless it acts
    when set: ``live`` is called with the new value once a set is accepted, or ``read_only=False``
    says the node's own set-parameters callback applies it (the controller's gains). A double
    or a double array takes integers too (``[1, 0, 0]``); an array keeps its length, and a set
    of another length is refused naming both."""
    writable = live is not None or read_only is False
    desc = ParameterDescriptor(name=name, description=description, read_only=not writable)
    if isinstance(default, list):
        desc.type = (ParameterType.PARAMETER_STRING_ARRAY
                     if default and isinstance(default[0], str)
                     else ParameterType.PARAMETER_DOUBLE_ARRAY)
    else:
        desc.type = _TYPES[type(default)]
    if low is not None and high is not None and desc.type == ParameterType.PARAMETER_INTEGER:
        desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    elif low is not None and high is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                        step=0.0)]
    _doubles_from_integers(node, name, desc.type)
    if writable:
        rules = _rules(node)
        if desc.type in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY):
            rules.doubles.add(name)
        if desc.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
            rules.lengths[name] = len(default)
        if live is not None:
            rules.live[name] = live
    return node.declare_parameter(name, default, desc).value


def _doubles_from_integers(node: Node, name: str, kind: int) -> None:
    """An override from the command line or a params file (``-p state_timeout_s:=1``,
    ``rho:=[1, 0, 0]``) gives integers where a double is declared: take them as doubles, as a
    set does (rclpy would refuse the node's start with a traceback)."""
    given = node._parameter_overrides.get(name)
    if given is None:
        return
    if kind == ParameterType.PARAMETER_DOUBLE and given.type_ == Parameter.Type.INTEGER:
        node._parameter_overrides[name] = Parameter(name, Parameter.Type.DOUBLE,
                                                    float(given.value))
    elif (kind == ParameterType.PARAMETER_DOUBLE_ARRAY
          and given.type_ == Parameter.Type.INTEGER_ARRAY):
        node._parameter_overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                                    [float(v) for v in given.value])


class _Rules:
    """A node's rules for its writable parameters, applied by three callbacks of its own."""

    def __init__(self, node: Node) -> None:
        self.doubles: set[str] = set()
        self.lengths: dict[str, int] = {}
        self.live: dict[str, Callable[[Any], None]] = {}
        node.add_pre_set_parameters_callback(self.as_doubles)
        node.add_on_set_parameters_callback(self.check_lengths)
        node.add_post_set_parameters_callback(self.apply)

    def as_doubles(self, params: list[Parameter]) -> list[Parameter]:
        """Integers for a double (array) become doubles: ``[1, 0, 0]`` is ``[1.0, 0.0, 0.0]``."""
        out = []
        for p in params:
            if p.name in self.doubles and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif p.name in self.doubles and p.type_ == Parameter.Type.INTEGER_ARRAY:
                p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
            out.append(p)
        return out

    def check_lengths(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            n = self.lengths.get(p.name)
            if n is not None and p.type_ == Parameter.Type.DOUBLE_ARRAY and len(p.value) != n:
                return SetParametersResult(successful=False, reason=f"{p.name} needs {n} values, "
                                           f"got {len(p.value)}")
        return SetParametersResult(successful=True)

    def apply(self, params: list[Parameter]) -> None:
        for p in params:
            setter = self.live.get(p.name)
            if setter is not None:
                setter(list(p.value) if isinstance(p.value, (list, tuple)) else p.value)


def _rules(node: Node) -> _Rules:
    rules = getattr(node, "_parameter_rules", None)
    if rules is None:
        rules = node._parameter_rules = _Rules(node)
    return rules


def declare_choice(node: Node, name: str, default: str, options: tuple[str, ...],
                   description: str) -> str:
    """Declare a read-only string parameter that must be one of ``options``; any other value
    is refused with the choices (a ValueError, which ``run_node`` turns into exit code 2)."""
    value = declare(node, name, default, description, read_only=True)
    if value not in options:
        choices = f"{', '.join(options[:-1])} or {options[-1]}"
        raise ValueError(f"{node.get_name()}: parameter '{name}' must be {choices}, got {value!r}")
    return value


def scenario_of(node: Node, default: str = "") -> Scenario:
    """The node's ``scenario`` parameter (a scenario YAML file), read and validated."""
    path = declare(node, "scenario", default, "scenario YAML file (docs/scenarios.md) that "
                   "configures this node, or a shipped scenario's name (paper_controller)",
                   read_only=True)
    if not path:
        raise ValueError(f"{node.get_name()}: parameter 'scenario' is required "
                         "(a scenario YAML file, e.g. config/scenarios/paper_controller.yaml)")
    return load_scenario(scenario_path(path))


#: set on a vehicle's computer (``aerial-ftc fly`` sets it for its own process): the simulation's
#: nodes refuse to start there, where a plant or an injector on the graph could feed the flight
FLIGHT_ENV = "AERIAL_FTC_FLIGHT"


def simulation_only(name: str) -> None:
    """Refuse to build a simulation node in flight mode (:data:`FLIGHT_ENV` set)."""
    if os.environ.get(FLIGHT_ENV, "") not in ("", "0"):
        raise ValueError(f"{name} is a simulation node and {FLIGHT_ENV} is set: this is a "
                         "vehicle in flight mode, where it must not run (docs/security.md)")


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *,
             spin: Callable[[Node], None] | None = None) -> int:
    """``main()`` of a node: init, build it (a bad parameter or scenario exits with code 2 and a
    message saying what is wrong, no traceback), spin until the node is ``finished`` (where it
    has that attribute) or Ctrl-C, clean exit with the node's ``exit_code()`` (default 0).

    Ctrl-C (to the whole process group, as a terminal sends it) calls the node's
    ``interrupt()`` where it has one (the plant ends its run as ``interrupted``), else ends the
    spin; the node is then destroyed cleanly (the recorder closes its bag). A second Ctrl-C
    aborts what is left of that (docs/ros.md, "Exit codes and Ctrl-C")."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = factory()
    except (ConfigError, ValueError, FileExistsError, ParameterException) as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    interrupt = getattr(node, "interrupt", None)
    stop = interrupt or (lambda: setattr(node, "finished", True))
    doing = ("ending the run as interrupted" if interrupt is not None
             else "closing the bag" if hasattr(node, "writer") else "shutting down")
    try:
        with first_ctrl_c(stop, f"{node.get_name()}'s clean shutdown", doing):
            (spin or spin_node)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        code = int(getattr(node, "exit_code", lambda: 0)())
        _shut_down(node, code)
    return code


#: wall time the middleware gets to tear a node down before the process exits anyway
SHUTDOWN_GUARD_S = 20.0


def _shut_down(node: Node, code: int) -> None:
    """Destroy the node (the recorder closes its bag here) and shut ROS down. A Ctrl-C now
    aborts at once (SIGINT at its default: the main thread may be inside the middleware, where
    no Python handler runs), and a teardown that hangs -- Fast DDS 3.2's teardown can deadlock
    while other processes leave at the same moment (eProsima/Fast-DDS#6513) -- ends the process
    after SHUTDOWN_GUARD_S with the node's exit ``code`` all the same (:mod:`.exit_guard`)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    cancel = exit_unless_done_by(SHUTDOWN_GUARD_S, code)
    try:
        node.destroy_node()
        rclpy.try_shutdown()
    finally:
        cancel()


def spin_node(node: Node) -> None:
    """Spin until the node is ``finished`` (its attribute, where it has one) or ROS shuts down."""
    executor = make_executor(node.context)
    executor.add_node(node)
    spin_while(executor, node.context, lambda: not getattr(node, "finished", False))
    executor.remove_node(node)
