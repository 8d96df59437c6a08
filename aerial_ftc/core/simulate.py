"""Closed-loop simulation: one run, or a batch of runs vectorized along the run axis.

One loop serves both: :class:`.loop.ClosedLoop` (plant, exogenous inputs, sensor) with the
controller and the observer of :class:`FlightStack`, computing with Python floats for a single
run and with ``(N,)`` arrays for a batch, through the same plant, mixer and controller code.
Metrics are accumulated chunk by chunk, so a batch never holds its whole time series. Sample k
is at t = k dt: the state x_k is measured, the controller answers, and its command is held over
[t_k, t_k+1) while RK4 integrates.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .backend import Value, Vector
from .controllers import Controller, make_controller
from .loop import (
    FLOAT_ERRORS,
    ClosedLoop,
    Sensor,
    Status,
    check_batch,
    ended,
    fenced,
    merge_events,
    out_of_range,
    target_pose,
)
from .metrics import MetricsAccumulator, metrics_from_series
from .model import PlantParams, at_limit, takes_lifts
from .observer import FaultObserver, make_observer
from .rotations import wrap_angle
from .scenario import Scenario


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
    metrics: dict[str, Any] = field(default_factory=dict)
    #: the bag of a recorded ROS run: path, storage, messages per topic, size_bytes
    recording: dict[str, Any] | None = None


class FlightStack:
    """The controller and, where the scenario has one, the fault observer, answering one
    measurement: the controller uses the observer's estimate of the previous sample in eq. (23)
    (as over ROS, where both answer the same state at once), then the observer takes the
    measurement and the command that acted since the previous one."""

    def __init__(self, controller: Controller, observer: FaultObserver | None) -> None:
        self.controller, self.observer = controller, observer
        self.last_command = None

    @classmethod
    def of(cls, scenarios: Sequence[Scenario], params: PlantParams, dt: float,
           age_s: float | None = None) -> FlightStack:
        """``age_s``: how old a measurement is when it comes (the sensor's; None: each
        scenario's ``sensor.delay_s``), for the observer's ``measurement_delay_s``; the
        controller predicts its attitude over the scenario's ``sensor.delay_s`` (its own
        ``measurement_delay_s`` where it tells one)."""
        model = scenarios[0].plant.model
        arms = [s.measured_arm() for s in scenarios]
        delays = [s.sensor.delay_s for s in scenarios]
        return cls(make_controller([s.controller for s in scenarios], params, dt, model, delays),
                   make_observer([s.observer for s in scenarios], params, dt, model,
                                 arms if any(a is not None for a in arms) else None,
                                 delays if age_s is None else [age_s] * len(scenarios)))

    @property
    def joint_states(self) -> bool:
        """Whether the observer takes the arm's joint state (``sensor.joint_states``)."""
        return self.observer is not None and self.observer.arm is not None

    def update(self, t: float, y: Vector, ref: Vector, joint: Vector | None = None
               ) -> tuple[Value, ...]:
        """The plant's command answering the measured state ``y`` at ``t`` with ``ref``: the
        controller's update, given the observer's rho-hat of the previous sample (the one eq. 23
        divides by), then the observer's update (eq. 7-10), with the arm's joint state
        ``joint`` (q, q-dot) where it is measured."""
        observer = self.observer
        if observer is None:
            return self.controller.update(t, y, ref)
        command = self.controller.update(t, y, ref, observer.rho_hat)
        observer.update(y, self.last_command, joint)
        self.last_command = command
        return command


def simulate(scenario: Scenario, *, sensor: Sensor | None = None, chunk: int = 1000,
             progress: Callable[[float], None] | None = None) -> RunResult:
    """Run one scenario and keep its whole time series. ``sensor``: what the controller sees
    (default: the true state plus the scenario's noise; :class:`.sensors.MocapSensor` flies it
    through motion capture and the bridge's estimator)."""
    return _run([scenario], batch=False, record=True, chunk=chunk, progress=progress,
                sensor=sensor)[0]


#: the fewest runs a process's share of a batch flies vectorized by default: below it each run
#: flies alone on the scalar backend, faster (a second of the paper's method took about 1.05 s
#: of CPU vectorized for 1 to 6 runs, numpy's cost per call, and 0.24 s a run alone; the two
#: cross between 4 and 5 runs, the PID's at 6: docs/performance.md, "Small batches")
VECTORIZE_MIN_RUNS = 5


