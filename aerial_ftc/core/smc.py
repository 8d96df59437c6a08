"""Sliding-mode controllers: the proposed ANFTSM-FTC (eq. 17-26) and the SMC-FTC baseline of [41].

Both share one channel law. Per channel, with e = state - desired (eq. 18):

* ANFTSM, surface eq. (17):  s = e' + lambda e + mu |e|^h sgn(e)
  reaching law eq. (20):     s' = -Gamma R(s) - Dhat sat(s / phi)
  control eq. (23):          a = -(lambda e' + mu h |e|^(h-1) e' + f - a_d + Gamma R(s)
                                   + Dhat sat(s/phi))
  adaptive gain eq. (26):    Dhat' = k_D (eta1 |s|^xi1 + eta2 |s|^xi2)   (k_D = 1/m on x y z)
* SMC [41]:                  s = e' + lambda e,   a = -(lambda e' + f - a_d + k sat(s/phi))
  (a linear surface, a constant-rate reaching law and a fixed switching gain).

``a`` is the channel acceleration asked for; ``f`` the known drift (-g on z, the gyroscopic
term of eq. 5 on the decoupled plant's attitude channels), ``a_d`` the desired acceleration.
On the attitude channels the input is divided by (1 - rhohat) (eq. 23), rhohat from the fault
observer.

What the paper leaves open or cannot be flown as written (docs/method.md measures each):

* R(s): the literal eq. (20), 1 - exp(-s), grows like exp(|s|) for s < 0; the default is its
  odd extension sgn(s)(1 - exp(-|s|)), identical for s >= 0 and bounded by 1. The literal law
  stays selectable (``reaching: literal``), its exponent clipped so it never overflows.
* sgn(s) in eq. (23) is replaced by sat(s/phi), a boundary layer of width phi (``boundary``;
  phi = 0 restores the sign function): under measurement noise s never sits at 0.
* Dhat of eq. (26) only grows. ``adaptation: bounded`` (default) adds a dead zone on |s|, a
  leakage towards D0 and the bounds [0, D_max]; ``adaptation: pure`` is eq. (26) as written.

On the quadrotor plant the controller is a cascade: the x y z channels give u1..u3, which
become the thrust and the roll/pitch references by the inverse of eq. (4) (tilt-limited); a
second-order command filter turns the references into the desired attitude and its first two
derivatives; the attitude channels give the Euler-angle accelerations, converted exactly to
body angular accelerations (gyroscopic terms of the rigid body compensated), divided by
(1 - rhohat) and mixed into rotor lifts with desaturation. On the decoupled plant eq. (23)
is applied as written to all six channels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from . import config as cfg
from .backend import Backend, Component, Value, Vector, per_axis
from .cascade import (
    CASCADE_KEYS,
    LowPass,
    ReferenceFilterConfig,
    SecondOrderFilter,
    attitude_from_force,
    body_acceleration,
    cascade_options,
    mixer_of,
    predictor_of,
    shaper_of,
)
from .model import PlantParams, takes_lifts
from .rotations import body_rates, wrap_angle

Axes = tuple[float, float, float]

LOOPS = ("position", "attitude")
CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")

#: Table 2 of the paper (the decoupled plant's defaults, where eq. 23 applies as written).
TABLE2 = {"lambda": 10.0, "mu": 50.0, "h": 1.4, "Gamma": 0.6, "eta1": 0.5, "eta2": 0.5,
          "xi1": 0.5, "xi2": 2.0}
_UNBOUNDED = {"D_max": 1e6, "D0": 0.0, "dead_zone": 0.0, "leakage": 0.0, "boundary": 0.0}
#: the cascade's estimate of a constant acceleration the model lacks, per axis:
#: b' = bias_gain s, |b| <= bias_max (docs/method.md, "On a real vehicle"). On z a heavier or
#: lighter vehicle; on the attitude a constant torque (a rotor that lost lift, a load off the
#: centre), which the bounded switching gain D_max of eq. (26) cannot hold beyond Gamma + D_max
#: (35 rad/s^2 on roll and pitch; a 45 % loss of one rotor asks about 150). None on the
#: decoupled plant (Table 2 as written)
_BIAS = {"position": {"bias_gain": [0.0, 0.0, 6.0], "bias_max": [3.0] * 3,
                      "bias_speed": [0.4] * 3},
         "attitude": {"bias_gain": [20.0] * 3, "bias_max": [300.0, 300.0, 10.0],
                      "bias_speed": [1000.0] * 3}}
_NO_BIAS = {"bias_gain": 0.0, "bias_max": 0.0, "bias_speed": 1.0}

ANFTSM_DEFAULTS = {
    "quadrotor": {
        "position": {"lambda": [3.0, 3.0, 3.0], "mu": [6.0, 6.0, 6.0], "h": [1.4] * 3,
                     "Gamma": [4.0, 4.0, 5.0], "eta1": [0.5] * 3, "eta2": [0.5] * 3,
                     "xi1": [0.5] * 3, "xi2": [2.0] * 3, "D_max": [3.0] * 3, "D0": [0.0] * 3,
                     "dead_zone": [0.1] * 3, "leakage": [0.05] * 3, "boundary": [2.0] * 3,
                     **_BIAS["position"]},
        "attitude": {"lambda": [30.0, 30.0, 15.0], "mu": [50.0, 50.0, 20.0], "h": [1.4] * 3,
                     "Gamma": [15.0, 15.0, 5.0], "eta1": [0.5] * 3, "eta2": [0.5] * 3,
                     "xi1": [0.5] * 3, "xi2": [2.0] * 3, "D_max": [20.0, 20.0, 5.0],
                     "D0": [0.0] * 3, "dead_zone": [1.0] * 3, "leakage": [0.05] * 3,
                     "boundary": [1.5] * 3, **_BIAS["attitude"]},
    },
    "decoupled": {loop: {k: [v] * 3 for k, v in {**TABLE2, **_UNBOUNDED, **_NO_BIAS}.items()}
                  for loop in LOOPS},
}
SMC_DEFAULTS = {
    "quadrotor": {"position": {"lambda": [3.5] * 3, "k": [5.0] * 3, "boundary": [1.0] * 3,
                               **_BIAS["position"]},
                  "attitude": {"lambda": [30.0, 30.0, 15.0], "k": [20.0, 20.0, 8.0],
                               "boundary": [1.5] * 3, **_BIAS["attitude"]}},
    "decoupled": {loop: {"lambda": [10.0] * 3, "k": [5.0] * 3, "boundary": [0.0] * 3,
                         **{k: [v] * 3 for k, v in _NO_BIAS.items()}}
                  for loop in LOOPS},
}
COMMON_DEFAULTS = {"tilt_max_deg": 35.0, "filter_hz": 40.0,
                   "command_filter": {"omega_n": 20.0, "zeta": 1.0},
                   # the most eq. (23)'s 1/(1 - rho_hat) may amplify the attitude inputs
                   "fault_gain_max": 3.0,
                   # 1/s: how fast that bound falls towards 1 while the mixer saturates, and
                   # rises back towards fault_gain_max while it does not
                   "fault_gain_drop": 100.0, "fault_gain_rise": 0.5}

# (low, high, low_open, high_open, unit, why) of every gain
_RANGES = {
    "lambda": (0.0, None, True, False, "1/s", ""), "mu": (0.0, None, True, False, "", ""),
    "h": (1.0, None, False, False, "", " (h < 1 makes |e|^(h-1) of eq. (19) singular at e = 0)"),
    "Gamma": (0.0, None, True, False, "", ""), "eta1": (0.0, None, True, False, "", ""),
    "eta2": (0.0, None, True, False, "", ""),
    "xi1": (0.0, 1.0, True, True, "", " (eq. 26 needs 0 < xi1 < 1)"),
    "xi2": (1.0, None, True, False, "", " (eq. 26 needs xi2 > 1)"),
    "D_max": (0.0, None, False, False, "", ""), "D0": (0.0, None, False, False, "", ""),
    "dead_zone": (0.0, None, False, False, "", ""), "leakage": (0.0, None, False, False, "1/s", ""),
    "boundary": (0.0, None, False, False, "", ""), "k": (0.0, None, True, False, "", ""),
    "bias_gain": (0.0, None, False, False, "1/s", ""),
    "bias_max": (0.0, None, False, False, "", ""),
    "bias_speed": (0.0, None, False, False, "", ""),
}




@dataclass(frozen=True)
class AnftsmGains:
    """ANFTSM-FTC gains of one loop, per axis (x y z, or roll pitch yaw)."""

    lambda_: Axes = field(metadata={"key": "lambda"})  # 1/s, lambda of eq. (17)
    mu: Axes            # mu of eq. (17)
    h: Axes             # h of eq. (17) (>= 1)
    Gamma: Axes         # Gamma of the reaching law, eq. (20)
    eta1: Axes          # eq. (26)
    eta2: Axes          # eq. (26)
    xi1: Axes           # eq. (26), 0 < xi1 < 1
    xi2: Axes           # eq. (26), xi2 > 1
    D_max: Axes         # bound of D-hat (adaptation: bounded)
    D0: Axes            # what D-hat starts at and leaks towards
    dead_zone: Axes     # |s| below this does not grow D-hat
    leakage: Axes       # 1/s, the leakage towards D0
    boundary: Axes      # phi of sat(s/phi) in place of sgn(s) in eq. (23); 0: sgn
    bias_gain: Axes     # 1/s, rate of the constant-acceleration estimate b' = bias_gain s
    bias_max: Axes      # bound of |b| (m/s^2 on x y z, rad/s^2 on the angles)
    bias_speed: Axes    # b integrates only while the channel's rate is below this (m/s, rad/s)


@dataclass(frozen=True)
class SmcGains:
    """SMC-FTC gains of one loop, per axis: s = e' + lambda e, a = -(... + k sat(s/phi))."""

    lambda_: Axes = field(metadata={"key": "lambda"})  # 1/s
    k: Axes             # fixed switching gain
    boundary: Axes      # phi of sat(s/phi); 0: sgn
    bias_gain: Axes     # 1/s, as in AnftsmGains
    bias_max: Axes
    bias_speed: Axes


