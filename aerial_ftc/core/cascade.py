"""The pieces every cascade on the quadrotor shares (PID, SMC-FTC, ANFTSM-FTC): thrust and
attitude references from the virtual forces (inverse of eq. 4), Euler-angle to body angular
accelerations, the measurement low-pass and the second-order command filter.

Written once against a backend ``xp`` (:mod:`.backend`), like the plant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import config as cfg
from .backend import Backend, Value, Vector
from .model import Mixer, PlantParams, takes_lifts

#: what the mixer may do with thrust to make room for torque (model.Mixer): keep_thrust never
#: raises the collective thrust above the command (the torques shrink); airmode does
ALLOCATIONS = ("keep_thrust", "airmode")
#: the keys every cascade controller's section takes on top of its own (cascade_options)
CASCADE_KEYS = ("allocation", "reference_filter", "measurement_delay_s")


@dataclass(frozen=True)
class ReferenceFilterConfig:
    """The ``reference_filter`` of a cascade controller (:class:`ReferenceShaper`)."""

    omega_n: float = 3.0        # rad/s
    zeta: float = 1.0
    max_speed: float = 1.0      # m/s, per axis
    max_accel: float = 3.0      # m/s^2, per axis

    @classmethod
    def parse(cls, value: Any, path: str) -> ReferenceFilterConfig | None:
        """``null``/absent: no shaping (the reference as it is); a mapping: the filter, its keys
        defaulting to the class's."""
        if value is None or value is False:
            return None
        v = cfg.mapping({} if value is True else value, path, cls.__dataclass_fields__)
        d = cls()
        return cls(**{k: cfg.number(v.get(k, getattr(d, k)), cfg.join(path, k), low=0.0,
                                    low_open=True, unit=u)
                      for k, u in (("omega_n", "rad/s"), ("zeta", ""), ("max_speed", "m/s"),
                                   ("max_accel", "m/s^2"))})


def attitude_from_force(xp: Backend, u1: Value, u2: Value, u3: Value, psi: Value,
                        tilt_max: float, u3_min: Value) -> tuple[Value, Value, Value, Value]:
    """Thrust magnitude and roll/pitch references from the virtual inputs, inverse of eq. (4).

    Eq. (4): u1 = u0 (c_phi s_theta c_psi + s_phi s_psi), u2 = u0 (c_phi s_theta s_psi -
    s_phi c_psi), u3 = u0 c_phi c_theta, so s_phi = (u1 s_psi - u2 c_psi)/u0 and
    tan(theta) = (u1 c_psi + u2 s_psi)/u3. u3 is kept >= ``u3_min`` and the horizontal part
    is scaled down so the tilt stays within ``tilt_max`` (rad). Returns
    ``(u0, phi_d, theta_d, limited)``.
    """
    u3 = xp.maximum(u3, u3_min)
    horizontal = xp.sqrt(u1 * u1 + u2 * u2)
    h_max = u3 * math.tan(tilt_max)
    scale = xp.minimum(1.0, h_max / xp.maximum(horizontal, 1e-12))
    u1, u2 = scale * u1, scale * u2
    u0 = xp.sqrt(u1 * u1 + u2 * u2 + u3 * u3)
    spsi, cpsi = xp.sin(psi), xp.cos(psi)
    phi_d = xp.arcsin(xp.clip((u1 * spsi - u2 * cpsi) / u0, -1.0, 1.0))
    theta_d = xp.arctan2(u1 * cpsi + u2 * spsi, u3)
    return u0, phi_d, theta_d, scale < 1.0


def body_acceleration(xp: Backend, phi: Value, theta: Value, dphi: Value, dtheta: Value,
                      dpsi: Value, ddphi: Value, ddtheta: Value,
                      ddpsi: Value) -> tuple[Value, Value, Value]:
    """Body angular acceleration that gives the Euler-angle accelerations (dd*), exact.

    Derivative of w = W(eta) eta': w' = W eta'' + W' eta'. The controllers work on the Euler
    channels of eq. (5); the rotors act on the body axes, hence this conversion.
    """
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    sth, cth = xp.sin(theta), xp.cos(theta)
    return (ddphi - sth * ddpsi - cth * dtheta * dpsi,
            cphi * ddtheta + sphi * cth * ddpsi
            + dphi * (cphi * cth * dpsi - sphi * dtheta) - sphi * sth * dtheta * dpsi,
            -sphi * ddtheta + cphi * cth * ddpsi
            - dphi * (cphi * dtheta + sphi * cth * dpsi) - cphi * sth * dtheta * dpsi)


