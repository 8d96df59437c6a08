"""RotorPy 3.0.0 as the plant (``plant.model: rotorpy``): an independent implementation of the
vehicle's physics, to fly the controllers on a simulator that is not the project's own.

The state derivative is RotorPy's (``rotorpy.vehicles.multirotor.Multirotor._s_dot_fn``: its
rigid body in a quaternion, its rotor-speed lag, its aerodynamics), built from
:class:`.model.PlantParams` so that RotorPy's rotor i is the project's rotor i and its torques
are those of eq. (1). It is integrated with the project's classical RK4 step of ``dt`` (not
RotorPy's ``solve_ivp``), so that with the same inputs it can be compared with the ``quadrotor``
plant step for step. docs/model.md, "RotorPy as the plant", states every convention matched.

RotorPy is optional (``pip install 'aerial_ftc[rotorpy]'``) and imported only when this plant is
built; one run at a time (the scalar backend): a batch is refused.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .backend import ARRAY, SCALAR, Backend, Vector
from .config import ConfigError
from .model import Mixer, PlantParams, QuadrotorPlant, rk4
from .rotations import body_rates, euler_from_quaternion, euler_rates, quaternion_from_euler

#: thrust coefficient k_eta, N/(rad/s)^2: RotorPy's Hummingbird's. Lift = k_eta w^2; it only sets
#: the unit of the rotor speeds (hover 702 rad/s, lift_max 7 N at 1121 rad/s): the lift lag and
#: the rotor drag at hover do not depend on it (docs/model.md)
K_ETA = 5.57e-6
#: what a batch of this plant gets
BATCH_REFUSED = ("batches of the RotorPy plant are not supported (RotorPy steps one vehicle "
                 "at a time); run the seeds one by one (simulate, or simulate_many)")


class RotorPyPlant:
    """RotorPy's ``Multirotor`` flying the project's vehicle, rotor lifts in (eq. 1).

    Internal state: RotorPy's own vector of 20, [x y z (m, world), world velocity (m/s),
    quaternion (x, y, z, w), body rates p q r (rad/s), wind (m/s, unused: 0), rotor speeds
    w1..w4 (rad/s)]. Commanded lifts are clipped to [0, lift_max], then scaled or replaced by the
    rotor faults, and become commanded rotor speeds w = sqrt(L / k_eta), RotorPy's conversion.
    The channel faults rho of eq. (5) and the disturbance tau + d are added to RotorPy's
    derivative: -rho_i u_i + d_(3+i) on the body angular acceleration (u_i of eq. 1 from the
    rotors' lifts k_eta w^2) and d_0..2 on the world linear acceleration. With ``motor_tau`` > 0
    the rotor speeds lag their command (RotorPy's tau_m); with 0 they take it at once. With any
    ``drag`` > 0 RotorPy's aerodynamics are on.
    """

    n_inputs = 4
    #: one vehicle at a time: a batch of runs flies each alone (a campaign's tasks do)
    batches = False
    #: RotorPy's motors lag their speed (w' = (w_cmd - w) / tau_m): plant.motor_lag ``speed``
    motor_lags = ("speed",)

    # the rotor faults act on the commanded lifts exactly as on the quadrotor plant's
    applied_lifts = QuadrotorPlant.applied_lifts
    _faulty = QuadrotorPlant._faulty

    def __init__(self, params: PlantParams, dt: float, xp: Backend = SCALAR) -> None:
        if xp is not SCALAR or params.batched:
            raise ConfigError("plant.model", f"rotorpy: {BATCH_REFUSED}")
        self.params, self.dt, self.xp = params, dt, xp
        self.mixer = Mixer(params, xp)
        self.lagged = params.motor_tau > 0.0
        self.vehicle = multirotor(params)
        self.hover_speed = math.sqrt(params.hover_lift / K_ETA)
        self._pack, self._unpack = self.vehicle._pack_state, self.vehicle._unpack_state

    def from_output(self, y: Vector) -> np.ndarray:
        """RotorPy's state of the paper-convention state ``y``, the rotors at hover speed."""
        y = [float(v) for v in y]
        return self._pack({"x": y[0:3], "v": y[6:9], "q": quaternion_from_euler(*y[3:6]),
                           "w": body_rates(SCALAR, y[3], y[4], *y[9:12]), "wind": np.zeros(3),
                           "rotor_speeds": np.full(4, self.hover_speed)})

    def output(self, x: np.ndarray) -> list[float]:
        """The paper-convention state: ZYX Euler angles of the quaternion (yaw in (-pi, pi]),
        Euler-angle rates of the body rates."""
        s = self._unpack(x.tolist())
        phi, theta, psi = euler_from_quaternion(*s["q"])
        return [*s["x"], phi, theta, psi, *s["v"], *euler_rates(SCALAR, phi, theta, *s["w"])]

    def rotor_speeds(self, x: np.ndarray) -> np.ndarray:
        """The rotor speeds w1..w4 (rad/s) of the state ``x``; their lifts are k_eta w^2."""
        return x[16:20].copy()

    def held_inputs(self, lifts: Vector, rho: Vector, disturbance: Vector,
                    rotor_gain: Vector | None = None, rotor_stuck: Vector | None = None
                    ) -> tuple[np.ndarray, Vector, Vector]:
        """(commanded rotor speeds (4, rad/s), rho (3), tau + d (6: m/s^2, rad/s^2)) held over a
        step: the lifts clipped, faulted, and converted by RotorPy (w = sqrt(L / k_eta), within
        its rotor speed limits)."""
        v = self.vehicle
        commanded = np.array(self.applied_lifts(lifts, rotor_gain, rotor_stuck), float)
        speeds = v.get_cmd_motor_speeds(None, {"cmd_motor_thrusts": commanded})
        return np.clip(speeds, v.rotor_speed_min, v.rotor_speed_max), rho, disturbance

    def derivative(self, x: np.ndarray, held: tuple[np.ndarray, Vector, Vector]) -> np.ndarray:
        """RotorPy's state derivative plus the channel faults and the disturbance."""
        speeds, rho, d = held
        if not np.isfinite(x).all():        # RotorPy's quaternion of a diverged run: its end
            raise OverflowError("the RotorPy plant's state is no longer finite")
        dx = self.vehicle._s_dot_fn(0.0, x, speeds)
        _, u4, u5, u6 = self.mixer.inputs((K_ETA * x[16:20] ** 2).tolist())     # eq. (1)
        dx[3:6] += d[0:3]
        dx[10:13] += (d[3] - rho[0] * u4, d[4] - rho[1] * u5, d[5] - rho[2] * u6)   # eq. (5)
        return dx

    def step(self, x: np.ndarray, held: tuple[np.ndarray, Vector, Vector]) -> np.ndarray:
        """One classical RK4 step of ``dt`` (the project's :func:`.model.rk4`, on RotorPy's
        numpy state vector), the quaternion renormalised after it as RotorPy's own step does.
        Without motor lag the rotors take their commanded speed for the step."""
        if not self.lagged:
            x = x.copy()
            x[16:20] = held[0]
        x = rk4(self.derivative, ARRAY, x, held, self.dt)
        x[6:10] /= np.linalg.norm(x[6:10])
        return x


def multirotor(params: PlantParams) -> Any:
    """RotorPy's ``Multirotor`` of the vehicle ``params`` (floats), commanded with rotor thrusts.

    Plus layout of eq. (1): rotor 1 at (l, 0, 0), 2 at (0, -l, 0), 3 at (-l, 0, 0), 4 at (0, l, 0),
    directions (-1, 1, -1, 1) with k_m = c k_eta, so RotorPy's torques sum r_i x L_i e3 and
    dir_i k_m w_i^2 are l (L4 - L2), l (L3 - L1), c (L2 + L4 - L1 - L3). Aerodynamics where any
    drag > 0: RotorPy's Hummingbird parasitic drag and translational lift, its rotor drag scaled
    so that at hover the four rotors' drag is ``params.drag`` per body axis (N s/m).
    """
    from rotorpy.vehicles import (  # optional: only this plant needs RotorPy
        hummingbird_params,
        multirotor,
    )
    p, hummingbird = params, hummingbird_params.quad_params
    arm, (ix, iy, iz) = p.arm_length, p.inertia
    hover_speed = math.sqrt(p.hover_lift / K_ETA)
    aero = any(k > 0.0 for k in p.drag)
    rotor_drag = np.diag(p.drag) / (4.0 * hover_speed)     # N/(rad/s * m/s), per body axis
    quad = {
        "mass": p.mass, "Ixx": ix, "Iyy": iy, "Izz": iz, "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {"r1": np.array([arm, 0.0, 0.0]), "r2": np.array([0.0, -arm, 0.0]),
                      "r3": np.array([-arm, 0.0, 0.0]), "r4": np.array([0.0, arm, 0.0])},
        "rotor_directions": np.array([-1.0, 1.0, -1.0, 1.0]),
        "c_Dx": hummingbird["c_Dx"] if aero else 0.0,          # N/(m/s)^2, parasitic drag
        "c_Dy": hummingbird["c_Dy"] if aero else 0.0,
        "c_Dz": hummingbird["c_Dz"] if aero else 0.0,
        "k_eta": K_ETA, "k_m": p.yaw_coefficient * K_ETA,      # N/(rad/s)^2, N m/(rad/s)^2
        "k_d": rotor_drag[0, 0], "k_z": rotor_drag[2, 2],      # rotor drag, induced inflow
        "k_h": hummingbird["k_h"] if aero else 0.0,            # N/(m/s)^2, translational lift
        "k_flap": 0.0,
        # s; no lag: the rotors hold the commanded speed (RotorPyPlant.step), none of RotorPy's
        "tau_m": p.motor_tau if p.motor_tau > 0.0 else math.inf,
        "rotor_speed_min": 0.0, "rotor_speed_max": math.sqrt(p.lift_max / K_ETA),   # rad/s
        "motor_noise_std": 0.0,
    }
    vehicle = multirotor.Multirotor(quad, control_abstraction="cmd_motor_thrusts", aero=aero,
                                    enable_ground=False)
    # RotorPy fixes g = 9.81 and one rotor drag coefficient for x and y: the project's values
    vehicle.g = p.gravity
    vehicle.weight = np.array([0.0, 0.0, -p.mass * p.gravity])
    vehicle.rotor_drag_matrix = rotor_drag
    return vehicle


def rate_damping(params: PlantParams) -> tuple[float, float, float]:
    """The damping of the body rates (1/s) that RotorPy's rotor drag at the hubs gives with this
    adapter's coefficients (``drag`` / 4 per rotor at hover, arms of length l): a roll rate p
    moves rotors 2 and 4 up and down at p l, so D_roll = drag_z l^2 / (2 Ix), likewise pitch;
    a yaw rate r moves every hub sideways at r l, D_yaw = drag_x l^2 / Iz. What an observer told
    of RotorPy's aerodynamics takes as ``observer.rate_damping`` (docs/model.md)."""
    l2 = params.arm_length ** 2
    ix, iy, iz = params.inertia
    dx, _, dz = params.drag
    return (dz * l2 / (2.0 * ix), dz * l2 / (2.0 * iy), dx * l2 / iz)
