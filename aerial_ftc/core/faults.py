"""Exogenous inputs of the plant: actuator faults, arm motion, external disturbance, noise.

Everything here is a deterministic function of time, vectorised over a 1-D array ``t`` (s), so
the simulator may evaluate any chunk of times and get the same numbers as in one call.
Randomness comes only from ``numpy.random.Generator`` objects seeded from the scenario seed,
``default_rng(SeedSequence([seed, stream]))``: stream 0 is the measurement noise, stream 1 + i
the i-th item of the ``faults`` list.

Conventions: body frame FLU (x forward, y left, z up), channels ordered
x, y, z, roll, pitch, yaw; ρ is a loss of effectiveness in [0, 1] (paper eq. 5: the channel's
input is scaled by 1 − ρ). The models and their parameters are documented in
``docs/profiles.md``.
"""

from __future__ import annotations

import inspect
import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from aerial_ftc.core.config import (ConfigError, choice, join, mapping, number, sequence,
                                    vector)

ATTITUDE_CHANNELS = ("roll", "pitch", "yaw")
ROTOR_CHANNELS = ("rotor_1", "rotor_2", "rotor_3", "rotor_4")
CHANNELS = ATTITUDE_CHANNELS + ROTOR_CHANNELS
MEASURED_STATES = ("x", "y", "z", "roll", "pitch", "yaw", "x_dot", "y_dot", "z_dot",
                   "roll_rate", "pitch_rate", "yaw_rate")
NOISE_STREAM = 0
FAULT_STREAM_BASE = 1


def rng_for(seed: int, stream: int) -> np.random.Generator:
    """The generator of one random stream of a scenario (0: noise, 1 + i: ``faults[i]``)."""
    return np.random.default_rng(np.random.SeedSequence([seed, stream]))


# --------------------------------------------------------------------------- fault profiles

class Step:
    """Piecewise-constant ρ(t) from a schedule of ``(time, rho)`` pairs (eq. (32)).

    Parameters
    ----------
    times : array_like, shape (K,)
        Switching times (s), non-decreasing, ≥ 0.
    values : array_like, shape (K,)
        ρ from each switching time on, in [0, 1]. Of equal times the last pair wins.
    """

    name = "step"

    def __init__(self, times: Sequence[float], values: Sequence[float]):
        self.times = np.asarray(times, dtype=float)
        # Index 0 is the healthy value before the first switching time.
        self._levels = np.concatenate([[0.0], np.asarray(values, dtype=float)])

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """ρ at times ``t`` (s), shape (T,)."""
        return self._levels[np.searchsorted(self.times, t, side="right")]

    def _changes(self) -> list[tuple[float, float]]:
        """``(time, new rho)`` at every time where ρ actually changes."""
        changes, level = [], 0.0
        for k, time in enumerate(self.times):
            if k + 1 < len(self.times) and self.times[k + 1] == time:
                continue  # superseded by a later pair at the same time
            if self._levels[k + 1] != level:
                level = float(self._levels[k + 1])
                changes.append((float(time), level))
        return changes

    def changes(self) -> list[tuple[float, str]]:
        return [(time, f"ρ={rho:.2f}") for time, rho in self._changes()]

    def span(self) -> tuple[float, float | None] | None:
        changes = self._changes()
        if not changes:
            return None
        return changes[0][0], (changes[-1][0] if changes[-1][1] == 0.0 else None)


class OffsetCosine:
    """ρ(t) = offset + amplitude·cos(2π·frequency_hz·t + phase) for t ≥ start, else 0 (eq. (33)).

    ``t`` is absolute time, as in eq. (33): offset 0.4, amplitude 0.15, frequency 0.15 Hz
    give 0.4 + 0.15·cos(0.3πt).

    Parameters
    ----------
    start : float
        Onset (s).
    offset, amplitude : float
        Mean and amplitude of ρ; offset ± |amplitude| must lie in [0, 1].
    frequency_hz : float
        Frequency (Hz).
    phase : float
        Phase (rad).
    """

    name = "offset_cosine"

    def __init__(self, start: float, offset: float, amplitude: float, frequency_hz: float,
                 phase: float = 0.0):
        self.start, self.offset, self.amplitude = start, offset, amplitude
        self.frequency_hz, self.phase = frequency_hz, phase

    def __call__(self, t: np.ndarray) -> np.ndarray:
        rho = self.offset + self.amplitude * np.cos(2 * np.pi * self.frequency_hz * t + self.phase)
        return np.where(t >= self.start, rho, 0.0)

    def changes(self) -> list[tuple[float, str]]:
        phase = f"{self.phase:+.2f}" if self.phase else ""
        cosine = f"cos(2π·{self.frequency_hz:g}t{phase})"
        return [(self.start, f"ρ={self.offset:.2f}{self.amplitude:+.2f}·{cosine}")]

    def span(self) -> tuple[float, float | None]:
        return self.start, None


