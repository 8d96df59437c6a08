"""The closed loop, one implementation for every runner: the plant, its exogenous inputs and a
sensor, advanced one step at a time for one run or a batch of runs (docs/architecture.md).

:class:`ClosedLoop` is what :func:`.simulate.simulate` and :func:`.simulate.simulate_batch` fly
with the controller in the same process, what the ``plant_simulator`` node steps when the
controller answers over ROS, and what the synthetic-mocap flight runs through a mocap sensor. At
step k (t_k = k dt) it gives the true state, the sensor's measurement and the reference;
:meth:`ClosedLoop.advance` holds the command over [t_k, t_k+1) (zero-order hold, as a digital
controller holds it) while the plant integrates, then checks the runs for divergence. The
time-only signals (faults, arm, disturbance, noise, reference) are evaluated ``chunk`` steps at
a time, each distinct profile once for the runs that share it.

A sensor (:class:`Sensor`) turns the true state into what the controller sees: the true state
plus the scenario's noise (:class:`NoisySensor`, the default), or motion capture, a gyro and the
bridge's estimator (:class:`.sensors.MocapSensor`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol

import numpy as np

from .backend import ARRAY, SCALAR, Vector
from .config import ConfigError
from .model import Plant, PlantParams, plant_factory
from .scenario import Scenario

#: Limits past which a run counts as diverged (the Euler angles are singular at 90 deg pitch).
DIVERGED_PITCH = 1.5        # rad
DIVERGED_DISTANCE = 100.0   # m from the reference
DIVERGED_SPEED = 100.0      # m/s
#: what float math raises when a run leaves every sensible range (one run of Python floats)
FLOAT_ERRORS = (ValueError, OverflowError, ZeroDivisionError)


def out_of_range(exc: Exception) -> bool:
    """Whether ``exc`` is float math running out of range (a run diverging), not a bug: an
    overflow, a division by zero, or math's domain error. Anything else is raised on."""
    return not isinstance(exc, ValueError) or str(exc) == "math domain error"


class Status(str, Enum):
    """Why a run ended."""

    OK = "ok"
    DIVERGED = "diverged"
    FAILSAFE = "failsafe"
    TIMEOUT = "timeout"
    LOST = "lost"                   # left the geofence: a fly-away (docs/metrics.md)
    INTERRUPTED = "interrupted"     # stopped by the user (Ctrl-C); metrics cover what ran
    INTERFERED = "interfered"       # another participant fed the run's inputs (docs/security.md)
    SATURATED = "saturated"         # ended, but the mixer saturated most of the time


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


def ended(status: Status, t: float) -> str:
    """Why a run that left the healthy envelope or the geofence ended, for ``status_reason``."""
    if status is Status.LOST:
        return (f"the vehicle left the geofence (or went below the floor) at t = {t:.3f} s "
                "(docs/metrics.md)")
    return f"the vehicle diverged at t = {t:.3f} s (docs/model.md)"


def fenced(state: np.ndarray, ref: np.ndarray, geofence_m: float | np.ndarray,
           floor_m: float | np.ndarray = -math.inf) -> np.ndarray:
    """Per step (and run): the vehicle within ``geofence_m`` of the reference position and
    above the floor (``safety.floor_m``); outside it a run is a fly-away, status ``lost``.
    ``state`` (n, 12[, N]), ``ref`` (n, >=3[, N])."""
    return ((np.linalg.norm(state[:, 0:3] - ref[:, 0:3], axis=1) < geofence_m)
            & (state[:, 2] > floor_m))


def left_geofence(state: Vector, ref: Vector, geofence_m: float,
                  floor_m: float = -math.inf) -> bool:
    """One state (a list of floats): the vehicle has left the geofence, :func:`fenced`'s
    criterion for the node that checks every state it gets (the controller's failsafe)."""
    return math.dist(state[:3], ref[:3]) >= geofence_m or state[2] <= floor_m


