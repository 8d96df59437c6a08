"""The numbers a refactor must not change: metrics and series fingerprints of every shipped
scenario, with every method, on every core path (single run, batch, mocap loop).

    .venv/bin/python bench/golden.py --write     # record test/data/golden.json (before a change)
    .venv/bin/python bench/golden.py             # compare the current code against it

``test/test_golden.py`` runs the comparison in the suite. Floats are compared exactly (JSON keeps
every bit of a double); wall-clock fields are left out.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.sensors import MocapSensor, StreamConfig
from aerial_ftc.core.simulate import simulate, simulate_batch, simulate_many
from aerial_ftc.paths import config_dir

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "test" / "data" / "golden.json"
#: depend on the machine, not on the math
WALL = ("wall_time_s", "real_time_factor")
METHODS = (("anftsm", "adaptive"), ("anftsm", "baseline"), ("smc", "adaptive"), ("pid", "none"),
           ("anftsm", "none"), ("smc", "none"))
#: exogenous inputs beyond the shipped scenarios, so every profile's code path is held too
EXTRA = {
    "faults": [{"channel": "rotor_1", "profile": "ramp", "start": 2.0, "stop": 3.0, "to": 0.3},
               {"channel": "rotor_3", "profile": "stuck", "start": 4.0, "lift": 2.5},
               {"channel": "pitch", "profile": "intermittent", "start": 1.0, "value": 0.2,
                "mean_on": 0.5, "mean_off": 0.5, "stop": 5.0}],
    "disturbance": [{"type": "gust", "start": 1.5, "duration": 1.0, "linear": [0.5, 0.0, 0.0],
                     "angular": [0.0, 0.5, 0.0]},
                    {"type": "sinusoid", "frequency_hz": 1.0, "angular": [0.2, 0.0, 0.1]}],
    "noise": {"type": "gaussian", "std": 0.005, "clip": 0.01},
    "reference": {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 0.5]},
                                {"t": 2.5, "position": [0.3, -0.2, 0.8], "yaw": 0.3}],
                  "interpolation": "linear"},
}


#: s: the realistic family (the paper's scenario on other plants and models) runs every method
#: through its fault (7 s); with its own method, through its arm motion. Every code path
#: is held, in 0.66-0.70 of the time every method over all 30 s takes (57.8 / 57.6 s against
#: 82.7 / 87.9 s, alternated in one run on two cores, 2026-12-15; docs/performance.md)
REALISTIC_S = 10.0
#: s: the paper's scenarios run every method through their last event (a fault's step, the
#: arm's stop) and this much after it; every scenario's own method (seed 2) as well
AFTER_LAST_EVENT_S = 1.0


def _through_last_event(s):
    """``s`` cut AFTER_LAST_EVENT_S after its last exogenous change (a fault's step, the arm's
    start) or the end of its arm motion, as the scenario's own events and windows tell them."""
    exo = s.exogenous
    last = max([t for t, _ in exo.events()] + [w[1] for w in exo.windows() if w[2] == "arm"],
               default=0.0)
    return s.with_overrides(duration=min(s.duration, last + AFTER_LAST_EVENT_S))


#: the realistic scenarios that run every method; the others of the family (the same plant
#: code with other numbers: a heavier or lighter vehicle than modelled, 20 ms of lag) run the
#: proposed method and the PID, so every code path stays held in less of the suite's time
EVERY_METHOD = ("realistic_light", "realistic_motor40")
SOME_METHODS = (("anftsm", "adaptive"), ("pid", "none"))


