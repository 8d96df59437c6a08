"""The cascaded PID baseline: position PID -> attitude P -> Euler-rate PI -> mixer
(docs/baselines.md says how it was tuned)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from . import config as cfg
from .backend import Backend, Component, Value, Vector, per_axis
from .cascade import (
    CASCADE_KEYS,
    LowPass,
    ReferenceFilterConfig,
    attitude_from_force,
    body_acceleration,
    cascade_options,
    mixer_of,
    predictor_of,
    shaper_of,
)
from .model import PlantParams
from .rotations import wrap_angle

Axes = tuple[float, float, float]

# Defaults tuned for the Table 1 vehicle (docs/baselines.md says how).
PID_DEFAULTS = {
    "position": {"kp": [6.0, 6.0, 9.0], "ki": [1.0, 1.0, 6.0], "kd": [4.5, 4.5, 6.0],
                 "i_limit": [2.0, 2.0, 3.0], "i_zone": [0.05, 0.05, 0.3]},
    "attitude": {"kp": [14.0, 14.0, 8.0]},
    "rate": {"kp": [45.0, 45.0, 25.0], "ki": [30.0, 30.0, 10.0], "i_limit": [30.0, 30.0, 10.0]},
    "tilt_max_deg": 35.0,
    "rate_max": [6.0, 6.0, 3.0],
    "filter_hz": 40.0,
}
#: the position integral without the reference filter (the decoupled plant's default): a wide
#: zone would wind up over the unfiltered step (docs/baselines.md, steps 2 and 6)
UNFILTERED_POSITION = {"ki": [1.0, 1.0, 2.0], "i_zone": [0.05, 0.05, 0.05]}
_UNITS = {("position", "kp"): "1/s^2", ("position", "ki"): "1/s^3",
          ("position", "kd"): "1/s", ("position", "i_limit"): "m/s^2", ("position", "i_zone"): "m",
          ("attitude", "kp"): "1/s", ("rate", "kp"): "1/s", ("rate", "ki"): "1/s^2",
          ("rate", "i_limit"): "rad/s^2"}


@dataclass(frozen=True)
class PidPositionGains:
    """Position PID, per axis x y z: a_cmd = kp e + kd e' + ki integral(e)."""

    kp: Axes        # 1/s^2
    ki: Axes        # 1/s^3
    kd: Axes        # 1/s
    i_limit: Axes   # m/s^2, the integral's clamp
    i_zone: Axes    # m, the integral runs only while |e| < i_zone


@dataclass(frozen=True)
class PidAttitudeGains:
    """Attitude P, per axis roll pitch yaw: Euler-rate command = kp (eta_d - eta)."""

    kp: Axes        # 1/s


@dataclass(frozen=True)
class PidRateGains:
    """Euler-rate PI, per axis roll pitch yaw."""

    kp: Axes        # 1/s
    ki: Axes        # 1/s^2
    i_limit: Axes   # rad/s^2


@dataclass(frozen=True)
class PidConfig:
    """The ``controller`` section of ``type: pid``, validated (defaults: :data:`PID_DEFAULTS`)."""

    type: ClassVar[str] = "pid"
    position: PidPositionGains
    attitude: PidAttitudeGains
    rate: PidRateGains
    tilt_max_deg: float     # deg, limit of the roll/pitch references
    rate_max: Axes          # rad/s, limit of the Euler-rate command
    filter_hz: float        # Hz, measurement low-pass (0: off)
    allocation: str         # keep_thrust (default) or airmode, see model.Mixer
    reference_filter: ReferenceFilterConfig | None   # a feasible path to the reference, or none
    measurement_delay_s: float | None = None    # s, predicted over (None: sensor.delay_s)

    @classmethod
    def parse(cls, value: Any, path: str = "controller", plant_model: str = "quadrotor"
              ) -> PidConfig:
        """Validate a ``type: pid`` section; a :class:`ConfigError` names the field. The
        reference filter is on by default for a plant of rotor lifts (:func:`.cascade_options`)."""
        v = cfg.mapping(value, path, ("type", *PID_DEFAULTS, *CASCADE_KEYS))
        options = cascade_options(v, path, plant_model)
        loops = {}
        for loop in ("position", "attitude", "rate"):
            lp = cfg.join(path, loop)
            given = cfg.mapping(v.get(loop), lp, PID_DEFAULTS[loop])
            defaults = PID_DEFAULTS[loop]
            if loop == "position" and options["reference_filter"] is None:
                defaults = {**defaults, **UNFILTERED_POSITION}
            loops[loop] = {k: cfg.axes(given.get(k, d), cfg.join(lp, k), low=0.0,
                                       unit=_UNITS[loop, k])
                           for k, d in defaults.items()}
            if not all(loops[loop]["kp"]):
                raise cfg.ConfigError(cfg.join(lp, "kp"), "must be > 0 on every axis (a zero "
                                      "proportional gain leaves that axis uncontrolled)")
        tilt = cfg.number(v.get("tilt_max_deg", PID_DEFAULTS["tilt_max_deg"]),
                          cfg.join(path, "tilt_max_deg"), low=1.0, high=80.0, unit="deg")
        rate_max = cfg.axes(v.get("rate_max", PID_DEFAULTS["rate_max"]), cfg.join(path, "rate_max"),
                            low=0.0, unit="rad/s")
        if not all(r > 0 for r in rate_max):
            raise cfg.ConfigError(cfg.join(path, "rate_max"), "must be > 0 on every axis")
        return cls(position=PidPositionGains(**loops["position"]),
                   attitude=PidAttitudeGains(**loops["attitude"]),
                   rate=PidRateGains(**loops["rate"]),
                   tilt_max_deg=tilt, rate_max=rate_max,
                   filter_hz=cfg.number(v.get("filter_hz", PID_DEFAULTS["filter_hz"]),
                                        cfg.join(path, "filter_hz"), low=0.0, unit="Hz"),
                   **options)


