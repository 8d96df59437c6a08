"""A campaign's task, run on a Dask worker: a batch of scenarios through :func:`simulate_batch`,
returned as rows of the table. Kept apart from the rest of the campaign code so a worker
imports the core and nothing else (no figures, no matplotlib)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from ..core.model import batches
from ..core.scenario import parse_scenario
from ..core.simulate import simulate, simulate_batch
from .table import flatten


def run_task(task: int, raws: list[dict[str, Any]], topic: str | None = None
             ) -> list[dict[str, Any]]:
    """Run one task's scenarios (on a worker) and return each run's flattened metrics, in
    order; progress goes to the Dask event ``topic`` at most twice a second."""
    scenarios = [parse_scenario(r) for r in raws]
    report = _reporter(task, topic)
    if batches(scenarios[0].plant.model):
        metrics = simulate_batch(scenarios, workers=1, progress=report)
    else:                     # a plant of one run at a time: each alone, as simulate_many does
        metrics = []
        for i, s in enumerate(scenarios):
            metrics.append(simulate(s).metrics)
            if report is not None:
                report((i + 1) / len(scenarios))
    return [flatten(m) for m in metrics]


def _reporter(task: int, topic: str | None) -> Callable[[float], None] | None:
    if topic is None:
        return None
    try:
        from distributed import get_worker
        worker = get_worker()
    except (ImportError, ValueError):       # not on a Dask worker
        return None
    last = [-math.inf]

    def report(fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.5 or fraction >= 1.0:
            last[0] = now
            worker.log_event(topic, {"task": task, "done": float(fraction)})
    return report
