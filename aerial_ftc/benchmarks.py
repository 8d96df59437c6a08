"""What ``aerial-ftc bench`` measures over ROS between processes, and ``--compare REV``.

The nodes are started as ``ros2 run aerial_ftc <node>`` starts them (each console script's
``main()`` in a process of its own), from this checkout or from another one (``root``): so the
same harness measures two commits side by side, and a speed claim is a ratio measured in one run
(docs/performance.md).

* :func:`separate_processes` -- the scenario in lockstep (or real time) with the plant,
  controller, observer and fault injector (and a recorder) as separate processes: the wall
  time the plant reports, the real-time factor, and in real time the deadlines kept.
* :func:`hop_latency` -- the latency of one hop between two processes: a ping-pong of the
  nodes' own message (a stamped vector, as serialized bytes), per executor.
* :func:`compare_commits` -- this tree's bench and REV's, one after the other, and their ratios.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
import yaml
from geometry_msgs.msg import Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from .nodes import cdr, convert
from .nodes.executors import make_executor, spin_while
from .paths import config_dir

#: the source tree this module runs from (a checkout of the repository, for --compare)
SOURCE_ROOT = Path(__file__).resolve().parent.parent

NODES = ("anftsm_controller", "fault_observer", "fault_injector")
#: wall-clock guard of one measured run: a hang ends the bench with an error, not forever
GUARD_S = 600.0
_COMPLETE = re.compile(r"run complete: (\d+) steps, ([\d.]+) s wall")
_REALTIME = re.compile(r"real time: (\d+) steps, (\d+) integrated more than dt late \(lateness "
                       r"p50 (\S+) ms, p99 (\S+) ms, max (\S+) ms\); the controller's answer came "
                       r"after the next step (\d+) times \(latency p50 (\S+) ms, p99 (\S+) ms, "
                       r"max (\S+) ms\); stalls slipped the schedule by (\S+) ms")


def node_command(node: str) -> list[str]:
    """What ``ros2 run aerial_ftc <node>`` runs: the node module's ``main()``, from whichever
    checkout PYTHONPATH names first (run it in a directory without a package of that name:
    ``-c`` puts the working directory first on the path)."""
    return [sys.executable, "-c", f"import sys; from aerial_ftc.nodes.{node} import main; "
                                  "sys.exit(main())"]


_domains = iter(range(1000))


def fresh_domain() -> int:
    """A ROS domain no earlier run of this process used: a participant that has just exited
    stays in the graph until its lease runs out (seconds), and the next run's plant would
    count it as there (and lose its first states to it)."""
    return 101 + (os.getpid() + 7 * next(_domains)) % 100


def _environment(root: Path | None, domain: int) -> dict[str, str]:
    """The nodes' environment: their own ROS domain, on this host; the checkout ``root`` first
    on the path (None: the package as installed)."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    if root is not None:
        env["PYTHONPATH"] = str(root)
    return env


def separate_processes(scenario_file: Path, *, root: Path | None = None, duration: float | None,
                       recording: bool = False, realtime: bool = False,
                       domain: int | None = None) -> dict[str, Any]:
    """Fly ``scenario_file`` (``duration`` s, or its own) with every node a process of its own
    from the checkout ``root`` (default this one), with ``config/sim.yaml`` of that checkout;
    lockstep, or ``realtime`` (the plant steps on the wall clock), in ROS domain ``domain``
    (default: a fresh one). The plant's own report gives the wall time and, in real time, the
    deadlines (:class:`PlantSimulatorNode`)."""
    sim = (Path(root) / "config" if root is not None else config_dir()) / "sim.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        raw = yaml.safe_load(Path(scenario_file).read_text())
        if duration is not None:
            raw["duration"] = float(duration)
        scenario = Path(tmp) / "scenario.yaml"
        scenario.write_text(yaml.safe_dump(raw, sort_keys=False))
        env = _environment(root, fresh_domain() if domain is None else domain)
        args = ["--ros-args", "--params-file", str(sim),
                "-p", f"scenario:={scenario}"]
        plant_args = list(args)
        if realtime:
            plant_args += ["-p", "mode:=realtime"]
        commands = [node_command(n) + args for n in NODES]
        if recording:
            commands.append(node_command("recorder")
                            + ["--ros-args", "-p", f"bag:={Path(tmp) / 'bag'}"])
            plant_args += ["-p", "recorders:=1"]
        others = [subprocess.Popen(c, env=env, cwd=tmp, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, start_new_session=True)
                  for c in commands]
        try:
            plant = subprocess.run(node_command("plant_simulator") + plant_args, env=env,
                                   cwd=tmp, capture_output=True, text=True, timeout=GUARD_S)
        finally:
            for p in others:
                if p.poll() is None:
                    os.killpg(p.pid, signal.SIGINT)
            for p in others:
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
        said = plant.stdout + plant.stderr
    done = _COMPLETE.search(said)
    if plant.returncode != 0 or done is None:
        raise RuntimeError(f"the separate-process run did not complete (exit "
                           f"{plant.returncode}):\n{said[-2000:]}")
    steps, wall = int(done.group(1)), float(done.group(2))
    numbers: dict[str, Any] = {"steps": steps, "wall_s": wall,
                               "real_time_factor": steps * float(raw["dt"]) / wall}
    kept = _REALTIME.search(said)
    if realtime:
        if kept is None:
            raise RuntimeError(f"the real-time run reported no deadlines:\n{said[-2000:]}")
        keys = ("realtime_steps", "steps_late_over_dt", "lateness_ms_p50", "lateness_ms_p99",
                "lateness_ms_max", "answers_missed", "answer_latency_ms_p50",
                "answer_latency_ms_p99", "answer_latency_ms_max", "slipped_ms")
        numbers.update({k: float(v) for k, v in zip(keys, kept.groups())})
    return numbers


