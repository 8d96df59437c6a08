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

import importlib
import importlib.util
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from . import config as cfg
from .backend import ARRAY, SCALAR, Backend, Value, Vector
from .rotations import body_rates, euler_rates

#: Table 1 of the paper, plus the values the paper leaves open (docs/model.md says why).
TABLE1 = {
    "mass": 1.121,              # kg, m (includes the arm)
    "arm_length": 0.54,         # m, l: rotor centre to centre of mass
    "inertia": [0.010, 0.008, 0.015],  # kg m^2, Ix Iy Iz (the paper prints kg/m^2)
    "gravity": 9.8,             # m/s^2, g
    "yaw_coefficient": 0.016,   # m, c of eq. (1): yaw torque per newton of lift (not in the paper)
    "lift_max": 7.0,            # N per rotor: thrust-to-weight 2.5 (not in the paper)
}
#: beyond the paper, all off by default (docs/model.md, "On a real vehicle")
REALISM = {
    "motor_tau": 0.0,           # s, first-order time constant of a rotor's lift (0: instant)
    "drag": [0.0, 0.0, 0.0],    # N s/m, linear drag on the body-frame velocity, per body axis
}
#: what a rotor's first-order lag acts on: its lift (L' = (L_cmd - L) / tau) or its speed
#: (w' = (w_cmd - w) / tau, lift k w^2: a real motor's, RotorPy's); docs/model.md
MOTOR_LAGS = ("lift", "speed")
_UNITS = {"motor_tau": "s", "drag": "N s/m", "mass": "kg", "arm_length": "m",
          "inertia": "kg m^2", "gravity": "m/s^2", "yaw_coefficient": "m", "lift_max": "N"}


