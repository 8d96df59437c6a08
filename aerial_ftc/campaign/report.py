"""A campaign's report: ``summary.md`` and figures from its results table (docs/campaigns.md,
"The report").

Figures: the success rate against each varied axis per method (``success_<axis>.png``); the
distributions of settling time, recovery time, largest deviation and rho-hat error per method
(``distributions.png``, empirical CDFs: a curve that ends below 1 has runs that never settled or
never came back); the envelope of two axes coloured by outcome (``envelope.png``, the worst
outcome where several cases share a point). The worst cases of each method are listed with the
``aerial-ftc sim`` command that replays each, its scenario written to ``worst/``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from matplotlib.figure import Figure

from ..figures import LINE_COLORS, save_png
from .run import MANIFEST, RESULTS, CampaignError
from .spec import Campaign, campaign_from_spec
from .table import arrow

DPI = 130
#: bins of a random axis in the success-rate figures
BINS = 8
#: worst cases listed per method
WORST = 5
#: outcomes from the worst; a run's outcome is its status, and ``not back`` for an ``ok`` run
#: that did not settle or come back into the band after an event
OUTCOMES = ("diverged", "lost", "saturated", "failsafe", "interfered", "timeout", "not back",
            "success")
OUTCOME_COLORS = {"diverged": "black", "lost": "tab:red", "saturated": "tab:purple",
                  "failsafe": "tab:brown", "interfered": "tab:pink", "timeout": "tab:gray",
                  "not back": "tab:orange", "success": "tab:green"}
DISTRIBUTIONS = (("settling_s", "settling time (s), x y z"),
                 ("recovery_s", "recovery time after the events (s), x y z"),
                 ("deviation_m", "largest deviation after an event (m)"),
                 ("rho_error", "RMS error of ρ̂ (worst channel)"))


def write_report(directory: str | Path) -> Path:
    """Write ``summary.md``, ``figures/`` and ``worst/`` into the campaign's ``directory``;
    returns the summary's path."""
    directory = Path(directory)
    manifest_path = directory / MANIFEST
    if not manifest_path.is_file():
        raise CampaignError(f"{directory} holds no campaign ({MANIFEST} is missing): give the "
                            "directory a campaign wrote (its --out)")
    manifest = json.loads(manifest_path.read_text())
    campaign = campaign_from_spec(manifest["spec"], manifest.get("description", ""),
                                  manifest.get("envelope"))
    table_path = directory / RESULTS
    arrow()          # pyarrow without its own SIGINT handler, as everywhere in a campaign
    table = pd.read_parquet(table_path) if table_path.is_file() else pd.DataFrame()
    figures = directory / "figures"
    figures.mkdir(exist_ok=True)
    lines = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        lines += [campaign.description, ""]
    total = len(campaign)
    lines += [f"{len(table):,} of {total:,} cases done"
              + ("" if len(table) == total else " (incomplete: continue it with --resume)")
              + f"; {len(campaign.methods)} methods × {campaign.points:,} points.", ""]
    lines += _axes_lines(campaign)
    if table.empty:
        lines += ["No case has finished yet."]
    else:
        table = table.assign(outcome=[_outcome(s, ok) for s, ok in
                                      zip(table["status"], table["success"])])
        methods = [m.label for m in campaign.methods if (table["method"] == m.label).any()]
        lines += _method_table(table, methods)
        names = []
        for axis in campaign.axes:
            column = _axis_column(table, axis.name)
            if column is not None:
                names.append(_save(_success_figure(table, methods, axis.name, column,
                                                   random=axis.random),
                                   figures / f"success_{_slug(axis.name)}.png"))
        names.append(_save(_distribution_figure(table, methods), figures / "distributions.png"))
        pair = _envelope_pair(campaign, table)
        if pair is not None:
            names.append(_save(_envelope_figure(table, methods, pair), figures / "envelope.png"))
        lines += ["## Figures", ""] + [f"- [{p.name}](figures/{p.name})" for p in names] + [""]
        lines += _worst_lines(campaign, table, methods, directory)
    summary = directory / "summary.md"
    summary.write_text("\n".join(lines) + "\n")
    return summary


def _outcome(status: str, success: bool) -> str:
    if status == "ok":
        return "success" if success else "not back"
    return status if status in OUTCOMES else "timeout"


