#!/usr/bin/env bash
# The whole test suite. Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
# ROS tests talk over DDS on loopback only; each test picks its own ROS domain (test/conftest.py)
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# one worker per core, at most 4 (pytest-xdist); each worker has a band of ROS domains of its own
exec .venv/bin/python -m pytest -q --numprocesses=auto --maxprocesses=4 --dist worksteal "$@"
