"""Closed-loop simulation: one run, or a batch of runs vectorized along the run axis.

One loop serves both: a single run computes with Python floats (:data:`SCALAR`), a batch
with ``(N,)`` arrays (:data:`ARRAY`), through the same plant, mixer and controller code.
Time-only signals (faults, arm, disturbance, noise, reference) are evaluated a chunk of
steps at a time; metrics are accumulated chunk by chunk, so a batch never holds its whole
time series. Sample k is at t = k dt: the state x_k is measured (plus noise), the
controller answers, and its command is held over [t_k, t_k+1) while RK4 integrates.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable

import numpy as np

from .backend import ARRAY, SCALAR
from .config import ConfigError
from .control import make_controller
from .metrics import MetricsAccumulator, metrics_from_series
from .model import PLANTS, PlantParams, wrap_angle
from .observer import make_observer
from .scenario import Scenario, exogenous

#: Limits past which a run counts as diverged (the Euler angles are singular at 90 deg pitch).
DIVERGED_PITCH = 1.5        # rad
DIVERGED_DISTANCE = 100.0   # m from the reference
DIVERGED_SPEED = 100.0      # m/s


class Status(str, Enum):
    """Why a run ended."""

    OK = "ok"
    DIVERGED = "diverged"
    FAILSAFE = "failsafe"
    TIMEOUT = "timeout"
    INTERRUPTED = "interrupted"     # stopped by the user (Ctrl-C); metrics cover what ran


@dataclass
class RunResult:
    """One simulated run: its time series (``series[name]`` is ``(T, k)`` or ``(T,)``),
    events, plot windows and metrics (the dict written as ``metrics.json``)."""

    scenario: Scenario
    status: Status
    t: np.ndarray
    series: dict[str, np.ndarray]
    events: list[tuple[float, str]]
    windows: list[tuple[float, float, str, str]]
    metrics: dict = field(default_factory=dict)
    #: the bag of a recorded ROS run: path, storage, messages per topic, size_bytes
    recording: dict | None = None


def simulate(scenario: Scenario, *, chunk: int = 1000,
             progress: Callable[[float], None] | None = None) -> RunResult:
    """Run one scenario and keep its whole time series."""
    return _run([scenario], SCALAR, record=True, chunk=chunk, progress=progress)[0]


def simulate_batch(scenarios: list[Scenario], *, chunk: int = 100, workers: int | None = None) -> list[dict]:
    """Run N scenarios at once along the run axis; returns each run's metrics.

    The runs must share ``dt``, ``duration``, plant model and controller type (the code path);
    every parameter, profile, seed and gain may differ. ``workers`` processes (default: one
    per CPU, at most one per 100 runs) each run a contiguous share of the batch, vectorized;
    a run's result does not depend on how the batch is split. Chunks of ``chunk`` steps keep
    the working set in cache.
    """
    scenarios = list(scenarios)
    if not scenarios:
        return []
    _check_batch(scenarios)
    if workers is None:
        workers = min(os.cpu_count() or 1, max(1, len(scenarios) // 100))
    if workers <= 1:
        return [r.metrics for r in _run(scenarios, ARRAY, record=False, chunk=chunk)]
    shares = np.array_split(np.arange(len(scenarios)), workers)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        parts = pool.map(_batch_share, [([scenarios[i] for i in idx], chunk) for idx in shares])
        return [m for part in parts for m in part]


def simulate_many(scenarios: list[Scenario], *, workers: int | None = None) -> list[RunResult]:
    """Run each scenario alone, keeping its time series, spread over ``workers`` processes
    (default: one per CPU). Any mix of plants, controllers and observers."""
    scenarios = list(scenarios)
    workers = min(workers or os.cpu_count() or 1, len(scenarios))
    if workers <= 1:
        return [simulate(s) for s in scenarios]
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(simulate, scenarios))


def _batch_share(job) -> list[dict]:
    scenarios, chunk = job
    return [r.metrics for r in _run(scenarios, ARRAY, record=False, chunk=chunk)]


def _check_batch(scenarios: list[Scenario]):
    first = scenarios[0]
    for i, s in enumerate(scenarios[1:], 1):
        for name, a, b in (("dt", s.dt, first.dt), ("duration", s.duration, first.duration),
                           ("plant.model", s.plant["model"], first.plant["model"]),
                           ("controller.type", s.controller["type"], first.controller["type"]),
                           ("observer.type", s.observer["type"], first.observer["type"])):
            if a != b:
                raise ConfigError(name, f"scenario {i} has {a!r} but scenario 0 has {b!r}; "
                                  "a batch runs one code path with one time grid")


def _run(scenarios: list[Scenario], xp, *, record: bool, chunk: int, progress=None) -> list[RunResult]:
    _check_batch(scenarios)
    first = scenarios[0]
    n_runs, dt, steps, model = len(scenarios), first.dt, first.steps, first.plant["model"]
    scalar = xp is SCALAR
    params = PlantParams.from_runs([s.plant for s in scenarios], xp)
    plant = PLANTS[model](params, dt, xp)
    controller = make_controller([s.controller for s in scenarios], params, dt, xp, model)
    observer = make_observer([s.observer for s in scenarios], params, dt, xp, model)
    zero = 0.0 * params.mass
    rho_hat = d_hat = (zero, zero, zero)     # what the controller knows of the faults
    u_prev = (zero, zero, zero)              # angular accelerations commanded over the last step
    exos = [exogenous(s) for s in scenarios]
    rotor_faults = any(e.has_rotor_faults for e in exos)
    exo_groups = _Groups([_profile_key(s) for s in scenarios])
    ref_groups = _Groups([repr(s.raw.get("reference")) + repr(s.duration) for s in scenarios])
    events = [merge_events(e.events() + s.reference.events()) for e, s in zip(exos, scenarios)]
    acc = MetricsAccumulator(dt, events)
    y0 = np.stack([s.initial_state for s in scenarios], -1)
    x = plant.from_output(y0[:, 0] if scalar else y0)

    n_in = plant.n_inputs
    shapes = {"state": (12,), "measured": (12,), "command": (n_in,), "u": (6,),
              "thrust": (), "saturated": ()}
    if observer is not None:
        shapes.update(rho_hat=(3,), d_hat=(3,))
    internals = getattr(controller, "internals", ())
    shapes.update({name: (6,) for name in internals})
    # one set of chunk buffers, reused (fresh memory each chunk costs page faults)
    buffers = {k: np.zeros((chunk, *shp, n_runs), bool if k == "saturated" else float)
               for k, shp in shapes.items()}
    kept: dict[str, list] = {k: [] for k in shapes}
    valid_until = np.full(n_runs, steps)      # first invalid sample of each run
    wall0 = time.perf_counter()
    one = (lambda a: a[..., 0]) if scalar else (lambda a: a)   # a single run drops the run axis
    with np.errstate(all="ignore"):
        for c0 in range(0, steps, chunk):
            n = min(chunk, steps - c0)
            t = (c0 + np.arange(n)) * dt
            # time-only signals, each distinct profile evaluated once and spread over its runs
            blocks = [exos[j].block(t) for j in exo_groups.first]
            exo = {k: exo_groups.spread(np.stack([b[k] for b in blocks], -1)) for k in blocks[0]}
            ref = ref_groups.spread(np.stack([_reference_rows(scenarios[j].reference.block(t))
                                              for j in ref_groups.first], -1))   # (n, 8, N)
            noise_runs = np.empty((n_runs, n, 12))
            for j, e in enumerate(exos):     # every run its own stream, as when run alone
                noise_runs[j] = e.noise.sample(n)
            noise = np.ascontiguousarray(noise_runs.transpose(1, 2, 0))         # (n, 12, N)
            dist = exo["arm"] + exo["external"]
            buf = {k: v[:n] for k, v in buffers.items()}
            b = {k: one(v) for k, v in buf.items()}
            rho_v, dist_v, noise_v, ref_v = one(exo["rho"]), one(dist), one(noise), one(ref)
            gain_v, stuck_v = one(exo["rotor_gain"]), one(exo["rotor_stuck"])
            rows = xp.rows
            done = n
            for i in range(n):
                try:
                    xt = plant.output(x)
                    ym = xp.axpy(xt, 1.0, rows(noise_v[i]))
                    if observer is not None:
                        # the controller answers with the estimate of the previous sample, as
                        # it does over ROS, where both answer the same state at once
                        cmd = controller.update(t[i], ym, rows(ref_v[i]), rho_hat)
                        rho_hat, d_hat = observer.update(ym, u_prev)
                        b["rho_hat"][i] = rho_hat
                        b["d_hat"][i] = d_hat
                        u_prev = controller.applied(cmd)
                    else:
                        cmd = controller.update(t[i], ym, rows(ref_v[i]))
                    for name in internals:
                        b[name][i] = getattr(controller, name)
                    if rotor_faults:
                        held = plant.held_inputs(cmd, rows(rho_v[i]), rows(dist_v[i]),
                                                 rows(gain_v[i]), rows(stuck_v[i]))
                    else:
                        held = plant.held_inputs(cmd, rows(rho_v[i]), rows(dist_v[i]))
                    b["state"][i] = xt
                    b["measured"][i] = ym
                    b["command"][i] = xp.vector(cmd)
                    b["u"][i] = xp.vector(controller.u)
                    b["thrust"][i] = controller.thrust
                    b["saturated"][i] = controller.saturated
                    x = plant.step(x, held)
                except (ValueError, OverflowError, ZeroDivisionError):
                    done = i   # float math ran out of range: the run diverged here
                    break
            buf = {k: v[:done] for k, v in buf.items()}
            ok = healthy(buf["state"], ref[:done])
            bad = np.where(ok.all(axis=0), done, ok.argmin(axis=0))
            if done < n:
                bad = np.minimum(bad, done)
            valid_until = np.minimum(valid_until, np.where(bad < done, c0 + bad, steps))
            valid = (c0 + np.arange(done))[:, None] < valid_until[None, :]
            err = buf["state"][:, :6] - target_pose(ref[:done])
            err[:, 3:6] = wrap_angle(err[:, 3:6])
            acc.update(c0, err, lifts=buf["command"] if model == "quadrotor" else None,
                       saturated=buf["saturated"], rho=exo["rho"][:done],
                       rho_hat=buf.get("rho_hat"), valid=valid)
            if record:
                for k in shapes:
                    kept[k].append(buf[k].copy())
                for k, v in (("rho", exo["rho"]), ("arm_disturbance", exo["arm"]),
                             ("external_disturbance", exo["external"]), ("arm_angle", exo["arm_angle"]),
                             ("reference", ref), ("noise", noise)):
                    kept.setdefault(k, []).append(v[:done])
            if progress is not None:
                progress((c0 + done) / steps)
            if (valid_until < steps).all():
                break
    wall = time.perf_counter() - wall0
    results = []
    for j, (s, m) in enumerate(zip(scenarios, acc.result())):
        status = Status.OK if valid_until[j] >= steps else Status.DIVERGED
        head = {"scenario": s.name, "plant": model, "controller": s.controller["type"],
                "observer": s.observer["type"], "seed": s.seed, "status": status.value,
                "diverged_at_s": None if status is Status.OK else float(valid_until[j] * dt),
                "duration_s": s.duration, "dt_s": dt, "steps": steps,
                "wall_time_s": wall, "real_time_factor": s.duration / wall if wall > 0 else None,
                "batch_size": n_runs}
        head.update(m)
        series, t = {}, np.zeros(0)
        if record:
            series = {k: np.concatenate(v)[..., j] for k, v in kept.items()}
            t = np.arange(len(series["state"])) * dt
        results.append(RunResult(s, status, t, series, events[j], exos[j].windows(), head))
    return results


class _Groups:
    """Runs that share a key: ``first`` holds one run per key, ``spread`` copies per-key
    values (last axis) back out to every run."""

    def __init__(self, keys: list[str]):
        index: dict[str, int] = {}
        self.inverse = np.array([index.setdefault(k, len(index)) for k in keys])
        self.first = [keys.index(k) for k in index]
        self.identity = len(index) == len(keys)

    def spread(self, per_key: np.ndarray) -> np.ndarray:
        return per_key if self.identity else per_key[..., self.inverse]


def _profile_key(s: Scenario) -> str:
    """What the fault, arm and disturbance signals of a run depend on (the seed only through
    intermittent faults)."""
    random = any(isinstance(f, dict) and f.get("profile") == "intermittent" for f in s.faults)
    return repr((s.faults, s.arm, s.disturbance, s.plant, s.duration, s.seed if random else None))


def _reference_rows(r: dict) -> np.ndarray:
    """Reference block as rows x_d y_d z_d psi_d, their rates: (n, 8)."""
    return np.column_stack([r["position"], r["yaw"], r["velocity"], r["yaw_rate"]])


def merge_events(events: list[tuple[float, str]]) -> list[tuple[float, str]]:
    """Events sorted by time, those at the same time joined into one ("roll ..., pitch ...")."""
    merged: dict[float, list[str]] = {}
    for t, label in sorted(events):
        merged.setdefault(t, []).append(label)
    return [(t, ", ".join(labels)) for t, labels in merged.items()]


def target_pose(ref: np.ndarray) -> np.ndarray:
    """Target pose (x, y, z, roll 0, pitch 0, yaw) from reference rows (n, 8, N)."""
    tgt = np.zeros((ref.shape[0], 6, ref.shape[2]))
    tgt[:, 0:3] = ref[:, 0:3]
    tgt[:, 5] = ref[:, 3]
    return tgt


def healthy(state: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per step (and run): finite, upright, away from the Euler singularity, within
    DIVERGED_DISTANCE of the reference and below DIVERGED_SPEED (docs/model.md). ``state``
    (n, 12[, N]) in the paper's convention, ``ref`` (n, >=3[, N]) -> (n[, N]) bool."""
    finite = np.isfinite(state).all(axis=1)
    dist = np.linalg.norm(state[:, 0:3] - ref[:, 0:3], axis=1)
    speed = np.linalg.norm(state[:, 6:9], axis=1)
    upright = np.cos(state[:, 3]) * np.cos(state[:, 4]) > 0.0
    return (finite & upright & (np.abs(state[:, 4]) < DIVERGED_PITCH)
            & (dist < DIVERGED_DISTANCE) & (speed < DIVERGED_SPEED))


