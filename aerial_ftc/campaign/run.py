"""Running a campaign on Dask distributed (docs/campaigns.md, "Running").

The cases are split into tasks: batches of runs that share a code path (:func:`batch_key`), each
run by :func:`simulate_batch` in one worker process. By default a ``LocalCluster`` of one
single-threaded worker process per core runs them; given a scheduler's address, that cluster
does. Each finished task's rows are written at once to ``DIR/parts/task-NNNN.parquet``, so an
interrupted campaign (Ctrl-C, a lost worker, a lost machine) keeps every finished task, and
``--resume`` runs only the tasks that have no part. The split into tasks is decided once, when
the campaign starts, and kept in ``DIR/campaign.json``: a resumed campaign runs the same
batches, so its table is the one a run straight through writes.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import dask
import numpy as np
from distributed import Client, LocalCluster, wait

from ..core.config import ConfigError
from ..core.loop import batch_key
from ..core.model import batches
from ..core.scenario import Scenario
from .spec import Campaign, Case
from .table import case_columns, join_parts, write_part
from .task import run_task

#: the Dask event topic the tasks report their progress on
PROGRESS_TOPIC = "aerial-ftc-campaign-progress"
#: the most runs one task batches by default: 1,000 ANFTSM runs hold about 250 MiB, and past
#: that a bigger batch is hardly faster (docs/campaigns.md, "Speed")
MAX_TASK_RUNS = 1000
#: the fewest runs a task shares a group's batch with by default: ANFTSM-FTC ran 246 k
#: steps/s with 250 runs a batch, 81 k with 50 (docs/campaigns.md, "Speed")
MIN_TASK_RUNS = 250
#: runs per task of a plant that flies one run at a time (no batch to share)
SINGLE_TASK_RUNS = 10
#: the Dask settings of the LocalCluster's workers. With Dask's defaults a task ran 1.30x as
#: long as in a plain process: its profiler samples the task's thread every 10 ms, the loop's
#: health check and the memory monitor wake every 20 and 100 ms, and the nanny starts each
#: worker with MALLOC_TRIM_THRESHOLD_=65536, which alone made a plain process 1.12x slower
#: (the batch's arrays go back to the system and are faulted in again). With these and the
#: trim threshold left at glibc's, as fast as a plain process (docs/campaigns.md, "Speed").
#: Workers started by hand take the same as environment variables (docs/campaigns.md).
QUIET_WORKERS = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.worker.memory.monitor-interval": "1s",
                 "distributed.admin.system-monitor.interval": "2s"}
MANIFEST = "campaign.json"
RESULTS = "results.parquet"
PARTS = "parts"


class CampaignError(ConfigError):
    """The campaign cannot run as asked (its directory, its scheduler): says what to do."""

    def __init__(self, message: str) -> None:
        super().__init__("", message)


@dataclass
class Outcome:
    """How a campaign run ended: cases done (of all), tasks failed, interrupted."""

    done: int
    total: int
    failed: list[str]
    interrupted: bool
    wall_s: float
    ran: int            # cases run by this invocation (a resumed campaign's rest)

    @property
    def complete(self) -> bool:
        return self.done == self.total


def plan(cases: Sequence[Case], scenarios: Sequence[Scenario], workers: int,
         task_size: int | None = None) -> list[list[int]]:
    """The tasks: the cases (and their ``scenarios``) grouped by the batch they can share, each
    group split into equal tasks. With ``task_size``, of at most that many runs. By default a
    group is shared among the workers as long as each share keeps :data:`MIN_TASK_RUNS` runs
    (a smaller batch runs much slower per run), at most :data:`MAX_TASK_RUNS` a task; then,
    while there are fewer tasks than workers, the largest is split again. Costly tasks first,
    so the last to finish are short (docs/campaigns.md, "Running")."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    costs: dict[tuple[Any, ...], float] = {}
    batched: dict[tuple[Any, ...], bool] = {}
    for case, s in zip(cases, scenarios):
        key = batch_key(s)
        if key not in groups:
            groups[key] = []
            # the sliding-mode laws with an observer cost about twice the PID
            costs[key] = s.steps * (1.0 if s.controller.type == "pid" else 2.0)
            batched[key] = batches(s.plant.model)
        groups[key].append(case.index)
    workers = max(workers, 1)
    parts: dict[tuple[Any, ...], int] = {}
    for key, indices in groups.items():
        n = len(indices)
        if not batched[key]:
            parts[key] = math.ceil(n / (task_size or SINGLE_TASK_RUNS))
        elif task_size is not None:
            parts[key] = math.ceil(n / task_size)
        else:
            shares = max(1, min(workers, n // MIN_TASK_RUNS))
            parts[key] = max(shares, math.ceil(n / MAX_TASK_RUNS))
    if task_size is None:
        while sum(parts.values()) < workers:
            key = max((k for k in groups if parts[k] < len(groups[k])),
                      key=lambda k: costs[k] * len(groups[k]) / parts[k], default=None)
            if key is None:
                break
            parts[key] += 1
    tasks = []
    for key, indices in groups.items():
        for part in np.array_split(np.array(indices), parts[key]):
            tasks.append((costs[key] * len(part), [int(i) for i in part]))
    tasks.sort(key=lambda t: -t[0])
    return [t[1] for t in tasks]


def run_campaign(campaign: Campaign, out: Path, *, scheduler: str | None = None,
                 workers: int | None = None, task_size: int | None = None,
                 resume: bool = False, force: bool = False,
                 stream: TextIO | None = None) -> Outcome:
    """Run ``campaign`` into ``out`` (docs/campaigns.md): a LocalCluster of ``workers`` processes
    (default: one per core), or the Dask cluster at ``scheduler``. ``resume`` continues a
    campaign ``out`` already holds; ``force`` starts it over."""
    stream = stream or sys.stderr
    out = Path(out)
    cases = campaign.cases()
    manifest = _prepare(campaign, out, resume=resume, force=force)
    parts = out / PARTS
    done_tasks = {int(p.stem.split("-")[1]) for p in parts.glob("task-*.parquet")}
    t0 = time.perf_counter()
    client, cluster = _connect(scheduler, workers)
    try:
        n_workers = max(1, sum(client.nthreads().values()))
        if manifest.get("tasks") is None:
            manifest["tasks"] = plan(cases, campaign.scenarios, n_workers, task_size)
            _write_manifest(out, manifest)
        tasks = manifest["tasks"]
        todo = [i for i in range(len(tasks)) if i not in done_tasks]
        done = sum(len(tasks[i]) for i in done_tasks)     # a part holds its task's cases
        where = scheduler or f"a LocalCluster of {n_workers} worker process(es)"
        print(f"campaign {campaign.name}: {len(cases):,} cases in {len(tasks)} tasks on {where}"
              + (f"; {done:,} done before, {len(todo)} tasks to run" if done else ""),
              file=stream, flush=True)
        bar = Progress(len(cases), done, stream)
        failed, interrupted = _execute(client, cases, tasks, todo, parts, bar)
    finally:
        _close(client, cluster)
    total_done = join_parts(parts.glob("task-*.parquet"), out / RESULTS)
    manifest["complete"] = total_done == len(cases)
    _write_manifest(out, manifest)
    return Outcome(total_done, len(cases), failed, interrupted, time.perf_counter() - t0,
                   bar.ran)


def _execute(client: Any, cases: list[Case], tasks: list[list[int]],
             todo: list[int], parts: Path, bar: Progress) -> tuple[list[str], bool]:
    fractions: dict[int, float] = {}
    over: set[int] = set()            # finished tasks: a late progress event is dropped

    def on_progress(event: Any) -> None:
        msg = event[1] if isinstance(event, tuple) else event
        if int(msg["task"]) not in over:
            fractions[int(msg["task"])] = float(msg["done"])

    client.subscribe_topic(PROGRESS_TOPIC, on_progress)
    futures = {}
    for rank, i in enumerate(todo):
        raws = [cases[c].raw for c in tasks[i]]
        futures[client.submit(run_task, i, raws, PROGRESS_TOPIC, key=f"campaign-task-{i}",
                              pure=False, priority=len(todo) - rank)] = i
    failed: list[str] = []
    pending = set(futures)
    with _CtrlC() as ctrl_c:
        while pending and not ctrl_c.pressed:
            try:
                finished, pending = wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:             # none finished in this half second
                finished = set()
            for future in finished:
                i = futures[future]
                over.add(i)
                fractions.pop(i, None)
                if future.status != "finished":
                    failed.append(f"task {i} (cases {tasks[i][0]}-{tasks[i][-1]}): "
                                  f"{_error(future)}")
                    continue
                rows = [{**case_columns(c, cases[c].point, cases[c].method.label,
                                        cases[c].values), **m}
                        for c, m in zip(tasks[i], future.result())]
                write_part(rows, parts / _part_name(i))
                bar.finished(len(rows))
                bar.show(_running(tasks, fractions), logged=True)
            bar.show(_running(tasks, fractions))
        if ctrl_c.pressed:
            client.cancel(list(pending), force=True)
    # the tasks still running report their progress to the scheduler until they end: it must
    # stop forwarding them before the client goes (or it logs each event it cannot send)
    client.unsubscribe_topic(PROGRESS_TOPIC)
    bar.close()
    return failed, ctrl_c.pressed


class _CtrlC:
    """Ctrl-C while the campaign's tasks run, as a flag the loop reads between its waits (at
    most half a second): a KeyboardInterrupt raised inside Dask's ``sync`` before its coroutine
    has started makes the cancel it schedules fail with a NameError, logged with a traceback
    (distributed 2026.11.0, ``utils.sync``; seen on a loaded machine). A second Ctrl-C abandons
    the clean-up at once (every finished task is already written). Off the main thread, where
    no signal handler can be set, Ctrl-C is not this loop's."""

    def __init__(self) -> None:
        self.pressed = False
        self.previous: Any = None

    def _press(self, signum: int, frame: Any) -> None:
        self.pressed = True
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    def __enter__(self) -> _CtrlC:
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._press)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.previous is not None and not self.pressed:
            signal.signal(signal.SIGINT, self.previous)


def _running(tasks: list[list[int]], fractions: dict[int, float]) -> float:
    """The running tasks' cases, each task's counted by its share of steps done."""
    return sum(len(tasks[i]) * f for i, f in list(fractions.items()))


def _error(future: Any) -> str:
    try:
        exc = future.exception()
    except Exception as exc2:           # cancelled: no exception to fetch
        return type(exc2).__name__
    return f"{type(exc).__name__}: {exc}"


def _part_name(task: int) -> str:
    return f"task-{task:04d}.parquet"


def _prepare(campaign: Campaign, out: Path, *, resume: bool, force: bool) -> dict[str, Any]:
    """The campaign's manifest in ``out``: made for a new campaign, read for a resumed one."""
    path = out / MANIFEST
    if path.exists() and not force:
        manifest = json.loads(path.read_text())
        if not resume:
            raise CampaignError(f"{out} already holds campaign {manifest.get('name')!r}: continue "
                                "it with --resume, start it over with --force, or give another "
                                "--out")
        if manifest.get("fingerprint") != campaign.fingerprint:
            raise CampaignError(f"{out} holds another definition of campaign "
                                f"{manifest.get('name')!r} (the cases differ from this file's); "
                                "--resume needs the same campaign: start over with --force, or "
                                "give another --out")
        return manifest
    if resume and not force:
        raise CampaignError(f"nothing to resume: {out} holds no campaign ({MANIFEST} is missing); "
                            "run it without --resume")
    if out.exists() and any(out.iterdir()) and not path.exists() and not force:
        raise CampaignError(f"{out} exists and is not a campaign's directory; give a new --out, "
                            "or --force to write into it")
    if force:
        for name in (PARTS, RESULTS, MANIFEST, "summary.md", "figures", "worst"):
            target = out / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    manifest = {"name": campaign.name, "fingerprint": campaign.fingerprint,
                "cases": len(campaign), "spec": campaign.spec,
                "envelope": list(campaign.envelope) if campaign.envelope else None,
                "description": campaign.description, "tasks": None, "complete": False}
    _write_manifest(out, manifest)
    return manifest


def _write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1, default=str))
    tmp.replace(out / MANIFEST)


