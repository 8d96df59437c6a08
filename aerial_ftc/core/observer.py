"""The adaptive fault observer (paper eq. 6-10) and the conventional baseline of [40].

Both estimate, from the measured attitude and rates and the angular accelerations u4..u6
the controller commanded, the loss of effectiveness rho of the roll, pitch and yaw channels;
the proposed observer also estimates the lumped disturbance d = tau + d of eq. (6).

Eq. (6)/(7) per channel i, with x = (angle, rate):

    angle' = rate                      (+ the exact Euler kinematics on the quadrotor)
    rate'  = (1 - rho_i) u_i + Theta_i + d_i

    observer: xhat' = A xhat + B (E - rhohat) u + eps(xhat) + L dhat + H (y - yhat)    (7)
    rhohat_i' = -2 alpha g_i e_y u_i          with G = B^T P, so g_i e_y = p * rate error  (9)
    dhat' = alpha0 * e_d / (|e_d| + Delta),  alpha0 = kappahat + nu,  kappahat' = sigma |e_d| (10)

What the paper leaves open, and what this code does (docs/method.md has the measurements):

* e_d = d - dhat is not measurable; its proxy is the rate part of e_y (the innovation a
  disturbance error drives first).
* rhohat is projected into [0, rho_max], rho_max < 1, since eq. (23) divides by 1 - rhohat.
* rhohat adapts only while |u_i| > u_min: at hover u_i ~ 0 and rho_i is unobservable, so
  adapting there would integrate noise.
* kappahat adapts only on |e_d| above a dead zone (the noise floor), and is bounded: eq. (10)
  as written grows kappahat without end under measurement noise.
* where asked (band_check_hz), rhohat may not step away from the loss the input's high band
  tells (BandCheck): there a compensated disturbance does not move with u, as it does in eq. (9).

On the quadrotor plant the rates are body rates p q r (Euler's equations, Theta = gyroscopic
terms in p q r) and the angle equation is the exact kinematics eta' = T(eta) w; on the
decoupled plant they are the Euler-angle rates of eq. (5). Discretisation: the observer runs
once per control step; :meth:`update` gets the measurement y_k and the command u_{k-1} that
acted since the previous measurement, propagates xhat by one explicit Euler step and then
adapts on the innovation y_k - xhat_k.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from . import config as cfg
from .arm import ArmModel, SwingingLink
from .backend import Backend, Component, Value, Vector, per_axis
from .model import Mixer, PlantParams, takes_lifts
from .rotations import body_rates, euler_rates, wrap_angle
from .rotorpy_plant import rate_damping as rotor_drag_damping  # arithmetic: no RotorPy import

#: Section 5.1 of the paper, plus the choices it leaves open (docs/method.md measures each).
_PAPER = {
    "alpha": 3.0,          # learning rate of eq. (9)
    "P": 15.07,            # P = p I6
    "Q": 1.0,              # Q = q I6 (eq. 8; used to check H)
    "o": 1.6,
    "chi": 3.8,
    "nu": 3.0,             # alpha0 = kappahat + nu (eq. 10)
    "sigma": 30.0,         # kappahat' = sigma |e_d|
    "H": [[5.51, 0, 0, 0.5, 0, 0], [0, 5.51, 0, 0, 0.5, 0], [0, 0, 5.51, 0, 0, 0.5],
          [0.5, 0, 0, 5.51, 0, 0], [0, 0.5, 0, 0, 5.51, 0], [0, 0, 0.5, 0, 0, 5.51]],
}
OBSERVER_DEFAULTS = {
    "adaptive": {
        **_PAPER,
        "alpha": 1.5,                   # paper: 3; with u_n = 3 (docs/method.md, observer item 5)
        "delta": 0.1,                   # smoothed sign of eq. (10); paper: 0.001, below the noise
        "rho_max": 0.9,                 # projection bound (< 1)
        "u_min": [2.0, 2.0, 2.0],       # rad/s^2, adaptation gate on |u_i|
        "normalization": 3.0,           # rad/s^2, u_n of the normalized gradient (0: off)
        "input_filter_hz": 10.0,        # Hz, one low-pass on the measurement and on u (0: off)
        "fafe": 0.05,                   # s, weight of the FAFE derivative term (0: eq. 9 alone)
        "fafe_filter_hz": 50.0,         # Hz, low-pass of that derivative
        "kappa_dead_zone": 0.05,        # rad/s, |e_d| below this does not grow kappahat
        "kappa_max": 20.0,              # rad/s^3
        "calibration_s": 2.0,           # s, the healthy start that learns each channel's gain
        "rate_damping": None,           # 1/s per axis, the body rates' damping (None: the
                                        # nominal model's, nominal_rate_damping)
        "rate_damping_scaling": "rotor_speed",  # or constant (docs/method.md, observer item 9)
        "band_check_hz": 20.0,          # Hz, the high band that checks rho-hat (0: off; on a
                                        # plant of rotor lifts only; docs/method.md item 10)
        "band_window_s": 1.0,           # s, its estimate's window
        "band_width": 0.025,            # the least half-width of the band rho-hat keeps within
        "band_informative": 0.08,       # the band applies where its estimate's std is below this
        "band_channels": ["roll", "pitch"],  # the channels it checks (yaw: item 10)
        "band_holds_d_hat": True,       # no step of d-hat (eq. 10) where the band held rho-hat
        "band_sets_gain": True,         # the healthy start's gain as the high band tells it
        "band_lowers_gain": True,       # ... and lowered by a loss it tells beyond 2 std
        "band_resettle_s": 0.15,        # s, a restart of the window is settled this long after
        "band_holds_restart": True,     # the band before a restart until it is settled
        "band_return_s": 0.3,           # s, a rho-hat above the band returns to it (0: off)
        "band_return_to": "centre",     # ... to its centre from above, or to its upper edge
        "measurement_delay_s": None,    # s, a measurement's age (None: sensor.delay_s)
    },
    "baseline": {
        **{k: _PAPER[k] for k in ("alpha", "P", "Q", "o", "chi", "H")},
        "rho_max": 0.9,
        "u_min": [2.0, 2.0, 2.0],
        "normalization": 3.0,
        "input_filter_hz": 10.0,
        "calibration_s": 0.0,
        "measurement_delay_s": None,
    },
}
OBSERVER_KINDS = ("adaptive", "baseline")
#: how the told rate_damping depends on the rotors (AdaptiveObserverConfig.rate_damping_scaling)
DAMPING_SCALINGS = ("rotor_speed", "constant")
#: s, the window of the estimate's confidence (FaultObserver.confidence)
CONFIDENCE_S = 1.0
#: the range of an input's gain the healthy start may learn (calibration_s): half to twice the
#: nominal model's
GAIN_RANGE = (0.5, 2.0)
#: a learned gain closer to 1 than this is taken as 1 (the nominal model) when the start ends
GAIN_DEAD_BAND = 0.05
#: the band check (AdaptiveObserverConfig.band_check_hz, docs/method.md observer item 10):
#: rad/s, the state-variable filter that differentiates the measured rates
BAND_SVF = 30.0
#: s, the short window that detects a change of rho (a true fault's step)
BAND_CHANGE_S = 0.05
#: a change is detected where the short and the long window differ by this many std
BAND_CHANGE_STD = 2.0
#: s, how long the two windows must differ for a change: a disturbance's step leaks into the
#: high band for about the state-variable filter's 33 ms, briefly apart and back; a loss stays
BAND_CONFIRM_S = 0.02
#: a sample whose high-passed input, squared, is above this many times the long window's mean
#: weighs as one at that bound: a disturbance's step, which the controller answers at once, is
#: a burst of a few high-leverage samples that would otherwise pull the estimate off
BAND_LEVERAGE = 4.0
#: the band's half-width in std of its estimate (at least band_width)
BAND_STD = 1.0
#: the start's gain is lowered by the band's loss beyond this many std (band_lowers_gain): a
#: loss that significant is the gain's error, not the band's noise
BAND_GAIN_STD = 2.0
#: the channels the band can check (AdaptiveObserverConfig.band_channels)
BAND_CHANNELS = ("roll", "pitch", "yaw")


def eq8_residual(h: np.ndarray, p: float, q: float, o: float, chi: float) -> np.ndarray:
    """(A - HC)^T P + P (A - HC) + P P / o + o chi^2 I + Q for the model of eq. (6), C = I.

    Zero when eq. (8) holds exactly."""
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    pm = p * np.eye(6)
    acl = a - h
    return acl.T @ pm + pm @ acl + pm @ pm / o + o * chi ** 2 * np.eye(6) + q * np.eye(6)


Axes = tuple[float, float, float]
Matrix6 = tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class NoObserverConfig:
    """``observer: {type: none}``: the controller gets no fault estimate."""

    type: ClassVar[str] = "none"


@dataclass(frozen=True)
class BaselineObserverConfig:
    """The conventional adaptive fault estimator of [40] (``type: baseline``), validated."""

    type: ClassVar[str] = "baseline"
    #: no FAFE term in [40]
    fafe: ClassVar[float] = 0.0
    fafe_filter_hz: ClassVar[float] = 50.0
    alpha: float            # learning rate of eq. (9)
    P: float                # P = p I6 (eq. 8)
    Q: float                # Q = q I6 (eq. 8)
    o: float                # eq. (8)
    chi: float              # eq. (8)
    rho_max: float          # projection bound of rho-hat (< 1: eq. 23 divides by 1 - rho-hat)
    normalization: float    # rad/s^2, u_n of the normalized gradient (0: off)
    input_filter_hz: float  # Hz, low-pass on the measurement and on u (0: off)
    u_min: Axes             # rad/s^2, rho-hat adapts only while |u_i| > u_min
    H: Matrix6              # observer gain of eq. (7)
    calibration_s: float = 0.0  # s, see AdaptiveObserverConfig
    measurement_delay_s: float | None = None    # s, see AdaptiveObserverConfig


@dataclass(frozen=True)
class AdaptiveObserverConfig:
    """The proposed adaptive fault observer (``type: adaptive``, eq. 7-10), validated."""

    type: ClassVar[str] = "adaptive"
    alpha: float
    P: float
    Q: float
    o: float
    chi: float
    rho_max: float
    normalization: float
    input_filter_hz: float
    u_min: Axes
    nu: float               # alpha0 = kappa-hat + nu (eq. 10)
    sigma: float            # kappa-hat' = sigma |e_d| (eq. 10)
    delta: float            # the smoothed sign of eq. (10)
    kappa_max: float        # rad/s^3, bound of kappa-hat
    fafe_filter_hz: float   # Hz, low-pass of the FAFE derivative
    kappa_dead_zone: float  # rad/s, |e_d| below this does not grow kappa-hat
    fafe: float             # s, weight of the FAFE derivative term (0: eq. 9 alone)
    H: Matrix6
    #: s: for this long from the start the vehicle is taken as healthy and the observer learns,
    #: per excited channel, the gain the model's input really has (an inertia the nominal model
    #: gets wrong); rho-hat, held at 0 meanwhile, is the loss against that gain after (0: off)
    calibration_s: float = 0.0
    #: 1/s per body axis: w' = ... - rate_damping * w in eq. (7), the damping of the rotation the
    #: observer is told of (rotor drag at the hubs, docs/model.md "RotorPy as the plant"); None:
    #: the damping the nominal model has (:func:`nominal_rate_damping`, resolved by
    #: :func:`make_observer`; 0 where the observer is built without a plant model)
    rate_damping: Axes | None = None
    #: ``rotor_speed``: rate_damping is the damping at hover, and it scales with the speed of the
    #: rotors that damp the axis (rotor drag, H = -k w v at each hub: roll by rotors 2 and 4,
    #: pitch by 1 and 3, yaw by all four), the speeds sqrt(L / k) of the lifts that acted;
    #: ``constant``: the damping is rate_damping whatever the rotors do (a body's own damping)
    rate_damping_scaling: str = "rotor_speed"
    #: Hz: rho-hat of eq. (9) is kept within a band around the loss of effectiveness the input's
    #: high band (above this frequency) tells, where that is informative: a disturbance, smooth,
    #: has no part there that moves with u, and cannot be read as a fault (0: off;
    #: :class:`BandCheck`, docs/method.md observer item 10; parse_observer's default is 20 on a
    #: plant of rotor lifts, as calibration_s's is 2)
    band_check_hz: float = 0.0
    band_window_s: float = 1.0      # s, the band estimate's window
    band_width: float = 0.025       # the band's least half-width
    band_informative: float = 0.08  # the band applies where its estimate's std is below this
    #: the channels the band checks (the others' rho-hat is eq. (9)'s alone)
    band_channels: tuple[str, ...] = ("roll", "pitch")
    #: where the band held rho-hat back from eq. (9)'s step, eq. (10)'s step of d-hat is held too:
    #: the innovation there is the loss rho-hat was not let follow (a true step, until the band
    #: confirms it), which d-hat would otherwise take up and give back once rho-hat is let go
    band_holds_d_hat: bool = True
    #: at the end of the healthy start (calibration_s), a checked channel's learned gain that
    #: the loss the high band tells (where informative) puts within the dead band of the model
    #: is taken as the model's: a slow torque that moves with u over the start (RotorPy's
    #: translational lift) biases eq. (9)'s gradient but not the band, and a gain learned 5.6 %
    #: high read as a false fault of as much after it
    band_sets_gain: bool = True
    #: at the end of the healthy start, a checked channel's learned gain (not taken as the
    #: model's) is lowered by the loss the high band tells against it, where informative, less
    #: BAND_GAIN_STD (2) of the band's std: g (1 - max(rho - 2 std, 0)). Never raised. A gain
    #: learned high (RotorPy's heavy vehicle, roll 0.831 where the inertia gives 0.80) is a false
    #: fault of as much for the rest of the flight; one learned low is a rho-hat below 0, kept
    #: at 0 by the projection
    band_lowers_gain: bool = True
    #: s: this long after a restart of the band's window the samples since settle it: kept alone
    #: where they tell a loss apart from the one before (a true step: the short window the
    #: restart took held its transient, which kept the band near the old loss for a second), the
    #: restart undone where they tell the loss before (a disturbance's leak that lasted past the
    #: confirmation; 0: every restart final)
    band_resettle_s: float = 0.15
    #: until a restart of the band's window is settled (band_resettle_s), the band rho-hat keeps
    #: within is the one before it wherever the new estimate is not apart from it (by
    #: BAND_CHANGE_STD) or not informative: a false restart (a disturbance's leak into the high
    #: band, as the arm's start behind 40 ms of motor lag) moves nothing, a true step, apart and
    #: informative, moves the band at once
    band_holds_restart: bool = True
    #: s: the time constant with which a rho-hat left above the band returns to its upper edge
    #: where eq. (9) is gated (0: never; never pulled up into the band). The band keeps eq. (9)
    #: from stepping away from it, but at hover a rho-hat the band had let go, as it moved for a
    #: moment (a disturbance's leak, the arm's stop), stayed where it was for seconds after the
    #: band came back. Where eq. (9) is excited it is left to eq. (9) (a lost rotor's loss)
    band_return_s: float = 0.3
    #: where band_return_s returns a rho-hat to: the band's upper edge ("edge"), or, from above
    #: it, the band's centre ("centre")
    band_return_to: str = "centre"
    #: s: the age of each measurement when it comes (the state of t - delay at t): eq. (7)'s step
    #: to it is driven by the commands that acted over that earlier interval, not by the last
    #: one, which the measurement has not yet seen (read as a loss of effectiveness otherwise,
    #: as motor lag is). None: the scenario's ``sensor.delay_s`` (make_observer's ``delays``)
    measurement_delay_s: float | None = None


ObserverConfig = NoObserverConfig | BaselineObserverConfig | AdaptiveObserverConfig


def parse_observer(value: Any, path: str, plant_model: str = "quadrotor") -> ObserverConfig:
    """Validate an ``observer`` section (a mapping with ``type``); defaults filled in.

    ``baseline`` has no disturbance estimate and no FAFE term, so their keys are refused there.
    The healthy start (``calibration_s``) and the high band's check (``band_check_hz``) are the
    adaptive observer's defaults on a plant of rotor lifts only: the decoupled plant is eq. (5)
    as printed, its model exact, for the paper's own reproduction.
    """
    v = dict(cfg.mapping(value, path))
    kind = cfg.choice(v.get("type", "none"), cfg.join(path, "type"), ("none", *OBSERVER_KINDS))
    if kind == "none":
        cfg.mapping(v, path, ("type",))
        return NoObserverConfig()
    defaults = OBSERVER_DEFAULTS[kind]
    v = cfg.mapping(v, path, ("type", *defaults))

    def get(key: str, lifts_only: bool = False, **limits: Any) -> float:
        """``key``'s value; with ``lifts_only`` its default holds on a plant of rotor lifts
        only (0, off, on the decoupled plant)."""
        default = defaults[key] if takes_lifts(plant_model) or not lifts_only else 0.0
        return cfg.number(v.get(key, default), cfg.join(path, key), **limits)

    out: dict[str, Any] = {key: get(key, low=0.0, low_open=True)
                           for key in ("alpha", "P", "Q", "o", "chi")}
    out["rho_max"] = get("rho_max", low=0.0, high=1.0, high_open=True)
    out["normalization"] = get("normalization", low=0.0, unit="rad/s^2")
    out["input_filter_hz"] = get("input_filter_hz", low=0.0, unit="Hz")
    out["calibration_s"] = get("calibration_s", lifts_only=True, low=0.0, unit="s")
    if v.get("measurement_delay_s") is not None:
        out["measurement_delay_s"] = cfg.number(v["measurement_delay_s"],
                                                cfg.join(path, "measurement_delay_s"),
                                                low=0.0, high=1.0, unit="s")
    out["u_min"] = cfg.axes(v.get("u_min", defaults["u_min"]), cfg.join(path, "u_min"), low=0.0,
                            unit="rad/s^2")
    if kind == "adaptive":
        for key in ("nu", "sigma", "delta", "kappa_max", "fafe_filter_hz"):
            out[key] = get(key, low=0.0, low_open=True)
        out["kappa_dead_zone"] = get("kappa_dead_zone", low=0.0, unit="rad/s")
        out["fafe"] = get("fafe", low=0.0, unit="s")
        if v.get("rate_damping") is not None:
            out["rate_damping"] = cfg.axes(v["rate_damping"], cfg.join(path, "rate_damping"),
                                           low=0.0, unit="1/s")
        out["band_check_hz"] = get("band_check_hz", lifts_only=True, low=0.0, unit="Hz")
        out["band_window_s"] = get("band_window_s", low=BAND_CHANGE_S, low_open=True, unit="s")
        out["band_width"] = get("band_width", low=0.0)
        out["band_resettle_s"] = get("band_resettle_s", low=0.0, high=1.0, unit="s")
        out["band_return_s"] = get("band_return_s", low=0.0, unit="s")
        if 0.0 < out["band_resettle_s"] < BAND_CHANGE_S:
            raise cfg.ConfigError(cfg.join(path, "band_resettle_s"),
                                  f"must be 0 (off) or at least {BAND_CHANGE_S:g} s, the short "
                                  "window a restart starts from (the samples since must outlast "
                                  f"it), got {out['band_resettle_s']:g}")
        out["band_informative"] = get("band_informative", low=0.0, low_open=True)
        bpath = cfg.join(path, "band_channels")
        channels = cfg.sequence(v.get("band_channels", defaults["band_channels"]), bpath)
        out["band_channels"] = tuple(cfg.choice(c, cfg.join(bpath, i), BAND_CHANNELS)
                                     for i, c in enumerate(channels))
        for key in ("band_holds_d_hat", "band_sets_gain", "band_lowers_gain",
                    "band_holds_restart"):
            out[key] = cfg.boolean(v.get(key, defaults[key]), cfg.join(path, key))
        out["band_return_to"] = cfg.choice(v.get("band_return_to", defaults["band_return_to"]),
                                           cfg.join(path, "band_return_to"), ("edge", "centre"))
        out["rate_damping_scaling"] = cfg.choice(
            v.get("rate_damping_scaling", defaults["rate_damping_scaling"]),
            cfg.join(path, "rate_damping_scaling"), DAMPING_SCALINGS)
    hpath = cfg.join(path, "H")
    rows = cfg.sequence(v.get("H", defaults["H"]), hpath)
    if len(rows) != 6:
        raise cfg.ConfigError(hpath, f"must be a 6 x 6 matrix, got {len(rows)} rows")
    h = np.array([cfg.vector(r, cfg.join(hpath, i), 6) for i, r in enumerate(rows)])
    mask = np.zeros((6, 6), bool)
    for i in range(3):
        mask[[i, i, i + 3, i + 3], [i, i + 3, i, i + 3]] = True
    if np.any(h[~mask] != 0.0):
        raise cfg.ConfigError(hpath, "may couple a channel's angle and rate only (entries (i, i), "
                              "(i, i+3), (i+3, i), (i+3, i+3)); cross-channel gains are not "
                              "supported")
    lhs = eq8_residual(h, out["P"], 0.0, out["o"], out["chi"])
    if np.linalg.eigvalsh(0.5 * (lhs + lhs.T)).max() >= 0.0:
        raise cfg.ConfigError(hpath, "with this P, o and chi, eq. (8) has no Q > 0: "
                              "(A - HC)^T P + P (A - HC) + PP/o + o chi^2 I must be negative "
                              "definite")
    out["H"] = tuple(tuple(row) for row in h.tolist())
    return (AdaptiveObserverConfig if kind == "adaptive" else BaselineObserverConfig)(**out)


def _least_squares(xp: Backend, uu: Value, uy: Value, yy: Value, n: Value) -> tuple[Value, Value]:
    """The loss of effectiveness rho of y = -rho u over a window's sums u u, u y, y y and its
    weight n, and its variance."""
    uu = xp.maximum(uu, 1e-12)
    return -uy / uu, xp.maximum(yy - uy * uy / uu, 0.0) / (xp.maximum(n, 1e-12) * uu)


class BandCheck:
    """The loss of effectiveness the high band of the input tells, per channel, and the band
    around it that rho-hat of eq. (9) keeps within (``band_check_hz``, docs/method.md observer
    item 10).

    Eq. (9) reads any part of the rate residual that moves with u as a loss of effectiveness. A
    disturbance the controller compensates (the arm's torque) moves u with it, slowly. In the
    high band only the loss moves with u: there the controller's fast switching, the noise it
    answers, is an input the disturbance does not cause. So the regression of eq. (6)'s rate
    equation, w' - u - Theta = -rho u + d, differentiated by a state-variable filter (BAND_SVF)
    and high-passed, estimates rho without d: over a window ``band_window_s``, its samples'
    leverage bounded (BAND_LEVERAGE), restarted from a short one (BAND_CHANGE_S) where the two
    have differed by more than BAND_CHANGE_STD std for BAND_CONFIRM_S (a true fault's step),
    and settled ``resettle_s`` later by the samples since (kept alone, or the restart undone).
    Where that estimate's std is below ``informative`` (per channel; 0: the channel is not
    checked), rho-hat may not move away from it by more than max(``width``, BAND_STD std);
    elsewhere (a channel the noise does not excite: yaw at hover) the band is open.
    """

    def __init__(self, xp: Backend, dt: float, hz: float, window_s: float, resettle_s: float,
                 width: Value, informative: Sequence[Value], zero: Value,
                 hold: Value = 0.0) -> None:
        self.xp, self.width = xp, width
        #: the channels some run checks (the others' band is always open)
        self.channels = [i for i, v in enumerate(informative) if np.any(np.asarray(v) > 0)]
        self.informative = [informative[i] for i in self.channels]
        self.svf, self.inv_dt = 1.0 - float(np.exp(-BAND_SVF * dt)), 1.0 / dt
        self.high = 1.0 - float(np.exp(-2.0 * np.pi * hz * dt))
        self.decay = (float(np.exp(-dt / window_s)), float(np.exp(-dt / BAND_CHANGE_S)))
        #: samples before the short window means anything
        self.warm_up = round(3.0 * BAND_CHANGE_S / dt)
        self.confirm = float(max(1, round(BAND_CONFIRM_S / dt)))   # at least a sample
        self.samples = 0
        self.w_f = None
        z = [zero for _ in self.channels]
        self.u_f, self.th_f, self.y_low, self.u_low, self.apart, self.settle = (
            list(z) for _ in range(6))
        #: per checked channel, the long window's estimate and variance before the last restart
        #: (the band while that restart is unsettled, where ``hold`` is 1)
        self.held = (list(z), list(z))
        self.hold = hold
        self.holding = bool(np.any(np.asarray(hold) > 0.0))     # some run holds
        #: samples after a restart at which the samples since settle it (band_resettle_s, 0 or at
        #: least the short window; 0: never)
        self.resettle = float(round(resettle_s / dt))
        # per window (long, short): the sums u u, u y, y y and the weight, per channel
        self.sums = [[list(z), list(z), list(z), list(z)] for _ in self.decay]
        #: per sum, per channel, since the last restart: the long window's sums before it and
        #: the short window's it took, both discounted as the long window's samples are
        self.before, self.copied = [list(z) for _ in range(4)], [list(z) for _ in range(4)]

    def update(self, rates: Sequence[Value], u: Sequence[Value], theta: Sequence[Value]) -> None:
        """One sample: the measured rates, the input u that acted over the last step and the
        known part Theta of the rate equation over it (each of the three channels)."""
        xp, a, h, n_ch = self.xp, self.svf, self.high, len(self.channels)
        rates, u, theta = ([v[i] for i in self.channels] for v in (rates, u, theta))
        if self.w_f is None:
            self.w_f = rates
        # the filter commutes with the step's difference w_k - w_k-1 = dt (u + Theta + d): its
        # output's difference is the filtered rate equation exactly, at every frequency
        w_f = [f + a * (w - f) for f, w in zip(self.w_f, rates)]
        self.u_f = [f + a * (v - f) for f, v in zip(self.u_f, u)]
        self.th_f = [f + a * (v - f) for f, v in zip(self.th_f, theta)]
        y = [(new - old) * self.inv_dt - uf - tf
             for new, old, uf, tf in zip(w_f, self.w_f, self.u_f, self.th_f)]
        self.w_f = w_f
        self.y_low = [f + h * (v - f) for f, v in zip(self.y_low, y)]
        self.u_low = [f + h * (v - f) for f, v in zip(self.u_low, self.u_f)]
        hy = [v - f for v, f in zip(y, self.y_low)]
        hu = [v - f for v, f in zip(self.u_f, self.u_low)]
        weight = [1.0] * n_ch
        if self.samples > self.warm_up:     # bounded leverage: hu^2 counts up to its bound
            luu, _, _, ln = self.sums[0]
            weight = [xp.minimum(1.0, BAND_LEVERAGE * s / xp.maximum(m, 1.0)
                                 / xp.maximum(v * v, 1e-12)) for s, m, v in zip(luu, ln, hu)]
        for (uu, uy, yy, n), b in zip(self.sums, self.decay):
            for i in range(n_ch):
                wu = weight[i] * hu[i]
                uu[i] = b * uu[i] + wu * hu[i]
                uy[i] = b * uy[i] + wu * hy[i]
                yy[i] = b * yy[i] + weight[i] * hy[i] * hy[i]
                n[i] = b * n[i] + weight[i]
        self.samples += 1
        if self.samples > self.warm_up:         # a step of rho: the long window starts again
            (long, short), (e_l, v_l), (e_s, v_s) = self.sums, self._estimate(0), self._estimate(1)
            for i in range(n_ch):
                apart = (xp.abs(e_s[i] - e_l[i])
                         > BAND_CHANGE_STD * xp.sqrt(v_s[i] + v_l[i]))
                # a change is one that lasts (a step of d leaks into the band briefly): the
                # samples apart, less those not, reach BAND_CONFIRM_S
                self.apart[i] = xp.where(apart, self.apart[i] + 1.0,
                                         xp.maximum(self.apart[i] - 1.0, 0.0))
                detected = self.apart[i] >= self.confirm
                # (most samples: no run restarts, and every select on ``detected`` below would
                # keep what it has; they are skipped, with the same result)
                found = xp.any(detected)
                if found:
                    self.apart[i] = xp.where(detected, 0.0, self.apart[i])
                    idle = self.settle[i] == 0.0        # no restart under way
                    self.settle[i] = xp.where(detected, self.resettle,
                                              xp.maximum(self.settle[i] - 1.0, 0.0))
                else:
                    self.settle[i] = xp.maximum(self.settle[i] - 1.0, 0.0)
                # band_resettle_s after it the restart is settled by the samples since: where
                # they tell a loss apart from the one before (a true step) the window keeps them
                # alone, without the step's transient the restart took from the short window
                # (high-leverage samples, the filters' memory spanning both losses); where they
                # tell the loss before (a disturbance's leak that lasted), it is undone: the
                # window is the one before with the samples since, as if never restarted
                settled = self.settle[i] == 1.0
                # the two sum-sets are only read at a settling: kept up from a restart to it
                if found or xp.any(self.settle[i] > 0.0):
                    b = self.decay[0]
                    for k in range(4):
                        self.before[k][i] = xp.where(detected, long[k][i],
                                                     self.before[k][i] * b)
                        self.copied[k][i] = xp.where(detected, short[k][i],
                                                     self.copied[k][i] * b)
                if found:
                    for k in range(4):
                        long[k][i] = xp.where(detected, short[k][i], long[k][i])
                    # the band before the first of restarts that follow each other unsettled
                    first = detected & idle
                    self.held[0][i] = xp.where(first, e_l[i], self.held[0][i])
                    self.held[1][i] = xp.where(first, v_l[i], self.held[1][i])
                    # the estimate of the sums just copied is the short window's
                    e_l[i] = xp.where(detected, e_s[i], e_l[i])
                    v_l[i] = xp.where(detected, v_s[i], v_l[i])
                if xp.any(settled):
                    since = [lk[i] - ck[i] for lk, ck in zip(long, self.copied)]
                    e_n, v_n = _least_squares(xp, *since)
                    e_b, v_b = _least_squares(xp, *(bk[i] for bk in self.before))
                    step = xp.abs(e_n - e_b) > BAND_CHANGE_STD * xp.sqrt(v_n + v_b)
                    kept = [xp.where(step, sn, bk[i] + sn) for sn, bk in zip(since, self.before)]
                    e_k, v_k = _least_squares(xp, *kept)
                    for k in range(4):
                        long[k][i] = xp.where(settled, kept[k], long[k][i])
                    e_l[i] = xp.where(settled, e_k, e_l[i])
                    v_l[i] = xp.where(settled, v_k, v_l[i])
            self.estimate = (e_l, v_l)

    def restart(self) -> None:
        """After a gap in the samples: the rate derivative starts again at the next one (the
        filters and windows are kept)."""
        self.w_f = None

    def informative_loss(self) -> list[Value]:
        """Per channel (all three), the long window's loss where it is informative, else 0."""
        return self._where_informative(lambda r, s: r)

    def informative_excess(self) -> list[Value]:
        """Per channel (all three), how far the long window's loss is above BAND_GAIN_STD of its
        std where it is informative (max(rho - BAND_GAIN_STD std, 0)), else 0."""
        return self._where_informative(
            lambda r, s: self.xp.maximum(r - BAND_GAIN_STD * s, 0.0))

    def _where_informative(self, value: Callable[[Value, Value], Value]) -> list[Value]:
        """Per channel (all three), ``value(rho, std)`` of the long window where its estimate is
        informative (std below ``informative``), else 0; 0 before the short window has filled."""
        xp, zero = self.xp, 0.0 * self.width
        out = [zero, zero, zero]
        if self.samples <= self.warm_up:
            return out
        rho, var = self.estimate
        for i, r, v, limit in zip(self.channels, rho, var, self.informative):
            s = xp.sqrt(v)
            out[i] = xp.where(s < limit, value(r, s), zero)
        return out

    def regain(self, ratios: Sequence[Value]) -> None:
        """The input's gain was multiplied by ``ratios`` (per channel, all three): the filters
        and sums are rewritten as if every past sample had been taken with the new gain (exact:
        with u' = r u, the high-passed residual is hy + (1 - r) hu), so the estimate is
        relative to the new gain. (The told damping's part of Theta, which the gain scales too,
        is not rewritten: a term in the rates, slow, that the high pass mostly removes.)"""
        for j, i in enumerate(self.channels):
            r = ratios[i]
            q = 1.0 - r
            self.y_low[j] = self.y_low[j] + q * self.u_low[j]
            self.u_low[j], self.u_f[j] = r * self.u_low[j], r * self.u_f[j]
            for uu, uy, yy, _ in (*self.sums, self.before, self.copied):
                uu[j], uy[j], yy[j] = (r * r * uu[j], r * (uy[j] + q * uu[j]),
                                       yy[j] + 2.0 * q * uy[j] + q * q * uu[j])
        if self.samples > self.warm_up:
            self.estimate = self._estimate(0)

    def _estimate(self, window: int) -> tuple[list[Value], list[Value]]:
        """Per checked channel, the least-squares rho of the window and its variance."""
        per_channel = [_least_squares(self.xp, *sums) for sums in zip(*self.sums[window])]
        return [r for r, _ in per_channel], [v for _, v in per_channel]

    def bounds(self) -> tuple[list[Value], list[Value]] | None:
        """Per channel (all three), the band (low, high) rho-hat keeps within: open (-inf, inf)
        where the estimate is not informative or the channel not checked; None before the short
        window has filled."""
        if self.samples <= self.warm_up:
            return None
        xp = self.xp
        rho, var = self.estimate            # the long window's, as update left it
        # until a restart settles, the band before it (band_holds_restart) where the new
        # estimate is not apart from that one, or not informative (a leak's, or a step not yet told)
        if self.holding and any(xp.any(s > 0.0) for s in self.settle):
            held = [(self.hold > 0.0) & (s > 0.0)
                    & ((xp.abs(r - r0) <= BAND_CHANGE_STD * xp.sqrt(v + v0))
                       | (v >= limit * limit))
                    for s, r, v, r0, v0, limit in zip(self.settle, rho, var, *self.held,
                                                      self.informative)]
            rho = [xp.where(h, r0, r) for h, r0, r in zip(held, self.held[0], rho)]
            var = [xp.where(h, v0, v) for h, v0, v in zip(held, self.held[1], var)]
        low, high = [-np.inf] * 3, [np.inf] * 3
        #: per channel, the band's centre where it is informative, else inf (bounds sets it)
        self.centre = [np.inf] * 3
        for i, r, v, limit in zip(self.channels, rho, var, self.informative):
            s = xp.sqrt(v)
            informative = s < limit
            half = xp.where(informative, xp.maximum(self.width, BAND_STD * s), np.inf)
            low[i], high[i] = r - half, r + half
            self.centre[i] = xp.where(informative, r, np.inf)
        return low, high


class FaultObserver(Component):
    """Adaptive fault observer (eq. 7-10, :class:`AdaptiveObserverConfig`), or the conventional
    adaptive fault estimator of [40] (:class:`BaselineObserverConfig`): the same observer and
    fault law, without the adaptive disturbance estimate (dhat = 0, no kappahat).

    ``FaultObserver(config, params, dt, lifts=True)`` for one run, ``FaultObserver.batch(...)``
    for a batch. ``update(y, command)`` takes the measured state (paper convention, 12
    components) and the plant command that acted since the previous sample (rotor lifts, or
    u1..u6 on the decoupled plant; None before the first): the input u of eq. (7) is the
    angular accelerations (u4, u5, u6) it asks for, by eq. (1) on rotor lifts. It returns
    ``(rhohat (3), dhat (3))``.
    """

    def _build(self, configs: list[BaselineObserverConfig | AdaptiveObserverConfig],
               params: PlantParams, dt: float, xp: Backend, *, lifts: bool = True,
               arms: Sequence[SwingingLink | None] | None = None) -> None:
        self.xp, self.dt, self.params = xp, dt, params
        # the arm as the observer believes it, for the runs whose joint state is measured: its
        # torque from the joint state is a known input (a measured disturbance)
        self.arm = None
        if arms is not None and any(a is not None for a in arms):
            links = [a if a is not None else next(b for b in arms if b is not None) for a in arms]
            self.arm = ArmModel(links, xp)
            self.arm_used = xp.param([1.0 if a is not None else 0.0 for a in arms])
        self.quadrotor = lifts
        self.mixer = Mixer(params, xp) if lifts else None
        self.estimate_disturbance = isinstance(configs[0], AdaptiveObserverConfig)

        def per_run(values: Iterable[float]) -> Value:
            return xp.param(list(values))
        # 2 alpha g_i e_y = 2 alpha p e_rate (eq. 9 with G = B^T P)
        self.rate_gain = per_run(c.alpha for c in configs) * per_run(c.P for c in configs) * 2.0
        self.rho_max = per_run(c.rho_max for c in configs)
        self.u_min = per_axis(xp, [c.u_min for c in configs])
        norm = per_run(c.normalization for c in configs)
        self.inv_un2 = xp.where(norm > 0, 1.0 / xp.maximum(norm, 1e-12) ** 2, 0.0)
        if self.estimate_disturbance:
            self.nu, self.sigma = per_run(c.nu for c in configs), per_run(c.sigma for c in configs)
            self.delta = per_run(c.delta for c in configs)
            self.kappa_dead_zone = per_run(c.kappa_dead_zone for c in configs)
            self.kappa_max = per_run(c.kappa_max for c in configs)
        self.fafe = per_run(c.fafe for c in configs)
        told = [getattr(c, "rate_damping", None) or (0.0, 0.0, 0.0) for c in configs]
        self.damped = any(any(d) for d in told)
        if self.damped:
            self.rate_damping = per_axis(xp, told)
            # 1 where the damping scales with the rotor speeds (only rotor lifts tell them)
            scaled = [float(lifts and c.rate_damping_scaling == "rotor_speed") for c in configs]
            self.damping_scales = any(scaled)
            if self.damping_scales:
                self.scaled = per_run(scaled)
                self.inv_hover_speed = 1.0 / xp.sqrt(params.hover_lift)
        # samples of the healthy start in which each channel's input gain is learned
        self.calibration_steps = per_run(round(c.calibration_s / dt) for c in configs)
        self.calibrates = any(c.calibration_s > 0 for c in configs)
        self.calibration_end = float(np.max(self.calibration_steps))     # of the last run
        self.fafe_alpha = 1.0 - np.exp(-2.0 * np.pi * per_run(c.fafe_filter_hz for c in configs)
                                       * dt)
        checked = any(getattr(c, "band_check_hz", 0.0) > 0 for c in configs)
        for key in ("input_filter_hz",
                    *(("band_check_hz", "band_window_s", "band_resettle_s") if checked else ())):
            if any(getattr(c, key) != getattr(configs[0], key) for c in configs):
                raise cfg.ConfigError(f"observer.{key}",
                                      "must be the same for every run of a batch")
        hz = configs[0].input_filter_hz
        self.in_alpha = 1.0 if hz <= 0 else 1.0 - float(np.exp(-2.0 * np.pi * hz * dt))
        # the high band's check (band_check_hz) as reset builds it, None where it is off
        self.band_args = ((configs[0].band_check_hz, configs[0].band_window_s,
                           configs[0].band_resettle_s,
                           per_run(c.band_width for c in configs),
                           # per channel, 0 where it is not checked: never informative
                           per_axis(xp, [[c.band_informative * (ch in c.band_channels)
                                          for ch in BAND_CHANNELS] for c in configs]))
                          if checked else None)
        # 1 where the band's hold of rho-hat holds d-hat too (band_holds_d_hat), per run
        self.d_held = (per_run(float(c.band_holds_d_hat) for c in configs)
                       if checked else None)
        # 1 where the band before a restart holds until it settles (band_holds_restart), per run
        self.holds_restart = (per_run(float(c.band_holds_restart) for c in configs)
                              if checked else None)
        # per run, the share of its distance a rho-hat above the band returns a step
        # (band_return_s; 0: never)
        self.band_return = (per_run(1.0 - float(np.exp(-dt / c.band_return_s))
                                    if c.band_return_s > 0 else 0.0 for c in configs)
                            if checked else None)
        self.returns = checked and any(c.band_return_s > 0 for c in configs)
        targets = {c.band_return_to for c in configs} if checked else {"edge"}
        if len(targets) > 1:
            raise cfg.ConfigError("observer.band_return_to",
                                  "must be the same for every run of a batch")
        self.to_centre = targets.pop() == "centre"
        # 1 where the start's gain is corrected by the band (band_sets_gain), per run
        self.band_gain = (per_run(float(c.band_sets_gain) for c in configs)
                          if checked else None)
        # 1 where the start's gain is lowered by the band's excess (band_lowers_gain), per run
        self.band_lowers = (per_run(float(c.band_lowers_gain) for c in configs)
                            if checked else None)
        self.confidence_alpha = 1.0 - float(np.exp(-dt / CONFIDENCE_S))
        # the rotors' lag as the observer is told of it (the nominal motor_tau): the torque that
        # acts over a step is the lag's response to the command, not the command itself
        self.lagged = bool(np.any(np.asarray(params.motor_tau) > 0.0))
        if self.lagged:
            tau = params.motor_tau
            self.lag_decay = xp.exp(-dt / tau)                   # exp(-dt / tau)
            self.lag_mean = tau / dt * (1.0 - self.lag_decay)    # the step's mean of the decay
            # lagging rotor speeds (motor_lag: speed): the lift k w^2 is not linear in the lag,
            # so the rotors are followed one by one; the step's mean of the decay squared
            self.speed_lag = params.speed_lag and self.quadrotor
            self.lag_mean2 = tau / (2.0 * dt) * (1.0 - self.lag_decay * self.lag_decay)
        # the measurement's age, as the observer is told of it: eq. (7) steps to the state of
        # t - delay, over which the commands of ``delay_steps`` + 1 periods back acted
        delays = {c.measurement_delay_s or 0.0 for c in configs}
        if len(delays) > 1:
            raise cfg.ConfigError("observer.measurement_delay_s",
                                  "must be the same for every run of a batch")
        periods = delays.pop() / dt
        self.delay_steps = int(np.floor(periods + 1e-9))
        self.delay_share = max(periods - self.delay_steps, 0.0)
        self.delayed = periods > 1e-9
        h = xp.param([np.array(c.H) for c in configs])       # (6, 6[, N])
        self.h_aa = tuple(h[i][i] for i in range(3))
        self.h_ar = tuple(h[i][i + 3] for i in range(3))
        self.h_ra = tuple(h[i + 3][i] for i in range(3))
        self.h_rr = tuple(h[i + 3][i + 3] for i in range(3))
        self.reset()

    def angular_input(self, command: Vector | None) -> tuple[Value, Value, Value]:
        """The input u of eq. (7): (u4, u5, u6) that ``command`` asks of the plant, by eq. (1)
        on rotor lifts; zero before the first command."""
        if command is None:
            zero = 0.0 * self.params.mass
            return (zero, zero, zero)
        if self.quadrotor:
            return self.mixer.inputs(command)[1:]
        return tuple(command[3:])

    def _delayed(self, command: Vector | None) -> Vector | None:
        """The command that acted over the interval the measurement's last step spans, where
        the measurement is ``measurement_delay_s`` old (= (n + f) periods): the mean of the
        commands n + 1 and n periods back, weighed f and 1 - f (eq. 1 is linear in the lifts);
        the oldest one known before the history is that long."""
        if command is None:
            return None
        history = self.commands
        history.append(command)
        del history[:-(self.delay_steps + 2)]
        older = history[max(len(history) - 2 - self.delay_steps, 0)]
        newer = history[max(len(history) - 1 - self.delay_steps, 0)]
        f = self.delay_share
        return [f * a + (1.0 - f) * b for a, b in zip(older, newer)]

    def _commanded_speeds(self, command: Vector) -> list[Value]:
        """Each rotor's speed, in sqrt N (its lift is the square), that ``command`` asks for:
        sqrt of the lift within [0, lift_max]."""
        xp, lmax = self.xp, self.params.lift_max
        return [xp.sqrt(xp.clip(c, 0.0, lmax)) for c in command]

    def _speed_lagged(self, command: Vector) -> tuple[Value, Value, Value]:
        """The input u of eq. (7) over the last step when the rotor speeds lag (motor_lag:
        speed): each rotor's speed s = sqrt(L) follows sqrt of its commanded lift exactly over
        the held step, s(t) = s_c + (s0 - s_c) e^(-t/tau), and the step's mean lift is the mean
        of s(t)^2 (eq. 1 is linear in the lifts)."""
        xp = self.xp
        target = self._commanded_speeds(command)
        if self.s_acted is None:                    # the rotors start at hover
            self.s_acted = [xp.sqrt(self.params.hover_lift) + 0.0 * c for c in target]
        gap = [a - c for a, c in zip(self.s_acted, target)]
        mean = [c * c + 2.0 * c * g * self.lag_mean + g * g * self.lag_mean2
                for c, g in zip(target, gap)]
        self.s_step = [c + g * self.lag_mean for c, g in zip(target, gap)]   # the mean speed
        self.s_acted = [c + g * self.lag_decay for c, g in zip(target, gap)]
        return self.mixer.inputs(mean)[1:]

    def _damping_factors(self, command: Vector | None) -> tuple[Value, Value, Value]:
        """Per body axis, the rotor drag's damping over the last step against hover's
        (rate_damping_scaling: rotor_speed): the mean speed, against the hover speed, of the
        rotors that damp it (roll: 2 and 4, pitch: 1 and 3, yaw: all four); the speeds of the
        lagging rotors where they lag by speed, else sqrt of the commanded lifts. 1 before the
        first command, and in the runs whose damping is constant."""
        if command is None:
            return (1.0 + 0.0 * self.scaled,) * 3
        if self.lagged and self.speed_lag:
            s1, s2, s3, s4 = self.s_step
        else:
            s1, s2, s3, s4 = self._commanded_speeds(command)
        k = self.inv_hover_speed
        factors = ((s2 + s4) * 0.5 * k, (s1 + s3) * 0.5 * k, (s1 + s2 + s3 + s4) * 0.25 * k)
        return tuple(1.0 + self.scaled * (f - 1.0) for f in factors)

    def _arm_input(self, joint: Vector | None) -> list[Value] | None:
        """The arm's angular acceleration over the last step (3, rad/s^2) from the joint state
        ``(q, q-dot)`` or ``(q, q-dot, t)``: q and q-dot of the previous joint state, q-ddot the
        mean between the two (over their stamps' interval where given, else dt). The same joint
        state again (an encoder slower than the states) keeps the last q-ddot; no joint state
        holds the last torque. None without an arm model, and before two joint states."""
        if self.arm is None:
            return None
        if joint is None:
            return self.arm_disturbance if self.joint is not None else None
        stamped = len(joint) > 2
        previous, self.joint = self.joint, tuple(joint)
        if previous is None:
            return None
        q, q_dot = previous[0], previous[1]
        interval = self.joint[2] - previous[2] if stamped and len(previous) > 2 else self.dt
        if stamped and interval <= 0.0:          # no newer joint state: hold what was known
            self.joint = previous
            return self.arm_disturbance
        q_ddot = (self.joint[1] - q_dot) / interval
        # a torque over the nominal inertia, as u is: the learned input gain applies to it too
        self.arm_disturbance = [a * g * self.arm_used for a, g in
                                zip(self.arm.disturbance(self.xp, q, q_dot, q_ddot)[3:],
                                    self.input_gain)]
        return self.arm_disturbance

    def reset(self) -> None:
        zero = 0.0 * self.params.mass
        self.u_acted = [zero, zero, zero]     # angular acceleration the lagging rotors give
        self.rho_hat = [zero, zero, zero]
        #: per channel, the gain of the input as learned over the healthy start (1: as modelled)
        self.input_gain = [zero + 1.0, zero + 1.0, zero + 1.0]
        self.samples = 0
        self.d_hat = [zero, zero, zero]
        self.kappa_hat = [zero, zero, zero]
        #: per channel, in [0, 1]: the share of the last CONFIDENCE_S in which rho_hat adapted
        #: (the channel excited past u_min); below 0.5 the estimate is not identifiable
        self.confidence = [zero, zero, zero]
        #: the high band's check of rho-hat (band_check_hz), None where it is off
        self.band = (BandCheck(self.xp, self.dt, *self.band_args, zero, self.holds_restart)
                     if self.band_args is not None else None)
        self.restart()

    def restart(self) -> None:
        """After a gap in the samples (states that could not be trusted were left out): the
        next sample starts the prediction of eq. (7) again from its measurement, as the first
        one does, and every filter of the sample stream with it; the estimates (rho-hat, d-hat,
        kappa-hat, the learned input gain, the confidence, the high band's windows) are kept.
        Stepping on across the gap would read the motion of its whole length as one step's
        innovation, a fault and a disturbance that are not there."""
        zero = 0.0 * self.params.mass
        self.s_acted = None     # motor_lag speed: each rotor's speed, sqrt of its lift (sqrt N)
        self.commands: list = []    # the last commands, newest last (measurement_delay_s)
        self.x_hat = None       # (angles, rates) estimate
        self.de_w = [zero, zero, zero]   # filtered derivative of the rate innovation (FAFE)
        self.innovation = None  # y - yhat at the previous step
        self.y_f = self.u_f = None      # the input filter's (in_alpha)
        self.joint = None       # the arm's (q, q-dot) at the previous sample
        self.k_f = None         # the measured arm disturbance, low-passed as u is
        self.f_f = None         # the rotor drag's damping factors, low-passed as u is
        #: the arm's angular acceleration (3, rad/s^2) the joint state explains, over the last step
        self.arm_disturbance = [zero, zero, zero]
        if self.band is not None:
            self.band.restart()

    def _end_start(self, ends: Value) -> None:
        """The healthy start ends (where ``ends`` is 1): a learned gain within GAIN_DEAD_BAND
        of the model is taken as the model, and so is one the high band's loss, where it is
        informative, puts within it (band_sets_gain); the band's sums rewritten for the new
        gains, so its estimate is relative to them as rho-hat is."""
        xp, old = self.xp, self.input_gain
        model = [xp.abs(g - 1.0) < GAIN_DEAD_BAND for g in old]
        if self.band is not None:
            # the band may only take a gain back to the model's: one it puts within the dead
            # band is the model (a slow torque moved the start's gradient); elsewhere the gain
            # eq. (9) learned stands (an inertia really off the model's, as realistic_heavy's:
            # corrected by the band, its arm error rose 0.094 -> 0.107)
            told = self.band.informative_loss()
            model = [m | ((self.band_gain > 0.0) & (xp.abs(g * (1.0 - r) - 1.0) < GAIN_DEAD_BAND))
                     for m, g, r in zip(model, old, told)]
        gains = [xp.where((ends > 0.0) & m, 1.0 + 0.0 * g, g) for g, m in zip(old, model)]
        if self.band is not None:
            # item 17: a gain the band, where informative, tells a loss against beyond
            # BAND_GAIN_STD of its std is lowered by that excess (band_lowers_gain). Never
            # raised: a gain learned high reads as a false fault for the rest of the flight, one
            # learned low as a rho-hat below 0, which the projection keeps at 0 (a true loss
            # then reads that much less)
            excess = [xp.where(m, 0.0, e) for m, e in zip(model, self.band.informative_excess())]
            lowered = [(ends > 0.0) & (self.band_lowers > 0.0) & (e > 0.0) for e in excess]
            gains = [xp.where(low, g * (1.0 - e), g) for g, e, low in zip(gains, excess, lowered)]
            # the band's sums rewritten for the new gains (the snap alone, without
            # band_sets_gain, as before)
            self.band.regain([xp.where((self.band_gain > 0.0) | low, new / g, 1.0)
                              for new, g, low in zip(gains, old, lowered)])
        self.input_gain = gains

    def _measured(self, y: Vector) -> tuple[tuple[Value, Value, Value], tuple[Value, Value, Value]]:
        """(angles, rates) of the attitude subsystem: body rates on the quadrotor."""
        angles = (y[3], y[4], y[5])
        if self.quadrotor:
            return angles, body_rates(self.xp, y[3], y[4], y[9], y[10], y[11])
        return angles, (y[9], y[10], y[11])

    def update(self, y: Vector, command: Vector | None, joint: Vector | None = None
               ) -> tuple[list[Value], list[Value]]:
        """One sample: propagate x-hat by eq. (7) (eps(x-hat) of eq. 6) over the last step with
        the command that acted (its input u by eq. 1 on rotor lifts), then adapt rho-hat by
        eq. (9) (gated, projected) and d-hat by eq. (10) on the innovation. ``joint``: the arm's
        (q, q-dot) measured at this sample, where the observer has an arm model: the arm's torque
        over the last step, from the previous sample's joint state and the step's mean q-ddot,
        enters eq. (7) as a known disturbance, so d-hat and rho-hat only see what it does not
        explain. Returns ``(rho_hat (3), d_hat (3))``."""
        xp, dt = self.xp, self.dt
        if self.delayed:
            command = self._delayed(command)
        u = self.angular_input(command)
        known = self._arm_input(joint)
        if self.lagged and self.speed_lag:
            if command is not None:
                u = self._speed_lagged(command)
        elif self.lagged:           # first-order lag of each rotor, exactly over the held step
            acted = self.u_acted
            u, self.u_acted = ([c + (a - c) * self.lag_mean for c, a in zip(u, acted)],
                               [c + (a - c) * self.lag_decay for c, a in zip(u, acted)])
        angles, rates = self._measured(y)
        acted_u, measured_rates = u, rates      # before the input filter: the band check's
        if self.in_alpha < 1.0:
            if self.y_f is None:
                self.y_f, self.u_f = list(angles) + list(rates), list(u)
            a = self.in_alpha
            self.y_f = [f + a * (v - f) for f, v in zip(self.y_f, list(angles) + list(rates))]
            self.u_f = [f + a * (v - f) for f, v in zip(self.u_f, u)]
            angles, rates, u = self.y_f[:3], self.y_f[3:], self.u_f
            if known is not None:
                self.k_f = known if self.k_f is None else [
                    f + a * (v - f) for f, v in zip(self.k_f, known)]
                known = self.k_f
        if self.x_hat is None:            # start at the first measurement
            self.x_hat = (angles, rates)
            self.innovation = ((0.0 * angles[0],) * 3, (0.0 * angles[0],) * 3)
            return self.rho_hat, self.d_hat
        if self.calibrates:         # the input as its learned gain makes it act
            raw_u, u = u, [g * ui for g, ui in zip(self.input_gain, u)]
        # eq. (7): one explicit Euler step from the previous sample, with the command held
        (a_hat, w_hat), (e_a, e_w) = self.x_hat, self.innovation
        da = euler_rates(xp, a_hat[0], a_hat[1], *w_hat) if self.quadrotor else w_hat
        g1, g2, g3 = self.params.gyro
        p, q, r = w_hat
        theta = (g1 * q * r, g2 * p * r, g3 * p * q)             # eps(xhat) of eq. (6)
        a_new = [a + dt * (d + haa * ea + har * ew)
                 for a, d, haa, har, ea, ew in zip(a_hat, da, self.h_aa, self.h_ar, e_a, e_w)]
        if known is not None:       # the measured arm torque: a known part of the disturbance
            theta = [th + kn for th, kn in zip(theta, known)]
        if self.damped:             # the damping of the rotation the observer is told of
            damping = self.rate_damping
            if self.damping_scales:
                f = self._damping_factors(command)
                if self.in_alpha < 1.0:     # low-passed as u is
                    self.f_f = f if self.f_f is None else [
                        a + self.in_alpha * (b - a) for a, b in zip(self.f_f, f)]
                    f = self.f_f
                damping = [dmp * g for dmp, g in zip(damping, f)]
            if self.calibrates:     # a drag torque over the nominal inertia, as u is
                damping = [dmp * g for dmp, g in zip(damping, self.input_gain)]
            theta = [th - dmp * w for th, dmp, w in zip(theta, damping, w_hat)]
        if self.band is not None:
            self.band.update(measured_rates, [g * ui for g, ui in zip(self.input_gain, acted_u)]
                             if self.calibrates else acted_u, theta)
        w_new = [w + dt * ((1.0 - rh) * ui + th + dh + hra * ea + hrr * ew)
                 for w, rh, ui, th, dh, hra, hrr, ea, ew in
                 zip(w_hat, self.rho_hat, u, theta, self.d_hat, self.h_ra, self.h_rr, e_a, e_w)]
        e_a = [wrap_angle(m - a) for m, a in zip(angles, a_new)]
        e_w = [m - w for m, w in zip(rates, w_new)]
        prev_e_w = self.innovation[1]
        self.x_hat, self.innovation = (a_new, w_new), (e_a, e_w)
        self.de_w = [d + self.fafe_alpha * ((ew - pw) / dt - d)
                     for d, ew, pw in zip(self.de_w, e_w, prev_e_w)]
        # the gate: 1 where the channel is excited past u_min (at hover u_i ~ 0 and rho_i is not
        # identifiable)
        excited = [xp.where(xp.abs(ui) > umin, 1.0, 0.0) for ui, umin in zip(u, self.u_min)]
        # how much rho_hat can be trusted: the share of the last CONFIDENCE_S the channel was open
        self.confidence = [c + self.confidence_alpha * (x - c)
                           for c, x in zip(self.confidence, excited)]
        # eq. (9) (+ FAFE term) with the gate on |u_i| and the projection into [0, rho_max]
        step = [dt * x * self.rate_gain * (ew + self.fafe * dew) * ui
                / (1.0 + self.inv_un2 * ui * ui)
                for x, ui, ew, dew in zip(excited, u, e_w, self.de_w)]
        if self.calibrates and self.samples < self.calibration_end:
            # the healthy start: the same gradient learns the input's gain (w' = g u), rho-hat
            # stays 0; after it rho-hat is the loss of effectiveness against that gain (and this
            # block, once every run's start is over, would change nothing)
            healthy = xp.where(self.samples < self.calibration_steps, 1.0, 0.0)
            self.samples += 1
            self.input_gain = [
                xp.clip(g + healthy * dt * xp.where(xp.abs(ui) > umin, 1.0, 0.0) * self.rate_gain
                        * (ew + self.fafe * dew) * ui / (1.0 + self.inv_un2 * ui * ui),
                        GAIN_RANGE[0], GAIN_RANGE[1])
                for g, ui, umin, ew, dew in zip(self.input_gain, raw_u, self.u_min, e_w,
                                                 self.de_w)]
            # at the end of the start, a gain within GAIN_DEAD_BAND of the model is the model:
            # so little is the estimate's own noise, and would read as a false fault of as much
            ends = xp.where(self.samples == self.calibration_steps, 1.0, 0.0)
            if xp.any(ends > 0.0):
                self._end_start(ends)
            step = [(1.0 - healthy) * st for st in step]
        rho_hat = [xp.clip(rh - st, 0.0, self.rho_max) for rh, st in zip(self.rho_hat, step)]
        band = self.band.bounds() if self.band is not None else None
        free = None             # 1 where the band left rho-hat as eq. (9) has it
        if band is not None:        # no step away from the high band's estimate (item 10)
            kept = [xp.maximum(xp.minimum(new, xp.maximum(old, high)), xp.minimum(old, low))
                    for new, old, low, high in zip(rho_hat, self.rho_hat, *band)]
            # where the band held rho-hat back, the innovation is a loss eq. (9) is not let
            # follow: eq. (10) must not take it up as d either (it would swing back once the band
            # lets rho-hat go)
            free = [xp.where(k == new, 1.0, 0.0) for k, new in zip(kept, rho_hat)]
            rho_hat = kept
            if self.returns:        # above the band, gated: down toward its upper edge (item 16)
                # or toward its centre, from above it (band_return_to: centre)
                target = self.band.centre if self.to_centre else band[1]
                rho_hat = [xp.maximum(r + self.band_return * (1.0 - x) * (xp.minimum(r, top) - r),
                                      0.0)
                           for r, top, x in zip(rho_hat, target, excited)]
        self.rho_hat = rho_hat
        if self.estimate_disturbance:
            # eq. (10), e_d approximated by the rate innovation; kappahat with a dead zone
            self.kappa_hat = [xp.minimum(k + dt * self.sigma
                                         * xp.maximum(xp.abs(ed) - self.kappa_dead_zone, 0.0),
                                         self.kappa_max)
                              for k, ed in zip(self.kappa_hat, e_w)]
            step_d = [dt * (k + self.nu) * ed / (xp.abs(ed) + self.delta)
                      for k, ed in zip(self.kappa_hat, e_w)]
            if free is not None:        # held where the band held rho-hat (band_holds_d_hat)
                step_d = [sd * (1.0 - self.d_held * (1.0 - f)) for sd, f in zip(step_d, free)]
            self.d_hat = [dh + sd for dh, sd in zip(self.d_hat, step_d)]
        return self.rho_hat, self.d_hat


def make_observer(configs: Sequence[ObserverConfig], params: PlantParams, dt: float,
                  plant_model: str, arms: Sequence[SwingingLink | None] | None = None,
                  delays: Sequence[float] | None = None) -> FaultObserver | None:
    """The observer of one run or of a batch (one type for all), or None for ``type: none``.
    ``arms``: per run, the arm model whose joint state the observer gets (None: none);
    ``delays``: per run, the measurement's age (s, the scenario's ``sensor.delay_s``) where
    the config does not tell its own ``measurement_delay_s``."""
    kinds = {c.type for c in configs}
    if len(kinds) != 1:
        raise cfg.ConfigError("observer.type",
                              f"a batch must use one observer type, got {sorted(kinds)}")
    if kinds.pop() == "none":
        return None
    lifts = takes_lifts(plant_model)
    configs = cfg.told_delay(configs, delays or [0.0] * len(configs))
    configs = [replace(c, rate_damping=nominal_rate_damping(params, plant_model))
               if isinstance(c, AdaptiveObserverConfig) and c.rate_damping is None else c
               for c in configs]
    if not params.batched:
        return FaultObserver(configs[0], params, dt, lifts=lifts, arms=arms)
    return FaultObserver.batch(configs, params, dt, lifts=lifts, arms=arms)


def nominal_rate_damping(params: PlantParams, plant_model: str) -> tuple[float, float, float]:
    """The damping of the body rates (1/s per axis, at hover) that the nominal model ``params``
    has on ``plant_model``: RotorPy's rotor drag acts at the hubs and damps the rotation
    (:func:`.rotorpy_plant.rate_damping`, from the nominal drag); the quadrotor plant's drag acts
    at the centre of mass and damps none. What an adaptive observer takes where its
    ``rate_damping`` is not given."""
    if plant_model != "rotorpy" or params.batched or not any(params.drag):
        return (0.0, 0.0, 0.0)
    return rotor_drag_damping(params)
