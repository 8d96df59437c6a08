"""The numbers a refactor must not change: metrics and series fingerprints of every shipped
scenario, with every method, on every core path (single run, batch, mocap loop).

    .venv/bin/python bench/golden.py --write     # record test/data/golden.json (before a change)
    .venv/bin/python bench/golden.py             # compare the current code against it

``test/test_golden.py`` runs the comparison in the suite. Floats are compared exactly (JSON keeps
every bit of a double) where numpy's math gives the bits it gave where the numbers were recorded
(``math_fingerprint``); wall-clock fields are left out. numpy's transcendental functions depend on
the CPU (on AVX-512 it dispatches sin, cos, exp, power, ... to SIMD code whose last bit differs
from the C library's on other CPUs): on a machine whose math differs, every float is compared to
a relative 1e-7 instead (the last bits, compounded over 30 s of closed loop, move a metric by at
most 1.4e-9 of itself, measured between an AVX-512 and an AVX2 machine, 2026-12-22), each
series by its per-column summary rather than its hash, and everything else exactly.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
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


#: s: how long a case runs after the event it is cut at. The proposed method (the scenario's
#: own) on the paper's scenarios at seed 1, and on ``realistic_light`` at seed 2, runs through
#: the last event (a fault's later steps, the arm's stop): the observer's code answers each.
#: The other cases run through the first event (the fault), whose code is
#: theirs: the methods without an observer (the arm, a disturbance of the plant, changes no code
#: path of theirs), the other methods with an observer (the same observer code, other inputs),
#: the other realistic plants (the same plant code, other numbers). Every code path is held
#: (docs/performance.md, "The test suite")
AFTER_LAST_EVENT_S = 1.0


def _through_last_event(s):
    """``s`` cut AFTER_LAST_EVENT_S after its last exogenous change (a fault's step, the arm's
    start) or the end of its arm motion, as the scenario's own events and windows tell them."""
    exo = s.exogenous
    last = max([t for t, _ in exo.events()] + [w[1] for w in exo.windows() if w[2] == "arm"],
               default=0.0)
    return s.with_overrides(duration=min(s.duration, last + AFTER_LAST_EVENT_S))


def _through_first_event(s):
    """``s`` cut AFTER_LAST_EVENT_S after its first exogenous change (its whole duration
    where it has none)."""
    first = min((t for t, _ in s.exogenous.events()), default=s.duration)
    return s.with_overrides(duration=min(s.duration, first + AFTER_LAST_EVENT_S))


#: the realistic scenarios that run every method, and their own method at seed 2; the others
#: of the family (the same plant code with other numbers: a heavier vehicle than modelled, 20 ms
#: of lag) run the proposed method and the PID through the first event, so every code path
#: stays held in less of the suite's time
EVERY_METHOD = ("realistic_light", "realistic_motor40")
#: of those, the one whose own method (seed 2) runs through the last event (the arm's stop):
#: the code that answers the arm is the same plant and observer code on the other (40 ms of
#: lag, whose code its runs through the fault hold at every step)
THROUGH_LAST_REALISTIC = ("realistic_light",)
SOME_METHODS = (("anftsm", "adaptive"), ("pid", "none"))
#: the one method run through the last event on the paper's scenarios (each scenario's own,
#: at seed 1; on the realistic plants its seed-2 run does it); the other methods with an
#: observer (the baseline observer, the same adaptive observer on SMC-FTC's inputs) run through
#: the first event: the observer's code that answers the later events (the arm's stop, a
#: fault's later steps) is held by this one
THROUGH_LAST = ("anftsm", "adaptive")


def _is_shipped(base, controller: str, observer: str) -> bool:
    """Whether the method (controller, observer) with every setting at its default is the
    scenario's own as shipped."""
    return (base.raw.get("controller") == {"type": controller}
            and base.raw.get("observer") == {"type": observer})


