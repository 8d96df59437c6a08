"""Campaigns (docs/campaigns.md): the file's validation, the cases it expands to, a campaign on
Dask equal to simulate_batch run for run, resume after Ctrl-C, a scheduler and workers started
here, a lost worker, the table and the report."""

from __future__ import annotations

import copy
import functools
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from aerial_ftc.campaign.report import write_report
from aerial_ftc.campaign.run import plan, run_campaign
from aerial_ftc.campaign.spec import load_campaign, parse_campaign
from aerial_ftc.campaign.table import flatten
from aerial_ftc.core.config import ConfigError
from aerial_ftc.core.scenario import parse_scenario
from aerial_ftc.core.simulate import simulate, simulate_batch

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
CLI = [sys.executable, "-m", "aerial_ftc"]
# a short version of the paper's scenario: the fault at 0.5 s, no arm
SHORT = {"duration": 1.0, "faults[0].schedule[0][0]": 0.5, "faults[1].schedule[0][0]": 0.5,
         "faults[2].schedule[0][0]": 0.5, "arm": None}
MAGNITUDE = ["faults[0].schedule[0][1]", "faults[1].schedule[0][1]", "faults[2].schedule[0][1]"]


def small(**changes):
    """A small campaign: two methods, a grid of fault magnitudes and random starts."""
    raw = {"name": "small", "scenario": str(PAPER), "overrides": dict(SHORT),
           "methods": [{"controller": "anftsm", "observer": "adaptive"},
                       {"controller": "pid"}],
           "axes": {"magnitude": {"paths": MAGNITUDE, "values": [0.0, 0.3, 0.6]},
                    "profile": {"path": "faults[0].profile", "values": ["step"]},   # a string
                    "start": {"path": "initial_state.position", "relative": True,
                              "uniform": [[-0.5, -0.5, 0.0], [0.5, 0.5, 0.5]]}},
           "samples": 2, "sample_seed": 3}
    raw.update(changes)
    return raw


# --- the file ---------------------------------------------------------------------------------

def _bad(**changes):
    raw = small()
    for key, value in changes.items():
        if value is None:
            raw.pop(key)
        else:
            raw[key] = value
    return raw


def _axes(**axes):
    return {"magnitude": {"paths": MAGNITUDE, "values": [0.1]},
            "start": small()["axes"]["start"], **axes}


