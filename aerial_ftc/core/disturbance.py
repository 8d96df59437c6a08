"""External disturbances d of eq. (5): constant, sinusoid, gust (``docs/profiles.md``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import config as cfg


class Disturbance:
    """One item of the external disturbance d (eq. (5)): ``shape(t)`` times a peak vector.

    Parameters
    ----------
    kind : {'constant', 'sinusoid', 'gust'}
        constant: 1 on [start, stop); sinusoid: sin(2π·f·(t − start) + phase) on
        [start, stop), so with phase 0 it starts without a jump; gust: (1 − cos(2π(t − start)
        /duration))/2 on [start, start + duration].
    amplitude : array_like, shape (6,)
        Linear (m/s²) then angular (rad/s²) peak, channels x y z roll pitch yaw.
    start : float
        Onset (s).
    stop : float or None
        End (s); None: never ends. For a gust, start + duration.
    frequency_hz, phase : float
        Of a sinusoid (Hz, rad).
    """

    def __init__(self, kind: str, amplitude: Sequence[float], start: float,
                 stop: float | None = None, frequency_hz: float = 0.0, phase: float = 0.0) -> None:
        self.kind, self.start, self.stop = kind, start, stop
        self.amplitude = np.asarray(amplitude, dtype=float)
        self.frequency_hz, self.phase = frequency_hz, phase

    def shape(self, t: np.ndarray) -> np.ndarray:
        """Scalar time profile at ``t`` (s), shape (T,)."""
        tau = t - self.start
        if self.kind == "constant":
            value = np.ones_like(t)
        elif self.kind == "sinusoid":
            value = np.sin(2 * np.pi * self.frequency_hz * tau + self.phase)
        else:
            value = (1 - np.cos(2 * np.pi * tau / (self.stop - self.start))) / 2
        active = t >= self.start
        if self.stop is not None:
            active &= (t <= self.stop) if self.kind == "gust" else (t < self.stop)
        return np.where(active, value, 0.0)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """d at ``t`` (s), shape (T, 6): m/s² (x, y, z), rad/s² (roll, pitch, yaw)."""
        return self.shape(t)[:, None] * self.amplitude

    def events(self) -> list[tuple[float, str]]:
        return [(self.start, f"{self.kind} disturbance")]

    def window(self, duration: float) -> tuple[float, float, str, str]:
        return (self.start, duration if self.stop is None else self.stop, "disturbance",
                f"{self.kind} disturbance")


_DISTURBANCE_KEYS = {
    "constant": ((), ("linear", "angular", "start", "stop")),
    "sinusoid": (("frequency_hz",), ("linear", "angular", "phase", "start", "stop")),
    "gust": (("start", "duration"), ("linear", "angular")),
}


def read_disturbance(item: Any, path: str) -> Disturbance:
    """One checked item of the ``disturbance`` list.

    Raises
    ------
    ConfigError
        Naming the offending field.
    """
    item = cfg.mapping(item, path, required=("type",))
    kind = cfg.choice(item["type"], cfg.join(path, "type"), tuple(_DISTURBANCE_KEYS))
    required, optional = _DISTURBANCE_KEYS[kind]
    cfg.mapping(item, path, allowed=("type",) + required + optional, required=required)
    amplitude = np.concatenate([
        cfg.vector(item.get("linear", [0.0] * 3), cfg.join(path, "linear"), 3, unit="m/s²"),
        cfg.vector(item.get("angular", [0.0] * 3), cfg.join(path, "angular"), 3, unit="rad/s²")])
    start = cfg.time(item.get("start", 0.0), cfg.join(path, "start"))
    if kind == "gust":
        duration = cfg.number(item["duration"], cfg.join(path, "duration"), low=0.0, low_open=True,
                              unit="s")
        return Disturbance(kind, amplitude, start, start + duration)
    stop = item.get("stop")
    stop = None if stop is None else cfg.stop_after(stop, cfg.join(path, "stop"), start)
    if kind == "constant":
        return Disturbance(kind, amplitude, start, stop)
    return Disturbance(kind, amplitude, start, stop,
                       frequency_hz=cfg.number(item["frequency_hz"], cfg.join(path, "frequency_hz"),
                                               low=0.0, low_open=True, unit="Hz"),
                       phase=cfg.number(item.get("phase", 0.0), cfg.join(path, "phase"),
                                        unit="rad"))