class LowPass:
    """First-order low-pass filter of the measured state (cut-off ``hz``; 0 = off), the
    measurement filter every flight controller runs in front of its loops. Starts at the
    first sample."""

    def __init__(self, xp: Backend, hz: float, dt: float) -> None:
        self.xp = xp
        self.alpha = 1.0 if hz <= 0.0 else 1.0 - math.exp(-2.0 * math.pi * hz * dt)
        self.value = None

    def reset(self) -> None:
        self.value = None

    def __call__(self, y: Vector) -> Vector:
        if self.value is None or self.alpha == 1.0:
            self.value = y
        else:
            self.value = self.xp.axpy(self.value, self.alpha, self.xp.axpy(y, -1.0, self.value))
        return self.value


class SecondOrderFilter:
    """Critically damped (by default) command filter: c'' = wn^2 (r - c) - 2 zeta wn c'.
    Gives the reference, its rate and acceleration; starts at rest on the first input."""

    def __init__(self, omega_n: float, zeta: float, dt: float) -> None:
        self.wn2, self.damp, self.dt = omega_n ** 2, 2.0 * zeta * omega_n, dt
        self.c = None

    def reset(self) -> None:
        self.c = None

    def start(self, c: Sequence[Value], dc: Sequence[Value]) -> None:
        """Start at ``c``, moving at ``dc`` (where the vehicle is), not at the first input."""
        self.c, self.dc = list(c), list(dc)

    def __call__(self, r: Sequence[Value]) -> tuple[list[Value], list[Value], list[Value]]:
        if self.c is None:
            self.c, self.dc = list(r), [0.0 * ri for ri in r]
        dd = [self.wn2 * (ri - ci) - self.damp * di for ri, ci, di in zip(r, self.c, self.dc)]
        # semi-implicit Euler: rate first, then position (stable for wn dt < 2)
        self.dc = [di + self.dt * a for di, a in zip(self.dc, dd)]
        self.c = [ci + self.dt * di for ci, di in zip(self.c, self.dc)]
        return self.c, self.dc, dd


class ReferenceShaper:
    """A smooth, feasible path to the reference, as PX4's and ArduPilot's position controllers
    never hand a step to the position loop: per axis x y z, a second-order filter with
    velocity and acceleration limits,

        a = clip(a_r + wn^2 (r - p) + 2 zeta wn (v_r - v), +-max_accel),  v' = a,  |v| <= max_speed,

    which follows a reference moving at a feasible speed and acceleration without lag (v_r is
    its velocity, a_r the step-to-step change of v_r) and turns a step into an
    accelerate-cruise-brake path. It starts where the vehicle is, at its
    velocity (clipped). Yaw passes through. ``__call__(ref, y)`` returns the shaped reference row.
    """

    def __init__(self, xp: Backend, dt: float, omega_n: float, zeta: float, max_speed: float,
                 max_accel: float) -> None:
        self.xp, self.dt = xp, dt
        self.wn2, self.damp = omega_n * omega_n, 2.0 * zeta * omega_n
        self.max_speed, self.max_accel = max_speed, max_accel
        self.p: list[Value] | None = None
        self.v: list[Value] = []
        self.v_ref: list[Value] = []

    def reset(self) -> None:
        self.p = None

    def __call__(self, ref: Vector, y: Vector) -> tuple[Value, ...]:
        xp, dt = self.xp, self.dt
        if self.p is None:
            self.p = [y[0], y[1], y[2]]
            self.v = [xp.clip(y[6 + i], -self.max_speed, self.max_speed) for i in range(3)]
            self.v_ref = [ref[4], ref[5], ref[6]]
        a_ref = [(ref[4 + i] - vr) / dt for i, vr in enumerate(self.v_ref)]
        self.v_ref = [ref[4], ref[5], ref[6]]
        a = [xp.clip(ar + self.wn2 * (ref[i] - p) + self.damp * (ref[4 + i] - v),
                     -self.max_accel, self.max_accel)
             for i, (p, v, ar) in enumerate(zip(self.p, self.v, a_ref))]
        # semi-implicit Euler, as the command filter: velocity first, then position
        self.v = [xp.clip(v + dt * ai, -self.max_speed, self.max_speed) for v, ai in zip(self.v, a)]
        self.p = [p + dt * v for p, v in zip(self.p, self.v)]
        return (self.p[0], self.p[1], self.p[2], ref[3], self.v[0], self.v[1], self.v[2], ref[7])


def shaper_of(configs: Sequence[Any], xp: Backend, dt: float) -> ReferenceShaper | None:
    """The reference shaper of a cascade's configurations (one for a batch), or None."""
    first = configs[0].reference_filter
    if any(c.reference_filter != first for c in configs):
        raise cfg.ConfigError("controller.reference_filter",
                              "must be the same for every run of a batch")
    if first is None:
        return None
    return ReferenceShaper(xp, dt, first.omega_n, first.zeta, first.max_speed, first.max_accel)