def _scenarios() -> dict:
    shipped = sorted((config_dir() / "scenarios").glob("*.yaml"))
    cases = {}
    for path in shipped:
        base = load_scenario(path)
        realistic = path.stem.startswith("realistic_")
        methods = SOME_METHODS if realistic and path.stem not in EVERY_METHOD else METHODS
        own = next((m for m in methods if _is_shipped(base, *m)), None)   # its own, if listed
        for controller, observer in methods:
            if (controller, observer) == own and path.stem in EVERY_METHOD:
                continue                            # held by the seed-2 case below
            s = base.with_overrides(controller={"type": controller}, observer={"type": observer})
            last = not realistic and (controller, observer) == THROUGH_LAST
            cut = _through_last_event if last else _through_first_event
            cases[f"{path.stem}/{controller}+{observer}"] = cut(s)
        # the scenario's own method and settings, another seed (through its last event on
        # THROUGH_LAST_REALISTIC; the paper's scenarios hold it at seed 1): on the realistic
        # plants that run every method, elsewhere only where the shipped settings are not a
        # method's above (the same code, other noise, would hold no other path)
        if path.stem in EVERY_METHOD or own is None:
            cut = (_through_last_event if path.stem in THROUGH_LAST_REALISTIC
                   else _through_first_event)
            cases[f"{path.stem}/shipped/seed2"] = cut(base).with_overrides(seed=2)
    controller = _through_last_event(
        load_scenario(config_dir() / "scenarios" / "paper_controller.yaml"))
    for kind in ("anftsm", "smc", "pid"):
        cases[f"paper_controller/decoupled/{kind}"] = _through_first_event(
            controller.with_overrides(plant={"model": "decoupled"}, controller={"type": kind},
                                      observer={"type": "none"}))
    cases["paper_controller/decoupled/anftsm+adaptive"] = controller.with_overrides(
        plant={"model": "decoupled"}, controller={"type": "anftsm"}, observer={"type": "adaptive"})
    cases["paper_controller/joint-states/anftsm+adaptive"] = controller.with_overrides(
        sensor={"joint_states": True})
    for controller_type, observer in (("anftsm", "adaptive"), ("pid", "none")):
        cases[f"extra-profiles/{controller_type}+{observer}"] = controller.with_overrides(
            duration=6.0, controller={"type": controller_type}, observer={"type": observer},
            **EXTRA)
    return cases


#: relative tolerance of a float where the machine's math differs from the recording's
REL_TOL = 1e-7
#: absolute floor of that tolerance (a value that is 0 in one and 1e-300 in the other)
ABS_TOL = 1e-12


def _fingerprint(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array, dtype=float).tobytes()).hexdigest()[:16]


def _summary(array: np.ndarray) -> list[float]:
    """A series as numbers a tolerance can compare: each column's sum of |x| and its last value
    (non-finite values as they are)."""
    a = np.asarray(array, dtype=float)
    a = a.reshape(len(a), -1)
    return [float(v) for v in np.abs(a).sum(axis=0)] + [float(v) for v in a[-1]]


def _series(run, keys) -> dict:
    return {"series": {k: _fingerprint(run.series[k]) for k in keys if k in run.series},
            "summary": {k: _summary(run.series[k]) for k in keys if k in run.series}}


def math_fingerprint() -> str:
    """The bits numpy's math gives on this machine: the functions the core calls, on arrays of
    the lengths SIMD loops split differently (1, 3, 8, 17, 1000) and on scalars."""
    h = hashlib.sha256()
    x = np.linspace(-3.0, 3.0, 1000) + 1e-3
    u = np.linspace(-0.999, 0.999, 1000)
    for n in (1, 3, 8, 17, 1000):
        a, b = x[:n], u[:n]
        for out in (np.sin(a), np.cos(a), np.exp(a), np.tanh(a), np.sqrt(np.abs(a)),
                    np.power(np.abs(a), 0.7), np.arcsin(b), np.arctan2(a, b + 2.0),
                    np.log(np.abs(a)), a.sum(), np.einsum("i,i->", a, b)):
            h.update(np.ascontiguousarray(out, dtype=float).tobytes())
    for v in x[::97]:
        h.update(np.array([np.sin(v), np.cos(v), np.exp(v), np.power(abs(v), 0.7),
                           np.arctan2(v, 1.5)]).tobytes())
    return h.hexdigest()[:16]


def _clean(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in WALL}


