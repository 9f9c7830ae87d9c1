#!/usr/bin/env bash
# Create .venv in the repo and install the payload with its dev tools (idempotent: reinstalls
# only when pyproject.toml changed). Used by scripts/demo.sh, scripts/test.sh and .ci/run.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3}"
if ! "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)'; then
  echo "setup_env: Python >= 3.11 required (found $("$PY" --version 2>&1))" >&2
  exit 1
fi
# the stamp covers this script too: a changed install step (e.g. a --no-deps package) re-runs
STAMP=".venv/.installed-$(cat pyproject.toml scripts/setup_env.sh | sha256sum | cut -c1-16)"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if [ ! -f "$STAMP" ]; then
  echo "setup_env: installing dependencies into .venv (first run takes ~2-3 minutes)" >&2
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e ".[dev]"
  # MAVProxy for the ground-station tests, without its GUI dependencies (pyproject.toml)
  .venv/bin/python -m pip install --quiet --no-deps "MAVProxy>=1.8.70"
  # TrackEval for HOTA (payload.tracking.hota), without its declared opencv-python (it would
  # clash with opencv-python-headless), pycocotools and matplotlib: HOTA needs numpy + scipy
  .venv/bin/python -m pip install --quiet --no-deps "trackeval==1.3.0"
  rm -f .venv/.installed-*
  touch "$STAMP"
fi
