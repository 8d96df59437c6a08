"""``aerial-ftc``: run scenarios, benchmark the core, check scenario files.

Subcommands::

    aerial-ftc sim --scenario FILE --out DIR [--backend core] [--controller pid]
                   [--plant quadrotor|decoupled] [--seed N] [--no-record] [--force]
    aerial-ftc report BAG --out DIR [--scenario FILE] [--force]
    aerial-ftc compare --scenario FILE --out DIR [--backend ros|core] [--seeds 1-5]
    aerial-ftc reproduce a|b|c|all --out DIR
    aerial-ftc bench [--runs 1000] [--duration 3] [--ros] [--json FILE]
    aerial-ftc campaign FILE --out DIR [--scheduler ADDRESS] [--resume]
    aerial-ftc campaign report DIR
    aerial-ftc check FILE...
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path

import yaml

from .compare import EXPERIMENTS, compare
from .core import native
from .core.config import ConfigError
from .core.controllers import CONTROLLERS
from .core.loop import Status
from .core.model import PLANTS, takes_lifts
from .core.scenario import OBSERVERS, Scenario, load_scenario
from .core.sensors import MocapSensor, StreamConfig
from .core.simulate import RunResult, simulate, simulate_batch
from .paths import config_dir, scenario_path
from .runs import BagError, write_run

DEFAULT_SCENARIO = config_dir() / "scenarios" / "paper_controller.yaml"


def main(argv: list[str] | None = None) -> int:
    # SIGUSR1 prints every thread's stack (a run that does not stop can say where it is)
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    except (AttributeError, OSError, ValueError):     # stderr is no file (called in-process)
        pass
    parser = _parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = parser.parse_args(argv[:len(argv) - len(ros_args)])
    args.ros_args = ros_args
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"aerial-ftc: error: {exc}", file=sys.stderr)
        return 2
    except FileExistsError as exc:
        print(f"aerial-ftc: error: {exc}", file=sys.stderr)
        return 2
    except BagError as exc:
        print(f"aerial-ftc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aerial-ftc: interrupted", file=sys.stderr)
        return 130


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="aerial-ftc", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("sim", help="run one scenario; write metrics.json and figures")
    sim.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO,
                     help="scenario YAML (default: the paper's controller scenario)")
    sim.add_argument("--out", type=Path, required=True, help="output directory")
    sim.add_argument("--backend", choices=("ros", "core"), default="ros",
                     help="ros (default): every node in this process over ROS topics in lockstep; "
                          "core: the same math without ROS")
    sim.add_argument("--controller", choices=CONTROLLERS, help="override the scenario's controller")
    sim.add_argument("--observer", choices=OBSERVERS, help="override the scenario's observer")
    sim.add_argument("--plant", choices=tuple(PLANTS), help="override the scenario's plant model")
    sim.add_argument("--seed", type=int, help="override the scenario's seed")
    sim.add_argument("--duration", type=float, help="override the scenario's duration (s)")
    sim.add_argument("--force", action="store_true", help="overwrite an existing output directory")
    sim.add_argument("--no-figures", action="store_true", help="write metrics.json only")
    sim.add_argument("--save-series", action="store_true",
                     help="also write the whole time series as series.npz")
    sim.add_argument("--no-record", action="store_true",
                     help="ros backend: do not record the topics to DIR/bag")
    sim.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                     help="bag storage of the recording (default mcap)")
    sim.add_argument("--mocap", action="store_true",
                     help="fly as on hardware, in real time: the plant seen through a synthetic "
                          "mocap (120 Hz, 1 mm, 0.5 deg, 5 ms) and gyro (500 Hz) by the mocap "
                          "bridge")
    sim.add_argument("--mocap-hz", type=float, default=120.0, help="--mocap: pose rate (Hz)")
    sim.add_argument("--no-imu", action="store_true",
                     help="--mocap: body rates from the poses only")
    sim.set_defaults(func=cmd_sim)

    fly = sub.add_parser("fly", help="on a real vehicle: mocap_bridge + fault_observer + "
                         "anftsm_controller in real time (docs/hardware.md)",
                         epilog="ROS arguments for every node follow --ros-args, e.g. "
                                "--ros-args -r mocap/pose:=/vrpn_mocap/qdrone/pose")
    fly.add_argument("--config", type=Path, default=config_dir() / "fly.yaml",
                     help="ROS parameters file of the three nodes (default config/fly.yaml)")
    fly.add_argument("--bag", type=Path,
                     help="record the flight to this bag (docs/recording.md)")
    fly.add_argument("--secure", type=Path, metavar="KEYSTORE",
                     help="SROS2: fly with the enclave /aerial_ftc/flight of this keystore, "
                          "security enforced; refuses to start where the middleware has no "
                          "security or the enclave is missing (docs/security.md)")
    fly.set_defaults(func=cmd_fly)

    report = sub.add_parser("report", help="metrics.json and figures from a recorded bag alone")
    report.add_argument("bag", type=Path,
                        help="a rosbag2 bag directory (MCAP or sqlite3), or its .mcap file")
    report.add_argument("--out", type=Path, required=True, help="output directory")
    report.add_argument("--scenario", type=Path,
                        help="the scenario file, when the bag has no scenario topic")
    report.add_argument("--force", action="store_true",
                        help="overwrite an existing output directory")
    report.add_argument("--no-figures", action="store_true", help="write metrics.json only")
    report.set_defaults(func=cmd_report)

    bench = sub.add_parser("bench", help="measure single-run and batch speed and peak memory")
    bench.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    bench.add_argument("--runs", type=int, default=1000, help="batch size (default 1000)")
    bench.add_argument("--duration", type=float, default=3.0,
                       help="simulated seconds per batch run (default 3)")
    bench.add_argument("--workers", type=int,
                       help="worker processes of the batch (default: one per CPU)")
    bench.add_argument("--json", type=Path, help="also write the numbers to this file")
    bench.add_argument("--ros", action="store_true",
                       help="also run the scenario over ROS: every node in one process (lockstep, "
                            "not recording and recording), every node a process of its own as "
                            "ros2 run starts them (lockstep, recording, and real time with its "
                            "deadlines), and the latency of one hop between two processes")
    bench.add_argument("--ros-duration", type=float,
                       help="simulated seconds of each ROS run (default: the scenario's)")
    bench.add_argument("--compare", metavar="REV",
                       help="run REV's bench (a worktree of this repository) and then this tree's, "
                            "with the same options, and print the ratios (docs/performance.md)")
    bench.add_argument("--repeat", type=int, default=1,
                       help="with --compare: run the two benches alternately this many times "
                            "(default 1)")
    bench.set_defaults(func=cmd_bench)

    comp = sub.add_parser("compare",
                          help="the proposed method against the baselines on one scenario")
    comp.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    comp.add_argument("--out", type=Path, required=True, help="output directory")
    comp.add_argument("--backend", choices=("core", "ros"), default="core",
                      help="core (default): the runs in parallel without ROS; ros: every run over "
                           "ROS topics in lockstep, one bag per run (quadrotor plant)")
    comp.add_argument("--plant", choices=tuple(PLANTS), help="override the scenario's plant model")
    comp.add_argument("--seeds", type=_seeds, default=(1, 2, 3, 4, 5),
                      help="e.g. 1-5 or 1,3,7 (default 1-5)")
    comp.add_argument("--force", action="store_true", help="overwrite an existing output directory")
    comp.set_defaults(func=cmd_compare)

    rep = sub.add_parser("reproduce", help="the paper's experiments: a (decoupled plant, Table 2), "
                         "b (quadrotor), c (observer, Figures 5-6), or all")
    rep.add_argument("experiment", choices=("a", "b", "c", "all"))
    rep.add_argument("--out", type=Path, required=True,
                     help="output directory (one folder per experiment)")
    rep.add_argument("--seeds", type=_seeds, default=(1, 2, 3, 4, 5))
    rep.add_argument("--backend", choices=("core", "ros"), default="core",
                     help="ros: experiments b and c over ROS topics, a bag per run (a, on the "
                          "decoupled plant, always runs on the core)")
    rep.add_argument("--force", action="store_true")
    rep.set_defaults(func=cmd_reproduce)

    camp = sub.add_parser(
        "campaign", help="run a robustness campaign on Dask, or report on one (docs/campaigns.md)",
        usage="aerial-ftc campaign FILE --out DIR [--scheduler ADDRESS] [--workers N] "
              "[--task-size N] [--resume | --force] [--no-report]\n"
              "       aerial-ftc campaign report DIR")
    camp.add_argument("target", help="a campaign file, or a shipped campaign's name "
                                     "(config/campaigns/); or `report`")
    camp.add_argument("directory", nargs="?", type=Path,
                      help="with report: the campaign's directory (its --out)")
    camp.add_argument("--out", type=Path, help="the campaign's directory: its table, parts, "
                                               "summary and figures")
    camp.add_argument("--scheduler", help="a Dask scheduler's address (tcp://HOST:8786) to run "
                                          "on; default: a LocalCluster on this machine")
    camp.add_argument("--workers", type=int, help="LocalCluster worker processes (default: one "
                                                  "per core)")
    camp.add_argument("--task-size", type=int, help="the most runs one task batches (default: "
                      "each batch shared among the workers, at most 1,000 runs a task)")
    camp.add_argument("--resume", action="store_true",
                      help="continue the campaign DIR holds: only the tasks not yet written run")
    camp.add_argument("--force", action="store_true", help="start the campaign in DIR over")
    camp.add_argument("--no-report", action="store_true",
                      help="do not write summary.md and figures at the end")
    camp.set_defaults(func=cmd_campaign)

    check = sub.add_parser("check", help="validate scenario files")
    check.add_argument("files", type=Path, nargs="+",
                       help="scenario files or shipped scenario names")
    check.set_defaults(func=cmd_check)
    return p


def _scenario(args) -> Scenario:
    overrides = {"seed": args.seed, "duration": args.duration}
    scenario = load_scenario(scenario_path(args.scenario), **overrides)
    changes = {}
    if args.controller and args.controller != scenario.controller.type:
        changes["controller"] = {"type": args.controller}
    if args.observer:
        changes["observer"] = {"type": args.observer}
    if args.plant:
        changes["plant"] = {**scenario.raw.get("plant", {}), "model": args.plant}
    return scenario.with_overrides(**changes) if changes else scenario


def cmd_sim(args) -> int:
    scenario = _scenario(args)
    if args.backend == "ros" and not takes_lifts(scenario.plant.model):
        raise ConfigError("plant.model", "the ROS system flies a plant of rotor lifts (on "
                          f"rotor_lifts); run the {scenario.plant.model} plant with --backend core")
    out = _output_dir(args.out, args.force)
    if args.mocap and args.backend != "ros":
        stream = StreamConfig(mocap_hz=args.mocap_hz, gyro_hz=0.0 if args.no_imu else 500.0)
        # the whole run as one block: the mocap loop's metrics are summed over the whole series
        result = simulate(scenario, sensor=MocapSensor(stream), chunk=scenario.steps)
    elif args.mocap:
        from .flight import (
            run_mocap_loop,  # rclpy only when a ROS backend runs: the core works without ROS
        )
        result = run_mocap_loop(scenario, stream=StreamConfig(mocap_hz=args.mocap_hz),
                                use_imu=not args.no_imu, progress=_progress_bar(scenario.name),
                                bag=None if args.no_record else out / "bag", force=args.force)
    elif args.backend == "ros":
        from .launcher import (
            run_ros,  # rclpy only when a ROS backend runs: the core works without ROS
        )
        result = run_ros(scenario, progress=_progress_bar(scenario.name),
                         bag=None if args.no_record else out / "bag", force=args.force,
                         storage=args.storage)
    else:
        result = simulate(scenario, progress=_progress_bar(scenario.name))
    write_run(result, out, figures=not args.no_figures, series=args.save_series)
    _summary(result, out)
    return exit_code(result.status)


def exit_code(status: Status) -> int:
    """0: the run completed ok; 130: interrupted (Ctrl-C); 1: diverged, lost, timeout or
    failsafe (README, "Exit codes")."""
    return {Status.OK: 0, Status.INTERRUPTED: 130}.get(status, 1)


def ros_sim(argv: list[str] | None = None) -> int:
    """``ros2 run aerial_ftc sim [aerial-ftc sim options] [--ros-args ...]``. Without ``--out``
    each run writes a fresh directory, ``runs/ros_sim/YYYYMMDD_HHMMSS`` under the current
    directory, and says so; an existing ``--out`` is overwritten only with ``--force``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--ros-args" in argv:
        argv = argv[:argv.index("--ros-args")]
    if not any(a == "--out" or a.startswith("--out=") for a in argv):
        base = Path("runs") / "ros_sim"
        stamp = time.strftime("%Y%m%d_%H%M%S")
        out, n = base / stamp, 1
        while out.exists():                 # two runs in one second
            n += 1
            out = base / f"{stamp}_{n}"
        print(f"aerial-ftc: writing to {out} (--out DIR to choose)", file=sys.stderr)
        argv = [*argv, "--out", str(out)]
    return main(["sim", *argv])