@dataclass(frozen=True)
class PlantConfig:
    """The ``plant`` section of a scenario, validated: the model and its physical values.

    model : a registered plant (:data:`PLANTS`: ``quadrotor``, ``decoupled``, or one added with
    :func:`register_plant`; ``rotorpy`` where RotorPy is installed, :data:`OPTIONAL_PLANTS`).
    mass : m, kg, includes the arm. arm_length : l, m. inertia : (Ix, Iy, Iz), kg m^2.
    gravity : g, m/s^2. yaw_coefficient : c of eq. (1), m. lift_max : the largest lift of one
    rotor, N (the least is 0). motor_tau : first-order time constant of
    each rotor's lift, s (0: the lift follows the command at once, as the paper assumes).
    motor_lag : what that lag acts on, ``lift`` or ``speed`` (:data:`MOTOR_LAGS`; default: the
    plant's own, ``lift`` on ``quadrotor``, ``speed`` on ``rotorpy``). drag : linear drag on the
    body-frame velocity per body axis, N s/m (0: none).
    """

    model: str = "quadrotor"
    mass: float = TABLE1["mass"]
    arm_length: float = TABLE1["arm_length"]
    inertia: tuple[float, float, float] = tuple(TABLE1["inertia"])
    gravity: float = TABLE1["gravity"]
    yaw_coefficient: float = TABLE1["yaw_coefficient"]
    lift_max: float = TABLE1["lift_max"]
    motor_tau: float = REALISM["motor_tau"]
    drag: tuple[float, float, float] = tuple(REALISM["drag"])
    motor_lag: str = MOTOR_LAGS[0]

    @classmethod
    def parse(cls, value: Any, path: str = "plant", *, base: PlantConfig | None = None
              ) -> PlantConfig:
        """Validate a ``plant`` mapping (absent keys: Table 1, or the values of ``base``); a
        :class:`ConfigError` names the field."""
        v = cfg.mapping(value, path, ("model", *TABLE1, *REALISM, "motor_lag"))
        model = v.get("model", "quadrotor")
        if not isinstance(model, str) or (model not in PLANTS and model not in OPTIONAL_PLANTS
                                          and ":" not in model):
            cfg.choice(model, cfg.join(path, "model"),
                       (*PLANTS, *(o for o in OPTIONAL_PLANTS if o not in PLANTS),
                        "or module:Class of your own plant"))
        try:
            factory = plant_factory(model)
        except ValueError as exc:           # its own message says what the interface wants
            raise cfg.ConfigError(cfg.join(path, "model"), str(exc)) from None
        except LookupError as exc:
            raise cfg.ConfigError(cfg.join(path, "model"), f"{exc}; is its module on PYTHONPATH? "
                                  "(docs/architecture.md says how to write a plant)") from None
        values: dict[str, Any] = {}
        defaults = base.as_mapping() if base is not None else {**TABLE1, **REALISM}
        # the values a real vehicle has, from a 1 g micro drone to a 1 t lifter (docs/scenarios.md,
        # Bounds): outside them the float math of a run breaks (a mass of 1e-300 kg divides by 0)
        physical = {"mass": (1e-3, 1e3), "arm_length": (1e-3, 10.0), "inertia": (1e-7, 1e3),
                    "gravity": (0.0, 100.0), "yaw_coefficient": (1e-4, 1.0),
                    "lift_max": (1e-3, 1e4), "motor_tau": (0.0, 1.0), "drag": (0.0, 1e3)}
        for key in (*TABLE1, *REALISM):
            field_path, given = cfg.join(path, key), v.get(key, defaults[key])
            if key in ("inertia", "drag"):
                values[key] = tuple(cfg.vector(given, field_path, 3, low=0.0,
                                               low_open=key == "inertia", unit=_UNITS[key],
                                               physical=physical[key]).tolist())
            else:
                values[key] = cfg.number(given, field_path, low=0.0,
                                         low_open=key not in ("gravity", "motor_tau"),
                                         unit=_UNITS[key], physical=physical[key])
        # the lags the plant can fly (its first, the default); a nominal model may believe any
        lags = getattr(factory, "motor_lags", MOTOR_LAGS)
        lag_path = cfg.join(path, "motor_lag")
        lag = cfg.choice(v.get("motor_lag", base.motor_lag if base is not None else lags[0]),
                         lag_path, MOTOR_LAGS)
        if base is None and lag not in lags:
            raise cfg.ConfigError(lag_path, f"the {model} plant's rotors lag their "
                                  f"{' or '.join(lags)} only, not their {lag}; leave motor_lag "
                                  "out (a nominal model may still believe another)")
        values["motor_lag"] = lag
        plant = cls(model=model, **values)
        if takes_lifts(model) and 4.0 * plant.lift_max <= plant.mass * plant.gravity:
            raise cfg.ConfigError(cfg.join(path, "lift_max"),
                                  f"4 x {plant.lift_max:g} N cannot lift {plant.mass:g} kg at "
                                  f"g = {plant.gravity:g}; raise lift_max")
        return plant

    def as_mapping(self) -> dict[str, Any]:
        """The section as a scenario file writes it (``metrics.json`` keeps it)."""
        return {"model": self.model, **{k: list(getattr(self, k)) if k in ("inertia", "drag")
                                        else getattr(self, k) for k in (*TABLE1, *REALISM)},
                "motor_lag": self.motor_lag}


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters in the backend's form: floats for one vehicle (:meth:`of`), ``(N,)``
    arrays for a batch of N (:meth:`batch`). Fields as in :class:`PlantConfig`."""

    mass: Value
    arm_length: Value
    inertia: tuple[Value, Value, Value]
    gravity: Value
    yaw_coefficient: Value
    lift_max: Value
    motor_tau: Value
    drag: tuple[Value, Value, Value]
    #: the lag acts on the rotor speed (motor_lag ``speed``), not the lift; one for a batch
    speed_lag: bool = False

    @classmethod
    def of(cls, plant: PlantConfig) -> PlantParams:
        """The parameters of one vehicle, as floats."""
        return cls._stacked([plant], SCALAR)

    @classmethod
    def batch(cls, plants: Sequence[PlantConfig]) -> PlantParams:
        """The parameters of N vehicles, each an ``(N,)`` array (the inertia three of them)."""
        return cls._stacked(list(plants), ARRAY)

    @classmethod
    def of_runs(cls, plants: Sequence[PlantConfig], *, batch: bool) -> PlantParams:
        """:meth:`batch` of ``plants``, or with ``batch=False`` :meth:`of` its one plant."""
        return cls.batch(plants) if batch else cls.of(plants[0])

    @classmethod
    def _stacked(cls, plants: list[PlantConfig], xp: Backend) -> PlantParams:
        def per_run(name: str) -> Value:
            return xp.param([getattr(p, name) for p in plants])
        return cls(mass=per_run("mass"), arm_length=per_run("arm_length"),
                   inertia=tuple(per_run("inertia")), gravity=per_run("gravity"),
                   yaw_coefficient=per_run("yaw_coefficient"), lift_max=per_run("lift_max"),
                   motor_tau=per_run("motor_tau"), drag=tuple(per_run("drag")),
                   speed_lag=plants[0].motor_lag == "speed")

    @property
    def batched(self) -> bool:
        """Whether these are the parameters of a batch (arrays), not of one run (floats)."""
        return not isinstance(self.mass, float)

    @property
    def gyro(self) -> tuple[Value, Value, Value]:
        """Coefficients of the gyroscopic terms of eq. (2):
        ((Iy - Iz)/Ix, (Iz - Ix)/Iy, (Ix - Iy)/Iz)."""
        ix, iy, iz = self.inertia
        return ((iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz)

    @property
    def hover_lift(self) -> Value:
        """Lift of each rotor in hover, m g / 4 (N)."""
        return self.mass * self.gravity / 4.0


# --- mixer ----------------------------------------------------------------------------------

class Mixer:
    """Rotor lifts <-> thrust and angular accelerations, eq. (1), with desaturation.

    :meth:`inputs` applies eq. (1); :meth:`lifts` is its exact inverse; :meth:`allocate` is the
    inverse with every lift kept in [0, lift_max], giving up thrust first, then yaw, then
    roll/pitch (the priority of PX4 and ArduPilot: attitude control is kept longest).
    """

    def __init__(self, params: PlantParams, xp: Backend = SCALAR, *, keep_thrust: bool = False
                 ) -> None:
        """``keep_thrust``: never raise the collective thrust above the command to make room for
        a torque demand (the torques shrink instead); otherwise thrust takes whatever offset
        keeps every rotor in range, attitude first (:meth:`allocate`)."""
        self.xp = xp
        self.keep_thrust = keep_thrust
        ix, iy, iz = params.inertia
        arm, c = params.arm_length, params.yaw_coefficient         # l and c of eq. (1)
        self.lift_max = params.lift_max
        self._roll, self._pitch, self._yaw = arm / ix, arm / iy, c / iz    # eq. (1) rows
        self._to_a, self._to_b, self._to_y = ix / arm, iy / arm, iz / c    # their inverses

    def inputs(self, lifts: Vector) -> tuple[Value, Value, Value, Value]:
        """Eq. (1): lifts (L1..L4, N) -> (u0 in N, u4, u5, u6 in rad/s^2)."""
        l1, l2, l3, l4 = lifts
        return (l1 + l2 + l3 + l4, self._roll * (l4 - l2), self._pitch * (l3 - l1),
                self._yaw * (l2 + l4 - l1 - l3))

    def lifts(self, u0: Value, u4: Value, u5: Value,
              u6: Value) -> tuple[Value, Value, Value, Value]:
        """Exact inverse of eq. (1), no limits: (L1, L2, L3, L4) in N."""
        a, b, y = self._to_a * u4, self._to_b * u5, self._to_y * u6
        return (0.25 * (u0 - y) - 0.5 * b, 0.25 * (u0 + y) - 0.5 * a,
                0.25 * (u0 - y) + 0.5 * b, 0.25 * (u0 + y) + 0.5 * a)

    def allocate(self, u0: Value, u4: Value, u5: Value, u6: Value
                 ) -> tuple[tuple[Value, Value, Value, Value], Value]:
        """Lifts for the commanded (u0, u4, u5, u6), each kept in [0, lift_max].

        Returns ``((L1, L2, L3, L4), saturated)``; ``saturated`` is true where thrust, yaw or
        roll/pitch had to be given up (:meth:`allocation` tells which)."""
        lifts, torque_limited, thrust_limited = self.allocation(u0, u4, u5, u6)
        return lifts, torque_limited | thrust_limited

    def allocation(self, u0: Value, u4: Value, u5: Value, u6: Value
                   ) -> tuple[tuple[Value, Value, Value, Value], Value, Value]:
        """:meth:`allocate`, telling what was given up: ``(lifts, torque_limited,
        thrust_limited)``. The first is true where roll, pitch or yaw was scaled down, or where
        they fit only with more thrust than commanded (airmode: the torques did not fit the
        command); the second where the collective thrust was moved off its command, up or down
        (down: a rotor at lift_max, the torques kept). Rotor i's lift is
        T/4 + rp_i + yaw_i with rp = (-b, -a, b, a)/2 and yaw = (-y, y, -y, y)/4
        (a = L4 - L2, b = L3 - L1, y = L2 + L4 - L1 - L3).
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
        v1, v2, v3, v4 = (-0.5 * b - 0.25 * y, -0.5 * a + 0.25 * y,
                          0.5 * b - 0.25 * y, 0.5 * a + 0.25 * y)
        # 3. Thrust takes what is left: the common offset that keeps every rotor in range.
        lo = -xp.minimum(xp.minimum(v1, v2), xp.minimum(v3, v4))
        hi = lmax - xp.maximum(xp.maximum(v1, v2), xp.maximum(v3, v4))
        t4 = 0.25 * u0
        if self.keep_thrust:
            # never more thrust than commanded to make room for torque (PX4 without airmode):
            # where the lowest rotor would go below 0, the torques shrink instead
            k_t = xp.where(t4 < lo, xp.clip(t4 / xp.maximum(lo, 1e-12), 0.0, 1.0), 1.0)
            v1, v2, v3, v4 = k_t * v1, k_t * v2, k_t * v3, k_t * v4
            lo, hi = k_t * lo, lmax - k_t * (lmax - hi)
            k_rp = xp.minimum(k_rp, k_t)
        t4_ok = xp.clip(t4, lo, hi)
        return ((t4_ok + v1, t4_ok + v2, t4_ok + v3, t4_ok + v4),
                (k_rp < 1.0) | (k_y < 1.0) | (t4_ok > t4), t4_ok != t4)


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

    Beyond the paper, off by default (docs/model.md): with ``motor_tau`` > 0 each rotor's lift
    is a state that follows its command as a first-order lag, L' = (L_cmd - L) / motor_tau
    (the internal state then has 16 components, the last four the lifts, starting at hover); with
    ``motor_lag: speed`` the lag acts on the rotor speed instead, as a real motor's does: the
    state is s = sqrt(L) (the speed in units where lift = s^2), s' = (sqrt(L_cmd) - s) / motor_tau;
    with ``drag`` > 0 the body-frame velocity v_b is damped by the force -diag(drag) v_b.
    """

    n_inputs = 4
    #: what the rotors' lag may act on (plant.motor_lag; the first is the default)
    motor_lags = MOTOR_LAGS

    def __init__(self, params: PlantParams, dt: float, xp: Backend = SCALAR) -> None:
        self.params, self.dt, self.xp = params, dt, xp
        self.mixer = Mixer(params, xp)
        self._gyro = params.gyro
        self._lagged = bool(np.any(np.asarray(params.motor_tau) > 0.0))
        self._dragged = bool(np.any(np.asarray(params.drag) > 0.0))
        if self._lagged:
            self._inv_tau = 1.0 / params.motor_tau
        if self._dragged:
            self._drag_per_mass = tuple(k / params.mass for k in params.drag)

    def from_output(self, y: Vector) -> Vector:
        """Internal state from the paper-convention state (rotor lifts at hover, where they are
        states)."""
        y = self.xp.rows(y)
        x = [*y[:9], *body_rates(self.xp, y[3], y[4], *y[9:12])]
        if self._lagged:
            hover = self.params.hover_lift + 0.0 * y[0]
            x += [self.xp.sqrt(hover) if self.params.speed_lag else hover] * 4
        return self.xp.vector(x)

    def output(self, x: Vector) -> Vector:
        """Paper-convention state (Euler-angle rates in place of body rates)."""
        return self.xp.vector([*x[:9], *euler_rates(self.xp, x[3], x[4], *x[9:12])])

    def applied_lifts(self, lifts: Vector, rotor_gain: Vector | None = None,
                      rotor_stuck: Vector | None = None) -> list[Value]:
        """Lifts the rotors deliver: the command clipped to [0, lift_max], times the rotor's
        gain, or its stuck value where it is stuck (NaN = not stuck)."""
        xp, lmax = self.xp, self.params.lift_max
        return self._faulty([xp.clip(li, 0.0, lmax) for li in lifts], rotor_gain, rotor_stuck)

    def _faulty(self, lifts: list[Value], rotor_gain: Vector | None,
                rotor_stuck: Vector | None) -> list[Value]:
        out = lifts
        if rotor_gain is not None:
            out = [li * g for li, g in zip(out, rotor_gain)]
        if rotor_stuck is not None:
            out = [self.xp.where(s == s, s, li) for li, s in zip(out, rotor_stuck)]
        return out

    def held_inputs(self, lifts: Vector, rho: Vector, disturbance: Vector,
                    rotor_gain: Vector | None = None, rotor_stuck: Vector | None = None
                    ) -> tuple[Any, ...]:
        """Inputs held over one step: (u0/m, linear acceleration offset (3), angular input (3)).

        rho : (rho4, rho5, rho6) of eq. (5). disturbance : tau + d per channel (6), m/s^2 and
        rad/s^2. The linear offset includes gravity. With motor lag the rotors' lifts are states,
        so what is held is the command (clipped) and the rest, applied in :meth:`derivative`.
        """
        if self._lagged:
            xp, lmax = self.xp, self.params.lift_max
            commanded = [xp.clip(li, 0.0, lmax) for li in lifts]
            if self.params.speed_lag:       # the speed (sqrt of the lift) that makes each lift
                commanded = [xp.sqrt(c) for c in commanded]
            return (commanded, rho, disturbance, rotor_gain, rotor_stuck)
        return self._forces(self.applied_lifts(lifts, rotor_gain, rotor_stuck), rho, disturbance)

    def _forces(self, lifts: list[Value], rho: Vector, d: Vector
                ) -> tuple[Value, tuple[Value, Value, Value], tuple[Value, Value, Value]]:
        """(u0/m, linear acceleration offset, angular input) of delivered lifts, eq. (1), (5)."""
        u0, u4, u5, u6 = self.mixer.inputs(lifts)
        p = self.params
        return (u0 / p.mass, (d[0], d[1], d[2] - p.gravity),
                ((1.0 - rho[0]) * u4 + d[3], (1.0 - rho[1]) * u5 + d[4],
                 (1.0 - rho[2]) * u6 + d[5]))

    def derivative(self, x: Vector, held: tuple[Any, ...]) -> Vector:
        """Time derivative of the internal state under held inputs."""
        xp = self.xp
        if self._lagged:
            commanded, rho, d, rotor_gain, rotor_stuck = held
            lagging = list(x[12:16])         # lifts, or speeds with motor_lag: speed
            lifts = [s * s for s in lagging] if self.params.speed_lag else lagging
            k, (lx, ly, lz), (a4, a5, a6) = self._forces(
                self._faulty(lifts, rotor_gain, rotor_stuck), rho, d)
        else:
            k, (lx, ly, lz), (a4, a5, a6) = held
        phi, theta, psi, vx, vy, vz, p, q, r = x[3:12]
        g1, g2, g3 = self._gyro
        sphi, cphi = xp.sin(phi), xp.cos(phi)
        stheta, ctheta = xp.sin(theta), xp.cos(theta)
        spsi, cpsi = xp.sin(psi), xp.cos(psi)
        a = sphi * q + cphi * r
        cs = cphi * stheta
        if self._dragged:
            lx, ly, lz = self._drag(lx, ly, lz, sphi, cphi, stheta, ctheta, spsi, cpsi, vx, vy, vz)
        dx = [
            vx, vy, vz,
            p + a * stheta / ctheta, cphi * q - sphi * r, a / ctheta,   # Euler kinematics
            k * (cs * cpsi + sphi * spsi) + lx,                          # eq. (2), thrust axis
            k * (cs * spsi - sphi * cpsi) + ly,
            k * (cphi * ctheta) + lz,
            g1 * q * r + a4, g2 * p * r + a5, g3 * p * q + a6,          # Euler's equations
        ]
        if self._lagged:
            dx += [(c - li) * self._inv_tau for c, li in zip(commanded, lagging)]
        return xp.vector(dx)

    def _drag(self, lx, ly, lz, sphi, cphi, stheta, ctheta, spsi, cpsi, vx, vy, vz):
        """The linear accelerations plus the drag -R diag(drag) R^T v / m."""
        rot = ((ctheta * cpsi, sphi * stheta * cpsi - cphi * spsi,
                cphi * stheta * cpsi + sphi * spsi),
               (ctheta * spsi, sphi * stheta * spsi + cphi * cpsi,
                cphi * stheta * spsi - sphi * cpsi),
               (-stheta, sphi * ctheta, cphi * ctheta))
        v_body = [rot[0][i] * vx + rot[1][i] * vy + rot[2][i] * vz for i in range(3)]
        f = [kd * vb for kd, vb in zip(self._drag_per_mass, v_body)]
        return (lx - (rot[0][0] * f[0] + rot[0][1] * f[1] + rot[0][2] * f[2]),
                ly - (rot[1][0] * f[0] + rot[1][1] * f[1] + rot[1][2] * f[2]),
                lz - (rot[2][0] * f[0] + rot[2][1] * f[1] + rot[2][2] * f[2]))

    def step(self, x: Vector, held: tuple[Any, ...]) -> Vector:
        """One RK4 step of ``dt`` under held inputs."""
        return rk4(self.derivative, self.xp, x, held, self.dt)


class DecoupledPlant:
    """Eq. (5) literally: six channels driven by the virtual inputs u1..u6.

    u1..u3 are forces (N) on x, y, z; u4..u6 angular accelerations (rad/s^2) scaled by the
    channel faults (1 - rho); the gyroscopic terms use the Euler-angle rates, as printed.
    The internal state is the paper-convention state. No actuator limits.
    """

    n_inputs = 6

    def __init__(self, params: PlantParams, dt: float, xp: Backend = SCALAR) -> None:
        self.params, self.dt, self.xp = params, dt, xp
        self._gyro = params.gyro

    def from_output(self, y: Vector) -> Vector:
        return self.xp.vector(self.xp.rows(y))

    def output(self, x: Vector) -> Vector:
        return x

    def held_inputs(self, u: Vector, rho: Vector, disturbance: Vector,
                    rotor_gain: Vector | None = None, rotor_stuck: Vector | None = None
                    ) -> tuple[tuple[Value, Value, Value], tuple[Value, Value, Value]]:
        """Held inputs of eq. (5): (linear acceleration (3), angular acceleration (3))."""
        p, d = self.params, disturbance
        return ((u[0] / p.mass + d[0], u[1] / p.mass + d[1], u[2] / p.mass - p.gravity + d[2]),
                ((1.0 - rho[0]) * u[3] + d[3], (1.0 - rho[1]) * u[4] + d[4],
                 (1.0 - rho[2]) * u[5] + d[5]))

    def derivative(self, x: Vector, held: tuple[Any, ...]) -> Vector:
        _, _, _, _, _, _, vx, vy, vz, dphi, dtheta, dpsi = x
        (lx, ly, lz), (a4, a5, a6) = held
        g1, g2, g3 = self._gyro
        return self.xp.vector([vx, vy, vz, dphi, dtheta, dpsi, lx, ly, lz,
                               g1 * dtheta * dpsi + a4,                       # eq. (5)
                               g2 * dphi * dpsi + a5,
                               g3 * dphi * dtheta + a6])

    def step(self, x: Vector, held: tuple[Any, ...]) -> Vector:
        return rk4(self.derivative, self.xp, x, held, self.dt)


def rk4(f: Callable[[Vector, Any], Vector], xp: Backend, x: Vector, held: Any,
        h: float) -> Vector:
    """Classical fourth-order Runge-Kutta step of ``x' = f(x, held)``."""
    k1 = f(x, held)
    k2 = f(xp.axpy(x, 0.5 * h, k1), held)
    k3 = f(xp.axpy(x, 0.5 * h, k2), held)
    k4 = f(xp.axpy(x, h, k3), held)
    return xp.rk4_sum(x, h / 6.0, k1, k2, k3, k4)


