#!/usr/bin/env bash
# The main job: the paper's controller scenario (Section 5.2) end to end, flown by the paper's
# method (ANFTSM-FTC with the adaptive fault observer); metrics and figures land in
# runs/paper_controller/. Extra arguments go to `aerial-ftc sim`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
cd "$root"
exec .venv/bin/aerial-ftc sim --scenario config/scenarios/paper_controller.yaml \
  --backend core --out runs/paper_controller --force "$@"