@dataclass(frozen=True)
class CommandFilterConfig:
    """The second-order filter on the attitude references: natural frequency (rad/s), damping."""

    omega_n: float
    zeta: float


@dataclass(frozen=True)
class AnftsmConfig:
    """The ``controller`` section of ``type: anftsm``, validated (defaults:
    :data:`ANFTSM_DEFAULTS` of the plant model)."""

    type: ClassVar[str] = "anftsm"
    position: AnftsmGains
    attitude: AnftsmGains
    reaching: str                   # odd (default) or literal eq. (20)
    adaptation: str                 # bounded (default) or pure eq. (26)
    tilt_max_deg: float             # deg
    filter_hz: float                # Hz, measurement low-pass (0: off)
    command_filter: CommandFilterConfig
    fault_gain_max: float           # bound of 1/(1 - rho_hat) in eq. (23), whatever rho_hat is
    fault_gain_drop: float          # 1/s, the bound's fall towards 1 while the mixer saturates
    fault_gain_rise: float          # 1/s, its rise back towards fault_gain_max otherwise
    allocation: str                 # keep_thrust (default) or airmode, see model.Mixer
    reference_filter: ReferenceFilterConfig | None  # a feasible path to the reference, or none
    measurement_delay_s: float | None = None        # s, predicted over (None: sensor.delay_s)