class Ramp:
    """ρ(t): 0 before ``start``, linear from ``from_`` to ``to`` on [start, stop], ``to`` after.

    Parameters
    ----------
    start, stop : float
        Ends of the ramp (s), stop > start.
    from_, to : float
        ρ at start and from stop on, in [0, 1].
    """

    name = "ramp"

    def __init__(self, start: float, stop: float, to: float, from_: float = 0.0):
        self.start, self.stop, self.from_, self.to = start, stop, from_, to

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, (self.start, self.stop), (self.from_, self.to), left=0.0)

    def changes(self) -> list[tuple[float, str]]:
        return [(self.start, f"ρ ramp {self.from_:.2f}→{self.to:.2f} until {self.stop:g} s")]

    def span(self) -> tuple[float, float | None]:
        return self.start, (self.stop if self.to == 0.0 else None)


class Intermittent:
    """ρ(t) switching between ``value`` (on) and 0 (off) with exponential dwell times.

    On from ``start``; dwell times alternate on/off, drawn from exponential distributions of
    means ``mean_on`` and ``mean_off``. All switching times are drawn here, up to ``stop`` or,
    if it is None, up to ``horizon``; past the horizon the last drawn dwell is held.

    Parameters
    ----------
    start : float
        Onset (s).
    value : float
        ρ while on, in [0, 1].
    mean_on, mean_off : float
        Mean dwell times (s), > 0.
    stop : float or None
        Off for good from this time (s); None: never.
    horizon : float
        Time (s) up to which switching times are drawn (the scenario duration).
    rng : numpy.random.Generator
        Source of the dwell times (stream 1 + i of the scenario seed).
    """

    name = "intermittent"

    def __init__(self, start: float, value: float, mean_on: float, mean_off: float, *,
                 stop: float | None, horizon: float, rng: np.random.Generator):
        self.start, self.value, self.stop = start, value, stop
        end = horizon if stop is None else stop
        # Batches of whole on/off pairs keep the alternation aligned; the stream is
        # sequential, so the draws do not depend on the batch size.
        pairs = max(1, math.ceil((end - start) / (mean_on + mean_off)))
        means = np.tile((mean_on, mean_off), pairs)
        switches, last = [np.array([start])], start
        while last < end:
            switches.append(last + np.cumsum(rng.standard_exponential(2 * pairs) * means))
            last = switches[-1][-1]
        switches = np.concatenate(switches)
        self.switches = switches[: np.searchsorted(switches, end) + 1]

    def __call__(self, t: np.ndarray) -> np.ndarray:
        k = np.searchsorted(self.switches, t, side="right")  # odd: inside an on dwell
        on = k % 2 == 1
        if self.stop is not None:
            on &= t < self.stop
        return np.where(on, self.value, 0.0)

    def changes(self) -> list[tuple[float, str]]:
        return [(self.start, f"ρ={self.value:.2f} intermittent")]

    def span(self) -> tuple[float, float | None]:
        return self.start, self.stop