def simulate_batch(scenarios: list[Scenario], *, chunk: int = 100,
                   workers: int | None = None,
                   progress: Callable[[float], None] | None = None,
                   vectorize: bool | None = None) -> list[dict[str, Any]]:
    """Run N scenarios at once along the run axis; returns each run's metrics.

    The runs must share ``dt``, ``duration``, plant model and controller type (the code path);
    every parameter, profile, seed and gain may differ. ``workers`` processes (default: one
    per CPU, at most one per 100 runs) each run a contiguous share of the batch, vectorized;
    a run's result does not depend on how the batch is split (but for the last bits of its
    summed metrics where a share is small enough to fly its runs alone, below). Chunks of
    ``chunk`` steps keep the working set in cache. ``progress`` is called with the share of the
    steps done after each chunk (1 at the end, also where every run ended early); it needs
    ``workers=1`` (a campaign's task runs in one process).

    ``vectorize``: None (default), a share of at least :data:`VECTORIZE_MIN_RUNS` runs is
    vectorized and a smaller one flies its runs one after another on the scalar backend,
    the same code and the same trajectories (the metrics' sums may differ in the last bits,
    summed in another order); True or False: always or never vectorized (never: the runs
    must still be ones that could share a batch).
    """
    scenarios = list(scenarios)
    if not scenarios:
        return []
    check_batch(scenarios)
    if progress is not None and workers != 1:
        raise ValueError("simulate_batch reports progress from one process only: give workers=1")
    if workers is None:
        workers = min(os.cpu_count() or 1, max(1, len(scenarios) // 100))
    workers = min(workers, len(scenarios))          # no process without a share
    if workers <= 1:
        return _batch_share((scenarios, chunk, vectorize), progress)
    shares = np.array_split(np.arange(len(scenarios)), workers)
    parts = _forked(_batch_share, [([scenarios[i] for i in idx], chunk, vectorize)
                                   for idx in shares], workers)
    return [m for part in parts for m in part]


def simulate_many(scenarios: list[Scenario], *, workers: int | None = None) -> list[RunResult]:
    """Run each scenario alone, keeping its time series, spread over ``workers`` processes
    (default: one per CPU). Any mix of plants, controllers and observers."""
    scenarios = list(scenarios)
    workers = min(workers or os.cpu_count() or 1, len(scenarios))
    if workers <= 1:
        return [simulate(s) for s in scenarios]
    return _forked(simulate, scenarios, workers)


#: (function, jobs) of the running _forked call, which its forked workers inherit
_JOBS: tuple[Callable[[Any], Any], Sequence[Any]] | None = None


def _forked(function: Callable[[Any], Any], jobs: Sequence[Any], workers: int) -> list[Any]:
    """``[function(job) for job in jobs]`` over ``workers`` forked processes. The jobs reach the
    workers through the fork, not through a pipe (pickling the bench's thousand scenarios to two
    workers cost 0.2-0.7 s, docs/performance.md)."""
    global _JOBS
    _JOBS = (function, jobs)
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_forked_job, range(len(jobs))))
    finally:
        _JOBS = None


def _forked_job(index: int) -> Any:
    function, jobs = _JOBS
    return function(jobs[index])


def _batch_share(job: tuple[list[Scenario], int, bool | None],
                 progress: Callable[[float], None] | None = None) -> list[dict[str, Any]]:
    scenarios, chunk, vectorize = job
    if vectorize or (vectorize is None and len(scenarios) >= VECTORIZE_MIN_RUNS):
        return [r.metrics for r in _run(scenarios, batch=True, record=False, chunk=chunk,
                                        progress=progress)]
    # the runs alone, once it is known they could share a vectorized batch: a batch too small
    # to vectorize is refused where a larger one would be
    _built(scenarios, batch=True, sensor=None, chunk=chunk)
    metrics, n = [], len(scenarios)
    for j, s in enumerate(scenarios):
        part = None if progress is None else (lambda f, j=j: progress((j + f) / n))
        metrics.append(_run([s], batch=False, record=False, chunk=chunk, progress=part)[0].metrics)
    return metrics


def _built(scenarios: list[Scenario], *, batch: bool, sensor: Sensor | None, chunk: int
           ) -> tuple[ClosedLoop, FlightStack]:
    """The loop (plant, exogenous inputs, sensor) and the flight stack of ``scenarios``, as one
    run or a vectorized batch: where the runs cannot share a batch, the ConfigError that says
    which setting differs."""
    loop = ClosedLoop(scenarios, batch=batch, sensor=sensor, chunk=chunk)
    # the vehicle as the controller and the observer believe it
    believed = PlantParams.of_runs([s.nominal for s in scenarios], batch=batch)
    stack = FlightStack.of(scenarios, believed, loop.sensor.period or loop.dt,
                           getattr(loop.sensor, "age_s", None))
    return loop, stack