def _scenarios() -> dict:
    shipped = sorted((config_dir() / "scenarios").glob("*.yaml"))
    cases = {}
    for path in shipped:
        base = load_scenario(path)
        realistic = path.stem.startswith("realistic_")
        short = (base.with_overrides(duration=min(base.duration, REALISTIC_S))
                 if realistic else _through_last_event(base))
        methods = SOME_METHODS if realistic and path.stem not in EVERY_METHOD else METHODS
        for controller, observer in methods:
            s = short.with_overrides(controller={"type": controller}, observer={"type": observer})
            cases[f"{path.stem}/{controller}+{observer}"] = s
        # the scenario's own method and settings, another seed, through its last event
        cases[f"{path.stem}/shipped/seed2"] = _through_last_event(base).with_overrides(seed=2)
    controller = _through_last_event(
        load_scenario(config_dir() / "scenarios" / "paper_controller.yaml"))
    for kind in ("anftsm", "smc", "pid"):
        cases[f"paper_controller/decoupled/{kind}"] = controller.with_overrides(
            plant={"model": "decoupled"}, controller={"type": kind}, observer={"type": "none"})
    cases["paper_controller/decoupled/anftsm+adaptive"] = controller.with_overrides(
        plant={"model": "decoupled"}, controller={"type": "anftsm"}, observer={"type": "adaptive"})
    cases["paper_controller/joint-states/anftsm+adaptive"] = controller.with_overrides(
        sensor={"joint_states": True})
    for controller_type, observer in (("anftsm", "adaptive"), ("pid", "none")):
        cases[f"extra-profiles/{controller_type}+{observer}"] = controller.with_overrides(
            duration=6.0, controller={"type": controller_type}, observer={"type": observer},
            **EXTRA)
    return cases


def _fingerprint(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array, dtype=float).tobytes()).hexdigest()[:16]


def _clean(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in WALL}


def measure() -> dict:
    """Every case's numbers (a few minutes on two cores)."""
    cases = _scenarios()
    runs = simulate_many(list(cases.values()))
    out = {}
    for name, run in zip(cases, runs):
        out[name] = {"metrics": _clean(run.metrics),
                     "series": {k: _fingerprint(run.series[k])
                                for k in ("state", "measured", "command", "rho_hat", "d_hat",
                                          "sliding_surface", "adaptive_gain")
                                if k in run.series}}
    controller = load_scenario(config_dir() / "scenarios" / "paper_controller.yaml")
    for controller_type, observer in (("pid", "none"), ("anftsm", "adaptive"),
                                      ("smc", "baseline")):
        base = controller.with_overrides(duration=3.0, controller={"type": controller_type},
                                         observer={"type": observer})
        batch = [base.with_overrides(seed=k, noise={"type": "uniform", "bound": 0.005 * k})
                 for k in range(1, 5)]
        out[f"batch/{controller_type}+{observer}"] = {
            "metrics": [_clean(m) for m in simulate_batch(batch, workers=1)]}
    # the arm's joint state in a batch: runs with and without it, arms of other geometries
    arm = {"model": "swinging_link", "start": 1.0, "stop": 2.0}
    base = controller.with_overrides(duration=3.0, arm=arm, sensor={"joint_states": True},
                                     observer={"type": "adaptive", "calibration_s": 0.5})
    batch = [base, base.with_overrides(seed=2, sensor={}),
             base.with_overrides(seed=3, arm={**arm, "mass": 0.12, "azimuth_deg": 10.0})]
    out["batch/anftsm+adaptive/joint-states"] = {
        "metrics": [_clean(m) for m in simulate_batch(batch, workers=1)]}
    for gyro in (500.0, 0.0):              # through the fault at 7 s
        s = controller.with_overrides(duration=8.0)
        run = simulate(s, sensor=MocapSensor(StreamConfig(mocap_hz=120.0, gyro_hz=gyro)),
                       chunk=s.steps)
        out[f"mocap/gyro{gyro:g}"] = {"metrics": _clean(run.metrics),
                                      "series": {"state": _fingerprint(run.series["state"]),
                                                 "command": _fingerprint(run.series["command"])}}
    return json.loads(json.dumps(out))      # as it reads back from the file


def differences(golden: dict, now: dict) -> list[str]:
    """Every case and field where ``now`` differs from ``golden``."""
    out = []
    for name in sorted(set(golden) | set(now)):
        if name not in now or name not in golden:
            out.append(f"{name}: only in {'golden' if name in golden else 'the current code'}")
            continue
        out += [f"{name}: {d}" for d in _diff(golden[name], now[name], "")]
    return out


def _diff(a, b, path: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in (_diff(a.get(k, "<missing>"), b.get(k, "<missing>"), f"{path}.{k}"))]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} -> {b!r}"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--write", action="store_true", help="record the golden numbers")
    args = parser.parse_args()
    now = measure()
    if args.write:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN} ({len(now)} cases)")
        return 0
    diff = differences(json.loads(GOLDEN.read_text()), now)
    print("\n".join(diff) if diff else f"identical: {len(now)} cases")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