def _first_false(ok: np.ndarray) -> np.ndarray:
    """Per run, the index of the first False along axis 0 (len(ok) where there is none)."""
    return np.where(ok.all(axis=0), len(ok), ok.argmin(axis=0))


@dataclass
class Block:
    """The time-only signals of ``n`` steps from step ``k0``, each with the run axis last:
    ``t`` (n,) s; ``exo`` the exogenous inputs (:meth:`.exogenous.Exogenous.block`:
    ``rho`` (n, 3, N), ``rotor_gain``, ``rotor_stuck`` (n, 4, N), ``arm``, ``external``
    (n, 6, N), ``arm_angle``, ``arm_rate`` (n, N)); ``disturbance`` = arm + external;
    ``reference`` (n, 8, N) rows x_d y_d z_d psi_d and their rates. A single run has N = 1."""

    k0: int
    t: np.ndarray
    exo: dict[str, np.ndarray]
    disturbance: np.ndarray
    reference: np.ndarray

    @property
    def n(self) -> int:
        return len(self.t)


class Sensor(Protocol):
    """What the controller sees of the true state."""

    #: seconds between two measurements, the period the controller integrates over (None: dt)
    period: float | None
    #: s, how old a measurement is when it comes, as the observer is told of it
    #: (``observer.measurement_delay_s``; None: the scenario's ``sensor.delay_s``)
    age_s: float | None

    def start(self, loop: ClosedLoop) -> None:
        """Called once the loop is built, before the first measurement."""

    def block(self, k0: int, n: int) -> None:
        """Called at the start of every chunk of ``n`` steps from ``k0``."""

    def measure(self, k: int, truth: Vector) -> Vector | None:
        """The measurement at step ``k`` of the true state ``truth`` (paper convention), or
        None where no new measurement arrives at this step (the controller holds its command)."""


class NoisySensor:
    """The true state plus the scenario's measurement noise, every step; each run its own
    noise stream, as when it runs alone. With ``sensor.delay_s`` the controller gets at step k
    the measurement of step k - delay (of step 0 before that)."""

    period = None
    age_s = None

    def start(self, loop: ClosedLoop) -> None:
        self.xp = loop.xp
        self.streams = [s.exogenous.noise.stream() for s in loop.scenarios]
        self.rows = None
        self.delay = int(round(loop.scenarios[0].sensor.delay_s / loop.dt))
        self.past: list = []

    def block(self, k0: int, n: int) -> None:
        runs = np.empty((len(self.streams), n, 12))
        for j, stream in enumerate(self.streams):
            runs[j] = stream.sample(n)
        self.noise = np.ascontiguousarray(runs.transpose(1, 2, 0))      # (n, 12, N)
        self.rows = self.noise[..., 0].tolist() if self.xp is SCALAR else self.noise
        self.k0 = k0

    def measure(self, k: int, truth: Vector) -> Vector:
        measured = self.xp.axpy(truth, 1.0, self.rows[k - self.k0])
        if not self.delay:
            return measured
        self.past.append(measured)
        if len(self.past) > self.delay + 1:
            self.past.pop(0)
        return self.past[0]


