"""Every deviation from the paper, measured: the default against the paper's literal choice,
one change at a time, worst case over seeds 1-5. docs/method.md quotes this script's output.

Run: .venv/bin/python bench/ablation.py [controller|observer|realistic]
"""

import sys
from pathlib import Path

import numpy as np

from aerial_ftc.compare import fmt, worst
from aerial_ftc.core.metrics import estimation_after_steps
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate_batch, simulate_many

SCENARIOS = Path(__file__).resolve().parent.parent / "config" / "scenarios"
SEEDS = range(1, 6)
TABLE2_BOTH_LOOPS = {loop: {"lambda": 10, "mu": 50, "h": 1.4, "Gamma": 0.6, "eta1": 0.5,
                            "eta2": 0.5, "xi1": 0.5, "xi2": 2.0}
                     for loop in ("position", "attitude")}

CONTROLLER_CASES = [
    ("default (odd reaching law, boundary layers, bounded D-hat, filters)", {}),
    ("Table 2 gains in both loops of the cascade", TABLE2_BOTH_LOOPS),
    ("sgn(s) instead of the boundary layers (phi = 0)",
     {"position": {"boundary": 0.0}, "attitude": {"boundary": 0.0}}),
    ("pure eq. (26): no dead zone, leakage or bound", {"adaptation": "pure"}),
    ("command filter at 40 rad/s instead of 20", {"command_filter": {"omega_n": 40.0}}),
    ("no measurement filter", {"filter_hz": 0.0}),
]

OBSERVER_CASES = [
    ("default", {}),
    ("Delta = 0.001 (the paper's)", {"delta": 0.001}),
    ("no FAFE term (eq. 9 alone)", {"fafe": 0.0}),
    ("no normalization of the gradient", {"normalization": 0.0}),
    ("alpha = 3 (the paper's) with u_n = 2", {"alpha": 3.0, "normalization": 2.0}),
    ("no input filter", {"input_filter_hz": 0.0}),
    ("no gate (u_min = 0)", {"u_min": 0.0}),
    ("kappa-hat without dead zone", {"kappa_dead_zone": 0.0}),
    ("no high band's check (band_check_hz 0: eq. 9 alone)", {"band_check_hz": 0.0}),
    ("d-hat not held where the band holds rho-hat (band_holds_d_hat false)",
     {"band_holds_d_hat": False}),
    ("the start's gain not set by the band (band_sets_gain false)", {"band_sets_gain": False}),
    ("the band's window restarted once after a change (band_resettle_s 0)",
     {"band_resettle_s": 0.0}),
    ("the band before a restart not held while it settles (band_holds_restart false)",
     {"band_holds_restart": False}),
    ("a rho-hat above the band not returned to it (band_return_s 0)", {"band_return_s": 0.0}),
    ("the band's least half-width 0.03 (band_width, the default before item 16)",
     {"band_width": 0.03}),
    ("the start's gain not lowered by the band (band_lowers_gain false)",
     {"band_lowers_gain": False}),
    ("a rho-hat above the band returned to its upper edge only (band_return_to edge)",
     {"band_return_to": "edge"}),
]


def controllers():
    base = load_scenario(SCENARIOS / "paper_controller.yaml")
    print("| ANFTSM-FTC on the quadrotor, paper_controller.yaml | status | settle x y z (s) | "
          "att. recovery after fault (s) | arm dev. (cm) | chattering (N/s) | saturation (%) | "
          "peak D-hat |")
    print("|---|---|---|---|---|---|---|---|")
    for label, change in CONTROLLER_CASES:
        runs = [base.with_overrides(seed=k, controller={"type": "anftsm", **change}) for k in SEEDS]
        ms = simulate_batch(runs)
        status = sorted({m["status"] for m in ms})
        ok = [m for m in ms if m["status"] == "ok"]
        settle = worst(m["settling_time_s"][c] for m in ok for c in "xyz") if ok else None
        rec = worst(m["fault_recovery_time_s"][c][0] for m in ok
                    for c in ("roll", "pitch", "yaw")) if ok else None
        arm = max((m["max_deviation_m"][1] or 0) for m in ok) if ok else None
        chat = np.mean([m["chattering_N_per_s"] for m in ok]) if ok else None
        sat = max(m["saturation_fraction"] for m in ok) if ok else None
        peak = simulate_many([runs[0]])[0].series["adaptive_gain"].max() if ok else None
        print(f"| {label} | {'/'.join(status)} | {fmt(settle)} | {fmt(rec)} | {fmt(arm, 100)} | "
              f"{fmt(chat, digits=0)} | {fmt(sat, 100)} | {fmt(peak, digits=1)} |")