class Plant(Protocol):
    """What the closed loop (:class:`.loop.ClosedLoop`) needs of a plant: implement it, register
    it with :func:`register_plant`, and ``plant.model: <name>`` in a scenario flies it with the
    CLI, the metrics, the figures and (for a plant of rotor lifts) the ROS nodes.

    A plant is built as ``factory(params, dt, xp)`` (:class:`PlantParams`, the step in s, the
    backend of :mod:`.backend`). ``x`` is its own state, of any form the backend can hold;
    ``y`` is the paper-convention state (12: x y z, roll pitch yaw, world velocity, Euler-angle
    rates), which is all the controllers and metrics see.
    """

    #: 4: the command is the rotor lifts L1..L4 (N); 6: the virtual inputs u1..u6 of eq. (5)
    n_inputs: int

    def from_output(self, y: Vector) -> Any:
        """The internal state of the paper-convention state ``y`` (the initial state)."""

    def output(self, x: Any) -> Vector:
        """The paper-convention state (12 components) of the internal state ``x``."""

    def held_inputs(self, command: Vector, rho: Vector, disturbance: Vector,
                    rotor_gain: Vector | None = None, rotor_stuck: Vector | None = None) -> Any:
        """The inputs held over one step: the ``command``, the channel faults ``rho`` (3, eq. 5),
        the disturbance tau + d (6: m/s^2, rad/s^2) and, where the scenario has rotor faults,
        each rotor's lift gain and stuck lift (4, NaN: not stuck)."""

    def step(self, x: Any, held: Any) -> Any:
        """The internal state one step ``dt`` later under ``held`` inputs."""