def _run(scenarios: list[Scenario], *, batch: bool, record: bool, chunk: int,
         progress: Callable[[float], None] | None = None,
         sensor: Sensor | None = None) -> list[RunResult]:
    loop, stack = _built(scenarios, batch=batch, sensor=sensor, chunk=chunk)
    xp, dt, steps, n_runs = loop.xp, loop.dt, loop.steps, len(scenarios)
    controller, observer = stack.controller, stack.observer
    joints = stack.joint_states
    lifts = takes_lifts(loop.model)
    acc = MetricsAccumulator(dt, loop.events)
    shapes = {"state": (12,), "measured": (12,), "command": (loop.plant.n_inputs,), "u": (6,),
              "thrust": ()}
    if observer is not None:
        shapes.update(rho_hat=(3,), d_hat=(3,))
    internals = getattr(controller, "internals", ())
    shapes.update({name: (6,) for name in internals})
    # one set of chunk buffers, reused (fresh memory each chunk costs page faults)
    buffers = {k: np.zeros((chunk, *shp, n_runs)) for k, shp in shapes.items()}
    kept: dict[str, list] = {k: [] for k in (*shapes, "saturated")}
    one = (lambda a: a) if batch else (lambda a: a[..., 0])     # a single run drops the run axis
    command = None                  # held while the sensor brings nothing new
    measured = None
    wall0 = time.perf_counter()
    with np.errstate(all="ignore"):
        while not loop.done:
            block = loop.block
            b = {k: one(v) for k, v in buffers.items()}
            done = 0
            for i in range(block.n):
                try:
                    truth = loop.truth()
                    fresh = loop.measure(truth)
                    if fresh is not None:
                        measured = fresh
                        command = stack.update(block.t[i], measured, loop.reference(),
                                               loop.joint_state() if joints else None)
                    elif command is None:
                        # nothing measured yet: hover, as the plant starts
                        command = [loop.params.hover_lift] * 4
                    b["state"][i] = truth
                    b["measured"][i] = truth if measured is None else measured
                    b["command"][i] = xp.vector(command)
                    b["u"][i] = xp.vector(controller.u)
                    b["thrust"][i] = controller.thrust
                    if observer is not None:
                        b["rho_hat"][i] = observer.rho_hat
                        b["d_hat"][i] = observer.d_hat
                    for name in internals:
                        b[name][i] = getattr(controller, name)
                    loop.advance(command)
                except FLOAT_ERRORS as exc:
                    if not out_of_range(exc):
                        raise
                    loop.fail()        # float math ran out of range: the run diverged here
                if loop.failed:
                    break
                done = i + 1
            buf = {k: v[:done] for k, v in buffers.items()}
            exo = block.exo
            valid = (block.k0 + np.arange(done))[:, None] < loop.valid_until[None, :]
            err = buf["state"][:, :6] - target_pose(block.reference[:done])
            err[:, 3:6] = wrap_angle(err[:, 3:6])
            saturated = (at_limit(buf["command"], loop.params.lift_max) if lifts
                         else np.zeros((done, n_runs), bool))
            acc.update(block.k0, err, lifts=buf["command"] if lifts else None, saturated=saturated,
                       rho=exo["rho"][:done], rho_hat=buf.get("rho_hat"), valid=valid)
            if record:
                for k in shapes:
                    kept[k].append(buf[k].copy())
                kept["saturated"].append(saturated)
                for k, v in (("rho", exo["rho"]), ("arm_disturbance", exo["arm"]),
                             ("external_disturbance", exo["external"]),
                             ("arm_angle", exo["arm_angle"]), ("reference", block.reference),
                             ("noise", getattr(loop.sensor, "noise", None))):
                    if v is not None:
                        kept.setdefault(k, []).append(v[:done])
            if progress is not None:       # every run ended, some early: all done
                progress(1.0 if loop.done else loop.k / steps)
    wall = time.perf_counter() - wall0
    results = []
    extra = loop.sensor.summary() if hasattr(loop.sensor, "summary") else None
    for j, (s, m) in enumerate(zip(scenarios, acc.result())):
        valid_steps = int(loop.valid_until[j])
        status, why = judged(s, Status(loop.outcome[j]), m)
        if extra is None:
            head = run_head(s, status, valid_steps, steps=steps, wall=wall, batch_size=n_runs,
                            extra={"status_reason": why} if why else None)
        else:      # as the real-time flights report: the steps that ran, no wall clock
            reason = why or (None if status is Status.OK else ended(status, valid_steps * dt))
            head = run_head(s, status, valid_steps, steps=valid_steps, wall=None, backend="mocap",
                            reason=reason, extra={"mocap": extra})
        head.update(m)
        series, t = {}, np.zeros(0)
        if record:
            # up to the first step that left the healthy envelope or the geofence, as over ROS
            series = {k: np.concatenate(v)[:valid_steps, ..., j] for k, v in kept.items()}
            t = np.arange(len(series["state"])) * dt
        results.append(RunResult(s, status, t, series, loop.events[j], loop.windows[j], head))
    return results