class ClosedLoop:
    """Plant + exogenous inputs + sensor of one run (``batch=False``: Python floats) or of N
    runs along the run axis (``(N,)`` arrays), from their scenarios.

    The runs of a batch share ``dt``, ``duration`` and the plant model (the code path); every
    parameter, profile, seed and gain may differ. Per step k: :meth:`truth`, :meth:`measure`,
    :meth:`reference`, then :meth:`advance` with the command. ``valid_until[j]`` is the first
    step of run j that is not healthy (``steps`` while it is); every ``check_every`` steps (and
    at the end of every chunk) the states since the last check are tested.
    """

    def __init__(self, scenarios: Sequence[Scenario], *, batch: bool = False,
                 sensor: Sensor | None = None, chunk: int = 1000,
                 check_every: int | None = None) -> None:
        self.scenarios = list(scenarios)
        check_batch(self.scenarios)
        if not batch and len(self.scenarios) != 1:
            raise ValueError("a loop of one run takes one scenario; pass batch=True for several")
        first = self.scenarios[0]
        self.xp = ARRAY if batch else SCALAR
        self.dt, self.steps, self.model = first.dt, first.steps, first.plant.model
        self.params = PlantParams.of_runs([s.plant for s in self.scenarios], batch=batch)
        self.plant: Plant = plant_factory(self.model)(self.params, self.dt, self.xp)
        self.chunk = chunk
        self.check_every = check_every or chunk
        self.rotor_faults = any(s.exogenous.has_rotor_faults for s in self.scenarios)
        self._exo_groups = _Groups([_profile_key(s) for s in self.scenarios])
        self._ref_groups = _Groups([repr(s.raw.get("reference")) + repr(s.duration)
                                    for s in self.scenarios])
        self.events = [merge_events(s.exogenous.events() + s.reference.events())
                       for s in self.scenarios]
        self.windows = [s.exogenous.windows() for s in self.scenarios]
        y0 = np.stack([s.initial_state for s in self.scenarios], -1)
        self.x = self.plant.from_output(y0 if batch else y0[:, 0])
        self.k = 0
        self.failed = False             # ended by float math out of range
        self.valid_until = np.full(len(self.scenarios), self.steps)
        #: each run's status: ok, or why it ended (diverged, lost) at valid_until
        self.outcome = np.full(len(self.scenarios), Status.OK.value, dtype=object)
        self.geofence = np.array([s.safety.geofence_m for s in self.scenarios])
        self.floor = np.array([s.safety.floor for s in self.scenarios])
        self._checked = 0              # first step not yet checked for divergence
        self._truths: list = []        # true states since the last check
        self.sensor = sensor if sensor is not None else NoisySensor()
        self.sensor.start(self)
        self._load(0)

    @property
    def done(self) -> bool:
        """Every step run, or every run diverged."""
        return self.k >= self.steps or bool((self.valid_until < self.steps).all())

    @property
    def time(self) -> float:
        return self.k * self.dt

    # --- step k
    def truth(self) -> Vector:
        """The true state at step k (paper convention); it is kept for the divergence check."""
        y = self.plant.output(self.x)
        self._truths.append(y)
        return y

    def measure(self, truth: Vector) -> Vector | None:
        """What the sensor gives the controller at step k (None: no new measurement)."""
        return self.sensor.measure(self.k, truth)

    def reference(self) -> Vector:
        """The reference row at step k: x_d y_d z_d psi_d and their rates."""
        return self._ref_rows[self.k - self.block.k0]

    def joint_state(self) -> Vector:
        """The arm's joint angle q (rad) and rate q̇ (rad/s) at step k, as its encoder reports
        them (zero without an arm)."""
        return self._joint_rows[self.k - self.block.k0]

    def disturbance(self) -> Vector:
        """The true tau + d at step k (6: m/s^2, rad/s^2)."""
        return self._dist_rows[self.k - self.block.k0]

    def advance(self, command: Vector, rho: Vector | None = None) -> None:
        """Hold ``command`` (and the channel faults ``rho``, default: the scenario's) over
        [t_k, t_k+1), integrate the plant, and move to step k + 1. Float math out of range
        (one run) ends the run as diverged at k."""
        i = self.k - self.block.k0
        rho = self._rho_rows[i] if rho is None else rho
        try:
            if self.rotor_faults:
                held = self.plant.held_inputs(command, rho, self._dist_rows[i],
                                              self._gain_rows[i], self._stuck_rows[i])
            else:
                held = self.plant.held_inputs(command, rho, self._dist_rows[i])
            self.x = self.plant.step(self.x, held)
        except FLOAT_ERRORS as exc:
            if not out_of_range(exc):
                raise
            self.fail()
            return
        self.k += 1
        at_chunk_end = self.k - self.block.k0 >= self.block.n
        if self.k >= self.steps or at_chunk_end or self.k - self._checked >= self.check_every:
            self.check()
        if at_chunk_end and self.k < self.steps:
            self._load(self.k)

    def fail(self) -> None:
        """End every run at step k as diverged (float math ran out of range there)."""
        self.check()
        self.outcome[self.valid_until >= self.steps] = Status.DIVERGED.value
        self.valid_until = np.minimum(self.valid_until, self.k)
        self.k, self.failed = self.steps, True

    def check(self) -> None:
        """Apply the divergence criteria (:func:`healthy`) and the geofence (:func:`fenced`)
        to the true states since the last check; a run's first step outside either ends it, as
        ``diverged`` or ``lost`` (``outcome``)."""
        n = len(self._truths)
        if n == 0:
            return
        k0 = self._checked
        states = np.array(self._truths) if self.xp is SCALAR else np.stack(self._truths)
        states = states if self.xp is ARRAY else states[..., None]
        ref = self._ref_position(k0, n)
        first_unhealthy = _first_false(healthy(states, ref))
        first_outside = _first_false(fenced(states, ref, self.geofence, self.floor))
        first = np.minimum(first_unhealthy, first_outside)
        ends = (first < n) & (self.valid_until >= self.steps)
        self.outcome[ends & (first_outside < first_unhealthy)] = Status.LOST.value
        self.outcome[ends & (first_outside >= first_unhealthy)] = Status.DIVERGED.value
        self.valid_until = np.minimum(self.valid_until, np.where(first < n, k0 + first, self.steps))
        self._truths, self._checked = [], k0 + n

    # --- the time-only signals of a chunk
    def _load(self, k0: int) -> None:
        n = min(self.chunk, self.steps - k0)
        t = (k0 + np.arange(n)) * self.dt
        groups = self._exo_groups
        blocks = [self.scenarios[j].exogenous.block(t) for j in groups.first]
        exo = {k: groups.spread(np.stack([b[k] for b in blocks], -1)) for k in blocks[0]}
        ref = self._reference(t)
        dist = exo["arm"] + exo["external"]
        self.block = Block(k0, t, exo, dist, ref)
        if self.xp is SCALAR:       # one run: the rows of each step as lists of floats
            def rows(a):
                return a[..., 0].tolist()
        else:
            def rows(a):
                return a
        self._ref_rows, self._dist_rows, self._rho_rows = rows(ref), rows(dist), rows(exo["rho"])
        self._joint_rows = rows(np.stack([exo["arm_angle"], exo["arm_rate"]], 1))
        if self.rotor_faults:
            self._gain_rows, self._stuck_rows = rows(exo["rotor_gain"]), rows(exo["rotor_stuck"])
        self.sensor.block(k0, n)

    def _ref_position(self, k0: int, n: int) -> np.ndarray:
        """Reference rows (n, 8, N) of steps k0 .. k0 + n - 1, from the chunk that holds them."""
        c0, ref = self.block.k0, self.block.reference
        if c0 <= k0 and k0 + n <= c0 + len(ref):
            return ref[k0 - c0:k0 - c0 + n]
        return self._reference((k0 + np.arange(n)) * self.dt)    # a check across chunks

    def _reference(self, t: np.ndarray) -> np.ndarray:
        """Reference rows (n, 8, N) at times ``t``, each distinct reference evaluated once."""
        groups = self._ref_groups
        return groups.spread(np.stack([self.scenarios[j].reference.rows(t) for j in groups.first],
                                      -1))


