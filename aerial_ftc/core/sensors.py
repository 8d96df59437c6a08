"""Sensors of the closed loop (:class:`.loop.Sensor`) beyond the noisy state: a synthetic motion
capture and gyro read by the mocap bridge's estimator, as on hardware (docs/hardware.md), and
the tools that measure the estimator on such streams.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .estimator import EstimatorConfig, PoseEstimator
from .loop import ClosedLoop
from .model import takes_lifts
from .rotations import (
    Floats,
    body_from_world,
    qconj,
    qmul,
    qnormalize,
    qrotate,
    quaternion_from_euler,
    rotvec_quaternion,
    world_from_body,
)


@dataclass
class StreamConfig:
    """A synthetic mocap and gyro: 120 Hz poses with 1 mm and 0.5 deg of noise, 5 ms late; a
    500 Hz gyro with 0.01 rad/s (the stream the bridge was specified for, docs/hardware.md)."""
    mocap_hz: float = 120.0
    position_noise_m: float = 0.001
    angle_noise_rad: float = math.radians(0.5)
    latency_s: float = 0.005
    gyro_hz: float = 500.0             # 0: no gyro
    gyro_noise_rad_s: float = 0.01


class SyntheticStreams:
    """Mocap pose and gyro samples of a true trajectory (paper-convention states), with
    Gaussian noise, each delivered ``latency_s`` after its capture (gyro: no latency)."""

    def __init__(self, config: StreamConfig, seed: int = 0) -> None:
        self.cfg = config
        self.rng = np.random.default_rng(seed)

    def pose(self, y: Floats) -> tuple[list[float], tuple[float, ...]]:
        """(position, quaternion) measured from the true state y."""
        c = self.cfg
        p = [y[i] + c.position_noise_m * self.rng.standard_normal() for i in range(3)]
        q = quaternion_from_euler(y[3], y[4], y[5])
        noise = rotvec_quaternion((c.angle_noise_rad * self.rng.standard_normal(3)).tolist())
        return p, qnormalize(qmul(q, noise))

    def gyro(self, y: Floats) -> list[float]:
        _, rates = body_from_world(y)
        return [r + self.cfg.gyro_noise_rad_s * self.rng.standard_normal() for r in rates]


def sample_times(rate_hz: float, duration: float, dt: float) -> list[int]:
    """The plant steps (of dt) at which samples of a rate_hz stream are captured."""
    if rate_hz <= 0.0:
        return []
    n = int(math.floor(duration * rate_hz + 1e-9))
    return sorted({int(round(k / rate_hz / dt)) for k in range(n + 1)
                   if round(k / rate_hz / dt) * dt < duration})


def stream_errors(truth: np.ndarray, dt: float, stream: StreamConfig, est: EstimatorConfig,
                  seed: int, use_gyro: bool, until_s: float | None = None) -> dict[str, Any]:
    """The estimator's errors on a synthetic stream of the true states ``truth`` (T, 12, paper
    convention, every dt): each estimate, made when a pose arrives and predicted over the
    latency, against the true state at that moment. RMSEs are of the 3-D error vector (and
    per axis), after the first 1 % of samples (the filter starting); ``delay_s`` is the lag
    that best aligns the estimated velocity with the true one."""
    streams = SyntheticStreams(stream, seed)
    T = len(truth) if until_s is None else int(until_s / dt)
    lat = int(round(stream.latency_s / dt))
    # arrival step -> capture step
    poses = {k + lat: k for k in sample_times(stream.mocap_hz, T * dt, dt)}
    gyros = set(sample_times(stream.gyro_hz, T * dt, dt)) if use_gyro else set()
    e = PoseEstimator(est)
    v_err, w_err, p_err, lag_rows = [], [], [], []
    for i in range(T):
        if i in gyros:
            e.gyro(i * dt, streams.gyro(truth[i]))
        if i in poses:
            k = poses[i]
            p, q = streams.pose(truth[k])
            e.pose(k * dt, p, q)
            t, position, _, velocity, rates, _, _ = e.state()
            j = min(T - 1, int(round(t / dt)))
            _, w_true = body_from_world(truth[j])
            v_err.append(np.subtract(velocity, truth[j, 6:9]))
            w_err.append(np.subtract(rates, w_true))
            p_err.append(np.subtract(position, truth[j, 0:3]))
            lag_rows.append((j, velocity))
    v, w, p = np.array(v_err), np.array(w_err), np.array(p_err)
    skip = max(1, len(v) // 100)          # the first samples: the filter starting
    rms = lambda a: float(np.sqrt(np.mean(np.sum(a[skip:] ** 2, axis=1))))  # noqa: E731
    return {"velocity_rmse": rms(v),
            "velocity_rmse_axis": np.sqrt(np.mean(v[skip:] ** 2, axis=0)).tolist(),
            "rate_rmse": rms(w), "rate_rmse_axis": np.sqrt(np.mean(w[skip:] ** 2, axis=0)).tolist(),
            "position_rmse": rms(p), "delay_s": _velocity_delay(truth, lag_rows, dt)}


def _velocity_delay(truth: np.ndarray, rows: list[tuple[int, Sequence[float]]],
                    dt: float) -> float:
    """The lag that best aligns the estimated velocity with the true one (s)."""
    js = np.array([j for j, _ in rows])
    est = np.array([v for _, v in rows])
    best, best_err = 0, math.inf
    for lag in range(0, 80):
        idx = np.clip(js - lag, 0, len(truth) - 1)
        err = np.mean((est - truth[idx, 6:9]) ** 2)
        if err < best_err:
            best, best_err = lag, err
    return best * dt


class MocapSensor:
    """The loop seen through motion capture (and a gyro) by the bridge's estimator: poses are
    captured at ``mocap_hz`` from the true state, delivered ``latency_s`` later, and each one
    that arrives gives the controller a new state (it runs at the mocap rate and holds its
    command in between); the gyro, at ``gyro_hz`` (0: none), feeds the body rates. The
    scenario's own measurement noise is replaced by the stream's. One run, of a plant of rotor
    lifts.

    ``estimator`` defaults to one matched to the stream (its noise figures and latency)."""

    def __init__(self, stream: StreamConfig | None = None, estimator: EstimatorConfig | None = None,
                 *, seed: int | None = None) -> None:
        self.stream = stream or StreamConfig()
        s = self.stream
        self.estimator_config = estimator or EstimatorConfig(
            position_noise_m=max(s.position_noise_m, 1e-4),
            angle_noise_rad=max(s.angle_noise_rad, 1e-4),
            gyro_noise_rad_s=s.gyro_noise_rad_s, latency_s=s.latency_s)
        self.seed = seed
        self.period = 1.0 / s.mocap_hz
        #: the body rates are the gyro's last sample, on average half its period old when a
        #: pose comes (the pose itself is predicted over its latency); without a gyro they are
        #: the estimator's, filtered, which no delay describes (docs/hardware.md)
        self.age_s = 0.5 / s.gyro_hz if s.gyro_hz > 0 else None

    def start(self, loop: ClosedLoop) -> None:
        if loop.params.batched or not takes_lifts(loop.model):
            raise ValueError("a mocap sensor flies one run of a plant of rotor lifts")
        scenario = loop.scenarios[0]
        dt, s = loop.dt, self.stream
        self.dt = dt
        self.streams = SyntheticStreams(s, scenario.seed if self.seed is None else self.seed)
        self.bridge = PoseEstimator(self.estimator_config)
        self.latency_steps = int(round(s.latency_s / dt))
        self.captures = set(sample_times(s.mocap_hz, scenario.duration, dt))
        self.gyros = set(sample_times(s.gyro_hz, scenario.duration, dt))
        self.pending: list = []

    def block(self, k0: int, n: int) -> None:
        pass

    def measure(self, k: int, truth: Floats) -> list[float] | None:
        if k in self.gyros:
            self.bridge.gyro(k * self.dt, self.streams.gyro(truth))
        if k in self.captures:
            self.pending.append((k, self.streams.pose(truth)))
        measured = None
        while self.pending and self.pending[0][0] + self.latency_steps <= k:
            captured, (p, q) = self.pending.pop(0)
            self.bridge.pose(captured * self.dt, p, q)
            _, position, quat, v_world, rates, _, _ = self.bridge.state()
            measured = world_from_body(position, quat, qrotate(qconj(quat), v_world), rates)
        return measured

    def summary(self) -> dict[str, Any]:
        """What the run's metrics record of the stream and the estimator."""
        s = self.stream
        return {"mocap_hz": s.mocap_hz, "gyro_hz": s.gyro_hz, "latency_s": s.latency_s,
                "estimator": self.bridge.counts}
