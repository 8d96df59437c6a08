"""`compare`: every method on the same scenario, one table, the overlays."""

import json
from pathlib import Path

import pytest

from aerial_ftc.compare import METHODS, compare, fmt, slug, worst
from aerial_ftc.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def _drawn_runs(monkeypatch) -> list:
    """Each method's own figures, as compare asks for them: (run, directory) per call. Drawing
    them is write_run_figures's work, which test_figures.py checks; here it is not repeated
    (four runs' figures were two thirds of this module's time)."""
    drawn = []
    monkeypatch.setattr("aerial_ftc.figures.write_run_figures",
                        lambda run, out: drawn.append((run, Path(out))) or [])
    return drawn


@pytest.mark.slow
def test_compare_writes_the_table_and_the_overlays(tmp_path, monkeypatch):
    # the fault at 7 s; the estimation's columns come from the healthy 5 s as well
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=5.0)
    drawn = _drawn_runs(monkeypatch)
    table = compare(s, tmp_path, seeds=(1, 2), workers=2)
    assert set(table["methods"]) == set(METHODS)
    for label, summary in table["methods"].items():
        assert summary["status"] == ["ok"] and len(summary["per_seed"]) == 2
        assert summary["settling_position_s"] <= 3.0, label
        assert (summary["estimation"] is None) == (label == "cascaded PID")
    assert json.loads((tmp_path / "compare.json").read_text())["seeds"] == [1, 2]
    md = (tmp_path / "compare.md").read_text()
    assert all(label in md for label in METHODS)
    names = {p.name for p in (tmp_path / "figures").glob("*.png")}
    assert {f"compare_{c}.png" for c in ("x", "y", "z", "roll", "pitch", "yaw")} <= names
    assert {"compare_rho_roll.png", "compare_rho_yaw.png"} <= names
    # each method's metrics and figures, of its first seed, in a directory of its own
    assert sorted(out.parent.name for _, out in drawn) == sorted(slug(m) for m in METHODS)
    for run, out in drawn:
        assert run.scenario.seed == 1 and out.name == "figures"
        assert json.loads((out.parent / "metrics.json").read_text())["status"] == "ok"


def test_worst_and_fmt():
    assert worst([0.5, 1.5]) == 1.5 and worst([0.5, None]) is None and worst([]) is None
    assert fmt(None) == "never" and fmt(0.0123, 100) == "1.23" and fmt(None, none="n/a") == "n/a"


@pytest.mark.slow
def test_compare_over_ros_records_a_bag_per_run_and_equals_the_core(tmp_path, domain_id,
                                                                     monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=2.5)
    drawn = _drawn_runs(monkeypatch)
    methods = {k: METHODS[k] for k in ("ANFTSM-FTC + adaptive observer (proposed)", "cascaded PID")}
    ros = compare(s, tmp_path / "ros", seeds=(1,), methods=methods, backend="ros")
    core = compare(s, tmp_path / "core", seeds=(1,), methods=methods, figures=False)
    assert ros["backend"] == "ros" and core["backend"] == "core"
    bags = sorted(p.name for p in (tmp_path / "ros" / "bags").iterdir())
    assert bags == ["anftsm_ftc_adaptive_observer_proposed_seed1", "cascaded_pid_seed1"]
    assert all((tmp_path / "ros" / "bags" / b / "metadata.yaml").exists() for b in bags)
    for label in methods:
        r, c = ros["methods"][label], core["methods"][label]
        assert r["settling_position_s"] == c["settling_position_s"] and r["status"] == ["ok"]
        assert r["input_variation_per_s"] is None          # the ROS topics carry lifts, not u
    assert "n/a (not on the ROS topics)" in (tmp_path / "ros" / "compare.md").read_text()
    assert (tmp_path / "ros" / "figures" / "compare_x.png").exists()
    assert [out.parent.parent.name for _, out in drawn] == ["ros", "ros"]  # core: figures=False
