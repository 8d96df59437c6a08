"""What a vectorized batch's step costs, split into the part every step pays whatever the number
of runs (numpy's calls, the interpreter) and the part each run adds (numpy's work on its
elements): the CPU time of one step on one process, fitted as ``a + b * N`` over batch sizes
N (docs/performance.md, "Why the targets are not reached"). All in one invocation; the sizes
are run in turn, ``--repeat`` times, and the fit takes each size's fastest.

    .venv/bin/python bench/batch_scaling.py [--sizes 50 250 500 1000 2000] [--repeat 2]
    .venv/bin/python bench/batch_scaling.py --by-module     # the same split per core module

``--by-module`` profiles (cProfile, the core from source: a compiled module's frames are
invisible to it) the smallest and the largest size once each and splits each module's own time
the same way: which components carry the fixed cost and which the per-run one.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

import aerial_ftc
from aerial_ftc.core import native
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import simulate_batch

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "config" / "scenarios" / "paper_controller.yaml"
#: the package's own files, where it was imported from (a profile's other rows are numpy's and
#: the standard library's)
PACKAGE = Path(aerial_ftc.__file__).resolve().parent
METHODS = {"the paper's method (ANFTSM-FTC + adaptive observer)": ("anftsm", "adaptive"),
           "PID": ("pid", "none")}
#: the issue's targets, scenario-steps per second of a batch of 1,000 on two cores
TARGETS = {"anftsm": 1_000_000, "pid": 2_000_000}


def runs_of(controller: str, observer: str, n: int, duration: float) -> list:
    base = load_scenario(SCENARIO, duration=duration, controller={"type": controller},
                         observer={"type": observer})
    return [base.with_overrides(seed=k) for k in range(1, n + 1)]


def cpu_per_step(runs: list) -> float:
    """CPU seconds of one step of ``runs`` flown as one vectorized batch in this process."""
    start = time.process_time()
    simulate_batch(runs, workers=1, vectorize=True)
    return (time.process_time() - start) / runs[0].steps


def fit(sizes: list[int], seconds: list[float]) -> tuple[float, float]:
    """(a, b) of the least-squares line a + b * N."""
    b, a = np.polyfit(np.asarray(sizes, float), np.asarray(seconds, float), 1)
    return float(a), float(b)


def by_module(runs: list) -> dict[str, float]:
    """Own CPU seconds per step of each core module (cProfile's tottime, summed by file)."""
    profile = cProfile.Profile()
    profile.enable()
    simulate_batch(runs, workers=1, vectorize=True)
    profile.disable()
    out: dict[str, float] = {}
    for (file, _, _), row in pstats.Stats(profile).stats.items():   # type: ignore[attr-defined]
        ours = file.startswith("/") and Path(file).resolve().is_relative_to(PACKAGE)
        name = Path(file).stem if ours else "numpy and the rest"
        out[name] = out.get(name, 0.0) + row[2] / runs[0].steps
    return out


def print_by_module(label: str, controller: str, observer: str, small: int, large: int,
                    duration: float) -> None:
    parts = [by_module(runs_of(controller, observer, n, duration)) for n in (small, large)]
    print(f"\n{label}: own CPU per step, by module (from source, profiled)")
    print(f"  {'module':<22} {'N=' + str(small):>10} {'N=' + str(large):>10} "
          f"{'fixed, us':>10} {'per run, ns':>12}")
    for name in sorted(parts[1], key=parts[1].get, reverse=True):
        at_small, at_large = parts[0].get(name, 0.0), parts[1][name]
        per_run = (at_large - at_small) / (large - small)
        fixed = at_small - per_run * small
        print(f"  {name:<22} {1e6 * at_small:>10.0f} {1e6 * at_large:>10.0f} "
              f"{round(1e6 * fixed):>10d} {round(1e9 * per_run):>12d}")


def print_fit(label: str, controller: str, observer: str, sizes: list[int], duration: float,
              repeat: int) -> None:
    best = {n: float("inf") for n in sizes}
    for _ in range(max(1, repeat)):
        for n in sizes:
            best[n] = min(best[n], cpu_per_step(runs_of(controller, observer, n, duration)))
    a, b = fit(sizes, [best[n] for n in sizes])
    print(f"\n{label}")
    for n in sizes:
        print(f"  N = {n:>5}: {1e6 * best[n]:>7.0f} us a step, "
              f"{n / best[n]:>9,.0f} scenario-steps/s of one core")
    target = TARGETS[controller]
    need = 500 / (target / 2)       # 500 runs on each of two cores
    print(f"  fit: {1e6 * a:.0f} us a step + {1e9 * b:.0f} ns a run (the target, {target:,} on "
          f"two cores, needs {1e6 * need:.0f} us a step of 500 runs: the fixed part alone is "
          f"{a / need:.1f}x that, the per-run part {500 * b / need:.1f}x)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 250, 500, 1000, 2000])
    parser.add_argument("--duration", type=float, default=1.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--by-module", action="store_true")
    args = parser.parse_args(argv)
    if args.by_module and native.enabled():
        # cProfile sees no frames inside the compiled modules: profile the source
        os.environ["AERIAL_FTC_NATIVE"] = "0"
        os.execv(sys.executable, [sys.executable, *sys.argv])
    compiled = sorted(n for n, c in native.loaded().items() if c)
    print(f"core: {'compiled (' + ', '.join(compiled) + ')' if compiled else 'from source'}; "
          f"{args.duration:g} s per run, CPU time of one process")
    for label, (controller, observer) in METHODS.items():
        sizes = sorted(set(args.sizes))
        if args.by_module:
            print_by_module(label, controller, observer, sizes[0], sizes[-1], args.duration)
        else:
            print_fit(label, controller, observer, sizes, args.duration, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
