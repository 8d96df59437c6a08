"""The ament_python layout: `colcon build` makes a ROS package whose executables sit in
lib/aerial_ftc (where `ros2 run` looks), found through the ament index, and start."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
EXECUTABLES = ("plant_simulator", "fault_observer", "anftsm_controller", "fault_injector",
               "recorder", "mocap_bridge", "mocap_simulator", "sim")


def test_colcon_build_installs_a_ros_package_whose_executables_start(tmp_path, domain_id):
    src = tmp_path / "src" / "aerial_ftc"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "build",
                                                             "install", "log", "__pycache__",
                                                             "*.egg-info"))
    build = subprocess.run([str(BIN / "colcon"), "build", "--base-paths", "src",
                            "--build-base", "build", "--install-base", "install"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    prefix = tmp_path / "install" / "aerial_ftc"
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = {**os.environ, "AMENT_PREFIX_PATH": str(prefix), "PYTHONPATH": str(site),
           "ROS_DOMAIN_ID": str(domain_id)}
    # the ament index knows the package (colcon parsed package.xml: a ROS package, not plain Python)
    found = subprocess.run([sys.executable, "-c", "from ament_index_python.packages import "
                            "get_package_prefix as p, get_package_share_directory as s; "
                            "print(p('aerial_ftc')); print(s('aerial_ftc'))"],
                           env=env, capture_output=True, text=True)
    assert found.returncode == 0, found.stderr
    pkg_prefix, share = (Path(line) for line in found.stdout.split())
    assert pkg_prefix == prefix
    assert (share / "package.xml").is_file() and (share / "config" / "sim.yaml").is_file()
    assert (share / "config" / "scenarios" / "paper_controller.yaml").is_file()
    for name in EXECUTABLES:
        exe = pkg_prefix / "lib" / "aerial_ftc" / name
        assert exe.is_file() and os.access(exe, os.X_OK), name
    # each node starts from the install (imports, parameters) and refuses a missing scenario clearly
    for name in EXECUTABLES[:4]:
        out = subprocess.run([str(pkg_prefix / "lib" / "aerial_ftc" / name), "--ros-args", "-p",
                              "scenario:=/nonexistent.yaml"], env=env, capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 2 and "/nonexistent.yaml does not exist" in out.stderr, \
            (name, out.stderr)
    # the shipped scenario is found by name through the share directory
    out = subprocess.run([str(pkg_prefix / "lib" / "aerial_ftc" / "aerial-ftc"), "check",
                          "paper_controller"], env=env, capture_output=True, text=True, timeout=60,
                         cwd=tmp_path)
    assert out.returncode == 0 and "paper_controller: ok" in out.stdout, out.stdout + out.stderr
