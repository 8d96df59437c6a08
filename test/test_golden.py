"""Every shipped scenario, with every method and on every core path, gives exactly the numbers
recorded in test/data/golden.json (bench/golden.py): a refactor changes no result. Bit for bit
where numpy's math is the recording machine's; to a relative 1e-7 where the CPU gives numpy's
transcendental functions other last bits (bench/golden.py, math_fingerprint)."""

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
def test_every_shipped_scenario_gives_the_recorded_numbers():
    golden = _golden_module()
    recorded = json.loads(golden.GOLDEN.read_text())
    assert len(recorded["cases"]) >= 25
    diff = golden.differences(recorded, golden.measure())
    assert not diff, "\n".join(diff[:40])


def _recorded(value=0.1, series="ab", summary=(1.5, 0.25), math="m1"):
    return {"math": math, "cases": {"case": {"metrics": {"rmse": {"x": value}, "status": "ok"},
                                             "series": {"state": series},
                                             "summary": {"state": list(summary)}}}}


def test_the_comparison_sees_a_changed_bit():
    golden = _golden_module()
    a = _recorded()
    assert golden.differences(a, _recorded()) == []
    b = _recorded(0.1 + 2 ** -56)
    assert golden.differences(a, b) == ["case: .metrics.rmse.x: 0.1 -> 0.10000000000000002"]
    assert golden.differences(a, _recorded(series="ac")) == ["case: .series.state: 'ab' -> 'ac'"]


def test_where_the_machine_math_differs_floats_compare_to_a_tolerance_the_rest_exactly():
    """Another CPU's numpy math (its last bits) moves the numbers by ~1e-9 of themselves and
    every series hash: compared to REL_TOL, the series by their summaries, strings exactly."""
    golden = _golden_module()
    a = _recorded()
    last_bits = _recorded(0.1 * (1 + 1e-10), series="zz", summary=(1.5 * (1 + 1e-10), 0.25),
                          math="m2")
    assert not golden.exact(a, last_bits)
    assert golden.differences(a, last_bits) == []
    changed = _recorded(0.1 * (1 + 1e-5), math="m2")
    assert golden.differences(a, changed) == [f"case: .metrics.rmse.x: 0.1 -> {0.1 * (1 + 1e-5)!r}"]
    moved = _recorded(summary=(1.5, 0.26), math="m2")
    assert golden.differences(a, moved) == ["case: .summary.state[1]: 0.25 -> 0.26"]
    status = _recorded(math="m2")
    status["cases"]["case"]["metrics"]["status"] = "lost"
    assert golden.differences(a, status) == ["case: .metrics.status: 'ok' -> 'lost'"]
    nan = _recorded(float("nan"))
    assert golden.differences(nan, {**nan, "math": "m2"}) == []

