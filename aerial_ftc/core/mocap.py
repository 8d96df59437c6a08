"""Motion capture in, the controller's state out: the estimator of the mocap bridge, and
synthetic mocap and gyro streams to test it (docs/hardware.md).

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

from .model import body_from_world, quaternion_from_euler

# --- quaternions (x, y, z, w) ----------------------------------------------------------------


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def qconj(q):
    return (-q[0], -q[1], -q[2], q[3])


def qnormalize(q):
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def qrotate(q, v):
    """v (3) rotated by q: R(q) v."""
    x, y, z, _ = qmul(qmul(q, (v[0], v[1], v[2], 0.0)), qconj(q))
    return (x, y, z)


def qangle(a, b) -> float:
    """The angle of the rotation between a and b (rad, in [0, pi])."""
    d = abs(sum(x * y for x, y in zip(a, b)))
    return 2.0 * math.acos(min(1.0, d))


def rotvec_quaternion(r):
    """The quaternion of the rotation vector r (rad)."""
    angle = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if angle < 1e-12:
        return (0.5 * r[0], 0.5 * r[1], 0.5 * r[2], 1.0)
    s = math.sin(0.5 * angle) / angle
    return (r[0] * s, r[1] * s, r[2] * s, math.cos(0.5 * angle))


#: Y-up (x, y, z) -> Z-up (x, -z, y): a +90 deg rotation about x, applied to the world and
#: to the rigid body's own axes (both defined Y-up by Motive)
def z_up(position, quaternion):
    x, y, z = position
    qx, qy, qz, qw = quaternion
    return (x, -z, y), (qx, -qz, qy, qw)


def y_up(position, quaternion):
    """Z-up -> Y-up, the inverse of :func:`z_up` (what Motive streams)."""
    x, y, z = position
    qx, qy, qz, qw = quaternion
    return (x, z, -y), (qx, qz, -qy, qw)


# --- the estimator ---------------------------------------------------------------------------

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

    def check(self):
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

    def __init__(self, config: EstimatorConfig | None = None):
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
    def pose(self, t: float, position, quaternion) -> str:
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
        self.x, self.P = _cv_step(self.x, self.P, dt, self.cfg.accel_psd, position, self.cfg.position_noise_m)
        if self.gyro_t is None:          # no gyro: the rates come from the orientations
            self._rates_from_pose(dt, q)
        self.q, self.t = q, t
        self.counts["accepted"] += 1
        return "ok"

    def gyro(self, t: float, rates):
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
    def state(self):
        """(stamp, position, quaternion, world velocity, body rates, pose variances (6),
        twist variances (6)) at the last pose's capture time + latency_s."""
        lat = self.cfg.latency_s
        position = self.x[:, 0] + lat * self.x[:, 1]
        velocity = self.x[:, 1]
        w = self.rates
        q = self.q
        if lat > 0.0:
            q = qnormalize(qmul(q, rotvec_quaternion([lat * v for v in w])))
        pvar = [float(self.P[i, 0, 0] + lat * (2 * self.P[i, 0, 1] + lat * self.P[i, 1, 1])) for i in range(3)]
        avar = [self.cfg.angle_noise_rad ** 2] * 3
        vvar = [float(self.P[i, 1, 1]) for i in range(3)]
        rvar = [self.cfg.gyro_noise_rad_s ** 2 if self.gyro_t is not None else self._pose_rate_var()] * 3
        return (self.t + lat, tuple(position.tolist()), q, tuple(velocity.tolist()), w, pvar + avar,
                vvar + rvar)

    def body_velocity(self):
        """The velocity in the body frame (the twist of nav_msgs/Odometry)."""
        return qrotate(qconj(self.q), self.x[:, 1])

    # --- internals
    def _start(self, t, position, q):
        self.t, self.q = t, q
        self.x[:, 0], self.x[:, 1] = position, 0.0
        r2 = self.cfg.position_noise_m ** 2
        self.P[:] = np.array([[r2, 0.0], [0.0, 1.0]])     # velocity unknown: 1 m/s sigma
        self.angle_measured = np.zeros(3)
        self.a[:] = 0.0
        self.Pa[:] = np.array([[self.cfg.angle_noise_rad ** 2, 0.0], [0.0, 1.0]])
        self.held = []

    def _rates_from_pose(self, dt, q):
        """Body rates without a gyro: the same constant-rate filter as the position's, per body
        axis, on the angle accumulated from the rotation between consecutive samples (for
        the small rotations between two samples, its noise is that of one orientation)."""
        rel = qmul(qconj(self.q), q)
        sign = 1.0 if rel[3] >= 0 else -1.0
        increment = np.array([2.0 * sign * v for v in rel[:3]])
        self.angle_measured = self.angle_measured + increment
        self.a, self.Pa = _cv_step(self.a, self.Pa, dt, self.cfg.angular_accel_psd, self.angle_measured,
                                   self.cfg.angle_noise_rad)
        self.rates = tuple(self.a[:, 1].tolist())

    def _pose_rate_var(self) -> float:
        return float(self.Pa[:, 1, 1].mean())

    def _jump(self, t, position, q) -> str:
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


