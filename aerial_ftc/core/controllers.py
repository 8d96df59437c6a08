"""The controllers a scenario can name, and the one place that builds them.

A controller is a small stateful object (:class:`.backend.Component`: its configuration in the
constructor, ``reset()``, ``update(t, y, ref, rho_hat=None)``), written once against a backend
``xp`` like the plant. ``y`` is the measured state in the paper's convention (x y z, roll pitch
yaw, world velocity, Euler-angle rates); ``ref`` is ``(x_d, y_d, z_d, psi_d, vx_d, vy_d, vz_d,
psi_rate_d)``. ``update`` returns the plant's command: rotor lifts (L1..L4, N) on a plant of
rotor lifts, the virtual inputs u1..u6 on the decoupled plant. After each update, ``u`` holds
u1..u6 as commanded (N and rad/s^2), ``thrust`` u0 (N) and ``desaturated`` whether the mixer
had to give something up.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from . import config as cfg
from .model import PlantParams, takes_lifts
from .pid import CascadedPID, PidConfig
from .smc import AnftsmConfig, SlidingModeController, SmcConfig, parse_sliding_mode

CONTROLLERS = ("pid", "anftsm", "smc")
ControllerConfig = PidConfig | AnftsmConfig | SmcConfig
#: what :func:`make_controller` builds
Controller = CascadedPID | SlidingModeController


def parse_controller(value: Any, path: str, plant_model: str) -> ControllerConfig:
    """Validate a ``controller`` section (a mapping with ``type``) and fill in the defaults of
    ``plant_model``; a :class:`ConfigError` names the field."""
    v = dict(cfg.mapping(value, path))
    v["type"] = cfg.choice(v.get("type", "pid"), cfg.join(path, "type"), CONTROLLERS)
    if v["type"] == "pid":
        return PidConfig.parse(v, path, plant_model)
    return parse_sliding_mode(v, path, plant_model)


def make_controller(configs: Sequence[ControllerConfig], params: PlantParams, dt: float,
                    plant_model: str, delays: Sequence[float] | None = None) -> Controller:
    """The controller of one run (``configs`` of one, ``params`` of ``PlantParams.of``) or of a
    batch (``PlantParams.batch``); every run of a batch has the same controller type.
    ``delays``: per run, the measurement's age (s, the scenario's ``sensor.delay_s``) where the
    config does not tell its own ``measurement_delay_s``."""
    configs = cfg.told_delay(configs, delays)
    kinds = {c.type for c in configs}
    if len(kinds) != 1:
        raise cfg.ConfigError("controller.type",
                              f"a batch must use one controller type, got {sorted(kinds)}")
    cls = CascadedPID if kinds.pop() == "pid" else SlidingModeController
    lifts = takes_lifts(plant_model)
    if not params.batched:
        return cls(configs[0], params, dt, lifts=lifts)
    return cls.batch(configs, params, dt, lifts=lifts)
