"""Runs as files and as topics: a run written to its directory (:func:`write_run`), and a run
rebuilt from the numbers its topics carried (:func:`run_result`).

The in-process launcher (from what each publisher logged as it sent it) and ``aerial-ftc
report`` (from a bag) both call :func:`run_result`. Both start from the same message numbers,
so a report equals its run to the last digit. No ROS here: the numbers come in as
``(stamp, numbers)`` pairs, where ``stamp`` is (sec, nanosec).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .core.loop import Status
from .core.model import PlantParams
from .core.rotations import world_from_body
from .core.scenario import Scenario
from .core.simulate import RunResult, result_from_series

#: series -> (topic, numbers per message, values per sample): an Odometry's 13 numbers
#: (position, quaternion, body velocity, body rates) become the paper's 12-value state
SERIES = {
    "state": ("ground_truth/state", 13, 12),
    "measured": ("state", 13, 12),
    "disturbance": ("ground_truth/disturbance", 6, 6),
    "command": ("rotor_lifts", 4, 4),
    "sliding_surface": ("controller/sliding_surface", 6, 6),
    "adaptive_gain": ("controller/adaptive_gain", 6, 6),
    "rho": ("fault/injected", 3, 3),
    "rho_hat": ("fault_estimate", 3, 3),
    "d_hat": ("disturbance_estimate", 3, 3),
}
#: what a run cannot be rebuilt without
REQUIRED = ("state", "measured", "command", "rho")
#: one message as its topic carried it: ((sec, nanosec), numbers)
Sample = tuple[tuple[int, int], Sequence[float]]


class BagError(ValueError):
    """A bag that cannot be reported on, and why."""


def table(name: str, messages: Iterable[Sample], dt: float, steps: int,
          hold: Sequence[float] | None = None) -> np.ndarray:
    """(steps, n) values of series ``name`` indexed by the step of each message's stamp (NaN
    where no message came). ``hold`` (n values): a real-time run, whose messages come at
    their own rate: each value holds until the next, as the plant holds its inputs, from
    ``hold`` before the first."""
    _, numbers, n = SERIES[name]
    out = np.full((steps, n), np.nan)
    for (sec, nanosec), values in messages:
        k = int(round((sec + 1e-9 * nanosec) / dt))
        if 0 <= k < steps:
            out[k] = world_from_body(values[0:3], values[3:7], values[7:10], values[10:13]) \
                if numbers == 13 else values
    if hold is not None:
        last = np.asarray(hold, dtype=float)
        for k in range(steps):
            if np.isnan(out[k, 0]):
                out[k] = last
            else:
                last = out[k]
    return out


def run_result(scenario: Scenario, messages: dict[str, list[Sample]], steps: int, status: Status,
               wall: float | None, reason: str, counts: dict[str, int], backend: str = "ros",
               hold: dict[str, Sequence[float]] | None = None) -> RunResult:
    """The run of ``scenario`` whose topics carried ``messages`` (series -> [(stamp, numbers)])
    over its first ``steps`` steps, with the core's metrics. ``hold``: series -> initial
    values, for the series of a real-time run that arrive at their own rate (see table)."""
    hold = hold or {}
    data = {k: table(k, messages.get(k, ()), scenario.dt, steps, hold.get(k)) for k in SERIES}
    data = {k: v for k, v in data.items() if k in REQUIRED or counts.get(k)}
    return result_from_series(scenario, data, steps, status, wall, reason,
                              {"messages": dict(counts)}, backend)


def held_start(scenario: Scenario) -> dict[str, list[float]]:
    """What each series of a real-time run holds before its first message (``hold`` of
    :func:`run_result`): the plant's initial hover lifts, zero estimates, no fault, and no
    measured state yet."""
    hover = PlantParams.of(scenario.plant).hover_lift
    return {"measured": [float("nan")] * 12, "command": [hover] * 4, "rho": [0.0] * 3,
            "rho_hat": [0.0] * 3, "d_hat": [0.0] * 3, "sliding_surface": [0.0] * 6,
            "adaptive_gain": [0.0] * 6, "disturbance": [0.0] * 6}


def write_run(result: RunResult, out: Path, *, figures: bool = True, series: bool = False) -> None:
    """metrics.json (and figures/, series.npz) of one run into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = dict(result.metrics)
    metrics["config"] = result.scenario.sections()
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    if series:
        np.savez_compressed(out / "series.npz", t=result.t, **result.series)
    if figures and len(result.t) >= 2:
        from .figures import write_run_figures
        write_run_figures(result, out / "figures")
    elif figures:
        print(f"no figures: the run has {len(result.t)} sample(s) (it ended at once)",
              file=sys.stderr)
