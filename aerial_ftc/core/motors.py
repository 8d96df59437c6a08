"""Rotor lifts to normalized motor commands: the static thrust curve of a rotor
(docs/hardware.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class ThrustCurve:
    """The static thrust of one rotor against its normalized command u in [0, 1]:

        L(u) = lift_max * (factor * u^2 + (1 - factor) * u)

    the model of PX4's THR_MDL_FAC (factor 0: thrust linear in the command, 1: quadratic, as
    for a command proportional to rotor speed). A lift maps to the u that makes it, clipped to
    [idle, 1]: an armed rotor never goes below ``idle``. Fit ``lift_max`` and ``factor`` on a
    thrust stand (docs/hardware.md)."""
    lift_max: float = 7.0
    factor: float = 0.8
    idle: float = 0.05

    def check(self) -> None:
        if not self.lift_max > 0.0:
            raise ValueError(f"thrust_curve.lift_max must be > 0 N, got {self.lift_max}")
        if not 0.0 <= self.factor <= 1.0:
            raise ValueError(f"thrust_curve.factor must be in [0, 1], got {self.factor}")
        if not 0.0 <= self.idle < 1.0:
            raise ValueError(f"thrust_curve.idle must be in [0, 1), got {self.idle}")

    def lift(self, u: float) -> float:
        return self.lift_max * (self.factor * u * u + (1.0 - self.factor) * u)

    def command(self, lift: float) -> float:
        """The normalized command of a lift (N), in [idle, 1]."""
        share = min(max(lift / self.lift_max, 0.0), 1.0)
        f = self.factor
        if f < 1e-9:
            u = share
        else:
            u = (-(1.0 - f) + math.sqrt((1.0 - f) ** 2 + 4.0 * f * share)) / (2.0 * f)
        return min(max(u, self.idle), 1.0)
