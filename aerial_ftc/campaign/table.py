"""The results table of a campaign: one row per run, every metric flattened to a column.

``metrics.json``'s nesting becomes dotted column names (``settling_time_s.x``,
``fault_recovery_time_s.z[0]``, ``fault_estimation.roll.rmse``); a time that never came
(``null`` in metrics.json: not back in the band) is ``inf``, so an empty cell only ever means
"does not apply" (no observer, no such event, or a window the run did not reach). Five
summary columns come first (docs/campaigns.md, "The results table"). The table is written as
Parquet, one file per task while the campaign runs, joined into ``results.parquet``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: metrics.json keys that describe how a run was computed, not how it flew: a campaign's
#: table leaves them out, so it does not depend on the batches the runs were split into (but
#: for the last bits of summed metrics: a task of fewer than 5 runs flies them alone, and sums
#: them in another order than a vectorized batch, docs/scenarios.md "Batches")
NOT_METRICS = ("wall_time_s", "real_time_factor", "batch_size", "status_reason")
#: metrics whose null means "never": never back in the band, never within 0.05 of rho
NEVER_IS_INF = ("settling_time_s", "fault_recovery_time_s", "delay_s")
POSITION = ("x", "y", "z")
#: metrics that are a mapping where they apply and null where not (no observer)
SECTIONS = ("fault_estimation",)
#: the summary columns, in the order the table has them
SUMMARY = ("success", "settling_s", "recovery_s", "deviation_m", "rho_error")


def flatten(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """One run's metrics as a flat row: the summary columns, then every metric."""
    row: dict[str, Any] = {}
    for key, value in metrics.items():
        if key in NOT_METRICS or (key in SECTIONS and value is None):
            continue             # a section that does not apply: its columns stay empty
        _flat(row, key, value, inf=key in NEVER_IS_INF)
    return {**summary(metrics), **row}


def _flat(row: dict[str, Any], name: str, value: Any, inf: bool) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flat(row, f"{name}.{k}", v, inf or k in NEVER_IS_INF)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _flat(row, f"{name}[{i}]", v, inf)
    elif value is None and inf:
        row[name] = math.inf
    elif isinstance(value, np.generic):
        row[name] = value.item()
    else:
        row[name] = value


def summary(m: Mapping[str, Any]) -> dict[str, Any]:
    """The summary of one run (docs/campaigns.md): ``settling_s``, the largest settling time of
    x, y, z (inf: not settled before the first event); ``recovery_s``, the largest recovery time
    of x, y, z over the events inside the run (inf: one never came back; empty: no events);
    ``deviation_m``, the largest deviation over those events; ``rho_error``, the largest RMS
    error of rho-hat over roll, pitch, yaw (empty: no observer); ``success``: the run ended
    ``ok`` and came back into the band for good after every event inside it (without events:
    it settled)."""
    settle = m.get("settling_time_s") or {}
    settling = max((_never(settle.get(c)) for c in POSITION), default=math.inf)
    # the events inside the run (a scenario may list one after its end)
    inside = [i for i, e in enumerate(m.get("events") or [])
              if e["t"] < m.get("duration_s", math.inf)]
    recovery_lists = m.get("fault_recovery_time_s") or {}
    times = [_never(recovery_lists[c][i]) for c in POSITION if c in recovery_lists
             for i in inside if i < len(recovery_lists[c])]
    recovery = max(times) if times else None
    deviations = [d for i, d in enumerate(m.get("max_deviation_m") or [])
                  if d is not None and i in inside]
    estimation = m.get("fault_estimation") or {}
    errors = [v["rmse"] for v in estimation.values() if v and v.get("rmse") is not None]
    # back in the band after every event; a run without events must have settled (one still
    # settling when the first event came is judged by its recovery from it)
    back = math.isfinite(settling) if recovery is None else math.isfinite(recovery)
    success = m.get("status") == "ok" and back
    return {"success": bool(success), "settling_s": settling, "recovery_s": recovery,
            "deviation_m": max(deviations) if deviations else None,
            "rho_error": max(errors) if errors else None}


def _never(t: float | None) -> float:
    return math.inf if t is None else float(t)


def case_columns(index: int, point: int, method: str, values: Mapping[str, Any]
                 ) -> dict[str, Any]:
    """The columns that say which case a row is: its index, point, method and axis values
    (a vector axis ``start`` as ``start[0]``, ``start[1]``, ... and its norm ``start.norm``)."""
    row: dict[str, Any] = {"case": index, "point": point, "method": method}
    for name, v in values.items():
        if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) for x in v):
            for i, x in enumerate(v):
                row[f"{name}[{i}]"] = float(x)
            row[f"{name}.norm"] = float(np.linalg.norm(v))
        elif isinstance(v, (list, tuple, Mapping)):
            row[name] = repr(v)
        else:
            row[name] = v
    return row


def arrow() -> tuple[Any, Any]:
    """pyarrow and pyarrow.parquet, with pyarrow's own Ctrl-C handling off: it would put a SIGINT
    handler of its own in place of Python's while it reads or writes, and the campaign answers
    a Ctrl-C itself (docs/campaigns.md, "Interrupted, resumed")."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    pa.enable_signal_handlers(False)
    return pa, pq


def write_part(rows: list[dict[str, Any]], path: Path) -> None:
    """Write one task's rows to ``path`` (Parquet), atomically: a part is there whole or not."""
    pa, pq = arrow()
    # every column any row has, in the order they first appear (from_pylist would take the
    # first row's keys only, and drop the columns of an event the first run does not have)
    columns = dict.fromkeys(k for row in rows for k in row)
    table = pa.Table.from_pydict({k: [row.get(k) for row in rows] for k in columns})
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


def join_parts(parts: Iterable[Path], path: Path) -> int:
    """Join the part files into one table at ``path``, sorted by case (columns a part lacks are
    empty in its rows); returns the number of rows."""
    pa, pq = arrow()
    tables = [pq.read_table(p) for p in sorted(parts)]
    if not tables:
        return 0
    table = pa.concat_tables(tables, promote_options="permissive")
    table = table.sort_by("case")
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)
    return table.num_rows
