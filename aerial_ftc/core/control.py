"""Controllers: the cascaded PID baseline, and the pieces every cascade shares.

A controller is a small stateful object (parameters in the constructor, ``reset()``,
``update(t, y, ref)``), written once against a backend ``xp`` like the plant: floats for a
single run, ``(N,)`` arrays for a batch. ``y`` is the measured state in the paper's
convention (x y z, roll pitch yaw, world velocity, Euler-angle rates); ``ref`` is
``(x_d, y_d, z_d, psi_d, vx_d, vy_d, vz_d, psi_rate_d)``. ``update`` returns the plant's
command: rotor lifts (L1..L4, N) on the quadrotor plant, the virtual inputs u1..u6 on the
decoupled plant. After each update, ``u`` holds u1..u6 as commanded (N and rad/s^2),
``thrust`` u0 (N) and ``saturated`` whether the mixer had to give something up.
"""

from __future__ import annotations

import math

import numpy as np

from . import config as cfg
from .model import Mixer, PlantParams, wrap_angle

# Defaults tuned for the Table 1 vehicle (docs/baselines.md says how).
PID_DEFAULTS = {
    "position": {"kp": [6.0, 6.0, 9.0], "ki": [1.0, 1.0, 2.0], "kd": [4.5, 4.5, 6.0],
                 "i_limit": [2.0, 2.0, 3.0], "i_zone": [0.05, 0.05, 0.05]},
    "attitude": {"kp": [14.0, 14.0, 8.0]},
    "rate": {"kp": [45.0, 45.0, 25.0], "ki": [30.0, 30.0, 10.0], "i_limit": [30.0, 30.0, 10.0]},
    "tilt_max_deg": 35.0,
    "rate_max": [6.0, 6.0, 3.0],
    "filter_hz": 40.0,
}
_PID_UNITS = {("position", "kp"): "1/s^2", ("position", "ki"): "1/s^3",
              ("position", "kd"): "1/s", ("position", "i_limit"): "m/s^2", ("position", "i_zone"): "m",
              ("attitude", "kp"): "1/s", ("rate", "kp"): "1/s", ("rate", "ki"): "1/s^2",
              ("rate", "i_limit"): "rad/s^2"}


def parse_controller(value: dict, path: str, plant_model: str) -> dict:
    """Validate a ``controller`` section and fill in defaults; returns a plain mapping."""
    kind = value["type"]
    if kind == "pid":
        return _parse_pid(value, path)
    from .smc import parse_sliding_mode
    return parse_sliding_mode(value, path, plant_model)


