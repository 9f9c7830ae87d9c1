#!/usr/bin/env bash
# The main job on the embedded default: a simulated day flight through everything built so
# far, an MCAP log under logs/, and a short summary on screen. Extra args go to `payload run`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup_env.sh
.venv/bin/payload run --config configs/sim_day.toml "$@"
LOG="$(ls -t logs/*.mcap | head -n 1)"
echo
.venv/bin/payload info "$LOG"