def _axes_lines(campaign: Campaign) -> list[str]:
    out = ["| axis | sets | varied |", "|---|---|---|"]
    for a in campaign.axes:
        if a.random:
            kind, params = a.distribution
            how = f"{kind} {_text(params)}, {campaign.samples} draws (seed {campaign.sample_seed})"
        else:
            how = f"grid of {len(a.values)}: {_text(list(a.values))}"
        if a.relative:
            how += ", added to the base scenario's value"
        out.append(f"| {a.name} | {', '.join(f'`{p}`' for p in a.paths)} | {how} |")
    return out + [""]


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def _method_table(table: Any, methods: list[str]) -> list[str]:
    out = ["## Per method", "",
           "| method | runs | success | ok | not back | saturated | lost | diverged | "
           "settling p50 / p90 (s) | recovery p50 / p90 (s) | deviation p50 / max (m) | "
           "ρ̂ error p50 |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in methods:
        rows = table[table["method"] == m]
        n = len(rows)
        count = rows["outcome"].value_counts()
        ok = int((rows["status"] == "ok").sum())
        out.append(
            f"| {m} | {n:,} | {100 * rows['success'].mean():.1f} % | {ok:,} | "
            f"{int(count.get('not back', 0)):,} | {int(count.get('saturated', 0)):,} | "
            f"{int(count.get('lost', 0)):,} | {int(count.get('diverged', 0)):,} | "
            f"{_q(rows, 'settling_s', 50)} / {_q(rows, 'settling_s', 90)} | "
            f"{_q(rows, 'recovery_s', 50)} / {_q(rows, 'recovery_s', 90)} | "
            f"{_q(rows, 'deviation_m', 50, 3)} / {_q(rows, 'deviation_m', 100, 3)} | "
            f"{_q(rows, 'rho_error', 50, 3)} |")
    out += ["", "success: the run ended `ok` and came back into the band (2 cm on x, y, z) for "
            "good after every event inside it (a run without events: it settled); `not back`: "
            "it ended `ok` without that. Percentiles count a time that never came as "
            "infinite (∞).", ""]
    return out


def _q(rows: Any, column: str, q: float, digits: int = 2) -> str:
    if column not in rows:
        return "–"
    v = rows[column].dropna().to_numpy(float)
    if not len(v):
        return "–"
    x = float(np.percentile(v, q, method="inverted_cdf"))
    return "∞" if math.isinf(x) else f"{x:.{digits}f}"


def _axis_column(table: Any, name: str) -> str | None:
    """The column an axis is plotted by: its own, or the norm of a vector axis."""
    for column in (name, f"{name}.norm"):
        if column in table:
            return column
    return None


def _numeric(values: Any) -> bool:
    return pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values)


def _success_figure(table: Any, methods: list[str], name: str, column: str,
                    random: bool) -> Figure:
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.add_subplot()
    values = table[column]
    numeric = _numeric(values)
    if numeric and random:
        lo, hi = float(values.min()), float(values.max())
        edges = np.linspace(lo, hi, BINS + 1) if hi > lo else np.array([lo, lo + 1.0])
        where = np.clip(np.searchsorted(edges, values.to_numpy(float), side="right") - 1, 0,
                        len(edges) - 2)
        centers = 0.5 * (edges[:-1] + edges[1:])
        keys = table.assign(_bin=centers[where])["_bin"]
    else:
        keys = values if numeric else values.astype(str)
    for i, m in enumerate(methods):
        mine = table["method"] == m
        rate = table[mine]["success"].groupby(keys[mine]).mean().sort_index()
        x = rate.index.to_numpy(float) if numeric else np.arange(len(rate))
        ax.plot(x, 100 * rate.to_numpy(float), "o-", color=LINE_COLORS[i % len(LINE_COLORS)],
                label=m)
        if not numeric:
            ax.set_xticks(x, [str(v) for v in rate.index])
    ax.set_xlabel(column + (" (binned)" if numeric and random else ""))
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"success rate against {name}")
    fig.tight_layout()
    return fig


