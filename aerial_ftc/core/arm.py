"""The manipulator arm's motion as a disturbance of the flight (the arm of Section 5.2).

Derivation and parameters in ``docs/profiles.md``. Conventions: body frame FLU, channels
x, y, z (m/s^2), roll, pitch, yaw (rad/s^2): the tau_1..tau_6 of eq. (5).
"""

from __future__ import annotations

import copy
import inspect
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import config as cfg
from .backend import ARRAY, Backend, Value


class SwingingLink:
    """Disturbance of a uniform link swinging under the body (the arm motion of Section 5.2).

    The link (mass ``m_a``, length ``L``) hangs from a joint ``h`` below the vehicle's centre
    of mass and swings in the vertical plane of azimuth β from body x, with joint angle

        q(t) = A·sin²(π·f·(t − start)) on [start, stop], 0 elsewhere,

    a whole number of swings, so q and q̇ are continuous. Its centre of mass, in the body frame,
    is r_c = [r·sin q·cos β, r·sin q·sin β, −h − r·cos q] with r = L/2. With the body taken as
    the world (small-angle: attitude and body rates neglected), the link pushes on the body with
    F = −m_a·r̈_c + m_a·g_vec, g_vec = (0, 0, −g), and torques it about its centre of mass with
    τ = r_c × F − I_c·q̈·â, I_c = m_a·L²/12, â = (sin β, −cos β, 0) (the link turns about â with
    rate q̇). The vehicle's mass already carries the arm's static weight, so the disturbance is

        linear  = −m_a·r̈_c / m      (m/s²)
        angular = τ / diag(I)      (rad/s²)

    the τ1…τ3 and τ4…τ6 of eq. (5). Derivation in ``docs/profiles.md``.

    Parameters
    ----------
    vehicle_mass : float
        m (kg), including the arm.
    inertia : array_like, shape (3,)
        Ix, Iy, Iz of the vehicle (kg·m²).
    gravity : float
        g (m/s²).
    mass : float
        m_a, the link's mass (kg).
    link_length : float
        L (m).
    joint_offset : float
        h, distance of the joint below the centre of mass (m).
    azimuth_deg : float
        β, direction of the swing plane from body x towards body y (deg).
    amplitude_deg : float
        A, peak joint angle (deg).
    frequency_hz : float
        f (Hz); one swing (out and back) lasts 1/f.
    start, stop : float
        Motion window (s); f·(stop − start) is a whole number.
    """

    def __init__(self, vehicle_mass: float, inertia: Sequence[float], gravity: float, *,
                 mass: float = 0.08, link_length: float = 0.16, joint_offset: float = 0.08,
                 azimuth_deg: float = 45.0, amplitude_deg: float = 30.0,
                 frequency_hz: float = 1.0, start: float = 17.0, stop: float = 21.0) -> None:
        self.vehicle_mass = vehicle_mass
        self.inertia = np.asarray(inertia, dtype=float)
        self.gravity = gravity
        self.mass, self.link_length, self.joint_offset = mass, link_length, joint_offset
        self.amplitude = math.radians(amplitude_deg)
        self.frequency_hz, self.start, self.stop = frequency_hz, start, stop
        beta = math.radians(azimuth_deg)
        self._cos_b, self._sin_b = math.cos(beta), math.sin(beta)

    def on(self, vehicle_mass: float, inertia: Sequence[float], gravity: float) -> SwingingLink:
        """The same link and motion on a vehicle of another mass and inertia (the nominal
        model's: what the observer believes the link does to the body)."""
        link = copy.copy(self)
        link.vehicle_mass, link.inertia = vehicle_mass, np.asarray(inertia, dtype=float)
        link.gravity = gravity
        return link

    def _motion(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mask of ``t`` inside [start, stop], and q, q̇, q̈ at those times only."""
        active = (t >= self.start) & (t <= self.stop)
        w = 2 * np.pi * self.frequency_hz
        phase = w * (t[active] - self.start)
        cos, a = np.cos(phase), self.amplitude
        # sin²(wτ/2) = (1 − cos wτ)/2, differentiated twice.
        return active, a * (1 - cos) / 2, a * w * np.sin(phase) / 2, a * w * w * cos / 2

    def angle_rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q (rad), q̇ (rad/s), q̈ (rad/s²) at ``t`` (s), each of shape (T,)."""
        active, *motion = self._motion(t)
        out = np.zeros((3, len(t)))
        out[:, active] = motion
        return out[0], out[1], out[2]

    def angle(self, t: np.ndarray) -> np.ndarray:
        """Joint angle q (rad) at ``t`` (s), shape (T,)."""
        active, q, _, _ = self._motion(t)
        out = np.zeros(len(t))
        out[active] = q
        return out

    def _kinematics(self, q: np.ndarray, q_dot: np.ndarray, q_ddot: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, c = np.sin(q), np.cos(q)
        r, h = self.link_length / 2, self.joint_offset
        radial = np.stack([s * self._cos_b, s * self._sin_b, -c], axis=1)  # joint -> centre
        tangent = np.stack([c * self._cos_b, c * self._sin_b, s], axis=1)  # d(radial)/dq
        r_c = r * radial
        r_c[:, 2] -= h
        v_c = r * q_dot[:, None] * tangent
        a_c = r * (q_ddot[:, None] * tangent - (q_dot * q_dot)[:, None] * radial)
        return r_c, v_c, a_c

    def kinematics(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Link centre of mass r_c (m), ṙ_c (m/s), r̈_c (m/s²) in the body frame, each (T, 3)."""
        return self._kinematics(*self.angle_rates(t))

    @property
    def axis(self) -> np.ndarray:
        """Joint axis â (body frame), shape (3,): the link's angular velocity is q̇·â."""
        return np.array([self._sin_b, -self._cos_b, 0.0])

    @property
    def link_inertia(self) -> float:
        """I_c = m_a·L²/12 (kg·m²), about the link's centre of mass, normal to its plane."""
        return self.mass * self.link_length ** 2 / 12

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Disturbance accelerations at ``t`` (s), shape (T, 6).

        Columns x, y, z (m/s²) and roll, pitch, yaw (rad/s²): τ1…τ6 of eq. (5).
        """
        active, q, q_dot, q_ddot = self._motion(t)
        out = np.zeros((len(t), 6))
        out[active] = np.stack(ArmModel([self], ARRAY).disturbance(ARRAY, q, q_dot, q_ddot),
                               axis=1)
        return out

    def events(self) -> list[tuple[float, str]]:
        return [(self.start, "arm motion")]

    def window(self) -> tuple[float, float, str, str]:
        return self.start, self.stop, "arm", "arm motion"


class ArmModel:
    """The link's push on the body from its joint state (q, q̇, q̈): τ1…τ6 of eq. (5), as
    :class:`SwingingLink` derives them, for one run (floats) or a batch (each parameter an
    ``(N,)`` array). What the arm does to the flight and what the observer predicts of it from a
    measured joint state (``sensor.joint_states``) are this one formula."""

    def __init__(self, links: list[SwingingLink], xp: Backend) -> None:
        def per_run(get):
            return xp.param([get(link) for link in links])
        self.mass = per_run(lambda a: a.mass)
        self.r = per_run(lambda a: a.link_length / 2)
        self.h = per_run(lambda a: a.joint_offset)
        self.cos_b, self.sin_b = per_run(lambda a: a._cos_b), per_run(lambda a: a._sin_b)
        self.spin = per_run(lambda a: a.link_inertia)
        self.vehicle_mass = per_run(lambda a: a.vehicle_mass)
        self.inertia = tuple(per_run(lambda a, i=i: a.inertia[i]) for i in range(3))
        self.gravity = per_run(lambda a: a.gravity)

    def disturbance(self, xp: Backend, q: Value, q_dot: Value, q_ddot: Value
                    ) -> tuple[Value, ...]:
        """(x, y, z in m/s², roll, pitch, yaw in rad/s²) of the joint state: the reaction
        F = −m_a·r̈_c − m_a·g ẑ and the torque r_c × F − I_c·q̈·â (class docstring of
        :class:`SwingingLink`), divided by m and diag(I); the static weight is in m already."""
        s, c = xp.sin(q), xp.cos(q)
        r, cb, sb = self.r, self.cos_b, self.sin_b
        rx, ry, rz = r * s * cb, r * s * sb, -self.h - r * c          # r_c
        qd2 = q_dot * q_dot
        # r̈_c = r (q̈ tangent − q̇² radial), tangent = (c cb, c sb, s), radial = (s cb, s sb, −c)
        ax, ay = r * (q_ddot * c - qd2 * s) * cb, r * (q_ddot * c - qd2 * s) * sb
        az = r * (q_ddot * s + qd2 * c)
        m = self.mass
        fx, fy, fz0 = -m * ax, -m * ay, -m * az
        fz = fz0 - m * self.gravity
        spin = self.spin * q_ddot        # reaction to the link's own angular acceleration
        ix, iy, iz = self.inertia
        mv = self.vehicle_mass
        return (fx / mv, fy / mv, fz0 / mv,
                (ry * fz - rz * fy - spin * sb) / ix,
                (rz * fx - rx * fz + spin * cb) / iy,
                (rx * fy - ry * fx) / iz)


# The constructor's keyword defaults are the config defaults (one source of truth).
_ARM_DEFAULTS = {name: p.default for name, p in inspect.signature(SwingingLink).parameters.items()
                 if p.kind is p.KEYWORD_ONLY}


def read_arm(value: Any, path: str, *, vehicle_mass: float, inertia: Sequence[float],
             gravity: float) -> SwingingLink | None:
    """The checked ``arm`` section; None (or absent) means no arm motion.

    Raises
    ------
    ConfigError
        Naming the offending field.
    """
    if value is None:
        return None
    value = cfg.mapping(value, path, allowed=("model", *_ARM_DEFAULTS), required=("model",))
    cfg.choice(value["model"], cfg.join(path, "model"), ("swinging_link",))
    raw = {**_ARM_DEFAULTS, **{k: v for k, v in value.items() if k != "model"}}

    def read(key: str, **limits: Any) -> float:
        return cfg.number(raw[key], cfg.join(path, key), **limits)

    start = read("start", low=0.0, unit="s")
    args = dict(
        mass=read("mass", low=0.0, low_open=True, unit="kg"),
        link_length=read("link_length", low=0.0, low_open=True, unit="m"),
        joint_offset=read("joint_offset", low=0.0, unit="m"),
        azimuth_deg=read("azimuth_deg", unit="deg"),
        # Beyond 90° the link would rise above its joint, into the rotors.
        amplitude_deg=read("amplitude_deg", low=0.0, high=90.0, unit="deg"),
        frequency_hz=read("frequency_hz", low=0.0, low_open=True, unit="Hz"),
        start=start,
        stop=cfg.stop_after(raw["stop"], cfg.join(path, "stop"), start))
    swings = args["frequency_hz"] * (args["stop"] - start)
    if abs(swings - round(swings)) > 1e-9 * max(1.0, swings):
        raise cfg.ConfigError(cfg.join(path, "frequency_hz"),
                              "frequency_hz·(stop − start) must be a whole number of swings, so q "
                              f"and q̇ are back at 0 at stop; got {swings:g}")
    return SwingingLink(vehicle_mass, inertia, gravity, **args)