#: the plants a scenario can name in ``plant.model``
PLANTS: dict[str, Callable[..., Plant]] = {"quadrotor": QuadrotorPlant,
                                           "decoupled": DecoupledPlant}
#: plants that need an optional package, imported on first use (the core imports none of them):
#: name -> (module:Class, the package, what a missing package is refused with)
OPTIONAL_PLANTS = {"rotorpy": ("aerial_ftc.core.rotorpy_plant:RotorPyPlant", "rotorpy",
                               "the optional RotorPy plant: .venv/bin/pip install "
                               "'aerial_ftc[rotorpy]' (rotorpy==3.0.0)")}


def register_plant(name: str, factory: Callable[..., Plant]) -> None:
    """Make ``factory(params, dt, xp)`` the plant of ``plant.model: name`` (docs/architecture.md).
    The factory (a class) must say what it takes in ``n_inputs``: 4 rotor lifts or 6 virtual
    inputs."""
    if getattr(factory, "n_inputs", None) not in (4, 6):
        raise ValueError(f"plant {name!r}: n_inputs must be 4 (rotor lifts) or 6 (u1..u6 of "
                         f"eq. 5), got {getattr(factory, 'n_inputs', None)!r} "
                         "(the Plant interface, docs/architecture.md)")
    missing = [m for m in ("from_output", "output", "held_inputs", "step")
               if not callable(getattr(factory, m, None))]
    if missing:
        raise ValueError(f"plant {name!r} lacks {', '.join(missing)} (the Plant interface, "
                         "docs/architecture.md)")
    PLANTS[name] = factory