@pytest.mark.parametrize("raw, field, words", [
    (_bad(axes=None), "axes", "is required"),
    (_bad(unknown=1), "unknown", "unknown key"),
    (_bad(scenario="no_such_scenario.yaml"), "scenario", "does not exist"),
    (_bad(axes=_axes(x={"path": "foo.bar", "values": [1]})), "axes.x.path",
     "does not start with a scenario field"),
    (_bad(axes=_axes(x={"path": "plant..mass", "values": [1]})), "axes.x.path",
     "not a dotted path"),
    (_bad(axes=_axes(x={"path": "plant.mass", "values": [1.0], "uniform": [1, 2]})), "axes.x",
     "exactly one of"),
    (_bad(axes=_axes(x={"path": "plant.mass"})), "axes.x", "exactly one of"),
    (_bad(axes=_axes(x={"values": [1.0]})), "axes.x", "give path"),
    (_bad(axes=_axes(x={"path": "plant.mass", "uniform": [1.0]})), "axes.x.uniform",
     "[low, high]"),
    (_bad(axes=_axes(x={"path": "plant.mass", "uniform": [2.0, 1.0]})), "axes.x.uniform",
     "high must be >= low"),
    (_bad(axes=_axes(x={"path": "noise.bound", "normal": {"mean": 0.01, "std": -1}})),
     "axes.x.normal.std", ">= 0"),
    (_bad(axes=_axes(x={"path": "plant.mass", "normal": {"mean": 1.0}})), "axes.x.normal.std",
     "is required"),
    (_bad(axes=_axes(x={"path": "plant.mass", "values": []})), "axes.x.values",
     "at least one"),
    (_bad(axes=_axes(status={"path": "plant.mass", "values": [1.0]})), "axes.status",
     "column of the results"),
    (_bad(axes=_axes(seed={"path": "noise.bound", "values": [0.0]})), "axes.seed",
     "must set path seed"),
    (_bad(axes=_axes(x={"path": "faults[5].schedule[0][1]", "values": [0.1]})), "axes.x",
     "has 3 items"),
    (_bad(axes={"x": {"paths": MAGNITUDE, "values": [1.5]}}, samples=None), "axes.x",
     "faults[0].schedule[0][1]: must be <= 1"),
    (_bad(axes=_axes(x={"path": MAGNITUDE[1], "values": [0.2]})), "axes.x",
     "which axis 'magnitude' sets too"),
    (_bad(axes=_axes(x={"path": "plant.mass", "values": [-1.0]})), "axes.x",
     "plant.mass: must be > 0"),
    (_bad(axes=_axes(x={"path": "controller.type", "choice": ["anftsm", "lqr"]})),
     "axes.x.choice", "lqr is not valid in this scenario: controller.type: must be one of"),
    (_bad(axes=_axes(x={"path": "plant.mass", "uniform": [0.0, 2.0]})),
     "axes.x.uniform", "0 is not valid in this scenario: plant.mass"),
    (_bad(axes=_axes(x={"path": "arm.start", "relative": True, "choice": [1.0, 2.0]})),
     "axes.x.relative", "a choice cannot be relative"),
    (_bad(axes=_axes(x={"path": "nominal.mass", "relative": True, "values": [0.1]})),
     "axes.x.relative", "the base scenario has no nominal.mass"),
    (_bad(samples=None), "samples", "is required"),
    (_bad(axes={"magnitude": {"paths": MAGNITUDE, "values": [0.1]}}, samples=4), "samples",
     "no axis draws"),
    (_bad(methods=[{"controller": "lqr"}]), "methods[0].controller", "must be one of"),
    (_bad(methods=[{"controller": "pid"}, {"controller": "pid"}]), "methods[1]",
     "listed twice"),
    (_bad(methods=[]), "methods", "at least one"),
    (_bad(overrides={"plant.mass": "heavy"}), "scenario", "plant.mass: must be a number"),
    (_bad(overrides={"plantt.mass": 1.0}), "overrides.plantt.mass",
     "does not start with a scenario field"),
    (_bad(report={"envelope": ["magnitude", "nope"]}), "report.envelope", "must name two"),
])
def test_a_bad_campaign_file_names_the_field(raw, field, words):
    with pytest.raises(ConfigError) as exc:
        parse_campaign(raw)
    assert exc.value.field == field, str(exc.value)
    assert words in str(exc.value)


def test_the_cli_refuses_a_bad_campaign_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_bad(axes=_axes(x={"path": "plant.mass", "values": [-1.0]}))))
    p = subprocess.run([*CLI, "campaign", str(bad), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "axes.x: case" in p.stderr and "plant.mass: must be > 0" in p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


@functools.cache
def shipped(name):
    """A shipped campaign, read (and every case validated) once per test process."""
    return load_campaign(ROOT / "config" / "campaigns" / f"{name}.yaml")


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "config" / "campaigns")
                                        .glob("*.yaml")))
def test_every_shipped_campaign_is_valid(name):
    assert len(shipped(name)) >= 100


def test_the_shipped_fault_campaign_has_2000_runs_of_three_methods():
    campaign = shipped("fault_magnitude")
    assert len(campaign) >= 2000
    assert [(m.controller, m.observer) for m in campaign.methods] == [
        ("anftsm", "adaptive"), ("smc", "adaptive"), ("pid", "none")]
    magnitudes = {c.values["magnitude"] for c in campaign.cases()}
    assert min(magnitudes) == 0.0 and max(magnitudes) == 0.8


# --- the cases ----------------------------------------------------------------------------------