def _cv_step(x, P, dt, psd, z, sigma):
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


# --- synthetic streams -----------------------------------------------------------------------

@dataclass
class StreamConfig:
    """A synthetic mocap and gyro (the numbers of issue 6: 120 Hz, 1 mm, 0.5 deg, 5 ms; 500 Hz,
    0.01 rad/s)."""
    mocap_hz: float = 120.0
    position_noise_m: float = 0.001
    angle_noise_rad: float = math.radians(0.5)
    latency_s: float = 0.005
    gyro_hz: float = 500.0             # 0: no gyro
    gyro_noise_rad_s: float = 0.01


class SyntheticStreams:
    """Mocap pose and gyro samples of a true trajectory (paper-convention states), with
    Gaussian noise, each delivered ``latency_s`` after its capture (gyro: no latency)."""

    def __init__(self, config: StreamConfig, seed: int = 0):
        self.cfg = config
        self.rng = np.random.default_rng(seed)

    def pose(self, y):
        """(position, quaternion) measured from the true state y."""
        c = self.cfg
        p = [y[i] + c.position_noise_m * self.rng.standard_normal() for i in range(3)]
        q = quaternion_from_euler(y[3], y[4], y[5])
        noise = rotvec_quaternion((c.angle_noise_rad * self.rng.standard_normal(3)).tolist())
        return p, qnormalize(qmul(q, noise))

    def gyro(self, y):
        _, rates = body_from_world(y)
        return [r + self.cfg.gyro_noise_rad_s * self.rng.standard_normal() for r in rates]


def sample_times(rate_hz: float, duration: float, dt: float) -> list[int]:
    """The plant steps (of dt) at which samples of a rate_hz stream are captured."""
    if rate_hz <= 0.0:
        return []
    n = int(math.floor(duration * rate_hz + 1e-9))
    return sorted({int(round(k / rate_hz / dt)) for k in range(n + 1) if round(k / rate_hz / dt) * dt < duration})


def stream_errors(truth: np.ndarray, dt: float, stream: StreamConfig, est: EstimatorConfig, seed: int,
             use_gyro: bool, until_s: float | None = None) -> dict:
    """The estimator's errors on a synthetic stream of the true states ``truth`` (T, 12, paper
    convention, every dt): each estimate, made when a pose arrives and predicted over the
    latency, against the true state at that moment. RMSEs are of the 3-D error vector (and
    per axis), after the first 1 % of samples (the filter starting); ``delay_s`` is the lag
    that best aligns the estimated velocity with the true one."""
    streams = SyntheticStreams(stream, seed)
    T = len(truth) if until_s is None else int(until_s / dt)
    lat = int(round(stream.latency_s / dt))
    poses = {k + lat: k for k in sample_times(stream.mocap_hz, T * dt, dt)}     # arrival step -> capture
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
    return {"velocity_rmse": rms(v), "velocity_rmse_axis": np.sqrt(np.mean(v[skip:] ** 2, axis=0)).tolist(),
            "rate_rmse": rms(w), "rate_rmse_axis": np.sqrt(np.mean(w[skip:] ** 2, axis=0)).tolist(),
            "position_rmse": rms(p), "delay_s": _velocity_delay(truth, lag_rows, dt)}


def _velocity_delay(truth, rows, dt) -> float:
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



# --- the closed loop: plant -> synthetic mocap (+ gyro) -> estimator -> observer + controller ---