def plant_factory(model: str) -> Callable[..., Plant]:
    """The factory of ``plant.model``: a registered name (:data:`PLANTS`), or ``module:Class``,
    imported (from the Python path) and registered under that name on first use, so a scenario
    file can fly a plant of the user's own package, in every process that reads it (the CLI, the
    ROS nodes). A name of :data:`OPTIONAL_PLANTS` is imported the same way, once its package is
    installed."""
    if model in PLANTS:
        return PLANTS[model]
    target = model
    if model in OPTIONAL_PLANTS:
        target, package, needs = OPTIONAL_PLANTS[model]
        if importlib.util.find_spec(package) is None:
            raise ValueError(f"{model} needs {needs}")
    module_name, _, attribute = target.partition(":")
    if not module_name or not attribute:
        raise KeyError(model)
    try:
        factory = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f"cannot load the plant {model!r}: {exc}") from None
    register_plant(model, factory)
    return factory


def batches(model: str) -> bool:
    """Whether the plant ``model`` steps a batch of runs at once (a plant class may say
    ``batches = False``: RotorPy steps one vehicle at a time)."""
    return getattr(plant_factory(model), "batches", True)


def takes_lifts(model: str) -> bool:
    """Whether the plant ``model`` is commanded with rotor lifts (else with u1..u6 of eq. 5)."""
    return plant_factory(model).n_inputs == 4


def at_limit(lifts: ArrayLike, lift_max: Value, tolerance: float = 1e-9) -> np.ndarray:
    """Rotor saturation, the one definition every metric uses: any lift at 0 or at ``lift_max``
    (within ``tolerance``, N), per sample. ``lifts`` (T, 4) for one run, (T, 4, N) for a batch
    (``lift_max`` then a float or (N,)); returns (T,) or (T, N) bool."""
    lifts = np.asarray(lifts)
    return ((lifts <= tolerance) | (lifts >= lift_max - tolerance)).any(axis=1)