def observers():
    base = load_scenario(SCENARIOS / "paper_observer.yaml")
    print("| adaptive observer, paper_observer.yaml | roll worst 0.5 s after each step | "
          "yaw RMSE after 6 s | pitch max | roll delay (s) |")
    print("|---|---|---|---|---|")
    for label, change in OBSERVER_CASES:
        runs = simulate_many([base.with_overrides(seed=k, observer={"type": "adaptive", **change})
                              for k in SEEDS])
        est = [estimation_after_steps(r.scenario.dt, r.series["rho"], r.series["rho_hat"],
                                      rmse_from_s=6.0)
               for r in runs]
        delay = worst(d for r in runs for d in r.metrics["fault_estimation"]["roll"]["delay_s"])
        print(f"| {label} | {fmt(max(e['roll']['worst_after_settle'] for e in est), digits=3)} | "
              f"{fmt(max(e['yaw']['rmse_from'] for e in est), digits=3)} | "
              f"{fmt(max(e['pitch']['max_error'] for e in est), digits=3)} | "
              f"{fmt(delay, digits=3)} |")


def rotor_loss(loss: float, onset: float = 7.0) -> dict:
    """One rotor's loss of lift (at 7 s), in place of the paper's attitude-channel fault."""
    return {"channel": "rotor_1", "profile": "step", "schedule": [[onset, loss]]}


#: the additions for a real vehicle, each taken away alone (docs/method.md, "On a real vehicle"):
#: (label, scenario file, controller, nominal, observer and sensor changes[, other overrides])
REALISTIC_CASES = [
    ("default (observer told of the lag, bounded 1/(1 - rho_hat), keep-thrust allocation, "
     "reference filter, z bias estimate, 2 s calibration, the high band's check)",
     "realistic_motor40", {}, {}, {}, {}),
    ("no high band's check (observer band_check_hz 0: eq. 9 alone)", "realistic_motor40", {}, {},
     {"band_check_hz": 0.0}, {}),
    ("d-hat not held where the band holds rho-hat (band_holds_d_hat false)", "realistic_motor40",
     {}, {}, {"band_holds_d_hat": False}, {}),
    ("the band's window restarted once after a change (band_resettle_s 0)", "realistic_motor40",
     {}, {}, {"band_resettle_s": 0.0}, {}),
    ("the band before a restart not held while it settles (band_holds_restart false)",
     "realistic_motor40", {}, {}, {"band_holds_restart": False}, {}),
    ("a rho-hat above the band not returned to it (band_return_s 0)", "realistic_motor40", {},
     {}, {"band_return_s": 0.0}, {}),
    ("the start's gain not lowered by the band (band_lowers_gain false)", "realistic_heavy", {},
     {}, {"band_lowers_gain": False}, {}),
    ("a rho-hat above the band returned to its upper edge only (band_return_to edge)",
     "realistic_motor40", {}, {}, {"band_return_to": "edge"}, {}),
    ("observer not told of the motor lag (nominal motor_tau = 0)", "realistic_motor40", {},
     {"motor_tau": 0.0}, {}, {}),
    ("1/(1 - rho_hat) up to 100 (fault_gain_max 100: the projection's 10 binds)",
     "realistic_motor40", {"fault_gain_max": 100.0}, {}, {}, {}),
    ("airmode allocation (thrust raised to make room for torque)", "realistic_motor40",
     {"allocation": "airmode"}, {}, {}, {}),
    ("no reference filter (the step handed to the position loop)", "realistic_motor40",
     {"reference_filter": None}, {}, {}, {}),
    ("observer not told, and no bound", "realistic_motor40", {"fault_gain_max": 100.0},
     {"motor_tau": 0.0}, {}, {}),
    ("observer not told, and airmode", "realistic_motor40", {"allocation": "airmode"},
     {"motor_tau": 0.0}, {}, {}),
    ("observer not told, no bound, airmode (the issue's measured setting)", "realistic_motor40",
     {"fault_gain_max": 100.0, "allocation": "airmode"}, {"motor_tau": 0.0}, {}, {}),
    ("the arm's joint state measured (sensor.joint_states)", "realistic_motor40", {}, {}, {},
     {"joint_states": True}),
    ("heavy vehicle (mass +15 %, inertia +25 %): default", "realistic_heavy", {}, {}, {}, {}),
    ("heavy: no z bias estimate (bias_gain 0)", "realistic_heavy",
     {"position": {"bias_gain": [0.0, 0.0, 0.0]}}, {}, {}, {}),
    ("heavy: no calibration (calibration_s 0)", "realistic_heavy", {}, {},
     {"calibration_s": 0.0}, {}),
    ("heavy: the arm's joint state measured", "realistic_heavy", {}, {}, {},
     {"joint_states": True}),
    ("heavy: no high band's check", "realistic_heavy", {}, {}, {"band_check_hz": 0.0}, {}),
    ("heavy: the band's window restarted once (band_resettle_s 0)", "realistic_heavy", {}, {},
     {"band_resettle_s": 0.0}, {}),
    ("light vehicle (mass -15 %, inertia -25 %): default", "realistic_light", {}, {}, {}, {}),
    ("light: no calibration (calibration_s 0)", "realistic_light", {}, {},
     {"calibration_s": 0.0}, {}),
    ("light: no high band's check", "realistic_light", {}, {}, {"band_check_hz": 0.0}, {}),
    ("rotor 1 loses 0.5 of its lift at 7 s: default", "paper_controller", {}, {}, {}, {},
     {"faults": [rotor_loss(0.5)]}),
    ("rotor 1 at 0.5: no attitude bias estimate (attitude bias_gain 0)", "paper_controller",
     {"attitude": {"bias_gain": [0.0] * 3}}, {}, {}, {}, {"faults": [rotor_loss(0.5)]}),
    ("rotor 1 at 0.5: the attitude bias gated at hover (bias_speed 1 rad/s)",
     "paper_controller", {"attitude": {"bias_speed": [1.0] * 3}}, {}, {}, {},
     {"faults": [rotor_loss(0.5)]}),
    ("rotor 1 at 0.5 from 1 s (the observer's healthy start: rho_hat held at 0): default",
     "paper_controller", {}, {}, {}, {}, {"faults": [rotor_loss(0.5, 1.0)]}),
    ("rotor 1 at 0.5 from 1 s: the attitude bias gated at hover (bias_speed 1 rad/s)",
     "paper_controller", {"attitude": {"bias_speed": [1.0] * 3}}, {}, {}, {},
     {"faults": [rotor_loss(0.5, 1.0)]}),
    ("rotor 1 loses 0.6 of its lift at 7 s: default", "paper_controller", {}, {}, {}, {},
     {"faults": [rotor_loss(0.6)]}),
    ("rotor 1 at 0.6: no attitude bias estimate", "paper_controller",
     {"attitude": {"bias_gain": [0.0] * 3}}, {}, {}, {}, {"faults": [rotor_loss(0.6)]}),
    ("the measurement 5 ms late (sensor.delay_s 0.005), the observer told of it: default",
     "paper_controller", {}, {}, {}, {"delay_s": 0.005}),
    ("5 ms late, the observer not told (measurement_delay_s 0)", "paper_controller", {}, {},
     {"measurement_delay_s": 0.0}, {"delay_s": 0.005}),
    ("the measurement 2 ms late, the observer told of it: default", "paper_controller", {}, {},
     {}, {"delay_s": 0.002}),
    ("2 ms late, the observer not told (measurement_delay_s 0)", "paper_controller", {}, {},
     {"measurement_delay_s": 0.0}, {"delay_s": 0.002}),
]