def judged(scenario: Scenario, status: Status, metrics: dict[str, Any]
           ) -> tuple[Status, str | None]:
    """A run that ended ``ok`` with the mixer saturated on more than the scenario's
    ``safety.max_saturation`` of its steps is ``saturated``: it flew on the rotors' limits, not
    on its control law (docs/metrics.md); else the status as it was, and no reason."""
    share = metrics.get("saturation_fraction")
    if status is Status.OK and share is not None and share > scenario.safety.max_saturation:
        limit = scenario.safety.max_saturation
        return Status.SATURATED, (f"the mixer saturated on {100 * share:.1f} % of the steps, "
                                  f"more than safety.max_saturation = {limit:g}")
    return status, None


def run_head(scenario: Scenario, status: Status, valid_steps: int, *, steps: int,
             wall: float | None, backend: str | None = None, reason: str | None = None,
             extra: dict[str, Any] | None = None, batch_size: int | None = None) -> dict[str, Any]:
    """The first keys of ``metrics.json``: what ran and how it ended (docs/metrics.md)."""
    head = {"scenario": scenario.name}
    if backend is not None:
        head["backend"] = backend
    head.update({"plant": scenario.plant.model, "controller": scenario.controller.type,
                 "observer": scenario.observer.type, "seed": scenario.seed, "status": status.value})
    if backend is not None:
        head["status_reason"] = reason or None
    stopped = status in (Status.DIVERGED, Status.LOST)
    head.update({"diverged_at_s": valid_steps * scenario.dt if stopped else None,
                 "duration_s": scenario.duration, "dt_s": scenario.dt, "steps": steps,
                 "wall_time_s": wall,
                 "real_time_factor": steps * scenario.dt / wall if wall else None})
    if batch_size is not None:
        head["batch_size"] = batch_size
    head.update(extra or {})
    return head


def result_from_series(scenario: Scenario, data: dict[str, np.ndarray], steps: int,
                       status: Status, wall: float | None, reason: str,
                       extra: dict[str, Any] | None = None, backend: str = "ros") -> RunResult:
    """A run from its sampled series (``data``: ``state`` (steps, 12) true, ``measured``,
    ``command`` (steps, 4) lifts, ``rho`` and optionally ``rho_hat``, ``d_hat``,
    ``sliding_surface``, ``adaptive_gain``) on a plant of rotor lifts, with the core's metrics:
    the ROS run and its report from a bag end here."""
    t = np.arange(steps) * scenario.dt
    exo = scenario.exogenous
    reference = scenario.reference.rows(t)
    error = data["state"][:, :6] - target_pose(reference)
    error[:, 3:6] = wrap_angle(error[:, 3:6])
    saturated = at_limit(data["command"], scenario.plant.lift_max)
    inside = fenced(data["state"][..., None], reference[..., None],
                    scenario.safety.geofence_m, scenario.safety.floor)[:, 0]
    ended_at = steps         # a plant that stopped the run (diverged, lost) sent no state after
    if status is Status.OK and not inside.all():      # a flight's bag: no plant said it was lost
        ended_at = int(inside.argmin())
        status, reason = Status.LOST, ended(Status.LOST, ended_at * scenario.dt)
    events = merge_events(exo.events() + scenario.reference.events())
    metrics = metrics_from_series(scenario.dt, events, error, lifts=data["command"],
                                  saturated=saturated, rho=data["rho"],
                                  rho_hat=data.get("rho_hat"))
    status, why = judged(scenario, status, metrics)
    head = run_head(scenario, status, ended_at, steps=steps, wall=wall, backend=backend,
                    reason=why or reason, extra=extra)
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
