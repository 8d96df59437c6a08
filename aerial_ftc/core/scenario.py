"""Scenario files: the schema, its validation, and the reference trajectory.

The schema is documented in ``docs/scenarios.md``. Every error is a :class:`ConfigError` that
names the field (``plant.mass: must be > 0 (kg), got -1``).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import config as cfg
from .arm import SwingingLink
from .config import ConfigError
from .controllers import CONTROLLERS, ControllerConfig, parse_controller
from .exogenous import Exogenous
from .model import PlantConfig, takes_lifts
from .observer import ObserverConfig, parse_observer

OBSERVERS = ("none", "adaptive", "baseline")

TOP_KEYS = ("name", "description", "duration", "dt", "seed", "plant", "nominal", "initial_state",
            "reference", "faults", "arm", "disturbance", "noise", "sensor", "safety", "controller",
            "observer")
#: the fly-away criterion's default: a run whose vehicle is this far from the reference is lost
GEOFENCE_M = 5.0
#: the range of dt (s): below a microsecond the float time grid loses its steps
DT_RANGE = (1e-6, 0.1)
#: the most steps (duration / dt) a run may have: 2.8 h at the default dt of 1 ms
MAX_STEPS = 10_000_000
#: float64 numbers a run keeps per step, its series (measured: 89 with the ANFTSM controller and
#: the adaptive observer, 71 with PID and none); about 0.7 kB, 7 GB at MAX_STEPS
NUMBERS_PER_STEP = 89


@dataclass(frozen=True)
class SensorConfig:
    """The ``sensor`` section: how the measured state reaches the controller. delay_s: the
    measurement of t - delay_s is what the controller gets at t (a whole number of steps; 0:
    none). joint_states: the arm reports its joint angle and rate (``arm/joint_states``), which
    the observer turns into the arm's torque by the arm model, a measured disturbance."""

    delay_s: float = 0.0
    joint_states: bool = False


@dataclass(frozen=True)
class SafetyConfig:
    """The ``safety`` section: geofence_m, the distance from the reference (m) past which a run
    ends with status ``lost``, as does one below floor_m (none by default); max_saturation, the
    share of steps with the mixer saturated past which a run that ended well is ``saturated``,
    not ``ok`` (docs/metrics.md)."""

    geofence_m: float = GEOFENCE_M
    max_saturation: float = 0.5
    floor_m: float | None = None    # m: a run whose vehicle goes below this altitude is lost

    @property
    def floor(self) -> float:
        """The floor as a number (-inf: none)."""
        return -math.inf if self.floor_m is None else self.floor_m


