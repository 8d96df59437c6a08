"""Bad files and commands are refused with one line that names the file, the line or the field:
YAML the scenario loader cannot trust, values outside the physical bounds, an --out that cannot
be written, and ros2 run's sim never overwrites a run (issue 10, section 6)."""

import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from aerial_ftc import cli
from aerial_ftc.cli import main, ros_sim
from aerial_ftc.core.config import ConfigError, parse_yaml
from aerial_ftc.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER = ROOT / "config" / "scenarios" / "paper_controller.yaml"
GOOD = "duration: 1.0\nreference: {position: [0, 0, 1]}\n"
#: a quick core run of the shipped scenario
QUICK = ["--backend", "core", "--scenario", str(CONTROLLER), "--duration", "0.01",
         "--no-figures"]


def _file(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _limit_memory():
    # the old loader grew without end on the bomb: a bounded child fails fast instead
    resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))


def test_alias_bomb_is_refused_without_expanding(tmp_path):
    # the "billion laughs": 9 levels of 9 aliases, 9^9 strings once expanded, all in the name
    levels = ['  - &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    levels += [f"  - &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    bomb = _file(tmp_path, "name:\n" + "\n".join(levels) + "\n" + GOOD)
    out = subprocess.run([sys.executable, "-m", "aerial_ftc", "check", str(bomb)],
                         capture_output=True, text=True, timeout=120, cwd=ROOT,
                         preexec_fn=_limit_memory,
                         env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert out.returncode == 2, out.stderr
    assert f"{bomb}, line 2: YAML anchors and aliases are not accepted (&a0)" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("text, message", [
    ("name: &n hover\ndescription: *n\n" + GOOD, r"s\.yaml, line 1: .*anchors and aliases"),
    ("base: {dt: 0.001}\n<<: {dt: 0.002}\n" + GOOD, r"s\.yaml, line 2: YAML merge keys"),
])
def test_any_anchor_alias_or_merge_key_is_refused(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_scenario(_file(tmp_path, text))


@pytest.mark.parametrize("text, message", [
    ("dt: 0.001\n" + GOOD + "dt: 0.002\n",
     r"s\.yaml, line 4: duplicate key 'dt' \(first at line 1\)"),
    (GOOD + "plant:\n  mass: 1.0\n  lift_max: 7.0\n  mass: 2.0\n",
     r"s\.yaml, line 6: duplicate key 'mass' \(first at line 4\)"),
    ("duration: 1.0\nreference: {position: [0, 0, 1], position: [0, 0, 2]}\n",
     r"s\.yaml, line 2: duplicate key 'position' \(first at line 2\)"),
])
def test_duplicate_key_is_refused_with_its_line(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_scenario(_file(tmp_path, text))


def test_exponent_without_dot_is_a_number(tmp_path):
    s = load_scenario(_file(tmp_path, "duration: 1e1\ndt: 1e-3\nplant: {mass: 1.121e0, "
                            "lift_max: 7E0}\nreference: {position: [1e0, 0, 5e-1]}\n"))
    assert (s.duration, s.dt, s.plant.mass, s.plant.lift_max) == (10.0, 0.001, 1.121, 7.0)
    assert s.reference.positions.tolist() == [[1.0, 0.0, 0.5]]
    # the YAML 1.1 forms and strings that merely look alike keep their meaning
    assert parse_yaml("[1.0e+3, 1_000, 0x10, e5, 1e, 1.5]", "t") == [1000.0, 1000, 16, "e5",
                                                                    "1e", 1.5]


def test_check_reports_each_bad_file_and_goes_on(tmp_path, capsys):
    utf16 = tmp_path / "utf16.yaml"
    utf16.write_bytes(GOOD.encode("utf-16"))
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes([0x89, 0x50, 0x4E, 0x47, 0xFF, 0x00, 0x10]))
    folder = tmp_path / "folder"
    folder.mkdir()
    good = _file(tmp_path, GOOD, "good.yaml")
    dup = _file(tmp_path, GOOD + "duration: 2.0\n", "dup.yaml")
    assert main(["check", str(utf16), str(binary), str(folder), str(dup), str(good)]) == 2
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert len(err) == 4 and "Traceback" not in captured.err
    assert err[0] == (f"{utf16}: {utf16} is not UTF-8 text: byte 0 is b'\\xff' (it looks like "
                      "UTF-16); save it as UTF-8")
    assert err[1].startswith(f"{binary}: {binary} is not UTF-8 text: byte 0 is b'\\x89'")
    assert err[2] == f"{folder}: scenario file {folder} is a directory, not a file"
    assert err[3] == f"{dup}: {dup}, line 3: duplicate key 'duration' (first at line 1)"
    assert captured.out.startswith(f"{good}: ok")
    assert main(["check", str(good)]) == 0


def test_deep_nesting_is_an_error_not_a_traceback(tmp_path):
    with pytest.raises(ConfigError, match="nests its lists or mappings too deeply"):
        load_scenario(_file(tmp_path, "duration: " + "[" * 5000 + "]" * 5000 + "\n"))


@pytest.mark.parametrize("extra, message", [
    ("duration: 1.0e+300\n", r"duration: 1e\+300 s at dt = 0\.001 s is 1e\+303 steps, more than "
     r"the 1e\+07 a run may have: a run keeps about 89 numbers per step \(712 bytes\), "
     r"7\.12e\+296 GB for this one"),
    ("duration: 20000.0\n", r"2e\+07 steps.*14\.2 GB for this one"),
    ("dt: 1.0e-9\n", r"dt: must be in \[1e-06, 0\.1\] \(s\), the physical range"),
    ("plant: {mass: 1.0e-300}\n", r"plant\.mass: must be in \[0\.001, 1000\] \(kg\), the "
     r"physical range \(docs/scenarios\.md, Bounds\), got 1e-300"),
    ("plant: {mass: 5000.0}\n", r"plant\.mass: must be in \[0\.001, 1000\] \(kg\)"),
    ("plant: {arm_length: 100.0}\n", r"plant\.arm_length: must be in \[0\.001, 10\] \(m\)"),
    ("plant: {inertia: [0.01, 1.0e-300, 0.01]}\n",
     r"plant\.inertia\[1\]: must be in \[1e-07, 1000\] \(kg m\^2\)"),
    ("plant: {gravity: 1000.0}\n", r"plant\.gravity: must be in \[0, 100\] \(m/s\^2\)"),
    ("plant: {lift_max: 1.0e+6}\n", r"plant\.lift_max: must be in \[0\.001, 10000\] \(N\)"),
    ("plant: {yaw_coefficient: 1.0e-300}\n", r"plant\.yaw_coefficient: must be in \[0\.0001, 1\]"),
    ("plant: {drag: [0, 0, 1.0e+300]}\n", r"plant\.drag\[2\]: must be in \[0, 1000\] \(N s/m\)"),
    ("nominal: {mass: 1.0e-300}\n", r"nominal\.mass: must be in \[0\.001, 1000\] \(kg\)"),
])
def test_values_outside_the_physical_bounds_are_refused(tmp_path, extra, message):
    text = GOOD.replace("duration: 1.0\n", "") if extra.startswith("duration") else GOOD
    path = _file(tmp_path, text + extra)
    with pytest.raises(ConfigError, match=message):
        load_scenario(path)


def test_sim_refuses_an_impossible_run_before_anything_runs(tmp_path, capsys):
    path = _file(tmp_path, "duration: 1.0e+300\nreference: {position: [0, 0, 1]}\n")
    out = tmp_path / "out"
    assert main(["sim", "--backend", "core", "--scenario", str(path), "--out", str(out)]) == 2
    assert "1e+303 steps" in capsys.readouterr().err and not out.exists()
    assert main(["sim", *QUICK[:-3], "--duration", "1e300", "--out", str(out)]) == 2
    assert "1e+303 steps" in capsys.readouterr().err and not out.exists()


def test_shipped_scenarios_are_inside_the_bounds(capsys):
    files = sorted((ROOT / "config" / "scenarios").glob("*.yaml"))
    assert main(["check", *map(str, files)]) == 0
    assert capsys.readouterr().out.count(": ok (") == len(files)


@pytest.mark.parametrize("out, message", [
    ("a_file", "--out {tmp}/a_file is a file"),
    ("a_file/run", "--out {tmp}/a_file/run: {tmp}/a_file is a file"),
])
def test_out_that_is_a_file_is_one_line(tmp_path, capsys, out, message):
    (tmp_path / "a_file").write_text("keep")
    assert main(["sim", *QUICK, "--out", str(tmp_path / out)]) == 2
    assert capsys.readouterr().err == f"aerial-ftc: error: {message.format(tmp=tmp_path)}\n"
    assert (tmp_path / "a_file").read_text() == "keep"


def test_out_that_is_not_writable_is_one_line(tmp_path, capsys, monkeypatch):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    real = os.access
    # root may write anywhere: the check is the one a user who may not sees
    monkeypatch.setattr(cli.os, "access",
                        lambda p, mode: real(p, mode) and Path(p) != locked)
    try:
        assert main(["sim", *QUICK, "--out", str(locked / "run")]) == 2
        assert capsys.readouterr().err == (f"aerial-ftc: error: --out {locked}/run is not "
                                           f"writable (this user cannot create it in {locked})\n")
        assert main(["sim", *QUICK, "--out", str(locked)]) == 2
        assert capsys.readouterr().err.endswith(f"--out {locked} is not writable\n")
        assert not (locked / "run").exists() and not (locked / "metrics.json").exists()
    finally:
        locked.chmod(0o700)


def test_ros_sim_writes_a_fresh_directory_per_run_and_never_overwrites(tmp_path, capsys,
                                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert ros_sim(QUICK) == 0
    assert ros_sim([*QUICK, "--ros-args", "-p", "x:=1"]) == 0
    runs = sorted((tmp_path / "runs" / "ros_sim").iterdir())
    assert len(runs) == 2 and all(re.fullmatch(r"\d{8}_\d{6}(_\d+)?", r.name) for r in runs)
    assert all((r / "metrics.json").is_file() for r in runs)
    err = capsys.readouterr().err
    assert all(f"writing to {Path('runs', 'ros_sim', r.name)}" in err for r in runs)
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "metrics.json").write_text('{"keep": true}')
    assert ros_sim([*QUICK, "--out", str(kept)]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert (kept / "metrics.json").read_text() == '{"keep": true}'
    assert ros_sim([*QUICK, f"--out={kept}", "--force"]) == 0
    assert (kept / "metrics.json").read_text() != '{"keep": true}'


def test_messages_name_files_of_this_repository():
    for path in ("aerial_ftc/report.py", "docs/recording.md", "docs/scenarios.md"):
        assert "DESIGN" not in (ROOT / path).read_text(), path
    assert "\n## Topics\n" in (ROOT / "docs" / "ros.md").read_text()