def result_from_series(scenario: Scenario, data: dict, steps: int, status: Status, wall: float | None,
                       reason: str, extra: dict | None = None, backend: str = "ros") -> RunResult:
    """A run from its sampled series (``data``: ``state`` (steps, 12) true, ``measured``,
    ``command`` (steps, 4) lifts, ``rho`` and optionally ``rho_hat``, ``d_hat``,
    ``sliding_surface``, ``adaptive_gain``) on the quadrotor plant, with the core's metrics:
    the ROS run, its report from a bag and the mocap closed loop all end here."""
    t = np.arange(steps) * scenario.dt
    exo = exogenous(scenario)
    ref = scenario.reference.block(t)
    reference = np.column_stack([ref["position"], ref["yaw"], ref["velocity"], ref["yaw_rate"]])
    error = data["state"][:, :6] - target_pose(reference[..., None])[..., 0]
    error[:, 3:6] = wrap_angle(error[:, 3:6])
    lift_max = scenario.plant["lift_max"]
    saturated = ((data["command"] <= 1e-9) | (data["command"] >= lift_max - 1e-9)).any(axis=1)
    events = merge_events(exo.events() + scenario.reference.events())
    metrics = metrics_from_series(scenario.dt, events, error, lifts=data["command"], saturated=saturated,
                                  rho=data["rho"], rho_hat=data.get("rho_hat"))
    head = {"scenario": scenario.name, "backend": backend, "plant": scenario.plant["model"],
            "controller": scenario.controller["type"], "observer": scenario.observer["type"],
            "seed": scenario.seed, "status": status.value, "status_reason": reason or None,
            "diverged_at_s": steps * scenario.dt if status is Status.DIVERGED else None,
            "duration_s": scenario.duration, "dt_s": scenario.dt,
            "steps": steps, "wall_time_s": wall,
            "real_time_factor": steps * scenario.dt / wall if wall else None}
    head.update(extra or {})
    head.update(metrics)
    block = exo.block(t)
    series = {"state": data["state"], "measured": data["measured"], "command": data["command"],
              "reference": reference, "rho": data["rho"], "saturated": saturated,
              "arm_disturbance": block["arm"], "external_disturbance": block["external"],
              "arm_angle": block["arm_angle"], "thrust": data["command"].sum(axis=1)}
    for k in ("rho_hat", "d_hat", "sliding_surface", "adaptive_gain"):
        if k in data:
            series[k] = data[k]
    return RunResult(scenario, status, t, series, events, exo.windows(), head)


__all__ = ["simulate", "result_from_series", "simulate_batch", "simulate_many", "healthy", "RunResult", "Status"]