def measure() -> dict:
    """Every case's numbers (a few minutes on two cores)."""
    cases = _scenarios()
    runs = simulate_many(list(cases.values()))
    out = {}
    for name, run in zip(cases, runs):
        out[name] = {"metrics": _clean(run.metrics),
                     **_series(run, ("state", "measured", "command", "rho_hat", "d_hat",
                                     "sliding_surface", "adaptive_gain"))}
    controller = load_scenario(config_dir() / "scenarios" / "paper_controller.yaml")
    for controller_type, observer in (("pid", "none"), ("anftsm", "adaptive"),
                                      ("smc", "baseline")):
        base = controller.with_overrides(duration=3.0, controller={"type": controller_type},
                                         observer={"type": observer})
        batch = [base.with_overrides(seed=k, noise={"type": "uniform", "bound": 0.005 * k})
                 for k in range(1, 5)]
        out[f"batch/{controller_type}+{observer}"] = {
            "metrics": [_clean(m) for m in simulate_batch(batch, workers=1, vectorize=True)]}
    # the arm's joint state in a batch: runs with and without it, arms of other geometries
    arm = {"model": "swinging_link", "start": 1.0, "stop": 2.0}
    base = controller.with_overrides(duration=3.0, arm=arm, sensor={"joint_states": True},
                                     observer={"type": "adaptive", "calibration_s": 0.5})
    batch = [base, base.with_overrides(seed=2, sensor={}),
             base.with_overrides(seed=3, arm={**arm, "mass": 0.12, "azimuth_deg": 10.0})]
    out["batch/anftsm+adaptive/joint-states"] = {
        "metrics": [_clean(m) for m in simulate_batch(batch, workers=1, vectorize=True)]}
    for gyro in (500.0, 0.0):              # through the fault at 7 s
        s = controller.with_overrides(duration=8.0)
        run = simulate(s, sensor=MocapSensor(StreamConfig(mocap_hz=120.0, gyro_hz=gyro)),
                       chunk=s.steps)
        out[f"mocap/gyro{gyro:g}"] = {"metrics": _clean(run.metrics),
                                      **_series(run, ("state", "command"))}
    # as it reads back from the file
    return json.loads(json.dumps({"math": math_fingerprint(), "cases": out}))


def exact(golden: dict, now: dict) -> bool:
    """Whether ``now`` was measured with the math ``golden`` was recorded with (bits compared)."""
    return golden.get("math") == now.get("math")


def differences(golden: dict, now: dict) -> list[str]:
    """Every case and field where ``now`` differs from ``golden``: every bit where the two were
    measured with the same math (:func:`exact`), else to REL_TOL, the series by their summaries."""
    same = exact(golden, now)
    old, new = golden["cases"], now["cases"]
    out = []
    for name in sorted(set(old) | set(new)):
        if name not in new or name not in old:
            out.append(f"{name}: only in {'golden' if name in old else 'the current code'}")
            continue
        a, b = old[name], new[name]
        if not same:
            a, b = ({k: v for k, v in c.items() if k != "series"} for c in (a, b))
        out += [f"{name}: {d}" for d in _diff(a, b, "", same)]
    return out


def _diff(a, b, path: str, same: bool = True) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in _diff(a.get(k, "<missing>"), b.get(k, "<missing>"), f"{path}.{k}", same)]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b))
                for d in _diff(x, y, f"{path}[{i}]", same)]
    return [] if a == b or (not same and _close(a, b)) else [f"{path}: {a!r} -> {b!r}"]


def _close(a, b) -> bool:
    """Two floats within the tolerance of another machine's math (NaN equals NaN)."""
    if not (isinstance(a, float) and isinstance(b, float)):
        return False
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=ABS_TOL)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--write", action="store_true", help="record the golden numbers")
    args = parser.parse_args()
    now = measure()
    if args.write:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN} ({len(now['cases'])} cases)")
        return 0
    golden = json.loads(GOLDEN.read_text())
    diff = differences(golden, now)
    how = ("bit for bit" if exact(golden, now) else
           f"to a relative {REL_TOL:g}: this machine's math differs from the recording's")
    print("\n".join(diff) if diff else f"identical, {how}: {len(now['cases'])} cases")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