@dataclass(frozen=True)
class SmcConfig:
    """The ``controller`` section of ``type: smc`` (the baseline of [41]), validated."""

    type: ClassVar[str] = "smc"
    position: SmcGains
    attitude: SmcGains
    tilt_max_deg: float
    filter_hz: float
    command_filter: CommandFilterConfig
    fault_gain_max: float
    fault_gain_drop: float
    fault_gain_rise: float
    allocation: str
    reference_filter: ReferenceFilterConfig | None
    measurement_delay_s: float | None = None


def _gains(cls: type, value: Any, path: str, defaults: dict[str, Any]) -> Any:
    given = cfg.mapping(value, path, defaults)
    out = {}
    for key, default in defaults.items():
        low, high, low_open, high_open, unit, why = _RANGES[key]
        try:
            out[key] = cfg.axes(given.get(key, default), cfg.join(path, key), low=low, high=high,
                                low_open=low_open, high_open=high_open, unit=unit)
        except cfg.ConfigError as exc:
            raise cfg.ConfigError(exc.field, str(exc).split(": ", 1)[1] + why) from None
    return cls(**{f.name: out[cfg.key(f)] for f in cls.__dataclass_fields__.values()})


def parse_sliding_mode(value: Any, path: str, plant_model: str) -> AnftsmConfig | SmcConfig:
    """Validate an ``anftsm`` or ``smc`` controller section, defaults filled in: the cascade's
    on a plant of rotor lifts, those of the decoupled plant (Table 2) on a plant of virtual
    inputs, where eq. (23) applies as written."""
    kind = value["type"]
    defaults = (ANFTSM_DEFAULTS if kind == "anftsm" else SMC_DEFAULTS)[
        "quadrotor" if takes_lifts(plant_model) else "decoupled"]
    extra = ("reaching", "adaptation") if kind == "anftsm" else ()
    v = cfg.mapping(value, path, ("type", *LOOPS, *COMMON_DEFAULTS, *CASCADE_KEYS, *extra))
    gains = AnftsmGains if kind == "anftsm" else SmcGains
    loops = {loop: _gains(gains, v.get(loop), cfg.join(path, loop), defaults[loop])
             for loop in LOOPS}
    common = {
        "tilt_max_deg": cfg.number(v.get("tilt_max_deg", COMMON_DEFAULTS["tilt_max_deg"]),
                                   cfg.join(path, "tilt_max_deg"), low=1.0, high=80.0, unit="deg"),
        "filter_hz": cfg.number(v.get("filter_hz", COMMON_DEFAULTS["filter_hz"]),
                                cfg.join(path, "filter_hz"), low=0.0, unit="Hz")}
    cf_path = cfg.join(path, "command_filter")
    cf = cfg.mapping(v.get("command_filter"), cf_path, ("omega_n", "zeta"))
    common["command_filter"] = CommandFilterConfig(
        omega_n=cfg.number(cf.get("omega_n", COMMON_DEFAULTS["command_filter"]["omega_n"]),
                           cfg.join(cf_path, "omega_n"), low=0.0, low_open=True, unit="rad/s"),
        zeta=cfg.number(cf.get("zeta", 1.0), cfg.join(cf_path, "zeta"), low=0.0, low_open=True))
    common["fault_gain_max"] = cfg.number(
        v.get("fault_gain_max", COMMON_DEFAULTS["fault_gain_max"]),
        cfg.join(path, "fault_gain_max"), low=1.0, high=100.0)
    for key in ("fault_gain_drop", "fault_gain_rise"):
        common[key] = cfg.number(v.get(key, COMMON_DEFAULTS[key]), cfg.join(path, key), low=0.0,
                                 unit="1/s")
    common.update(cascade_options(v, path, plant_model))
    if kind == "smc":
        return SmcConfig(**loops, **common)
    return AnftsmConfig(
        **loops,
        reaching=cfg.choice(v.get("reaching", "odd"), cfg.join(path, "reaching"),
                            ("odd", "literal")),
        adaptation=cfg.choice(v.get("adaptation", "bounded"), cfg.join(path, "adaptation"),
                              ("bounded", "pure")),
        **common)