def _connect(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """A Dask client: on the scheduler at ``scheduler``, or on a new LocalCluster of
    ``workers`` single-threaded processes that ignore Ctrl-C (the campaign's process answers
    it, and closes them)."""
    if scheduler is not None:
        try:        # how long to try: Dask's distributed.comm.timeouts.connect (30 s)
            client = Client(scheduler)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"cannot reach the Dask scheduler at {scheduler} ({exc}); start "
                                "one with `dask scheduler` and workers with `dask worker "
                                f"{scheduler}` (docs/campaigns.md)") from None
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            client.close()
            raise CampaignError(f"the Dask scheduler at {scheduler} has no workers after 60 s; "
                                f"start them with `dask worker {scheduler}`") from None
        return client, None
    n = workers or os.cpu_count() or 1
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)   # the worker processes inherit it
    try:
        environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
        environ.pop("MALLOC_TRIM_THRESHOLD_", None)
        with dask.config.set({**QUIET_WORKERS, "distributed.nanny.pre-spawn-environ": environ}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   # no dashboard; the scheduler's own HTTP routes on a
                                   # free port (8787 may be another cluster's)
                                   scheduler_kwargs={"dashboard": False},
                                   worker_dashboard_address=None, dashboard_address=":0",
                                   silence_logs=logging.ERROR)
        client = Client(cluster)
    finally:
        signal.signal(signal.SIGINT, previous)
    return client, cluster