# -- the latency of one hop between two processes ----------------------------------------------

def _executor(kind: str, context: Context):
    """``events``: the nodes' EventsExecutor; ``single``: rclpy's SingleThreadedExecutor."""
    return make_executor(context) if kind == "events" else SingleThreadedExecutor(context=context)


def _echo(executor_kind: str, domain: int) -> None:
    """The far end of :func:`hop_latency`: answer every ``ping`` with the same bytes on
    ``pong`` until the ping process closes this one's stdin."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = Node("latency_echo", context=context)
    pong = node.create_publisher(Vector3Stamped, "pong", convert.DATA_QOS)
    node.create_subscription(Vector3Stamped, "ping", pong.publish, convert.DATA_QOS, raw=True)
    closed = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
    executor = _executor(executor_kind, context)
    executor.add_node(node)
    if executor_kind == "events":
        spin_while(executor, context, lambda: not closed.is_set())
    else:
        while context.ok() and not closed.is_set():
            executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def hop_latency(executor_kind: str, *, count: int = 2000,
                domain: int | None = None) -> dict[str, float]:
    """One hop between two processes, both spinning ``executor_kind`` (``events``: the nodes'
    EventsExecutor, ``single``: rclpy's SingleThreadedExecutor): half the round trip of a
    Vector3Stamped sent as bytes (what every node publishes) to an echo process and back,
    ``count`` times one after the other. Percentiles in microseconds."""
    domain = fresh_domain() if domain is None else domain
    echo = subprocess.Popen([sys.executable, "-c", "from aerial_ftc.benchmarks import _echo; "
                             f"_echo({executor_kind!r}, {domain})"],
                            env=_environment(SOURCE_ROOT, domain), cwd=tempfile.gettempdir(),
                            stdin=subprocess.PIPE)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = Node("latency_ping", context=context)
        ping = node.create_publisher(Vector3Stamped, "ping", convert.DATA_QOS)
        encode = cdr.Encoder(Vector3Stamped).encode
        back: dict[bytes, float] = {}
        node.create_subscription(Vector3Stamped, "pong", lambda data: back.setdefault(
            bytes(data), time.perf_counter()), convert.DATA_QOS, raw=True)
        executor = _executor(executor_kind, context)
        executor.add_node(node)
        # discovery: each side learns of the other's endpoints on its own, so the echo's pong
        # may not yet know this reader when this side already knows its writer, and an answer
        # sent then is lost (volatile durability). Warm-up pings, each its own bytes, are sent
        # until one comes back; only then is the path known both ways
        deadline = time.monotonic() + 60.0
        warm = 0
        while not back:
            if time.monotonic() > deadline:
                raise RuntimeError("the echo process did not answer within 60 s")
            if ping.get_subscription_count() >= 1:
                warm += 1
                ping.publish(encode(1_000_000 + warm, 0, (1.0, 2.0, 3.0)))
            for _ in range(20):
                executor.spin_once(timeout_sec=0.01)
        trips = []
        for i in range(count):
            data = encode(i, 0, (1.0, 2.0, 3.0))
            sent = time.perf_counter()
            ping.publish(data)
            while data not in back:
                if time.perf_counter() - sent > 10.0:
                    raise RuntimeError(f"no echo of ping {i} within 10 s")
                executor.spin_once(timeout_sec=0.01)
            trips.append(back[data] - sent)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        echo.stdin.close()
        try:
            echo.wait(timeout=60)
        except subprocess.TimeoutExpired:
            echo.kill()             # never left behind, whatever went wrong
            echo.wait()
    hop = 0.5e6 * np.array(trips[count // 10:])        # the first tenth: warm-up
    return {"executor": executor_kind, "hops": int(hop.size),
            **{f"p{q}_us": float(np.percentile(hop, q)) for q in (50, 90, 99)},
            "max_us": float(hop.max())}


# -- two commits side by side ------------------------------------------------------------------

#: (key path in the bench's JSON, row label, unit, higher is better)
COMPARED = (
    (("single", "plant + cascaded PID + metrics", "steps_per_s"),
     "single run, PID", "steps/s"),
    (("single", "plant + adaptive observer + ANFTSM-FTC + metrics", "steps_per_s"),
     "single run, ANFTSM-FTC + observer", "steps/s"),
    (("batch", "plant + cascaded PID + metrics", "scenario_steps_per_s"),
     "batch, PID", "scenario-steps/s"),
    (("batch", "plant + adaptive observer + ANFTSM-FTC + metrics", "scenario_steps_per_s"),
     "batch, ANFTSM-FTC + observer", "scenario-steps/s"),
    (("ros", "real_time_factor"), "ROS lockstep, one process", "x real time"),
    (("ros_recording", "real_time_factor"), "ROS lockstep, one process, recording",
     "x real time"),
    (("processes", "real_time_factor"), "ROS lockstep, separate processes", "x real time"),
    (("processes_recording", "real_time_factor"), "ROS lockstep, separate processes, recording",
     "x real time"),
)


def checkout(rev: str, where: Path) -> Path:
    """A detached worktree of ``rev`` of this repository at ``where``."""
    made = subprocess.run(["git", "-C", str(SOURCE_ROOT), "worktree", "add", "--detach",
                           str(where), rev], capture_output=True, text=True)
    if made.returncode != 0:
        raise RuntimeError(f"--compare needs a git checkout of aerial_ftc and a revision it "
                           f"has: {made.stderr.strip()}")
    return where


def _dig(numbers: dict, path: tuple[str, ...]) -> float | None:
    for key in path:
        if not isinstance(numbers, dict) or key not in numbers:
            return None
        numbers = numbers[key]
    return float(numbers)


def compare_commits(rev: str, bench_args: list[str], scenario_file: Path, *,
                    processes: bool, repeat: int = 1) -> dict[str, Any]:
    """Run REV's ``aerial-ftc bench`` (its own code, from a worktree) and this tree's, with the
    same arguments, alternately ``repeat`` times (the machine's load changes between runs: a
    ratio is only as good as the pairs it comes from), and the separate-process rows of either
    where its bench has none with this harness; print each row both have, its values, and the
    ratio (this tree / REV) of every pair with their median."""
    root = SOURCE_ROOT
    results: dict[str, list[dict]] = {"base": [], "this": []}
    with tempfile.TemporaryDirectory() as tmp:
        base_root = checkout(rev, Path(tmp) / "base")
        try:
            # REV's compiled core where REV has one (its builds are keyed by its sources, so
            # they sit beside this tree's): each side runs as its own setup.sh would make it
            if (base_root / "aerial_ftc" / "compile_core.py").is_file():
                subprocess.run([sys.executable, "-m", "aerial_ftc.compile_core", "build"],
                               cwd=tmp, env={**os.environ, "PYTHONPATH": str(base_root)})
            for i in range(repeat):
                for name, where in (("base", base_root), ("this", root)):
                    out = Path(tmp) / f"{name}.json"
                    print(f"--- {name} ({_describe(where)}), run {i + 1} of {repeat} ---",
                          flush=True)
                    run = subprocess.run([sys.executable, "-m", "aerial_ftc", "bench",
                                          *bench_args, "--json", str(out)], cwd=tmp,
                                         env={**os.environ, "PYTHONPATH": str(where)})
                    if run.returncode != 0:
                        raise RuntimeError(f"the bench of {name} failed (exit {run.returncode})")
                    numbers = json.loads(out.read_text())
                    if processes and "processes" not in numbers:
                        for key, recording in (("processes", False),
                                               ("processes_recording", True)):
                            numbers[key] = separate_processes(scenario_file, root=where,
                                                              duration=None,
                                                              recording=recording)
                    results[name].append(numbers)
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force",
                            str(base_root)], capture_output=True)
    rows = []
    for path, label, unit in COMPARED:
        pairs = [(_dig(a, path), _dig(b, path)) for a, b in zip(results["base"], results["this"])]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        if pairs:
            ratios = [b / a for a, b in pairs]
            rows.append({"row": label, "unit": unit, "base": [a for a, _ in pairs],
                         "this": [b for _, b in pairs], "ratios": ratios,
                         "ratio": float(np.median(ratios))})
    print(f"\n| row | {rev} | this tree | ratio of each pair | median |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['row']} ({r['unit']}) | {' / '.join(f'{v:,.2f}' for v in r['base'])} | "
              f"{' / '.join(f'{v:,.2f}' for v in r['this'])} | "
              f"{' / '.join(f'{v:.2f}' for v in r['ratios'])} | {r['ratio']:.2f} |")
    return {"rev": rev, "repeat": repeat, "rows": rows, "base": results["base"],
            "this": results["this"]}


def _describe(root: Path) -> str:
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                            "--untracked-files=no"], capture_output=True, text=True).stdout.strip()
    return f"{head}{' + uncommitted changes' if dirty else ''}"