class CascadedPID(Component):
    """Cascaded PID baseline: position PID -> attitude P -> Euler-rate PI -> mixer, behind a
    first-order measurement filter (``filter_hz``).

    Position: a_cmd = kp e + kd e' + ki integral(e) (e = reference - measured), the integral
    clamped to ``i_limit``, run only while |e| < ``i_zone`` and frozen while the output is
    limited (anti-windup).
    On a plant of rotor lifts the force m (a_cmd + g e3) becomes thrust and roll/pitch
    references (inverse of eq. 4, tilt limit); on the decoupled plant it is u1..u3 directly and
    the attitude references are zero. Attitude: Euler-rate command = kp (eta_d - eta), limited
    to ``rate_max``. Rate: Euler acceleration = kp (rate error) + ki integral, converted to body
    angular acceleration exactly and mixed with desaturation (rotor lifts), or used as u4..u6.

    ``CascadedPID(config, params, dt, lifts=True)`` for one run, ``CascadedPID.batch(configs,
    params, dt, lifts=True)`` for a batch; ``lifts``: the plant takes rotor lifts.
    """

    def _build(self, configs: list[PidConfig], params: PlantParams, dt: float, xp: Backend, *,
               lifts: bool = True) -> None:
        self.xp, self.dt, self.params = xp, dt, params
        self.quadrotor = lifts
        self.mixer = mixer_of(configs, params, xp, lifts)
        first = configs[0]
        for name, same in (("tilt_max_deg",
                            all(c.tilt_max_deg == first.tilt_max_deg for c in configs)),
                           ("filter_hz", all(c.filter_hz == first.filter_hz for c in configs))):
            if not same:
                raise cfg.ConfigError(cfg.join("controller", name),
                                      "must be the same for every run of a batch")
        self._set_gains(configs)
        self.tilt_max = math.radians(first.tilt_max_deg)
        self.filter = LowPass(xp, first.filter_hz, dt)
        self.shaper = shaper_of(configs, xp, dt)
        self.predictor = predictor_of(configs, params, dt)
        self.reset()

    def retune(self, config: PidConfig) -> None:
        """Take new gains (a validated section) and keep the integrators and filters."""
        self._set_gains([config])

    def _set_gains(self, configs: list[PidConfig]) -> None:
        xp = self.xp
        self.kp = per_axis(xp, [c.position.kp for c in configs])
        self.ki = per_axis(xp, [c.position.ki for c in configs])
        self.kd = per_axis(xp, [c.position.kd for c in configs])
        self.i_limit = per_axis(xp, [c.position.i_limit for c in configs])
        self.i_zone = per_axis(xp, [c.position.i_zone for c in configs])
        self.k_att = per_axis(xp, [c.attitude.kp for c in configs])
        self.k_rate = per_axis(xp, [c.rate.kp for c in configs])
        self.ki_rate = per_axis(xp, [c.rate.ki for c in configs])
        self.i_rate_limit = per_axis(xp, [c.rate.i_limit for c in configs])
        self.rate_max = per_axis(xp, [c.rate_max for c in configs])

    def restart(self) -> None:
        """Take the vehicle on again where it is (after a failsafe): the measurement filter and
        the reference path start again at the next state; the integrators are kept."""
        self.filter.reset()
        if self.shaper is not None:
            self.shaper.reset()
        if self.predictor is not None:
            self.predictor.reset()

    def reset(self) -> None:
        self.restart()
        zero = 0.0 * self.params.mass
        self.i_pos = [zero, zero, zero]
        self.i_rate = [zero, zero, zero]
        self.limited = zero > 0.0
        self.u = (zero,) * 6
        self.thrust = zero
        self.desaturated = self.limited

    def update(self, t: float, y: Vector, ref: Vector, rho_hat: Vector | None = None
               ) -> tuple[Value, ...]:
        """The plant's command answering the measured state ``y`` (paper convention, 12) and the
        reference row ``ref`` (x_d y_d z_d psi_d and their rates); ``rho_hat`` is not used (the
        PID does not compensate faults). On a plant of rotor lifts the force becomes thrust and
        attitude references by the inverse of eq. (4), and the lifts come from the inverse of
        eq. (1), with desaturation."""
        if self.shaper is not None:
            ref = self.shaper(ref, y)
        xp, dt, p = self.xp, self.dt, self.params
        x, yy, z, phi, theta, psi, vx, vy, vz, dphi, dtheta, dpsi = self.filter(y)
        if self.predictor is not None:      # the attitude now, from a measurement that is late
            (phi, theta, psi), (dphi, dtheta, dpsi) = self.predictor((phi, theta, psi),
                                                                     (dphi, dtheta, dpsi))
        xd, yd, zd, psid, vxd, vyd, vzd, dpsid = ref
        # position PID (anti-windup: no integration while the output is limited)
        e = (xd - x, yd - yy, zd - z)
        ev = (vxd - vx, vyd - vy, vzd - vz)
        # integrate only near the target (|e| < i_zone): the integral is for steady offsets
        # (arm weight, faults), not for the transient it would otherwise overshoot after
        run = xp.where(self.limited, 0.0, 1.0)
        self.i_pos = [xp.clip(i + xp.where(xp.abs(ei) < zone, run, 0.0) * ki * ei * dt, -lim, lim)
                      for i, ki, ei, lim, zone in
                      zip(self.i_pos, self.ki, e, self.i_limit, self.i_zone)]
        acc = [kp * ei + kd * evi + i
               for kp, kd, ei, evi, i in zip(self.kp, self.kd, e, ev, self.i_pos)]
        m, g = p.mass, p.gravity
        u1, u2, u3 = m * acc[0], m * acc[1], m * (acc[2] + g)
        if self.quadrotor:
            u0, phi_d, theta_d, tilt_limited = attitude_from_force(
                xp, u1, u2, u3, psid, self.tilt_max, 0.2 * m * g)
        else:
            u0, phi_d, theta_d, tilt_limited = u3, 0.0 * u3, 0.0 * u3, u3 != u3
        # attitude P -> Euler-rate command -> rate PI -> Euler accelerations
        ang_err = (phi_d - phi, theta_d - theta, wrap_angle(psid - psi))
        rate_cmd = [xp.clip(k * a, -rmax, rmax)
                    for k, a, rmax in zip(self.k_att, ang_err, self.rate_max)]
        rate_cmd[2] = rate_cmd[2] + dpsid   # yaw-rate feedforward of a moving yaw reference
        rate_err = [rc - r for rc, r in zip(rate_cmd, (dphi, dtheta, dpsi))]
        self.i_rate = [xp.clip(i + ki * er * dt, -lim, lim)
                       for i, ki, er, lim in
                       zip(self.i_rate, self.ki_rate, rate_err, self.i_rate_limit)]
        dd = [k * er + i for k, er, i in zip(self.k_rate, rate_err, self.i_rate)]
        if self.predictor is not None:
            self.predictor.asked(tuple(dd))
        if self.quadrotor:
            u4, u5, u6 = body_acceleration(xp, phi, theta, dphi, dtheta, dpsi, *dd)
            lifts, self.desaturated = self.mixer.allocate(u0, u4, u5, u6)
            self.limited = self.desaturated | tilt_limited
            self.u, self.thrust = (u1, u2, u3, u4, u5, u6), u0
            return lifts
        u4, u5, u6 = dd
        self.desaturated = self.limited = tilt_limited
        self.u, self.thrust = (u1, u2, u3, u4, u5, u6), u0
        return self.u