class Stuck:
    """A rotor that delivers ``lift`` (N) from ``start`` (s) on, whatever it is commanded."""

    name = "stuck"

    def __init__(self, start: float, lift: float):
        self.start, self.lift = start, lift

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Stuck lift (N) at ``t``, NaN before the onset; shape (T,)."""
        return np.where(t >= self.start, self.lift, np.nan)

    def changes(self) -> list[tuple[float, str]]:
        return [(self.start, f"stuck {self.lift:.1f} N")]

    def span(self) -> tuple[float, float | None]:
        return self.start, None


class Fault:
    """One item of the ``faults`` list: a profile applied to one channel.

    Parameters
    ----------
    channel : str
        ``roll``, ``pitch``, ``yaw`` (ρ4, ρ5, ρ6 of eq. (5)) or ``rotor_1`` … ``rotor_4``
        (lift multiplied by 1 − ρ).
    profile : Step, OffsetCosine, Ramp, Intermittent or Stuck
        ρ(t), or for :class:`Stuck` (rotors only) the stuck lift.
    """

    def __init__(self, channel: str, profile):
        self.channel = channel
        self.index = CHANNELS.index(channel)
        self.profile = profile

    def events(self) -> list[tuple[float, str]]:
        return [(time, f"{self.channel} {text}") for time, text in self.profile.changes()]

    def window(self, duration: float) -> tuple[float, float, str, str] | None:
        span = self.profile.span()
        if span is None:
            return None
        end = duration if span[1] is None else span[1]
        return span[0], end, "fault", f"{self.channel} {self.profile.name}"


def _fraction(value: Any, path: str) -> float:
    return number(value, path, low=0.0, high=1.0)


def _time(value: Any, path: str) -> float:
    return number(value, path, low=0.0, unit="s")


def _stop(value: Any, path: str, start: float) -> float:
    stop = number(value, path, unit="s")
    if stop <= start:
        raise ConfigError(path, f"must be > start ({start:g} s), got {stop:g}")
    return stop


def _read_step(item: Mapping, path: str, **_) -> Step:
    spath = join(path, "schedule")
    pairs = sequence(item["schedule"], spath)
    if not pairs:
        raise ConfigError(spath, "must hold at least one [t, rho] pair")
    times, values = [], []
    for k, pair in enumerate(pairs):
        ppath = join(spath, k)
        pair = sequence(pair, ppath)
        if len(pair) != 2:
            raise ConfigError(ppath, f"must be a [t, rho] pair, got {len(pair)} elements")
        time = _time(pair[0], join(ppath, 0))
        if times and time < times[-1]:
            raise ConfigError(join(ppath, 0), "schedule times must be non-decreasing, "
                                              f"got {time:g} after {times[-1]:g}")
        times.append(time)
        values.append(_fraction(pair[1], join(ppath, 1)))
    return Step(times, values)


def _read_offset_cosine(item: Mapping, path: str, **_) -> OffsetCosine:
    offset = _fraction(item["offset"], join(path, "offset"))
    amplitude = number(item["amplitude"], join(path, "amplitude"))
    low, high = offset - abs(amplitude), offset + abs(amplitude)
    if low < 0.0 or high > 1.0:
        raise ConfigError(join(path, "amplitude"),
                          f"offset ± |amplitude| must stay in [0, 1], got [{low:g}, {high:g}]")
    return OffsetCosine(_time(item["start"], join(path, "start")), offset, amplitude,
                        number(item["frequency_hz"], join(path, "frequency_hz"), low=0.0,
                               unit="Hz"),
                        number(item.get("phase", 0.0), join(path, "phase"), unit="rad"))


def _read_ramp(item: Mapping, path: str, **_) -> Ramp:
    start = _time(item["start"], join(path, "start"))
    return Ramp(start, _stop(item["stop"], join(path, "stop"), start),
                to=_fraction(item["to"], join(path, "to")),
                from_=_fraction(item.get("from", 0.0), join(path, "from")))


def _read_intermittent(item: Mapping, path: str, *, horizon: float, rng: np.random.Generator,
                       **_) -> Intermittent:
    start = _time(item["start"], join(path, "start"))
    stop = item.get("stop")
    return Intermittent(
        start, _fraction(item["value"], join(path, "value")),
        number(item["mean_on"], join(path, "mean_on"), low=0.0, low_open=True, unit="s"),
        number(item["mean_off"], join(path, "mean_off"), low=0.0, low_open=True, unit="s"),
        stop=None if stop is None else _stop(stop, join(path, "stop"), start),
        horizon=horizon, rng=rng)


def _read_stuck(item: Mapping, path: str, *, lift_max: float, **_) -> Stuck:
    return Stuck(_time(item["start"], join(path, "start")),
                 number(item["lift"], join(path, "lift"), low=0.0, high=lift_max, unit="N"))


# profile -> (reader, required keys, optional keys)
_FAULT_PROFILES: dict[str, tuple[Callable[..., Any], tuple[str, ...], tuple[str, ...]]] = {
    "step": (_read_step, ("schedule",), ()),
    "offset_cosine": (_read_offset_cosine, ("start", "offset", "amplitude", "frequency_hz"),
                      ("phase",)),
    "ramp": (_read_ramp, ("start", "stop", "to"), ("from",)),
    "intermittent": (_read_intermittent, ("start", "value", "mean_on", "mean_off"), ("stop",)),
    "stuck": (_read_stuck, ("start", "lift"), ()),
}


def read_fault(item: Any, path: str, *, rng: np.random.Generator, horizon: float,
               lift_max: float) -> Fault:
    """One checked item of the ``faults`` section.

    Parameters
    ----------
    item : mapping
        Raw YAML value (``channel``, ``profile`` and the profile's keys).
    path : str
        Dotted path of the item, for error messages (``faults[1]``).
    rng : numpy.random.Generator
        The item's random stream (only ``intermittent`` draws from it).
    horizon : float
        Scenario duration (s).
    lift_max : float
        Upper limit of a rotor's lift (N), bounds a stuck lift.

    Raises
    ------
    ConfigError
        Naming the offending field.
    """
    item = mapping(item, path, required=("channel", "profile"))
    channel = choice(item["channel"], join(path, "channel"), CHANNELS)
    profile = choice(item["profile"], join(path, "profile"), tuple(_FAULT_PROFILES))
    if profile == "stuck" and channel in ATTITUDE_CHANNELS:
        raise ConfigError(join(path, "profile"),
                          f"stuck applies to rotors only: {channel} is a mix of all four rotors "
                          "and has no single lift to stick at; use rotor_1 … rotor_4")
    reader, required, optional = _FAULT_PROFILES[profile]
    mapping(item, path, allowed=("channel", "profile") + required + optional, required=required)
    return Fault(channel, reader(item, path, rng=rng, horizon=horizon, lift_max=lift_max))


# --------------------------------------------------------------------------------- arm motion

class SwingingLink:
    """Disturbance of a uniform link swinging under the body (the arm motion of Section 5.2).

    The link (mass ``m_a``, length ``L``) hangs from a joint ``h`` below the vehicle's centre
    of mass and swings in the vertical plane of azimuth β from body x, with joint angle

        q(t) = A·sin²(π·f·(t − start)) on [start, stop], 0 elsewhere,

    a whole number of swings, so q and q̇ are continuous. Its centre of mass, in the body frame,
    is r_c = [r·sin q·cos β, r·sin q·sin β, −h − r·cos q] with r = L/2. With the body taken as
    the world (small-angle: attitude and body rates neglected), the link pushes on the body with
    F = −m_a·r̈_c + m_a·g_vec, g_vec = (0, 0, −g), and torques it about its centre of mass with
    τ = r_c × F − I_c·q̈·â, I_c = m_a·L²/12, â = (sin β, −cos β, 0) (the link turns about â with
    rate q̇). The vehicle's mass already carries the arm's static weight, so the disturbance is

        linear  = −m_a·r̈_c / m      (m/s²)
        angular = τ / diag(I)      (rad/s²)

    the τ1…τ3 and τ4…τ6 of eq. (5). Derivation in ``docs/profiles.md``.

    Parameters
    ----------
    vehicle_mass : float
        m (kg), including the arm.
    inertia : array_like, shape (3,)
        Ix, Iy, Iz of the vehicle (kg·m²).
    gravity : float
        g (m/s²).
    mass : float
        m_a, the link's mass (kg).
    link_length : float
        L (m).
    joint_offset : float
        h, distance of the joint below the centre of mass (m).
    azimuth_deg : float
        β, direction of the swing plane from body x towards body y (deg).
    amplitude_deg : float
        A, peak joint angle (deg).
    frequency_hz : float
        f (Hz); one swing (out and back) lasts 1/f.
    start, stop : float
        Motion window (s); f·(stop − start) is a whole number.
    """

    def __init__(self, vehicle_mass: float, inertia: Sequence[float], gravity: float, *,
                 mass: float = 0.08, link_length: float = 0.16, joint_offset: float = 0.08,
                 azimuth_deg: float = 45.0, amplitude_deg: float = 30.0,
                 frequency_hz: float = 1.0, start: float = 17.0, stop: float = 21.0):
        self.vehicle_mass = vehicle_mass
        self.inertia = np.asarray(inertia, dtype=float)
        self.gravity = gravity
        self.mass, self.link_length, self.joint_offset = mass, link_length, joint_offset
        self.amplitude = math.radians(amplitude_deg)
        self.frequency_hz, self.start, self.stop = frequency_hz, start, stop
        beta = math.radians(azimuth_deg)
        self._cos_b, self._sin_b = math.cos(beta), math.sin(beta)

    def _motion(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mask of ``t`` inside [start, stop], and q, q̇, q̈ at those times only."""
        active = (t >= self.start) & (t <= self.stop)
        w = 2 * np.pi * self.frequency_hz
        phase = w * (t[active] - self.start)
        cos, a = np.cos(phase), self.amplitude
        # sin²(wτ/2) = (1 − cos wτ)/2, differentiated twice.
        return active, a * (1 - cos) / 2, a * w * np.sin(phase) / 2, a * w * w * cos / 2

    def angle_rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q (rad), q̇ (rad/s), q̈ (rad/s²) at ``t`` (s), each of shape (T,)."""
        active, *motion = self._motion(t)
        out = np.zeros((3, len(t)))
        out[:, active] = motion
        return out[0], out[1], out[2]

    def angle(self, t: np.ndarray) -> np.ndarray:
        """Joint angle q (rad) at ``t`` (s), shape (T,)."""
        active, q, _, _ = self._motion(t)
        out = np.zeros(len(t))
        out[active] = q
        return out

    def _kinematics(self, q: np.ndarray, q_dot: np.ndarray, q_ddot: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, c = np.sin(q), np.cos(q)
        r, h = self.link_length / 2, self.joint_offset
        radial = np.stack([s * self._cos_b, s * self._sin_b, -c], axis=1)  # joint -> centre
        tangent = np.stack([c * self._cos_b, c * self._sin_b, s], axis=1)  # d(radial)/dq
        r_c = r * radial
        r_c[:, 2] -= h
        v_c = r * q_dot[:, None] * tangent
        a_c = r * (q_ddot[:, None] * tangent - (q_dot * q_dot)[:, None] * radial)
        return r_c, v_c, a_c

    def kinematics(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Link centre of mass r_c (m), ṙ_c (m/s), r̈_c (m/s²) in the body frame, each (T, 3)."""
        return self._kinematics(*self.angle_rates(t))

    @property
    def axis(self) -> np.ndarray:
        """Joint axis â (body frame), shape (3,): the link's angular velocity is q̇·â."""
        return np.array([self._sin_b, -self._cos_b, 0.0])

    @property
    def link_inertia(self) -> float:
        """I_c = m_a·L²/12 (kg·m²), about the link's centre of mass, normal to its plane."""
        return self.mass * self.link_length ** 2 / 12

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Disturbance accelerations at ``t`` (s), shape (T, 6).

        Columns x, y, z (m/s²) and roll, pitch, yaw (rad/s²): τ1…τ6 of eq. (5).
        """
        active, q, q_dot, q_ddot = self._motion(t)
        r_c, _, a_c = self._kinematics(q, q_dot, q_ddot)
        reaction = -self.mass * a_c
        fx, fy = reaction[:, 0], reaction[:, 1]
        fz = reaction[:, 2] - self.mass * self.gravity
        rx, ry, rz = r_c[:, 0], r_c[:, 1], r_c[:, 2]
        spin = self.link_inertia * q_ddot  # reaction to the link's own angular acceleration
        torque = np.stack([ry * fz - rz * fy - spin * self._sin_b,
                           rz * fx - rx * fz + spin * self._cos_b,
                           rx * fy - ry * fx], axis=1)  # r_c × F − I_c·q̈·â
        out = np.zeros((len(t), 6))
        out[active, :3] = reaction / self.vehicle_mass  # the static weight is in m already
        out[active, 3:] = torque / self.inertia
        return out

    def events(self) -> list[tuple[float, str]]:
        return [(self.start, "arm motion")]

    def window(self) -> tuple[float, float, str, str]:
        return self.start, self.stop, "arm", "arm motion"


# The constructor's keyword defaults are the config defaults (one source of truth).
_ARM_DEFAULTS = {name: p.default for name, p in inspect.signature(SwingingLink).parameters.items()
                 if p.kind is p.KEYWORD_ONLY}


def read_arm(value: Any, path: str, *, vehicle_mass: float, inertia: Sequence[float],
             gravity: float) -> SwingingLink | None:
    """The checked ``arm`` section; None (or absent) means no arm motion.

    Raises
    ------
    ConfigError
        Naming the offending field.
    """
    if value is None:
        return None
    value = mapping(value, path, allowed=("model", *_ARM_DEFAULTS), required=("model",))
    choice(value["model"], join(path, "model"), ("swinging_link",))
    raw = {**_ARM_DEFAULTS, **{k: v for k, v in value.items() if k != "model"}}

    def read(key: str, **limits: Any) -> float:
        return number(raw[key], join(path, key), **limits)

    start = read("start", low=0.0, unit="s")
    args = dict(
        mass=read("mass", low=0.0, low_open=True, unit="kg"),
        link_length=read("link_length", low=0.0, low_open=True, unit="m"),
        joint_offset=read("joint_offset", low=0.0, unit="m"),
        azimuth_deg=read("azimuth_deg", unit="deg"),
        # Beyond 90° the link would rise above its joint, into the rotors.
        amplitude_deg=read("amplitude_deg", low=0.0, high=90.0, unit="deg"),
        frequency_hz=read("frequency_hz", low=0.0, low_open=True, unit="Hz"),
        start=start,
        stop=_stop(raw["stop"], join(path, "stop"), start))
    swings = args["frequency_hz"] * (args["stop"] - start)
    if abs(swings - round(swings)) > 1e-9 * max(1.0, swings):
        raise ConfigError(join(path, "frequency_hz"),
                          "frequency_hz·(stop − start) must be a whole number of swings, so q "
                          f"and q̇ are back at 0 at stop; got {swings:g}")
    return SwingingLink(vehicle_mass, inertia, gravity, **args)


# ---------------------------------------------------------------------- external disturbance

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
                 stop: float | None = None, frequency_hz: float = 0.0, phase: float = 0.0):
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
    item = mapping(item, path, required=("type",))
    kind = choice(item["type"], join(path, "type"), tuple(_DISTURBANCE_KEYS))
    required, optional = _DISTURBANCE_KEYS[kind]
    mapping(item, path, allowed=("type",) + required + optional, required=required)
    amplitude = np.concatenate([
        vector(item.get("linear", [0.0] * 3), join(path, "linear"), 3, unit="m/s²"),
        vector(item.get("angular", [0.0] * 3), join(path, "angular"), 3, unit="rad/s²")])
    start = _time(item.get("start", 0.0), join(path, "start"))
    if kind == "gust":
        duration = number(item["duration"], join(path, "duration"), low=0.0, low_open=True,
                          unit="s")
        return Disturbance(kind, amplitude, start, start + duration)
    stop = item.get("stop")
    stop = None if stop is None else _stop(stop, join(path, "stop"), start)
    if kind == "constant":
        return Disturbance(kind, amplitude, start, stop)
    return Disturbance(kind, amplitude, start, stop,
                       frequency_hz=number(item["frequency_hz"], join(path, "frequency_hz"),
                                           low=0.0, low_open=True, unit="Hz"),
                       phase=number(item.get("phase", 0.0), join(path, "phase"), unit="rad"))


# -------------------------------------------------------------------------- measurement noise

class Noise:
    """Measurement noise on the 12 measured states, one sequential random stream.

    ``sample(a)`` then ``sample(b)`` gives the same numbers as ``sample(a + b)``.

    Parameters
    ----------
    kind : {'none', 'uniform', 'gaussian'}
        uniform: in [−scale, scale) (the paper's bounded white noise |n| < 0.015);
        gaussian: zero mean, standard deviation ``scale``.
    scale : array_like, shape (12,)
        Bound or standard deviation per state (units of the state: m, rad, m/s, rad/s), in the
        order of :data:`MEASURED_STATES`.
    clip : float or None
        Gaussian only: samples clipped to [−clip, clip] (units of the state).
    rng : numpy.random.Generator
        Stream 0 of the scenario seed.
    """

    def __init__(self, kind: str, scale: Sequence[float], rng: np.random.Generator,
                 clip: float | None = None):
        self.kind, self.clip, self.rng = kind, clip, rng
        self.scale = np.asarray(scale, dtype=float)

    @property
    def enabled(self) -> bool:
        return self.kind != "none"

    def sample(self, n: int) -> np.ndarray:
        """The next ``n`` noise samples, shape (n, 12)."""
        if self.kind == "none":
            return np.zeros((n, len(MEASURED_STATES)))
        if self.kind == "uniform":
            # Drawn as unit uniforms and scaled, so chunks of the stream line up exactly.
            return (2 * self.rng.random((n, len(MEASURED_STATES))) - 1) * self.scale
        noise = self.rng.standard_normal((n, len(MEASURED_STATES))) * self.scale
        return noise if self.clip is None else np.clip(noise, -self.clip, self.clip)


def _per_state(value: Any, path: str) -> np.ndarray:
    """A scalar (same for all 12 states) or a list of 12, each ≥ 0."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return vector(value, path, len(MEASURED_STATES), low=0.0)
    return np.full(len(MEASURED_STATES), number(value, path, low=0.0))


def read_noise(value: Any, path: str, *, seed: int) -> Noise:
    """The checked ``noise`` section (None, absent or ``{type: none}``: no noise).

    Raises
    ------
    ConfigError
        Naming the offending field.
    """
    rng = rng_for(seed, NOISE_STREAM)
    value = mapping(value if value is not None else {"type": "none"}, path, required=("type",))
    kind = choice(value["type"], join(path, "type"), ("none", "uniform", "gaussian"))
    if kind == "none":
        mapping(value, path, allowed=("type",))
        return Noise(kind, np.zeros(len(MEASURED_STATES)), rng)
    if kind == "uniform":
        mapping(value, path, allowed=("type", "bound"), required=("bound",))
        return Noise(kind, _per_state(value["bound"], join(path, "bound")), rng)
    mapping(value, path, allowed=("type", "std", "clip"), required=("std",))
    clip = value.get("clip")
    return Noise(kind, _per_state(value["std"], join(path, "std")), rng,
                 clip=None if clip is None else number(clip, join(path, "clip"), low=0.0))


# --------------------------------------------------------------------------------- the bundle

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
                 disturbances: Sequence[Disturbance], noise: Noise, duration: float):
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
                    lift_max: float, path: str = "") -> "Exogenous":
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
        fpath = join(path, "faults")
        items = [read_fault(item, join(fpath, i), rng=rng_for(seed, FAULT_STREAM_BASE + i),
                            horizon=duration, lift_max=lift_max)
                 for i, item in enumerate(sequence(faults, fpath))]
        seen: dict[str, int] = {}
        for i, fault in enumerate(items):
            if isinstance(fault.profile, Stuck):
                if fault.channel in seen:
                    raise ConfigError(join(join(fpath, i), "profile"),
                                      f"{fault.channel} is already stuck by "
                                      f"{join(fpath, seen[fault.channel])}; a rotor sticks once")
                seen[fault.channel] = i
        dpath = join(path, "disturbance")
        return cls(items,
                   read_arm(arm, join(path, "arm"), vehicle_mass=mass, inertia=inertia,
                            gravity=gravity),
                   [read_disturbance(item, join(dpath, i))
                    for i, item in enumerate(sequence(disturbance, dpath))],
                   read_noise(noise, join(path, "noise"), seed=seed),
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
            ``arm_angle`` (T,): joint angle q (rad).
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
        return {
            "rho": rho[:, :attitude],
            "rotor_gain": 1.0 - rho[:, attitude:],
            "rotor_stuck": stuck,
            "arm": self.arm.evaluate(t) if self.arm else np.zeros((n, 6)),
            "external": external,
            "arm_angle": self.arm.angle(t) if self.arm else np.zeros(n),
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
