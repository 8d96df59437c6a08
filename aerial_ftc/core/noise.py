"""Measurement noise on the 12 measured states (the paper's bounded white noise |n| < 0.015)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import config as cfg
from .streams import NOISE_STREAM, rng_for

MEASURED_STATES = ("x", "y", "z", "roll", "pitch", "yaw", "x_dot", "y_dot", "z_dot",
                   "roll_rate", "pitch_rate", "yaw_rate")


class Noise:
    """Measurement noise on the 12 measured states: a description, and a fresh random stream per
    run from :meth:`stream` (so a scenario built once gives every run the same noise).

    Parameters
    ----------
    kind : {'none', 'uniform', 'gaussian'}
        uniform: in [-scale, scale) (the paper's bounded white noise |n| < 0.015);
        gaussian: zero mean, standard deviation ``scale``.
    scale : array_like, shape (12,)
        Bound or standard deviation per state (units of the state: m, rad, m/s, rad/s), in the
        order of :data:`MEASURED_STATES`.
    seed : int
        The scenario's seed; the noise is its stream 0 (:mod:`.streams`).
    clip : float or None
        Gaussian only: samples clipped to [-clip, clip] (units of the state).
    """

    def __init__(self, kind: str, scale: Sequence[float], seed: int,
                 clip: float | None = None) -> None:
        self.kind, self.clip, self.seed = kind, clip, seed
        self.scale = np.asarray(scale, dtype=float)

    @property
    def enabled(self) -> bool:
        return self.kind != "none"

    def stream(self) -> NoiseStream:
        """The run's noise from its first sample on."""
        return NoiseStream(self, rng_for(self.seed, NOISE_STREAM))


class NoiseStream:
    """One run's noise samples, drawn in sequence: ``sample(a)`` then ``sample(b)`` gives the
    same numbers as ``sample(a + b)``."""

    def __init__(self, noise: Noise, rng: np.random.Generator) -> None:
        self.noise, self.rng = noise, rng

    def sample(self, n: int) -> np.ndarray:
        """The next ``n`` noise samples, shape (n, 12)."""
        kind, scale, shape = self.noise.kind, self.noise.scale, (n, len(MEASURED_STATES))
        if kind == "none":
            return np.zeros(shape)
        if kind == "uniform":
            # Drawn as unit uniforms and scaled, so chunks of the stream line up exactly.
            return (2 * self.rng.random(shape) - 1) * scale
        noise = self.rng.standard_normal(shape) * scale
        clip = self.noise.clip
        return noise if clip is None else np.clip(noise, -clip, clip)


def _per_state(value: Any, path: str) -> np.ndarray:
    """A scalar (same for all 12 states) or a list of 12, each ≥ 0."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return cfg.vector(value, path, len(MEASURED_STATES), low=0.0)
    return np.full(len(MEASURED_STATES), cfg.number(value, path, low=0.0))


def read_noise(value: Any, path: str, *, seed: int) -> Noise:
    """The checked ``noise`` section (None, absent or ``{type: none}``: no noise).

    Raises
    ------
    ConfigError
        Naming the offending field.
    """
    value = cfg.mapping(value if value is not None else {"type": "none"}, path, required=("type",))
    kind = cfg.choice(value["type"], cfg.join(path, "type"), ("none", "uniform", "gaussian"))
    if kind == "none":
        cfg.mapping(value, path, allowed=("type",))
        return Noise(kind, np.zeros(len(MEASURED_STATES)), seed)
    if kind == "uniform":
        cfg.mapping(value, path, allowed=("type", "bound"), required=("bound",))
        return Noise(kind, _per_state(value["bound"], cfg.join(path, "bound")), seed)
    cfg.mapping(value, path, allowed=("type", "std", "clip"), required=("std",))
    clip = value.get("clip")
    return Noise(kind, _per_state(value["std"], cfg.join(path, "std")), seed,
                 clip=None if clip is None else cfg.number(clip, cfg.join(path, "clip"), low=0.0))