class GridRows:
    """Rows of a function of time, ``rows(t) -> (T, k)``, at any time on the grid k dt,
    evaluated ``size`` steps at a time (one numpy call per sample would cost more than a control
    law); a time off the grid is evaluated alone. For nodes that answer sim time: the
    controller's reference, the fault injector's schedule."""

    def __init__(self, rows: Callable[[np.ndarray], np.ndarray], dt: float,
                 size: int = 1000) -> None:
        self.rows, self.dt, self.size = rows, dt, size
        self.k0, self.cache = 0, []

    def __call__(self, t: float) -> list[float]:
        k = int(round(t / self.dt))
        if abs(t - k * self.dt) > 1e-9:
            return self.rows(np.array([t]))[0].tolist()
        if not self.k0 <= k < self.k0 + len(self.cache):
            self.k0 = k
            self.cache = self.rows((k + np.arange(self.size)) * self.dt).tolist()
        return self.cache[k - self.k0]


#: what the runs of one batch must share: (field, its value for a scenario); the first group
#: is the code path and the time grid, the second what the plant's and the sensor's state hold
BATCH_FIELDS = (
    (("dt", lambda s: s.dt), ("duration", lambda s: s.duration),
     ("plant.model", lambda s: s.plant.model), ("controller.type", lambda s: s.controller.type),
     ("observer.type", lambda s: s.observer.type)),
    (("plant.motor_tau", lambda s: s.plant.motor_tau > 0),
     ("plant.motor_lag", lambda s: s.plant.motor_lag),
     ("nominal.motor_lag", lambda s: s.nominal.motor_lag),
     ("sensor.delay_s", lambda s: s.sensor.delay_s)))


