"""Declaring parameters with descriptors, and reading a scenario for a node."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..core.config import ConfigError
from ..core.scenario import Scenario, load_scenario
from ..paths import scenario_path

_TYPES = {str: ParameterType.PARAMETER_STRING, float: ParameterType.PARAMETER_DOUBLE,
          bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER}


def declare(node: Node, name: str, default: Any, description: str, *, read_only: bool = False,
            low: float | None = None, high: float | None = None) -> Any:
    """Declare one parameter with its descriptor (description, range, read_only); returns its
    value."""
    desc = ParameterDescriptor(name=name, description=description, read_only=read_only)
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
    return node.declare_parameter(name, default, desc).value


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


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *,
             spin: Callable[[Node], None] | None = None) -> int:
    """``main()`` of a node: init, build it (a bad parameter or scenario exits with code 2 and a
    message saying what is wrong, no traceback), spin until Ctrl-C or shutdown, clean exit."""
    rclpy.init(args=args)
    try:
        node = factory()
    except (ConfigError, ValueError, FileExistsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