def test_the_grid_is_the_product_of_its_axes_first_axis_slowest():
    raw = small(axes={"magnitude": {"paths": MAGNITUDE, "values": [0.0, 0.3]},
                      "noise_bound": {"path": "noise.bound", "values": [0.0, 0.01, 0.02]}})
    raw.pop("samples")
    campaign = parse_campaign(raw)
    cases = campaign.cases()
    assert len(cases) == 2 * 2 * 3 == len(campaign)
    expected = list(itertools.product(["anftsm + adaptive", "pid"], [0.0, 0.3],
                                      [0.0, 0.01, 0.02]))
    for i, (case, (method, mag, bound)) in enumerate(zip(cases, expected)):
        assert case.index == i and case.point == i % 6
        assert case.method.controller == method.split(" ")[0]
        assert case.values == {"magnitude": mag, "noise_bound": bound}
        s = case.scenario()
        assert s.raw["faults"][1]["schedule"] == [[0.5, mag]]   # every path of the axis set
        assert s.raw["noise"]["bound"] == bound
        assert s.controller.type == case.method.controller


def test_the_draws_follow_the_documented_generator_of_seed_and_name():
    campaign = parse_campaign(small(samples=5, sample_seed=11))
    rng = np.random.default_rng([11, zlib.crc32(b"start")])
    draws = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 0.5], size=(5, 3))
    base = np.array([0.4, 0.0, 0.6])              # the paper's start; the axis is relative
    cases = campaign.cases()
    assert len(cases) == 2 * 3 * 5
    for case in cases:
        d = case.point % 5
        assert case.values["start"] == pytest.approx(draws[d].tolist(), abs=0)
        assert case.raw["initial_state"]["position"] == pytest.approx((base + draws[d]).tolist(),
                                                                      abs=0)
    # the same file gives the same cases; another seed others; an axis added leaves the draws
    again = parse_campaign(small(samples=5, sample_seed=11)).cases()
    assert [c.raw for c in again] == [c.raw for c in cases]
    other = parse_campaign(small(samples=5, sample_seed=12)).cases()
    assert other[0].values["start"] != cases[0].values["start"]
    more = small(samples=5, sample_seed=11)
    more["axes"] = {**more["axes"], "bound": {"path": "noise.bound", "uniform": [0.0, 0.03]}}
    assert [c.values["start"] for c in parse_campaign(more).cases()] == \
        [c.values["start"] for c in cases]


def test_normal_and_choice_draws():
    raw = small(axes={"mass": {"path": "plant.mass", "normal": {"mean": 1.121, "std": 0.05}},
                      "controller": {"path": "controller.type", "choice": ["anftsm", "smc"]}},
                samples=6, sample_seed=2, methods=[{"controller": "anftsm",
                                                    "observer": "adaptive"}])
    cases = parse_campaign(raw).cases()
    mass = np.random.default_rng([2, zlib.crc32(b"mass")]).normal(1.121, 0.05, size=6)
    pick = np.random.default_rng([2, zlib.crc32(b"controller")]).integers(2, size=6)
    assert [c.values["mass"] for c in cases] == mass.tolist()
    assert [c.scenario().controller.type for c in cases] == [["anftsm", "smc"][i] for i in pick]


def test_a_method_keeps_the_gains_of_a_base_of_its_type():
    base = yaml.safe_load(PAPER.read_text())
    base["controller"] = {"type": "anftsm", "attitude": {"lambda": [9.0, 9.0, 9.0]}}
    raw = small(scenario=base)
    cases = parse_campaign(raw).cases()
    assert cases[0].raw["controller"] == base["controller"]
    assert cases[-1].raw["controller"] == {"type": "pid"}


