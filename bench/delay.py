"""Measurement delay on a lagging vehicle (docs/method.md, "Measurement delay"): the paper's
scenario with 40 ms (or 20 ms) of motor lag, drag, a vehicle lighter than modelled, and a state
5-10 ms late, from the paper's start and from a far one; each method with the controller's
attitude predicted over the delay (the default, ``controller.measurement_delay_s`` from
``sensor.delay_s``) and without (``measurement_delay_s: 0``).

    .venv/bin/python bench/delay.py                      # seeds 1-3, the project's plant
    .venv/bin/python bench/delay.py --plant rotorpy --seeds 1

Per case and method: the runs that ended `ok`, the worst settling time (x y z within 2 cm),
deviation after the fault and during the arm motion, saturation, and the healthy rho-hat after
2 s (the observer's methods). The case class was found by a sweep of other vehicles and starts
(2026-12-22): without the prediction the proposed method was lost or saturated where SMC-FTC
flew.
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
INERTIA = (0.010, 0.008, 0.015)          # Table 1, kg m^2
FAR = {"position": [1.9, -1.5, 2.3], "attitude": [0.5, -0.5, 0.5]}
#: (label, motor lag s, delay s, truth's mass and inertia against the model, start)
CASES = (("40 ms, 10 ms late, inertia -25 %", 0.04, 0.010, 1.0, 0.75, None),
         ("40 ms, 10 ms late, light", 0.04, 0.010, 0.85, 0.75, None),
         ("40 ms, 10 ms late, model right", 0.04, 0.010, 1.0, 1.0, None),
         ("20 ms, 10 ms late, light", 0.02, 0.010, 0.85, 0.75, None),
         ("40 ms, 10 ms late, light, far start", 0.04, 0.010, 0.85, 0.75, FAR))
FAULT_S, ARM = 5.0, (9.0, 13.0)


def scenario(case, method, predicted: bool, seed: int, plant_model: str, healthy: bool):
    _, tau, delay, mass, inertia, start = case
    controller, observer = METHODS[method]
    nominal = {"inertia": list(INERTIA), "motor_tau": tau, "drag": [0.1] * 3}
    plant = {**nominal, "model": plant_model, "mass": 1.121 * mass,
             "inertia": [inertia * v for v in INERTIA]}
    faults = [] if healthy else [{"channel": c, "profile": "step", "schedule": [[FAULT_S, 0.15]]}
                                 for c in ("roll", "pitch", "yaw")]
    overrides = {"initial_state": start} if start else {}
    return load_scenario(
        ROOT / "config" / "scenarios" / "paper_controller.yaml", seed=seed, duration=16.0,
        plant=plant, nominal=nominal, faults=faults, sensor={"delay_s": delay},
        arm={"model": "swinging_link", "start": ARM[0], "stop": ARM[1]},
        controller={"type": controller, **({} if predicted else {"measurement_delay_s": 0.0})},
        observer={"type": observer}, **overrides)


def measure(run, healthy: bool) -> dict:
    m = run.metrics
    out = {"ok": m["status"] == "ok", "status": m["status"],
           "settle": max(m["settling_time_s"][c] or math.inf for c in "xyz"),
           "deviation": max((d for d in m["max_deviation_m"] if d is not None), default=math.inf),
           "saturation": m["saturation_fraction"], "rho": None}
    if healthy and "rho_hat" in run.series:
        rho = run.series["rho_hat"][run.t >= 2.0]
        out["rho"] = float(np.max(rho)) if np.isfinite(rho).all() else math.inf
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plant", default="quadrotor", help="plant model (e.g. rotorpy)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 1..N (default 3)")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    seeds = list(range(1, args.seeds + 1))
    # the faulty runs on every seed, the healthy vehicle (its rho-hat) on the first
    jobs = [(case, method, predicted, healthy, seed)
            for case in CASES for method in METHODS for predicted in (True, False)
            for healthy, some in ((False, seeds), (True, seeds[:1])) for seed in some]
    runs = simulate_many([scenario(c, m, p, s, args.plant, h) for c, m, p, h, s in jobs],
                         workers=args.workers)
    rows: dict = {}
    for (case, method, predicted, healthy, _), run in zip(jobs, runs):
        rows.setdefault((case[0], method, predicted), []).append((healthy, measure(run, healthy)))
    print(f"plant {args.plant}, seeds 1-{args.seeds}; each cell the worst over the seeds; "
          "rho-hat: a healthy vehicle's largest estimate after 2 s")
    print("| case | method | attitude predicted | ok | settling (s) | deviation (cm) | "
          "saturation (%) | healthy rho-hat |")
    print("|---|---|---|---|---|---|---|---|")
    for (label, method, predicted), results in rows.items():
        faulty = [r for h, r in results if not h]
        healthy = [r for h, r in results if h]
        ok = sum(r["ok"] for r in faulty + healthy)
        rho = [r["rho"] for r in healthy if r["rho"] is not None]
        print(f"| {label} | {method} | {'yes' if predicted else 'no'} | "
              f"{ok}/{len(results)} | {max(r['settle'] for r in faulty):.2f} | "
              f"{100 * max(r['deviation'] for r in faulty):.2f} | "
              f"{100 * max(r['saturation'] for r in faulty + healthy):.2f} | "
              f"{f'{max(rho):.3f}' if rho else '–'} |")


if __name__ == "__main__":
    main()
