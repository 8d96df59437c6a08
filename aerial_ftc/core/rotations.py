"""Rotations and kinematics: ZYX Euler angles, their rates and body rates, quaternions.

Conventions, stated once (REP 103): world frame ENU (z up), body frame FLU; Euler angles ZYX
(R = Rz(psi) Ry(theta) Rx(phi)), body (FLU) vectors to world (ENU); quaternions in the order
(x, y, z, w), world <- body. Every function takes plain floats (or, where it takes ``xp``, the
backend's components, :mod:`.backend`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .backend import SCALAR, Backend, Value

#: (x, y, z, w)
Quaternion = tuple[float, float, float, float]
#: a few floats: a list, a tuple or a 1-D array (a pose, a quaternion, a state)
Floats = Sequence[float] | np.ndarray


def body_rates(xp: Backend, phi: Value, theta: Value, dphi: Value, dtheta: Value,
               dpsi: Value) -> tuple[Value, Value, Value]:
    """Body rates (p, q, r) from ZYX Euler angles and their rates (exact)."""
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    stheta, ctheta = xp.sin(theta), xp.cos(theta)
    return (dphi - stheta * dpsi,
            cphi * dtheta + sphi * ctheta * dpsi,
            -sphi * dtheta + cphi * ctheta * dpsi)


def euler_rates(xp: Backend, phi: Value, theta: Value, p: Value, q: Value,
                r: Value) -> tuple[Value, Value, Value]:
    """ZYX Euler-angle rates from body rates (exact; singular at pitch = +-90 deg)."""
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    stheta, ctheta = xp.sin(theta), xp.cos(theta)
    a = sphi * q + cphi * r
    return (p + a * stheta / ctheta, cphi * q - sphi * r, a / ctheta)


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped into [-pi, pi) (floats or arrays)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def quaternion_from_euler(phi: float, theta: float, psi: float) -> Quaternion:
    """(x, y, z, w) of R = Rz(psi) Ry(theta) Rx(phi)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def euler_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw in (-pi, pi]) of a unit quaternion (x, y, z, w)."""
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


def rotation(phi: float, theta: float, psi: float) -> list[list[float]]:
    """R = Rz(psi) Ry(theta) Rx(phi): body (FLU) vectors to world (ENU)."""
    cf, sf, ct, st, cs, ss = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    return [[ct * cs, sf * st * cs - cf * ss, cf * st * cs + sf * ss],
            [ct * ss, sf * st * ss + cf * cs, cf * st * ss - sf * cs],
            [-st, sf * ct, cf * ct]]


def body_from_world(state: Floats) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """Body-frame linear velocity and body rates of a paper-convention state."""
    r = rotation(state[3], state[4], state[5])
    vx, vy, vz = state[6], state[7], state[8]
    v_body = tuple(r[0][i] * vx + r[1][i] * vy + r[2][i] * vz for i in range(3))
    return v_body, body_rates(SCALAR, state[3], state[4], state[9], state[10], state[11])


def world_from_body(position: Floats, quaternion: Floats, v_body: Floats,
                    rates: Floats) -> list[float]:
    """Paper-convention state from a pose, a body-frame velocity and body rates (exact)."""
    phi, theta, psi = euler_from_quaternion(*quaternion)
    r = rotation(phi, theta, psi)
    v_world = [sum(r[i][j] * v_body[j] for j in range(3)) for i in range(3)]
    return [*position, phi, theta, psi, *v_world, *euler_rates(SCALAR, phi, theta, *rates)]


def qmul(a: Floats, b: Floats) -> Quaternion:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def qconj(q: Floats) -> Quaternion:
    return (-q[0], -q[1], -q[2], q[3])


def qnormalize(q: Floats) -> tuple[float, ...]:
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def qrotate(q: Floats, v: Floats) -> tuple[float, float, float]:
    """v (3) rotated by q: R(q) v."""
    x, y, z, _ = qmul(qmul(q, (v[0], v[1], v[2], 0.0)), qconj(q))
    return (x, y, z)


def qangle(a: Floats, b: Floats) -> float:
    """The angle of the rotation between a and b (rad, in [0, pi])."""
    d = abs(sum(x * y for x, y in zip(a, b)))
    return 2.0 * math.acos(min(1.0, d))


def rotvec_quaternion(r: Floats) -> Quaternion:
    """The quaternion of the rotation vector r (rad)."""
    angle = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if angle < 1e-12:
        return (0.5 * r[0], 0.5 * r[1], 0.5 * r[2], 1.0)
    s = math.sin(0.5 * angle) / angle
    return (r[0] * s, r[1] * s, r[2] * s, math.cos(0.5 * angle))


def z_up(position: Floats, quaternion: Floats) -> tuple[tuple[float, float, float], Quaternion]:
    """Y-up (x, y, z) -> Z-up (x, -z, y): a +90 deg rotation about x, applied to the world and
    to the rigid body's own axes (both defined Y-up by OptiTrack Motive)."""
    x, y, z = position
    qx, qy, qz, qw = quaternion
    return (x, -z, y), (qx, -qz, qy, qw)


def y_up(position: Floats, quaternion: Floats) -> tuple[tuple[float, float, float], Quaternion]:
    """Z-up -> Y-up, the inverse of :func:`z_up` (what Motive streams)."""
    x, y, z = position
    qx, qy, qz, qw = quaternion
    return (x, z, -y), (qx, qz, -qy, qw)
