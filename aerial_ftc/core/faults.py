"""Actuator faults: the loss of effectiveness rho(t) of a channel or a rotor (paper eq. 5, 32, 33).

Every profile is a deterministic function of time, vectorised over a 1-D array ``t`` (s); an
intermittent fault draws its switching times once, from its own random stream
(:func:`.streams.rng_for`). Channels: ``roll``, ``pitch``, ``yaw`` (rho4..rho6 of eq. (5): the
channel's input is scaled by 1 - rho) and ``rotor_1`` .. ``rotor_4`` (the rotor's lift scaled by
1 - rho, or stuck). The models and their parameters are documented in ``docs/profiles.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from . import config as cfg

ATTITUDE_CHANNELS = ("roll", "pitch", "yaw")
ROTOR_CHANNELS = ("rotor_1", "rotor_2", "rotor_3", "rotor_4")
CHANNELS = ATTITUDE_CHANNELS + ROTOR_CHANNELS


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

    def __init__(self, times: Sequence[float], values: Sequence[float]) -> None:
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
                 phase: float = 0.0) -> None:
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

    def __init__(self, start: float, stop: float, to: float, from_: float = 0.0) -> None:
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
                 stop: float | None, horizon: float, rng: np.random.Generator) -> None:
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

    def __init__(self, start: float, lift: float) -> None:
        self.start, self.lift = start, lift

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """Stuck lift (N) at ``t``, NaN before the onset; shape (T,)."""
        return np.where(t >= self.start, self.lift, np.nan)

    def changes(self) -> list[tuple[float, str]]:
        return [(self.start, f"stuck {self.lift:.1f} N")]

    def span(self) -> tuple[float, float | None]:
        return self.start, None


#: the time profile of a fault (:attr:`Fault.profile`)
Profile = Step | OffsetCosine | Ramp | Intermittent | Stuck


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

    def __init__(self, channel: str, profile: Profile) -> None:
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


def _read_step(item: Mapping, path: str, **_) -> Step:
    spath = cfg.join(path, "schedule")
    pairs = cfg.sequence(item["schedule"], spath)
    if not pairs:
        raise cfg.ConfigError(spath, "must hold at least one [t, rho] pair")
    times, values = [], []
    for k, pair in enumerate(pairs):
        ppath = cfg.join(spath, k)
        pair = cfg.sequence(pair, ppath)
        if len(pair) != 2:
            raise cfg.ConfigError(ppath, f"must be a [t, rho] pair, got {len(pair)} elements")
        time = cfg.time(pair[0], cfg.join(ppath, 0))
        if times and time < times[-1]:
            raise cfg.ConfigError(cfg.join(ppath, 0), "schedule times must be non-decreasing, "
                                  f"got {time:g} after {times[-1]:g}")
        times.append(time)
        values.append(cfg.fraction(pair[1], cfg.join(ppath, 1)))
    return Step(times, values)


def _read_offset_cosine(item: Mapping, path: str, **_) -> OffsetCosine:
    offset = cfg.fraction(item["offset"], cfg.join(path, "offset"))
    amplitude = cfg.number(item["amplitude"], cfg.join(path, "amplitude"))
    low, high = offset - abs(amplitude), offset + abs(amplitude)
    if low < 0.0 or high > 1.0:
        raise cfg.ConfigError(cfg.join(path, "amplitude"),
                              f"offset ± |amplitude| must stay in [0, 1], got [{low:g}, {high:g}]")
    return OffsetCosine(cfg.time(item["start"], cfg.join(path, "start")), offset, amplitude,
                        cfg.number(item["frequency_hz"], cfg.join(path, "frequency_hz"), low=0.0,
                                   unit="Hz"),
                        cfg.number(item.get("phase", 0.0), cfg.join(path, "phase"), unit="rad"))


def _read_ramp(item: Mapping, path: str, **_) -> Ramp:
    start = cfg.time(item["start"], cfg.join(path, "start"))
    return Ramp(start, cfg.stop_after(item["stop"], cfg.join(path, "stop"), start),
                to=cfg.fraction(item["to"], cfg.join(path, "to")),
                from_=cfg.fraction(item.get("from", 0.0), cfg.join(path, "from")))


def _read_intermittent(item: Mapping, path: str, *, horizon: float, rng: np.random.Generator,
                       **_) -> Intermittent:
    start = cfg.time(item["start"], cfg.join(path, "start"))
    stop = item.get("stop")
    return Intermittent(
        start, cfg.fraction(item["value"], cfg.join(path, "value")),
        cfg.number(item["mean_on"], cfg.join(path, "mean_on"), low=0.0, low_open=True, unit="s"),
        cfg.number(item["mean_off"], cfg.join(path, "mean_off"), low=0.0, low_open=True, unit="s"),
        stop=None if stop is None else cfg.stop_after(stop, cfg.join(path, "stop"), start),
        horizon=horizon, rng=rng)


def _read_stuck(item: Mapping, path: str, *, lift_max: float, **_) -> Stuck:
    return Stuck(cfg.time(item["start"], cfg.join(path, "start")),
                 cfg.number(item["lift"], cfg.join(path, "lift"), low=0.0, high=lift_max, unit="N"))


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
    item = cfg.mapping(item, path, required=("channel", "profile"))
    channel = cfg.choice(item["channel"], cfg.join(path, "channel"), CHANNELS)
    profile = cfg.choice(item["profile"], cfg.join(path, "profile"), tuple(_FAULT_PROFILES))
    if profile == "stuck" and channel in ATTITUDE_CHANNELS:
        raise cfg.ConfigError(cfg.join(path, "profile"),
                              f"stuck applies to rotors only: {channel} is a mix of all four "
                              "rotors and has no single lift to stick at; use rotor_1 … rotor_4")
    reader, required, optional = _FAULT_PROFILES[profile]
    cfg.mapping(item, path, allowed=("channel", "profile") + required + optional, required=required)
    return Fault(channel, reader(item, path, rng=rng, horizon=horizon, lift_max=lift_max))