def _distribution_figure(table: Any, methods: list[str]) -> Figure:
    fig = Figure(figsize=(10, 7))
    for k, (column, label) in enumerate(DISTRIBUTIONS):
        ax = fig.add_subplot(2, 2, k + 1)
        for i, m in enumerate(methods):
            if column not in table:
                continue
            v = table[table["method"] == m][column].dropna().to_numpy(float)
            if not len(v):
                continue
            finite = np.sort(v[np.isfinite(v)])
            y = np.arange(1, len(finite) + 1) / len(v)
            ax.step(finite, y, where="post", color=LINE_COLORS[i % len(LINE_COLORS)], label=m)
        ax.set_xlabel(label)
        ax.set_ylabel("share of runs ≤ x")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7)
    fig.suptitle("distributions per method (a curve ending below 1: runs that never came back)")
    fig.tight_layout()
    return fig


def _envelope_pair(campaign: Campaign, table: Any) -> tuple[str, str] | None:
    if campaign.envelope is not None:
        names = campaign.envelope
    else:
        names = tuple(a.name for a in campaign.axes
                      if _axis_column(table, a.name) is not None
                      and _numeric(table[_axis_column(table, a.name)]))[:2]
    if len(names) != 2:
        return None
    columns = tuple(_axis_column(table, n) for n in names)
    return None if None in columns else columns


def _envelope_figure(table: Any, methods: list[str], pair: tuple[str, str]) -> Figure:
    x, y = pair
    fig = Figure(figsize=(4.2 * len(methods), 4.2))
    rank = {o: i for i, o in enumerate(OUTCOMES)}
    for i, m in enumerate(methods):
        ax = fig.add_subplot(1, len(methods), i + 1)
        rows = table[table["method"] == m]
        worst = rows.assign(_rank=rows["outcome"].map(rank)).groupby([x, y])["_rank"].min()
        px = worst.index.get_level_values(0).to_numpy(float)
        py = worst.index.get_level_values(1).to_numpy(float)
        for outcome in OUTCOMES:
            hit = worst.to_numpy() == rank[outcome]
            if hit.any():
                ax.scatter(px[hit], py[hit], marker="s", s=40, color=OUTCOME_COLORS[outcome],
                           label=outcome)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(m, fontsize=9)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("outcome over the envelope (the worst where several cases share a point)")
    fig.tight_layout()
    return fig


def _worst_lines(campaign: Campaign, table: Any, methods: list[str], directory: Path
                 ) -> list[str]:
    worst_dir = directory / "worst"
    worst_dir.mkdir(exist_ok=True)
    cases = campaign.cases()
    out = ["## Worst cases", "",
           "Per method, by outcome (the worst first), then the largest deviation. Each replays "
           "alone with the command shown (the core's numbers equal the campaign's row; drop "
           "`--backend core` to fly it over ROS).", ""]
    rank = {o: i for i, o in enumerate(OUTCOMES)}
    for m in methods:
        rows = table[table["method"] == m]
        rows = rows.assign(_rank=rows["outcome"].map(rank),
                           _dev=-rows["deviation_m"].fillna(np.inf).astype(float))
        rows = rows.sort_values(["_rank", "_dev", "case"]).head(WORST)
        out += [f"### {m}", "", "| case | values | outcome | deviation (m) | recovery (s) | "
                "replay |", "|---|---|---|---|---|---|"]
        for _, r in rows.iterrows():
            case = cases[int(r["case"])]
            path = worst_dir / f"case-{case.index:06d}.yaml"
            path.write_text(f"# campaign {campaign.name}, case {case.index} ({m})\n"
                            + yaml.safe_dump(case.raw, sort_keys=False))
            values = ", ".join(f"{k}={_text(v)}" for k, v in case.values.items())
            command = (f"`aerial-ftc sim --scenario {path} --out {directory / 'replay'}/"
                       f"case-{case.index:06d} --backend core`")
            out.append(f"| {case.index} | {values} | {r['outcome']} | "
                       f"{_num(r.get('deviation_m'), 3)} | {_num(r.get('recovery_s'), 2)} | "
                       f"{command} |")
        out.append("")
    return out


def _num(v: Any, digits: int) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return "∞" if math.isinf(v) else f"{v:.{digits}f}"


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _save(fig: Figure, path: Path) -> Path:
    return save_png(fig, path, DPI)
