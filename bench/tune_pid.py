"""The PID tuning record: each step of docs/baselines.md, measured on the paper's controller
scenario (quadrotor, noise on) for seeds 1-5. Run: .venv/bin/python bench/tune_pid.py"""

import statistics
import sys
from pathlib import Path

from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate_batch

SCENARIO = Path(__file__).resolve().parent.parent / "config" / "scenarios" / "paper_controller.yaml"

STEPS = [
    ("1 pole placement, no integral, no filter",
     {"position": {"ki": 0}, "rate": {"ki": 0}, "filter_hz": 0}),
    ("2 + integrals (position ki [1.5 1.5 3])",
     {"position": {"ki": [1.5, 1.5, 3.0], "i_zone": 10.0}, "filter_hz": 0}),
    ("3 + integral zone 5 cm, ki [1 1 2]", {"filter_hz": 0}),
    ("4 + 40 Hz measurement filter (default)", {}),
    ("5   20 Hz filter instead", {"filter_hz": 20.0}),
]


def main(seeds=(1, 2, 3, 4, 5)):
    base = load_scenario(SCENARIO)
    print(f"{'step':44s} {'settle x/y/z worst (s)':>24s} {'fault dev (cm)':>15s} "
          f"{'arm dev (cm)':>13s} {'chatter (N/s)':>14s} {'sat %':>6s}")
    for label, gains in STEPS:
        runs = [base.with_overrides(seed=k, controller={"type": "pid", **gains}) for k in seeds]
        ms = simulate_batch(runs)
        settle = [max(m["settling_time_s"][c] or float("inf") for m in ms) for c in "xyz"]
        print(f"{label:44s} {'/'.join(f'{v:.2f}' for v in settle):>24s} "
              f"{100 * max(m['max_deviation_m'][0] for m in ms):15.2f} "
              f"{100 * max(m['max_deviation_m'][1] for m in ms):13.2f} "
              f"{statistics.mean(m['chattering_N_per_s'] for m in ms):14.0f} "
              f"{100 * max(m['saturation_fraction'] for m in ms):6.2f}")
        if any(m["status"] != "ok" for m in ms):
            print("   diverged:", [m["seed"] for m in ms if m["status"] != "ok"])


if __name__ == "__main__":
    sys.exit(main())
