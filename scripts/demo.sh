#!/usr/bin/env bash
# The main job: a simulated day flight through the whole payload. Tracks are published on
# loopback over zenoh (tcp/127.0.0.1:7447) and MAVLink (camera component 1/100 speaking to the
# GCS port udp 14550), a ground-station process (scripts/demo_ground.py) hears them, the
# MCAP log lands in logs/ (open it in Foxglove), and a one-screen summary is printed.
# Extra args go to `payload run`, e.g. `bash scripts/demo.sh --duration 3 --set sim.lighting=night`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup_env.sh
PY=.venv/bin/python
GROUND_OUT="$(mktemp)"
trap 'rm -f "$GROUND_OUT"; [[ -n "${GROUND_PID:-}" ]] && kill "$GROUND_PID" 2>/dev/null || true' EXIT
# the ground side first (it owns the GCS port; zenoh connects once the payload listens)
"$PY" scripts/demo_ground.py --zenoh tcp/127.0.0.1:7447 --mavlink udpin:127.0.0.1:14550 \
    --duration 300 >"$GROUND_OUT" 2>&1 &
GROUND_PID=$!
for _ in $(seq 100); do
    grep -q READY "$GROUND_OUT" 2>/dev/null && break
    kill -0 "$GROUND_PID" 2>/dev/null || { cat "$GROUND_OUT" >&2; exit 2; }
    sleep 0.1
done
grep -q READY "$GROUND_OUT" || { echo "demo: ground station did not start" >&2; exit 2; }
.venv/bin/payload run --config configs/sim_day.toml "$@"
kill -TERM "$GROUND_PID"
wait "$GROUND_PID" || true
GROUND_PID=""
echo
grep -v READY "$GROUND_OUT"
LOG="$(ls -t logs/*.mcap | head -n 1)"
echo
.venv/bin/payload info "$LOG" | head -n 12 || true
echo
echo "score against the simulator's ground truth (payload score; docs/scoring.md):"
.venv/bin/payload score "$LOG" | head -n 5 || true
KML="${LOG%.mcap}.kml"
.venv/bin/payload export "$LOG" "$KML" --force >/dev/null && \
    echo "intruder tracks, alerts and the flight path for Google Earth / QGIS: $KML (payload export)"
echo "open $LOG in Foxglove (app.foxglove.dev or the desktop app: File > Open local file)"