def simulate_mocap(scenario, stream: StreamConfig | None = None, estimator: EstimatorConfig | None = None,
                   *, seed: int | None = None):
    """Fly ``scenario`` as on hardware: the plant at the scenario's dt, sampled by a synthetic
    mocap (and gyro) stream; the controller and the observer run at the mocap rate, each time a
    pose arrives, on the estimator's state, and the lifts are held until the next one. The
    scenario's own measurement noise is replaced by the stream's. Returns a RunResult."""
    from .backend import SCALAR
    from .control import make_controller
    from .model import Mixer, PlantParams, QuadrotorPlant, world_from_body
    from .observer import make_observer
    from .scenario import exogenous
    from .simulate import DIVERGED_PITCH, Status, healthy, result_from_series

    s = scenario
    if s.plant["model"] != "quadrotor":
        raise ValueError("simulate_mocap flies the quadrotor plant")
    stream = stream or StreamConfig()
    est = estimator or EstimatorConfig(position_noise_m=max(stream.position_noise_m, 1e-4),
                                       angle_noise_rad=max(stream.angle_noise_rad, 1e-4),
                                       gyro_noise_rad_s=stream.gyro_noise_rad_s, latency_s=stream.latency_s)
    dt, steps = s.dt, s.steps
    dtc = 1.0 / stream.mocap_hz
    params = PlantParams.from_runs([s.plant], SCALAR)
    plant = QuadrotorPlant(params, dt, SCALAR)
    controller = make_controller([s.controller], params, dtc, SCALAR, "quadrotor")
    observer = make_observer([s.observer], params, dtc, SCALAR, "quadrotor")
    mixer = Mixer(params, SCALAR)
    exo = exogenous(s)
    t = np.arange(steps) * dt
    block = exo.block(t)
    rows_rho, rows_dist = block["rho"].tolist(), (block["arm"] + block["external"]).tolist()
    gain, stuck = ((block["rotor_gain"].tolist(), block["rotor_stuck"].tolist()) if exo.has_rotor_faults
                   else (None, None))
    ref = s.reference.block(t)
    ref_rows = np.column_stack([ref["position"], ref["yaw"], ref["velocity"], ref["yaw_rate"]]).tolist()
    streams = SyntheticStreams(stream, s.seed if seed is None else seed)
    bridge = PoseEstimator(est)
    lat = int(round(stream.latency_s / dt))
    captures = set(sample_times(stream.mocap_hz, s.duration, dt))
    gyros = set(sample_times(stream.gyro_hz, s.duration, dt))
    pending: list = []
    lifts = [params.hover_lift] * 4
    rho_hat, d_hat, u_prev = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    out = {k: np.full((steps, n), np.nan) for k, n in (("state", 12), ("measured", 12), ("command", 4),
                                                     ("rho", 3), ("rho_hat", 3), ("d_hat", 3))}
    x = plant.from_output(s.initial_state.tolist())
    measured = None
    done = steps
    for i in range(steps):
        y = plant.output(x)
        out["state"][i] = y
        if abs(y[4]) >= DIVERGED_PITCH or not all(math.isfinite(v) for v in y):
            done = i
            break
        if i in gyros:
            bridge.gyro(i * dt, streams.gyro(y))
        if i in captures:
            pending.append((i, streams.pose(y)))
        while pending and pending[0][0] + lat <= i:
            k, (p, q) = pending.pop(0)
            bridge.pose(k * dt, p, q)
            _, position, quat, v_world, rates, _, _ = bridge.state()
            measured = world_from_body(position, quat, qrotate(qconj(quat), v_world), rates)
            cmd = controller.update(i * dt, measured, ref_rows[i], rho_hat if observer is not None else None)
            if observer is not None:
                rho_hat, d_hat = observer.update(measured, u_prev)
            lifts = list(cmd)
            u_prev = tuple(mixer.inputs(lifts)[1:])
        out["measured"][i] = measured if measured is not None else y
        out["command"][i] = lifts
        out["rho"][i] = rows_rho[i]
        out["rho_hat"][i], out["d_hat"][i] = rho_hat, d_hat
        extra = (gain[i], stuck[i]) if gain is not None else ()
        try:
            x = plant.step(x, plant.held_inputs(lifts, rows_rho[i], rows_dist[i], *extra))
        except (ValueError, OverflowError, ZeroDivisionError):
            done = i + 1
            break
    ok = healthy(out["state"][:done], np.asarray(ref_rows[:done]))
    valid = done if ok.all() else int(ok.argmin())
    status = Status.OK if valid == steps else Status.DIVERGED
    data = {k: v[:valid] for k, v in out.items() if observer is not None or k not in ("rho_hat", "d_hat")}
    reason = "" if status is Status.OK else f"the vehicle diverged at t = {valid * dt:.3f} s"
    mocap = {"mocap_hz": stream.mocap_hz, "gyro_hz": stream.gyro_hz, "latency_s": stream.latency_s,
             "estimator": bridge.counts}
    return result_from_series(s, data, valid, status, None, reason, {"mocap": mocap}, backend="mocap")


# --- rotor lifts -> normalized motor commands --------------------------------------------------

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

    def check(self):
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
