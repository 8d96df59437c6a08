"""The method on a vehicle closer to a real one (docs/method.md, "On a real vehicle"): the
realistic scenario family (motor lag, drag, model error) and the paper's scenario at every motor
time constant, for each method, seeds 1-5, worst case over the seeds.

    .venv/bin/python bench/realistic.py [family] [observer] [sweep]   # docs/method.md's tables
    .venv/bin/python bench/realistic.py healthy  # false faults over the whole run, the arm too
    .venv/bin/python bench/realistic.py family --joint-states  # the arm's joint state measured
    .venv/bin/python bench/realistic.py sweep --plant rotorpy  # the same on another plant
    .venv/bin/python bench/realistic.py family --band-check 0  # the high band's check off
    .venv/bin/python bench/realistic.py observer --observer 'band_channels=[roll, pitch]'

Every run flies alone (simulate_many), so a plant that refuses batches (rotorpy) runs as well.
The observer believes the nominal model, as every run does: on RotorPy with drag it takes the
damping of the rotation the rotor drag gives (observer.nominal_rate_damping); "not told" in the
sweep is the motor lag only.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import yaml

from aerial_ftc.compare import METHODS, method_scenario
from aerial_ftc.core.faults import ATTITUDE_CHANNELS
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate_many

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "config" / "scenarios"
SEEDS = (1, 2, 3, 4, 5)
#: s, the motor time constants of the sweep
TAUS = (0.005, 0.01, 0.02, 0.04)


def row(runs) -> str:
    """Worst case over the seeds: status, settling of x y z, deviation after the fault and during
    the arm motion, largest error after settling, saturation, false rho_hat, arm |rho_hat - rho|."""
    status = sorted({r.metrics["status"] for r in runs})
    settle = max(max(r.metrics["settling_time_s"][c] or math.inf for c in "xyz") for r in runs)
    dev = [max(_deviation(r, i) for r in runs) for i in range(2)]
    box = max(_after_settling(r) for r in runs)
    sat = max(r.metrics["saturation_fraction"] for r in runs)
    false = max(_window(r, 2.0, 7.0, absolute=True) for r in runs)
    arm = max(_window(r, 17.0, 21.0, channels=slice(0, 2)) for r in runs)
    arm_yaw = max(_window(r, 17.0, 21.0, channels=slice(2, 3)) for r in runs)
    return (f"{'/'.join(status):8s} | {settle:5.2f} | {100 * dev[0]:5.2f} | {100 * dev[1]:5.2f} | "
            f"{box:6.3f} | {100 * sat:5.2f} | {_fmt(false)} | {_fmt(arm)} | {_fmt(arm_yaw)}")


def _deviation(r, i: int) -> float:
    """The largest deviation (m) in event window i (0: the fault, 1: the arm); inf if it never
    settled."""
    devs = r.metrics["max_deviation_m"]
    if len(devs) <= i:
        return math.nan
    return math.inf if devs[i] is None else devs[i]


def _fmt(v: float) -> str:
    return "  -  " if math.isnan(v) else f"{v:5.3f}"


def _after_settling(r) -> float:
    """The largest distance from the target after the run settled (m; inf if it never did)."""
    settle = max(r.metrics["settling_time_s"][c] or math.inf for c in "xyz")
    if not math.isfinite(settle):
        return math.inf
    err = np.linalg.norm(r.series["state"][:, :3] - r.series["reference"][:, :3], axis=1)
    return float(err[r.t >= settle].max())


ALL_CHANNELS = slice(0, 3)


def _window(r, t0: float, t1: float, absolute: bool = False,
            channels: slice = ALL_CHANNELS) -> float:
    """max rho_hat (absolute) or max |rho_hat - rho| in [t0, t1) over ``channels``; NaN without
    an observer."""
    if "rho_hat" not in r.series:
        return math.nan
    inside = (r.t >= t0) & (r.t < t1)
    if not inside.any():
        return math.nan
    value = r.series["rho_hat"][inside, channels]
    if not absolute:
        value = value - r.series["rho"][inside, channels]
    return float(np.abs(value).max())


#: the methods of the tables (--methods: a subset, by their labels)
CHOSEN = dict(METHODS)


def table(title: str, scenarios: dict) -> None:
    jobs = [(name, label, method_scenario(s, c, o, seed)) for name, s in scenarios.items()
            for label, (c, o) in CHOSEN.items() for seed in SEEDS]
    runs = simulate_many([s for _, _, s in jobs])
    print(f"\n### {title}\n")
    print("| scenario | method | status | settle xyz (s) | fault dev (cm) | arm dev (cm) | "
          "max error after settling (m) | saturation (%) | max rho_hat 2-7 s | "
          "arm max abs(rho_hat - rho) roll, pitch | yaw |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in scenarios:
        for label in CHOSEN:
            mine = [r for (n, lab, _), r in zip(jobs, runs) if n == name and lab == label]
            print(f"| {name} | {label} | " + row(mine).replace(" | ", " | ") + " |")
    sys.stdout.flush()


def on_plant(scenario, model: str | None):
    """``scenario`` with its plant section flown by ``model`` (None: as the file says)."""
    if model is None:
        return scenario
    return scenario.with_overrides(plant={**(scenario.raw.get("plant") or {}), "model": model})


def lagged(scenario, plant_model: str | None, tau: float, told: float):
    """``scenario`` on ``plant_model`` (None: the project's quadrotor) with ``tau`` s of motor lag
    and drag 0.1 N s/m, the lag the observer and controller are told of: ``told``."""
    plant = {"model": plant_model or "quadrotor", "motor_tau": tau, "drag": [0.1, 0.1, 0.1]}
    return scenario.with_overrides(plant=plant, nominal={"motor_tau": told})


def observer_table(plant_model: str | None, band: dict | None = None) -> None:
    """True faults still found: paper_observer.yaml (eq. 32 on roll, eq. 33 on yaw) with drag,
    instant rotors and 20 ms of lag the observer is told of; the worst of seeds 1-5."""
    base = band_checked(load_scenario(SCENARIOS / "paper_observer.yaml"), band)
    cases = {}
    for tau in (0.0, 0.02):
        cases[f"tau {1000 * tau:g} ms, drag 0.1 N s/m"] = [
            lagged(base, plant_model, tau, tau).with_overrides(seed=k) for k in SEEDS]
    on = f" (plant: {plant_model})" if plant_model else ""
    print(f"\n### True faults: paper_observer.yaml{on}\n")
    print("| plant | roll: worst abs(rho_hat - rho) from 0.5 s after each step | from 1.0 s | "
          "yaw RMSE after 6 s | pitch (healthy) max rho_hat |")
    print("|---|---|---|---|---|")
    for label, scenarios in cases.items():
        runs = simulate_many(scenarios)
        roll = [max(_after_steps(r, lag) for r in runs) for lag in (0.5, 1.0)]
        yaw = max(float(np.sqrt(np.mean((r.series["rho_hat"][r.t >= 6.0, 2]
                                         - r.series["rho"][r.t >= 6.0, 2]) ** 2))) for r in runs)
        pitch = max(float(r.series["rho_hat"][:, 1].max()) for r in runs)
        print(f"| {label} | {roll[0]:.3f} | {roll[1]:.3f} | {yaw:.3f} | {pitch:.3f} |")
    sys.stdout.flush()


def _after_steps(r, lag: float) -> float:
    """The roll estimate's worst error from ``lag`` s after each step of eq. (32) to the next."""
    steps = (5.0, 10.0, 15.0, r.t[-1] + r.scenario.dt)
    err = np.abs(r.series["rho_hat"][:, 0] - r.series["rho"][:, 0])
    return max(float(err[(r.t >= a + lag) & (r.t < b)].max()) for a, b in zip(steps, steps[1:]))


def healthy_table(title: str, scenarios: dict) -> None:
    """False faults over the whole run: each scenario with its faults taken away, seeds 1-5, the
    methods with an observer; the largest rho_hat (any channel) after 2 s, before the arm
    motion, from its start to 1 s after its stop, and after that (the issue's "healthy vehicle:
    rho_hat <= 0.05 at all times after 2 s"; the family's table above reads 2-7 s only)."""
    chosen = {label: co for label, co in CHOSEN.items() if co[1] != "none"}
    jobs = [(name, label, method_scenario(s.with_overrides(faults=[]), c, o, seed))
            for name, s in scenarios.items() for label, (c, o) in chosen.items()
            for seed in SEEDS]
    runs = simulate_many([s for _, _, s in jobs])
    print(f"\n### {title}\n")
    print("| scenario | method | max rho_hat 2 s to the arm | the arm and 1 s after | after | "
          "worst: channel, time, seed |")
    print("|---|---|---|---|---|---|")
    for name in scenarios:
        for label in chosen:
            mine = [(s, r) for (n, lab, s), r in zip(jobs, runs) if n == name and lab == label]
            cells, worst = [], (-1.0, "", 0.0, 0)
            for s, r in mine:
                arm = [w for w in r.windows if w[2] == "arm"]
                t0, t1 = (arm[0][0], arm[0][1] + 1.0) if arm else (math.inf, math.inf)
                cells.append([_window(r, a, b, absolute=True)
                              for a, b in ((2.0, t0), (t0, t1), (t1, math.inf))])
                late = r.t >= 2.0
                rho = r.series["rho_hat"][late]
                k, ch = np.unravel_index(int(np.argmax(rho)), rho.shape)
                if rho[k, ch] > worst[0]:
                    worst = (float(rho[k, ch]), ATTITUDE_CHANNELS[ch], float(r.t[late][k]),
                             s.seed)
            worst_cells = [max(c[i] for c in cells) for i in range(3)]
            print(f"| {name} | {label} | " + " | ".join(_fmt(v) for v in worst_cells)
                  + f" | {worst[1]}, {worst[2]:.2f} s, seed {worst[3]} |")
    sys.stdout.flush()


def dithered(scenario, dither: tuple[float, float] | None):
    """``scenario`` with a yaw oscillation of (amplitude rad, frequency Hz) on its reference: an
    identification dither that keeps the yaw channel's input past the observer's gate at hover
    (docs/method.md, "Against the issue's numbers")."""
    if dither is None:
        return scenario
    reference = {**scenario.raw["reference"],
                 "oscillation": {"amplitude": [0.0, 0.0, 0.0, dither[0]],
                                 "frequency_hz": [0.0, 0.0, 0.0, dither[1]]}}
    return scenario.with_overrides(reference=reference)


def band_checked(scenario, keys: dict | None):
    """``scenario`` with the adaptive observer's ``keys`` set (e.g. the high-band check of
    observer item 10 of docs/method.md; None: as the file says). The other methods' observers
    are theirs."""
    if not keys:
        return scenario
    return scenario.with_overrides(observer={**(scenario.raw.get("observer") or {}),
                                             "type": "adaptive", **keys})


def main(which: list[str], plant_model: str | None = None, joint_states: bool = False,
         dither: tuple[float, float] | None = None, band: dict | None = None) -> None:
    on = f" (plant: {plant_model})" if plant_model else ""
    for key, value in (band or {}).items():
        on += f", observer.{key} {value}"
    if joint_states:
        on += ", the arm's joint state measured"
    if dither is not None:
        on += f", a yaw dither of {dither[0]:g} rad at {dither[1]:g} Hz"
    sensor = {"joint_states": True} if joint_states else None

    def family() -> dict:
        """The realistic scenario family, as the options fly it."""
        return {p.stem: on_plant(band_checked(dithered(load_scenario(p, sensor=sensor), dither),
                                              band), plant_model)
                for p in sorted(SCENARIOS.glob("realistic_*.yaml"))}

    paper = band_checked(load_scenario(SCENARIOS / "paper_controller.yaml", sensor=sensor), band)

    if "family" in which:
        table(f"The realistic scenario family{on}", family())
    if "observer" in which:
        observer_table(plant_model, band)
    if "healthy" in which:
        cases = family()
        motor40 = cases["realistic_motor40"]
        for start in (5.0, 9.0, 12.0):     # the arm at other times (its 4 s motion)
            cases[f"realistic_motor40, arm {start:g}-{start + 4:g} s"] = motor40.with_overrides(
                duration=start + 7.0, arm={**motor40.raw["arm"], "start": start,
                                           "stop": start + 4.0})
        for tau in TAUS:
            cases[f"paper_controller, tau {1000 * tau:g} ms, told"] = lagged(paper, plant_model,
                                                                            tau, tau)
        healthy_table(f"A healthy vehicle over the whole run{on}", cases)
    if "sweep" not in which:
        return
    sweep = {}
    for tau in TAUS:
        sweep[f"tau {1000 * tau:g} ms, told"] = lagged(paper, plant_model, tau, tau)
        sweep[f"tau {1000 * tau:g} ms, not told"] = lagged(paper, plant_model, tau, 0.0)
    table(f"paper_controller.yaml at every motor time constant, drag 0.1 N s/m{on}", sweep)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="the tables of docs/method.md, "
                                     "\"On a real vehicle\"")
    parser.add_argument("tables", nargs="*", metavar="family|observer|sweep|healthy",
                        help="default: family, observer and sweep")
    parser.add_argument("--plant", help="fly every scenario on this plant model (plant.model), "
                        "e.g. rotorpy")
    parser.add_argument("--joint-states", action="store_true",
                        help="the arm's joint state measured (sensor.joint_states: true)")
    parser.add_argument("--yaw-dither", metavar="AMPLITUDE,HZ",
                        help="the family with a yaw oscillation on the reference, e.g. 0.02,2")
    parser.add_argument("--methods", help="only these methods, their labels comma-separated, "
                        "e.g. 'ANFTSM-FTC + adaptive observer (proposed),cascaded PID'")
    parser.add_argument("--band-check", type=float, metavar="HZ",
                        help="the adaptive observer's high-band check at HZ "
                        "(observer.band_check_hz; 0: off, 20: the default on rotor lifts)")
    parser.add_argument("--observer", action="append", default=[], metavar="KEY=YAML",
                        help="set a key of the adaptive observer's section, its value read as "
                        "YAML, e.g. 'band_channels=[roll, pitch]'; may be repeated")
    args = parser.parse_args()
    observer = {} if args.band_check is None else {"band_check_hz": args.band_check}
    for item in args.observer:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            parser.error(f"--observer: give KEY=YAML (e.g. band_check_hz=20), got {item!r}")
        observer[key.strip()] = yaml.safe_load(value)
    if args.methods:
        wanted = [m.strip() for m in args.methods.split(",")]
        unknown = [m for m in wanted if m not in METHODS]
        if unknown:
            parser.error(f"--methods: {unknown} not among {list(METHODS)}")
        CHOSEN.clear()
        CHOSEN.update({k: v for k, v in METHODS.items() if k in wanted})
    unknown = set(args.tables) - {"family", "observer", "sweep", "healthy"}
    if unknown:
        parser.error(f"unknown table {', '.join(sorted(unknown))}: family, observer, sweep or "
                     "healthy")
    dither = None
    if args.yaw_dither:
        try:
            amplitude, hz = (float(v) for v in args.yaw_dither.split(","))
        except ValueError:
            parser.error(f"--yaw-dither: give AMPLITUDE,HZ (e.g. 0.02,2), got {args.yaw_dither!r}")
        dither = (amplitude, hz)
    main(args.tables or ["family", "observer", "sweep"], args.plant, args.joint_states, dither,
         observer)
