"""Plant models of the aerial robot and the rotor mixer (paper eq. 1-5).

Every function is written once against a backend ``xp`` (:mod:`.backend`): the components
are Python floats for a single run and ``(N,)`` arrays for a batch of N runs.

State vector, 12 components:

=====  =========================  =============================================
index  quadrotor (internal)       paper convention (what :meth:`output` gives)
=====  =========================  =============================================
0-2    x y z (m, world ENU)       x y z
3-5    roll pitch yaw (rad, ZYX)  phi theta psi
6-8    world velocity (m/s)       x' y' z'
9-11   body rates p q r (rad/s)   Euler-angle rates phi' theta' psi'
=====  =========================  =============================================

Frames follow REP 103: world ENU (z up, as in eq. 2), body FLU. Eq. (1) fixes a plus
configuration: rotor 1 on +x (front), 2 on -y (right), 3 on -x (back), 4 on +y (left);
rotors 1 and 3 make negative yaw torque, 2 and 4 positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .backend import ARRAY, SCALAR

#: Table 1 of the paper, plus the values the paper leaves open (docs/model.md says why).
TABLE1 = {
    "mass": 1.121,              # kg, m (includes the arm)
    "arm_length": 0.54,         # m, l: rotor centre to centre of mass
    "inertia": [0.010, 0.008, 0.015],  # kg m^2, Ix Iy Iz (the paper prints kg/m^2)
    "gravity": 9.8,             # m/s^2, g
    "yaw_coefficient": 0.016,   # m, c of eq. (1): yaw torque per newton of lift (not in the paper)
    "lift_max": 7.0,            # N per rotor: thrust-to-weight 2.5 (not in the paper)
}


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of one vehicle (floats) or of a batch (``(N,)`` arrays).

    mass : kg, includes the arm.  arm_length : l, m.  inertia : (Ix, Iy, Iz), kg m^2.
    gravity : g, m/s^2.  yaw_coefficient : c of eq. (1), m.  lift_max : N per rotor (min 0).
    """

    mass: Any
    arm_length: Any
    inertia: tuple
    gravity: Any
    yaw_coefficient: Any
    lift_max: Any

    @classmethod
    def from_runs(cls, runs: list[dict], xp) -> "PlantParams":
        """Parameters of each run (validated mappings with the keys of :data:`TABLE1`)."""
        get = lambda key: xp.param([r[key] for r in runs])  # noqa: E731
        inertia = xp.param([r["inertia"] for r in runs])
        return cls(mass=get("mass"), arm_length=get("arm_length"), inertia=tuple(inertia),
                   gravity=get("gravity"), yaw_coefficient=get("yaw_coefficient"),
                   lift_max=get("lift_max"))

    @property
    def gyro(self) -> tuple:
        """Coefficients of the gyroscopic terms of eq. (2):
        ((Iy - Iz)/Ix, (Iz - Ix)/Iy, (Ix - Iy)/Iz)."""
        ix, iy, iz = self.inertia
        return ((iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz)

    @property
    def hover_lift(self):
        """Lift of each rotor in hover, m g / 4 (N)."""
        return self.mass * self.gravity / 4.0


# --- kinematics ---------------------------------------------------------------------------

def body_rates(xp, phi, theta, dphi, dtheta, dpsi):
    """Body rates (p, q, r) from ZYX Euler angles and their rates (exact)."""
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    stheta, ctheta = xp.sin(theta), xp.cos(theta)
    return (dphi - stheta * dpsi,
            cphi * dtheta + sphi * ctheta * dpsi,
            -sphi * dtheta + cphi * ctheta * dpsi)


def euler_rates(xp, phi, theta, p, q, r):
    """ZYX Euler-angle rates from body rates (exact; singular at pitch = +-90 deg)."""
    sphi, cphi = xp.sin(phi), xp.cos(phi)
    stheta, ctheta = xp.sin(theta), xp.cos(theta)
    a = sphi * q + cphi * r
    return (p + a * stheta / ctheta, cphi * q - sphi * r, a / ctheta)


def wrap_angle(a):
    """Angle wrapped into [-pi, pi) (floats or arrays)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# --- mixer ----------------------------------------------------------------------------------

class Mixer:
    """Rotor lifts <-> thrust and angular accelerations, eq. (1), with desaturation.

    :meth:`inputs` applies eq. (1); :meth:`lifts` is its exact inverse; :meth:`allocate` is the
    inverse with every lift kept in [0, lift_max], giving up thrust first, then yaw, then
    roll/pitch (the priority of PX4 and ArduPilot: attitude control is kept longest).
    """

    def __init__(self, params: PlantParams, xp=SCALAR):
        self.xp = xp
        ix, iy, iz = params.inertia
        l, c = params.arm_length, params.yaw_coefficient
        self.lift_max = params.lift_max
        self._roll, self._pitch, self._yaw = l / ix, l / iy, c / iz        # eq. (1) rows
        self._to_a, self._to_b, self._to_y = ix / l, iy / l, iz / c       # their inverses

    def inputs(self, lifts):
        """Eq. (1): lifts (L1..L4, N) -> (u0 in N, u4, u5, u6 in rad/s^2)."""
        l1, l2, l3, l4 = lifts
        return (l1 + l2 + l3 + l4, self._roll * (l4 - l2), self._pitch * (l3 - l1),
                self._yaw * (l2 + l4 - l1 - l3))

    def lifts(self, u0, u4, u5, u6):
        """Exact inverse of eq. (1), no limits: (L1, L2, L3, L4) in N."""
        a, b, y = self._to_a * u4, self._to_b * u5, self._to_y * u6
        return (0.25 * (u0 - y) - 0.5 * b, 0.25 * (u0 + y) - 0.5 * a,
                0.25 * (u0 - y) + 0.5 * b, 0.25 * (u0 + y) + 0.5 * a)

    def allocate(self, u0, u4, u5, u6):
        """Lifts for the commanded (u0, u4, u5, u6), each kept in [0, lift_max].

        Returns ``((L1, L2, L3, L4), saturated)``; ``saturated`` is true where thrust, yaw or
        roll/pitch had to be given up. Rotor i's lift is T/4 + rp_i + yaw_i with
        rp = (-b, -a, b, a)/2 and yaw = (-y, y, -y, y)/4 (a = L4 - L2, b = L3 - L1,
        y = L2 + L4 - L1 - L3).
        """
        xp, lmax = self.xp, self.lift_max
        a, b, y = self._to_a * u4, self._to_b * u5, self._to_y * u6
        # 1. Roll and pitch alone spread the lifts over max(|a|, |b|): scale both together
        #    (keeps the torque axis) until that spread fits.
        spread = xp.maximum(xp.abs(a), xp.abs(b))
        k_rp = xp.minimum(1.0, lmax / xp.maximum(spread, 1e-12))
        a, b = k_rp * a, k_rp * b
        # 2. Yaw moves rotors 2, 4 against 1, 3: the largest share of it that keeps the spread
        #    within lift_max is (lift_max - |a|/2 - |b|/2) / (|y|/2).
        k_y = xp.clip((lmax - 0.5 * (xp.abs(a) + xp.abs(b))) / xp.maximum(0.5 * xp.abs(y), 1e-12),
                      0.0, 1.0)
        y = k_y * y
        v1, v2, v3, v4 = -0.5 * b - 0.25 * y, -0.5 * a + 0.25 * y, 0.5 * b - 0.25 * y, 0.5 * a + 0.25 * y
        # 3. Thrust takes what is left: the common offset that keeps every rotor in range.
        lo = -xp.minimum(xp.minimum(v1, v2), xp.minimum(v3, v4))
        hi = lmax - xp.maximum(xp.maximum(v1, v2), xp.maximum(v3, v4))
        t4 = 0.25 * u0
        t4_ok = xp.clip(t4, lo, hi)
        saturated = (k_rp < 1.0) | (k_y < 1.0) | (t4_ok != t4)
        return (t4_ok + v1, t4_ok + v2, t4_ok + v3, t4_ok + v4), saturated


# --- plants ---------------------------------------------------------------------------------

class QuadrotorPlant:
    """The physical aerial robot: rotor lifts in, rigid-body dynamics, RK4 (eq. 1, 2, 5).

    Translation is eq. (2)/(5): thrust u0 along the body z axis, gravity, plus the arm
    disturbance tau_1..3 and the external disturbance d_1..3 (m/s^2, world). Rotation is the
    rigid body in body rates -- Euler's equations, whose gyroscopic terms are those of eq. (2)
    written with p, q, r -- with the attitude-channel faults of eq. (5) as (1 - rho_i) u_i and
    tau_4..6 + d_4..6 added to the body angular acceleration (rad/s^2). The Euler angles follow
    from the exact kinematics. Per-rotor faults (beyond the paper) scale a rotor's lift by its
    gain or replace it by a stuck value. Inputs and disturbances are held over a step
    (zero-order hold, as a digital controller holds them).
    """

    n_inputs = 4

    def __init__(self, params: PlantParams, dt: float, xp=SCALAR):
        self.params, self.dt, self.xp = params, dt, xp
        self.mixer = Mixer(params, xp)
        self._gyro = params.gyro

    def from_output(self, y):
        """Internal state from the paper-convention state."""
        y = self.xp.rows(y)
        return self.xp.vector([*y[:9], *body_rates(self.xp, y[3], y[4], *y[9:12])])

    def output(self, x):
        """Paper-convention state (Euler-angle rates in place of body rates)."""
        return self.xp.vector([*x[:9], *euler_rates(self.xp, x[3], x[4], *x[9:12])])

    def applied_lifts(self, lifts, rotor_gain=None, rotor_stuck=None):
        """Lifts the rotors deliver: the command clipped to [0, lift_max], times the rotor's
        gain, or its stuck value where it is stuck (NaN = not stuck)."""
        xp, lmax = self.xp, self.params.lift_max
        out = [xp.clip(li, 0.0, lmax) for li in lifts]
        if rotor_gain is not None:
            out = [li * g for li, g in zip(out, rotor_gain)]
        if rotor_stuck is not None:
            out = [xp.where(s == s, s, li) for li, s in zip(out, rotor_stuck)]
        return out

    def held_inputs(self, lifts, rho, disturbance, rotor_gain=None, rotor_stuck=None):
        """Inputs held over one step: (u0/m, linear acceleration offset (3), angular input (3)).

        rho : (rho4, rho5, rho6) of eq. (5). disturbance : tau + d per channel (6), m/s^2 and
        rad/s^2. The linear offset includes gravity.
        """
        u0, u4, u5, u6 = self.mixer.inputs(self.applied_lifts(lifts, rotor_gain, rotor_stuck))
        p = self.params
        d = disturbance
        return (u0 / p.mass, (d[0], d[1], d[2] - p.gravity),
                ((1.0 - rho[0]) * u4 + d[3], (1.0 - rho[1]) * u5 + d[4], (1.0 - rho[2]) * u6 + d[5]))

    def derivative(self, x, held):
        """Time derivative of the internal state under held inputs."""
        xp = self.xp
        _, _, _, phi, theta, psi, vx, vy, vz, p, q, r = x
        k, (lx, ly, lz), (a4, a5, a6) = held
        g1, g2, g3 = self._gyro
        sphi, cphi = xp.sin(phi), xp.cos(phi)
        stheta, ctheta = xp.sin(theta), xp.cos(theta)
        spsi, cpsi = xp.sin(psi), xp.cos(psi)
        a = sphi * q + cphi * r
        cs = cphi * stheta
        return xp.vector([
            vx, vy, vz,
            p + a * stheta / ctheta, cphi * q - sphi * r, a / ctheta,   # Euler kinematics
            k * (cs * cpsi + sphi * spsi) + lx,                          # eq. (2), thrust axis
            k * (cs * spsi - sphi * cpsi) + ly,
            k * (cphi * ctheta) + lz,
            g1 * q * r + a4, g2 * p * r + a5, g3 * p * q + a6,          # Euler's equations
        ])

    def step(self, x, held):
        """One RK4 step of ``dt`` under held inputs."""
        return rk4(self.derivative, self.xp, x, held, self.dt)


class DecoupledPlant:
    """Eq. (5) literally: six channels driven by the virtual inputs u1..u6.

    u1..u3 are forces (N) on x, y, z; u4..u6 angular accelerations (rad/s^2) scaled by the
    channel faults (1 - rho); the gyroscopic terms use the Euler-angle rates, as printed.
    The internal state is the paper-convention state. No actuator limits.
    """

    n_inputs = 6

    def __init__(self, params: PlantParams, dt: float, xp=SCALAR):
        self.params, self.dt, self.xp = params, dt, xp
        self._gyro = params.gyro

    def from_output(self, y):
        return self.xp.vector(self.xp.rows(y))

    def output(self, x):
        return x

    def held_inputs(self, u, rho, disturbance, rotor_gain=None, rotor_stuck=None):
        """Held inputs of eq. (5): (linear acceleration (3), angular acceleration (3))."""
        p, d = self.params, disturbance
        return ((u[0] / p.mass + d[0], u[1] / p.mass + d[1], u[2] / p.mass - p.gravity + d[2]),
                ((1.0 - rho[0]) * u[3] + d[3], (1.0 - rho[1]) * u[4] + d[4],
                 (1.0 - rho[2]) * u[5] + d[5]))

    def derivative(self, x, held):
        _, _, _, _, _, _, vx, vy, vz, dphi, dtheta, dpsi = x
        (lx, ly, lz), (a4, a5, a6) = held
        g1, g2, g3 = self._gyro
        return self.xp.vector([vx, vy, vz, dphi, dtheta, dpsi, lx, ly, lz,
                               g1 * dtheta * dpsi + a4,                       # eq. (5)
                               g2 * dphi * dpsi + a5,
                               g3 * dphi * dtheta + a6])

    def step(self, x, held):
        return rk4(self.derivative, self.xp, x, held, self.dt)


def rk4(f, xp, x, held, h: float):
    """Classical fourth-order Runge-Kutta step of ``x' = f(x, held)``."""
    k1 = f(x, held)
    k2 = f(xp.axpy(x, 0.5 * h, k1), held)
    k3 = f(xp.axpy(x, 0.5 * h, k2), held)
    k4 = f(xp.axpy(x, h, k3), held)
    return xp.rk4_sum(x, h / 6.0, k1, k2, k3, k4)


PLANTS = {"quadrotor": QuadrotorPlant, "decoupled": DecoupledPlant}

__all__ = ["TABLE1", "PlantParams", "Mixer", "QuadrotorPlant", "DecoupledPlant", "PLANTS",
           "body_rates", "euler_rates", "wrap_angle", "rk4", "ARRAY", "SCALAR"]


# --- attitude representations (for the ROS messages; REP 103, quaternion order x y z w) -----

def quaternion_from_euler(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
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


def body_from_world(state) -> tuple[tuple, tuple]:
    """Body-frame linear velocity and body rates of a paper-convention state."""
    r = rotation(state[3], state[4], state[5])
    vx, vy, vz = state[6], state[7], state[8]
    v_body = tuple(r[0][i] * vx + r[1][i] * vy + r[2][i] * vz for i in range(3))
    return v_body, body_rates(SCALAR, state[3], state[4], state[9], state[10], state[11])


def world_from_body(position, quaternion, v_body, rates) -> list[float]:
    """Paper-convention state from a pose, a body-frame velocity and body rates (exact)."""
    phi, theta, psi = euler_from_quaternion(*quaternion)
    r = rotation(phi, theta, psi)
    v_world = [sum(r[i][j] * v_body[j] for j in range(3)) for i in range(3)]
    return [*position, phi, theta, psi, *v_world, *euler_rates(SCALAR, phi, theta, *rates)]
