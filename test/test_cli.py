"""The command line: sim writes metrics and figures, refuses to overwrite, names bad fields."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from aerial_ftc.cli import main

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"


def test_sim_writes_metrics_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["sim", "--scenario", str(CONTROLLER), "--backend", "core", "--controller", "pid",
                 "--duration", "8", "--out", str(out), "--save-series"])
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["steps"] == 8000 and m["controller"] == "pid"
    assert all(m["settling_time_s"][c] < 3.0 for c in "xyz")
    assert m["config"]["plant"]["mass"] == 1.121
    pngs = {p.name for p in (out / "figures").glob("*.png")}
    assert {"position.png", "attitude.png", "lifts.png", "faults.png", "summary.png"} <= pngs
    for p in (out / "figures").glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import numpy as np
    series = np.load(out / "series.npz")
    assert series["state"].shape == (8000, 12) and series["t"][-1] == pytest.approx(7.999)
    assert "settling (s)" in capsys.readouterr().out


def test_sim_refuses_to_overwrite_without_force(tmp_path, capsys, monkeypatch, domain_id):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))     # the default backend is ROS
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text('{"keep": true}')
    code = main(["sim", "--scenario", str(CONTROLLER), "--duration", "0.1", "--out", str(out)])
    assert code == 2
    assert "pass --force" in capsys.readouterr().err
    assert json.loads((out / "metrics.json").read_text()) == {"keep": True}
    assert main(["sim", "--scenario", str(CONTROLLER), "--duration", "0.1", "--out", str(out),
                 "--force", "--no-figures"]) == 0
    assert json.loads((out / "metrics.json").read_text())["steps"] == 100


def test_bad_scenario_is_named_and_nothing_runs(tmp_path, capsys):
    raw = yaml.safe_load(CONTROLLER.read_text())
    raw["faults"][0]["schedule"] = [[7.0, 1.2]]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    code = main(["sim", "--scenario", str(bad), "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err
    assert "faults[0].schedule[0][1]: must be <= 1" in err
    assert not (tmp_path / "out").exists()
    assert main(["check", str(bad), str(CONTROLLER)]) == 2      # bad input


def test_diverged_run_still_writes_metrics(tmp_path):
    raw = yaml.safe_load(CONTROLLER.read_text())
    raw["duration"] = 5.0
    raw["faults"] = [{"channel": "rotor_2", "profile": "stuck", "start": 2.0, "lift": 0.0}]
    path = tmp_path / "dead_rotor.yaml"
    path.write_text(yaml.safe_dump(raw))
    code = main(["sim", "--scenario", str(path), "--out", str(tmp_path / "o"), "--no-figures"])
    assert code == 1
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["status"] == "diverged" and m["diverged_at_s"] > 2.0


@pytest.mark.slow
def test_bench_prints_its_numbers(tmp_path):
    # its single runs fly the scenario's duration: 3 s of the paper's here, not its 30 s
    short = tmp_path / "short.yaml"
    short.write_text(yaml.safe_dump({**yaml.safe_load(CONTROLLER.read_text()), "duration": 3.0}))
    out = subprocess.run([sys.executable, "-m", "aerial_ftc", "bench", "--scenario", str(short),
                          "--runs", "4", "--duration", "0.2", "--json", str(tmp_path / "b.json")],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert ("steps/s" in out.stdout and "scenario-steps/s" in out.stdout
            and "peak memory" in out.stdout)
    numbers = json.loads((tmp_path / "b.json").read_text())
    assert len(numbers["single"]) == 2 and len(numbers["batch"]) == 2
    for case in numbers["single"].values():
        assert case["steps"] == 3000 and case["steps_per_s"] > 0 and case["status"] == "ok"
    for case in numbers["batch"].values():
        assert case["runs"] == 4 and case["steps_per_run"] == 200 and case["diverged"] == 0