def reaching(xp: Backend, s: Value, literal: bool) -> Value:
    """R(s) of eq. (20): the odd extension sgn(s)(1 - e^-|s|), or the literal 1 - e^-s with
    the exponent clipped at 700 (finite, if enormous, for s < -700)."""
    if literal:
        return 1.0 - xp.exp(xp.minimum(-s, 700.0))
    return xp.sign(s) * (1.0 - xp.exp(-xp.abs(s)))


def saturation(xp: Backend, s: Value, width: Value) -> Value:
    """sat(s / width), the boundary-layer sign; the plain sign where width = 0."""
    if isinstance(width, float):    # one width for every run: one branch, not both and a select
        return xp.clip(s / max(width, 1e-300), -1.0, 1.0) if width > 0.0 else xp.sign(s)
    return xp.where(width > 0.0, xp.clip(s / xp.maximum(width, 1e-300), -1.0, 1.0), xp.sign(s))


class SlidingModeController(Component):
    """ANFTSM-FTC (:class:`AnftsmConfig`) or the SMC-FTC baseline (:class:`SmcConfig`), see the
    module docstring. After each update ``sliding_surface`` holds s (x y z roll pitch yaw) and
    ``adaptive_gain`` D-hat (the fixed gain k for SMC).

    ``SlidingModeController(config, params, dt, lifts=True)`` for one run,
    ``SlidingModeController.batch(configs, params, dt, lifts=True)`` for a batch; ``lifts``: the
    plant takes rotor lifts (the cascade), else u1..u6 of eq. (5) (eq. 23 as written).
    """

    internals = ("sliding_surface", "adaptive_gain")

    def _build(self, configs: list[AnftsmConfig | SmcConfig], params: PlantParams, dt: float,
               xp: Backend, *, lifts: bool = True) -> None:
        self.xp, self.dt, self.params = xp, dt, params
        first = configs[0]
        self.kind = first.type
        self.quadrotor = lifts
        self.mixer = mixer_of(configs, params, xp, lifts)
        self.terminal = isinstance(first, AnftsmConfig)
        shared = [("tilt_max_deg", lambda c: c.tilt_max_deg), ("filter_hz", lambda c: c.filter_hz),
                  ("command_filter", lambda c: c.command_filter), ("type", lambda c: c.type)]
        if self.terminal:
            shared += [("reaching", lambda c: c.reaching), ("adaptation", lambda c: c.adaptation)]
        for name, get in shared:
            if any(get(c) != get(first) for c in configs):
                raise cfg.ConfigError(cfg.join("controller", name),
                                      "must be the same for every run of a batch")
        self.literal = self.terminal and first.reaching == "literal"
        # rho_hat is taken in [0, 1 - 1/fault_gain_max]: 1/(1 - rho_hat) <= fault_gain_max
        self.pure = self.terminal and first.adaptation == "pure"
        self.tilt_max = math.radians(first.tilt_max_deg)
        self.filter = LowPass(xp, first.filter_hz, dt)
        self.shaper = shaper_of(configs, xp, dt)
        self.predictor = predictor_of(configs, params, dt)
        self.command_filter = SecondOrderFilter(first.command_filter.omega_n,
                                                first.command_filter.zeta, dt)
        inv_m = 1.0 / params.mass
        self.k_d = (inv_m, inv_m, inv_m, 1.0, 1.0, 1.0)          # the 1/m of eq. (26) on x y z
        self._set_gains(configs)
        self.reset()

    def bounded(self, rho_hat: Value) -> Value:
        """A fault estimate as eq. (23) may use it: in [0, 1 - 1/fault_gain] whatever arrives, a
        non-finite one read as 0 (no compensation). ``fault_gain`` is at most fault_gain_max and
        less after the mixer saturated (:meth:`update`)."""
        xp = self.xp
        return xp.where(rho_hat == rho_hat, xp.clip(rho_hat, 0.0, 1.0 - 1.0 / self.fault_gain),
                        0.0)

    def retune(self, config: AnftsmConfig | SmcConfig) -> None:
        """Take new gains (a validated section of the same type) and keep every state: D-hat,
        the bias estimate and the fault amplification (clipped into their new bounds), the
        filters, the surfaces. Safe between two steps."""
        self._set_gains([config])

    def _set_gains(self, configs: list[AnftsmConfig | SmcConfig]) -> None:
        xp = self.xp
        self.lam = per_axis(xp, [c.position.lambda_ + c.attitude.lambda_ for c in configs])
        self.boundary = per_axis(xp, [c.position.boundary + c.attitude.boundary for c in configs])
        self.bias_gain = per_axis(xp, [c.position.bias_gain + c.attitude.bias_gain
                                       for c in configs])
        self.bias_max = per_axis(xp, [c.position.bias_max + c.attitude.bias_max for c in configs])
        self.bias_speed = per_axis(xp, [c.position.bias_speed + c.attitude.bias_speed
                                        for c in configs])
        self.gain_max = per_axis(xp, [(c.fault_gain_max,) for c in configs])[0]
        self.gain_drop = per_axis(xp, [(c.fault_gain_drop,) for c in configs])[0]
        self.gain_rise = per_axis(xp, [(c.fault_gain_rise,) for c in configs])[0]
        if hasattr(self, "fault_gain"):
            self.fault_gain = xp.minimum(self.fault_gain, self.gain_max)
        if hasattr(self, "bias"):
            self.bias = [xp.clip(b, -bm, bm) for b, bm in zip(self.bias, self.bias_max)]
        if self.terminal:
            self.mu = per_axis(xp, [c.position.mu + c.attitude.mu for c in configs])
            self.h = per_axis(xp, [c.position.h + c.attitude.h for c in configs])
            self.gamma = per_axis(xp, [c.position.Gamma + c.attitude.Gamma for c in configs])
            self.eta1 = per_axis(xp, [c.position.eta1 + c.attitude.eta1 for c in configs])
            self.eta2 = per_axis(xp, [c.position.eta2 + c.attitude.eta2 for c in configs])
            self.xi1 = per_axis(xp, [c.position.xi1 + c.attitude.xi1 for c in configs])
            self.xi2 = per_axis(xp, [c.position.xi2 + c.attitude.xi2 for c in configs])
            self.d_max = per_axis(xp, [c.position.D_max + c.attitude.D_max for c in configs])
            self.d0 = per_axis(xp, [c.position.D0 + c.attitude.D0 for c in configs])
            self.dead_zone = per_axis(xp, [c.position.dead_zone + c.attitude.dead_zone
                                           for c in configs])
            self.leak = per_axis(xp, [c.position.leakage + c.attitude.leakage for c in configs])
            if hasattr(self, "d_hat"):
                self.d_hat = [xp.clip(d, 0.0, dm) for d, dm in zip(self.d_hat, self.d_max)]
        else:
            self.k = per_axis(xp, [c.position.k + c.attitude.k for c in configs])
            if hasattr(self, "d_hat"):
                self.d_hat = list(self.k)

    def restart(self) -> None:
        """Take the vehicle on again where it is, after states that could not be flown with
        (a failsafe): the measurement filter, the attitude command filter and the reference
        path start again at the next state, the path to the target where the vehicle is, at its
        velocity, and the attitude command at the vehicle's attitude and rates, instead of a
        step from where they had got to. What was learned (D-hat, the bias estimate, the fault
        amplification's bound) is kept."""
        self.filter.reset()
        self.command_filter.reset()
        if self.shaper is not None:
            self.shaper.reset()
        if self.predictor is not None:
            self.predictor.reset()
        self.resumed = True

    def reset(self) -> None:
        self.restart()
        self.resumed = False            # a first state: the command filter starts at its input
        zero = 0.0 * self.params.mass
        self.d_hat = list(self.d0) if self.terminal else list(self.k)
        self.d_hat = [d + zero for d in self.d_hat]
        #: the most 1/(1 - rho_hat) may amplify now: fault_gain_max, lowered while the mixer
        #: saturates (an amplified torque the rotors cannot give only feeds a limit cycle)
        self.fault_gain = self.gain_max + zero
        self.sliding_surface = (zero,) * 6
        #: per channel, the estimate of a constant acceleration the model lacks
        self.bias = [zero] * 6
        self.adaptive_gain = tuple(self.d_hat)
        self.u = (zero,) * 6
        self.thrust = zero
        #: the mixer gave up something at the last step / gave up torque (roll, pitch or yaw)
        self.desaturated = self.torque_limited = zero > 0.0

    def _channel(self, i: int, e: Value, de: Value, drift: Value,
                 a_d: Value, v: Value = 0.0) -> tuple[Value, Value]:
        """Acceleration asked of channel i, and its s (eq. 17/23, or the SMC law), less the
        channel's bias estimate; ``v`` the channel's measured rate (the bias's hover gate)."""
        a, s = self._law(i, e, de, drift, a_d)
        b = self.bias[i]
        if isinstance(self.bias_gain[i], float) and self.bias_gain[i] == 0.0:
            return a - b, s             # a zero gain holds the estimate (most channels)
        # the constant acceleration the model lacks, integrated from s while the mixer can act
        # and only near hover (|v| below bias_speed), as PX4's hover-thrust estimator: on the way
        # to a far target s holds the path's transient, not the model's error (the attitude's
        # default has no such gate: its transients are short, and a lost rotor spins it up)
        self.bias[i] = self.xp.clip(
            b + self.dt * self.xp.where(self._limited(i) | (self.xp.abs(v) > self.bias_speed[i]),
                                        0.0, self.bias_gain[i] * s),
            -self.bias_max[i], self.bias_max[i])
        return a - b, s

    def _limited(self, i: int) -> Value:
        """Whether the mixer gave up, at the last step, what channel i acts through: anything
        for a position channel (the thrust and the tilt), roll, pitch or yaw torque for an
        attitude channel. A collective thrust the rotors could not give (a lost rotor's
        partner pinned at lift_max) leaves the attitude loop's estimates free to act."""
        return self.desaturated if i < 3 else self.torque_limited

    def _law(self, i: int, e: Value, de: Value, drift: Value,
             a_d: Value) -> tuple[Value, Value]:
        xp = self.xp
        lam, width = self.lam[i], self.boundary[i]
        if not self.terminal:
            s = de + lam * e
            return -(lam * de + drift - a_d + self.k[i] * saturation(xp, s, width)), s
        ae = xp.abs(e)
        mu, h = self.mu[i], self.h[i]
        ae_h1 = xp.power(ae, h - 1.0)                                               # |e|^(h-1)
        s = de + lam * e + mu * ae_h1 * e                                           # eq. (17)
        equivalent = lam * de + mu * h * ae_h1 * de                                 # eq. (19)
        a = -(equivalent + drift - a_d + self.gamma[i] * reaching(xp, s, self.literal)
              + self.d_hat[i] * saturation(xp, s, width))                           # eq. (23)
        # eq. (26), then (unless pure) dead zone, leakage and bounds
        abs_s = xp.abs(s)
        rate = self.k_d[i] * (self.eta1[i] * xp.power(abs_s, self.xi1[i])
                              + self.eta2[i] * xp.power(abs_s, self.xi2[i]))
        if self.pure:
            self.d_hat[i] = self.d_hat[i] + self.dt * rate
        else:
            # no growth inside the dead zone, nor while the mixer had to give something up at
            # the last step: a gain that cannot act must not wind up (docs/method.md)
            grow = xp.where(self._limited(i), 0.0, xp.where(abs_s > self.dead_zone[i], rate, 0.0))
            rate = grow - self.leak[i] * (self.d_hat[i] - self.d0[i])
            self.d_hat[i] = xp.clip(self.d_hat[i] + self.dt * rate, 0.0, self.d_max[i])
        return a, s

    def update(self, t: float, y: Vector, ref: Vector, rho_hat: Vector | None = None
               ) -> tuple[Value, ...]:
        """The plant's command answering the measured state ``y`` (paper convention, 12) and
        the reference row ``ref``: per channel the error of eq. (18), the surface of eq. (17),
        the equivalent control of eq. (19), the reaching law of eq. (20) and the adaptive gain
        of eq. (26), combined as eq. (23), whose attitude inputs are divided by 1 - rho_hat (the
        fault estimate, 3). On a plant of rotor lifts the position channels give the thrust and
        attitude references by the inverse of eq. (4), and the lifts come from the inverse of
        eq. (1), with desaturation."""
        if self.shaper is not None:             # a feasible path to the reference
            ref = self.shaper(ref, y)
        xp, p = self.xp, self.params
        x, yy, z, phi, theta, psi, vx, vy, vz, dphi, dtheta, dpsi = self.filter(y)
        if self.predictor is not None:      # the attitude now, from a measurement that is late
            (phi, theta, psi), (dphi, dtheta, dpsi) = self.predictor((phi, theta, psi),
                                                                     (dphi, dtheta, dpsi))
        xd, yd, zd, psid, vxd, vyd, vzd, dpsid = ref
        g, m = p.gravity, p.mass
        # position channels (eq. 18: e = state - desired); z carries -g as its drift
        ax, sx = self._channel(0, x - xd, vx - vxd, 0.0, 0.0, vx)
        ay, sy = self._channel(1, yy - yd, vy - vyd, 0.0, 0.0, vy)
        az, sz = self._channel(2, z - zd, vz - vzd, -g, 0.0, vz)
        u1, u2, u3 = m * ax, m * ay, m * az
        if self.quadrotor:
            u0, phi_r, theta_r, _ = attitude_from_force(xp, u1, u2, u3, psid, self.tilt_max,
                                                        0.2 * m * g)
            if self.resumed:            # restart: the command from the vehicle's attitude on
                self.command_filter.start((phi, theta, psi), (dphi, dtheta, dpsi))
                self.resumed = False
            (phi_c, theta_c, psi_c), (dphi_c, dtheta_c, dpsi_c), (ddphi_c, ddtheta_c, ddpsi_c) = \
                self.command_filter((phi_r, theta_r, psi + wrap_angle(psid - psi)))
            drift = (0.0, 0.0, 0.0)
        else:
            u0 = u3
            zero = 0.0 * u3
            phi_c = theta_c = dphi_c = dtheta_c = ddphi_c = ddtheta_c = ddpsi_c = zero
            psi_c, dpsi_c = psi + wrap_angle(psid - psi), dpsid + zero
            g1, g2, g3 = p.gyro
            drift = (g1 * dtheta * dpsi, g2 * dphi * dpsi, g3 * dphi * dtheta)   # eq. (23)
        a4, s4 = self._channel(3, phi - phi_c, dphi - dphi_c, drift[0], ddphi_c, dphi)
        a5, s5 = self._channel(4, theta - theta_c, dtheta - dtheta_c, drift[1], ddtheta_c, dtheta)
        a6, s6 = self._channel(5, psi - psi_c, dpsi - dpsi_c, drift[2], ddpsi_c, dpsi)
        if self.predictor is not None:
            self.predictor.asked((a4, a5, a6))
        if self.quadrotor:
            # Euler accelerations -> body angular accelerations, rigid-body gyroscopic terms off
            w4, w5, w6 = body_acceleration(xp, phi, theta, dphi, dtheta, dpsi, a4, a5, a6)
            g1, g2, g3 = p.gyro
            bp, bq, br = body_rates(xp, phi, theta, dphi, dtheta, dpsi)
            a4, a5, a6 = w4 - g1 * bq * br, w5 - g2 * bp * br, w6 - g3 * bp * bq
        if rho_hat is not None:                                                   # eq. (23)
            self.fault_gain = xp.clip(self.fault_gain + self.dt * xp.where(
                self.torque_limited, -self.gain_drop, self.gain_rise), 1.0, self.gain_max)
            r4, r5, r6 = (self.bounded(r) for r in rho_hat)
            a4, a5, a6 = a4 / (1.0 - r4), a5 / (1.0 - r5), a6 / (1.0 - r6)
        self.sliding_surface = (sx, sy, sz, s4, s5, s6)
        self.adaptive_gain = tuple(self.d_hat)
        self.u, self.thrust = (u1, u2, u3, a4, a5, a6), u0
        if self.quadrotor:
            lifts, self.torque_limited, thrust_limited = self.mixer.allocation(u0, a4, a5, a6)
            self.desaturated = self.torque_limited | thrust_limited
            return lifts
        self.desaturated = self.torque_limited = u0 != u0
        return self.u