def _gain3(value, path: str, unit: str) -> list[float]:
    """A gain per axis: a list of 3, or one number for all three (>= 0)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * 3
    return cfg.vector(value, path, 3, low=0.0, unit=unit).tolist()


def _parse_pid(value: dict, path: str) -> dict:
    v = cfg.mapping(value, path, ("type", *PID_DEFAULTS))
    out = {"type": "pid"}
    for loop in ("position", "attitude", "rate"):
        lp = cfg.join(path, loop)
        given = cfg.mapping(v.get(loop), lp, PID_DEFAULTS[loop])
        out[loop] = {k: _gain3(given.get(k, d), cfg.join(lp, k), _PID_UNITS[loop, k])
                     for k, d in PID_DEFAULTS[loop].items()}
        if not all(out[loop]["kp"]):
            raise cfg.ConfigError(cfg.join(lp, "kp"), "must be > 0 on every axis (a zero "
                                  "proportional gain leaves that axis uncontrolled)")
    out["tilt_max_deg"] = cfg.number(v.get("tilt_max_deg", PID_DEFAULTS["tilt_max_deg"]),
                                     cfg.join(path, "tilt_max_deg"), low=1.0, high=80.0, unit="deg")
    rate_max = _gain3(v.get("rate_max", PID_DEFAULTS["rate_max"]), cfg.join(path, "rate_max"), "rad/s")
    if not all(r > 0 for r in rate_max):
        raise cfg.ConfigError(cfg.join(path, "rate_max"), "must be > 0 on every axis")
    out["rate_max"] = rate_max
    out["filter_hz"] = cfg.number(v.get("filter_hz", PID_DEFAULTS["filter_hz"]),
                                  cfg.join(path, "filter_hz"), low=0.0, unit="Hz")
    return out


# --- shared cascade pieces ------------------------------------------------------------------

def attitude_from_force(xp, u1, u2, u3, psi, tilt_max: float, u3_min):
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


def body_acceleration(xp, phi, theta, dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi):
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

    def __init__(self, xp, hz: float, dt: float):
        self.xp = xp
        self.alpha = 1.0 if hz <= 0.0 else 1.0 - math.exp(-2.0 * math.pi * hz * dt)
        self.value = None

    def reset(self):
        self.value = None

    def __call__(self, y):
        if self.value is None or self.alpha == 1.0:
            self.value = y
        else:
            self.value = self.xp.axpy(self.value, self.alpha, self.xp.axpy(y, -1.0, self.value))
        return self.value


def stack_gains(xp, runs: list[dict], *keys) -> tuple:
    """Per-axis gains of every run, batched: per axis a float where every run has the same
    value, else an ``(N,)`` array. (A shared exponent then takes numpy's scalar fast paths,
    e.g. x**0.5 = sqrt(x), exactly as a single run does, so a batch stays bit-identical.)"""
    def get(r):
        for k in keys:
            r = r[k]
        return r
    values = np.array([get(r) for r in runs], float)          # (N, 3)
    return tuple(float(col[0]) if (col == col[0]).all() else xp.param(col) for col in values.T)


class CascadedPID:
    """Cascaded PID baseline: position PID -> attitude P -> Euler-rate PI -> mixer, behind a
    first-order measurement filter (``filter_hz``).

    Position: a_cmd = kp e + kd e' + ki integral(e) (e = reference - measured), the integral
    clamped to ``i_limit``, run only while |e| < ``i_zone`` and frozen while the output is
    limited (anti-windup).
    On the quadrotor plant the force m (a_cmd + g e3) becomes thrust and roll/pitch references
    (inverse of eq. 4, tilt limit); on the decoupled plant it is u1..u3 directly and the attitude
    references are zero. Attitude: Euler-rate command = kp (eta_d - eta), limited to
    ``rate_max``. Rate: Euler acceleration = kp (rate error) + ki integral, converted to body
    angular acceleration exactly and mixed with desaturation (quadrotor), or used as u4..u6.
    """

    def __init__(self, runs: list[dict], params: PlantParams, dt: float, xp, plant_model: str):
        self.xp, self.dt, self.params = xp, dt, params
        self.quadrotor = plant_model == "quadrotor"
        self.mixer = Mixer(params, xp) if self.quadrotor else None
        self.retune(runs)
        for key in ("tilt_max_deg", "filter_hz"):
            if any(r[key] != runs[0][key] for r in runs):
                raise cfg.ConfigError(cfg.join("controller", key), "must be the same for every run of a batch")
        self.tilt_max = math.radians(runs[0]["tilt_max_deg"])
        self.filter = LowPass(xp, runs[0]["filter_hz"], dt)
        self.reset()

    def retune(self, runs: list[dict]):
        """Take new gains (validated sections) and keep the integrators and filters."""
        xp = self.xp
        self.kp = stack_gains(xp, runs, "position", "kp")
        self.ki = stack_gains(xp, runs, "position", "ki")
        self.kd = stack_gains(xp, runs, "position", "kd")
        self.i_limit = stack_gains(xp, runs, "position", "i_limit")
        self.i_zone = stack_gains(xp, runs, "position", "i_zone")
        self.k_att = stack_gains(xp, runs, "attitude", "kp")
        self.k_rate = stack_gains(xp, runs, "rate", "kp")
        self.ki_rate = stack_gains(xp, runs, "rate", "ki")
        self.i_rate_limit = stack_gains(xp, runs, "rate", "i_limit")
        self.rate_max = stack_gains(xp, runs, "rate_max")

    def reset(self):
        self.filter.reset()
        zero = 0.0 * self.params.mass
        self.i_pos = [zero, zero, zero]
        self.i_rate = [zero, zero, zero]
        self.limited = zero > 0.0
        self.u = (zero,) * 6
        self.thrust = zero
        self.saturated = self.limited

    def applied(self, command):
        """Angular accelerations (u4, u5, u6) the command asks of the plant, as eq. (1) gives
        them from the lifts (what an observer may know of the input)."""
        if self.quadrotor:
            return self.mixer.inputs(command)[1:]
        return tuple(command[3:])

    def update(self, t, y, ref, rho_hat=None):
        xp, dt, p = self.xp, self.dt, self.params
        x, yy, z, phi, theta, psi, vx, vy, vz, dphi, dtheta, dpsi = self.filter(y)
        xd, yd, zd, psid, vxd, vyd, vzd, dpsid = ref
        # position PID (anti-windup: no integration while the output is limited)
        e = (xd - x, yd - yy, zd - z)
        ev = (vxd - vx, vyd - vy, vzd - vz)
        # integrate only near the target (|e| < i_zone): the integral is for steady offsets
        # (arm weight, faults), not for the transient it would otherwise overshoot after
        run = xp.where(self.limited, 0.0, 1.0)
        self.i_pos = [xp.clip(i + xp.where(xp.abs(ei) < zone, run, 0.0) * ki * ei * dt, -lim, lim)
                      for i, ki, ei, lim, zone in zip(self.i_pos, self.ki, e, self.i_limit, self.i_zone)]
        acc = [kp * ei + kd * evi + i for kp, kd, ei, evi, i in zip(self.kp, self.kd, e, ev, self.i_pos)]
        m, g = p.mass, p.gravity
        u1, u2, u3 = m * acc[0], m * acc[1], m * (acc[2] + g)
        if self.quadrotor:
            u0, phi_d, theta_d, tilt_limited = attitude_from_force(
                xp, u1, u2, u3, psid, self.tilt_max, 0.2 * m * g)
        else:
            u0, phi_d, theta_d, tilt_limited = u3, 0.0 * u3, 0.0 * u3, u3 != u3
        # attitude P -> Euler-rate command -> rate PI -> Euler accelerations
        ang_err = (phi_d - phi, theta_d - theta, wrap_angle(psid - psi))
        rate_cmd = [xp.clip(k * a, -rmax, rmax) for k, a, rmax in zip(self.k_att, ang_err, self.rate_max)]
        rate_cmd[2] = rate_cmd[2] + dpsid   # yaw-rate feedforward of a moving yaw reference
        rate_err = [rc - r for rc, r in zip(rate_cmd, (dphi, dtheta, dpsi))]
        self.i_rate = [xp.clip(i + ki * er * dt, -lim, lim)
                       for i, ki, er, lim in zip(self.i_rate, self.ki_rate, rate_err, self.i_rate_limit)]
        dd = [k * er + i for k, er, i in zip(self.k_rate, rate_err, self.i_rate)]
        if self.quadrotor:
            u4, u5, u6 = body_acceleration(xp, phi, theta, dphi, dtheta, dpsi, *dd)
            lifts, self.saturated = self.mixer.allocate(u0, u4, u5, u6)
            self.limited = self.saturated | tilt_limited
            self.u, self.thrust = (u1, u2, u3, u4, u5, u6), u0
            return lifts
        u4, u5, u6 = dd
        self.saturated = self.limited = tilt_limited
        self.u, self.thrust = (u1, u2, u3, u4, u5, u6), u0
        return self.u


def make_controller(runs: list[dict], params: PlantParams, dt: float, xp, plant_model: str):
    """The controller of a batch of runs (all of the same type), from their sections."""
    from .smc import SlidingModeController
    kinds = {r["type"] for r in runs}
    if len(kinds) != 1:
        raise cfg.ConfigError("controller.type", f"a batch must use one controller type, got {sorted(kinds)}")
    cls = CascadedPID if kinds.pop() == "pid" else SlidingModeController
    return cls(runs, params, dt, xp, plant_model)
