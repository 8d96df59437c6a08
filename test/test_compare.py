"""`compare`: every method on the same scenario, one table, the overlays."""

import json
from pathlib import Path

from aerial_ftc.compare import METHODS, compare, fmt, worst
from aerial_ftc.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def test_compare_writes_the_table_and_the_overlays(tmp_path):
    s = load_scenario(ROOT / "config" / "scenarios" / "paper_controller.yaml", duration=8.0)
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


def test_worst_and_fmt():
    assert worst([0.5, 1.5]) == 1.5 and worst([0.5, None]) is None and worst([]) is None
    assert fmt(None) == "never" and fmt(0.0123, 100) == "1.23" and fmt(None, none="n/a") == "n/a"