def _output_dir(out: Path, force: bool) -> Path:
    """``--out``, created before anything runs. A file, a directory this user cannot write, or
    (without ``force``) a directory that is not empty is refused with one line, exit code 2."""
    if out.exists() and not out.is_dir():
        raise ConfigError("", f"--out {out} is {'a file' if out.is_file() else 'not a directory'}")
    nearest = next(p for p in (out, *out.parents) if p.exists())     # what mkdir starts from
    if not nearest.is_dir():
        raise ConfigError("", f"--out {out}: {nearest} is a file")
    if not os.access(nearest, os.R_OK | os.W_OK | os.X_OK):
        raise ConfigError("", f"--out {out} is not writable" + (
            "" if nearest == out else f" (this user cannot create it in {nearest})"))
    if out.exists() and any(out.iterdir()) and not force:
        raise FileExistsError(f"{out} exists and is not empty; pass --force to overwrite it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:              # a read-only file system, a race with another writer
        raise ConfigError("", f"--out {out} is not writable: {exc.strerror}") from None
    return out


def _progress_bar(name: str):
    if not sys.stderr.isatty():
        return None
    def show(fraction: float):
        filled = int(40 * fraction)
        sys.stderr.write(f"\r{name} [{'#' * filled}{'.' * (40 - filled)}] "
                         f"{100 * fraction:5.1f} %")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show


def _summary(result: RunResult, out: Path) -> None:
    m = result.metrics
    settle = ", ".join(f"{k} {_fmt(v)}" for k, v in m["settling_time_s"].items())
    speed = (f"{m['steps']} steps in {m['wall_time_s']:.2f} s "
             f"({m['real_time_factor']:.1f}x real time)"
             if m.get("wall_time_s") else f"{m['steps']} steps")
    print(f"{m['scenario']}: {m['status']} | {m['controller']} on {m['plant']} | "
          f"{m.get('backend', 'core')} backend | " + speed)
    print(f"  settling (s): {settle}")
    print(f"  chattering {_fmt(m['chattering_N_per_s'])} N/s, "
          f"saturation {_fmt(m['saturation_fraction'])}, "
          f"max deviation per event (m): {[_fmt(v, 'n/a') for v in m['max_deviation_m']]}")
    if result.recording:
        r = result.recording
        print(f"  bag {r['bag']} ({r['storage']}): {sum(r['messages'].values())} messages on "
              f"{len(r['messages'])} topics, {r['size_bytes'] / 2**20:.1f} MiB")
    print(f"  wrote {out}/metrics.json"
          + ("" if not (out / "figures").exists() else f" and {out}/figures/"))


def cmd_fly(args) -> int:
    from .flight import InsecureError, fly  # rclpy only when a ROS backend runs
    if not args.config.exists():
        raise ConfigError("--config", f"{args.config} does not exist; start from config/fly.yaml")
    try:
        return fly(args.config, ros_args=args.ros_args, bag=args.bag, keystore=args.secure)
    except InsecureError as exc:
        print(f"aerial-ftc: error: {exc}", file=sys.stderr)
        return 2


def cmd_report(args) -> int:
    from .report import read_run  # rclpy only when a bag is read: the core works without ROS
    result = read_run(args.bag, scenario_path(args.scenario) if args.scenario else None)
    out = _output_dir(args.out, args.force)
    write_run(result, out, figures=not args.no_figures)
    _summary(result, out)
    return 0 if result.status is Status.OK else 1


def _fmt(v, none: str = "never") -> str:
    return none if v is None else f"{v:.3g}"


#: what `bench` measures: (label, controller, observer); the first is the batch's too
BENCH_CASES = (("plant + cascaded PID + metrics", "pid", "none"),
               ("plant + adaptive observer + ANFTSM-FTC + metrics", "anftsm", "adaptive"))


def cmd_bench(args) -> int:
    scenario = load_scenario(scenario_path(args.scenario))
    if args.compare:
        from .benchmarks import compare_commits
        with tempfile.TemporaryDirectory() as tmp:
            file = scenario_path(args.scenario).resolve()
            if args.ros_duration is not None:     # REV's bench may not know --ros-duration
                file = Path(tmp) / file.name
                file.write_text(yaml.safe_dump({**scenario.raw, "duration": args.ros_duration},
                                               sort_keys=False))
            passed = ["--scenario", str(file), "--runs", str(args.runs), "--duration",
                      str(args.duration), *(["--workers", str(args.workers)] if args.workers
                                            else []), *(["--ros"] if args.ros else [])]
            numbers = compare_commits(args.compare, passed, file, processes=args.ros,
                                      repeat=max(1, args.repeat))
        if args.json:
            args.json.write_text(json.dumps(numbers, indent=2) + "\n")
        return 0
    numbers = {"scenario": scenario.name, "single": {}, "batch": {}}
    simulate(scenario.with_overrides(duration=1.0))     # warm-up (imports, caches)
    compiled = native.loaded()          # per module of the step, whether it runs compiled
    numbers["compiled"] = compiled
    names = sorted(n for n, c in compiled.items() if c)
    print("core        : " + (f"compiled by Cython ({', '.join(names)})" if names else
                              "from source (python -m aerial_ftc.compile_core build compiles it)"))
    for label, controller, observer in BENCH_CASES:
        s = scenario.with_overrides(controller={"type": controller}, observer={"type": observer})
        t0 = time.perf_counter()
        run = simulate(s)
        wall = time.perf_counter() - t0
        numbers["single"][label] = {"steps": s.steps, "wall_s": wall, "steps_per_s": s.steps / wall,
                                    "status": run.status.value}
        print(f"single run  : {label}: {s.steps} steps in {wall:.2f} s = "
              f"{s.steps / wall:,.0f} steps/s")
    for label, controller, observer in BENCH_CASES:
        base = scenario.with_overrides(duration=args.duration, controller={"type": controller},
                                       observer={"type": observer})
        batch = [base.with_overrides(seed=scenario.seed + i) for i in range(args.runs)]
        t0 = time.perf_counter()
        metrics = simulate_batch(batch, workers=args.workers)
        wall = time.perf_counter() - t0
        rate = args.runs * base.steps / wall
        numbers["batch"][label] = {"runs": args.runs, "steps_per_run": base.steps,
                                   "wall_s": wall, "scenario_steps_per_s": rate,
                                   "diverged": sum(m["status"] != "ok" for m in metrics)}
        print(f"batch       : {label}: {args.runs} runs x {base.steps} steps in {wall:.2f} s = "
              f"{rate:,.0f} scenario-steps/s")
    if args.ros:
        from .launcher import (
            run_ros,  # rclpy only when a ROS backend runs: the core works without ROS
        )
        ros_scenario = (scenario if args.ros_duration is None
                        else scenario.with_overrides(duration=args.ros_duration))
        with tempfile.TemporaryDirectory() as tmp:
            for key, bag in (("ros", None), ("ros_recording", Path(tmp) / "bag")):
                run = run_ros(ros_scenario, bag=bag)
                m = run.metrics
                numbers[key] = {"steps": m["steps"], "wall_s": m["wall_time_s"],
                                "real_time_factor": m["real_time_factor"],
                                "steps_per_s": m["steps"] / m["wall_time_s"], "status": m["status"]}
                what = "recording every topic (MCAP, zstd)" if bag else "not recording"
                print(f"ROS lockstep: {scenario.name}, {m['controller']} + {m['observer']} "
                      f"observer, every node in one process, {what}: {m['steps']} steps in "
                      f"{m['wall_time_s']:.2f} s = {m['real_time_factor']:.2f}x real time")
                if bag:
                    r = run.recording
                    numbers[key]["bag_bytes"] = r["size_bytes"]
                    numbers[key]["bag_messages"] = sum(r["messages"].values())
                    print(f"bag         : {sum(r['messages'].values())} messages, "
                          f"{r['size_bytes'] / 2**20:.1f} MiB")
        _bench_processes(scenario_path(args.scenario), args.ros_duration, numbers)
    numbers["peak_memory_MiB"] = max(resource.getrusage(who).ru_maxrss
                                     for who in (resource.RUSAGE_SELF,
                                                 resource.RUSAGE_CHILDREN)) / 1024
    print(f"peak memory : {numbers['peak_memory_MiB']:.0f} MiB (largest process)")
    if args.json:
        args.json.write_text(json.dumps(numbers, indent=2) + "\n")
    return 0


def _bench_processes(scenario_file: Path, duration: float | None, numbers: dict) -> None:
    """The bench's rows of nodes as separate processes (``ros2 run``): lockstep, recording, real
    time with its deadlines, and one hop's latency per executor."""
    from .benchmarks import hop_latency, separate_processes
    for key, what, options in (("processes", "lockstep, not recording", {}),
                               ("processes_recording", "lockstep, recording every topic",
                                {"recording": True}),
                               ("processes_realtime", "real time (the plant on the wall clock)",
                                {"realtime": True})):
        m = numbers[key] = separate_processes(scenario_file, duration=duration, **options)
        realtime = options.get("realtime", False)
        print(f"ROS {'real time' if realtime else 'lockstep'}: every node a process of its "
              f"own, {what}: {m['steps']} steps in {m['wall_s']:.2f} s = "
              f"{m['real_time_factor']:.2f}x real time")
        if realtime:
            print(f"deadlines   : {m['steps_late_over_dt']:.0f} of {m['realtime_steps']:.0f} steps "
                  f"integrated more than dt late (lateness p50 {m['lateness_ms_p50']:.3f} ms, p99 "
                  f"{m['lateness_ms_p99']:.3f}, max {m['lateness_ms_max']:.3f}); the controller's "
                  f"answer came after the next step {m['answers_missed']:.0f} times (latency "
                  f"p50 {m['answer_latency_ms_p50']:.3f} ms, p99 {m['answer_latency_ms_p99']:.3f}, "
                  f"max {m['answer_latency_ms_max']:.3f}); stalls slipped the schedule by "
                  f"{m['slipped_ms']:.1f} ms")
    for kind in ("events", "single"):
        h = numbers[f"hop_latency_{kind}"] = hop_latency(kind)
        name = "EventsExecutor" if kind == "events" else "SingleThreadedExecutor"
        print(f"one hop     : between two processes, {name}: p50 {h['p50_us']:.0f} us, p90 "
              f"{h['p90_us']:.0f}, p99 {h['p99_us']:.0f}, max {h['max_us']:.0f} "
              f"({h['hops']} hops)")


def _seeds(text: str) -> tuple[int, ...]:
    try:
        if "-" in text:
            a, b = (int(x) for x in text.split("-"))
            seeds = tuple(range(a, b + 1))
        else:
            seeds = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must look like 1-5 or 1,3,7; "
                                         f"got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"seeds must be non-negative integers; got {text!r}")
    return seeds


def cmd_compare(args) -> int:
    scenario = load_scenario(scenario_path(args.scenario))
    if args.plant:
        scenario = scenario.with_overrides(plant={**scenario.raw.get("plant", {}),
                                                  "model": args.plant})
    out = _output_dir(args.out, args.force)
    table = compare(scenario, out, seeds=args.seeds, backend=args.backend)
    print((out / "compare.md").read_text())
    return 0 if all(s["status"] == ["ok"] for s in table["methods"].values()) else 1


def cmd_reproduce(args) -> int:
    names = sorted(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    out = _output_dir(args.out, args.force)
    failed = 0
    for name in names:
        file, plant = EXPERIMENTS[name]
        scenario = load_scenario(DEFAULT_SCENARIO.parent / file)
        scenario = scenario.with_overrides(plant={**scenario.raw.get("plant", {}), "model": plant})
        backend = "core" if plant == "decoupled" else args.backend
        table = compare(scenario, out / f"experiment_{name}", seeds=args.seeds, backend=backend)
        print(f"## experiment {name}\n")
        print((out / f"experiment_{name}" / "compare.md").read_text())
        failed += any(s["status"] != ["ok"] for s in table["methods"].values())
    return 1 if failed else 0


def cmd_campaign(args) -> int:
    """A campaign on Dask (``campaign FILE --out DIR``), or its report (``campaign report DIR``).
    Exit 130 when interrupted (every finished task is kept: ``--resume`` continues), 1 when a
    task failed."""
    from .campaign.report import write_report
    if args.target == "report":
        if args.directory is None:
            raise ConfigError("", "campaign report needs the campaign's directory: "
                              "aerial-ftc campaign report DIR")
        summary = write_report(args.directory)
        print(f"report: {summary}")
        return 0
    if args.directory is not None:
        raise ConfigError("", f"unexpected argument {args.directory}: give the campaign's "
                          "directory with --out")
    if args.out is None:
        raise ConfigError("", "campaign needs --out DIR, the directory for its results")
    for name in ("workers", "task_size"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise ConfigError("", f"--{name.replace('_', '-')} must be >= 1")
    if args.resume and args.force:
        raise ConfigError("", "--resume continues the campaign in --out and --force starts it "
                          "over: give one")
    if args.scheduler is not None and args.workers is not None:
        raise ConfigError("", "--workers sizes a LocalCluster; with --scheduler the cluster's "
                          "own workers run the campaign")
    from .campaign.run import run_campaign
    from .campaign.spec import load_campaign
    source = scenario_path(args.target, "campaigns")
    campaign = load_campaign(source)
    outcome = run_campaign(campaign, args.out, scheduler=args.scheduler, workers=args.workers,
                           task_size=args.task_size, resume=args.resume, force=args.force)
    again = f"aerial-ftc campaign {args.target} --out {args.out} --resume"
    if outcome.interrupted:
        print(f"campaign interrupted: {outcome.done:,} of {outcome.total:,} cases done and kept "
              f"in {args.out / 'results.parquet'}; continue with: {again}", file=sys.stderr)
        return 130
    print(f"campaign {campaign.name}: {outcome.done:,} of {outcome.total:,} cases done, "
          f"{outcome.ran:,} run in {outcome.wall_s:.1f} s; table {args.out / 'results.parquet'}")
    if outcome.failed:
        for line in outcome.failed:
            print(f"aerial-ftc: error: {line}", file=sys.stderr)
        print(f"{len(outcome.failed)} task(s) failed; the others are kept. Run the rest with: "
              f"{again}", file=sys.stderr)
        return 1
    if not args.no_report:
        print(f"report: {write_report(args.out)}")
    return 0


def cmd_check(args) -> int:
    """Each file in turn: ok, or what is wrong with it (and on to the next). Exit code 2 if any
    file is bad, as for every refused input."""
    failed = 0
    for path in args.files:
        try:
            s = load_scenario(scenario_path(path))
        except ConfigError as exc:
            failed += 1
            print(f"{path}: {exc}", file=sys.stderr)
            continue
        print(f"{path}: ok ({s.name}: {s.duration:g} s at dt {s.dt:g} s, {s.plant.model}, "
              f"{s.controller.type})")
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