def _close(client: Any, cluster: Any) -> None:
    # a teardown's messages, critical ones included (the scheduler's, of a comm closed under
    # it), are not the campaign's to report; Dask's logging comes back as it was after it
    logs = logging.getLogger("distributed")
    level = logs.level
    logs.setLevel(logging.CRITICAL + 1)
    try:
        if cluster is not None:
            # the campaign's own workers and nannies: what they would say of the teardown (a
            # heartbeat that finds the scheduler closed first, a traceback on a loaded machine
            # after Ctrl-C) is not the campaign's to report. A scheduler given by the user keeps
            # its workers' logging as it is.
            for nanny in (False, True):
                client.run(_quiet_distributed, nanny=nanny, on_error="ignore")
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception:      # a cluster already gone: nothing of the campaign's is lost
        pass
    finally:
        logs.setLevel(level)


def _quiet_distributed() -> None:
    """In a worker or nanny process about to be closed: none of Dask's logs."""
    logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)


class Progress:
    """Cases done / total, rate and ETA: one line redrawn on a terminal, a log line per
    finished task otherwise."""

    def __init__(self, total: int, done: int, stream: TextIO) -> None:
        self.total, self.done, self.stream = total, done, stream
        self.ran = 0
        self.t0 = time.perf_counter()
        self.tty = stream.isatty()
        self._last = -math.inf
        self._width = 0

    def finished(self, n: int) -> None:
        self.done += n
        self.ran += n

    def show(self, running: float, logged: bool = False) -> None:
        """Redraw the line (``running``: the running tasks' cases times their share done); not
        on a terminal, a line when ``logged`` (a task finished)."""
        now = time.perf_counter()
        if not self.tty:
            if logged:
                print(self._line(running), file=self.stream, flush=True)
        elif logged or now - self._last >= 0.2:
            self._last = now
            print("\r" + self._padded(running), end="", file=self.stream, flush=True)

    def close(self) -> None:
        if self.tty:
            print("\r" + self._padded(0.0), file=self.stream, flush=True)

    def _padded(self, running: float) -> str:
        """The line, padded over a longer one drawn before it."""
        line = self._line(running)
        self._width = max(self._width, len(line))
        return line.ljust(self._width)

    def _line(self, running: float) -> str:
        elapsed = time.perf_counter() - self.t0
        ran = self.ran + running
        rate = ran / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done - running
        eta = _clock(left / rate) if rate > 0 else "?"
        share = (self.done + running) / self.total if self.total else 1.0
        width = 30
        filled = int(width * share)
        bar = "#" * filled + "-" * (width - filled)
        return (f"[{bar}] {int(self.done + running):,}/{self.total:,} cases "
                f"({100 * share:5.1f} %), {rate:,.1f} cases/s, ETA {eta}")


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
