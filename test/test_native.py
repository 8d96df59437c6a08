"""The core's hot modules compiled by Cython (aerial_ftc/core/native.py): the same bits as their
source, loaded only while they are the build of the source as it is, and a build that cannot be
made says why while the core runs from source."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from aerial_ftc.core import native

ROOT = Path(__file__).resolve().parents[1]

#: a digest of every series and metric of cases that run through every compiled module: the
#: paper's method with rotor faults (ramp, stuck, intermittent), gusts, noise and a waypoint
#: path; the PID and SMC-FTC with the baseline observer; the realistic plant (motor lag, drag,
#: a measurement delay, the high band's check, the healthy start) through its fault; the
#: decoupled plant; a vectorized batch (the array backend)
CASES = r'''
import hashlib, json, sys
import numpy as np
from aerial_ftc.core import native
from aerial_ftc.core.scenario import load_scenario
from aerial_ftc.core.simulate import _run, simulate
from aerial_ftc.paths import config_dir

scenarios = config_dir() / "scenarios"
paper = load_scenario(scenarios / "paper_controller.yaml")
extra = dict(
    faults=[{"channel": "rotor_1", "profile": "ramp", "start": 0.5, "stop": 1.0, "to": 0.3},
            {"channel": "rotor_3", "profile": "stuck", "start": 2.0, "lift": 2.5},
            {"channel": "pitch", "profile": "intermittent", "start": 0.5, "value": 0.2,
             "mean_on": 0.5, "mean_off": 0.5, "stop": 3.0}],
    disturbance=[{"type": "gust", "start": 1.0, "duration": 1.0, "linear": [0.5, 0.0, 0.0],
                  "angular": [0.0, 0.5, 0.0]}],
    noise={"type": "gaussian", "std": 0.005, "clip": 0.01},
    reference={"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 0.5]},
                             {"t": 1.5, "position": [0.3, -0.2, 0.8], "yaw": 0.3}],
               "interpolation": "linear"})
runs = {
    "anftsm+adaptive": simulate(paper.with_overrides(duration=3.0, **extra)),
    "pid": simulate(paper.with_overrides(duration=1.5, controller={"type": "pid"},
                                         observer={"type": "none"}, **extra)),
    "smc+baseline": simulate(paper.with_overrides(duration=1.5, controller={"type": "smc"},
                                                  observer={"type": "baseline"}, **extra)),
    "realistic_light": simulate(load_scenario(scenarios / "realistic_light.yaml",
                                              duration=7.5)),
    "decoupled": simulate(paper.with_overrides(duration=1.5, plant={"model": "decoupled"})),
}
batch = _run([paper.with_overrides(duration=1.0, seed=k) for k in (1, 2)], batch=True,
             record=True, chunk=100)
def digest(series, metrics):
    h = hashlib.sha256()
    for key in sorted(series):
        h.update(key.encode()); h.update(np.ascontiguousarray(series[key], float).tobytes())
    clean = {k: v for k, v in metrics.items() if k not in ("wall_time_s", "real_time_factor")}
    h.update(json.dumps(clean, sort_keys=True, default=repr).encode())
    return h.hexdigest()
out = {name: digest(r.series, r.metrics) for name, r in runs.items()}
out.update({f"batch/{k}": digest(r.series, r.metrics) for k, r in enumerate(batch)})
out["status"] = {name: r.status.value for name, r in runs.items()}
print(json.dumps({"loaded": native.loaded(), "digests": out}))
'''


def _run_cases(native_on: bool, env: dict | None = None) -> dict:
    env = {**os.environ, **(env or {}), "AERIAL_FTC_NATIVE": "1" if native_on else "0"}
    done = subprocess.run([sys.executable, "-c", CASES], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _built_or_why() -> str | None:
    """None where every module of native.MODULES has a build of its present source, else why
    not: the recorded reason of a build that failed for these very sources (no C compiler: a
    skip), or a failure (scripts/setup.sh, which the suite's script runs first, builds them)."""
    where = native.build_dir()
    keys = {n: native.source_key(native.SOURCE_DIR / f"{n}.py") for n in native.MODULES}
    missing = {n: k for n, k in keys.items()
               if not native.built_file(n, native.SOURCE_DIR / f"{n}.py", where).is_file()}
    if not missing:
        return None
    record = native._read_json(where / "failed.json")
    if record.get("keys") and set(record["keys"].items()) >= set(missing.items()):
        return record["reason"]
    pytest.fail(f"no build of {', '.join(missing)} in {where}: scripts/setup.sh builds them "
                "(python -m aerial_ftc.compile_core build)")


def test_the_compiled_core_gives_its_sources_bits():
    why = _built_or_why()
    if why is not None:
        pytest.skip(f"the core could not be compiled here, so it runs from source: {why}")
    compiled, source = _run_cases(True), _run_cases(False)
    assert set(compiled["loaded"]) == set(native.MODULES)
    assert all(compiled["loaded"].values()), compiled["loaded"]
    assert not any(source["loaded"].values()), source["loaded"]
    assert compiled["digests"]["status"] == {"anftsm+adaptive": "ok", "pid": "ok",
                                             "smc+baseline": "ok", "realistic_light": "ok",
                                             "decoupled": "ok"}
    assert compiled["digests"] == source["digests"]


def _import_file(package_root: Path, module: str, build_dir: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(package_root), "AERIAL_FTC_NATIVE_DIR": str(build_dir),
           "AERIAL_FTC_NATIVE": "1"}
    done = subprocess.run([sys.executable, "-c", f"import {module} as m; print(m.__file__)"],
                          env=env, capture_output=True, text=True, timeout=120, cwd=package_root)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


def test_an_edited_source_runs_as_edited_never_as_its_stale_build(tmp_path):
    why = _built_or_why()
    if why is not None:
        pytest.skip(f"the core could not be compiled here, so it runs from source: {why}")
    copy = tmp_path / "tree"
    shutil.copytree(ROOT / "aerial_ftc", copy / "aerial_ftc",
                    ignore=shutil.ignore_patterns("__pycache__"))
    rotations = copy / "aerial_ftc" / "core" / "rotations.py"
    assert _import_file(copy, "aerial_ftc.core.rotations", native.build_dir()).endswith(".so")
    rotations.write_text(rotations.read_text() + "\nEDITED = True\n")
    assert _import_file(copy, "aerial_ftc.core.rotations", native.build_dir()) == str(rotations)
    # and nothing is loaded compiled where the builds are switched off
    env_off = {**os.environ, "PYTHONPATH": str(copy), "AERIAL_FTC_NATIVE": "0"}
    done = subprocess.run([sys.executable, "-c", "import aerial_ftc.core.smc as m; "
                           "print(m.__file__)"], env=env_off, capture_output=True, text=True,
                          timeout=120, cwd=copy)
    assert done.stdout.strip() == str(copy / "aerial_ftc" / "core" / "smc.py"), done.stderr


def test_a_build_without_a_c_compiler_says_why_and_is_not_tried_again_unforced(tmp_path):
    where = tmp_path / "builds"
    env = {**os.environ, "CC": str(tmp_path / "no-such-cc"), "AERIAL_FTC_NATIVE_DIR": str(where)}
    command = [sys.executable, "-m", "aerial_ftc.compile_core", "build", "--modules", "rotations",
               "--jobs", "1"]
    first = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 1
    assert "the core runs from source" in first.stderr and "C compiler failed" in first.stderr
    assert (where / "failed.json").is_file() and not list(where.glob("rotations.*.so"))
    # the same sources and toolchain are not tried again (setup.sh runs the build before every
    # suite): it says so and how to; --force tries
    again = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "failed before" in again.stderr and "--force" in again.stderr
    forced = subprocess.run(command + ["--force"], env=env, capture_output=True, text=True,
                            timeout=300)
    assert forced.returncode == 1 and "C compiler failed" in forced.stderr
    assert "failed before" not in forced.stderr
    assert _import_file(ROOT, "aerial_ftc.core.rotations", where).endswith("rotations.py")


def test_a_build_that_does_not_load_falls_back_to_the_source_with_a_warning(tmp_path):
    where = tmp_path / "builds"
    where.mkdir()
    native.built_file("rotations", native.SOURCE_DIR / "rotations.py", where).write_bytes(
        b"not a shared object")
    env = {**os.environ, "AERIAL_FTC_NATIVE_DIR": str(where), "AERIAL_FTC_NATIVE": "1"}
    done = subprocess.run([sys.executable, "-c", "from aerial_ftc.core import native; "
                           "from aerial_ftc.core.rotations import wrap_angle; "
                           "print(wrap_angle(7.0), native.loaded()['rotations'])"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == [repr(7.0 - 2.0 * 3.141592653589793), "False"]
    assert "does not load" in done.stderr and "runs from source" in done.stderr


#: calls whose results must have the source's values and types compiled too (the scalar
#: backend's hints are C types there: none of these may be one)
CALLS = r'''
import json, numpy as np
from aerial_ftc.core.backend import ARRAY, SCALAR
from aerial_ftc.core.model import PlantConfig, PlantParams, QuadrotorPlant
plant = QuadrotorPlant(PlantParams.of(PlantConfig()), 0.001, SCALAR)
calls = {
    "rows(tuple)": lambda: SCALAR.rows((1.0, 2.0)),
    "vector(tuple)": lambda: SCALAR.vector((1.0, 2)),
    "any(np.bool_)": lambda: SCALAR.any(np.bool_(True)),
    "any(0.5)": lambda: SCALAR.any(0.5),
    "axpy(tuples)": lambda: SCALAR.axpy((1.0, 2.0), 0.5, (2.0, 4.0)),
    "from_output(tuple)": lambda: plant.from_output((0.0,) * 12),
    "array rk4_sum(per-run h)": lambda: ARRAY.rk4_sum(np.ones((1, 2)), np.array([0.1, 0.2]),
                                                      *(np.ones((1, 2)),) * 4).tolist(),
    "where(floats)": lambda: SCALAR.where(1.0 > 0.0, 1.5, -0.0),
    "clip(floats)": lambda: SCALAR.clip(-0.0, 0.0, 1.0),
}
out = {}
for name, call in calls.items():
    try:
        value = call()
        out[name] = [repr(value), type(value).__name__]
    except Exception as exc:
        out[name] = ["raised", type(exc).__name__, str(exc)]
print(json.dumps(out))
'''


def test_the_compiled_backend_gives_the_sources_types_where_its_hints_are_not_floats():
    why = _built_or_why()
    if why is not None:
        pytest.skip(f"the core could not be compiled here, so it runs from source: {why}")
    results = {}
    for on in ("1", "0"):
        done = subprocess.run([sys.executable, "-c", CALLS], capture_output=True, text=True,
                              env={**os.environ, "AERIAL_FTC_NATIVE": on}, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        results[on] = json.loads(done.stdout.strip().splitlines()[-1])
    assert results["1"] == results["0"]
    assert all(r[0] != "raised" for r in results["0"].values()), results["0"]


def test_a_source_that_logs_through_rclpy_is_never_compiled(tmp_path, monkeypatch):
    """rclpy keys a log call's severity and filters by the calling Python frame; compiled code
    has none, so a compiled module's second kind of log call would raise (docs/performance.md,
    "The nodes compiled too"). compile_core refuses such a source before it runs Cython; the
    core's own modules are not refused."""
    assert [native.refusal(native.SOURCE_DIR / f"{n}.py") for n in native.MODULES] == \
        [None] * len(native.MODULES)
    cases = {"gets.py": "def on_state(self, msg):\n    x = 1\n    self.get_logger().warn('x')\n",
             "imports.py": "from rclpy.logging import get_logger\n",
             "imports_module.py": "import rclpy.logging\n",
             "imports_from.py": "from rclpy import logging\n",
             "serializes.py": "from rclpy.serialization import serialize_message\n"}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
    assert native.refusal(tmp_path / "gets.py") == "gets.py:3 gets an rclpy logger"
    for name in ("imports.py", "imports_module.py", "imports_from.py"):
        assert native.refusal(tmp_path / name) == f"{name}:1 imports rclpy's logging"
    assert native.refusal(tmp_path / "serializes.py") is None
    # build() refuses before any compiler runs: nothing is written where the builds go
    (tmp_path / "backend.py").write_text(cases["gets.py"])
    monkeypatch.setattr(native, "SOURCE_DIR", tmp_path)
    with pytest.raises(RuntimeError, match="backend.py:3 gets an rclpy logger.*rclpy's logging"):
        native.build(tmp_path / "builds", modules=("backend",))
    assert not (tmp_path / "builds").exists()