class AttitudePredictor:
    """The attitude now, from a measurement ``steps`` control steps old (a mocap's latency, the
    scenario's ``sensor.delay_s``): the measured Euler angles and rates moved on over those
    steps by the Euler accelerations the controller asked for in them, each through the
    nominal motor lag (a first-order lag of time constant ``motor_tau``; none where it is 0).
    Without it, 10 ms of latency on top of 40 ms of motor lag is past the attitude loop's
    phase margin: the loop limit-cycles at about 5 Hz and, with the adaptive gain of eq. (26)
    growing on it, saturates the rotors (docs/method.md, "Measurement delay"). Position is not
    predicted: its loop is some ten times slower than the delay."""

    def __init__(self, steps: int, dt: float, motor_tau: Value) -> None:
        self.steps, self.dt = steps, dt
        tau = np.asarray(motor_tau, dtype=float)
        follow = np.where(tau > 0.0, -np.expm1(-dt / np.maximum(tau, 1e-12)), 1.0)
        #: per step, the share of the gap to the commanded acceleration the lag closes
        self.follow = float(follow) if follow.ndim == 0 else follow
        self.reset()

    def reset(self) -> None:
        #: the accelerations that acted over the last ``steps`` steps, oldest first
        self.history: list[tuple[Value, Value, Value]] = []
        self.acting: tuple[Value, ...] | None = None

    def __call__(self, angles: tuple[Value, Value, Value], rates: tuple[Value, Value, Value]
                 ) -> tuple[tuple[Value, ...], tuple[Value, ...]]:
        """(angles, rates) moved on from the measurement's time to now."""
        dt = self.dt
        for acc in self.history:
            angles = tuple(a + dt * r for a, r in zip(angles, rates))
            rates = tuple(r + dt * c for r, c in zip(rates, acc))
        return angles, rates

    def asked(self, accelerations: tuple[Value, Value, Value]) -> None:
        """This step's Euler accelerations (roll, pitch, yaw; rad/s^2), as the controller asks
        them of the vehicle."""
        if self.acting is None:
            self.acting = tuple(accelerations)
        else:
            f = self.follow
            self.acting = tuple(a + f * (c - a) for a, c in zip(self.acting, accelerations))
        self.history.append(self.acting)
        del self.history[:-self.steps]


def predictor_of(configs: Sequence[Any], params: PlantParams, dt: float
                 ) -> AttitudePredictor | None:
    """The attitude predictor of a cascade's configurations (one delay for a batch), or None
    where the measurement is not older than a step's rounding."""
    delays = {c.measurement_delay_s or 0.0 for c in configs}
    if len(delays) > 1:
        raise cfg.ConfigError("controller.measurement_delay_s",
                              "must be the same for every run of a batch")
    steps = int(round(delays.pop() / dt))
    return AttitudePredictor(steps, dt, params.motor_tau) if steps > 0 else None


def cascade_options(v: Any, path: str, plant_model: str) -> dict[str, Any]:
    """The options every cascade controller (PID, SMC-FTC, ANFTSM-FTC) reads the same way:
    ``allocation`` (default keep_thrust), ``reference_filter`` (default on for a plant of
    rotor lifts, off on a plant of virtual inputs, where eq. 23 applies as written) and
    ``measurement_delay_s`` (s, the measurement's age the attitude is predicted over,
    :class:`AttitudePredictor`; absent: the scenario's ``sensor.delay_s``; 0: none)."""
    default_filter = {} if takes_lifts(plant_model) else None
    delay = v.get("measurement_delay_s")
    return {"allocation": cfg.choice(v.get("allocation", ALLOCATIONS[0]),
                                     cfg.join(path, "allocation"), ALLOCATIONS),
            "reference_filter": ReferenceFilterConfig.parse(
                v.get("reference_filter", default_filter), cfg.join(path, "reference_filter")),
            "measurement_delay_s": None if delay is None else cfg.number(
                delay, cfg.join(path, "measurement_delay_s"), low=0.0, high=0.5, unit="s")}


def mixer_of(configs: Sequence[Any], params: PlantParams, xp: Backend, lifts: bool
             ) -> Mixer | None:
    """The mixer of a cascade's configurations (one allocation for a batch), None on a plant of
    virtual inputs."""
    allocation = configs[0].allocation
    if any(c.allocation != allocation for c in configs):
        raise cfg.ConfigError("controller.allocation", "must be the same for every run of a batch")
    return Mixer(params, xp, keep_thrust=allocation == "keep_thrust") if lifts else None
