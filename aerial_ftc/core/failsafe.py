"""The failsafe descent: what the controller commands when it cannot trust its states.

Four equal lifts (no torque) hold whatever attitude the vehicle had when the failsafe began, and
a vehicle caught tilted then accelerates sideways for as long as it lasts: 2.6 m in 2 s in the
attacks of docs/security.md. :class:`Leveler` brings it level instead. From the last state the
controller trusted it predicts the roll and pitch with the vehicle's own model (the nominal
inertia, eq. (1)) under the torques it commands itself, and a PD law (natural frequency
``omega``, damping ``zeta``) takes that prediction to level while the yaw rate is damped; the
collective thrust is ``ratio`` x m g, a slow descent. The prediction is open loop -- the model's
errors and the disturbances are not seen -- which is why it only has to last the seconds of a
descent, and why a trusted state restarts it (:meth:`start`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .model import Mixer, PlantParams


class Leveler:
    """Lifts of a level failsafe descent, see the module docstring."""

    def __init__(self, params: PlantParams, ratio: float, omega: float = 8.0,
                 zeta: float = 1.0) -> None:
        self.mixer = Mixer(params, keep_thrust=True)
        self.weight = params.mass * params.gravity
        self.thrust = ratio * self.weight
        self.kp, self.kd = omega * omega, 2.0 * zeta * omega
        self.start([0.0] * 12)

    def set_ratio(self, ratio: float) -> None:
        """The descent's thrust, as a share of the weight."""
        self.thrust = ratio * self.weight

    def start(self, state: Sequence[float]) -> None:
        """Predict from this state on (the paper's convention: Euler angles at 3:6, their rates
        at 9:12); nothing commanded yet."""
        self.angles = [float(state[3]), float(state[4])]
        self.rates = [float(state[9]), float(state[10])]
        self.yaw_rate = float(state[11])
        self.applied = (0.0, 0.0, 0.0)

    def held(self, lifts: Sequence[float]) -> None:
        """These lifts were commanded since the state given to :meth:`start` (the law's last,
        held while no state came): the next :meth:`lifts` predicts with them."""
        self.applied = self.mixer.inputs(lifts)[1:]

    def lifts(self, elapsed: float) -> list[float]:
        """Move the prediction on by ``elapsed`` seconds under what was commanded last, then
        the lifts from now on (their angular accelerations, as the rotors can give them, are
        what the next call predicts with)."""
        for i, a in enumerate(self.applied[:2]):
            self.angles[i] += elapsed * self.rates[i] + 0.5 * elapsed * elapsed * a
            self.rates[i] += elapsed * a
        self.yaw_rate += elapsed * self.applied[2]
        roll, pitch = (-self.kp * e - self.kd * de for e, de in zip(self.angles, self.rates))
        (lifts, _) = self.mixer.allocate(self.thrust, roll, pitch, -self.kd * self.yaw_rate)
        self.applied = self.mixer.inputs(lifts)[1:]
        return [float(v) for v in lifts]

    @property
    def level(self) -> bool:
        """The prediction is level and at rest (within 0.01 rad, 0.01 rad/s)."""
        return all(abs(v) < 0.01 for v in (*self.angles, *self.rates)) and \
            math.isfinite(self.yaw_rate)
