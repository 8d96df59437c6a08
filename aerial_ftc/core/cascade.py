"""The pieces every cascade on the quadrotor shares (PID, SMC-FTC, ANFTSM-FTC): thrust and
attitude references from the virtual forces (inverse of eq. 4), Euler-angle to body angular
accelerations, the measurement low-pass and the second-order command filter.

Written once against a backend ``xp`` (:mod:`.backend`), like the plant.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .backend import Backend, Value, Vector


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

    def __call__(self, r: Sequence[Value]) -> tuple[list[Value], list[Value], list[Value]]:
        if self.c is None:
            self.c, self.dc = list(r), [0.0 * ri for ri in r]
        dd = [self.wn2 * (ri - ci) - self.damp * di for ri, ci, di in zip(r, self.c, self.dc)]
        # semi-implicit Euler: rate first, then position (stable for wn dt < 2)
        self.dc = [di + self.dt * a for di, a in zip(self.dc, dd)]
        self.c = [ci + self.dt * di for ci, di in zip(self.c, self.dc)]
        return self.c, self.dc, dd
