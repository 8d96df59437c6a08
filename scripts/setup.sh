#!/usr/bin/env bash
# Make .venv/ with every pinned dependency and aerial_ftc installed (editable). Idempotent:
# re-installs only when requirements.txt or setup.py changed. Needs only python3.11 and pip.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
stamp=.venv/.installed
want="$(cat requirements.txt setup.py | sha256sum | cut -d' ' -f1)"
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -r requirements.txt
  .venv/bin/python -m pip install --quiet --no-deps -e .
  echo "$want" > "$stamp"
fi
# the package's bytecode, written ahead: where PYTHONDONTWRITEBYTECODE is set (as on this
# machine) every process would compile the modules it imports anew, about 0.13 s of CPU a
# process start (docs/performance.md, "Small batches"); a file edited later is compiled from
# its source
.venv/bin/python -m compileall -q aerial_ftc
# the core's hot modules compiled by Cython from their own source (aerial_ftc/core/native.py):
# a single run about 1.5x as fast, the same bits; only a module whose source changed is compiled
# again (about 10 s). Without a C compiler it says why, does not try again for the same sources
# and toolchain (python -m aerial_ftc.compile_core build --force does), and the core runs from
# source.
.venv/bin/python -m aerial_ftc.compile_core build || true
