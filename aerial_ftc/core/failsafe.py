"""The failsafe descent: what the controller commands when it cannot trust its states.

Four equal lifts (no torque) hold whatever attitude the vehicle had when the failsafe began, and
a vehicle caught tilted then accelerates sideways for as long as it lasts: 2.6 m in 2 s in the
attacks of docs/security.md. :class:`Leveler` brings it level instead. From the last state the
controller trusted it predicts the roll, pitch and vertical speed with the vehicle's own model
(the nominal mass and inertia, eq. (1)-(4)) under the lifts it commands itself, and what the
control law had learned then: the vertical acceleration the model lacks (``climb_bias``: the z
channel's bias estimate, a hover thrust off the model's, learned near hover only) and the loss
of effectiveness (``rho``). (Not the attitude channels' bias estimates: those integrate the
sliding surface through every transient and hold what the switching term leaves, not a torque
the vehicle meets; fed forward, -1.41 rad/s^2 on pitch where the observer's d-hat was -0.12,
they tipped the vehicle to 0.57 rad in the replay of docs/security.md.)

A PD law (natural frequency ``omega``, damping ``zeta``) takes the predicted attitude to level
while the yaw rate is damped, and the collective thrust takes the predicted vertical speed to a
descent at ``descent_speed``, accelerating at no more than (1 - ``ratio``) g either way: its
thrust stays within ``ratio`` and 2 - ``ratio`` times the weight, whatever the prediction and
the bias say (``ratio`` x m g while it speeds up). Without a gyro the prediction is open loop
-- what changed since the last trusted state is not seen -- which is why it only has to last the
seconds of a descent, and why a trusted state restarts it (:meth:`start`). With one
(:meth:`measured`: the body rates of a gyro that is still trusted when the poses are not) the
attitude follows the vehicle's rates, not the model's, and a torque the model lacks (the arm's,
a rotor's loss) is damped instead of tilting the vehicle: the angles are then the gyro's
integral, as an autopilot's attitude estimate is without its accelerometer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .backend import SCALAR
from .model import Mixer, PlantParams
from .rotations import euler_rates

#: the least cos(roll) cos(pitch) the thrust is divided by (a prediction tilted past 60 deg)
_LEAST_COS = 0.5


class Leveler:
    """Lifts of a level failsafe descent, see the module docstring."""

    def __init__(self, params: PlantParams, ratio: float, omega: float = 8.0,
                 zeta: float = 1.0, descent_speed: float = 0.5, speed_gain: float = 4.0) -> None:
        self.mixer = Mixer(params, keep_thrust=True)
        self.mass, self.gravity = params.mass, params.gravity
        self.kp, self.kd = omega * omega, 2.0 * zeta * omega
        self.descent_speed, self.speed_gain = descent_speed, speed_gain
        self.set_ratio(ratio)
        self.start([0.0] * 12)

    def set_ratio(self, ratio: float) -> None:
        """The descent's thrust as a share of the weight, while it speeds up: (1 - ratio) g is
        the most the failsafe accelerates the vehicle up or down."""
        self.accel_max = (1.0 - ratio) * self.gravity

    def start(self, state: Sequence[float], climb_bias: float = 0.0,
              rho: Sequence[float] | None = None) -> None:
        """Predict from this state on (the paper's convention: Euler angles at 3:6, their rates
        at 9:12, the vertical speed at 8), nothing commanded yet. ``climb_bias``: the vertical
        acceleration (m/s^2) the law estimated the model lacks; ``rho``: its loss of
        effectiveness of roll, pitch and yaw (none: the model's)."""
        self.angles = [float(state[3]), float(state[4])]
        self.rates = [float(state[9]), float(state[10])]
        self.yaw_rate = float(state[11])
        self.climb = float(state[8])
        self.climb_bias = float(climb_bias)
        self.effect = [1.0] * 3 if rho is None else [1.0 - float(r) for r in rho]
        self.applied = (0.0, 0.0, 0.0, 0.0)

    def measured(self, rates: Sequence[float]) -> None:
        """The vehicle's body rates (p, q, r; rad/s), measured now: the prediction's angle rates
        from here on are theirs (ZYX, at the predicted roll and pitch), not the model's."""
        droll, dpitch, dyaw = euler_rates(SCALAR, self.angles[0], self.angles[1],
                                          *(float(v) for v in rates))
        if all(math.isfinite(v) for v in (droll, dpitch, dyaw)):
            self.rates = [droll, dpitch]
            self.yaw_rate = dyaw

    def held(self, lifts: Sequence[float]) -> None:
        """These lifts were commanded since the state given to :meth:`start` (the law's last,
        held while no state came): the next :meth:`lifts` predicts with them."""
        self.applied = self.mixer.inputs(lifts)

    def lifts(self, elapsed: float) -> list[float]:
        """Move the prediction on by ``elapsed`` seconds under what was commanded last, then
        the lifts from now on (their thrust and angular accelerations, as the rotors can give
        them, are what the next call predicts with)."""
        thrust, *torque = self.applied
        self.climb += elapsed * (thrust * self._tilt() / self.mass - self.gravity
                                 + self.climb_bias)
        acting = [e * a for e, a in zip(self.effect, torque)]
        for i, a in enumerate(acting[:2]):
            self.angles[i] += elapsed * self.rates[i] + 0.5 * elapsed * elapsed * a
            self.rates[i] += elapsed * a
        self.yaw_rate += elapsed * acting[2]
        # within (1 -+ (1 - ratio)) m g whatever the prediction and the bias say: a failsafe
        # never climbs hard on a model it cannot check
        least, most = (self.mass * (self.gravity + a) for a in (-self.accel_max, self.accel_max))
        thrust = min(max(self.level_thrust(self.climb) / self._tilt(), least), most)
        asked = [-self.kp * e - self.kd * de for e, de in zip(self.angles, self.rates)]
        asked.append(-self.kd * self.yaw_rate)
        roll, pitch, yaw = (a / e for a, e in zip(asked, self.effect))
        (lifts, _) = self.mixer.allocate(thrust, roll, pitch, yaw)
        self.applied = self.mixer.inputs(lifts)
        return [float(v) for v in lifts]

    def _tilt(self) -> float:
        """cos(roll) cos(pitch) of the prediction: the share of the thrust that lifts (at
        least _LEAST_COS)."""
        return max(math.cos(self.angles[0]) * math.cos(self.angles[1]), _LEAST_COS)

    def level_thrust(self, climb: float = 0.0) -> float:
        """The collective thrust (N) the descent commands, level, at a predicted vertical speed
        ``climb`` (m/s): the acceleration towards the descent speed, bounded by (1 - ratio) g,
        less the law's ``climb_bias`` (before the bound on the thrust). From rest: ratio x m g
        when the model is the vehicle."""
        accel = min(max(self.speed_gain * (-self.descent_speed - climb), -self.accel_max),
                    self.accel_max)
        return self.mass * (self.gravity - self.climb_bias + accel)

    @property
    def level(self) -> bool:
        """The prediction is level and at rest (within 0.01 rad, 0.01 rad/s)."""
        return all(abs(v) < 0.01 for v in (*self.angles, *self.rates)) and \
            math.isfinite(self.yaw_rate)
