"""The mocap bridge's estimator on a synthetic stream of the paper's manoeuvre
(docs/hardware.md).

    .venv/bin/python bench/mocap.py [--mocap-hz 120] [--accel-psd 20] [--seeds 1-5]

The true trajectory is the core run of paper_controller.yaml (ANFTSM + adaptive observer,
noise off); a mocap stream samples it (position noise 1 mm, orientation 0.5 deg per axis,
5 ms latency) and a gyro at 500 Hz (0.01 rad/s). Each estimate, made when a pose arrives and
predicted over the known latency, is compared with the true state at that moment.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from aerial_ftc.core.estimator import EstimatorConfig
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.sensors import MocapSensor, StreamConfig
from aerial_ftc.core.sensors import stream_errors as evaluate
from aerial_ftc.core.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mocap-hz", type=float, default=120.0)
    ap.add_argument("--accel-psd", type=float, default=EstimatorConfig.accel_psd)
    ap.add_argument("--angular-accel-psd", type=float, default=EstimatorConfig.angular_accel_psd)
    ap.add_argument("--seeds", default="1-5")
    ap.add_argument("--closed-loop", action="store_true",
                    help="also fly paper_controller.yaml on the stream")
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split("-"))
    if args.closed_loop:
        closed_loop(list(range(a, b + 1)), (100.0, 120.0, 240.0))
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", noise=None)
    truth = simulate(s).series["state"]
    stream = StreamConfig(mocap_hz=args.mocap_hz)
    for until, what in ((3.0, "manoeuvre 0-3 s"), (None, "whole 30 s run")):
        for use_gyro in (True, False):
            est = EstimatorConfig(accel_psd=args.accel_psd,
                                  angular_accel_psd=args.angular_accel_psd,
                                  latency_s=stream.latency_s)
            rows = [evaluate(truth, s.dt, stream, est, seed, use_gyro, until)
                    for seed in range(a, b + 1)]
            worst = {k: max(r[k] for r in rows)
                     for k in ("velocity_rmse", "rate_rmse", "position_rmse", "delay_s")}
            print(f"{args.mocap_hz:g} Hz, {what}, {'gyro' if use_gyro else 'pose only'}: "
                  f"velocity RMSE {worst['velocity_rmse']:.4f} m/s (3-D; per axis "
                  f"{np.round(rows[0]['velocity_rmse_axis'], 4).tolist()}), body-rate RMSE "
                  f"{worst['rate_rmse']:.4f} rad/s, position RMSE "
                  f"{1000 * worst['position_rmse']:.2f} mm, velocity delay "
                  f"{1000 * worst['delay_s']:.0f} ms (worst over seeds {a}-{b})")


def closed_loop(seeds, rates=(120.0,)):
    """paper_controller.yaml flown on the synthetic mocap (+ gyro) through the estimator."""
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml")
    for hz in rates:
        for gyro in (500.0, 0.0):
            runs = [simulate(s.with_overrides(seed=seed),
                             sensor=MocapSensor(StreamConfig(mocap_hz=hz, gyro_hz=gyro)),
                             chunk=s.steps) for seed in seeds]
            rows = [r.metrics for r in runs]
            # the healthy vehicle's estimate, between the observer's start and the fault at 7 s
            healthy = max(float(np.abs(r.series["rho_hat"][(r.t >= 2.0) & (r.t < 7.0)]).max())
                          for r in runs)
            status = sorted({m["status"] for m in rows})
            settle = [max(m["settling_time_s"][c] or math.inf for c in "xyz") for m in rows]
            dev = [max((d if d is not None else math.inf) for d in m["max_deviation_m"])
                   for m in rows]
            rec = [max(max(v or 0.0 for v in m["fault_recovery_time_s"][c]) for c in "xyz")
                   for m in rows]
            print(f"closed loop {hz:g} Hz, {'gyro 500 Hz' if gyro else 'pose only'}: "
                  f"status {status}, x y z within 2 cm after {max(settle):.2f} s, largest "
                  f"deviation in the fault and arm windows {100 * max(dev):.2f} cm, back in the "
                  f"band after {max(rec):.2f} s at most, chattering "
                  f"{np.mean([m['chattering_N_per_s'] for m in rows]):.0f} N/s, saturation "
                  f"{100 * max(m['saturation_fraction'] for m in rows):.2f} %, healthy "
                  f"rho_hat 2-7 s at most {healthy:.3f} (seeds {seeds[0]}-{seeds[-1]})")


if __name__ == "__main__":
    main()