def test_tasks_share_a_code_path_and_split_evenly():
    raw = small(axes={**small()["axes"],
                      "tau": {"paths": ["plant.motor_tau", "nominal.motor_tau"],
                              "values": [0.0, 0.02]}})
    campaign = parse_campaign(raw)
    cases = campaign.cases()
    tasks = plan(cases, campaign.scenarios, workers=2)
    assert sorted(i for t in tasks for i in t) == list(range(len(cases)))
    for task in tasks:       # one batch each: the same controller, lag on or off
        keys = {(cases[i].method.controller, cases[i].values["tau"] > 0) for i in task}
        assert len(keys) == 1
    assert len(tasks) == 2 * 2              # 2 methods x lag on/off: enough for 2 workers
    assert all(len(t) == 6 for t in tasks)  # a batch this small is not split
    assert all(len(t) <= 2 for t in plan(cases, campaign.scenarios, workers=2, task_size=2))
    # one batch is split to keep every worker busy; a large one shared among the workers
    alone = parse_campaign(small(methods=[{"controller": "pid"}]))
    assert [len(t) for t in plan(alone.cases(), alone.scenarios, workers=2)] == [3, 3]
    many = parse_campaign(small(methods=[{"controller": "pid"}], samples=200))
    assert [len(t) for t in plan(many.cases(), many.scenarios, workers=2)] == [300, 300]
    assert [len(t) for t in plan(many.cases(), many.scenarios, workers=3)] == [200, 200, 200]


# --- running it ---------------------------------------------------------------------------------

def _expected_rows(campaign):
    """The campaign's runs by simulate_batch, one batch per method: its rows by case."""
    cases = campaign.cases()
    rows = {}
    for m in campaign.methods:
        mine = [c for c in cases if c.method == m]
        metrics = simulate_batch([c.scenario() for c in mine], workers=1, vectorize=True)
        rows.update({c.index: flatten(x) for c, x in zip(mine, metrics)})
    return rows


def _same(row, expected):
    for key, value in expected.items():
        got = row[key]
        if value is None:                 # pandas reads an empty cell as NaN
            assert got is None or (isinstance(got, float) and math.isnan(got)), key
        elif isinstance(value, float) and not math.isinf(value):
            assert got == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert got == value, key