def batch_key(scenario: Scenario) -> tuple[Any, ...]:
    """What decides the batch a scenario can run in: scenarios of equal keys batch together."""
    return tuple(get(scenario) for group in BATCH_FIELDS for _, get in group)


def check_batch(scenarios: Sequence[Scenario]) -> None:
    """The runs of one batch must share one code path and one time grid."""
    first = scenarios[0]
    path, state = BATCH_FIELDS
    for i, s in enumerate(scenarios[1:], 1):
        for name, get in path:
            if get(s) != get(first):
                raise ConfigError(name, f"scenario {i} has {get(s)!r} but scenario 0 has "
                                  f"{get(first)!r}; a batch runs one code path with one time grid")
        for name, get in state:
            if get(s) != get(first):
                raise ConfigError(name, f"scenario {i} differs from scenario 0 ({get(s)!r} "
                                  f"against {get(first)!r}): motor lag on or off and what it acts "
                                  "on, and the measurement delay, are the same for every run of "
                                  "a batch")


def merge_events(events: list[tuple[float, str]]) -> list[tuple[float, str]]:
    """Events sorted by time, those at the same time joined into one ("roll ..., pitch ...")."""
    merged: dict[float, list[str]] = {}
    for t, label in sorted(events):
        merged.setdefault(t, []).append(label)
    return [(t, ", ".join(labels)) for t, labels in merged.items()]


def target_pose(ref: np.ndarray) -> np.ndarray:
    """Target pose (x, y, z, roll 0, pitch 0, yaw) from reference rows (n, 8[, N])."""
    tgt = np.zeros((ref.shape[0], 6, *ref.shape[2:]))
    tgt[:, 0:3] = ref[:, 0:3]
    tgt[:, 5] = ref[:, 3]
    return tgt


class _Groups:
    """Runs that share a key: ``first`` holds one run per key, ``spread`` copies per-key
    values (last axis) back out to every run."""

    def __init__(self, keys: list[str]) -> None:
        index: dict[str, int] = {}
        self.inverse = np.array([index.setdefault(k, len(index)) for k in keys])
        self.first = [keys.index(k) for k in index]
        self.identity = len(index) == len(keys)

    def spread(self, per_key: np.ndarray) -> np.ndarray:
        return per_key if self.identity else per_key[..., self.inverse]


def _profile_key(s: Scenario) -> str:
    """What the fault, arm and disturbance signals of a run depend on (the seed only through
    intermittent faults)."""
    faults = s.raw.get("faults") or []
    random = any(isinstance(f, dict) and f.get("profile") == "intermittent" for f in faults)
    return repr((faults, s.raw.get("arm"), s.raw.get("disturbance"), s.plant, s.duration,
                 s.seed if random else None))
