#!/usr/bin/env bash
# Create .venv in the repo and install the payload with its dev tools (idempotent: reinstalls
# only when pyproject.toml changed). Used by scripts/demo.sh, scripts/test.sh and .ci/run.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3}"
if ! "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)'; then
  echo "setup_env: Python >= 3.11 required (found $("$PY" --version 2>&1)); install one and" \
       "re-run, or name it: PYTHON=python3.11 bash scripts/setup_env.sh" >&2
  exit 1
fi
APT_HINT="$("$PY" -c 'import sys; print("python%d.%d-venv" % sys.version_info[:2])')"
# A venv without pip is what Debian/Ubuntu leave behind when python3-venv is missing (venv
# creates bin/python, then ensurepip fails), and so does a first run interrupted there: it
# is rebuilt, not trusted because bin/python exists (every later run failed "No module
# named pip", even after the user installed python3-venv as told).
venv_ok() {
  [ -x .venv/bin/python ] && .venv/bin/python -c \
    'import sys, pip; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null
}
if ! venv_ok; then
  if ! "$PY" -c 'import ensurepip' 2>/dev/null; then
    echo "setup_env: $PY cannot create a virtual environment (no ensurepip module);" \
         "on Debian/Ubuntu: sudo apt install $APT_HINT (or python3-venv), then re-run" >&2
    exit 1
  fi
  "$PY" -m venv --clear .venv
  if ! venv_ok; then
    rm -rf .venv
    echo "setup_env: '$PY -m venv' made no working .venv (see above); on Debian/Ubuntu:" \
         "sudo apt install $APT_HINT (or python3-venv), then re-run" >&2
    exit 1
  fi
fi
# the stamp covers this script too: a changed install step (e.g. a --no-deps package) re-runs
STAMP=".venv/.installed-$(cat pyproject.toml scripts/setup_env.sh | sha256sum | cut -c1-16)"
if [ ! -f "$STAMP" ]; then
  echo "setup_env: installing dependencies into .venv (first run takes ~2-3 minutes)" >&2
  # the old stamp goes first: an install that fails halfway leaves no stamp at all, so a
  # later run with the old pyproject.toml back does not trust the half-changed venv
  rm -f .venv/.installed-*
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e ".[dev]"
  # MAVProxy for the ground-station tests, without its GUI dependencies (pyproject.toml)
  .venv/bin/python -m pip install --quiet --no-deps "MAVProxy>=1.8.70"
  # TrackEval for HOTA (payload.tracking.hota), without its declared opencv-python (it would
  # clash with opencv-python-headless), pycocotools and matplotlib: HOTA needs numpy + scipy
  .venv/bin/python -m pip install --quiet --no-deps "trackeval==1.3.0"
  touch "$STAMP"
fi
