"""The paper's contrast experiments: the proposed method against the baselines, on one scenario.

Each method runs the scenario for every seed; the first seed's runs are drawn over each other
(the equivalents of the paper's Figures 5-12) and every run's metrics go into one table
(``compare.md`` and ``compare.json``), summarised as the worst case over the seeds.
"""

from __future__ import annotations

import copy
import json
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .core.config import ConfigError
from .core.metrics import CHANNELS, estimation_after_steps
from .core.model import takes_lifts
from .core.scenario import Scenario, parse_scenario
from .core.simulate import RunResult, simulate_many
from .runs import write_run

#: label -> the controller and observer it runs (its defaults, unless the scenario already
#: configures that controller or observer type, whose gains are then kept)
METHODS = {
    "ANFTSM-FTC + adaptive observer (proposed)": ("anftsm", "adaptive"),
    "ANFTSM-FTC + observer of [40]": ("anftsm", "baseline"),
    "SMC-FTC of [41] + adaptive observer": ("smc", "adaptive"),
    "cascaded PID": ("pid", "none"),
}

#: the three reproductions of docs/method.md: (scenario file, plant model)
EXPERIMENTS = {
    "a": ("paper_controller.yaml", "decoupled"),
    "b": ("paper_controller.yaml", "quadrotor"),
    "c": ("paper_observer.yaml", "quadrotor"),
}


def method_scenario(scenario: Scenario, controller: str, observer: str, seed: int) -> Scenario:
    """``scenario`` flown by a method with the given seed (see :func:`method_raw`)."""
    return parse_scenario({**method_raw(scenario.raw, controller, observer), "seed": seed})


def method_raw(raw: dict, controller: str, observer: str) -> dict:
    """The scenario mapping ``raw`` flown by ``controller`` and ``observer``: their defaults,
    unless ``raw`` already configures that controller or observer type, whose gains are then
    kept."""
    ctrl = (raw.get("controller") if _type(raw.get("controller"), "pid") == controller
            else {"type": controller})
    obs = (raw.get("observer") if _type(raw.get("observer"), "none") == observer
           else {"type": observer})
    return copy.deepcopy({**raw, "controller": ctrl, "observer": obs})


def _type(section, default: str) -> str:
    if isinstance(section, str):
        return section
    return (section or {}).get("type", default)


def compare(scenario: Scenario, out: Path, *, seeds: Sequence[int] = (1, 2, 3, 4, 5),
            methods: dict[str, tuple[str, str]] | None = None, workers: int | None = None,
            figures: bool = True, backend: str = "core") -> dict:
    """Run every method on every seed; write the table, the overlays and each method's
    figures for the first seed into ``out``. Returns the table as a dict.

    ``backend`` core runs them in parallel without ROS; ros flies each over ROS topics in
    lockstep, one after the other, and records each to ``out/bags/<method>_seed<N>``."""
    methods = methods or METHODS
    if backend == "ros" and not takes_lifts(scenario.plant.model):
        raise ConfigError("plant.model", "the ROS system flies a plant of rotor lifts; compare "
                          f"the {scenario.plant.model} plant with --backend core")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(label, seed, method_scenario(scenario, c, o, seed))
            for label, (c, o) in methods.items() for seed in seeds]
    if backend == "ros":
        from .launcher import (
            run_ros,  # rclpy only when a ROS backend runs: the core works without ROS
        )
        results = []
        for i, (label, seed, s) in enumerate(jobs):
            bag = out / "bags" / f"{slug(label)}_seed{seed}"
            results.append(run_ros(s, bag=bag, force=True))
            print(f"[{i + 1}/{len(jobs)}] {label}, seed {seed}: {results[-1].status.value}, "
                  f"{results[-1].metrics['real_time_factor']:.1f}x real time, bag {bag}",
                  file=sys.stderr)
    else:
        results = simulate_many([s for _, _, s in jobs], workers=workers)
    by_method: dict[str, list[RunResult]] = {}
    for (label, _, _), r in zip(jobs, results):
        by_method.setdefault(label, []).append(r)
    table = {"scenario": scenario.name, "plant": scenario.plant.model, "backend": backend,
             "seeds": list(seeds),
             "methods": {label: summarize(runs) for label, runs in by_method.items()}}
    (out / "compare.json").write_text(json.dumps(table, indent=2, allow_nan=False) + "\n")
    (out / "compare.md").write_text(markdown(table))
    if figures:
        from .figures import write_overlay_figures
        first = {label: runs[0] for label, runs in by_method.items()}
        write_overlay_figures(first, out / "figures")
        for label, run in first.items():
            write_run(run, out / slug(label), figures=True)
    return table


def slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def summarize(runs: list[RunResult]) -> dict:
    """Worst case over the seeds of the numbers the paper's claims are about."""
    ms = [r.metrics for r in runs]
    events = [e["label"] for e in ms[0]["events"]]
    summary = {
        "status": sorted({m["status"] for m in ms}),
        "settling_position_s": worst(m["settling_time_s"][c] for m in ms for c in CHANNELS[:3]),
        "settling_attitude_s": worst(m["settling_time_s"][c] for m in ms for c in CHANNELS[3:]),
        "events": events,
        "recovery_position_s": [worst(m["fault_recovery_time_s"][c][i]
                                      for m in ms for c in CHANNELS[:3])
                                for i in range(len(events))],
        "recovery_attitude_s": [worst(m["fault_recovery_time_s"][c][i]
                                      for m in ms for c in CHANNELS[3:])
                                for i in range(len(events))],
        "max_deviation_m": [worst(m["max_deviation_m"][i] for m in ms) for i in range(len(events))],
        "chattering_N_per_s": _mean(m["chattering_N_per_s"] for m in ms),
        "input_variation_per_s": _mean_list([_variation(r) for r in runs]),
        "saturation_fraction": worst(m["saturation_fraction"] for m in ms),
        "peak_adaptive_gain": _peak(runs, "adaptive_gain"),
        "estimation": None,
        "per_seed": ms,
    }
    if "rho_hat" in runs[0].series:
        est = [estimation_after_steps(r.scenario.dt, r.series["rho"], r.series["rho_hat"],
                                      rmse_from_s=_first_step(r) + 1.0) for r in runs]
        summary["estimation"] = {
            ch: {"worst_after_0.5s": worst(e[ch]["worst_after_settle"] for e in est
                                           if e[ch]["step_times_s"]),
                 "rmse_from_1s_after_first_step": worst(e[ch]["rmse_from"] for e in est),
                 "max_error": worst(e[ch]["max_error"] for e in est),
                 "delay_s": worst(d for m in ms
                                  for d in (m["fault_estimation"][ch]["delay_s"] or [])),
                 "faulted": bool(est[0][ch]["step_times_s"])}
            for ch in ("roll", "pitch", "yaw")}
    return summary


def _first_step(run: RunResult) -> float:
    steps = np.flatnonzero(np.abs(np.diff(run.series["rho"], axis=0)).max(axis=1) > 0.01)
    return float((steps[0] + 1) * run.scenario.dt) if len(steps) else 0.0


def _variation(run: RunResult) -> list[float] | None:
    """Total variation per second of the commanded u1..u6 (N/s, rad/s^3); None for a run
    over ROS, whose topics carry the rotor lifts but not the controller's virtual inputs."""
    if "u" not in run.series:
        return None
    u = run.series["u"]
    return (np.abs(np.diff(u, axis=0)).sum(axis=0) / (len(u) * run.scenario.dt)).tolist()


def _peak(runs, key):
    if key not in runs[0].series:
        return None
    return np.max([np.abs(r.series[key]).max(axis=0) for r in runs], axis=0).tolist()


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _mean_list(rows):
    return None if any(r is None for r in rows) else np.mean(rows, axis=0).tolist()


def worst(values: Iterable[float | None]) -> float | None:
    """The largest value, or None when there is none or any is None (never settled, ...)."""
    values = list(values)
    return None if not values or any(v is None for v in values) else max(values)


def fmt(v: float | None, scale: float = 1.0, digits: int = 2, none: str = "never") -> str:
    """A number for a table, ``none`` for None."""
    if v is None:
        return none
    return f"{v * scale:.{digits}f}"


def markdown(table: dict) -> str:
    """The comparison table as markdown (worst case over the seeds unless marked mean)."""
    seeds = ", ".join(str(s) for s in table["seeds"])
    lines = [f"# {table['scenario']} on the {table['plant']} plant, seeds {seeds}", "",
             "Worst case over the seeds; chattering and input variation are means.", ""]
    first = next(iter(table["methods"].values()))
    events = first["events"]
    head = ["method", "status", "settle x y z (s)", "settle attitude (s)"]
    for e in events:
        head += [f"recovery pos. after '{e}' (s)", "recovery att. (s)", "max dev. (cm)"]
    head += ["chattering (N/s)", "saturation (%)"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, s in table["methods"].items():
        row = [label, "/".join(s["status"]), fmt(s["settling_position_s"]),
               fmt(s["settling_attitude_s"])]
        for i in range(len(events)):
            row += [fmt(s["recovery_position_s"][i]), fmt(s["recovery_attitude_s"][i]),
                    fmt(s["max_deviation_m"][i], 100.0)]
        row += [fmt(s["chattering_N_per_s"], digits=0, none="n/a (no rotors)"),
                fmt(s["saturation_fraction"], 100.0, none="n/a")]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Total variation per second of the commanded virtual inputs u1..u3 (N/s) and "
              "u4..u6 (rad/s^3), mean over the seeds:", "",
              "| method | u1 | u2 | u3 | u4 | u5 | u6 |", "|---|---|---|---|---|---|---|"]
    for label, s in table["methods"].items():
        values = s["input_variation_per_s"]
        cells = ([f"{v:.0f}" for v in values] if values
                 else ["n/a (not on the ROS topics)"] + [""] * 5)
        lines.append("| " + " | ".join([label] + cells) + " |")
    est = {label: s["estimation"] for label, s in table["methods"].items() if s["estimation"]}
    if est:
        lines += ["", "Fault estimation (worst over the seeds): |rho_hat - rho| from 0.5 s after "
                  "each step of the true rho to the next step; RMS error from 1 s after the first "
                  "step; largest error over the run; delay until first within 0.05.", "",
                  "| method | channel | faulted | worst after 0.5 s | RMSE | max error "
                  "| delay (s) |", "|---|---|---|---|---|---|---|"]
        for label, e in est.items():
            for ch, v in e.items():
                steady = fmt(v["worst_after_0.5s"], digits=3) if v["faulted"] else "-"
                delay = fmt(v["delay_s"], digits=3) if v["faulted"] else "-"
                lines.append(f"| {label} | {ch} | {'yes' if v['faulted'] else 'no'} | "
                             f"{steady} | {fmt(v['rmse_from_1s_after_first_step'], digits=3)} | "
                             f"{fmt(v['max_error'], digits=3)} | {delay} |")
    return "\n".join(lines) + "\n"