def test_a_campaign_on_a_local_cluster_equals_simulate_batch_run_for_run(tmp_path):
    import pandas as pd
    campaign = parse_campaign(small(samples=3))
    out = tmp_path / "out"
    # tasks of at most 5 runs: batches other than simulate_batch's, on two worker processes: of 5
    # runs, vectorized, beginning with runs without a fault event and ending with runs that have
    # one; of 4, flown one at a time (core.simulate.VECTORIZE_MIN_RUNS)
    outcome = run_campaign(campaign, out, workers=2, task_size=5, stream=open(os.devnull, "w"))
    assert outcome.complete and not outcome.failed and not outcome.interrupted
    table = pd.read_parquet(out / "results.parquet")
    assert table["case"].tolist() == list(range(len(campaign)))
    expected = _expected_rows(campaign)
    for _, row in table.iterrows():
        _same(row, expected[row["case"]])
    # the case columns: its point, method and axis values
    cases = campaign.cases()
    assert table["point"].tolist() == [c.point for c in cases]
    assert table["method"].tolist() == [c.method.label for c in cases]
    assert table["start[2]"].tolist() == [c.values["start"][2] for c in cases]
    # no metric is missing where it applies: only the observer's are empty, and only for PID
    done = table[table["status"] == "ok"]
    for column in done.columns:
        empty = done[column].isna()
        if column == "diverged_at_s":                   # empty: the run did not stop
            assert empty.all()
        elif column.startswith("fault_estimation.") and "[" in column:   # per step of rho
            assert (empty == ((done["observer"] == "none") | (done["magnitude"] == 0.0))).all()
        elif column.startswith("fault_estimation.") or column == "rho_error":
            assert (empty == (done["observer"] == "none")).all(), column
        elif column in ("deviation_m",) or column.startswith(("max_deviation_m", "events[")):
            # a fault of 0 is no event: no window to measure
            assert (empty == (done["magnitude"] == 0.0)).all(), column
        elif column.startswith("fault_recovery_time_s") or column == "recovery_s":
            assert (empty == (done["magnitude"] == 0.0)).all(), column
        else:
            assert not empty.any(), column
    # the report: a summary naming every method, the figures, and worst cases that replay
    summary = write_report(out).read_text()
    for m in campaign.methods:
        assert m.label in summary
    for name in ("distributions.png", "envelope.png", "success_magnitude.png",
                 "success_start.png", "success_profile.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
    worst = sorted((out / "worst").glob("case-*.yaml"))
    assert len(worst) == 2 * 5
    case = int(worst[0].stem.split("-")[1])
    assert f"--scenario {worst[0]}" in summary
    replay = simulate(parse_scenario(yaml.safe_load(worst[0].read_text())))
    _same(table.set_index("case").loc[case].to_dict(), flatten(replay.metrics))
    assert len(pd.read_parquet(out / "results.parquet")) == len(campaign)


def _write(tmp_path, raw):
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _wait_for(condition, what, timeout=240.0):
    """Poll ``condition`` (a guard against a hang, not a speed check)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_a_campaign_interrupted_by_ctrl_c_resumes_to_the_same_table(tmp_path):
    import pandas as pd
    raw = small()
    path = _write(tmp_path, raw)
    straight = tmp_path / "straight"
    run_campaign(parse_campaign(raw), straight, workers=2, task_size=2,
                 stream=open(os.devnull, "w"))
    out = tmp_path / "out"
    # SIGINT at its default, as a terminal starts a command (a pytest-xdist worker ignores it,
    # and a child that inherits the ignoring never sees a Ctrl-C)
    p = subprocess.Popen([*CLI, "campaign", str(path), "--out", str(out), "--task-size", "2",
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(lambda: any((out / "parts").glob("task-*.parquet")) or p.poll() is not None,
                  "the first finished task")
        os.killpg(p.pid, signal.SIGINT)          # as a terminal's Ctrl-C: the whole group
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert f"--out {out} --resume" in stderr
    parts = len(list((out / "parts").glob("task-*.parquet")))
    assert 1 <= parts < 6, "the interrupt came after every task had finished"
    assert len(pd.read_parquet(out / "results.parquet")) == 2 * parts   # what finished is kept
    # without --resume the directory is refused; with it, only the rest runs
    with pytest.raises(ConfigError, match="continue it with --resume"):
        run_campaign(parse_campaign(raw), out)
    resumed = subprocess.run([*CLI, "campaign", str(path), "--out", str(out), "--resume",
                              "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{2 * parts} done before" in resumed.stderr
    assert f"{12 - 2 * parts} run in" in resumed.stdout
    # its progress, not on a terminal: a log line per task it ran, the last one full
    lines = [line for line in resumed.stderr.splitlines() if " cases (" in line]
    assert len(lines) == 6 - parts                       # 12 cases in tasks of 2
    assert lines[-1].startswith("[" + "#" * 30 + "] 12/12 cases (100.0 %)")
    assert all("cases/s, ETA" in line and "\r" not in line for line in lines)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"),
                                  pd.read_parquet(straight / "results.parquet"))
    # a resumed campaign whose file changed is refused
    with pytest.raises(ConfigError, match="another definition"):
        run_campaign(parse_campaign(small(samples=3)), out, resume=True)


@pytest.fixture
def dask_cluster(tmp_path):
    """A Dask scheduler and two single-threaded worker processes started here, on localhost."""
    file = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    dask = str(Path(sys.executable).with_name("dask"))
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                              start_new_session=True)]
    try:
        _wait_for(lambda: file.exists() and file.stat().st_size > 0, "the scheduler")
        address = json.loads(file.read_text())["address"]
        for i in range(2):
            procs.append(subprocess.Popen(
                [dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                 "--no-dashboard", "--name", f"w{i}"], stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, env=env, start_new_session=True))
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def test_a_campaign_on_a_scheduler_and_workers_started_here_survives_a_lost_worker(
        tmp_path, dask_cluster):
    import pandas as pd
    address, workers = dask_cluster
    raw = small()
    path = _write(tmp_path, raw)
    out = tmp_path / "out"
    p = subprocess.Popen([*CLI, "campaign", str(path), "--out", str(out), "--scheduler", address,
                          "--task-size", "2", "--no-report"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_for(lambda: any((out / "parts").glob("task-*.parquet")) or p.poll() is not None,
                  "the first finished task")
        os.killpg(workers[0].pid, signal.SIGKILL)       # a worker lost, its task with it
        stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, stderr
    assert address in stderr
    table = pd.read_parquet(out / "results.parquet")
    assert table["case"].tolist() == list(range(12))
    expected = _expected_rows(parse_campaign(raw))
    for _, row in table.iterrows():
        _same(row, expected[row["case"]])


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path):
    path = _write(tmp_path, small())
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"}
    p = subprocess.run([*CLI, "campaign", str(path), "--out", str(tmp_path / "out"),
                        "--scheduler", "tcp://127.0.0.1:9"], capture_output=True, text=True,
                       timeout=120, env=env)
    assert p.returncode == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in p.stderr
    assert "dask scheduler" in p.stderr and "Traceback" not in p.stderr


def test_the_report_of_a_directory_without_a_campaign_is_a_clear_error(tmp_path):
    p = subprocess.run([*CLI, "campaign", "report", str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "holds no campaign" in p.stderr


def test_flatten_writes_never_as_inf_and_keeps_nothing_of_the_batch():
    m = {"status": "ok", "wall_time_s": 1.0, "batch_size": 10, "duration_s": 10.0,
         "events": [{"t": 5.0, "label": "roll"}],
         "settling_time_s": {"x": 1.0, "y": None, "z": 0.5},
         "fault_recovery_time_s": {"x": [0.2], "y": [None], "z": [0.0]},
         "max_deviation_m": [0.1], "fault_estimation": None}
    row = flatten(copy.deepcopy(m))
    assert "wall_time_s" not in row and "batch_size" not in row
    assert row["settling_time_s.y"] == math.inf and row["fault_recovery_time_s.y[0]"] == math.inf
    assert row["events[0].t"] == 5.0 and row["max_deviation_m[0]"] == 0.1
    assert row["success"] is False and row["recovery_s"] == math.inf
    m["fault_recovery_time_s"]["y"] = [0.3]
    assert flatten(m)["success"] is True          # not settled before the fault, but back after


def test_a_part_keeps_the_columns_its_first_row_lacks(tmp_path):
    import pandas as pd

    from aerial_ftc.campaign.table import write_part
    write_part([{"case": 0, "a": 1.0}, {"case": 1, "a": 2.0, "b[0]": 3.0}], tmp_path / "p.parquet")
    table = pd.read_parquet(tmp_path / "p.parquet")
    assert list(table.columns) == ["case", "a", "b[0]"]
    assert table["b[0]"].isna().tolist() == [True, False] and table["b[0]"][1] == 3.0


def test_a_task_that_fails_on_its_worker_is_reported_and_the_others_kept(tmp_path, monkeypatch):
    import pandas as pd
    # the worker processes are spawned with this sys.path, so they import the plant too
    monkeypatch.syspath_prepend(str(ROOT / "test" / "tools"))
    raw = small(methods=[{"controller": "pid"}], samples=None,
                overrides={**SHORT, "plant.model": "failing_plant:FailingPlant"},
                axes={"mass": {"paths": ["plant.mass", "nominal.mass"],
                               "values": [1.121, 2.5]}})
    raw.pop("samples")
    out = tmp_path / "out"
    outcome = run_campaign(parse_campaign(raw), out, workers=2, task_size=1,
                           stream=open(os.devnull, "w"))
    assert not outcome.interrupted and outcome.done == 1 and outcome.total == 2
    assert len(outcome.failed) == 1
    assert "task" in outcome.failed[0] and "RuntimeError: this plant fails above 2 kg" in \
        outcome.failed[0]
    table = pd.read_parquet(out / "results.parquet")
    assert table["mass"].tolist() == [1.121] and table["status"].tolist() == ["ok"]
