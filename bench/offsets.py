"""Large offsets (docs/method.md, "On a real vehicle"): 50 random starts up to 2 m per axis and
0.5 rad per angle from the paper's target, a 15 % fault at 10 s, each method with and without
the reference filter; worst case over the starts.

    .venv/bin/python bench/offsets.py
    .venv/bin/python bench/offsets.py --plant rotorpy --drag 0.1 --motor-tau 0.02 --filter on

The observer and the controller believe the plant (the nominal model is the truth: told of the
lag and, on RotorPy, of the rotation's damping).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate_many

ROOT = Path(__file__).resolve().parents[1]
METHODS = {"ANFTSM-FTC + adaptive observer": ("anftsm", "adaptive"),
           "SMC-FTC + adaptive observer": ("smc", "adaptive"), "cascaded PID": ("pid", "none")}
STARTS = 50


def starts(seed: int = 12) -> list[dict]:
    rng = np.random.default_rng(seed)
    target = np.array([-0.1, 0.5, 0.3])
    return [{"position": (target + rng.uniform(-2.0, 2.0, 3)).round(3).tolist(),
             "attitude": rng.uniform(-0.5, 0.5, 3).round(3).tolist()} for _ in range(STARTS)]


def measure(run) -> dict:
    state, ref = run.series["state"], run.series["reference"]
    start, target = state[0, :3], ref[0, :3]
    # overshoot: how far past the target each axis went, opposite to where it came from
    side = np.sign(start - target)
    overshoot = float(np.max(np.maximum(0.0, -(state[:, :3] - target) * side)))
    climb = float(state[:, 2].max() - max(start[2], target[2]))
    settle = max(run.metrics["settling_time_s"][c] or math.inf for c in "xyz")
    return {"status": run.metrics["status"], "settle": settle, "overshoot": overshoot,
            "climb": climb, "saturation": run.metrics["saturation_fraction"]}


def main(plant: dict | None = None, filters: tuple[bool, ...] = (False, True)) -> None:
    fault = [{"channel": c, "profile": "step", "schedule": [[10.0, 0.15]]}
             for c in ("roll", "pitch", "yaw")]
    base = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=12.0,
                         arm=None, faults=fault)
    if plant:
        base = base.with_overrides(plant={**(base.raw.get("plant") or {}), **plant})
    jobs = []
    for label, (c, o) in METHODS.items():
        for shaped in filters:
            for k, start in enumerate(starts()):
                ctrl = {"type": c, "reference_filter": {} if shaped else None}
                jobs.append((label, shaped, base.with_overrides(
                    seed=k + 1, initial_state=start, controller=ctrl, observer={"type": o})))
    runs = simulate_many([s for _, _, s in jobs])
    print("| method | reference filter | lost or diverged | worst settle xyz (s) | "
          "runs settled <= 4 s | worst overshoot (m) | worst climb above max(start, target) (m) | "
          "worst saturation (%) |")
    print("|---|---|---|---|---|---|---|---|")
    for label in METHODS:
        for shaped in filters:
            rows = [measure(r) for (lab, sh, _), r in zip(jobs, runs)
                    if lab == label and sh == shaped]
            bad = sum(r["status"] != "ok" for r in rows)
            worst = {k: max(r[k] for r in rows)
                     for k in ("settle", "overshoot", "climb", "saturation")}
            print(f"| {label} | {'on' if shaped else 'off'} | {bad} | {worst['settle']:.2f} | "
                  f"{sum(r['settle'] <= 4.0 for r in rows)}/{len(rows)} | "
                  f"{worst['overshoot']:.3f} | {worst['climb']:.3f} | "
                  f"{100 * worst['saturation']:.2f} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="large offsets: 50 random starts, a fault at 10 s")
    parser.add_argument("--plant", default=None, help="plant.model, e.g. rotorpy")
    parser.add_argument("--drag", type=float, default=None,
                        help="plant.drag on every body axis (N s/m); on rotorpy its aerodynamics")
    parser.add_argument("--motor-tau", type=float, default=None, help="plant.motor_tau (s)")
    parser.add_argument("--filter", choices=("on", "off", "both"), default="both",
                        help="the controllers' reference filter")
    args = parser.parse_args()
    plant = {k: v for k, v in (("model", args.plant), ("motor_tau", args.motor_tau),
                               ("drag", None if args.drag is None else [args.drag] * 3))
             if v is not None}
    main(plant, {"on": (True,), "off": (False,), "both": (False, True)}[args.filter])
