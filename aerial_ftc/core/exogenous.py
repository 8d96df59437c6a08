"""All exogenous inputs of a scenario in one bundle: faults, arm motion, external disturbance,
measurement noise, evaluated a block of times at a time for the closed loop (:mod:`.loop`).

Built once, when a scenario is read (:class:`.scenario.Scenario` holds it): every profile is a
deterministic function of time, and the noise gives each run a fresh stream
(:meth:`.noise.Noise.stream`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import config as cfg
from .arm import SwingingLink, read_arm
from .disturbance import Disturbance, read_disturbance
from .faults import ATTITUDE_CHANNELS, CHANNELS, ROTOR_CHANNELS, Fault, Stuck, read_fault
from .noise import Noise, read_noise
from .streams import FAULT_STREAM_BASE, rng_for


class Exogenous:
    """All exogenous inputs of one scenario, evaluated in blocks of time for the simulator.

    Parameters
    ----------
    faults : list of Fault
    arm : SwingingLink or None
    disturbances : list of Disturbance
    noise : Noise
    duration : float
        Scenario duration (s); open-ended windows end there.
    """

    def __init__(self, faults: Sequence[Fault], arm: SwingingLink | None,
                 disturbances: Sequence[Disturbance], noise: Noise, duration: float) -> None:
        self.faults = list(faults)
        self.arm = arm
        self.disturbances = list(disturbances)
        self.noise = noise
        self.duration = duration
        self._effectiveness = [f for f in self.faults if not isinstance(f.profile, Stuck)]
        self._stuck = [f for f in self.faults if isinstance(f.profile, Stuck)]
        self.has_rotor_faults = any(f.channel in ROTOR_CHANNELS for f in self.faults)

    @classmethod
    def from_config(cls, faults: Any, arm: Any, disturbance: Any, noise: Any, *, seed: int,
                    duration: float, mass: float, inertia: Sequence[float], gravity: float,
                    lift_max: float, path: str = "") -> Exogenous:
        """Read and check the ``faults``, ``arm``, ``disturbance`` and ``noise`` sections.

        Parameters
        ----------
        faults, arm, disturbance, noise
            Raw YAML values of those sections (None when absent).
        seed : int
            Scenario seed: noise uses stream 0, ``faults[i]`` stream 1 + i.
        duration : float
            Scenario duration (s), the horizon of intermittent faults.
        mass : float
            Vehicle mass m (kg), including the arm.
        inertia : array_like, shape (3,)
            Ix, Iy, Iz (kg·m²).
        gravity : float
            g (m/s²).
        lift_max : float
            Maximum lift of one rotor (N).
        path : str
            Prefix of the field paths in error messages.

        Raises
        ------
        ConfigError
            Naming the offending field, e.g. ``faults[1].schedule[2][1]``.
        """
        fpath = cfg.join(path, "faults")
        items = [read_fault(item, cfg.join(fpath, i), rng=rng_for(seed, FAULT_STREAM_BASE + i),
                            horizon=duration, lift_max=lift_max)
                 for i, item in enumerate(cfg.sequence(faults, fpath))]
        seen: dict[str, int] = {}
        for i, fault in enumerate(items):
            if isinstance(fault.profile, Stuck):
                if fault.channel in seen:
                    raise cfg.ConfigError(cfg.join(cfg.join(fpath, i), "profile"),
                                          f"{fault.channel} is already stuck by "
                                          f"{cfg.join(fpath, seen[fault.channel])}; "
                                          "a rotor sticks once")
                seen[fault.channel] = i
        dpath = cfg.join(path, "disturbance")
        return cls(items,
                   read_arm(arm, cfg.join(path, "arm"), vehicle_mass=mass, inertia=inertia,
                            gravity=gravity),
                   [read_disturbance(item, cfg.join(dpath, i))
                    for i, item in enumerate(cfg.sequence(disturbance, dpath))],
                   read_noise(noise, cfg.join(path, "noise"), seed=seed),
                   duration)

    def block(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Exogenous inputs at the times ``t`` (s, shape (T,)).

        Returns
        -------
        dict
            ``rho`` (T, 3): true ρ of roll, pitch, yaw, in [0, 1] (ρ4…ρ6 of eq. (5));
            ``rotor_gain`` (T, 4): lift multiplier 1 − ρ per rotor;
            ``rotor_stuck`` (T, 4): stuck lift (N), NaN where the rotor is not stuck (it then
            overrides the commanded lift and the gain);
            ``arm`` (T, 6) and ``external`` (T, 6): τ and d of eq. (5), m/s² then rad/s²;
            ``arm_angle`` (T,) and ``arm_rate`` (T,): joint angle q (rad) and rate q̇ (rad/s),
            what the arm's joint encoder reports (``sensor.joint_states``).
        """
        t = np.asarray(t, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"t must be 1-D, got shape {t.shape}")
        n = len(t)
        rho = np.zeros((n, len(CHANNELS)))
        for fault in self._effectiveness:
            # 1 − Π(1 − ρ_k), accumulated as ρ + r − ρ·r so a single item is returned exactly.
            r = fault.profile(t)
            column = rho[:, fault.index]
            rho[:, fault.index] = column + r - column * r
        stuck = np.full((n, len(ROTOR_CHANNELS)), np.nan)
        for fault in self._stuck:
            stuck[:, fault.index - len(ATTITUDE_CHANNELS)] = fault.profile(t)
        external = np.zeros((n, 6))
        for item in self.disturbances:
            external += item.evaluate(t)
        attitude = len(ATTITUDE_CHANNELS)
        joint = self.arm.angle_rates(t) if self.arm else None
        return {
            "rho": rho[:, :attitude],
            "rotor_gain": 1.0 - rho[:, attitude:],
            "rotor_stuck": stuck,
            "arm": self.arm.evaluate(t) if self.arm else np.zeros((n, 6)),
            "external": external,
            "arm_angle": joint[0] if self.arm else np.zeros(n),
            "arm_rate": joint[1] if self.arm else np.zeros(n),
        }

    def events(self) -> list[tuple[float, str]]:
        """Every change of an exogenous input, ``(time s, label)``, sorted by time."""
        events = [e for f in self.faults for e in f.events()]
        events += [e for d in self.disturbances for e in d.events()]
        if self.arm:
            events += self.arm.events()
        return sorted(events, key=lambda e: e[0])

    def windows(self) -> list[tuple[float, float, str, str]]:
        """``(t0, t1, kind, label)`` of each fault, arm motion and disturbance, sorted by t0.

        ``kind`` is ``'fault'``, ``'arm'`` or ``'disturbance'``; t1 is the duration when the
        input never ends. A fault's window runs from its onset until it is healthy for good.
        """
        windows = [w for w in (f.window(self.duration) for f in self.faults) if w is not None]
        windows += [d.window(self.duration) for d in self.disturbances]
        if self.arm:
            windows.append(self.arm.window())
        return sorted(windows, key=lambda w: w[0])