def _arm_error(r, channels: slice) -> float:
    inside = (r.t >= 17.0) & (r.t < 21.0)
    if not inside.any():                  # the run ended before the arm moved
        return float("nan")
    return float(np.abs(r.series["rho_hat"][inside, channels]
                        - r.series["rho"][inside, channels]).max())


def realistic():
    print("| ANFTSM-FTC + adaptive observer, seeds 1-5 | scenario | status | settle x y z (s) | "
          "fault dev. (cm) | arm dev. (cm) | saturation (%) | max rho_hat 2-7 s | "
          "arm abs(rho_hat - rho) roll, pitch | yaw |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, name, controller, nominal, observer, sensor, *more in REALISTIC_CASES:
        base = load_scenario(SCENARIOS / f"{name}.yaml", **(more[0] if more else {}))
        runs = simulate_many([base.with_overrides(
            seed=k, controller={"type": "anftsm", **controller},
            nominal={**base.raw.get("nominal", {}), **nominal},
            observer={"type": "adaptive", **observer}, sensor=sensor or None) for k in SEEDS])
        ms = [r.metrics for r in runs]
        status = sorted({m["status"] for m in ms})
        settle = worst(m["settling_time_s"][c] for m in ms for c in "xyz")
        dev = [worst(m["max_deviation_m"][i] for m in ms) for i in (0, 1)]
        sat = max(m["saturation_fraction"] for m in ms)
        false = max(float(r.series["rho_hat"][(r.t >= 2.0) & (r.t < 7.0)].max()) for r in runs)
        arm = [max(_arm_error(r, c) for r in runs) for c in (slice(0, 2), slice(2, 3))]
        print(f"| {label} | {name} | {'/'.join(status)} | {fmt(settle)} | {fmt(dev[0], 100)} | "
              f"{fmt(dev[1], 100)} | {fmt(sat, 100)} | {fmt(false, digits=3)} | "
              f"{fmt(arm[0], digits=3)} | {fmt(arm[1], digits=3)} |")


if __name__ == "__main__":
    which = sys.argv[1:] or ["controller", "observer", "realistic"]
    tables = {"controller": controllers, "observer": observers, "realistic": realistic}
    for i, name in enumerate(n for n in tables if n in which):
        if i:
            print()             # a blank line: each table stands alone in the output
        tables[name]()
