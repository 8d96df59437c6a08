"""The speed of a campaign on Dask against simulate_batch on the same runs, and two local workers
against one (docs/campaigns.md, "Speed"). All in one invocation, so the numbers are ratios
measured side by side.

    .venv/bin/python bench/campaign.py [--runs 500] [--duration 20] [--repeat N] [--json FILE]
    .venv/bin/python bench/campaign.py --shipped fault_magnitude   # 1 worker against 2 on it

The runs: the paper's controller scenario across fault magnitudes and seeds, ``--runs`` per
method, for the paper's method and the PID (two batches of different code paths).

- simulate_batch: each method's runs in one call (its default: one forked process per core),
  the scenarios parsed beforehand (not timed);
- campaign: the campaign file read and ``run_campaign`` end to end (the cases' expansion and
  validation, the LocalCluster's start and close, the tasks, the Parquet parts and the table),
  the same runs;
- one worker against two: ``run_campaign`` with the same tasks (``--task-size``: a method's runs
  in two) on a LocalCluster of one worker, then of two.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from aerial_ftc.campaign.run import run_campaign
from aerial_ftc.campaign.spec import parse_campaign
from aerial_ftc.core.simulate import simulate_batch

ROOT = Path(__file__).resolve().parents[1]
MAGNITUDE = ["faults[0].schedule[0][1]", "faults[1].schedule[0][1]", "faults[2].schedule[0][1]"]


def campaign_raw(runs: int, duration: float) -> dict:
    seeds = max(1, runs // 20)
    return {"name": "bench", "scenario": str(ROOT / "config" / "scenarios" /
                                             "paper_controller.yaml"),
            "overrides": {"duration": duration, "arm.start": min(17.0, 0.7 * duration),
                          "arm.stop": min(21.0, 0.9 * duration),
                          **{p.replace("[1]", "[0]"): 0.4 * duration for p in MAGNITUDE}},
            "methods": [{"controller": "anftsm", "observer": "adaptive"}, {"controller": "pid"}],
            "axes": {"magnitude": {"paths": MAGNITUDE,
                                   "values": [round(0.04 * i, 2) for i in range(20)]},
                     "seed": {"path": "seed", "values": list(range(1, seeds + 1))}}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=500, help="runs per method (a multiple of 20)")
    ap.add_argument("--duration", type=float, default=20.0, help="s per run")
    ap.add_argument("--repeat", type=int, default=1,
                    help="measure every row this many times, interleaved; the ratios' median")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--shipped", metavar="NAME",
                    help="instead: one worker against two on a shipped campaign (e.g. "
                         "fault_magnitude), the same tasks (each method's runs in two)")
    args = ap.parse_args(argv)
    if args.shipped:
        return shipped_scaling(args.shipped, args.repeat, args.json)
    campaign = parse_campaign(campaign_raw(args.runs, args.duration))
    cases = campaign.cases()
    steps = len(cases) * int(round(args.duration / 0.001))
    half = args.runs // 2
    print(f"{len(cases)} runs ({len(campaign.methods)} methods) of {args.duration:g} s: "
          f"{steps:,} scenario-steps; {os.cpu_count()} cores")
    rows = {"simulate_batch": "simulate_batch, one call per method",
            "campaign": "campaign, LocalCluster of 2 (default tasks)",
            "campaign_1_worker": f"campaign, 1 worker, tasks of {half}",
            "campaign_2_workers": f"campaign, 2 workers, tasks of {half}"}
    options = {"campaign": {"workers": 2}, "campaign_1_worker": {"workers": 1, "task_size": half},
               "campaign_2_workers": {"workers": 2, "task_size": half}}
    rates: dict[str, list[float]] = {k: [] for k in rows}
    quiet = open(os.devnull, "w")
    for _ in range(args.repeat):
        for key, label in rows.items():
            if key == "simulate_batch":
                wall = 0.0
                for method in campaign.methods:
                    scenarios = [c.scenario() for c in cases if c.method == method]
                    t = time.perf_counter()
                    simulate_batch(scenarios)
                    wall += time.perf_counter() - t
            else:
                with tempfile.TemporaryDirectory() as out:
                    t = time.perf_counter()
                    fresh = parse_campaign(campaign_raw(args.runs, args.duration))  # validated
                    outcome = run_campaign(fresh, Path(out) / "c", stream=quiet, **options[key])
                    wall = time.perf_counter() - t
                assert outcome.complete, outcome
            rates[key].append(steps / wall)
            print(f"{label:43s}: {wall:6.1f} s, {steps / wall:,.0f} scenario-steps/s", flush=True)
    ratio = [c / b for c, b in zip(rates["campaign"], rates["simulate_batch"])]
    scaling = [t / o for t, o in zip(rates["campaign_2_workers"], rates["campaign_1_worker"])]
    numbers = {"runs": len(cases), "scenario_steps": steps, "steps_per_s": rates,
               "campaign_over_simulate_batch": ratio, "two_workers_over_one": scaling}
    print(f"campaign / simulate_batch: {', '.join(f'{r:.3f}' for r in ratio)}, median "
          f"{statistics.median(ratio):.3f} (want >= 0.90); two workers / one: "
          f"{', '.join(f'{r:.2f}' for r in scaling)}, median {statistics.median(scaling):.2f}x "
          "(want >= 1.8)")
    if args.json:
        args.json.write_text(json.dumps(numbers, indent=1))
    return 0


def shipped_scaling(name: str, repeat: int, json_path: Path | None) -> int:
    """One worker against two on a shipped campaign, the same tasks, ``repeat`` times."""
    from aerial_ftc.campaign.spec import load_campaign
    path = ROOT / "config" / "campaigns" / f"{name}.yaml"
    first = load_campaign(path)
    size = -(-first.points // 2)                    # each method's runs in two tasks
    steps = sum(s.steps for s in first.scenarios)
    print(f"{name}: {len(first):,} runs, {steps:,} scenario-steps, tasks of {size}")
    quiet = open(os.devnull, "w")
    walls: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(repeat):
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as out:
                t = time.perf_counter()
                outcome = run_campaign(load_campaign(path), Path(out) / "c", workers=workers,
                                       task_size=size, stream=quiet)
                wall = time.perf_counter() - t
            assert outcome.complete, outcome
            walls[workers].append(wall)
            print(f"{workers} worker(s): {wall:6.1f} s, {steps / wall:,.0f} scenario-steps/s",
                  flush=True)
    ratio = [a / b for a, b in zip(walls[1], walls[2])]
    print(f"two workers / one: {', '.join(f'{r:.2f}' for r in ratio)}, median "
          f"{statistics.median(ratio):.2f}x (want >= 1.8)")
    if json_path:
        json_path.write_text(json.dumps({"walls_s": walls, "two_workers_over_one": ratio}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
