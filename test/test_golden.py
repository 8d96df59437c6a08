"""Every shipped scenario, with every method and on every core path, gives exactly the numbers
recorded in test/data/golden.json (bench/golden.py): a refactor changes no result."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _golden_module():
    spec = importlib.util.spec_from_file_location("golden", ROOT / "bench" / "golden.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
# the one test whose work is minutes of simulation: about 100 s on an idle 2-core machine and
# past the suite's 300 s guard (pytest.ini) where other work had both cores three times over
@pytest.mark.timeout(1200)
def test_every_shipped_scenario_is_bit_identical_to_the_recorded_numbers():
    golden = _golden_module()
    recorded = json.loads(golden.GOLDEN.read_text())
    assert len(recorded) >= 25
    diff = golden.differences(recorded, golden.measure())
    assert not diff, "\n".join(diff[:40])


def test_the_comparison_sees_a_changed_bit():
    golden = _golden_module()
    a = {"case": {"metrics": {"rmse": {"x": 0.1}}, "series": {"state": "ab"}}}
    b = json.loads(json.dumps(a))
    assert golden.differences(a, b) == []
    b["case"]["metrics"]["rmse"]["x"] = 0.1 + 2 ** -56
    assert golden.differences(a, b) == ["case: .metrics.rmse.x: 0.1 -> 0.10000000000000002"]