@dataclass
class Reference:
    """Position and yaw setpoints: one setpoint, or timed waypoints held (``step``) or
    joined by straight lines (``linear``)."""

    times: np.ndarray          # (W,) s, first is 0
    positions: np.ndarray      # (W, 3) m
    yaws: np.ndarray           # (W,) rad
    interpolation: str = "step"
    #: optional excitation added on top: amplitude (4,) of x y z (m) and yaw (rad),
    #: frequency (4,) Hz
    oscillation_amplitude: np.ndarray = field(default_factory=lambda: np.zeros(4))
    oscillation_frequency: np.ndarray = field(default_factory=lambda: np.zeros(4))

    def block(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Reference at times ``t``: 'position' (T, 3), 'yaw' (T,), 'velocity' (T, 3),
        'yaw_rate' (T,)."""
        t = np.asarray(t, float)
        if self.interpolation == "linear" and len(self.times) > 1:
            pos = np.stack([np.interp(t, self.times, self.positions[:, i]) for i in range(3)], -1)
            yaw = np.interp(t, self.times, self.yaws)
            seg = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
            span = self.times[seg + 1] - self.times[seg]
            inside = (t < self.times[-1])[:, None]
            vel = np.where(inside, (self.positions[seg + 1] - self.positions[seg]) / span[:, None],
                           0.0)
            yaw_rate = np.where(inside[:, 0], (self.yaws[seg + 1] - self.yaws[seg]) / span, 0.0)
        else:
            idx = np.searchsorted(self.times, t, side="right") - 1
            pos, yaw = self.positions[idx], self.yaws[idx]
            vel, yaw_rate = np.zeros_like(pos), np.zeros_like(yaw)
        if self.oscillation_amplitude.any():
            w = 2.0 * np.pi * self.oscillation_frequency
            phase = np.outer(t, w)
            wave, dwave = (self.oscillation_amplitude * np.sin(phase),
                           self.oscillation_amplitude * w * np.cos(phase))
            pos, vel = pos + wave[:, :3], vel + dwave[:, :3]
            yaw, yaw_rate = yaw + wave[:, 3], yaw_rate + dwave[:, 3]
        return {"position": pos, "yaw": yaw, "velocity": vel, "yaw_rate": yaw_rate}

    def rows(self, t: np.ndarray) -> np.ndarray:
        """The reference at times ``t`` as the controllers take it, one row per time:
        x_d y_d z_d psi_d and their rates, (T, 8)."""
        r = self.block(t)
        return np.column_stack([r["position"], r["yaw"], r["velocity"], r["yaw_rate"]])

    def events(self) -> list[tuple[float, str]]:
        """Each waypoint after the first is an event (a new transient)."""
        return [(float(t), f"waypoint {i}") for i, t in enumerate(self.times) if i > 0]


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, every section typed and built once (docs/scenarios.md). ``raw`` is
    the mapping it was read from (kept for provenance, and written into a bag)."""

    name: str
    description: str
    duration: float             # s
    dt: float                   # s
    seed: int
    plant: PlantConfig
    initial_state: np.ndarray   # (12,) paper convention
    reference: Reference
    exogenous: Exogenous        # faults, arm motion, external disturbance, measurement noise
    controller: ControllerConfig
    observer: ObserverConfig
    #: the vehicle as the controller and the observer believe it (default: the plant's truth)
    nominal: PlantConfig = PlantConfig()
    sensor: SensorConfig = SensorConfig()
    safety: SafetyConfig = SafetyConfig()
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    def with_overrides(self, **changes: Any) -> Scenario:
        """A re-validated copy with top-level fields replaced, e.g. ``seed=3`` or
        ``controller={"type": "pid"}``."""
        raw = copy.deepcopy(self.raw)
        raw.update({k: v for k, v in changes.items() if v is not None})
        return parse_scenario(raw)

    def measured_arm(self) -> SwingingLink | None:
        """The arm as the observer believes it, where its joint state is measured
        (``sensor.joint_states``): the scenario's link on the nominal vehicle; None otherwise."""
        arm = self.exogenous.arm
        if not self.sensor.joint_states or arm is None:
            return None
        n = self.nominal
        return arm.on(n.mass, n.inertia, n.gravity)

    def sections(self) -> dict[str, dict[str, Any]]:
        """The plant, controller and observer sections as they ran, defaults filled in (the
        ``config`` of ``metrics.json``)."""
        out = {"plant": self.plant.as_mapping(), "controller": cfg.as_mapping(self.controller),
               "observer": cfg.as_mapping(self.observer)}
        if self.nominal != self.plant:
            out["nominal"] = self.nominal.as_mapping()
        if self.sensor != SensorConfig():
            out["sensor"] = cfg.as_mapping(self.sensor)
        if self.safety != SafetyConfig():
            out["safety"] = cfg.as_mapping(self.safety)
        return out


def load_scenario(path: str | Path, **overrides: Any) -> Scenario:
    """Read and validate a scenario YAML file; ``overrides`` replace top-level fields."""
    path = Path(path)
    raw = cfg.read_yaml(path, "scenario file")
    if not isinstance(raw, dict):
        raise ConfigError("", f"{path} must hold a mapping of scenario fields")
    raw.update({k: v for k, v in overrides.items() if v is not None})
    return parse_scenario(raw)


def parse_scenario(raw: dict[str, Any]) -> Scenario:
    """Validate a scenario mapping (see docs/scenarios.md)."""
    raw = copy.deepcopy(raw)
    cfg.mapping(raw, "", TOP_KEYS, required=("duration",))
    duration = cfg.number(raw["duration"], "duration", low=0.0, low_open=True, unit="s")
    dt = cfg.number(raw.get("dt", 0.001), "dt", low=0.0, high=0.1, low_open=True, unit="s",
                    physical=DT_RANGE)
    steps = duration / dt
    if steps > MAX_STEPS:
        gigabytes = steps * NUMBERS_PER_STEP * 8 / 1e9
        raise ConfigError("duration", f"{duration:g} s at dt = {dt:g} s is {steps:.3g} steps, more "
                          f"than the {MAX_STEPS:.0e} a run may have: a run keeps about "
                          f"{NUMBERS_PER_STEP} numbers per step ({NUMBERS_PER_STEP * 8} bytes), "
                          f"{gigabytes:.3g} GB for this one; shorten duration or raise dt")
    if abs(steps - round(steps)) > 1e-6 * steps:
        raise ConfigError("duration", f"must be a whole number of steps dt={dt:g} s, "
                          f"got {duration:g} s")
    plant = PlantConfig.parse(raw.get("plant"))
    seed = cfg.integer(raw.get("seed", 0), "seed", low=0)
    initial_state = _initial_state(raw.get("initial_state"))
    reference = _reference(raw.get("reference"), duration)
    faults = cfg.sequence(raw.get("faults"), "faults")
    disturbance = cfg.sequence(raw.get("disturbance"), "disturbance")
    controller = _choice_section(raw.get("controller"), "controller", CONTROLLERS, "pid")
    observer = _choice_section(raw.get("observer"), "observer", OBSERVERS, "none")
    if not takes_lifts(plant.model) and any(
            isinstance(f, dict) and str(f.get("channel", "")).startswith("rotor") for f in faults):
        raise ConfigError("faults", f"rotor faults need a plant of rotor lifts (the {plant.model} "
                          "plant has no rotors)")
    exogenous = Exogenous.from_config(faults, raw.get("arm"), disturbance, raw.get("noise"),
                                      seed=seed, duration=duration, mass=plant.mass,
                                      inertia=np.asarray(plant.inertia), gravity=plant.gravity,
                                      lift_max=plant.lift_max)
    nominal = cfg.mapping(raw.get("nominal"), "nominal",
                          [k for k in PlantConfig.__dataclass_fields__ if k != "model"])
    sensor = cfg.mapping(raw.get("sensor"), "sensor", ("delay_s", "joint_states"))
    delay = cfg.number(sensor.get("delay_s", 0.0), "sensor.delay_s", low=0.0, high=1.0, unit="s")
    if abs(delay / dt - round(delay / dt)) > 1e-6:
        raise ConfigError("sensor.delay_s",
                          f"must be a whole number of steps dt={dt:g} s, got {delay:g} s")
    safety = cfg.mapping(raw.get("safety"), "safety", ("geofence_m", "max_saturation",
                                                       "floor_m"))
    observer_config = parse_observer(observer, "observer", plant.model)
    joint_states = cfg.boolean(sensor.get("joint_states", False), "sensor.joint_states")
    if joint_states and exogenous.arm is None:
        raise ConfigError("sensor.joint_states", "is true but the scenario has no arm: describe "
                          "the link in an arm section (docs/profiles.md), or drop joint_states")
    return Scenario(
        name=str(raw.get("name", "scenario")), description=str(raw.get("description", "")),
        duration=duration, dt=dt, seed=seed, plant=plant, initial_state=initial_state,
        reference=reference, exogenous=exogenous,
        controller=parse_controller(controller, "controller", plant.model),
        observer=observer_config,
        nominal=PlantConfig.parse({"model": plant.model, **nominal}, "nominal", base=plant),
        sensor=SensorConfig(delay_s=delay, joint_states=joint_states),
        safety=SafetyConfig(geofence_m=cfg.number(safety.get("geofence_m", GEOFENCE_M),
                                                  "safety.geofence_m", low=0.0, low_open=True,
                                                  unit="m"),
                            max_saturation=cfg.number(safety.get("max_saturation", 0.5),
                                                      "safety.max_saturation", low=0.0,
                                                      high=1.0),
                            floor_m=None if safety.get("floor_m") is None else cfg.number(
                                safety["floor_m"], "safety.floor_m", unit="m")),
        raw=raw)


def _initial_state(value: Any) -> np.ndarray:
    v = cfg.mapping(value, "initial_state", ("position", "attitude", "velocity", "attitude_rate"))
    zeros = [0.0, 0.0, 0.0]
    att = cfg.vector(v.get("attitude", zeros), "initial_state.attitude", 3, unit="rad")
    if abs(att[1]) >= 0.5 * math.pi - 1e-3:
        raise ConfigError("initial_state.attitude[1]", "pitch must be inside (-pi/2, pi/2): "
                          "the ZYX Euler angles are singular at +-90 deg")
    return np.concatenate([
        cfg.vector(v.get("position", zeros), "initial_state.position", 3, unit="m"), att,
        cfg.vector(v.get("velocity", zeros), "initial_state.velocity", 3, unit="m/s"),
        cfg.vector(v.get("attitude_rate", zeros), "initial_state.attitude_rate", 3, unit="rad/s")])


def _reference(value: Any, duration: float) -> Reference:
    v = cfg.mapping(value, "reference",
                    ("position", "yaw", "waypoints", "interpolation", "oscillation"))
    interpolation = cfg.choice(v.get("interpolation", "step"), "reference.interpolation",
                               ("step", "linear"))
    if "waypoints" in v:
        if "position" in v or "yaw" in v:
            raise ConfigError("reference", "give either position/yaw or waypoints, not both")
        items = cfg.sequence(v["waypoints"], "reference.waypoints")
        if not items:
            raise ConfigError("reference.waypoints", "must hold at least one waypoint")
        times, positions, yaws = [], [], []
        for i, item in enumerate(items):
            path = cfg.join("reference.waypoints", i)
            w = cfg.mapping(item, path, ("t", "position", "yaw"), required=("t", "position"))
            t = cfg.number(w["t"], cfg.join(path, "t"), low=0.0, high=duration, unit="s")
            if i == 0 and t != 0.0:
                raise ConfigError(cfg.join(path, "t"), "the first waypoint must be at t = 0")
            if times and t <= times[-1]:
                raise ConfigError(cfg.join(path, "t"),
                                  f"must be after the previous waypoint ({times[-1]:g} s)")
            times.append(t)
            positions.append(cfg.vector(w["position"], cfg.join(path, "position"), 3, unit="m"))
            yaws.append(cfg.number(w.get("yaw", yaws[-1] if yaws else 0.0), cfg.join(path, "yaw"),
                                   unit="rad"))
    else:
        if "position" not in v:
            raise ConfigError("reference.position", "is required (or give reference.waypoints)")
        times = [0.0]
        positions = [cfg.vector(v["position"], "reference.position", 3, unit="m")]
        yaws = [cfg.number(v.get("yaw", 0.0), "reference.yaw", unit="rad")]
    osc = cfg.mapping(v.get("oscillation"), "reference.oscillation", ("amplitude", "frequency_hz"))
    amplitude = cfg.vector(osc.get("amplitude", [0.0] * 4), "reference.oscillation.amplitude", 4)
    frequency = cfg.vector(osc.get("frequency_hz", [0.0] * 4), "reference.oscillation.frequency_hz",
                           4, low=0.0, unit="Hz")
    return Reference(np.array(times), np.array(positions), np.array(yaws), interpolation,
                     amplitude, frequency)


def _choice_section(value: Any, path: str, options: Sequence[str], default: str) -> dict[str, Any]:
    if value is None:
        value = {"type": default}
    if isinstance(value, str):
        value = {"type": value}
    v = dict(cfg.mapping(value, path))
    v["type"] = cfg.choice(v.get("type", default), cfg.join(path, "type"), options)
    return v
