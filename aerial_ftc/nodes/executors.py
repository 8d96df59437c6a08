"""The executor every node spins with, in one process (the launchers) or as its own (``ros2
run``), and the two ways of spinning it that run timers too (docs/ros.md, "Executors")."""

from __future__ import annotations

import sys
from collections.abc import Callable

from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.task import Future


def make_executor(context: Context) -> Executor:
    """The EventsExecutor (about twice the SingleThreadedExecutor's lockstep rate in one process,
    several times it between processes, see docs/ros.md), or the SingleThreadedExecutor where
    rclpy has none."""
    try:
        from rclpy.experimental import EventsExecutor  # not in every rclpy
    except ImportError:
        return SingleThreadedExecutor(context=context)
    # it enables faulthandler on sys.stderr, which need not be a real file (pytest, notebooks)
    stderr, sys.stderr = sys.stderr, sys.__stderr__
    try:
        return EventsExecutor(context=context)
    finally:
        sys.stderr = stderr


def spin_until(executor: Executor, future: Future, period: float = 0.5) -> None:
    """Spin ``executor`` until ``future`` is done, timers included: with no timeout the
    EventsExecutor of rclpy 9.1 never runs a timer (measured: a real-time plant stopped after
    one step), and the plant's step timeout is a timer (docs/ros.md)."""
    while not future.done():
        executor.spin_until_future_complete(future, timeout_sec=period)


def spin_while(executor: Executor, context: Context, going: Callable[[], bool],
               period: float = 0.1) -> None:
    """Spin ``executor`` while ROS is up and ``going()``, which is asked at least every
    ``period`` s (and after a Python signal handler, such as Ctrl-C's, has run)."""
    never = Future(executor=executor)
    while context.ok() and going():
        executor.spin_until_future_complete(never, timeout_sec=period)
