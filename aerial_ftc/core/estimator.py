"""Motion capture in, the controller's state out: the estimator of the mocap bridge
(docs/hardware.md).

A mocap system gives pose samples: position and orientation, stamped with their capture time,
at 100-360 Hz, with a little noise and a few ms of latency. The controller needs the whole
state. :class:`PoseEstimator` makes it:

- **Position and velocity:** a constant-velocity Kalman filter per world axis. The process
  noise is white acceleration of spectral density ``accel_psd`` ((m/s^2)^2/Hz), the
  measurement noise ``position_noise_m``. With the defaults at 120 Hz it settles to a
  velocity lag of about 35 ms (docs/hardware.md has the measured delay and RMSE).
- **Orientation:** as measured.
- **Body rates:** from a gyro when there is one: the latest sample, with
  ``gyro_filter_hz`` low-pass. Without one, a constant-rate Kalman filter per body axis
  (``angular_accel_psd``) runs on the angle accumulated from consecutive orientations. That
  is far noisier than a gyro, and later.
- **Health:** a sample stamped at or before the last one is dropped (out of order). A pose
  that jumps, more than ``jump_m`` from the predicted position or ``jump_rad`` from the last
  orientation (the tracker swapped rigid bodies, or lost and re-found one), is not
  differentiated. It is held back and reported; after ``recover_samples`` consistent samples
  at the new place, the filter restarts there.
- **Latency:** ``latency_s`` predicts the estimate forward from the capture time. 0 keeps
  the state at the capture time.

Conventions: positions in the world frame (ENU), quaternions (x, y, z, w) world <- body (FLU),
body rates in the body frame, as nav_msgs/Odometry carries them (REP 103). ``y_up`` converts
a Y-up stream (OptiTrack Motive's default export) to Z-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .rotations import Floats, qangle, qconj, qmul, qnormalize, rotvec_quaternion


@dataclass
class EstimatorConfig:
    accel_psd: float = 0.05            # (m/s^2)^2/Hz, white-acceleration process noise
    angular_accel_psd: float = 20.0    # (rad/s^2)^2/Hz, of the pose-only rate filter
    position_noise_m: float = 0.001
    angle_noise_rad: float = math.radians(0.5)
    gyro_noise_rad_s: float = 0.01
    gyro_filter_hz: float = 0.0        # 0: the gyro as it is
    jump_m: float = 0.15
    jump_rad: float = 0.5
    recover_samples: int = 10
    latency_s: float = 0.0

    def check(self) -> None:
        for name, low in (("accel_psd", 0.0), ("position_noise_m", 0.0), ("angle_noise_rad", 0.0),
                          ("jump_m", 0.0), ("jump_rad", 0.0)):
            if not getattr(self, name) > low:
                raise ValueError(f"{name} must be > {low:g}, got {getattr(self, name)}")
        if not self.angular_accel_psd > 0.0:
            raise ValueError(f"angular_accel_psd must be > 0, got {self.angular_accel_psd}")
        for name in ("gyro_filter_hz", "latency_s", "gyro_noise_rad_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.recover_samples < 1:
            raise ValueError(f"recover_samples must be >= 1, got {self.recover_samples}")


class PoseEstimator:
    """The state of the vehicle from pose samples (and, optionally, gyro samples)."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.cfg = config or EstimatorConfig()
        self.cfg.check()
        self.t = None                          # stamp of the last accepted pose
        self.x = np.zeros((3, 2))              # per axis: position, velocity
        self.P = np.zeros((3, 2, 2))
        self.a = np.zeros((3, 2))              # per body axis: accumulated angle, rate (pose only)
        self.Pa = np.zeros((3, 2, 2))
        self.q = (0.0, 0.0, 0.0, 1.0)
        self.rates = (0.0, 0.0, 0.0)
        self.gyro_t = None
        self.held: list = []                   # rejected samples since a jump
        self.counts = {"accepted": 0, "out_of_order": 0, "jump": 0, "recovered": 0}

    @property
    def initialized(self) -> bool:
        return self.t is not None

    # --- inputs
    def pose(self, t: float, position: Floats, quaternion: Floats) -> str:
        """One pose sample captured at t. Returns what became of it: ``init``, ``ok``,
        ``out_of_order``, ``jump`` (held back), or ``recovered`` (the filter restarted at the
        place the jump led to)."""
        q = qnormalize(quaternion)
        if self.t is None:
            self._start(t, position, q)
            return "init"
        if t <= self.t:
            self.counts["out_of_order"] += 1
            return "out_of_order"
        dt = t - self.t
        predicted = self.x[:, 0] + dt * self.x[:, 1]
        off = float(np.linalg.norm(np.asarray(position) - predicted))
        if off > self.cfg.jump_m or qangle(q, self.q) > self.cfg.jump_rad:
            return self._jump(t, position, q)
        self.held = []
        self.x, self.P = _cv_step(self.x, self.P, dt, self.cfg.accel_psd, position,
                                  self.cfg.position_noise_m)
        if self.gyro_t is None:          # no gyro: the rates come from the orientations
            self._rates_from_pose(dt, q)
        self.q, self.t = q, t
        self.counts["accepted"] += 1
        return "ok"

    def gyro(self, t: float, rates: Floats) -> None:
        """One gyro sample (body rates, rad/s) at t; from the first one on, the body rates
        come from the gyro."""
        if self.gyro_t is not None and t <= self.gyro_t:
            return
        a = self.cfg.gyro_filter_hz
        if a > 0.0 and self.gyro_t is not None:
            k = 1.0 - math.exp(-2.0 * math.pi * a * (t - self.gyro_t))
            self.rates = tuple(r + k * (g - r) for r, g in zip(self.rates, rates))
        else:
            self.rates = tuple(float(v) for v in rates)
        self.gyro_t = t

    # --- output
    def state(self) -> tuple[float, tuple[float, ...], tuple[float, ...], tuple[float, ...],
                             tuple[float, ...], list[float], list[float]]:
        """(stamp, position, quaternion, world velocity, body rates, pose variances (6),
        twist variances (6)) at the last pose's capture time + latency_s."""
        lat = self.cfg.latency_s
        position = self.x[:, 0] + lat * self.x[:, 1]
        velocity = self.x[:, 1]
        w = self.rates
        q = self.q
        if lat > 0.0:
            q = qnormalize(qmul(q, rotvec_quaternion([lat * v for v in w])))
        pvar = [float(self.P[i, 0, 0] + lat * (2 * self.P[i, 0, 1] + lat * self.P[i, 1, 1]))
                for i in range(3)]
        avar = [self.cfg.angle_noise_rad ** 2] * 3
        vvar = [float(self.P[i, 1, 1]) for i in range(3)]
        rvar = [self.cfg.gyro_noise_rad_s ** 2 if self.gyro_t is not None
                else self._pose_rate_var()] * 3
        return (self.t + lat, tuple(position.tolist()), q, tuple(velocity.tolist()), w, pvar + avar,
                vvar + rvar)

    # --- internals
    def _start(self, t: float, position: Floats, q: tuple[float, ...]) -> None:
        self.t, self.q = t, q
        self.x[:, 0], self.x[:, 1] = position, 0.0
        r2 = self.cfg.position_noise_m ** 2
        self.P[:] = np.array([[r2, 0.0], [0.0, 1.0]])     # velocity unknown: 1 m/s sigma
        self.angle_measured = np.zeros(3)
        self.a[:] = 0.0
        self.Pa[:] = np.array([[self.cfg.angle_noise_rad ** 2, 0.0], [0.0, 1.0]])
        self.held = []

    def _rates_from_pose(self, dt: float, q: tuple[float, ...]) -> None:
        """Body rates without a gyro: the same constant-rate filter as the position's, per body
        axis, on the angle accumulated from the rotation between consecutive samples (for
        the small rotations between two samples, its noise is that of one orientation)."""
        rel = qmul(qconj(self.q), q)
        sign = 1.0 if rel[3] >= 0 else -1.0
        increment = np.array([2.0 * sign * v for v in rel[:3]])
        self.angle_measured = self.angle_measured + increment
        self.a, self.Pa = _cv_step(self.a, self.Pa, dt, self.cfg.angular_accel_psd,
                                   self.angle_measured, self.cfg.angle_noise_rad)
        self.rates = tuple(self.a[:, 1].tolist())

    def _pose_rate_var(self) -> float:
        return float(self.Pa[:, 1, 1].mean())

    def _jump(self, t: float, position: Floats, q: tuple[float, ...]) -> str:
        """Hold the sample back; restart where the samples agree, after recover_samples."""
        self.counts["jump"] += 1
        if self.held:
            t0, p0, q0 = self.held[-1]
            if (np.linalg.norm(np.asarray(position) - np.asarray(p0)) > self.cfg.jump_m
                    or qangle(q, q0) > self.cfg.jump_rad):
                self.held = []                             # not consistent with each other either
        self.held.append((t, tuple(position), q))
        if len(self.held) >= self.cfg.recover_samples:
            (ta, pa, _), (tb, pb, qb) = self.held[0], self.held[-1]
            self._start(tb, pb, qb)
            if tb > ta:
                self.x[:, 1] = (np.asarray(pb) - np.asarray(pa)) / (tb - ta)
            self.counts["recovered"] += 1
            return "recovered"
        return "jump"


def _cv_step(x: np.ndarray, P: np.ndarray, dt: float, psd: float, z: Floats,
             sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """One predict + correct of a constant-velocity Kalman filter, three axes at once:
    x (3, 2) value and rate, P (3, 2, 2), white-acceleration spectral density psd,
    measurement z (3) of the value with standard deviation sigma."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = psd * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    x = x @ F.T
    P = F @ P @ F.T + Q
    S = P[:, 0, 0] + sigma ** 2                      # (3,)
    K = P[:, :, 0] / S[:, None]                      # (3, 2)
    x = x + K * (np.asarray(z, dtype=float) - x[:, 0])[:, None]
    P = P - K[:, :, None] * P[:, 0, :][:, None, :]
    return x, P
