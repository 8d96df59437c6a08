#!/usr/bin/env bash
# The main job: the paper's controller scenario (Section 5.2) end to end over ROS 2 topics
# (plant simulator, fault observer, controller and fault injector nodes in lockstep, one process),
# flown by the paper's method (ANFTSM-FTC with the adaptive fault observer); the rosbag2 bag of
# every topic, metrics and figures land in runs/paper_controller/. Extra arguments go to
# `aerial-ftc sim`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
# keep the run's DDS traffic on this machine unless the caller says otherwise
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec .venv/bin/aerial-ftc sim --scenario config/scenarios/paper_controller.yaml \
  --backend ros --out runs/paper_controller --force "$@"
