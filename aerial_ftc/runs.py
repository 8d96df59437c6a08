"""A run rebuilt from the numbers its topics carried.

The in-process launcher (from what each publisher logged as it sent it) and ``aerial-ftc
report`` (from a bag) both call :func:`run_result`. Both start from the same message numbers,
so a report equals its run to the last digit. No ROS here: the numbers come in as
``(stamp, numbers)`` pairs, where ``stamp`` is (sec, nanosec).
"""

from __future__ import annotations

import numpy as np

from .core.metrics import metrics_from_series
from .core.model import wrap_angle, world_from_body
from .core.scenario import Scenario, exogenous
from .core.simulate import RunResult, Status, merge_events, target_pose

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


def table(name: str, messages, dt: float, steps: int) -> np.ndarray:
    """(steps, n) values of series ``name`` indexed by the step of each message's stamp (NaN
    where no message came)."""
    _, numbers, n = SERIES[name]
    out = np.full((steps, n), np.nan)
    for (sec, nanosec), values in messages:
        k = int(round((sec + 1e-9 * nanosec) / dt))
        if 0 <= k < steps:
            out[k] = world_from_body(values[0:3], values[3:7], values[7:10], values[10:13]) \
                if numbers == 13 else values
    return out


def run_result(scenario: Scenario, messages: dict, steps: int, status: Status, wall: float | None,
               reason: str, counts: dict, backend: str = "ros") -> RunResult:
    """The run of ``scenario`` whose topics carried ``messages`` (series -> [(stamp, numbers)])
    over its first ``steps`` steps, with the core's metrics."""
    data = {k: table(k, messages.get(k, ()), scenario.dt, steps) for k in SERIES}
    t = np.arange(steps) * scenario.dt
    exo = exogenous(scenario)
    ref = scenario.reference.block(t)
    reference = np.column_stack([ref["position"], ref["yaw"], ref["velocity"], ref["yaw_rate"]])
    error = data["state"][:, :6] - target_pose(reference[..., None])[..., 0]
    error[:, 3:6] = wrap_angle(error[:, 3:6])
    lift_max = scenario.plant["lift_max"]
    saturated = ((data["command"] <= 1e-9) | (data["command"] >= lift_max - 1e-9)).any(axis=1)
    events = merge_events(exo.events() + scenario.reference.events())
    has_observer = counts.get("rho_hat", 0) > 0
    metrics = metrics_from_series(scenario.dt, events, error, lifts=data["command"], saturated=saturated,
                                  rho=data["rho"], rho_hat=data["rho_hat"] if has_observer else None)
    head = {"scenario": scenario.name, "backend": backend, "plant": scenario.plant["model"],
            "controller": scenario.controller["type"], "observer": scenario.observer["type"],
            "seed": scenario.seed, "status": status.value, "status_reason": reason or None,
            "diverged_at_s": steps * scenario.dt if status is Status.DIVERGED else None,
            "duration_s": scenario.duration, "dt_s": scenario.dt,
            "steps": steps, "wall_time_s": wall,
            "real_time_factor": steps * scenario.dt / wall if wall else None,
            "messages": dict(counts)}
    head.update(metrics)
    block = exo.block(t)
    series = {"state": data["state"], "measured": data["measured"], "command": data["command"],
              "reference": reference, "rho": data["rho"], "saturated": saturated,
              "arm_disturbance": block["arm"], "external_disturbance": block["external"],
              "arm_angle": block["arm_angle"], "thrust": data["command"].sum(axis=1)}
    for k in ("rho_hat", "d_hat", "sliding_surface", "adaptive_gain"):
        if counts.get(k):
            series[k] = data[k]
    return RunResult(scenario, status, t, series, events, exo.windows(), head)
